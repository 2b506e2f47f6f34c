//! Cross-validation that cannot leak: every fold fits a fresh model on its training rows
//! only, through [`Learner::fit`], which sees nothing but those rows. Nested
//! cross-validation is the same loop around a learner that itself cross-validates
//! ([`super::Auto`]).

use std::collections::HashMap;

use cable_core::nalgebra::Vector3;
use cable_core::Section;

use super::fit::{tip_of, FamilyFitError, Fitted};
use crate::family::{section_tip_prediction, UncertaintyStatus};

/// Warm starts for iterative fits, by learner name (kernel hyperparameters). A warm
/// start changes where the optimiser begins; the figures of [`super::evaluate`] use cold
/// (data-independent) starts unless asked otherwise, so no fold can inherit anything
/// from rows it must not see.
pub type WarmStart = HashMap<String, [f64; 4]>;

/// Something that fits a model to training rows.
pub trait Learner {
    /// A short name (`poly2`, `kernel`, `auto`, ...).
    fn name(&self) -> String;
    /// Nominal complexity for tie-breaking (number of features).
    fn complexity(&self) -> usize;
    /// Fits to the training rows: counts and observed length changes (m) of `section`.
    fn fit(
        &self,
        section: &Section<f64>,
        counts: &[[f64; 3]],
        observed: &[[f64; 3]],
        warm: &WarmStart,
    ) -> Result<Fitted, FamilyFitError>;
}

impl<L: Learner + ?Sized> Learner for Box<L> {
    fn name(&self) -> String {
        (**self).name()
    }
    fn complexity(&self) -> usize {
        (**self).complexity()
    }
    fn fit(
        &self,
        section: &Section<f64>,
        counts: &[[f64; 3]],
        observed: &[[f64; 3]],
        warm: &WarmStart,
    ) -> Result<Fitted, FamilyFitError> {
        (**self).fit(section, counts, observed, warm)
    }
}

/// A calibration problem: one section and its measured rows.
#[derive(Debug, Clone)]
pub struct Problem {
    /// The section geometry.
    pub section: Section<f64>,
    /// Counts per row.
    pub counts: Vec<[f64; 3]>,
    /// Observed length changes of the measured shape per row (eqs. 5.20-5.22), m.
    pub observed: Vec<[f64; 3]>,
    /// Tip of the measured shape per row, m.
    pub tips: Vec<Vector3<f64>>,
    /// Row labels (the data's `row` column).
    pub rows: Vec<usize>,
}

impl Problem {
    /// A problem from counts and observed length changes (the tips follow).
    pub fn new(
        section: Section<f64>,
        counts: Vec<[f64; 3]>,
        observed: Vec<[f64; 3]>,
        rows: Vec<usize>,
    ) -> Option<Self> {
        let tips = observed
            .iter()
            .map(|o| tip_of(&section, *o))
            .collect::<Option<Vec<_>>>()?;
        Some(Self {
            section,
            counts,
            observed,
            tips,
            rows,
        })
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.counts.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.counts.is_empty()
    }

    /// The rows `idx` as a new problem.
    pub fn subset(&self, idx: &[usize]) -> Problem {
        Problem {
            section: self.section,
            counts: idx.iter().map(|&i| self.counts[i]).collect(),
            observed: idx.iter().map(|&i| self.observed[i]).collect(),
            tips: idx.iter().map(|&i| self.tips[i]).collect(),
            rows: idx.iter().map(|&i| self.rows[i]).collect(),
        }
    }
}

/// A deterministic generator (SplitMix64) for fold assignment.
#[derive(Debug, Clone)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in \[0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// Leave-one-out folds.
pub fn loo_folds(n: usize) -> Vec<Vec<usize>> {
    (0..n).map(|i| vec![i]).collect()
}

