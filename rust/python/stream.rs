//! The `StreamSeparator` class: the binding of `crate::ica::stream` (arrays read and written in
//! place, the GIL released while a chunk is processed, errors mapped by `python::errors`).
use crate::ica::stream::{Chunk, Elem, Memory, Out, StreamOptions, StreamSeparator as Core, Value};
use crate::ica::Deflation;
use crate::python::convert::{optional_count, BigInt};
use crate::python::errors::without_gil;
use numpy::prelude::*;
use numpy::{
    BorrowError, Element, PyArray1, PyArray2, PyArrayDescr, PyArrayMethods, PyUntypedArray,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyType};

/// Online RobustICA over a stream of ``channels x samples`` chunks (see ``effprof.StreamSeparator``).
#[pyclass(module = "effprof._core", name = "StreamSeparator", subclass)]
pub struct StreamSeparator {
    core: Core,
}

fn elem_of(dtype: Option<&Bound<'_, PyAny>>) -> PyResult<Elem> {
    let Some(dtype) = dtype else {
        return Ok(Elem::F64);
    };
    let py = dtype.py();
    let descr = PyArrayDescr::new(py, dtype).map_err(|_| {
        PyTypeError::new_err(format!(
            "dtype must be np.float32 or np.float64, got {}",
            dtype.repr().map(|r| r.to_string()).unwrap_or_default()
        ))
    })?;
    if descr.is_equiv_to(&f64::get_dtype(py)) {
        Ok(Elem::F64)
    } else if descr.is_equiv_to(&f32::get_dtype(py)) {
        Ok(Elem::F32)
    } else {
        Err(PyTypeError::new_err(format!(
            "dtype must be np.float32 or np.float64, got {descr}"
        )))
    }
}

/// A positive integer argument (`n_channels`, `update_every`, `window`); anything else, also a
/// value beyond 64 bits, is a ValueError naming it and its range.
fn count(value: BigInt, name: &str) -> PyResult<usize> {
    match value.0 {
        Ok(v) if v >= 1 => Ok(v as usize),
        Ok(v) => Err(count_error(name, &v.to_string())),
        Err(text) => Err(count_error(name, &text)),
    }
}

fn count_error(name: &str, value: &str) -> PyErr {
    PyValueError::new_err(format!(
        "{name}={value} is out of range: it must be a positive integer of at most 2**63 - 1"
    ))
}

/// A 2-D array of element `T` as `(ptr, rows, cols, row stride, col stride)` in elements.
fn layout<T: Element>(
    a: &Bound<'_, PyArray2<T>>,
    what: &str,
) -> PyResult<(usize, usize, isize, isize)> {
    let shape = a.shape();
    let strides = a.strides();
    let item = std::mem::size_of::<T>() as isize;
    if strides.iter().any(|s| s % item != 0)
        || !(a.data() as usize).is_multiple_of(std::mem::align_of::<T>())
    {
        return Err(PyValueError::new_err(format!(
            "{what} is not aligned to its dtype (strides {strides:?} bytes); pass \
             np.ascontiguousarray({what})"
        )));
    }
    Ok((shape[0], shape[1], strides[0] / item, strides[1] / item))
}

/// Why `x` is not a 2-D array of `dtype`.
fn array_error(x: &Bound<'_, PyAny>, what: &str, dtype: &str, shape: &str) -> PyErr {
    match x.cast::<PyUntypedArray>() {
        Ok(a) if a.ndim() != 2 => PyValueError::new_err(format!(
            "{what} must be a 2-D array of shape {shape}, got a {}-D array of shape {:?}",
            a.ndim(),
            a.shape()
        )),
        Ok(a) => PyTypeError::new_err(format!(
            "{what} has dtype {}, this StreamSeparator works in {dtype}; convert it \
             ({what}.astype(np.{dtype})) or make the separator with the dtype of the data",
            a.dtype()
        )),
        Err(_) => PyTypeError::new_err(format!(
            "{what} must be a 2-D numpy array of shape {shape} and dtype {dtype}, got {}",
            x.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_default()
        )),
    }
}

