//! What a long fit is doing, and whether to stop it: the library reports its position
//! (family i of n, the stage, fold j of k) to a [`Progress`] that the front end
//! implements (`cable-cli fit` prints it on stderr; the Python binding only answers
//! [`Progress::cancelled`] from its signal watcher), and polls
//! [`Progress::cancelled`] between folds and between iterations of the kernel
//! hyperparameter search. A cancelled selection returns [`crate::Error::Cancelled`]
//! within one fold or one optimiser iteration, and nothing of what it had done.
//!
//! The [`Progress`] is set for a scope ([`watching`]) rather than passed through every
//! fitting function (`Learner::fit`, `cross_validate`, `evaluate`): outside a scope the
//! reports go nowhere and nothing is ever cancelled. Fitting runs on the thread that
//! started it.

use std::cell::RefCell;
use std::sync::Arc;

/// Receives the position of a long fit and says whether to stop.
pub trait Progress: Send + Sync {
    /// The work has moved on to `at`.
    fn step(&self, at: &Position) {
        let _ = at;
    }

    /// Whether to stop: polled between folds and optimiser iterations.
    fn cancelled(&self) -> bool {
        false
    }
}

/// What a fit is doing within [`Position`]'s family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Stage {
    /// The fit on all rows.
    #[default]
    FitAll,
    /// Leave-one-out cross-validation.
    LeaveOneOut,
    /// Repeat `repeat` (1-based) of `repeats` of k-fold cross-validation.
    KFold {
        /// 1-based.
        repeat: usize,
        /// How many repeats.
        repeats: usize,
    },
}

/// Where a selection is: which family, which stage, which fold.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Position {
    /// The family's name.
    pub family: String,
    /// 1-based index of the family among the candidates.
    pub family_index: usize,
    /// How many candidates.
    pub families: usize,
    /// The stage.
    pub stage: Stage,
    /// 1-based fold within the stage (0 for the fit on all rows).
    pub fold: usize,
    /// Folds in the stage (0 for the fit on all rows).
    pub folds: usize,
}

impl std::fmt::Display for Position {
    /// `kernel family 8/9, 5-fold repeat 2/5, fold 3/5`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} family {}/{}",
            self.family, self.family_index, self.families
        )?;
        match self.stage {
            Stage::FitAll => write!(f, ", fit on all rows"),
            Stage::LeaveOneOut => write!(f, ", leave-one-out fold {}/{}", self.fold, self.folds),
            Stage::KFold { repeat, repeats } => write!(
                f,
                ", {}-fold repeat {repeat}/{repeats}, fold {}/{}",
                self.folds, self.fold, self.folds
            ),
        }
    }
}

struct Scope {
    progress: Arc<dyn Progress>,
    at: Position,
}

thread_local! {
    static SCOPE: RefCell<Option<Scope>> = const { RefCell::new(None) };
}

/// Runs `f` with `progress` told where the fits it runs on this thread are, and asked
/// whether to stop. Scopes nest; the outer one is back when `f` returns or unwinds.
pub fn watching<T>(progress: Arc<dyn Progress>, f: impl FnOnce() -> T) -> T {
    struct Restore(Option<Scope>);
    impl Drop for Restore {
        fn drop(&mut self) {
            let outer = self.0.take();
            SCOPE.with(|s| *s.borrow_mut() = outer);
        }
    }
    let scope = Scope {
        progress,
        at: Position::default(),
    };
    let outer = SCOPE.with(|s| s.borrow_mut().replace(scope));
    let _restore = Restore(outer);
    f()
}

/// Whether the current scope's [`Progress`] asks to stop (false outside a scope).
pub fn cancelled() -> bool {
    SCOPE.with(|s| s.borrow().as_ref().is_some_and(|s| s.progress.cancelled()))
}

/// Updates the current position with `update` and reports it.
fn moved(update: impl FnOnce(&mut Position)) {
    let report = SCOPE.with(|s| {
        let mut s = s.borrow_mut();
        let scope = s.as_mut()?;
        update(&mut scope.at);
        Some((Arc::clone(&scope.progress), scope.at.clone()))
    });
    // reported outside the borrow, so a `Progress` may itself run a watched fit
    if let Some((p, at)) = report {
        p.step(&at);
    }
}

/// Family `index` (1-based) of `count`, starting with its fit on all rows.
pub(crate) fn family(name: &str, index: usize, count: usize) {
    moved(|at| {
        *at = Position {
            family: name.to_string(),
            family_index: index,
            families: count,
            ..Position::default()
        }
    });
}

/// The stage of the current family (reported with its first fold).
pub(crate) fn stage(stage: Stage) {
    SCOPE.with(|s| {
        if let Some(scope) = s.borrow_mut().as_mut() {
            scope.at.stage = stage;
            scope.at.fold = 0;
            scope.at.folds = 0;
        }
    });
}

/// Fold `index` (1-based) of `count` of the current stage.
pub(crate) fn fold(index: usize, count: usize) {
    moved(|at| {
        at.fold = index;
        at.folds = count;
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Mutex;

    #[derive(Default)]
    struct Log(Mutex<Vec<String>>, AtomicBool);
    impl Progress for Log {
        fn step(&self, at: &Position) {
            self.0.lock().unwrap().push(at.to_string());
        }
        fn cancelled(&self) -> bool {
            self.1.load(Ordering::Relaxed)
        }
    }

    #[test]
    fn positions_are_reported_in_scope_only() {
        family("poly1", 1, 2); // no scope: nowhere
        assert!(!cancelled());
        let log = Arc::new(Log::default());
        watching(log.clone(), || {
            family("kernel", 2, 2);
            stage(Stage::KFold {
                repeat: 2,
                repeats: 5,
            });
            fold(3, 5);
            stage(Stage::LeaveOneOut);
            fold(7, 124);
            assert!(!cancelled());
            log.1.store(true, Ordering::Relaxed);
            assert!(cancelled());
        });
        assert!(!cancelled());
        assert_eq!(
            *log.0.lock().unwrap(),
            [
                "kernel family 2/2, fit on all rows",
                "kernel family 2/2, 5-fold repeat 2/5, fold 3/5",
                "kernel family 2/2, leave-one-out fold 7/124",
            ]
        );
    }
}
