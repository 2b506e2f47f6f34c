//! `cable.fit_section`: one section's calibration by model selection
//! ([`cable_calib::selection::select_section`], the code behind `cable-cli fit --model
//! auto|FAMILY`), and the held-out predictions behind its figures.

use cable_calib::selection::{
    cross_validate, kfold, loo_folds, select_section, Family, SectionSelection, SelectionOptions, WarmStart,
};
use cable_core::family::UncertaintyStatus;
use cable_core::nalgebra::Vector3;
use cable_core::Section;
use cable_io::dataset::SpatialData;
use cable_io::CalibrationFile;
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use crate::arrays::{bool_array, c_order, len_of, new_array, rows_of, F64Array};
use crate::errors::{core_error, DomainError, FitError, NonFiniteError, ShapeError, UnknownNameError};
use crate::interrupt::detach_interruptible;
use crate::shape::geometry;

fn no_row() -> Option<usize> {
    None
}

/// The names `Family::parse` accepts, for error messages.
fn family_names() -> String {
    "thesis27, ridge27, kernel, kernel_sqrt, poly1..poly4, ridge1..ridge4, polar1..polar4".to_string()
}

fn parse_family(name: &str) -> PyResult<Family> {
    Family::parse(name).ok_or_else(|| {
        UnknownNameError::new_err((
            format!("no model family named `{name}`; known: {}", family_names()),
            no_row(),
            no_row(),
        ))
    })
}

/// default_families()
/// --
///
/// The candidate families of `model="auto"` (`Family::defaults`), by name.
#[pyfunction]
pub fn default_families() -> Vec<String> {
    Family::defaults().iter().map(Family::name).collect()
}

fn selection_error(e: cable_calib::Error) -> PyErr {
    let message = e.to_string();
    match e {
        cable_calib::Error::File(cable_io::Error::Model { source, .. }) => {
            core_error(source, message, None, None)
        }
        _ => FitError::new_err((message, no_row(), no_row())),
    }
}

/// One section's model selection: every candidate family fitted on all rows and
/// cross-validated, one chosen. Private: use `cable.fit_section`.
#[pyclass(name = "SelectionCore", module = "cable._cable", frozen)]
#[derive(Debug)]
pub struct SelectionCore {
    selection: SectionSelection,
    /// The data label (`data/appendix_a_distal.csv`, ...).
    label: String,
}

