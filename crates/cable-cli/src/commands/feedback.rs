//! The tip feedback of `goto --xyz --feedback` and `trace` (issue 16): the boards with
//! their optional plant, the tip source, and the closed loop of `cable_track` driving the
//! boards through the driver.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use cable_core::IkSolver;
use cable_serial::driver::{GotoOptions, SettleTimeout, Update};
use cable_track::board_loop::{self, BoardActuator, FeedbackGotoSummary, OpenLoopPlan};
use cable_track::closed_loop::StreamMeter;
use cable_track::sample_log::SampleLog;
use cable_track::{FilterOptions, LoopReport, Registration, SimTrackerSettings, TipStream, TrackError};

use crate::cli::{FeedbackArgs, GotoArgs, LiveCalibrationArgs, PlantArgs, PortArgs, ReportFormat};
use crate::error::{CliError, CliResult};
use crate::live::{self, Live};
use crate::view::fmt_mm;

pub use cable_track::board_loop::DEFAULT_FEEDBACK_TOLERANCE_MM;

/// The boards, the model's solver and the open tip source.
#[derive(Debug)]
pub struct Feedback {
    /// The boards (dropped after the stream: fields drop in order, the stream first).
    pub stream: TipStream,
    /// The filter of a measurement.
    pub filter: FilterOptions,
    /// The model's inverse kinematics with its limits and coverage.
    pub solver: Box<IkSolver<f64>>,
    /// The robot.
    pub live: Live,
}

/// The simulated tracker of `--tracker-*`.
pub fn tracker_settings(args: &PlantArgs) -> SimTrackerSettings {
    SimTrackerSettings {
        noise_mm: args.tracker_noise_mm,
        rate_hz: args.tracker_rate_hz,
        latency_ms: args.tracker_latency_ms,
        ..SimTrackerSettings::default()
    }
}

/// The calibration of `--plant`, if given.
/// (Boxed: a robot with kernel models is large for a debug build's stack.)
pub fn plant(args: &PlantArgs) -> CliResult<Option<Box<cable_core::Robot<f64>>>> {
    let Some(path) = &args.plant else {
        return Ok(None);
    };
    let file = cable_io::CalibrationFile::load(path)?;
    Ok(Some(Box::new(file.to_robot(&path.display().to_string())?)))
}

/// Opens the boards (with `--plant` for built-in ones) and the tip source `spec`.
pub fn open(
    ports: &PortArgs,
    calib: &LiveCalibrationArgs,
    spec: &str,
    args: &FeedbackArgs,
    cancel: Arc<AtomicBool>,
) -> CliResult<Feedback> {
    let live = live::open_with_plant(ports, calib, plant(&args.plant)?, cancel)?;
    let robot = live
        .robot
        .calibration()
        .ok_or_else(|| CliError::Input("--feedback needs the model: give --calib FILE".into()))?;
    let solver = match &calib.calib {
        Some(path) => {
            let file = cable_io::CalibrationFile::load(path)?;
            cable_calib::ik::solver(&file, &path.display().to_string())?
        }
        None => Box::new(IkSolver::new(robot)),
    };
    let registration = args.registration.as_deref().map(Registration::load).transpose()?;
    let stream = TipStream::open(
        spec,
        live.true_tip(),
        &tracker_settings(&args.plant),
        registration,
    )?;
    Ok(Feedback {
        stream,
        filter: FilterOptions {
            settle_s: args.settle,
            samples: args.samples as usize,
            silence_s: args.tracker_timeout,
        },
        solver,
        live,
    })
}

/// The `--samples-out` log of `fb`'s robot, if asked for: refused before anything moves
/// when the file names one of the command's inputs, or holds something else.
pub fn sample_log(
    fb: &Feedback,
    args: &FeedbackArgs,
    calib: &LiveCalibrationArgs,
    spec: &str,
    other_inputs: &[&std::path::Path],
) -> CliResult<Option<SampleLog>> {
    let Some(path) = &args.samples_out else {
        return Ok(None);
    };
    cable_io::output_file::refuse_output_naming_input(path, &inputs(args, calib, spec, other_inputs))?;
    let channels = 3 * fb.live.robot.positions().len();
    Ok(Some(SampleLog::open(path, channels)?))
}

/// The files a closed-loop command reads, which none of its outputs may name: `other`
/// (a path of waypoints), the calibration, the plant, the registration and a replayed tip
/// stream.
pub fn inputs<'a>(
    args: &'a FeedbackArgs,
    calib: &'a LiveCalibrationArgs,
    spec: &'a str,
    other: &[&'a std::path::Path],
) -> Vec<&'a std::path::Path> {
    let mut inputs: Vec<&std::path::Path> = other.to_vec();
    inputs.extend(calib.calib.as_deref());
    inputs.extend(args.plant.plant.as_deref());
    inputs.extend(args.registration.as_deref());
    if !spec.contains("://") && spec != "-" && spec != "sim" {
        inputs.push(std::path::Path::new(spec));
    }
    inputs
}

