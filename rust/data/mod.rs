//! The data layer: the samples view, per-channel accumulator storage, the chunked reductions and
//! their parallel fold, and the memory of the outputs (recycled buffers, page hints).
pub mod buffers;
pub mod chunks;
pub mod pages;
pub mod parallel;
// Used by the binding only (cargo test exercises it without Python).
#[cfg_attr(not(feature = "python"), allow(dead_code))]
pub mod recycle;
pub mod samples;

pub use buffers::{Buf, SquareBuf, MAX_STACK_CHANNELS};
pub use chunks::{fold_chunks, map_chunks, ChunkKernel, CHUNK};
pub use samples::{chunk_rows, first_non_finite, Loader, Samples};
