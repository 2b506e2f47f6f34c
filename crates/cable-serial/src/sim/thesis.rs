//! Boards running a sketch in simavr, one `cable-d9-harness` process per board
//! (`firmware/harness`): the thesis firmware (our D.9-compatible sketch, `firmware/d9`)
//! or ours (`firmware/cable-fw`), with the same harness and flags.
//!
//! Where the pieces are found: the harness binary at `CABLE_D9_HARNESS`, the firmware
//! ELF at `CABLE_D9_FIRMWARE` (D.9) or `CABLE_FW_FIRMWARE` (cable-fw); by default
//! `target/firmware/cable-d9-harness`, `target/firmware/d9.elf` and
//! `target/firmware/cable-fw.elf` of the repository this tool was built from, where
//! `bash scripts/build-firmware.sh` (and so `.ci/run`) puts them.
//!
//! Each harness prints `pty PATH` once its board runs; it exits when its standard input
//! closes, which is how [`ThesisBoards`] stops it (and how a harness never outlives a
//! `cable-cli sim` that was killed).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};

use super::SimError;

/// The Debian packages the thesis firmware needs, to build it and to run it.
pub const DEBIAN_PACKAGES: &str = "gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev";

/// The default place of the built harness and firmware: `target/firmware/` of the
/// repository.
fn default_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/firmware")
}

/// Which sketch the emulated boards run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sketch {
    /// Our D.9-compatible sketch (`--firmware thesis`).
    D9,
    /// cable-fw (`--firmware cable-fw-avr`).
    CableFw,
}

impl Sketch {
    /// The `--firmware` value that names it.
    pub fn flag(self) -> &'static str {
        match self {
            Sketch::D9 => "thesis",
            Sketch::CableFw => "cable-fw-avr",
        }
    }

    /// The variable that overrides the ELF's place, and the ELF's default name.
    fn elf(self) -> (&'static str, &'static str) {
        match self {
            Sketch::D9 => ("CABLE_D9_FIRMWARE", "d9.elf"),
            Sketch::CableFw => ("CABLE_FW_FIRMWARE", "cable-fw.elf"),
        }
    }
}

fn from_env(var: &str, default: &str) -> PathBuf {
    std::env::var_os(var)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| default_dir().join(default))
}

/// The harness binary and a sketch's ELF, from the environment or the defaults.
pub fn locate_sketch(sketch: Sketch) -> (PathBuf, PathBuf) {
    let (var, name) = sketch.elf();
    (
        from_env("CABLE_D9_HARNESS", "cable-d9-harness"),
        from_env(var, name),
    )
}

/// The running boards; dropping them stops the harnesses.
#[derive(Debug)]
pub struct ThesisBoards {
    boards: Vec<(Child, Option<ChildStdin>)>,
    paths: Vec<String>,
}

impl ThesisBoards {
    /// Starts `n` boards. `truth` gets each board's net signed pulses
    /// (`DIR/board<i>.txt`).
    pub fn spawn(n: usize, reset_on_open: bool, truth: Option<&Path>) -> Result<ThesisBoards, SimError> {
        Self::spawn_sketch(Sketch::D9, n, reset_on_open, truth, &[])
    }

    /// Starts `n` boards running `sketch` (see [`ThesisBoards::spawn`]).
    pub fn spawn_sketch(
        sketch: Sketch,
        n: usize,
        reset_on_open: bool,
        truth: Option<&Path>,
        harness_args: &[String],
    ) -> Result<ThesisBoards, SimError> {
        let (harness, firmware) = locate_sketch(sketch);
        let flag = sketch.flag();
        for (what, path, var) in [
            ("the simavr harness", &harness, "CABLE_D9_HARNESS"),
            ("the firmware", &firmware, sketch.elf().0),
        ] {
            if !path.is_file() {
                return Err(SimError::Firmware(format!(
                    "--firmware {flag}: {what} is not built ({} does not exist; {var} overrides it): run \
                     `bash scripts/build-firmware.sh`, which needs the Debian packages {DEBIAN_PACKAGES} \
                     (`sudo apt-get install {DEBIAN_PACKAGES}`)",
                    path.display()
                )));
            }
        }
        let mut boards = ThesisBoards {
            boards: Vec::new(),
            paths: Vec::new(),
        };
        for i in 0..n {
            let mut cmd = Command::new(&harness);
            cmd.arg("--firmware").arg(&firmware).arg("--watch-stdin");
            if !reset_on_open {
                cmd.arg("--no-reset-on-open");
            }
            if let Some(dir) = truth {
                cmd.arg("--pulses").arg(dir.join(format!("board{i}.txt")));
            }
            cmd.args(harness_args);
            let mut child = cmd
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit())
                .spawn()
                .map_err(|e| {
                    SimError::Firmware(format!(
                        "--firmware {flag}: cannot run {}: {e} (it needs the Debian packages {DEBIAN_PACKAGES})",
                        harness.display()
                    ))
                })?;
            let stdin = child.stdin.take();
            let stdout = child.stdout.take();
            boards.boards.push((child, stdin));
            let path = stdout.and_then(|out| {
                let mut lines = BufReader::new(out).lines();
                let path = lines
                    .by_ref()
                    .map_while(Result::ok)
                    .find_map(|l| l.strip_prefix("pty ").map(str::to_string));
                // Whatever else the emulator prints is read and dropped, so that a full
                // pipe never blocks it.
                std::thread::spawn(move || lines.for_each(drop));
                path
            });
            match path {
                Some(p) => boards.paths.push(p),
                None => {
                    return Err(SimError::Firmware(format!(
                        "--firmware {flag}: {} started but never named its pseudo-terminal (is libsimavr \
                         installed? Debian packages: {DEBIAN_PACKAGES})",
                        harness.display()
                    )))
                }
            }
        }
        Ok(boards)
    }

    /// The ports to open, base to tip.
    pub fn paths(&self) -> &[String] {
        &self.paths
    }

    /// Whether every harness still runs.
    pub fn all_running(&mut self) -> bool {
        self.boards
            .iter_mut()
            .all(|(c, _)| matches!(c.try_wait(), Ok(None)))
    }
}

impl Drop for ThesisBoards {
    fn drop(&mut self) {
        // Closing a harness' standard input stops it (it writes its last pulses first).
        for (_, stdin) in &mut self.boards {
            drop(stdin.take());
        }
        let deadline = Instant::now() + Duration::from_secs(2);
        for (child, _) in &mut self.boards {
            while matches!(child.try_wait(), Ok(None)) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
            if matches!(child.try_wait(), Ok(None)) {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
    }
}
