//! The solver: Levenberg-Marquardt runs on fixed faces, the envelope repair, and the
//! sequence of starts (module docs of [`super`]).

use nalgebra::Vector3;

use super::starts::{SeedTable, MAX_STARTS, NEAREST_SEEDS, SEED_TABLE};
use super::{CoverageEnvelope, IkOptions, IkSolution, IkStatus, IkTarget, SectionLimits};
use crate::dense::cholesky_solve;
use crate::error::{Error, Quantity};
use crate::jacobian::{TipJacobian, MAX_COUNTS};
use crate::model::CountDomain;
use crate::real::math;
use crate::robot::{Robot, MAX_SECTIONS};
use crate::Real;

/// A prepared target.
#[derive(Clone, Copy)]
struct Goal<T: Real> {
    position: Vector3<T>,
    tangent: Option<Vector3<T>>,
}

/// One evaluation of the residual and its Jacobian.
struct Eval<T: Real> {
    /// Target residual rows (position, then tangent) and their Jacobian.
    r: [T; 6],
    j: [[T; MAX_COUNTS]; 6],
    rows: usize,
    /// Envelope rows: section, h - h_max, and the gradient of h.
    env: [(usize, T, [T; 3]); MAX_SECTIONS],
    env_len: usize,
    /// sum of squares of the target rows
    target_ss: T,
    position_error: T,
    tangent_error: T,
    /// some envelope is violated
    outside: bool,
    /// merit: target sum of squares plus w² (h - h_max)_+² (no regularisation)
    ss: T,
}

impl<T: Real> Eval<T> {
    fn blank() -> Self {
        Eval {
            r: [T::zero(); 6],
            j: [[T::zero(); MAX_COUNTS]; 6],
            rows: 3,
            env: [(0, T::zero(), [T::zero(); 3]); MAX_SECTIONS],
            env_len: 0,
            target_ss: T::zero(),
            position_error: T::zero(),
            tangent_error: T::zero(),
            outside: false,
            ss: T::zero(),
        }
    }
}

fn blank_tip_jacobian<T: Real>() -> TipJacobian<T> {
    TipJacobian {
        pose: crate::transform::Pose::identity(),
        position: nalgebra::SMatrix::zeros(),
        angular_body: nalgebra::SMatrix::zeros(),
        columns: 0,
    }
}

/// Per-count bounds of one run.
#[derive(Clone, Copy)]
struct Bounds<T: Real> {
    lo: [T; MAX_COUNTS],
    hi: [T; MAX_COUNTS],
}

impl<T: Real> Bounds<T> {
    #[inline]
    fn clamp(&self, x: &[T; MAX_COUNTS]) -> [T; MAX_COUNTS] {
        core::array::from_fn(|k| x[k].max(self.lo[k]).min(self.hi[k]))
    }
}

/// The end of one start.
#[derive(Clone, Copy)]
struct Run<T: Real> {
    x: [T; MAX_COUNTS],
    target_ss: T,
    position_error: T,
    tangent_error: T,
    /// The tip reached (m).
    tip: Vector3<T>,
    converged: bool,
    stalled: bool,
    iterations: usize,
    /// Ended by [`IkOptions::patience`]: still improving, slowly.
    cut: bool,
    /// The faces the run was confined to.
    faces: [u8; MAX_SECTIONS],
}

/// What one damped step is computed from: the current evaluation, the gradient and
/// Gauss-Newton matrix of the cost, the point and the run's bounds.
#[derive(Clone, Copy)]
struct Step<'a, T: Real> {
    e: &'a Eval<T>,
    g: &'a [T; MAX_COUNTS],
    h: &'a [[T; MAX_COUNTS]; MAX_COUNTS],
    x: &'a [T; MAX_COUNTS],
    bounds: &'a Bounds<T>,
    movable: &'a [bool; MAX_COUNTS],
    inv_scale: &'a [T; MAX_COUNTS],
}

/// One start of a solve's sequence.
#[derive(Clone, Copy)]
enum Start {
    /// The current configuration on its own faces.
    Current,
    /// The current configuration with section `.0` moved to face `.1`.
    CurrentOnFace(usize, u8),
    /// The seed of this rank by tip distance to the target (0 = nearest).
    Seed(usize),
}

/// The longest start sequence: the current configuration, every other face of every
/// section, and the nearest seeds.
const MAX_SEQUENCE: usize = 1 + 7 * MAX_SECTIONS + NEAREST_SEEDS;
/// A seed within this fraction of every channel's range of a start already tried is
/// skipped.
const DISTINCT_START: f64 = 0.02;

