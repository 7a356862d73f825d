//! Statistics of the data: second moments, PCA whitening, the pilot basis and the moment tensor.
pub mod moments;
pub mod pilot;
pub mod tensor;
pub mod whitening;

pub use moments::{moments, Moments};
pub use tensor::{tensor_moments, TensorMoments};
pub use whitening::{whiten, Whitening};
