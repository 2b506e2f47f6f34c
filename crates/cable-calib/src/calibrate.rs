//! Fitting a section's count model to a data set, with the report users need to judge
//! it: residuals per output, rank and conditioning, undetermined monomials, and tip
//! position errors against the measured shapes, in training and leave-one-out.

use cable_core::{CalibratedSection, CountModel, PlanarArc, PlanarFit, PlanarModel, Poly27Fit, Section};
use serde::Serialize;

use crate::{Error, Result};
use cable_io::calibration::{FitSummary, ModelEntry, OutputValues, SectionEntry};
use cable_io::dataset::{PlanarData, SpatialData};

/// The fit report of the 27-term model. Field names are part of `cable-cli fit
/// --format json`.
#[derive(Debug, Clone, Serialize)]
pub struct Poly27Report {
    /// Always `"poly27"`.
    pub model: &'static str,
    /// Rows fitted.
    pub rows: usize,
    /// Rank of the design (27 when fully determined).
    pub rank: usize,
    /// Condition number of the column-scaled design over the determined monomials.
    pub condition_number: f64,
    /// Exponent triples of undetermined monomials.
    pub undetermined: Vec<[u8; 3]>,
    /// Training RMS residual per output (m).
    pub rms: OutputValues,
    /// Leave-one-out RMS residual per output (m); `None` when a row has leverage 1.
    pub cv_rms: Option<OutputValues>,
    /// Training RMS Euclidean tip error against the measured shapes (m).
    pub tip_rms: Option<f64>,
    /// Leave-one-out RMS tip error (m).
    pub tip_cv_rms: Option<f64>,
    /// Median leave-one-out tip error (m).
    pub tip_cv_median: Option<f64>,
    /// Per-row diagnostics, in data order.
    pub per_row: Vec<RowDiagnostics>,
}

/// Diagnostics of one data row.
#[derive(Debug, Clone, Serialize)]
pub struct RowDiagnostics {
    /// The row number of the data set (the `row` column, or 1-based position).
    pub row: usize,
    /// Leverage (hat value) of the row.
    pub leverage: f64,
    /// Training tip error (m), `None` when the model gives no physical shape.
    pub tip_error_m: Option<f64>,
    /// Leave-one-out tip error (m).
    pub tip_cv_error_m: Option<f64>,
}

fn rms(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0usize);
    for v in values {
        s += v * v;
        n += 1;
    }
    (n > 0).then(|| (s / n as f64).sqrt())
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// The targets (c, l1, l2, l3) of every row: the measured shape through eqs. 5.20-5.25.
pub fn spatial_targets(section: &Section<f64>, data: &SpatialData) -> Result<Vec<[f64; 4]>> {
    (0..data.len())
        .map(|i| {
            let a = section.actuation(&data.arc(i, section)?);
            Ok([a.compression, a.modeled[0], a.modeled[1], a.modeled[2]])
        })
        .collect()
}

fn tip_error(section: &Section<f64>, outputs: [f64; 4], measured: &cable_core::Arc<f64>) -> Option<f64> {
    let arc = section
        .arc_from_modeled([outputs[1], outputs[2], outputs[3]], outputs[0])
        .ok()?;
    Some((arc.tip() - measured.tip()).norm())
}

/// Fits the 27-term model (eq. 5.38) by least squares to a spatial data set.
pub fn fit_poly27(section: &Section<f64>, data: &SpatialData) -> Result<(Poly27Fit<f64>, Poly27Report)> {
    let targets = spatial_targets(section, data)?;
    let fit = Poly27Fit::fit(&data.sigma, &targets).map_err(|source| Error::Fit {
        context: match source {
            cable_core::FitError::NonFiniteCount { row, .. }
            | cable_core::FitError::NonFiniteTarget { row, .. } => data.row_context(row),
            _ => data.source.clone(),
        },
        source,
    })?;
    let mut per_row = Vec::with_capacity(data.len());
    let mut loo_sq = [0.0f64; 4];
    let mut loo_ok = true;
    for i in 0..data.len() {
        let measured = data.arc(i, section)?;
        let p = fit.model.evaluate(data.sigma[i]);
        let fitted = [p.compression, p.modeled[0], p.modeled[1], p.modeled[2]];
        let loo = fit.loo_prediction(data.sigma[i], targets[i]);
        match loo {
            Some(l) => {
                for o in 0..4 {
                    loo_sq[o] += (l[o] - targets[i][o]).powi(2);
                }
            }
            None => loo_ok = false,
        }
        per_row.push(RowDiagnostics {
            row: data.row[i],
            leverage: fit.leverage(data.sigma[i]),
            tip_error_m: tip_error(section, fitted, &measured),
            tip_cv_error_m: loo.and_then(|l| tip_error(section, l, &measured)),
        });
    }
    let n = data.len() as f64;
    let all_tips = per_row.iter().all(|r| r.tip_error_m.is_some());
    let all_cv_tips = per_row.iter().all(|r| r.tip_cv_error_m.is_some());
    let report = Poly27Report {
        model: "poly27",
        rows: fit.rows,
        rank: fit.rank,
        condition_number: fit.condition_number,
        undetermined: fit.undetermined_exponents().collect(),
        rms: fit.rms.into(),
        cv_rms: loo_ok.then(|| OutputValues::from(loo_sq.map(|s| (s / n).sqrt()))),
        tip_rms: if all_tips {
            rms(per_row.iter().filter_map(|r| r.tip_error_m))
        } else {
            None
        },
        tip_cv_rms: if all_cv_tips {
            rms(per_row.iter().filter_map(|r| r.tip_cv_error_m))
        } else {
            None
        },
        tip_cv_median: if all_cv_tips {
            median(per_row.iter().filter_map(|r| r.tip_cv_error_m).collect())
        } else {
            None
        },
        per_row,
    };
    Ok((fit, report))
}

