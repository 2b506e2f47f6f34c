//! Model families and their selection by cross-validated tip error.
//!
//! * [`Family`]: the candidate families (the thesis' 27-term model, reduced polynomial
//!   bases, ridge with a cross-validated penalty, a cubic predicting the polar form of the
//!   shape, the kernel model with fitted length scales, optionally on square-root-warped
//!   counts). Each fits to a [`crate::family::BasisModel`] that `cable-core` evaluates
//!   without allocation, with a predictive covariance; `cable_io::basis_entry` is its
//!   calibration-file form.
//! * [`cross_validate`], [`kfold`], [`loo_folds`]: held-out tip errors and uncertainty
//!   calibration; every fold refits from its own training rows ([`cv`]).
//! * [`Auto`]: selection by inner repeated 5-fold cross-validation of the tip error (the
//!   least complex family within 1% of the best); a [`Learner`] itself, so nested
//!   cross-validation of the whole procedure is `cross_validate(&Auto, ...)`.
//! * [`evaluate`], [`compare`]: the figures of the issue per family: leave-one-out and
//!   repeated k-fold tip RMS, median, the rows that dominate, calibration of the
//!   covariances.
//!
//! All fits are in observed-length space (l1, l2, l3 of eqs. 5.20-5.22): every fitter
//! here is equivariant under linear maps of the outputs (the same least-squares design
//! or one shared kernel for all outputs, with the output covariance estimated, not
//! assumed), so this is the same as fitting the shape (s - L0, u_x, u_y) or the thesis'
//! (c, l1, l2, l3). The exception is the polar family, whose outputs are a non-linear
//! function of the shape.
//!
//! Every family but `thesis27` clamps counts to the training range before evaluating
//! its features (and flags them as extrapolation): constant extrapolation never hurt a
//! held-out figure and stops cubic blow-ups just outside the data.

pub mod cv;
pub mod fit;
pub mod gp;
pub mod progress;
pub mod report;

#[cfg(test)]
mod tests;

use cable_core::Section;

pub use cv::{
    cross_validate, kfold, loo_folds, mean_sd, median, repeated_kfold, CvResult, CvSummary, HeldOut, Learner,
    Problem, SplitMix, WarmStart, CHI2_3_68,
};
pub use fit::{
    fit_kernel, fit_kernel_with, fit_monomials, tip_of, FamilyFitError, FitInfo, Fitted, MonomialSpec,
};
pub use gp::Search;
pub use report::{select_section, Scored, SectionSelection, SelectionOptions};

use crate::family::{MonomialBasis, Warp};
use crate::Result;
use cable_io::dataset::SpatialData;

/// A candidate model family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Family {
    /// The thesis' 27-term tensor quadratic (eq. 5.38), least squares, with a predictive
    /// covariance: the model of `cable_core::Poly27` (and `calibrate::fit_poly27`, the
    /// same monomials and rank rule), named `thesis27` in reports, files and on the
    /// command line (`poly27` there is the covariance-free coefficient form).
    Poly27,
    /// All monomials of total degree <= d (1 to 4), least squares.
    Poly(u8),
    /// The 27-term basis with a ridge penalty chosen by leave-one-out tip error.
    Ridge27,
    /// Total degree d with a ridge penalty chosen by leave-one-out tip error.
    RidgePoly(u8),
    /// The kernel model (Gaussian process, ARD length scales by marginal likelihood).
    Kernel(Warp),
    /// Total degree d, least squares, predicting the polar outputs
    /// (s - L0, phi, sqrt(phi) (cos, sin) theta) of [`crate::family::Output::Polar`].
    PolarPoly(u8),
}

impl Family {
    /// The default candidates of [`Auto`].
    pub fn defaults() -> Vec<Family> {
        vec![
            Family::Poly27,
            Family::Poly(1),
            Family::Poly(2),
            Family::Poly(3),
            Family::Ridge27,
            Family::RidgePoly(3),
            Family::PolarPoly(3),
            Family::Kernel(Warp::Identity),
            Family::Kernel(Warp::Sqrt),
        ]
    }

