//! Differential kinematics: analytic Jacobians of the tip position and orientation, smooth
//! through the straight configuration, from a section's shape parameters down to the
//! encoder counts of a whole [`Robot`].
//!
//! # Parameters that are smooth through straight
//!
//! A section's shape is parameterised here by its *bending vector*
//! u = phi (cos theta, sin theta) (rad) and arc length s (m) rather than by (phi, theta):
//! theta is undefined at phi = 0 but every quantity below is an analytic function of
//! (u_x, u_y, s). The layout inverse of [`Section`] is linear from the observed tendon
//! length changes to (s - L0, u_x, u_y), so the chain rule to the tendons is a constant
//! 3x3 matrix.
//!
//! With phi = |u| and h = phi/2, eq. 5.45 reads (see [`crate::transform`])
//!
//! * tip: p = s (A u_x, A u_y, B),  A = (1 - cos phi)/phi² = sinc²(h)/2,
//!   B = sin(phi)/phi = sinc(h) cos(h);
//! * rotation: R = exp(\[w\]x) with rotation vector w = (-u_y, u_x, 0), i.e.
//!   R = I + B \[w\]x + A \[w\]x² (Rodrigues).
//!
//! A and B are even in phi, so their derivatives are dA/du = A1 u, dB/du = B1 u with
//!
//! * A1 = A'(phi)/phi = -sinc(h) q(h) / 4,
//! * B1 = B'(phi)/phi = -(q(h) cos(h) + sinc²(h)) / 4,
//! * q(x) = (sin x - x cos x)/x³ = 1/3 - x²/30 + x⁴/840 - ...,
//!
//! all finite (A1 = -1/12, B1 = -1/3) at u = 0. The body angular velocity of the tip frame
//! is R^T dR = [J_r(w) dw]x with the right Jacobian of SO(3)
//! J_r(w) = I - A \[w\]x + D \[w\]x², D = (phi - sin phi)/phi³ = 1/6 - phi²/120 + ....
//!
//! # Accuracy of the removable singularities
//!
//! q(x) and D(x) = (x - sin x)/x³ lose about log10(3/x²) digits to cancellation in their
//! closed forms. Below a switch point (|x| < 0.5 for `f64`, |x| < 1 for `f32`) their
//! Taylor series through x^12 are used instead, whose first omitted terms
//! (16 x^14 / 17! = 4.5e-14 x^14 for q, x^14 / 17! for D) are below 1e-17 (`f64`) resp.
//! 1e-13 (`f32`) relative there; above it the closed forms lose at most a factor 12 (resp. 3) of
//! epsilon. So both are accurate to about 1e-15 (`f64`) / 1e-6 (`f32`) relative for
//! every finite argument, checked against each other and against finite differences in
//! the tests.

// Dense fixed-size numerical kernels: index loops read like the formulas, and the
// negated comparisons are deliberate (NaN fails them, i.e. counts as "not inside").
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{Matrix3, SMatrix, Vector3};

use crate::actuation::Actuation;
use crate::error::{Error, Quantity};
use crate::model::{CountModel, PlanarModel, Poly27, POLY27_TERMS};
use crate::real::{math, sinc};
use crate::robot::{CalibratedSection, Robot, MAX_SECTIONS};
use crate::section::Section;
use crate::shape::Arc;
use crate::transform::Pose;
use crate::Real;

/// The largest number of encoder counts a [`Robot`] has: 3 per section.
pub const MAX_COUNTS: usize = 3 * MAX_SECTIONS;

/// Switch point between the Taylor series and the closed forms of [`q_fn`] and [`d_fn`].
#[inline]
fn series_limit<T: Real>() -> T {
    if T::EPSILON > T::lit(1e-10) {
        T::one()
    } else {
        T::lit(0.5)
    }
}

