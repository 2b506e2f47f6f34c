//! Section transforms: the spatial homogeneous transform of eqs. 5.44-5.45 and the planar
//! one of eqs. 5.17-5.18, in forms that are exact and smooth at zero curvature.
//!
//! Eq. 5.45 writes the tip as lambda (cos theta (1 - cos phi), sin theta (1 - cos phi),
//! sin phi), which is inf * 0 when straight. With s = lambda phi the same point is
//! s ((1 - cos phi)/phi cos theta, (1 - cos phi)/phi sin theta, sin(phi)/phi), and with
//! h = phi/2: (1 - cos phi)/phi = sin(h) sinc(h) and sin(phi)/phi = sinc(h) cos(h). Both
//! are evaluated without cancellation for every phi, so the straight pose is the
//! ordinary value (0, 0, s) and the transform is smooth (analytic) through it.

use crate::real::math;
use nalgebra::{Matrix3, Matrix4, Vector3};

use crate::error::{finite, Error, Quantity};
use crate::real::sinc;
use crate::shape::Arc;
use crate::Real;

/// A rigid transform: rotation then translation (the upper 3x4 of an HTM).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose<T: Real> {
    /// Rotation matrix (orthonormal, det +1).
    pub rotation: Matrix3<T>,
    /// Translation (m).
    pub translation: Vector3<T>,
}

impl<T: Real> Pose<T> {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// A rotation by `angle` (rad) about the z axis, R_z(angle). The thesis' inter-section
    /// rotation R_z^T(2 pi/9) of eq. 5.46 is `rotation_z(-2 pi / 9)`.
    pub fn rotation_z(angle: T) -> Self {
        let (s, c) = math::sin_cos(angle);
        let z = T::zero();
        let o = T::one();
        Self {
            rotation: Matrix3::new(c, -s, z, s, c, z, z, z, o),
            translation: Vector3::zeros(),
        }
    }

