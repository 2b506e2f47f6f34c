//! The one error type of every batch: which row (and section) failed and why.

use core::fmt;

use cable_core::{Coverage, Error, FitError};

use crate::threads::THREADS_VAR;

/// Why a batch failed.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum BatchError {
    /// The model rejected row `row` (0-based); `section` (0 = base) for robot batches.
    Row {
        /// Row index.
        row: usize,
        /// Section index, for robot batches.
        section: Option<usize>,
        /// What the model said.
        error: Error,
    },
    /// An argument that applies to the whole batch (section geometry, points per section)
    /// is invalid.
    Argument(Error),
    /// Strict mode: the counts of a row lie outside the data a section's model was
    /// fitted on.
    Coverage {
        /// Row index.
        row: usize,
        /// Section index.
        section: usize,
        /// Where the counts lie.
        coverage: Coverage,
        /// The section's three counts.
        counts: [f64; 3],
        /// The fitted range of the offending channel (for `OutsideRange`).
        range: [f64; 2],
    },
    /// A fit failed.
    Fit(FitError),
    /// Target `row` (0-based) of an inverse-kinematics batch is NaN or infinite.
    NonFiniteTarget {
        /// Row index.
        row: usize,
    },
    /// `CABLE_NUM_THREADS` is set to something other than a positive integer.
    ThreadCount {
        /// The variable's value.
        value: String,
    },
    /// The batch was cancelled through its scope's flag ([`crate::cancel`]); its
    /// outputs are incomplete.
    Cancelled,
    /// Slices of inconsistent lengths (a bug in the caller, not in the data).
    Length {
        /// Which slice.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        found: usize,
    },
}

impl fmt::Display for BatchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BatchError::Row {
                row,
                section: None,
                error,
            } => write!(f, "row {row}: {error}"),
            BatchError::Row {
                row,
                section: Some(s),
                error,
            } => write!(f, "row {row}, section {s}: {error}"),
            BatchError::Argument(e) => write!(f, "{e}"),
            BatchError::Coverage {
                row,
                section,
                coverage,
                counts,
                range,
            } => match coverage {
                Coverage::OutsideRange { channel } => write!(
                    f,
                    "row {row}, section {section}: count sigma{} = {} is outside the range the model was fitted on [{}, {}]",
                    channel + 1,
                    counts[*channel as usize],
                    range[0],
                    range[1]
                ),
                Coverage::UnseenPattern => write!(
                    f,
                    "row {row}, section {section}: counts ({}, {}, {}) pull a combination of tendons the model never saw in its fit data",
                    counts[0], counts[1], counts[2]
                ),
                Coverage::BeyondData => write!(
                    f,
                    "row {row}, section {section}: counts ({}, {}, {}) lie farther from the model's fit data than any fitted row",
                    counts[0], counts[1], counts[2]
                ),
                Coverage::Covered => write!(f, "row {row}, section {section}: covered"),
            },
            BatchError::Fit(e) => write!(f, "{e}"),
            BatchError::NonFiniteTarget { row } => {
                write!(f, "row {row}: target tip position (m) is not finite")
            }
            BatchError::ThreadCount { value } => write!(
                f,
                "{THREADS_VAR} = {value:?} is not a positive integer (the number of threads a batch may use)"
            ),
            BatchError::Cancelled => write!(f, "cancelled"),
            BatchError::Length {
                what,
                expected,
                found,
            } => write!(f, "{what}: expected {expected} values, found {found}"),
        }
    }
}

impl std::error::Error for BatchError {}

/// The result of a batch.
pub type Result<T> = core::result::Result<T, BatchError>;

impl BatchError {
    /// Row `row` failed with the model's `error`, section not known.
    pub(crate) fn row(row: usize, error: Error) -> Self {
        BatchError::Row {
            row,
            section: None,
            error,
        }
    }

    /// The same error with its row numbered `first_row` further on (a block of a
    /// batch split across threads reports its rows from 0).
    pub(crate) fn shifted(mut self, first_row: usize) -> Self {
        match &mut self {
            BatchError::Row { row, .. }
            | BatchError::Coverage { row, .. }
            | BatchError::NonFiniteTarget { row } => *row += first_row,
            _ => {}
        }
        self
    }
}

pub(crate) fn check_len(what: &'static str, slice_len: usize, expected: usize) -> Result<()> {
    if slice_len == expected {
        Ok(())
    } else {
        Err(BatchError::Length {
            what,
            expected,
            found: slice_len,
        })
    }
}