impl Poly27Report {
    /// The summary stored in a calibration file.
    pub fn summary(&self, data: &str) -> FitSummary {
        FitSummary {
            data: data.to_string(),
            rows: self.rows,
            rank: self.rank,
            condition_number: self.condition_number,
            undetermined: self.undetermined.clone(),
            rms_m: self.rms,
            cv_rms_m: self.cv_rms,
            tip_rms_m: self.tip_rms,
            tip_cv_rms_m: self.tip_cv_rms,
        }
    }
}

/// A fitted section as a calibration-file entry, storing the counts of the fitted rows
/// (`training_counts`, `data.sigma` for [`fit_poly27`]) for the coverage envelope of
/// inverse kinematics.
pub fn poly27_entry(
    name: &str,
    section: &Section<f64>,
    fit: &Poly27Fit<f64>,
    report: &Poly27Report,
    data: &str,
    training_counts: &[[f64; 3]],
) -> SectionEntry {
    let cs = CalibratedSection {
        section: *section,
        model: CountModel::Poly27(fit.model),
    };
    let mut entry = SectionEntry::from_core(name, &cs, false, Some(report.summary(data)));
    if let ModelEntry::Poly27 {
        training_counts: t, ..
    } = &mut entry.model
    {
        *t = (!training_counts.is_empty()).then(|| training_counts.to_vec());
    }
    entry
}

/// The fit report of the planar model.
#[derive(Debug, Clone, Serialize)]
pub struct PlanarReport {
    /// Always `"planar"`.
    pub model: &'static str,
    /// Rows fitted.
    pub rows: usize,
    /// Length slope m (m per count).
    pub m: f64,
    /// Compression slope n (m per count).
    pub n: f64,
    /// RMS residual of the modeled length change dl = -3 phi r / 2 (m).
    pub rms_dl: f64,
    /// RMS residual of the compression c (m).
    pub rms_c: f64,
    /// RMS planar tip error against the measured shapes (m).
    pub tip_rms: Option<f64>,
}

/// Tip of the planar model for one count (eqs. 5.14-5.15, 5.18), bending positive.
pub fn planar_model_tip(section: &Section<f64>, model: &PlanarModel<f64>, sigma: f64) -> Option<[f64; 2]> {
    let dl = model.m * sigma;
    let c = model.n * sigma;
    let phi = (2.0 * dl / (3.0 * section.tendon_radius())).abs();
    let s = section.length() + c + dl / 3.0;
    let t = PlanarArc::new(phi / s, s).ok()?.transform().translation;
    Some([t.x, t.y])
}

/// Fits the planar slopes through the origin (listings D.1-D.3).
pub fn fit_planar(section: &Section<f64>, data: &PlanarData) -> Result<(PlanarModel<f64>, PlanarReport)> {
    let mut f = PlanarFit::new(section);
    for i in 0..data.len() {
        f.push(data.sigma[i], data.phi[i], data.s[i])
            .map_err(|source| Error::Fit {
                context: format!("{}:{}", data.source, data.lines[i]),
                source,
            })?;
    }
    let model = f.finish().map_err(|source| Error::Fit {
        context: data.source.clone(),
        source,
    })?;
    let (mut sdl, mut sc) = (0.0, 0.0);
    let mut tips = Vec::new();
    for i in 0..data.len() {
        let (dl, c) = f.targets(data.phi[i], data.s[i]);
        sdl += (dl - model.m * data.sigma[i]).powi(2);
        sc += (c - model.n * data.sigma[i]).powi(2);
        let measured = PlanarArc::new(data.phi[i] / data.s[i], data.s[i])
            .ok()
            .map(|a| a.transform().translation);
        let predicted = planar_model_tip(section, &model, data.sigma[i]);
        tips.push(match (measured, predicted) {
            (Some(m), Some(p)) => Some(((m.x - p[0]).powi(2) + (m.y - p[1]).powi(2)).sqrt()),
            _ => None,
        });
    }
    let n = data.len() as f64;
    let report = PlanarReport {
        model: "planar",
        rows: data.len(),
        m: model.m,
        n: model.n,
        rms_dl: (sdl / n).sqrt(),
        rms_c: (sc / n).sqrt(),
        tip_rms: if tips.iter().all(Option::is_some) {
            rms(tips.into_iter().flatten())
        } else {
            None
        },
    };
    Ok((model, report))
}