/// q(x) = (sin x - x cos x) / x³, even, q(0) = 1/3 (accuracy: module docs).
#[inline]
pub(crate) fn q_fn<T: Real>(x: T) -> T {
    if x.abs() < series_limit::<T>() {
        // sum_{n>=1} (-1)^(n+1) 2n/(2n+1)! x^(2n-2), through x^12
        let x2 = x * x;
        let c = [
            1.0 / 3.0,
            -1.0 / 30.0,
            1.0 / 840.0,
            -1.0 / 45_360.0,
            1.0 / 3_991_680.0,
            -1.0 / 518_918_400.0,
            14.0 / 1_307_674_368_000.0,
        ];
        let mut acc = T::lit(c[6]);
        for k in (0..6).rev() {
            acc = acc * x2 + T::lit(c[k]);
        }
        acc
    } else {
        let (s, c) = math::sin_cos(x);
        (s - x * c) / (x * x * x)
    }
}

/// D(x) = (x - sin x) / x³, even, D(0) = 1/6 (accuracy: module docs).
#[inline]
pub(crate) fn d_fn<T: Real>(x: T) -> T {
    if x.abs() < series_limit::<T>() {
        // sum_{n>=1} (-1)^(n+1) x^(2n-2) / (2n+1)!, through x^12
        let x2 = x * x;
        let c = [
            1.0 / 6.0,
            -1.0 / 120.0,
            1.0 / 5040.0,
            -1.0 / 362_880.0,
            1.0 / 39_916_800.0,
            -1.0 / 6_227_020_800.0,
            1.0 / 1_307_674_368_000.0,
        ];
        let mut acc = T::lit(c[6]);
        for k in (0..6).rev() {
            acc = acc * x2 + T::lit(c[k]);
        }
        acc
    } else {
        (x - math::sin(x)) / (x * x * x)
    }
}

/// A section's tip frame and its derivatives with respect to the shape parameters
/// (u_x, u_y, s): bending vector (rad) and arc length (m).
///
/// Column j of each matrix is the derivative with respect to parameter j, in the order
/// u_x, u_y, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcJacobian<T: Real> {
    /// The tip frame in the section's base frame (eq. 5.45).
    pub pose: Pose<T>,
    /// d(tip position)/d(u_x, u_y, s), in the section's base frame (m/rad, m/rad, 1).
    pub position: Matrix3<T>,
    /// Body angular velocity of the tip frame per unit parameter change, in the tip frame
    /// (R^T dR = \[w\]x); the arc length column is zero.
    pub angular_body: Matrix3<T>,
}

/// The tip frame of a section with bending vector (u_x, u_y) (rad) and arc length s (m),
/// with its analytic derivatives (module docs). Smooth through u = 0, where it gives
/// the straight section (0, 0, s) and the finite limits of every derivative. No
/// validation: s should be positive and the inputs finite.
pub fn arc_jacobian<T: Real>(ux: T, uy: T, s: T) -> ArcJacobian<T> {
    let two = T::lit(2.0);
    let quarter = T::lit(0.25);
    // |u| without hypot: bending angles are far from overflow
    let phi = math::sqrt(ux * ux + uy * uy);
    let h = phi / two;
    let ch = math::cos(h);
    let sc = sinc(h);
    let a = sc * sc / two;
    let b = sc * ch;
    let q = q_fn(h);
    let a1 = -sc * q * quarter;
    let b1 = -(q * ch + sc * sc) * quarter;
    let d = d_fn(phi);

    // R = I + B W + A W², W = \[w\]x, w = (-uy, ux, 0):
    // W = [[0, 0, ux], [0, 0, uy], [-ux, -uy, 0]],
    // W² = [[-ux², -ux uy, 0], [-ux uy, -uy², 0], [0, 0, -phi²]].
    let one = T::one();
    let (xx, xy, yy) = (ux * ux, ux * uy, uy * uy);
    let rotation = Matrix3::new(
        one - a * xx,
        -a * xy,
        b * ux,
        -a * xy,
        one - a * yy,
        b * uy,
        -b * ux,
        -b * uy,
        one - a * (xx + yy),
    );
    let translation = Vector3::new(s * a * ux, s * a * uy, s * b);
    let position = Matrix3::new(
        s * (a + a1 * xx),
        s * a1 * xy,
        a * ux,
        s * a1 * xy,
        s * (a + a1 * yy),
        a * uy,
        s * b1 * ux,
        s * b1 * uy,
        b,
    );
    // J_r(w) dw/du with dw/dux = (0, 1, 0), dw/duy = (-1, 0, 0).
    let z = T::zero();
    let angular_body = Matrix3::new(
        -d * xy,
        -one + d * xx,
        z,
        one - d * yy,
        d * xy,
        z,
        a * uy,
        -a * ux,
        z,
    );
    ArcJacobian {
        pose: Pose {
            rotation,
            translation,
        },
        position,
        angular_body,
    }
}

