//! `cable-cli record`: timestamped samples to CSV, flushed line by line.

use std::io::IsTerminal;
use std::time::Instant;

use cable_serial::driver::Update;
use cable_serial::recorder::Recorder;

use crate::cli::RecordArgs;
use crate::error::{CliError, CliResult};
use crate::live;

/// Records every sample until Ctrl-C, `--duration` or a failure of a board. Each line
/// is written and flushed as it arrives, so the file is complete up to the last sample
/// whatever ends the recording.
pub fn run(args: &RecordArgs) -> CliResult {
    let cancel = live::cancel_flag();
    let mut live = live::open(&args.ports, &args.calibration, cancel.clone())?;
    let robot = &mut live.robot;
    let path = &args.out;
    // a path that cannot be opened is bad input (2); the header failing to write is a
    // failed write (1), like every later line
    let file = std::fs::File::create(path).map_err(|source| {
        CliError::File(cable_io::Error::Io {
            path: path.clone(),
            source,
        })
    })?;
    let target = path.display().to_string();
    let mut rec =
        Recorder::new(file, robot.calibration().is_some()).map_err(CliError::output(target.clone()))?;
    let progress = std::io::stderr().is_terminal();
    let start = Instant::now();
    let mut shown = 0u64;
    let result = loop {
        if live::cancelled(&cancel) || live::expired(start, args.duration) {
            break Ok(());
        }
        match robot.next_update(0.05) {
            Ok(Some(Update::Sample(r))) => rec.record(&r).map_err(CliError::output(target.clone()))?,
            Ok(Some(u)) => {
                if let Some(msg) = live::describe(&u) {
                    eprintln!("\r{msg}");
                }
            }
            Ok(None) => {}
            Err(e) => break Err(CliError::from(e)),
        }
        if progress && rec.lines() >= shown + 100 {
            shown = rec.lines();
            eprint!("\r{shown} samples, {:.1} s", start.elapsed().as_secs_f64());
        }
    };
    if progress {
        eprintln!();
    }
    eprintln!("recorded {} samples to {target}", rec.lines());
    result
}
