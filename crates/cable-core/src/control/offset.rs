//! The learnt offset between the measured tip and the model's: c(q) = g(q) - f(q), the
//! robot's true tip g less the model's tip f (eq. 5.46 through the count models), known
//! at every configuration the robot has been measured at. Between and around those
//! configurations it is estimated by Gaussian-process regression (the posterior mean),
//! with a constant prior mean (the offset at the best configuration, so that far from
//! every measurement the estimate is the constant-offset assumption of the far steps),
//! the squared-exponential covariance
//!
//! k(q, q') = sigma² exp(-1/2 sum_k ((q_k - q'_k) / ell_k)²),
//!
//! and independent measurement noise of variance sigma_n² per axis; the three axes are
//! independent with the same covariance, so one Cholesky factor serves all three.
//!
//! The estimate and its Jacobian with respect to the counts,
//!
//! c(q) = m + sum_i k(q, q_i) alpha_i,   dc/dq_k = -sum_i alpha_i k(q, q_i) (q_k - q_ik) / ell_k²,
//!
//! with alpha = (K + sigma_n² I)^-1 (c_i - m), correct the model's tip and its Jacobian in
//! the controller's local solve. Near one measurement this is the constant offset; with
//! several nearby it is a local linear (and curved) correction fitted to all of them,
//! where a Broyden update would use only the latest secant.

use nalgebra::{SMatrix, Vector3};

use crate::dense::{cholesky_factor, cholesky_substitute};
use crate::jacobian::MAX_COUNTS;
use crate::Real;

/// Measurements the offset model keeps; once full, a new one replaces the oldest.
pub const OFFSET_POINTS: usize = 32;

/// The measured offsets and their regression (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct OffsetModel<T: Real> {
    counts: [[T; MAX_COUNTS]; OFFSET_POINTS],
    offsets: [Vector3<T>; OFFSET_POINTS],
    len: usize,
    /// The next slot a measurement goes to.
    next: usize,
    /// Counts per configuration.
    n: usize,
    /// 1 / ell_k (per count).
    inv_length: [T; MAX_COUNTS],
    /// sigma² (m²).
    signal2: T,
    /// sigma_n² (m²).
    noise2: T,
    mean: Vector3<T>,
    weights: [Vector3<T>; OFFSET_POINTS],
}

impl<T: Real> OffsetModel<T> {
    /// An empty model of `n` counts with length scales `length` (counts, one per count),
    /// prior standard deviation `signal` and noise `noise` (m).
    pub(super) fn new(n: usize, length: &[T; MAX_COUNTS], signal: T, noise: T) -> Self {
        let mut inv_length = [T::zero(); MAX_COUNTS];
        for k in 0..n {
            inv_length[k] = T::one() / length[k];
        }
        Self {
            counts: [[T::zero(); MAX_COUNTS]; OFFSET_POINTS],
            offsets: [Vector3::zeros(); OFFSET_POINTS],
            len: 0,
            next: 0,
            n,
            inv_length,
            signal2: signal * signal,
            // a floor keeps K + sigma_n² I positive definite when the same
            // configuration is measured twice
            noise2: (noise * noise).max(signal * signal * T::lit(1e-8)),
            mean: Vector3::zeros(),
            weights: [Vector3::zeros(); OFFSET_POINTS],
        }
    }

    /// Adds the offset `offset` (m) measured at `counts`.
    pub(super) fn push(&mut self, counts: &[T; MAX_COUNTS], offset: Vector3<T>) {
        self.counts[self.next] = *counts;
        self.offsets[self.next] = offset;
        self.next = (self.next + 1) % OFFSET_POINTS;
        self.len = (self.len + 1).min(OFFSET_POINTS);
    }

    /// Whether a configuration measured so far is within `fraction` of `range` (per
    /// count) of `q` in every count.
    pub(super) fn near(&self, q: &[T; MAX_COUNTS], range: &[T; MAX_COUNTS], fraction: T) -> bool {
        self.counts[..self.len]
            .iter()
            .any(|c| (0..self.n).all(|k| (c[k] - q[k]).abs() <= fraction * range[k]))
    }

    /// Whether the robot has been measured at these whole counts.
    pub(super) fn measured(&self, counts: &[i64]) -> bool {
        self.counts[..self.len]
            .iter()
            .any(|c| (0..self.n).all(|k| c[k] == T::lit(counts[k] as f64)))
    }

