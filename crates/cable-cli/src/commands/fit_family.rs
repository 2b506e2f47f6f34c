//! `cable-cli fit --model auto|FAMILY`: fits the count-model families with predictive
//! uncertainty ([`cable_io::selection`]), cross-validates each (every fold refitted,
//! hyperparameters included), writes the chosen one and prints the comparison.

use std::fmt::Write as _;
use std::io::IsTerminal as _;

use cable_core::{CalibratedSection, CountModel, Section};
use cable_io::calibration::{ModelEntry, SectionEntry};
use cable_io::dataset::SpatialData;
use cable_io::family::Basis;
use cable_io::selection::entry::{FamilySummary, KernelEntry, PolynomialEntry};
use cable_io::selection::{
    evaluate, output_rms, problem_from_data, Auto, EvalOptions, Family, FamilyReport, Fitted, Problem,
    SelectionRule, WarmStart,
};
use serde_json::{json, Value};

use crate::cli::{FitArgs, ModelFamily, ReportFormat};
use crate::commands::mm;
use crate::error::{CliError, CliResult};

/// A more complex family must beat a simpler one by more than this fraction of the tip
/// RMS to be chosen ([`SelectionRule::Parsimonious`]).
const PARSIMONY: f64 = 0.01;

/// Everything the reports need about one family.
struct Scored {
    family: Family,
    report: FamilyReport,
    /// Training RMS per output c, l1, l2, l3 (m).
    train_outputs: Option<[f64; 4]>,
}

/// Fits, cross-validates, chooses, writes; returns the report text.
pub fn run(
    args: &FitArgs,
    section: &Section<f64>,
    name: &str,
    label: &str,
    data: &SpatialData,
    rows_note: &str,
) -> CliResult<String> {
    let families = match args.model {
        ModelFamily::Auto => args.families.clone().unwrap_or_else(Family::defaults),
        ModelFamily::Family(f) => vec![f],
        _ => unreachable!("run only for auto and named families"),
    };
    let problem = problem_from_data(section, data)?;
    if problem.len() < usize::from(args.folds) {
        return Err(CliError::Input(format!(
            "{label}: {} rows, fewer than --folds {}",
            problem.len(),
            args.folds
        )));
    }
    let options = EvalOptions {
        loo: !args.no_loo,
        k: usize::from(args.folds),
        seeds: (1..=u64::from(args.repeats)).collect(),
        dominant: 5,
        warm_start: false,
    };
    let progress = std::io::stderr().is_terminal();
    let scored: Vec<Scored> = families
        .iter()
        .map(|&family| {
            if progress {
                eprintln!("fitting and cross-validating {} ...", family.name());
            }
            let report = evaluate(&family, &problem, &options, &WarmStart::new());
            let train_outputs = report
                .fit
                .as_ref()
                .ok()
                .and_then(|f| training_outputs(&problem, f));
            Scored {
                family,
                report,
                train_outputs,
            }
        })
        .collect();
    let chosen = choose(&families, &scored, &options);
    let Some(chosen) = chosen else {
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
        return Err(CliError::Input(format!(
            "{label}: no family could be fitted ({})",
            why.join("; ")
        )));
    };
    let best = &scored[chosen];
    let fitted = best
        .report
        .fit
        .as_ref()
        .unwrap_or_else(|_| unreachable!("a chosen family has a fit"));
    let summary = family_summary(best, &format!("{label} ({rows_note})"));
    let model = match PolynomialEntry::from_model(&fitted.model, &best.report.family, Some(summary.clone())) {
        Some(e) => ModelEntry::Polynomial(e),
        None => ModelEntry::Kernel(
            KernelEntry::from_model(&fitted.model, &best.report.family, Some(summary))
                .unwrap_or_else(|| unreachable!("a basis is monomial or kernel")),
        ),
    };
    let mut entry = SectionEntry::from_core(
        name,
        &CalibratedSection {
            section: *section,
            model: CountModel::Basis(fitted.model),
        },
        false,
        None,
    );
    entry.model = model;
    let mut file = cable_io::CalibrationFile::single(entry);
    file.description = Some(format!(
        "Section `{name}` fitted by `cable-cli fit --model {}` ({} family) to {label} ({rows_note}).",
        args.model, best.report.family
    ));
    file.save(&args.out)?;
    Ok(match args.format.format {
        ReportFormat::Json => json_report(args, &scored, chosen, &problem, name, section, label),
        ReportFormat::Text => text_report(args, &scored, chosen, name, section, label),
    })
}