impl<T: Real> Arc<T> {
    /// The tip frame and its derivatives with respect to (u_x, u_y, s) ([`arc_jacobian`]).
    pub fn jacobian(&self) -> ArcJacobian<T> {
        let [ux, uy] = self.bending_vector();
        arc_jacobian(ux, uy, self.arc_length())
    }
}

impl<T: Real> Section<T> {
    /// The shape parameters (u_x, u_y, s) from the three observed length changes (m), by
    /// the linear layout inverse (eqs. 5.1-5.6 in bending-vector form). No validation:
    /// s may come out <= 0 for absurd inputs.
    #[inline]
    pub fn bending_parameters(&self, observed: [T; 3]) -> [T; 3] {
        let inv = self.inverse_layout();
        let row = |r: &[T; 3]| r[0] * observed[0] + r[1] * observed[1] + r[2] * observed[2];
        [row(&inv[1]), row(&inv[2]), self.length() + row(&inv[0])]
    }

    /// d(u_x, u_y, s)/d(observed length changes): a constant matrix (row i = parameter i,
    /// column k = tendon k). The derivative with respect to a common compression c is the
    /// sum of the columns (observed = modeled + c, eqs. 5.23-5.25).
    pub fn bending_parameters_jacobian(&self) -> Matrix3<T> {
        let inv = self.inverse_layout();
        Matrix3::new(
            inv[1][0], inv[1][1], inv[1][2], inv[2][0], inv[2][1], inv[2][2], inv[0][0], inv[0][1], inv[0][2],
        )
    }

    /// The tip frame and its derivatives with respect to the three *observed* tendon
    /// length changes (columns: tendon 1, 2, 3). Fails when the arc length s <= 0.
    pub fn jacobian_from_observed(&self, observed: [T; 3]) -> Result<ArcJacobian<T>, Error> {
        for l in observed {
            crate::error::finite(l, Quantity::LengthChange)?;
        }
        let [ux, uy, s] = self.bending_parameters(observed);
        if !(s > T::zero()) {
            return Err(Error::NonPositiveArcLength);
        }
        let j = arc_jacobian(ux, uy, s);
        let m = self.bending_parameters_jacobian();
        Ok(ArcJacobian {
            pose: j.pose,
            position: j.position * m,
            angular_body: j.angular_body * m,
        })
    }
}

/// Derivatives of a count model's outputs with respect to the three encoder counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuationJacobian<T: Real> {
    /// dc/d sigma_k (m per count).
    pub compression: [T; 3],
    /// `modeled[i][k]` = d l_i / d sigma_k (m per count).
    pub modeled: [[T; 3]; 3],
}

impl<T: Real> ActuationJacobian<T> {
    /// d(observed_i)/d sigma_k: observed = modeled + c (eqs. 5.23-5.25).
    #[inline]
    pub fn observed(&self) -> Matrix3<T> {
        Matrix3::from_fn(|i, k| self.modeled[i][k] + self.compression[k])
    }
}

