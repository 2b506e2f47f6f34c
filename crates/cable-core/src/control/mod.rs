//! Closed-loop tip control from a measured tip: the step of a controller that moves the
//! robot to a target tip position (m, base frame) in whole encoder counts, from tip
//! measurements of the real robot (a tracker), when the model alone misses by
//! centimetres. No allocation; at most [`MAX_COUNTS`] counts.
//!
//! # The model of the plant
//!
//! The robot's true tip g(q) differs from the model's tip f(q) (eq. 5.46 through the
//! count models, [`Robot::tip`](crate::Robot::tip)) by an offset c(q) = g(q) - f(q).
//! Every measurement (the filtered tip y at the whole counts q where the robot rests)
//! gives c at one configuration; the controller keeps them all and estimates c between
//! and around them by Gaussian-process regression ([`offset`] module docs: the prior
//! mean is c_b = y_b - f(q_b), the offset at the best configuration so far, q_b, the one
//! of smallest measured error). Its plant is then
//!
//! h(q) = f(q) + c(q),   J_h = J_f + dc/dq,
//!
//! with J_f the analytic d(tip)/d(counts) of
//! [`Robot::tip_jacobian`](crate::Robot::tip_jacobian) (eqs. 5.20-5.25, 5.45, 5.46).
//! Near one measurement h is the model shifted by the measured offset; with several
//! nearby, c carries the local slope and curvature of the true plant that the model
//! lacks, fitted to all of them at once.
//!
//! # The steps
//!
//! * **Far** (measured error above [`ControlOptions::correction_switch_m`]): the
//!   model's inverse kinematics ([`IkSolver::solve`]) on the corrected target x* - c_b,
//!   warm from q_b, which picks the branch (tendon patterns, redundant configuration);
//!   from the second move on it is refined by the offset fixed point below from there.
//! * **Near**, or when a far step did not improve the error: the better, on h, of two
//!   proposals: a damped Gauss-Newton minimisation of |x* - h(q)| in a trust region of
//!   counts around q_b (it grows after a step that improved the error and shrinks after
//!   one that did not), and the offset fixed point q_{k+1} = IK(x* - c(q_k)) from q_b
//!   ([`IkSolver::solve_local`] each time, so it keeps the solver's limits, faces and
//!   coverage envelope); and a third when the best configuration measured is not q_b
//!   (after a restart): the Gauss-Newton step from it, so that a new branch that turns
//!   out worse than an earlier one hands the moves back to it (where the offset is
//!   learnt) instead of spending them until it stalls.
//! * **Restarts**: when a branch stops improving ([`ControlOptions::stall_moves`] moves
//!   without a better best of the branch), nothing better than its best is predicted, or
//!   the proposal is a configuration measured already (it would tell nothing new),
//!   the robot goes to another branch: the model's inverse kinematics on the corrected
//!   target ([`IkSolver::solve_from`]) from the seed configuration of the solver
//!   ([`IkSolver::seeds`]) whose model tip is nearest that target among the seeds farther
//!   than [`RESTART_DISTANCE`] of a count range from every configuration measured so
//!   far, refined by the offset fixed point. The new branch is then followed from its own
//!   first measurement. Where the true plant is steep (as a tendon robot is near slack
//!   tendons, where the model's slopes are wrong by several times), a branch can end in a
//!   local minimum of the measured error several millimetres from the target that no
//!   small change of whole counts leaves; another branch usually has none.
//! * **Probes**: when no step is proposed and no restart is left (or every restart's
//!   solution lands back on a configuration measured already, as the learnt offset pulls
//!   it into the explored region) while the best error of all branches is in the near
//!   range, the robot moves to the unmeasured neighbour of that best configuration (one
//!   resolvable move of one channel or two) that h predicts nearest the target, instead
//!   of stopping with moves left; a probe that improves the error starts the near steps
//!   from there. Far from the target (an unreachable one) the controller still stops.
//!
//! Either continuous proposal becomes whole counts by rounding and then a coordinate
//! search over +-1 count per channel (and pairs of channels) on h itself, inside the
//! supported region of the solver (count box, faces, coverage envelope,
//! [`IkSolver::is_supported`]). The controller stops with [`ControlStep::Reached`] when
//! the measured error is within [`ControlOptions::tolerance_m`], and with
//! [`ControlStep::Stop`] (the best configuration of all branches and why) when the
//! restarts ([`ControlOptions::restarts`]) are used up or no seed is left.

pub mod offset;

use nalgebra::{Matrix3, SMatrix, Vector3};

use offset::OffsetModel;

use crate::error::{Error, Quantity};
use crate::ik::{IkSolver, IkTarget};
use crate::jacobian::MAX_COUNTS;
use crate::Real;

/// Above this measured error (m) far steps are always tried, even after one failed: 20 mm,
/// about the model's own error (the two thesis calibrations differ by 23 mm RMS).
const FAR_ALWAYS_M: f64 = 0.020;

/// A restart's seed is farther than this fraction of some count range from every
/// configuration measured so far.
pub const RESTART_DISTANCE: f64 = 0.2;
/// Seeds a restart tries before it gives up.
const RESTART_TRIES: usize = 8;
/// Inner iterations of [`TipController::offset_fixed_point`].
const FIXED_POINT_ITERATIONS: usize = 6;

