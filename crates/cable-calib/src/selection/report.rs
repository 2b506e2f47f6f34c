//! One section's calibration by model selection, as `cable-cli fit --model auto` and
//! `cable.fit_section` run it: every candidate family fitted on all rows and
//! cross-validated ([`evaluate`]), the best by repeated k-fold tip error chosen
//! ([`Auto::choose`]), its calibration-file entry and the machine-readable report.

use cable_core::{CalibratedSection, CountModel, Section};
use serde_json::{json, Value};

use super::{
    evaluate, output_rms, problem_from_data, progress, Auto, CvResult, EvalOptions, Family, FamilyReport,
    Fitted, HeldOut, Problem, SelectionRule, WarmStart,
};
use crate::family::Basis;
use crate::{Error, Result};
use cable_io::basis_entry::FamilySummary;
use cable_io::calibration::{ModelEntry, SectionEntry};
use cable_io::dataset::SpatialData;

/// How many rows of largest influence (Cook's distance) the reports name.
pub const INFLUENTIAL_ROWS: usize = 5;

/// What [`select_section`] does.
#[derive(Debug, Clone, PartialEq)]
pub struct SelectionOptions {
    /// The candidates (one: just fit and cross-validate it).
    pub families: Vec<Family>,
    /// Folds of the repeated k-fold cross-validation.
    pub folds: usize,
    /// Repeats (seeds 1..=repeats) of the k-fold cross-validation.
    pub repeats: usize,
    /// Leave-one-out too (one refit per row).
    pub loo: bool,
    /// A more complex family must beat a simpler one by more than this fraction of the
    /// k-fold tip RMS to be chosen ([`SelectionRule::Parsimonious`]).
    pub parsimony: f64,
}

impl Default for SelectionOptions {
    fn default() -> Self {
        Self {
            families: Family::defaults(),
            folds: 5,
            repeats: 5,
            loo: true,
            parsimony: 0.01,
        }
    }
}

/// One candidate's fit and held-out figures.
#[derive(Debug, Clone)]
pub struct Scored {
    /// The family.
    pub family: Family,
    /// Its fit on all rows and cross-validation.
    pub report: FamilyReport,
    /// Training RMS per thesis output c, l1, l2, l3 (m).
    pub train_outputs: Option<[f64; 4]>,
}

impl Scored {
    /// The summary stored in the calibration file.
    pub fn summary(&self, data: &str) -> FamilySummary {
        let info = self.report.fit.as_ref().map(|f| &f.info).ok();
        FamilySummary {
            data: data.to_string(),
            rows: info.map_or(0, |i| i.rows),
            rank: info.map_or(0, |i| i.rank),
            condition_number: info.map_or(f64::NAN, |i| i.condition_number),
            effective_parameters: info.map_or(f64::NAN, |i| i.effective_parameters),
            penalty: info.and_then(|i| i.penalty),
            tip_rms_m: self.report.train_rms,
            tip_cv_rms_m: self.report.loo.map(|l| l.rms),
            tip_cv_median_m: self.report.loo.map(|l| l.median),
            tip_kfold_rms_m: self.report.kfold_rms().map(|(m, sd)| [m, sd]),
        }
    }

