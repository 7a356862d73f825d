//! Reuse of large output buffers from one call to the next.
//!
//! Writing the sources into memory the process has just obtained from the operating system costs
//! the kernel zeroing every page first (and, in a virtual machine, often the host backing it
//! again): for 3 × 1e6 float64 that was 3–5 ms on the project's machines, as long as the rest of
//! the fit. A program that separates record after record frees one sources array and allocates
//! the next of the same size, but the allocator may have returned the freed pages to the system
//! in between (glibc does when other large blocks are freed). So the binding gives a released
//! sources buffer back here, and the next call of a similar size takes it instead of fresh
//! memory. At most one idle buffer per element type is kept, only large ones, and it is released
//! before any allocation it cannot serve, so the process never holds it together with a new one;
//! [`Recycler::clear`] releases it on demand.
use crate::scalar::{Scalar, C64};
use std::mem::MaybeUninit;
use std::sync::Mutex;

/// Buffers smaller than this are not kept: the allocator serves them cheaply.
pub const MIN_BYTES: usize = 1 << 20;

/// One idle buffer of element type `T`.
pub struct Recycler<T> {
    idle: Mutex<Option<Vec<T>>>,
}

impl<T: Copy> Recycler<T> {
    pub const fn new() -> Self {
        Self {
            idle: Mutex::new(None),
        }
    }

    fn idle(&self) -> std::sync::MutexGuard<'_, Option<Vec<T>>> {
        // A panic while holding the lock cannot leave the Option half-updated.
        self.idle.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A buffer of exactly `len` elements with unspecified contents (the caller writes every
    /// element before reading any): the idle buffer when its capacity is between `len` and
    /// `len + len / 4`, else a new allocation, made after the idle buffer has been released.
    pub fn take(&self, len: usize) -> Vec<MaybeUninit<T>> {
        let reused = {
            let mut idle = self.idle();
            match idle.take() {
                Some(buf) if fits(buf.capacity(), len) => Some(buf),
                _ => None, // a buffer that does not fit is dropped here, before allocating
            }
        };
        let mut buf = match reused {
            Some(buf) => uninit(buf),
            None => Vec::with_capacity(len),
        };
        // SAFETY: capacity >= len, and MaybeUninit<T> needs no initialisation.
        unsafe { buf.set_len(len) };
        buf
    }

    /// Keeps `buf` as the idle buffer when it is large enough to be worth it (replacing the one
    /// kept before); drops it otherwise.
    pub fn give(&self, buf: Vec<T>) {
        if std::mem::size_of::<T>() * buf.capacity() >= MIN_BYTES {
            let previous = self.idle().replace(buf);
            drop(previous);
        }
    }

    /// Like [`give`](Self::give) for a buffer whose contents may never have been written.
    pub fn give_uninit(&self, buf: Vec<MaybeUninit<T>>) {
        // SAFETY: an idle buffer is only ever handed out again as uninitialised memory by
        // `take`; its contents are never read as `T`.
        self.give(unsafe { assume_init(buf) });
    }

    /// Releases the idle buffer; returns its size in bytes (0 if there was none).
    pub fn clear(&self) -> usize {
        let idle = self.idle().take();
        idle.map_or(0, |b| b.capacity() * std::mem::size_of::<T>())
    }

    /// Size in bytes of the idle buffer (0 if none).
    #[cfg(test)]
    pub fn idle_bytes(&self) -> usize {
        self.idle()
            .as_ref()
            .map_or(0, |b| b.capacity() * std::mem::size_of::<T>())
    }
}

impl<T: Copy> Default for Recycler<T> {
    fn default() -> Self {
        Self::new()
    }
}

fn fits(capacity: usize, len: usize) -> bool {
    capacity >= len && capacity - len <= len / 4
}

fn uninit<T>(buf: Vec<T>) -> Vec<MaybeUninit<T>> {
    let mut buf = std::mem::ManuallyDrop::new(buf);
    // SAFETY: MaybeUninit<T> has the layout of T; the allocation is handed over unchanged.
    unsafe { Vec::from_raw_parts(buf.as_mut_ptr().cast(), buf.len(), buf.capacity()) }
}

/// # Safety
/// Every element of `buf` has been written, or the result is only used as uninitialised memory.
pub unsafe fn assume_init<T>(buf: Vec<MaybeUninit<T>>) -> Vec<T> {
    let mut buf = std::mem::ManuallyDrop::new(buf);
    // SAFETY: same layout; initialisation is the caller's promise.
    unsafe { Vec::from_raw_parts(buf.as_mut_ptr().cast(), buf.len(), buf.capacity()) }
}

/// The process-wide recycler of each element type.
pub trait Recyclable: Scalar {
    fn recycler() -> &'static Recycler<Self>;
}

static REAL: Recycler<f64> = Recycler::new();
static COMPLEX: Recycler<C64> = Recycler::new();

impl Recyclable for f64 {
    fn recycler() -> &'static Recycler<Self> {
        &REAL
    }
}

impl Recyclable for C64 {
    fn recycler() -> &'static Recycler<Self> {
        &COMPLEX
    }
}

/// Releases the idle buffers of every element type; returns the bytes released.
pub fn clear_all() -> usize {
    REAL.clear() + COMPLEX.clear()
}

#[cfg(test)]
mod tests {
    use super::*;

    const BIG: usize = MIN_BYTES / 8 * 3; // f64 elements of a buffer worth keeping

    #[test]
    fn a_given_buffer_is_taken_again_for_a_similar_size() {
        let r = Recycler::<f64>::new();
        let buf = vec![1.0; BIG];
        let ptr = buf.as_ptr();
        r.give(buf);
        assert_eq!(r.idle_bytes(), BIG * 8);
        let again = r.take(BIG - BIG / 8);
        assert_eq!(again.as_ptr().cast::<f64>(), ptr);
        assert_eq!(again.len(), BIG - BIG / 8);
        assert_eq!(r.idle_bytes(), 0);
    }

    #[test]
    fn a_buffer_that_does_not_fit_is_released_not_kept_beside_a_new_one() {
        let r = Recycler::<f64>::new();
        r.give(vec![0.0; BIG]);
        let larger = r.take(BIG + 1);
        assert_eq!(larger.len(), BIG + 1);
        assert_eq!(r.idle_bytes(), 0, "the idle buffer was dropped, not kept");
        r.give(vec![0.0; BIG]);
        let much_smaller = r.take(BIG / 2);
        assert_eq!(much_smaller.len(), BIG / 2);
        assert_eq!(r.idle_bytes(), 0);
    }

    #[test]
    fn small_buffers_are_not_kept_and_clear_releases() {
        let r = Recycler::<f64>::new();
        r.give(vec![0.0; 16]);
        assert_eq!(r.idle_bytes(), 0);
        r.give(vec![0.0; BIG]);
        r.give_uninit(r.take(BIG));
        assert_eq!(r.clear(), BIG * 8);
        assert_eq!(r.clear(), 0);
        assert_eq!(r.take(0).len(), 0);
    }
}