/// Settings of a [`TipController`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOptions<T: Real> {
    /// Reached when the measured tip is within this distance of the target (m). Default
    /// 1.5 mm.
    pub tolerance_m: T,
    /// Above this measured error, far steps: the model's inverse kinematics on the
    /// corrected target; below, near steps (module docs) (m). Default 10 mm.
    pub correction_switch_m: T,
    /// The damping lambda of the Jacobian step (m). Default 0.2 mm.
    pub damping_m: T,
    /// The initial trust region of a Jacobian step: the largest change of any count
    /// (counts). Default 6.
    pub trust_counts: T,
    /// The largest trust region (counts). Default 30.
    pub max_trust_counts: T,
    /// Standard deviation of the filtered measurement per axis (m): the noise of the
    /// learnt offset's regression and the margin of the improvement test. Default 0.2 mm.
    pub noise_m: T,
    /// The smallest change of a count that the actuator carries out (counts): 1 for
    /// count-exact moves; for an actuator that stops anywhere within a tolerance of its
    /// target (the D.9 boards: 3 counts), that tolerance plus one, so that a step is
    /// never one that leaves the robot where it is. Default 1.
    pub min_move_counts: T,
    /// Moves in a row without a better best error of the branch after which the
    /// controller restarts in another branch. Default 4.
    pub stall_moves: usize,
    /// Length scale of the learnt offset ([`offset`](self) module docs) as a fraction of
    /// each channel's count range. Default 0.25.
    pub offset_length: T,
    /// Prior standard deviation of the learnt offset about the offset at the best
    /// configuration (m). Default 10 mm.
    pub offset_signal_m: T,
    /// Restarts in another branch at most, once the current one stops improving
    /// (module docs). Default 6.
    pub restarts: usize,
}

impl<T: Real> Default for ControlOptions<T> {
    fn default() -> Self {
        Self {
            tolerance_m: T::lit(1.5e-3),
            correction_switch_m: T::lit(10e-3),
            damping_m: T::lit(2e-4),
            trust_counts: T::lit(6.0),
            max_trust_counts: T::lit(30.0),
            noise_m: T::lit(2e-4),
            min_move_counts: T::one(),
            stall_moves: 4,
            offset_length: T::lit(0.25),
            offset_signal_m: T::lit(0.01),
            restarts: 6,
        }
    }
}

/// Why a controller stopped short of the tolerance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StopReason {
    /// The corrected target lies outside the supported region: the model's inverse
    /// kinematics did not converge on it, and the moves stopped improving.
    Unreachable,
    /// The steps were cut by the count limits or the coverage envelope.
    Limits,
    /// The moves stopped improving the error (whole counts cannot resolve the
    /// tolerance here, or the measurements are too noisy for it).
    Stalled,
}

impl StopReason {
    /// A short description for messages.
    pub const fn describe(self) -> &'static str {
        match self {
            StopReason::Unreachable => {
                "unreachable: the corrected target is outside the calibration's limits and coverage"
            }
            StopReason::Limits => {
                "limits: the steps towards the target are cut by the count limits or the coverage envelope"
            }
            StopReason::Stalled => "stalled: the moves stopped improving the measured error",
        }
    }
}

/// Whole encoder counts of a robot, 3 per section, base to tip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CountVector {
    counts: [i64; MAX_COUNTS],
    len: usize,
}

impl CountVector {
    /// The counts.
    pub fn as_slice(&self) -> &[i64] {
        &self.counts[..self.len]
    }
}

/// What to do after a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlStep {
    /// The measured tip is within the tolerance: stay.
    Reached,
    /// Move to these counts and measure again.
    Move(CountVector),
    /// Give up: move back to `best` (the configuration with the smallest measured
    /// error) and report `reason`.
    Stop {
        /// Why.
        reason: StopReason,
        /// The best configuration measured.
        best: CountVector,
    },
}

/// The state of a closed-loop move to one target (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct TipController<T: Real> {
    /// Settings.
    pub options: ControlOptions<T>,
    target: Vector3<T>,
    len: usize,
    /// The offsets measured so far and their regression.
    offsets: OffsetModel<T>,
    /// Each channel's count range (counts).
    range: [T; MAX_COUNTS],
    best: Option<Measured<T>>,
    trust: T,
    since_best: usize,
    moves: usize,
    far_failed: bool,
    last_was_far: bool,
    /// The best configuration the last far step started from (a second far step from it
    /// would repeat the first).
    far_from: Option<[T; MAX_COUNTS]>,
    last_ik_converged: bool,
    last_limited: bool,
    /// The stretched single-channel moves tried from the best configuration (bit 2i for
    /// channel i down, 2i + 1 up), so that a failed one is not repeated.
    stretched: u64,
    /// The best measurement of all branches (`best` is the best of the current one).
    overall: Option<Measured<T>>,
    /// Restarts made.
    restarts: usize,
    /// The last move was a restart: its measurement starts a new branch.
    restart_pending: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Measured<T: Real> {
    counts: [T; MAX_COUNTS],
    tip: Vector3<T>,
    model: Vector3<T>,
    error: T,
}

