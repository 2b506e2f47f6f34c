//! `cable-cli sim`: simulated boards on pseudo-terminals, for the other commands'
//! `--port`.

use std::io::{self, Write};
use std::time::{Duration, Instant};

use cable_serial::session::SessionStore;
use cable_serial::sim::{self, SimConfig};

use crate::cli::SimArgs;
use crate::error::{CliError, CliResult};
use crate::live;

/// Starts the boards, prints `board <i> <path>` for each (flushed), then runs until
/// Ctrl-C or `--duration`.
pub fn run(args: &SimArgs) -> CliResult {
    let n = usize::from(args.boards);
    let calibration = match live::calibration(&args.calibration)? {
        Some(c) if c.len() != n => {
            return Err(CliError::Input(format!(
                "--calib: the calibration has {} section(s) but --boards is {n}: one board per section",
                c.len()
            )))
        }
        Some(c) => c,
        None => sim::demo_robot(n).map_err(|e| CliError::Input(format!("--boards {n}: {e}")))?,
    };
    let cancel = live::cancel_flag();
    let sims = sim::spawn_boards(n, Some(calibration), &SimConfig::default())?;
    // A new simulated board starts with its tendons at zero: positions saved for a board
    // that had the same pseudo-terminal path before do not apply to it.
    let store = SessionStore::from_env();
    for path in sims.paths() {
        store.forget(&path).map_err(cable_serial::Error::from)?;
    }
    let mut out = io::stdout().lock();
    for (i, path) in sims.paths().iter().enumerate() {
        writeln!(out, "board {i} {path}").map_err(CliError::output("stdout"))?;
    }
    out.flush().map_err(CliError::output("stdout"))?;
    drop(out);
    eprintln!(
        "{n} simulated board{} running (the D.9 firmware on an Uno, 9600 baud, about 20 counts per \
         200 ms move); {}",
        if n == 1 { "" } else { "s" },
        match args.duration {
            Some(d) => format!("stopping after {d} s or at Ctrl-C"),
            None => "Ctrl-C stops them".into(),
        }
    );
    let start = Instant::now();
    while !live::cancelled(&cancel) && !live::expired(start, args.duration) {
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(sims);
    Ok(())
}