    /// The name used in reports and on the command line.
    pub fn name(&self) -> String {
        match self {
            Family::Poly27 => "thesis27".into(),
            Family::Poly(d) => format!("poly{d}"),
            Family::Ridge27 => "ridge27".into(),
            Family::RidgePoly(d) => format!("ridge{d}"),
            Family::Kernel(Warp::Identity) => "kernel".into(),
            Family::Kernel(Warp::Sqrt) => "kernel_sqrt".into(),
            Family::PolarPoly(d) => format!("polar{d}"),
        }
    }

    /// The family of a name ([`Family::name`]).
    pub fn parse(name: &str) -> Option<Family> {
        let deg = |s: &str| s.parse::<u8>().ok().filter(|d| (1..=4).contains(d));
        Some(match name {
            "thesis27" => Family::Poly27,
            "ridge27" => Family::Ridge27,
            "kernel" => Family::Kernel(Warp::Identity),
            "kernel_sqrt" => Family::Kernel(Warp::Sqrt),
            _ => {
                if let Some(d) = name.strip_prefix("poly") {
                    Family::Poly(deg(d)?)
                } else if let Some(d) = name.strip_prefix("ridge") {
                    Family::RidgePoly(deg(d)?)
                } else if let Some(d) = name.strip_prefix("polar") {
                    Family::PolarPoly(deg(d)?)
                } else {
                    return None;
                }
            }
        })
    }
}

impl Learner for Family {
    fn name(&self) -> String {
        Family::name(self)
    }

    fn complexity(&self) -> usize {
        match self {
            Family::Poly27 | Family::Ridge27 => 27,
            Family::Poly(d) | Family::RidgePoly(d) | Family::PolarPoly(d) => {
                MonomialBasis::total_degree(*d).map_or(0, |b| b.len)
            }
            Family::Kernel(_) => crate::family::MAX_TERMS,
        }
    }

    /// Fits the family. A kernel fit with a warm start for its name begins the
    /// hyperparameter search there; without one it starts from two fixed,
    /// data-independent points.
    fn fit(
        &self,
        section: &Section<f64>,
        counts: &[[f64; 3]],
        observed: &[[f64; 3]],
        warm: &WarmStart,
    ) -> std::result::Result<Fitted, FamilyFitError> {
        let name = Family::name(self);
        let degree = |d: u8| MonomialBasis::total_degree(d).expect("degree 1 to 4");
        // Every family but the thesis' own clamps counts to the training range
        // ([`crate::family::BasisModel::clamp`]): it never hurt a held-out figure and it
        // stops polynomial blow-ups just outside the data (middle section, 5-fold:
        // poly3 17.9 +- 3.7 mm unclamped, 16.3 +- 0.7 mm clamped).
        let spec = |basis, ridge, clamp, polar| MonomialSpec {
            basis,
            warp: Warp::Identity,
            ridge,
            clamp,
            polar,
        };
        let t27 = MonomialBasis::tensor27();
        let fit = |s: MonomialSpec| fit_monomials(&name, section, counts, observed, &s);
        match *self {
            Family::Poly27 => fit(spec(t27, None, false, false)),
            Family::Poly(d) => fit(spec(degree(d), None, true, false)),
            Family::Ridge27 => fit(spec(t27, Some(None), true, false)),
            Family::RidgePoly(d) => fit(spec(degree(d), Some(None), true, false)),
            Family::PolarPoly(d) => fit(spec(degree(d), None, true, true)),
            Family::Kernel(w) => fit_kernel(
                &name,
                section,
                counts,
                observed,
                w,
                warm.get(&name).copied(),
                true,
            ),
        }
    }
}

