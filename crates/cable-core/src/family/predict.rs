//! Tip positions with covariances: the observed-length covariance of each section
//! carried through the shape and the chain by the delta method (first order).
//!
//! For section j with base frame B_j (rotation R_Bj), its own transform T_j (rotation
//! R_Tj) and the tip at x_j in the section's end frame, a change d l_j of its observed
//! length changes moves the tip by R_Bj (P_j - R_Tj \[x_j\]x Omega_j) d l_j, where P_j and
//! Omega_j are the position and body-angular-velocity Jacobians of
//! [`Section::jacobian_from_observed`]. Sections are independent, so the tip covariance
//! is the sum over sections of J_j C_j J_j^T to first order. The covariance reported is
//! the second-order (unscented) version of that sum, which agrees with it for small
//! covariances and stays calibrated when the bending uncertainty is large enough for the
//! curvature of the map to matter ([`chain_tip_prediction`]).

use super::nalgebra::{Matrix3, Vector3};
use super::{BasisModel, Error, Pose, Real, Section, UncertaintyStatus, MAX_SECTIONS};
use crate::dense::{inverse3, semidefinite_cholesky};

/// A tip position with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipPrediction<T: Real> {
    /// Tip position in the base frame (m).
    pub tip: Vector3<T>,
    /// Covariance of a new measurement of the tip (m²): +inf entries when unbounded,
    /// NaN when unavailable.
    pub covariance: Matrix3<T>,
    /// Covariance of the predicted tip (the model's own uncertainty, without the
    /// residual noise) (m²).
    pub mean_covariance: Matrix3<T>,
    /// Whether the covariances are meaningful.
    pub status: UncertaintyStatus,
}

impl<T: Real> TipPrediction<T> {
    /// The squared Mahalanobis distance e^T C^-1 e of a tip error e under `covariance`;
    /// `None` when the covariance is not bounded or not invertible.
    pub fn mahalanobis_squared(&self, error: &Vector3<T>) -> Option<T> {
        if self.status != UncertaintyStatus::Bounded {
            return None;
        }
        let c: [[T; 3]; 3] = core::array::from_fn(|i| core::array::from_fn(|j| self.covariance[(i, j)]));
        let inv = mat(&inverse3(&c, T::zero())?);
        Some((error.transpose() * inv * error)[(0, 0)])
    }
}

/// One section's shape prediction: the section, its predicted observed length changes
/// and their covariance, as [`BasisModel::predict`] gives them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectionPrediction<T: Real> {
    /// The section geometry.
    pub section: Section<T>,
    /// Observed length changes l1, l2, l3 (m).
    pub observed: [T; 3],
    /// Covariance of a new measurement (m²).
    pub covariance: [[T; 3]; 3],
    /// Covariance of the mean (m²).
    pub mean_covariance: [[T; 3]; 3],
    /// Status of the covariances.
    pub status: UncertaintyStatus,
}

impl<T: Real> SectionPrediction<T> {
    /// The prediction of `model` for `counts` on `section`.
    pub fn new(section: &Section<T>, model: &BasisModel<T>, counts: [T; 3]) -> Self {
        let p = model.predict(counts);
        Self {
            section: *section,
            observed: p.observed,
            covariance: p.covariance,
            mean_covariance: p.mean_covariance,
            status: p.status,
        }
    }

    /// A prediction without uncertainty (for models that carry none).
    pub fn without_uncertainty(section: &Section<T>, observed: [T; 3]) -> Self {
        let nan = T::zero() / T::zero();
        Self {
            section: *section,
            observed,
            covariance: [[nan; 3]; 3],
            mean_covariance: [[nan; 3]; 3],
            status: UncertaintyStatus::Unavailable,
        }
    }
}

fn skew<T: Real>(x: &Vector3<T>) -> Matrix3<T> {
    let z = T::zero();
    Matrix3::new(z, -x.z, x.y, x.z, z, -x.x, -x.y, x.x, z)
}

