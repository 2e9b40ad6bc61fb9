//! The allocator settings of a process that runs for weeks (`serve`,
//! `worker`): how many glibc malloc arenas it may make, and handing freed
//! memory back to the kernel when a job ends.
//!
//! Why (docs/reliability.md, "Soak"): under the soak's mixed load the
//! server's resident memory kept rising by about 30 MiB per 10 minutes with
//! glibc's defaults, while descriptors, connections and the queue stayed
//! flat. glibc gives each thread that allocates while the others hold their
//! arena a new arena, up to 8 per core; the API's blocking pool, the
//! runtime's threads and a compute thread per job each end up with one, and
//! memory freed in an arena stays mapped in it. A 12-minute run with
//! `MALLOC_ARENA_MAX=2` flattened the slope from +28.6 to +3.5 MiB per
//! 10 minutes. [`cap_malloc_arenas`] sets that from the process itself, and
//! [`release_freed_memory`] returns the free pages of every arena
//! (`malloc_trim(0)`) after each job, so a job's working set leaves the
//! process when the job ends.
//!
//! Other C libraries (musl) and other systems: both are no-ops.

/// Default of `--malloc-arenas`: 2. Measured by the soak (docs/reliability.md):
/// with 2 arenas the compute threads and the API's threads still allocate in
/// parallel (the estimator's hot loops do not allocate), and memory retention
/// falls about eightfold. 0 keeps glibc's default (8 per core).
pub const DEFAULT_MALLOC_ARENAS: usize = 2;

/// Caps the number of glibc malloc arenas (`mallopt(M_ARENA_MAX, n)`);
/// `n == 0` leaves glibc's default. Call it before the runtime starts its
/// threads: glibc fixes its arena limit the first time a second arena is
/// needed. Returns false when the C library refused the setting.
pub fn cap_malloc_arenas(n: usize) -> bool {
    if n == 0 {
        return true;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let n = libc::c_int::try_from(n).unwrap_or(libc::c_int::MAX);
        // SAFETY: mallopt takes two integers and changes allocator settings only.
        unsafe { libc::mallopt(libc::M_ARENA_MAX, n) == 1 }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        true
    }
}

/// Returns the free pages of every malloc arena to the kernel
/// (`malloc_trim(0)`; glibc walks all arenas and `madvise`s whole free
/// pages away). Its cost grows with the heap (milliseconds for a few hundred
/// MiB), so the workers call it on a blocking thread once per finished job.
pub fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only releases memory the allocator holds free.
    unsafe {
        libc::malloc_trim(0);
    }
}

#[cfg(test)]
mod tests {
    /// glibc accepts the default cap (mallopt returns 1; it returns 0 for
    /// a value it refuses, e.g. a negative one), and trimming after a large
    /// free is safe.
    #[test]
    fn the_arena_cap_is_accepted_and_trimming_is_safe() {
        assert!(super::cap_malloc_arenas(super::DEFAULT_MALLOC_ARENAS));
        let big: Vec<u8> = vec![1; 8 << 20];
        drop(big);
        super::release_freed_memory();
    }
}
