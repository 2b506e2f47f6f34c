//! The closed loop on real (or simulated) boards, shared by the front ends (`cable-cli
//! goto --xyz --feedback` and `trace`, `cable.Rig.goto(xyz=..., feedback=...)`): the
//! driver's boards as the loop's [`Actuator`], the loop's settings for the firmware the
//! boards run, and the summary of a closed-loop goto with the keys both front ends print
//! and return (docs/tip-tracking.md).

use cable_core::{IkSolver, IkTarget};
use cable_serial::driver::{GotoOptions, GotoOutcome, Observer, Robot, SettleTimeout};
use cable_serial::protocol::Firmware;
use serde::Serialize;

use crate::closed_loop::{Actuator, LoopOptions, LoopReport};
use crate::error::TrackError;

/// The default tolerance of a closed-loop move (mm): the controller's.
pub const DEFAULT_FEEDBACK_TOLERANCE_MM: f64 = 1.5;

/// The driver's goto tolerance before any move was seen (counts): half a move, rounded
/// up (docs/simulated-boards.md).
pub const DEFAULT_GOTO_TOLERANCE_COUNTS: i64 = 3;

/// The boards as the closed loop's actuator: a move is a goto of every board, then a wait
/// until every counter is at rest (a D.9 tendon coasts on after its last move), so that
/// the counts the loop reads are the ones the tip is measured at.
pub struct BoardActuator<'a> {
    robot: &'a mut Robot,
    options: GotoOptions,
    observe: &'a mut dyn Observer,
    not_at_rest: &'a mut dyn FnMut(&SettleTimeout),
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
            .field("elapsed_s", &self.elapsed_s)
            .finish()
    }
}

impl<'a> BoardActuator<'a> {
    /// The boards of `robot`, moved with `options`; `observe` hears the driver's updates
    /// during the moves and the waits, `not_at_rest` a board still moving when the wait
    /// for rest gave up (the tip is then measured while a tendon still moves).
    pub fn new(
        robot: &'a mut Robot,
        options: GotoOptions,
        observe: &'a mut dyn Observer,
        not_at_rest: &'a mut dyn FnMut(&SettleTimeout),
    ) -> Self {
        Self {
            robot,
            options,
            observe,
            not_at_rest,
            moves: 0,
            elapsed_s: 0.0,
            commanded: None,
        }
    }
}

impl Actuator for BoardActuator<'_> {
    fn counts(&mut self) -> crate::Result<Vec<i64>> {
        Ok(self.robot.positions().into_iter().flatten().collect())
    }

    fn move_to(&mut self, counts: &[i64]) -> crate::Result<()> {
        let targets: Vec<Option<[i64; 3]>> = counts.chunks(3).map(|c| Some([c[0], c[1], c[2]])).collect();
        let r = self
            .robot
            .goto_all(&targets, &self.options, &mut *self.observe)
            .map_err(|e| TrackError::Actuator(e.to_string()))?;
        self.moves += r.moves;
        self.elapsed_s += r.elapsed_s;
        self.commanded = Some(counts.to_vec());
        if r.outcome == GotoOutcome::Cancelled {
            return Err(TrackError::Actuator("cancelled (Ctrl-C)".into()));
        }
        if let Err(t) = self.robot.settle(&mut *self.observe) {
            (self.not_at_rest)(&t);
        }
        Ok(())
    }
}

/// The loop's settings for `robot`: the tolerance (m) and the moves, the far/near switch
/// at least twice the tolerance, and the smallest step the boards carry out: 1 count when
/// every board runs cable-fw (its moves end on the commanded counts), else the goto's
/// count tolerance plus one (a D.9 goto stops anywhere within it: a smaller step would
/// not move).
pub fn loop_options(robot: &Robot, tolerance_m: f64, max_moves: usize, goto: &GotoOptions) -> LoopOptions {
    let mut options = LoopOptions {
        max_moves,
        ..LoopOptions::default()
    };
    options.control.tolerance_m = tolerance_m;
    options.control.correction_switch_m = options.control.correction_switch_m.max(2.0 * tolerance_m);
    let count_exact = (0..robot.len()).all(|b| robot.firmware(b) == Some(Firmware::CableFw));
    options.control.min_move_counts = if count_exact {
        1.0
    } else {
        (goto.tolerance.unwrap_or(DEFAULT_GOTO_TOLERANCE_COUNTS) + 1) as f64
    };
    options
}

