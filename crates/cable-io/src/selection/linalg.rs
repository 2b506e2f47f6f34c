//! Small dense linear algebra for the fitters (row-major `f64`, heap storage): products,
//! Cholesky, triangular solves, Householder QR and a one-sided Jacobi SVD.

/// A dense row-major matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Mat {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Entries, row by row.
    pub data: Vec<f64>,
}

impl Mat {
    /// A zero matrix.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }

    /// The identity.
    pub fn identity(n: usize) -> Self {
        let mut m = Self::zeros(n, n);
        for i in 0..n {
            m[(i, i)] = 1.0;
        }
        m
    }

    /// A matrix from a function of (row, column).
    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(f(i, j));
            }
        }
        Self { rows, cols, data }
    }

    /// Row i.
    #[inline]
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Row i, mutable.
    #[inline]
    pub fn row_mut(&mut self, i: usize) -> &mut [f64] {
        &mut self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// The transpose.
    pub fn t(&self) -> Mat {
        Mat::from_fn(self.cols, self.rows, |i, j| self[(j, i)])
    }

    /// self * other.
    pub fn mul(&self, other: &Mat) -> Mat {
        assert_eq!(self.cols, other.rows);
        let mut out = Mat::zeros(self.rows, other.cols);
        for i in 0..self.rows {
            let orow = &mut out.data[i * other.cols..(i + 1) * other.cols];
            for k in 0..self.cols {
                let a = self.data[i * self.cols + k];
                if a == 0.0 {
                    continue;
                }
                let brow = &other.data[k * other.cols..(k + 1) * other.cols];
                for (o, b) in orow.iter_mut().zip(brow) {
                    *o += a * b;
                }
            }
        }
        out
    }

    /// self^T * other.
    pub fn tmul(&self, other: &Mat) -> Mat {
        assert_eq!(self.rows, other.rows);
        let mut out = Mat::zeros(self.cols, other.cols);
        for k in 0..self.rows {
            let arow = self.row(k);
            let brow = other.row(k);
            for (i, &a) in arow.iter().enumerate() {
                if a == 0.0 {
                    continue;
                }
                let orow = &mut out.data[i * other.cols..(i + 1) * other.cols];
                for (o, b) in orow.iter_mut().zip(brow) {
                    *o += a * b;
                }
            }
        }
        out
    }

    /// Sum of elementwise products with `other`.
    pub fn dot(&self, other: &Mat) -> f64 {
        self.data.iter().zip(&other.data).map(|(a, b)| a * b).sum()
    }

    /// Lower Cholesky factor L (L L^T = self), `None` when not positive definite.
    pub fn cholesky(&self) -> Option<Mat> {
        let n = self.rows;
        assert_eq!(n, self.cols);
        let mut l = Mat::zeros(n, n);
        for j in 0..n {
            let mut d = self[(j, j)];
            for k in 0..j {
                d -= l[(j, k)] * l[(j, k)];
            }
            if !(d > 0.0) || !d.is_finite() {
                return None;
            }
            let d = d.sqrt();
            l[(j, j)] = d;
            for i in (j + 1)..n {
                let mut s = self[(i, j)];
                let (ri, rj) = (i * n, j * n);
                for k in 0..j {
                    s -= l.data[ri + k] * l.data[rj + k];
                }
                l[(i, j)] = s / d;
            }
        }
        Some(l)
    }

    /// Solves L X = B for lower-triangular L (self).
    pub fn solve_lower(&self, b: &Mat) -> Mat {
        let n = self.rows;
        let mut x = b.clone();
        for i in 0..n {
            for k in 0..i {
                let l = self[(i, k)];
                if l == 0.0 {
                    continue;
                }
                for c in 0..b.cols {
                    let v = x[(k, c)];
                    x[(i, c)] -= l * v;
                }
            }
            let d = self[(i, i)];
            for c in 0..b.cols {
                x[(i, c)] /= d;
            }
        }
        x
    }

    /// Solves L^T X = B for lower-triangular L (self).
    pub fn solve_lower_t(&self, b: &Mat) -> Mat {
        let n = self.rows;
        let mut x = b.clone();
        for i in (0..n).rev() {
            for k in (i + 1)..n {
                let l = self[(k, i)];
                if l == 0.0 {
                    continue;
                }
                for c in 0..b.cols {
                    let v = x[(k, c)];
                    x[(i, c)] -= l * v;
                }
            }
            let d = self[(i, i)];
            for c in 0..b.cols {
                x[(i, c)] /= d;
            }
        }
        x
    }

    /// Solves A X = B given the Cholesky factor L of A (self).
    pub fn chol_solve(&self, b: &Mat) -> Mat {
        self.solve_lower_t(&self.solve_lower(b))
    }

    /// A^-1 from the Cholesky factor L of A (self).
    pub fn chol_inverse(&self) -> Mat {
        let n = self.rows;
        // Li = L^-1 (lower), row by row: Li[i] = (e_i - sum_{k<i} L[i][k] Li[k]) / L[i][i]
        let mut li = Mat::zeros(n, n);
        for i in 0..n {
            let (head, tail) = li.data.split_at_mut(i * n);
            let row = &mut tail[..n];
            row[i] = 1.0;
            for k in 0..i {
                let a = self.data[i * n + k];
                if a == 0.0 {
                    continue;
                }
                let rk = &head[k * n..k * n + k + 1];
                for (r, v) in row[..=k].iter_mut().zip(rk) {
                    *r -= a * v;
                }
            }
            let d = 1.0 / self.data[i * n + i];
            for r in row[..=i].iter_mut() {
                *r *= d;
            }
        }
        // A^-1 = Li^T Li: accumulate the outer products of the rows of Li
        let mut out = Mat::zeros(n, n);
        for k in 0..n {
            let row = &li.data[k * n..k * n + k + 1];
            for i in 0..=k {
                let a = row[i];
                if a == 0.0 {
                    continue;
                }
                let o = &mut out.data[i * n..i * n + i + 1];
                for (oj, rj) in o.iter_mut().zip(&row[..=i]) {
                    *oj += a * rj;
                }
            }
        }
        for i in 0..n {
            for j in 0..i {
                out.data[j * n + i] = out.data[i * n + j];
            }
        }
        out
    }

    /// log det A from the Cholesky factor L of A (self).
    pub fn chol_logdet(&self) -> f64 {
        2.0 * (0..self.rows).map(|i| self[(i, i)].ln()).sum::<f64>()
    }
}

