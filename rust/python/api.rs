//! The functions of `effprof._core`: argument conversion, the call into the core without the
//! GIL, and the results as NumPy arrays.
use crate::data::recycle;
use crate::ica::{robustica_into, Deflation, IcaScalar, Mode, Options};
use crate::python::buffers::{Recycled, RecycledBuffer};
use crate::python::convert::{
    data_array, empty_error, mat_view, optional_count, out_array, output_to_py, refuse_overlap,
    w_init_dense, whitening_to_py, BigInt, Data,
};
use crate::python::errors::without_gil;
use crate::scalar::C64;
use crate::stats::whiten as core_whiten;
use numpy::ndarray::ArrayView2;
use numpy::prelude::*;
use numpy::{BorrowError, Element, PyArray2, PyArrayMethods, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

/// Whitening of `x` (n × T): `(mean, matrix, dewhitening, eigenvalues)`.
#[pyfunction]
#[pyo3(signature = (x, n_components=None, rcond=1e-10))]
pub fn whiten<'py>(
    py: Python<'py>,
    x: &Bound<'py, PyAny>,
    n_components: Option<BigInt>,
    rcond: f64,
) -> PyResult<Bound<'py, PyTuple>> {
    fn run<'py, T: Element + IcaScalar>(
        py: Python<'py>,
        a: &PyReadonlyArray2<'py, T>,
        n_components: Option<BigInt>,
        rcond: f64,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let m = optional_count(n_components, "n_components", a.shape()[0])?;
        let view = mat_view(a)?.ok_or_else(|| empty_error(a.shape()))?;
        let w = without_gil(py, || core_whiten(view, m, rcond))?;
        whitening_to_py(py, w)
    }
    match data_array(x)? {
        Data::Real(a) => run(py, &a, n_components, rcond),
        Data::Complex(a) => run(py, &a, n_components, rcond),
    }
}

/// Releases the idle output buffer kept for the next call; returns its size in bytes.
#[pyfunction]
pub fn clear_buffer_cache(py: Python<'_>) -> PyResult<usize> {
    without_gil(py, || Ok(recycle::clear_all()))
}

/// Instruction set the lane kernels use on this CPU (chosen at run time): for `--version`.
#[pyfunction]
pub fn simd_path() -> &'static str {
    match crate::simd::isa() {
        crate::simd::Isa::Avx512 => "avx512",
        crate::simd::Isa::Avx2Fma => "avx2+fma",
        crate::simd::Isa::Portable => "portable",
    }
}

/// RobustICA of `x` (n × T); returns the dict of the contract.
#[pyfunction]
#[pyo3(signature = (
    x, n_sources=None, kurtsign=None, tol=1e-3, max_iter=BigInt(Ok(1000)), prewhiten=true,
    deflation="orthogonalization", dimred=false, w_init=None, stop_on_small_gradient=false,
    rcond=1e-10, mode="auto", out=None
), text_signature = "(x, n_sources=None, kurtsign=None, tol=0.001, max_iter=1000, \
    prewhiten=True, deflation='orthogonalization', dimred=False, w_init=None, \
    stop_on_small_gradient=False, rcond=1e-10, mode='auto', out=None)")]
#[allow(clippy::too_many_arguments)]
pub fn robustica<'py>(
    py: Python<'py>,
    x: &Bound<'py, PyAny>,
    n_sources: Option<BigInt>,
    kurtsign: Option<Vec<f64>>,
    tol: f64,
    max_iter: BigInt,
    prewhiten: bool,
    deflation: &str,
    dimred: bool,
    w_init: Option<&Bound<'py, PyAny>>,
    stop_on_small_gradient: bool,
    rcond: f64,
    mode: &str,
    out: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let mode: Mode = mode.parse()?;
    let deflation: Deflation = deflation.parse()?;
    let max_iter = max_iter.max_iter()?;
    let data = data_array(x)?;
    let channels = match &data {
        Data::Real(a) => a.shape()[0],
        Data::Complex(a) => a.shape()[0],
    };
    let n_sources = optional_count(n_sources, "n_sources", channels)?;
    macro_rules! options {
        ($t:ty, $conv:expr) => {{
            Options::<$t> {
                n_sources,
                kurtsign: kurtsign.clone(),
                tol,
                max_iter,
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
    match data {
        Data::Real(a) => separate(py, &a, options!(f64, |v| v), out),
        Data::Complex(a) => separate(py, &a, options!(C64, |v| C64::new(v, 0.0)), out),
    }
}

/// [`robustica`] for one element type: into `out`, or into a (recycled) new array.
fn separate<'py, T: Recycled + IcaScalar>(
    py: Python<'py>,
    a: &PyReadonlyArray2<'py, T>,
    opts: Options<T>,
    out: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let view = mat_view(a)?.ok_or_else(|| empty_error(a.shape()))?;
    let (n, len) = (view.nrows(), view.ncols());
    let k = opts.n_sources.unwrap_or(n);
    // An invalid n_sources is reported by the core, before any question about `out`.
    if let Some(out) = out.filter(|_| (1..=n).contains(&k)) {
        let dtype = if T::COMPLEX { "complex128" } else { "float64" };
        let target = out_array::<T>(out, k, len, dtype)?;
        refuse_overlap(a.as_untyped(), target.as_untyped())?;
        let result = {
            let mut guard = target.try_readwrite().map_err(|e| {
                PyValueError::new_err(match e {
                    BorrowError::NotWriteable => "out is read-only; pass a writeable array",
                    _ => "out overlaps x (or is in use elsewhere); pass a separate array",
                })
            })?;
            let buffer = guard.as_slice_mut().expect("checked C-contiguous");
            without_gil(py, || robustica_into(view, &opts, buffer))?
        };
        return output_to_py(py, result, target);
    }
    // The (k, T) output is filled in place by the core's one pass, in a recycled buffer when one
    // of a similar size is idle (no fresh pages to fault in).
    let rows = if k <= n { k } else { 0 };
    let recycler = T::recycler();
    let mut buffer = recycler.take(rows * len);
    let ptr = buffer.as_mut_ptr().cast::<T>();
    // SAFETY: the core writes every entry before anything reads them; on error the buffer goes
    // back to the recycler as uninitialised memory.
    let slice = unsafe { std::slice::from_raw_parts_mut(ptr, rows * len) };
    let result = match without_gil(py, || robustica_into(view, &opts, slice)) {
        Ok(result) => result,
        Err(e) => {
            recycler.give_uninit(buffer);
            return Err(e);
        }
    };
    // SAFETY: every entry has been written.
    let buffer = unsafe { recycle::assume_init(buffer) };
    let owner = Bound::new(py, RecycledBuffer::new(buffer))?;
    // SAFETY: `ptr` addresses rows × len initialised values owned by `owner` (moving the Vec into
    // it did not move its heap allocation); the array keeps `owner` alive as its base and the Vec
    // is never reallocated.
    let sources = unsafe {
        let view = ArrayView2::from_shape_ptr((rows, len), ptr.cast_const());
        PyArray2::borrow_from_array(&view, owner.into_any())
    };
    output_to_py(py, result, sources)
}
