//! The tip feedback of `goto --xyz --feedback` and `trace` (issue 16): the boards with
//! their optional plant, the tip source, and the closed loop of `cable_track` driving the
//! boards through the driver.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use cable_core::IkSolver;
use cable_serial::driver::{GotoOptions, Robot, Update};
use cable_serial::protocol::Firmware;
use cable_track::closed_loop::{Actuator, LoopOptions, StreamMeter};
use cable_track::sample_log::SampleLog;
use cable_track::{FilterOptions, LoopReport, Registration, SimTrackerSettings, TipStream, TrackError};

use crate::cli::{FeedbackArgs, GotoArgs, LiveCalibrationArgs, PlantArgs, PortArgs, ReportFormat};
use crate::error::{CliError, CliResult};
use crate::live::{self, Live};
use crate::view::fmt_mm;

/// The default tolerance of a closed-loop move (mm): the controller's.
pub const DEFAULT_FEEDBACK_TOLERANCE_MM: f64 = 1.5;

/// The driver's goto tolerance before any move was seen (counts): half a move, rounded
/// up (docs/simulated-boards.md).
pub const DEFAULT_GOTO_TOLERANCE_COUNTS: i64 = 3;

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

/// The boards as the closed loop's actuator: a move is a goto of every board.
pub struct BoardActuator<'a> {
    robot: &'a mut Robot,
    options: GotoOptions,
    /// Board moves (200 ms each) sent so far.
    pub moves: u32,
    /// Time spent moving (s).
    pub elapsed_s: f64,
    /// The counts of the last move commanded.
    pub commanded: Option<Vec<i64>>,
}

impl std::fmt::Debug for BoardActuator<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BoardActuator")
            .field("moves", &self.moves)
            .finish()
    }
}

impl<'a> BoardActuator<'a> {
    /// The boards of `robot`, moved with `options`.
    pub fn new(robot: &'a mut Robot, options: GotoOptions) -> Self {
        Self {
            robot,
            options,
            moves: 0,
            elapsed_s: 0.0,
            commanded: None,
        }
    }
}

impl Actuator for BoardActuator<'_> {
    fn counts(&mut self) -> cable_track::Result<Vec<i64>> {
        Ok(self.robot.positions().into_iter().flatten().collect())
    }

    fn move_to(&mut self, counts: &[i64]) -> cable_track::Result<()> {
        let targets: Vec<Option<[i64; 3]>> = counts.chunks(3).map(|c| Some([c[0], c[1], c[2]])).collect();
        let mut report = |u: &Update| {
            if let Some(msg) = live::describe(u) {
                eprintln!("{msg}");
            }
        };
        let r = self
            .robot
            .goto_all(&targets, &self.options, &mut report)
            .map_err(|e| TrackError::Actuator(e.to_string()))?;
        self.moves += r.moves;
        self.elapsed_s += r.elapsed_s;
        self.commanded = Some(counts.to_vec());
        if r.outcome == cable_serial::driver::GotoOutcome::Cancelled {
            return Err(TrackError::Actuator("cancelled (Ctrl-C)".into()));
        }
        // A D.9 board's tendon coasts on after its last move ends: wait until no counter
        // changes, so that the counts the loop reads (and --samples-out keeps) are the
        // ones the tip is measured at. One still moving after --settle-timeout is
        // measured so, and said.
        if let Err(t) = self.robot.settle(&mut report) {
            live::warn_not_at_rest(&t, "the tip is measured while a tendon still moves");
        }
        Ok(())
    }
}

