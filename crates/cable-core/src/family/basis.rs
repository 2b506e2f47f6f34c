//! Feature maps: the input map (optional warp, per-channel scale) and the bases.

use super::{Real, KERNEL_TREND_TERMS, MAX_CENTRES, MAX_TERMS};

/// A monotone map applied to each count before scaling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Warp {
    /// z = sigma.
    Identity,
    /// z = sign(sigma) (sqrt(|sigma| + 1) - 1): square-root growth for large counts
    /// (the bend grows less than linearly with the pull), smooth with slope 1/2 at 0.
    Sqrt,
}

impl Warp {
    /// The warped value and its derivative.
    #[inline]
    pub fn apply<T: Real>(self, x: T) -> (T, T) {
        match self {
            Warp::Identity => (x, T::one()),
            Warp::Sqrt => {
                let r = (x.abs() + T::one()).sqrt();
                let w = r - T::one();
                (if x < T::zero() { -w } else { w }, T::one() / (r + r))
            }
        }
    }
}

/// From counts to the basis input z: z_i = warp(sigma_i) / scale_i.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputMap<T: Real> {
    /// The warp applied to every channel.
    pub warp: Warp,
    /// Per-channel divisor (> 0), typically the largest warped training count, so that
    /// z lies in \[0, 1\] on the training data.
    pub scale: [T; 3],
}

impl<T: Real> InputMap<T> {
    /// z and dz_i/dsigma_i.
    #[inline]
    pub fn map(&self, counts: [T; 3]) -> ([T; 3], [T; 3]) {
        let mut z = [T::zero(); 3];
        let mut dz = [T::zero(); 3];
        for i in 0..3 {
            let (w, dw) = self.warp.apply(counts[i]);
            z[i] = w / self.scale[i];
            dz[i] = dw / self.scale[i];
        }
        (z, dz)
    }
}

/// A polynomial basis: monomials z1^p1 z2^p2 z3^p3 with exponents up to 4.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MonomialBasis {
    /// Exponents of each monomial; only the first `len` are used.
    pub exponents: [[u8; 3]; MAX_TERMS],
    /// Number of monomials.
    pub len: usize,
}

impl MonomialBasis {
    /// The highest exponent accepted per channel.
    pub const MAX_EXPONENT: u8 = 4;

    /// A basis from a list of exponent triples; `None` when there are more than
    /// [`MAX_TERMS`] or an exponent exceeds [`Self::MAX_EXPONENT`].
    pub fn new(exponents: &[[u8; 3]]) -> Option<Self> {
        if exponents.len() > MAX_TERMS {
            return None;
        }
        let mut e = [[0u8; 3]; MAX_TERMS];
        for (dst, src) in e.iter_mut().zip(exponents) {
            if src.iter().any(|&p| p > Self::MAX_EXPONENT) {
                return None;
            }
            *dst = *src;
        }
        Some(Self {
            exponents: e,
            len: exponents.len(),
        })
    }

    /// The thesis' 27 tensor-product terms (eq. 5.38) in Appendix C order
    /// (k = 9 p1 + 3 p2 + p3).
    pub fn tensor27() -> Self {
        let mut e = [[0u8; 3]; MAX_TERMS];
        for (k, row) in e.iter_mut().enumerate().take(27) {
            *row = [(k / 9) as u8, ((k / 3) % 3) as u8, (k % 3) as u8];
        }
        Self {
            exponents: e,
            len: 27,
        }
    }

    /// All monomials of total degree <= `degree` (1 to 4), graded, then in lexicographic
    /// order of (p1, p2, p3) descending: 1; z1, z2, z3; z1², z1 z2, ...
    /// Degree 1 has 4 terms, 2 has 10, 3 has 20, 4 has 35.
    pub fn total_degree(degree: u8) -> Option<Self> {
        if degree == 0 || degree > Self::MAX_EXPONENT {
            return None;
        }
        let mut e = [[0u8; 3]; MAX_TERMS];
        let mut len = 0;
        for d in 0..=degree {
            for p1 in (0..=d).rev() {
                for p2 in (0..=(d - p1)).rev() {
                    e[len] = [p1, p2, d - p1 - p2];
                    len += 1;
                }
            }
        }
        Some(Self { exponents: e, len })
    }

    /// The total degree of monomial k.
    pub fn degree(&self, k: usize) -> u8 {
        let e = self.exponents[k];
        e[0] + e[1] + e[2]
    }
}

/// Powers z^0..z^4 and their derivatives.
#[inline]
fn powers<T: Real>(z: T) -> ([T; 5], [T; 5]) {
    let z2 = z * z;
    let z3 = z2 * z;
    (
        [T::one(), z, z2, z3, z3 * z],
        [
            T::zero(),
            T::one(),
            T::lit(2.0) * z,
            T::lit(3.0) * z2,
            T::lit(4.0) * z3,
        ],
    )
}

