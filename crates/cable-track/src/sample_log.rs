//! The measurements of closed-loop runs kept as tip samples for `cable-cli fit-robot`
//! (`--samples-out FILE.csv` of `goto --feedback` and `trace`), so that a robot improves
//! as it is used: every measurement of the loop, the counts at rest and the filtered
//! measured tip with its covariance when known, one row of cable-io's tip-samples CSV
//! ([`cable_io::tip_samples`]).
//!
//! A run's rows appear whole or not at all: they are kept in memory and written by
//! [`SampleLog::commit`] through [`cable_io::output_file::write_whole`] (a temporary
//! file beside the target, renamed onto it). An existing file is read when the log opens
//! (before the robot moves) and its rows are kept ahead of the new ones: the commit
//! rewrites the file with both, atomically, so a failed or interrupted run leaves it as
//! it was. A file that is not a tip-samples file, or one of another robot (another number
//! of count columns), is refused then, naming the file. The covariance columns are
//! written when every row, old and new, has a covariance; otherwise none are (the CSV has
//! all six or none).

use std::path::{Path, PathBuf};

use cable_io::tip_samples::TipSamples;

use crate::closed_loop::Iteration;
use crate::error::{Result, TrackError};

/// The rows of a file and of this run, to be written together.
#[derive(Debug)]
pub struct SampleLog {
    path: PathBuf,
    channels: usize,
    existing: usize,
    counts: Vec<Vec<f64>>,
    tips_m: Vec<[f64; 3]>,
    covariances_m2: Vec<Option<[[f64; 3]; 3]>>,
}

impl SampleLog {
    /// Starts a log of a robot of `channels` counts (3 per section) into `path`, reading
    /// the rows it already has; a file that could not be written (no such directory, no
    /// permission) is refused now, before the run, not after it.
    pub fn open(path: &Path, channels: usize) -> Result<Self> {
        Self::open_as(path, channels, "--samples-out")
    }

    /// [`SampleLog::open`], its errors naming the option as `option` (the front end's
    /// name for it: `--samples-out`, `samples_out`).
    pub fn open_as(path: &Path, channels: usize, option: &str) -> Result<Self> {
        // a trial output: a temporary file beside the target, removed when dropped
        drop(cable_io::output_file::OutputFile::create(path)?);
        let mut log = Self {
            path: path.to_path_buf(),
            channels,
            existing: 0,
            counts: Vec::new(),
            tips_m: Vec::new(),
            covariances_m2: Vec::new(),
        };
        if std::fs::metadata(path).is_ok_and(|m| m.is_file()) {
            let old = TipSamples::read(path).map_err(|e| {
                TrackError::Input(format!(
                    "{option} {}: the file exists and is not a tip-samples file the new rows \
                     could be appended to ({e}); name another file",
                    path.display()
                ))
            })?;
            if old.channels() != channels {
                return Err(TrackError::Input(format!(
                    "{option} {}: the file has {} count columns, this robot {channels}: it holds \
                     another robot's samples; name another file",
                    path.display(),
                    old.channels()
                )));
            }
            log.existing = old.len();
            log.counts = old.counts;
            log.tips_m = old.tips_m;
            log.covariances_m2 = match old.covariances_m2 {
                Some(c) => c.into_iter().map(Some).collect(),
                None => vec![None; log.existing],
            };
        }
        Ok(log)
    }

    /// Adds one measurement of the loop.
    pub fn push(&mut self, it: &Iteration) {
        debug_assert_eq!(it.counts.len(), self.channels);
        self.counts.push(it.counts.iter().map(|&c| c as f64).collect());
        self.tips_m.push(it.tip_measured_m);
        self.covariances_m2.push(it.cov_m2);
    }

    /// Rows the file had when the log opened.
    pub fn existing(&self) -> usize {
        self.existing
    }

