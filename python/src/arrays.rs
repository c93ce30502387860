//! numpy arrays in and out: rows of a 2-D float64 array as vectors, vectors as the rows of one.

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyReadonlyArray2};
use pyo3::prelude::*;

/// The rows of `array` as vectors.
pub(crate) fn rows(array: &PyReadonlyArray2<'_, f64>) -> Vec<DVector<f64>> {
    let view = array.as_array();
    view.rows()
        .into_iter()
        .map(|r| DVector::from_iterator(r.len(), r.iter().copied()))
        .collect()
}

/// Whether the rows of `array` are `vectors` (same count, same values).
pub(crate) fn same_rows(array: &PyReadonlyArray2<'_, f64>, vectors: &[DVector<f64>]) -> bool {
    let view = array.as_array();
    view.nrows() == vectors.len()
        && view
            .rows()
            .into_iter()
            .zip(vectors)
            .all(|(r, v)| r.len() == v.len() && r.iter().zip(v.iter()).all(|(a, b)| a == b))
}

/// `vectors` as the rows of an N × `width` array (`width` also when there is no row).
pub(crate) fn matrix<'py>(
    py: Python<'py>,
    vectors: &[DVector<f64>],
    width: usize,
) -> Bound<'py, PyArray2<f64>> {
    let mut out = Array2::<f64>::zeros((vectors.len(), width));
    for (mut row, v) in out.rows_mut().into_iter().zip(vectors) {
        for (o, x) in row.iter_mut().zip(v.iter()) {
            *o = *x;
        }
    }
    out.into_pyarray(py)
}

/// A nalgebra matrix as a numpy array of the same shape.
pub(crate) fn dmatrix<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

/// Matrices of one shape stacked along a first axis.
pub(crate) fn stack<'py>(
    py: Python<'py>,
    matrices: &[DMatrix<f64>],
    shape: (usize, usize),
) -> Bound<'py, PyArray3<f64>> {
    Array3::from_shape_fn((matrices.len(), shape.0, shape.1), |(k, i, j)| {
        matrices[k][(i, j)]
    })
    .into_pyarray(py)
}
