//! # cable-py
//!
//! The compiled, private half of the `cable` Python package: `cable._cable`. The public
//! package (`python/cable/`) is a thin Python layer over it that converts dtypes and
//! wraps results; see `crates/cable-py/README.md`.
//!
//! Every batch function here is a thin wrapper: it checks the shapes of its
//! `float64` arrays, releases the GIL (`Python::detach`), runs a plain slice kernel of
//! [`batch`] and returns new arrays. Errors become the Python exceptions of
//! `cable.errors` (one hierarchy rooted at `cable.CableError`).

use std::borrow::Cow;
use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::Instant;

use cable_core::{
    Error, FitError as CoreFitError, IkSolver, PlanarModel, Poly27, Poly27Fit, Robot, Section,
    DEFAULT_TENDON_ANGLES_RAD, POLY27_TERMS, THESIS_BASE_LENGTH_M, THESIS_DISTAL_LENGTH_M,
    THESIS_MIDDLE_LENGTH_M, THESIS_SECTION_OFFSET_RAD, THESIS_TENDON_RADIUS_M,
};
use cable_io::calibration::{patterns_to_sets, FitSummary, ModelEntry, SectionEntry};
use cable_io::{thesis, CalibrationFile};
use numpy::ndarray::{ArrayD, ArrayViewD, IxDyn};
use numpy::{IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyPermissionError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pub mod batch;
mod selection;

use batch::{BatchError, IkColumns, ShapeColumns};

// The exception classes live in Python (`cable/errors.py`) so that they can inherit
// from both `CableError` and `ValueError` / `TypeError`; they are imported on first use.
pyo3::import_exception!(cable.errors, CableError);
pyo3::import_exception!(cable.errors, ShapeError);
pyo3::import_exception!(cable.errors, NonFiniteError);
pyo3::import_exception!(cable.errors, DomainError);
pyo3::import_exception!(cable.errors, GeometryError);
pyo3::import_exception!(cable.errors, CoverageError);
pyo3::import_exception!(cable.errors, FitError);
pyo3::import_exception!(cable.errors, CalibrationError);
pyo3::import_exception!(cable.errors, UnknownNameError);

type F64Array<'py> = Bound<'py, PyArrayDyn<f64>>;

// ---------------------------------------------------------------------------------------
// Errors

fn core_error(error: Error, message: String, row: Option<usize>, section: Option<usize>) -> PyErr {
    let args = (message, row, section);
    match error {
        Error::NonFinite(_) => NonFiniteError::new_err(args),
        Error::DegenerateTendonLayout => GeometryError::new_err(args),
        Error::CountsLength | Error::OutputLength => ShapeError::new_err(args),
        _ => DomainError::new_err(args),
    }
}

fn batch_error(e: BatchError) -> PyErr {
    let message = e.to_string();
    match e {
        BatchError::Row { row, section, error } => core_error(error, message, Some(row), section),
        BatchError::Argument(error) => core_error(error, message, None, None),
        BatchError::NonFiniteTarget { row } => NonFiniteError::new_err((message, Some(row), None::<usize>)),
        BatchError::Coverage { row, section, .. } => {
            CoverageError::new_err((message, Some(row), Some(section)))
        }
        BatchError::Fit(f) => match f {
            CoreFitError::NonFiniteCount { row, .. } | CoreFitError::NonFiniteTarget { row, .. } => {
                NonFiniteError::new_err((message, Some(row), None::<usize>))
            }
            CoreFitError::DegeneratePlanarData { row } if row != usize::MAX => {
                DomainError::new_err((message, Some(row), None::<usize>))
            }
            _ => FitError::new_err((message, None::<usize>, None::<usize>)),
        },
        _ => ShapeError::new_err((message, None::<usize>, None::<usize>)),
    }
}

fn io_error(e: cable_io::Error) -> PyErr {
    let message = e.to_string();
    match &e {
        cable_io::Error::Io { source, .. } => match source.kind() {
            std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(message),
            std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(message),
            _ => PyOSError::new_err(message),
        },
        _ => CalibrationError::new_err((message, None::<usize>, None::<usize>)),
    }
}

fn geometry(
    length: f64,
    tendon_radius: f64,
    tendon_angles: Option<[f64; 3]>,
    springs: bool,
) -> PyResult<Section<f64>> {
    Section::with_tendon_angles(
        length,
        tendon_radius,
        tendon_angles.unwrap_or(DEFAULT_TENDON_ANGLES_RAD),
        springs,
    )
    .map_err(|e| GeometryError::new_err((format!("section geometry: {e}"), None::<usize>, None::<usize>)))
}

// ---------------------------------------------------------------------------------------
// Arrays

fn fmt_shape(s: &[usize]) -> String {
    match s {
        [a] => format!("({a},)"),
        _ => format!(
            "({})",
            s.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")
        ),
    }
}

/// N of a 2-D array with `cols` columns.
fn rows_of(a: &PyReadonlyArrayDyn<'_, f64>, name: &str, cols: usize) -> PyResult<usize> {
    let shape = a.shape();
    if shape.len() != 2 || shape[1] != cols {
        return Err(ShapeError::new_err((
            format!(
                "{name}: expected an array of shape (N, {cols}), got shape {}",
                fmt_shape(shape)
            ),
            None::<usize>,
            None::<usize>,
        )));
    }
    Ok(shape[0])
}

/// N of a 1-D array; equal to `n` when given.
fn len_of(a: &PyReadonlyArrayDyn<'_, f64>, name: &str, n: Option<usize>) -> PyResult<usize> {
    let shape = a.shape();
    match (shape, n) {
        ([m], None) => Ok(*m),
        ([m], Some(n)) if *m == n => Ok(n),
        _ => Err(ShapeError::new_err((
            match n {
                Some(n) => format!(
                    "{name}: expected an array of shape ({n},), got shape {}",
                    fmt_shape(shape)
                ),
                None => format!(
                    "{name}: expected an array of shape (N,), got shape {}",
                    fmt_shape(shape)
                ),
            },
            None::<usize>,
            None::<usize>,
        ))),
    }
}

/// The elements in C order: borrowed when the array is C-contiguous, else copied
/// (Fortran order, strided and negative-stride views).
fn c_order<'a>(v: &'a ArrayViewD<'a, f64>) -> Cow<'a, [f64]> {
    match v.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(v.iter().copied().collect()),
    }
}

