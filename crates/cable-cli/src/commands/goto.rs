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
            let mut v = serde_json::json!({
                "reached": r.reached,
                "position": position,
                "target": target,
                "board": board,
                "outcome": r.outcome,
                "tolerance": tolerance,
                "position_error_counts": r.position_error_counts[board],
                "firmware": r.firmware[board],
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
                target, r.moves, r.elapsed_s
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
    let target = cable_core::IkTarget::position(cable_core::nalgebra::Vector3::from(xyz));
    let solution = solver
        .solve(&target, &current)
        .map_err(|e| CliError::Input(format!("--xyz: {e}")))?;
    // whole counts, kept inside each section's count range
    let mut targets = Vec::with_capacity(robot.len());
    for (j, sec) in robot.sections().enumerate() {
        let mut t = [0i64; 3];
        for ch in 0..3 {
            let mut v = solution.counts()[3 * j + ch].round();
            if let Some(d) = sec.model.domain() {
                let [lo, hi] = d.range[ch];
                v = v.clamp(lo.ceil(), hi.floor());
            }
            t[ch] = v.max(0.0) as i64;
        }
        targets.push(Some(t));
    }
    let planned: Vec<f64> = targets.iter().flatten().flatten().map(|&c| c as f64).collect();
    let planned_tip = robot
        .tip(&planned)
        .map_err(|e| CliError::Input(format!("--xyz: {e}")))?;
    if !solution.converged {
        eprintln!(
            "warning: --xyz {xyz:?} is not reachable within the calibration's limits and coverage; moving \
             to the closest configuration ({:.1} mm away)",
            solution.residual * 1e3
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
    let error_m = tip.map(|t| distance(t, xyz));
    let tolerance_m = match args.tolerance_mm {
        Some(mm) => mm * 1e-3,
        None => move_tolerance_m(&robot, &r.positions, &r.tolerance).min(DEFAULT_TIP_TOLERANCE_M),
    };
    // the closest point the inverse kinematics found (its counts before rounding)
    let closest = robot.tip(solution.counts()).map(|v| [v.x, v.y, v.z]).unwrap_or([
        planned_tip.x,
        planned_tip.y,
        planned_tip.z,
    ]);
    let tip_ok = error_m.is_some_and(|e| e <= tolerance_m);
    let reached = r.reached && tip_ok;
    let targets_plain: Vec<[i64; 3]> = targets.iter().flatten().copied().collect();
    match args.format.format {
        ReportFormat::Json => {
            let v = serde_json::json!({
                "reached": reached,
                "position": r.positions,
                "target_counts": targets_plain,
                "target_m": xyz,
                "ik_converged": solution.converged,
                "ik_residual_m": solution.residual,
                "planned_tip_m": [planned_tip.x, planned_tip.y, planned_tip.z],
                "tip_m": tip,
                "tip_error_m": error_m,
                "tip_tolerance_m": tolerance_m,
                "position_error_counts": r.position_error_counts,
                "firmware": r.firmware,
                "moves": r.moves,
                "elapsed_s": r.elapsed_s,
            });
            println!("{v}");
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
    live.robot.close()?;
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
    } else if !solution.converged {
        Err(CliError::Failed(format!(
            "goto --xyz {xyz:?}: unreachable within the calibration's limits and coverage; the closest \
             point the inverse kinematics found is {} ({:.1} mm from the target); the tip ended {:.1} mm \
             from the target (tolerance {:.2} mm)",
            fmt_mm(closest),
            solution.residual * 1e3,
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

/// The largest default tip tolerance of `goto --xyz` (m): 10 mm, below the calibrations'
/// own tip errors (13-26 mm RMS in training, README), so that a default "reached" never
/// claims less than the model can tell apart, nor accepts a miss of several centimetres
/// when the moves are coarse where the tendons stopped.
const DEFAULT_TIP_TOLERANCE_M: f64 = 0.010;

/// Euclidean distance between two points (m).
fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The tip tolerance (m) the moves can achieve: from the final positions, each tendon
/// moved by its count tolerance (half a count at least, the rounding of the IK
/// solution) in whichever direction moves the tip more, the displacements combined over
/// the tendons as a root sum of squares (the tendons stop independently of each other).
/// A side outside the model's domain is skipped.
fn move_tolerance_m(robot: &cable_core::Robot<f64>, positions: &[[i64; 3]], tolerance: &[[i64; 3]]) -> f64 {
    let counts: Vec<f64> = positions.iter().flatten().map(|&p| p as f64).collect();
    let Ok(at) = robot.tip(&counts) else {
        return 0.0;
    };
    let at = [at.x, at.y, at.z];
    let widths: Vec<f64> = tolerance.iter().flatten().map(|&t| (t as f64).max(0.5)).collect();
    let mut total = 0.0;
    for (i, w) in widths.iter().enumerate() {
        let mut worst: f64 = 0.0;
        for sign in [-1.0, 1.0] {
            let mut c = counts.clone();
            c[i] += sign * w;
            if let Ok(v) = robot.tip(&c) {
                worst = worst.max(distance([v.x, v.y, v.z], at));
            }
        }
        total += worst * worst;
    }
    total.sqrt()
}
