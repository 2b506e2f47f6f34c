//! `cable-cli fit`: fits one section's count model to a calibration data set, writes a
//! one-section calibration file and prints the fit report.

use std::fmt::Write as _;

use cable_calib::calibrate::{fit_planar, fit_poly27, poly27_entry, PlanarReport, Poly27Report};
use cable_core::{CalibratedSection, CountModel, Section};
use cable_io::calibration::SectionEntry;
use cable_io::dataset::{is_planar, PlanarData, SpatialData};
use cable_io::table::Table;
use cable_io::CalibrationFile;
use serde_json::{json, Value};

use crate::cli::{FitArgs, ModelFamily, ReportFormat};
use crate::commands::fit_section::{geometry_line, section_json};
use crate::commands::{mm, monomial_name};
use crate::error::{CliError, CliResult};
use crate::output::Output;
use cable_io::output_file::refuse_output_naming_input;

/// How many high-leverage rows the text report lists.
const LISTED_ROWS: usize = 5;

/// Runs the command.
pub fn run(args: &FitArgs) -> CliResult {
    let section = Section::new(args.length, args.tendon_radius, args.springs)
        .map_err(|e| CliError::Input(format!("--length/--tendon-radius: {e}")))?;
    let label = args.data.display().to_string();
    let name = args.name.clone().unwrap_or_else(|| {
        args.data
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "section".into())
    });
    let cv_flags = args.folds != 5 || args.repeats != 5 || args.no_loo;
    match args.model {
        ModelFamily::Poly27 | ModelFamily::Planar if cv_flags || args.families.is_some() => {
            return Err(CliError::Input(format!(
                "--families, --folds, --repeats and --no-loo apply to --model auto or a named family, \
                 not --model {}",
                args.model
            )))
        }
        ModelFamily::Family(_) if args.families.is_some() => {
            return Err(CliError::Input(
                "--families applies to --model auto (a named family is the only candidate)".into(),
            ))
        }
        _ => {}
    }
    refuse_output_naming_input(&args.out, &[&args.data])?;
    let table = Table::read(&args.data)?;
    let report = match args.model {
        ModelFamily::Poly27 => fit_27(args, &section, &name, &label, &table)?,
        ModelFamily::Planar => fit_linear(args, &section, &name, &label, &table)?,
        ModelFamily::Auto | ModelFamily::Family(_) => {
            let (data, rows_note) = spatial_data(args, &label, &table)?;
            super::fit_family::run(args, &section, &name, &label, &data, &rows_note)?
        }
    };
    let mut out = Output::stdout();
    out.text(&report)?;
    out.finish()
}

fn with_context(report: Value, args: &FitArgs, label: &str, section: Value) -> String {
    let mut v = report;
    if let Value::Object(map) = &mut v {
        map.insert("data".into(), json!(label));
        map.insert("out".into(), json!(args.out.display().to_string()));
        map.insert("section".into(), section);
    }
    let mut s = serde_json::to_string_pretty(&v).unwrap_or_else(|_| unreachable!("plain data serializes"));
    s.push('\n');
    s
}

fn save(args: &FitArgs, entry: SectionEntry, description: String) -> CliResult {
    let mut file = CalibrationFile::single(entry);
    file.description = Some(description);
    write_calibration(&args.out, &file)
}

/// Writes a fitted calibration file whole or not at all. Its text is read back before
/// anything is opened (what fit writes, fk reads); a path that cannot be opened is bad
/// input (exit 2), a write that fails after that is a failure (exit 1).
pub(crate) fn write_calibration(path: &std::path::Path, file: &CalibrationFile) -> CliResult {
    let text = file.to_checked_json(&path.display().to_string())?;
    let mut out = cable_io::output_file::OutputFile::create(path)?;
    std::io::Write::write_all(&mut out, text.as_bytes())
        .map_err(CliError::output(path.display().to_string()))?;
    out.commit().map_err(CliError::from_write)
}

