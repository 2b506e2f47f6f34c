//! The coverage envelope of a 27-term model: the counts whose leverage with respect
//! to the training design is bounded (module docs of [`super`], item 3).

use crate::dense::{givens_add_row, jacobi_svd};
use crate::fit::FitError;
use crate::model::{poly27_monomials, CountDomain, POLY27_TERMS};
use crate::real::math;
use crate::Real;

const N27: usize = POLY27_TERMS;
/// Training rows an envelope keeps as seeds: all of them up to this many, else a
/// farthest-point sample.
pub const ENVELOPE_SEEDS: usize = 256;

/// The region of count space where a 27-term model is supported by its training data:
/// leverage h(sigma) <= `max_leverage` (module docs, item 3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoverageEnvelope<T: Real> {
    /// (X^T X)^+ for the monomials of the scaled counts, with unexcited directions
    /// weighted as if their singular value were 1e-6 of the largest.
    gram_pinv: [[T; N27]; N27],
    scale: [T; 3],
    pub(super) max_leverage: T,
    /// The training row of smallest leverage on each face (index = face pattern).
    anchors: [[T; 3]; 8],
    has_anchor: u8,
    /// Up to [`ENVELOPE_SEEDS`] training rows inside the envelope, spread out.
    seeds: [[T; 3]; ENVELOPE_SEEDS],
    seed_count: usize,
}

impl<T: Real> CoverageEnvelope<T> {
    /// The envelope of the training counts `counts` (the rows a [`crate::Poly27Fit`]
    /// was fitted on) with leverage bound `max_leverage` (1 is the natural choice: every
    /// training row has h <= 1).
    pub fn from_training_counts(counts: &[[T; 3]], max_leverage: T) -> Result<Self, FitError> {
        if counts.is_empty() {
            return Err(FitError::NoRows);
        }
        let mut scale = [T::zero(); 3];
        for (row, c) in counts.iter().enumerate() {
            for ch in 0..3 {
                if !c[ch].is_finite() {
                    return Err(FitError::NonFiniteCount { row, channel: ch });
                }
                scale[ch] = scale[ch].max(c[ch].abs());
            }
        }
        for s in scale.iter_mut() {
            if *s == T::zero() {
                *s = T::one();
            }
        }
        // Givens QR of the scaled design, as in the fit, then the SVD of R.
        let mut r = [[T::zero(); N27]; N27];
        for c in counts {
            let mut x = poly27_monomials([c[0] / scale[0], c[1] / scale[1], c[2] / scale[2]]);
            givens_add_row(&mut r, &mut x);
        }
        let mut norm = [T::zero(); N27];
        let mut cols = [[T::zero(); N27]; N27];
        for j in 0..N27 {
            norm[j] = math::sqrt((0..N27).fold(T::zero(), |acc, i| acc + r[i][j] * r[i][j]));
            if norm[j] > T::zero() {
                for i in 0..N27 {
                    cols[j][i] = r[i][j] / norm[j];
                }
            }
        }
        let svd = jacobi_svd(cols);
        let smax = svd.sigma.iter().fold(T::zero(), |m, &s| m.max(s));
        let floor = smax * T::lit(1e-6);
        let big = T::one() / (floor * floor).max(T::EPSILON);
        let mut g = [[T::zero(); N27]; N27];
        for j in 0..N27 {
            let v = &svd.v[j];
            let s = svd.sigma[j].max(floor);
            let w = T::one() / (s * s);
            for k in 0..N27 {
                for l in 0..N27 {
                    g[k][l] += w * v[k] * v[l];
                }
            }
        }
        // back to unnormalised monomials; never-excited monomials get the floor weight
        for k in 0..N27 {
            for l in 0..N27 {
                g[k][l] = if norm[k] > T::zero() && norm[l] > T::zero() {
                    g[k][l] / (norm[k] * norm[l])
                } else if k == l {
                    big
                } else {
                    T::zero()
                };
            }
        }
        let mut env = Self {
            gram_pinv: g,
            scale,
            max_leverage,
            anchors: [[T::zero(); 3]; 8],
            has_anchor: 0,
            seeds: [[T::zero(); 3]; ENVELOPE_SEEDS],
            seed_count: 0,
        };
        let mut best = [T::one() / T::zero(); 8];
        for c in counts {
            let h = env.leverage(*c);
            if !(h <= max_leverage) {
                continue;
            }
            let p = CountDomain::pattern(*c);
            for f in 0..8u8 {
                if p & !f == 0 && h < best[f as usize] {
                    best[f as usize] = h;
                    env.anchors[f as usize] = *c;
                    env.has_anchor |= 1 << f;
                }
            }
        }
        // farthest-point sample of the rows inside, from the most central one
        if let Some(first) = env
            .anchor(7)
            .or_else(|| (0..8u8).rev().find_map(|f| env.anchor(f)))
        {
            env.seeds[0] = first;
            env.seed_count = 1;
            let dist = |a: &[T; 3], b: &[T; 3]| {
                (0..3).fold(T::zero(), |acc, i| {
                    let d = (a[i] - b[i]) / scale[i];
                    acc + d * d
                })
            };
            while env.seed_count < ENVELOPE_SEEDS {
                let mut best: Option<([T; 3], T)> = None;
                for c in counts {
                    let d = env.seeds[..env.seed_count]
                        .iter()
                        .map(|s| dist(s, c))
                        .fold(T::one() / T::zero(), |m, d| m.min(d));
                    if d > T::zero() && best.is_none_or(|(_, bd)| d > bd) && env.leverage(*c) <= max_leverage
                    {
                        best = Some((*c, d));
                    }
                }
                let Some((c, _)) = best else { break };
                env.seeds[env.seed_count] = c;
                env.seed_count += 1;
            }
        }
        Ok(env)
    }

