//! The chunk kernels: one pass over the samples each, vectorised, in a fixed summation order.
//! Covariance, the projections of a data-pass iteration, the moment-tensor accumulation and the
//! writing of the sources.
pub mod blocks;
pub mod covariance;
pub mod monomials;
pub mod projection;
pub mod sources;
pub mod tensor;

pub use projection::{Pass1Kernel, Pass2Kernel, Pass2Sums};
pub use sources::SourceWriter;