impl<T: Real> Poly27<T> {
    /// The model's outputs (eq. 5.38) and their derivatives with respect to the counts:
    /// d/d sigma_1 of s1^p1 s2^p2 s3^p3 is p1 s1^(p1-1) s2^p2 s3^p3, and so on.
    pub fn evaluate_with_jacobian(&self, counts: [T; 3]) -> (Actuation<T>, ActuationJacobian<T>) {
        // Nested evaluation of sum a(p1,p2,p3) q1[p1] q2[p2] q3[p3], q = (1, x, x²),
        // contracting sigma3, then sigma2, then sigma1, carrying the derivatives along.
        let q = |x: T| [T::one(), x, x * x];
        let (q1, q2, q3) = (q(counts[0]), q(counts[1]), q(counts[2]));
        let (t1, t2, t3) = (
            counts[0] + counts[0],
            counts[1] + counts[1],
            counts[2] + counts[2],
        );
        let z = [T::zero(); 4];
        let mut y = z;
        let mut dy = [z; 3];
        for p1 in 0..3 {
            // contracted over p2 and p3: value, d/ds2, d/ds3
            let (mut v, mut v2, mut v3) = (z, z, z);
            for p2 in 0..3 {
                let rows = &self.coefficients[9 * p1 + 3 * p2..9 * p1 + 3 * p2 + 3];
                for j in 0..4 {
                    let (a0, a1, a2) = (rows[0][j], rows[1][j], rows[2][j]);
                    let w = a0 + q3[1] * a1 + q3[2] * a2;
                    let w3 = a1 + t3 * a2;
                    v[j] += q2[p2] * w;
                    v3[j] += q2[p2] * w3;
                    v2[j] += if p2 == 0 {
                        T::zero()
                    } else if p2 == 1 {
                        w
                    } else {
                        t2 * w
                    };
                }
            }
            for j in 0..4 {
                y[j] += q1[p1] * v[j];
                dy[1][j] += q1[p1] * v2[j];
                dy[2][j] += q1[p1] * v3[j];
                dy[0][j] += if p1 == 0 {
                    T::zero()
                } else if p1 == 1 {
                    v[j]
                } else {
                    t1 * v[j]
                };
            }
        }
        debug_assert_eq!(POLY27_TERMS, 27);
        let d = |j: usize| [dy[0][j], dy[1][j], dy[2][j]];
        (
            Actuation {
                compression: y[0],
                modeled: [y[1], y[2], y[3]],
            },
            ActuationJacobian {
                compression: d(0),
                modeled: [d(1), d(2), d(3)],
            },
        )
    }
}

impl<T: Real> PlanarModel<T> {
    /// The model's outputs (eqs. 5.11, 5.13) and their (constant) derivatives.
    pub fn evaluate_with_jacobian(&self, counts: [T; 3]) -> (Actuation<T>, ActuationJacobian<T>) {
        let z = T::zero();
        (
            self.evaluate(counts),
            ActuationJacobian {
                compression: [self.n; 3],
                modeled: [[self.m, z, z], [z, self.m, z], [z, z, self.m]],
            },
        )
    }
}

impl<T: Real> CountModel<T> {
    /// Outputs and their derivatives with respect to the counts. Counts must be finite.
    pub fn evaluate_with_jacobian(
        &self,
        counts: [T; 3],
    ) -> Result<(Actuation<T>, ActuationJacobian<T>), Error> {
        for c in counts {
            crate::error::finite(c, Quantity::Count)?;
        }
        Ok(match self {
            CountModel::Planar(m) => m.evaluate_with_jacobian(counts),
            CountModel::Poly27(m) => m.evaluate_with_jacobian(counts),
            #[cfg(feature = "families")]
            CountModel::Basis(m) => m.evaluate_with_jacobian(counts),
        })
    }
}

/// A section's tip frame for three counts and its derivatives with respect to them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectionJacobian<T: Real> {
    /// The shape parameters (u_x, u_y, s) (rad, rad, m).
    pub parameters: [T; 3],
    /// d(u_x, u_y, s)/d(counts) (row = parameter, column = count).
    pub parameters_jacobian: Matrix3<T>,
    /// The tip frame in the section's base frame.
    pub pose: Pose<T>,
    /// d(tip position)/d(counts) in the section's base frame (m per count).
    pub position: Matrix3<T>,
    /// Body angular velocity of the tip frame per count, in the tip frame (rad per count).
    pub angular_body: Matrix3<T>,
}

