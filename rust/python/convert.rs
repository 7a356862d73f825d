//! Conversions between NumPy arrays and the core's views and results (no copy of the data).
use crate::error::CoreError;
use crate::ica::Output;
use crate::linalg::Dense;
use crate::scalar::{Scalar, C64};
use crate::stats::Whitening;
use faer::MatRef;
use numpy::ndarray::Array2;
use numpy::prelude::*;
use numpy::{Element, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArray};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

/// Borrowed faer view of a 2-D numpy array with any strides (no copy). `None` when the array
/// is empty (the core then reports the missing channels/samples without touching memory).
pub fn mat_view<'a, T: Element + Scalar>(
    a: &'a PyReadonlyArray2<'_, T>,
) -> Result<Option<MatRef<'a, T>>, CoreError> {
    let shape = a.shape();
    let strides = a.strides();
    let item = std::mem::size_of::<T>() as isize;
    if strides.iter().any(|s| s % item != 0) {
        return Err(CoreError::invalid(format!(
            "array strides {strides:?} (bytes) are not multiples of the item size {item}; pass \
             np.ascontiguousarray(x) instead of this view"
        )));
    }
    let ptr = a.data() as *const T;
    if !(ptr as usize).is_multiple_of(std::mem::align_of::<T>()) {
        return Err(CoreError::invalid(
            "array data are not aligned for their dtype; pass np.ascontiguousarray(x)",
        ));
    }
    if shape[0] == 0 || shape[1] == 0 {
        return Ok(None);
    }
    // SAFETY: numpy guarantees that ptr + i*rs + t*cs (in elements) is inside the array for all
    // i < shape[0], t < shape[1]; the borrow `a` keeps the array alive for 'a.
    Ok(Some(unsafe {
        MatRef::from_raw_parts(
            ptr,
            shape[0],
            shape[1],
            strides[0] / item,
            strides[1] / item,
        )
    }))
}

pub fn empty_error(shape: &[usize]) -> CoreError {
    if shape[0] == 0 {
        CoreError::NoChannels
    } else {
        CoreError::TooFewSamples {
            samples: shape[1],
            needed: 2,
        }
    }
}

pub fn dense_to_py<'py, T: Element + Scalar>(py: Python<'py>, m: Dense<T>) -> Bound<'py, PyAny> {
    Array2::from_shape_vec((m.rows, m.cols), m.data)
        .expect("Dense has rows*cols entries")
        .into_pyarray(py)
        .into_any()
}

pub fn whitening_to_py<'py, T: Element + Scalar>(
    py: Python<'py>,
    w: Whitening<T>,
) -> PyResult<Bound<'py, PyTuple>> {
    PyTuple::new(
        py,
        [
            PyArray1::from_vec(py, w.mean).into_any(),
            dense_to_py(py, w.matrix),
            dense_to_py(py, w.dewhitening),
            PyArray1::from_vec(py, w.eigenvalues).into_any(),
        ],
    )
}

/// An optional count argument (`n_sources`, `n_components`): `None`, or at least 1 (the upper
/// bound, the number of channels, is checked by the core); any other value, also one beyond 64
/// bits, is the core's range error.
pub fn optional_count(
    value: Option<BigInt>,
    name: &'static str,
    channels: usize,
) -> Result<Option<usize>, CoreError> {
    let out_of_range = |value: String| CoreError::CountOutOfRange {
        name,
        value,
        channels,
    };
    match value.map(|v| v.0) {
        None => Ok(None),
        Some(Ok(v)) if v >= 1 => Ok(Some(v as usize)),
        Some(Ok(v)) => Err(out_of_range(v.to_string())),
        Some(Err(text)) => Err(out_of_range(text)),
    }
}

/// An integer argument that may not fit 64 bits: its value, or its decimal text when it does not
/// fit (so that the range error can name it instead of pyo3's OverflowError).
pub struct BigInt(pub Result<i64, String>);

impl BigInt {
    /// As `max_iter`: at least 1; anything else (also beyond 64 bits) is the core's range error.
    pub fn max_iter(self) -> Result<usize, CoreError> {
        match self.0 {
            Ok(v) if v >= 1 => Ok(v as usize),
            Ok(v) => Err(CoreError::MaxIter(v.to_string())),
            Err(text) => Err(CoreError::MaxIter(text)),
        }
    }
}

impl<'a, 'py> FromPyObject<'a, 'py> for BigInt {
    type Error = PyErr;
    fn extract(obj: pyo3::Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        match obj.extract::<i64>() {
            Ok(v) => Ok(BigInt(Ok(v))),
            Err(e) if e.is_instance_of::<pyo3::exceptions::PyOverflowError>(obj.py()) => {
                Ok(BigInt(Err(obj.str()?.to_string())))
            }
            Err(e) => Err(e),
        }
    }
}

pub enum Data<'py> {
    Real(PyReadonlyArray2<'py, f64>),
    Complex(PyReadonlyArray2<'py, C64>),
}

pub fn data_array<'py>(x: &Bound<'py, PyAny>) -> PyResult<Data<'py>> {
    if let Ok(a) = x.extract::<PyReadonlyArray2<'py, f64>>() {
        return Ok(Data::Real(a));
    }
    if let Ok(a) = x.extract::<PyReadonlyArray2<'py, C64>>() {
        return Ok(Data::Complex(a));
    }
    let what = match x.cast::<PyUntypedArray>() {
        Ok(a) => format!("a {}-D array of dtype {}", a.ndim(), a.dtype()),
        Err(_) => format!("{}", x.get_type().name()?),
    };
    Err(PyTypeError::new_err(format!(
        "x must be a 2-D float64 or complex128 numpy array (channels x samples), got {what}"
    )))
}

