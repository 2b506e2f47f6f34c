//! Batch kernels: the data path of the Python package, as plain Rust over slices.
//!
//! Every function here takes row-major (C-order) `f64` slices and writes into
//! caller-provided output slices, one row at a time through `cable_core`. Nothing here
//! knows about Python: the `#[pyfunction]` wrappers in `lib.rs` check shapes, release the
//! GIL and call these. This module is the one place to swap in a SIMD or multi-threaded
//! batch path later; the signatures (slice in, slice out, first failing row reported)
//! are what the wrappers rely on.
//!
//! Layouts (N rows, S sections, k points per section):
//! * lengths, counts of one section: `3 N`, row i at `[3 i .. 3 i + 3]`;
//! * robot counts: `3 S N`, row i at `[3 S i ..]`, sections base to tip;
//! * shape columns: `N` (or `N S`, index `i S + j`) each;
//! * poses: `16 N` (or `16 S N`), each a row-major 4x4 homogeneous matrix;
//! * backbone: `3 (1 + S k) N`;
//! * tip Jacobians: `9 S N`, row i a row-major (3, 3 S) matrix at `[9 S i ..]`;
//! * IK targets: `3 N`.
//!
//! Errors carry the 0-based row (and section) of the *first* failing row; outputs are
//! then unspecified.

use core::fmt;

use cable_core::nalgebra::Vector3;
use cable_core::{
    chain_backbone, chain_pose, chain_section_poses, Arc, Coverage, Error, FitError, IkSolver, IkTarget,
    PlanarFit, PlanarModel, Poly27, Poly27Fit, Pose, Quantity, Robot, Section, MAX_COUNTS, MAX_SECTIONS,
};

/// Why a batch failed.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum BatchError {
    /// The model rejected row `row` (0-based); `section` (0 = base) for robot batches.
    Row {
        /// Row index.
        row: usize,
        /// Section index, for robot batches.
        section: Option<usize>,
        /// What the model said.
        error: Error,
    },
    /// An argument that applies to the whole batch (section geometry, points per section)
    /// is invalid.
    Argument(Error),
    /// Strict mode: the counts of a row lie outside the data a section's model was
    /// fitted on.
    Coverage {
        /// Row index.
        row: usize,
        /// Section index.
        section: usize,
        /// Where the counts lie.
        coverage: Coverage,
        /// The section's three counts.
        counts: [f64; 3],
        /// The fitted range of the offending channel (for `OutsideRange`).
        range: [f64; 2],
    },
    /// A fit failed.
    Fit(FitError),
    /// Target `row` (0-based) of an inverse-kinematics batch is NaN or infinite.
    NonFiniteTarget {
        /// Row index.
        row: usize,
    },
    /// Slices of inconsistent lengths (a bug in the caller, not in the data).
    Length {
        /// Which slice.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        found: usize,
    },
}

impl fmt::Display for BatchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BatchError::Row {
                row,
                section: None,
                error,
            } => write!(f, "row {row}: {error}"),
            BatchError::Row {
                row,
                section: Some(s),
                error,
            } => write!(f, "row {row}, section {s}: {error}"),
            BatchError::Argument(e) => write!(f, "{e}"),
            BatchError::Coverage {
                row,
                section,
                coverage,
                counts,
                range,
            } => match coverage {
                Coverage::OutsideRange { channel } => write!(
                    f,
                    "row {row}, section {section}: count sigma{} = {} is outside the range the model was fitted on [{}, {}]",
                    channel + 1,
                    counts[*channel as usize],
                    range[0],
                    range[1]
                ),
                Coverage::UnseenPattern => write!(
                    f,
                    "row {row}, section {section}: counts ({}, {}, {}) pull a combination of tendons the model never saw in its fit data",
                    counts[0], counts[1], counts[2]
                ),
                Coverage::BeyondData => write!(
                    f,
                    "row {row}, section {section}: counts ({}, {}, {}) lie farther from the model's fit data than any fitted row",
                    counts[0], counts[1], counts[2]
                ),
                Coverage::Covered => write!(f, "row {row}, section {section}: covered"),
            },
            BatchError::Fit(e) => write!(f, "{e}"),
            BatchError::NonFiniteTarget { row } => {
                write!(f, "row {row}: target tip position (m) is not finite")
            }
            BatchError::Length {
                what,
                expected,
                found,
            } => write!(f, "{what}: expected {expected} values, found {found}"),
        }
    }
}

impl std::error::Error for BatchError {}

type Result<T> = core::result::Result<T, BatchError>;

fn check_len(what: &'static str, slice_len: usize, expected: usize) -> Result<()> {
    if slice_len == expected {
        Ok(())
    } else {
        Err(BatchError::Length {
            what,
            expected,
            found: slice_len,
        })
    }
}

fn row_err(row: usize, error: Error) -> BatchError {
    BatchError::Row {
        row,
        section: None,
        error,
    }
}

/// Output columns of a shape batch, each of the same length.
#[derive(Debug)]
pub struct ShapeColumns<'a> {
    /// Curvature kappa (1/m), 0 when straight.
    pub curvature: &'a mut [f64],
    /// Bending angle phi (rad), >= 0.
    pub phi: &'a mut [f64],
    /// Bending-plane angle theta (rad) in (-pi, pi], 0 when straight.
    pub theta: &'a mut [f64],
    /// Arc length s (m).
    pub arc_length: &'a mut [f64],
    /// Radius of curvature lambda (m), +inf when straight.
    pub radius: &'a mut [f64],
}

impl ShapeColumns<'_> {
    fn check(&self, n: usize) -> Result<()> {
        check_len("curvature", self.curvature.len(), n)?;
        check_len("phi", self.phi.len(), n)?;
        check_len("theta", self.theta.len(), n)?;
        check_len("arc_length", self.arc_length.len(), n)?;
        check_len("radius", self.radius.len(), n)
    }

    #[inline]
    fn write(&mut self, i: usize, arc: &Arc<f64>) {
        self.curvature[i] = arc.curvature();
        self.phi[i] = arc.bending_angle();
        self.theta[i] = arc.plane_angle();
        self.arc_length[i] = arc.arc_length();
        self.radius[i] = arc.radius();
    }
}

