//! Encoder-count models: from three encoder counts to compression and modeled tendon
//! length changes.
//!
//! Encoder counts are positive numbers of pulses while a tendon shortens, and length
//! changes are negative then, so the planar slopes m and n are negative. Both models
//! produce length *changes*, and the shape follows from them with the two-argument
//! arctangent, so the plane angle comes out right (feeding raw counts to eq. 5.16 gives
//! theta + pi).

use crate::actuation::Actuation;
use crate::error::{finite, Error, Quantity};
use crate::Real;

/// The largest magnitude of an encoder count (a signed tendon position, in counts) that
/// the toolkit accepts anywhere: data files, forward kinematics input, saved sessions.
///
/// The D.9 firmware's counters are 16-bit (they wrap at ±32768) and the host unwraps
/// them into signed positions, so nothing in the firmware bounds a position; the tendons
/// do. The thesis calibrations span 0 to under 100 counts per tendon (`count_range` of
/// `data/calibration/thesis_robot.json`: 0-66 distal, 0-57 middle), so 10^6 counts is
/// more than ten thousand full travels of a tendon: a value beyond it is a corrupt
/// file or a unit mistake, never a measurement. It is also small enough that the squares
/// and products the count models form (eq. 5.38) stay exact in f64 (10^12 < 2^53).
pub const MAX_ABS_COUNT: i64 = 1_000_000;

/// Number of coefficients of the tensor-product quadratic (eq. 5.38, listing D.6).
pub const POLY27_TERMS: usize = 27;

/// The exponents (p1, p2, p3) of sigma1, sigma2, sigma3 in term k (0-based) of the
/// 27-term model: k = 9 p1 + 3 p2 + p3, so sigma3 varies fastest, as in listing D.6 and
/// Appendix C.
pub const fn poly27_exponents(k: usize) -> [u8; 3] {
    [(k / 9) as u8, ((k / 3) % 3) as u8, (k % 3) as u8]
}

/// The 27 monomials sigma1^p1 sigma2^p2 sigma3^p3 of `counts`, evaluated as the outer
/// product of the three quadratics (1, sigma_i, sigma_i²) of eq. 5.38.
#[inline]
pub fn poly27_monomials<T: Real>(counts: [T; 3]) -> [T; POLY27_TERMS] {
    let q = |x: T| [T::one(), x, x * x];
    let (a, b, c) = (q(counts[0]), q(counts[1]), q(counts[2]));
    let mut out = [T::zero(); POLY27_TERMS];
    for p1 in 0..3 {
        for p2 in 0..3 {
            let w = a[p1] * b[p2];
            for p3 in 0..3 {
                out[9 * p1 + 3 * p2 + p3] = w * c[p3];
            }
        }
    }
    out
}

/// The planar linear model of eqs. 5.11 and 5.13: modeled length change l_i = m sigma_i
/// and compression c = n (sigma_1 + sigma_2 + sigma_3) (the sums of eq. 5.14).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarModel<T: Real> {
    /// Length slope m (m per count), negative for the thesis hardware.
    pub m: T,
    /// Compression slope n (m per count), negative for the thesis hardware.
    pub n: T,
}

impl<T: Real> PlanarModel<T> {
    /// Compression and modeled length changes for three counts (eqs. 5.11, 5.13, 5.14).
    #[inline]
    pub fn evaluate(&self, counts: [T; 3]) -> Actuation<T> {
        Actuation {
            compression: self.n * (counts[0] + counts[1] + counts[2]),
            modeled: [self.m * counts[0], self.m * counts[1], self.m * counts[2]],
        }
    }

    /// The distal constants printed in Section 5.1.1: m3 = -3.648e-5 m, n3 = -4.12e-4 m
    /// (the means of the bend-left and bend-right fits).
    pub fn thesis_distal() -> Self {
        Self {
            m: T::lit(-3.648e-5),
            n: T::lit(-4.12e-4),
        }
    }

    /// The middle constants printed in Section 5.1.1: m2 = -1.329e-5 m, n2 = -2.36e-4 m
    /// (the bend-right fit).
    pub fn thesis_middle() -> Self {
        Self {
            m: T::lit(-1.329e-5),
            n: T::lit(-2.36e-4),
        }
    }
}

