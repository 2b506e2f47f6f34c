//! The tip-only path of [`crate::Robot::tip`] (and of `cable-batch`): a section's count
//! model folded into the coefficients of its arc, and the factors of eq. 5.45 from
//! w = phi^2 by a polynomial.
//!
//! Everything between the counts and the bending vector is linear in the 27 monomials
//! of eq. 5.38: observed = modeled + c (eqs. 5.23-5.25), the inverse layout map
//! (eqs. 5.2-5.6) giving the extension and the bending vector u = phi (cos theta,
//! sin theta), and the inter-section rotation of eq. 5.46 folded into the plane angle
//! (R_z(a) T(theta) = T(theta + a) R_z(a), so section j's u is rotated by j a).
//! [`FoldedArc`] holds the result: three polynomials per section, s = L0 + e and the
//! two components of the rotated u, in place of four model outputs and the maps after
//! them.

use crate::model::{CountModel, POLY27_TERMS};
use crate::section::Section;
use crate::Real;
use core::ops::{Add, Mul, Sub};

/// The largest bending angle per section (rad) [`arc_factors`] covers: one full turn.
pub const ARC_FACTORS_PHI_MAX: f64 = 2.0 * core::f64::consts::PI;

/// w = phi^2 up to which [`arc_factors`] holds.
pub const ARC_FACTORS_W_MAX: f64 = ARC_FACTORS_PHI_MAX * ARC_FACTORS_PHI_MAX;

/// Minimax coefficients of (sin(r) / r - 1) / r^2 as a polynomial in r^2 on
/// [-pi/4, pi/4], highest power first (Cephes `sin.c`).
#[allow(clippy::excessive_precision)]
pub const ARC_SIN_COEFFICIENTS: [f64; 6] = [
    1.589_623_015_765_465_680_60e-10,
    -2.505_074_776_285_780_728_66e-8,
    2.755_731_362_138_572_452_13e-6,
    -1.984_126_982_958_953_859_96e-4,
    8.333_333_333_322_118_588_78e-3,
    -1.666_666_666_666_663_072_95e-1,
];

/// Minimax coefficients of (cos(r) - 1 + r^2 / 2) / r^4 in r^2 on [-pi/4, pi/4],
/// highest power first (Cephes `sin.c`).
#[allow(clippy::excessive_precision)]
pub const ARC_COS_COEFFICIENTS: [f64; 6] = [
    -1.135_853_652_138_768_173_00e-11,
    2.087_570_084_197_473_167_78e-9,
    -2.755_731_417_929_673_881_12e-7,
    2.480_158_728_885_170_453_48e-5,
    -1.388_888_888_887_305_641_16e-3,
    4.166_666_666_666_659_292_18e-2,
];

/// The arithmetic [`arc_factors`] runs on: a float ([`Real`], multiply-add unfused) or
/// a SIMD lane of floats (`cable-batch`'s lane types, multiply-add fused where the CPU
/// has FMA), so one implementation serves the scalar tip path and the batch kernel.
pub trait ArcLane: Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> {
    /// `x` in every lane of a value of this type (`self` only vouches for the lane
    /// type, e.g. carries a SIMD type's proof of its CPU feature; its value is unused).
    fn lit_like(self, x: f64) -> Self;
    /// `self * b + c`, fused where the type is for FMA hardware.
    fn mul_add(self, b: Self, c: Self) -> Self;
}

impl<T: Real> ArcLane for T {
    #[inline(always)]
    fn lit_like(self, x: f64) -> Self {
        T::lit(x)
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        self * b + c
    }
}

