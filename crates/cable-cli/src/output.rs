//! Where command output goes (stdout or `--out FILE`, buffered), and how numbers are
//! written for machines.

use std::io::{self, BufWriter, Write};
use std::path::Path;

use cable_io::output_file::OutputFile;

use serde_json::ser::{CompactFormatter, Formatter};

use crate::error::{CliError, CliResult};

/// A buffered output stream: stdout, or a file that appears whole when the command
/// succeeds ([`Output::finish`]) and not at all when it fails or is interrupted
/// ([`Output::abandon`]; [`cable_io::output_file`]).
pub struct Output {
    target: String,
    sink: Sink,
}

enum Sink {
    Stdout(BufWriter<io::StdoutLock<'static>>),
    File(OutputFile),
}

impl std::fmt::Debug for Output {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Output").field("target", &self.target).finish()
    }
}

impl Output {
    /// Standard output.
    pub fn stdout() -> Self {
        Self {
            target: "stdout".into(),
            sink: Sink::Stdout(BufWriter::with_capacity(1 << 16, io::stdout().lock())),
        }
    }

    /// A file, written beside and renamed onto `path` by [`Output::finish`]. Failing to
    /// start it is bad input.
    pub fn create(path: &Path) -> CliResult<Self> {
        Ok(Self {
            target: path.display().to_string(),
            sink: Sink::File(OutputFile::create(path)?),
        })
    }

    /// `--out FILE` when given, else stdout.
    pub fn to(path: Option<&Path>) -> CliResult<Self> {
        match path {
            Some(p) => Self::create(p),
            None => Ok(Self::stdout()),
        }
    }

    /// The error constructor for a failed write.
    pub fn error(&self) -> impl FnOnce(io::Error) -> CliError {
        CliError::output(self.target.clone())
    }

    /// The underlying buffered writer.
    pub fn writer(&mut self) -> &mut dyn Write {
        match &mut self.sink {
            Sink::Stdout(w) => w,
            Sink::File(f) => f,
        }
    }

    /// Writes text.
    pub fn text(&mut self, s: &str) -> CliResult {
        let e = self.error();
        self.writer().write_all(s.as_bytes()).map_err(e)
    }

    /// Flushes; the output is complete (a file replaces its target now).
    pub fn finish(self) -> CliResult {
        let e = CliError::output(self.target);
        match self.sink {
            Sink::Stdout(mut w) => w.flush().map_err(e),
            // the file was open: a failure now (flush, sync, rename) is a failed write
            Sink::File(f) => f.commit().map_err(CliError::from_write),
        }
    }

    /// Drops the output after an error: what is still buffered for stdout is discarded
    /// (for a small input that is all of it); a file leaves its target as it was.
    pub fn abandon(self) {
        if let Sink::Stdout(w) = self.sink {
            let (_inner, _unflushed) = w.into_parts();
        }
    }
}

/// Writes a finite number as the shortest text that reads back to the same `f64`
/// (`0.34`, `1e-17`), valid in CSV and JSON; -0 is written as 0.
pub fn write_num(w: &mut impl Write, x: f64) -> io::Result<()> {
    debug_assert!(x.is_finite());
    CompactFormatter.write_f64(w, x + 0.0)
}

/// A number as [`write_num`] writes it.
#[cfg(test)]
pub fn num(x: f64) -> String {
    let mut v = Vec::with_capacity(24);
    let _ = write_num(&mut v, x);
    String::from_utf8(v).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_round_trip_and_stay_short() {
        assert_eq!(num(0.34), "0.34");
        assert_eq!(num(-0.0), "0.0");
        assert_eq!(num(1.2e-17), "1.2e-17");
        assert_eq!(num(0.79), "0.79");
        for x in [0.1 + 0.2, 1.0 / 3.0, -2.5e-300, 6.02e23] {
            assert_eq!(num(x).parse::<f64>().unwrap(), x);
        }
    }
}
