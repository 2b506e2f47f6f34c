//! `cable-cli fit-robot`: calibrates a whole robot from tracked tips
//! (`cable_calib::robot_fit`), writes the refined calibration file and prints the
//! corrections with their uncertainties and the held-out tip error beside the start's.

use std::fmt::Write as _;

use cable_calib::robot_fit::{fit_robot, report_json, ParameterKind, RobotFit, RobotFitOptions};
use cable_io::output_file::refuse_output_naming_input;
use cable_io::tip_samples::TipSamples;
use cable_io::CalibrationFile;
use serde_json::{json, Value};

use crate::cli::{FitRobotArgs, ReportFormat};
use crate::commands::fit::write_calibration;
use crate::commands::MM;
use crate::error::CliResult;
use crate::output::Output;

/// Runs the command.
pub fn run(args: &FitRobotArgs) -> CliResult {
    let calib = &args.calibration.calib;
    refuse_output_naming_input(&args.out, &[calib, &args.samples])?;
    let start = CalibrationFile::load(calib)?;
    let samples = TipSamples::read(&args.samples)?;
    let options = RobotFitOptions {
        folds: args.folds as usize,
        model_prior: args.model_prior,
        model_correction: args.model_correction,
        ..RobotFitOptions::default()
    };
    let fit = fit_robot(&start, &samples, &options)?;
    let mut file = fit.file.clone();
    let note = format!(
        "refined by `cable-cli fit-robot` from {} tip samples of {} (start: {})",
        fit.samples,
        args.samples.display(),
        calib.display()
    );
    file.description = Some(match &start.description {
        Some(d) if !d.is_empty() => format!("{d}; {note}"),
        _ => note,
    });
    write_calibration(&args.out, &file)?;
    let report = match args.format.format {
        ReportFormat::Text => text(&fit, &names(&start), args.model_prior),
        ReportFormat::Json => {
            let mut s = serde_json::to_string_pretty(&report(&fit, &names(&start), args))
                .unwrap_or_else(|_| unreachable!("plain data serializes"));
            s.push('\n');
            s
        }
    };
    let mut out = Output::stdout();
    out.text(&report)?;
    out.finish()
}

fn names(file: &CalibrationFile) -> Vec<String> {
    file.sections.iter().map(|s| s.name.clone()).collect()
}

fn label(e_section: Option<usize>, names: &[String]) -> String {
    match e_section {
        Some(j) => names[j].clone(),
        None => "robot".into(),
    }
}

/// A value as a person reads it: mm for lengths, degrees for angles, as is for scales.
fn readable(kind: ParameterKind, v: f64) -> (f64, &'static str) {
    match kind {
        ParameterKind::LengthM => (v * MM, "mm"),
        ParameterKind::RotationRad | ParameterKind::OffsetRad => (v.to_degrees(), "deg"),
        ParameterKind::RadiusScale | ParameterKind::Gain(_) | ParameterKind::Coefficient { .. } => (v, ""),
    }
}

fn text(fit: &RobotFit, names: &[String], args_prior: Option<f64>) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "fit-robot: {} samples, {} corrections fitted in {} iterations",
        fit.samples,
        fit.estimates.len(),
        fit.iterations
    );
    let _ = writeln!(
        s,
        "  {:<10} {:<22} {:>12} {:>12}",
        "section", "correction", "value", "sd"
    );
    for e in &fit.estimates {
        let (v, unit) = readable(e.parameter.kind, e.value);
        let (sd, _) = readable(e.parameter.kind, e.sd);
        let what = match e.parameter.kind {
            ParameterKind::LengthM => "length change".to_string(),
            ParameterKind::RadiusScale => "tendon radius scale".to_string(),
            ParameterKind::RotationRad => "pattern rotation".to_string(),
            ParameterKind::Gain(c) => format!("gain, channel {}", c + 1),
            ParameterKind::OffsetRad => "offset change".to_string(),
            ParameterKind::Coefficient { .. } => e.parameter.kind.name(),
        };
        let _ = writeln!(
            s,
            "  {:<10} {:<22} {:>9.4} {:<3}{:>8.4} {}",
            label(e.parameter.section, names),
            what,
            v,
            unit,
            sd,
            unit
        );
    }
    if let Some(w) = args_prior {
        let _ = writeln!(
            s,
            "  the poly27 count models' coefficients refined too (prior weight {w})"
        );
    }
    if let Some(c) = &fit.shape {
        let _ = writeln!(
            s,
            "  shape correction (kernel): sections distilled into {}; covariances scaled by {:.3e} ({} residuals)",
            c.families.join(", "),
            c.covariance_scale,
            if c.covariance_from_held_out { "held-out" } else { "training" }
        );
    }
    for f in &fit.fixed {
        let _ = writeln!(
            s,
            "  {:<10} {:<22} fixed: {}",
            label(f.parameter.section, names),
            f.parameter.kind.name(),
            f.reason
        );
    }
    let _ = writeln!(
        s,
        "tip RMS on the samples: start {:.2} mm, refined {:.2} mm (training)",
        fit.start_rms_m * MM,
        fit.training_rms_m * MM
    );
    match &fit.held_out {
        Some(h) => {
            let _ = writeln!(
                s,
                "held-out tip error ({}-fold): start {:.2} mm RMS ({:.2} median), refined {:.2} mm RMS ({:.2} median)",
                h.folds,
                h.start_rms_m * MM,
                h.start_median_m * MM,
                h.refined_rms_m * MM,
                h.refined_median_m * MM
            );
        }
        None => {
            let _ = writeln!(s, "held-out tip error: not computed (--folds 0)");
        }
    }
    s
}

fn report(fit: &RobotFit, names: &[String], args: &FitRobotArgs) -> Value {
    let mut v = report_json(fit, names);
    if let Value::Object(map) = &mut v {
        map.insert(
            "calib".into(),
            json!(args.calibration.calib.display().to_string()),
        );
        map.insert("samples_file".into(), json!(args.samples.display().to_string()));
        map.insert("out".into(), json!(args.out.display().to_string()));
        map.insert("model_prior".into(), json!(args.model_prior));
    }
    v
}