fn fit_27(
    args: &FitArgs,
    section: &Section<f64>,
    name: &str,
    label: &str,
    table: &Table,
) -> CliResult<String> {
    let (data, rows_note) = spatial_data(args, label, table)?;
    let (fit, report) = fit_poly27(section, &data)?;
    let entry = poly27_entry(
        name,
        section,
        &fit,
        &report,
        &format!("{label} ({rows_note})"),
        &data.sigma,
    );
    save(
        args,
        entry,
        format!(
            "Section `{name}` fitted by `cable-cli fit` (27-term model, eq. 5.38) to {label} ({rows_note})."
        ),
    )?;
    Ok(match args.format.format {
        ReportFormat::Json => with_context(
            serde_json::to_value(&report).unwrap_or_else(|_| unreachable!("plain data serializes")),
            args,
            label,
            section_json(name, section),
        ),
        ReportFormat::Text => poly27_text(&report, args, name, section, label),
    })
}

/// The spatial data set of `fit` (only the thesis' rows with `--thesis-rows`) and a note
/// saying which rows.
fn spatial_data(args: &FitArgs, label: &str, table: &Table) -> CliResult<(SpatialData, String)> {
    if is_planar(table) {
        return Err(CliError::Input(format!(
            "{label}: has a `sigma` column but no `sigma1`: this is planar data (use --model planar)"
        )));
    }
    let mut data = SpatialData::from_table(table)?;
    if args.thesis_rows {
        if data.in_thesis_fit.is_none() {
            return Err(CliError::Input(format!(
                "{label}: --thesis-rows needs an `in_thesis_fit` column"
            )));
        }
        data = data.thesis_fit_rows();
    }
    let note = if args.thesis_rows {
        format!("{} rows with in_thesis_fit = true", data.len())
    } else {
        format!("all {} rows", data.len())
    };
    Ok((data, note))
}

fn fit_linear(
    args: &FitArgs,
    section: &Section<f64>,
    name: &str,
    label: &str,
    table: &Table,
) -> CliResult<String> {
    if table.column("sigma").is_none() && table.column("sigma1").is_some() {
        return Err(CliError::Input(format!(
            "{label}: has `sigma1` but no `sigma` column: this is spatial data (use --model poly27)"
        )));
    }
    if args.thesis_rows {
        return Err(CliError::Input(
            "--thesis-rows applies to spatial data only".into(),
        ));
    }
    let data = PlanarData::from_table(table)?;
    let (model, report) = fit_planar(section, &data)?;
    let entry = SectionEntry::from_core(
        name,
        &CalibratedSection {
            section: *section,
            model: CountModel::Planar(model),
        },
        false,
        None,
    );
    save(
        args,
        entry,
        format!(
            "Section `{name}` fitted by `cable-cli fit` (planar model, eqs. 5.11, 5.13) to {label} ({} rows).",
            report.rows
        ),
    )?;
    Ok(match args.format.format {
        ReportFormat::Json => with_context(
            serde_json::to_value(&report).unwrap_or_else(|_| unreachable!("plain data serializes")),
            args,
            label,
            section_json(name, section),
        ),
        ReportFormat::Text => planar_text(&report, args, name, section, label),
    })
}

fn rows(n: usize) -> String {
    if n == 1 {
        "1 row".into()
    } else {
        format!("{n} rows")
    }
}