impl<T: Real> CalibratedSection<T> {
    /// The tip frame for three counts and its derivatives with respect to the counts:
    /// count model ([`CountModel::evaluate_with_jacobian`]), then observed lengths
    /// (eqs. 5.23-5.25), the layout inverse, and [`arc_jacobian`]. Fails like
    /// [`CalibratedSection::arc`] (non-finite counts or outputs, s <= 0).
    pub fn jacobian(&self, counts: [T; 3]) -> Result<SectionJacobian<T>, Error> {
        let (a, da) = self.model.evaluate_with_jacobian(counts)?;
        let c = a.compression;
        let observed = [a.modeled[0] + c, a.modeled[1] + c, a.modeled[2] + c];
        if !observed.iter().all(|l| l.is_finite()) {
            return Err(Error::NonFinite(Quantity::LengthChange));
        }
        let parameters = self.section.bending_parameters(observed);
        if !(parameters[2] > T::zero()) {
            return Err(Error::NonPositiveArcLength);
        }
        let parameters_jacobian = self.section.bending_parameters_jacobian() * da.observed();
        let j = arc_jacobian(parameters[0], parameters[1], parameters[2]);
        Ok(SectionJacobian {
            parameters,
            parameters_jacobian,
            pose: j.pose,
            position: j.position * parameters_jacobian,
            angular_body: j.angular_body * parameters_jacobian,
        })
    }
}

/// The tip frame of a [`Robot`] and its derivatives with respect to all 3S counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipJacobian<T: Real> {
    /// The tip frame in the robot's base frame (eq. 5.46).
    pub pose: Pose<T>,
    /// d(tip position)/d(counts) in the base frame (m per count); columns 3j..3j+3 belong
    /// to section j (base to tip), columns from 3S on are zero.
    pub position: SMatrix<T, 3, MAX_COUNTS>,
    /// Body angular velocity of the tip frame per count, in the tip frame (rad per
    /// count); same column layout.
    pub angular_body: SMatrix<T, 3, MAX_COUNTS>,
    /// Number of meaningful columns, 3S.
    pub columns: usize,
}

impl<T: Real> TipJacobian<T> {
    /// The tip tangent (the tip frame's z axis, in the base frame).
    #[inline]
    pub fn tangent(&self) -> Vector3<T> {
        self.pose.rotation.column(2).into_owned()
    }

    /// d(tip tangent)/d(count k) in the base frame: R (w_k x e_z) with the body angular
    /// velocity w_k of column k.
    #[inline]
    pub fn tangent_derivative(&self, k: usize) -> Vector3<T> {
        let w = self.angular_body.column(k);
        self.pose.rotation * Vector3::new(w[1], -w[0], T::zero())
    }
}

impl<T: Real> Robot<T> {
    /// The tip frame for one configuration and its analytic Jacobian with respect to all
    /// 3S counts (3 x 3S for position and for body angular velocity), by the chain of
    /// eq. 5.46: with the base frame B_j and end frame E_j of section j, count k of
    /// section j moves the tip by R_Bj dp_j/dk + w_k x (p_tip - o_Ej), where
    /// w_k = R_Ej (body angular velocity of section j per count k) is the spatial angular
    /// velocity.
    pub fn tip_jacobian(&self, counts: &[T]) -> Result<TipJacobian<T>, Error> {
        let mut out = TipJacobian {
            pose: Pose::identity(),
            position: SMatrix::zeros(),
            angular_body: SMatrix::zeros(),
            columns: 0,
        };
        self.tip_jacobian_into(counts, &mut out)?;
        Ok(out)
    }

    /// [`Robot::tip_jacobian`] written into `out` (columns from 3S on are left as they
    /// are), so a solver can reuse one buffer without copying it around.
    pub(crate) fn tip_jacobian_into(&self, counts: &[T], out: &mut TipJacobian<T>) -> Result<(), Error> {
        if counts.len() != self.count_len() {
            return Err(Error::CountsLength);
        }
        let n = self.len();
        let rz = Pose::rotation_z(self.section_offset());
        let mut base = Pose::identity();
        let mut spatial_lin = [[Vector3::zeros(); 3]; MAX_SECTIONS];
        let mut spatial_ang = [[Vector3::zeros(); 3]; MAX_SECTIONS];
        let mut end_origin = [Vector3::zeros(); MAX_SECTIONS];
        for (j, sec) in self.sections().enumerate() {
            if j > 0 {
                base = base.compose(&rz);
            }
            let sj = sec.jacobian([counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]])?;
            let end = base.compose(&sj.pose);
            for k in 0..3 {
                spatial_lin[j][k] = base.rotation * sj.position.column(k);
                spatial_ang[j][k] = end.rotation * sj.angular_body.column(k);
            }
            end_origin[j] = end.translation;
            base = end;
        }
        let tip = base;
        let rt = tip.rotation.transpose();
        for j in 0..n {
            let arm = tip.translation - end_origin[j];
            for k in 0..3 {
                let w = spatial_ang[j][k];
                out.position
                    .set_column(3 * j + k, &(spatial_lin[j][k] + w.cross(&arm)));
                out.angular_body.set_column(3 * j + k, &(rt * w));
            }
        }
        out.pose = tip;
        out.columns = 3 * n;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::CountDomain;