    /// The `models` entry of the report (keys in metres, `null` where not computed).
    pub fn to_json(&self, problem: &Problem, chosen: bool) -> Value {
        let r = &self.report;
        let info = r.fit.as_ref().ok().map(|f| &f.info);
        let held = r.loo.or(r.kfold.first().copied());
        json!({
            "family": r.family,
            "chosen": chosen,
            "error": r.fit.as_ref().err().map(|e| e.to_string()),
            "terms": info.map(|i| i.terms),
            "effective_parameters": info.map(|i| i.effective_parameters),
            "tip_rms_m": r.train_rms,
            "tip_cv_rms_m": r.loo.map(|l| l.rms),
            "tip_cv_median_m": r.loo.map(|l| l.median),
            "tip_kfold_rms_m": r.kfold_rms().map(|(m, _)| m),
            "tip_kfold_rms_sd_m": r.kfold_rms().map(|(_, sd)| sd),
            "chi2_68": held.map(|l| l.chi2_68),
            "axis_1sd": held.map(|l| l.axis_1sd),
            "extrapolated_rows": held.map(|l| l.extrapolated),
            "dominant_rows": r.dominant_rows.iter().map(|d| json!({
                "row": d.row,
                "tip_cv_error_m": d.tip_error,
                "share": d.share,
                "leverage": d.leverage,
                "cooks_distance": d.cooks_distance,
            })).collect::<Vec<_>>(),
            "influential_rows": r.influential_rows(problem, INFLUENTIAL_ROWS).iter().map(|&(row, d, h)| json!({
                "row": row,
                "cooks_distance": d,
                "leverage": h,
            })).collect::<Vec<_>>(),
        })
    }
}

/// The outcome of [`select_section`].
#[derive(Debug, Clone)]
pub struct SectionSelection {
    /// The problem (rows, measured shapes).
    pub problem: Problem,
    /// Every candidate, in the order of [`SelectionOptions::families`].
    pub scored: Vec<Scored>,
    /// Index of the chosen candidate (its fit succeeded).
    pub chosen: usize,
    /// The options used.
    pub options: SelectionOptions,
}

/// Fits and cross-validates every family of `options` on `data`, and chooses one.
/// Each family, stage and fold is reported to the [`super::progress`] scope; once it
/// asks to stop, this returns [`Error::Cancelled`] within a fold.
pub fn select_section(
    section: &Section<f64>,
    data: &SpatialData,
    label: &str,
    options: &SelectionOptions,
) -> Result<SectionSelection> {
    let fail = |message: String| Error::Selection {
        context: label.to_string(),
        message,
    };
    if options.families.is_empty() {
        return Err(fail("no candidate families".into()));
    }
    if options.folds < 2 || options.repeats < 1 {
        return Err(fail(format!(
            "folds must be >= 2 and repeats >= 1 (got {} and {})",
            options.folds, options.repeats
        )));
    }
    let problem = problem_from_data(section, data)?;
    if problem.len() < options.folds {
        return Err(fail(format!(
            "{} rows, fewer than the {} folds",
            problem.len(),
            options.folds
        )));
    }
    let eval = EvalOptions {
        loo: options.loo,
        k: options.folds,
        seeds: (1..=options.repeats as u64).collect(),
        dominant: 5,
        warm_start: false,
    };
    let count = options.families.len();
    let mut scored: Vec<Scored> = Vec::with_capacity(count);
    for (i, &family) in options.families.iter().enumerate() {
        progress::family(&family.name(), i + 1, count);
        let report = evaluate(&family, &problem, &eval, &WarmStart::new());
        if progress::cancelled() {
            return Err(Error::Cancelled);
        }
        let train_outputs = report
            .fit
            .as_ref()
            .ok()
            .and_then(|f| training_outputs(&problem, f));
        scored.push(Scored {
            family,
            report,
            train_outputs,
        });
    }
    let ok: Vec<usize> = (0..scored.len())
        .filter(|&i| scored[i].report.fit.is_ok())
        .collect();
    if ok.is_empty() {
        let why: Vec<String> = scored
            .iter()
            .filter_map(|s| {
                s.report
                    .fit
                    .as_ref()
                    .err()
                    .map(|e| format!("{}: {e}", s.family.name()))
            })
            .collect();
        return Err(fail(format!("no family could be fitted ({})", why.join("; "))));
    }
    let auto = Auto {
        candidates: ok.iter().map(|&i| scored[i].family).collect(),
        k: eval.k,
        seeds: eval.seeds.clone(),
        rule: SelectionRule::Parsimonious(options.parsimony),
    };
    let per_row: Vec<Vec<f64>> = ok
        .iter()
        .map(|&i| scored[i].report.kfold_squared_errors.clone())
        .collect();
    let chosen = ok[auto.choose(&per_row).chosen];
    Ok(SectionSelection {
        problem,
        scored,
        chosen,
        options: options.clone(),
    })
}

