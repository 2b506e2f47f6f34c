//! The geometry of one section: relaxed length, tendon radius, tendon angles, springs.

use crate::dense::inverse3;
use crate::error::{finite, positive, Error, Quantity};
use crate::real::math;
use crate::Real;

/// Relaxed length L0 of the thesis prototype's base section (Table 4.4), metres.
pub const THESIS_BASE_LENGTH_M: f64 = 0.60;
/// Relaxed length L0 of the thesis prototype's middle section (listing D.3), metres.
pub const THESIS_MIDDLE_LENGTH_M: f64 = 0.45;
/// Relaxed length L0 of the thesis prototype's distal section (listing D.1), metres.
pub const THESIS_DISTAL_LENGTH_M: f64 = 0.34;
/// Tendon (cross-section) radius r of the thesis prototype (listings D.1-D.6), metres.
pub const THESIS_TENDON_RADIUS_M: f64 = 0.00213;
/// Signed rotation about the local z axis from the end frame of one section to the base
/// frame of the next, for the thesis prototype: R_z^T(2 pi / 9) of eq. 5.46, i.e. -40
/// degrees (a clockwise shift), in radians.
pub const THESIS_SECTION_OFFSET_RAD: f64 = -2.0 * core::f64::consts::PI / 9.0;
/// Default tendon angles 0, 120, 240 degrees (eqs. 5.20-5.22), radians.
pub const DEFAULT_TENDON_ANGLES_RAD: [f64; 3] = [
    0.0,
    2.0 * core::f64::consts::PI / 3.0,
    4.0 * core::f64::consts::PI / 3.0,
];

/// One constant-curvature section of the cable.
///
/// Tendon `i` runs parallel to the backbone at distance `tendon_radius` from it, at angle
/// `tendon_angles[i]` from the local x axis. Its length change for a shape with arc
/// length s, bending angle phi and plane angle theta is (eqs. 5.20-5.22)
/// `l_i = s - L0 - r * phi * cos(theta - b_i)`. The section stores the inverse of that
/// linear map so the shape follows from three length changes for any tendon layout.
///
/// ```
/// use cable_core::{Arc, Section};
/// // The thesis' distal section: L0 = 0.34 m, r = 2.13 mm, tendons at 0, 120, 240 deg.
/// let section = Section::<f64>::thesis_distal();
/// // Bent by phi = 1 rad towards tendon 1 (theta = 0) at its relaxed length, tendon 1
/// // shortens by r phi and the others lengthen by r phi / 2 (eqs. 5.20-5.22).
/// let arc = Arc::new(1.0 / 0.34, 0.0, 0.34)?;
/// let l = section.observed_lengths(&arc);
/// assert!((l[0] + 0.00213).abs() < 1e-15);
/// assert!((l[1] - 0.001065).abs() < 1e-15 && (l[2] - 0.001065).abs() < 1e-15);
/// // And back from the three length changes (eqs. 5.2-5.6).
/// let back = section.arc_from_observed(l)?;
/// assert!((back.bending_angle() - 1.0).abs() < 1e-12);
/// assert!((back.arc_length() - 0.34).abs() < 1e-15 && back.plane_angle().abs() < 1e-12);
/// # Ok::<(), cable_core::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section<T: Real> {
    length: T,
    tendon_radius: T,
    tendon_angles: [T; 3],
    springs: bool,
    cos_b: [T; 3],
    sin_b: [T; 3],
    /// Rows map observed length changes to (s - L0, phi cos theta, phi sin theta).
    inverse: [[T; 3]; 3],
}

impl<T: Real> Section<T> {
    /// A section with the default tendon angles (0, 120, 240 degrees).
    ///
    /// `length` is the relaxed length L0 (m), `tendon_radius` is r (m); `springs` says
    /// whether the section compresses (middle and distal sections of the thesis) or not
    /// (the base).
    pub fn new(length: T, tendon_radius: T, springs: bool) -> Result<Self, Error> {
        let a = DEFAULT_TENDON_ANGLES_RAD;
        Self::with_tendon_angles(
            length,
            tendon_radius,
            [T::lit(a[0]), T::lit(a[1]), T::lit(a[2])],
            springs,
        )
    }

