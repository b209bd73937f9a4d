//! glibc malloc settings for a process that allocates tensors of tens of MB many times a second.
//! By default glibc serves large blocks with mmap and unmaps them on free (and trims the heap), so
//! every inference pays for faulting its buffers in again; `sssmnet bench --profile` showed it as
//! a quarter of the CPU time. Keeping the blocks in the heap makes RSS sit at the working set's
//! peak instead of going up and down with each frame.

/// Raise the mmap threshold to glibc's maximum (32 MiB) and keep up to 1 GiB of freed memory.
pub fn keep_tensor_buffers() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; it is called before any other thread
    // exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}