impl std::ops::Index<(usize, usize)> for Mat {
    type Output = f64;
    #[inline]
    fn index(&self, (i, j): (usize, usize)) -> &f64 {
        &self.data[i * self.cols + j]
    }
}

impl std::ops::IndexMut<(usize, usize)> for Mat {
    #[inline]
    fn index_mut(&mut self, (i, j): (usize, usize)) -> &mut f64 {
        &mut self.data[i * self.cols + j]
    }
}

/// The triangular factor R (p x p, upper, non-negative diagonal) of a Householder QR of
/// the n x p matrix `x` (n >= p is not required: missing rows are zero).
pub fn qr_r(x: &Mat) -> Mat {
    let (n, p) = (x.rows, x.cols);
    let mut a = x.clone();
    for j in 0..p.min(n) {
        let norm = (j..n).map(|i| a[(i, j)] * a[(i, j)]).sum::<f64>().sqrt();
        if norm == 0.0 {
            continue;
        }
        let alpha = if a[(j, j)] > 0.0 { -norm } else { norm };
        let mut v: Vec<f64> = (j..n).map(|i| a[(i, j)]).collect();
        v[0] -= alpha;
        let vn2: f64 = v.iter().map(|x| x * x).sum();
        if vn2 == 0.0 {
            continue;
        }
        for c in j..p {
            let s: f64 = (j..n).map(|i| v[i - j] * a[(i, c)]).sum::<f64>() * 2.0 / vn2;
            for i in j..n {
                a[(i, c)] -= s * v[i - j];
            }
        }
    }
    let mut r = Mat::zeros(p, p);
    for i in 0..p.min(n) {
        let sign = if a[(i, i)] < 0.0 { -1.0 } else { 1.0 };
        for j in i..p {
            r[(i, j)] = sign * a[(i, j)];
        }
    }
    r
}

