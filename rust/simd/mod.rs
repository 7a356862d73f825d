//! Vector instruction sets: one detection, one dispatch, and the eight-lane `f64` vectors.
pub mod isa;
pub mod lanes;

#[cfg(test)]
pub use isa::available;
pub use isa::{dispatch, isa, Isa, SimdKernel};
pub use lanes::{Lanes, LANES};
