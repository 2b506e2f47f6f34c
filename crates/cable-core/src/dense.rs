//! Dense linear algebra on fixed-size arrays, without allocation: the one home of the
//! singular value decomposition, the Cholesky factorisations and the small inverses that
//! the fit, the coverage envelope, the inverse kinematics, the section geometry and the
//! covariance propagation use. Matrices are `[[T; N]; N]`; each routine says whether it
//! reads them by rows or by columns.
//!
//! Public (hidden from the docs) so that the std crates can use the same routines on
//! small problems without allocating; the user-facing API does not need them.
//!
//! Accuracy, with eps = [`Real::EPSILON`] and n the order of the problem:
//! * [`jacobi_svd`]: stops when every pair of columns is orthogonal to n eps relative to
//!   their norms, so A = (A V) V^T holds to a few n eps |A| and V is orthogonal to a few
//!   n eps; singular values come out with high relative accuracy (one-sided Jacobi is
//!   accurate for each sigma relative to sigma, not only to the largest).
//! * [`cholesky_solve`]: backward stable; the computed x solves (A + E) x = b with
//!   |E| <= c n eps |A|, so the relative error of x is about n eps cond(A).
//! * [`semidefinite_cholesky`]: the same for its positive pivots; pivots within `tol` of
//!   zero are treated as exactly singular.
//! * [`inverse3`]: by cofactors; each entry of the result has a relative error of a few
//!   eps times cond(M).
//! * [`givens_add_row`]: an orthogonal update; R^T R = sum of x x^T over the rows added,
//!   to a few eps per row relative to the rows' norms.
//!
//! Each routine's tests below compare with an independent computation (exact integer
//! factors, products that must give the identity) at a stated tolerance.

use crate::real::math;
use crate::Real;

/// The decomposition A = U diag(sigma) V^T of an N x N matrix, as [`jacobi_svd`] returns
/// it. Singular values are not sorted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Svd<T, const N: usize> {
    /// Columns of A V, i.e. U scaled by sigma: `us[j]` is column j.
    pub us: [[T; N]; N],
    /// sigma_j = |us\[j\]|.
    pub sigma: [T; N],
    /// Columns of V: `v[j]` is the right singular vector j.
    pub v: [[T; N]; N],
}

/// The largest number of Jacobi sweeps [`jacobi_svd`] runs (it stops earlier, usually
/// after 6-10 sweeps for N = 27, once no pair of columns needs a rotation).
pub const JACOBI_MAX_SWEEPS: usize = 60;

