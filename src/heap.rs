//! Heap tuning for a long-running process on glibc.
//!
//! glibc serves an allocation above its mmap threshold with a mapping of its
//! own, given back to the system when freed. The threshold is dynamic: once
//! such a block is freed it rises to that block's size, up to 32 MiB. The
//! service allocates a junction cofactor matrix of tens of MiB on every write
//! (the copy-on-write clone of the solution) and frees the one before; with
//! the raised threshold these come from the heap instead, where a matrix a
//! little larger than the last cannot reuse its hole. The resident set of a
//! server that had taken a 21,620-parameter survey grew to 844 MiB that way,
//! against 114 MiB with the threshold fixed.
//!
//! Below the mmap threshold, glibc gives the free memory at the top of a heap
//! back to the system once it exceeds its trim threshold (128 KiB by
//! default), and the next write faults the same pages in again, zeroed by
//! the kernel: a write allocates and frees megabytes of temporaries (the
//! blocked solution's flat copy of its groups is about a megabyte at 5,810
//! parameters and is made anew on every write). [`TRIM_THRESHOLD`] keeps
//! that much: at u = 5,810 the flat copy went from 0.56 to 0.31 ms a write
//! (medians of 40, two runs each way), for 9 to 13 MiB more resident.

/// Free memory at the top of a heap that glibc keeps instead of giving it
/// back (see the module docs): a few writes' temporaries at the largest
/// surveys the service takes, and little beside the 1 GiB a
/// 100,000-parameter server may use.
pub const TRIM_THRESHOLD: usize = 64 << 20;

/// Fixes glibc's mmap threshold at 1 MiB, which also turns its dynamic
/// adjustment off, and its trim threshold at [`TRIM_THRESHOLD`]. Does
/// nothing on other C libraries.
///
/// # Safety
///
/// Call it before the process starts any thread: glibc's `mallopt` changes
/// the allocator's parameters and must not race another thread's
/// allocation. `main` calls it right after the CPU check (which starts no
/// thread), before tokio's and rayon's threads exist. A failure (0) leaves
/// glibc's defaults, which are still correct.
pub unsafe fn release_large_blocks() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt takes plain integers; the caller guarantees that no
    // other thread exists yet.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD as libc::c_int);
    }
}