impl<T: Real> TipController<T> {
    /// A controller towards `target` (m, base frame) for the robot of `solver`. Fails on
    /// a non-finite target or invalid options.
    pub fn new(solver: &IkSolver<T>, target: Vector3<T>, options: ControlOptions<T>) -> Result<Self, Error> {
        for k in 0..3 {
            crate::error::finite(target[k], Quantity::Target)?;
        }
        for v in [
            options.tolerance_m,
            options.correction_switch_m,
            options.trust_counts,
            options.max_trust_counts,
            options.min_move_counts,
            options.offset_length,
            options.offset_signal_m,
        ] {
            if !(v > T::zero() && v.is_finite()) {
                return Err(Error::NotPositive(Quantity::Target));
            }
        }
        if !(options.damping_m >= T::zero() && options.noise_m >= T::zero()) {
            return Err(Error::Negative(Quantity::Target));
        }
        let len = solver.robot().count_len();
        let mut length = [T::one(); MAX_COUNTS];
        let mut range = [T::one(); MAX_COUNTS];
        for k in 0..len {
            let lim = solver.limits(k / 3).ok_or(Error::SectionCount)?;
            let r = lim.upper[k % 3] - lim.lower[k % 3];
            range[k] = if r.is_finite() && r > T::zero() {
                r
            } else {
                T::lit(100.0)
            };
            length[k] = (options.offset_length * range[k]).max(T::one());
        }
        Ok(Self {
            options,
            target,
            len,
            offsets: OffsetModel::new(len, &length, options.offset_signal_m, options.noise_m),
            range,
            best: None,
            trust: options.trust_counts,
            since_best: 0,
            moves: 0,
            far_failed: false,
            last_was_far: false,
            far_from: None,
            last_ik_converged: true,
            last_limited: false,
            stretched: 0,
            overall: None,
            restarts: 0,
            restart_pending: false,
        })
    }

    /// The target (m).
    pub fn target(&self) -> Vector3<T> {
        self.target
    }

    /// Moves proposed so far.
    pub fn moves(&self) -> usize {
        self.moves
    }

    /// The smallest measured error so far (m), if any.
    pub fn best_error(&self) -> Option<T> {
        self.overall.map(|b| b.error)
    }

    /// Restarts in another branch so far (module docs).
    pub fn restarts(&self) -> usize {
        self.restarts
    }

    /// The next step from the (filtered) tip `measured` (m, base frame) at the whole
    /// counts `counts` where the robot is now. Fails on a wrong number of counts, a
    /// non-finite measurement, or counts where the model has no tip.
    pub fn step(
        &mut self,
        solver: &IkSolver<T>,
        counts: &[i64],
        measured: Vector3<T>,
    ) -> Result<ControlStep, Error> {
        if counts.len() != self.len || solver.robot().count_len() != self.len {
            return Err(Error::CountsLength);
        }
        for k in 0..3 {
            crate::error::finite(measured[k], Quantity::Target)?;
        }
        let mut q = [T::zero(); MAX_COUNTS];
        for (d, &c) in q.iter_mut().zip(counts) {
            *d = T::lit(c as f64);
        }
        let model = solver.robot().tip(&q[..self.len])?;
        let error = (self.target - measured).norm();
        let now = Measured {
            counts: q,
            tip: measured,
            model,
            error,
        };
        self.offsets.push(&now.counts, now.tip - now.model);
        if self.overall.is_none_or(|o| error < o.error) {
            self.overall = Some(now);
        }
        if self.restart_pending {
            // a new branch starts here
            self.restart_pending = false;
            self.best = Some(now);
            self.since_best = 0;
            self.stretched = 0;
            self.trust = self.options.trust_counts;
            self.far_failed = false;
            self.far_from = None;
        } else if let Some(best) = self.best {
            let improved = error < best.error - self.options.noise_m.min(best.error * T::lit(0.05));
            // a far step must cut the error clearly; once one fails, the steps stay local
            if self.last_was_far && !(error < best.error) {
                self.far_failed = true;
            }
            if improved {
                self.best = Some(now);
                self.since_best = 0;
                self.stretched = 0;
                if !self.last_was_far {
                    self.trust = (self.trust * T::lit(1.5)).min(self.options.max_trust_counts);
                }
            } else {
                self.since_best += 1;
                if !self.last_was_far {
                    self.trust = (self.trust * T::lit(0.5)).max(T::one());
                }
            }
        } else {
            self.best = Some(now);
        }
        if error <= self.options.tolerance_m {
            return Ok(ControlStep::Reached);
        }
        let best = self.best.unwrap_or(now);
        let proposal = if self.since_best >= self.options.stall_moves {
            None
        } else {
            match self.propose(solver, &best)? {
                Some(p) => self.at_least_one_move(solver, p, &q),
                None => None,
            }
        };
        let proposal = match proposal {
            // a configuration measured already would tell nothing new
            Some(next) if next.as_slice() != counts && !self.offsets.measured(next.as_slice()) => Some(next),
            _ => match self.restart(solver, &best)? {
                Some(restart) => Some(restart),
                None => self.probe(solver),
            },
        };
        match proposal {
            Some(next) if next.as_slice() != counts => {
                self.moves += 1;
                Ok(ControlStep::Move(next))
            }
            _ => Ok(self.stop()),
        }
    }

