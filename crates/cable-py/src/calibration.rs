//! The calibration file's sections as typed Python objects: `SectionCore` (one section's
//! geometry and model, read from a `RobotCore` or built for `Robot.from_sections`) and
//! `BasisCore` (a model of the families with uncertainty, held as its file entry). The
//! Python layer reads and builds sections through these, never through JSON text.

use cable_io::calibration::{ModelEntry, SectionEntry};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::errors::CalibrationError;
use crate::poly::PolyCore;

/// A count model of the calibration families (file families `polynomial` and `kernel`),
/// as stored in the file. Private: use `cable.BasisModel`.
#[pyclass(name = "BasisCore", module = "cable._cable", frozen)]
#[derive(Debug)]
pub(crate) struct BasisCore {
    entry: ModelEntry,
}

#[pymethods]
impl BasisCore {
    /// The file family: `polynomial` or `kernel`.
    #[getter]
    fn family(&self) -> &'static str {
        match self.entry {
            ModelEntry::Kernel(_) => "kernel",
            _ => "polynomial",
        }
    }

    /// The fitting family (`thesis27`, `poly3`, `kernel_sqrt`, ...).
    #[getter]
    fn name(&self) -> String {
        match &self.entry {
            ModelEntry::Polynomial(p) => p.name.clone(),
            ModelEntry::Kernel(k) => k.name.clone(),
            _ => unreachable!("a BasisCore holds a polynomial or kernel entry"),
        }
    }

    /// The stored fit summary as a new dict (keys as in the file), or None.
    #[getter]
    fn fit<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let fit = match &self.entry {
            ModelEntry::Polynomial(p) => serde_json::to_value(&p.fit),
            ModelEntry::Kernel(k) => serde_json::to_value(&k.fit),
            _ => unreachable!("a BasisCore holds a polynomial or kernel entry"),
        }
        .map_err(|e| CalibrationError::new_err((format!("fit: {e}"), None::<usize>, None::<usize>)))?;
        match fit {
            serde_json::Value::Null => Ok(None),
            v => value_to_py(py, &v).map(Some),
        }
    }
}

/// A plain-data value (numbers, strings, lists, maps) as the Python object of the same
/// shape.
fn value_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value;
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => match (n.as_i64(), n.as_f64()) {
            (Some(i), _) => i.into_pyobject(py)?.into_any(),
            (None, Some(f)) => f.into_pyobject(py)?.into_any(),
            _ => n.to_string().into_pyobject(py)?.into_any(),
        },
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(value_to_py(py, x)?)?;
            }
            l.into_any()
        }
        Value::Object(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, value_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// One section of a calibration file: geometry, flags and the count model (exactly one
/// of `planar`, `poly`, `basis` is set, as `family` says). Private: use
/// `cable.Section`.
#[pyclass(name = "SectionCore", module = "cable._cable", frozen, get_all)]
#[derive(Debug)]
pub(crate) struct SectionCore {
    /// A name (`base`, `middle`, `distal`, ...).
    name: String,
    /// Relaxed length L0 (m).
    length_m: f64,
    /// Tendon radius r (m).
    tendon_radius_m: f64,
    /// Tendon angles around the backbone (rad).
    tendon_angles_rad: (f64, f64, f64),
    /// Whether the section compresses.
    springs: bool,
    /// True when the model is not fitted to measurements.
    synthetic: bool,
    /// The file family: `planar`, `poly27`, `polynomial` or `kernel`.
    family: &'static str,
    /// (m, n) of the planar model (m per count).
    planar: Option<(f64, f64)>,
    /// The 27-term model.
    poly: Option<Py<PolyCore>>,
    /// A model of the families with uncertainty.
    basis: Option<Py<BasisCore>>,
}

impl SectionCore {
    /// The typed view of a file's section.
    pub(crate) fn from_entry(py: Python<'_>, e: &SectionEntry) -> PyResult<Self> {
        let [a0, a1, a2] = e.tendon_angles_rad;
        let (mut planar, mut poly, mut basis) = (None, None, None);
        let family = match &e.model {
            ModelEntry::Planar {
                m_m_per_count,
                n_m_per_count,
            } => {
                planar = Some((*m_m_per_count, *n_m_per_count));
                "planar"
            }
            ModelEntry::Poly27 { .. } => {
                poly = Some(Py::new(py, PolyCore::from_entry(e.model.clone())?)?);
                "poly27"
            }
            m => {
                let b = BasisCore { entry: m.clone() };
                let f = b.family();
                basis = Some(Py::new(py, b)?);
                f
            }
        };
        Ok(Self {
            name: e.name.clone(),
            length_m: e.length_m,
            tendon_radius_m: e.tendon_radius_m,
            tendon_angles_rad: (a0, a1, a2),
            springs: e.springs,
            synthetic: e.synthetic,
            family,
            planar,
            poly,
            basis,
        })
    }

    /// The file's section (validated later, with the whole file).
    pub(crate) fn to_entry(&self, py: Python<'_>) -> SectionEntry {
        let model = match (&self.planar, &self.poly, &self.basis) {
            (Some((m, n)), _, _) => ModelEntry::Planar {
                m_m_per_count: *m,
                n_m_per_count: *n,
            },
            (_, Some(p), _) => p.borrow(py).entry(),
            (_, _, Some(b)) => b.borrow(py).entry.clone(),
            _ => unreachable!("the constructor sets one model"),
        };
        let (a0, a1, a2) = self.tendon_angles_rad;
        SectionEntry {
            name: self.name.clone(),
            length_m: self.length_m,
            tendon_radius_m: self.tendon_radius_m,
            tendon_angles_rad: [a0, a1, a2],
            springs: self.springs,
            synthetic: self.synthetic,
            model,
        }
    }
}

#[pymethods]
impl SectionCore {
    /// SectionCore(name, length_m, tendon_radius_m, tendon_angles_rad, springs, synthetic, model)
    /// --
    ///
    /// A section for `RobotCore.from_sections`; `model` is a `PolyCore`, a `BasisCore`
    /// or the planar model's (m, n).
    #[new]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        name: String,
        length_m: f64,
        tendon_radius_m: f64,
        tendon_angles_rad: (f64, f64, f64),
        springs: bool,
        synthetic: bool,
        model: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let (mut planar, mut poly, mut basis) = (None, None, None);
        let family = if let Ok(p) = model.cast::<PolyCore>() {
            poly = Some(p.clone().unbind());
            "poly27"
        } else if let Ok(b) = model.cast::<BasisCore>() {
            let f = b.get().family();
            basis = Some(b.clone().unbind());
            f
        } else if let Ok(mn) = model.extract::<(f64, f64)>() {
            planar = Some(mn);
            "planar"
        } else {
            return Err(CalibrationError::new_err((
                format!("sections: section `{name}`: model: expected a PolyCore, a BasisCore or (m, n)"),
                None::<usize>,
                None::<usize>,
            )));
        };
        let _ = py;
        Ok(Self {
            name,
            length_m,
            tendon_radius_m,
            tendon_angles_rad,
            springs,
            synthetic,
            family,
            planar,
            poly,
            basis,
        })
    }
}