/// The text report of a 27-term fit.
pub fn poly27_text(
    r: &Poly27Report,
    args: &FitArgs,
    name: &str,
    section: &Section<f64>,
    label: &str,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "fit: 27-term model (eq. 5.38), {} of {label}", rows(r.rows));
    s.push_str(&geometry_line(name, section));
    let _ = writeln!(
        s,
        "rank {} of 27; condition number {:.4e} (column-scaled design, determined monomials)",
        r.rank, r.condition_number
    );
    if r.undetermined.is_empty() {
        s.push_str("undetermined monomials: none\n");
    } else {
        let _ = writeln!(
            s,
            "undetermined monomials ({} of 27, not determined by the data; coefficients stored as 0):",
            r.undetermined.len()
        );
        let names: Vec<String> = r
            .undetermined
            .iter()
            .map(|e| format!("{} [{},{},{}]", monomial_name(*e), e[0], e[1], e[2]))
            .collect();
        let _ = writeln!(s, "  {}", names.join(", "));
    }
    s.push('\n');
    let _ = writeln!(s, "residual RMS (mm)          c         l1         l2         l3");
    let row = |v: &cable_io::calibration::OutputValues| {
        format!(
            "{:>10.4} {:>10.4} {:>10.4} {:>10.4}",
            v.c * 1e3,
            v.l1 * 1e3,
            v.l2 * 1e3,
            v.l3 * 1e3
        )
    };
    let _ = writeln!(s, "  training         {}", row(&r.rms));
    match &r.cv_rms {
        Some(cv) => {
            let _ = writeln!(s, "  leave-one-out    {}", row(cv));
        }
        None => s.push_str("  leave-one-out    undefined (a row has leverage 1)\n"),
    }
    s.push('\n');
    s.push_str("tip position error against the measured shapes (mm):\n");
    let _ = writeln!(s, "  training RMS           {:>8}", mm(r.tip_rms));
    let _ = writeln!(s, "  leave-one-out RMS      {:>8}", mm(r.tip_cv_rms));
    let _ = writeln!(s, "  leave-one-out median   {:>8}", mm(r.tip_cv_median));
    if r.tip_rms.is_none() {
        s.push_str("  (training RMS undefined: the model gives no physical shape for some row)\n");
    }
    // Leverage: the rule of thumb h > 2p/n flags rows that pull the fit on their own.
    let threshold = 2.0 * r.rank as f64 / r.rows.max(1) as f64;
    let mut rows: Vec<_> = r.per_row.iter().filter(|d| d.leverage > threshold).collect();
    rows.sort_by(|a, b| b.leverage.total_cmp(&a.leverage));
    s.push('\n');
    if rows.is_empty() {
        let _ = writeln!(s, "high-leverage rows (leverage > 2p/n = {threshold:.3}): none");
    } else {
        let _ = writeln!(
            s,
            "high-leverage rows (leverage > 2p/n = {threshold:.3}): {} rows{}",
            rows.len(),
            if rows.len() > LISTED_ROWS {
                format!(", the {LISTED_ROWS} largest:")
            } else {
                ":".into()
            }
        );
        s.push_str("     row   leverage   tip error (mm)   leave-one-out tip error (mm)\n");
        for d in rows.iter().take(LISTED_ROWS) {
            let _ = writeln!(
                s,
                "  {:>6} {:>10.4} {:>16} {:>30}",
                d.row,
                d.leverage,
                mm(d.tip_error_m),
                mm(d.tip_cv_error_m)
            );
        }
    }
    let _ = writeln!(s, "\nwrote {} (section `{name}`, poly27)", args.out.display());
    s
}

/// The text report of a planar fit.
pub fn planar_text(
    r: &PlanarReport,
    args: &FitArgs,
    name: &str,
    section: &Section<f64>,
    label: &str,
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "fit: planar model (eqs. 5.11, 5.13), {} of {label}",
        rows(r.rows)
    );
    s.push_str(&geometry_line(name, section));
    let _ = writeln!(s, "m = {:.4e} m per count (modeled length change)", r.m);
    let _ = writeln!(s, "n = {:.4e} m per count (compression)", r.n);
    let _ = writeln!(
        s,
        "residual RMS (mm): length change dl {:.4}, compression c {:.4}",
        r.rms_dl * 1e3,
        r.rms_c * 1e3
    );
    let _ = writeln!(
        s,
        "planar tip position error RMS against the measured shapes (mm): {}",
        mm(r.tip_rms)
    );
    let _ = writeln!(s, "\nwrote {} (section `{name}`, planar)", args.out.display());
    s
}