    /// The composition `self * other` (apply `other` first, in `self`'s frame).
    #[inline]
    pub fn compose(&self, other: &Pose<T>) -> Pose<T> {
        Pose {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// A point given in this pose's frame, expressed in the parent frame.
    #[inline]
    pub fn transform_point(&self, p: &Vector3<T>) -> Vector3<T> {
        self.rotation * p + self.translation
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Pose<T> {
        let rt = self.rotation.transpose();
        Pose {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// The 4x4 homogeneous transformation matrix.
    pub fn to_homogeneous(&self) -> Matrix4<T> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// max |R^T R - I|: how far the rotation is from orthonormal.
    pub fn orthonormality_error(&self) -> T {
        let e = self.rotation.transpose() * self.rotation - Matrix3::identity();
        e.iter().fold(T::zero(), |m, &x| m.max(x.abs()))
    }
}

/// Half-angle terms shared by the spatial and planar transforms.
struct BendTerms<T> {
    /// sin(phi)
    sp: T,
    /// 1 - cos(phi), computed as 2 sin²(phi/2) without cancellation
    vers: T,
    /// (1 - cos phi) / phi
    g: T,
    /// sin(phi) / phi
    sinc_phi: T,
}

#[inline]
fn bend_terms<T: Real>(phi: T) -> BendTerms<T> {
    let h = phi / T::lit(2.0);
    let (sh, ch) = math::sin_cos(h);
    let sinc_h = sinc(h);
    BendTerms {
        sp: T::lit(2.0) * sh * ch,
        vers: T::lit(2.0) * sh * sh,
        g: sh * sinc_h,
        sinc_phi: sinc_h * ch,
    }
}

impl<T: Real> Arc<T> {
    /// The transform from the section's base frame to its tip frame (eqs. 5.44-5.45):
    /// R_z(theta) P_x(lambda) R_y(phi) P_x(-lambda) R_z^T(theta). The base tangent is +z;
    /// at theta = 0 the section bends towards +x.
    #[inline]
    pub fn transform(&self) -> Pose<T> {
        spatial_transform(self.curvature(), self.plane_angle(), self.arc_length())
    }

    /// The tip position only (the last column of eq. 5.45), (0, 0, s) when straight.
    #[inline]
    pub fn tip(&self) -> Vector3<T> {
        let t = bend_terms(self.bending_angle());
        let (st, ct) = math::sin_cos(self.plane_angle());
        let s = self.arc_length();
        Vector3::new(s * t.g * ct, s * t.g * st, s * t.sinc_phi)
    }

    /// The frame at arc fraction `f` in \[0, 1\] along the section (the identity at 0,
    /// [`Arc::transform`] at 1), for drawing the backbone.
    pub fn transform_at(&self, fraction: T) -> Result<Pose<T>, Error> {
        let f = finite(fraction, Quantity::ArcFraction)?;
        if !(f >= T::zero() && f <= T::one()) {
            return Err(Error::OutOfDomain(Quantity::ArcFraction));
        }
        Ok(spatial_transform(
            self.curvature(),
            self.plane_angle(),
            self.arc_length() * f,
        ))
    }
}

/// Eq. 5.45 in curvature, plane angle and arc length (no validation; callers pass a valid
/// arc or a truncation of one).
#[inline]
pub(crate) fn spatial_transform<T: Real>(kappa: T, theta: T, s: T) -> Pose<T> {
    let t = bend_terms(kappa * s);
    let (st, ct) = math::sin_cos(theta);
    let one = T::one();
    let vc = t.vers * ct;
    let vs = t.vers * st;
    let rotation = Matrix3::new(
        one - vc * ct,
        -vc * st,
        ct * t.sp,
        -vc * st,
        one - vs * st,
        st * t.sp,
        -ct * t.sp,
        -st * t.sp,
        one - t.vers,
    );
    let translation = Vector3::new(s * t.g * ct, s * t.g * st, s * t.sinc_phi);
    Pose {
        rotation,
        translation,
    }
}

/// The shape of a section bending in the plane (Section 5.1): signed curvature and arc
/// length. Positive curvature bends towards +x (the clockwise rotation about z of
/// eq. 5.17).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarArc<T: Real> {
    curvature: T,
    arc_length: T,
}

impl<T: Real> PlanarArc<T> {
    /// A planar arc from signed curvature (1/m) and arc length s (m, > 0).
    pub fn new(curvature: T, arc_length: T) -> Result<Self, Error> {
        let curvature = finite(curvature, Quantity::Curvature)?;
        let arc_length = finite(arc_length, Quantity::ArcLength)?;
        if arc_length <= T::zero() {
            return Err(Error::NonPositiveArcLength);
        }
        Ok(Self {
            curvature,
            arc_length,
        })
    }
    /// Signed curvature (1/m).
    pub fn curvature(&self) -> T {
        self.curvature
    }
    /// Arc length s (m).
    pub fn arc_length(&self) -> T {
        self.arc_length
    }
    /// Signed bending angle phi = kappa s (rad).
    pub fn bending_angle(&self) -> T {
        self.curvature * self.arc_length
    }
    /// The planar HTM of eqs. 5.17-5.18: P_x(lambda) R_z^T(phi) P_x(-lambda). The base
    /// tangent is +y; the tip is (lambda (1 - cos phi), lambda sin phi, 0), evaluated as
    /// s ((1 - cos phi)/phi, sin(phi)/phi, 0) so that straight gives (0, s, 0).
    pub fn transform(&self) -> Pose<T> {
        let t = bend_terms(self.bending_angle());
        let cp = T::one() - t.vers;
        let z = T::zero();
        let s = self.arc_length;
        Pose {
            rotation: Matrix3::new(cp, t.sp, z, -t.sp, cp, z, z, z, T::one()),
            translation: Vector3::new(s * t.g, s * t.sinc_phi, z),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Eq. 5.44 as the product of five elementary transforms, built independently.
    fn five_factor(lambda: f64, phi: f64, theta: f64) -> Pose<f64> {
        let rz = |a: f64| Pose::rotation_z(a);
        let px = |d: f64| Pose {
            rotation: Matrix3::identity(),
            translation: Vector3::new(d, 0.0, 0.0),
        };
        let (s, c) = phi.sin_cos();
        let ry = Pose {
            rotation: Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
            translation: Vector3::zeros(),
        };
        rz(theta)
            .compose(&px(lambda))
            .compose(&ry)
            .compose(&px(-lambda))
            .compose(&rz(-theta))
    }

    #[test]
    fn closed_form_equals_five_factor_product() {
        for &(lam, phi, th) in &[
            (0.5, 0.3, 0.2),
            (0.2, 1.5, -2.0),
            (1.2, 0.05, 3.0),
            (0.1, 3.0, -0.7),
        ] {
            let arc = Arc::from_radius(lam, phi, th).unwrap();
            let a = arc.transform();
            let b = five_factor(lam, phi, th);
            assert!((a.rotation - b.rotation).abs().max() < 1e-14);
            assert!((a.translation - b.translation).abs().max() < 1e-14);
            assert!((arc.tip() - a.translation).abs().max() < 1e-16);
            assert!(a.orthonormality_error() < 1e-15);
        }
    }

    #[test]
    fn straight_is_ordinary() {
        let arc = Arc::<f64>::straight(0.34).unwrap();
        let p = arc.transform();
        assert_eq!(p.translation, Vector3::new(0.0, 0.0, 0.34));
        assert_eq!(p.rotation, Matrix3::identity());
        let arc32 = Arc::<f32>::straight(0.34).unwrap();
        assert_eq!(arc32.tip(), Vector3::new(0.0, 0.0, 0.34f32));
    }

    #[test]
    fn planar_tip_matches_eq_5_18() {
        let lam: f64 = 0.3;
        let phi: f64 = 0.9;
        let a = PlanarArc::new(1.0 / lam, lam * phi).unwrap().transform();
        assert!((a.translation.x - lam * (1.0 - phi.cos())).abs() < 1e-15);
        assert!((a.translation.y - lam * phi.sin()).abs() < 1e-15);
        assert!((a.rotation[(0, 1)] - phi.sin()).abs() < 1e-15);
        let straight = PlanarArc::new(0.0f64, 0.45).unwrap().transform();
        assert_eq!(straight.translation, Vector3::new(0.0, 0.45, 0.0));
    }

    #[test]
    fn fraction_domain() {
        let arc = Arc::from_radius(0.5f64, 0.3, 0.2).unwrap();
        assert_eq!(arc.transform_at(0.0).unwrap(), Pose::identity());
        assert!(arc.transform_at(1.5).is_err());
        assert!(arc.transform_at(f64::NAN).is_err());
        assert_eq!(arc.transform_at(1.0).unwrap(), arc.transform());
    }
}
