//! Dense linear algebra on the `O(n²)` quantities (n channels): the small matrix type, the
//! Hermitian eigendecomposition, Householder reflections and the roots of the step polynomial.
pub mod dense;
pub mod eigen;
pub mod householder;
pub mod quartic;

pub use dense::{dot, norm, Dense};