    /// A restart (module docs): the branch is exhausted, so the robot goes to another
    /// one: the model's inverse kinematics on the corrected target from the seed
    /// configuration ([`IkSolver::seeds`]) whose model tip is nearest to it among those
    /// farther than [`RESTART_DISTANCE`] of each count range from every configuration
    /// measured so far, then the offset fixed point from there. `None` when the restarts
    /// ([`ControlOptions::restarts`]) are used up or no such seed is left.
    fn restart(&mut self, solver: &IkSolver<T>, best: &Measured<T>) -> Result<Option<CountVector>, Error> {
        if self.restarts >= self.options.restarts {
            return Ok(None);
        }
        let n = self.len;
        let offset = best.tip - best.model;
        let goal = self.target - offset;
        let seeds = solver.seeds();
        let distance = T::lit(RESTART_DISTANCE);
        // the seeds in order of their model tip's distance to the corrected target, skipping
        // those near a measured configuration; a seed whose solution rounds back to one
        // gives way to the next
        let mut last = T::zero() - T::one();
        for _try in 0..RESTART_TRIES {
            let mut pick: Option<(T, [T; MAX_COUNTS])> = None;
            for i in 0..seeds.len() {
                let Some((c, tip)) = seeds.get(i) else { continue };
                let d = (tip - goal).norm();
                if d <= last || pick.is_some_and(|(p, _)| d >= p) {
                    continue;
                }
                if self.offsets.near(&c, &self.range, distance) {
                    continue;
                }
                pick = Some((d, c));
            }
            let Some((d, seed)) = pick else {
                return Ok(None);
            };
            last = d;
            let target = IkTarget::position(self.target - self.offsets.offset(&seed[..n]));
            let solution = solver.solve_from(&target, &seed[..n])?;
            let mut qc = [T::zero(); MAX_COUNTS];
            qc[..n].copy_from_slice(solution.counts());
            let qc = self.offset_fixed_point(solver, &qc)?;
            let next = self.integer_search(solver, &qc, best);
            // back in explored ground (a configuration measured already, q_b or the one the
            // robot is at) a restart would tell nothing new: the next seed
            if !self.offsets.measured(next.as_slice()) {
                self.restarts += 1;
                self.restart_pending = true;
                return Ok(Some(next));
            }
        }
        Ok(None)
    }

    /// When the branches are exhausted (no step, no restart left) while the best error of
    /// all branches is within [`ControlOptions::correction_switch_m`]: the unmeasured
    /// whole-count neighbour of the best configuration (+-m counts of one channel or of
    /// two, m = [`ControlOptions::min_move_counts`] rounded, so that the actuator moves),
    /// inside the supported region, that the corrected plant h predicts nearest the
    /// target. A move that measures something new instead of a stop with moves left;
    /// one that improves the error starts the near steps again from there. `None` far
    /// from the target (an unreachable target stops) or when every neighbour is measured.
    fn probe(&self, solver: &IkSolver<T>) -> Option<CountVector> {
        let best = self
            .overall
            .filter(|o| o.error <= self.options.correction_switch_m)?;
        let n = self.len;
        let m = self.options.min_move_counts.round().max(T::one());
        let mut pick: Option<(T, CountVector)> = None;
        let mut consider = |q: [T; MAX_COUNTS]| {
            if !solver.is_supported(&q[..n]) {
                return;
            }
            let next = to_counts(&q, n);
            if self.offsets.measured(next.as_slice()) {
                return;
            }
            let e = self.predicted_error(solver, &next);
            if pick.as_ref().is_none_or(|(p, _)| e < *p) {
                pick = Some((e, next));
            }
        };
        for i in 0..n {
            for d in [-m, m] {
                let mut q = best.counts;
                q[i] += d;
                consider(q);
            }
            for k in i + 1..n {
                for (di, dk) in [(-m, -m), (-m, m), (m, -m), (m, m)] {
                    let mut q = best.counts;
                    q[i] += di;
                    q[k] += dk;
                    consider(q);
                }
            }
        }
        pick.map(|(_, next)| next)
    }

    /// A proposal whose every count is within [`ControlOptions::min_move_counts`] of the
    /// counts now would not move the actuator: its largest change is stretched to that
    /// size (inside the supported region), so that the robot moves by one step of its
    /// resolution in the direction the step wanted.
    fn at_least_one_move(
        &mut self,
        solver: &IkSolver<T>,
        next: CountVector,
        now: &[T; MAX_COUNTS],
    ) -> Option<CountVector> {
        let n = self.len;
        let m = self.options.min_move_counts;
        let change = |i: usize| T::lit(next.counts[i] as f64) - now[i];
        if (0..n).any(|i| change(i).abs() >= m) || (0..n).all(|i| change(i) == T::zero()) {
            return Some(next);
        }
        // the largest change not tried yet from this best configuration
        let mut pick: Option<(usize, T)> = None;
        for i in 0..n {
            let d = change(i);
            let bit = 2 * i + usize::from(d > T::zero());
            if d != T::zero()
                && self.stretched & (1u64 << bit) == 0
                && pick.is_none_or(|(_, p)| d.abs() > p.abs())
            {
                pick = Some((i, d));
            }
        }
        let (k, d) = pick?;
        self.stretched |= 1u64 << (2 * k + usize::from(d > T::zero()));
        let mut q = *now;
        q[k] = (now[k] + m * d.signum()).round();
        solver.is_supported(&q[..n]).then(|| to_counts(&q, n))
    }

