//! numpy arrays in and out: shape checks with messages that name the argument, C-order
//! views and new arrays.

use std::borrow::Cow;

use cable_batch::section::ShapeColumns;
use numpy::ndarray::{ArrayD, ArrayViewD, IxDyn};
use numpy::{IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::errors::ShapeError;

pub(crate) type F64Array<'py> = Bound<'py, PyArrayDyn<f64>>;

pub(crate) fn fmt_shape(s: &[usize]) -> String {
    match s {
        [a] => format!("({a},)"),
        _ => format!(
            "({})",
            s.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")
        ),
    }
}

/// N of a 2-D array with `cols` columns.
pub(crate) fn rows_of(a: &PyReadonlyArrayDyn<'_, f64>, name: &str, cols: usize) -> PyResult<usize> {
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
pub(crate) fn len_of(a: &PyReadonlyArrayDyn<'_, f64>, name: &str, n: Option<usize>) -> PyResult<usize> {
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
pub(crate) fn c_order<'a>(v: &'a ArrayViewD<'a, f64>) -> Cow<'a, [f64]> {
    match v.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(v.iter().copied().collect()),
    }
}

pub(crate) fn new_array<'py>(py: Python<'py>, v: Vec<f64>, shape: &[usize]) -> F64Array<'py> {
    ArrayD::from_shape_vec(IxDyn(shape), v)
        .unwrap_or_else(|_| unreachable!("kernels fill exactly the requested shape"))
        .into_pyarray(py)
}

pub(crate) type ShapeArrays<'py> = (
    F64Array<'py>,
    F64Array<'py>,
    F64Array<'py>,
    F64Array<'py>,
    F64Array<'py>,
);

pub(crate) struct ShapeBuffers([Vec<f64>; 5]);

impl ShapeBuffers {
    pub(crate) fn new(n: usize) -> Self {
        Self(core::array::from_fn(|_| vec![0.0; n]))
    }
    pub(crate) fn columns(&mut self) -> ShapeColumns<'_> {
        let [a, b, c, d, e] = &mut self.0;
        ShapeColumns {
            curvature: a,
            phi: b,
            theta: c,
            arc_length: d,
            radius: e,
        }
    }
    pub(crate) fn into_arrays<'py>(self, py: Python<'py>, shape: &[usize]) -> ShapeArrays<'py> {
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

pub(crate) fn u8_array<'py>(py: Python<'py>, v: Vec<u8>, shape: &[usize]) -> Bound<'py, PyArrayDyn<u8>> {
    ArrayD::from_shape_vec(IxDyn(shape), v)
        .unwrap_or_else(|_| unreachable!("kernels fill exactly the requested shape"))
        .into_pyarray(py)
}

pub(crate) fn bool_array<'py>(
    py: Python<'py>,
    v: Vec<bool>,
    shape: &[usize],
) -> Bound<'py, PyArrayDyn<bool>> {
    ArrayD::from_shape_vec(IxDyn(shape), v)
        .unwrap_or_else(|_| unreachable!("kernels fill exactly the requested shape"))
        .into_pyarray(py)
}
