//! Flush-to-zero for the calling thread's floating-point unit.
//!
//! Subnormal floats (|x| < 1.2·10⁻³⁸ in f32) take a slow microcode path on x86 CPUs,
//! tens of times slower per operation. Long SAC runs fill Adam's second moments and
//! some gradients with them: in a pick-place run the in-place Adam kernel took 10% of
//! the learner's time against under 0.4% in a short benchmark, and a whole update 24 ms
//! against 14 ms. Flushing them to zero (what `torch.set_flush_denormal(True)` does)
//! changes values below 10⁻³⁸ only. The mode is per thread; threads inherit it from
//! the thread that spawns them.

/// Sets flush-to-zero (and denormals-are-zero on x86) for the calling thread. Returns
/// whether the platform supports it.
pub fn flush_to_zero() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        // MXCSR bit 15: flush-to-zero (results); bit 6: denormals-are-zero (inputs).
        let mut csr: u32 = 0;
        // SAFETY: stmxcsr/ldmxcsr read and write the SSE control register of this
        // thread only; the value written differs from the read one in the two
        // flushing bits.
        unsafe {
            std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack));
            csr |= (1 << 15) | (1 << 6);
            std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack));
        }
        true
    }
    #[cfg(target_arch = "aarch64")]
    {
        // FPCR bit 24: flush-to-zero.
        let mut fpcr: u64;
        // SAFETY: reads and writes this thread's floating-point control register,
        // changing the FZ bit only.
        unsafe {
            std::arch::asm!("mrs {}, fpcr", out(reg) fpcr, options(nomem, nostack));
            fpcr |= 1 << 24;
            std::arch::asm!("msr fpcr, {}", in(reg) fpcr, options(nomem, nostack));
        }
        true
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use std::hint::black_box;

    #[test]
    fn subnormal_results_become_zero_in_this_thread_only() {
        let tiny = || black_box(1e-30f32) * black_box(1e-10f32);
        // A fresh thread: the test harness's other threads keep their mode.
        let (before, after) = std::thread::spawn(move || {
            let before = tiny();
            let supported = super::flush_to_zero();
            (before, if supported { tiny() } else { 0.0 })
        })
        .join()
        .unwrap();
        assert!(before > 0.0 && before < f32::MIN_POSITIVE, "{before}");
        assert_eq!(after, 0.0);
        assert!(tiny() > 0.0, "the test thread is unchanged");
    }
}