fn new_array<'py>(py: Python<'py>, v: Vec<f64>, shape: &[usize]) -> F64Array<'py> {
    ArrayD::from_shape_vec(IxDyn(shape), v)
        .unwrap_or_else(|_| unreachable!("kernels fill exactly the requested shape"))
        .into_pyarray(py)
}

type ShapeArrays<'py> = (
    F64Array<'py>,
    F64Array<'py>,
    F64Array<'py>,
    F64Array<'py>,
    F64Array<'py>,
);

struct ShapeBuffers([Vec<f64>; 5]);

impl ShapeBuffers {
    fn new(n: usize) -> Self {
        Self(core::array::from_fn(|_| vec![0.0; n]))
    }
    fn columns(&mut self) -> ShapeColumns<'_> {
        let [a, b, c, d, e] = &mut self.0;
        ShapeColumns {
            curvature: a,
            phi: b,
            theta: c,
            arc_length: d,
            radius: e,
        }
    }
    fn into_arrays<'py>(self, py: Python<'py>, shape: &[usize]) -> ShapeArrays<'py> {
        let [a, b, c, d, e] = self.0;
        (
            new_array(py, a, shape),
            new_array(py, b, shape),
            new_array(py, c, shape),
            new_array(py, d, shape),
            new_array(py, e, shape),
        )
    }
}

// ---------------------------------------------------------------------------------------
// Shapes and actuation

/// shape_from_lengths(lengths, length, tendon_radius, compression=None, tendon_angles=None)
/// --
///
/// Shapes (curvature, phi, theta, arc_length, radius), each (N,), from (N, 3) length
/// changes (m). Private: use `cable.shape_from_lengths`.
#[pyfunction]
#[pyo3(signature = (lengths, length, tendon_radius, compression=None, tendon_angles=None))]
fn shape_from_lengths<'py>(
    py: Python<'py>,
    lengths: PyReadonlyArrayDyn<'py, f64>,
    length: f64,
    tendon_radius: f64,
    compression: Option<PyReadonlyArrayDyn<'py, f64>>,
    tendon_angles: Option<[f64; 3]>,
) -> PyResult<ShapeArrays<'py>> {
    let n = rows_of(&lengths, "lengths", 3)?;
    if let Some(c) = &compression {
        len_of(c, "compression", Some(n))?;
    }
    let section = geometry(length, tendon_radius, tendon_angles, true)?;
    let lv = lengths.as_array();
    let cv = compression.as_ref().map(|c| c.as_array());
    let mut out = ShapeBuffers::new(n);
    py.detach(|| {
        let l = c_order(&lv);
        let c = cv.as_ref().map(c_order);
        batch::shapes_from_lengths(&section, &l, c.as_deref(), out.columns())
    })
    .map_err(batch_error)?;
    Ok(out.into_arrays(py, &[n]))
}

