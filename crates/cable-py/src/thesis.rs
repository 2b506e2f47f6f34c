//! The thesis data sets and shipped calibrations.

use cable_core::POLY27_TERMS;
use cable_io::thesis;
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::*;
use crate::errors::*;
use crate::robot::RobotCore;

/// The shipped data sets by name.
pub(crate) const DATASETS: [&str; 6] = [
    "appendix_a",
    "appendix_b",
    "planar_distal_left",
    "planar_distal_right",
    "planar_middle_right",
    "planar_middle_left",
];

pub(crate) fn unknown(kind: &str, name: &str, known: &[&str]) -> PyErr {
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
pub(crate) fn dataset_csv(name: &str) -> PyResult<&'static str> {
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
pub(crate) fn dataset<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyDict>> {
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
pub(crate) fn planar_sets() -> Vec<(&'static str, &'static str, f64, f64)> {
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
pub(crate) fn appendix_c<'py>(py: Python<'py>, which: &str) -> PyResult<F64Array<'py>> {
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
pub(crate) fn thesis_robot(which: &str) -> PyResult<RobotCore> {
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
pub(crate) fn reproduction_json() -> PyResult<String> {
    let r = cable_calib::reproduce::reproduce().map_err(calib_error)?;
    serde_json::to_string(&r).map_err(|e| CableError::new_err((e.to_string(), None::<usize>, None::<usize>)))
}