/// The index of the family to write: for one family itself; for auto the least complex
/// within [`PARSIMONY`] of the best repeated k-fold tip error. `None` when no fit
/// succeeded.
fn choose(families: &[Family], scored: &[Scored], options: &EvalOptions) -> Option<usize> {
    let ok: Vec<usize> = (0..scored.len())
        .filter(|&i| scored[i].report.fit.is_ok())
        .collect();
    if ok.len() <= 1 {
        return ok.first().copied();
    }
    let auto = Auto {
        candidates: ok.iter().map(|&i| families[i]).collect(),
        k: options.k,
        seeds: options.seeds.clone(),
        rule: SelectionRule::Parsimonious(PARSIMONY),
    };
    let per_row: Vec<Vec<f64>> = ok
        .iter()
        .map(|&i| scored[i].report.kfold_squared_errors.clone())
        .collect();
    Some(ok[auto.choose(&per_row).chosen])
}

fn training_outputs(problem: &Problem, fit: &Fitted) -> Option<[f64; 4]> {
    let cv = cable_io::selection::CvResult {
        held_out: (0..problem.len())
            .map(|i| cable_io::selection::HeldOut {
                index: i,
                error: None,
                observed: Some(fit.model.observed(problem.counts[i])),
                covariance: None,
                status: None,
                extrapolated: false,
            })
            .collect(),
        failed_folds: 0,
    };
    output_rms(problem, &cv)
}

fn family_summary(s: &Scored, data: &str) -> FamilySummary {
    let info = s.report.fit.as_ref().map(|f| &f.info).ok();
    FamilySummary {
        data: data.to_string(),
        rows: info.map_or(0, |i| i.rows),
        rank: info.map_or(0, |i| i.rank),
        condition_number: info.map_or(f64::NAN, |i| i.condition_number),
        effective_parameters: info.map_or(f64::NAN, |i| i.effective_parameters),
        penalty: info.and_then(|i| i.penalty),
        tip_rms_m: s.report.train_rms,
        tip_cv_rms_m: s.report.loo.map(|l| l.rms),
        tip_cv_median_m: s.report.loo.map(|l| l.median),
        tip_kfold_rms_m: s.report.kfold_rms().map(|(m, sd)| [m, sd]),
    }
}

/// Exponent triples of the undetermined monomials; `None` for a kernel basis, where
/// the notion does not apply.
fn undetermined(fit: &Fitted) -> Option<Vec<[u8; 3]>> {
    match &fit.model.basis {
        Basis::Monomials(b) => Some(fit.info.undetermined.iter().map(|&k| b.exponents[k]).collect()),
        Basis::Kernel(_) => None,
    }
}

fn outputs_json(v: Option<[f64; 4]>) -> Value {
    v.map_or(
        Value::Null,
        |v| json!({"c": v[0], "l1": v[1], "l2": v[2], "l3": v[3]}),
    )
}

fn model_json(s: &Scored, chosen: bool) -> Value {
    let r = &s.report;
    let info = r.fit.as_ref().ok().map(|f| &f.info);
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
        "chi2_68": r.loo.or(r.kfold.first().copied()).map(|l| l.chi2_68),
        "axis_1sd": r.loo.or(r.kfold.first().copied()).map(|l| l.axis_1sd),
        "extrapolated_rows": r.loo.map(|l| l.extrapolated),
        "dominant_rows": r.dominant_rows.iter().map(|d| json!({
            "row": d.row,
            "tip_cv_error_m": d.tip_error,
            "share": d.share,
            "leverage": d.leverage,
        })).collect::<Vec<_>>(),
    })
}

fn json_report(
    args: &FitArgs,
    scored: &[Scored],
    chosen: usize,
    problem: &Problem,
    name: &str,
    section: &Section<f64>,
    label: &str,
) -> String {
    let best = &scored[chosen];
    let fit = best
        .report
        .fit
        .as_ref()
        .unwrap_or_else(|_| unreachable!("a chosen family has a fit"));
    let cv_rms = if args.no_loo {
        None
    } else {
        best.report.loo_output_rms
    };
    let v = json!({
        "model": best.report.family,
        "selection": args.model.to_string(),
        "rows": problem.len(),
        "rank": fit.info.rank,
        "condition_number": fit.info.condition_number,
        "undetermined": undetermined(fit),
        "rms": outputs_json(best.train_outputs),
        "cv_rms": outputs_json(cv_rms),
        "tip_rms": best.report.train_rms,
        "tip_cv_rms": best.report.loo.map(|l| l.rms),
        "tip_cv_median": best.report.loo.map(|l| l.median),
        "tip_kfold_rms": best.report.kfold_rms().map(|(m, _)| m),
        "folds": args.folds,
        "repeats": args.repeats,
        "models": scored.iter().enumerate().map(|(i, s)| model_json(s, i == chosen)).collect::<Vec<_>>(),
        "data": label,
        "out": args.out.display().to_string(),
        "section": {
            "name": name,
            "length_m": section.length(),
            "tendon_radius_m": section.tendon_radius(),
            "springs": section.has_springs(),
        },
    });
    let mut s = serde_json::to_string_pretty(&v).unwrap_or_else(|_| unreachable!("plain data serializes"));
    s.push('\n');
    s
}