/// lengths_from_shape(phi, theta, arc_length, length, tendon_radius, tendon_angles=None)
/// --
///
/// (N, 3) observed length changes (m) from (N,) shapes. Private: use
/// `cable.lengths_from_shape`.
#[pyfunction]
#[pyo3(signature = (phi, theta, arc_length, length, tendon_radius, tendon_angles=None))]
fn lengths_from_shape<'py>(
    py: Python<'py>,
    phi: PyReadonlyArrayDyn<'py, f64>,
    theta: PyReadonlyArrayDyn<'py, f64>,
    arc_length: PyReadonlyArrayDyn<'py, f64>,
    length: f64,
    tendon_radius: f64,
    tendon_angles: Option<[f64; 3]>,
) -> PyResult<F64Array<'py>> {
    let n = len_of(&phi, "phi", None)?;
    len_of(&theta, "theta", Some(n))?;
    len_of(&arc_length, "arc_length", Some(n))?;
    let section = geometry(length, tendon_radius, tendon_angles, true)?;
    let (pv, tv, sv) = (phi.as_array(), theta.as_array(), arc_length.as_array());
    let mut out = vec![0.0; 3 * n];
    py.detach(|| batch::lengths_from_shapes(&section, &c_order(&pv), &c_order(&tv), &c_order(&sv), &mut out))
        .map_err(batch_error)?;
    Ok(new_array(py, out, &[n, 3]))
}

/// shape_poses(phi, theta, arc_length, section_offset)
/// --
///
/// (N, S, 4, 4) section end frames of (N, S) shapes chained by eq. 5.46. Private: use
/// `cable.shape_poses`.
#[pyfunction]
fn shape_poses<'py>(
    py: Python<'py>,
    phi: PyReadonlyArrayDyn<'py, f64>,
    theta: PyReadonlyArrayDyn<'py, f64>,
    arc_length: PyReadonlyArrayDyn<'py, f64>,
    section_offset: f64,
) -> PyResult<F64Array<'py>> {
    let shape = phi.shape().to_vec();
    if shape.len() != 2 || shape[1] == 0 || shape[1] > cable_core::MAX_SECTIONS {
        return Err(ShapeError::new_err((
            format!(
                "phi: expected an array of shape (N, S) with 1 <= S <= {}, got shape {}",
                cable_core::MAX_SECTIONS,
                fmt_shape(&shape)
            ),
            None::<usize>,
            None::<usize>,
        )));
    }
    for (name, a) in [("theta", &theta), ("arc_length", &arc_length)] {
        if a.shape() != shape.as_slice() {
            return Err(ShapeError::new_err((
                format!(
                    "{name}: expected shape {} as phi, got shape {}",
                    fmt_shape(&shape),
                    fmt_shape(a.shape())
                ),
                None::<usize>,
                None::<usize>,
            )));
        }
    }
    let (n, s) = (shape[0], shape[1]);
    let (pv, tv, sv) = (phi.as_array(), theta.as_array(), arc_length.as_array());
    let mut out = vec![0.0; 16 * s * n];
    py.detach(|| {
        batch::shape_poses(
            s,
            &c_order(&pv),
            &c_order(&tv),
            &c_order(&sv),
            section_offset,
            &mut out,
        )
    })
    .map_err(batch_error)?;
    Ok(new_array(py, out, &[n, s, 4, 4]))
}

/// split_compression(observed, springs=True)
/// --
///
/// (compression (N,), modeled (N, 3)) from (N, 3) observed changes (m). Private: use
/// `cable.split_compression`.
#[pyfunction]
#[pyo3(signature = (observed, springs=true))]
fn split_compression<'py>(
    py: Python<'py>,
    observed: PyReadonlyArrayDyn<'py, f64>,
    springs: bool,
) -> PyResult<(F64Array<'py>, F64Array<'py>)> {
    let n = rows_of(&observed, "observed", 3)?;
    // Only `springs` matters for the split.
    let section = geometry(1.0, 1.0, None, springs)?;
    let ov = observed.as_array();
    let mut c = vec![0.0; n];
    let mut m = vec![0.0; 3 * n];
    py.detach(|| batch::split_compression(&section, &c_order(&ov), &mut c, &mut m))
        .map_err(batch_error)?;
    Ok((new_array(py, c, &[n]), new_array(py, m, &[n, 3])))
}

