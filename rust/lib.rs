//! effprof core: whitening and RobustICA (Zarzoso & Comon 2010), free of pyo3 so `cargo test`
//! runs without Python. Real (`f64`) and complex (`c64`) data share one generic code path; data
//! are faer `MatRef`s (channels × samples) with arbitrary strides, read in place.
pub mod accumulate;
pub mod contrast;
pub mod error;
pub mod householder;
pub mod lanes;
pub mod moments;
pub mod output;
pub mod parallel;
pub mod passes;
pub mod quartic;
pub mod recycle;
pub mod robustica;
pub mod scalar;
pub mod stream;
pub mod whiten;

#[cfg(feature = "python")]
mod python;

pub use error::{CoreError, ErrorKind, Result};
pub use robustica::{robustica, robustica_into, Deflation, Mode, Options, Output};
pub use scalar::{Dense, Scalar, C64};
pub use whiten::{moments, whiten, Moments, Whitening};
#[cfg(test)]
mod tests;
