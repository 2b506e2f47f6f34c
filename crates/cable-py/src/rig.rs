//! The boards of one robot from Python (`cable.connect` -> `cable.Rig`): a thin layer over
//! cable-serial's driver, session files, recorder and simulated boards, the same pieces
//! `cable-cli` uses. Every wait releases the GIL (`Python::detach`) and checks for
//! Ctrl-C every 50 ms; a KeyboardInterrupt sets the driver's cancel flag, so that, as in
//! the CLI, nothing more is sent, the move in flight ends and the session is saved
//! before the interrupt is raised.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use cable_core::IkSolver;
use cable_io::calibration::{CalibrationFile, SectionEntry, FORMAT};
use cable_serial::driver::SettleTimeout;
use cable_serial::driver::{GotoOptions, GotoOutcome, Options, Reading, Robot, Update};
use cable_serial::goto_summary::{BoardGoto, XyzPlan};
use cable_serial::recorder::Recorder;
use cable_serial::session::SessionStore;
use cable_serial::sim::{self, SimBoards, SimConfig};
use pyo3::prelude::*;

use cable_track::board_loop::{self, BoardActuator, FeedbackGotoSummary, OpenLoopPlan};
use cable_track::closed_loop::StreamMeter;
use cable_track::sample_log::SampleLog;
use cable_track::sim_tracker::TruthFn;
use cable_track::{FilterOptions, Registration, SimTrackerSettings, TipStream};

use crate::errors::{
    calib_error, io_error, rig_error, sim_error, track_error, ArgumentTypeError, CommandError, RigError,
};

/// Ctrl-C while the GIL is released: checked at most every 50 ms from the observer of a
/// blocking driver call; the first KeyboardInterrupt (or other exception a signal
/// handler raised) is kept and the cancel flag set.
struct Signals {
    cancel: Arc<AtomicBool>,
    last: Instant,
    raised: Option<PyErr>,
}

impl Signals {
    fn new(cancel: &Arc<AtomicBool>) -> Self {
        cancel.store(false, Ordering::Release);
        Self {
            cancel: Arc::clone(cancel),
            last: Instant::now(),
            raised: None,
        }
    }

    fn poll(&mut self) {
        if self.raised.is_some() || self.last.elapsed() < Duration::from_millis(50) {
            return;
        }
        self.last = Instant::now();
        if let Err(e) = Python::attach(|py| py.check_signals()) {
            self.raised = Some(e);
            self.cancel.store(true, Ordering::Release);
        }
    }

    fn interrupted(&self) -> bool {
        self.raised.is_some()
    }

    /// The result, unless a signal raised meanwhile: then its exception.
    fn finish<T>(self, r: PyResult<T>) -> PyResult<T> {
        match self.raised {
            Some(e) => Err(e),
            None => r,
        }
    }
}

/// The open robot and what came with it.
#[derive(Debug)]
struct Inner {
    /// The driver (dropped before the simulated boards it talks to).
    robot: Robot,
    /// The calibration file, for inverse kinematics, and its name.
    file: Option<(CalibrationFile, String)>,
    /// The inverse-kinematics solver, built on first use (about 125 KB).
    solver: Option<Box<IkSolver<f64>>>,
    /// The time of the last line received (s since open).
    last_t: f64,
    /// The state after the last line, shared with [`RigCore::latest`].
    latest: Latest,
    /// Simulated boards started for this robot, if any.
    sims: Option<SimBoards>,
}

impl Inner {
    /// Takes every update already received (nothing waits).
    fn drain(&mut self) -> Result<(), cable_serial::Error> {
        while let Some(u) = self.robot.next_update(0.0)? {
            note(&self.latest, &u);
            if let Update::Sample(r) = u {
                self.last_t = r.t;
            }
        }
        Ok(())
    }

    fn state(&self, t: f64) -> State {
        let counts = (0..self.robot.len())
            .map(|b| self.robot.counts(b).unwrap_or_default())
            .collect();
        let tip = self.robot.tip().and_then(Result::ok).map(|v| [v.x, v.y, v.z]);
        (t, counts, self.robot.positions(), tip)
    }
}

/// `(t_s, counts, position, tip_m)`: the robot's state after a line.
type State = (f64, Vec<[i16; 3]>, Vec<[i64; 3]>, Option<[f64; 3]>);