// ---------------------------------------------------------------------------------------
// Count models

#[derive(Debug, Clone)]
struct Summary {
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

fn values(v: cable_io::calibration::OutputValues) -> [f64; 4] {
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
struct PolyCore {
    model: Poly27<f64>,
    fit: Option<Box<Poly27Fit<f64>>>,
    summary: Option<Summary>,
    /// The counts of the fitted rows (the file's `training_counts`), when known.
    training_counts: Option<Vec<[f64; 3]>>,
}

impl PolyCore {
    fn need_fit(&self) -> PyResult<&Poly27Fit<f64>> {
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

    fn entry(&self) -> ModelEntry {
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

fn u8_array<'py>(py: Python<'py>, v: Vec<u8>, shape: &[usize]) -> Bound<'py, PyArrayDyn<u8>> {
    ArrayD::from_shape_vec(IxDyn(shape), v)
        .unwrap_or_else(|_| unreachable!("kernels fill exactly the requested shape"))
        .into_pyarray(py)
}

fn bool_array<'py>(py: Python<'py>, v: Vec<bool>, shape: &[usize]) -> Bound<'py, PyArrayDyn<bool>> {
    ArrayD::from_shape_vec(IxDyn(shape), v)
        .unwrap_or_else(|_| unreachable!("kernels fill exactly the requested shape"))
        .into_pyarray(py)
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

    /// from_entry_json(text)
    /// --
    ///
    /// A model from the `model` object of a calibration-file section (family poly27).
    #[staticmethod]
    fn from_entry_json(text: &str) -> PyResult<Self> {
        let entry: ModelEntry = serde_json::from_str(text)
            .map_err(|e| CalibrationError::new_err((format!("model: {e}"), None::<usize>, None::<usize>)))?;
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
        // Validate through the file code path, with a placeholder geometry.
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

    /// entry_json()
    /// --
    ///
    /// The calibration-file `model` object (JSON text).
    fn entry_json(&self) -> String {
        serde_json::to_string(&self.entry()).unwrap_or_else(|_| unreachable!("plain data serializes"))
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
        let mut out = vec![0.0; 4 * n];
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
        let mut out = vec![0.0; n];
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
        let mut out = vec![0.0; 4 * n];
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
        let mut out = vec![0u8; n];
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
fn fit_planar(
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

// ---------------------------------------------------------------------------------------
// Robots

/// A calibrated multi-section cable and the calibration file it came from. Private: use
/// `cable.Robot`.
#[pyclass(name = "RobotCore", module = "cable._cable", frozen)]
#[derive(Debug)]
struct RobotCore {
    file: CalibrationFile,
    robot: Robot<f64>,
    /// Names the file in errors.
    source: String,
    /// The inverse-kinematics solver (`cable_calib::ik::solver`), built on first use; boxed,
    /// it is about 125 KB.
    solver: OnceLock<Box<IkSolver<f64>>>,
}

impl RobotCore {
    fn from_file(file: CalibrationFile, source: &str) -> PyResult<Self> {
        let robot = file.to_robot(source).map_err(io_error)?;
        Ok(Self {
            file,
            robot,
            source: source.to_string(),
            solver: OnceLock::new(),
        })
    }

    fn solver(&self, py: Python<'_>) -> PyResult<&IkSolver<f64>> {
        if let Some(s) = self.solver.get() {
            return Ok(s);
        }
        let built = py
            .detach(|| cable_calib::ik::solver(&self.file, &self.source))
            .map_err(io_error)?;
        Ok(self.solver.get_or_init(|| built))
    }

    fn counts_rows(&self, counts: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<usize> {
        rows_of(counts, "counts", self.robot.count_len())
    }
}

#[pymethods]
impl RobotCore {
    /// from_json(text, source="<string>")
    /// --
    ///
    /// A robot from calibration-file JSON text.
    #[staticmethod]
    #[pyo3(signature = (text, source="<string>"))]
    fn from_json(text: &str, source: &str) -> PyResult<Self> {
        let file = CalibrationFile::parse(text, source).map_err(io_error)?;
        Self::from_file(file, source)
    }

    /// load(path)
    /// --
    ///
    /// A robot from a calibration file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let file = CalibrationFile::load(&path).map_err(io_error)?;
        Self::from_file(file, &path.display().to_string())
    }

    /// save(path)
    /// --
    ///
    /// Writes the calibration file.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        self.file.save(&path).map_err(io_error)
    }

    /// to_json()
    /// --
    ///
    /// The calibration file as pretty JSON text.
    fn to_json(&self) -> String {
        self.file.to_json()
    }

    #[getter]
    fn sections(&self) -> usize {
        self.robot.len()
    }

    #[getter]
    fn section_offset(&self) -> f64 {
        self.robot.section_offset()
    }

    /// tip(counts, strict=False)
    /// --
    ///
    /// (N, 3) tip positions (m) for counts (N, 3 S).
    #[pyo3(signature = (counts, strict=false))]
    fn tip<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        strict: bool,
    ) -> PyResult<F64Array<'py>> {
        let n = self.counts_rows(&counts)?;
        let cv = counts.as_array();
        let mut out = vec![0.0; 3 * n];
        py.detach(|| batch::robot_tip(&self.robot, &c_order(&cv), strict, &mut out))
            .map_err(batch_error)?;
        Ok(new_array(py, out, &[n, 3]))
    }

    /// tip_cov(counts, strict=False)
    /// --
    ///
    /// (tips (N, 3) m, covariances (N, 3, 3) m^2) of a new measurement for counts
    /// (N, 3 S), by `Robot::tip_with_covariance` (each section's predictive covariance
    /// carried through the chain of eq. 5.46): +inf where unbounded, NaN where a model
    /// has no uncertainty.
    #[pyo3(signature = (counts, strict=false))]
    fn tip_cov<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        strict: bool,
    ) -> PyResult<(F64Array<'py>, F64Array<'py>)> {
        let n = self.counts_rows(&counts)?;
        let w = self.robot.count_len();
        let cv = counts.as_array();
        let mut tips = vec![0.0; 3 * n];
        let mut cov = vec![0.0; 9 * n];
        py.detach(|| {
            let c = c_order(&cv);
            // the checks (and errors) of `tip`: non-finite counts, no shape, strict coverage
            batch::robot_tip(&self.robot, &c, strict, &mut tips)?;
            for (i, row) in c.chunks_exact(w).enumerate() {
                let p = self
                    .robot
                    .tip_with_covariance(row)
                    .map_err(|error| BatchError::Row {
                        row: i,
                        section: None,
                        error,
                    })?;
                tips[3 * i..3 * i + 3].copy_from_slice(&[p.tip.x, p.tip.y, p.tip.z]);
                for a in 0..3 {
                    for b in 0..3 {
                        cov[9 * i + 3 * a + b] = p.covariance[(a, b)];
                    }
                }
            }
            Ok(())
        })
        .map_err(batch_error)?;
        Ok((new_array(py, tips, &[n, 3]), new_array(py, cov, &[n, 3, 3])))
    }

    /// poses(counts, strict=False)
    /// --
    ///
    /// (N, 4, 4) tip frames.
    #[pyo3(signature = (counts, strict=false))]
    fn poses<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        strict: bool,
    ) -> PyResult<F64Array<'py>> {
        let n = self.counts_rows(&counts)?;
        let cv = counts.as_array();
        let mut out = vec![0.0; 16 * n];
        py.detach(|| batch::robot_poses(&self.robot, &c_order(&cv), strict, &mut out))
            .map_err(batch_error)?;
        Ok(new_array(py, out, &[n, 4, 4]))
    }

    /// section_poses(counts, strict=False)
    /// --
    ///
    /// (N, S, 4, 4) section end frames in the base frame.
    #[pyo3(signature = (counts, strict=false))]
    fn section_poses<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        strict: bool,
    ) -> PyResult<F64Array<'py>> {
        let n = self.counts_rows(&counts)?;
        let s = self.robot.len();
        let cv = counts.as_array();
        let mut out = vec![0.0; 16 * s * n];
        py.detach(|| batch::robot_section_poses(&self.robot, &c_order(&cv), strict, &mut out))
            .map_err(batch_error)?;
        Ok(new_array(py, out, &[n, s, 4, 4]))
    }

    /// backbone(counts, points_per_section, strict=False)
    /// --
    ///
    /// (N, 1 + S k, 3) backbone points (m).
    #[pyo3(signature = (counts, points_per_section, strict=false))]
    fn backbone<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        points_per_section: usize,
        strict: bool,
    ) -> PyResult<F64Array<'py>> {
        let n = self.counts_rows(&counts)?;
        let m = 1 + self.robot.len() * points_per_section;
        let cv = counts.as_array();
        let mut out = vec![0.0; 3 * m * n];
        py.detach(|| batch::robot_backbone(&self.robot, &c_order(&cv), points_per_section, strict, &mut out))
            .map_err(batch_error)?;
        Ok(new_array(py, out, &[n, m, 3]))
    }

    /// shapes(counts, strict=False)
    /// --
    ///
    /// Section shapes (curvature, phi, theta, arc_length, radius), each (N, S).
    #[pyo3(signature = (counts, strict=false))]
    fn shapes<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        strict: bool,
    ) -> PyResult<ShapeArrays<'py>> {
        let n = self.counts_rows(&counts)?;
        let s = self.robot.len();
        let cv = counts.as_array();
        let mut out = ShapeBuffers::new(n * s);
        py.detach(|| batch::robot_shapes(&self.robot, &c_order(&cv), strict, out.columns()))
            .map_err(batch_error)?;
        Ok(out.into_arrays(py, &[n, s]))
    }

    /// jacobian(counts)
    /// --
    ///
    /// (N, 3, 3 S) tip Jacobians d(tip)/d(counts) (m per count) for counts (N, 3 S).
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<F64Array<'py>> {
        let n = self.counts_rows(&counts)?;
        let w = self.robot.count_len();
        let cv = counts.as_array();
        let mut out = vec![0.0; 3 * w * n];
        py.detach(|| batch::robot_jacobian(&self.robot, &c_order(&cv), &mut out))
            .map_err(batch_error)?;
        Ok(new_array(py, out, &[n, 3, w]))
    }

    /// ik(targets, initial=None, threads=0)
    /// --
    ///
    /// Inverse kinematics of (N, 3) target tip positions (m), each row started from its row
    /// of `initial` (N, 3 S) (zeros when None), on `threads` threads (0: all cores):
    /// (counts (N, 3 S), residual (N,) in m, converged (N,) bool).
    #[pyo3(signature = (targets, initial=None, threads=0))]
    fn ik<'py>(
        &self,
        py: Python<'py>,
        targets: PyReadonlyArrayDyn<'py, f64>,
        initial: Option<PyReadonlyArrayDyn<'py, f64>>,
        threads: usize,
    ) -> PyResult<(F64Array<'py>, F64Array<'py>, Bound<'py, PyArrayDyn<bool>>)> {
        let n = rows_of(&targets, "targets", 3)?;
        let w = self.robot.count_len();
        if let Some(i) = &initial {
            let m = rows_of(i, "initial", w)?;
            if m != n {
                return Err(ShapeError::new_err((
                    format!("initial: expected shape ({n}, {w}) to match targets, got shape ({m}, {w})"),
                    None::<usize>,
                    None::<usize>,
                )));
            }
        }
        let solver = self.solver(py)?;
        let tv = targets.as_array();
        let iv = initial.as_ref().map(|i| i.as_array());
        let (mut counts, mut residual, mut converged) = (vec![0.0; w * n], vec![0.0; n], vec![false; n]);
        py.detach(|| {
            let t = c_order(&tv);
            let i = iv.as_ref().map(c_order);
            batch::robot_ik(
                solver,
                &t,
                i.as_deref(),
                threads,
                IkColumns {
                    counts: &mut counts,
                    residual: &mut residual,
                    converged: &mut converged,
                },
            )
        })
        .map_err(batch_error)?;
        Ok((
            new_array(py, counts, &[n, w]),
            new_array(py, residual, &[n]),
            bool_array(py, converged, &[n]),
        ))
    }

    /// coverage(counts)
    /// --
    ///
    /// (N, S) uint8 coverage codes.
    fn coverage<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        let n = self.counts_rows(&counts)?;
        let s = self.robot.len();
        let cv = counts.as_array();
        let mut out = vec![0u8; n * s];
        py.detach(|| batch::robot_coverage(&self.robot, &c_order(&cv), &mut out))
            .map_err(batch_error)?;
        Ok(u8_array(py, out, &[n, s]))
    }
}

