//! The closed loop: measure the tip, let the controller of `cable_core::control` choose
//! whole counts, move there, repeat, until the filtered measured error is within the
//! tolerance, the controller gives up, the moves run out, or the tracker falls silent or
//! its stream ends.

use cable_core::nalgebra::Vector3;
use cable_core::{ControlOptions, ControlStep, IkSolver, StopReason, TipController};

use crate::error::{Result, TrackError};
use crate::tip_source::{FilterOptions, MeasuredTip, Measurement, TipStream};

/// What moves the robot: to whole counts, 3 per section, base to tip.
pub trait Actuator {
    /// The counts now.
    fn counts(&mut self) -> Result<Vec<i64>>;
    /// Moves to `counts` and returns once the robot is at rest (where it ended, which a
    /// quantised actuator may leave beside `counts`, is read by [`Actuator::counts`]).
    fn move_to(&mut self, counts: &[i64]) -> Result<()>;
}

/// What measures the tip (filtered, m, base frame).
pub trait TipMeter {
    /// One filtered measurement of the robot at rest.
    fn measure(&mut self) -> Result<Measurement>;

    /// The measurement with its covariance (m^2) when the meter knows it; by default
    /// [`TipMeter::measure`] with none.
    fn measure_tip(&mut self) -> Result<MeasuredTip> {
        Ok(MeasuredTip {
            measurement: self.measure()?,
            cov_m2: None,
        })
    }
}

/// A [`TipStream`] with its filter.
#[derive(Debug)]
pub struct StreamMeter<'a> {
    /// The stream.
    pub stream: &'a TipStream,
    /// The filter.
    pub filter: FilterOptions,
}

impl TipMeter for StreamMeter<'_> {
    fn measure(&mut self) -> Result<Measurement> {
        self.stream.measure(&self.filter)
    }

    fn measure_tip(&mut self) -> Result<MeasuredTip> {
        self.stream.measure_tip(&self.filter)
    }
}

/// Settings of a closed-loop move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopOptions {
    /// The controller's settings (its tolerance is the loop's).
    pub control: ControlOptions<f64>,
    /// The most moves (iterations), the return to the best configuration included.
    /// Default 30.
    pub max_moves: usize,
}

impl Default for LoopOptions {
    fn default() -> Self {
        Self {
            control: ControlOptions::default(),
            max_moves: 30,
        }
    }
}

/// How a closed-loop move ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopOutcome {
    /// The filtered measured error is within the tolerance.
    Reached,
    /// The controller gave up (and the robot went back to the best configuration).
    Stopped(StopReason),
    /// The moves ran out (the robot ends at the best configuration).
    MoveLimit,
    /// The tracker fell silent after the loop's first measurement (no sample within the
    /// filter's `silence_s`): the robot stays where it is, unmeasured, and the report
    /// keeps the last measurement.
    TrackerSilent,
    /// The tracker's stream ended after the loop's first measurement (a TCP tracker closed
    /// its connection, a replayed file ran out): as [`LoopOutcome::TrackerSilent`], but
    /// the source is gone for good: waiting or retrying on it cannot help; the tracker
    /// (or its bridge) must be restarted, a replay needs more lines.
    TrackerLost,
}

impl LoopOutcome {
    /// A short description.
    pub fn describe(&self) -> String {
        match self {
            LoopOutcome::Reached => "reached".into(),
            LoopOutcome::Stopped(r) => r.describe().into(),
            LoopOutcome::MoveLimit => "move limit: the moves ran out before the tolerance was met".into(),
            LoopOutcome::TrackerSilent => "tracker silent: no tip sample after a move; the loop stopped \
                                           there, not moving unmeasured (is the tracker running, the \
                                           marker in view?)"
                .into(),
            LoopOutcome::TrackerLost => "tracker lost: the tip stream ended after a move; the loop stopped \
                                         there, not moving unmeasured (restart the tracker or its bridge; \
                                         a replayed file needs more lines)"
                .into(),
        }
    }

