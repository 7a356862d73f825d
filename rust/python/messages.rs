//! The core's error texts for the Python validation (`effprof._validation`), so that the
//! wrappers, the NumPy reference and the core word the same problem the same way.
use crate::error::CoreError;
use pyo3::exceptions::{PyKeyError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The message of the core error `kind` with the given fields (the names of the core's error
/// variants in snake case, e.g. `error_message("non_finite", channel=0, sample=3)`).
#[pyfunction]
#[pyo3(signature = (kind, **fields))]
pub fn error_message(kind: &str, fields: Option<&Bound<'_, PyDict>>) -> PyResult<String> {
    let get = |name: &str| -> PyResult<Bound<'_, PyAny>> {
        fields
            .and_then(|f| f.get_item(name).ok().flatten())
            .ok_or_else(|| PyKeyError::new_err(format!("error_message({kind:?}) needs {name}")))
    };
    macro_rules! field {
        ($name:literal) => {
            get($name)?.extract()?
        };
    }
    let error = match kind {
        "non_finite" => CoreError::NonFinite {
            channel: field!("channel"),
            sample: field!("sample"),
        },
        "constant_channels" => CoreError::ConstantChannels(field!("channels")),
        "constant_channel" => CoreError::ConstantChannel {
            channel: field!("channel"),
            eigenvalue_ratio: field!("eigenvalue_ratio"),
        },
        "duplicate_channels" => CoreError::DuplicateChannels {
            first: field!("first"),
            second: field!("second"),
            eigenvalue_ratio: field!("eigenvalue_ratio"),
            rank: field!("rank"),
        },
        "ill_conditioned" => CoreError::IllConditioned {
            component: field!("component"),
            eigenvalue_ratio: field!("eigenvalue_ratio"),
            rcond: field!("rcond"),
            rank: field!("rank"),
        },
        "count_out_of_range" => {
            let name: String = field!("name");
            CoreError::CountOutOfRange {
                name: match name.as_str() {
                    "n_sources" => "n_sources",
                    "n_components" => "n_components",
                    _ => return Err(PyValueError::new_err(format!("no count named {name:?}"))),
                },
                value: get("value")?.str()?.to_string(),
                channels: field!("channels"),
            }
        }
        "rcond" => CoreError::Rcond(field!("value")),
        "tol" => CoreError::Tol(field!("value")),
        "max_iter" => CoreError::MaxIter(get("value")?.str()?.to_string()),
        "unknown_deflation" => CoreError::UnknownDeflation(field!("value")),
        "unknown_mode" => CoreError::UnknownMode(field!("value")),
        "dimred_needs_regression" => CoreError::DimredNeedsRegression,
        "kurtsign_length" => CoreError::KurtsignLength {
            sources: field!("sources"),
            shape: field!("shape"),
        },
        "kurtsign_values" => CoreError::KurtsignValues(field!("values")),
        "w_init_shape" => CoreError::WInitShape {
            dim: field!("dim"),
            sources: field!("sources"),
            shape: field!("shape"),
        },
        "w_init_non_finite" => CoreError::WInitNonFinite,
        "w_init_zero_column" => CoreError::WInitZeroColumn {
            column: field!("column"),
            reduced: field!("reduced"),
        },
        "moments_need_real" => CoreError::MomentsNeedReal,
        other => {
            return Err(PyKeyError::new_err(format!(
                "no core error named {other:?}"
            )))
        }
    };
    Ok(error.to_string())
}