    fn stop(&self) -> ControlStep {
        let best = self
            .overall
            .as_ref()
            .or(self.best.as_ref())
            .expect("a measurement before any stop");
        let reason = if !self.last_ik_converged {
            StopReason::Unreachable
        } else if self.last_limited {
            StopReason::Limits
        } else {
            StopReason::Stalled
        };
        ControlStep::Stop {
            reason,
            best: to_counts(&best.counts, self.len),
        }
    }

    /// The corrected Jacobian J_f(q) + dc/dq at `counts`.
    fn jacobian(&self, solver: &IkSolver<T>, counts: &[T]) -> Result<SMatrix<T, 3, MAX_COUNTS>, Error> {
        let j = solver.robot().tip_jacobian(counts)?;
        Ok(j.position + self.offsets.jacobian(counts))
    }

    /// The next whole-count configuration, or `None` when no step is predicted to help.
    fn propose(&mut self, solver: &IkSolver<T>, best: &Measured<T>) -> Result<Option<CountVector>, Error> {
        let offset = best.tip - best.model;
        self.offsets.fit(offset);
        let far = best.error > self.options.correction_switch_m
            && (!self.far_failed || best.error > T::lit(FAR_ALWAYS_M));
        self.last_limited = false;
        self.last_was_far = false;
        if far {
            if let Some(next) = self.far_step(solver, best, offset)? {
                return Ok(Some(next));
            }
        }
        // near: the better (on the corrected plant) of the Gauss-Newton step in the trust
        // region and the offset fixed point from q_b
        let (qc, limited) = self.local_solve(solver, best)?;
        let step = self.integer_search(solver, &qc, best);
        let qf = self.offset_fixed_point(solver, &best.counts)?;
        let fixed = self.integer_search(solver, &qf, best);
        let mut next = if self.predicted_error(solver, &fixed) < self.predicted_error(solver, &step) {
            fixed
        } else {
            step
        };
        // after a restart, the best configuration of the branches before stays in play:
        // its own Gauss-Newton step (the learnt offset knows its neighbourhood) is taken
        // when the corrected plant predicts it better than the current branch's
        if let Some(overall) = self.overall.filter(|o| o.counts != best.counts) {
            let (qo, _) = self.local_solve(solver, &overall)?;
            let back = self.integer_search(solver, &qo, &overall);
            if differs(&back, &best.counts)
                && self.predicted_error(solver, &back) < self.predicted_error(solver, &next)
            {
                next = back;
            }
        }
        let moved = differs(&next, &best.counts);
        if !moved && !far && best.error > self.options.correction_switch_m && self.since_best > 0 {
            // the local steps are stuck far from the target: one more try from the model's
            // inverse kinematics on the corrected target
            if let Some(next) = self.far_step(solver, best, offset)? {
                return Ok(Some(next));
            }
        }
        self.last_limited = limited && !moved;
        Ok(moved.then_some(next))
    }

    /// |x* - h(q)| at whole counts (infinite where the model has no tip).
    fn predicted_error(&self, solver: &IkSolver<T>, counts: &CountVector) -> T {
        let mut q = [T::zero(); MAX_COUNTS];
        for (d, &c) in q.iter_mut().zip(counts.as_slice()) {
            *d = T::lit(c as f64);
        }
        self.corrected(solver, &q[..self.len])
            .map_or(T::one() / T::zero(), |h| (self.target - h).norm())
    }

    /// The far step (module docs): the model's inverse kinematics on the corrected
    /// target x* - c_b (the branch the solver finds best), then, once offsets have been
    /// measured, the offset fixed point from there; `None` when it does not move.
    fn far_step(
        &mut self,
        solver: &IkSolver<T>,
        best: &Measured<T>,
        offset: Vector3<T>,
    ) -> Result<Option<CountVector>, Error> {
        let n = self.len;
        if self.far_from == Some(best.counts) {
            return Ok(None);
        }
        self.far_from = Some(best.counts);
        let goal = IkTarget::position(self.target - offset);
        let solution = solver.solve(&goal, &best.counts[..n])?;
        self.last_ik_converged = solution.converged;
        let mut qc = [T::zero(); MAX_COUNTS];
        qc[..n].copy_from_slice(solution.counts());
        if self.moves > 0 {
            qc = self.offset_fixed_point(solver, &qc)?;
        }
        let next = self.integer_search(solver, &qc, best);
        if differs(&next, &best.counts) {
            self.last_was_far = true;
            return Ok(Some(next));
        }
        Ok(None)
    }

