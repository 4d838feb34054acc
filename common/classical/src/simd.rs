//! Wider vectors where the CPU has them.
//!
//! The hot loops (DTW rows, convolutions, PPV counts) are plain iterator code that the compiler
//! vectorises. The default x86-64 target only promises SSE2 (4 lanes); on a CPU with AVX2 the
//! same code, compiled a second time inside an AVX2 function, runs 8 lanes wide. No FMA is
//! enabled and Rust never fuses a multiply and an add by itself, so both paths give the same
//! bits.

/// Runs `work` compiled with AVX2 when the CPU has it, as is otherwise.
#[inline(always)]
pub fn wide<R>(work: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU was just checked to support AVX2.
            return unsafe { with_avx2(work) };
        }
    }
    work()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn with_avx2<R>(work: impl FnOnce() -> R) -> R {
    work()
}
