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
        // SAFETY: CPUID exists on every x86-64 CPU; leaf 7 is read only
        // where leaf 0 says it exists.
        let (leaf1, leaf7) = unsafe {
            let max = __cpuid(0).eax;
            let leaf7 = if max >= 7 { __cpuid_count(7, 0).ebx } else { 0 };
            (__cpuid(1).ecx, leaf7)
        };
        let bit = |word: u32, b: u32| word & (1 << b) != 0;
        let mut missing = Vec::new();
        for (name, present) in [
            ("FMA", bit(leaf1, 12)),
            ("MOVBE", bit(leaf1, 22)),
            ("AVX", bit(leaf1, 28)),
            ("BMI1", bit(leaf7, 3)),
            ("AVX2", bit(leaf7, 5)),
            ("BMI2", bit(leaf7, 8)),
        ] {
            if !present {
                missing.push(name);
            }
        }
        // AVX needs the operating system to save the YMM registers.
        if !bit(leaf1, 27) || !ymm_state_enabled() {
            missing.push("AVX state saved by the operating system (OSXSAVE)");
        }
        missing
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    {
        Vec::new()
    }
}

/// Whether XCR0 enables the SSE and AVX state (bits 1 and 2).
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
fn ymm_state_enabled() -> bool {
    #[allow(unused_unsafe)]
    // SAFETY: called only after CPUID reported OSXSAVE (the caller's `||`
    // short-circuits), so XGETBV exists and XCR0 is readable.
    let xcr0 = unsafe { std::arch::x86_64::_xgetbv(0) };
    xcr0 & 0b110 == 0b110
}