/// The factors of eq. 5.45 from w = phi^2, phi in [0, [`ARC_FACTORS_PHI_MAX`]]:
/// (P, V, cos phi) with P = sin(phi) / phi and V = (1 - cos phi) / phi^2.
///
/// sin(r) / r and cos(r) at r = phi / 8 (in [0, pi/4]) come from the Cephes polynomials
/// in r^2 = w / 64 (Estrin's scheme: a short dependency chain); two double-angle steps
/// (sinc(2r) = sinc(r) cos(r), cos(2r) = 1 - 2 r^2 sinc(r)^2) give h = phi / 2, then
/// P = sinc(h) cos(h), V = sinc(h)^2 / 2 and cos phi = 1 - V w. No square root, division
/// or libm call, and the straight section (w = 0) gives P = 1, V = 1/2 exactly. In f64
/// within 5e-16 (P, V) and 2e-15 (cos phi) of libm over the whole range (tested below;
/// `cable-batch` tests the same bound with fused multiply-adds on its SIMD lanes).
#[inline(always)]
pub fn arc_factors<T: ArcLane>(w: T) -> (T, T, T) {
    // no closures here: a closure is a function of its own, which would not inherit the
    // target features of a SIMD caller and would turn every lane operation into a call
    let z = w * w.lit_like(1.0 / 64.0);
    let (z2, z4) = (z * z, z * z * (z * z));
    let ps = estrin5(w, &ARC_SIN_COEFFICIENTS, z, z2, z4);
    let pc = estrin5(w, &ARC_COS_COEFFICIENTS, z, z2, z4);
    let one = w.lit_like(1.0);
    // sinc and cos of r = phi / 8, then of 2r (r^2 = z) and of 4r = h ((2r)^2 = 4z)
    let s1 = z.mul_add(ps, one);
    let c1 = z2.mul_add(pc, w.lit_like(-0.5).mul_add(z, one));
    let s2 = s1 * c1;
    let c2 = (w.lit_like(-2.0) * z * s1).mul_add(s1, one);
    let sh = s2 * c2;
    let ch = (w.lit_like(-8.0) * z * s2).mul_add(s2, one);
    let v = w.lit_like(0.5) * sh * sh;
    (sh * ch, v, (w.lit_like(0.0) - v).mul_add(w, one))
}

/// The degree-5 polynomial with coefficients `c` (highest power first) at z, by
/// Estrin's scheme with z^2 and z^4 given.
#[inline(always)]
fn estrin5<T: ArcLane>(w: T, c: &[f64; 6], z: T, z2: T, z4: T) -> T {
    let l0 = w.lit_like(c[0]).mul_add(z, w.lit_like(c[1]));
    let l2 = w.lit_like(c[2]).mul_add(z, w.lit_like(c[3]));
    let l4 = w.lit_like(c[4]).mul_add(z, w.lit_like(c[5]));
    l0.mul_add(z4, l2.mul_add(z2, l4))
}

/// One section's arc as three polynomials in its counts (eq. 5.38 folded through
/// eqs. 5.23-5.25, 5.2-5.6 and the offset of eq. 5.46): the arc length s = L0 + e and
/// the bending vector u = phi (cos theta', sin theta') with theta' the plane angle
/// plus the section's accumulated inter-section offset.
///
/// Monomial k = 9 p1 + 3 p2 + p3 is s1^p1 s2^p2 s3^p3 (Appendix C order, as
/// [`crate::Poly27`]); a planar model (eqs. 5.11, 5.13) folds into the constant and the
/// three linear terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FoldedArc<T: Real> {
    /// Coefficients of s (m) by monomial.
    pub s: [T; POLY27_TERMS],
    /// Coefficients of the rotated (u_x, u_y) (rad) by monomial.
    pub u: [[T; 2]; POLY27_TERMS],
    /// Only the constant and the linear monomials (k = 0, 1, 3, 9) are non-zero.
    pub linear: bool,
}

