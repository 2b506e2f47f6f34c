//! The shape of a section as a constant-curvature arc, and the shape from tendon length
//! changes (eqs. 5.1-5.6, 5.41-5.43).
//!
//! The thesis describes a shape by radius lambda, bending angle phi and plane angle
//! theta, which makes the straight configuration (lambda infinite) a special case. Here a
//! shape is stored as curvature kappa = 1/lambda, plane angle theta and arc length s, so
//! straight is the ordinary value kappa = 0, theta = 0.

use crate::error::{finite, Error, Quantity};
use crate::real::math;
use crate::real::normalize_plane_angle;
use crate::section::Section;
use crate::Real;

/// A constant-curvature arc: the shape of one section.
///
/// ```
/// use cable_core::nalgebra::Vector3;
/// use cable_core::Arc;
/// // Straight: kappa = 0, theta = 0, the tip on the z axis.
/// let straight = Arc::straight(0.34f64)?;
/// assert_eq!(straight.tip(), Vector3::new(0.0, 0.0, 0.34));
/// assert_eq!((straight.curvature(), straight.plane_angle()), (0.0, 0.0));
/// // A quarter circle of radius lambda = 0.2 m (kappa = 5 /m, s = lambda pi / 2) bent
/// // towards +x: the tip is at (lambda (1 - cos phi), 0, lambda sin phi) (eq. 5.45).
/// let bent = Arc::new(5.0, 0.0, 0.1 * core::f64::consts::PI)?;
/// assert!((bent.bending_angle() - core::f64::consts::FRAC_PI_2).abs() < 1e-15);
/// assert!((bent.tip() - Vector3::new(0.2, 0.0, 0.2)).norm() < 1e-15);
/// // The same arc in the plane theta = 90 deg bends towards +y.
/// let sideways = Arc::new(5.0, core::f64::consts::FRAC_PI_2, 0.1 * core::f64::consts::PI)?;
/// assert!((sideways.tip() - Vector3::new(0.0, 0.2, 0.2)).norm() < 1e-15);
/// # Ok::<(), cable_core::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arc<T: Real> {
    curvature: T,
    plane_angle: T,
    arc_length: T,
}

impl<T: Real> Arc<T> {
    /// A straight section of arc length `s` (m).
    pub fn straight(arc_length: T) -> Result<Self, Error> {
        Self::new(T::zero(), T::zero(), arc_length)
    }

    /// An arc from curvature kappa (1/m, >= 0), plane angle theta (rad, any finite value,
    /// wrapped to (-pi, pi]) and arc length s (m, > 0). A straight arc (kappa = 0) gets
    /// theta = 0.
    pub fn new(curvature: T, plane_angle: T, arc_length: T) -> Result<Self, Error> {
        let curvature = finite(curvature, Quantity::Curvature)?;
        let plane_angle = finite(plane_angle, Quantity::PlaneAngle)?;
        let arc_length = finite(arc_length, Quantity::ArcLength)?;
        if curvature < T::zero() {
            return Err(Error::Negative(Quantity::Curvature));
        }
        if arc_length <= T::zero() {
            return Err(Error::NonPositiveArcLength);
        }
        let plane_angle = if curvature == T::zero() {
            T::zero()
        } else {
            normalize_plane_angle(math::atan2(math::sin(plane_angle), math::cos(plane_angle)))
        };
        Ok(Self {
            curvature,
            plane_angle,
            arc_length,
        })
    }

    /// An arc from the thesis' shape variables: radius lambda (m, may be +inf for
    /// straight), bending angle phi (rad, >= 0) and plane angle theta (rad). The arc length
    /// is s = lambda * phi (below eq. 5.3). A straight arc cannot be given this way
    /// (s = inf * 0); use [`Arc::straight`].
    pub fn from_radius(radius: T, bending_angle: T, plane_angle: T) -> Result<Self, Error> {
        #[allow(clippy::eq_op)] // NaN is the only value unequal to itself; T has no is_nan
        if radius != radius {
            return Err(Error::NonFinite(Quantity::Radius));
        }
        let phi = finite(bending_angle, Quantity::BendingAngle)?;
        if phi < T::zero() {
            return Err(Error::Negative(Quantity::BendingAngle));
        }
        if !(radius > T::zero()) {
            return Err(Error::NotPositive(Quantity::Radius));
        }
        if !radius.is_finite() {
            // s = inf * phi: undefined for phi = 0, infinite otherwise.
            return Err(Error::NonFinite(Quantity::Radius));
        }
        Self::new(T::one() / radius, plane_angle, radius * phi)
    }

