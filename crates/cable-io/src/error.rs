//! Errors of file handling: each names the file and, where it applies, the line and
//! column or JSON field.

use std::path::PathBuf;

/// An error reading or interpreting a file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// An output would replace one of the command's own inputs.
    #[error("{output}: the output is the input {input}; name another output file")]
    OutputIsInput {
        /// The output named.
        output: PathBuf,
        /// The input it is the same file as.
        input: PathBuf,
    },
    /// A CSV file is malformed or a value in it is invalid.
    #[error("{file}:{line}{}: {message}", column.as_ref().map(|c| format!(": column `{c}`")).unwrap_or_default())]
    Csv {
        /// The file (or a label for embedded data).
        file: String,
        /// 1-based line number.
        line: usize,
        /// The column name, when one is at fault.
        column: Option<String>,
        /// What is wrong.
        message: String,
    },
    /// A calibration file is malformed or inconsistent.
    #[error("{file}: {message}")]
    Calibration {
        /// The file (or a label).
        file: String,
        /// What is wrong, naming the field.
        message: String,
    },
    /// The model rejected a value.
    #[error("{context}: {source}")]
    Model {
        /// What was being computed.
        context: String,
        /// The model error.
        #[source]
        source: cable_core::Error,
    },
}

impl Error {
    /// A [`Error::Csv`] naming file, 1-based line and, when one is at fault, the column.
    pub fn csv(file: &str, line: usize, column: Option<&str>, message: impl Into<String>) -> Self {
        Error::Csv {
            file: file.to_string(),
            line,
            column: column.map(str::to_string),
            message: message.into(),
        }
    }
    /// A [`Error::Calibration`] naming the file and the field.
    pub fn calibration(file: &str, message: impl Into<String>) -> Self {
        Error::Calibration {
            file: file.to_string(),
            message: message.into(),
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
