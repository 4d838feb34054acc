//! Wider vectors where the CPU has them.
//!
//! The hot loops (DTW rows, convolutions, PPV counts) are plain iterator code that the compiler
//! vectorises. The default x86-64 target only promises SSE2 (4 lanes); on a CPU with AVX-512 or
//! AVX2 the same code, compiled again inside a function with those features, runs 16 or 8 lanes
//! wide. `pulp` detects the CPU and provides those functions. Rust never fuses a multiply and an
//! add by itself (FMA being available changes nothing), so every path gives the same bits.
//!
//! The work is a [`WithSimd`] value whose `with_simd` is `#[inline(always)]`, so that its body is
//! compiled into each of pulp's functions. A closure would not do: it is a function of its own,
//! compiled once with the default features and called from them, and the dispatch then changes
//! nothing (measured: MiniRocket ran its SSE2 code at every width).

pub use pulp::{Simd, WithSimd};

/// Runs `work` compiled for the widest vectors this CPU has.
#[inline(always)]
pub fn wide<W: WithSimd>(work: W) -> W::Output {
    pulp::Arch::new().dispatch(work)
}