impl StreamSeparator {
    fn push_typed<'py, T: Element + Copy>(
        &mut self,
        py: Python<'py>,
        chunk: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
        chunk_of: fn(*const T, usize, usize, isize, isize) -> Chunk<'static>,
        out_of: fn(*mut T, usize, usize, isize, isize) -> Out<'static>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let dtype = self.core.elem().name();
        let n = self.core.options().n_channels;
        let k = self.core.n_sources();
        let x = chunk
            .cast::<PyArray2<T>>()
            .map_err(|_| array_error(chunk, "chunk", dtype, &format!("({n}, samples)")))?;
        let guard = x.try_readonly().map_err(|_| {
            PyValueError::new_err("chunk is being written elsewhere; pass a stable array")
        })?;
        let (rows, len, rs, cs) = layout(x, "chunk")?;
        if rows != n {
            return Err(PyValueError::new_err(format!(
                "chunk has {rows} channels (rows), this StreamSeparator was made for {n}; chunks \
                 are channels x samples (pass chunk.T for samples x channels data)"
            )));
        }
        let target: Bound<'py, PyArray2<T>> = match out {
            Some(o) => {
                let shape = format!("({k}, {len})");
                let a = o
                    .cast::<PyArray2<T>>()
                    .map_err(|_| array_error(o, "out", dtype, &shape))?;
                if a.shape() != [k, len] {
                    return Err(PyValueError::new_err(format!(
                        "out must have shape {shape} (sources x samples of the chunk), got {:?}; \
                         allocate it with np.empty({shape}, dtype=np.{dtype})",
                        a.shape()
                    )));
                }
                a.clone()
            }
            // SAFETY: every element is written by the push below before the array is returned
            // (on error it is dropped unseen).
            None => unsafe { PyArray2::<T>::new(py, [k, len], false) },
        };
        {
            let wguard = target.try_readwrite().map_err(|e| {
                PyValueError::new_err(match e {
                    BorrowError::NotWriteable => "out is read-only; pass a writeable array",
                    _ => "out overlaps chunk (or is in use elsewhere); pass a separate array",
                })
            })?;
            let (_, _, ors, ocs) = layout(&target, "out")?;
            let xview = chunk_of(guard.data() as *const T, n, len, rs, cs);
            let mut oview = out_of(wguard.data(), k, len, ors, ocs);
            let core = &mut self.core;
            without_gil(py, || core.push(&xview, &mut oview))?;
            drop(wguard);
        }
        drop(guard);
        Ok(target.into_any())
    }

    fn matrix<'py>(
        &self,
        py: Python<'py>,
        data: Option<Vec<f64>>,
        rows: usize,
        cols: usize,
    ) -> Bound<'py, PyAny> {
        let data = data.unwrap_or_else(|| vec![f64::NAN; rows * cols]);
        PyArray1::from_vec(py, data)
            .reshape([rows, cols])
            .expect("rows x cols values")
            .into_any()
    }
}

fn chunk_f64(p: *const f64, n: usize, len: usize, rs: isize, cs: isize) -> Chunk<'static> {
    // SAFETY: the caller holds a read borrow of the array for as long as the view is used.
    Chunk::f64(unsafe { faer::MatRef::from_raw_parts(p, n, len, rs, cs) })
}

fn chunk_f32(p: *const f32, n: usize, len: usize, rs: isize, cs: isize) -> Chunk<'static> {
    // SAFETY: as `chunk_f64`.
    Chunk::f32(unsafe { faer::MatRef::from_raw_parts(p, n, len, rs, cs) })
}

fn out_f64(p: *mut f64, k: usize, len: usize, rs: isize, cs: isize) -> Out<'static> {
    // SAFETY: the caller holds a write borrow of the array for as long as the view is used.
    Out::f64(unsafe { faer::MatMut::from_raw_parts_mut(p, k, len, rs, cs) })
}