    fn vee_body(r: &Matrix3<f64>, dr: &Matrix3<f64>) -> Vector3<f64> {
        let w = r.transpose() * dr;
        Vector3::new(
            0.5 * (w[(2, 1)] - w[(1, 2)]),
            0.5 * (w[(0, 2)] - w[(2, 0)]),
            0.5 * (w[(1, 0)] - w[(0, 1)]),
        )
    }

    /// Central differences of the arc transform with respect to (ux, uy, s).
    fn fd_arc(ux: f64, uy: f64, s: f64, eps: f64) -> (Matrix3<f64>, Matrix3<f64>) {
        let mut pos = Matrix3::zeros();
        let mut ang = Matrix3::zeros();
        let r0 = arc_jacobian(ux, uy, s).pose.rotation;
        for k in 0..3 {
            let mut p = [ux, uy, s];
            let mut m = [ux, uy, s];
            p[k] += eps;
            m[k] -= eps;
            let tp = arc_jacobian(p[0], p[1], p[2]).pose;
            let tm = arc_jacobian(m[0], m[1], m[2]).pose;
            pos.set_column(k, &((tp.translation - tm.translation) / (2.0 * eps)));
            ang.set_column(k, &vee_body(&r0, &((tp.rotation - tm.rotation) / (2.0 * eps))));
        }
        (pos, ang)
    }

    #[test]
    fn special_functions_series_match_closed_forms() {
        // Near the switch point both forms are accurate: compare them there, and the
        // closed forms with long double-free reference points.
        for &x in &[0.3f64, 0.45, 0.5, 0.55, 0.8] {
            let (s, c) = x.sin_cos();
            let q_closed = (s - x * c) / (x * x * x);
            let d_closed = (x - s) / (x * x * x);
            // series evaluated regardless of the switch
            let x2 = x * x;
            let q_ser = 1.0 / 3.0 - x2 / 30.0 + x2 * x2 / 840.0 - x2.powi(3) / 45360.0
                + x2.powi(4) / 3991680.0
                - x2.powi(5) / 518918400.0
                + 14.0 * x2.powi(6) / 1307674368000.0;
            let d_ser = 1.0 / 6.0 - x2 / 120.0 + x2 * x2 / 5040.0 - x2.powi(3) / 362880.0
                + x2.powi(4) / 39916800.0
                - x2.powi(5) / 6227020800.0
                + x2.powi(6) / 1307674368000.0;
            assert!((q_closed - q_ser).abs() < 2e-14, "q {x}: {}", q_closed - q_ser);
            assert!((d_closed - d_ser).abs() < 2e-14, "d {x}: {}", d_closed - d_ser);
            assert!((q_fn(x) - q_closed).abs() < 2e-14);
            assert!((d_fn(x) - d_closed).abs() < 2e-14);
        }
        assert_eq!(q_fn(0.0f64), 1.0 / 3.0);
        assert_eq!(d_fn(0.0f64), 1.0 / 6.0);
        // against exact rational sums of the series (60 terms), evaluated at the f64
        // arguments and rounded once: both sides of the switch at 0.5
        let table: [(f64, f64, f64); 10] = [
            (1e-8, 0.3333333333333333, 0.16666666666666666),
            (0.1, 0.3330001190255757, 0.1665833531718477),
            (0.3, 0.33034296013547293, 0.16591827180223795),
            (0.49, 0.3253983242713368, 0.1646772333708061),
            (0.5, 0.3250740612721331, 0.16459569116637598),
            (0.51, 0.3247434846595529, 0.16451254130833923),
            (0.8, 0.3124818816831844, 0.16141388496186962),
            (1.5, 0.2641153138081482, 0.14889037433953942),
            (3.0, 0.11522583325411866, 0.10588444414593084),
            (7.0, -0.013470347468467474, 0.018492750441053092),
        ];
        for (x, q, d) in table {
            let (eq, ed) = (((q_fn(x) - q) / q).abs(), ((d_fn(x) - d) / d).abs());
            assert!(eq < 16.0 * f64::EPSILON, "q({x}): {eq:e}");
            assert!(ed < 16.0 * f64::EPSILON, "d({x}): {ed:e}");
            assert_eq!(q_fn(-x), q_fn(x));
        }
        for i in 0..3000 {
            let x = i as f64 * 1.1e-3;
            assert!((q_fn(x as f32) as f64 - q_fn(x)).abs() < 1e-6, "q32 {x}");
            assert!((d_fn(x as f32) as f64 - d_fn(x)).abs() < 1e-6, "d32 {x}");
        }
    }