    /// An arc from its bending vector u = phi (cos theta, sin theta) (rad) and arc length
    /// s (m). Smooth through the straight configuration u = 0.
    pub fn from_bending_vector(ux: T, uy: T, arc_length: T) -> Result<Self, Error> {
        let ux = finite(ux, Quantity::BendingAngle)?;
        let uy = finite(uy, Quantity::BendingAngle)?;
        let arc_length = finite(arc_length, Quantity::ArcLength)?;
        if arc_length <= T::zero() {
            return Err(Error::NonPositiveArcLength);
        }
        let phi = math::hypot(ux, uy);
        // atan2(0, 0) = 0: the straight pose gets theta = 0.
        let theta = normalize_plane_angle(math::atan2(uy, ux));
        Ok(Self {
            curvature: phi / arc_length,
            plane_angle: if phi == T::zero() { T::zero() } else { theta },
            arc_length,
        })
    }

    /// Curvature kappa = 1/lambda (1/m); 0 when straight.
    #[inline]
    pub fn curvature(&self) -> T {
        self.curvature
    }
    /// Bending-plane angle theta (rad) in (-pi, pi]; 0 when straight.
    #[inline]
    pub fn plane_angle(&self) -> T {
        self.plane_angle
    }
    /// Arc length s (m).
    #[inline]
    pub fn arc_length(&self) -> T {
        self.arc_length
    }
    /// Bending angle phi = kappa * s (rad), >= 0.
    #[inline]
    pub fn bending_angle(&self) -> T {
        self.curvature * self.arc_length
    }
    /// Radius of curvature lambda = 1/kappa (m), as in eqs. 5.1 and 5.5; +inf when
    /// straight.
    #[inline]
    pub fn radius(&self) -> T {
        if self.curvature == T::zero() {
            T::one() / T::zero()
        } else {
            T::one() / self.curvature
        }
    }
    /// The bending vector u = phi (cos theta, sin theta) (rad).
    #[inline]
    pub fn bending_vector(&self) -> [T; 2] {
        let phi = self.bending_angle();
        [
            phi * math::cos(self.plane_angle),
            phi * math::sin(self.plane_angle),
        ]
    }
    /// The curvature vector kappa (cos theta, sin theta) (1/m).
    #[inline]
    pub fn curvature_vector(&self) -> [T; 2] {
        [
            self.curvature * math::cos(self.plane_angle),
            self.curvature * math::sin(self.plane_angle),
        ]
    }
    /// The same arc cut at arc fraction `f` in \[0, 1\] (the first f*s metres), for
    /// drawing the backbone. `f = 0` has no length and is refused: its pose is the
    /// identity.
    pub fn truncated(&self, fraction: T) -> Result<Self, Error> {
        let f = finite(fraction, Quantity::ArcFraction)?;
        if !(f > T::zero() && f <= T::one()) {
            return Err(Error::OutOfDomain(Quantity::ArcFraction));
        }
        Ok(Self {
            arc_length: self.arc_length * f,
            ..*self
        })
    }
}