/// How [`Auto`] picks among candidates scored by inner cross-validation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SelectionRule {
    /// The smallest cross-validated tip RMS.
    MinRms,
    /// The least complex candidate whose mean squared tip error exceeds the best one's
    /// by at most one standard error of the paired per-row differences.
    OneStandardError,
    /// The least complex candidate whose tip RMS is within this fraction of the best
    /// (0.01: a more complex family must be at least 1% better to be chosen); among
    /// equally complex ones, the better.
    Parsimonious(f64),
}

/// One candidate's inner cross-validation score.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CandidateScore {
    /// Family name.
    pub family: String,
    /// Tip RMS over all inner folds and repeats (m); infinite when a fold failed.
    pub rms: f64,
    /// Standard error of the mean squared error difference to the best candidate (m²).
    pub se_to_best: f64,
    /// Nominal complexity.
    pub complexity: usize,
}

/// The outcome of a selection.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Scores in candidate order.
    pub scores: Vec<CandidateScore>,
    /// Index of the chosen candidate.
    pub chosen: usize,
}

/// Model selection by inner repeated k-fold cross-validation of the tip error.
#[derive(Debug, Clone, PartialEq)]
pub struct Auto<L = Family> {
    /// Candidates.
    pub candidates: Vec<L>,
    /// Inner folds.
    pub k: usize,
    /// Seeds of the inner repeats.
    pub seeds: Vec<u64>,
    /// The rule.
    pub rule: SelectionRule,
}

impl Default for Auto {
    fn default() -> Self {
        Self {
            candidates: Family::defaults(),
            k: 5,
            seeds: vec![1, 2],
            rule: SelectionRule::Parsimonious(0.01),
        }
    }
}

impl<L: Learner> Auto<L> {
    /// Scores every candidate on `problem` and picks one.
    pub fn select(&self, problem: &Problem, warm: &WarmStart) -> Selection {
        let per_row: Vec<Vec<f64>> = self
            .candidates
            .iter()
            .map(|c| mean_squared_errors(&repeated_kfold(c, problem, self.k, &self.seeds, warm)))
            .collect();
        self.choose(&per_row)
    }

    /// Picks among the candidates given, per candidate, the held-out squared tip error of
    /// every row (m², [`mean_squared_errors`]), by [`Auto::rule`].
    pub fn choose(&self, per_row: &[Vec<f64>]) -> Selection {
        let n = per_row.first().map_or(0, Vec::len).max(1);
        let mse: Vec<f64> = per_row.iter().map(|v| v.iter().sum::<f64>() / n as f64).collect();
        let best = (0..mse.len())
            .min_by(|&a, &b| {
                mse[a].total_cmp(&mse[b]).then(
                    self.candidates[a]
                        .complexity()
                        .cmp(&self.candidates[b].complexity()),
                )
            })
            .unwrap_or(0);
        let se: Vec<f64> = per_row
            .iter()
            .map(|v| {
                let d: Vec<f64> = v.iter().zip(&per_row[best]).map(|(a, b)| a - b).collect();
                if d.iter().any(|x| !x.is_finite()) {
                    return f64::INFINITY;
                }
                mean_sd(&d).1 / (n as f64).sqrt()
            })
            .collect();
        let chosen = match self.rule {
            SelectionRule::MinRms => best,
            SelectionRule::Parsimonious(tol) => (0..mse.len())
                .filter(|&c| mse[c].is_finite() && mse[c].sqrt() <= (1.0 + tol) * mse[best].sqrt())
                .min_by(|&a, &b| {
                    let (ca, cb) = (self.candidates[a].complexity(), self.candidates[b].complexity());
                    ca.cmp(&cb).then(mse[a].total_cmp(&mse[b]))
                })
                .unwrap_or(best),
            SelectionRule::OneStandardError => (0..mse.len())
                .filter(|&c| mse[c].is_finite() && mse[c] - mse[best] <= se[c])
                .min_by(|&a, &b| {
                    let (ca, cb) = (self.candidates[a].complexity(), self.candidates[b].complexity());
                    ca.cmp(&cb).then(mse[a].total_cmp(&mse[b]))
                })
                .unwrap_or(best),
        };
        Selection {
            scores: self
                .candidates
                .iter()
                .enumerate()
                .map(|(i, c)| CandidateScore {
                    family: c.name(),
                    rms: mse[i].sqrt(),
                    se_to_best: se[i],
                    complexity: c.complexity(),
                })
                .collect(),
            chosen,
        }
    }
}

