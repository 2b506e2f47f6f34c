//! `cable-cli reproduce`: the thesis results recomputed from the shipped data (or a
//! directory of files with the same names).

use std::fmt::Write as _;

use cable_calib::reproduce::{reproduce_from, Reproduction, ThesisData};

use crate::cli::{ReportFormat, ReproduceArgs};
use crate::commands::{mm, monomial_name};
use crate::error::CliResult;
use crate::output::Output;

/// How many mismatching Appendix C cells the text report lists per section.
const LISTED_CELLS: usize = 10;

/// Runs the command.
pub fn run(args: &ReproduceArgs) -> CliResult {
    let data = match &args.data {
        Some(dir) => ThesisData::from_dir(dir)?,
        None => ThesisData::embedded()?,
    };
    let r = reproduce_from(&data)?;
    let text = match args.format.format {
        ReportFormat::Json => {
            let mut s =
                serde_json::to_string_pretty(&r).unwrap_or_else(|_| unreachable!("plain data serializes"));
            s.push('\n');
            s
        }
        ReportFormat::Text => text(&r),
    };
    let mut out = Output::stdout();
    out.text(&text)?;
    out.finish()
}

fn pct(x: f64) -> String {
    format!("{:+.2}%", 100.0 * x)
}

/// The text report.
pub fn text(r: &Reproduction) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "Thesis results recomputed from {}\n", r.data);

    s.push_str("Planar constants, printed vs refit (listings D.1-D.3; m and n in m per count)\n");
    let _ = writeln!(
        s,
        "  {:<13} {:<15} {:>4}  {:>11} {:>12} {:>8}  {:>11} {:>12} {:>8}  {:>12}",
        "set",
        "listing",
        "rows",
        "m printed",
        "m refit",
        "diff",
        "n printed",
        "n refit",
        "diff",
        "tip RMS (mm)"
    );
    for p in &r.planar {
        let _ = writeln!(
            s,
            "  {:<13} {:<15} {:>4}  {:>11.4e} {:>12.5e} {:>8}  {:>11.4e} {:>12.5e} {:>8}  {:>12}",
            p.set,
            p.listing,
            p.rows,
            p.m_printed,
            p.m_fit,
            pct(p.m_rel_diff),
            p.n_printed,
            p.n_fit,
            pct(p.n_rel_diff),
            mm(p.tip_rms_m)
        );
    }
    let d = &r.distal_mean;
    let _ = writeln!(
        s,
        "  distal means (left + right) / 2: m3 = {:.4e} printed, {:.5e} refit ({}); \
         n3 = {:.4e} printed, {:.5e} refit ({})\n",
        d.m_printed,
        d.m_fit,
        pct((d.m_fit - d.m_printed) / d.m_printed.abs()),
        d.n_printed,
        d.n_fit,
        pct((d.n_fit - d.n_printed) / d.n_printed.abs())
    );

    s.push_str("Appendix C coefficients, printed vs our least-squares fit (27-term model, eq. 5.38)\n");
    let _ = writeln!(
        s,
        "  {:<7} {:>4} {:>4} {:>11}  {:>8} {:>8} {:>9}  {:>12}",
        "section", "rows", "rank", "condition", "compared", "matching", "illegible", "max rel diff"
    );
    for c in &r.appendix_c {
        let _ = writeln!(
            s,
            "  {:<7} {:>4} {:>4} {:>11.3e}  {:>8} {:>8} {:>9}  {:>12.3e}",
            c.section,
            c.rows,
            c.rank,
            c.condition_number,
            c.cells_compared,
            c.cells_matching,
            c.cells_illegible,
            c.max_rel_diff
        );
    }
    s.push_str("  (matching: the fit rounds to the printed digits; cells of undetermined monomials are not compared)\n");
    for c in &r.appendix_c {
        if c.undetermined.is_empty() {
            let _ = writeln!(s, "  {}: every monomial is determined by the data", c.section);
        } else {
            let names: Vec<String> = c
                .undetermined
                .iter()
                .map(|e| format!("{} [{},{},{}]", monomial_name(*e), e[0], e[1], e[2]))
                .collect();
            let _ = writeln!(
                s,
                "  {}: {} undetermined monomials (no row moves all three tendons; stored as 0): {}",
                c.section,
                c.undetermined.len(),
                names.join(", ")
            );
        }
        let bad: Vec<String> = c
            .cells
            .iter()
            .filter(|cell| cell.matches == Some(false))
            .take(LISTED_CELLS)
            .map(|cell| {
                format!(
                    "a({}) {}: printed {:e}, fit {:.4e}",
                    cell.k,
                    cell.output,
                    cell.printed.unwrap_or(f64::NAN),
                    cell.fitted
                )
            })
            .collect();
        if !bad.is_empty() {
            let _ = writeln!(
                s,
                "  {}: cells not matching the printed digits: {}",
                c.section,
                bad.join("; ")
            );
        }
    }
    s.push('\n');

    s.push_str("Tip position error of our fits against the measured shapes (mm; the thesis shows these only as figures)\n");
    let _ = writeln!(
        s,
        "  {:<7} {:>4}  {:>8}  {:>13}  {:>10}  highest-leverage rows (leverage)",
        "section", "rows", "training", "leave-one-out", "LOO median"
    );
    for t in &r.tip_errors {
        let lev: Vec<String> = t
            .high_leverage_rows
            .iter()
            .map(|(row, h)| format!("{row} ({h:.3})"))
            .collect();
        let _ = writeln!(
            s,
            "  {:<7} {:>4}  {:>8}  {:>13}  {:>10}  {}",
            t.section,
            t.rows,
            mm(t.train_rms_m),
            mm(t.cv_rms_m),
            mm(t.cv_median_m),
            lev.join(", ")
        );
    }
    s.push_str("  (training and leave-one-out are RMS of the Euclidean tip error)\n\n");

    let t = &r.two_section;
    s.push_str("Two sections, middle then distal: SYNTHETIC comparison\n");
    let _ = writeln!(
        s,
        "  SYNTHETIC: no two-section measurement exists; this pairs {}.",
        t.pairing
    );
    let _ = writeln!(
        s,
        "  {} pairs: tip RMS error {} mm (training), {} mm (leave-one-out)",
        t.rows,
        mm(t.train_rms_m),
        mm(t.cv_rms_m)
    );
    s
}
