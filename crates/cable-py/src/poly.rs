//! The count models: `PolyCore` (the 27-term model of eq. 5.38 with its fit) and the
//! planar fit.

use cable_batch::model as batch;
use cable_core::DEFAULT_TENDON_ANGLES_RAD;
use cable_core::{PlanarModel, Poly27, Poly27Fit, POLY27_TERMS};
use cable_io::calibration::{patterns_to_sets, FitSummary, ModelEntry, SectionEntry};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use crate::arrays::*;
use crate::errors::*;
use crate::shape::geometry;

#[derive(Debug, Clone)]
pub(crate) struct Summary {
    data: String,
    rows: usize,
    rank: usize,
    condition_number: f64,
    undetermined: Vec<[u8; 3]>,
    rms: [f64; 4],
    cv_rms: Option<[f64; 4]>,
    tip_rms: Option<f64>,
    tip_cv_rms: Option<f64>,
}

pub(crate) fn values(v: cable_io::calibration::OutputValues) -> [f64; 4] {
    [v.c, v.l1, v.l2, v.l3]
}

impl From<&FitSummary> for Summary {
    fn from(f: &FitSummary) -> Self {
        Self {
            data: f.data.clone(),
            rows: f.rows,
            rank: f.rank,
            condition_number: f.condition_number,
            undetermined: f.undetermined.clone(),
            rms: values(f.rms_m),
            cv_rms: f.cv_rms_m.map(values),
            tip_rms: f.tip_rms_m,
            tip_cv_rms: f.tip_cv_rms_m,
        }
    }
}

/// The 27-term count model of eq. 5.38, with its fit diagnostics. Private: use
/// `cable.PolyModel`.
#[pyclass(name = "PolyCore", module = "cable._cable", frozen)]
#[derive(Debug)]
pub(crate) struct PolyCore {
    model: Poly27<f64>,
    fit: Option<Box<Poly27Fit<f64>>>,
    summary: Option<Summary>,
    /// The counts of the fitted rows (the file's `training_counts`), when known.
    training_counts: Option<Vec<[f64; 3]>>,
}

impl PolyCore {
    /// A model from the `model` entry of a calibration-file section (family poly27),
    /// validated through the file code path with a placeholder geometry.
    pub(crate) fn from_entry(entry: ModelEntry) -> PyResult<Self> {
        let (summary, training_counts) = match &entry {
            ModelEntry::Poly27 {
                fit, training_counts, ..
            } => (fit.as_ref().map(Summary::from), training_counts.clone()),
            _ => {
                return Err(CalibrationError::new_err((
                    "model: expected family `poly27`".to_string(),
                    None::<usize>,
                    None::<usize>,
                )))
            }
        };
        let cs = SectionEntry {
            name: "model".into(),
            length_m: 1.0,
            tendon_radius_m: 0.001,
            tendon_angles_rad: DEFAULT_TENDON_ANGLES_RAD,
            springs: true,
            synthetic: false,
            model: entry,
        }
        .to_core("<model>")
        .map_err(io_error)?;
        match cs.model {
            cable_core::CountModel::Poly27(model) => Ok(Self {
                model,
                fit: None,
                summary,
                training_counts,
            }),
            _ => unreachable!("family checked above"),
        }
    }

    pub(crate) fn need_fit(&self) -> PyResult<&Poly27Fit<f64>> {
        self.fit.as_deref().ok_or_else(|| {
            FitError::new_err((
                "this model was loaded from coefficients, not fitted in this session: leverage and \
                 leave-one-out predictions need the fit (use PolyModel.fit)"
                    .to_string(),
                None::<usize>,
                None::<usize>,
            ))
        })
    }

    pub(crate) fn entry(&self) -> ModelEntry {
        ModelEntry::Poly27 {
            coefficients_m: self.model.coefficients.to_vec(),
            count_range: self.model.domain.range,
            active_channel_sets: patterns_to_sets(self.model.domain.patterns),
            fit: self.summary.as_ref().map(|s| FitSummary {
                data: s.data.clone(),
                rows: s.rows,
                rank: s.rank,
                condition_number: s.condition_number,
                undetermined: s.undetermined.clone(),
                rms_m: s.rms.into(),
                cv_rms_m: s.cv_rms.map(Into::into),
                tip_rms_m: s.tip_rms,
                tip_cv_rms_m: s.tip_cv_rms,
            }),
            training_counts: self.training_counts.clone(),
        }
    }
}

