//! The thesis' results recomputed from the shipped data: the planar constants, the
//! Appendix C coefficients, and the tip errors of the fitted models (which the thesis
//! shows only as figures).

use std::path::Path;

use cable_core::model::poly27_exponents;
use cable_core::{chain_tip, Section, POLY27_TERMS, THESIS_SECTION_OFFSET_RAD};
use serde::Serialize;

use crate::calibrate::{fit_planar, fit_poly27, spatial_targets};
use crate::Result;
use cable_io::dataset::{PlanarData, SpatialData};
use cable_io::table::Table;
use cable_io::thesis;
use cable_io::Error as FileError;

/// File name of Appendix A in `data/`.
pub const APPENDIX_A_FILE: &str = "appendix_a_distal.csv";
/// File name of Appendix B in `data/`.
pub const APPENDIX_B_FILE: &str = "appendix_b_middle.csv";
/// File name of the Appendix C distal matrix in `data/`.
pub const APPENDIX_C_DISTAL_FILE: &str = "appendix_c_distal.csv";
/// File name of the Appendix C middle matrix in `data/`.
pub const APPENDIX_C_MIDDLE_FILE: &str = "appendix_c_middle.csv";

/// File name in `data/` of a planar set of [`thesis::PLANAR_SETS`] (`planar_<name>.csv`).
pub fn planar_file(name: &str) -> String {
    format!("planar_{name}.csv")
}

/// The data sets a reproduction is computed from: the copy embedded at build time, or
/// files with the names of `data/` in some directory.
#[derive(Debug, Clone)]
pub struct ThesisData {
    /// Where the data came from, for the report.
    pub origin: String,
    /// Appendix A (distal; all rows are fitted).
    pub appendix_a: SpatialData,
    /// Appendix B (middle; the rows with `in_thesis_fit` true are fitted, all rows when
    /// the column is absent).
    pub appendix_b: SpatialData,
    /// The Appendix C distal matrix as printed (columns `c`, `l1`, `l2`, `l3`, 27 rows,
    /// empty cells illegible).
    pub appendix_c_distal: Table,
    /// The Appendix C middle matrix as printed.
    pub appendix_c_middle: Table,
    /// The planar sets, in the order of [`thesis::PLANAR_SETS`].
    pub planar: Vec<PlanarData>,
}

impl ThesisData {
    /// The copy of `data/` embedded in this build.
    pub fn embedded() -> Result<Self> {
        Ok(Self {
            origin: "the embedded copy of data/".into(),
            appendix_a: SpatialData::parse(thesis::APPENDIX_A_CSV, &format!("data/{APPENDIX_A_FILE}"))?,
            appendix_b: SpatialData::parse(thesis::APPENDIX_B_CSV, &format!("data/{APPENDIX_B_FILE}"))?,
            appendix_c_distal: Table::parse(
                thesis::APPENDIX_C_DISTAL_CSV,
                &format!("data/{APPENDIX_C_DISTAL_FILE}"),
            )?,
            appendix_c_middle: Table::parse(
                thesis::APPENDIX_C_MIDDLE_CSV,
                &format!("data/{APPENDIX_C_MIDDLE_FILE}"),
            )?,
            planar: thesis::PLANAR_SETS
                .iter()
                .map(|(name, _, text)| PlanarData::parse(text, &format!("data/{}", planar_file(name))))
                .collect::<cable_io::Result<_>>()?,
        })
    }

    /// The files of `data/` read from `dir` (same names; errors name file, line, column).
    pub fn from_dir(dir: &Path) -> Result<Self> {
        Ok(Self {
            origin: dir.display().to_string(),
            appendix_a: SpatialData::read(&dir.join(APPENDIX_A_FILE))?,
            appendix_b: SpatialData::read(&dir.join(APPENDIX_B_FILE))?,
            appendix_c_distal: Table::read(&dir.join(APPENDIX_C_DISTAL_FILE))?,
            appendix_c_middle: Table::read(&dir.join(APPENDIX_C_MIDDLE_FILE))?,
            planar: thesis::PLANAR_SETS
                .iter()
                .map(|(name, _, _)| PlanarData::read(&dir.join(planar_file(name))))
                .collect::<cable_io::Result<_>>()?,
        })
    }
}

/// Everything `cable-cli reproduce` prints.
#[derive(Debug, Clone, Serialize)]
pub struct Reproduction {
    /// Where the data came from (the embedded copy or a directory).
    pub data: String,
    /// Planar slopes per data set, printed against refitted.
    pub planar: Vec<PlanarComparison>,
    /// The averaged distal constants m3, n3.
    pub distal_mean: MeanComparison,
    /// Appendix C, per section.
    pub appendix_c: Vec<CoefficientComparison>,
    /// Tip errors of our least-squares fits against the measured shapes, per section.
    pub tip_errors: Vec<SectionTipErrors>,
    /// The two-section comparison of listing D.8 (rows of two separate experiments paired).
    pub two_section: TwoSection,
}