/// Shapes from observed tendon length changes (`compression = None`) or from modeled
/// changes plus compression (eqs. 5.1-5.6). `lengths` is `3 N`, `compression` `N`.
pub fn shapes_from_lengths(
    section: &Section<f64>,
    lengths: &[f64],
    compression: Option<&[f64]>,
    mut out: ShapeColumns<'_>,
) -> Result<()> {
    let n = lengths.len() / 3;
    check_len("lengths", lengths.len(), 3 * n)?;
    if let Some(c) = compression {
        check_len("compression", c.len(), n)?;
    }
    out.check(n)?;
    for (i, l) in lengths.chunks_exact(3).enumerate() {
        let l = [l[0], l[1], l[2]];
        let arc = match compression {
            None => section.arc_from_observed(l),
            Some(c) => section.arc_from_modeled(l, c[i]),
        }
        .map_err(|e| row_err(i, e))?;
        out.write(i, &arc);
    }
    Ok(())
}

/// The arc of a row given as bending angle phi (rad, >= 0), plane angle theta (rad) and
/// arc length s (m, > 0).
fn arc_from_phi(phi: f64, theta: f64, s: f64) -> core::result::Result<Arc<f64>, Error> {
    if !phi.is_finite() {
        return Err(Error::NonFinite(Quantity::BendingAngle));
    }
    if phi < 0.0 {
        return Err(Error::Negative(Quantity::BendingAngle));
    }
    if !theta.is_finite() {
        return Err(Error::NonFinite(Quantity::PlaneAngle));
    }
    let (st, ct) = theta.sin_cos();
    Arc::from_bending_vector(phi * ct, phi * st, s)
}

/// Observed tendon length changes of shapes (eqs. 5.20-5.22): `phi`, `theta`,
/// `arc_length` are `N` each, `out` is `3 N`.
pub fn lengths_from_shapes(
    section: &Section<f64>,
    phi: &[f64],
    theta: &[f64],
    arc_length: &[f64],
    out: &mut [f64],
) -> Result<()> {
    let n = phi.len();
    check_len("theta", theta.len(), n)?;
    check_len("arc_length", arc_length.len(), n)?;
    check_len("out", out.len(), 3 * n)?;
    for (i, o) in out.chunks_exact_mut(3).enumerate() {
        let arc = arc_from_phi(phi[i], theta[i], arc_length[i]).map_err(|e| row_err(i, e))?;
        o.copy_from_slice(&section.observed_lengths(&arc));
    }
    Ok(())
}

/// Frames at the end of each section for measured (or any) shapes chained by eq. 5.46:
/// `phi`, `theta`, `arc_length` are `S N` (index `i S + j`, sections base to tip),
/// `out` is `16 S N`.
pub fn shape_poses(
    sections: usize,
    phi: &[f64],
    theta: &[f64],
    arc_length: &[f64],
    section_offset: f64,
    out: &mut [f64],
) -> Result<()> {
    if !(1..=MAX_SECTIONS).contains(&sections) {
        return Err(BatchError::Argument(Error::SectionCount));
    }
    if !section_offset.is_finite() {
        return Err(BatchError::Argument(Error::NonFinite(Quantity::SectionOffset)));
    }
    let n = phi.len() / sections;
    check_len("phi", phi.len(), sections * n)?;
    check_len("theta", theta.len(), sections * n)?;
    check_len("arc_length", arc_length.len(), sections * n)?;
    check_len("out", out.len(), 16 * sections * n)?;
    let mut arcs = arc_buffer();
    let mut poses = [Pose::identity(); MAX_SECTIONS];
    for (i, o) in out.chunks_exact_mut(16 * sections).enumerate() {
        for j in 0..sections {
            let k = i * sections + j;
            arcs[j] = arc_from_phi(phi[k], theta[k], arc_length[k]).map_err(|error| BatchError::Row {
                row: i,
                section: (sections > 1).then_some(j),
                error,
            })?;
        }
        chain_section_poses(&arcs[..sections], section_offset, &mut poses).map_err(BatchError::Argument)?;
        for (p, o) in poses[..sections].iter().zip(o.chunks_exact_mut(16)) {
            write_pose(p, o);
        }
    }
    Ok(())
}

/// Splits observed changes (`3 N`) into compression (`N`) and modeled changes (`3 N`),
/// eqs. 5.23-5.25. The section only says whether it has springs.
pub fn split_compression(
    section: &Section<f64>,
    observed: &[f64],
    compression: &mut [f64],
    modeled: &mut [f64],
) -> Result<()> {
    let n = observed.len() / 3;
    check_len("observed", observed.len(), 3 * n)?;
    check_len("compression", compression.len(), n)?;
    check_len("modeled", modeled.len(), 3 * n)?;
    for (i, (l, m)) in observed
        .chunks_exact(3)
        .zip(modeled.chunks_exact_mut(3))
        .enumerate()
    {
        let a = section
            .split_compression([l[0], l[1], l[2]])
            .map_err(|e| row_err(i, e))?;
        compression[i] = a.compression;
        m.copy_from_slice(&a.modeled);
    }
    Ok(())
}

fn finite_counts(row: usize, c: &[f64]) -> Result<[f64; 3]> {
    let c = [c[0], c[1], c[2]];
    if c.iter().all(|v| v.is_finite()) {
        Ok(c)
    } else {
        Err(row_err(row, Error::NonFinite(Quantity::Count)))
    }
}

/// Predictions (c, l1, l2, l3) of the 27-term model for counts (`3 N`) into `out`
/// (`4 N`), metres.
pub fn poly_predict(model: &Poly27<f64>, counts: &[f64], out: &mut [f64]) -> Result<()> {
    let n = counts.len() / 3;
    check_len("counts", counts.len(), 3 * n)?;
    check_len("out", out.len(), 4 * n)?;
    for (i, (c, o)) in counts.chunks_exact(3).zip(out.chunks_exact_mut(4)).enumerate() {
        let a = model.evaluate(finite_counts(i, c)?);
        o.copy_from_slice(&[a.compression, a.modeled[0], a.modeled[1], a.modeled[2]]);
    }
    Ok(())
}

