//! A small dense singular value decomposition (one-sided Jacobi), fixed size, no
//! allocation. Used by the least-squares fit on the 27x27 triangular factor.
//!
//! One-sided Jacobi orthogonalises the columns of A by plane rotations, accumulating
//! them in V; at convergence A V = U diag(sigma). It is slower than Golub-Kahan but
//! simple and accurate to high relative precision, which is what rank detection needs.

use crate::real::math;
use crate::Real;

/// The decomposition A = U diag(sigma) V^T of an N x N matrix stored by columns.
pub(crate) struct Svd<T, const N: usize> {
    /// Columns of A V, i.e. U scaled by sigma: `us[j]` is column j.
    pub us: [[T; N]; N],
    /// sigma_j = |us\[j\]|.
    pub sigma: [T; N],
    /// Columns of V: `v[j]` is the right singular vector j.
    pub v: [[T; N]; N],
}

/// SVD of the N x N matrix whose columns are `cols` (cols\[j\]\[i\] = A\[i, j\]).
pub(crate) fn jacobi_svd<T: Real, const N: usize>(mut cols: [[T; N]; N]) -> Svd<T, N> {
    let mut v = [[T::zero(); N]; N];
    for (j, col) in v.iter_mut().enumerate() {
        col[j] = T::one();
    }
    let tol = T::EPSILON * T::lit(N as f64);
    for _sweep in 0..60 {
        let mut rotated = false;
        for p in 0..N {
            for q in (p + 1)..N {
                let (mut alpha, mut beta, mut gamma) = (T::zero(), T::zero(), T::zero());
                for i in 0..N {
                    alpha += cols[p][i] * cols[p][i];
                    beta += cols[q][i] * cols[q][i];
                    gamma += cols[p][i] * cols[q][i];
                }
                if gamma == T::zero() || gamma.abs() <= tol * math::sqrt(alpha * beta) {
                    continue;
                }
                rotated = true;
                let zeta = (beta - alpha) / (T::lit(2.0) * gamma);
                let sign = if zeta >= T::zero() { T::one() } else { -T::one() };
                let t = sign / (zeta.abs() + math::sqrt(T::one() + zeta * zeta));
                let c = T::one() / math::sqrt(T::one() + t * t);
                let s = c * t;
                for i in 0..N {
                    let (a, b) = (cols[p][i], cols[q][i]);
                    cols[p][i] = c * a - s * b;
                    cols[q][i] = s * a + c * b;
                    let (a, b) = (v[p][i], v[q][i]);
                    v[p][i] = c * a - s * b;
                    v[q][i] = s * a + c * b;
                }
            }
        }
        if !rotated {
            break;
        }
    }
    let mut sigma = [T::zero(); N];
    for j in 0..N {
        sigma[j] = math::sqrt(cols[j].iter().fold(T::zero(), |acc, &x| acc + x * x));
    }
    Svd { us: cols, sigma, v }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reconstructs_and_orders_nothing_but_is_exact() {
        let a: [[f64; 4]; 4] = [
            [4.0, 1.0, 0.0, 2.0],
            [1.0, 3.0, 1.0, 0.0],
            [0.0, 1.0, 2.0, 1.0],
            [2.0, 0.0, 1.0, 5.0],
        ];
        let svd = jacobi_svd(a);
        // A = (A V) V^T
        for i in 0..4 {
            for j in 0..4 {
                let mut acc = 0.0;
                for k in 0..4 {
                    acc += svd.us[k][i] * svd.v[k][j];
                }
                assert!((acc - a[j][i]).abs() < 1e-13);
            }
        }
        // symmetric positive definite: singular values are eigenvalues; their product is det
        let det: f64 = svd.sigma.iter().product();
        assert!((det - 55.0).abs() < 1e-10, "{det}");
    }

    #[test]
    fn rank_deficient_has_zero_singular_value() {
        let a: [[f64; 3]; 3] = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]];
        let svd = jacobi_svd(a);
        let min = svd.sigma.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(min < 1e-14);
    }
}