    /// Whether the tracker ended the loop (silent, or its stream ended).
    pub fn is_tracker_stop(&self) -> bool {
        matches!(self, LoopOutcome::TrackerSilent | LoopOutcome::TrackerLost)
    }

    /// The outcome a tracker's error ends a loop with once something was measured:
    /// [`LoopOutcome::TrackerSilent`] for [`TrackError::Silent`],
    /// [`LoopOutcome::TrackerLost`] for [`TrackError::Ended`]; `None` for other errors.
    pub fn of_tracker_error(e: &TrackError) -> Option<LoopOutcome> {
        match e {
            TrackError::Silent { .. } => Some(LoopOutcome::TrackerSilent),
            TrackError::Ended { .. } => Some(LoopOutcome::TrackerLost),
            _ => None,
        }
    }

    /// A tracker stop's message: `what` the tracker did ([`TrackError::tracker_stop`]),
    /// `when` (`after move 3`), and what helps; [`LoopOutcome::describe`] for the other
    /// outcomes.
    pub fn describe_tracker_stop(&self, what: &str, when: &str) -> String {
        let (name, help) = match self {
            LoopOutcome::TrackerSilent => ("tracker silent", "is the tracker running, the marker in view?"),
            LoopOutcome::TrackerLost => (
                "tracker lost",
                "restart the tracker or its bridge; a replayed file needs more lines",
            ),
            _ => return self.describe(),
        };
        format!("{name}: {what}, {when}; the loop stopped there, not moving unmeasured ({help})")
    }

    /// A one-word name (`reached`, `unreachable`, `limits`, `stalled`, `move_limit`,
    /// `tracker_silent`, `tracker_lost`).
    pub fn name(&self) -> &'static str {
        match self {
            LoopOutcome::Reached => "reached",
            LoopOutcome::Stopped(StopReason::Unreachable) => "unreachable",
            LoopOutcome::Stopped(StopReason::Limits) => "limits",
            LoopOutcome::Stopped(StopReason::Stalled) => "stalled",
            LoopOutcome::MoveLimit => "move_limit",
            LoopOutcome::TrackerSilent => "tracker_silent",
            LoopOutcome::TrackerLost => "tracker_lost",
        }
    }
}

/// One iteration: where the robot was and what was measured there.
#[derive(Debug, Clone, PartialEq)]
pub struct Iteration {
    /// Counts at rest.
    pub counts: Vec<i64>,
    /// The filtered measured tip (m).
    pub tip_measured_m: [f64; 3],
    /// Its distance from the target (m).
    pub error_m: f64,
    /// Its covariance (m^2), when the meter knows it.
    pub cov_m2: Option<[[f64; 3]; 3]>,
}

/// The result of a closed-loop move.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopReport {
    /// How it ended.
    pub outcome: LoopOutcome,
    /// `outcome == Reached`: the final filtered measured error is within the tolerance.
    pub reached: bool,
    /// Moves made.
    pub iterations: usize,
    /// The final counts (after [`LoopOutcome::TrackerSilent`]: where the robot is, which
    /// the last move may have left unmeasured).
    pub counts: Vec<i64>,
    /// The final filtered measured tip (m): the last measurement, at the counts of the
    /// last entry of `history`.
    pub tip_measured_m: [f64; 3],
    /// Its distance from the target (m).
    pub error_m: f64,
    /// The tolerance (m).
    pub tolerance_m: f64,
    /// Every measurement, the first (before any move) included.
    pub history: Vec<Iteration>,
    /// After [`LoopOutcome::TrackerSilent`] or [`LoopOutcome::TrackerLost`]: what the
    /// tracker did, naming the source ([`TrackError::tracker_stop`]).
    pub tracker_stop: Option<String>,
}