/// One planar data set.
#[derive(Debug, Clone, Serialize)]
pub struct PlanarComparison {
    /// Data set name.
    pub set: String,
    /// Listing it came from.
    pub listing: String,
    /// Rows.
    pub rows: usize,
    /// Printed m (m per count).
    pub m_printed: f64,
    /// Refitted m.
    pub m_fit: f64,
    /// (fit - printed) / |printed|.
    pub m_rel_diff: f64,
    /// Printed n (m per count).
    pub n_printed: f64,
    /// Refitted n.
    pub n_fit: f64,
    /// (fit - printed) / |printed|.
    pub n_rel_diff: f64,
    /// RMS planar tip error of the refitted model against the measurements (m).
    pub tip_rms_m: Option<f64>,
}

/// The distal averages m3 = mean of left and right.
#[derive(Debug, Clone, Serialize)]
pub struct MeanComparison {
    /// Printed m3.
    pub m_printed: f64,
    /// Mean of the refitted left and right m.
    pub m_fit: f64,
    /// Printed n3.
    pub n_printed: f64,
    /// Mean of the refitted n.
    pub n_fit: f64,
}

/// Appendix C printed against our fit.
#[derive(Debug, Clone, Serialize)]
pub struct CoefficientComparison {
    /// `distal` or `middle`.
    pub section: String,
    /// Rows fitted.
    pub rows: usize,
    /// Rank.
    pub rank: usize,
    /// Condition number of the scaled design.
    pub condition_number: f64,
    /// Undetermined monomials (exponent triples).
    pub undetermined: Vec<[u8; 3]>,
    /// Legible, determined cells compared.
    pub cells_compared: usize,
    /// Of those, cells whose fit rounds to the printed digits (within half a unit of the
    /// last printed digit, plus 1% of a unit for the fit's own rounding).
    pub cells_matching: usize,
    /// Illegible cells (no printed value).
    pub cells_illegible: usize,
    /// Largest |fit - printed| / |printed| over the compared cells.
    pub max_rel_diff: f64,
    /// Every cell.
    pub cells: Vec<CoefficientCell>,
}

/// One coefficient cell.
#[derive(Debug, Clone, Serialize)]
pub struct CoefficientCell {
    /// 1-based row a(k).
    pub k: usize,
    /// Exponents of sigma1, sigma2, sigma3.
    pub exponents: [u8; 3],
    /// Output `c`, `l1`, `l2` or `l3`.
    pub output: &'static str,
    /// The printed value, `None` where illegible.
    pub printed: Option<f64>,
    /// Our least-squares value (0 when undetermined).
    pub fitted: f64,
    /// Whether the data leaves this monomial undetermined.
    pub undetermined: bool,
    /// Whether the fit rounds to the printed value.
    pub matches: Option<bool>,
}

/// Tip errors of one section's fits (m).
#[derive(Debug, Clone, Serialize)]
pub struct SectionTipErrors {
    /// `distal` or `middle`.
    pub section: String,
    /// Rows fitted.
    pub rows: usize,
    /// Training RMS tip error (m).
    pub train_rms_m: Option<f64>,
    /// Leave-one-out RMS tip error (m).
    pub cv_rms_m: Option<f64>,
    /// Median leave-one-out tip error (m).
    pub cv_median_m: Option<f64>,
    /// The rows with the largest leverage (row number, leverage), most first.
    pub high_leverage_rows: Vec<(usize, f64)>,
}

/// The two-section comparison.
#[derive(Debug, Clone, Serialize)]
pub struct TwoSection {
    /// Always true: the rows of two separate experiments are paired by index, as
    /// listing D.8 does; no such two-section measurement exists.
    pub synthetic: bool,
    /// How rows were paired.
    pub pairing: String,
    /// Pairs compared.
    pub rows: usize,
    /// RMS tip error of the chained fitted models against the chained measured shapes (m).
    pub train_rms_m: Option<f64>,
    /// The same with leave-one-out predictions for both sections (m).
    pub cv_rms_m: Option<f64>,
}

/// Significant digits of a printed number ("-6.72E-05" has 3, "-0.0030884" has 5).
fn unit_in_last_place(text: &str) -> Option<f64> {
    let t = text.trim().trim_start_matches(['-', '+']);
    let (mantissa, exp) = match t.find(['e', 'E']) {
        Some(i) => (&t[..i], t[i + 1..].parse::<i32>().ok()?),
        None => (t, 0),
    };
    let decimals = mantissa.find('.').map(|i| mantissa.len() - i - 1).unwrap_or(0) as i32;
    Some(10f64.powi(exp - decimals))
}