fn training_outputs(problem: &Problem, fit: &Fitted) -> Option<[f64; 4]> {
    let cv = CvResult {
        held_out: (0..problem.len())
            .map(|index| HeldOut {
                index,
                error: None,
                observed: Some(fit.model.observed(problem.counts[index])),
                covariance: None,
                status: None,
                extrapolated: false,
            })
            .collect(),
        failed_folds: 0,
    };
    output_rms(problem, &cv)
}

fn outputs_json(v: Option<[f64; 4]>) -> Value {
    v.map_or(
        Value::Null,
        |v| json!({"c": v[0], "l1": v[1], "l2": v[2], "l3": v[3]}),
    )
}

impl SectionSelection {
    /// The chosen candidate.
    pub fn best(&self) -> &Scored {
        &self.scored[self.chosen]
    }

    /// The chosen candidate's fit on all rows.
    pub fn fitted(&self) -> &Fitted {
        self.best()
            .report
            .fit
            .as_ref()
            .unwrap_or_else(|_| unreachable!("the chosen candidate's fit succeeded"))
    }

    /// Exponent triples of the chosen model's undetermined monomials; `None` for a
    /// kernel model, where the notion does not apply.
    pub fn undetermined(&self) -> Option<Vec<[u8; 3]>> {
        let fit = self.fitted();
        match &fit.model.basis {
            Basis::Monomials(b) => Some(fit.info.undetermined.iter().map(|&k| b.exponents[k]).collect()),
            Basis::Kernel(_) => None,
        }
    }

    /// The chosen model's calibration-file entry, with the training counts; `data` says
    /// what it was fitted to.
    pub fn model_entry(&self, data: &str) -> ModelEntry {
        let best = self.best();
        ModelEntry::from_basis_model(
            &self.fitted().model,
            Some(&best.report.family),
            Some(best.summary(data)),
            Some(self.problem.counts.clone()),
        )
    }

    /// The section entry of the chosen model, named `name`.
    pub fn section_entry(&self, name: &str, data: &str) -> SectionEntry {
        let mut entry = SectionEntry::from_core(
            name,
            &CalibratedSection {
                section: self.problem.section,
                model: CountModel::Basis(self.fitted().model),
            },
            false,
            None,
        );
        entry.model = self.model_entry(data);
        entry
    }

    /// The report: the keys of the single-family fit report (`model`, `rows`, `rank`,
    /// `condition_number`, `undetermined`, `rms`, `cv_rms`, `tip_rms`, `tip_cv_rms`; in
    /// metres, `null` where they do not apply or were not computed) for the chosen
    /// family, plus `tip_cv_median`, `tip_kfold_rms`, `folds`, `repeats` and `models`,
    /// one entry per candidate ([`Scored::to_json`]).
    pub fn to_json(&self) -> Value {
        let best = self.best();
        let fit = self.fitted();
        json!({
            "model": best.report.family,
            "rows": self.problem.len(),
            "rank": fit.info.rank,
            "condition_number": fit.info.condition_number,
            "undetermined": self.undetermined(),
            "rms": outputs_json(best.train_outputs),
            "cv_rms": outputs_json(best.report.loo_output_rms),
            "tip_rms": best.report.train_rms,
            "tip_cv_rms": best.report.loo.map(|l| l.rms),
            "tip_cv_median": best.report.loo.map(|l| l.median),
            "tip_kfold_rms": best.report.kfold_rms().map(|(m, _)| m),
            "folds": self.options.folds,
            "repeats": self.options.repeats,
            "models": self.scored.iter().enumerate().map(|(i, s)| s.to_json(&self.problem, i == self.chosen)).collect::<Vec<_>>(),
        })
    }
}