/// Leverage (hat value) of each row of counts (`3 N`) under a fit, into `out` (`N`).
pub fn poly_leverage(fit: &Poly27Fit<f64>, counts: &[f64], out: &mut [f64]) -> Result<()> {
    let n = counts.len() / 3;
    check_len("counts", counts.len(), 3 * n)?;
    check_len("out", out.len(), n)?;
    for (i, c) in counts.chunks_exact(3).enumerate() {
        out[i] = fit.leverage(finite_counts(i, c)?);
    }
    Ok(())
}

/// Leave-one-out predictions for training rows (counts `3 N`, targets `4 N`) into `out`
/// (`4 N`); NaN for a row with leverage 1 (nothing else constrains the fit there).
pub fn poly_loo(fit: &Poly27Fit<f64>, counts: &[f64], targets: &[f64], out: &mut [f64]) -> Result<()> {
    let n = counts.len() / 3;
    check_len("counts", counts.len(), 3 * n)?;
    check_len("targets", targets.len(), 4 * n)?;
    check_len("out", out.len(), 4 * n)?;
    for i in 0..n {
        let c = finite_counts(i, &counts[3 * i..3 * i + 3])?;
        let t: [f64; 4] = core::array::from_fn(|o| targets[4 * i + o]);
        if let Some(o) = t.iter().position(|v| !v.is_finite()) {
            return Err(BatchError::Fit(FitError::NonFiniteTarget { row: i, output: o }));
        }
        let p = fit.loo_prediction(c, t).unwrap_or([f64::NAN; 4]);
        out[4 * i..4 * i + 4].copy_from_slice(&p);
    }
    Ok(())
}

/// The coverage code of [`Coverage`]: 0 covered, 1 outside the fitted range of a
/// channel, 2 an activity pattern not seen in the fit data, 3 inside both but farther
/// from the fit data than any fitted row.
pub fn coverage_code(c: Coverage) -> u8 {
    match c {
        Coverage::Covered => 0,
        Coverage::OutsideRange { .. } => 1,
        Coverage::UnseenPattern => 2,
        Coverage::BeyondData => 3,
    }
}

/// Coverage codes ([`coverage_code`]) of counts (`3 N`) for a model domain, into `out`
/// (`N`). NaN counts are outside every range.
pub fn poly_coverage(model: &Poly27<f64>, counts: &[f64], out: &mut [u8]) -> Result<()> {
    let n = counts.len() / 3;
    check_len("counts", counts.len(), 3 * n)?;
    check_len("out", out.len(), n)?;
    for (i, c) in counts.chunks_exact(3).enumerate() {
        out[i] = coverage_code(model.domain.classify([c[0], c[1], c[2]]));
    }
    Ok(())
}

/// A least-squares fit of the 27-term model with its leave-one-out RMS.
#[derive(Debug, Clone)]
pub struct PolyFitOutcome {
    /// The fit (model, rank, conditioning, undetermined monomials, RMS).
    pub fit: Poly27Fit<f64>,
    /// Leave-one-out RMS residual per output (m); `None` when some row has leverage 1.
    pub cv_rms: Option<[f64; 4]>,
}

/// Fits the 27-term model (eq. 5.38) to counts (`3 N`) and targets (`4 N`, columns c,
/// l1, l2, l3 in metres).
pub fn fit_poly(counts: &[f64], targets: &[f64]) -> Result<PolyFitOutcome> {
    let n = counts.len() / 3;
    check_len("counts", counts.len(), 3 * n)?;
    check_len("targets", targets.len(), 4 * n)?;
    let c: Vec<[f64; 3]> = counts.chunks_exact(3).map(|r| [r[0], r[1], r[2]]).collect();
    let t: Vec<[f64; 4]> = targets
        .chunks_exact(4)
        .map(|r| [r[0], r[1], r[2], r[3]])
        .collect();
    let fit = Poly27Fit::fit(&c, &t).map_err(BatchError::Fit)?;
    let mut sq = [0.0f64; 4];
    let mut ok = true;
    for (ci, ti) in c.iter().zip(&t) {
        match fit.loo_prediction(*ci, *ti) {
            Some(p) => {
                for o in 0..4 {
                    sq[o] += (p[o] - ti[o]) * (p[o] - ti[o]);
                }
            }
            None => ok = false,
        }
    }
    let cv_rms = ok.then(|| sq.map(|s| (s / n as f64).sqrt()));
    Ok(PolyFitOutcome { fit, cv_rms })
}

/// Planar slopes (m, n) of listings D.1-D.3 from counts, bending angles (rad) and arc
/// lengths (m), `N` each.
pub fn fit_planar(
    section: &Section<f64>,
    counts: &[f64],
    phi: &[f64],
    arc_length: &[f64],
) -> Result<PlanarModel<f64>> {
    let n = counts.len();
    check_len("phi", phi.len(), n)?;
    check_len("arc_length", arc_length.len(), n)?;
    let mut f = PlanarFit::new(section);
    for i in 0..n {
        let (c, p, s) = (counts[i], phi[i], arc_length[i]);
        let bad = if !c.is_finite() {
            Some(Error::NonFinite(Quantity::Count))
        } else if !p.is_finite() {
            Some(Error::NonFinite(Quantity::BendingAngle))
        } else if !s.is_finite() {
            Some(Error::NonFinite(Quantity::ArcLength))
        } else if c < 0.0 {
            Some(Error::Negative(Quantity::Count))
        } else if p < 0.0 {
            Some(Error::Negative(Quantity::BendingAngle))
        } else if s <= 0.0 {
            Some(Error::NonPositiveArcLength)
        } else {
            None
        };
        if let Some(e) = bad {
            return Err(row_err(i, e));
        }
        f.push(c, p, s).map_err(BatchError::Fit)?;
    }
    f.finish().map_err(BatchError::Fit)
}