/// The 27-coefficient tensor-product quadratic of eq. 5.38 (as fitted in listing D.6),
/// with four outputs per section: compression c and modeled length changes l1, l2, l3.
///
/// `coefficients[k][j]` multiplies the monomial of [`poly27_exponents`]`(k)` for output
/// j in (c, l1, l2, l3), for raw counts: the layout of Appendix C.
///
/// ```
/// use cable_core::{CountDomain, CountModel, PlanarModel, Poly27, POLY27_TERMS};
/// // Monomial k is s1^(k / 9) s2^(k / 3 % 3) s3^(k % 3): the linear monomials of s1, s2,
/// // s3 are k = 9, 3, 1. This 27-term model holds the thesis' planar distal constants
/// // (eqs. 5.11, 5.13: l_i = m s_i, c = n (s1 + s2 + s3)).
/// let planar = PlanarModel::<f64>::thesis_distal();
/// let mut coefficients = [[0.0; 4]; POLY27_TERMS];
/// for (channel, k) in [9, 3, 1].into_iter().enumerate() {
///     coefficients[k][0] = planar.n;
///     coefficients[k][1 + channel] = planar.m;
/// }
/// let poly = CountModel::Poly27(Poly27 { coefficients, domain: CountDomain::unbounded() });
/// let a = poly.evaluate([200.0, 0.0, 50.0])?;
/// // m = -3.648e-5 m and n = -4.12e-4 m per count (Section 5.1.1)
/// assert!((a.modeled[0] - 200.0 * -3.648e-5).abs() < 1e-18);
/// assert_eq!(a.modeled[1], 0.0);
/// assert!((a.compression - 250.0 * -4.12e-4).abs() < 1e-15);
/// let b = CountModel::Planar(planar).evaluate([200.0, 0.0, 50.0])?;
/// assert!((a.compression - b.compression).abs() < 1e-16);
/// # Ok::<(), cable_core::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Poly27<T: Real> {
    /// Coefficients, Appendix C order: rows a(1)..a(27), columns \[c, l1, l2, l3\] (m).
    pub coefficients: [[T; 4]; POLY27_TERMS],
    /// What the model was fitted on.
    pub domain: CountDomain<T>,
}

impl<T: Real> Poly27<T> {
    /// Compression and modeled length changes for three counts (eqs. 5.33-5.36 with the
    /// form of eq. 5.38).
    #[inline]
    pub fn evaluate(&self, counts: [T; 3]) -> Actuation<T> {
        let m = poly27_monomials(counts);
        let mut y = [T::zero(); 4];
        for (mk, row) in m.iter().zip(self.coefficients.iter()) {
            for j in 0..4 {
                y[j] += *mk * row[j];
            }
        }
        Actuation {
            compression: y[0],
            modeled: [y[1], y[2], y[3]],
        }
    }
}

/// The counts a model was fitted on: the per-channel range, and which activity patterns
/// (which channels non-zero at once) occurred. The thesis' middle-section data never has
/// all three counts non-zero, so a model fitted on it cannot be trusted there even inside
/// the per-channel ranges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CountDomain<T: Real> {
    /// \[min, max\] of each channel in the training data.
    pub range: [[T; 2]; 3],
    /// Bit p set when some training row had activity pattern p, where bit i of p says
    /// channel i was non-zero.
    pub patterns: u8,
}

impl<T: Real> CountDomain<T> {
    /// A domain that accepts everything: no information about the fit.
    pub fn unbounded() -> Self {
        let inf = T::one() / T::zero();
        Self {
            range: [[-inf, inf]; 3],
            patterns: 0xff,
        }
    }

    /// The activity pattern of `counts`: bit i set when channel i is non-zero.
    #[inline]
    pub fn pattern(counts: [T; 3]) -> u8 {
        (counts[0] != T::zero()) as u8
            | ((counts[1] != T::zero()) as u8) << 1
            | ((counts[2] != T::zero()) as u8) << 2
    }

    /// Where `counts` lie relative to the training data.
    pub fn classify(&self, counts: [T; 3]) -> Coverage {
        for i in 0..3 {
            if !(counts[i] >= self.range[i][0] && counts[i] <= self.range[i][1]) {
                return Coverage::OutsideRange { channel: i as u8 };
            }
        }
        if self.patterns & (1 << Self::pattern(counts)) == 0 {
            return Coverage::UnseenPattern;
        }
        Coverage::Covered
    }
}

/// Whether counts lie where a model was fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coverage {
    /// Inside the per-channel ranges, with an activity pattern seen in training.
    Covered,
    /// Channel `channel` (0-based) is outside its training range: extrapolation.
    OutsideRange {
        /// 0-based channel index.
        channel: u8,
    },
    /// Inside the ranges, but this combination of active channels never occurred in
    /// training (e.g. all three tendons pulled at once for the thesis' middle section).
    UnseenPattern,
    /// Inside the ranges, on a seen pattern, but farther from the training rows than
    /// any of them: a leverage above every training row's, or (kernel models) farther
    /// from every centre than any training row. Only models that know their training
    /// design report it ([`crate::family::Assessment::extrapolates`]).
    BeyondData,
}