#[pymethods]
impl PolyCore {
    /// fit(counts, targets, data=None)
    /// --
    ///
    /// Least-squares fit to counts (N, 3) and targets (N, 4) = (c, l1, l2, l3) in m.
    #[staticmethod]
    #[pyo3(signature = (counts, targets, data=None))]
    fn fit(
        py: Python<'_>,
        counts: PyReadonlyArrayDyn<'_, f64>,
        targets: PyReadonlyArrayDyn<'_, f64>,
        data: Option<String>,
    ) -> PyResult<Self> {
        let n = rows_of(&counts, "counts", 3)?;
        let m = rows_of(&targets, "targets", 4)?;
        if m != n {
            return Err(ShapeError::new_err((
                format!("targets: expected shape ({n}, 4) to match counts, got shape ({m}, 4)"),
                None::<usize>,
                None::<usize>,
            )));
        }
        let (cv, tv) = (counts.as_array(), targets.as_array());
        let (out, training_counts) = py
            .detach(|| {
                let c = c_order(&cv);
                let out = batch::fit_poly(&c, &c_order(&tv))?;
                Ok((
                    out,
                    c.chunks_exact(3).map(|r| [r[0], r[1], r[2]]).collect::<Vec<_>>(),
                ))
            })
            .map_err(batch_error)?;
        let f = &out.fit;
        let summary = Summary {
            data: data.unwrap_or_else(|| format!("{n} rows fitted with cable.PolyModel.fit")),
            rows: f.rows,
            rank: f.rank,
            condition_number: f.condition_number,
            undetermined: f.undetermined_exponents().collect(),
            rms: f.rms,
            cv_rms: out.cv_rms,
            tip_rms: None,
            tip_cv_rms: None,
        };
        Ok(Self {
            model: f.model,
            fit: Some(Box::new(out.fit)),
            summary: Some(summary),
            training_counts: Some(training_counts),
        })
    }

    /// The number of fitted rows whose counts the model stores (the file's
    /// `training_counts`, which inverse kinematics uses), or None.
    #[getter]
    fn training_rows(&self) -> Option<usize> {
        self.training_counts.as_ref().map(Vec::len)
    }