/// Singular value decomposition (one-sided Jacobi) of the N x N matrix whose columns are
/// `cols` (`cols[j][i]` = A\[i, j\]).
///
/// One-sided Jacobi orthogonalises the columns of A by plane rotations, accumulating them
/// in V; at convergence A V = U diag(sigma). Slower than Golub-Kahan but simple and
/// accurate to high relative precision, which is what rank detection needs. Accuracy:
/// module docs.
pub fn jacobi_svd<T: Real, const N: usize>(mut cols: [[T; N]; N]) -> Svd<T, N> {
    let mut v = [[T::zero(); N]; N];
    for (j, col) in v.iter_mut().enumerate() {
        col[j] = T::one();
    }
    let tol = T::EPSILON * T::lit(N as f64);
    for _sweep in 0..JACOBI_MAX_SWEEPS {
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

/// Adds the row `x` to the upper-triangular factor `r` (by rows, N x M with M >= N: a
/// triangular N x N block followed by M - N right-hand-side columns) by Givens rotations,
/// so that R^T R gains x x^T. On return `x[N..]` holds the part of the row's right-hand
/// side that R cannot represent (its least-squares residual contribution) and `x[..N]` is
/// zero. Streaming the rows through this never forms the normal equations.
pub fn givens_add_row<T: Real, const N: usize, const M: usize>(r: &mut [[T; M]; N], x: &mut [T; M]) {
    for j in 0..N {
        if x[j] == T::zero() {
            continue;
        }
        let (a, b) = (r[j][j], x[j]);
        let h = math::hypot(a, b);
        let (cs, sn) = (a / h, b / h);
        for k in j..M {
            let (rk, xk) = (r[j][k], x[k]);
            r[j][k] = cs * rk + sn * xk;
            x[k] = cs * xk - sn * rk;
        }
    }
}

/// Solves A x = b in place for the leading n x n block of a symmetric positive definite
/// A (Cholesky, A = L L^T). Reads only the lower triangle of `a` (by rows) and overwrites
/// it with L; `b` becomes x. False when A is not numerically positive definite (a pivot
/// <= 0 or not finite); `a` and `b` are then partly overwritten. Accuracy: module docs.
pub fn cholesky_solve<T: Real, const N: usize>(a: &mut [[T; N]; N], b: &mut [T; N], n: usize) -> bool {
    if !cholesky_factor(a, n) {
        return false;
    }
    cholesky_substitute(a, b, n);
    true
}

/// Factors the leading n x n block of a symmetric positive definite A in place as
/// A = L L^T: reads the lower triangle of `a` (by rows) and overwrites it with L. False
/// when A is not numerically positive definite (a pivot <= 0 or not finite); `a` is then
/// partly overwritten.
pub fn cholesky_factor<T: Real, const N: usize>(a: &mut [[T; N]; N], n: usize) -> bool {
    debug_assert!(n <= N);
    for j in 0..n {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        if !(d > T::zero()) || !d.is_finite() {
            return false;
        }
        let d = math::sqrt(d);
        a[j][j] = d;
        for i in (j + 1)..n {
            let mut s = a[i][j];
            for k in 0..j {
                s -= a[i][k] * a[j][k];
            }
            a[i][j] = s / d;
        }
    }
    true
}

/// Solves L L^T x = b in place for the factor L of [`cholesky_factor`] (its lower
/// triangle, by rows); `b` becomes x. One factor serves any number of right-hand sides.
pub fn cholesky_substitute<T: Real, const N: usize>(l: &[[T; N]; N], b: &mut [T; N], n: usize) {
    debug_assert!(n <= N);
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * b[k];
        }
        b[i] = s / l[i][i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= l[k][i] * b[k];
        }
        b[i] = s / l[i][i];
    }
}

/// The lower Cholesky factor L (L L^T = A) of the leading n x n block of a symmetric
/// positive semi-definite A (by rows; only the lower triangle is read), with a zero
/// column for every pivot within `tol` of zero (a singular direction).
///
/// `None` when A is not positive semi-definite: a pivot below `-tol` or not finite, or,
/// in the column of a singular pivot, an eliminated entry larger than `residual_tol` in
/// magnitude (pass infinity to accept those, which treats the near-singular direction as
/// exactly singular). Entries outside the leading block are zero. Accuracy: module docs.
pub fn semidefinite_cholesky<T: Real, const N: usize>(
    a: &[[T; N]; N],
    n: usize,
    tol: T,
    residual_tol: T,
) -> Option<[[T; N]; N]> {
    debug_assert!(n <= N);
    let mut l = [[T::zero(); N]; N];
    for j in 0..n {
        let mut d = a[j][j];
        for k in 0..j {
            d -= l[j][k] * l[j][k];
        }
        if d < -tol || !d.is_finite() {
            return None;
        }
        let singular = d <= tol;
        let d = if singular { T::zero() } else { math::sqrt(d) };
        l[j][j] = d;
        for i in (j + 1)..n {
            let mut v = a[i][j];
            for k in 0..j {
                v -= l[i][k] * l[j][k];
            }
            if singular {
                if v.abs() > residual_tol {
                    return None;
                }
            } else {
                l[i][j] = v / d;
            }
        }
    }
    Some(l)
}