fn mat<T: Real>(a: &[[T; 3]; 3]) -> Matrix3<T> {
    Matrix3::from_fn(|i, j| a[i][j])
}

/// The tip of a chain of sections (base to tip, with the inter-section rotation
/// `offset` of eq. 5.46) and its covariance about that tip: per section, the
/// sigma-point (unscented) propagation of its observed-length covariance, which is
/// J C J^T to first order (module docs). Fails when a section has no physical
/// shape (non-finite lengths, arc length <= 0) or there are 0 or more than
/// [`MAX_SECTIONS`] sections.
pub fn chain_tip_prediction<T: Real>(
    sections: &[SectionPrediction<T>],
    offset: T,
) -> Result<TipPrediction<T>, Error> {
    let n = sections.len();
    if n == 0 || n > MAX_SECTIONS {
        return Err(Error::SectionCount);
    }
    let rz = Pose::rotation_z(offset);
    let mut base = [Pose::identity(); MAX_SECTIONS];
    let mut own = [Pose::identity(); MAX_SECTIONS];
    let mut pos = [Matrix3::zeros(); MAX_SECTIONS];
    let mut ang = [Matrix3::zeros(); MAX_SECTIONS];
    let mut frame = Pose::identity();
    for (j, s) in sections.iter().enumerate() {
        if j > 0 {
            frame = frame.compose(&rz);
        }
        let jac = s.section.jacobian_from_observed(s.observed)?;
        base[j] = frame;
        own[j] = jac.pose;
        pos[j] = jac.position;
        ang[j] = jac.angular_body;
        frame = frame.compose(&jac.pose);
    }
    let tip = frame.translation;
    let mut status = UncertaintyStatus::Bounded;
    for s in sections {
        match s.status {
            UncertaintyStatus::Unbounded => status = UncertaintyStatus::Unbounded,
            UncertaintyStatus::Unavailable if status == UncertaintyStatus::Bounded => {
                status = UncertaintyStatus::Unavailable
            }
            _ => {}
        }
    }
    let fill = |v: T| Matrix3::from_element(v);
    match status {
        UncertaintyStatus::Unbounded => {
            let inf = T::one() / T::zero();
            return Ok(TipPrediction {
                tip,
                covariance: fill(inf),
                mean_covariance: fill(inf),
                status,
            });
        }
        UncertaintyStatus::Unavailable => {
            let nan = T::zero() / T::zero();
            return Ok(TipPrediction {
                tip,
                covariance: fill(nan),
                mean_covariance: fill(nan),
                status,
            });
        }
        UncertaintyStatus::Bounded => {}
    }
    let mut cov = Matrix3::zeros();
    let mut mean_cov = Matrix3::zeros();
    for (j, s) in sections.iter().enumerate() {
        let end = base[j].compose(&own[j]);
        let x = end.inverse().transform_point(&tip);
        let jj = base[j].rotation * (pos[j] - own[j].rotation * skew(&x) * ang[j]);
        cov += section_term(sections, offset, j, &tip, &jj, &s.covariance);
        mean_cov += section_term(sections, offset, j, &tip, &jj, &s.mean_covariance);
    }
    // symmetrise the rounding
    let sym = |m: Matrix3<T>| (m + m.transpose()) * T::lit(0.5);
    Ok(TipPrediction {
        tip,
        covariance: sym(cov),
        mean_covariance: sym(mean_cov),
        status,
    })
}

/// Lower Cholesky factor of a symmetric positive semi-definite 3x3 matrix (zero columns
/// where it is singular); `None` when it is not positive semi-definite.
fn psd_factor<T: Real>(c: &[[T; 3]; 3]) -> Option<Matrix3<T>> {
    let scale = c[0][0].abs() + c[1][1].abs() + c[2][2].abs();
    let l = semidefinite_cholesky(c, 3, T::lit(1e-12) * scale, T::one() / T::zero())?;
    Some(Matrix3::from_fn(|i, j| l[i][j]))
}

