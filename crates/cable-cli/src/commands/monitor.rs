//! `cable-cli monitor`: live counts, signed positions and tip pose.

use std::io::{self, IsTerminal, Write};
use std::time::{Duration, Instant};

use cable_serial::driver::Update;

use crate::cli::{LiveFormat, MonitorArgs};
use crate::error::{CliError, CliResult};
use crate::live;
use crate::view::View;

/// Prints every line received (JSON lines) or the live view, until Ctrl-C, `--duration`
/// or a failure of a board (everything received before it is printed first).
pub fn run(args: &MonitorArgs) -> CliResult {
    let cancel = live::cancel_flag();
    let mut live = live::open(&args.ports, &args.calibration, cancel.clone())?;
    let robot = &mut live.robot;
    for b in 0..robot.len() {
        eprintln!(
            "board {b} ({}): {}",
            robot.port(b).unwrap_or("?"),
            live::firmware_name(robot, b)
        );
    }
    let stdout = io::stdout();
    let mut view = (args.format == LiveFormat::Text).then(|| {
        View::new(
            robot.len(),
            robot.calibration().is_some(),
            stdout.is_terminal(),
            Duration::from_millis(100),
        )
    });
    let mut out = stdout.lock();
    let start = Instant::now();
    let result = loop {
        if live::cancelled(&cancel) || live::expired(start, args.duration) {
            break Ok(());
        }
        match robot.next_update(0.05) {
            Ok(Some(Update::Sample(r))) => match &mut view {
                Some(v) => v.update(&r),
                None => {
                    serde_json::to_writer(&mut out, &r)
                        .map_err(io::Error::from)
                        .and_then(|()| writeln!(out))
                        .map_err(CliError::output("stdout"))?;
                }
            },
            Ok(Some(u)) => {
                if let Some(msg) = live::describe(&u) {
                    match &mut view {
                        Some(v) => v.message(&mut out, &msg).map_err(CliError::output("stdout"))?,
                        None => eprintln!("{msg}"),
                    }
                }
            }
            Ok(None) => {}
            Err(e) => break Err(CliError::from(e)),
        }
        if let Some(v) = &mut view {
            v.draw(&mut out, false).map_err(CliError::output("stdout"))?;
        }
    };
    if let Some(v) = &mut view {
        v.draw(&mut out, true).map_err(CliError::output("stdout"))?;
    }
    out.flush().map_err(CliError::output("stdout"))?;
    result
}