/// k folds of a random permutation (seeded), sizes differing by at most one.
pub fn kfold(n: usize, k: usize, seed: u64) -> Vec<Vec<usize>> {
    let mut p: Vec<usize> = (0..n).collect();
    let mut rng = SplitMix(seed ^ 0x5EED_CAB1E);
    for i in (1..n).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        p.swap(i, j);
    }
    let k = k.clamp(1, n.max(1));
    let mut folds = vec![Vec::new(); k];
    for (pos, &i) in p.iter().enumerate() {
        folds[pos % k].push(i);
    }
    for f in &mut folds {
        f.sort_unstable();
    }
    folds
}

/// One held-out row.
#[derive(Debug, Clone, PartialEq)]
pub struct HeldOut {
    /// Index of the row in the problem.
    pub index: usize,
    /// Tip error predicted - measured (m); `None` when the prediction has no shape or the
    /// fold's fit failed.
    pub error: Option<Vector3<f64>>,
    /// The predicted observed length changes l1, l2, l3 (m), when the fold's fit
    /// succeeded.
    pub observed: Option<[f64; 3]>,
    /// Predicted tip covariance (m²) when bounded.
    pub covariance: Option<[[f64; 3]; 3]>,
    /// Status of the covariance.
    pub status: Option<UncertaintyStatus>,
    /// Whether the row was outside the fold model's data ([`crate::family::Assessment`]).
    pub extrapolated: bool,
}

impl HeldOut {
    /// |error| (m).
    pub fn tip_error(&self) -> Option<f64> {
        self.error.map(|e| e.norm())
    }

    /// e^T C^-1 e, when bounded.
    pub fn mahalanobis_squared(&self) -> Option<f64> {
        let (e, c) = (self.error?, self.covariance?);
        let c = nalgebra::Matrix3::from_fn(|i, j| c[i][j]);
        // e^T C^-1 e = |L^-1 e|² with C = L L^T
        let l = nalgebra::Cholesky::new(c)?;
        Some(l.l_dirty().solve_lower_triangular(&e)?.norm_squared())
    }
}

/// Held-out predictions of a cross-validation, one per row.
#[derive(Debug, Clone, PartialEq)]
pub struct CvResult {
    /// Per row, in problem order.
    pub held_out: Vec<HeldOut>,
    /// Fold fits that failed (their rows have no error).
    pub failed_folds: usize,
}

/// The squared error (m²) charged for a held-out row without a prediction when
/// candidates are compared: 1 m, several times the length of any section.
pub const MISSING_PENALTY_M2: f64 = 1.0;

/// The 68% point of chi-squared with 3 degrees of freedom.
pub const CHI2_3_68: f64 = 3.5267;

/// Summary figures of a cross-validation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CvSummary {
    /// Rows scored.
    pub rows: usize,
    /// Rows without a prediction (failed fold, or a predicted shape that is not
    /// physical, arc length <= 0); `rms` and `median` are over the others.
    pub missing: usize,
    /// RMS tip error (m).
    pub rms: f64,
    /// Median tip error (m).
    pub median: f64,
    /// Fraction of rows with bounded covariance and e^T C^-1 e <= 3.53.
    pub chi2_68: f64,
    /// Per-axis fraction with |e_k| <= sqrt(C_kk).
    pub axis_1sd: [f64; 3],
    /// Rows whose covariance was unbounded or unavailable.
    pub unbounded: usize,
    /// Rows flagged as extrapolation by their fold's model.
    pub extrapolated: usize,
}