    /// A section with arbitrary tendon angles (rad). Fails when two angles coincide, which
    /// would leave the shape undetermined by the length changes.
    pub fn with_tendon_angles(
        length: T,
        tendon_radius: T,
        tendon_angles: [T; 3],
        springs: bool,
    ) -> Result<Self, Error> {
        let length = positive(length, Quantity::Length)?;
        let tendon_radius = positive(tendon_radius, Quantity::TendonRadius)?;
        let mut cos_b = [T::zero(); 3];
        let mut sin_b = [T::zero(); 3];
        for i in 0..3 {
            let b = finite(tendon_angles[i], Quantity::TendonAngle)?;
            cos_b[i] = math::cos(b);
            sin_b[i] = math::sin(b);
        }
        // Forward map: l_i = e - r cx_i ux - r sx_i uy, with e = s - L0, (ux, uy) = phi (cos, sin) theta.
        let m = [
            [T::one(), -tendon_radius * cos_b[0], -tendon_radius * sin_b[0]],
            [T::one(), -tendon_radius * cos_b[1], -tendon_radius * sin_b[1]],
            [T::one(), -tendon_radius * cos_b[2], -tendon_radius * sin_b[2]],
        ];
        let mut inverse = inverse3(&m, T::lit(1e-3) * tendon_radius * tendon_radius)
            .ok_or(Error::DegenerateTendonLayout)?;
        // Bending does not respond to a common change of all tendons: make the bending
        // rows sum to zero exactly, as they do analytically.
        for row in inverse.iter_mut().skip(1) {
            row[0] = -(row[1] + row[2]);
        }
        Ok(Self {
            length,
            tendon_radius,
            tendon_angles,
            springs,
            cos_b,
            sin_b,
            inverse,
        })
    }

    /// The thesis prototype's base section: L0 = 0.60 m, r = 0.00213 m, no springs.
    pub fn thesis_base() -> Self {
        Self::new(
            T::lit(THESIS_BASE_LENGTH_M),
            T::lit(THESIS_TENDON_RADIUS_M),
            false,
        )
        .unwrap_or_else(|_| unreachable!("constants are valid"))
    }

    /// The thesis prototype's middle section: L0 = 0.45 m, r = 0.00213 m, springs.
    pub fn thesis_middle() -> Self {
        Self::new(
            T::lit(THESIS_MIDDLE_LENGTH_M),
            T::lit(THESIS_TENDON_RADIUS_M),
            true,
        )
        .unwrap_or_else(|_| unreachable!("constants are valid"))
    }

    /// The thesis prototype's distal section: L0 = 0.34 m, r = 0.00213 m, springs.
    pub fn thesis_distal() -> Self {
        Self::new(
            T::lit(THESIS_DISTAL_LENGTH_M),
            T::lit(THESIS_TENDON_RADIUS_M),
            true,
        )
        .unwrap_or_else(|_| unreachable!("constants are valid"))
    }

    /// Relaxed length L0 (m).
    pub fn length(&self) -> T {
        self.length
    }
    /// Tendon radius r (m).
    pub fn tendon_radius(&self) -> T {
        self.tendon_radius
    }
    /// Tendon angles (rad).
    pub fn tendon_angles(&self) -> [T; 3] {
        self.tendon_angles
    }
    /// Whether the section has springs (and so compresses).
    pub fn has_springs(&self) -> bool {
        self.springs
    }

    /// Cosines and sines of the tendon angles.
    #[inline]
    pub(crate) fn tendon_directions(&self) -> ([T; 3], [T; 3]) {
        (self.cos_b, self.sin_b)
    }

    /// The inverse layout map: rows give (s - L0, phi cos theta, phi sin theta) from the
    /// observed length changes (the linear form of eqs. 5.2-5.4 for any tendon angles).
    #[inline]
    pub fn inverse_layout(&self) -> &[[T; 3]; 3] {
        &self.inverse
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_geometry() {
        assert_eq!(
            Section::new(0.0f64, 0.002, true),
            Err(Error::NotPositive(Quantity::Length))
        );
        assert_eq!(
            Section::new(0.3f64, f64::NAN, true),
            Err(Error::NonFinite(Quantity::TendonRadius))
        );
        assert_eq!(
            Section::with_tendon_angles(0.3f64, 0.002, [0.0, 0.0, 2.0], true),
            Err(Error::DegenerateTendonLayout)
        );
        assert_eq!(
            Section::with_tendon_angles(0.3f64, 0.002, [0.0, f64::INFINITY, 2.0], true),
            Err(Error::NonFinite(Quantity::TendonAngle))
        );
    }

    #[test]
    fn inverse_is_inverse() {
        let s = Section::with_tendon_angles(0.3f64, 0.002, [0.1, 2.0, 4.5], true).unwrap();
        let (c, sn) = s.tendon_directions();
        let r = s.tendon_radius();
        for i in 0..3 {
            for j in 0..3 {
                let mut acc = 0.0;
                for k in 0..3 {
                    let m_kj = [1.0, -r * c[k], -r * sn[k]][j];
                    acc += s.inverse_layout()[i][k] * m_kj;
                }
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((acc - want).abs() < 1e-12, "{i}{j}: {acc}");
            }
        }
    }
}
