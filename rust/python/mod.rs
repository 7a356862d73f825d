//! The Python binding (feature `python`), the only module that knows pyo3/numpy: conversions,
//! the one error mapping and GIL release, the module's functions.
pub mod api;
pub mod buffers;
pub mod convert;
pub mod errors;
pub mod messages;
pub mod stream;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(api::whiten, m)?)?;
    m.add_function(wrap_pyfunction!(api::robustica, m)?)?;
    m.add_function(wrap_pyfunction!(api::clear_buffer_cache, m)?)?;
    m.add_function(wrap_pyfunction!(api::simd_path, m)?)?;
    m.add_function(wrap_pyfunction!(messages::error_message, m)?)?;
    m.add_class::<stream::StreamSeparator>()?;
    Ok(())
}