/// Per row, the squared held-out tip error (m²) averaged over cross-validation runs
/// ([`CvResult::squared_errors`]: a row without a prediction is charged
/// [`cv::MISSING_PENALTY_M2`]).
pub fn mean_squared_errors(runs: &[CvResult]) -> Vec<f64> {
    let n = runs.first().map_or(0, |r| r.held_out.len());
    let mut acc = vec![0.0; n];
    for r in runs {
        for (a, e) in acc.iter_mut().zip(r.squared_errors()) {
            *a += e / runs.len() as f64;
        }
    }
    acc
}

impl<L: Learner> Learner for Auto<L> {
    fn name(&self) -> String {
        "auto".into()
    }

    fn complexity(&self) -> usize {
        self.candidates.iter().map(|c| c.complexity()).max().unwrap_or(0)
    }

    /// Selects on these rows only (inner cross-validation), then fits the chosen family
    /// to all of them.
    fn fit(
        &self,
        section: &Section<f64>,
        counts: &[[f64; 3]],
        observed: &[[f64; 3]],
        warm: &WarmStart,
    ) -> std::result::Result<Fitted, FamilyFitError> {
        let rows = (1..=counts.len()).collect();
        let problem = Problem::new(*section, counts.to_vec(), observed.to_vec(), rows).ok_or(
            FamilyFitError::Numerical {
                family: "auto".into(),
                what: "a training row has no physical shape",
            },
        )?;
        let sel = self.select(&problem, warm);
        self.candidates[sel.chosen].fit(section, counts, observed, warm)
    }
}

/// The calibration problem of a spatial data set on `section`.
pub fn problem_from_data(section: &Section<f64>, data: &SpatialData) -> Result<Problem> {
    if !cable_core::fit::counts_vary(&data.sigma) {
        return Err(crate::Error::Fit {
            context: data.source.clone(),
            source: cable_core::FitError::NothingDetermined { rows: data.len() },
        });
    }
    let mut observed = Vec::with_capacity(data.len());
    let mut tips = Vec::with_capacity(data.len());
    for i in 0..data.len() {
        let arc = data.arc(i, section)?;
        observed.push(section.observed_lengths(&arc));
        tips.push(arc.tip());
    }
    Ok(Problem {
        section: *section,
        counts: data.sigma.clone(),
        observed,
        tips,
        rows: data.row.clone(),
    })
}

/// A row's share of a cross-validated squared tip error.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DominantRow {
    /// The data's row label.
    pub row: usize,
    /// Held-out tip error (m).
    pub tip_error: f64,
    /// Fraction of the total squared error.
    pub share: f64,
    /// Leverage of the row in the fit on all rows.
    pub leverage: f64,
    /// Cook's distance of the row in the fit on all rows (its influence on the fit).
    pub cooks_distance: f64,
}