    /// Spread-out training rows inside the envelope, used as restart seeds.
    pub fn seeds(&self) -> &[[T; 3]] {
        &self.seeds[..self.seed_count]
    }

    /// The bound on the leverage.
    pub fn max_leverage(&self) -> T {
        self.max_leverage
    }

    /// The leverage h of `counts` with respect to the training design.
    pub fn leverage(&self, counts: [T; 3]) -> T {
        let m = poly27_monomials([
            counts[0] / self.scale[0],
            counts[1] / self.scale[1],
            counts[2] / self.scale[2],
        ]);
        let v = self.times(&m);
        (0..N27).fold(T::zero(), |a, k| a + m[k] * v[k])
    }

    /// G m as a sum of scaled rows (G is symmetric): independent lanes, so it
    /// vectorises, unlike 27 dot products.
    #[inline]
    fn times(&self, m: &[T; N27]) -> [T; N27] {
        let mut v = [T::zero(); N27];
        for (row, &ml) in self.gram_pinv.iter().zip(m.iter()) {
            if ml == T::zero() {
                continue;
            }
            for (vk, &g) in v.iter_mut().zip(row.iter()) {
                *vk += g * ml;
            }
        }
        v
    }

    /// The leverage and its gradient with respect to the counts.
    pub fn leverage_with_gradient(&self, counts: [T; 3]) -> (T, [T; 3]) {
        self.leverage_with_gradient_masked(counts, 0b111)
    }

    /// The leverage and its gradient with respect to the channels in `movable` (bit i:
    /// channel i); the other entries of the gradient are 0. A channel at 0 that does not
    /// move contributes no monomial, which makes a section on a face about 9 times
    /// cheaper to evaluate.
    pub(crate) fn leverage_with_gradient_masked(&self, counts: [T; 3], movable: u8) -> (T, [T; 3]) {
        let s: [T; 3] = core::array::from_fn(|i| counts[i] / self.scale[i]);
        let m = poly27_monomials(s);
        // monomials whose value or needed derivative can be non-zero
        let fixed_zero: u8 = (0..3)
            .filter(|&i| s[i] == T::zero() && movable & (1 << i) == 0)
            .fold(0, |a, i| a | 1 << i);
        if fixed_zero != 0 {
            let mut idx = [0usize; N27];
            let mut len = 0;
            let top = |i: usize| if fixed_zero & (1 << i) != 0 { 1 } else { 3 };
            for p1 in 0..top(0) {
                for p2 in 0..top(1) {
                    for p3 in 0..top(2) {
                        idx[len] = 9 * p1 + 3 * p2 + p3;
                        len += 1;
                    }
                }
            }
            let mut v = [T::zero(); N27];
            for &l in &idx[..len] {
                let ml = m[l];
                if ml == T::zero() {
                    continue;
                }
                let row = &self.gram_pinv[l];
                for &k in &idx[..len] {
                    v[k] += row[k] * ml;
                }
            }
            let h = idx[..len].iter().fold(T::zero(), |a, &k| a + m[k] * v[k]);
            return (h, self.gradient(&s, &v, movable));
        }
        let v = self.times(&m);
        let h = (0..N27).fold(T::zero(), |a, k| a + m[k] * v[k]);
        (h, self.gradient(&s, &v, movable))
    }

    /// 2 (d m / d counts)^T v for the channels in `movable`.
    #[inline]
    fn gradient(&self, s: &[T; 3], v: &[T; N27], movable: u8) -> [T; 3] {
        let q = |x: T| [T::one(), x, x * x];
        let dq = |x: T| [T::zero(), T::one(), x + x];
        let (q1, q2, q3) = (q(s[0]), q(s[1]), q(s[2]));
        let (d1, d2, d3) = (dq(s[0]), dq(s[1]), dq(s[2]));
        // 2 (d m / d s)^T v, with m = q1 (x) q2 (x) q3 and k = 9 p1 + 3 p2 + p3
        let mut grad = [T::zero(); 3];
        for p1 in 0..3 {
            for p2 in 0..3 {
                let base = 9 * p1 + 3 * p2;
                let (a, b, c) = (&v[base], &v[base + 1], &v[base + 2]);
                let w3 = q3[0] * *a + q3[1] * *b + q3[2] * *c;
                let dw3 = d3[1] * *b + d3[2] * *c;
                grad[0] += d1[p1] * q2[p2] * w3;
                grad[1] += q1[p1] * d2[p2] * w3;
                grad[2] += q1[p1] * q2[p2] * dw3;
            }
        }
        let two = T::lit(2.0);
        core::array::from_fn(|i| {
            if movable & (1 << i) != 0 {
                two * grad[i] / self.scale[i]
            } else {
                T::zero()
            }
        })
    }

    /// Whether `counts` are inside the envelope (h <= max_leverage).
    pub fn contains(&self, counts: [T; 3]) -> bool {
        self.leverage(counts) <= self.max_leverage
    }

    /// The training row of smallest leverage whose pattern lies on `face`, if any.
    pub fn anchor(&self, face: u8) -> Option<[T; 3]> {
        if face < 8 && self.has_anchor & (1 << face) != 0 {
            Some(self.anchors[face as usize])
        } else {
            None
        }
    }
}
