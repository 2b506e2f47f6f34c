//! The marginal likelihood of the shape correction's linearised problem
//! ([`super::shape_correction`]) and its posterior mean, evaluated many times by the
//! hyperparameter search.
//!
//! The model: whitened tip residuals y = Phi w + e, w ~ N(0, D) with D = s_j² I on
//! section j's weights, e ~ N(0, sd² I). Phi's row block of sample i and column block
//! (centre c, channel k) of section j is J_ij\[:, k\] f_jc(q_ij), so its products split
//! into the features F_j (n x M_j) and the 3 x 3 products of the Jacobians:
//!
//! - weight space (fewer weights than residuals): the Gram matrix Phi^T Phi, block (j, j')
//!   = sum_i f_j(i) f_j'(i)^T (x) J_ij^T J_ij', an M_j x M_j' product per channel pair,
//!   with A = Phi^T Phi / sd² + D^-1 factorised (size 3 sum_j M_j);
//! - function space (fewer residuals): K = sum_j s_j² Q_j + sd² I with Q_j = Phi_j Phi_j^T,
//!   entry (i a, i' a') = (F_j F_j^T)\[i, i'\] (J_ij J_i'j^T)\[a, a'\] (size 3n).
//!
//! Both give the same negative log marginal likelihood
//! 0.5 (y^T K^-1 y + ln|K|) (without the 2 pi term) and the same posterior mean
//! w = D Phi^T K^-1 y = A^-1 Phi^T y / sd²; the smaller one is factorised. The pieces that
//! depend on a section's length scales only (its features, its Gram blocks, its Q_j) are
//! kept for the last few length scales tried, so that a step of one section's length
//! scale or of a variance does not rebuild the others.

use std::rc::Rc;

use nalgebra::{DMatrix, DVector};

use super::shape_correction::SectionCorrection;

/// The linear problem of one linearisation: whitened targets y (3n) and, per section,
/// the sample counts and the whitened Jacobians (3 x 3, row-major, per sample).
pub(super) struct Linearised {
    pub(super) y: DVector<f64>,
    pub(super) jac: Vec<Vec<[[f64; 3]; 3]>>,
    pub(super) counts: Vec<Vec<[f64; 3]>>,
}

/// A few values keyed by length scales, the most recent last.
struct Recent<K, V> {
    entries: Vec<(K, Rc<V>)>,
}

impl<K: PartialEq, V> Recent<K, V> {
    const KEPT: usize = 4;

    fn new() -> Self {
        Self { entries: Vec::new() }
    }

    fn get(&mut self, key: K, make: impl FnOnce() -> V) -> Rc<V> {
        if let Some(i) = self.entries.iter().position(|(k, _)| *k == key) {
            let e = self.entries.remove(i);
            self.entries.push(e);
        } else {
            if self.entries.len() == Self::KEPT {
                self.entries.remove(0);
            }
            self.entries.push((key, Rc::new(make())));
        }
        Rc::clone(&self.entries.last().expect("just pushed").1)
    }
}

type Key = [u64; 3];

fn key(s: &SectionCorrection) -> Key {
    s.length_scales.map(f64::to_bits)
}

/// The marginal likelihood of one linearisation, with its caches.
pub(super) struct Evidence<'a> {
    lin: &'a Linearised,
    /// Factorise in function space (3n) rather than weight space.
    function_space: bool,
    features: Vec<Recent<Key, DMatrix<f64>>>,
    /// Weight space: Gram blocks (j, j' >= j), in row-major pair order.
    blocks: Vec<Recent<(Key, Key), DMatrix<f64>>>,
    /// Function space: Q_j.
    q: Vec<Recent<Key, DMatrix<f64>>>,
}

impl<'a> Evidence<'a> {
    /// The evidence of `lin` for sections of `centres[j]` centres, in the smaller space.
    pub(super) fn new(lin: &'a Linearised, centres: &[usize]) -> Self {
        let weights: usize = centres.iter().map(|m| 3 * m).sum();
        Self::in_space(lin, centres.len(), lin.y.len() < weights)
    }

    fn in_space(lin: &'a Linearised, sections: usize, function_space: bool) -> Self {
        Self {
            lin,
            function_space,
            features: (0..sections).map(|_| Recent::new()).collect(),
            blocks: (0..sections * (sections + 1) / 2)
                .map(|_| Recent::new())
                .collect(),
            q: (0..sections).map(|_| Recent::new()).collect(),
        }
    }

    fn samples(&self) -> usize {
        self.lin.y.len() / 3
    }