    #[test]
    fn arc_jacobian_pose_equals_eq_5_45() {
        for &(ux, uy, s) in &[
            (0.3, -0.2, 0.33),
            (0.0, 0.0, 0.4),
            (1e-9, 2e-9, 0.3),
            (-2.0, 1.5, 0.25),
        ] {
            let j = arc_jacobian(ux, uy, s);
            let arc = Arc::from_bending_vector(ux, uy, s).unwrap();
            let t = arc.transform();
            assert!((j.pose.rotation - t.rotation).abs().max() < 1e-15);
            assert!((j.pose.translation - t.translation).abs().max() < 1e-15);
        }
    }

    #[test]
    fn arc_jacobian_matches_central_differences_including_straight() {
        let cases = [
            (0.0, 0.0, 0.34),
            (1e-7, 0.0, 0.34),
            (0.0, -3e-5, 0.45),
            (2e-3, 1e-3, 0.3),
            (0.4, -0.7, 0.31),
            (-1.2, 2.1, 0.6),
            (3.0, 0.1, 0.2),
        ];
        for &(ux, uy, s) in &cases {
            let j = arc_jacobian(ux, uy, s);
            let (pos, ang) = fd_arc(ux, uy, s, 1e-6);
            assert!(
                (j.position - pos).abs().max() < 1e-9,
                "{ux} {uy}: {}",
                (j.position - pos).abs().max()
            );
            assert!(
                (j.angular_body - ang).abs().max() < 1e-9,
                "{ux} {uy}: {}",
                (j.angular_body - ang).abs().max()
            );
        }
        // the exact limits at straight
        let j = arc_jacobian(0.0f64, 0.0, 0.5);
        assert_eq!(
            j.position,
            Matrix3::new(0.25, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 1.0)
        );
        assert_eq!(
            j.angular_body,
            Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        );
    }

    #[test]
    fn f32_arc_jacobian_agrees_with_f64() {
        for &(ux, uy, s) in &[
            (0.0f64, 0.0, 0.34),
            (0.3, -0.2, 0.33),
            (0.9, 0.4, 0.3),
            (1e-4, 0.0, 0.3),
        ] {
            let a = arc_jacobian(ux, uy, s);
            let b = arc_jacobian(ux as f32, uy as f32, s as f32);
            for i in 0..3 {
                for k in 0..3 {
                    assert!((a.position[(i, k)] - b.position[(i, k)] as f64).abs() < 2e-6);
                    assert!((a.angular_body[(i, k)] - b.angular_body[(i, k)] as f64).abs() < 2e-6);
                }
            }
        }
    }

    fn test_poly() -> Poly27<f64> {
        let mut c = [[0.0; 4]; 27];
        let mut st = 11u64;
        for (k, row) in c.iter_mut().enumerate() {
            let deg: i32 = crate::model::poly27_exponents(k).iter().map(|&p| p as i32).sum();
            for v in row.iter_mut() {
                st = st
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = ((st >> 11) as f64) / ((1u64 << 53) as f64) - 0.5;
                *v = u * 1e-3 / 50f64.powi(deg);
            }
        }
        Poly27 {
            coefficients: c,
            domain: CountDomain::unbounded(),
        }
    }

