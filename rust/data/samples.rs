//! The data as the kernels read them: a read-only `channels × samples` view with arbitrary
//! (possibly negative) strides, the two ways of loading an element (unit column stride or any
//! strides), and the helpers that locate rows and non-finite values.
// Channel loops index several per-channel arrays at once.
#![allow(clippy::needless_range_loop)]

use crate::scalar::Scalar;
use faer::MatRef;
use std::marker::PhantomData;

/// Read-only `n × len` view of the data with arbitrary (possibly negative) element strides.
#[derive(Clone, Copy, Debug)]
pub struct Samples<'a, T> {
    pub(crate) ptr: *const T,
    pub(crate) n: usize,
    pub(crate) len: usize,
    pub(crate) row_stride: isize,
    pub(crate) col_stride: isize,
    _borrow: PhantomData<&'a T>,
}

// SAFETY: the view only reads through `ptr`, exactly like a shared borrow of the data.
unsafe impl<T: Sync> Send for Samples<'_, T> {}
unsafe impl<T: Sync> Sync for Samples<'_, T> {}

impl<'a, T: Scalar> Samples<'a, T> {
    /// View of a faer matrix (rows = channels, columns = samples).
    pub fn new(x: MatRef<'a, T>) -> Self {
        Self {
            ptr: x.as_ptr(),
            n: x.nrows(),
            len: x.ncols(),
            row_stride: x.row_stride(),
            col_stride: x.col_stride(),
            _borrow: PhantomData,
        }
    }

    pub fn channels(&self) -> usize {
        self.n
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The samples `t0..t1` (a sub-view, no copy).
    pub fn columns(&self, t0: usize, t1: usize) -> Self {
        assert!(t0 <= t1 && t1 <= self.len);
        Self {
            // SAFETY: t0 <= len, so the offset stays inside (or one past) the viewed data.
            ptr: if t0 < self.len {
                unsafe { self.ptr.offset(t0 as isize * self.col_stride) }
            } else {
                self.ptr
            },
            len: t1 - t0,
            ..*self
        }
    }

    /// Element `(channel, sample)`; bounds-checked (for diagnostics, not hot loops).
    pub fn get(&self, channel: usize, sample: usize) -> T {
        assert!(channel < self.n && sample < self.len);
        // SAFETY: in bounds of the view, which borrows valid data.
        unsafe {
            *self
                .ptr
                .offset(channel as isize * self.row_stride + sample as isize * self.col_stride)
        }
    }
}

/// How a kernel reads element `(i, t)`.
pub trait Loader<T>: Copy + Send + Sync {
    /// # Safety
    /// `i < n`, `t < len` of the view it was made from.
    unsafe fn load(&self, i: usize, t: usize) -> T;
    /// Address of element `(i, t)` when the samples of a channel are contiguous in memory.
    ///
    /// # Safety
    /// `i < n`, `t < len` of the view it was made from.
    #[inline(always)]
    unsafe fn contiguous(&self, _i: usize, _t: usize) -> Option<*const T> {
        None
    }
}

/// Rows contiguous in memory (column stride 1), the common C-order case.
#[derive(Clone, Copy)]
pub(crate) struct UnitColStride<T> {
    pub(crate) ptr: *const T,
    pub(crate) row_stride: isize,
}

/// Any strides.
#[derive(Clone, Copy)]
pub(crate) struct Strided<T> {
    pub(crate) ptr: *const T,
    pub(crate) row_stride: isize,
    pub(crate) col_stride: isize,
}

// SAFETY: read-only access to data borrowed by a `Samples` view for the whole reduction.
unsafe impl<T: Sync> Send for UnitColStride<T> {}
unsafe impl<T: Sync> Sync for UnitColStride<T> {}
unsafe impl<T: Sync> Send for Strided<T> {}
unsafe impl<T: Sync> Sync for Strided<T> {}

impl<T: Copy + Sync> Loader<T> for UnitColStride<T> {
    #[inline(always)]
    unsafe fn load(&self, i: usize, t: usize) -> T {
        *self.ptr.offset(i as isize * self.row_stride + t as isize)
    }
    #[inline(always)]
    unsafe fn contiguous(&self, i: usize, t: usize) -> Option<*const T> {
        Some(self.ptr.offset(i as isize * self.row_stride + t as isize))
    }
}

impl<T: Copy + Sync> Loader<T> for Strided<T> {
    #[inline(always)]
    unsafe fn load(&self, i: usize, t: usize) -> T {
        *self
            .ptr
            .offset(i as isize * self.row_stride + t as isize * self.col_stride)
    }
}

/// Addresses of the `n` channel rows of samples `t0..t1`: in place when the samples of each
/// channel are contiguous, else in `copy` (filled here, `n × (t1 − t0)`), which must outlive
/// the pointers.
pub fn chunk_rows<L: Loader<f64>>(
    data: L,
    n: usize,
    t0: usize,
    t1: usize,
    copy: &mut Vec<f64>,
) -> Vec<*const f64> {
    let count = t1 - t0;
    // SAFETY: i < n, t0 < t1 <= len of the view.
    let mut src: Vec<*const f64> = (0..n)
        .map(|i| unsafe { data.contiguous(i, t0) }.unwrap_or(std::ptr::null()))
        .collect();
    if src.iter().any(|p| p.is_null()) {
        *copy = vec![0.0; n * count];
        for (i, row) in copy.chunks_exact_mut(count).enumerate() {
            for (b, v) in row.iter_mut().enumerate() {
                // SAFETY: i < n, t0 + b < t1.
                *v = unsafe { data.load(i, t0 + b) };
            }
        }
        for (i, row) in copy.chunks_exact(count).enumerate() {
            src[i] = row.as_ptr();
        }
    }
    src
}

/// `(channel, sample)` of the first non-finite value of samples `t0..t1` in sample order, or
/// `(usize::MAX, t0)` when all are finite (their sums overflowed). Error path only.
pub fn first_non_finite<T: Scalar, L: Loader<T>>(
    data: L,
    n: usize,
    t0: usize,
    t1: usize,
) -> (usize, usize) {
    for t in t0..t1 {
        for i in 0..n {
            // SAFETY: i < n, t < t1 <= len of the view.
            if !unsafe { data.load(i, t) }.finite() {
                return (i, t);
            }
        }
    }
    (usize::MAX, t0)
}
