//! `cable-cli goto`: move one board's tendons to target positions.

use cable_serial::driver::{GotoOptions, GotoOutcome, Update};

use crate::cli::{GotoArgs, ReportFormat};
use crate::error::{CliError, CliResult};
use crate::live;
use crate::view::fmt_mm;

/// Moves by single moves until every tendon is within the tolerance; prints the report;
/// fails (status 1) when the target was not reached.
pub fn run(args: &GotoArgs) -> CliResult {
    let cancel = live::cancel_flag();
    let mut live = live::open(&args.ports, &args.calibration, cancel)?;
    let board = live::board(&args.board, &live.robot)?;
    let options = GotoOptions {
        tolerance: args.tolerance,
        timeout_s: args.timeout,
        force: args.force,
        ..GotoOptions::default()
    };
    let mut report = |u: &Update| {
        if let Some(msg) = live::describe(u) {
            eprintln!("{msg}");
        }
    };
    let r = live.robot.goto(board, args.target, &options, &mut report)?;
    let position = r.positions[board];
    let tolerance = r.tolerance[board];
    let tip = live.robot.tip().and_then(Result::ok).map(|v| [v.x, v.y, v.z]);
    let outcome = match r.outcome {
        GotoOutcome::Reached => "reached".to_string(),
        GotoOutcome::TimedOut => format!("timed out after {} s", args.timeout),
        GotoOutcome::Cancelled => "cancelled".to_string(),
        GotoOutcome::Stalled { board, tendon } => format!(
            "board {board} tendon {} stalled (its moves change nothing: servo or encoder?)",
            tendon + 1
        ),
        other => format!("{other:?}"),
    };
    match args.format.format {
        ReportFormat::Json => {
            let mut v = serde_json::json!({
                "reached": r.reached,
                "position": position,
                "target": args.target,
                "board": board,
                "outcome": r.outcome,
                "tolerance": tolerance,
                "moves": r.moves,
                "elapsed_s": r.elapsed_s,
            });
            if let (Some(tip), Some(obj)) = (tip, v.as_object_mut()) {
                obj.insert("tip".into(), serde_json::json!(tip));
            }
            println!("{v}");
        }
        ReportFormat::Text => {
            println!(
                "{outcome}: board {board} at {position:?} counts (target {:?}, tolerance {tolerance:?}), {} \
                 moves in {:.1} s",
                args.target, r.moves, r.elapsed_s
            );
            if let Some(tip) = tip {
                println!("tip  {}", fmt_mm(tip));
            }
        }
    }
    live.robot.close()?;
    if r.reached {
        Ok(())
    } else {
        Err(CliError::Failed(format!(
            "goto did not reach {:?} on board {board}: {outcome}, at {position:?}",
            args.target
        )))
    }
}
