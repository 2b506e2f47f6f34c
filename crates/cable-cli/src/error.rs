//! The error of the commands, and its exit status.

use std::io;

/// Why an offline command failed. Every message is one line that names the file (and
/// line, column or JSON field) or the flag at fault.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A file could not be read or is invalid (CSV, calibration JSON). Exit status 2.
    #[error(transparent)]
    File(#[from] cable_io::Error),
    /// A fit could not be done on the data (or its file is invalid). Exit status 2.
    #[error(transparent)]
    Calib(#[from] cable_calib::Error),
    /// A flag value or an input row is invalid. Exit status 2.
    #[error("{0}")]
    Input(String),
    /// The robot refused or failed (driver error): exit status 2 when the input was at
    /// fault (unknown command bytes, a target beyond the limits, no such board, a
    /// calibration that does not match the boards), else 1 (a port missing or busy, a
    /// device that vanished or fell silent).
    #[error(transparent)]
    Robot(#[from] cable_serial::Error),
    /// The boards' open failed in a way a flag can help with: the driver's error and the
    /// flag. Exit status 1.
    #[error("{source} ({hint})")]
    Open {
        /// The driver's error.
        #[source]
        source: cable_serial::Error,
        /// What to change, naming the flag.
        hint: &'static str,
    },
    /// The simulated boards could not start. Exit status 1; 2 for an unknown kind or an
    /// emulated firmware that is not built.
    #[error(transparent)]
    Sim(#[from] cable_serial::sim::SimError),
    /// A tip source, registration or closed loop failed: exit status 2 for bad input (a
    /// bad line, source spec, registration or value), else 1 (a silent tracker, an ended
    /// stream, the boards).
    #[error(transparent)]
    Track(#[from] cable_track::TrackError),
    /// The command ran but did not do what was asked (goto did not reach its target).
    /// Exit status 1.
    #[error("{0}")]
    Failed(String),
    /// Ctrl-C stopped an offline command; its output file was left as it was. Exit
    /// status 130, as a shell reports SIGINT.
    #[error("interrupted: {0} was not written")]
    Interrupted(String),
    /// Writing the output failed. Exit status 1 (a closed pipe is not reported).
    #[error("{target}: {source}")]
    Output {
        /// `stdout` or the output file.
        target: String,
        /// The OS error.
        #[source]
        source: io::Error,
    },
}

/// Exit status for bad input.
pub const EXIT_BAD_INPUT: u8 = 2;
/// Exit status when the output cannot be written.
pub const EXIT_FAILURE: u8 = 1;
/// Exit status after Ctrl-C (128 + SIGINT, as shells report it).
pub const EXIT_INTERRUPTED: u8 = 130;

impl CliError {
    /// The process exit status for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::File(_) | CliError::Calib(_) | CliError::Input(_) => EXIT_BAD_INPUT,
            CliError::Robot(e) => match e {
                cable_serial::Error::UnknownCommand(_)
                | cable_serial::Error::BeyondLimits { .. }
                | cable_serial::Error::NoSuchBoard { .. }
                | cable_serial::Error::NoBoards
                | cable_serial::Error::TooManyBoards { .. }
                | cable_serial::Error::TargetCount { .. }
                | cable_serial::Error::CalibrationMismatch { .. }
                // a corrupt session state file is bad input, as a corrupt data file is
                | cable_serial::Error::Session(cable_serial::session::SessionError::Invalid { .. }) => {
                    EXIT_BAD_INPUT
                }
                _ => EXIT_FAILURE,
            },
            CliError::Sim(
                cable_serial::sim::SimError::Firmware(_) | cable_serial::sim::SimError::UnknownKind { .. },
            ) => EXIT_BAD_INPUT,
            CliError::Track(e) => match e {
                cable_track::TrackError::Line { .. }
                | cable_track::TrackError::Source { .. }
                | cable_track::TrackError::File(_)
                | cable_track::TrackError::Registration { .. }
                | cable_track::TrackError::Input(_) => EXIT_BAD_INPUT,
                _ => EXIT_FAILURE,
            },
            CliError::Sim(_) | CliError::Open { .. } | CliError::Failed(_) | CliError::Output { .. } => {
                EXIT_FAILURE
            }
            CliError::Interrupted(_) => EXIT_INTERRUPTED,
        }
    }

    /// Whether the error is a closed output pipe (`cable-cli fk ... | head`), which ends
    /// the command quietly.
    pub fn is_broken_pipe(&self) -> bool {
        matches!(self, CliError::Output { source, .. } if source.kind() == io::ErrorKind::BrokenPipe)
    }

    /// A failure of an output that was already open (a write, the flush, the rename onto
    /// the target): exit status 1, as for any write that fails part way.
    pub fn from_write(e: cable_io::Error) -> CliError {
        match e {
            cable_io::Error::Io { path, source } => CliError::Output {
                target: path.display().to_string(),
                source,
            },
            other => CliError::File(other),
        }
    }

    /// An output error on `target`.
    pub fn output(target: impl Into<String>) -> impl FnOnce(io::Error) -> CliError {
        let target = target.into();
        move |source| CliError::Output { target, source }
    }
}

/// Result of the offline commands.
pub type CliResult<T = ()> = Result<T, CliError>;