/// Inverse kinematics for a [`Robot`] (module docs). Build it once per robot; `solve`
/// takes `&self`, so one solver serves many threads.
///
/// ```
/// use cable_core::{CalibratedSection, CountModel, IkSolver, IkStatus, IkTarget, PlanarModel};
/// use cable_core::{Robot, Section, THESIS_SECTION_OFFSET_RAD};
/// let middle = CalibratedSection {
///     section: Section::thesis_middle(),
///     model: CountModel::Planar(PlanarModel::thesis_middle()),
/// };
/// let distal = CalibratedSection {
///     section: Section::thesis_distal(),
///     model: CountModel::Planar(PlanarModel::thesis_distal()),
/// };
/// let robot = Robot::new(&[middle, distal], THESIS_SECTION_OFFSET_RAD)?;
/// let solver = IkSolver::new(&robot);
/// // A target the robot reaches: the tip of a known configuration.
/// let target = robot.tip(&[150.0, 0.0, 0.0, 0.0, 80.0, 0.0])?;
/// let solution = solver.solve(&IkTarget::position(target), &[0.0; 6])?;
/// assert_eq!(solution.status, IkStatus::Converged);
/// assert!(solution.residual <= solver.options.tolerance);
/// assert!((robot.tip(solution.counts())? - target).norm() <= 1e-6);
/// assert!(solver.is_supported(solution.counts()));
/// # Ok::<(), cable_core::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolver<T: Real> {
    robot: Robot<T>,
    limits: [SectionLimits<T>; MAX_SECTIONS],
    envelopes: [Option<CoverageEnvelope<T>>; MAX_SECTIONS],
    /// Starts: supported configurations and their tips.
    seeds: SeedTable<T>,
    /// Solver settings.
    pub options: IkOptions<T>,
}

impl<T: Real> IkSolver<T> {
    /// A solver for `robot`, with each section's limits from its count model
    /// ([`SectionLimits::from_model`]), no envelopes and default options.
    pub fn new(robot: &Robot<T>) -> Self {
        let inf = T::one() / T::zero();
        let mut limits = [SectionLimits {
            lower: [T::zero(); 3],
            upper: [inf; 3],
            faces: 1 << 7,
        }; MAX_SECTIONS];
        for (j, s) in robot.sections().enumerate() {
            limits[j] = SectionLimits::from_model(&s.model);
        }
        Self {
            robot: *robot,
            limits,
            envelopes: [None; MAX_SECTIONS],
            seeds: SeedTable::build(robot, &limits, &[None; MAX_SECTIONS]),
            options: IkOptions::default(),
        }
    }

    fn rebuild_seeds(&mut self) {
        self.seeds = SeedTable::build(&self.robot, &self.limits, &self.envelopes);
    }

    /// The seed table the solves start from.
    pub fn seeds(&self) -> &SeedTable<T> {
        &self.seeds
    }

    /// Replaces the limits of section `section` (0 = base). Fails on a bad index, a
    /// non-finite or negative lower bound, an inverted box or no face.
    pub fn set_limits(&mut self, section: usize, limits: SectionLimits<T>) -> Result<(), Error> {
        if section >= self.robot.len() {
            return Err(Error::SectionCount);
        }
        for i in 0..3 {
            if !(limits.lower[i].is_finite()
                && limits.lower[i] >= T::zero()
                && limits.upper[i] >= limits.lower[i])
            {
                return Err(Error::OutOfDomain(Quantity::Count));
            }
        }
        if limits.faces == 0 {
            return Err(Error::OutOfDomain(Quantity::Count));
        }
        self.limits[section] = limits;
        self.rebuild_seeds();
        Ok(())
    }

    /// Sets the coverage envelope of section `section` (0 = base).
    pub fn set_envelope(&mut self, section: usize, envelope: CoverageEnvelope<T>) -> Result<(), Error> {
        if section >= self.robot.len() {
            return Err(Error::SectionCount);
        }
        self.envelopes[section] = Some(envelope);
        self.rebuild_seeds();
        Ok(())
    }

    /// The robot.
    pub fn robot(&self) -> &Robot<T> {
        &self.robot
    }

    /// The limits of section `section`.
    pub fn limits(&self, section: usize) -> Option<&SectionLimits<T>> {
        (section < self.robot.len()).then(|| &self.limits[section])
    }