/// One-sided Jacobi SVD of a square matrix: singular values and right singular vectors
/// (`v[k]` is vector k), unordered.
pub fn jacobi_svd(a: &Mat) -> (Vec<f64>, Vec<Vec<f64>>) {
    let n = a.cols;
    let m = a.rows;
    // columns of A
    let mut cols: Vec<Vec<f64>> = (0..n).map(|j| (0..m).map(|i| a[(i, j)]).collect()).collect();
    let mut v: Vec<Vec<f64>> = (0..n)
        .map(|j| (0..n).map(|i| if i == j { 1.0 } else { 0.0 }).collect())
        .collect();
    let tol = f64::EPSILON * (n.max(m) as f64);
    for _ in 0..80 {
        let mut rotated = false;
        for p in 0..n {
            for q in (p + 1)..n {
                let (mut al, mut be, mut ga) = (0.0, 0.0, 0.0);
                for i in 0..m {
                    al += cols[p][i] * cols[p][i];
                    be += cols[q][i] * cols[q][i];
                    ga += cols[p][i] * cols[q][i];
                }
                if ga == 0.0 || ga.abs() <= tol * (al * be).sqrt() {
                    continue;
                }
                rotated = true;
                let zeta = (be - al) / (2.0 * ga);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let t = if zeta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = c * t;
                for i in 0..m {
                    let (x, y) = (cols[p][i], cols[q][i]);
                    cols[p][i] = c * x - s * y;
                    cols[q][i] = s * x + c * y;
                }
                for i in 0..n {
                    let (x, y) = (v[p][i], v[q][i]);
                    v[p][i] = c * x - s * y;
                    v[q][i] = s * x + c * y;
                }
            }
        }
        if !rotated {
            break;
        }
    }
    let sigma = cols
        .iter()
        .map(|c| c.iter().map(|x| x * x).sum::<f64>().sqrt())
        .collect();
    (sigma, v)
}

/// Inverse of a symmetric 3x3 matrix and its log-determinant, by Cholesky; `None` when
/// not positive definite.
pub fn spd3_inverse(s: &[[f64; 3]; 3]) -> Option<([[f64; 3]; 3], f64)> {
    let m = Mat::from_fn(3, 3, |i, j| s[i][j]);
    let l = m.cholesky()?;
    let inv = l.chol_inverse();
    Some((
        std::array::from_fn(|i| std::array::from_fn(|j| inv[(i, j)])),
        l.chol_logdet(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rnd(st: &mut u64) -> f64 {
        *st = st
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*st >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
    }

    #[test]
    fn cholesky_inverse_and_solves() {
        let mut st = 1;
        let x = Mat::from_fn(12, 5, |_, _| rnd(&mut st));
        let a = x.tmul(&x);
        let l = a.cholesky().unwrap();
        let ai = l.chol_inverse();
        let id = a.mul(&ai);
        for i in 0..5 {
            for j in 0..5 {
                assert!((id[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-10);
            }
        }
        let b = Mat::from_fn(5, 2, |_, _| rnd(&mut st));
        let s = l.chol_solve(&b);
        let back = a.mul(&s);
        for k in 0..10 {
            assert!((back.data[k] - b.data[k]).abs() < 1e-10);
        }
        // R of QR: R^T R = X^T X
        let r = qr_r(&x);
        let rtr = r.tmul(&r);
        for k in 0..25 {
            assert!((rtr.data[k] - a.data[k]).abs() < 1e-12);
        }
        assert!((0..5).all(|i| r[(i, i)] >= 0.0));
        let (sig, v) = jacobi_svd(&r);
        // product of singular values = sqrt(det A)
        let det: f64 = sig.iter().product();
        assert!((2.0 * det.ln() - l.chol_logdet()).abs() < 1e-10);
        assert_eq!(v.len(), 5);
    }
}
