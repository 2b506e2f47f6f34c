//! `cable-cli goto`: move one board's tendons to target positions.

use cable_serial::driver::{GotoOptions, GotoOutcome, Update};
use cable_serial::goto_summary::{BoardGoto, XyzPlan};

use crate::cli::{GotoArgs, ReportFormat};
use crate::error::{CliError, CliResult};
use crate::live;
use crate::view::fmt_mm;

/// Moves by single moves until every tendon is within the tolerance; prints the report;
/// fails (status 1) when the target was not reached.
pub fn run(args: &GotoArgs) -> CliResult {
    if let (Some(xyz), Some(spec)) = (args.xyz, &args.feedback) {
        return crate::commands::feedback::goto(args, xyz, spec);
    }
    if args.feedback_args.samples_out.is_some() {
        return Err(CliError::Input(
            "--samples-out keeps the measurements of a closed loop: give --xyz X,Y,Z --feedback SOURCE"
                .into(),
        ));
    }
    if args.feedback_args.plant.plant.is_some() {
        return Err(CliError::Input(
            "--plant (the simulated boards' truth) is for closed-loop moves: give --feedback SOURCE".into(),
        ));
    }
    let cancel = live::cancel_flag();
    let mut live = live::open(&args.ports, &args.calibration, cancel)?;
    if let Some(xyz) = args.xyz {
        return run_xyz(args, live, xyz);
    }
    let Some(target) = args.target else {
        return Err(CliError::Input(
            "goto: give --target P1,P2,P3 or --xyz X,Y,Z".into(),
        ));
    };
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
    let r = live.robot.goto(board, target, &options, &mut report)?;
    let position = r.positions[board];
    let tolerance = r.tolerance[board];
    let tip = live.robot.tip().and_then(Result::ok).map(|v| [v.x, v.y, v.z]);
    let outcome = match r.outcome {
        GotoOutcome::Reached => "reached".to_string(),
        GotoOutcome::TimedOut => format!("timed out after {} s", args.timeout),
        GotoOutcome::Cancelled => "cancelled".to_string(),
        GotoOutcome::Stalled { board, tendon } => format!(
            "board {board} tendon {} stalled (no motion while driven: servo, encoder, or a jammed tendon?)",
            tendon + 1
        ),
        other => format!("{other:?}"),
    };
    match args.format.format {
        ReportFormat::Json => {
            let summary = BoardGoto::new(&r, board, target, tip);
            println!(
                "{}",
                serde_json::to_string(&summary)
                    .map_err(std::io::Error::from)
                    .map_err(CliError::output("stdout"))?
            );
        }
        ReportFormat::Text => {
            println!(
                "{outcome}: board {board} at {position:?} counts (target {:?}, tolerance {tolerance:?}), {} \
                 moves in {:.1} s",
                target, r.moves, r.elapsed_s
            );
            if let Some(tip) = tip {
                println!("tip  {}", fmt_mm(tip));
            }
        }
    }
    live::close(live.robot)?;
    if r.reached {
        Ok(())
    } else {
        Err(CliError::Failed(format!(
            "goto did not reach {target:?} on board {board}: {outcome}, at {position:?}"
        )))
    }
}

/// `goto --xyz`: inverse kinematics for the tip target, then a goto of every board to
/// the solution rounded to whole counts inside the limits; reports the achieved tip.
fn run_xyz(args: &GotoArgs, mut live: live::Live, xyz: [f64; 3]) -> CliResult {
    let robot = *live
        .robot
        .calibration()
        .ok_or_else(|| CliError::Input("goto --xyz needs a calibration (--calib FILE)".into()))?;
    // the calibration file's envelope when it stores training counts; else limits only
    let solver = match &args.calibration.calib {
        Some(path) => {
            let file = cable_io::CalibrationFile::load(path)?;
            cable_calib::ik::solver(&file, &path.display().to_string())?
        }
        None => Box::new(cable_core::IkSolver::new(&robot)),
    };
    let current: Vec<f64> = live
        .robot
        .positions()
        .iter()
        .flatten()
        .map(|&p| p as f64)
        .collect();
    let plan =
        XyzPlan::solve(&robot, &solver, &current, xyz).map_err(|e| CliError::Input(format!("--xyz: {e}")))?;
    let targets = plan.goto_targets();
    if !plan.converged {
        eprintln!(
            "warning: --xyz {xyz:?} is not reachable within the calibration's limits and coverage; moving \
             to the closest configuration ({:.1} mm away)",
            plan.residual_m * 1e3
        );
    }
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
    let r = live.robot.goto_all(&targets, &options, &mut report)?;
    let tip = live.robot.tip().and_then(Result::ok).map(|v| [v.x, v.y, v.z]);
    let summary = plan.summary(&robot, &r, tip, args.tolerance_mm);
    let (error_m, tolerance_m, closest) = (summary.tip_error_m, summary.tip_tolerance_m, plan.closest_m);
    let tip_ok = error_m.is_some_and(|e| e <= tolerance_m);
    let reached = summary.reached;
    let targets_plain = plan.targets.clone();
    match args.format.format {
        ReportFormat::Json => {
            println!(
                "{}",
                serde_json::to_string(&summary)
                    .map_err(std::io::Error::from)
                    .map_err(CliError::output("stdout"))?
            );
        }
        ReportFormat::Text => {
            println!(
                "{}: positions {:?} (IK solution rounded: {targets_plain:?}), {} moves in {:.1} s",
                if reached { "reached" } else { "not reached" },
                r.positions,
                r.moves,
                r.elapsed_s
            );
            println!("target {}", fmt_mm(xyz));
            if let (Some(tip), Some(e)) = (tip, error_m) {
                println!(
                    "tip    {}  ({:.2} mm from the target, tolerance {:.2} mm)",
                    fmt_mm(tip),
                    e * 1e3,
                    tolerance_m * 1e3
                );
            }
        }
    }
    live::close(live.robot)?;
    if !r.reached {
        return Err(CliError::Failed(format!(
            "goto --xyz {xyz:?}: the tendons did not reach the IK solution {targets_plain:?} ({:?})",
            r.outcome
        )));
    }
    let Some(e) = error_m else {
        return Err(CliError::Failed(format!(
            "goto --xyz {xyz:?}: the tip at the final positions {:?} cannot be computed",
            r.positions
        )));
    };
    if tip_ok {
        Ok(())
    } else if !plan.converged {
        Err(CliError::Failed(format!(
            "goto --xyz {xyz:?}: unreachable within the calibration's limits and coverage; the closest \
             point the inverse kinematics found is {} ({:.1} mm from the target); the tip ended {:.1} mm \
             from the target (tolerance {:.2} mm)",
            fmt_mm(closest),
            plan.residual_m * 1e3,
            e * 1e3,
            tolerance_m * 1e3
        )))
    } else {
        Err(CliError::Failed(format!(
            "goto --xyz {xyz:?}: the moves left the tip {:.2} mm from the target, beyond the tolerance \
             {:.2} mm (the tendons stopped within {:?} counts of the IK solution {targets_plain:?}; give \
             a smaller --tolerance in counts or a larger --tolerance-mm)",
            e * 1e3,
            tolerance_m * 1e3,
            r.tolerance
        )))
    }
}