/// A kernel basis: the trend (1, z1, z2, z3), then signal * exp(-|(z - c_m) / ell|² / 2)
/// for each centre c_m (the squared-exponential kernel with ARD length scales ell).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KernelBasis<T: Real> {
    /// Centres in z coordinates; only the first `len` are used.
    pub centres: [[T; 3]; MAX_CENTRES],
    /// Number of centres.
    pub len: usize,
    /// Length scales ell_i (> 0) in z units.
    pub length_scales: [T; 3],
    /// Signal variance of the kernel (> 0), in units of the noise variance.
    pub signal_variance: T,
    /// Largest distance, in length-scale units, from a training input to its nearest
    /// centre: inputs farther than this from every centre are outside the data.
    pub max_training_distance: T,
}

impl<T: Real> KernelBasis<T> {
    /// The smallest distance from z to a centre, in length-scale units.
    pub fn centre_distance(&self, z: [T; 3]) -> T {
        let inv = self.length_scales.map(|l| T::one() / l);
        let mut best = T::one() / T::zero();
        for c in &self.centres[..self.len] {
            let mut d2 = T::zero();
            for i in 0..3 {
                let d = (z[i] - c[i]) * inv[i];
                d2 += d * d;
            }
            best = best.min(d2);
        }
        best.sqrt()
    }
}

/// A feature map of a [`super::BasisModel`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Basis<T: Real> {
    /// Polynomial in z.
    Monomials(MonomialBasis),
    /// Linear trend plus kernel functions.
    Kernel(KernelBasis<T>),
}

impl<T: Real> Basis<T> {
    /// Number of features p.
    #[inline]
    pub fn len(&self) -> usize {
        match self {
            Basis::Monomials(m) => m.len,
            Basis::Kernel(k) => KERNEL_TREND_TERMS + k.len,
        }
    }

    /// Whether the basis has no features.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The features at z, written to `out[..len]`.
    #[inline]
    pub fn features(&self, z: [T; 3], out: &mut [T; MAX_TERMS]) {
        match self {
            Basis::Monomials(m) => {
                let (p0, _) = powers(z[0]);
                let (p1, _) = powers(z[1]);
                let (p2, _) = powers(z[2]);
                for (o, e) in out.iter_mut().zip(&m.exponents[..m.len]) {
                    *o = p0[e[0] as usize] * p1[e[1] as usize] * p2[e[2] as usize];
                }
            }
            Basis::Kernel(k) => {
                out[0] = T::one();
                out[1] = z[0];
                out[2] = z[1];
                out[3] = z[2];
                let inv = k.length_scales.map(|l| T::one() / l);
                for (o, c) in out[KERNEL_TREND_TERMS..].iter_mut().zip(&k.centres[..k.len]) {
                    let mut d2 = T::zero();
                    for i in 0..3 {
                        let d = (z[i] - c[i]) * inv[i];
                        d2 += d * d;
                    }
                    *o = k.signal_variance * (-d2 / T::lit(2.0)).exp();
                }
            }
        }
    }

    /// The features at z and their gradients with respect to z (`grad[k][i]` =
    /// d f_k / d z_i).
    pub fn features_with_gradient(
        &self,
        z: [T; 3],
        out: &mut [T; MAX_TERMS],
        grad: &mut [[T; 3]; MAX_TERMS],
    ) {
        match self {
            Basis::Monomials(m) => {
                let (p0, d0) = powers(z[0]);
                let (p1, d1) = powers(z[1]);
                let (p2, d2) = powers(z[2]);
                for k in 0..m.len {
                    let [a, b, c] = m.exponents[k].map(|p| p as usize);
                    out[k] = p0[a] * p1[b] * p2[c];
                    grad[k] = [
                        d0[a] * p1[b] * p2[c],
                        p0[a] * d1[b] * p2[c],
                        p0[a] * p1[b] * d2[c],
                    ];
                }
            }
            Basis::Kernel(k) => {
                out[0] = T::one();
                grad[0] = [T::zero(); 3];
                for i in 0..3 {
                    out[1 + i] = z[i];
                    grad[1 + i] = [T::zero(); 3];
                    grad[1 + i][i] = T::one();
                }
                let inv = k.length_scales.map(|l| T::one() / l);
                for m in 0..k.len {
                    let c = k.centres[m];
                    let mut d2 = T::zero();
                    let mut g = [T::zero(); 3];
                    for i in 0..3 {
                        let d = (z[i] - c[i]) * inv[i];
                        d2 += d * d;
                        g[i] = -d * inv[i];
                    }
                    let v = k.signal_variance * (-d2 / T::lit(2.0)).exp();
                    out[KERNEL_TREND_TERMS + m] = v;
                    grad[KERNEL_TREND_TERMS + m] = g.map(|gi| gi * v);
                }
            }
        }
    }
}