/// The arcs of one configuration (`3 S` counts), section by section, so that an error
/// names the section. In strict mode, counts outside a section's fitted data are
/// refused.
#[inline]
fn row_arcs(
    robot: &Robot<f64>,
    row: usize,
    counts: &[f64],
    strict: bool,
    arcs: &mut [Arc<f64>; MAX_SECTIONS],
) -> Result<()> {
    for (j, sec) in robot.sections().enumerate() {
        let c = [counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]];
        if strict {
            let cov = sec.coverage(c);
            if cov != Coverage::Covered {
                let range = match (cov, sec.model.domain()) {
                    (Coverage::OutsideRange { channel }, Some(d)) => d.range[channel as usize],
                    _ => [f64::NAN, f64::NAN],
                };
                // NaN counts are "outside the range"; report them as non-finite instead.
                if c.iter().all(|v| v.is_finite()) {
                    return Err(BatchError::Coverage {
                        row,
                        section: j,
                        coverage: cov,
                        counts: c,
                        range,
                    });
                }
            }
        }
        arcs[j] = sec.arc(c).map_err(|error| BatchError::Row {
            row,
            section: Some(j),
            error,
        })?;
    }
    Ok(())
}

fn robot_rows(robot: &Robot<f64>, counts: &[f64]) -> Result<usize> {
    let w = robot.count_len();
    let n = counts.len() / w;
    check_len("counts", counts.len(), w * n)?;
    Ok(n)
}

fn arc_buffer() -> [Arc<f64>; MAX_SECTIONS] {
    [Arc::straight(1.0).unwrap_or_else(|_| unreachable!("1 m is a valid arc length")); MAX_SECTIONS]
}

#[inline]
fn write_pose(p: &Pose<f64>, out: &mut [f64]) {
    for r in 0..3 {
        for c in 0..3 {
            out[4 * r + c] = p.rotation[(r, c)];
        }
        out[4 * r + 3] = p.translation[r];
    }
    out[12..16].copy_from_slice(&[0.0, 0.0, 0.0, 1.0]);
}

/// Below this many rows the per-row path is used: preparing the SIMD kernel costs more
/// than it saves.
const SIMD_MIN_ROWS: usize = 64;

/// Tip positions (m) for configurations (`3 S N` counts) into `out` (`3 N`).
///
/// Large batches go through `cable-batch` (SIMD with the CPU's widest instruction set,
/// all cores above its threshold); its first faulty row is re-run through the per-row
/// path so the error is the same either way. `strict` (coverage checks) uses the per-row
/// path.
pub fn robot_tip(robot: &Robot<f64>, counts: &[f64], strict: bool, out: &mut [f64]) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    check_len("out", out.len(), 3 * n)?;
    if let Some(b) = simd_robot(robot, n, strict) {
        let r = cable_batch::tip_positions(&b, counts, out, cable_batch::Isa::detect(), None);
        return simd_result(r, |row| {
            let w = robot.count_len();
            robot_tip_rows(robot, &counts[row * w..(row + 1) * w], row, strict, &mut [0.0; 3])
        });
    }
    robot_tip_rows(robot, counts, 0, strict, out)
}

/// The SIMD kernel for a batch of `n` rows, when it applies: not strict (coverage checks
/// are per row), at least [`SIMD_MIN_ROWS`], and every section's model vectorised.
fn simd_robot(robot: &Robot<f64>, n: usize, strict: bool) -> Option<cable_batch::BatchRobot> {
    if strict || n < SIMD_MIN_ROWS {
        return None;
    }
    Some(cable_batch::BatchRobot::new(robot)).filter(|b| b.is_vectorised())
}

/// The outcome of a `cable-batch` call: its first faulty row is re-run through the
/// per-row path (`rerun`) so the error is the same either way.
fn simd_result(
    r: core::result::Result<(), (usize, cable_batch::BatchFault)>,
    rerun: impl FnOnce(usize) -> Result<()>,
) -> Result<()> {
    match r {
        Ok(()) => Ok(()),
        Err((row, _)) => {
            rerun(row)?;
            // the kernel and the per-row path disagree about this row: report it
            Err(BatchError::Row {
                row,
                section: None,
                error: Error::NonPositiveArcLength,
            })
        }
    }
}

/// The per-row path of [`robot_tip`]; `first_row` numbers the rows in errors.
fn robot_tip_rows(
    robot: &Robot<f64>,
    counts: &[f64],
    first_row: usize,
    strict: bool,
    out: &mut [f64],
) -> Result<()> {
    let w = robot.count_len();
    let mut arcs = arc_buffer();
    for (i, (c, o)) in counts.chunks_exact(w).zip(out.chunks_exact_mut(3)).enumerate() {
        row_arcs(robot, first_row + i, c, strict, &mut arcs)?;
        let t = chain_pose(&arcs[..robot.len()], robot.section_offset()).translation;
        o.copy_from_slice(&[t.x, t.y, t.z]);
    }
    Ok(())
}

/// Tip frames (row-major 4x4 homogeneous matrices) into `out` (`16 N`); large batches
/// through `cable-batch` as [`robot_tip`].
pub fn robot_poses(robot: &Robot<f64>, counts: &[f64], strict: bool, out: &mut [f64]) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    check_len("out", out.len(), 16 * n)?;
    let w = robot.count_len();
    if let Some(b) = simd_robot(robot, n, strict) {
        let r = cable_batch::poses(
            &b,
            counts,
            cable_batch::Frames::Tip,
            out,
            cable_batch::Isa::detect(),
            None,
        );
        return simd_result(r, |row| {
            robot_poses_rows(
                robot,
                &counts[row * w..(row + 1) * w],
                row,
                strict,
                &mut [0.0; 16],
            )
        });
    }
    robot_poses_rows(robot, counts, 0, strict, out)
}

fn robot_poses_rows(
    robot: &Robot<f64>,
    counts: &[f64],
    first_row: usize,
    strict: bool,
    out: &mut [f64],
) -> Result<()> {
    let w = robot.count_len();
    let mut arcs = arc_buffer();
    for (i, (c, o)) in counts.chunks_exact(w).zip(out.chunks_exact_mut(16)).enumerate() {
        row_arcs(robot, first_row + i, c, strict, &mut arcs)?;
        write_pose(&chain_pose(&arcs[..robot.len()], robot.section_offset()), o);
    }
    Ok(())
}