impl LoopReport {
    /// The outcome's description; after a tracker stop with what the tracker did
    /// (`tracker lost: tcp://127.0.0.1:5000: the tracker closed the connection after line
    /// 57, after move 3; the loop stopped there, ...`).
    pub fn message(&self) -> String {
        match &self.tracker_stop {
            Some(what) => self
                .outcome
                .describe_tracker_stop(what, &format!("after move {}", self.iterations)),
            None => self.outcome.describe(),
        }
    }
}

/// Moves the robot until the tip measured by `meter` is within the tolerance of `target`
/// (m, base frame), by the controller of `cable_core::control` on the model of `solver`
/// (its limits and coverage envelope). `on_iteration` hears every measurement as it is
/// made (a recorder keeps them even when the loop then fails). A tracker silent at the
/// first measurement is an error ([`TrackError::Silent`]: nothing was measured), and so is
/// a stream that ended ([`TrackError::Ended`]); later, they end the loop with
/// [`LoopOutcome::TrackerSilent`] and [`LoopOutcome::TrackerLost`].
pub fn close_loop(
    solver: &IkSolver<f64>,
    target: [f64; 3],
    actuator: &mut dyn Actuator,
    meter: &mut dyn TipMeter,
    options: &LoopOptions,
    on_iteration: &mut dyn FnMut(&Iteration),
) -> Result<LoopReport> {
    let mut controller = TipController::new(solver, Vector3::from(target), options.control)
        .map_err(|e| TrackError::Input(format!("closed loop: target {target:?} or options: {e}")))?;
    let mut history = Vec::new();
    let mut iterations = 0;
    let mut tracker_stop = None;
    let mut measure = |actuator: &mut dyn Actuator, history: &mut Vec<Iteration>| -> Result<Iteration> {
        let counts = actuator.counts()?;
        let m = meter.measure_tip()?;
        let tip = m.measurement.tip_m;
        let it = Iteration {
            error_m: distance(tip, target),
            tip_measured_m: tip,
            cov_m2: m.cov_m2,
            counts,
        };
        on_iteration(&it);
        history.push(it.clone());
        Ok(it)
    };
    let mut now = measure(actuator, &mut history)?;
    let outcome = loop {
        let step = controller.step(solver, &now.counts, Vector3::from(now.tip_measured_m))?;
        let (next, stop) = match step {
            ControlStep::Reached => break LoopOutcome::Reached,
            ControlStep::Move(q) => (q, None),
            ControlStep::Stop { reason, best } => (best, Some(LoopOutcome::Stopped(reason))),
        };
        let last_move = iterations + 1 >= options.max_moves;
        let best = best_iteration(&history);
        let target_counts: Vec<i64> = if stop.is_none() && last_move {
            // the last move goes back to the best configuration if the robot is not there
            best.counts.clone()
        } else {
            next.as_slice().to_vec()
        };
        // A quantised board can end a move beyond a limit (a D.9 tendon sent to 0 stops at
        // -2): going back to such a best configuration goes to its nearest counts inside
        // the limits, which the boards accept.
        let target_counts = within_limits(solver, &target_counts);
        if iterations >= options.max_moves {
            break stop.unwrap_or(LoopOutcome::MoveLimit);
        }
        if target_counts != now.counts {
            actuator.move_to(&target_counts)?;
            iterations += 1;
            now = match measure(actuator, &mut history) {
                Ok(it) => it,
                Err(e) => match LoopOutcome::of_tracker_error(&e) {
                    Some(stop) => {
                        tracker_stop = e.tracker_stop();
                        break stop;
                    }
                    None => return Err(e),
                },
            };
        }
        if let Some(s) = stop {
            break if now.error_m <= options.control.tolerance_m {
                LoopOutcome::Reached
            } else {
                s
            };
        }
        if last_move {
            break if now.error_m <= options.control.tolerance_m {
                LoopOutcome::Reached
            } else {
                LoopOutcome::MoveLimit
            };
        }
    };
    let counts = if outcome.is_tracker_stop() {
        actuator.counts()?
    } else {
        now.counts.clone()
    };
    Ok(LoopReport {
        reached: outcome == LoopOutcome::Reached,
        outcome,
        iterations,
        counts,
        tip_measured_m: now.tip_measured_m,
        error_m: now.error_m,
        tolerance_m: options.control.tolerance_m,
        history,
        tracker_stop,
    })
}