impl<T: Real> Section<T> {
    /// The shape from the three *observed* tendon length changes (m; negative when a tendon
    /// shortens). Equivalent to eqs. 5.5, 5.2, 5.3 (and 5.6) applied to the modeled
    /// length changes l - c with compression c: the shape depends only on l.
    ///
    /// For the default layout this is phi = 2 sqrt(l1² + l2² + l3² - l1 l2 - l2 l3 -
    /// l1 l3) / (3 r) (eq. 5.2), theta = atan2(sqrt(3) (l3 - l2), l2 + l3 - 2 l1)
    /// (eq. 5.3, with the two-argument arctangent of listing D.6), s = L0 + (l1 + l2 +
    /// l3) / 3 (eq. 5.4 / 5.6).
    pub fn arc_from_observed(&self, observed: [T; 3]) -> Result<Arc<T>, Error> {
        for l in observed {
            finite(l, Quantity::LengthChange)?;
        }
        let inv = self.inverse_layout();
        let extension = inv[0][0] * observed[0] + inv[0][1] * observed[1] + inv[0][2] * observed[2];
        // The bending rows annihilate a common change of all three tendons, so they act
        // on differences only: equal changes give exactly u = 0 (straight), whatever
        // the rounding of the layout inverse.
        let (d2, d3) = (observed[1] - observed[0], observed[2] - observed[0]);
        let ux = inv[1][1] * d2 + inv[1][2] * d3;
        let uy = inv[2][1] * d2 + inv[2][2] * d3;
        Arc::from_bending_vector(ux, uy, self.length() + extension)
    }

    /// The shape from observed tendon length changes (m), refused outside the physical
    /// domain of a section shape: the shape of [`Section::arc_from_observed`], checked by
    /// [`Section::check_physical`].
    ///
    /// ```
    /// use cable_core::{Error, Section};
    /// let distal = Section::<f64>::thesis_distal(); // L0 = 0.34 m, r = 2.13 mm
    /// assert!(distal.physical_arc([-0.004, 0.001, 0.0005]).is_ok());
    /// // A tendon cannot shorten by more than its own length (eq. 5.20).
    /// assert_eq!(
    ///     distal.physical_arc([-1.0, 0.0, 0.0]),
    ///     Err(Error::LengthChangeBeyondSection { tendon: 0 })
    /// );
    /// # Ok::<(), cable_core::Error>(())
    /// ```
    pub fn physical_arc(&self, observed: [T; 3]) -> Result<Arc<T>, Error> {
        let arc = self.arc_from_observed(observed)?;
        self.check_physical(observed, &arc)?;
        Ok(arc)
    }

    /// The observed tendon length changes (m) of a shape (eqs. 5.20-5.22), refused
    /// outside the physical domain of a section shape ([`Section::check_physical`]).
    pub fn physical_lengths(&self, arc: &Arc<T>) -> Result<[T; 3], Error> {
        let observed = self.observed_lengths(arc);
        // a shape given directly: its radius is the first thing to say is wrong
        self.check_radius(arc)?;
        self.check_length_changes(observed)?;
        Ok(observed)
    }

    /// The physical domain of a section shape, the one check behind
    /// [`Section::physical_arc`] and [`Section::physical_lengths`]. A shape (an [`Arc`]
    /// with observed length changes `observed`, m) is physical when:
    ///
    /// 1. every input is finite and the arc length is positive, s > 0 (eqs. 5.4, 5.6;
    ///    [`Arc`] guarantees both);
    /// 2. the radius of curvature is at least the tendon radius, lambda >= r, i.e.
    ///    kappa r <= 1 ([`Error::RadiusBelowTendonRadius`]). By eq. 5.20 a tendon at
    ///    angle b has length phi (lambda - r cos(theta - b)); it stays non-negative for
    ///    every tendon angle only when lambda >= r (the tendon circle does not fold over
    ///    the centre of the bend);
    /// 3. no tendon length change is larger in magnitude than the relaxed section
    ///    length, |l_i| <= L0 ([`Error::LengthChangeBeyondSection`]): l_i >= -L0 is a
    ///    tendon of non-negative length (eq. 5.20 with L0 + l_i = phi (lambda -
    ///    r cos(theta - b_i))); l_i <= L0 bounds the extension at twice the relaxed
    ///    length, far beyond any spring of the prototype.
    ///
    /// The forward kinematics of a calibrated robot ([`crate::CalibratedSection::arc`])
    /// checks only 1 (as the SIMD batch path does); shapes given directly by a user are
    /// checked against all three.
    pub fn check_physical(&self, observed: [T; 3], arc: &Arc<T>) -> Result<(), Error> {
        self.check_length_changes(observed)?;
        self.check_radius(arc)
    }

    /// Condition 3 of [`Section::check_physical`]: |l_i| <= L0.
    fn check_length_changes(&self, observed: [T; 3]) -> Result<(), Error> {
        for (i, l) in observed.into_iter().enumerate() {
            let l = finite(l, Quantity::LengthChange)?;
            if !(l.abs() <= self.length()) {
                return Err(Error::LengthChangeBeyondSection { tendon: i as u8 });
            }
        }
        Ok(())
    }

