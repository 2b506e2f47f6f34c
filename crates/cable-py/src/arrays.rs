//! numpy arrays in and out: shape checks with messages that name the argument, C-order
//! views and new arrays.

use std::borrow::Cow;

use cable_batch::section::ShapeColumns;
use numpy::ndarray::{ArrayD, ArrayViewD, IxDyn};
use numpy::{IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyMemoryError;
use pyo3::prelude::*;

use crate::errors::ShapeError;

pub(crate) type F64Array<'py> = Bound<'py, PyArrayDyn<f64>>;

/// The number of elements of an output array of shape `dims`, refused with a
/// `ShapeError` when it overflows or its bytes exceed what any array can address
/// (`isize::MAX`).
pub(crate) fn out_len<T>(what: &str, dims: &[usize]) -> PyResult<usize> {
    let n = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    let bytes = n.and_then(|n| n.checked_mul(core::mem::size_of::<T>()));
    match (n, bytes) {
        (Some(n), Some(b)) if b <= isize::MAX as usize => Ok(n),
        _ => Err(ShapeError::new_err((
            format!(
                "{what}: an output of shape {} is too large for any array ({} bytes)",
                fmt_shape(dims),
                dims.iter()
                    .fold(core::mem::size_of::<T>() as f64, |a, &d| a * d as f64)
            ),
            None::<usize>,
            None::<usize>,
        ))),
    }
}

/// A zeroed output buffer for an array of shape `dims`: sizes checked by [`out_len`]
/// before anything is allocated, and an allocation that fails is a Python
/// `MemoryError` naming the size (never an abort of the interpreter).
pub(crate) fn zeros<T: Clone + Default>(what: &str, dims: &[usize]) -> PyResult<Vec<T>> {
    let n = out_len::<T>(what, dims)?;
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| {
        PyMemoryError::new_err(format!(
            "{what}: cannot allocate an output of shape {} ({} bytes)",
            fmt_shape(dims),
            n * core::mem::size_of::<T>()
        ))
    })?;
    v.resize(n, T::default());
    Ok(v)
}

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
    /// Five columns of `dims` (checked and allocated by [`zeros`]).
    pub(crate) fn new(what: &str, dims: &[usize]) -> PyResult<Self> {
        Ok(Self([
            zeros(what, dims)?,
            zeros(what, dims)?,
            zeros(what, dims)?,
            zeros(what, dims)?,
            zeros(what, dims)?,
        ]))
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
    /// Each column of the good rows (`per_row` values each) into the full-size columns
    /// of `out`, NaN in the failing rows.
    pub(crate) fn scatter(
        &self,
        good: &cable_batch::status::GoodRows,
        per_row: usize,
        out: &mut Self,
    ) -> Result<(), cable_batch::BatchError> {
        for (c, o) in self.0.iter().zip(out.0.iter_mut()) {
            good.scatter(c, per_row, o)?;
        }
        Ok(())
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
