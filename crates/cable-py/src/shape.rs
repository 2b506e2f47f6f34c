//! Shapes and actuation of one section: `shape_from_lengths`, `lengths_from_shape`,
//! `shape_poses`, `split_compression`.

use cable_batch::section as batch;
use cable_core::{Section, DEFAULT_TENDON_ANGLES_RAD};
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::arrays::*;
use crate::errors::*;

pub(crate) fn geometry(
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

/// shape_from_lengths(lengths, length, tendon_radius, compression=None, tendon_angles=None)
/// --
///
/// Shapes (curvature, phi, theta, arc_length, radius), each (N,), from (N, 3) length
/// changes (m). Private: use `cable.shape_from_lengths`.
#[pyfunction]
#[pyo3(signature = (lengths, length, tendon_radius, compression=None, tendon_angles=None))]
pub(crate) fn shape_from_lengths<'py>(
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
    let mut out = ShapeBuffers::new("shapes", &[n])?;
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
pub(crate) fn lengths_from_shape<'py>(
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
    let mut out = zeros("lengths", &[n, 3])?;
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
pub(crate) fn shape_poses<'py>(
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
    let mut out = zeros("poses", &[n, s, 4, 4])?;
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
pub(crate) fn split_compression<'py>(
    py: Python<'py>,
    observed: PyReadonlyArrayDyn<'py, f64>,
    springs: bool,
) -> PyResult<(F64Array<'py>, F64Array<'py>)> {
    let n = rows_of(&observed, "observed", 3)?;
    // Only `springs` matters for the split.
    let section = geometry(1.0, 1.0, None, springs)?;
    let ov = observed.as_array();
    let mut c = zeros("compression", &[n])?;
    let mut m = zeros("modeled", &[n, 3])?;
    py.detach(|| batch::split_compression(&section, &c_order(&ov), &mut c, &mut m))
        .map_err(batch_error)?;
    Ok((new_array(py, c, &[n]), new_array(py, m, &[n, 3])))
}
