//! The one thread policy of every batch: how many threads a batch uses, and how its rows
//! are split across them.
//!
//! A batch uses the number of threads its caller asks for; without one, the number in
//! the `CABLE_NUM_THREADS` environment variable (like `OMP_NUM_THREADS` for numerical
//! libraries), capped at the cores available to the process; without that, every
//! available core once the batch is large enough for threads to pay ([`Work`]), one
//! thread below. A set but invalid `CABLE_NUM_THREADS` is an error
//! ([`BatchError::ThreadCount`]), not silently ignored. Rows are split into contiguous
//! blocks in row order, the calling thread takes the first, and a panic in a worker is
//! resumed on the calling thread (never turned into an error).

use std::sync::OnceLock;

use crate::cancel::Watch;
use crate::error::{BatchError, Result};

/// The environment variable that sets the default number of threads.
pub const THREADS_VAR: &str = "CABLE_NUM_THREADS";

/// Batches of the SIMD kernel smaller than this stay on the calling thread: below it,
/// starting a thread costs more than it saves. Spawning and joining one scoped thread
/// costs about 45 us on the 2-core development VM, where one thread runs about 50 M
/// tips/s: two threads break even near 5000 rows and give about 1.5x at 16384
/// (`examples/scaling.rs`).
pub const PARALLEL_THRESHOLD: usize = 16_384;

/// How a kind of batch splits: from how many rows it uses every core by default, and
/// the fewest rows (and the granule) each thread gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Work {
    /// Rows from which the default is every available core (below: one thread).
    pub parallel_from: usize,
    /// Each thread's block is a multiple of this many rows, and no thread gets fewer.
    pub granule: usize,
}

impl Work {
    /// The SIMD kernel: a few hundred nanoseconds per row, blocks of
    /// [`crate::LANES`] rows.
    pub const KERNEL: Work = Work {
        parallel_from: PARALLEL_THRESHOLD,
        granule: crate::kernel::LANES,
    };
    /// Per-row solvers (inverse kinematics: tens of microseconds per row): threads pay
    /// from a few rows each.
    pub const SOLVER: Work = Work {
        parallel_from: 2,
        granule: 4,
    };
}

/// The cores available to this process, asked once: on Linux the answer reads the
/// cgroup quota files, which costs about as much as a batch of a few hundred rows.
pub fn available_cores() -> usize {
    static CORES: OnceLock<usize> = OnceLock::new();
    *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |p| p.get()))
}

/// The thread count `CABLE_NUM_THREADS` asks for, capped at [`available_cores`]: `None`
/// when unset (or empty), an error when set to anything but a positive integer.
pub fn env_threads() -> Result<Option<usize>> {
    match std::env::var(THREADS_VAR) {
        Err(std::env::VarError::NotPresent) => Ok(None),
        Err(std::env::VarError::NotUnicode(v)) => Err(BatchError::ThreadCount {
            value: v.to_string_lossy().into_owned(),
        }),
        Ok(v) => parse_threads(&v),
    }
}

fn parse_threads(v: &str) -> Result<Option<usize>> {
    if v.trim().is_empty() {
        return Ok(None);
    }
    match v.trim().parse::<usize>() {
        Ok(t) if t > 0 => Ok(Some(t.min(available_cores()))),
        _ => Err(BatchError::ThreadCount { value: v.to_owned() }),
    }
}

/// The number of threads a batch of `rows` rows of kind `work` uses: `requested` when
/// given (0 counts as not given), else [`env_threads`], else every available core from
/// `work.parallel_from` rows up and one below; never more than one per
/// `work.granule` rows.
pub fn workers(rows: usize, requested: Option<usize>, work: Work) -> Result<usize> {
    let t = match requested.filter(|&t| t > 0) {
        Some(t) => t,
        None => match env_threads()? {
            Some(t) => t,
            None if rows >= work.parallel_from => available_cores(),
            None => 1,
        },
    };
    Ok(t.min(rows.div_ceil(work.granule)).max(1))
}

/// The rows per block when `rows` rows are split over `workers` threads in whole
/// granules.
pub(crate) fn block_rows(rows: usize, workers: usize, granule: usize) -> usize {
    rows.div_ceil(workers.max(1)).div_ceil(granule).max(1) * granule
}

/// Runs `job` on every part, the first on the calling thread and each other on a
/// scoped thread of its own, and returns the first error in part order (the parts are
/// blocks in row order, so that is the first failing row). A panic in any part is
/// resumed here once every thread has finished. Every worker runs in the cancel scope
/// of the calling thread ([`crate::cancel`]).
pub(crate) fn run_parts<P: Send>(
    parts: impl IntoIterator<Item = P>,
    job: impl Fn(P) -> Result<()> + Sync,
) -> Result<()> {
    let mut parts = parts.into_iter();
    let Some(first) = parts.next() else {
        return Ok(());
    };
    let job = &job;
    let watch = Watch::current();
    std::thread::scope(|s| {
        let handles: Vec<_> = parts
            .map(|p| {
                let w = watch.clone();
                s.spawn(move || w.enter(|| job(p)))
            })
            .collect();
        let mut result = job(first);
        for h in handles {
            let r = h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic));
            if result.is_ok() {
                result = r;
            }
        }
        result
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_variable_is_parsed_capped_and_refused_when_invalid() {
        assert_eq!(parse_threads(""), Ok(None));
        assert_eq!(parse_threads(" 1 "), Ok(Some(1)));
        assert_eq!(parse_threads("100000"), Ok(Some(available_cores())));
        for bad in ["0", "-2", "two", "1.5"] {
            let e = parse_threads(bad).unwrap_err();
            assert_eq!(e, BatchError::ThreadCount { value: bad.into() });
            assert!(e.to_string().contains(THREADS_VAR), "{e}");
        }
    }

    #[test]
    fn requested_threads_are_bounded_by_the_rows() {
        assert_eq!(workers(10, Some(3), Work::KERNEL), Ok(2));
        assert_eq!(workers(100, Some(3), Work::KERNEL), Ok(3));
        assert_eq!(workers(0, Some(3), Work::KERNEL), Ok(1));
        assert_eq!(workers(9, Some(8), Work::SOLVER), Ok(3));
        assert_eq!(block_rows(100, 3, 8), 40);
        assert_eq!(block_rows(5, 2, 4), 4);
    }

    #[test]
    fn a_panicking_worker_panics_the_caller() {
        let r = std::panic::catch_unwind(|| {
            run_parts(0..3, |p| if p == 2 { panic!("worker {p}") } else { Ok(()) })
        });
        let panic = r.unwrap_err();
        assert_eq!(
            panic.downcast_ref::<String>().map(String::as_str),
            Some("worker 2")
        );
    }

    #[test]
    fn the_first_part_with_an_error_wins() {
        let r = run_parts(0..4, |p| {
            if p >= 1 {
                Err(BatchError::row(0, cable_core::Error::NonPositiveArcLength).shifted(10 * p))
            } else {
                Ok(())
            }
        });
        assert_eq!(
            r,
            Err(BatchError::row(10, cable_core::Error::NonPositiveArcLength))
        );
    }
}
