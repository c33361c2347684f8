//! The instruction set the build targets, checked when the process starts.
//!
//! `.cargo/config.toml` builds for `x86-64-v3` (AVX2, FMA, BMI2: every
//! x86-64 server CPU since 2015). The engine's own loops (the sparse
//! products of a traverse's local relinearization, the group products of
//! the network's, the observation equations) then run four doubles wide
//! instead of the baseline's two; faer picks its kernels at run time
//! either way. The results are the same bits: Rust never fuses a multiply
//! and an add on its own, and a wider loop does the same operations in the
//! same order per element. At u = 5,810, in three runs each way
//! alternated, the engine's part of a write went from 5.2-6.3 to 3.7-3.9
//! ms and the last-10 POST over HTTP from 5.8-7.6 to 4.4-4.8 ms
//! (`docs/performance.md`, session 18).
//!
//! A binary built so dies of an illegal instruction on an older CPU. The
//! check here runs first in `main`, so such a machine gets a sentence
//! instead, naming the way out (`RUSTFLAGS="-C target-cpu=x86-64"`).

/// The features the build assumes that this CPU (or its operating system)
/// does not provide; empty where the build assumes nothing beyond the
/// baseline.
pub fn missing_features() -> Vec<&'static str> {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    {
        // Read by CPUID directly: `is_x86_feature_detected!` answers
        // `true` at compile time for a feature the build enables.
        use std::arch::x86_64::{__cpuid, __cpuid_count};
        #[allow(unused_unsafe)]
        // SAFETY: CPUID exists on every x86-64 CPU; leaves 7 and
        // 0x8000_0001 are read only where leaves 0 and 0x8000_0000 say
        // they exist, and XGETBV only where leaf 1 reports OSXSAVE (then
        // XCR0 is readable).
        let registers = unsafe {
            let leaf1_ecx = __cpuid(1).ecx;
            Registers {
                leaf1_ecx,
                leaf7_ebx: if __cpuid(0).eax >= 7 {
                    __cpuid_count(7, 0).ebx
                } else {
                    0
                },
                extended_ecx: if __cpuid(0x8000_0000).eax >= 0x8000_0001 {
                    __cpuid(0x8000_0001).ecx
                } else {
                    0
                },
                xcr0: if leaf1_ecx & (1 << 27) != 0 {
                    std::arch::x86_64::_xgetbv(0)
                } else {
                    0
                },
            }
        };
        missing_from(&registers)
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    {
        Vec::new()
    }
}

/// What CPUID and XGETBV report, as far as `x86-64-v3` needs it.
#[cfg_attr(
    not(all(target_arch = "x86_64", target_feature = "avx2")),
    allow(dead_code)
)]
struct Registers {
    /// Leaf 1, ECX: FMA, MOVBE, XSAVE, OSXSAVE, AVX, F16C.
    leaf1_ecx: u32,
    /// Leaf 7 (subleaf 0), EBX: BMI1, AVX2, BMI2.
    leaf7_ebx: u32,
    /// Leaf 0x8000_0001, ECX: LZCNT.
    extended_ecx: u32,
    /// XCR0: which register state the operating system saves (0 when the
    /// CPU does not report OSXSAVE).
    xcr0: u64,
}

/// The features `x86-64-v3` adds to `x86-64-v2` that `r` does not
/// report, in the order of the psABI's list. A CPU with all of them has
/// the older levels' too.
#[cfg_attr(
    not(all(target_arch = "x86_64", target_feature = "avx2")),
    allow(dead_code)
)]
fn missing_from(r: &Registers) -> Vec<&'static str> {
    let bit = |word: u32, b: u32| word & (1 << b) != 0;
    let mut missing: Vec<&'static str> = [
        ("AVX", bit(r.leaf1_ecx, 28)),
        ("AVX2", bit(r.leaf7_ebx, 5)),
        ("BMI1", bit(r.leaf7_ebx, 3)),
        ("BMI2", bit(r.leaf7_ebx, 8)),
        ("F16C", bit(r.leaf1_ecx, 29)),
        ("FMA", bit(r.leaf1_ecx, 12)),
        ("LZCNT", bit(r.extended_ecx, 5)),
        ("MOVBE", bit(r.leaf1_ecx, 22)),
        ("XSAVE", bit(r.leaf1_ecx, 26)),
    ]
    .into_iter()
    .filter(|&(_, present)| !present)
    .map(|(name, _)| name)
    .collect();
    // AVX also needs the operating system to save the SSE and YMM state
    // (XCR0 bits 1 and 2).
    if !bit(r.leaf1_ecx, 27) || r.xcr0 & 0b110 != 0b110 {
        missing.push("YMM state saved by the operating system (OSXSAVE, XCR0)");
    }
    missing
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Leaf 1 ECX of a CPU with every bit the check reads: FMA (12), MOVBE
    /// (22), XSAVE (26), OSXSAVE (27), AVX (28), F16C (29).
    const LEAF1_ALL: u32 = 1 << 12 | 1 << 22 | 1 << 26 | 1 << 27 | 1 << 28 | 1 << 29;
    /// Leaf 7 EBX with BMI1 (3), AVX2 (5) and BMI2 (8).
    const LEAF7_ALL: u32 = 1 << 3 | 1 << 5 | 1 << 8;

    #[test]
    fn a_cpu_with_every_feature_misses_none() {
        let r = Registers {
            leaf1_ecx: LEAF1_ALL,
            leaf7_ebx: LEAF7_ALL,
            extended_ecx: 1 << 5,
            xcr0: 0b111,
        };
        assert!(missing_from(&r).is_empty());
    }

    #[test]
    fn an_avx_cpu_without_avx2_misses_what_v3_added_after_it() {
        // As a 2012 CPU (Ivy Bridge) reports itself: AVX, F16C, XSAVE and
        // the OS state, but no FMA, MOVBE, LZCNT or leaf 7 features.
        let r = Registers {
            leaf1_ecx: 1 << 26 | 1 << 27 | 1 << 28 | 1 << 29,
            leaf7_ebx: 0,
            extended_ecx: 0,
            xcr0: 0b111,
        };
        assert_eq!(
            missing_from(&r),
            ["AVX2", "BMI1", "BMI2", "FMA", "LZCNT", "MOVBE"]
        );
    }

    #[test]
    fn an_operating_system_that_does_not_save_ymm_is_named() {
        let mut r = Registers {
            leaf1_ecx: LEAF1_ALL,
            leaf7_ebx: LEAF7_ALL,
            extended_ecx: 1 << 5,
            xcr0: 0b011,
        };
        assert_eq!(missing_from(&r).len(), 1);
        r.leaf1_ecx &= !(1 << 27);
        r.xcr0 = 0;
        assert_eq!(missing_from(&r).len(), 1);
    }

    #[test]
    fn this_machine_runs_what_the_build_targets() {
        // The test binary is built for the same target: were a feature
        // missing, the process would not have got this far, but the check
        // must not report one either (the CPUID reading itself is tested).
        assert_eq!(missing_features(), Vec::<&str>::new());
    }
}