/// The chain tip with section j's observed length changes replaced.
fn tip_with<T: Real>(
    sections: &[SectionPrediction<T>],
    offset: T,
    j: usize,
    observed: [T; 3],
) -> Option<Vector3<T>> {
    let rz = Pose::rotation_z(offset);
    let mut frame = Pose::identity();
    for (k, s) in sections.iter().enumerate() {
        if k > 0 {
            frame = frame.compose(&rz);
        }
        let o = if k == j { observed } else { s.observed };
        let arc = s.section.arc_from_observed(o).ok()?;
        frame = frame.compose(&arc.transform());
    }
    Some(frame.translation)
}

/// Section j's contribution to the tip covariance about the predicted tip: the
/// second-order (unscented) form sum_i w_i (t_i - t)(t_i - t)^T over the sigma points
/// l_j +- sqrt(3) L e_k (L L^T = C, weights 1/6; kappa = 0, the choice that matches the
/// fourth moments of a Gaussian in three dimensions). It reduces to J C J^T for small C
/// and keeps the spread that the curvature of the shape-to-tip map adds (the tip of a
/// bent section moves on a curved surface, so large bending errors also move it along
/// the thin direction of J C J^T). Falls back to J C J^T when a sigma point has no
/// physical shape or C is not positive semi-definite.
fn section_term<T: Real>(
    sections: &[SectionPrediction<T>],
    offset: T,
    j: usize,
    tip: &Vector3<T>,
    jac: &Matrix3<T>,
    c: &[[T; 3]; 3],
) -> Matrix3<T> {
    let linear = || jac * mat(c) * jac.transpose();
    let Some(l) = psd_factor(c) else {
        return linear();
    };
    let root3 = T::lit(3.0).sqrt();
    let w = T::one() / T::lit(6.0);
    let mut acc = Matrix3::zeros();
    for k in 0..3 {
        for sign in [T::one(), -T::one()] {
            let o = sections[j].observed;
            let p: [T; 3] = core::array::from_fn(|i| o[i] + sign * root3 * l[(i, k)]);
            let Some(t) = tip_with(sections, offset, j, p) else {
                return linear();
            };
            let d = t - tip;
            acc += d * d.transpose() * w;
        }
    }
    acc
}

/// The tip of one section for `counts` with its covariance.
pub fn section_tip_prediction<T: Real>(
    section: &Section<T>,
    model: &BasisModel<T>,
    counts: [T; 3],
) -> Result<TipPrediction<T>, Error> {
    chain_tip_prediction(&[SectionPrediction::new(section, model, counts)], T::zero())
}

/// The Jacobian of the chain tip with respect to section j's observed length changes,
/// for tests (and for callers who want to propagate their own covariances).
pub fn chain_observed_jacobian<T: Real>(
    sections: &[SectionPrediction<T>],
    offset: T,
    j: usize,
) -> Result<Matrix3<T>, Error> {
    let n = sections.len();
    if n == 0 || n > MAX_SECTIONS || j >= n {
        return Err(Error::SectionCount);
    }
    let rz = Pose::rotation_z(offset);
    let mut frame = Pose::identity();
    let mut bj = Pose::identity();
    let mut tj = Pose::identity();
    let mut pj = Matrix3::zeros();
    let mut aj = Matrix3::zeros();
    for (k, s) in sections.iter().enumerate() {
        if k > 0 {
            frame = frame.compose(&rz);
        }
        let jac = s.section.jacobian_from_observed(s.observed)?;
        if k == j {
            bj = frame;
            tj = jac.pose;
            pj = jac.position;
            aj = jac.angular_body;
        }
        frame = frame.compose(&jac.pose);
    }
    let x = bj.compose(&tj).inverse().transform_point(&frame.translation);
    Ok(bj.rotation * (pj - tj.rotation * skew(&x) * aj))
}
