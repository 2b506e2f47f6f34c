//! `cable-cli send`: raw firmware commands to one board.

use cable_serial::driver::Update;
use cable_serial::protocol::Command;

use crate::cli::SendArgs;
use crate::error::{CliError, CliResult};
use crate::live;

/// Checks every byte, then sends the commands one at a time (each after the previous
/// ended) and prints where the board ends.
pub fn run(args: &SendArgs) -> CliResult {
    // Checked before any port is opened: a typo costs nothing.
    let commands = Command::parse(args.bytes.as_bytes()).map_err(cable_serial::Error::from)?;
    if commands.is_empty() {
        return Err(CliError::Input(
            "BYTES is empty: give firmware commands such as `zz7`".into(),
        ));
    }
    let cancel = live::cancel_flag();
    let mut live = live::open(&args.ports, &args.calibration, cancel)?;
    let board = live::board(&args.board, &live.robot)?;
    let mut report = |u: &Update| {
        if let Some(msg) = live::describe(u) {
            eprintln!("{msg}");
        }
    };
    live.robot
        .send(board, args.bytes.as_bytes(), args.force, &mut report)?;
    let position = live.robot.position(board).unwrap_or_default();
    let counts = live.robot.counts(board).unwrap_or_default();
    println!(
        "board {board}: sent {} ({} command{}); position {position:?} counts, counters {counts:?}",
        args.bytes,
        commands.len(),
        if commands.len() == 1 { "" } else { "s" }
    );
    live::close(live.robot)?;
    Ok(())
}