    /// Coefficients (27, 4), Appendix C order, columns c, l1, l2, l3 (m per count^p).
    #[getter]
    fn coefficients<'py>(&self, py: Python<'py>) -> F64Array<'py> {
        let v: Vec<f64> = self.model.coefficients.iter().flatten().copied().collect();
        new_array(py, v, &[POLY27_TERMS, 4])
    }

    /// [min, max] per channel (3, 2).
    #[getter]
    fn count_range<'py>(&self, py: Python<'py>) -> F64Array<'py> {
        let v: Vec<f64> = self.model.domain.range.iter().flatten().copied().collect();
        new_array(py, v, &[3, 2])
    }

    /// 1-based channel lists that occurred in the fit data.
    #[getter]
    fn active_channel_sets(&self) -> Vec<Vec<u8>> {
        patterns_to_sets(self.model.domain.patterns)
    }

    #[getter]
    fn has_fit(&self) -> bool {
        self.fit.is_some()
    }

    #[getter]
    fn has_summary(&self) -> bool {
        self.summary.is_some()
    }

    #[getter]
    fn rows(&self) -> Option<usize> {
        self.summary.as_ref().map(|s| s.rows)
    }

    #[getter]
    fn rank(&self) -> Option<usize> {
        self.summary.as_ref().map(|s| s.rank)
    }

    #[getter]
    fn condition_number(&self) -> Option<f64> {
        self.summary.as_ref().map(|s| s.condition_number)
    }

    #[getter]
    fn undetermined(&self) -> Option<Vec<(u8, u8, u8)>> {
        self.summary
            .as_ref()
            .map(|s| s.undetermined.iter().map(|e| (e[0], e[1], e[2])).collect())
    }

    #[getter]
    fn rms(&self) -> Option<[f64; 4]> {
        self.summary.as_ref().map(|s| s.rms)
    }

    #[getter]
    fn cv_rms(&self) -> Option<[f64; 4]> {
        self.summary.as_ref().and_then(|s| s.cv_rms)
    }

    #[getter]
    fn data(&self) -> Option<String> {
        self.summary.as_ref().map(|s| s.data.clone())
    }

    /// predict(counts)
    /// --
    ///
    /// (N, 4) predictions c, l1, l2, l3 (m) for counts (N, 3).
    fn predict<'py>(&self, py: Python<'py>, counts: PyReadonlyArrayDyn<'py, f64>) -> PyResult<F64Array<'py>> {
        let n = rows_of(&counts, "counts", 3)?;
        let cv = counts.as_array();
        let mut out = zeros("predictions", &[n, 4])?;
        py.detach(|| batch::poly_predict(&self.model, &c_order(&cv), &mut out))
            .map_err(batch_error)?;
        Ok(new_array(py, out, &[n, 4]))
    }

    /// leverage(counts)
    /// --
    ///
    /// (N,) hat values of counts (N, 3).
    fn leverage<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<F64Array<'py>> {
        let fit = self.need_fit()?;
        let n = rows_of(&counts, "counts", 3)?;
        let cv = counts.as_array();
        let mut out = zeros("leverage", &[n])?;
        py.detach(|| batch::poly_leverage(fit, &c_order(&cv), &mut out))
            .map_err(batch_error)?;
        Ok(new_array(py, out, &[n]))
    }

    /// loo_predict(counts, targets)
    /// --
    ///
    /// (N, 4) leave-one-out predictions for training rows.
    fn loo_predict<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        targets: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<F64Array<'py>> {
        let fit = self.need_fit()?;
        let n = rows_of(&counts, "counts", 3)?;
        let m = rows_of(&targets, "targets", 4)?;
        if m != n {
            return Err(ShapeError::new_err((
                format!("targets: expected shape ({n}, 4) to match counts, got shape ({m}, 4)"),
                None::<usize>,
                None::<usize>,
            )));
        }
        let (cv, tv) = (counts.as_array(), targets.as_array());
        let mut out = zeros("predictions", &[n, 4])?;
        py.detach(|| batch::poly_loo(fit, &c_order(&cv), &c_order(&tv), &mut out))
            .map_err(batch_error)?;
        Ok(new_array(py, out, &[n, 4]))
    }

    /// coverage(counts)
    /// --
    ///
    /// (N,) uint8 coverage codes: 0 covered, 1 outside the fitted range, 2 unseen pattern.
    fn coverage<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        let n = rows_of(&counts, "counts", 3)?;
        let cv = counts.as_array();
        let mut out = zeros("coverage", &[n])?;
        py.detach(|| batch::poly_coverage(&self.model, &c_order(&cv), &mut out))
            .map_err(batch_error)?;
        Ok(u8_array(py, out, &[n]))
    }
}

/// fit_planar(counts, phi, arc_length, length, tendon_radius)
/// --
///
/// Planar slopes (m, n) in m per count. Private: use `cable.fit_planar`.
#[pyfunction]
pub(crate) fn fit_planar(
    py: Python<'_>,
    counts: PyReadonlyArrayDyn<'_, f64>,
    phi: PyReadonlyArrayDyn<'_, f64>,
    arc_length: PyReadonlyArrayDyn<'_, f64>,
    length: f64,
    tendon_radius: f64,
) -> PyResult<(f64, f64)> {
    let n = len_of(&counts, "counts", None)?;
    len_of(&phi, "phi", Some(n))?;
    len_of(&arc_length, "arc_length", Some(n))?;
    let section = geometry(length, tendon_radius, None, true)?;
    let (cv, pv, sv) = (counts.as_array(), phi.as_array(), arc_length.as_array());
    let m: PlanarModel<f64> = py
        .detach(|| batch::fit_planar(&section, &c_order(&cv), &c_order(&pv), &c_order(&sv)))
        .map_err(batch_error)?;
    Ok((m.m, m.n))
}
