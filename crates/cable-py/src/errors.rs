//! The one place where Rust errors become the Python exceptions of `cable.errors` (one
//! hierarchy rooted at `cable.CableError`).

use cable_batch::BatchError;
use cable_core::{Error, FitError as CoreFitError};
use pyo3::exceptions::{PyFileNotFoundError, PyKeyboardInterrupt, PyOSError, PyPermissionError};
use pyo3::prelude::*;

// The exception classes live in Python (`cable/errors.py`) so that they can inherit
// from both `CableError` and `ValueError` / `TypeError`; they are imported on first use.
pyo3::import_exception!(cable.errors, CableError);
pyo3::import_exception!(cable.errors, ShapeError);
pyo3::import_exception!(cable.errors, NonFiniteError);
pyo3::import_exception!(cable.errors, DomainError);
pyo3::import_exception!(cable.errors, GeometryError);
pyo3::import_exception!(cable.errors, CoverageError);
pyo3::import_exception!(cable.errors, FitError);
pyo3::import_exception!(cable.errors, CalibrationError);
pyo3::import_exception!(cable.errors, UnknownNameError);
pyo3::import_exception!(cable.errors, ArgumentTypeError);

pub(crate) fn core_error(error: Error, message: String, row: Option<usize>, section: Option<usize>) -> PyErr {
    let args = (message, row, section);
    match error {
        Error::NonFinite(_) => NonFiniteError::new_err(args),
        Error::DegenerateTendonLayout => GeometryError::new_err(args),
        Error::CountsLength | Error::OutputLength => ShapeError::new_err(args),
        _ => DomainError::new_err(args),
    }
}

pub(crate) fn batch_error(e: BatchError) -> PyErr {
    let message = e.to_string();
    match e {
        BatchError::Row { row, section, error } => core_error(error, message, Some(row), section),
        BatchError::Argument(error) => core_error(error, message, None, None),
        BatchError::NonFiniteTarget { row } => NonFiniteError::new_err((message, Some(row), None::<usize>)),
        BatchError::Coverage { row, section, .. } => {
            CoverageError::new_err((message, Some(row), Some(section)))
        }
        BatchError::Fit(f) => match f {
            CoreFitError::NonFiniteCount { row, .. } | CoreFitError::NonFiniteTarget { row, .. } => {
                NonFiniteError::new_err((message, Some(row), None::<usize>))
            }
            CoreFitError::DegeneratePlanarData { row } if row != usize::MAX => {
                DomainError::new_err((message, Some(row), None::<usize>))
            }
            _ => FitError::new_err((message, None::<usize>, None::<usize>)),
        },
        BatchError::ThreadCount { .. } => DomainError::new_err((message, None::<usize>, None::<usize>)),
        BatchError::Length { .. } => ShapeError::new_err((message, None::<usize>, None::<usize>)),
        BatchError::Cancelled => pyo3::exceptions::PyKeyboardInterrupt::new_err(message),
        _ => CableError::new_err((message, None::<usize>, None::<usize>)),
    }
}

/// A fitting error: a file's own error as [`io_error`] maps it, else a `FitError`.
pub(crate) fn calib_error(e: cable_calib::Error) -> PyErr {
    match e {
        cable_calib::Error::File(f) => io_error(f),
        e => FitError::new_err((e.to_string(), None::<usize>, None::<usize>)),
    }
}

pub(crate) fn io_error(e: cable_io::Error) -> PyErr {
    let message = e.to_string();
    match &e {
        cable_io::Error::Io { source, .. } => match source.kind() {
            std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(message),
            std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(message),
            _ => PyOSError::new_err(message),
        },
        _ => CalibrationError::new_err((message, None::<usize>, None::<usize>)),
    }
}

pyo3::import_exception!(cable.errors, RigError);
pyo3::import_exception!(cable.errors, PortError);
pyo3::import_exception!(cable.errors, BoardSilentError);
pyo3::import_exception!(cable.errors, LimitError);
pyo3::import_exception!(cable.errors, CommandError);
pyo3::import_exception!(cable.errors, SimulatorError);

/// A driver error as the `cable.errors` class that fits, with the message `cable-cli`
/// prints.
pub(crate) fn rig_error(e: cable_serial::Error) -> PyErr {
    use cable_serial::Error as E;
    let m = e.to_string();
    match e {
        E::Open(_) | E::DeviceVanished { .. } => PortError::new_err(m),
        E::BoardSilent { .. } => BoardSilentError::new_err(m),
        E::BeyondLimits { .. } => LimitError::new_err(m),
        E::Cancelled => PyKeyboardInterrupt::new_err(m),
        E::UnknownCommand(_)
        | E::NoSuchBoard { .. }
        | E::NoBoards
        | E::TooManyBoards { .. }
        | E::TargetCount { .. }
        | E::LimitCount { .. }
        | E::CalibrationMismatch { .. }
        | E::Busy { .. } => CommandError::new_err(m),
        _ => RigError::new_err(m),
    }
}

/// A tip source's or closed loop's error: bad input (a tracker line, a source spec, a
/// registration, a value) is CommandError (a ValueError), a file io_error's class, the
/// model's DomainError, the boards' and a silent or ended tracker RigError.
pub(crate) fn track_error(e: cable_track::TrackError) -> PyErr {
    use cable_track::TrackError as E;
    match e {
        E::File(e) => io_error(e),
        E::Model(e) => DomainError::new_err((e.to_string(), None::<usize>, None::<usize>)),
        e @ (E::Line { .. } | E::Source { .. } | E::Registration { .. } | E::Input(_)) => {
            CommandError::new_err(e.to_string())
        }
        e => RigError::new_err(e.to_string()),
    }
}

pub(crate) fn sim_error(e: cable_serial::sim::SimError) -> PyErr {
    match e {
        cable_serial::sim::SimError::UnknownKind { .. } => {
            UnknownNameError::new_err((e.to_string(), None::<usize>, None::<usize>))
        }
        e => SimulatorError::new_err(e.to_string()),
    }
}
