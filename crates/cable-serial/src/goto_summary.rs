//! What a goto reports to a person or a program: the summaries `cable-cli goto --format
//! json` prints and `cable.Rig.goto` returns, built once here so that both front ends
//! give the same keys and the same numbers.
//!
//! * [`BoardGoto`]: a goto of one board's tendons to target counts.
//! * [`TipGoto`]: a goto of the tip to a point, by inverse kinematics ([`XyzPlan`]):
//!   the IK solution rounded to whole counts inside each section's count range, the
//!   goto of every board, and the tip where the tendons stopped against a tip
//!   tolerance ([`move_tolerance_m`], at most [`DEFAULT_TIP_TOLERANCE_M`]).
//!
//! The fields are in alphabetical order, the order of the keys in the JSON.

use cable_core::nalgebra::Vector3;
use cable_core::{IkSolver, IkTarget};
use serde::Serialize;

use crate::driver::{GotoOutcome, GotoReport};
use crate::protocol::Firmware;

/// A goto of one board: the keys of `cable-cli goto --target ... --format json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BoardGoto {
    /// The board moved (0 = base).
    pub board: usize,
    /// Time taken (s).
    pub elapsed_s: f64,
    /// Moves sent.
    pub moves: u32,
    /// Which firmware the board runs (None: not detected).
    pub firmware: Option<Firmware>,
    /// How it ended.
    pub outcome: GotoOutcome,
    /// The board's positions at the end (counts).
    pub position: [i64; 3],
    /// Target minus position at the end, per tendon (counts): how far the move size left
    /// a D.9 board; 0 on cable-fw once reached.
    pub position_error_counts: Option<[i64; 3]>,
    /// Whether every tendon reached its target.
    pub reached: bool,
    /// The target (counts).
    pub target: [i64; 3],
    /// The robot's tip at the end (m), with a calibration that places it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tip: Option<[f64; 3]>,
    /// The tolerance of each tendon at the end (counts).
    pub tolerance: [i64; 3],
}

impl BoardGoto {
    /// The summary of `report`, a goto of `board` to `target`; `tip` where it ended.
    pub fn new(report: &GotoReport, board: usize, target: [i64; 3], tip: Option<[f64; 3]>) -> Self {
        Self {
            board,
            elapsed_s: report.elapsed_s,
            firmware: report.firmware.get(board).copied().flatten(),
            moves: report.moves,
            outcome: report.outcome,
            position: report.positions.get(board).copied().unwrap_or_default(),
            position_error_counts: report.position_error_counts.get(board).copied().flatten(),
            reached: report.reached,
            target,
            tip,
            tolerance: report.tolerance.get(board).copied().unwrap_or_default(),
        }
    }
}

/// The largest default tip tolerance of a goto to a point (m): 10 mm, below the
/// calibrations' own tip errors (13-26 mm RMS in training, README), so that a default
/// "reached" never claims less than the model can tell apart, nor accepts a miss of
/// several centimetres when the moves are coarse where the tendons stopped.
pub const DEFAULT_TIP_TOLERANCE_M: f64 = 0.010;