    /// The model's inverse kinematics on the target less the learnt offset, iterated
    /// from q_b: q_{k+1} = IK(x* - c(q_k)), each solve local to the one before (the
    /// solver's own limits, faces and coverage envelope), a fixed point of
    /// h(q) = f(q) + c(q) = x*, while |x* - h| decreases. Returns the last solution.
    fn offset_fixed_point(
        &self,
        solver: &IkSolver<T>,
        start: &[T; MAX_COUNTS],
    ) -> Result<[T; MAX_COUNTS], Error> {
        let n = self.len;
        let mut q = *start;
        let mut h = self.corrected(solver, &q[..n])?;
        for _ in 0..FIXED_POINT_ITERATIONS {
            let goal = IkTarget::position(self.target - self.offsets.offset(&q[..n]));
            let solution = solver.solve_local(&goal, &q[..n])?;
            let mut t = q;
            t[..n].copy_from_slice(solution.counts());
            let ht = self.corrected(solver, &t[..n])?;
            if (self.target - ht).norm() >= (self.target - h).norm() {
                break;
            }
            q = t;
            h = ht;
        }
        Ok(q)
    }

    /// The corrected plant h(q) = f(q) + c(q), c the learnt offset (module docs).
    fn corrected(&self, solver: &IkSolver<T>, q: &[T]) -> Result<Vector3<T>, Error> {
        Ok(solver.robot().tip(q)? + self.offsets.offset(q))
    }

    /// Minimises |x* - h(q)| over the trust region around q_b inside the count box and
    /// on a supported face, by damped Gauss-Newton steps with J = J_f(q) + dc/dq, an
    /// active set for the bounds and halving line searches. Returns the continuous
    /// solution and whether a bound of the count box cut the step.
    fn local_solve(
        &self,
        solver: &IkSolver<T>,
        best: &Measured<T>,
    ) -> Result<([T; MAX_COUNTS], bool), Error> {
        let n = self.len;
        let mut lower = [T::zero(); MAX_COUNTS];
        let mut upper = [T::zero(); MAX_COUNTS];
        let mut box_lower = [T::zero(); MAX_COUNTS];
        let mut box_upper = [T::zero(); MAX_COUNTS];
        for j in 0..n / 3 {
            let l = solver.limits(j).copied().ok_or(Error::SectionCount)?;
            for ch in 0..3 {
                let i = 3 * j + ch;
                box_lower[i] = l.lower[ch];
                box_upper[i] = l.upper[ch];
                lower[i] = l.lower[ch].max(best.counts[i] - self.trust);
                upper[i] = l.upper[ch].min(best.counts[i] + self.trust);
            }
        }
        let l2 = self.options.damping_m * self.options.damping_m;
        let mut q = best.counts;
        let mut h = self.corrected(solver, &q[..n])?;
        let mut cut = false;
        for _restart in 0..4 {
            for _iteration in 0..8 {
                let r = self.target - h;
                if r.norm() < self.options.noise_m * T::lit(0.1) {
                    break;
                }
                let jac = self.jacobian(solver, &q[..n])?;
                // active set: channels held at a bound
                let mut fixed = [false; MAX_COUNTS];
                let mut dq = [T::zero(); MAX_COUNTS];
                for _ in 0..=n {
                    let mut rr = r;
                    for i in 0..n {
                        if fixed[i] {
                            rr -= jac.column(i) * dq[i];
                        }
                    }
                    let mut jjt = Matrix3::identity() * l2;
                    for i in (0..n).filter(|&i| !fixed[i]) {
                        let c = jac.column(i);
                        jjt += c * c.transpose();
                    }
                    let Some(inv) = jjt.try_inverse() else {
                        break;
                    };
                    let a = inv * rr;
                    let mut violated = false;
                    let held = fixed;
                    for i in (0..n).filter(|&i| !held[i]) {
                        dq[i] = jac.column(i).dot(&a);
                        let v = q[i] + dq[i];
                        if v < lower[i] || v > upper[i] {
                            let bound = if v < lower[i] { lower[i] } else { upper[i] };
                            if bound == box_lower[i] || bound == box_upper[i] {
                                cut = true;
                            }
                            dq[i] = bound - q[i];
                            fixed[i] = true;
                            violated = true;
                        }
                    }
                    if !violated {
                        break;
                    }
                }
                // halving line search on the corrected plant
                let mut alpha = T::one();
                let mut accepted = false;
                for _ in 0..5 {
                    let mut t = q;
                    for i in 0..n {
                        t[i] = (q[i] + alpha * dq[i]).max(lower[i]).min(upper[i]);
                    }
                    if let Ok(ht) = self.corrected(solver, &t[..n]) {
                        if (self.target - ht).norm() < r.norm() {
                            q = t;
                            h = ht;
                            accepted = true;
                            break;
                        }
                    }
                    alpha *= T::lit(0.5);
                }
                if !accepted {
                    break;
                }
            }
            // a section off its supported faces: hold its smallest channel at 0 and redo
            let mut redo = false;
            for j in 0..n / 3 {
                let l = solver.limits(j).copied().ok_or(Error::SectionCount)?;
                let c = [q[3 * j], q[3 * j + 1], q[3 * j + 2]];
                if l.contains(c) {
                    continue;
                }
                let mut k = 3 * j;
                for ch in 0..3 {
                    let i = 3 * j + ch;
                    if upper[i] > T::zero() && (upper[k] == T::zero() || c[ch] < q[k]) {
                        k = i;
                    }
                }
                lower[k] = T::zero();
                upper[k] = T::zero();
                redo = true;
            }
            if !redo {
                break;
            }
            q = best.counts;
            for i in 0..n {
                q[i] = q[i].max(lower[i]).min(upper[i]);
            }
            h = self.corrected(solver, &q[..n])?;
        }
        Ok((q, cut))
    }