/// The figures of one family on one problem.
#[derive(Debug, Clone)]
pub struct FamilyReport {
    /// Family (learner) name.
    pub family: String,
    /// The fit on all rows, or why it failed.
    pub fit: std::result::Result<Fitted, FamilyFitError>,
    /// Training tip RMS (m).
    pub train_rms: Option<f64>,
    /// Leave-one-out, when requested.
    pub loo: Option<CvSummary>,
    /// Repeated k-fold, one summary per seed.
    pub kfold: Vec<CvSummary>,
    /// Per row, the k-fold squared tip error averaged over seeds (m²,
    /// [`mean_squared_errors`]): what [`Auto::choose`] compares.
    pub kfold_squared_errors: Vec<f64>,
    /// Leave-one-out RMS per thesis output (c, l1, l2, l3; m, eqs. 5.23-5.25) over the
    /// rows with a prediction, when leave-one-out was run.
    pub loo_output_rms: Option<[f64; 4]>,
    /// Rows with the largest share of the leave-one-out (else first k-fold) squared
    /// error, largest first.
    pub dominant_rows: Vec<DominantRow>,
    /// Cook's distance of each row in the fit on all rows (observed-length space,
    /// Mahalanobis in the fitted noise), in problem order.
    pub cooks_distance: Vec<f64>,
}

impl FamilyReport {
    /// The `k` rows with the largest Cook's distance in the fit on all rows, largest
    /// first, as (row label of `problem`, Cook's distance, leverage).
    pub fn influential_rows(&self, problem: &Problem, k: usize) -> Vec<(usize, f64, f64)> {
        let Ok(fit) = &self.fit else {
            return Vec::new();
        };
        let mut idx: Vec<usize> = (0..self.cooks_distance.len())
            .filter(|&i| self.cooks_distance[i].is_finite())
            .collect();
        idx.sort_by(|&a, &b| self.cooks_distance[b].total_cmp(&self.cooks_distance[a]));
        idx.into_iter()
            .take(k)
            .map(|i| (problem.rows[i], self.cooks_distance[i], fit.info.leverage[i]))
            .collect()
    }

    /// Mean and standard deviation over seeds of the k-fold tip RMS (m).
    pub fn kfold_rms(&self) -> Option<(f64, f64)> {
        (!self.kfold.is_empty()).then(|| mean_sd(&self.kfold.iter().map(|s| s.rms).collect::<Vec<_>>()))
    }
}

/// What [`evaluate`] computes.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// Leave-one-out.
    pub loo: bool,
    /// Folds of the repeated k-fold.
    pub k: usize,
    /// Seeds of the repeated k-fold (none: skip).
    pub seeds: Vec<u64>,
    /// Number of dominant rows to name.
    pub dominant: usize,
    /// Warm-start the folds' kernel fits from the fit on all rows (faster; the held-out
    /// row then influences where a fold's search begins, though not, in the tests, where
    /// it ends). Off by default.
    pub warm_start: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            loo: true,
            k: 5,
            seeds: vec![1, 2, 3, 4, 5],
            dominant: 5,
            warm_start: false,
        }
    }
}

/// Warm starts from fits on all rows of `problem`: the kernel hyperparameters of every
/// kernel family among `families`.
pub fn warm_starts(problem: &Problem, families: &[Family]) -> WarmStart {
    let mut w = WarmStart::new();
    for f in families {
        if let Family::Kernel(_) = f {
            if let Ok(fit) = f.fit(
                &problem.section,
                &problem.counts,
                &problem.observed,
                &WarmStart::new(),
            ) {
                if let Some(k) = fit.info.kernel {
                    w.insert(Family::name(f), k.theta);
                }
            }
        }
    }
    w
}

fn cooks(fit: &Fitted) -> Vec<f64> {
    let k = fit.model.output.len();
    let Some(l) = nalgebra::Cholesky::new(nalgebra::DMatrix::from_fn(k, k, |i, j| fit.model.noise[i][j]))
    else {
        return vec![f64::NAN; fit.info.rows];
    };
    let inv = l.inverse();
    let p = fit.info.effective_parameters.max(1.0);
    fit.info
        .residuals
        .iter()
        .zip(&fit.info.leverage)
        .map(|(e, &h)| {
            let mut m = 0.0;
            for a in 0..k {
                for b in 0..k {
                    m += e[a] * inv[(a, b)] * e[b];
                }
            }
            m * h / (p * (1.0 - h).powi(2).max(1e-300))
        })
        .collect()
}

