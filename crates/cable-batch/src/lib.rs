//! # cable-batch
//!
//! Tip positions of many configurations at once, as fast as the CPU allows: the
//! branch-free kernel of [`kernel`], instantiated for the instruction sets the
//! CPU has (AVX-512, AVX2 + FMA, or the portable baseline), chosen at run time so one
//! portable binary uses the widest vectors available, and split across threads for large
//! batches.

#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod kernel;

use kernel::Unfused;
pub use kernel::{BatchFault, BatchRobot, LANES};

/// Batches smaller than this stay on the calling thread: below it, starting a thread
/// costs more than it saves.
pub const PARALLEL_THRESHOLD: usize = 32_768;

/// The instruction set a batch runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// The compilation target's baseline (SSE2 on x86_64).
    Portable,
    /// AVX2 with fused multiply-add.
    Avx2Fma,
    /// AVX-512 (F, with AVX2 and FMA).
    Avx512,
}

impl Isa {
    /// The widest instruction set this CPU supports.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Isa::Avx2Fma;
            }
        }
        Isa::Portable
    }

    /// Whether this CPU can run `self`.
    pub fn supported(self) -> bool {
        match self {
            Isa::Portable => true,
            Isa::Avx2Fma => matches!(Isa::detect(), Isa::Avx2Fma | Isa::Avx512),
            Isa::Avx512 => Isa::detect() == Isa::Avx512,
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use super::*;
    use kernel::Fused;

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn tips_avx2(r: &BatchRobot, c: &[f64], t: &mut [f64]) -> Result<(), (usize, BatchFault)> {
        kernel::tip_positions::<Fused>(r, c, t)
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) fn tips_avx512(r: &BatchRobot, c: &[f64], t: &mut [f64]) -> Result<(), (usize, BatchFault)> {
        kernel::tip_positions::<Fused>(r, c, t)
    }

    pub(super) fn dispatch(
        isa: Isa,
        r: &BatchRobot,
        c: &[f64],
        t: &mut [f64],
    ) -> Result<(), (usize, BatchFault)> {
        match isa {
            // SAFETY: `Isa::supported` checked the CPU features these functions enable.
            Isa::Avx512 if isa.supported() => unsafe { tips_avx512(r, c, t) },
            Isa::Avx2Fma if isa.supported() => unsafe { tips_avx2(r, c, t) },
            _ => kernel::tip_positions::<Unfused>(r, c, t),
        }
    }
}

fn run_one(isa: Isa, r: &BatchRobot, c: &[f64], t: &mut [f64]) -> Result<(), (usize, BatchFault)> {
    #[cfg(target_arch = "x86_64")]
    {
        x86::dispatch(isa, r, c, t)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = isa;
        kernel::tip_positions::<Unfused>(r, c, t)
    }
}

/// The thread count from the `CABLE_NUM_THREADS` environment variable, if set to a
/// positive integer (like `OMP_NUM_THREADS` for numerical libraries).
pub fn env_threads() -> Option<usize> {
    std::env::var("CABLE_NUM_THREADS")
        .ok()?
        .trim()
        .parse()
        .ok()
        .filter(|&t| t > 0)
}

/// Tip positions (m) of `counts.len() / (3 S)` configurations, `counts` row-major with
/// `3 S` counts per row (sections base to tip), written row-major to `tips` (n x 3).
///
/// `threads = None` takes `CABLE_NUM_THREADS` when set, else uses every available core
/// for batches of at least [`PARALLEL_THRESHOLD`] rows and one thread below. On failure, returns the first
/// faulty row (0-based) and why; all other rows are still written.
pub fn tip_positions(
    robot: &BatchRobot,
    counts: &[f64],
    tips: &mut [f64],
    isa: Isa,
    threads: Option<usize>,
) -> Result<(), (usize, BatchFault)> {
    let stride = 3 * robot.len();
    if counts.len() % stride != 0 || tips.len() != counts.len() / stride * 3 {
        return Err((0, BatchFault::Shape));
    }
    let n = counts.len() / stride;
    let workers = match threads.or_else(env_threads) {
        Some(t) => t.max(1),
        None if n >= PARALLEL_THRESHOLD => std::thread::available_parallelism().map(|p| p.get()).unwrap_or(1),
        None => 1,
    }
    .min(n.div_ceil(LANES).max(1));
    if workers <= 1 {
        return run_one(isa, robot, counts, tips);
    }
    // whole blocks of LANES rows per worker
    let rows_per = n.div_ceil(workers).div_ceil(LANES) * LANES;
    let results: Vec<Result<(), (usize, BatchFault)>> = std::thread::scope(|s| {
        let handles: Vec<_> = counts
            .chunks(rows_per * stride)
            .zip(tips.chunks_mut(rows_per * 3))
            .enumerate()
            .map(|(w, (c, t))| {
                s.spawn(move || run_one(isa, robot, c, t).map_err(|(row, f)| (row + w * rows_per, f)))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or(Err((0, BatchFault::Shape))))
            .collect()
    });
    results.into_iter().find(|r| r.is_err()).unwrap_or(Ok(()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> cable_core::Robot<f64> {
        cable_io::thesis::three_section_robot()
            .unwrap()
            .to_robot("three")
            .unwrap()
    }

    fn counts(n: usize) -> Vec<f64> {
        let r = robot();
        let mut state = 5u64;
        let mut out = Vec::with_capacity(n * 9);
        for _ in 0..n {
            for sec in r.sections() {
                let cable_core::CountModel::Poly27(p) = sec.model else {
                    unreachable!()
                };
                // two active channels at most: inside the data's coverage
                let zero = (state >> 40) as usize % 3;
                for (ch, range) in p.domain.range.iter().enumerate() {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                    out.push(if ch == zero { 0.0 } else { (range[1] * u).round() });
                }
            }
        }
        out
    }

    #[test]
    fn every_isa_and_thread_count_agrees_with_the_scalar_path() {
        let r = robot();
        let b = BatchRobot::new(&r).unwrap();
        let n = 40_001;
        let c = counts(n);
        let mut want = vec![0.0; n * 3];
        for i in 0..n {
            match r.tip(&c[i * 9..i * 9 + 9]) {
                Ok(t) => want[i * 3..i * 3 + 3].copy_from_slice(t.as_slice()),
                Err(e) => panic!("row {i}: {e}"),
            }
        }
        for isa in [Isa::Portable, Isa::Avx2Fma, Isa::Avx512] {
            if !isa.supported() {
                continue;
            }
            for threads in [Some(1), Some(2), Some(3), None] {
                let mut got = vec![0.0; n * 3];
                tip_positions(&b, &c, &mut got, isa, threads).unwrap();
                let worst = got
                    .iter()
                    .zip(&want)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(worst < 1e-12, "{isa:?} {threads:?}: {worst}");
            }
        }
    }

    #[test]
    fn faults_name_the_global_row() {
        let r = robot();
        let b = BatchRobot::new(&r).unwrap();
        let n = 50_000;
        let mut c = counts(n);
        c[45_678 * 9 + 2] = f64::INFINITY;
        let mut got = vec![0.0; n * 3];
        assert_eq!(
            tip_positions(&b, &c, &mut got, Isa::detect(), Some(2)),
            Err((45_678, BatchFault::NonFiniteCount))
        );
        assert_eq!(
            tip_positions(&b, &c[..10], &mut got[..3], Isa::detect(), None),
            Err((0, BatchFault::Shape))
        );
    }
}