    /// Whether a configuration is in the supported region: every section inside its box,
    /// on a supported face and inside its envelope.
    pub fn is_supported(&self, counts: &[T]) -> bool {
        if counts.len() != self.robot.count_len() {
            return false;
        }
        (0..self.robot.len())
            .all(|j| self.is_section_supported(j, [counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]]))
    }

    /// Whether the counts of section `section` are in its supported region (box, face,
    /// envelope); false for a bad index.
    pub fn is_section_supported(&self, section: usize, counts: [T; 3]) -> bool {
        section < self.robot.len()
            && self.limits[section].contains(counts)
            && self.envelopes[section]
                .as_ref()
                .is_none_or(|e| e.contains(counts))
    }

    /// The coverage envelope of section `section`, if one is set.
    pub fn envelope(&self, section: usize) -> Option<&CoverageEnvelope<T>> {
        self.envelopes.get(section).and_then(|e| e.as_ref())
    }

    /// Solves for `target`, warm-started from (and regularised towards) the `current`
    /// configuration (3 counts per section, any finite values: they are projected into
    /// the region first). Fails only on invalid input (wrong length, non-finite values,
    /// a zero tangent); an unreachable target is an `Ok` with
    /// [`IkStatus::Unreachable`].
    pub fn solve(&self, target: &IkTarget<T>, current: &[T]) -> Result<IkSolution<T>, Error> {
        let (goal, reference) = self.checked(target, current)?;
        Ok(self.solve_goal(&goal, &reference, false, false))
    }

    /// Solves for `target` *locally*, as one step of [`IkSolver::path`] does: warm-started
    /// from and regularised towards `current`, confined to +-[`IkOptions::path_window`] of
    /// each count range around it, with no restarts except face switches that release a
    /// count already at 0. The solution stays on the branch of `current` (the nearest
    /// configuration that reaches the target, or the closest it can come within the
    /// window), where [`IkSolver::solve`] may jump to any start whose tip is nearer.
    /// Fails only on invalid input, as [`IkSolver::solve`] does.
    pub fn solve_local(&self, target: &IkTarget<T>, current: &[T]) -> Result<IkSolution<T>, Error> {
        let (goal, reference) = self.checked(target, current)?;
        Ok(self.solve_goal(&goal, &reference, true, true))
    }

    /// Solves for `target` from `start` only: warm-started from and regularised towards
    /// it, anywhere in the count box, with no restarts except face switches that release
    /// a count already at 0: the solution on the branch of `start`, where
    /// [`IkSolver::solve`] picks among many starts. Fails only on invalid input, as
    /// [`IkSolver::solve`] does.
    pub fn solve_from(&self, target: &IkTarget<T>, start: &[T]) -> Result<IkSolution<T>, Error> {
        let (goal, reference) = self.checked(target, start)?;
        Ok(self.solve_goal(&goal, &reference, true, false))
    }

    /// The goal and the reference configuration of a solve, checked (finite, the right
    /// number of counts, a non-zero tangent).
    fn checked(&self, target: &IkTarget<T>, current: &[T]) -> Result<(Goal<T>, [T; MAX_COUNTS]), Error> {
        let n = self.robot.count_len();
        if current.len() != n {
            return Err(Error::CountsLength);
        }
        let mut reference = [T::zero(); MAX_COUNTS];
        for (d, &c) in reference.iter_mut().zip(current) {
            *d = crate::error::finite(c, Quantity::Count)?;
        }
        for k in 0..3 {
            crate::error::finite(target.position[k], Quantity::Target)?;
        }
        let tangent = match target.tangent {
            None => None,
            Some(t) => {
                let norm = t.norm();
                if !(norm.is_finite() && norm > T::zero()) {
                    return Err(Error::NonFinite(Quantity::Target));
                }
                Some(t / norm)
            }
        };
        let goal = Goal {
            position: target.position,
            tangent,
        };
        Ok((goal, reference))
    }

    /// The number of steps [`IkSolver::path`] produces for these arguments.
    pub fn path_steps(&self, current: &[T], waypoints: &[Vector3<T>], max_step: T) -> Result<usize, Error> {
        if !(max_step > T::zero() && max_step.is_finite()) {
            return Err(Error::OutOfDomain(Quantity::Length));
        }
        let mut prev = self.robot.tip(current)?;
        let mut total = 0usize;
        for w in waypoints {
            for k in 0..3 {
                crate::error::finite(w[k], Quantity::Target)?;
            }
            total += steps(&prev, w, max_step);
            prev = *w;
        }
        Ok(total)
    }

    /// A Cartesian path: from the tip of `current` through `waypoints` (a straight line
    /// for one waypoint), cut into steps of at most `max_step` metres. Continuity comes
    /// first: each step is a *local* solve, warm-started from and regularised towards the
    /// previous step's counts, confined to a window of +-[`IkOptions::path_window`] of
    /// each count range around them, with no restarts except face switches that release
    /// a count already at 0; so consecutive count targets never jump to another branch.
    /// Where the line leaves the supported workspace (or crosses a fold of the count
    /// model, where the tip path turns back) a step stops at the closest configuration
    /// it can reach continuously (status not `Converged`) and the next step continues
    /// from there. Writes the solutions to `out` and returns how many
    /// ([`IkSolver::path_steps`]); fails with [`Error::OutputLength`] when `out` is too
    /// short.
    pub fn path(
        &self,
        current: &[T],
        waypoints: &[Vector3<T>],
        max_step: T,
        out: &mut [IkSolution<T>],
    ) -> Result<usize, Error> {
        let total = self.path_steps(current, waypoints, max_step)?;
        if out.len() < total {
            return Err(Error::OutputLength);
        }
        let mut prev = self.robot.tip(current)?;
        let mut counts = [T::zero(); MAX_COUNTS];
        counts[..current.len()].copy_from_slice(current);
        let n = current.len();
        let mut i = 0;
        for w in waypoints {
            let k = steps(&prev, w, max_step);
            for s in 1..=k {
                let f = T::lit(s as f64) / T::lit(k as f64);
                let p = prev + (*w - prev) * f;
                let sol = self.solve_goal(
                    &Goal {
                        position: p,
                        tangent: None,
                    },
                    &counts,
                    true,
                    true,
                );
                counts[..n].copy_from_slice(sol.counts());
                out[i] = sol;
                i += 1;
            }
            prev = *w;
        }
        Ok(i)
    }

    fn scale(&self, k: usize) -> T {
        self.limits[k / 3].scale(k % 3)
    }

    /// The box a run works in: the section limits, the channels off the chosen faces
    /// fixed at 0 and, for a path step, a window of +-`path_window` of each range
    /// around the previous counts.
    fn bounds(&self, faces: &[u8; MAX_SECTIONS], window: Option<&[T; MAX_COUNTS]>) -> Bounds<T> {
        let mut b = Bounds {
            lo: [T::zero(); MAX_COUNTS],
            hi: [T::zero(); MAX_COUNTS],
        };
        for k in 0..self.robot.count_len() {
            let (j, i) = (k / 3, k % 3);
            if faces[j] & (1 << i) == 0 {
                continue;
            }
            let lim = &self.limits[j];
            let (mut lo, mut hi) = (lim.lower[i], lim.upper[i]);
            if let Some(center) = window {
                let w = self.options.path_window * self.scale(k);
                let (wl, wh) = (lo.max(center[k] - w), hi.min(center[k] + w));
                if wl <= wh {
                    (lo, hi) = (wl, wh);
                }
            }
            b.lo[k] = lo;
            b.hi[k] = hi;
        }
        b
    }

    fn evaluate(&self, x: &[T; MAX_COUNTS], goal: &Goal<T>, faces: &[u8; MAX_SECTIONS]) -> Option<Eval<T>> {
        let mut e = Eval::blank();
        let mut tj = blank_tip_jacobian();
        self.evaluate_into(x, goal, faces, &mut e, &mut tj).then_some(e)
    }

    /// Evaluates into `e` (using `tj` as scratch); false when the configuration cannot
    /// be evaluated. Only the first `n` columns of `e.j` are written.
    fn evaluate_into(
        &self,
        x: &[T; MAX_COUNTS],
        goal: &Goal<T>,
        faces: &[u8; MAX_SECTIONS],
        e: &mut Eval<T>,
        tj: &mut TipJacobian<T>,
    ) -> bool {
        let n = self.robot.count_len();
        if self.robot.tip_jacobian_into(&x[..n], tj).is_err() {
            return false;
        }
        e.rows = 3;
        e.env_len = 0;
        e.target_ss = T::zero();
        e.tangent_error = T::zero();
        e.outside = false;
        let d = tj.pose.translation - goal.position;
        for i in 0..3 {
            e.r[i] = d[i];
            for k in 0..n {
                e.j[i][k] = tj.position[(i, k)];
            }
        }
        e.position_error = d.norm();
        if let Some(t_goal) = goal.tangent {
            let w = self.options.tangent_weight;
            let t = tj.tangent();
            for i in 0..3 {
                e.r[3 + i] = w * (t[i] - t_goal[i]);
            }
            for k in 0..n {
                let dt = tj.tangent_derivative(k);
                for i in 0..3 {
                    e.j[3 + i][k] = w * dt[i];
                }
            }
            e.tangent_error = math::atan2(t.cross(&t_goal).norm(), t.dot(&t_goal));
            e.rows = 6;
        }
        for i in 0..e.rows {
            e.target_ss += e.r[i] * e.r[i];
        }
        e.ss = e.target_ss;
        let wh = self.options.envelope_weight;
        for (jsec, env) in self.envelopes[..self.robot.len()].iter().enumerate() {
            if let Some(env) = env {
                let c = [x[3 * jsec], x[3 * jsec + 1], x[3 * jsec + 2]];
                let (h, g) = env.leverage_with_gradient_masked(c, faces[jsec]);
                if !h.is_finite() {
                    return false;
                }
                let dh = h - env.max_leverage;
                if dh > T::zero() {
                    e.outside = true;
                    e.ss += wh * wh * dh * dh;
                }
                e.env[e.env_len] = (jsec, dh, g);
                e.env_len += 1;
            }
        }
        e.ss.is_finite() && e.position_error.is_finite()
    }

    fn reached(&self, e: &Eval<T>, goal: &Goal<T>) -> bool {
        !e.outside
            && e.position_error <= self.options.tolerance
            && (goal.tangent.is_none() || e.tangent_error <= self.options.tangent_tolerance)
    }

    fn reg_cost(&self, x: &[T; MAX_COUNTS], reference: &[T; MAX_COUNTS], mu: T) -> T {
        let mut acc = T::zero();
        for k in 0..self.robot.count_len() {
            let d = (x[k] - reference[k]) / self.scale(k);
            acc += d * d;
        }
        mu * mu * acc
    }

    /// One Levenberg-Marquardt run on fixed faces.
    fn run(
        &self,
        start: &[T; MAX_COUNTS],
        bounds: &Bounds<T>,
        faces: &[u8; MAX_SECTIONS],
        reference: &[T; MAX_COUNTS],
        goal: &Goal<T>,
        (max_iterations, patience): (usize, usize),
    ) -> Option<Run<T>> {
        let n = self.robot.count_len();
        let opt = &self.options;
        let two = T::lit(2.0);
        let wh2 = opt.envelope_weight * opt.envelope_weight;
        let mut x = bounds.clamp(start);
        if !self.inside_envelopes(&x) {
            if let Some(r) = self.repair(&x, bounds, faces, 30) {
                x = r;
            }
        }
        // two evaluation buffers: the current point and the trial, swapped by index
        let mut bufs = [Eval::blank(), Eval::blank()];
        let mut cur = 0usize;
        let mut tj = blank_tip_jacobian();
        if !self.evaluate_into(&x, goal, faces, &mut bufs[0], &mut tj) {
            return None;
        }
        let mut mu = opt.regularization;
        let polish = T::lit(100.0) * opt.tolerance;
        let mut cost = bufs[0].ss + self.reg_cost(&x, reference, mu);
        let mut lambda = T::lit(1e-3);
        let mut nu = two;
        let mut iterations = 0;
        let mut stalled = false;
        let mut cut = false;
        let mut slow = 0;
        // the cost after the last accepted step over the cost before it
        let mut last_ratio = T::zero();
        // which variables may move at all (on the face, with a non-empty range)
        let mut movable = [false; MAX_COUNTS];
        let mut inv_scale = [T::zero(); MAX_COUNTS];
        for k in 0..n {
            movable[k] = bounds.hi[k] > bounds.lo[k];
            inv_scale[k] = T::one() / self.scale(k);
        }
        // work arrays, allocated once per run; only their leading n x n blocks are used
        let mut h = [[T::zero(); MAX_COUNTS]; MAX_COUNTS];
        let mut m = [[T::zero(); MAX_COUNTS]; MAX_COUNTS];
        while !self.reached(&bufs[cur], goal) {
            if iterations >= max_iterations {
                break;
            }
            if iterations >= patience && last_ratio > T::lit(0.9) {
                cut = true;
                break;
            }
            iterations += 1;
            let [b0, b1] = &mut bufs;
            let (e, et) = if cur == 0 { (&*b0, b1) } else { (&*b1, b0) };
            if mu == opt.regularization && mu > T::zero() && math::sqrt(e.target_ss) < polish {
                // close to the target: weaken the regularisation 100-fold so it cannot
                // bias the residual (its bias scales with mu²), while directions the
                // target hardly sees stay anchored to the current configuration
                mu *= T::lit(0.01);
                cost = e.ss + self.reg_cost(&x, reference, mu);
            }
            // Gradient and Gauss-Newton matrix of cost/2 from the target rows, the
            // violated envelopes and the regularisation: the true local model.
            let mut g = [T::zero(); MAX_COUNTS];
            for k in 0..n {
                let mut acc = T::zero();
                for i in 0..e.rows {
                    acc += e.j[i][k] * e.r[i];
                }
                let d2 = inv_scale[k] * inv_scale[k];
                g[k] = acc + mu * mu * d2 * (x[k] - reference[k]);
                for l in 0..=k {
                    let mut acc = T::zero();
                    for i in 0..e.rows {
                        acc += e.j[i][k] * e.j[i][l];
                    }
                    h[k][l] = acc;
                }
                h[k][k] += mu * mu * d2;
            }
            for r in 0..e.env_len {
                let (j, dh, grad) = e.env[r];
                if dh > T::zero() {
                    for a in 0..3 {
                        g[3 * j + a] += wh2 * dh * grad[a];
                        for b in 0..=a {
                            h[3 * j + a][3 * j + b] += wh2 * grad[a] * grad[b];
                        }
                    }
                }
            }
            for k in 0..n {
                for l in 0..k {
                    h[l][k] = h[k][l];
                }
            }
            // The damped step, retried with more damping until accepted. A step whose
            // linearisation leaves an envelope is re-solved with that envelope's
            // linearised constraint h + grad h . step = h_max as a heavy row ("virtual"
            // row), so it slides along the envelope instead of bouncing off it.
            let mut accepted = false;
            let mut attempts = 0;
            while lambda < T::lit(1e12) && attempts < 40 {
                attempts += 1;
                let Some(mut step) = self.damped_step(
                    &Step {
                        e,
                        g: &g,
                        h: &h,
                        x: &x,
                        bounds,
                        movable: &movable,
                        inv_scale: &inv_scale,
                    },
                    lambda,
                    &mut m,
                ) else {
                    lambda *= nu;
                    nu = nu + nu;
                    continue;
                };
                let mut trial = x;
                for k in 0..n {
                    trial[k] += step[k];
                }
                let mut trial = bounds.clamp(&trial);
                let mut valid = self.evaluate_into(&trial, goal, faces, et, &mut tj);
                if valid && et.outside {
                    // second-order correction: back onto the (curved) envelope
                    if let Some(r) = self.repair(&trial, bounds, faces, 6) {
                        trial = r;
                        valid = self.evaluate_into(&trial, goal, faces, et, &mut tj);
                    }
                }
                let mut step_norm = T::zero();
                for k in 0..n {
                    step[k] = trial[k] - x[k];
                    let s = step[k] * inv_scale[k];
                    step_norm += s * s;
                }
                if step_norm <= T::lit(1e-28) {
                    stalled = true;
                    break;
                }
                // predicted decrease of the cost (true local model) for the taken step
                let mut pred = T::zero();
                for k in 0..n {
                    let hk = (0..n).fold(T::zero(), |a, l| a + h[k][l] * step[l]);
                    pred -= two * g[k] * step[k] + step[k] * hk;
                }
                if valid {
                    let ct = et.ss + self.reg_cost(&trial, reference, mu);
                    let actual = cost - ct;
                    if actual > T::zero() {
                        let rho = if pred > T::zero() { actual / pred } else { T::one() };
                        let t = two * rho - T::one();
                        lambda *= T::lit(1.0 / 3.0).max(T::one() - t * t * t);
                        nu = two;
                        slow = if actual <= T::lit(1e-10) * cost {
                            slow + 1
                        } else {
                            0
                        };
                        last_ratio = ct / cost;
                        x = trial;
                        cost = ct;
                        accepted = true;
                        break;
                    }
                }
                lambda *= nu;
                nu = nu + nu;
            }
            if accepted {
                cur = 1 - cur;
            }
            if !accepted || slow >= 3 {
                stalled = true;
            }
            if stalled {
                let e = &bufs[cur];
                if mu > T::zero() && !e.outside && e.position_error > opt.tolerance {
                    // the regularisation may be what holds the solution: drop it
                    mu = T::zero();
                    cost = e.ss;
                    lambda = T::lit(1e-3);
                    nu = two;
                    slow = 0;
                    stalled = false;
                    continue;
                }
                break;
            }
        }
        let mut e = &bufs[cur];
        let mut repaired = Eval::blank();
        if e.outside {
            x = self.repair(&x, bounds, faces, 30)?;
            if !self.evaluate_into(&x, goal, faces, &mut repaired, &mut tj) || repaired.outside {
                return None;
            }
            e = &repaired;
        }
        Some(Run {
            x,
            target_ss: e.target_ss,
            position_error: e.position_error,
            tangent_error: e.tangent_error,
            tip: goal.position + Vector3::new(e.r[0], e.r[1], e.r[2]),
            converged: self.reached(e, goal),
            stalled,
            iterations,
            cut,
            faces: *faces,
        })
    }

    /// The damped Gauss-Newton step of one attempt (Levenberg-Marquardt with damping
    /// `lambda`) over the free variables (movable, not pushed outwards at a bound),
    /// re-solved once with the linearised constraint of each envelope the step would
    /// leave as a heavy row; `None` when the damped matrix is not positive definite.
    fn damped_step(
        &self,
        st: &Step<'_, T>,
        lambda: T,
        m: &mut [[T; MAX_COUNTS]; MAX_COUNTS],
    ) -> Option<[T; MAX_COUNTS]> {
        let Step {
            e,
            g,
            h,
            x,
            bounds,
            movable,
            inv_scale,
        } = *st;
        let n = self.robot.count_len();
        let wh2 = self.options.envelope_weight * self.options.envelope_weight;
        let tiny = T::lit(1e-24);
        let mut gs = *g;
        // per section: the envelope row used as a virtual row, if any
        let mut virt = [usize::MAX; MAX_SECTIONS];
        let mut step = [T::zero(); MAX_COUNTS];
        let mut solved = false;
        for pass in 0..2 {
            let mut free = [0usize; MAX_COUNTS];
            let mut nf = 0;
            for k in 0..n {
                if !movable[k] {
                    continue;
                }
                let (lo, hi) = (bounds.lo[k], bounds.hi[k]);
                if (x[k] <= lo && gs[k] > T::zero()) || (x[k] >= hi && gs[k] < T::zero()) {
                    continue;
                }
                free[nf] = k;
                nf += 1;
            }
            if nf == 0 {
                break;
            }
            let mut rhs = [T::zero(); MAX_COUNTS];
            for a in 0..nf {
                let ka = free[a];
                let va = virt[ka / 3];
                for b in 0..=a {
                    let kb = free[b];
                    let mut v = h[ka][kb];
                    if va != usize::MAX && kb / 3 == ka / 3 {
                        let grad = e.env[va].2;
                        v += wh2 * grad[ka % 3] * grad[kb % 3];
                    }
                    m[a][b] = v;
                }
                let d2 = inv_scale[ka] * inv_scale[ka];
                m[a][a] += lambda * (h[ka][ka] + tiny * d2) + tiny * d2;
                rhs[a] = -gs[ka];
            }
            if !cholesky_solve(m, &mut rhs, nf) {
                break;
            }
            step = [T::zero(); MAX_COUNTS];
            for a in 0..nf {
                step[free[a]] = rhs[a];
            }
            solved = true;
            if pass == 1 {
                break;
            }
            let mut more = false;
            for r in 0..e.env_len {
                let (j, dh, grad) = e.env[r];
                if dh > T::zero() {
                    continue;
                }
                let lin = dh + (0..3).fold(T::zero(), |a, i| a + grad[i] * step[3 * j + i]);
                if lin > T::zero() {
                    virt[j] = r;
                    for i in 0..3 {
                        gs[3 * j + i] += wh2 * dh * grad[i];
                    }
                    more = true;
                }
            }
            if !more {
                break;
            }
        }
        solved.then_some(step)
    }

    fn inside_envelopes(&self, x: &[T; MAX_COUNTS]) -> bool {
        (0..self.robot.len()).all(|j| {
            self.envelopes[j].as_ref().is_none_or(|e| {
                // mask 0: the value only, skipping the monomials of channels at 0
                e.leverage_with_gradient_masked([x[3 * j], x[3 * j + 1], x[3 * j + 2]], 0)
                    .0
                    <= e.max_leverage
            })
        })
    }

    /// Moves every section that violates its envelope back inside: Newton steps on
    /// h(sigma) = h_max along its gradient, within the run's bounds; the face's most
    /// central training row if that fails, except for a trial point (`max_iter` < 30),
    /// which is then left as it is (`None`).
    fn repair(
        &self,
        x: &[T; MAX_COUNTS],
        bounds: &Bounds<T>,
        faces: &[u8; MAX_SECTIONS],
        max_iter: usize,
    ) -> Option<[T; MAX_COUNTS]> {
        let mut out = *x;
        for j in 0..self.robot.len() {
            let Some(env) = self.envelopes[j].as_ref() else {
                continue;
            };
            let (lo, hi) = (&bounds.lo[3 * j..3 * j + 3], &bounds.hi[3 * j..3 * j + 3]);
            let clamp = |c: [T; 3]| -> [T; 3] { core::array::from_fn(|i| c[i].max(lo[i]).min(hi[i])) };
            let mut c = [out[3 * j], out[3 * j + 1], out[3 * j + 2]];
            let goal = env.max_leverage * (T::one() - T::lit(1e-6));
            let mut ok = env.leverage_with_gradient_masked(c, 0).0 <= env.max_leverage;
            let mut iter = 0;
            while !ok && iter < max_iter {
                iter += 1;
                let (h, g) = env.leverage_with_gradient_masked(c, faces[j]);
                let mut gg = T::zero();
                let mut dir = [T::zero(); 3];
                for i in 0..3 {
                    let blocked = !(hi[i] > lo[i])
                        || (c[i] <= lo[i] && g[i] > T::zero())
                        || (c[i] >= hi[i] && g[i] < T::zero());
                    if !blocked {
                        dir[i] = g[i];
                        gg += g[i] * g[i];
                    }
                }
                if !(gg > T::zero()) {
                    break;
                }
                let t = (h - goal) / gg;
                c = clamp(core::array::from_fn(|i| c[i] - t * dir[i]));
                ok = env.leverage_with_gradient_masked(c, 0).0 <= env.max_leverage;
            }
            if !ok {
                if max_iter < 30 {
                    // a trial point: leave it to the penalty rather than jump away
                    return None;
                }
                c = clamp(env.anchor(faces[j])?);
                if !env.contains(c) {
                    return None;
                }
            }
            out[3 * j..3 * j + 3].copy_from_slice(&c);
        }
        Some(out)
    }

    /// The start sequence of a solve (module docs): for a global solve the current
    /// configuration goes first only when its tip is at least as near the target as the
    /// nearest seed's, and otherwise only after the nearest seeds; a local solve (a path
    /// step) tries the current configuration and its face switches only.
    fn sequence(
        &self,
        goal: &Goal<T>,
        reference: &[T; MAX_COUNTS],
        faces0: &[u8; MAX_SECTIONS],
        nearest: T,
        local: bool,
    ) -> ([Start; MAX_SEQUENCE], usize) {
        let mut seq = [Start::Current; MAX_SEQUENCE];
        let mut len = 0;
        let mut push = |s: Start| {
            seq[len] = s;
            len += 1;
        };
        let seeds = if local {
            0
        } else {
            self.seeds.len().min(NEAREST_SEEDS)
        };
        let near = local
            || self
                .robot
                .tip(&reference[..self.robot.count_len()])
                .is_ok_and(|p| (p - goal.position).norm_squared() <= nearest);
        if near {
            push(Start::Current);
        }
        if !local {
            for r in 0..seeds.min(2) {
                push(Start::Seed(r));
            }
        }
        let faces = |push: &mut dyn FnMut(Start)| {
            for j in 0..self.robot.len() {
                for f in 0..8u8 {
                    if self.limits[j].faces & (1 << f) == 0 || f == faces0[j] {
                        continue;
                    }
                    let c = [reference[3 * j], reference[3 * j + 1], reference[3 * j + 2]];
                    if local && CountDomain::pattern(c) & !f != 0 {
                        // switching to this face would release a non-zero count: a jump
                        continue;
                    }
                    push(Start::CurrentOnFace(j, f));
                }
            }
        };
        if near {
            faces(&mut push);
        }
        if !local {
            for r in 2..seeds {
                push(Start::Seed(r));
            }
        }
        if !near {
            push(Start::Current);
            faces(&mut push);
        }
        (seq, len)
    }

    fn solve_goal(
        &self,
        goal: &Goal<T>,
        reference: &[T; MAX_COUNTS],
        local: bool,
        windowed: bool,
    ) -> IkSolution<T> {
        let sections = self.robot.len();
        let n = self.robot.count_len();
        let faces_of = |x: &[T; MAX_COUNTS]| {
            let mut f = [0u8; MAX_SECTIONS];
            for j in 0..sections {
                f[j] = self.limits[j].face_of([x[3 * j], x[3 * j + 1], x[3 * j + 2]]);
            }
            f
        };
        let faces0 = faces_of(reference);
        // every seed's distance to the target; the nearest seeds in order only once a
        // second seed is needed
        let mut dist = [T::zero(); SEED_TABLE];
        let (first, d0) = if local {
            (usize::MAX, T::one() / T::zero())
        } else {
            self.seeds.distances(&goal.position, &mut dist)
        };
        let mut nearest: Option<[usize; NEAREST_SEEDS]> = None;
        let (seq, len) = self.sequence(goal, reference, &faces0, d0, local);
        let mut best: Option<Run<T>> = None;
        let mut iterations = 0;
        let mut starts = 0;
        let max_starts = self.options.max_starts.clamp(1, MAX_STARTS);
        let mut tried = [[T::zero(); MAX_COUNTS]; MAX_STARTS];
        for s in &seq[..len] {
            if starts >= max_starts {
                break;
            }
            let (start, faces) = match *s {
                Start::Current => (*reference, faces0),
                Start::CurrentOnFace(j, f) => {
                    let mut faces = faces0;
                    faces[j] = f;
                    (*reference, faces)
                }
                Start::Seed(r) => {
                    let i = if r == 0 {
                        first
                    } else {
                        nearest.get_or_insert_with(|| self.seeds.nearest(&dist))[r]
                    };
                    if i >= self.seeds.len() {
                        continue;
                    }
                    let x = self.seeds.counts(i);
                    let close = |y: &[T; MAX_COUNTS]| {
                        (0..n).all(|k| (x[k] - y[k]).abs() <= T::lit(DISTINCT_START) * self.scale(k))
                    };
                    if tried[..starts].iter().any(close) {
                        continue;
                    }
                    (x, faces_of(&x))
                }
            };
            tried[starts] = start;
            starts += 1;
            let bounds = self.bounds(&faces, (local && windowed).then_some(reference));
            let budget = (self.options.max_iterations, self.options.patience);
            let Some(run) = self.run(&start, &bounds, &faces, reference, goal, budget) else {
                continue;
            };
            iterations += run.iterations;
            let better = match &best {
                None => true,
                Some(b) => {
                    (run.converged && !b.converged)
                        || (run.converged == b.converged && run.target_ss < b.target_ss)
                }
            };
            if better {
                best = Some(run);
            }
            if run.converged {
                break;
            }
        }
        // No start converged, and the best one was cut short while still improving: let
        // it finish the iterations it had left (the patience only orders the work).
        if let Some(b) = best.filter(|b| !b.converged && b.cut) {
            let bounds = self.bounds(&b.faces, (local && windowed).then_some(reference));
            let budget = (self.options.max_iterations - b.iterations, usize::MAX);
            if let Some(run) = self.run(&b.x, &bounds, &b.faces, reference, goal, budget) {
                iterations += run.iterations;
                if run.converged || run.target_ss < b.target_ss {
                    best = Some(run);
                }
            }
        }
        let best =
            best.unwrap_or_else(|| self.fallback(reference, &self.bounds(&faces0, None), &faces0, goal));
        let status = if best.converged {
            IkStatus::Converged
        } else if best.stalled {
            IkStatus::Unreachable
        } else {
            IkStatus::IterationLimit
        };
        let mut counts = [T::zero(); MAX_COUNTS];
        counts[..n].copy_from_slice(&best.x[..n]);
        IkSolution {
            counts,
            len: n,
            tip: best.tip,
            residual: best.position_error,
            tangent_error: best.tangent_error,
            iterations,
            starts,
            status,
            converged: best.converged,
        }
    }

    /// A configuration in the region when no start produced a valid run (only for
    /// degenerate models): the projected current configuration, repaired into the
    /// envelopes; its errors are reported as infinite if it cannot be evaluated.
    fn fallback(
        &self,
        reference: &[T; MAX_COUNTS],
        bounds: &Bounds<T>,
        faces: &[u8; MAX_SECTIONS],
        goal: &Goal<T>,
    ) -> Run<T> {
        let x = bounds.clamp(reference);
        let x = self.repair(&x, bounds, faces, 30).unwrap_or(x);
        let inf = T::one() / T::zero();
        let nan = T::zero() / T::zero();
        let (pe, te, ss, tip) = match self.evaluate(&x, goal, faces) {
            Some(e) => (
                e.position_error,
                e.tangent_error,
                e.target_ss,
                goal.position + Vector3::new(e.r[0], e.r[1], e.r[2]),
            ),
            None => (inf, inf, inf, Vector3::new(nan, nan, nan)),
        };
        Run {
            x,
            target_ss: ss,
            position_error: pe,
            tangent_error: te,
            tip,
            converged: false,
            stalled: true,
            iterations: 0,
            cut: false,
            faces: *faces,
        }
    }
}

/// Number of steps of at most `max_step` from `a` to `b` (at least 1).
fn steps<T: Real>(a: &Vector3<T>, b: &Vector3<T>, max_step: T) -> usize {
    let d = (*b - *a).norm() / max_step;
    let n = d.ceil().to_f64();
    if n.is_finite() && n >= 1.0 {
        n.min(1e6) as usize
    } else {
        1
    }
}
