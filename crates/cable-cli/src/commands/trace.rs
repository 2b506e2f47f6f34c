//! `cable-cli trace`: follow a path of tip waypoints in closed loop, one closed-loop
//! move per waypoint, recording the measured error at each.

use std::sync::atomic::AtomicBool;

use cable_io::output_file::refuse_output_naming_input;
use cable_serial::driver::GotoOptions;
use cable_track::sample_log::SampleLog;
use cable_track::waypoints::{read_path, Waypoint, TRACE_HEADER};
use cable_track::LoopOutcome;

use crate::cli::TraceArgs;
use crate::commands::feedback;
use crate::error::{CliError, CliResult};
use crate::live;
use crate::output::Output;

/// How a trace ended without an error: the waypoints missed, and where the tracker
/// stopped, if it did.
struct TraceEnd {
    missed: usize,
    stop: Option<TrackerStop>,
}

/// The tracker fell silent or its stream ended at a waypoint, which ends the trace.
struct TrackerStop {
    /// The waypoint (from 1).
    waypoint: usize,
    /// `tracker_silent` or `tracker_lost`.
    outcome: LoopOutcome,
    /// What happened (the loop's message).
    message: String,
}

/// Runs the path; the rows go to `--out` or standard output, flushed one by one. A file
/// appears whole when the run ends (cable-io's `output_file`, through [`Output`]): with
/// every row written so far whatever ended the run once a row was written (every
/// waypoint done, a tracker stop, the first Ctrl-C, a failure of the boards), not at all
/// (an existing file keeps its contents) when the run ended before its first row.
pub fn run(args: &TraceArgs) -> CliResult {
    let path = read_path(&args.path)?;
    let tolerance_m = args.tolerance_mm * 1e-3;
    if !(tolerance_m > 0.0) {
        return Err(CliError::Input(
            "--tolerance-mm: a closed loop needs a positive tolerance".into(),
        ));
    }
    if let Some(out) = &args.out {
        let inputs = feedback::inputs(
            &args.feedback_args,
            &args.calibration,
            &args.feedback,
            &[args.path.as_path()],
        );
        refuse_output_naming_input(out, &inputs)?;
    }
    // refused here (exit 2) before anything moves when it cannot be written
    let mut out = Output::to(args.out.as_deref())?;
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
    let mut rows = 0;
    let result = follow(args, &path, &mut fb, &mut out, &mut rows, log.as_mut(), &cancel);
    let result = finish_rows(out, args.out.is_some(), rows, result);
    let end = feedback::commit_log(log, result)?;
    drop(fb.stream);
    live::close(fb.live.robot)?;
    if let Some(stop) = end.stop {
        Err(CliError::Failed(format!(
            "trace: waypoint {} of {}: {} (outcome {}); the trace stopped there, {rows} row(s) written",
            stop.waypoint,
            path.len(),
            stop.message,
            stop.outcome.name()
        )))
    } else if end.missed == 0 {
        Ok(())
    } else {
        Err(CliError::Failed(format!(
            "trace: {} of {} waypoint(s) not reached within {} mm",
            end.missed,
            path.len(),
            args.tolerance_mm
        )))
    }
}

/// Ends the output of a run that wrote `rows` rows and ended with `result`: a file is
/// renamed into place when a row was written, else abandoned (standard output is
/// flushed); the run's own error comes first.
fn finish_rows<T>(out: Output, to_file: bool, rows: usize, result: CliResult<T>) -> CliResult<T> {
    if to_file && rows == 0 {
        out.abandon();
        return result;
    }
    let written = out.finish();
    let value = result?;
    written?;
    Ok(value)
}

/// The waypoints in turn, a row each (counted in `rows`). The tracker falling silent or
/// its stream ending at a waypoint after the first (in its loop, or before the waypoint's
/// first measurement, when there is no row for it) ends the trace there.
fn follow(
    args: &TraceArgs,
    path: &[Waypoint],
    fb: &mut feedback::Feedback,
    out: &mut Output,
    rows: &mut usize,
    mut log: Option<&mut SampleLog>,
    cancel: &AtomicBool,
) -> CliResult<TraceEnd> {
    let tolerance_m = args.tolerance_mm * 1e-3;
    let e = out.error();
    writeln!(out.writer(), "{TRACE_HEADER}").map_err(e)?;
    let goto = GotoOptions {
        timeout_s: args.timeout,
        ..GotoOptions::default()
    };
    let mut missed = 0;
    for (k, w) in path.iter().enumerate() {
        if live::cancelled(cancel) {
            return Err(CliError::Failed(format!(
                "trace: interrupted (Ctrl-C) before waypoint {} of {}",
                k + 1,
                path.len()
            )));
        }
        let r = match feedback::close(
            fb,
            w.tip_m,
            tolerance_m,
            args.max_moves as usize,
            goto,
            log.as_deref_mut(),
            |_, _| (),
        ) {
            Ok((r, ())) => r,
            // nothing measured at this waypoint, but the trace has rows: it ends as a
            // loop ends when the tracker stops
            Err(CliError::Track(e)) if k > 0 => match LoopOutcome::of_tracker_error(&e) {
                Some(outcome) => {
                    let what = e.tracker_stop().unwrap_or_default();
                    return Ok(TraceEnd {
                        missed,
                        stop: Some(TrackerStop {
                            waypoint: k + 1,
                            outcome,
                            message: outcome
                                .describe_tracker_stop(&what, "before the waypoint's first measurement"),
                        }),
                    });
                }
                None => return Err(CliError::Track(e)),
            },
            Err(e) => return Err(e),
        };
        missed += usize::from(!r.reached);
        let e = out.error();
        let w_out = out.writer();
        writeln!(
            w_out,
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
        .and_then(|()| w_out.flush())
        .map_err(e)?;
        *rows += 1;
        if r.outcome.is_tracker_stop() {
            return Ok(TraceEnd {
                missed,
                stop: Some(TrackerStop {
                    waypoint: k + 1,
                    outcome: r.outcome,
                    message: r.message(),
                }),
            });
        }
    }
    Ok(TraceEnd { missed, stop: None })
}