#[pymethods]
impl SelectionCore {
    /// fit(counts, phi, theta, radius, rows, length, tendon_radius, springs=True, tendon_angles=None, families=None, folds=5, repeats=5, loo=True, label=None)
    /// --
    ///
    /// Runs `select_section` on measured shapes: counts (N, 3), bending angle phi (N,)
    /// rad >= 0, plane angle theta (N,) rad, radius of curvature (N,) m > 0 (inf when
    /// straight), 1-based row labels (N,). `families`: names (None: the defaults).
    #[staticmethod]
    #[pyo3(signature = (counts, phi, theta, radius, rows, length, tendon_radius, springs=true,
        tendon_angles=None, families=None, folds=5, repeats=5, loo=true, label=None))]
    #[allow(clippy::too_many_arguments)]
    fn fit(
        py: Python<'_>,
        counts: PyReadonlyArrayDyn<'_, f64>,
        phi: PyReadonlyArrayDyn<'_, f64>,
        theta: PyReadonlyArrayDyn<'_, f64>,
        radius: PyReadonlyArrayDyn<'_, f64>,
        rows: Vec<usize>,
        length: f64,
        tendon_radius: f64,
        springs: bool,
        tendon_angles: Option<[f64; 3]>,
        families: Option<Vec<String>>,
        folds: usize,
        repeats: usize,
        loo: bool,
        label: Option<String>,
    ) -> PyResult<Self> {
        let label = label.unwrap_or_else(|| "<arrays>".to_string());
        let n = rows_of(&counts, "counts", 3)?;
        len_of(&phi, "phi", Some(n))?;
        len_of(&theta, "theta", Some(n))?;
        len_of(&radius, "radius", Some(n))?;
        if rows.len() != n {
            return Err(ShapeError::new_err((
                format!("rows: expected {n} row labels, got {}", rows.len()),
                no_row(),
                no_row(),
            )));
        }
        let section: Section<f64> = geometry(length, tendon_radius, tendon_angles, springs)?;
        let families = match families {
            None => Family::defaults(),
            Some(names) if names.is_empty() => {
                return Err(FitError::new_err((
                    "families: no candidate families given".to_string(),
                    no_row(),
                    no_row(),
                )))
            }
            Some(names) => names
                .iter()
                .map(|s| parse_family(s))
                .collect::<PyResult<Vec<_>>>()?,
        };
        let (cv, pv, tv, rv) = (
            counts.as_array(),
            phi.as_array(),
            theta.as_array(),
            radius.as_array(),
        );
        let (c, p, t, r) = (c_order(&cv), c_order(&pv), c_order(&tv), c_order(&rv));
        for i in 0..n {
            let row = Some(i);
            if c[3 * i..3 * i + 3].iter().any(|v| !v.is_finite()) {
                return Err(NonFiniteError::new_err((
                    format!("row {i}: counts not finite"),
                    row,
                    no_row(),
                )));
            }
            if !p[i].is_finite() || !t[i].is_finite() || r[i].is_nan() {
                return Err(NonFiniteError::new_err((
                    format!("row {i}: phi, theta or the radius of curvature is not finite"),
                    row,
                    no_row(),
                )));
            }
            if p[i] < 0.0 {
                return Err(DomainError::new_err((
                    format!("row {i}: bending angle phi = {} rad is negative", p[i]),
                    row,
                    no_row(),
                )));
            }
            if !(r[i] > 0.0) || (r[i].is_infinite() && p[i] != 0.0) {
                return Err(DomainError::new_err((
                    format!(
                        "row {i}: radius of curvature {} m (arc length / phi) must be positive and finite \
                         unless phi = 0",
                        r[i]
                    ),
                    row,
                    no_row(),
                )));
            }
        }
        let data = SpatialData {
            source: label.clone(),
            lines: (1..=n).collect(),
            row: rows,
            sigma: c.chunks_exact(3).map(|r| [r[0], r[1], r[2]]).collect(),
            phi: p.to_vec(),
            lambda: r.to_vec(),
            theta: t.to_vec(),
            in_thesis_fit: None,
        };
        let options = SelectionOptions {
            families,
            folds,
            repeats,
            loo,
            ..SelectionOptions::default()
        };
        let selection = detach_interruptible(py, true, || select_section(&section, &data, &label, &options))?
            .map_err(selection_error)?;
        Ok(Self { selection, label })
    }

    /// The chosen family's name.
    #[getter]
    fn family(&self) -> String {
        self.selection.best().report.family.clone()
    }

    /// The data label.
    #[getter]
    fn label(&self) -> String {
        self.label.clone()
    }

    /// Row labels of the fitted rows.
    #[getter]
    fn rows(&self) -> Vec<usize> {
        self.selection.problem.rows.clone()
    }

    /// The candidates' family names, in order.
    #[getter]
    fn families(&self) -> Vec<String> {
        self.selection
            .scored
            .iter()
            .map(|s| s.report.family.clone())
            .collect()
    }

    /// report_json()
    /// --
    ///
    /// `SectionSelection::to_json()`: the report of `cable-cli fit --format json` without
    /// the CLI's context keys.
    fn report_json(&self) -> String {
        serde_json::to_string(&self.selection.to_json())
            .unwrap_or_else(|_| unreachable!("plain data serializes"))
    }

    /// file_json(name, data_note, description=None)
    /// --
    ///
    /// A one-section calibration file (pretty JSON) with the chosen model.
    #[pyo3(signature = (name, data_note, description=None))]
    fn file_json(&self, name: &str, data_note: &str, description: Option<String>) -> String {
        let mut file = CalibrationFile::single(self.selection.section_entry(name, data_note));
        file.description = description;
        file.to_json()
    }

    /// held_out(family, method="loo", seed=1)
    /// --
    ///
    /// Held-out predictions of `family` on the fitted rows (every fold refitted from its
    /// own training rows): (measured tips (N, 3) m, predicted tips (N, 3) m, NaN where a
    /// fold gave no shape; covariances (N, 3, 3) m^2, +inf unbounded, NaN unavailable;
    /// extrapolated (N,) bool). `method`: `loo` or `kfold` (5 folds of seed `seed`).
    #[pyo3(signature = (family, method="loo", seed=1))]
    fn held_out<'py>(
        &self,
        py: Python<'py>,
        family: &str,
        method: &str,
        seed: u64,
    ) -> PyResult<(
        F64Array<'py>,
        F64Array<'py>,
        F64Array<'py>,
        Bound<'py, PyArrayDyn<bool>>,
    )> {
        let learner = parse_family(family)?;
        let problem = &self.selection.problem;
        let n = problem.len();
        let folds = match method {
            "loo" => loo_folds(n),
            "kfold" => kfold(n, self.selection.options.folds, seed),
            _ => {
                return Err(UnknownNameError::new_err((
                    format!("no cross-validation method named `{method}`; known: loo, kfold"),
                    no_row(),
                    no_row(),
                )))
            }
        };
        let result = detach_interruptible(py, true, || {
            cross_validate(&learner, problem, &folds, &WarmStart::new())
        })?;
        let (mut measured, mut predicted, mut cov, mut extrapolated) = (
            vec![0.0; 3 * n],
            vec![f64::NAN; 3 * n],
            vec![f64::NAN; 9 * n],
            vec![false; n],
        );
        for h in &result.held_out {
            let i = h.index;
            let m: Vector3<f64> = problem.tips[i];
            measured[3 * i..3 * i + 3].copy_from_slice(&[m.x, m.y, m.z]);
            if let Some(e) = h.error {
                let p = m + e;
                predicted[3 * i..3 * i + 3].copy_from_slice(&[p.x, p.y, p.z]);
            }
            let fill = match (h.status, h.covariance) {
                (Some(UncertaintyStatus::Bounded), Some(c)) => Some(c),
                (Some(UncertaintyStatus::Unbounded), _) => Some([[f64::INFINITY; 3]; 3]),
                _ => None,
            };
            if let Some(c) = fill {
                for a in 0..3 {
                    cov[9 * i + 3 * a..9 * i + 3 * a + 3].copy_from_slice(&c[a]);
                }
            }
            extrapolated[i] = h.extrapolated;
        }
        Ok((
            new_array(py, measured, &[n, 3]),
            new_array(py, predicted, &[n, 3]),
            new_array(py, cov, &[n, 3, 3]),
            bool_array(py, extrapolated, &[n]),
        ))
    }

    /// The section geometry: (length m, tendon radius m, tendon angles rad, springs).
    #[getter]
    fn geometry(&self) -> (f64, f64, [f64; 3], bool) {
        let s = &self.selection.problem.section;
        (s.length(), s.tendon_radius(), s.tendon_angles(), s.has_springs())
    }
}