/// `counts` with every channel clamped into the whole counts of its section's box
/// (`IkSolver::limits`).
pub fn within_limits(solver: &IkSolver<f64>, counts: &[i64]) -> Vec<i64> {
    counts
        .iter()
        .enumerate()
        .map(|(k, &c)| match solver.limits(k / 3) {
            Some(l) => {
                let (lo, hi) = (l.lower[k % 3].ceil(), l.upper[k % 3].floor());
                if (c as f64) < lo {
                    lo as i64
                } else if (c as f64) > hi {
                    hi as i64
                } else {
                    c
                }
            }
            None => c,
        })
        .collect()
}

fn best_iteration(history: &[Iteration]) -> &Iteration {
    history
        .iter()
        .min_by(|a, b| a.error_m.total_cmp(&b.error_m))
        .expect("the first measurement is in the history")
}

/// Euclidean distance (m).
pub fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Moves exactly to the counts asked.
    struct Exact(Vec<i64>);

    impl Actuator for Exact {
        fn counts(&mut self) -> Result<Vec<i64>> {
            Ok(self.0.clone())
        }
        fn move_to(&mut self, counts: &[i64]) -> Result<()> {
            self.0 = counts.to_vec();
            Ok(())
        }
    }

    /// Measures `answers` in turn: a tip, or silence; the stream ends after the last.
    struct Scripted(Vec<Option<[f64; 3]>>);

    impl TipMeter for Scripted {
        fn measure(&mut self) -> Result<Measurement> {
            if self.0.is_empty() {
                return Err(TrackError::Ended {
                    origin: "scripted".into(),
                    line: 7,
                    how: "the tracker closed the connection",
                });
            }
            match self.0.remove(0) {
                Some(tip_m) => Ok(Measurement {
                    tip_m,
                    samples: 1,
                    standard_error_m: 0.0,
                }),
                None => Err(TrackError::Silent {
                    origin: "scripted".into(),
                    seconds: 1.0,
                }),
            }
        }
    }

    fn solver() -> Box<IkSolver<f64>> {
        let file = cable_io::thesis::robot().unwrap();
        let robot = Box::new(file.to_robot("thesis_robot").unwrap());
        Box::new(IkSolver::new(&robot))
    }

    #[test]
    fn a_tracker_silent_after_a_move_ends_the_loop_where_the_robot_is() {
        let solver = solver();
        let start = solver.robot().tip(&[0.0; 6]).unwrap();
        let target = solver.robot().tip(&[0.0, 0.0, 0.0, 20.0, 20.0, 0.0]).unwrap();
        let mut actuator = Exact(vec![0; 6]);
        let mut meter = Scripted(vec![Some([start.x, start.y, start.z]), None]);
        let mut heard = 0;
        let r = close_loop(
            &solver,
            [target.x, target.y, target.z],
            &mut actuator,
            &mut meter,
            &LoopOptions::default(),
            &mut |_| heard += 1,
        )
        .unwrap();
        assert_eq!(r.outcome, LoopOutcome::TrackerSilent);
        assert_eq!(r.outcome.name(), "tracker_silent");
        assert!(!r.reached);
        assert_eq!((r.iterations, r.history.len(), heard), (1, 1, 1));
        // the report keeps the last measurement, at zero counts; the robot moved since
        assert_eq!(r.history[0].counts, vec![0; 6]);
        assert_eq!(r.tip_measured_m, [start.x, start.y, start.z]);
        assert_eq!(r.counts, actuator.0);
        assert_ne!(r.counts, vec![0; 6]);
        assert!(
            r.message()
                .starts_with("tracker silent: no tip sample from scripted for 1 s, after move 1;"),
            "{}",
            r.message()
        );
    }

    #[test]
    fn a_stream_that_ends_after_a_move_ends_the_loop_as_tracker_lost() {
        let solver = solver();
        let start = solver.robot().tip(&[0.0; 6]).unwrap();
        let target = solver.robot().tip(&[0.0, 0.0, 0.0, 20.0, 20.0, 0.0]).unwrap();
        let mut actuator = Exact(vec![0; 6]);
        let mut meter = Scripted(vec![Some([start.x, start.y, start.z])]);
        let r = close_loop(
            &solver,
            [target.x, target.y, target.z],
            &mut actuator,
            &mut meter,
            &LoopOptions::default(),
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(r.outcome, LoopOutcome::TrackerLost);
        assert_eq!(r.outcome.name(), "tracker_lost");
        assert!(!r.reached && r.outcome.is_tracker_stop());
        assert_eq!((r.iterations, r.history.len()), (1, 1));
        assert_eq!(r.tip_measured_m, [start.x, start.y, start.z]);
        assert_eq!(r.counts, actuator.0);
        assert_ne!(r.counts, vec![0; 6]);
        assert_eq!(
            r.message(),
            "tracker lost: scripted: the tracker closed the connection after line 7, after move 1; the \
             loop stopped there, not moving unmeasured (restart the tracker or its bridge; a replayed \
             file needs more lines)"
        );
    }

    /// Refuses counts beyond the solver's limits, as the driver does without --force.
    struct Checked<'a>(Exact, &'a IkSolver<f64>);

    impl Actuator for Checked<'_> {
        fn counts(&mut self) -> Result<Vec<i64>> {
            self.0.counts()
        }
        fn move_to(&mut self, counts: &[i64]) -> Result<()> {
            if within_limits(self.1, counts) != counts {
                return Err(TrackError::Actuator(format!("{counts:?} is beyond the limits")));
            }
            self.0.move_to(counts)
        }
    }

    #[test]
    fn the_way_back_to_a_best_configuration_beyond_a_limit_stays_inside() {
        let solver = solver();
        let l = solver.limits(1).unwrap();
        assert_eq!(l.lower[2], 0.0);
        // a quantised board left the robot at -2 on a channel whose limit is 0: that is
        // the best (and only) configuration measured, and the one move left goes back
        let start = [0, 0, 0, 10, 10, -2];
        let tip = solver.robot().tip(&[0.0, 0.0, 0.0, 10.0, 10.0, -2.0]).unwrap();
        let target = solver.robot().tip(&[0.0, 0.0, 0.0, 30.0, 10.0, 0.0]).unwrap();
        let mut actuator = Checked(Exact(start.to_vec()), &solver);
        let mut meter = Scripted(vec![Some([tip.x, tip.y, tip.z]); 2]);
        let options = LoopOptions {
            max_moves: 1,
            ..LoopOptions::default()
        };
        let r = close_loop(
            &solver,
            [target.x, target.y, target.z],
            &mut actuator,
            &mut meter,
            &options,
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(r.iterations, 1);
        assert_eq!(r.counts, vec![0, 0, 0, 10, 10, 0]);
        assert_eq!(within_limits(&solver, &[-3, 5, 1_000_000, 0, 0, 0])[..2], [0, 5]);
    }

    #[test]
    fn a_tracker_silent_from_the_start_is_an_error() {
        let solver = solver();
        let e = close_loop(
            &solver,
            [0.05, 0.02, 0.75],
            &mut Exact(vec![0; 6]),
            &mut Scripted(vec![None]),
            &LoopOptions::default(),
            &mut |_| {},
        )
        .unwrap_err();
        assert!(matches!(e, TrackError::Silent { .. }), "{e}");
    }
}