/// RMS per thesis output (c, l1, l2, l3; m) of held-out predictions against the
/// measured shapes' outputs (eqs. 5.23-5.25), over the rows with a prediction.
pub fn output_rms(problem: &Problem, cv: &CvResult) -> Option<[f64; 4]> {
    let split = |o: [f64; 3]| {
        problem
            .section
            .split_compression(o)
            .ok()
            .map(|a| [a.compression, a.modeled[0], a.modeled[1], a.modeled[2]])
    };
    let mut ss = [0.0; 4];
    let mut n = 0usize;
    for h in &cv.held_out {
        let (Some(p), Some(m)) = (h.observed.and_then(split), split(problem.observed[h.index])) else {
            continue;
        };
        for k in 0..4 {
            ss[k] += (p[k] - m[k]).powi(2);
        }
        n += 1;
    }
    (n > 0).then(|| ss.map(|v| (v / n as f64).sqrt()))
}

/// The figures of `learner` on `problem`: fit on all rows, leave-one-out and repeated
/// k-fold cross-validation (each fold refitted, hyperparameters included).
pub fn evaluate(
    learner: &dyn Learner,
    problem: &Problem,
    options: &EvalOptions,
    warm: &WarmStart,
) -> FamilyReport {
    let fit = learner.fit(&problem.section, &problem.counts, &problem.observed, warm);
    let train_rms = fit.as_ref().ok().and_then(|f| {
        let mut ss = 0.0;
        for i in 0..problem.len() {
            let o = f.model.observed(problem.counts[i]);
            ss += (tip_of(&problem.section, o)? - problem.tips[i]).norm_squared();
        }
        Some((ss / problem.len() as f64).sqrt())
    });
    let loo_result = options.loo.then(|| {
        progress::stage(progress::Stage::LeaveOneOut);
        cross_validate(learner, problem, &loo_folds(problem.len()), warm)
    });
    let kf = repeated_kfold(learner, problem, options.k, &options.seeds, warm);
    let cooks_distance = fit.as_ref().map_or_else(|_| Vec::new(), cooks);
    let source = loo_result.as_ref().or(kf.first());
    let dominant_rows = match source {
        Some(r) => {
            let sq = r.squared_errors();
            let total: f64 = sq.iter().filter(|v| v.is_finite()).sum();
            let mut idx: Vec<usize> = (0..sq.len()).collect();
            idx.sort_by(|&a, &b| sq[b].total_cmp(&sq[a]));
            idx.into_iter()
                .take(options.dominant)
                .map(|i| DominantRow {
                    row: problem.rows[i],
                    tip_error: sq[i].sqrt(),
                    share: sq[i] / total,
                    leverage: fit.as_ref().map_or(f64::NAN, |f| f.info.leverage[i]),
                    cooks_distance: cooks_distance.get(i).copied().unwrap_or(f64::NAN),
                })
                .collect()
        }
        None => Vec::new(),
    };
    FamilyReport {
        family: learner.name(),
        fit,
        train_rms,
        loo: loo_result.as_ref().map(CvResult::summary),
        kfold: kf.iter().map(CvResult::summary).collect(),
        kfold_squared_errors: mean_squared_errors(&kf),
        loo_output_rms: loo_result.as_ref().and_then(|r| output_rms(problem, r)),
        dominant_rows,
        cooks_distance,
    }
}

/// [`evaluate`] for each family (with warm starts from the fits on all rows when
/// `options.warm_start`).
pub fn compare(families: &[Family], problem: &Problem, options: &EvalOptions) -> Vec<FamilyReport> {
    let warm = if options.warm_start {
        warm_starts(problem, families)
    } else {
        WarmStart::new()
    };
    families
        .iter()
        .map(|f| evaluate(f, problem, options, &warm))
        .collect()
}