    /// Condition 2 of [`Section::check_physical`]: lambda >= r.
    fn check_radius(&self, arc: &Arc<T>) -> Result<(), Error> {
        // `Arc` holds a finite curvature; NaN would fail `<=`.
        if arc.curvature() * self.tendon_radius() <= T::one() {
            Ok(())
        } else {
            Err(Error::RadiusBelowTendonRadius)
        }
    }

    /// The shape from *modeled* length changes and compression c (m), eqs. 5.5, 5.2, 5.3
    /// and 5.6 (and 5.41-5.43 when they come from a count model). Modeled plus
    /// compression is the observed change (eqs. 5.23-5.25).
    pub fn arc_from_modeled(&self, modeled: [T; 3], compression: T) -> Result<Arc<T>, Error> {
        let c = finite(compression, Quantity::Compression)?;
        self.arc_from_observed([modeled[0] + c, modeled[1] + c, modeled[2] + c])
    }
}

/// Radius and bending angle of an arc from its width W and height H in an image
/// (eqs. 5.39-5.40): lambda = H/2 + W²/(8H), phi = 2 asin(W / (2 lambda)).
///
/// W is the chord between the section's ends and H the sagitta (both m, > 0). The
/// formulas hold for arcs up to a half circle, so H > W/2 is refused.
/// Returns (lambda, phi).
pub fn arc_from_image<T: Real>(width: T, height: T) -> Result<(T, T), Error> {
    let w = finite(width, Quantity::ImageWidth)?;
    let h = finite(height, Quantity::ImageHeight)?;
    if !(w > T::zero()) {
        return Err(Error::NotPositive(Quantity::ImageWidth));
    }
    if !(h > T::zero()) {
        return Err(Error::NotPositive(Quantity::ImageHeight));
    }
    if h > w / T::lit(2.0) {
        return Err(Error::ImageBeyondHalfCircle);
    }
    let lambda = h / T::lit(2.0) + w * w / (T::lit(8.0) * h);
    // W/(2 lambda) = 4WH / (4H² + W²) <= 1; clamp the rounding at the half circle.
    let ratio = (w / (T::lit(2.0) * lambda)).min(T::one());
    Ok((lambda, T::lit(2.0) * math::asin(ratio)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_lengths_give_straight_arc() {
        let sec = Section::<f64>::thesis_distal();
        let a = sec.arc_from_observed([-0.01, -0.01, -0.01]).unwrap();
        assert_eq!(a.curvature(), 0.0);
        assert_eq!(a.plane_angle(), 0.0);
        assert!((a.arc_length() - 0.33).abs() < 1e-15);
        assert!(a.radius().is_infinite());
    }

    /// Eqs. 5.1-5.3 as printed (with atan2) against the layout inverse.
    #[test]
    fn matches_printed_formulas() {
        let sec = Section::<f64>::new(0.34, 0.00213, true).unwrap();
        for l in [
            [-0.004, 0.001, 0.0005],
            [0.0, -0.002, -0.003],
            [0.002, 0.002, -0.001],
        ] {
            let a = sec.arc_from_observed(l).unwrap();
            let q = l[0] * l[0] + l[1] * l[1] + l[2] * l[2] - l[0] * l[1] - l[1] * l[2] - l[0] * l[2];
            let lambda = (3.0 * 0.34 + l[0] + l[1] + l[2]) * 0.00213 / (2.0 * q.sqrt());
            let phi = 2.0 * q.sqrt() / (3.0 * 0.00213);
            let theta = (3f64.sqrt() * (l[2] - l[1])).atan2(l[1] + l[2] - 2.0 * l[0]);
            assert!((a.radius() - lambda).abs() < 1e-12 * lambda);
            assert!((a.bending_angle() - phi).abs() < 1e-12);
            assert!((a.plane_angle() - theta).abs() < 1e-12);
        }
    }

    /// The issue's unphysical shapes, and the edges of the domain.
    #[test]
    fn physical_domain() {
        let sec = Section::<f64>::thesis_distal();
        // -1 m: phi = 313 rad and a 21 um radius without the check
        assert_eq!(
            sec.physical_arc([-1.0, 0.0, 0.0]),
            Err(Error::LengthChangeBeyondSection { tendon: 0 })
        );
        assert_eq!(
            sec.physical_arc([0.0, 0.0, 1e300]),
            Err(Error::LengthChangeBeyondSection { tendon: 2 })
        );
        // lambda = 3 r / 4 bent between tendons 1 and 2 (theta = 60 deg): every tendon
        // keeps a positive length (phi (lambda - r cos(theta - b_i)) with cos <= 1/2),
        // but the tendon circle folds over the centre of the bend
        let folded = Arc::new(1.0 / (0.75 * 0.00213), core::f64::consts::FRAC_PI_3, 0.01).unwrap();
        let l = sec.observed_lengths(&folded);
        assert!(l.iter().all(|l| l.abs() <= 0.34 && 0.34 + l > 0.0), "{l:?}");
        assert_eq!(sec.physical_arc(l), Err(Error::RadiusBelowTendonRadius));
        // a tight but physical bend: lambda = 2 r, bent towards tendon 1
        let arc = Arc::new(1.0 / (2.0 * 0.00213), 0.0, 0.2).unwrap();
        let l = sec.physical_lengths(&arc).unwrap();
        assert!((l[0] - (0.2 - 0.34 - 0.00213 * 0.2 / (2.0 * 0.00213))).abs() < 1e-12);
        assert!(sec.physical_arc(l).is_ok());
        // lambda = r / 2: refused both ways
        let tight = Arc::new(2.0 / 0.00213, 0.0, 0.2).unwrap();
        assert_eq!(sec.physical_lengths(&tight), Err(Error::RadiusBelowTendonRadius));
        // lengths_from_shape([1000], [0], [0.34]): tendon 1 would be 2.13 m shorter
        let a = Arc::from_bending_vector(1000.0, 0.0, 0.34).unwrap();
        assert_eq!(sec.physical_lengths(&a), Err(Error::RadiusBelowTendonRadius));
        // stretched to more than twice L0
        let long = Arc::straight(0.69).unwrap();
        assert_eq!(
            sec.physical_lengths(&long),
            Err(Error::LengthChangeBeyondSection { tendon: 0 })
        );
        assert!(sec.physical_lengths(&Arc::straight(0.68).unwrap()).is_ok());
        // non-finite still says so
        assert_eq!(
            sec.physical_arc([f64::NAN, 0.0, 0.0]),
            Err(Error::NonFinite(Quantity::LengthChange))
        );
    }

    #[test]
    fn image_measurement() {
        // half circle of radius 0.1: W = 0.2, H = 0.1
        let (l, p) = arc_from_image(0.2f64, 0.1).unwrap();
        assert!((l - 0.1).abs() < 1e-15);
        assert!((p - core::f64::consts::PI).abs() < 1e-7);
        // quarter circle of radius 1: W = sqrt(2), H = 1 - cos(45 deg)
        let (l, p) = arc_from_image(2f64.sqrt(), 1.0 - 0.5f64.sqrt()).unwrap();
        assert!((l - 1.0).abs() < 1e-12);
        assert!((p - core::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(arc_from_image(0.2f64, 0.11), Err(Error::ImageBeyondHalfCircle));
        assert_eq!(
            arc_from_image(0.0f64, 0.1),
            Err(Error::NotPositive(Quantity::ImageWidth))
        );
        assert_eq!(
            arc_from_image(0.2f64, f64::NAN),
            Err(Error::NonFinite(Quantity::ImageHeight))
        );
    }

    #[test]
    fn from_radius_rejects_straight_and_nan() {
        assert!(Arc::from_radius(f64::INFINITY, 0.0, 0.0).is_err());
        assert!(Arc::from_radius(f64::NAN, 0.1, 0.0).is_err());
        let a = Arc::from_radius(0.5f64, 0.4, -3.5).unwrap();
        assert!((a.arc_length() - 0.2).abs() < 1e-15);
        assert!(a.plane_angle() > 2.7); // -3.5 wrapped
    }
}
