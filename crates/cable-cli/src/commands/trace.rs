//! `cable-cli trace`: follow a path of tip waypoints in closed loop, one closed-loop
//! move per waypoint, recording the measured error at each.

use std::io::Write;
use std::sync::atomic::AtomicBool;

use cable_serial::driver::GotoOptions;
use cable_track::sample_log::SampleLog;
use cable_track::waypoints::{read_path, Waypoint, TRACE_HEADER};
use cable_track::LoopOutcome;

use crate::cli::TraceArgs;
use crate::commands::feedback;
use crate::error::{CliError, CliResult};
use crate::live;

/// Runs the path; the rows go to `--out` or standard output, flushed one by one.
pub fn run(args: &TraceArgs) -> CliResult {
    let path = read_path(&args.path)?;
    let tolerance_m = args.tolerance_mm * 1e-3;
    if !(tolerance_m > 0.0) {
        return Err(CliError::Input(
            "--tolerance-mm: a closed loop needs a positive tolerance".into(),
        ));
    }
    let mut out: Box<dyn Write> = match &args.out {
        Some(p) => Box::new(
            std::fs::File::create(p)
                .map_err(|e| CliError::Input(format!("{}: cannot write: {e}", p.display())))?,
        ),
        None => Box::new(std::io::stdout()),
    };
    let target = args
        .out
        .as_ref()
        .map_or("stdout".to_string(), |p| p.display().to_string());
    let cancel = live::cancel_flag();
    let mut fb = feedback::open(
        &args.ports,
        &args.calibration,
        &args.feedback,
        &args.feedback_args,
        cancel.clone(),
    )?;
    let mut log = feedback::sample_log(
        &fb,
        &args.feedback_args,
        &args.calibration,
        &args.feedback,
        &[args.path.as_path()],
    )?;
    let result = follow(args, &path, &mut fb, &mut out, &target, log.as_mut(), &cancel);
    let (missed, silent) = feedback::commit_log(log, result)?;
    drop(fb.stream);
    fb.live.robot.close()?;
    if let Some(k) = silent {
        Err(CliError::Failed(format!(
            "trace: the tracker fell silent at waypoint {k} of {} (outcome tracker_silent); the trace \
             stopped there",
            path.len()
        )))
    } else if missed == 0 {
        Ok(())
    } else {
        Err(CliError::Failed(format!(
            "trace: {missed} of {} waypoint(s) not reached within {} mm",
            path.len(),
            args.tolerance_mm
        )))
    }
}

/// The waypoints in turn, a row each: the waypoints missed, and the waypoint (from 1) at
/// which the tracker fell silent, which ends the trace.
fn follow(
    args: &TraceArgs,
    path: &[Waypoint],
    fb: &mut feedback::Feedback,
    out: &mut dyn Write,
    target: &str,
    mut log: Option<&mut SampleLog>,
    cancel: &AtomicBool,
) -> CliResult<(usize, Option<usize>)> {
    let tolerance_m = args.tolerance_mm * 1e-3;
    writeln!(out, "{TRACE_HEADER}").map_err(CliError::output(target))?;
    let goto = GotoOptions {
        timeout_s: args.timeout,
        ..GotoOptions::default()
    };
    let mut missed = 0;
    for (k, w) in path.iter().enumerate() {
        if live::cancelled(cancel) {
            break;
        }
        let (r, _, _, _) = feedback::close(
            fb,
            w.tip_m,
            tolerance_m,
            args.max_moves as usize,
            goto,
            log.as_deref_mut(),
        )?;
        missed += usize::from(!r.reached);
        writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{}",
            w.t_s,
            w.tip_m[0],
            w.tip_m[1],
            w.tip_m[2],
            u8::from(r.reached),
            r.iterations,
            r.error_m,
            r.tip_measured_m[0],
            r.tip_measured_m[1],
            r.tip_measured_m[2]
        )
        .and_then(|()| out.flush())
        .map_err(CliError::output(target))?;
        if r.outcome == LoopOutcome::TrackerSilent {
            return Ok((missed, Some(k + 1)));
        }
    }
    Ok((missed, None))
}