/// Euclidean distance between two points (m).
fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn xyz(v: Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The tip tolerance (m) the moves can achieve: from the final positions, each tendon
/// moved by its count tolerance (half a count at least, the rounding of the IK
/// solution) in whichever direction moves the tip more, the displacements combined over
/// the tendons as a root sum of squares (the tendons stop independently of each other).
/// A side outside the model's domain is skipped.
pub fn move_tolerance_m(
    robot: &cable_core::Robot<f64>,
    positions: &[[i64; 3]],
    tolerance: &[[i64; 3]],
) -> f64 {
    let counts: Vec<f64> = positions.iter().flatten().map(|&p| p as f64).collect();
    let Ok(at) = robot.tip(&counts) else {
        return 0.0;
    };
    let at = xyz(at);
    let widths: Vec<f64> = tolerance.iter().flatten().map(|&t| (t as f64).max(0.5)).collect();
    let mut total = 0.0;
    for (i, w) in widths.iter().enumerate() {
        let mut worst: f64 = 0.0;
        for sign in [-1.0, 1.0] {
            let mut c = counts.clone();
            c[i] += sign * w;
            if let Ok(v) = robot.tip(&c) {
                worst = worst.max(distance(xyz(v), at));
            }
        }
        total += worst * worst;
    }
    total.sqrt()
}

/// A goto of the tip to a point, planned: the inverse kinematics' solution and the
/// whole-count targets of every board.
#[derive(Debug, Clone, PartialEq)]
pub struct XyzPlan {
    /// The point (m).
    pub target_m: [f64; 3],
    /// Whether the inverse kinematics reached the point within its tolerance.
    pub converged: bool,
    /// The distance from the point of the tip the inverse kinematics found (m).
    pub residual_m: f64,
    /// The point the inverse kinematics found (its counts before rounding, m).
    pub closest_m: [f64; 3],
    /// The targets per board: the solution rounded, inside each section's count range.
    pub targets: Vec<[i64; 3]>,
    /// The tip at the targets (m).
    pub planned_tip_m: [f64; 3],
}

impl XyzPlan {
    /// Solves for `target_m` from the positions `current` (counts, 3 per section) and
    /// rounds the solution to whole counts inside each section's count range.
    pub fn solve(
        robot: &cable_core::Robot<f64>,
        solver: &IkSolver<f64>,
        current: &[f64],
        target_m: [f64; 3],
    ) -> Result<Self, cable_core::Error> {
        let solution = solver.solve(&IkTarget::position(Vector3::from(target_m)), current)?;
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
            targets.push(t);
        }
        let planned: Vec<f64> = targets.iter().flatten().map(|&c| c as f64).collect();
        let planned_tip_m = xyz(robot.tip(&planned)?);
        let closest_m = robot.tip(solution.counts()).map(xyz).unwrap_or(planned_tip_m);
        Ok(Self {
            target_m,
            converged: solution.converged,
            residual_m: solution.residual,
            closest_m,
            targets,
            planned_tip_m,
        })
    }

    /// The targets as [`crate::Robot::goto_all`] takes them.
    pub fn goto_targets(&self) -> Vec<Option<[i64; 3]>> {
        self.targets.iter().copied().map(Some).collect()
    }

    /// The summary of the goto `report` of this plan, with the tip `tip_m` where the
    /// tendons stopped and the tip tolerance `tolerance_mm` (None: what the moves can
    /// achieve there, at most [`DEFAULT_TIP_TOLERANCE_M`]).
    pub fn summary(
        &self,
        robot: &cable_core::Robot<f64>,
        report: &GotoReport,
        tip_m: Option<[f64; 3]>,
        tolerance_mm: Option<f64>,
    ) -> TipGoto {
        let tip_error_m = tip_m.map(|t| distance(t, self.target_m));
        let tip_tolerance_m = match tolerance_mm {
            Some(mm) => mm * 1e-3,
            None => {
                move_tolerance_m(robot, &report.positions, &report.tolerance).min(DEFAULT_TIP_TOLERANCE_M)
            }
        };
        let tip_ok = tip_error_m.is_some_and(|e| e <= tip_tolerance_m);
        TipGoto {
            elapsed_s: report.elapsed_s,
            firmware: report.firmware.clone(),
            ik_converged: self.converged,
            ik_residual_m: self.residual_m,
            moves: report.moves,
            planned_tip_m: self.planned_tip_m,
            position: report.positions.clone(),
            position_error_counts: report.position_error_counts.clone(),
            reached: report.reached && tip_ok,
            target_counts: self.targets.clone(),
            target_m: self.target_m,
            tip_error_m,
            tip_m,
            tip_tolerance_m,
            tendons_reached: report.reached,
            outcome: report.outcome,
            count_tolerance: report.tolerance.clone(),
            closest_m: self.closest_m,
        }
    }
}