impl<T: Real> FoldedArc<T> {
    /// Folds a section's model, rotating u by the angle whose cosine and sine are
    /// `(cos_offset, sin_offset)`. `None` for a model family that is not a polynomial of
    /// eq. 5.38's monomials (the basis families of [`crate::family`]).
    pub fn new(section: &Section<T>, model: &CountModel<T>, cos_offset: T, sin_offset: T) -> Option<Self> {
        // raw[k] = [c, l1, l2, l3] of monomial k
        let mut raw = [[T::zero(); 4]; POLY27_TERMS];
        match model {
            CountModel::Poly27(m) => raw = m.coefficients,
            CountModel::Planar(m) => {
                // c = n (s1 + s2 + s3), l_i = m s_i (eqs. 5.11, 5.13)
                for (ch, k) in [9usize, 3, 1].into_iter().enumerate() {
                    raw[k][0] = m.n;
                    raw[k][1 + ch] = m.m;
                }
            }
            #[cfg(feature = "families")]
            CountModel::Basis(_) => return None,
        }
        let inv = section.inverse_layout();
        let mut out = Self {
            s: [T::zero(); POLY27_TERMS],
            u: [[T::zero(); 2]; POLY27_TERMS],
            linear: true,
        };
        for (k, r) in raw.iter().enumerate() {
            let o = [r[1] + r[0], r[2] + r[0], r[3] + r[0]];
            out.s[k] = inv[0][0] * o[0] + inv[0][1] * o[1] + inv[0][2] * o[2];
            // on differences, so a monomial that changes the three lengths equally adds
            // exactly nothing to u
            let (d2, d3) = (r[2] - r[1], r[3] - r[1]);
            let ux = inv[1][1] * d2 + inv[1][2] * d3;
            let uy = inv[2][1] * d2 + inv[2][2] * d3;
            out.u[k] = [
                ux * cos_offset - uy * sin_offset,
                uy * cos_offset + ux * sin_offset,
            ];
            if !matches!(k, 0 | 1 | 3 | 9) && (out.s[k] != T::zero() || out.u[k] != [T::zero(); 2]) {
                out.linear = false;
            }
        }
        out.s[0] += section.length();
        Some(out)
    }