    /// F_j: n x M_j.
    fn features(&mut self, j: usize, s: &SectionCorrection) -> Rc<DMatrix<f64>> {
        let lin = self.lin;
        let n = self.samples();
        self.features[j].get(key(s), || {
            let m = s.centres.len();
            let mut f = DMatrix::zeros(n, m);
            let mut row = vec![0.0; m];
            for i in 0..n {
                s.features(lin.counts[j][i], &mut row);
                for (c, v) in row.iter().enumerate() {
                    f[(i, c)] = *v;
                }
            }
            f
        })
    }

    /// The Gram block (j, jj) of Phi^T Phi, jj >= j: 3 M_j x 3 M_jj.
    fn block(&mut self, j: usize, jj: usize, sections: &[SectionCorrection]) -> Rc<DMatrix<f64>> {
        let k = sections.len();
        let index = j * k - j * (j + 1) / 2 + jj;
        let fj = self.features(j, &sections[j]);
        let fjj = self.features(jj, &sections[jj]);
        let lin = self.lin;
        self.blocks[index].get((key(&sections[j]), key(&sections[jj])), || {
            let (m, mm) = (fj.ncols(), fjj.ncols());
            let mut out = DMatrix::zeros(3 * m, 3 * mm);
            let ft = fj.transpose();
            for a in 0..3 {
                for b in 0..3 {
                    // (F_j^T diag(p) F_jj), p_i = (J_ij^T J_ijj)[a][b]
                    let mut scaled = ft.clone();
                    for (i, mut col) in scaled.column_iter_mut().enumerate() {
                        let (x, y) = (&lin.jac[j][i], &lin.jac[jj][i]);
                        col *= (0..3).map(|r| x[r][a] * y[r][b]).sum::<f64>();
                    }
                    let p = &scaled * &*fjj;
                    for c in 0..m {
                        for cc in 0..mm {
                            out[(3 * c + a, 3 * cc + b)] = p[(c, cc)];
                        }
                    }
                }
            }
            out
        })
    }

    /// Q_j = Phi_j Phi_j^T: 3n x 3n.
    fn q(&mut self, j: usize, s: &SectionCorrection) -> Rc<DMatrix<f64>> {
        let f = self.features(j, s);
        let lin = self.lin;
        let n = self.samples();
        self.q[j].get(key(s), || {
            let kf = &*f * f.transpose();
            let jac = &lin.jac[j];
            let mut q = DMatrix::zeros(3 * n, 3 * n);
            for i in 0..n {
                for ii in 0..n {
                    let kv = kf[(i, ii)];
                    for a in 0..3 {
                        for b in 0..3 {
                            let jj: f64 = (0..3).map(|c| jac[i][a][c] * jac[ii][b][c]).sum();
                            q[(3 * i + a, 3 * ii + b)] = kv * jj;
                        }
                    }
                }
            }
            q
        })
    }

    /// Phi_j^T v (3 M_j, ordered centre-major as the weights).
    fn project(&mut self, j: usize, s: &SectionCorrection, v: &DVector<f64>) -> DVector<f64> {
        let f = self.features(j, s);
        let n = self.samples();
        let jac = &self.lin.jac[j];
        let mut u = DMatrix::zeros(n, 3);
        for i in 0..n {
            for k in 0..3 {
                u[(i, k)] = (0..3).map(|a| jac[i][a][k] * v[3 * i + a]).sum::<f64>();
            }
        }
        let p = f.tr_mul(&u);
        DVector::from_fn(3 * f.ncols(), |r, _| p[(r / 3, r % 3)])
    }