/// Checks the shape of a printed Appendix C table: columns `c`, `l1`, `l2`, `l3`, 27 rows
/// in Appendix C order (checked against `p1`, `p2`, `p3` when present); returns the
/// output columns.
fn coefficient_columns(table: &Table) -> cable_io::Result<[usize; 4]> {
    let mut cols = [0; 4];
    for (j, out) in ["c", "l1", "l2", "l3"].iter().enumerate() {
        cols[j] = table
            .column(out)
            .ok_or_else(|| FileError::csv(table.source(), 1, None, format!("missing column `{out}`")))?;
    }
    if table.len() != POLY27_TERMS {
        return Err(FileError::csv(
            table.source(),
            table.records().last().map(|r| r.line).unwrap_or(1),
            None,
            format!(
                "expected {POLY27_TERMS} coefficient rows a(1)..a({POLY27_TERMS}), found {}",
                table.len()
            ),
        ));
    }
    for (p, name) in ["p1", "p2", "p3"].iter().enumerate() {
        if let Some(col) = table.column(name) {
            for (k, rec) in table.records().iter().enumerate() {
                let want = poly27_exponents(k)[p];
                if rec.fields[col].trim().parse::<u8>().ok() != Some(want) {
                    return Err(table.error_at(
                        k,
                        Some(name),
                        format!("row a({}) must have {name} = {want} (Appendix C order)", k + 1),
                    ));
                }
            }
        }
    }
    Ok(cols)
}

fn compare_coefficients(
    name: &str,
    table: &Table,
    section: &Section<f64>,
    data: &SpatialData,
) -> Result<CoefficientComparison> {
    let cols = coefficient_columns(table)?;
    let (fit, report) = fit_poly27(section, data)?;
    let outputs = ["c", "l1", "l2", "l3"];
    let mut cells = Vec::new();
    let (mut compared, mut matching, mut illegible, mut max_rel) = (0, 0, 0, 0.0f64);
    for (k, rec) in table.records().iter().enumerate() {
        for (j, out) in outputs.iter().enumerate() {
            let text = rec.fields[cols[j]].trim();
            let printed: Option<f64> = if text.is_empty() {
                None
            } else {
                match text.parse::<f64>() {
                    Ok(v) if v.is_finite() => Some(v),
                    _ => {
                        return Err(table
                            .error_at(
                                k,
                                Some(out),
                                format!("`{text}` is not a finite number (leave illegible cells empty)"),
                            )
                            .into())
                    }
                }
            };
            let fitted = fit.model.coefficients[k][j];
            let undetermined = fit.is_undetermined(k);
            let matches = match (printed, undetermined) {
                (Some(p), false) => {
                    compared += 1;
                    let ulp = unit_in_last_place(text).unwrap_or(f64::INFINITY);
                    let ok = (fitted - p).abs() <= 0.51 * ulp;
                    matching += ok as usize;
                    max_rel = max_rel.max((fitted - p).abs() / p.abs());
                    Some(ok)
                }
                (None, _) => {
                    illegible += 1;
                    None
                }
                _ => None,
            };
            cells.push(CoefficientCell {
                k: k + 1,
                exponents: poly27_exponents(k),
                output: out,
                printed,
                fitted,
                undetermined,
                matches,
            });
        }
    }
    Ok(CoefficientComparison {
        section: name.into(),
        rows: report.rows,
        rank: report.rank,
        condition_number: report.condition_number,
        undetermined: report.undetermined.clone(),
        cells_compared: compared,
        cells_matching: matching,
        cells_illegible: illegible,
        max_rel_diff: max_rel,
        cells,
    })
}

fn tip_errors(name: &str, section: &Section<f64>, data: &SpatialData) -> Result<SectionTipErrors> {
    let (_, report) = fit_poly27(section, data)?;
    let mut lev: Vec<(usize, f64)> = report.per_row.iter().map(|r| (r.row, r.leverage)).collect();
    lev.sort_by(|a, b| b.1.total_cmp(&a.1));
    lev.truncate(5);
    Ok(SectionTipErrors {
        section: name.into(),
        rows: report.rows,
        train_rms_m: report.tip_rms,
        cv_rms_m: report.tip_cv_rms,
        cv_median_m: report.tip_cv_median,
        high_leverage_rows: lev,
    })
}

