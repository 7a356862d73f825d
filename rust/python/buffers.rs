//! Sources arrays whose memory goes back to the core's recycler when NumPy releases them.
use crate::data::recycle::Recyclable;
use crate::scalar::C64;
use numpy::Element;
use pyo3::prelude::*;

/// Owner of a sources array's memory: when numpy releases the array, the buffer goes back to
/// the core's recycler for the next call of a similar size (see rust/data/recycle.rs).
#[pyclass(frozen, module = "effprof._core")]
pub struct RecycledBuffer {
    storage: Storage,
}

pub enum Storage {
    Real(Vec<f64>),
    Complex(Vec<C64>),
}

impl RecycledBuffer {
    pub fn new<T: Recycled>(buffer: Vec<T>) -> Self {
        Self {
            storage: T::storage(buffer),
        }
    }
}

impl Drop for RecycledBuffer {
    fn drop(&mut self) {
        match &mut self.storage {
            Storage::Real(v) => f64::recycler().give(std::mem::take(v)),
            Storage::Complex(v) => C64::recycler().give(std::mem::take(v)),
        }
    }
}

/// The element types whose sources arrays live in recycled buffers.
pub trait Recycled: Element + Recyclable {
    fn storage(buf: Vec<Self>) -> Storage;
}

impl Recycled for f64 {
    fn storage(buf: Vec<Self>) -> Storage {
        Storage::Real(buf)
    }
}

impl Recycled for C64 {
    fn storage(buf: Vec<Self>) -> Storage {
        Storage::Complex(buf)
    }
}