/// The state after the last line received by any call (a goto's observer included), for
/// a viewer that draws the latest state while a command runs: it never waits for the
/// driver.
#[derive(Debug, Clone, Default)]
struct Snapshot {
    /// Lines received since open.
    lines: u64,
    /// When the last line was received (s since 1970, the host's clock).
    received_unix_s: f64,
    t: f64,
    counts: Vec<[i16; 3]>,
    position: Vec<[i64; 3]>,
    tip: Option<[f64; 3]>,
}

impl Snapshot {
    fn note(&mut self, r: &Reading) {
        if self.counts.len() <= r.board {
            self.counts.resize(r.board + 1, [0; 3]);
            self.position.resize(r.board + 1, [0; 3]);
        }
        self.lines += 1;
        self.received_unix_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        self.t = r.t;
        self.counts[r.board] = r.counts;
        self.position[r.board] = r.position;
        self.tip = r.tip;
    }
}

/// The shared [`Snapshot`].
type Latest = Arc<Mutex<Snapshot>>;

/// The snapshot of a robot just opened.
fn opened(robot: &Robot) -> Latest {
    let counts = (0..robot.len())
        .map(|b| robot.counts(b).unwrap_or_default())
        .collect();
    let tip = robot.tip().and_then(Result::ok).map(|v| [v.x, v.y, v.z]);
    Arc::new(Mutex::new(Snapshot {
        counts,
        position: robot.positions(),
        tip,
        t: robot.elapsed(),
        ..Snapshot::default()
    }))
}

fn note(latest: &Latest, u: &Update) {
    if let Update::Sample(r) = u {
        latest.lock().unwrap_or_else(|p| p.into_inner()).note(r);
    }
}

/// The synthetic calibration of simulated boards without one, as a calibration file:
/// [`sim::demo_robot`], marked synthetic.
fn demo_file(n: usize) -> Result<CalibrationFile, String> {
    let robot = sim::demo_robot(n).map_err(|e| e.to_string())?;
    let names = ["base", "middle", "distal"];
    let sections = robot
        .sections()
        .enumerate()
        .map(|(j, s)| SectionEntry::from_core(names[names.len() - n + j], s, true, None))
        .collect();
    Ok(CalibrationFile {
        format: FORMAT.to_string(),
        version: 1,
        name: Some("synthetic (simulated boards)".into()),
        description: Some("cable_serial::sim::demo_robot: counts 0..100, not a fit".into()),
        section_offset_rad: Some(robot.section_offset()),
        sections,
    })
}

/// The silence timeout (s) of simulated boards that emulate a firmware (`thesis`, ...).
const EMULATED_SILENCE_TIMEOUT_S: f64 = 5.0;

/// The boards of one robot. Private: use `cable.connect`.
#[pyclass(name = "RigCore", module = "cable._cable", frozen)]
#[derive(Debug)]
pub(crate) struct RigCore {
    inner: Mutex<Option<Inner>>,
    cancel: Arc<AtomicBool>,
    latest: Latest,
    ports: Vec<String>,
    calibration_json: Option<String>,
    kind: Option<String>,
    /// What the waits for rest that gave up said (one message per board still moving),
    /// until `take_settle_warnings` hands them to `cable.Rig`, which warns.
    settle_warnings: Mutex<Vec<String>>,
}

impl RigCore {
    fn lock(&self) -> MutexGuard<'_, Option<Inner>> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Keeps what a wait for rest that gave up says, for `take_settle_warnings`.
    fn note_settle(&self, r: Result<(), SettleTimeout>, then: &str) {
        if let Err(t) = r {
            let mut w = self.settle_warnings.lock().unwrap_or_else(|p| p.into_inner());
            w.extend(t.boards.iter().map(|b| format!("{b}: {then}")));
        }
    }
}

/// What follows from a board still moving when the session is saved.
const SAVED_WHILE_MOVING: &str =
    "the session was saved while it still moved, so the next program may see the \
                                  rest of this coast as pulses with no move in flight (a board or emulator \
                                  running slow: raise settle_timeout_s)";

fn closed() -> PyErr {
    RigError::new_err("the rig is closed")
}

