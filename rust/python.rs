//! The only file that knows pyo3/numpy: converts arrays (any strides, no copy), releases the GIL
//! around compute, and maps the core's error type to Python exceptions in one place.
use crate::error::{CoreError, ErrorKind};
use crate::recycle::{self, Recyclable};
use crate::robustica::{robustica_into as core_robustica_into, Deflation, Mode, Options, Output};
use crate::scalar::{Dense, Scalar, C64};
use crate::whiten::{whiten as core_whiten, Whitening};
use faer::MatRef;
use numpy::ndarray::{Array2, ArrayView2};
use numpy::prelude::*;
use numpy::{
    BorrowError, Element, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArray,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

mod stream;

/// The one place where core errors become Python exceptions.
fn to_py(err: CoreError) -> PyErr {
    match err.kind() {
        ErrorKind::Value => PyValueError::new_err(err.to_string()),
        ErrorKind::Type => PyTypeError::new_err(err.to_string()),
    }
}

/// Borrowed faer view of a 2-D numpy array with any strides (no copy). `None` when the array
/// is empty (the core then reports the missing channels/samples without touching memory).
fn mat_view<'a, T: Element + Scalar>(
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

fn empty_error(shape: &[usize]) -> CoreError {
    if shape[0] == 0 {
        CoreError::NoChannels
    } else {
        CoreError::TooFewSamples {
            samples: shape[1],
            needed: 2,
        }
    }
}

fn dense_to_py<'py, T: Element + Scalar>(py: Python<'py>, m: Dense<T>) -> Bound<'py, PyAny> {
    Array2::from_shape_vec((m.rows, m.cols), m.data)
        .expect("Dense has rows*cols entries")
        .into_pyarray(py)
        .into_any()
}

fn whitening_to_py<'py, T: Element + Scalar>(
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

fn optional_count(value: Option<i64>, name: &str) -> Result<Option<usize>, CoreError> {
    match value {
        None => Ok(None),
        Some(v) if v >= 1 => Ok(Some(v as usize)),
        Some(v) => Err(CoreError::invalid(format!(
            "{name} must be a positive integer or None, got {v}"
        ))),
    }
}

enum Data<'py> {
    Real(PyReadonlyArray2<'py, f64>),
    Complex(PyReadonlyArray2<'py, C64>),
}

fn data_array<'py>(x: &Bound<'py, PyAny>) -> PyResult<Data<'py>> {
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

/// Whitening of `x` (n × T): `(mean, matrix, dewhitening, eigenvalues)`.
#[pyfunction]
#[pyo3(signature = (x, n_components=None, rcond=1e-10))]
fn whiten<'py>(
    py: Python<'py>,
    x: &Bound<'py, PyAny>,
    n_components: Option<i64>,
    rcond: f64,
) -> PyResult<Bound<'py, PyTuple>> {
    let m = optional_count(n_components, "n_components").map_err(to_py)?;
    fn run<'py, T: Element + Scalar>(
        py: Python<'py>,
        a: &PyReadonlyArray2<'py, T>,
        m: Option<usize>,
        rcond: f64,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let view = mat_view(a)
            .map_err(to_py)?
            .ok_or_else(|| to_py(empty_error(a.shape())))?;
        let w = py.detach(|| core_whiten(view, m, rcond)).map_err(to_py)?;
        whitening_to_py(py, w)
    }
    match data_array(x)? {
        Data::Real(a) => run(py, &a, m, rcond),
        Data::Complex(a) => run(py, &a, m, rcond),
    }
}

/// `w_init` as a dense matrix of the data's scalar type.
fn w_init_dense<T: Element + Scalar>(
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

fn output_to_py<'py, T: Element + Scalar>(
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
    match out.whitening {
        Some(w) => d.set_item("whitening", whitening_to_py(py, w)?)?,
        None => d.set_item("whitening", py.None())?,
    }
    Ok(d)
}

/// Owner of a sources array's memory: when numpy releases the array, the buffer goes back to
/// the core's recycler for the next call of a similar size (see rust/recycle.rs).
#[pyclass(frozen, module = "effprof._core")]
struct RecycledBuffer {
    storage: Storage,
}

enum Storage {
    Real(Vec<f64>),
    Complex(Vec<C64>),
}

impl Drop for RecycledBuffer {
    fn drop(&mut self) {
        match &mut self.storage {
            Storage::Real(v) => f64::recycler().give(std::mem::take(v)),
            Storage::Complex(v) => C64::recycler().give(std::mem::take(v)),
        }
    }
}

/// The element types whose sources arrays live in recycled buffers.
trait Recycled: Element + Recyclable {
    fn storage(buf: Vec<Self>) -> Storage;
}

impl Recycled for f64 {
    fn storage(buf: Vec<Self>) -> Storage {
        Storage::Real(buf)
    }
}

impl Recycled for C64 {
    fn storage(buf: Vec<Self>) -> Storage {
        Storage::Complex(buf)
    }
}

/// Releases the idle output buffer kept for the next call; returns its size in bytes.
#[pyfunction]
fn clear_buffer_cache(py: Python<'_>) -> usize {
    py.detach(recycle::clear_all)
}