    #[test]
    fn poly27_jacobian_matches_differences() {
        let m = test_poly();
        for counts in [[0.0, 0.0, 0.0], [10.0, 3.0, 40.0], [55.0, 0.0, 21.0]] {
            let (a, j) = m.evaluate_with_jacobian(counts);
            // same values as eq. 5.38 summed term by term, to rounding (other order)
            let b = m.evaluate(counts);
            let close = |x: f64, y: f64| (x - y).abs() <= 1e-15 * (x.abs() + y.abs()) + 1e-300;
            assert!(close(a.compression, b.compression));
            for i in 0..3 {
                assert!(close(a.modeled[i], b.modeled[i]));
            }
            for k in 0..3 {
                let mut p = counts;
                let mut q = counts;
                p[k] += 1e-3;
                q[k] -= 1e-3;
                let (ap, aq) = (m.evaluate(p), m.evaluate(q));
                let dc = (ap.compression - aq.compression) / 2e-3;
                assert!((dc - j.compression[k]).abs() < 1e-12);
                for i in 0..3 {
                    let dl = (ap.modeled[i] - aq.modeled[i]) / 2e-3;
                    assert!((dl - j.modeled[i][k]).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn robot_jacobian_matches_differences() {
        let distal = CalibratedSection {
            section: Section::thesis_distal(),
            model: CountModel::Poly27(test_poly()),
        };
        let middle = CalibratedSection {
            section: Section::thesis_middle(),
            model: CountModel::Planar(PlanarModel::thesis_middle()),
        };
        let robot = Robot::new(&[middle, distal, distal], crate::THESIS_SECTION_OFFSET_RAD).unwrap();
        for counts in [[0.0; 9], [30.0, 0.0, 10.0, 5.0, 20.0, 0.0, 12.0, 12.0, 12.0]] {
            let j = robot.tip_jacobian(&counts).unwrap();
            assert_eq!(j.columns, 9);
            let pose = robot.pose(&counts).unwrap();
            assert!((pose.translation - j.pose.translation).norm() < 1e-15);
            for k in 0..9 {
                let (mut p, mut q) = (counts, counts);
                p[k] += 1e-4;
                q[k] -= 1e-4;
                let (tp, tq) = (robot.pose(&p).unwrap(), robot.pose(&q).unwrap());
                let dp = (tp.translation - tq.translation) / 2e-4;
                let dw = vee_body(&pose.rotation, &((tp.rotation - tq.rotation) / 2e-4));
                assert!((dp - j.position.column(k)).norm() < 1e-9, "{k}");
                assert!((dw - j.angular_body.column(k)).norm() < 1e-9, "{k}");
                let dt = (tp.rotation.column(2) - tq.rotation.column(2)) / 2e-4;
                assert!((dt - j.tangent_derivative(k)).norm() < 1e-9);
            }
            for k in 9..MAX_COUNTS {
                assert_eq!(j.position.column(k).norm(), 0.0);
            }
        }
        assert_eq!(robot.tip_jacobian(&[0.0; 3]).unwrap_err(), Error::CountsLength);
    }

    #[test]
    fn observed_jacobian_chain() {
        let sec = Section::<f64>::thesis_distal();
        for obs in [[-0.01, -0.01, -0.01], [-0.004, 0.0, -0.002]] {
            let j = sec.jacobian_from_observed(obs).unwrap();
            let arc = sec.arc_from_observed(obs).unwrap();
            assert!((j.pose.translation - arc.tip()).norm() < 1e-15);
            for k in 0..3 {
                let (mut p, mut q) = (obs, obs);
                p[k] += 1e-7;
                q[k] -= 1e-7;
                let d = (sec.arc_from_observed(p).unwrap().tip() - sec.arc_from_observed(q).unwrap().tip())
                    / 2e-7;
                assert!(
                    (d - j.position.column(k)).norm() < 1e-6,
                    "{k}: {}",
                    (d - j.position.column(k)).norm()
                );
            }
        }
        assert_eq!(
            sec.jacobian_from_observed([-0.5, -0.5, -0.5]).unwrap_err(),
            Error::NonPositiveArcLength
        );
    }
}