    /// Whole counts near the continuous `qc` (rounded, then +-1 per channel while the
    /// linear prediction `predicted + jac (q - qc)` of the measured tip gets closer to
    /// the target), inside the supported region; towards q_b where the rounding leaves it.
    fn integer_search(&self, solver: &IkSolver<T>, qc: &[T; MAX_COUNTS], best: &Measured<T>) -> CountVector {
        let n = self.len;
        let predict = |q: &[T; MAX_COUNTS]| match self.corrected(solver, &q[..n]) {
            Ok(h) => (self.target - h).norm(),
            Err(_) => T::one() / T::zero(),
        };
        let mut q = [T::zero(); MAX_COUNTS];
        for i in 0..n {
            q[i] = qc[i].round();
        }
        // back towards q_b (supported, whole) until supported
        let mut f = T::one();
        while !solver.is_supported(&q[..n]) {
            f *= T::lit(0.5);
            if f < T::lit(0.01) {
                return to_counts(&best.counts, n);
            }
            for i in 0..n {
                q[i] = (best.counts[i] + (qc[i] - best.counts[i]) * f).round();
            }
        }
        let mut cost = predict(&q);
        // +-1 on one channel, then on pairs of channels (the redundant directions of a
        // robot with more counts than the tip has coordinates), while the prediction improves
        for _pass in 0..6 {
            let mut found: Option<([T; MAX_COUNTS], T)> = None;
            let consider = |t: [T; MAX_COUNTS], found: &mut Option<([T; MAX_COUNTS], T)>| {
                let c = predict(&t);
                if c < found.map_or(cost, |f| f.1) && solver.is_supported(&t[..n]) {
                    *found = Some((t, c));
                }
            };
            for i in 0..n {
                for d in [-T::one(), T::one()] {
                    let mut t = q;
                    t[i] += d;
                    consider(t, &mut found);
                }
            }
            if found.is_none() {
                for i in 0..n {
                    for k in i + 1..n {
                        for (di, dk) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                            let mut t = q;
                            t[i] += T::lit(di);
                            t[k] += T::lit(dk);
                            consider(t, &mut found);
                        }
                    }
                }
            }
            match found {
                Some((t, c)) => {
                    q = t;
                    cost = c;
                }
                None => break,
            }
        }
        to_counts(&q, n)
    }
}

/// Whether whole counts differ from a configuration.
fn differs<T: Real>(next: &CountVector, q: &[T; MAX_COUNTS]) -> bool {
    next.as_slice()
        .iter()
        .zip(q)
        .any(|(&c, &b)| T::lit(c as f64) != b)
}