    /// (s, u) at counts `c`. Non-finite counts give a non-finite result (every count is
    /// multiplied by a coefficient), which the caller checks.
    #[inline]
    pub fn evaluate(&self, c: [T; 3]) -> (T, [T; 2]) {
        if self.linear {
            let (s, u) = (&self.s, &self.u);
            let lin = |k: [T; 4]| k[0] + k[1] * c[2] + k[2] * c[1] + k[3] * c[0];
            return (
                lin([s[0], s[1], s[3], s[9]]),
                [
                    lin([u[0][0], u[1][0], u[3][0], u[9][0]]),
                    lin([u[0][1], u[1][1], u[3][1], u[9][1]]),
                ],
            );
        }
        // nested Horner over the tensor-product quadratic: q0 + q1 x + q2 x^2 with x^2
        // precomputed, two independent products per step
        let quad = |q: [(T, [T; 2]); 3], x: T, x2: T| {
            (
                q[2].0 * x2 + (q[1].0 * x + q[0].0),
                [
                    q[2].1[0] * x2 + (q[1].1[0] * x + q[0].1[0]),
                    q[2].1[1] * x2 + (q[1].1[1] * x + q[0].1[1]),
                ],
            )
        };
        let sq = [c[0] * c[0], c[1] * c[1], c[2] * c[2]];
        let at = |k: usize| (self.s[k], self.u[k]);
        let zero = (T::zero(), [T::zero(); 2]);
        let mut mid = [zero; 3];
        for (i, m) in mid.iter_mut().enumerate() {
            let mut q = [zero; 3];
            for (j, qj) in q.iter_mut().enumerate() {
                let o = 9 * i + 3 * j;
                *qj = quad([at(o), at(o + 1), at(o + 2)], c[2], sq[2]);
            }
            *m = quad(q, c[1], sq[1]);
        }
        quad(mid, c[0], sq[0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{CountDomain, PlanarModel, Poly27};
    use crate::real::math;
    use crate::section::Section;

    /// The stated bound of [`arc_factors`] against libm on 200 001 angles over
    /// [0, 2 pi] (f64), and the exact straight values.
    #[test]
    fn arc_factors_within_the_stated_bound_of_libm() {
        assert_eq!(arc_factors(0.0f64), (1.0, 0.5, 1.0));
        assert_eq!(arc_factors(0.0f32), (1.0, 0.5, 1.0));
        let (mut dp, mut dv, mut dc) = (0.0f64, 0.0f64, 0.0f64);
        let n = 200_000;
        for i in 1..=n {
            let phi = ARC_FACTORS_PHI_MAX * i as f64 / n as f64;
            let (p, v, c) = arc_factors(phi * phi);
            let cos = math::cos(phi);
            dp = dp.max((p - math::sin(phi) / phi).abs());
            // (1 - cos) / phi^2 in the half-angle form, accurate at small phi too
            let half = math::sin(phi / 2.0) / (phi / 2.0);
            dv = dv.max((v - half * half / 2.0).abs());
            dc = dc.max((c - cos).abs());
        }
        assert!(dp <= 5e-16, "{dp:e}");
        assert!(dv <= 5e-16, "{dv:e}");
        assert!(dc <= 2e-15, "{dc:e}");
    }

    fn planar_section() -> (Section<f64>, CountModel<f64>) {
        (
            Section::thesis_distal(),
            CountModel::Planar(PlanarModel::thesis_distal()),
        )
    }

    /// The shape the unfolded path gives: the count model, then eqs. 5.41-5.43.
    fn unfolded_arc(section: &Section<f64>, model: &CountModel<f64>, c: [f64; 3]) -> crate::Arc<f64> {
        let a = model.evaluate(c).unwrap();
        section.arc_from_modeled(a.modeled, a.compression).unwrap()
    }

    /// The folded polynomials against the unfolded maps: model, observed lengths,
    /// inverse layout, then the rotation by the offset.
    #[test]
    fn folded_arc_equals_the_maps_it_replaces() {
        let mut coefficients = [[0.0; 4]; POLY27_TERMS];
        for (k, row) in coefficients.iter_mut().enumerate() {
            for (o, v) in row.iter_mut().enumerate() {
                // about 1e-4 m per term at counts of a few hundred
                let degree = k / 9 + k / 3 % 3 + k % 3;
                let scale = 1e-4 * (0..degree).fold(1.0, |a, _| a * 3e-3);
                *v = scale * (((7 * k + 3 * o) % 11) as f64 - 5.0);
            }
        }
        let poly = (
            Section::thesis_middle(),
            CountModel::Poly27(Poly27 {
                coefficients,
                domain: CountDomain::unbounded(),
            }),
        );
        let a = 0.7f64;
        for ((section, model), linear) in [(poly, false), (planar_section(), true)] {
            let f = FoldedArc::new(&section, &model, math::cos(a), math::sin(a)).unwrap();
            assert_eq!(f.linear, linear);
            for c in [[0.0, 0.0, 0.0], [120.0, -30.0, 55.0], [-400.0, 250.0, 0.0]] {
                let arc = unfolded_arc(&section, &model, c);
                let (s, u) = f.evaluate(c);
                let phi = arc.curvature() * arc.arc_length();
                let theta = arc.plane_angle() + a;
                assert!((s - arc.arc_length()).abs() < 1e-15, "{s} {c:?}");
                assert!((u[0] - phi * math::cos(theta)).abs() < 1e-14, "{u:?} {c:?}");
                assert!((u[1] - phi * math::sin(theta)).abs() < 1e-14, "{u:?} {c:?}");
            }
        }
        // equal counts on a planar model: straight up to the rounding of the folded
        // sum (the section's own path, on length differences, is exactly straight)
        let (section, model) = planar_section();
        let f = FoldedArc::new(&section, &model, 1.0, 0.0).unwrap();
        assert_eq!(f.evaluate([0.0; 3]).1, [0.0, 0.0]);
        let u = f.evaluate([40.0, 40.0, 40.0]).1;
        assert!(u[0].abs() < 1e-15 && u[1].abs() < 1e-15, "{u:?}");
        // a non-finite count never comes out finite
        for bad in [f64::NAN, f64::INFINITY] {
            let (s, u) = f.evaluate([0.0, bad, 0.0]);
            assert!(!(s.is_finite() && u[0].is_finite() && u[1].is_finite()));
        }
    }
}