    /// Negative log marginal likelihood and posterior mean of the weights (all sections
    /// in order, centre-major) for the sections' length scales, prior sds `sd[j]` and
    /// noise sd `noise`; `None` when not positive definite or not finite.
    pub(super) fn score(
        &mut self,
        sections: &[SectionCorrection],
        sd: &[f64],
        noise: f64,
    ) -> Option<(f64, DVector<f64>)> {
        let s2 = noise * noise;
        let y = self.lin.y.clone();
        let (nll, w) = if self.function_space {
            let rows = y.len();
            let mut k = DMatrix::from_diagonal_element(rows, rows, s2);
            for (j, s) in sections.iter().enumerate() {
                let q = self.q(j, s);
                k += &*q * (sd[j] * sd[j]);
            }
            let ch = k.cholesky()?;
            let alpha = ch.solve(&y);
            let log_det: f64 = 2.0 * ch.l_dirty().diagonal().iter().map(|d| d.ln()).sum::<f64>();
            let nll = 0.5 * (y.dot(&alpha) + log_det);
            let parts: Vec<DVector<f64>> = sections
                .iter()
                .enumerate()
                .map(|(j, s)| self.project(j, s, &alpha) * (sd[j] * sd[j]))
                .collect();
            let w = DVector::from_iterator(
                parts.iter().map(|p| p.len()).sum(),
                parts.iter().flat_map(|p| p.iter().copied()),
            );
            (nll, w)
        } else {
            let columns: Vec<usize> = sections.iter().map(|s| 3 * s.centres.len()).collect();
            let offsets: Vec<usize> = columns
                .iter()
                .scan(0, |o, c| {
                    let here = *o;
                    *o += c;
                    Some(here)
                })
                .collect();
            let p: usize = columns.iter().sum();
            let mut a = DMatrix::zeros(p, p);
            let k = sections.len();
            for j in 0..k {
                for jj in j..k {
                    let b = self.block(j, jj, sections);
                    let (r, c) = (offsets[j], offsets[jj]);
                    a.view_mut((r, c), (columns[j], columns[jj])).copy_from(&*b);
                    if jj != j {
                        a.view_mut((c, r), (columns[jj], columns[j]))
                            .copy_from(&b.transpose());
                    }
                }
            }
            a /= s2;
            let mut log_prior = 0.0;
            for j in 0..k {
                let v = sd[j] * sd[j];
                for i in offsets[j]..offsets[j] + columns[j] {
                    a[(i, i)] += 1.0 / v;
                }
                log_prior += columns[j] as f64 * v.ln();
            }
            let parts: Vec<DVector<f64>> = sections
                .iter()
                .enumerate()
                .map(|(j, s)| self.project(j, s, &y))
                .collect();
            let b = DVector::from_iterator(p, parts.iter().flat_map(|p| p.iter().copied()));
            let ch = a.cholesky()?;
            let w = ch.solve(&b) / s2;
            let fit = y.norm_squared() / s2 - b.dot(&w) / s2;
            let log_det: f64 = 2.0 * ch.l_dirty().diagonal().iter().map(|d| d.ln()).sum::<f64>();
            let nll = 0.5 * (fit + log_det + log_prior + y.len() as f64 * s2.ln());
            (nll, w)
        };
        nll.is_finite().then_some((nll, w))
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::selection::SplitMix;

    /// A random linearised problem of two sections: `n` samples, `m` centres each.
    pub(in crate::robot_fit) fn problem(
        n: usize,
        m: usize,
        rng: &mut SplitMix,
    ) -> (Linearised, Vec<SectionCorrection>) {
        let counts: Vec<Vec<[f64; 3]>> = (0..2)
            .map(|_| (0..n).map(|_| std::array::from_fn(|_| rng.uniform())).collect())
            .collect();
        let jac = (0..2)
            .map(|_| {
                (0..n)
                    .map(|_| std::array::from_fn(|_| std::array::from_fn(|_| rng.normal())))
                    .collect()
            })
            .collect();
        let y = DVector::from_fn(3 * n, |_, _| 1e-3 * rng.normal());
        let sections = counts
            .iter()
            .enumerate()
            .map(|(j, c)| SectionCorrection {
                scale: [1.0; 3],
                sqrt_warp: false,
                centres: c[..m].to_vec(),
                length_scales: [0.3, 0.5 + 0.1 * j as f64, 0.2],
                weight_sd_m: 1e-3,
                weights: vec![[0.0; 3]; m],
            })
            .collect();
        (Linearised { y, jac, counts }, sections)
    }

    /// The two factorisations are the same Gaussian process: equal marginal likelihoods
    /// and posterior means, for fewer and for more residuals than weights, and the cached
    /// pieces give what a fresh evaluation gives after the length scales move and return.
    #[test]
    fn weight_and_function_space_agree() {
        let mut rng = SplitMix(3);
        for (n, m) in [(12, 10), (30, 6)] {
            let (lin, mut sections) = problem(n, m, &mut rng);
            let (sd, noise) = ([2e-3, 0.5e-3], 0.7e-3);
            let mut weight = Evidence::in_space(&lin, 2, false);
            let mut function = Evidence::in_space(&lin, 2, true);
            let (a, wa) = weight.score(&sections, &sd, noise).unwrap();
            let (b, wb) = function.score(&sections, &sd, noise).unwrap();
            assert!((a - b).abs() < 1e-8 * a.abs(), "{n}: {a} vs {b}");
            assert!((&wa - &wb).norm() < 1e-8 * wa.norm(), "{n}: {wa} vs {wb}");
            // move one section's length scales and come back: the caches answer
            sections[1].length_scales[0] = 0.9;
            let (c, _) = weight.score(&sections, &sd, noise).unwrap();
            let (d, _) = function.score(&sections, &sd, noise).unwrap();
            assert!((c - d).abs() < 1e-8 * c.abs() && (c - a).abs() > 1e-6 * a.abs());
            let fresh = Evidence::in_space(&lin, 2, false)
                .score(&sections, &sd, noise)
                .unwrap()
                .0;
            assert!((fresh - c).abs() < 1e-10 * c.abs());
            sections[1].length_scales[0] = 0.3;
            let (e, _) = weight.score(&sections, &sd, noise).unwrap();
            assert_eq!(e, a);
        }
    }
}
