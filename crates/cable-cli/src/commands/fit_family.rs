//! `cable-cli fit --model auto|FAMILY`: fits the count-model families with predictive
//! uncertainty, cross-validates each (every fold refitted, hyperparameters included),
//! writes the chosen one and prints the comparison ([`cable_calib::selection::report`]).

use std::fmt::Write as _;
use std::sync::Arc;

use cable_calib::selection::progress::watching;
use cable_calib::selection::report::INFLUENTIAL_ROWS;
use cable_calib::selection::{select_section, Family, SectionSelection, SelectionOptions};
use cable_core::Section;
use cable_io::dataset::SpatialData;
use serde_json::{json, Value};

use crate::cli::{FitArgs, ModelFamily, ReportFormat};
use crate::commands::fit_section::{geometry_line, section_json};
use crate::commands::{mm, monomial_name};
use crate::error::{CliError, CliResult};
use crate::progress::FitProgress;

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
        ModelFamily::Poly27 | ModelFamily::Planar => unreachable!("run only for auto and named families"),
    };
    let options = SelectionOptions {
        families,
        folds: usize::from(args.folds),
        repeats: usize::from(args.repeats),
        loo: !args.no_loo,
        ..SelectionOptions::default()
    };
    let progress = Arc::new(FitProgress::new());
    let sel = watching(progress.clone(), || {
        select_section(section, data, label, &options)
    });
    progress.finish();
    let sel = match sel {
        Err(cable_calib::Error::Cancelled) => {
            return Err(CliError::Interrupted(args.out.display().to_string()))
        }
        other => other?,
    };
    let data_note = format!("{label} ({rows_note})");
    let mut file = cable_io::CalibrationFile::single(sel.section_entry(name, &data_note));
    file.description = Some(format!(
        "Section `{name}` fitted by `cable-cli fit --model {}` ({} family) to {data_note}.",
        args.model,
        sel.best().report.family
    ));
    super::fit::write_calibration(&args.out, &file)?;
    Ok(match args.format.format {
        ReportFormat::Json => {
            let mut v = sel.to_json();
            if let Value::Object(map) = &mut v {
                map.insert("selection".into(), json!(args.model.to_string()));
                map.insert("data".into(), json!(label));
                map.insert("out".into(), json!(args.out.display().to_string()));
                map.insert("section".into(), section_json(name, section));
            }
            let mut s =
                serde_json::to_string_pretty(&v).unwrap_or_else(|_| unreachable!("plain data serializes"));
            s.push('\n');
            s
        }
        ReportFormat::Text => text_report(args, &sel, name, section, label),
    })
}

fn text_report(
    args: &FitArgs,
    sel: &SectionSelection,
    name: &str,
    section: &Section<f64>,
    label: &str,
) -> String {
    let mut s = String::new();
    let best = sel.best();
    let fit = sel.fitted();
    let _ = writeln!(s, "fit --model {}: {} rows of {label}", args.model, fit.info.rows);
    s.push_str(&geometry_line(name, section));
    let _ = writeln!(
        s,
        "held-out tip error against the measured shapes (mm); every fold refits the family, \
         hyperparameters included; {}-fold: mean +- sd over {} seeds; chi2 68%: share of held-out \
         rows inside the predicted 68% ellipsoid (ideal 0.68)",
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
    for (i, sc) in sel.scored.iter().enumerate() {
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
                    if i == sel.chosen { "*" } else { " " },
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
            "  chosen as the least complex family within {:.0}% of the best {}-fold tip RMS; the chosen \
             family's own figures are optimistic by the choice (nested cross-validation of the whole \
             procedure: docs/calibration-report.md)",
            sel.options.parsimony * 100.0,
            args.folds
        );
    }
    if let Some(u) = sel.undetermined() {
        if !u.is_empty() {
            let names: Vec<String> = u.iter().map(|e| monomial_name(*e)).collect();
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
        s.push_str("       row   tip error (mm)   share of squared error   leverage   Cook's distance\n");
        for d in &best.report.dominant_rows {
            let _ = writeln!(
                s,
                "    {:>6} {:>16.1} {:>24.3} {:>10.3} {:>17.3}",
                d.row,
                d.tip_error * 1e3,
                d.share,
                d.leverage,
                d.cooks_distance
            );
        }
    }
    let influential: Vec<String> = best
        .report
        .influential_rows(&sel.problem, INFLUENTIAL_ROWS)
        .iter()
        .map(|(row, d, h)| format!("{row} ({d:.3}, leverage {h:.3})"))
        .collect();
    if !influential.is_empty() {
        let _ = writeln!(
            s,
            "  most influential rows on the fit (Cook's distance): {}",
            influential.join(", ")
        );
    }
    let _ = writeln!(
        s,
        "\nwrote {} (section `{name}`, {})",
        args.out.display(),
        best.report.family
    );
    s
}