/// Instruction set the lane kernels use on this CPU (chosen at run time): for `--version`.
#[pyfunction]
fn simd_path() -> &'static str {
    match crate::lanes::isa() {
        crate::lanes::Isa::Avx512 => "avx512",
        crate::lanes::Isa::Avx2Fma => "avx2+fma",
        crate::lanes::Isa::Portable => "portable",
    }
}

/// A caller's `out` array for `k × len` sources: exactly that shape and the data's dtype,
/// C-contiguous, writeable and not overlapping `x`.
fn out_array<'py, T: Element>(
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

/// RobustICA of `x` (n × T); returns the dict of the contract.
#[pyfunction]
#[pyo3(signature = (
    x, n_sources=None, kurtsign=None, tol=1e-3, max_iter=1000, prewhiten=true,
    deflation="orthogonalization", dimred=false, w_init=None, stop_on_small_gradient=false,
    rcond=1e-10, mode="auto", out=None
))]
#[allow(clippy::too_many_arguments)]
fn robustica<'py>(
    py: Python<'py>,
    x: &Bound<'py, PyAny>,
    n_sources: Option<i64>,
    kurtsign: Option<Vec<f64>>,
    tol: f64,
    max_iter: i64,
    prewhiten: bool,
    deflation: &str,
    dimred: bool,
    w_init: Option<&Bound<'py, PyAny>>,
    stop_on_small_gradient: bool,
    rcond: f64,
    mode: &str,
    out: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let mode: Mode = mode.parse().map_err(to_py)?;
    let n_sources = optional_count(n_sources, "n_sources").map_err(to_py)?;
    if max_iter < 1 {
        return Err(to_py(CoreError::invalid(format!(
            "max_iter must be a positive integer, got {max_iter}"
        ))));
    }
    let deflation: Deflation = deflation.parse().map_err(to_py)?;
    fn run<'py, T: Recycled>(
        py: Python<'py>,
        a: &PyReadonlyArray2<'py, T>,
        opts: Options<T>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let view = mat_view(a)
            .map_err(to_py)?
            .ok_or_else(|| to_py(empty_error(a.shape())))?;
        let (n, len) = (view.nrows(), view.ncols());
        let k = opts.n_sources.unwrap_or(n);
        // An invalid n_sources is reported by the core, before any question about `out`.
        if let Some(out) = out.filter(|_| (1..=n).contains(&k)) {
            let dtype = if T::COMPLEX { "complex128" } else { "float64" };
            let target = out_array::<T>(out, k, len, dtype)?;
            let result = {
                let mut guard = target.try_readwrite().map_err(|e| {
                    PyValueError::new_err(match e {
                        BorrowError::NotWriteable => "out is read-only; pass a writeable array",
                        _ => "out overlaps x (or is in use elsewhere); pass a separate array",
                    })
                })?;
                let buffer = guard.as_slice_mut().expect("checked C-contiguous");
                py.detach(|| core_robustica_into(view, &opts, buffer))
                    .map_err(to_py)?
            };
            return output_to_py(py, result, target);
        }
        // The (k, T) output is filled in place by the core's one pass, in a recycled buffer
        // when one of a similar size is idle (no fresh pages to fault in).
        let rows = if k <= n { k } else { 0 };
        let recycler = T::recycler();
        let mut buffer = recycler.take(rows * len);
        let ptr = buffer.as_mut_ptr().cast::<T>();
        // SAFETY: the core writes every entry before anything reads them; on error the buffer
        // goes back to the recycler as uninitialised memory.
        let slice = unsafe { std::slice::from_raw_parts_mut(ptr, rows * len) };
        let result = match py.detach(|| core_robustica_into(view, &opts, slice)) {
            Ok(result) => result,
            Err(e) => {
                recycler.give_uninit(buffer);
                return Err(to_py(e));
            }
        };
        // SAFETY: every entry has been written.
        let buffer = unsafe { recycle::assume_init(buffer) };
        let owner = Bound::new(
            py,
            RecycledBuffer {
                storage: T::storage(buffer),
            },
        )?;
        // SAFETY: `ptr` addresses rows × len initialised values owned by `owner` (moving the Vec
        // into it did not move its heap allocation); the array keeps `owner` alive as its base
        // and the Vec is never reallocated.
        let sources = unsafe {
            let view = ArrayView2::from_shape_ptr((rows, len), ptr.cast_const());
            PyArray2::borrow_from_array(&view, owner.into_any())
        };
        output_to_py(py, result, sources)
    }
    macro_rules! options {
        ($t:ty, $conv:expr) => {{
            Options::<$t> {
                n_sources,
                kurtsign: kurtsign.clone(),
                tol,
                max_iter: max_iter as usize,
                prewhiten,
                deflation,
                dimred,
                w_init: match w_init {
                    Some(w) => Some(w_init_dense::<$t>(w, $conv)?),
                    None => None,
                },
                stop_on_small_gradient,
                rcond,
                mode,
            }
        }};
    }
    match data_array(x)? {
        Data::Real(a) => run(py, &a, options!(f64, |v| v), out),
        Data::Complex(a) => run(py, &a, options!(C64, |v| C64::new(v, 0.0)), out),
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(whiten, m)?)?;
    m.add_function(wrap_pyfunction!(robustica, m)?)?;
    m.add_function(wrap_pyfunction!(clear_buffer_cache, m)?)?;
    m.add_function(wrap_pyfunction!(simd_path, m)?)?;
    m.add_class::<stream::StreamSeparator>()?;
    Ok(())
}