fn out_f32(p: *mut f32, k: usize, len: usize, rs: isize, cs: isize) -> Out<'static> {
    // SAFETY: as `out_f64`.
    Out::f32(unsafe { faer::MatMut::from_raw_parts_mut(p, k, len, rs, cs) })
}

fn value_to_py<'py>(py: Python<'py>, v: Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Int(i) => i.into_pyobject(py)?.into_any(),
        Value::Float(f) => f.into_pyobject(py)?.into_any(),
        Value::Array(a) => PyArray1::from_vec(py, a).into_any(),
        Value::Text(t) => t.into_pyobject(py)?.into_any(),
        Value::Missing => py.None().into_bound(py),
    })
}

fn value_from_py(v: &Bound<'_, PyAny>) -> Value {
    if v.is_none() {
        return Value::Missing;
    }
    if let Ok(s) = v.extract::<String>() {
        return Value::Text(s);
    }
    if v.is_instance_of::<pyo3::types::PyInt>() {
        if let Ok(i) = v.extract::<i64>() {
            return Value::Int(i);
        }
    }
    if v.is_instance_of::<pyo3::types::PyFloat>() {
        if let Ok(f) = v.extract::<f64>() {
            return Value::Float(f);
        }
    }
    if let Ok(a) = v.extract::<Vec<f64>>() {
        return Value::Array(a);
    }
    if let Ok(a) = v.cast::<PyArray1<f64>>() {
        if let Ok(r) = a.try_readonly() {
            return Value::Array(r.as_array().to_vec());
        }
    }
    // a malformed entry: the core reports it by name
    Value::Text("<malformed>".into())
}