impl CvResult {
    /// The summary figures.
    pub fn summary(&self) -> CvSummary {
        let n = self.held_out.len();
        let errs: Vec<f64> = self.held_out.iter().filter_map(HeldOut::tip_error).collect();
        let missing = n - errs.len();
        let rms = if errs.is_empty() {
            f64::NAN
        } else {
            (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt()
        };
        let mut bounded = 0usize;
        let mut inside = 0usize;
        let mut axis = [0usize; 3];
        for h in &self.held_out {
            if let (Some(e), Some(c), Some(m2)) = (h.error, h.covariance, h.mahalanobis_squared()) {
                bounded += 1;
                if m2 <= CHI2_3_68 {
                    inside += 1;
                }
                for k in 0..3 {
                    if e[k].abs() <= c[k][k].sqrt() {
                        axis[k] += 1;
                    }
                }
            }
        }
        let frac = |c: usize| {
            if bounded > 0 {
                c as f64 / bounded as f64
            } else {
                f64::NAN
            }
        };
        CvSummary {
            rows: n,
            missing,
            rms,
            median: median(errs),
            chi2_68: frac(inside),
            axis_1sd: axis.map(frac),
            unbounded: self
                .held_out
                .iter()
                .filter(|h| h.error.is_some() && h.covariance.is_none())
                .count(),
            extrapolated: self.held_out.iter().filter(|h| h.extrapolated).count(),
        }
    }

    /// Per-row squared tip errors (m²), [`MISSING_PENALTY_M2`] where there is no
    /// prediction.
    pub fn squared_errors(&self) -> Vec<f64> {
        self.held_out
            .iter()
            .map(|h| h.tip_error().map_or(MISSING_PENALTY_M2, |e| e * e))
            .collect()
    }
}

/// The median (NaN for none).
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Cross-validates `learner` on `problem` over `folds` (each a list of held-out row
/// indices; rows in no fold are not scored). The model of a fold is fitted on the
/// complement of the fold and nothing else. Each fold is reported to the
/// [`super::progress`] scope; once it asks to stop, the remaining folds count as
/// failed.
pub fn cross_validate(
    learner: &dyn Learner,
    problem: &Problem,
    folds: &[Vec<usize>],
    warm: &WarmStart,
) -> CvResult {
    let n = problem.len();
    let mut held_out: Vec<HeldOut> = (0..n)
        .map(|index| HeldOut {
            index,
            error: None,
            observed: None,
            covariance: None,
            status: None,
            extrapolated: false,
        })
        .collect();
    let mut failed = 0;
    let mut in_fold = vec![false; n];
    for (f, fold) in folds.iter().enumerate() {
        if super::progress::cancelled() {
            // the caller (`select_section`) reports the cancellation
            failed += folds.len() - f;
            break;
        }
        super::progress::fold(f + 1, folds.len());
        in_fold.iter_mut().for_each(|f| *f = false);
        for &i in fold {
            in_fold[i] = true;
        }
        let train: Vec<usize> = (0..n).filter(|&i| !in_fold[i]).collect();
        let counts: Vec<[f64; 3]> = train.iter().map(|&i| problem.counts[i]).collect();
        let observed: Vec<[f64; 3]> = train.iter().map(|&i| problem.observed[i]).collect();
        let fitted = match learner.fit(&problem.section, &counts, &observed, warm) {
            Ok(f) => f,
            Err(_) => {
                failed += 1;
                continue;
            }
        };
        for &i in fold {
            let h = &mut held_out[i];
            h.extrapolated = fitted.model.assess(problem.counts[i]).extrapolates();
            h.observed = Some(fitted.model.observed(problem.counts[i]));
            if let Ok(t) = section_tip_prediction(&problem.section, &fitted.model, problem.counts[i]) {
                h.error = Some(t.tip - problem.tips[i]);
                h.status = Some(t.status);
                if t.status == UncertaintyStatus::Bounded {
                    h.covariance = Some(std::array::from_fn(|a| {
                        std::array::from_fn(|b| t.covariance[(a, b)])
                    }));
                }
            }
        }
    }
    CvResult {
        held_out,
        failed_folds: failed,
    }
}

/// RMS over repeated k-fold cross-validation: one RMS per seed.
pub fn repeated_kfold(
    learner: &dyn Learner,
    problem: &Problem,
    k: usize,
    seeds: &[u64],
    warm: &WarmStart,
) -> Vec<CvResult> {
    seeds
        .iter()
        .enumerate()
        .map(|(r, &s)| {
            super::progress::stage(super::progress::Stage::KFold {
                repeat: r + 1,
                repeats: seeds.len(),
            });
            cross_validate(learner, problem, &kfold(problem.len(), k, s), warm)
        })
        .collect()
}

/// Mean and sample standard deviation.
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let sd = if v.len() > 1 {
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, sd)
}