/// The frame at the end of every section, in the base frame (eq. 5.46), into `out`
/// (`16 S N`, section-major within a row); large batches through `cable-batch` as
/// [`robot_tip`].
pub fn robot_section_poses(robot: &Robot<f64>, counts: &[f64], strict: bool, out: &mut [f64]) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    let s = robot.len();
    check_len("out", out.len(), 16 * s * n)?;
    let w = robot.count_len();
    if let Some(b) = simd_robot(robot, n, strict) {
        let r = cable_batch::poses(
            &b,
            counts,
            cable_batch::Frames::Sections,
            out,
            cable_batch::Isa::detect(),
            None,
        );
        return simd_result(r, |row| {
            let mut one = [0.0; 16 * MAX_SECTIONS];
            robot_section_poses_rows(
                robot,
                &counts[row * w..(row + 1) * w],
                row,
                strict,
                &mut one[..16 * s],
            )
        });
    }
    robot_section_poses_rows(robot, counts, 0, strict, out)
}

fn robot_section_poses_rows(
    robot: &Robot<f64>,
    counts: &[f64],
    first_row: usize,
    strict: bool,
    out: &mut [f64],
) -> Result<()> {
    let s = robot.len();
    let w = robot.count_len();
    let mut arcs = arc_buffer();
    let mut poses = [Pose::identity(); MAX_SECTIONS];
    for (i, (c, o)) in counts
        .chunks_exact(w)
        .zip(out.chunks_exact_mut(16 * s))
        .enumerate()
    {
        row_arcs(robot, first_row + i, c, strict, &mut arcs)?;
        chain_section_poses(&arcs[..s], robot.section_offset(), &mut poses).map_err(BatchError::Argument)?;
        for (p, o) in poses[..s].iter().zip(o.chunks_exact_mut(16)) {
            write_pose(p, o);
        }
    }
    Ok(())
}

/// Backbone points (m): the base origin, then `k` points per section at arc fractions
/// j/k, into `out` (`3 (1 + S k) N`).
pub fn robot_backbone(
    robot: &Robot<f64>,
    counts: &[f64],
    points_per_section: usize,
    strict: bool,
    out: &mut [f64],
) -> Result<()> {
    if points_per_section == 0 {
        return Err(BatchError::Argument(Error::OutOfDomain(Quantity::ArcFraction)));
    }
    let n = robot_rows(robot, counts)?;
    let s = robot.len();
    let m = 1 + s * points_per_section;
    check_len("out", out.len(), 3 * m * n)?;
    let w = robot.count_len();
    let mut arcs = arc_buffer();
    let mut pts = vec![Vector3::zeros(); m];
    for (i, (c, o)) in counts
        .chunks_exact(w)
        .zip(out.chunks_exact_mut(3 * m))
        .enumerate()
    {
        row_arcs(robot, i, c, strict, &mut arcs)?;
        chain_backbone(&arcs[..s], robot.section_offset(), points_per_section, &mut pts)
            .map_err(BatchError::Argument)?;
        for (p, o) in pts.iter().zip(o.chunks_exact_mut(3)) {
            o.copy_from_slice(&[p.x, p.y, p.z]);
        }
    }
    Ok(())
}

/// The shape of every section, into columns of `S N` values (index `i S + j`).
pub fn robot_shapes(
    robot: &Robot<f64>,
    counts: &[f64],
    strict: bool,
    mut out: ShapeColumns<'_>,
) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    let s = robot.len();
    out.check(s * n)?;
    let w = robot.count_len();
    let mut arcs = arc_buffer();
    for (i, c) in counts.chunks_exact(w).enumerate() {
        row_arcs(robot, i, c, strict, &mut arcs)?;
        for (j, a) in arcs[..s].iter().enumerate() {
            out.write(i * s + j, a);
        }
    }
    Ok(())
}

/// Coverage codes ([`coverage_code`]) of every section, into `out` (`S N`).
pub fn robot_coverage(robot: &Robot<f64>, counts: &[f64], out: &mut [u8]) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    let s = robot.len();
    check_len("out", out.len(), s * n)?;
    let w = robot.count_len();
    for (c, o) in counts.chunks_exact(w).zip(out.chunks_exact_mut(s)) {
        for (j, sec) in robot.sections().enumerate() {
            o[j] = coverage_code(sec.coverage([c[3 * j], c[3 * j + 1], c[3 * j + 2]]));
        }
    }
    Ok(())
}

/// Tip Jacobians d(tip position)/d(counts) (m per count, base frame; [`Robot::tip_jacobian`])
/// for configurations (`3 S N` counts) into `out` (`9 S N`, each a row-major (3, 3 S)
/// matrix: entry (a, k) = d tip_a / d sigma_k, columns 3 j .. 3 j + 3 for section j).
pub fn robot_jacobian(robot: &Robot<f64>, counts: &[f64], out: &mut [f64]) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    let w = robot.count_len();
    check_len("out", out.len(), 3 * w * n)?;
    let mut arcs = arc_buffer();
    for (i, (c, o)) in counts
        .chunks_exact(w)
        .zip(out.chunks_exact_mut(3 * w))
        .enumerate()
    {
        let j = match robot.tip_jacobian(c) {
            Ok(j) => j,
            Err(e) => {
                // the per-row path fails at the same section and says which
                row_arcs(robot, i, c, false, &mut arcs)?;
                return Err(row_err(i, e));
            }
        };
        for a in 0..3 {
            for k in 0..w {
                o[a * w + k] = j.position[(a, k)];
            }
        }
    }
    Ok(())
}

/// Output columns of a batch of inverse kinematics, `N` rows.
#[derive(Debug)]
pub struct IkColumns<'a> {
    /// Counts (`3 S N`), 3 per section, base to tip.
    pub counts: &'a mut [f64],
    /// Distance from the achieved tip to the target (m), `N`.
    pub residual: &'a mut [f64],
    /// Whether the target was reached to the solver's tolerance, `N`.
    pub converged: &'a mut [bool],
}

/// Below this many rows per thread, batch IK uses fewer threads.
const IK_MIN_ROWS_PER_THREAD: usize = 4;

