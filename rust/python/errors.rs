//! The one place where core errors become Python exceptions, and the one place that releases
//! the GIL around the core's computations.
use crate::error::{CoreError, ErrorKind};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

impl From<CoreError> for PyErr {
    fn from(err: CoreError) -> PyErr {
        match err.kind() {
            ErrorKind::Value => PyValueError::new_err(err.to_string()),
            ErrorKind::Type => PyTypeError::new_err(err.to_string()),
        }
    }
}

/// Runs `work` without the GIL (other Python threads run meanwhile) and maps its error.
pub fn without_gil<T: Send>(
    py: Python<'_>,
    work: impl Send + FnOnce() -> Result<T, CoreError>,
) -> PyResult<T> {
    Ok(py.detach(work)?)
}