#[pymethods]
impl StreamSeparator {
    #[new]
    #[pyo3(signature = (
        n_channels, n_sources=None, *, kurtsign=None, deflation="orthogonalization", window=None,
        forgetting=None, update_every=BigInt(Ok(4096)), tol=1e-3, max_iter=BigInt(Ok(200)),
        dtype=None
    ), text_signature = "(n_channels, n_sources=None, *, kurtsign=None, \
        deflation='orthogonalization', window=None, forgetting=None, update_every=4096, \
        tol=0.001, max_iter=200, dtype=None)")]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n_channels: BigInt,
        n_sources: Option<BigInt>,
        kurtsign: Option<Vec<f64>>,
        deflation: &str,
        window: Option<BigInt>,
        forgetting: Option<f64>,
        update_every: BigInt,
        tol: f64,
        max_iter: BigInt,
        dtype: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let memory = match (window, forgetting) {
            (Some(_), Some(_)) => {
                return Err(PyValueError::new_err(
                    "give window or forgetting, not both (a sliding window of samples or an \
                     exponential forgetting factor)",
                ))
            }
            (Some(w), None) => Memory::Window(count(w, "window")?),
            (None, Some(l)) => Memory::Forgetting(l),
            (None, None) => Memory::Adaptive,
        };
        let deflation: Deflation = deflation.parse()?;
        let n_channels = count(n_channels, "n_channels")?;
        let opts = StreamOptions {
            n_channels,
            n_sources: optional_count(n_sources, "n_sources", n_channels)?,
            kurtsign,
            deflation,
            memory,
            update_every: count(update_every, "update_every")?,
            tol,
            max_iter: max_iter.max_iter()?,
        };
        let core = Core::new(opts, elem_of(dtype)?)?;
        Ok(Self { core })
    }

    /// Separate ``chunk`` (``n_channels x samples``); returns the sources of exactly those samples
    /// (``n_sources x samples``), written into ``out`` when given.
    #[pyo3(signature = (chunk, out=None))]
    fn push<'py>(
        &mut self,
        py: Python<'py>,
        chunk: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        match self.core.elem() {
            Elem::F64 => self.push_typed::<f64>(py, chunk, out, chunk_f64, out_f64),
            Elem::F32 => self.push_typed::<f32>(py, chunk, out, chunk_f32, out_f32),
        }
    }

    /// The sources still held back: none (``push`` returns every sample's sources at once), so
    /// an empty ``(n_sources, 0)`` array; the state is unchanged.
    fn flush<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let k = self.core.n_sources();
        match self.core.elem() {
            Elem::F64 => PyArray2::<f64>::zeros(py, [k, 0], false).into_any(),
            Elem::F32 => PyArray2::<f32>::zeros(py, [k, 0], false).into_any(),
        }
    }

    /// Forget everything seen (back to a new separator with the same options).
    fn reset(&mut self) {
        self.core.reset();
    }

    /// The separating matrix in effect for the next sample, ``(n_sources, n_channels)``:
    /// ``sources = separating @ (x - mean)``; NaN before ``ready``.
    #[getter]
    fn separating<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let (n, k) = (self.core.options().n_channels, self.core.n_sources());
        self.matrix(py, self.core.separating(), k, n)
    }

    /// The mixing matrix of the latest update, ``(n_channels, n_sources)``; NaN before ``ready``.
    #[getter]
    fn mixing<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let (n, k) = (self.core.options().n_channels, self.core.n_sources());
        self.matrix(py, self.core.mixing(), n, k)
    }

    /// The channel means removed before separating, ``(n_channels,)``; NaN before ``ready``.
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let n = self.core.options().n_channels;
        PyArray1::from_vec(py, self.core.mean().unwrap_or_else(|| vec![f64::NAN; n])).into_any()
    }

    #[getter]
    fn n_seen(&self) -> u64 {
        self.core.n_seen()
    }

    #[getter]
    fn ready(&self) -> bool {
        self.core.ready()
    }

    #[getter]
    fn n_channels(&self) -> usize {
        self.core.options().n_channels
    }

    #[getter]
    fn n_sources(&self) -> usize {
        self.core.n_sources()
    }

    #[getter]
    fn update_every(&self) -> usize {
        self.core.options().update_every
    }

    #[getter]
    fn window(&self) -> Option<usize> {
        match self.core.options().memory {
            Memory::Window(w) => Some(w),
            _ => None,
        }
    }

    #[getter]
    fn forgetting(&self) -> Option<f64> {
        match self.core.options().memory {
            Memory::Forgetting(l) => Some(l),
            _ => None,
        }
    }

    #[getter]
    fn dtype<'py>(&self, py: Python<'py>) -> Bound<'py, PyArrayDescr> {
        match self.core.elem() {
            Elem::F64 => f64::get_dtype(py),
            Elem::F32 => f32::get_dtype(py),
        }
    }

    /// Separation updates so far.
    #[getter]
    fn n_updates(&self) -> u64 {
        self.core.n_updates()
    }

    /// Updates that restarted the memory after an abrupt change was detected.
    #[getter]
    fn n_restarts(&self) -> u64 {
        self.core.n_restarts()
    }

    /// Why the latest update could not separate (e.g. a singular covariance), or None.
    #[getter]
    fn last_error(&self) -> Option<String> {
        self.core.last_error().map(str::to_owned)
    }

    /// The whole state as a dict of numbers, strings and 1-D float64 arrays.
    fn state_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (key, value) in self.core.state() {
            d.set_item(key, value_to_py(py, value)?)?;
        }
        Ok(d)
    }

    /// A separator of class ``cls`` resumed from ``state_dict()`` output.
    #[classmethod]
    fn _from_state<'py>(
        cls: &Bound<'py, PyType>,
        state: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let dict = state.cast::<PyDict>().map_err(|_| {
            PyTypeError::new_err("state must be a dict made by StreamSeparator.state_dict()")
        })?;
        let get = |key: &str| -> Option<Value> {
            dict.get_item(key).ok().flatten().map(|v| value_from_py(&v))
        };
        let core = Core::from_state(&get)?;
        let n = core.options().n_channels;
        let obj = cls.call1((n,))?;
        {
            let mut this: PyRefMut<'_, StreamSeparator> = obj.extract()?;
            this.core = core;
        }
        Ok(obj)
    }
}