/// The default number of threads: the cores available to this process.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Inverse kinematics ([`IkSolver::solve`], position targets) for every row of `targets`
/// (`3 N`, m, base frame), each row warm-started from (and regularised towards) its row of
/// `initial` (`3 S N` counts; all zeros when `None`). Rows are independent, so they are
/// split into contiguous blocks over `threads` scoped threads (0: [`default_threads`];
/// fewer for small batches) sharing the solver; the results do not depend on the number
/// of threads. An unreachable target is not an error: its row gets the closest
/// configuration and `converged = false`. Errors: non-finite targets or initial counts,
/// first failing row.
pub fn robot_ik(
    solver: &IkSolver<f64>,
    targets: &[f64],
    initial: Option<&[f64]>,
    threads: usize,
    out: IkColumns<'_>,
) -> Result<()> {
    let w = solver.robot().count_len();
    let n = targets.len() / 3;
    check_len("targets", targets.len(), 3 * n)?;
    if let Some(init) = initial {
        check_len("initial", init.len(), w * n)?;
    }
    check_len("counts", out.counts.len(), w * n)?;
    check_len("residual", out.residual.len(), n)?;
    check_len("converged", out.converged.len(), n)?;
    let threads = if threads == 0 { default_threads() } else { threads };
    let threads = threads.min(n.div_ceil(IK_MIN_ROWS_PER_THREAD)).max(1);
    if threads == 1 {
        return ik_rows(solver, 0, targets, initial, out);
    }
    let block = n.div_ceil(threads);
    let IkColumns {
        counts,
        residual,
        converged,
    } = out;
    std::thread::scope(|scope| {
        let workers: Vec<_> = targets
            .chunks(3 * block)
            .zip(counts.chunks_mut(w * block))
            .zip(residual.chunks_mut(block).zip(converged.chunks_mut(block)))
            .enumerate()
            .map(|(b, ((t, c), (r, v)))| {
                let init = initial.map(|i| &i[b * block * w..(b * block * w + c.len())]);
                let cols = IkColumns {
                    counts: c,
                    residual: r,
                    converged: v,
                };
                scope.spawn(move || ik_rows(solver, b * block, t, init, cols))
            })
            .collect();
        // blocks in row order: the first error found is the first failing row
        let mut result = Ok(());
        for h in workers {
            let r = h.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
            if result.is_ok() {
                result = r;
            }
        }
        result
    })
}