/// time_robot_tip(robot, counts, repeats, allocate=True)
/// --
///
/// Benchmark helper: seconds of each of `repeats` runs of the Rust batch kernel behind
/// `Robot.tip` on a C-contiguous float64 (N, 3 S) array, with no Python in the timed
/// region (GIL released). With `allocate`, each run allocates its (N, 3) output as the
/// Python call does; without, it writes into one buffer allocated up front.
#[pyfunction]
#[pyo3(signature = (robot, counts, repeats, allocate=true))]
fn time_robot_tip(
    py: Python<'_>,
    robot: &RobotCore,
    counts: PyReadonlyArrayDyn<'_, f64>,
    repeats: usize,
    allocate: bool,
) -> PyResult<Vec<f64>> {
    let n = robot.counts_rows(&counts)?;
    let slice = counts
        .as_slice()
        .ok()
        .filter(|_| counts.is_c_contiguous())
        .ok_or_else(|| {
            ShapeError::new_err((
                "counts: the timing helper needs a C-contiguous array".to_string(),
                None::<usize>,
                None::<usize>,
            ))
        })?;
    py.detach(|| {
        let mut times = Vec::with_capacity(repeats);
        let mut buf = vec![0.0; 3 * n];
        for _ in 0..repeats {
            let t0 = Instant::now();
            if allocate {
                let mut out = vec![0.0; 3 * n];
                batch::robot_tip(&robot.robot, slice, false, &mut out)?;
                std::hint::black_box(&out);
            } else {
                batch::robot_tip(&robot.robot, slice, false, &mut buf)?;
                std::hint::black_box(&buf);
            }
            times.push(t0.elapsed().as_secs_f64());
        }
        Ok(times)
    })
    .map_err(batch_error)
}

