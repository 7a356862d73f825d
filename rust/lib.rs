//! effprof core: whitening and RobustICA (Zarzoso & Comon 2010), free of pyo3 so `cargo test`
//! runs without Python. Real (`f64`) and complex (`c64`) data share one generic code path; data
//! are faer `MatRef`s (channels × samples) with arbitrary strides, read in place.
//!
//! Layers, bottom to top; a module uses only modules of its own or a lower layer (enforced by
//! the `layers` test):
//! 0. `error`, `scalar`: the error type and its texts; the arithmetic trait.
//! 1. `linalg`: the small dense matrix, Hermitian eigendecomposition, Householder, quartic roots.
//! 2. `simd`: instruction-set detection and dispatch, eight-lane vectors.
//! 3. `data`: the samples view, accumulator storage, chunked reductions and their parallel fold,
//!    output memory.
//! 4. `kernels`: covariance, projections, moment-tensor accumulation, writing the sources.
//! 5. `stats`: second moments, whitening, pilot basis, moment tensor.
//! 6. `ica`: options and validation, contrast, engines, extraction, mixing, RobustICA, the
//!    stream state of the online separator.
//! 7. `python` (feature `python`): conversion, error mapping, the module's functions and the
//!    `StreamSeparator` class.
pub(crate) mod data;
pub mod error;
pub(crate) mod ica;
pub(crate) mod kernels;
pub(crate) mod linalg;
pub mod scalar;
pub(crate) mod simd;
pub(crate) mod stats;

#[cfg(feature = "python")]
mod python;

pub use error::{CoreError, ErrorKind, Result};
pub use ica::stream::{Chunk, Elem, Memory, Out, StreamOptions, StreamSeparator};
pub use ica::{robustica, robustica_into, Deflation, IcaScalar, Mode, Options, Output};
pub use linalg::Dense;
pub use scalar::{Scalar, C64};
pub use stats::{moments, whiten, Moments, Whitening};

/// Internals re-exported for the benchmarks in `benches/` (not a stable interface).
#[doc(hidden)]
pub mod bench {
    pub use crate::data::{map_chunks, Samples};
    pub use crate::kernels::monomials::Monomials;
    pub use crate::kernels::{Pass1Kernel, Pass2Kernel};
    pub use crate::linalg::quartic::poly_roots;
    pub use crate::stats::pilot::pilot;
    pub use crate::stats::tensor::{raw_sums, tensor_moments};
}

#[cfg(test)]
mod tests;
