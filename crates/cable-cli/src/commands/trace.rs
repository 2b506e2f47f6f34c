//! `cable-cli trace`: follow a path of tip waypoints in closed loop, one closed-loop
//! move per waypoint, recording the measured error at each.

use std::io::Write;

use cable_serial::driver::GotoOptions;
use cable_track::waypoints::{read_path, TRACE_HEADER};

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
    writeln!(out, "{TRACE_HEADER}").map_err(CliError::output(target.clone()))?;
    let goto = GotoOptions {
        timeout_s: args.timeout,
        ..GotoOptions::default()
    };
    let mut missed = 0;
    for w in &path {
        if live::cancelled(&cancel) {
            break;
        }
        let (r, _, _, _) = feedback::close(&mut fb, w.tip_m, tolerance_m, args.max_moves as usize, goto)?;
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
        .map_err(CliError::output(target.clone()))?;
    }
    drop(fb.stream);
    fb.live.robot.close()?;
    if missed == 0 {
        Ok(())
    } else {
        Err(CliError::Failed(format!(
            "trace: {missed} of {} waypoint(s) not reached within {} mm",
            path.len(),
            args.tolerance_mm
        )))
    }
}