// ---------------------------------------------------------------------------------------
// Thesis data and calibrations

/// The shipped data sets by name.
const DATASETS: [&str; 6] = [
    "appendix_a",
    "appendix_b",
    "planar_distal_left",
    "planar_distal_right",
    "planar_middle_right",
    "planar_middle_left",
];

fn unknown(kind: &str, name: &str, known: &[&str]) -> PyErr {
    UnknownNameError::new_err((
        format!("no {kind} named `{name}`; known: {}", known.join(", ")),
        None::<usize>,
        None::<usize>,
    ))
}

/// dataset_csv(name)
/// --
///
/// The shipped CSV text of a data set (`appendix_a`, `appendix_b`, `appendix_c_distal`,
/// `appendix_c_middle`, `planar_<set>`), as embedded from `data/` at build time.
#[pyfunction]
fn dataset_csv(name: &str) -> PyResult<&'static str> {
    match name {
        "appendix_a" => Ok(thesis::APPENDIX_A_CSV),
        "appendix_b" => Ok(thesis::APPENDIX_B_CSV),
        "appendix_c_distal" => Ok(thesis::APPENDIX_C_DISTAL_CSV),
        "appendix_c_middle" => Ok(thesis::APPENDIX_C_MIDDLE_CSV),
        _ => name
            .strip_prefix("planar_")
            .and_then(|set| thesis::PLANAR_SETS.iter().find(|(n, _, _)| *n == set))
            .map(|(_, _, text)| *text)
            .ok_or_else(|| {
                let mut known = DATASETS.to_vec();
                known.extend(["appendix_c_distal", "appendix_c_middle"]);
                unknown("data set", name, &known)
            }),
    }
}

