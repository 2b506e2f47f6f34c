//! The actuation mapping: tendon length changes from a shape (eqs. 5.20-5.22) and the
//! split of observed changes into compression and modeled changes (eqs. 5.23-5.25).

use crate::error::{finite, Error, Quantity};
use crate::section::Section;
use crate::shape::Arc;
use crate::Real;

/// Observed length changes split into a common compression and the modeled changes that
/// bend the section (eqs. 5.23-5.25).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation<T: Real> {
    /// Compression c (m): the largest of the observed changes, <= 0 for a physical
    /// pull; 0 for a section without springs.
    pub compression: T,
    /// Modeled length changes l_i = observed_i - c (m).
    pub modeled: [T; 3],
}

impl<T: Real> Section<T> {
    /// Observed tendon length changes of a shape (eqs. 5.20-5.22):
    /// `l_i = phi (lambda - r cos(theta - b_i)) - L0 = s - L0 - r phi cos(theta - b_i)`,
    /// written in arc length so it holds at the straight pose.
    pub fn observed_lengths(&self, arc: &Arc<T>) -> [T; 3] {
        let [ux, uy] = arc.bending_vector();
        let (c, s) = self.tendon_directions();
        let r = self.tendon_radius();
        let e = arc.arc_length() - self.length();
        [
            e - r * (ux * c[0] + uy * s[0]),
            e - r * (ux * c[1] + uy * s[1]),
            e - r * (ux * c[2] + uy * s[2]),
        ]
    }

    /// Splits observed length changes into compression and modeled changes
    /// (eqs. 5.23-5.25): c = max(l1, l2, l3) and modeled = observed - c, so the least
    /// shortened tendon has modeled change 0. A section without springs does not
    /// compress: c = 0 and modeled = observed.
    ///
    /// Measured data can give c slightly > 0 (a tendon longer than relaxed); that is
    /// passed through, not rejected.
    pub fn split_compression(&self, observed: [T; 3]) -> Result<Actuation<T>, Error> {
        for l in observed {
            finite(l, Quantity::LengthChange)?;
        }
        if !self.has_springs() {
            return Ok(Actuation {
                compression: T::zero(),
                modeled: observed,
            });
        }
        let c = observed[0].max(observed[1]).max(observed[2]);
        Ok(Actuation {
            compression: c,
            modeled: [observed[0] - c, observed[1] - c, observed[2] - c],
        })
    }

    /// Compression and modeled length changes of a shape: eqs. 5.20-5.25 in one step.
    pub fn actuation(&self, arc: &Arc<T>) -> Actuation<T> {
        let obs = self.observed_lengths(arc);
        // `observed_lengths` of a valid arc is finite.
        self.split_compression(obs).unwrap_or(Actuation {
            compression: T::zero(),
            modeled: obs,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Eq. 5.20-5.22 as printed, in lambda and phi, against the arc-length form.
    #[test]
    fn matches_printed_formulas() {
        let sec = Section::<f64>::thesis_middle();
        let arc = Arc::from_radius(0.6, 0.7, 2.5).unwrap();
        let l = sec.observed_lengths(&arc);
        let (lam, phi, th, r, l0) = (0.6, 0.7, 2.5f64, 0.00213, 0.45);
        let pi = core::f64::consts::PI;
        let want = [
            phi * (lam - r * th.cos()) - l0,
            phi * (lam - r * (2.0 * pi / 3.0 - th).cos()) - l0,
            phi * (lam - r * (4.0 * pi / 3.0 - th).cos()) - l0,
        ];
        for i in 0..3 {
            assert!((l[i] - want[i]).abs() < 1e-15, "{i}");
        }
        let a = sec.split_compression(l).unwrap();
        let c = want[0].max(want[1]).max(want[2]);
        assert!((a.compression - c).abs() < 1e-15);
        assert!(a.modeled.contains(&0.0));
        assert!(a.modeled.iter().all(|&m| m <= 0.0));
    }

    #[test]
    fn base_does_not_compress() {
        let sec = Section::<f64>::thesis_base();
        let a = sec.split_compression([-0.01, -0.02, 0.0]).unwrap();
        assert_eq!(a.compression, 0.0);
        assert_eq!(a.modeled, [-0.01, -0.02, 0.0]);
        assert_eq!(
            sec.split_compression([f64::NAN, 0.0, 0.0]),
            Err(Error::NonFinite(Quantity::LengthChange))
        );
    }
}
