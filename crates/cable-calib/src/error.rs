//! Errors of fitting: each names the data being fitted; a problem with a file is the
//! file's own error ([`cable_io::Error`]).

use cable_core::FitError;

/// Why a fit, a selection or the reproduction could not be done.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A data or calibration file could not be read, or is invalid.
    #[error(transparent)]
    File(#[from] cable_io::Error),
    /// Model selection could not proceed on the data (too few rows, no family could be
    /// fitted).
    #[error("{context}: {message}")]
    Selection {
        /// The data being fitted.
        context: String,
        /// What is wrong.
        message: String,
    },
    /// The work was stopped through its [`crate::selection::progress::Progress`].
    #[error("cancelled")]
    Cancelled,
    /// A robot could not be calibrated from its tip samples (they do not match the
    /// robot, are too few, or the fit failed).
    #[error("{context}: {message}")]
    RobotFit {
        /// The samples (file, line).
        context: String,
        /// What is wrong.
        message: String,
    },
    /// A fit failed.
    #[error("{context}: {source}")]
    Fit {
        /// What was being fitted.
        context: String,
        /// The fit error.
        #[source]
        source: FitError,
    },
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