fn goto_options(tolerance: Option<i64>, timeout_s: f64, force: bool) -> PyResult<GotoOptions> {
    if !(timeout_s.is_finite() && timeout_s > 0.0) {
        return Err(crate::errors::DomainError::new_err((
            format!("timeout_s must be a positive number of seconds, not {timeout_s}"),
            None::<usize>,
            None::<usize>,
        )));
    }
    if let Some(t) = tolerance.filter(|&t| t < 0) {
        return Err(crate::errors::DomainError::new_err((
            format!("tolerance must be >= 0 counts, not {t}"),
            None::<usize>,
            None::<usize>,
        )));
    }
    Ok(GotoOptions {
        tolerance,
        timeout_s,
        force,
        ..GotoOptions::default()
    })
}

#[pymethods]
impl RigCore {
    /// RigCore(ports, calib_json, calib_source, sim_boards, firmware, silence_timeout_s, settle_timeout_s, open_timeout_s, plant_json, plant_source)
    /// --
    ///
    /// Opens the boards (see `cable.connect`).
    #[new]
    #[pyo3(signature = (ports, calib_json, calib_source, sim_boards, firmware, silence_timeout_s=1.0, settle_timeout_s=15.0, open_timeout_s=3.0, plant_json=None, plant_source=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        ports: Option<Vec<String>>,
        calib_json: Option<String>,
        calib_source: String,
        sim_boards: Option<usize>,
        firmware: String,
        silence_timeout_s: f64,
        settle_timeout_s: f64,
        open_timeout_s: f64,
        plant_json: Option<String>,
        plant_source: Option<String>,
    ) -> PyResult<Self> {
        let plant_source = plant_source.unwrap_or_else(|| "<plant>".into());
        for (name, v) in [
            ("settle_timeout_s", settle_timeout_s),
            ("open_timeout_s", open_timeout_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(crate::errors::DomainError::new_err((
                    format!("{name} must be a positive number of seconds, not {v}"),
                    None::<usize>,
                    None::<usize>,
                )));
            }
        }
        let file = match &calib_json {
            Some(text) => Some(CalibrationFile::parse(text, &calib_source).map_err(io_error)?),
            None => None,
        };
        let calibration = match &file {
            Some(f) => Some(f.to_robot(&calib_source).map_err(io_error)?),
            None => None,
        };
        let cancel = Arc::new(AtomicBool::new(false));
        let ports = ports.unwrap_or_default();
        let plant = match &plant_json {
            Some(text) => Some(
                CalibrationFile::parse(text, &plant_source)
                    .and_then(|f| f.to_robot(&plant_source))
                    .map_err(io_error)?,
            ),
            None => None,
        };
        if !ports.is_empty() {
            if plant.is_some() {
                return Err(ArgumentTypeError::new_err((
                    "plant is the truth of simulated boards: with ports the boards are real (or start them \
                     with `cable-cli sim --plant FILE`)",
                    None::<usize>,
                    None::<usize>,
                )));
            }
            if sim_boards.is_some() {
                return Err(ArgumentTypeError::new_err((
                    "sim_boards is for simulated boards: with ports the boards are the ports",
                    None::<usize>,
                    None::<usize>,
                )));
            }
            let options = Options {
                cancel: Arc::clone(&cancel),
                session: Some(SessionStore::from_env()),
                open_timeout_s,
                silence_timeout_s,
                settle_timeout_s,
                ..Options::default()
            };
            let robot = py
                .detach(|| Robot::open(&ports, calibration, options))
                .map_err(rig_error)?;
            let latest = opened(&robot);
            let inner = Inner {
                robot,
                file: file.map(|f| (f, calib_source)),
                solver: None,
                last_t: 0.0,
                latest: Arc::clone(&latest),
                sims: None,
            };
            return Ok(Self {
                inner: Mutex::new(Some(inner)),
                cancel,
                latest,
                ports,
                calibration_json: calib_json,
                kind: None,
                settle_warnings: Mutex::new(Vec::new()),
            });
        }
        let n = match (sim_boards, &calibration) {
            (Some(n), Some(c)) if n != c.len() => {
                return Err(CommandError::new_err(format!(
                    "sim_boards={n}: the calibration has {} section(s), one per board",
                    c.len()
                )))
            }
            (Some(n), _) => n,
            (None, Some(c)) => c.len(),
            (None, None) => 1,
        };
        let (file, source) = match file {
            Some(f) => (f, calib_source),
            None => (
                demo_file(n).map_err(|e| CommandError::new_err(format!("sim_boards={n}: {e}")))?,
                "<synthetic calibration of the simulated boards>".to_string(),
            ),
        };
        let calibration = file.to_robot(&source).map_err(io_error)?;
        let json = file.to_json();
        let truth = match plant {
            Some(p) if p.len() != n => {
                return Err(CommandError::new_err(format!(
                    "plant: {plant_source} has {} section(s) but the robot has {n} board(s): one per section",
                    p.len()
                )))
            }
            Some(p) => p,
            None => calibration,
        };
        let sims = sim::spawn_kind(&firmware, n, Some(truth), &SimConfig::default(), None, &[])
            .map_err(sim_error)?;
        let paths = sims.paths();
        // An emulated firmware runs slower than real time on a loaded machine: its
        // silence is not a fault until it lasts a few seconds.
        let silence_timeout_s = match sims.builtin() {
            Some(_) => silence_timeout_s,
            None => silence_timeout_s.max(EMULATED_SILENCE_TIMEOUT_S),
        };
        let options = Options {
            cancel: Arc::clone(&cancel),
            session: None,
            open_timeout_s,
            silence_timeout_s,
            settle_timeout_s,
            ..Options::default()
        };
        let robot = py
            .detach(|| Robot::open(&paths, Some(calibration), options))
            .map_err(rig_error)?;
        let latest = opened(&robot);
        let kind = Some(sims.kind().to_string());
        Ok(Self {
            inner: Mutex::new(Some(Inner {
                robot,
                file: Some((file, source)),
                solver: None,
                last_t: 0.0,
                latest: Arc::clone(&latest),
                sims: Some(sims),
            })),
            cancel,
            latest,
            ports: paths,
            calibration_json: Some(json),
            kind,
            settle_warnings: Mutex::new(Vec::new()),
        })
    }

    /// The ports, base to tip (the simulated boards' pseudo-terminals without ports).
    #[getter]
    fn ports(&self) -> Vec<String> {
        self.ports.clone()
    }

    /// The kind of simulated boards (`builtin`, `thesis`, ...), or None on real ports.
    #[getter]
    fn sim_kind(&self) -> Option<String> {
        self.kind.clone()
    }

    /// The calibration file's JSON text, or None.
    #[getter]
    fn calibration_json(&self) -> Option<String> {
        self.calibration_json.clone()
    }

    /// take_settle_warnings() -> list[str]: what the waits for rest since the last call
    /// gave up on (one message per board still moving), emptied.
    fn take_settle_warnings(&self) -> Vec<String> {
        std::mem::take(&mut *self.settle_warnings.lock().unwrap_or_else(|p| p.into_inner()))
    }

    /// Whether the boards are closed.
    #[getter]
    fn closed(&self) -> bool {
        self.lock().is_none()
    }

    /// The kinds of simulated board there are (`cable_serial::sim::KINDS`).
    #[staticmethod]
    fn sim_kinds() -> Vec<&'static str> {
        sim::KINDS.to_vec()
    }

    /// demo_calibration_json(n): the synthetic calibration simulated boards follow
    /// without one (`cable_serial::sim::demo_robot`), as calibration-file JSON.
    #[staticmethod]
    fn demo_calibration_json(n: usize) -> PyResult<String> {
        demo_file(n)
            .map(|f| f.to_json())
            .map_err(|e| CommandError::new_err(format!("{n} simulated boards: {e}")))
    }

    /// sample() -> (t_s, counts, position, tip_m): the latest state.
    fn sample(&self, py: Python<'_>) -> PyResult<State> {
        py.detach(|| {
            let mut g = self.lock();
            let inner = g.as_mut().ok_or_else(closed)?;
            inner.drain().map_err(rig_error)?;
            Ok(inner.state(inner.last_t))
        })
    }

    /// next_sample(timeout_s) -> state or None: the state after the next line received,
    /// waiting at most `timeout_s` (None: no line came).
    fn next_sample(&self, py: Python<'_>, timeout_s: f64) -> PyResult<Option<State>> {
        let mut signals = Signals::new(&self.cancel);
        let r = py.detach(|| {
            let mut g = self.lock();
            let inner = g.as_mut().ok_or_else(closed)?;
            let deadline = Instant::now() + Duration::from_secs_f64(timeout_s.max(0.0));
            loop {
                let u = inner.robot.next_update(0.05).map_err(rig_error)?;
                if let Some(u) = &u {
                    note(&inner.latest, u);
                }
                if let Some(Update::Sample(r)) = u {
                    inner.last_t = r.t;
                    return Ok(Some(inner.state(r.t)));
                }
                signals.poll();
                if signals.interrupted() || Instant::now() >= deadline {
                    return Ok(None);
                }
            }
        });
        signals.finish(r)
    }

    /// goto(board, position, xyz, tolerance, tolerance_mm, timeout_s, force) ->
    /// (summary JSON, failure message or None, timed out)
    #[pyo3(signature = (board, position, xyz, tolerance, tolerance_mm, timeout_s, force))]
    #[allow(clippy::too_many_arguments)]
    fn goto(
        &self,
        py: Python<'_>,
        board: Option<usize>,
        position: Option<[i64; 3]>,
        xyz: Option<[f64; 3]>,
        tolerance: Option<i64>,
        tolerance_mm: Option<f64>,
        timeout_s: f64,
        force: bool,
    ) -> PyResult<(String, Option<String>, bool)> {
        let options = goto_options(tolerance, timeout_s, force)?;
        let mut signals = Signals::new(&self.cancel);
        let r = py.detach(|| {
            let mut g = self.lock();
            let inner = g.as_mut().ok_or_else(closed)?;
            let latest = Arc::clone(&inner.latest);
            let mut obs = |u: &Update| {
                note(&latest, u);
                signals.poll();
            };
            let r = match (position, xyz) {
                (Some(target), None) => {
                    let n = inner.robot.len();
                    let board = match board {
                        Some(b) if b < n => b,
                        Some(b) => {
                            return Err(CommandError::new_err(format!(
                                "board={b}: the robot has {n} board{} (numbered from 0)",
                                if n == 1 { "" } else { "s" }
                            )))
                        }
                        None if n == 1 => 0,
                        None => {
                            return Err(CommandError::new_err(format!(
                                "board is required: the robot has {n} boards (0 at the base to {} at the tip)",
                                n - 1
                            )))
                        }
                    };
                    let r = inner.robot.goto(board, target, &options, &mut obs).map_err(rig_error)?;
                    self.note_settle(inner.robot.settle(&mut obs), SAVED_WHILE_MOVING);
                    inner.robot.save_session().map_err(rig_error)?;
                    let tip = inner.robot.tip().and_then(Result::ok).map(|v| [v.x, v.y, v.z]);
                    let s = BoardGoto::new(&r, board, target, tip);
                    let failure = (!s.reached).then(|| {
                        let outcome = match r.outcome {
                            GotoOutcome::TimedOut => format!("timed out after {timeout_s} s"),
                            GotoOutcome::Cancelled => "cancelled".into(),
                            GotoOutcome::Stalled { board, tendon } => format!(
                                "board {board} tendon {} stalled (its moves change nothing: servo or encoder?)",
                                tendon + 1
                            ),
                            other => format!("{other:?}"),
                        };
                        format!(
                            "goto did not reach {target:?} on board {board}: {outcome}, at {:?}",
                            s.position
                        )
                    });
                    let json = serde_json::to_string(&s).unwrap_or_default();
                    (json, failure, r.outcome == GotoOutcome::TimedOut)
                }
                (None, Some(xyz)) => {
                    if board.is_some() {
                        return Err(ArgumentTypeError::new_err((
                            "board: a goto to xyz moves every board",
                            None::<usize>,
                            None::<usize>,
                        )));
                    }
                    let Some((file, source)) = &inner.file else {
                        return Err(CommandError::new_err("goto(xyz=...) needs a calibration (calib=FILE)"));
                    };
                    if inner.solver.is_none() {
                        inner.solver = Some(cable_calib::ik::solver(file, source).map_err(calib_error)?);
                    }
                    let calibration = *inner.robot.calibration().ok_or_else(closed)?;
                    let solver = inner.solver.as_deref().ok_or_else(closed)?;
                    let current = inner.robot.model_counts();
                    let plan = XyzPlan::solve(&calibration, solver, &current, xyz)
                        .map_err(|e| crate::errors::DomainError::new_err((format!("xyz: {e}"), None::<usize>, None::<usize>)))?;
                    let r = inner
                        .robot
                        .goto_all(&plan.goto_targets(), &options, &mut obs)
                        .map_err(rig_error)?;
                    self.note_settle(inner.robot.settle(&mut obs), SAVED_WHILE_MOVING);
                    inner.robot.save_session().map_err(rig_error)?;
                    let tip = inner.robot.tip().and_then(Result::ok).map(|v| [v.x, v.y, v.z]);
                    let s = plan.summary(&calibration, &r, tip, tolerance_mm);
                    let failure = if !s.tendons_reached {
                        Some(format!(
                            "goto --xyz {xyz:?}: the tendons did not reach the IK solution {:?} ({:?})",
                            s.target_counts, s.outcome
                        ))
                    } else if s.reached {
                        None
                    } else {
                        Some(match s.tip_error_m {
                            None => format!(
                                "goto --xyz {xyz:?}: the tip at the final positions {:?} cannot be computed",
                                s.position
                            ),
                            Some(e) if !plan.converged => format!(
                                "goto --xyz {xyz:?}: unreachable within the calibration's limits and coverage; \
                                 the closest point the inverse kinematics found is {:.1} mm from the target; the \
                                 tip ended {:.1} mm from the target (tolerance {:.2} mm)",
                                plan.residual_m * 1e3,
                                e * 1e3,
                                s.tip_tolerance_m * 1e3
                            ),
                            Some(e) => format!(
                                "goto --xyz {xyz:?}: the moves left the tip {:.2} mm from the target, beyond the \
                                 tolerance {:.2} mm (the tendons stopped within {:?} counts of the IK solution {:?})",
                                e * 1e3,
                                s.tip_tolerance_m * 1e3,
                                s.count_tolerance,
                                s.target_counts
                            ),
                        })
                    };
                    let json = serde_json::to_string(&s).unwrap_or_default();
                    (json, failure, s.outcome == GotoOutcome::TimedOut)
                }
                _ => {
                    return Err(ArgumentTypeError::new_err((
                        "goto: give position=(P1, P2, P3) or xyz=(X, Y, Z), not both",
                        None::<usize>,
                        None::<usize>,
                    )))
                }
            };
            Ok(r)
        });
        signals.finish(r)
    }

    /// goto_feedback(xyz, feedback, tolerance_mm, max_moves, tolerance, timeout_s, force,
    /// registration, samples_out) -> (summary JSON, failure message or None, samples
    /// appended): the closed loop of `cable-cli goto --xyz --feedback` (cable_track's, on
    /// these boards).
    #[pyo3(signature = (xyz, feedback, tolerance_mm, max_moves, tolerance, timeout_s, force, registration=None, samples_out=None))]
    #[allow(clippy::too_many_arguments)]
    fn goto_feedback(
        &self,
        py: Python<'_>,
        xyz: [f64; 3],
        feedback: String,
        tolerance_mm: f64,
        max_moves: usize,
        tolerance: Option<i64>,
        timeout_s: f64,
        force: bool,
        registration: Option<PathBuf>,
        samples_out: Option<PathBuf>,
    ) -> PyResult<(String, Option<String>, usize)> {
        if !(tolerance_mm.is_finite() && tolerance_mm > 0.0) {
            return Err(crate::errors::DomainError::new_err((
                format!("tolerance_mm: a closed loop needs a positive tolerance, not {tolerance_mm}"),
                None::<usize>,
                None::<usize>,
            )));
        }
        if max_moves == 0 {
            return Err(crate::errors::DomainError::new_err((
                "max_moves must be at least 1",
                None::<usize>,
                None::<usize>,
            )));
        }
        let options = goto_options(tolerance, timeout_s, force)?;
        let registration_path = registration.clone();
        let registration = registration
            .as_deref()
            .map(Registration::load)
            .transpose()
            .map_err(track_error)?;
        let mut signals = Signals::new(&self.cancel);
        let r = py.detach(|| {
            let mut g = self.lock();
            let inner = g.as_mut().ok_or_else(closed)?;
            let Some((file, source)) = &inner.file else {
                return Err(CommandError::new_err(
                    "goto(xyz=..., feedback=...) needs the model: a calibration (calib=FILE)",
                ));
            };
            if inner.solver.is_none() {
                inner.solver = Some(cable_calib::ik::solver(file, source).map_err(calib_error)?);
            }
            let truth: Option<TruthFn> = inner.sims.as_ref().and_then(|s| s.builtin()).map(|sim| {
                let sim = Arc::clone(sim);
                Arc::new(move || {
                    let v = sim.true_tip()?.ok()?;
                    Some([v.x, v.y, v.z])
                }) as TruthFn
            });
            let mut log = match &samples_out {
                Some(path) => {
                    // the inputs the log must not overwrite: the calibration file, the
                    // registration, a replayed tip stream
                    let mut inputs: Vec<&std::path::Path> = vec![std::path::Path::new(source.as_str())];
                    inputs.extend(registration_path.as_deref());
                    if !feedback.contains("://") && feedback != "-" && feedback != "sim" {
                        inputs.push(std::path::Path::new(feedback.as_str()));
                    }
                    cable_io::output_file::refuse_output_naming_input(path, &inputs)
                        .map_err(|e| CommandError::new_err(format!("samples_out: {e}")))?;
                    let channels = 3 * inner.robot.positions().len();
                    Some(SampleLog::open_as(path, channels, "samples_out").map_err(track_error)?)
                }
                None => None,
            };
            let stream = TipStream::open(&feedback, truth, &SimTrackerSettings::default(), registration)
                .map_err(track_error)?;
            let solver = inner.solver.as_deref().ok_or_else(closed)?;
            let current = inner.robot.model_counts();
            let plan = OpenLoopPlan::solve(solver, xyz, &current)
                .map_err(|e| crate::errors::DomainError::new_err((format!("xyz: {e}"), None::<usize>, None::<usize>)))?;
            let tolerance_m = tolerance_mm * 1e-3;
            let loop_options = board_loop::loop_options(&inner.robot, tolerance_m, max_moves, &options);
            let latest = Arc::clone(&inner.latest);
            let mut obs = |u: &Update| {
                note(&latest, u);
                signals.poll();
            };
            let mut unsettled = Vec::new();
            let mut not_at_rest = |t: &SettleTimeout| unsettled.push(t.clone());
            let mut actuator = BoardActuator::new(&mut inner.robot, options, &mut obs, &mut not_at_rest);
            let mut meter = StreamMeter {
                stream: &stream,
                filter: FilterOptions::default(),
            };
            let report = cable_track::close_loop(solver, xyz, &mut actuator, &mut meter, &loop_options, &mut |it| {
                if let Some(log) = log.as_mut() {
                    log.push(it);
                }
            });
            let (moves, elapsed_s, commanded) = (actuator.moves, actuator.elapsed_s, actuator.commanded.clone());
            drop(actuator);
            drop(stream);
            for t in unsettled {
                self.note_settle(Err(t), "the tip is measured while a tendon still moves");
            }
            let mut rest = |u: &Update| note(&latest, u);
            self.note_settle(inner.robot.settle(&mut rest), SAVED_WHILE_MOVING);
            inner.robot.save_session().map_err(rig_error)?;
            // the measurements are kept whatever ended the loop; its own error comes first
            let written = log.as_ref().map(SampleLog::commit).transpose();
            let report = report.map_err(track_error)?;
            let appended = written.map_err(track_error)?.unwrap_or(0);
            let s = FeedbackGotoSummary::new(&inner.robot, xyz, plan, &report, moves, elapsed_s, commanded);
            let failure = (!s.reached).then(|| {
                format!(
                    "goto(xyz={xyz:?}, feedback={feedback:?}): {} (measured {:.2} mm from the target after {} \
                     iteration(s), tolerance {:.2} mm)",
                    s.message,
                    s.error_m * 1e3,
                    s.iterations,
                    tolerance_mm
                )
            });
            let json = serde_json::to_string(&s).unwrap_or_default();
            Ok((json, failure, appended))
        });
        signals.finish(r)
    }

    /// send(commands, board, force): raw firmware commands, each after the previous ended.
    fn send(&self, py: Python<'_>, commands: String, board: Option<usize>, force: bool) -> PyResult<()> {
        let mut signals = Signals::new(&self.cancel);
        let r = py.detach(|| {
            let mut g = self.lock();
            let inner = g.as_mut().ok_or_else(closed)?;
            let n = inner.robot.len();
            let board = match board {
                Some(b) => b,
                None if n == 1 => 0,
                None => {
                    return Err(CommandError::new_err(format!(
                        "board is required: the robot has {n} boards (0 at the base to {} at the tip)",
                        n - 1
                    )))
                }
            };
            let latest = Arc::clone(&inner.latest);
            let mut obs = |u: &Update| {
                note(&latest, u);
                signals.poll();
            };
            let r = inner.robot.send(board, commands.as_bytes(), force, &mut obs);
            self.note_settle(inner.robot.settle(&mut obs), SAVED_WHILE_MOVING);
            let _ = inner.robot.save_session();
            match r {
                Err(cable_serial::Error::Cancelled) => Ok(()),
                r => r.map_err(rig_error),
            }
        });
        signals.finish(r)
    }

    /// record(path, duration_s) -> lines: what `cable-cli record` writes, until
    /// `duration_s` (None: until Ctrl-C) or a board fails.
    fn record(&self, py: Python<'_>, path: PathBuf, duration_s: Option<f64>) -> PyResult<u64> {
        let mut signals = Signals::new(&self.cancel);
        let r = py.detach(|| {
            let mut g = self.lock();
            let inner = g.as_mut().ok_or_else(closed)?;
            inner.drain().map_err(rig_error)?;
            let file = std::fs::File::create(&path)
                .map_err(|e| pyo3::exceptions::PyOSError::new_err(format!("{}: {e}", path.display())))?;
            let target = path.display().to_string();
            let out_err = |e: std::io::Error| pyo3::exceptions::PyOSError::new_err(format!("{target}: {e}"));
            let mut rec = Recorder::new(file, inner.robot.calibration().is_some()).map_err(out_err)?;
            let start = Instant::now();
            loop {
                signals.poll();
                if signals.interrupted() || duration_s.is_some_and(|d| start.elapsed().as_secs_f64() >= d) {
                    break;
                }
                let u = inner.robot.next_update(0.05).map_err(rig_error)?;
                if let Some(u) = &u {
                    note(&inner.latest, u);
                }
                if let Some(Update::Sample(r)) = u {
                    inner.last_t = r.t;
                    rec.record(&r).map_err(out_err)?;
                }
            }
            Ok(rec.lines())
        });
        signals.finish(r)
    }

    /// latest() -> (lines, received_unix_s, state): the state after the last line any
    /// call received (a goto's included), without waiting for the driver.
    fn latest(&self) -> (u64, f64, State) {
        let s = self.latest.lock().unwrap_or_else(|p| p.into_inner()).clone();
        (s.lines, s.received_unix_s, (s.t, s.counts, s.position, s.tip))
    }

    /// pump(timeout_s): reads the boards for up to `timeout_s` when no command holds
    /// them (the lines go to `latest`); else waits that long. For a viewer's loop.
    fn pump(&self, py: Python<'_>, timeout_s: f64) -> PyResult<()> {
        let wait = Duration::from_secs_f64(timeout_s.clamp(0.0, 10.0));
        py.detach(|| {
            let mut g = match self.inner.try_lock() {
                Ok(g) => g,
                Err(std::sync::TryLockError::Poisoned(p)) => p.into_inner(),
                Err(std::sync::TryLockError::WouldBlock) => {
                    std::thread::sleep(wait);
                    return Ok(());
                }
            };
            let inner = g.as_mut().ok_or_else(closed)?;
            let deadline = Instant::now() + wait;
            loop {
                let left = deadline.saturating_duration_since(Instant::now());
                match inner
                    .robot
                    .next_update(left.as_secs_f64().min(0.05))
                    .map_err(rig_error)?
                {
                    Some(u) => {
                        note(&inner.latest, &u);
                        if let Update::Sample(r) = u {
                            inner.last_t = r.t;
                        }
                    }
                    None if left.is_zero() => return Ok(()),
                    None => {}
                }
                if Instant::now() >= deadline {
                    return Ok(());
                }
            }
        })
    }

    /// cancel(): makes the command running in another thread stop as Ctrl-C would
    /// (nothing more sent, the move in flight ends).
    fn cancel(&self) {
        self.cancel.store(true, Ordering::Release);
    }

    /// close(): waits for every board it moved to come to rest, saves the session, closes
    /// the ports and stops the simulated boards.
    fn close(&self, py: Python<'_>) -> PyResult<()> {
        py.detach(|| {
            let inner = self.lock().take();
            match inner {
                Some(inner) => {
                    let Inner { robot, sims, .. } = inner;
                    let r = robot.close().map_err(rig_error);
                    drop(sims);
                    let rest = r?;
                    self.note_settle(rest.map_or(Ok(()), Err), SAVED_WHILE_MOVING);
                    Ok(())
                }
                None => Ok(()),
            }
        })
    }
}