/// Writes the log of a run that ended with `result` (rows are kept whatever ended the
/// run: a failure, Ctrl-C); the run's own error comes first.
pub fn commit_log<T>(log: Option<SampleLog>, result: CliResult<T>) -> CliResult<T> {
    let Some(log) = log else {
        return result;
    };
    let written = log.commit();
    match &written {
        Ok(n) if *n > 0 => eprintln!(
            "{n} tip sample(s) appended to {} ({} rows now)",
            log.path().display(),
            log.existing() + n
        ),
        Ok(_) => eprintln!("no tip samples measured: {} not written", log.path().display()),
        Err(_) => {}
    }
    let value = result?;
    written.map_err(|e| match e {
        // the file was checked when the log opened: a failure now is a failed write
        TrackError::File(e) => CliError::from_write(e),
        other => CliError::from(other),
    })?;
    Ok(value)
}

/// One closed-loop move of `fb`'s robot to `target` (m); every measurement goes to `log`
/// as it is made, so the log has it even when the loop then fails. Returns the loop's
/// report and, from `summarise`, what the actuator knows of the moves.
pub fn close<T>(
    fb: &mut Feedback,
    target: [f64; 3],
    tolerance_m: f64,
    max_moves: usize,
    goto: GotoOptions,
    mut log: Option<&mut SampleLog>,
    summarise: impl FnOnce(&LoopReport, &BoardActuator<'_>) -> T,
) -> CliResult<(LoopReport, T)> {
    let options = board_loop::loop_options(&fb.live.robot, tolerance_m, max_moves, &goto);
    let mut observe = |u: &Update| {
        if let Some(msg) = live::describe(u) {
            eprintln!("{msg}");
        }
    };
    let mut not_at_rest =
        |t: &SettleTimeout| live::warn_not_at_rest(t, "the tip is measured while a tendon still moves");
    let mut actuator = BoardActuator::new(&mut fb.live.robot, goto, &mut observe, &mut not_at_rest);
    let mut meter = StreamMeter {
        stream: &fb.stream,
        filter: fb.filter,
    };
    let report = cable_track::close_loop(
        &fb.solver,
        target,
        &mut actuator,
        &mut meter,
        &options,
        &mut |it| {
            eprintln!(
                "measured {} ({:.2} mm from the target) at {:?}",
                fmt_mm(it.tip_measured_m),
                it.error_m * 1e3,
                it.counts
            );
            if let Some(log) = log.as_deref_mut() {
                log.push(it);
            }
        },
    )?;
    let summary = summarise(&report, &actuator);
    Ok((report, summary))
}

/// `goto --xyz X,Y,Z --feedback SOURCE`.
pub fn goto(args: &GotoArgs, xyz: [f64; 3], spec: &str) -> CliResult {
    let cancel = live::cancel_flag();
    let mut fb = open(&args.ports, &args.calibration, spec, &args.feedback_args, cancel)?;
    let tolerance_m = args.tolerance_mm.unwrap_or(DEFAULT_FEEDBACK_TOLERANCE_MM) * 1e-3;
    if !(tolerance_m > 0.0) {
        return Err(CliError::Input(
            "--tolerance-mm: a closed loop needs a positive tolerance".into(),
        ));
    }
    let current: Vec<f64> = fb
        .live
        .robot
        .positions()
        .iter()
        .flatten()
        .map(|&p| p as f64)
        .collect();
    // the open-loop solution, reported beside the closed loop's result
    let plan =
        OpenLoopPlan::solve(&fb.solver, xyz, &current).map_err(|e| CliError::Input(format!("--xyz: {e}")))?;
    let goto_options = GotoOptions {
        tolerance: args.tolerance,
        timeout_s: args.timeout,
        force: args.force,
        ..GotoOptions::default()
    };
    let max_moves = args.max_moves.unwrap_or(30) as usize;
    let mut log = sample_log(&fb, &args.feedback_args, &args.calibration, spec, &[])?;
    let closed = close(
        &mut fb,
        xyz,
        tolerance_m,
        max_moves,
        goto_options,
        log.as_mut(),
        |_, a| (a.moves, a.elapsed_s, a.commanded.clone()),
    );
    let (r, (moves, elapsed_s, commanded)) = commit_log(log, closed)?;
    let s = FeedbackGotoSummary::new(&fb.live.robot, xyz, plan, &r, moves, elapsed_s, commanded);
    match args.format.format {
        ReportFormat::Json => {
            println!(
                "{}",
                serde_json::to_string(&s).map_err(|e| CliError::Failed(e.to_string()))?
            );
        }
        ReportFormat::Text => {
            println!(
                "{}: positions {:?} after {} iteration(s) ({} board moves in {:.1} s)",
                s.message, s.position, s.iterations, s.moves, s.elapsed_s
            );
            println!("target   {}", fmt_mm(xyz));
            println!(
                "measured {}  ({:.2} mm from the target, tolerance {:.2} mm)",
                fmt_mm(s.tip_measured_m),
                s.error_m * 1e3,
                tolerance_m * 1e3
            );
            if let (Some(t), Some(e)) = (s.tip_m, s.tip_error_m) {
                println!("model    {}  ({:.2} mm from the target)", fmt_mm(t), e * 1e3);
            }
        }
    }
    drop(fb.stream);
    live::close(fb.live.robot)?;
    if r.reached {
        Ok(())
    } else {
        Err(CliError::Failed(format!(
            "goto --xyz {xyz:?} --feedback {spec}: {} (measured {:.2} mm from the target after {} \
             iteration(s), tolerance {:.2} mm)",
            r.message(),
            r.error_m * 1e3,
            r.iterations,
            tolerance_m * 1e3
        )))
    }
}