fn to_counts<T: Real>(q: &[T; MAX_COUNTS], n: usize) -> CountVector {
    let mut counts = [0i64; MAX_COUNTS];
    for i in 0..n {
        counts[i] = q[i].round().to_f64() as i64;
    }
    CountVector { counts, len: n }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Robot;

    use crate::robot::thesis_planar_robot as robot;

    /// Runs the controller against `plant` with count-exact moves and exact measurements.
    fn run(
        plant: &Robot<f64>,
        solver: &IkSolver<f64>,
        target: Vector3<f64>,
        tol: f64,
    ) -> (ControlStep, f64, usize) {
        let options = ControlOptions {
            tolerance_m: tol,
            ..ControlOptions::default()
        };
        let mut c = TipController::new(solver, target, options).unwrap();
        let mut counts = [0i64; 6];
        for moves in 0..40 {
            let q: [f64; 6] = counts.map(|v| v as f64);
            let y = plant.tip(&q).unwrap();
            match c.step(solver, &counts, y).unwrap() {
                ControlStep::Move(next) => counts.copy_from_slice(next.as_slice()),
                other => {
                    let q: [f64; 6] = counts.map(|v| v as f64);
                    let at = match other {
                        ControlStep::Stop { best, .. } => {
                            let b: [f64; 6] = core::array::from_fn(|i| best.as_slice()[i] as f64);
                            plant.tip(&b).unwrap()
                        }
                        _ => plant.tip(&q).unwrap(),
                    };
                    return (other, (at - target).norm(), moves);
                }
            }
        }
        panic!("no decision in 40 moves");
    }

    #[test]
    fn reaches_a_plant_that_differs_from_the_model() {
        // the plant's sections are turned 25 degrees further against each other than the
        // model says: its tips differ by centimetres where the distal section bends
        let model = robot(crate::THESIS_SECTION_OFFSET_RAD);
        let plant = robot(crate::THESIS_SECTION_OFFSET_RAD + 25f64.to_radians());
        let solver = IkSolver::new(&model);
        for counts in [
            [20.0, 0.0, 10.0, 0.0, 15.0, 5.0],
            [0.0, 30.0, 0.0, 25.0, 0.0, 12.0],
        ] {
            let target = plant.tip(&counts).unwrap();
            let open = (model.tip(&counts).unwrap() - target).norm();
            assert!(open > 0.005, "the plant should differ: {open}");
            let (step, error, moves) = run(&plant, &solver, target, 1.5e-3);
            assert_eq!(
                step,
                ControlStep::Reached,
                "{counts:?}: {error} after {moves} moves"
            );
            assert!(error <= 1.5e-3, "{error}");
        }
    }

    /// A plant whose sections are turned 25 degrees further against each other than the
    /// model's, one of its tips as the target, and a controller that never reaches it (a
    /// tolerance of 1 um) and ends a branch after one move without improvement, with
    /// `restarts` restarts.
    fn never_reaching(restarts: usize) -> (Robot<f64>, IkSolver<f64>, Vector3<f64>, TipController<f64>) {
        let model = robot(crate::THESIS_SECTION_OFFSET_RAD);
        let plant = robot(crate::THESIS_SECTION_OFFSET_RAD + 25f64.to_radians());
        let solver = IkSolver::new(&model);
        let target = plant.tip(&[20.0, 0.0, 10.0, 0.0, 15.0, 5.0]).unwrap();
        let options = ControlOptions {
            tolerance_m: 1e-6,
            stall_moves: 1,
            restarts,
            ..ControlOptions::default()
        };
        let c = TipController::new(&solver, target, options).unwrap();
        (plant, solver, target, c)
    }

    #[test]
    fn after_a_restart_into_a_worse_branch_the_moves_go_back_to_the_better_one() {
        // one restart
        let (plant, solver, target, mut c) = never_reaching(1);
        let mut counts = [0i64; 6];
        // every configuration measured and its true error (no allocation in this crate)
        let mut measured = [([0i64; 6], 0.0f64); 40];
        let mut len = 0;
        let mut landing = false;
        let mut checked = false;
        let gap = |a: &[i64], b: &[i64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).max().unwrap();
        for _ in 0..40 {
            let q: [f64; 6] = counts.map(|v| v as f64);
            let y = plant.tip(&q).unwrap();
            measured[len] = (counts, (y - target).norm());
            len += 1;
            let restarts = c.restarts();
            let step = c.step(&solver, &counts, y).unwrap();
            if landing {
                // `counts` is where the restart landed, worse than the best before it
                let (best, best_error) = measured[..len - 1]
                    .iter()
                    .copied()
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .unwrap();
                let landed_error = measured[len - 1].1;
                assert!(
                    landed_error > 2.0 * best_error,
                    "the restart should land worse: {landed_error} vs {best_error}"
                );
                // the next move goes back: near the best, or to it (a stop there)
                let next = match step {
                    ControlStep::Move(next) => next,
                    ControlStep::Stop { best, .. } => best,
                    ControlStep::Reached => panic!("reached at {counts:?}"),
                };
                assert!(
                    gap(next.as_slice(), &best) < gap(next.as_slice(), &counts),
                    "after a worse restart at {counts:?} the move should go back near the best {best:?}: {next:?}"
                );
                checked = true;
                break;
            }
            landing = c.restarts() > restarts;
            let ControlStep::Move(next) = step else {
                break;
            };
            counts.copy_from_slice(next.as_slice());
        }
        assert!(checked, "no restart happened");
    }

    #[test]
    fn with_the_restarts_used_up_the_moves_probe_new_neighbours_of_the_best_instead_of_stopping() {
        // no restart: without the probes the loop stops a few moves in
        let (plant, solver, target, mut c) = never_reaching(0);
        let mut counts = [0i64; 6];
        let mut measured = [([0i64; 6], 0.0f64); 31];
        for len in 0..30 {
            let q: [f64; 6] = counts.map(|v| v as f64);
            let y = plant.tip(&q).unwrap();
            measured[len] = (counts, (y - target).norm());
            let best = measured[..=len]
                .iter()
                .copied()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            match c.step(&solver, &counts, y).unwrap() {
                ControlStep::Move(next) => {
                    assert!(
                        measured[..=len].iter().all(|m| m.0 != next.as_slice()),
                        "move {len}: {next:?} was measured already"
                    );
                    counts.copy_from_slice(next.as_slice());
                }
                other => panic!(
                    "move {len}: {other:?} with the best error {:.2} mm, within the near steps' 10 mm",
                    best.1 * 1e3
                ),
            }
        }
        assert_eq!(c.restarts(), 0);
    }

    #[test]
    fn an_unreachable_target_stops_with_a_reason_at_the_best_configuration() {
        let model = robot(crate::THESIS_SECTION_OFFSET_RAD);
        let solver = IkSolver::new(&model);
        // far beside the robot: no configuration comes near
        let target = Vector3::new(0.9, 0.0, 0.1);
        let (step, error, _) = run(&model, &solver, target, 1.5e-3);
        assert!(matches!(step, ControlStep::Stop { .. }), "{step:?}");
        assert!(error > 0.1, "{error}");
        assert!(TipController::new(
            &solver,
            Vector3::new(f64::NAN, 0.0, 0.0),
            ControlOptions::default()
        )
        .is_err());
    }
}