/// The rows of one block of [`robot_ik`]; `first_row` numbers them in errors.
fn ik_rows(
    solver: &IkSolver<f64>,
    first_row: usize,
    targets: &[f64],
    initial: Option<&[f64]>,
    out: IkColumns<'_>,
) -> Result<()> {
    let w = solver.robot().count_len();
    let zeros = [0.0; MAX_COUNTS];
    for (i, t) in targets.chunks_exact(3).enumerate() {
        let row = first_row + i;
        if !t.iter().all(|v| v.is_finite()) {
            return Err(BatchError::NonFiniteTarget { row });
        }
        let current = match initial {
            Some(init) => &init[i * w..(i + 1) * w],
            None => &zeros[..w],
        };
        let target = IkTarget::position(Vector3::new(t[0], t[1], t[2]));
        let sol = solver.solve(&target, current).map_err(|e| row_err(row, e))?;
        out.counts[i * w..(i + 1) * w].copy_from_slice(sol.counts());
        out.residual[i] = sol.residual;
        out.converged[i] = sol.converged;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cable_core::{CalibratedSection, CountModel, THESIS_SECTION_OFFSET_RAD};

    fn planar_robot() -> Robot<f64> {
        let sec = |s: Section<f64>, m: PlanarModel<f64>| CalibratedSection {
            section: s,
            model: CountModel::Planar(m),
        };
        Robot::new(
            &[
                sec(Section::thesis_middle(), PlanarModel::thesis_middle()),
                sec(Section::thesis_distal(), PlanarModel::thesis_distal()),
            ],
            THESIS_SECTION_OFFSET_RAD,
        )
        .unwrap()
    }

    fn columns(n: usize) -> [Vec<f64>; 5] {
        core::array::from_fn(|_| vec![0.0; n])
    }

    fn cols(v: &mut [Vec<f64>; 5]) -> ShapeColumns<'_> {
        let [a, b, c, d, e] = v;
        ShapeColumns {
            curvature: a,
            phi: b,
            theta: c,
            arc_length: d,
            radius: e,
        }
    }

    #[test]
    fn shapes_match_core_row_by_row() {
        let sec = Section::thesis_distal();
        let lengths = [-0.004, 0.001, 0.0005, 0.0, 0.0, 0.0, -0.001, -0.003, -0.002];
        let mut v = columns(3);
        shapes_from_lengths(&sec, &lengths, None, cols(&mut v)).unwrap();
        for i in 0..3 {
            let a = sec
                .arc_from_observed([lengths[3 * i], lengths[3 * i + 1], lengths[3 * i + 2]])
                .unwrap();
            assert_eq!(v[0][i], a.curvature());
            assert_eq!(v[1][i], a.bending_angle());
            assert_eq!(v[2][i], a.plane_angle());
            assert_eq!(v[3][i], a.arc_length());
            assert_eq!(v[4][i], a.radius());
        }
        assert!(v[4][1].is_infinite());
        // modeled + compression gives the same shape
        let mut comp = [0.0; 3];
        let mut modeled = [0.0; 9];
        split_compression(&sec, &lengths, &mut comp, &mut modeled).unwrap();
        let mut w = columns(3);
        shapes_from_lengths(&sec, &modeled, Some(&comp), cols(&mut w)).unwrap();
        for k in 0..4 {
            for i in 0..3 {
                assert!((v[k][i] - w[k][i]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn round_trip_lengths_shapes() {
        let sec = Section::thesis_middle();
        let phi = [0.0, 0.3, 1.2];
        let theta = [0.0, -2.0, 3.0];
        let s = [0.45, 0.44, 0.43];
        let mut l = [0.0; 9];
        lengths_from_shapes(&sec, &phi, &theta, &s, &mut l).unwrap();
        let mut v = columns(3);
        shapes_from_lengths(&sec, &l, None, cols(&mut v)).unwrap();
        for i in 0..3 {
            assert!((v[1][i] - phi[i]).abs() < 1e-12);
            assert!((v[3][i] - s[i]).abs() < 1e-12);
            if phi[i] > 0.0 {
                assert!((v[2][i] - theta[i]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn errors_name_the_row() {
        let sec = Section::thesis_distal();
        let lengths = [0.0, 0.0, 0.0, 0.0, f64::NAN, 0.0];
        let mut v = columns(2);
        let e = shapes_from_lengths(&sec, &lengths, None, cols(&mut v)).unwrap_err();
        assert_eq!(
            e,
            BatchError::Row {
                row: 1,
                section: None,
                error: Error::NonFinite(Quantity::LengthChange)
            }
        );
        assert_eq!(e.to_string(), "row 1: tendon length change (m) is not finite");
        // A length change that leaves no arc length.
        let mut v = columns(1);
        let e = shapes_from_lengths(&sec, &[-1.0, -1.0, -1.0], None, cols(&mut v)).unwrap_err();
        assert!(matches!(
            e,
            BatchError::Row {
                row: 0,
                error: Error::NonPositiveArcLength,
                ..
            }
        ));
        let mut out = [0.0; 3];
        let e = lengths_from_shapes(&sec, &[-0.1], &[0.0], &[0.3], &mut out).unwrap_err();
        assert!(matches!(
            e,
            BatchError::Row {
                error: Error::Negative(Quantity::BendingAngle),
                ..
            }
        ));
    }

    #[test]
    fn robot_batches_agree_with_core() {
        let robot = planar_robot();
        let counts = [10.0, 0.0, 0.0, 0.0, 20.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut tip = [0.0; 6];
        robot_tip(&robot, &counts, false, &mut tip).unwrap();
        let mut poses = [0.0; 32];
        robot_poses(&robot, &counts, false, &mut poses).unwrap();
        let mut sp = [0.0; 64];
        robot_section_poses(&robot, &counts, false, &mut sp).unwrap();
        let mut bb = [0.0; 2 * 3 * 9];
        robot_backbone(&robot, &counts, 4, false, &mut bb).unwrap();
        for i in 0..2 {
            let want = robot.tip(&counts[6 * i..6 * i + 6]).unwrap();
            for k in 0..3 {
                assert!((tip[3 * i + k] - want[k]).abs() < 1e-15);
                // the pose path chains frames; `Robot::tip` folds the offsets: equal to rounding
                assert!((poses[16 * i + 4 * k + 3] - want[k]).abs() < 1e-15);
                assert!((sp[32 * i + 16 + 4 * k + 3] - want[k]).abs() < 1e-15);
                assert!((bb[27 * i + 24 + k] - want[k]).abs() < 1e-15);
                assert_eq!(bb[27 * i + k], 0.0);
            }
            assert_eq!(&poses[16 * i + 12..16 * i + 16], &[0.0, 0.0, 0.0, 1.0]);
        }
        // the straight configuration is (0, 0, L0 total + compression 0)
        assert_eq!(&tip[3..], &[0.0, 0.0, 0.45 + 0.34]);
        let e = robot_tip(&robot, &counts[..5], false, &mut tip[..3]).unwrap_err();
        assert!(matches!(e, BatchError::Length { .. }));
        let bad = [0.0, 0.0, 0.0, 0.0, f64::INFINITY, 0.0];
        let e = robot_tip(&robot, &bad, false, &mut tip[..3]).unwrap_err();
        assert_eq!(e.to_string(), "row 0, section 1: encoder count is not finite");
        assert!(robot_backbone(&robot, &counts, 0, false, &mut []).is_err());
        let mut empty: [f64; 0] = [];
        robot_tip(&robot, &[], false, &mut empty).unwrap();
    }

    /// Batches of at least SIMD_MIN_ROWS go through cable-batch: the same frames and tips
    /// as the per-row path (to 1e-12 m), and the same error for a bad row.
    #[test]
    fn simd_batches_match_the_per_row_path() {
        let robot = planar_robot();
        let n = 3 * SIMD_MIN_ROWS + 5;
        let mut counts: Vec<f64> = (0..n * 6).map(|i| ((i * 37) % 50) as f64).collect();
        let mut tips = vec![0.0; 3 * n];
        let mut want_tips = tips.clone();
        robot_tip(&robot, &counts, false, &mut tips).unwrap();
        robot_tip_rows(&robot, &counts, 0, false, &mut want_tips).unwrap();
        let mut frames = vec![0.0; 16 * n];
        let mut want_frames = frames.clone();
        robot_poses(&robot, &counts, false, &mut frames).unwrap();
        robot_poses_rows(&robot, &counts, 0, false, &mut want_frames).unwrap();
        let mut sections = vec![0.0; 32 * n];
        let mut want_sections = sections.clone();
        robot_section_poses(&robot, &counts, false, &mut sections).unwrap();
        robot_section_poses_rows(&robot, &counts, 0, false, &mut want_sections).unwrap();
        for (got, want) in [
            (&tips, &want_tips),
            (&frames, &want_frames),
            (&sections, &want_sections),
        ] {
            let worst = got
                .iter()
                .zip(want.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-12, "{worst}");
        }
        counts[6 * 100 + 4] = f64::NAN;
        let e = robot_section_poses(&robot, &counts, false, &mut sections).unwrap_err();
        assert_eq!(e.to_string(), "row 100, section 1: encoder count is not finite");
        let e = robot_poses(&robot, &counts, false, &mut frames).unwrap_err();
        assert_eq!(e.to_string(), "row 100, section 1: encoder count is not finite");
    }

    #[test]
    fn poly_fit_recovers_a_polynomial_and_strict_mode_refuses_extrapolation() {
        // exact quadratic data on a 4x4x4 grid: full rank, zero residual
        let mut counts = Vec::new();
        let mut targets = Vec::new();
        for a in 0..4 {
            for b in 0..4 {
                for c in 0..4 {
                    let (x, y, z) = (a as f64 * 10.0, b as f64 * 7.0, c as f64 * 5.0);
                    counts.extend_from_slice(&[x, y, z]);
                    targets.extend_from_slice(&[
                        -1e-4 * x - 1e-6 * x * y * z,
                        -2e-5 * y + 1e-7 * x * x,
                        3e-6 * z * z * y,
                        1e-3,
                    ]);
                }
            }
        }
        let out = fit_poly(&counts, &targets).unwrap();
        assert_eq!(out.fit.rank, 27);
        assert_eq!(out.fit.undetermined, 0);
        let mut pred = vec![0.0; targets.len()];
        poly_predict(&out.fit.model, &counts, &mut pred).unwrap();
        for (p, t) in pred.iter().zip(&targets) {
            assert!((p - t).abs() < 1e-12, "{p} {t}");
        }
        assert!(out.cv_rms.unwrap().iter().all(|v| *v < 1e-10));
        let robot = Robot::new(
            &[CalibratedSection {
                section: Section::thesis_distal(),
                model: CountModel::Poly27(out.fit.model),
            }],
            0.0,
        )
        .unwrap();
        let mut tip = [0.0; 3];
        let e = robot_tip(&robot, &[31.0, 0.0, 0.0], true, &mut tip).unwrap_err();
        assert_eq!(
            e.to_string(),
            "row 0, section 0: count sigma1 = 31 is outside the range the model was fitted on [0, 30]"
        );
        robot_tip(&robot, &[31.0, 0.0, 0.0], false, &mut tip).unwrap();
        let mut codes = [9u8; 2];
        robot_coverage(&robot, &[31.0, 0.0, 0.0, 1.0, 1.0, 1.0], &mut codes).unwrap();
        assert_eq!(codes, [1, 0]);
    }

    #[test]
    fn shape_poses_chain_like_the_robot() {
        let robot = planar_robot();
        let counts = [10.0, 0.0, 3.0, 0.0, 20.0, 5.0];
        let mut v = columns(2);
        robot_shapes(&robot, &counts, false, cols(&mut v)).unwrap();
        let mut out = [0.0; 32];
        shape_poses(2, &v[1], &v[2], &v[3], robot.section_offset(), &mut out).unwrap();
        let mut want = [0.0; 32];
        robot_section_poses(&robot, &counts, false, &mut want).unwrap();
        for (a, b) in out.iter().zip(&want) {
            assert!((a - b).abs() < 1e-15);
        }
        let e = shape_poses(2, &[0.1, f64::NAN], &[0.0; 2], &[0.3; 2], 0.0, &mut out).unwrap_err();
        assert_eq!(
            e.to_string(),
            "row 0, section 1: bending angle phi (rad) is not finite"
        );
    }

    #[test]
    fn planar_fit_rejects_bad_rows() {
        let sec = Section::thesis_distal();
        let e = fit_planar(&sec, &[0.0, -1.0], &[0.0, 0.1], &[0.34, 0.33]).unwrap_err();
        assert_eq!(e.to_string(), "row 1: encoder count must not be negative");
        let m = fit_planar(&sec, &[0.0, 10.0], &[0.0, 0.1], &[0.34, 0.33]).unwrap();
        assert!(m.m < 0.0);
        assert!(matches!(
            fit_planar(&sec, &[], &[], &[]),
            Err(BatchError::Fit(FitError::NoRows))
        ));
    }

    #[test]
    fn jacobian_rows_match_core_and_name_bad_rows() {
        let robot = planar_robot();
        let counts = [10.0, 0.0, 3.0, 0.0, 20.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut out = [0.0; 36];
        robot_jacobian(&robot, &counts, &mut out).unwrap();
        for i in 0..2 {
            let j = robot.tip_jacobian(&counts[6 * i..6 * i + 6]).unwrap();
            for a in 0..3 {
                for k in 0..6 {
                    assert_eq!(out[18 * i + 6 * a + k], j.position[(a, k)]);
                }
            }
        }
        let mut bad = counts;
        bad[10] = f64::NAN;
        let e = robot_jacobian(&robot, &bad, &mut out).unwrap_err();
        assert_eq!(e.to_string(), "row 1, section 1: encoder count is not finite");
    }

    #[test]
    fn batch_ik_is_the_same_on_any_number_of_threads() {
        let file = cable_io::thesis::robot().unwrap();
        let solver = cable_calib::ik::solver(&file, "thesis").unwrap();
        let robot = *solver.robot();
        let n = 23;
        let mut targets = vec![0.0; 3 * n];
        for i in 0..n {
            let c = [
                i as f64,
                40.0 - i as f64,
                0.0,
                2.0 * i as f64,
                0.0,
                30.0 - i as f64,
            ];
            let t = robot.tip(&c).unwrap();
            targets[3 * i..3 * i + 3].copy_from_slice(&[t.x, t.y, t.z]);
        }
        targets[3 * 5] = 1.0; // unreachable
        let solve = |threads: usize| {
            let (mut c, mut r, mut v) = (vec![0.0; 6 * n], vec![0.0; n], vec![false; n]);
            robot_ik(
                &solver,
                &targets,
                None,
                threads,
                IkColumns {
                    counts: &mut c,
                    residual: &mut r,
                    converged: &mut v,
                },
            )
            .unwrap();
            (c, r, v)
        };
        let one = solve(1);
        assert_eq!(one.2.iter().filter(|&&v| !v).count(), 1);
        assert!(!one.2[5] && one.1[5] > 0.1);
        for threads in [2, 3, 8, 0] {
            assert_eq!(solve(threads), one, "{threads} threads");
        }
        // errors name the first failing row, whichever block it is in
        targets[3 * 17 + 1] = f64::INFINITY;
        targets[3 * 20] = f64::NAN;
        let (mut c, mut r, mut v) = (vec![0.0; 6 * n], vec![0.0; n], vec![false; n]);
        let e = robot_ik(
            &solver,
            &targets,
            None,
            2,
            IkColumns {
                counts: &mut c,
                residual: &mut r,
                converged: &mut v,
            },
        )
        .unwrap_err();
        assert_eq!(e, BatchError::NonFiniteTarget { row: 17 });
    }
}