/// A goto of the tip to a point: the keys of `cable-cli goto --xyz ... --format json`
/// (the fields after `tip_tolerance_m` are not printed; the front ends word their
/// messages with them).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TipGoto {
    /// Time taken (s).
    pub elapsed_s: f64,
    /// Which firmware each board runs (None: not detected).
    pub firmware: Vec<Option<Firmware>>,
    /// Whether the inverse kinematics reached the point within its tolerance.
    pub ik_converged: bool,
    /// The distance from the point of the tip the inverse kinematics found (m).
    pub ik_residual_m: f64,
    /// Moves sent.
    pub moves: u32,
    /// The tip at the rounded targets (m).
    pub planned_tip_m: [f64; 3],
    /// Every board's positions at the end (counts).
    pub position: Vec<[i64; 3]>,
    /// Target minus position at the end, per board and tendon (counts; None: a board
    /// not moved).
    pub position_error_counts: Vec<Option<[i64; 3]>>,
    /// Whether the tendons reached their targets and the tip is within the tolerance.
    pub reached: bool,
    /// The targets per board (counts).
    pub target_counts: Vec<[i64; 3]>,
    /// The point (m).
    pub target_m: [f64; 3],
    /// The distance of the tip from the point (m), when the tip can be computed.
    pub tip_error_m: Option<f64>,
    /// The tip where the tendons stopped (m), when the model places it.
    pub tip_m: Option<[f64; 3]>,
    /// The tip tolerance (m).
    pub tip_tolerance_m: f64,
    /// Whether every tendon reached its target count.
    #[serde(skip)]
    pub tendons_reached: bool,
    /// How the goto of the tendons ended.
    #[serde(skip)]
    pub outcome: GotoOutcome,
    /// The tolerance of each tendon at the end (counts), per board.
    #[serde(skip)]
    pub count_tolerance: Vec<[i64; 3]>,
    /// The point the inverse kinematics found (m).
    #[serde(skip)]
    pub closest_m: [f64; 3],
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(positions: Vec<[i64; 3]>, reached: bool) -> GotoReport {
        GotoReport {
            reached,
            outcome: if reached {
                GotoOutcome::Reached
            } else {
                GotoOutcome::TimedOut
            },
            targets: positions.iter().copied().map(Some).collect(),
            tolerance: vec![[3; 3]; positions.len()],
            position_error_counts: positions.iter().map(|_| Some([0, 0, 0])).collect(),
            firmware: vec![Some(Firmware::D9); positions.len()],
            positions,
            moves: 7,
            elapsed_s: 1.5,
        }
    }

    #[test]
    fn board_summary_has_the_cli_keys() {
        let r = report(vec![[1, 2, 3], [40, 0, 20]], true);
        let s = BoardGoto::new(&r, 1, [41, 0, 19], Some([0.0, 0.01, 0.3]));
        let v = serde_json::to_value(&s).unwrap();
        let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(
            keys,
            [
                "board",
                "elapsed_s",
                "firmware",
                "moves",
                "outcome",
                "position",
                "position_error_counts",
                "reached",
                "target",
                "tip",
                "tolerance"
            ]
        );
        assert_eq!(v["position"], serde_json::json!([40, 0, 20]));
        assert_eq!(v["outcome"], serde_json::json!({"kind": "reached"}));
        assert_eq!(v["firmware"], serde_json::json!("D.9"));
        assert_eq!(v["position_error_counts"], serde_json::json!([0, 0, 0]));
        let none = serde_json::to_value(BoardGoto::new(&r, 0, [1, 2, 3], None)).unwrap();
        assert!(none.get("tip").is_none());
    }

    #[test]
    fn xyz_plan_reaches_its_own_tip() {
        let robot = crate::sim::demo_robot(2).unwrap();
        let solver = IkSolver::new(&robot);
        let goal = xyz(robot.tip(&[20.0, 0.0, 10.0, 30.0, 5.0, 0.0]).unwrap());
        let plan = XyzPlan::solve(&robot, &solver, &[0.0; 6], goal).unwrap();
        assert!(plan.converged, "{plan:?}");
        assert!(distance(plan.planned_tip_m, goal) < 2e-3, "{plan:?}");
        let positions = plan.targets.clone();
        let r = report(positions, true);
        let s = plan.summary(&robot, &r, Some(plan.planned_tip_m), None);
        assert!(s.reached && s.tip_error_m.unwrap() < s.tip_tolerance_m, "{s:?}");
        assert!(s.tip_tolerance_m <= DEFAULT_TIP_TOLERANCE_M);
        let far = plan.summary(&robot, &r, Some([1.0, 1.0, 1.0]), Some(1.0));
        assert!(!far.reached && far.tendons_reached);
        let v = serde_json::to_value(&s).unwrap();
        assert_eq!(v.as_object().unwrap().len(), 14, "{v}");
    }
}