    fn covariance(&self, a: &[T; MAX_COUNTS], b: &[T; MAX_COUNTS]) -> T {
        let mut d2 = T::zero();
        for k in 0..self.n {
            let d = (a[k] - b[k]) * self.inv_length[k];
            d2 += d * d;
        }
        self.signal2 * (-d2 / T::lit(2.0)).exp()
    }

    /// Fits the regression with prior mean `mean` (m). False when the covariance matrix
    /// is not numerically positive definite (the estimate is then the prior mean).
    pub(super) fn fit(&mut self, mean: Vector3<T>) -> bool {
        self.mean = mean;
        let m = self.len;
        let mut l = [[T::zero(); OFFSET_POINTS]; OFFSET_POINTS];
        for i in 0..m {
            for j in 0..=i {
                l[i][j] = self.covariance(&self.counts[i], &self.counts[j]);
            }
            l[i][i] += self.noise2;
        }
        if !cholesky_factor(&mut l, m) {
            self.weights = [Vector3::zeros(); OFFSET_POINTS];
            return false;
        }
        for axis in 0..3 {
            let mut b = [T::zero(); OFFSET_POINTS];
            for i in 0..m {
                b[i] = self.offsets[i][axis] - mean[axis];
            }
            cholesky_substitute(&l, &mut b, m);
            for i in 0..m {
                self.weights[i][axis] = b[i];
            }
        }
        true
    }

    /// The estimated offset at `q` (m).
    pub(super) fn offset(&self, q: &[T]) -> Vector3<T> {
        let mut qq = [T::zero(); MAX_COUNTS];
        qq[..self.n].copy_from_slice(&q[..self.n]);
        let mut c = self.mean;
        for i in 0..self.len {
            c += self.weights[i] * self.covariance(&qq, &self.counts[i]);
        }
        c
    }

    /// The Jacobian of the estimated offset at `q` (m per count).
    pub(super) fn jacobian(&self, q: &[T]) -> SMatrix<T, 3, MAX_COUNTS> {
        let mut qq = [T::zero(); MAX_COUNTS];
        qq[..self.n].copy_from_slice(&q[..self.n]);
        let mut j = SMatrix::<T, 3, MAX_COUNTS>::zeros();
        for i in 0..self.len {
            let w = self.weights[i] * self.covariance(&qq, &self.counts[i]);
            for k in 0..self.n {
                let s = (qq[k] - self.counts[i][k]) * self.inv_length[k] * self.inv_length[k];
                let mut col = j.column_mut(k);
                col -= w * s;
            }
        }
        j
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counts(v: &[f64]) -> [f64; MAX_COUNTS] {
        let mut q = [0.0; MAX_COUNTS];
        q[..v.len()].copy_from_slice(v);
        q
    }

    #[test]
    fn interpolates_its_measurements_and_returns_to_the_mean_far_from_them() {
        let mut m = OffsetModel::new(2, &counts(&[10.0, 10.0]), 0.01, 1e-6);
        let a = Vector3::new(0.010, -0.004, 0.002);
        let b = Vector3::new(0.014, -0.001, 0.000);
        m.push(&counts(&[0.0, 0.0]), a);
        m.push(&counts(&[5.0, 0.0]), b);
        assert!(m.fit(a));
        assert!((m.offset(&[0.0, 0.0]) - a).norm() < 1e-7);
        assert!((m.offset(&[5.0, 0.0]) - b).norm() < 1e-7);
        // ten length scales away only the prior mean is left
        assert!((m.offset(&[100.0, 100.0]) - a).norm() < 1e-12);
    }

    #[test]
    fn its_jacobian_is_the_derivative_of_its_estimate() {
        let mut m = OffsetModel::new(3, &counts(&[8.0, 12.0, 5.0]), 0.02, 2e-4);
        for (q, c) in [
            ([1.0, 2.0, 0.0], [0.01, 0.0, -0.01]),
            ([4.0, 0.0, 3.0], [0.012, 0.003, -0.008]),
            ([2.0, 6.0, 1.0], [0.007, -0.002, -0.011]),
        ] {
            m.push(&counts(&q), Vector3::from(c));
        }
        assert!(m.fit(Vector3::new(0.01, 0.0, -0.01)));
        let q = [2.5, 3.0, 1.5];
        let j = m.jacobian(&q);
        for k in 0..3 {
            let h = 1e-5;
            let (mut up, mut down) = (q, q);
            up[k] += h;
            down[k] -= h;
            let numeric = (m.offset(&up) - m.offset(&down)) / (2.0 * h);
            assert!(
                (numeric - j.column(k)).norm() < 1e-9,
                "column {k}: {numeric} vs {}",
                j.column(k)
            );
        }
    }
}