/// One closed-loop move of `fb`'s robot to `target` (m); every measurement goes to `log`
/// as it is made, so the log has it even when the loop then fails.
pub fn close(
    fb: &mut Feedback,
    target: [f64; 3],
    tolerance_m: f64,
    max_moves: usize,
    goto: GotoOptions,
    mut log: Option<&mut SampleLog>,
) -> CliResult<(LoopReport, u32, f64, Option<Vec<i64>>)> {
    let mut options = LoopOptions {
        max_moves,
        ..LoopOptions::default()
    };
    options.control.tolerance_m = tolerance_m;
    options.control.correction_switch_m = options.control.correction_switch_m.max(2.0 * tolerance_m);
    // a D.9 goto stops anywhere within its count tolerance: a smaller step would not move;
    // boards running cable-fw end exactly on the commanded counts
    let robot = &fb.live.robot;
    let count_exact = (0..robot.len()).all(|b| robot.firmware(b) == Some(Firmware::CableFw));
    options.control.min_move_counts = if count_exact {
        1.0
    } else {
        (goto.tolerance.unwrap_or(DEFAULT_GOTO_TOLERANCE_COUNTS) + 1) as f64
    };
    let mut actuator = BoardActuator::new(&mut fb.live.robot, goto);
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
    Ok((report, actuator.moves, actuator.elapsed_s, actuator.commanded))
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
    let open_loop = fb
        .solver
        .solve(&cable_core::IkTarget::position(xyz.into()), &current)
        .map_err(|e| CliError::Input(format!("--xyz: {e}")))?;
    let goto_options = GotoOptions {
        tolerance: args.tolerance,
        timeout_s: args.timeout,
        force: args.force,
        ..GotoOptions::default()
    };
    let max_moves = args.max_moves.unwrap_or(30) as usize;
    let mut log = sample_log(&fb, &args.feedback_args, &args.calibration, spec, &[])?;
    let closed = close(&mut fb, xyz, tolerance_m, max_moves, goto_options, log.as_mut());
    let (r, moves, elapsed_s, commanded) = commit_log(log, closed)?;
    let positions = fb.live.robot.positions();
    let tip = fb.live.robot.tip().and_then(Result::ok).map(|v| [v.x, v.y, v.z]);
    let model_error = tip.map(|t| cable_track::closed_loop::distance(t, xyz));
    let target_counts: Vec<[i64; 3]> = commanded
        .unwrap_or_else(|| positions.iter().flatten().copied().collect())
        .chunks(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    // the keys of an open-loop goto that say how far the tendons ended from their last
    // commanded counts, and which firmware each board runs
    let position_error_counts: Vec<[i64; 3]> = target_counts
        .iter()
        .zip(&positions)
        .map(|(t, p)| [t[0] - p[0], t[1] - p[1], t[2] - p[2]])
        .collect();
    let firmware: Vec<_> = (0..positions.len()).map(|b| fb.live.robot.firmware(b)).collect();
    match args.format.format {
        ReportFormat::Json => {
            let v = serde_json::json!({
                "reached": r.reached,
                "position": positions,
                "position_error_counts": position_error_counts,
                "firmware": firmware,
                "target_counts": target_counts,
                "target_m": xyz,
                "ik_converged": open_loop.converged,
                "ik_residual_m": open_loop.residual,
                "planned_tip_m": [open_loop.tip.x, open_loop.tip.y, open_loop.tip.z],
                "tip_m": tip,
                "tip_error_m": model_error,
                "tip_tolerance_m": tolerance_m,
                "moves": moves,
                "elapsed_s": elapsed_s,
                "error_m": r.error_m,
                "tip_measured_m": r.tip_measured_m,
                "iterations": r.iterations,
                "outcome": r.outcome.name(),
                "message": r.message(),
            });
            println!("{v}");
        }
        ReportFormat::Text => {
            println!(
                "{}: positions {positions:?} after {} iteration(s) ({moves} board moves in {elapsed_s:.1} s)",
                r.message(),
                r.iterations
            );
            println!("target   {}", fmt_mm(xyz));
            println!(
                "measured {}  ({:.2} mm from the target, tolerance {:.2} mm)",
                fmt_mm(r.tip_measured_m),
                r.error_m * 1e3,
                tolerance_m * 1e3
            );
            if let (Some(t), Some(e)) = (tip, model_error) {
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
