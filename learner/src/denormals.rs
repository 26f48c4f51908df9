//! Flush-to-zero for the threads that do the learner's arithmetic.
//!
//! As training goes on, Adam's moment estimates and the smallest gradients fall into f32's
//! subnormal range, where an x86 core takes a slow microcode path for each operation that
//! meets one: a long run's updates grew slower while the learner used the same CPU
//! (`docs/benchmarks.md`, end to end). Flushing subnormal results to zero (FTZ) and reading
//! subnormal inputs as zero (DAZ) changes only values below f32's smallest normal number,
//! about 1.2e-38, far under anything an update resolves. TensorFlow's CPU thread pools, on
//! which the paper's baselines code ran, do the same.

/// Sets FTZ and DAZ on the calling thread; a no-op off x86-64. Call it on every thread that
/// computes: the rayon pool's (its start handler) and the training loop's.
pub fn flush_to_zero() {
    #[cfg(target_arch = "x86_64")]
    {
        const FTZ: u32 = 1 << 15;
        const DAZ: u32 = 1 << 6;
        let mut csr = 0u32;
        // SAFETY: stmxcsr stores this thread's SSE control and status register into `csr`,
        // and ldmxcsr loads it back with two mode bits set; nothing else is touched.
        unsafe {
            std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack, preserves_flags));
            csr |= FTZ | DAZ;
            std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, preserves_flags, readonly));
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use std::hint::black_box;

    /// Half the smallest normal f32: a subnormal unless the thread flushes it.
    fn halved_smallest_normal() -> f32 {
        black_box(f32::MIN_POSITIVE) / black_box(2.0)
    }

    #[test]
    fn a_flushing_thread_rounds_subnormals_to_zero_and_others_do_not() {
        let before = std::thread::spawn(halved_smallest_normal).join().unwrap();
        assert!(before > 0.0 && before.is_subnormal(), "{before}");
        let after = std::thread::spawn(|| {
            super::flush_to_zero();
            halved_smallest_normal()
        })
        .join()
        .unwrap();
        assert_eq!(after, 0.0);
    }
}
