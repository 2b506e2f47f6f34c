//! Cancelling a batch from another thread: a flag that the front end sets (the Python
//! binding's signal watcher on Ctrl-C, a CLI's Ctrl-C handler) and that every batch
//! started inside [`cancellable`] checks between chunks of rows, on the calling thread
//! and on every worker thread it starts. A cancelled batch stops within one chunk
//! (about a millisecond of work, [`CHECK_ROWS`]) with [`BatchError::Cancelled`]; its
//! outputs are then incomplete and must be dropped.
//!
//! The flag is set for a scope rather than passed to every function so that each batch
//! of this crate (and each added later) is cancellable with its signature unchanged;
//! outside a scope the checks cost one thread-local read per chunk.

use std::cell::RefCell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::error::{BatchError, Result};

/// Rows between two checks of the flag on the per-row paths (about a microsecond per
/// row: a check per millisecond or so); the SIMD kernel checks every
/// [`CHECK_KERNEL_ROWS`] rows.
pub const CHECK_ROWS: usize = 256;

/// Rows between two checks of the flag in the SIMD kernel (tens of nanoseconds per row).
pub const CHECK_KERNEL_ROWS: usize = 16_384;

thread_local! {
    static FLAG: RefCell<Option<Arc<AtomicBool>>> = const { RefCell::new(None) };
}

/// Runs `f` with `flag` as the cancel flag of every batch it runs on this thread (and
/// on the worker threads those batches start): once `flag` is set, they return
/// [`BatchError::Cancelled`] at their next check. Scopes nest; the outer flag is back
/// when `f` returns or unwinds.
pub fn cancellable<T>(flag: &Arc<AtomicBool>, f: impl FnOnce() -> T) -> T {
    Watch(Some(Arc::clone(flag))).enter(f)
}

/// Whether the flag of the current scope is set (false outside any scope).
pub fn is_cancelled() -> bool {
    Watch::current().cancelled()
}

/// The flag of the scope a batch runs in, captured once per batch.
#[derive(Debug, Clone, Default)]
pub(crate) struct Watch(Option<Arc<AtomicBool>>);

impl Watch {
    /// The flag of the current scope, if any.
    pub(crate) fn current() -> Self {
        Watch(FLAG.with(|f| f.borrow().clone()))
    }

    fn cancelled(&self) -> bool {
        self.0.as_ref().is_some_and(|f| f.load(Ordering::Relaxed))
    }

    /// `Err(Cancelled)` once the flag is set.
    pub(crate) fn check(&self) -> Result<()> {
        if self.cancelled() {
            Err(BatchError::Cancelled)
        } else {
            Ok(())
        }
    }

    /// [`Watch::check`] at row 0 and every [`CHECK_ROWS`] rows after.
    #[inline]
    pub(crate) fn check_row(&self, row: usize) -> Result<()> {
        if row.is_multiple_of(CHECK_ROWS) {
            self.check()
        } else {
            Ok(())
        }
    }

    /// Runs `f` with this flag as the current scope's (on a worker thread: the scope
    /// of the batch that started it).
    pub(crate) fn enter<T>(self, f: impl FnOnce() -> T) -> T {
        struct Restore(Option<Arc<AtomicBool>>);
        impl Drop for Restore {
            fn drop(&mut self) {
                let outer = self.0.take();
                FLAG.with(|f| *f.borrow_mut() = outer);
            }
        }
        let outer = FLAG.with(|f| std::mem::replace(&mut *f.borrow_mut(), self.0));
        let _restore = Restore(outer);
        f()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scopes_nest_and_restore() {
        let outer = Arc::new(AtomicBool::new(false));
        let inner = Arc::new(AtomicBool::new(true));
        assert!(!is_cancelled());
        cancellable(&outer, || {
            assert!(!is_cancelled());
            cancellable(&inner, || assert!(is_cancelled()));
            assert!(!is_cancelled());
            let r = std::panic::catch_unwind(|| cancellable(&inner, || panic!("unwinds")));
            assert!(r.is_err());
            assert!(!is_cancelled());
            outer.store(true, Ordering::Relaxed);
            assert_eq!(Watch::current().check(), Err(BatchError::Cancelled));
        });
        assert!(!is_cancelled());
        assert_eq!(Watch::current().check(), Ok(()));
    }
}