/// `w_init` as a dense matrix of the data's scalar type.
pub fn w_init_dense<T: Element + Scalar>(
    w: &Bound<'_, PyAny>,
    convert_real: fn(f64) -> T,
) -> PyResult<Dense<T>> {
    fn from_array<S: Element + Copy, T>(
        a: PyReadonlyArray2<'_, S>,
        f: impl Fn(S) -> T,
    ) -> Dense<T> {
        let v = a.as_array();
        let (rows, cols) = v.dim();
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(f(v[(i, j)]));
            }
        }
        Dense { rows, cols, data }
    }
    if let Ok(a) = w.extract::<PyReadonlyArray2<'_, T>>() {
        return Ok(from_array(a, |v| v));
    }
    if T::COMPLEX {
        if let Ok(a) = w.extract::<PyReadonlyArray2<'_, f64>>() {
            return Ok(from_array(a, convert_real));
        }
    }
    Err(PyTypeError::new_err(if T::COMPLEX {
        "w_init must be a 2-D float64 or complex128 array (dim x n_sources)"
    } else {
        "w_init must be a 2-D float64 array (dim x n_sources) for real data"
    }))
}

pub fn output_to_py<'py, T: Element + Scalar>(
    py: Python<'py>,
    out: Output<T>,
    sources: Bound<'py, PyArray2<T>>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("sources", sources)?;
    d.set_item("mixing", dense_to_py(py, out.mixing))?;
    let n_iter: Vec<i64> = out.n_iter.iter().map(|&i| i as i64).collect();
    d.set_item("n_iter", PyArray1::from_vec(py, n_iter))?;
    d.set_item("extracting", dense_to_py(py, out.extracting))?;
    d.set_item("converged", PyArray1::from_vec(py, out.converged))?;
    d.set_item("mean", PyArray1::from_vec(py, out.mean))?;
    d.set_item("data_power", out.data_power)?;
    match out.whitening {
        Some(w) => d.set_item("whitening", whitening_to_py(py, w)?)?,
        None => d.set_item("whitening", py.None())?,
    }
    Ok(d)
}

/// A caller's `out` array for `k × len` sources: exactly that shape and the data's dtype,
/// C-contiguous, writeable and not overlapping `x`.
pub fn out_array<'py, T: Element>(
    out: &Bound<'py, PyAny>,
    k: usize,
    len: usize,
    dtype: &str,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    let wanted = format!(
        "out must be a C-contiguous, writeable {dtype} array of shape ({k}, {len}) (sources x \
         samples)"
    );
    let fix = format!("allocate it with np.empty(({k}, {len}), dtype=np.{dtype})");
    let Ok(a) = out.cast::<PyArray2<T>>() else {
        let got = match out.cast::<PyUntypedArray>() {
            Ok(a) => format!("a {}-D array of dtype {}", a.ndim(), a.dtype()),
            Err(_) => format!("{}", out.get_type().name()?),
        };
        return Err(PyTypeError::new_err(format!("{wanted}, got {got}; {fix}")));
    };
    let shape = a.shape();
    if shape != [k, len] {
        return Err(PyValueError::new_err(format!(
            "{wanted}, got shape ({}, {}); {fix}",
            shape[0], shape[1]
        )));
    }
    if !a.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "{wanted}, got a non-contiguous array; {fix}"
        )));
    }
    Ok(a.clone())
}

/// Address range `[start, end)` of the bytes an array's elements occupy, from its data pointer,
/// shape, byte strides and item size (the bounds `np.may_share_memory` compares); `None` when
/// the array has no elements.
fn byte_span(a: &Bound<'_, PyUntypedArray>) -> Option<(usize, usize)> {
    let shape = a.shape();
    if shape.contains(&0) {
        return None;
    }
    // SAFETY: reading the data pointer of a live array object.
    let start = unsafe { (*a.as_array_ptr()).data } as isize;
    let (mut low, mut high) = (start, start + a.dtype().itemsize() as isize);
    for (&n, &stride) in shape.iter().zip(a.strides()) {
        let reach = (n as isize - 1) * stride;
        if reach < 0 {
            low += reach;
        } else {
            high += reach;
        }
    }
    Some((low as usize, high as usize))
}

/// Refuses an `out` whose bytes overlap those of `x`, whatever objects own them (two
/// `np.frombuffer` of one buffer have different bases but the same memory).
pub fn refuse_overlap(
    x: &Bound<'_, PyUntypedArray>,
    out: &Bound<'_, PyUntypedArray>,
) -> PyResult<()> {
    if let (Some((x0, x1)), Some((o0, o1))) = (byte_span(x), byte_span(out)) {
        if x0 < o1 && o0 < x1 {
            return Err(PyValueError::new_err(
                "out overlaps x (their memory ranges intersect); pass a separate array, e.g. \
                 np.empty_like(out)",
            ));
        }
    }
    Ok(())
}