/// dataset(name)
/// --
///
/// A shipped data set as a dict of numpy arrays in SI units.
#[pyfunction]
fn dataset<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let f = |v: Vec<f64>| new_array(py, v.clone(), &[v.len()]);
    if name == "appendix_a" || name == "appendix_b" {
        let data = if name == "appendix_a" {
            thesis::appendix_a()
        } else {
            thesis::appendix_b()
        };
        let n = data.len();
        let row: Vec<i64> = data.row.iter().map(|&r| r as i64).collect();
        d.set_item("row", row.into_pyarray(py))?;
        for ch in 0..3 {
            let v: Vec<f64> = data.sigma.iter().map(|s| s[ch]).collect();
            d.set_item(format!("sigma{}", ch + 1), f(v))?;
        }
        let counts: Vec<f64> = data.sigma.iter().flatten().copied().collect();
        d.set_item("counts", new_array(py, counts, &[n, 3]))?;
        d.set_item("phi", f(data.phi.clone()))?;
        d.set_item("lambda_", f(data.lambda.clone()))?;
        d.set_item("theta", f(data.theta.clone()))?;
        let s: Vec<f64> = data.phi.iter().zip(&data.lambda).map(|(p, l)| p * l).collect();
        d.set_item("s", f(s))?;
        if let Some(flags) = &data.in_thesis_fit {
            d.set_item("in_thesis_fit", flags.clone().into_pyarray(py))?;
        }
        return Ok(d);
    }
    let set = name
        .strip_prefix("planar_")
        .ok_or_else(|| unknown("data set", name, &DATASETS))?;
    let data = thesis::planar(set).ok_or_else(|| unknown("data set", name, &DATASETS))?;
    d.set_item("sigma", f(data.sigma.clone()))?;
    d.set_item("phi", f(data.phi.clone()))?;
    d.set_item("lambda_", f(data.lambda.clone()))?;
    d.set_item("s", f(data.s.clone()))?;
    Ok(d)
}