/// What a closed-loop goto reports: the keys of an open-loop `goto --xyz` (the model's
/// view of the final positions, the open-loop plan) and those of the loop (the measured
/// tip). Serialised, it is the JSON of `goto --xyz --feedback --format json` and the dict
/// `Rig.goto(xyz=..., feedback=...)` returns.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FeedbackGotoSummary {
    /// The filtered measured tip is within the tolerance.
    pub reached: bool,
    /// Where each board's tendons ended (counts).
    pub position: Vec<[i64; 3]>,
    /// The last commanded counts less the final positions (counts).
    pub position_error_counts: Vec<[i64; 3]>,
    /// Each board's firmware, if known.
    pub firmware: Vec<Option<Firmware>>,
    /// The last commanded counts.
    pub target_counts: Vec<[i64; 3]>,
    /// The target (m).
    pub target_m: [f64; 3],
    /// Whether the open-loop inverse kinematics converged.
    pub ik_converged: bool,
    /// Its residual (m).
    pub ik_residual_m: f64,
    /// The model's tip at the open-loop solution (m).
    pub planned_tip_m: [f64; 3],
    /// The model's tip at the final positions (m).
    pub tip_m: Option<[f64; 3]>,
    /// Its distance from the target (m).
    pub tip_error_m: Option<f64>,
    /// The loop's tolerance (m).
    pub tip_tolerance_m: f64,
    /// Board moves.
    pub moves: u32,
    /// Time spent moving (s).
    pub elapsed_s: f64,
    /// The final filtered measured error (m).
    pub error_m: f64,
    /// The final filtered measured tip (m).
    pub tip_measured_m: [f64; 3],
    /// Closed-loop moves.
    pub iterations: usize,
    /// How the loop ended ([`crate::LoopOutcome::name`]).
    pub outcome: &'static str,
    /// Its description.
    pub message: String,
}

/// The open-loop solution reported beside a closed loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpenLoopPlan {
    /// Whether the inverse kinematics converged.
    pub converged: bool,
    /// Its residual (m).
    pub residual_m: f64,
    /// The model's tip there (m).
    pub tip_m: [f64; 3],
}

impl OpenLoopPlan {
    /// The model's inverse kinematics (`solver`) for `target_m` from the counts `current`:
    /// what `goto --xyz` alone would command. Fails on invalid input only (an unreachable
    /// target does not converge).
    pub fn solve(
        solver: &IkSolver<f64>,
        target_m: [f64; 3],
        current: &[f64],
    ) -> Result<Self, cable_core::Error> {
        let s = solver.solve(&IkTarget::position(target_m.into()), current)?;
        Ok(Self {
            converged: s.converged,
            residual_m: s.residual,
            tip_m: [s.tip.x, s.tip.y, s.tip.z],
        })
    }
}

impl FeedbackGotoSummary {
    /// The summary of the loop `report` to `target_m` that left `robot` where it is, after
    /// `moves` board moves in `elapsed_s` s, the last to `commanded` (None: no move; the
    /// positions are then the commanded counts), beside the open-loop `plan`.
    pub fn new(
        robot: &Robot,
        target_m: [f64; 3],
        plan: OpenLoopPlan,
        report: &LoopReport,
        moves: u32,
        elapsed_s: f64,
        commanded: Option<Vec<i64>>,
    ) -> Self {
        let position = robot.positions();
        let tip_m = robot.tip().and_then(|r| r.ok()).map(|v| [v.x, v.y, v.z]);
        let target_counts: Vec<[i64; 3]> = commanded
            .unwrap_or_else(|| position.iter().flatten().copied().collect())
            .chunks(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        let position_error_counts = target_counts
            .iter()
            .zip(&position)
            .map(|(t, p)| [t[0] - p[0], t[1] - p[1], t[2] - p[2]])
            .collect();
        Self {
            reached: report.reached,
            firmware: (0..position.len()).map(|b| robot.firmware(b)).collect(),
            position,
            position_error_counts,
            target_counts,
            target_m,
            ik_converged: plan.converged,
            ik_residual_m: plan.residual_m,
            planned_tip_m: plan.tip_m,
            tip_error_m: tip_m.map(|t| crate::closed_loop::distance(t, target_m)),
            tip_m,
            tip_tolerance_m: report.tolerance_m,
            moves,
            elapsed_s,
            error_m: report.error_m,
            tip_measured_m: report.tip_measured_m,
            iterations: report.iterations,
            outcome: report.outcome.name(),
            message: report.message(),
        }
    }
}
