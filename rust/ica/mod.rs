//! RobustICA: options and their validation, the kurtosis contrast, the engines of the
//! fourth-order statistics, the extraction of one source, the mixing estimate, the driver and
//! the online (stream) state.
pub mod contrast;
pub mod engine;
pub mod extraction;
pub mod mixing;
pub mod options;
pub mod robustica;
pub mod stream;

pub use engine::IcaScalar;
pub use options::{Deflation, Mode, Options};
pub use robustica::{robustica, robustica_into, Output};