/// planar_sets()
/// --
///
/// (name, listing, printed m, printed n) of each planar data set.
#[pyfunction]
fn planar_sets() -> Vec<(&'static str, &'static str, f64, f64)> {
    thesis::PLANAR_SETS
        .iter()
        .zip(thesis::PRINTED_PLANAR)
        .map(|((name, listing, _), (_, m, n))| (*name, *listing, m, n))
        .collect()
}

/// appendix_c(which)
/// --
///
/// The printed Appendix C matrix (27, 4) of `distal` or `middle`, NaN where illegible.
#[pyfunction]
fn appendix_c<'py>(py: Python<'py>, which: &str) -> PyResult<F64Array<'py>> {
    let m = thesis::appendix_c(which)
        .ok_or_else(|| unknown("Appendix C matrix", which, &["distal", "middle"]))?;
    let v: Vec<f64> = m.iter().flatten().map(|c| c.unwrap_or(f64::NAN)).collect();
    Ok(new_array(py, v, &[POLY27_TERMS, 4]))
}

/// thesis_robot(which)
/// --
///
/// A shipped calibration: `two_section`, `three_section` or `planar`.
#[pyfunction]
fn thesis_robot(which: &str) -> PyResult<RobotCore> {
    let file = match which {
        "two_section" => thesis::robot().map_err(io_error)?,
        "three_section" => thesis::three_section_robot().map_err(io_error)?,
        "planar" => thesis::planar_robot(),
        _ => {
            return Err(unknown(
                "thesis robot",
                which,
                &["two_section", "three_section", "planar"],
            ))
        }
    };
    RobotCore::from_file(file, &format!("<thesis {which}>"))
}

/// reproduction_json()
/// --
///
/// The thesis' results recomputed from the shipped data (`cable-cli reproduce`), JSON.
#[pyfunction]
fn reproduction_json() -> PyResult<String> {
    let r = cable_calib::reproduce::reproduce().map_err(io_error)?;
    serde_json::to_string(&r).map_err(|e| CableError::new_err((e.to_string(), None::<usize>, None::<usize>)))
}

#[pymodule]
fn _cable(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("THESIS_BASE_LENGTH_M", THESIS_BASE_LENGTH_M)?;
    m.add("THESIS_MIDDLE_LENGTH_M", THESIS_MIDDLE_LENGTH_M)?;
    m.add("THESIS_DISTAL_LENGTH_M", THESIS_DISTAL_LENGTH_M)?;
    m.add("THESIS_TENDON_RADIUS_M", THESIS_TENDON_RADIUS_M)?;
    m.add("THESIS_SECTION_OFFSET_RAD", THESIS_SECTION_OFFSET_RAD)?;
    m.add("DEFAULT_TENDON_ANGLES_RAD", DEFAULT_TENDON_ANGLES_RAD)?;
    m.add("MAX_SECTIONS", cable_core::MAX_SECTIONS)?;
    m.add_function(wrap_pyfunction!(shape_from_lengths, m)?)?;
    m.add_function(wrap_pyfunction!(lengths_from_shape, m)?)?;
    m.add_function(wrap_pyfunction!(split_compression, m)?)?;
    m.add_function(wrap_pyfunction!(shape_poses, m)?)?;
    m.add_function(wrap_pyfunction!(fit_planar, m)?)?;
    m.add_function(wrap_pyfunction!(time_robot_tip, m)?)?;
    m.add_function(wrap_pyfunction!(dataset_csv, m)?)?;
    m.add_function(wrap_pyfunction!(dataset, m)?)?;
    m.add_function(wrap_pyfunction!(planar_sets, m)?)?;
    m.add_function(wrap_pyfunction!(appendix_c, m)?)?;
    m.add_function(wrap_pyfunction!(thesis_robot, m)?)?;
    m.add_function(wrap_pyfunction!(reproduction_json, m)?)?;
    m.add_class::<PolyCore>()?;
    m.add_class::<RobotCore>()?;
    m.add_class::<selection::SelectionCore>()?;
    m.add_function(wrap_pyfunction!(selection::default_families, m)?)?;
    Ok(())
}