/// A section's count model: the families a calibration file can hold.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum CountModel<T: Real> {
    /// The planar linear model (eqs. 5.11, 5.13).
    Planar(PlanarModel<T>),
    /// The 27-coefficient quadratic (eq. 5.38).
    Poly27(Poly27<T>),
    /// A model linear in its parameters with predictive uncertainty: polynomial bases,
    /// ridge, polar outputs, the kernel model ([`crate::family`]). With the `families`
    /// feature (default).
    #[cfg(feature = "families")]
    Basis(crate::family::BasisModel<T>),
}

impl<T: Real> CountModel<T> {
    /// Compression and modeled length changes from counts. Counts must be finite.
    #[inline]
    pub fn evaluate(&self, counts: [T; 3]) -> Result<Actuation<T>, Error> {
        for c in counts {
            finite(c, Quantity::Count)?;
        }
        Ok(match self {
            CountModel::Planar(m) => m.evaluate(counts),
            CountModel::Poly27(m) => m.evaluate(counts),
            #[cfg(feature = "families")]
            CountModel::Basis(m) => m.evaluate(counts),
        })
    }

    /// Where `counts` lie relative to the data the model was fitted on. The planar model
    /// carries no domain and reports every finite input as covered.
    pub fn coverage(&self, counts: [T; 3]) -> Coverage {
        match self {
            CountModel::Planar(_) => Coverage::Covered,
            CountModel::Poly27(m) => m.domain.classify(counts),
            #[cfg(feature = "families")]
            CountModel::Basis(m) => {
                let a = m.assess(counts);
                match a.coverage {
                    Coverage::Covered if a.extrapolates() => Coverage::BeyondData,
                    c => c,
                }
            }
        }
    }

    /// The training domain, when the model has one.
    pub fn domain(&self) -> Option<&CountDomain<T>> {
        match self {
            CountModel::Planar(_) => None,
            CountModel::Poly27(m) => Some(&m.domain),
            #[cfg(feature = "families")]
            CountModel::Basis(m) => Some(&m.domain),
        }
    }

    /// Observed length changes with their covariance; `None` for the families without
    /// uncertainty (planar, Poly27). Counts must be finite.
    pub fn predict(&self, counts: [T; 3]) -> Result<Option<crate::family::ObservedPrediction<T>>, Error> {
        for c in counts {
            finite(c, Quantity::Count)?;
        }
        Ok(match self {
            #[cfg(feature = "families")]
            CountModel::Basis(m) => Some(m.predict(counts)),
            _ => None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exponent_order_matches_listing_d6() {
        // a(2) multiplies enc3, a(4) enc2, a(10) enc1, a(14) enc1 enc2 enc3 (1-based).
        assert_eq!(poly27_exponents(1), [0, 0, 1]);
        assert_eq!(poly27_exponents(3), [0, 1, 0]);
        assert_eq!(poly27_exponents(9), [1, 0, 0]);
        assert_eq!(poly27_exponents(13), [1, 1, 1]);
        assert_eq!(poly27_exponents(26), [2, 2, 2]);
        let m = poly27_monomials([2.0f64, 3.0, 5.0]);
        for (k, v) in m.iter().enumerate() {
            let [p1, p2, p3] = poly27_exponents(k);
            assert_eq!(
                *v,
                2f64.powi(p1 as i32) * 3f64.powi(p2 as i32) * 5f64.powi(p3 as i32)
            );
        }
    }

    #[test]
    fn coverage_classes() {
        let d = CountDomain {
            range: [[0.0f64, 50.0], [0.0, 60.0], [0.0, 70.0]],
            patterns: 0b0111_1111,
        };
        assert_eq!(d.classify([1.0, 2.0, 3.0]), Coverage::UnseenPattern);
        assert_eq!(d.classify([1.0, 0.0, 3.0]), Coverage::Covered);
        assert_eq!(
            d.classify([1.0, 61.0, 0.0]),
            Coverage::OutsideRange { channel: 1 }
        );
        assert_eq!(
            d.classify([f64::NAN, 1.0, 0.0]),
            Coverage::OutsideRange { channel: 0 }
        );
    }

    #[test]
    fn planar_signs() {
        let m = PlanarModel::<f64>::thesis_distal();
        let a = m.evaluate([100.0, 0.0, 0.0]);
        assert!(a.modeled[0] < 0.0 && a.compression < 0.0);
        assert_eq!(a.modeled[1], 0.0);
    }
}