fn two_section(mdata: &SpatialData, ddata: &SpatialData) -> Result<TwoSection> {
    let (ms, ds) = (Section::thesis_middle(), Section::thesis_distal());
    let (mfit, _) = fit_poly27(&ms, mdata)?;
    let (dfit, _) = fit_poly27(&ds, ddata)?;
    let mt = spatial_targets(&ms, mdata)?;
    let dt = spatial_targets(&ds, ddata)?;
    let n = mdata.len().min(ddata.len());
    let (mut train, mut cv) = (Vec::new(), Vec::new());
    let predict = |sec: &Section<f64>, y: [f64; 4]| sec.arc_from_modeled([y[1], y[2], y[3]], y[0]).ok();
    for i in 0..n {
        let measured = chain_tip(
            &[mdata.arc(i, &ms)?, ddata.arc(i, &ds)?],
            THESIS_SECTION_OFFSET_RAD,
        );
        let pm = mfit.model.evaluate(mdata.sigma[i]);
        let pd = dfit.model.evaluate(ddata.sigma[i]);
        let fm = [pm.compression, pm.modeled[0], pm.modeled[1], pm.modeled[2]];
        let fd = [pd.compression, pd.modeled[0], pd.modeled[1], pd.modeled[2]];
        train.push(match (predict(&ms, fm), predict(&ds, fd)) {
            (Some(a), Some(b)) => Some((chain_tip(&[a, b], THESIS_SECTION_OFFSET_RAD) - measured).norm()),
            _ => None,
        });
        let lm = mfit.loo_prediction(mdata.sigma[i], mt[i]);
        let ld = dfit.loo_prediction(ddata.sigma[i], dt[i]);
        cv.push(
            match (lm.and_then(|y| predict(&ms, y)), ld.and_then(|y| predict(&ds, y))) {
                (Some(a), Some(b)) => Some((chain_tip(&[a, b], THESIS_SECTION_OFFSET_RAD) - measured).norm()),
                _ => None,
            },
        );
    }
    let rms = |v: &[Option<f64>]| -> Option<f64> {
        let vals: Option<Vec<f64>> = v.iter().copied().collect();
        vals.map(|v| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt())
    };
    Ok(TwoSection {
        synthetic: true,
        pairing: format!(
            "row i of the {} fitted Appendix B rows with row i of the {} Appendix A rows, i = 1..{n} (as listing D.8: two separate single-section experiments)",
            mdata.len(),
            ddata.len()
        ),
        rows: n,
        train_rms_m: rms(&train),
        cv_rms_m: rms(&cv),
    })
}

/// Recomputes everything from the shipped data (the copy embedded at build time).
pub fn reproduce() -> Result<Reproduction> {
    reproduce_from(&ThesisData::embedded()?)
}

/// Recomputes everything from the given data sets.
pub fn reproduce_from(sets: &ThesisData) -> Result<Reproduction> {
    let mut planar = Vec::new();
    for (((name, listing, _), (_, m_printed, n_printed)), data) in thesis::PLANAR_SETS
        .iter()
        .zip(thesis::PRINTED_PLANAR)
        .zip(&sets.planar)
    {
        let (model, report) = fit_planar(&thesis::planar_section(name), data)?;
        planar.push(PlanarComparison {
            set: name.to_string(),
            listing: listing.to_string(),
            rows: data.len(),
            m_printed,
            m_fit: model.m,
            m_rel_diff: (model.m - m_printed) / m_printed.abs(),
            n_printed,
            n_fit: model.n,
            n_rel_diff: (model.n - n_printed) / n_printed.abs(),
            tip_rms_m: report.tip_rms,
        });
    }
    let distal_mean = MeanComparison {
        m_printed: -3.648e-5,
        m_fit: 0.5 * (planar[0].m_fit + planar[1].m_fit),
        n_printed: -4.12e-4,
        n_fit: 0.5 * (planar[0].n_fit + planar[1].n_fit),
    };
    let (ds, ms) = (Section::thesis_distal(), Section::thesis_middle());
    let a = &sets.appendix_a;
    let b = sets.appendix_b.thesis_fit_rows();
    let appendix_c = vec![
        compare_coefficients("distal", &sets.appendix_c_distal, &ds, a)?,
        compare_coefficients("middle", &sets.appendix_c_middle, &ms, &b)?,
    ];
    let tip_errors = vec![tip_errors("distal", &ds, a)?, tip_errors("middle", &ms, &b)?];
    Ok(Reproduction {
        data: sets.origin.clone(),
        planar,
        distal_mean,
        appendix_c,
        tip_errors,
        two_section: two_section(&b, a)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ulp_of_printed_numbers() {
        assert_eq!(unit_in_last_place("-6.72E-05"), Some(1e-7));
        assert!((unit_in_last_place("-0.0030884").unwrap() - 1e-7).abs() < 1e-20);
        assert!((unit_in_last_place("0.067439").unwrap() - 1e-6).abs() < 1e-20);
    }
}
