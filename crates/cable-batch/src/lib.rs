//! # cable-batch
//!
//! Tip positions and frames of many configurations at once, as fast as the CPU allows: the
//! branch-free kernel of [`kernel`], instantiated for the instruction sets the
//! CPU has (AVX-512, AVX2 + FMA, or the portable baseline), chosen at run time so one
//! portable binary uses the widest vectors available, and split across threads for large
//! batches.

#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod kernel;
pub mod simd;

pub use kernel::{BatchFault, BatchRobot, Frames, LANES, PHI_MAX};
use simd::Simd;

/// Batches smaller than this stay on the calling thread: below it, starting a thread
/// costs more than it saves. Spawning and joining one scoped thread costs about 45 us on
/// the 2-core development VM, where one thread runs about 50 M tips/s: two threads break
/// even near 5000 rows and give about 1.5x at 16384 (`examples/scaling.rs`).
pub const PARALLEL_THRESHOLD: usize = 16_384;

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

/// What a batch computes: tip positions (3 values per row) or frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Job {
    Tips,
    Frames(Frames),
}

impl Job {
    fn width(self, sections: usize) -> usize {
        match self {
            Job::Tips => 3,
            Job::Frames(f) => f.per_row(sections),
        }
    }

    /// Runs on lane type `T` for tips and `F` for frames (tips gain from two
    /// independent streams; frames hold more values and would spill).
    #[inline(always)]
    fn run<T: Simd, F: Simd>(
        self,
        r: &BatchRobot,
        c: &[f64],
        out: &mut [f64],
    ) -> Result<(), (usize, BatchFault)> {
        match self {
            Job::Tips => kernel::tip_positions::<T>(r, c, out),
            Job::Frames(f) => kernel::poses::<F>(r, c, f, out),
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use super::*;
    use simd::Avx2;

    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2(job: Job, r: &BatchRobot, c: &[f64], t: &mut [f64]) -> Result<(), (usize, BatchFault)> {
        job.run::<simd::Pair<Avx2>, Avx2>(r, c, t)
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn avx512(job: Job, r: &BatchRobot, c: &[f64], t: &mut [f64]) -> Result<(), (usize, BatchFault)> {
        // 512-bit intrinsics need a newer Rust than the crate's minimum; AVX2 code with
        // the AVX-512 encodings LLVM picks
        job.run::<simd::Pair<Avx2>, Avx2>(r, c, t)
    }

    /// [`kernel::arc_factors`] with AVX2 and FMA, for the error-bound test.
    #[cfg(test)]
    pub(super) fn arc_factors_fused(w: f64) -> (f64, f64, f64) {
        #[target_feature(enable = "avx2,fma")]
        unsafe fn inner(w: f64) -> [f64; 12] {
            let (p, v, c) = kernel::arc_factors(Avx2::splat(w));
            let mut o = [0.0; 12];
            p.scatter(&mut o, 3);
            v.scatter(&mut o[1..], 3);
            c.scatter(&mut o[2..], 3);
            o
        }
        assert!(Isa::Avx2Fma.supported());
        // SAFETY: checked just above
        let o = unsafe { inner(w) };
        (o[0], o[1], o[2])
    }

    pub(super) fn dispatch(
        isa: Isa,
        job: Job,
        r: &BatchRobot,
        c: &[f64],
        t: &mut [f64],
    ) -> Result<(), (usize, BatchFault)> {
        match isa {
            // SAFETY: `Isa::supported` checked the CPU features these functions enable.
            Isa::Avx512 if isa.supported() => unsafe { avx512(job, r, c, t) },
            Isa::Avx2Fma if isa.supported() => unsafe { avx2(job, r, c, t) },
            _ => job.run::<simd::Pair<simd::Sse2>, simd::Sse2>(r, c, t),
        }
    }
}

fn run_one(isa: Isa, job: Job, r: &BatchRobot, c: &[f64], t: &mut [f64]) -> Result<(), (usize, BatchFault)> {
    #[cfg(target_arch = "x86_64")]
    {
        x86::dispatch(isa, job, r, c, t)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = isa;
        job.run::<f64, f64>(r, c, t)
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

/// The cores available to this process, asked once: on Linux the answer reads the
/// cgroup quota files, which costs about as much as a batch of a few hundred rows.
fn cores() -> usize {
    static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *CORES.get_or_init(|| std::thread::available_parallelism().map(|p| p.get()).unwrap_or(1))
}

/// The number of threads a batch of `n` rows uses: `threads`, else `CABLE_NUM_THREADS`,
/// else every available core from [`PARALLEL_THRESHOLD`] rows up and one below; never
/// more than one per block of [`LANES`] rows.
pub fn workers(n: usize, threads: Option<usize>) -> usize {
    match threads.or_else(env_threads) {
        Some(t) => t.max(1),
        None if n >= PARALLEL_THRESHOLD => cores(),
        None => 1,
    }
    .min(n.div_ceil(LANES).max(1))
}

fn split(
    robot: &BatchRobot,
    job: Job,
    counts: &[f64],
    out: &mut [f64],
    isa: Isa,
    threads: Option<usize>,
) -> Result<(), (usize, BatchFault)> {
    let stride = 3 * robot.len();
    let width = job.width(robot.len());
    if counts.len() % stride != 0 || out.len() != counts.len() / stride * width {
        return Err((0, BatchFault::Shape));
    }
    let n = counts.len() / stride;
    let workers = workers(n, threads);
    if workers <= 1 {
        return run_one(isa, job, robot, counts, out);
    }
    // whole blocks of LANES rows per worker; the calling thread takes the first share
    // and spawns one thread for each of the others
    let rows_per = n.div_ceil(workers).div_ceil(LANES) * LANES;
    let mut parts = counts
        .chunks(rows_per * stride)
        .zip(out.chunks_mut(rows_per * width))
        .enumerate()
        .map(|(w, (c, t))| {
            move || run_one(isa, job, robot, c, t).map_err(|(row, f)| (row + w * rows_per, f))
        });
    let Some(mut first) = parts.next() else {
        return Ok(());
    };
    let results: Vec<Result<(), (usize, BatchFault)>> = std::thread::scope(|s| {
        let handles: Vec<_> = parts.map(|part| s.spawn(part)).collect();
        let mut results = vec![first()];
        results.extend(
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or(Err((0, BatchFault::Shape)))),
        );
        results
    });
    results.into_iter().find(|r| r.is_err()).unwrap_or(Ok(()))
}

/// Tip positions (m) of `counts.len() / (3 S)` configurations, `counts` row-major with
/// `3 S` counts per row (sections base to tip), written row-major to `tips` (n x 3).
///
/// `threads = None` takes `CABLE_NUM_THREADS` when set, else uses every available core
/// for batches of at least [`PARALLEL_THRESHOLD`] rows and one thread below. On failure,
/// returns the first faulty row (0-based) and why; all other rows are still written.
pub fn tip_positions(
    robot: &BatchRobot,
    counts: &[f64],
    tips: &mut [f64],
    isa: Isa,
    threads: Option<usize>,
) -> Result<(), (usize, BatchFault)> {
    split(robot, Job::Tips, counts, tips, isa, threads)
}

/// Frames (row-major 4x4 homogeneous matrices) of `counts.len() / (3 S)`
/// configurations: the tip frame of eq. 5.46 ([`Frames::Tip`], n x 16) or the end frame
/// of every section in the base frame ([`Frames::Sections`], n x S x 16). Threads and
/// errors as [`tip_positions`].
pub fn poses(
    robot: &BatchRobot,
    counts: &[f64],
    frames: Frames,
    out: &mut [f64],
    isa: Isa,
    threads: Option<usize>,
) -> Result<(), (usize, BatchFault)> {
    split(robot, Job::Frames(frames), counts, out, isa, threads)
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
        let b = BatchRobot::new(&r);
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

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn fused_arc_factors_meet_the_error_bound() {
        if Isa::Avx2Fma.supported() {
            kernel::tests::check_arc_factors(x86::arc_factors_fused);
        }
    }

    #[test]
    fn faults_name_the_global_row() {
        let r = robot();
        let b = BatchRobot::new(&r);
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