fn text_report(
    args: &FitArgs,
    scored: &[Scored],
    chosen: usize,
    name: &str,
    section: &Section<f64>,
    label: &str,
) -> String {
    let mut s = String::new();
    let best = &scored[chosen];
    let fit = best
        .report
        .fit
        .as_ref()
        .unwrap_or_else(|_| unreachable!("a chosen family has a fit"));
    let _ = writeln!(
        s,
        "fit --model {}: {} rows of {label}; section `{name}`: L0 = {} m, r = {} m, {}",
        args.model,
        fit.info.rows,
        section.length(),
        section.tendon_radius(),
        if section.has_springs() {
            "springs"
        } else {
            "no springs"
        }
    );
    let _ = writeln!(
        s,
        "held-out tip error against the measured shapes (mm); every fold refits the family, \
         hyperparameters included; {}-fold = mean +- sd over {} seeds",
        args.folds, args.repeats
    );
    let _ = writeln!(
        s,
        "\n  {:<12} {:>6} {:>8} {:>8} {:>8} {:>15} {:>8}",
        "family",
        "terms",
        "train",
        "LOO",
        "median",
        format!("{}-fold", args.folds),
        "chi2 68%"
    );
    for (i, sc) in scored.iter().enumerate() {
        let r = &sc.report;
        let kf = r.kfold_rms().map_or_else(
            || "-".into(),
            |(m, sd)| format!("{:.1} +- {:.1}", m * 1e3, sd * 1e3),
        );
        let chi = r
            .loo
            .or(r.kfold.first().copied())
            .map_or_else(|| "-".into(), |l| format!("{:.2}", l.chi2_68));
        match &r.fit {
            Ok(f) => {
                let _ = writeln!(
                    s,
                    "{} {:<12} {:>6} {:>8} {:>8} {:>8} {:>15} {:>8}",
                    if i == chosen { "*" } else { " " },
                    r.family,
                    f.info.terms,
                    mm(r.train_rms),
                    mm(r.loo.map(|l| l.rms)),
                    mm(r.loo.map(|l| l.median)),
                    kf,
                    chi
                );
            }
            Err(e) => {
                let _ = writeln!(s, "  {:<12} failed: {e}", r.family);
            }
        }
    }
    let _ = writeln!(
        s,
        "\n* written: {} (rank {} of {}, condition number {:.3e}, {:.1} effective parameters{})",
        best.report.family,
        fit.info.rank,
        fit.info.terms,
        fit.info.condition_number,
        fit.info.effective_parameters,
        fit.info
            .penalty
            .map_or_else(String::new, |p| format!(", ridge penalty {p:.3e}"))
    );
    if matches!(args.model, ModelFamily::Auto) {
        let _ = writeln!(
            s,
            "  chosen as the least complex family within {:.0}% of the best {}-fold tip RMS; its own \
             held-out figure is optimistic by the selection (see docs/calibration-report.md for nested \
             cross-validation)",
            PARSIMONY * 100.0,
            args.folds
        );
    }
    if let Some(u) = undetermined(fit) {
        if !u.is_empty() {
            let names: Vec<String> = u.iter().map(|e| crate::commands::monomial_name(*e)).collect();
            let _ = writeln!(
                s,
                "  undetermined monomials (unbounded uncertainty where they are non-zero): {}",
                names.join(", ")
            );
        }
    }
    if !best.report.dominant_rows.is_empty() {
        let _ = writeln!(
            s,
            "  rows with the largest held-out errors ({}):",
            if best.report.loo.is_some() {
                "leave-one-out"
            } else {
                "first k-fold run"
            }
        );
        s.push_str("       row   tip error (mm)   share of squared error   leverage\n");
        for d in &best.report.dominant_rows {
            let _ = writeln!(
                s,
                "    {:>6} {:>16.1} {:>24.3} {:>10.3}",
                d.row,
                d.tip_error * 1e3,
                d.share,
                d.leverage
            );
        }
    }
    let _ = writeln!(
        s,
        "\nwrote {} (section `{name}`, {})",
        args.out.display(),
        best.report.family
    );
    s
}
