//! `cable.fit_robot`: a whole robot calibrated from tracked tips
//! ([`cable_calib::robot_fit::fit_robot`], the code behind `cable-cli fit-robot`).

use cable_calib::robot_fit::{fit_robot, report_json, ModelCorrection, RobotFitOptions};
use cable_io::tip_samples::{positive_definite, TipSamples};
use cable_io::CalibrationFile;
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::arrays::{c_order, fmt_shape, rows_of};
use crate::errors::{calib_error, io_error, DomainError, NonFiniteError, ShapeError};

/// fit_robot_json(calibration, counts, tips, cov=None, folds=5, model_prior=None, seed=1, model_correction="none")
/// --
///
/// Refines the robot of the calibration JSON text from samples: counts (N, 3 x
/// sections), measured tips (N, 3) m in the base frame, optional covariances (N, 3, 3)
/// m². Returns (refined calibration JSON, report JSON). Private: use `cable.fit_robot`.
#[pyfunction]
#[pyo3(signature = (calibration, counts, tips, cov=None, folds=5, model_prior=None, seed=1, model_correction="none"))]
#[allow(clippy::too_many_arguments)]
pub fn fit_robot_json(
    py: Python<'_>,
    calibration: &str,
    counts: PyReadonlyArrayDyn<'_, f64>,
    tips: PyReadonlyArrayDyn<'_, f64>,
    cov: Option<PyReadonlyArrayDyn<'_, f64>>,
    folds: usize,
    model_prior: Option<f64>,
    seed: u64,
    model_correction: &str,
) -> PyResult<(String, String)> {
    let model_correction = ModelCorrection::parse(model_correction).ok_or_else(|| {
        DomainError::new_err((
            format!("model_correction: expected \"kernel\" or None, got {model_correction:?}"),
            None::<usize>,
            None::<usize>,
        ))
    })?;
    let file = CalibrationFile::parse(calibration, "<robot>").map_err(io_error)?;
    let k = 3 * file.sections.len();
    let n = rows_of(&counts, "counts", k)?;
    if rows_of(&tips, "tips", 3)? != n {
        return Err(ShapeError::new_err((
            format!("tips: expected {n} rows as counts, got {}", tips.shape()[0]),
            None::<usize>,
            None::<usize>,
        )));
    }
    let (cv, tv) = (counts.as_array(), tips.as_array());
    let (c, t) = (c_order(&cv), c_order(&tv));
    let covariances = match &cov {
        None => None,
        Some(a) => {
            if a.shape() != [n, 3, 3] {
                return Err(ShapeError::new_err((
                    format!(
                        "cov: expected an array of shape ({n}, 3, 3), got shape {}",
                        fmt_shape(a.shape())
                    ),
                    None::<usize>,
                    None::<usize>,
                )));
            }
            let av = a.as_array();
            let v = c_order(&av);
            let mut out = Vec::with_capacity(n);
            for i in 0..n {
                let m = [0, 1, 2].map(|r| [0, 1, 2].map(|s| v[9 * i + 3 * r + s]));
                if m.iter().flatten().any(|x| !x.is_finite()) {
                    return Err(NonFiniteError::new_err((
                        format!("row {i}: cov not finite"),
                        Some(i),
                        None::<usize>,
                    )));
                }
                if (0..3).any(|r| (0..3).any(|s| m[r][s] != m[s][r])) || !positive_definite(&m) {
                    return Err(DomainError::new_err((
                        format!("row {i}: cov is not symmetric positive definite"),
                        Some(i),
                        None::<usize>,
                    )));
                }
                out.push(m);
            }
            Some(out)
        }
    };
    for i in 0..n {
        if c[k * i..k * (i + 1)]
            .iter()
            .chain(&t[3 * i..3 * i + 3])
            .any(|v| !v.is_finite())
        {
            return Err(NonFiniteError::new_err((
                format!("row {i}: counts or tip not finite"),
                Some(i),
                None::<usize>,
            )));
        }
    }
    let samples = TipSamples {
        source: "<arrays>".into(),
        counts: (0..n).map(|i| c[k * i..k * (i + 1)].to_vec()).collect(),
        tips_m: (0..n).map(|i| [t[3 * i], t[3 * i + 1], t[3 * i + 2]]).collect(),
        covariances_m2: covariances,
        // 0-based rows in messages, as the rest of the package
        lines: (0..n).collect(),
    };
    let options = RobotFitOptions {
        folds,
        seed,
        model_prior,
        model_correction,
        ..RobotFitOptions::default()
    };
    let fit = py
        .detach(|| fit_robot(&file, &samples, &options))
        .map_err(calib_error)?;
    let names: Vec<String> = file.sections.iter().map(|s| s.name.clone()).collect();
    let report = report_json(&fit, &names).to_string();
    Ok((fit.file.to_json(), report))
}