    /// Rows added by this run.
    pub fn added(&self) -> usize {
        self.tips_m.len() - self.existing
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The rows, old and new, as tip samples.
    pub fn samples(&self) -> TipSamples {
        let covariances_m2 = self
            .covariances_m2
            .iter()
            .copied()
            .collect::<Option<Vec<_>>>()
            .filter(|c| !c.is_empty());
        TipSamples {
            source: self.path.display().to_string(),
            counts: self.counts.clone(),
            tips_m: self.tips_m.clone(),
            covariances_m2,
            lines: (2..2 + self.tips_m.len()).collect(),
        }
    }

    /// Writes the file whole with the old rows and this run's; nothing when the run
    /// added none. Returns the rows added.
    pub fn commit(&self) -> Result<usize> {
        if self.added() == 0 {
            return Ok(0);
        }
        cable_io::output_file::write_whole(&self.path, self.samples().to_csv().as_bytes())?;
        Ok(self.added())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iteration(counts: [i64; 3], tip: [f64; 3], cov: Option<f64>) -> Iteration {
        Iteration {
            counts: counts.to_vec(),
            tip_measured_m: tip,
            error_m: 0.0,
            cov_m2: cov.map(|v| [[v, 0.0, 0.0], [0.0, v, 0.0], [0.0, 0.0, v]]),
        }
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("cable-sample-log-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn runs_append_their_rows_and_the_file_reads_back_as_tip_samples() {
        let dir = scratch("append");
        let path = dir.join("s.csv");
        let mut log = SampleLog::open(&path, 3).unwrap();
        assert_eq!(log.commit().unwrap(), 0);
        assert!(!path.exists(), "a run without measurements writes nothing");
        log.push(&iteration([1, 2, 3], [0.01, 0.02, 0.7], Some(2.5e-8)));
        log.push(&iteration([4, 5, 6], [0.011, 0.021, 0.69], Some(3e-8)));
        assert_eq!(log.commit().unwrap(), 2);
        let first = TipSamples::read(&path).unwrap();
        assert_eq!(first.counts, vec![vec![1.0, 2.0, 3.0], vec![4.0, 5.0, 6.0]]);
        assert_eq!(first.tips_m[1], [0.011, 0.021, 0.69]);
        assert_eq!(first.covariances_m2.as_ref().unwrap()[1][2][2], 3e-8);
        // a second run appends; a row without a covariance drops the columns
        let mut log = SampleLog::open(&path, 3).unwrap();
        assert_eq!(log.existing(), 2);
        log.push(&iteration([7, 8, 9], [0.0, 0.0, 0.75], None));
        assert_eq!(log.commit().unwrap(), 1);
        let both = TipSamples::read(&path).unwrap();
        assert_eq!(both.len(), 3);
        assert_eq!(both.counts[..2], first.counts[..]);
        assert_eq!(both.tips_m[..2], first.tips_m[..]);
        assert_eq!(both.counts[2], vec![7.0, 8.0, 9.0]);
        assert!(both.covariances_m2.is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn another_robots_file_or_another_file_is_refused_by_name() {
        let dir = scratch("refuse");
        let path = dir.join("s.csv");
        std::fs::write(&path, "sigma1,sigma2,sigma3,x_m,y_m,z_m\n1,2,3,0,0,0.7\n").unwrap();
        let e = SampleLog::open(&path, 6).unwrap_err().to_string();
        assert!(
            e.contains("s.csv") && e.contains("3 count columns, this robot 6"),
            "{e}"
        );
        let other = dir.join("notes.csv");
        std::fs::write(&other, "a,b\n1,2\n").unwrap();
        let e = SampleLog::open(&other, 3).unwrap_err().to_string();
        assert!(
            e.contains("notes.csv") && e.contains("not a tip-samples file"),
            "{e}"
        );
        assert_eq!(std::fs::read_to_string(&other).unwrap(), "a,b\n1,2\n");
        let nowhere = dir.join("no-such-dir").join("s.csv");
        let e = SampleLog::open(&nowhere, 3).unwrap_err().to_string();
        assert!(e.contains("no-such-dir"), "{e}");
        let mut names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["notes.csv", "s.csv"], "no temporary file is left");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
