//! Ctrl-C during long calls: the work runs with the GIL released on a scoped thread,
//! while the calling thread wakes every [`POLL`] to re-acquire the GIL briefly and run
//! Python's signal handlers (`Python::check_signals`). When a handler raises (SIGINT:
//! `KeyboardInterrupt`), the work is cancelled through one flag that both the batch
//! layer ([`cable_batch::cancel`]) and the fitting code
//! ([`cable_calib::selection::progress`]) poll between chunks of rows, folds and
//! optimiser iterations; the call waits for it to stop (well under [`POLL`] after the
//! signal for the batches) and raises the exception, returning nothing of the partial
//! result.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use cable_calib::selection::progress::{watching, Progress};
use pyo3::prelude::*;

/// How often the calling thread checks for signals while the work runs.
pub(crate) const POLL: Duration = Duration::from_millis(50);

/// Batches of the SIMD kernel (tens of nanoseconds per row) from this many rows are
/// long enough to watch for signals.
pub(crate) const KERNEL_ROWS: usize = 1 << 18;
/// Per-row batches (shapes, backbones, Jacobians, strict or covariance tips: microseconds
/// per row) from this many rows.
pub(crate) const PER_ROW_ROWS: usize = 1 << 14;
/// Inverse kinematics (hundreds of microseconds per row) from this many rows.
pub(crate) const SOLVER_ROWS: usize = 16;

/// The fitting code's view of the flag.
struct Flag(Arc<AtomicBool>);

impl Progress for Flag {
    fn cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// Runs `work` with the GIL released, interruptible by Ctrl-C (and any other signal
/// whose Python handler raises) when `long`, else simply with the GIL released (a
/// thread costs tens of microseconds, more than a small batch).
pub(crate) fn detach_interruptible<T: Send>(
    py: Python<'_>,
    long: bool,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    if !long {
        return Ok(py.detach(work));
    }
    let flag = Arc::new(AtomicBool::new(false));
    let progress: Arc<dyn Progress> = Arc::new(Flag(Arc::clone(&flag)));
    let caller = std::thread::current();
    std::thread::scope(|s| {
        let worker = {
            let flag = Arc::clone(&flag);
            s.spawn(move || {
                let out = cable_batch::cancel::cancellable(&flag, || watching(progress, work));
                caller.unpark();
                out
            })
        };
        loop {
            // the worker unparks this thread when it ends (a token that outlives an
            // unpark before the park)
            py.detach(|| std::thread::park_timeout(POLL));
            if worker.is_finished() {
                break;
            }
            if let Err(e) = py.check_signals() {
                flag.store(true, Ordering::Relaxed);
                // the work stops at its next check; its partial result is dropped
                let _ = py.detach(|| worker.join());
                return Err(e);
            }
        }
        worker.join().map_err(|panic| std::panic::resume_unwind(panic))
    })
}
