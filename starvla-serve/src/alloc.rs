//! Allocator settings for the server process. Every request allocates its images (about 150 KB
//! each) and frees them after the model call. glibc's malloc then returns the freed top of the
//! thread's heap to the kernel (`madvise`) whenever it exceeds the trim threshold, which it
//! raises only to twice the largest freed `mmap` chunk; the next request page-faults the same
//! memory back in (about 40 faults, 50-100 us per round trip, depending on how the heap
//! happened to be laid out). Fixed thresholds keep freed memory for reuse instead.

/// Largest allocation served from the heap rather than its own `mmap` (glibc's maximum).
const MMAP_THRESHOLD: i32 = 32 << 20;
/// Free memory at the top of a heap that glibc keeps instead of returning it to the kernel.
const TRIM_THRESHOLD: i32 = 64 << 20;

/// Sets glibc's mmap and trim thresholds (process-wide; idempotent). Elsewhere a no-op.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // malloc.h: M_TRIM_THRESHOLD = -1, M_MMAP_THRESHOLD = -3.
        unsafe extern "C" {
            fn mallopt(param: i32, value: i32) -> i32;
        }
        // SAFETY: mallopt only changes allocator parameters; any value is valid input.
        unsafe {
            mallopt(-3, MMAP_THRESHOLD);
            mallopt(-1, TRIM_THRESHOLD);
        }
    }
}
