//! The instruction set a batch runs with, and the dispatch to the kernel compiled for it.

use crate::error::Result;
use crate::kernel::{self, BatchRobot, Frames};
use crate::simd::{self, Simd};

/// The instruction set a batch runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// The compilation target's baseline (SSE2 on x86_64).
    Portable,
    /// AVX2 with fused multiply-add (x86_64).
    Avx2Fma,
}

impl Isa {
    /// The widest instruction set this CPU supports.
    pub fn detect() -> Self {
        if Isa::Avx2Fma.supported() {
            Isa::Avx2Fma
        } else {
            Isa::Portable
        }
    }

    /// Whether this CPU can run `self`.
    pub fn supported(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma => simd::Avx2Fma::try_new().is_some(),
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx2Fma => false,
        }
    }
}

/// What a batch computes: tip positions (3 values per row) or frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Job {
    Tips,
    Frames(Frames),
}

impl Job {
    pub(crate) fn width(self, sections: usize) -> usize {
        match self {
            Job::Tips => 3,
            Job::Frames(f) => f.per_row(sections),
        }
    }

    /// Runs on lane type `T` for tips and `F` for frames (tips gain from two
    /// independent streams; frames hold more values and would spill).
    #[inline(always)]
    fn run<T: Simd, F: Simd<Token = T::Token>>(
        self,
        t: T::Token,
        r: &BatchRobot,
        c: &[f64],
        out: &mut [f64],
    ) -> Result<()> {
        match self {
            Job::Tips => kernel::tip_positions::<T>(t, r, c, out),
            Job::Frames(f) => kernel::poses::<F>(t, r, c, f, out),
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use super::*;
    use simd::{Avx2, Avx2Fma, Pair, Sse2};

    /// The kernel compiled with AVX2 and FMA, so the lanes' intrinsics inline. Safe to
    /// call only where those features are known: the token proves them.
    #[target_feature(enable = "avx2,fma")]
    fn avx2(t: Avx2Fma, job: Job, r: &BatchRobot, c: &[f64], out: &mut [f64]) -> Result<()> {
        job.run::<Pair<Avx2>, Avx2>(t, r, c, out)
    }

    pub(super) fn dispatch(isa: Isa, job: Job, r: &BatchRobot, c: &[f64], out: &mut [f64]) -> Result<()> {
        match (isa, Avx2Fma::try_new()) {
            // SAFETY: `t` exists, so `Avx2Fma::try_new` detected AVX2 and FMA on this
            // CPU: the features `avx2` is compiled with.
            (Isa::Avx2Fma, Some(t)) => unsafe { avx2(t, job, r, c, out) },
            _ => job.run::<Pair<Sse2>, Sse2>((), r, c, out),
        }
    }

    /// [`cable_core::tip::arc_factors`] on AVX2 lanes with FMA, for the error-bound test.
    #[cfg(test)]
    pub(crate) fn arc_factors_fused(t: Avx2Fma, w: f64) -> (f64, f64, f64) {
        #[target_feature(enable = "avx2,fma")]
        fn inner(t: Avx2Fma, w: f64) -> [f64; 12] {
            let (p, v, c) = cable_core::tip::arc_factors(Avx2::splat(t, w));
            let mut o = [0.0; 12];
            p.scatter(&mut o, 3);
            v.scatter(&mut o[1..], 3);
            c.scatter(&mut o[2..], 3);
            o
        }
        // SAFETY: `t` proves AVX2 and FMA on this CPU, the features `inner` is
        // compiled with.
        let o = unsafe { inner(t, w) };
        (o[0], o[1], o[2])
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
pub(crate) use x86::arc_factors_fused;

/// Runs `job` on one thread with `isa` (the portable kernel where the CPU lacks it).
pub(crate) fn run_one(isa: Isa, job: Job, r: &BatchRobot, c: &[f64], out: &mut [f64]) -> Result<()> {
    #[cfg(target_arch = "x86_64")]
    {
        x86::dispatch(isa, job, r, c, out)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = isa;
        job.run::<f64, f64>((), r, c, out)
    }
}