/// The inverse of a 3x3 matrix (by rows) by cofactors; `None` when |det M| <= `min_det`
/// (0 rejects only an exactly singular M) or det M is not finite. Accuracy: module docs.
pub fn inverse3<T: Real>(m: &[[T; 3]; 3], min_det: T) -> Option<[[T; 3]; 3]> {
    let c00 = m[1][1] * m[2][2] - m[1][2] * m[2][1];
    let c01 = m[1][2] * m[2][0] - m[1][0] * m[2][2];
    let c02 = m[1][0] * m[2][1] - m[1][1] * m[2][0];
    let det = m[0][0] * c00 + m[0][1] * c01 + m[0][2] * c02;
    if !(det.abs() > min_det) || !det.is_finite() {
        return None;
    }
    let inv = T::one() / det;
    Some([
        [
            c00 * inv,
            (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * inv,
            (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * inv,
        ],
        [
            c01 * inv,
            (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * inv,
            (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * inv,
        ],
        [
            c02 * inv,
            (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * inv,
            (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * inv,
        ],
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matmul<const N: usize>(a: &[[f64; N]; N], b: &[[f64; N]; N]) -> [[f64; N]; N] {
        let mut c = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                c[i][j] = (0..N).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        c
    }

    fn max_off_identity<const N: usize>(a: &[[f64; N]; N]) -> f64 {
        let mut worst = 0.0f64;
        for i in 0..N {
            for j in 0..N {
                let want = if i == j { 1.0 } else { 0.0 };
                worst = worst.max((a[i][j] - want).abs());
            }
        }
        worst
    }

    #[test]
    fn svd_reconstructs_with_orthogonal_v_and_exact_determinant() {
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
                let acc: f64 = (0..4).map(|k| svd.us[k][i] * svd.v[k][j]).sum();
                assert!((acc - a[j][i]).abs() < 1e-13);
            }
        }
        // V^T V = I
        let mut vtv = [[0.0; 4]; 4];
        for i in 0..4 {
            for j in 0..4 {
                vtv[i][j] = (0..4).map(|k| svd.v[i][k] * svd.v[j][k]).sum();
            }
        }
        assert!(max_off_identity(&vtv) < 1e-14);
        // symmetric positive definite: singular values are eigenvalues; their product is
        // det A = 55 (by cofactor expansion)
        let det: f64 = svd.sigma.iter().product();
        assert!((det - 55.0).abs() < 1e-10, "{det}");
    }

    #[test]
    fn svd_of_a_graded_diagonal_is_relatively_accurate() {
        // columns scaled from 1 to 1e-12: each sigma to a few eps of itself, not of the
        // largest
        let mut a = [[0.0f64; 3]; 3];
        let want = [1.0, 1e-6, 1e-12];
        for j in 0..3 {
            a[j][j] = want[j];
        }
        // a rotation mixes rows; singular values are unchanged
        let (c, s) = (0.6, 0.8);
        let rot = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
        let mut cols = [[0.0; 3]; 3];
        for j in 0..3 {
            for i in 0..3 {
                cols[j][i] = (0..3).map(|k| rot[i][k] * a[j][k]).sum();
            }
        }
        let svd = jacobi_svd(cols);
        let mut got = svd.sigma;
        got.sort_by(|x, y| y.partial_cmp(x).unwrap());
        for (g, w) in got.iter().zip(want) {
            assert!(((g - w) / w).abs() < 1e-14, "{g} vs {w}");
        }
    }

    #[test]
    fn svd_of_a_rank_deficient_matrix_has_a_zero_singular_value() {
        let a: [[f64; 3]; 3] = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]];
        let svd = jacobi_svd(a);
        let min = svd.sigma.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(min < 1e-14);
    }

    #[test]
    fn givens_rows_give_the_gram_matrix() {
        let rows = [
            [1.0, 2.0, 0.5, 1.0],
            [0.0, 1.0, 3.0, -2.0],
            [2.0, -1.0, 1.0, 0.0],
            [1.0, 1.0, 1.0, 4.0],
        ];
        let mut r = [[0.0f64; 4]; 3];
        let mut tail = 0.0;
        for row in rows {
            let mut x = row;
            givens_add_row(&mut r, &mut x);
            assert_eq!(&x[..3], &[0.0; 3]);
            tail += x[3] * x[3];
        }
        // [X | y]^T [X | y] = R^T R + tail in the (y, y) entry
        for i in 0..4 {
            for j in 0..4 {
                let gram: f64 = rows.iter().map(|x| x[i] * x[j]).sum();
                let mut rtr: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
                if i == 3 && j == 3 {
                    rtr += tail;
                }
                assert!((gram - rtr).abs() < 1e-13 * 30.0, "{i}{j}: {gram} vs {rtr}");
            }
        }
        // upper triangular
        assert_eq!((r[1][0], r[2][0], r[2][1]), (0.0, 0.0, 0.0));
    }

    #[test]
    fn cholesky_solves_an_integer_system_exactly_and_rejects_indefinite() {
        // A = L L^T with L = [[2,0,0],[1,3,0],[-1,2,1]]; x = (1, -2, 3); b = A x
        let l = [[2.0, 0.0, 0.0], [1.0, 3.0, 0.0], [-1.0, 2.0, 1.0]];
        let mut lt = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                lt[i][j] = l[j][i];
            }
        }
        let a = matmul(&l, &lt);
        let x = [1.0, -2.0, 3.0];
        let mut b = [0.0; 4];
        for i in 0..3 {
            b[i] = (0..3).map(|k| a[i][k] * x[k]).sum();
        }
        // embedded in a larger array: only the leading 3 x 3 block and its lower triangle
        // are read
        let mut m = [[f64::NAN; 4]; 4];
        for i in 0..3 {
            for j in 0..=i {
                m[i][j] = a[i][j];
            }
        }
        assert!(cholesky_solve(&mut m, &mut b, 3));
        for i in 0..3 {
            assert!((b[i] - x[i]).abs() < 1e-14, "{i}: {}", b[i]);
            for j in 0..=i {
                assert!((m[i][j] - l[i][j]).abs() < 1e-15);
            }
        }
        let mut indefinite = [[1.0, 0.0], [2.0, 1.0]]; // eigenvalues 3 and -1
        assert!(!cholesky_solve(&mut indefinite, &mut [1.0, 1.0], 2));
        let mut nan = [[f64::NAN]];
        assert!(!cholesky_solve(&mut nan, &mut [1.0], 1));
    }

    #[test]
    fn semidefinite_cholesky_has_zero_columns_for_singular_directions() {
        // rank 2: v v^T + w w^T with v = (1, 2, 0), w = (0, 1, 1); the factor reproduces A
        // and its last column (the null direction's pivot) is zero
        let a = [[1.0, 2.0, 0.0], [2.0, 5.0, 1.0], [0.0, 1.0, 1.0]];
        let l = semidefinite_cholesky(&a, 3, 1e-12, 1e-12).unwrap();
        let mut lt = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                lt[i][j] = l[j][i];
            }
        }
        let back = matmul(&l, &lt);
        for i in 0..3 {
            for j in 0..3 {
                assert!((back[i][j] - a[i][j]).abs() < 1e-14);
            }
        }
        assert_eq!(l[2][2], 0.0);
        // not semi-definite: negative pivot, or a singular pivot with a coupling
        assert!(semidefinite_cholesky(&[[1.0, 2.0], [2.0, 1.0]], 2, 1e-12, 1e-12).is_none());
        let coupled = [[0.0, 1.0], [1.0, 1.0]];
        assert!(semidefinite_cholesky(&coupled, 2, 1e-12, 1e-12).is_none());
        assert!(semidefinite_cholesky(&coupled, 2, 1e-12, f64::INFINITY).is_some());
        assert!(semidefinite_cholesky(&[[f64::NAN]], 1, 1e-12, 1e-12).is_none());
    }

    #[test]
    fn inverse3_times_matrix_is_identity() {
        let m = [[4.0, -2.0, 1.0], [3.0, 6.0, -4.0], [2.0, 1.0, 8.0]];
        let inv = inverse3(&m, 0.0).unwrap();
        assert!(max_off_identity(&matmul(&m, &inv)) < 1e-15);
        assert!(max_off_identity(&matmul(&inv, &m)) < 1e-15);
        // det = 4 (48 + 4) + 2 (24 + 8) + (3 - 12) = 263: the (0, 0) entry is 52 / 263
        assert!((inv[0][0] - 52.0 / 263.0).abs() < 1e-16);
        let singular = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]];
        assert!(inverse3(&singular, 0.0).is_none());
        assert!(inverse3(&m, 300.0).is_none());
        let f = [[1.0f32, 0.5, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.25]];
        let fi = inverse3(&f, 0.0).unwrap();
        assert_eq!(fi, [[1.0, -0.25, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 4.0]]);
    }
}
