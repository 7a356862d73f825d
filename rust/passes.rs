//! The passes over the samples: data view with arbitrary strides, chunked deterministic
//! reductions (parallel for long records, see [`crate::parallel`]), and the fused kernels of the
//! algorithm.
//!
//! Every reduction splits the samples into fixed chunks of [`CHUNK`] columns, reduces each chunk
//! serially, and combines the chunk results in chunk order, so results do not depend on the
//! number of threads. Kernels are instantiated for each channel count `n <= MAX_FIXED` with
//! stack arrays (the loops over channels unroll and the accumulators stay in registers), and for
//! unit column stride (contiguous rows) separately from the general strided case.
// Channel loops index several per-channel arrays at once with a compile-time `n`; iterator
// chains would obscure that without changing the generated code.
#![allow(clippy::needless_range_loop)]

use crate::parallel;
use crate::scalar::Scalar;
use faer::MatRef;
use std::marker::PhantomData;

/// Samples per chunk of every reduction.
pub const CHUNK: usize = 4096;
/// Parallel from this many chunks on (below it the thread hand-off costs more than it saves).
const PAR_MIN_CHUNKS: usize = 8;
/// Largest channel count with a fixed-size (stack array) kernel instantiation.
pub const MAX_FIXED: usize = 8;
/// From this many channels on, the iteration passes run block-wise (row operations over a block
/// of samples) rather than per sample with unrolled channel loops (measured faster).
const BLOCKED_FROM: usize = 4;
/// Independent accumulators per chunk (see the pass kernels).
const LANES: usize = 4;

/// Read-only `n × len` view of the data with arbitrary (possibly negative) element strides.
#[derive(Clone, Copy, Debug)]
pub struct Samples<'a, T> {
    ptr: *const T,
    n: usize,
    len: usize,
    row_stride: isize,
    col_stride: isize,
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
struct UnitColStride<T> {
    ptr: *const T,
    row_stride: isize,
}

#[derive(Clone, Copy)]
struct Strided<T> {
    ptr: *const T,
    row_stride: isize,
    col_stride: isize,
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

/// Per-channel accumulator storage: `[T; N]` for fixed `N`, `Vec<T>` otherwise.
pub trait Buf<T: Scalar>: Send {
    /// Matching `n × n` storage.
    type Square: SquareBuf<T>;
    fn zeroed(n: usize) -> Self;
    fn from_slice(v: &[T]) -> Self;
    fn s(&self) -> &[T];
    fn m(&mut self) -> &mut [T];
}

/// `n × n` accumulator storage.
pub trait SquareBuf<T: Scalar>: Send {
    fn zeroed(n: usize) -> Self;
    fn at(&mut self, i: usize, j: usize) -> &mut T;
    fn get(&self, i: usize, j: usize) -> T;
}

impl<T: Scalar, const N: usize> Buf<T> for [T; N] {
    type Square = [[T; N]; N];
    #[inline(always)]
    fn zeroed(_n: usize) -> Self {
        [T::zero(); N]
    }
    #[inline(always)]
    fn from_slice(v: &[T]) -> Self {
        let mut out = [T::zero(); N];
        out.copy_from_slice(v);
        out
    }
    #[inline(always)]
    fn s(&self) -> &[T] {
        self
    }
    #[inline(always)]
    fn m(&mut self) -> &mut [T] {
        self
    }
}

impl<T: Scalar, const N: usize> SquareBuf<T> for [[T; N]; N] {
    #[inline(always)]
    fn zeroed(_n: usize) -> Self {
        [[T::zero(); N]; N]
    }
    #[inline(always)]
    fn at(&mut self, i: usize, j: usize) -> &mut T {
        &mut self[i][j]
    }
    #[inline(always)]
    fn get(&self, i: usize, j: usize) -> T {
        self[i][j]
    }
}

impl<T: Scalar> Buf<T> for Vec<T> {
    type Square = FlatSquare<T>;
    fn zeroed(n: usize) -> Self {
        vec![T::zero(); n]
    }
    fn from_slice(v: &[T]) -> Self {
        v.to_vec()
    }
    fn s(&self) -> &[T] {
        self
    }
    fn m(&mut self) -> &mut [T] {
        self
    }
}

/// Heap `n × n` storage for channel counts above [`MAX_FIXED`].
pub struct FlatSquare<T> {
    n: usize,
    data: Vec<T>,
}

impl<T: Scalar> SquareBuf<T> for FlatSquare<T> {
    fn zeroed(n: usize) -> Self {
        Self {
            n,
            data: vec![T::zero(); n * n],
        }
    }
    fn at(&mut self, i: usize, j: usize) -> &mut T {
        &mut self.data[i * self.n + j]
    }
    fn get(&self, i: usize, j: usize) -> T {
        self.data[i * self.n + j]
    }
}

/// A reduction over one chunk of samples `t0..t1`.
pub trait ChunkKernel<T: Scalar>: Sync {
    type Out: Send;
    fn chunk<B: Buf<T>, L: Loader<T>>(&self, n: usize, data: L, t0: usize, t1: usize) -> Self::Out;
}

/// Runs `kernel` over all chunks (in parallel for long records) and returns the chunk results
/// in chunk order.
pub fn map_chunks<T: Scalar, K: ChunkKernel<T>>(x: &Samples<'_, T>, kernel: &K) -> Vec<K::Out> {
    let mut out = Vec::with_capacity(x.len.div_ceil(CHUNK));
    fold_chunks(x, kernel, |o| out.push(o));
    out
}

/// Runs `kernel` over all chunks (in parallel for long records) and hands the chunk results to
/// `fold` in chunk order, on the calling thread, as they come in (so that only the few results
/// that finished ahead of an earlier one are held at a time).
pub fn fold_chunks<T: Scalar, K: ChunkKernel<T>, G: FnMut(K::Out)>(
    x: &Samples<'_, T>,
    kernel: &K,
    fold: G,
) {
    macro_rules! fixed {
        ($($n:literal)*) => {
            match x.n {
                $($n => with_buf::<T, K, [T; $n], G>(x, kernel, fold),)*
                _ => with_buf::<T, K, Vec<T>, G>(x, kernel, fold),
            }
        };
    }
    fixed!(1 2 3 4 5 6 7 8)
}

fn with_buf<T: Scalar, K: ChunkKernel<T>, B: Buf<T>, G: FnMut(K::Out)>(
    x: &Samples<'_, T>,
    kernel: &K,
    fold: G,
) {
    if x.col_stride == 1 {
        let data = UnitColStride {
            ptr: x.ptr,
            row_stride: x.row_stride,
        };
        run_chunks::<T, K, B, _, G>(x, kernel, data, fold)
    } else {
        let data = Strided {
            ptr: x.ptr,
            row_stride: x.row_stride,
            col_stride: x.col_stride,
        };
        run_chunks::<T, K, B, _, G>(x, kernel, data, fold)
    }
}

fn run_chunks<T: Scalar, K: ChunkKernel<T>, B: Buf<T>, L: Loader<T>, G: FnMut(K::Out)>(
    x: &Samples<'_, T>,
    kernel: &K,
    data: L,
    fold: G,
) {
    let n = x.n;
    let len = x.len;
    let n_chunks = len.div_ceil(CHUNK);
    let width = vector_width();
    let one = |c: usize| {
        let t0 = c * CHUNK;
        let t1 = (t0 + CHUNK).min(len);
        #[cfg(target_arch = "x86_64")]
        match width {
            // SAFETY: the CPU supports the instruction set (checked at run time).
            Width::Avx512 => return unsafe { chunk_avx512::<T, K, B, L>(kernel, n, data, t0, t1) },
            Width::Avx2 => return unsafe { chunk_avx2::<T, K, B, L>(kernel, n, data, t0, t1) },
            Width::Baseline => {}
        }
        let _ = width;
        kernel.chunk::<B, L>(n, data, t0, t1)
    };
    let helpers = if n_chunks >= PAR_MIN_CHUNKS {
        parallel::helpers()
    } else {
        0
    };
    parallel::fold_indexed(n_chunks, helpers, one, fold)
}

/// Vector instruction set of the chunk kernels' instantiation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Width {
    Baseline,
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    Avx2,
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    Avx512,
}

/// The widest vectors the CPU offers. Without FMA (never enabled) the wider vectors perform the
/// same operations in the same order (every reduction has explicit lanes): results are
/// bit-identical to the baseline SSE2 build, only faster.
fn vector_width() -> Width {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return Width::Avx512;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            return Width::Avx2;
        }
    }
    Width::Baseline
}

/// The kernel compiled with AVX-512F enabled.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn chunk_avx512<T: Scalar, K: ChunkKernel<T>, B: Buf<T>, L: Loader<T>>(
    kernel: &K,
    n: usize,
    data: L,
    t0: usize,
    t1: usize,
) -> K::Out {
    kernel.chunk::<B, L>(n, data, t0, t1)
}

/// The kernel compiled with AVX2 enabled (the kernels are `#[inline(always)]`, so their loops
/// are vectorised for the wider registers).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn chunk_avx2<T: Scalar, K: ChunkKernel<T>, B: Buf<T>, L: Loader<T>>(
    kernel: &K,
    n: usize,
    data: L,
    t0: usize,
    t1: usize,
) -> K::Out {
    kernel.chunk::<B, L>(n, data, t0, t1)
}

/// Samples per sub-block of the blocked kernels (a block of every channel stays in L1/L2).
pub const BLOCK: usize = 128;
/// Independent accumulators of the blocked reductions (fixed order, vectorisable).
pub const BLOCK_LANES: usize = 8;

/// `Σ_b a[b] · c[b]` over one block, lane-split (fixed order).
#[inline(always)]
pub fn block_dot<T: Scalar>(a: &[T], c: &[T]) -> T {
    let mut acc = [T::zero(); BLOCK_LANES];
    for (ca, cc) in a.chunks_exact(BLOCK_LANES).zip(c.chunks_exact(BLOCK_LANES)) {
        for j in 0..BLOCK_LANES {
            acc[j] += ca[j] * cc[j];
        }
    }
    acc.iter().fold(T::zero(), |s, &v| s + v)
}

/// `Σ_b a[b]` over one block, lane-split (fixed order).
#[inline(always)]
pub fn block_sum(a: &[f64]) -> f64 {
    let mut acc = [0.0; BLOCK_LANES];
    for ca in a.chunks_exact(BLOCK_LANES) {
        for j in 0..BLOCK_LANES {
            acc[j] += ca[j];
        }
    }
    acc.iter().sum()
}

/// Loads samples `t..t + len` of every channel, centred, into the `n × BLOCK` scratch `xb`
/// (rows zero-padded beyond `len`).
#[inline(always)]
pub fn load_block<T: Scalar, L: Loader<T>>(
    data: L,
    mean: &[T],
    t: usize,
    len: usize,
    xb: &mut [T],
) {
    for (i, row) in xb.chunks_exact_mut(BLOCK).enumerate() {
        let m = mean[i];
        for b in 0..len {
            // SAFETY: i < n and t + len <= the view's length (callers' contract).
            row[b] = unsafe { data.load(i, t + b) } - m;
        }
        row[len..].fill(T::zero());
    }
}

/// `y[b] = Σ_i vc[i] xb[i][b]` for one block.
#[inline(always)]
fn project_block<T: Scalar>(vc: &[T], xb: &[T], y: &mut [T]) {
    y.fill(T::zero());
    for (i, row) in xb.chunks_exact(BLOCK).enumerate() {
        let c = vc[i];
        for b in 0..BLOCK {
            y[b] += c * row[b];
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Mean and covariance (with the finite check folded in).

/// Chunk result of the mean/covariance pass: count, mean, and sums of centred products about the
/// chunk mean (upper triangle), or the position of the first non-finite value.
pub struct CovChunk<T> {
    pub count: usize,
    pub mean: Vec<T>,
    /// `Σ d_i conj(d_j)`, row-major `n × n`, upper triangle.
    pub m2: Vec<T>,
    /// `Σ d_i d_j` (complex data only; empty for real data).
    pub pm2: Vec<T>,
    /// First value of each channel, and whether any other value of the chunk differs from it.
    pub first: Vec<T>,
    pub varies: Vec<bool>,
    /// First non-finite `(channel, sample)` of the chunk, or `Some((usize::MAX, _))` when the
    /// values are finite but their sum overflows.
    pub bad: Option<(usize, usize)>,
}

pub struct CovKernel;

impl<T: Scalar> ChunkKernel<T> for CovKernel {
    type Out = CovChunk<T>;

    #[inline(always)]
    fn chunk<B: Buf<T>, L: Loader<T>>(&self, n: usize, data: L, t0: usize, t1: usize) -> Self::Out {
        let count = t1 - t0;
        let mut sum = B::zeroed(n);
        for t in t0..t1 {
            let s = sum.m();
            for (i, si) in s.iter_mut().enumerate().take(n) {
                // SAFETY: i < n, t < len.
                *si += unsafe { data.load(i, t) };
            }
        }
        if !sum.s().iter().all(|v| v.finite()) {
            // Locate the culprit (only on the error path: the chunk is still in cache).
            let bad = first_non_finite(data, n, t0, t1);
            return CovChunk {
                count,
                mean: Vec::new(),
                m2: Vec::new(),
                pm2: Vec::new(),
                first: Vec::new(),
                varies: Vec::new(),
                bad: Some(bad),
            };
        }
        let inv = 1.0 / count as f64;
        let mut mean = B::zeroed(n);
        for (m, &s) in mean.m().iter_mut().zip(sum.s()) {
            *m = s.scale(inv);
        }
        // Constant channels (exact test; stops at the first differing sample, i.e. at once for
        // a channel that carries a signal).
        // SAFETY: i < n, t0 <= t < t1 <= len.
        let first: Vec<T> = (0..n).map(|i| unsafe { data.load(i, t0) }).collect();
        let varies: Vec<bool> = (0..n)
            .map(|i| (t0 + 1..t1).any(|t| unsafe { data.load(i, t) } != first[i]))
            .collect();
        if n > MAX_FIXED {
            return CovChunk {
                first,
                varies,
                ..cov_chunk_matmul(n, data, t0, t1, mean.s())
            };
        }
        let mut m2 = B::Square::zeroed(n);
        let mut pm2 = B::Square::zeroed(n);
        let mut d = B::zeroed(n);
        for t in t0..t1 {
            let dm = d.m();
            for i in 0..n {
                // SAFETY: i < n, t < len.
                dm[i] = unsafe { data.load(i, t) } - mean.s()[i];
            }
            let d = d.s();
            for i in 0..n {
                for j in i..n {
                    *m2.at(i, j) += d[i] * d[j].conj();
                    if T::COMPLEX {
                        *pm2.at(i, j) += d[i] * d[j];
                    }
                }
            }
        }
        let flat = |sq: &B::Square| {
            let mut out = vec![T::zero(); n * n];
            for i in 0..n {
                for j in i..n {
                    out[i * n + j] = sq.get(i, j);
                }
            }
            out
        };
        CovChunk {
            count,
            mean: mean.s().to_vec(),
            m2: flat(&m2),
            pm2: if T::COMPLEX { flat(&pm2) } else { Vec::new() },
            first,
            varies,
            bad: None,
        }
    }
}

/// Centred products of one chunk for many channels: `D D^H` as a matrix product (the per-sample
/// triangle loop does not pay off beyond [`MAX_FIXED`] channels).
fn cov_chunk_matmul<T: Scalar, L: Loader<T>>(
    n: usize,
    data: L,
    t0: usize,
    t1: usize,
    mean: &[T],
) -> CovChunk<T> {
    use faer::linalg::matmul::matmul;
    use faer::{Accum, Mat, Par};
    // SAFETY: i < n, t0 + t < t1 <= len.
    let d = Mat::<T>::from_fn(n, t1 - t0, |i, t| unsafe { data.load(i, t0 + t) } - mean[i]);
    let mut m2 = Mat::<T>::zeros(n, n);
    matmul(
        m2.as_mut(),
        Accum::Replace,
        d.as_ref(),
        d.adjoint(),
        T::one(),
        Par::Seq,
    );
    let flat = |m: &Mat<T>| {
        let mut out = vec![T::zero(); n * n];
        for i in 0..n {
            for j in i..n {
                out[i * n + j] = m[(i, j)];
            }
        }
        out
    };
    let pm2 = if T::COMPLEX {
        let mut p = Mat::<T>::zeros(n, n);
        matmul(
            p.as_mut(),
            Accum::Replace,
            d.as_ref(),
            d.transpose(),
            T::one(),
            Par::Seq,
        );
        flat(&p)
    } else {
        Vec::new()
    };
    CovChunk {
        count: t1 - t0,
        mean: mean.to_vec(),
        m2: flat(&m2),
        pm2,
        first: Vec::new(),
        varies: Vec::new(),
        bad: None,
    }
}

// ---------------------------------------------------------------------------------------------
// The two passes of one RobustICA iteration.
//
// Within a chunk, samples are dealt round-robin to LANES independent accumulators (combined in
// lane order at the end): this breaks the add-latency chains and lets the compiler vectorise
// across samples, while the summation order stays fixed.

/// Pass 1: `y = v^H xc`; sums of `|y|⁴` and of `|y|² y* xc` (the other moments of step 1–3 are
/// second order and come from the covariance).
pub struct Pass1Kernel<'a, T> {
    pub mean: &'a [T],
    /// `conj(v)`, so that `y = Σ_i vc_i xc_i`.
    pub vc: &'a [T],
}

pub struct Pass1Chunk<T> {
    pub sum_ya4: f64,
    pub sum_ya2_ycx: Vec<T>,
}

impl<T: Scalar> ChunkKernel<T> for Pass1Kernel<'_, T> {
    type Out = Pass1Chunk<T>;

    #[inline(always)]
    fn chunk<B: Buf<T>, L: Loader<T>>(&self, n: usize, data: L, t0: usize, t1: usize) -> Self::Out {
        if n >= BLOCKED_FROM {
            return self.blocked(n, data, t0, t1);
        }
        let mean = B::from_slice(self.mean);
        let vc = B::from_slice(self.vc);
        let mut acc: [B; LANES] = std::array::from_fn(|_| B::zeroed(n));
        let mut ya4 = [0.0; LANES];
        let mut xc = B::zeroed(n);
        let sample = |t: usize, xc: &mut B, acc: &mut B, ya4: &mut f64| {
            let mut y = T::zero();
            {
                let xm = xc.m();
                for i in 0..n {
                    // SAFETY: i < n, t < len.
                    xm[i] = unsafe { data.load(i, t) } - mean.s()[i];
                    y += vc.s()[i] * xm[i];
                }
            }
            let ya2 = y.abs2();
            *ya4 += ya2 * ya2;
            let coef = y.conj().scale(ya2);
            let a = acc.m();
            for i in 0..n {
                a[i] += coef * xc.s()[i];
            }
        };
        let full = t0 + (t1 - t0) / LANES * LANES;
        for t in (t0..full).step_by(LANES) {
            for lane in 0..LANES {
                sample(t + lane, &mut xc, &mut acc[lane], &mut ya4[lane]);
            }
        }
        for t in full..t1 {
            sample(t, &mut xc, &mut acc[0], &mut ya4[0]);
        }
        let mut sum_ya4 = 0.0;
        let mut total = vec![T::zero(); n];
        for lane in 0..LANES {
            sum_ya4 += ya4[lane];
            for (s, &a) in total.iter_mut().zip(acc[lane].s()) {
                *s += a;
            }
        }
        Pass1Chunk {
            sum_ya4,
            sum_ya2_ycx: total,
        }
    }
}

impl<T: Scalar> Pass1Kernel<'_, T> {
    /// Many channels: the projections of a block of samples are row operations over the block
    /// (vectorised across samples) instead of per-sample loops over the channels.
    #[inline(always)]
    fn blocked<L: Loader<T>>(&self, n: usize, data: L, t0: usize, t1: usize) -> Pass1Chunk<T> {
        let mut xb = vec![T::zero(); n * BLOCK];
        let mut y = vec![T::zero(); BLOCK];
        let mut coef = vec![T::zero(); BLOCK];
        let mut ya4 = vec![0.0; BLOCK];
        let mut sum_ya4 = 0.0;
        let mut total = vec![T::zero(); n];
        let mut t = t0;
        while t < t1 {
            let len = (t1 - t).min(BLOCK);
            load_block(data, self.mean, t, len, &mut xb);
            project_block(self.vc, &xb, &mut y);
            for b in 0..BLOCK {
                let ya2 = y[b].abs2();
                ya4[b] = ya2 * ya2;
                coef[b] = y[b].conj().scale(ya2);
            }
            sum_ya4 += block_sum(&ya4);
            for (i, row) in xb.chunks_exact(BLOCK).enumerate() {
                total[i] += block_dot(&coef, row);
            }
            t += len;
        }
        Pass1Chunk {
            sum_ya4,
            sum_ya2_ycx: total,
        }
    }
}

/// Pass 2: `y = v^H xc`, `γ = u^H xc`, `r = Re(y γ*)`; sums of the fourth-order terms of the
/// step polynomial: `|γ|⁴`, `|γ|² r`, `r²`, `|y|² |γ|²`.
pub struct Pass2Kernel<'a, T> {
    pub mean: &'a [T],
    pub vc: &'a [T],
    pub uc: &'a [T],
}

#[derive(Clone, Copy, Debug, Default)]
pub struct Pass2Sums {
    pub ga4: f64,
    pub ga2_r: f64,
    pub r2: f64,
    pub ya2_ga2: f64,
}

impl<T: Scalar> ChunkKernel<T> for Pass2Kernel<'_, T> {
    type Out = Pass2Sums;

    #[inline(always)]
    fn chunk<B: Buf<T>, L: Loader<T>>(&self, n: usize, data: L, t0: usize, t1: usize) -> Self::Out {
        if n >= BLOCKED_FROM {
            return self.blocked(n, data, t0, t1);
        }
        let mean = B::from_slice(self.mean);
        let vc = B::from_slice(self.vc);
        let uc = B::from_slice(self.uc);
        let mut lanes = [Pass2Sums::default(); LANES];
        let sample = |t: usize, s: &mut Pass2Sums| {
            let mut y = T::zero();
            let mut g = T::zero();
            for i in 0..n {
                // SAFETY: i < n, t < len.
                let xc = unsafe { data.load(i, t) } - mean.s()[i];
                y += vc.s()[i] * xc;
                g += uc.s()[i] * xc;
            }
            let ya2 = y.abs2();
            let ga2 = g.abs2();
            let r = y.re() * g.re() + y.im() * g.im();
            s.ga4 += ga2 * ga2;
            s.ga2_r += ga2 * r;
            s.r2 += r * r;
            s.ya2_ga2 += ya2 * ga2;
        };
        let full = t0 + (t1 - t0) / LANES * LANES;
        for t in (t0..full).step_by(LANES) {
            for lane in 0..LANES {
                sample(t + lane, &mut lanes[lane]);
            }
        }
        for t in full..t1 {
            sample(t, &mut lanes[0]);
        }
        let mut s = Pass2Sums::default();
        for lane in &lanes {
            s.ga4 += lane.ga4;
            s.ga2_r += lane.ga2_r;
            s.r2 += lane.r2;
            s.ya2_ga2 += lane.ya2_ga2;
        }
        s
    }
}

impl<T: Scalar> Pass2Kernel<'_, T> {
    /// Many channels: block-wise projections, as in [`Pass1Kernel`].
    #[inline(always)]
    fn blocked<L: Loader<T>>(&self, n: usize, data: L, t0: usize, t1: usize) -> Pass2Sums {
        let mut xb = vec![T::zero(); n * BLOCK];
        let mut y = vec![T::zero(); BLOCK];
        let mut g = vec![T::zero(); BLOCK];
        let mut terms = vec![0.0; 4 * BLOCK];
        let mut s = Pass2Sums::default();
        let mut t = t0;
        while t < t1 {
            let len = (t1 - t).min(BLOCK);
            load_block(data, self.mean, t, len, &mut xb);
            project_block(self.vc, &xb, &mut y);
            project_block(self.uc, &xb, &mut g);
            let (ga4, rest) = terms.split_at_mut(BLOCK);
            let (ga2_r, rest) = rest.split_at_mut(BLOCK);
            let (r2, ya2_ga2) = rest.split_at_mut(BLOCK);
            for b in 0..BLOCK {
                let ya2 = y[b].abs2();
                let ga2 = g[b].abs2();
                let r = y[b].re() * g[b].re() + y[b].im() * g[b].im();
                ga4[b] = ga2 * ga2;
                ga2_r[b] = ga2 * r;
                r2[b] = r * r;
                ya2_ga2[b] = ya2 * ga2;
            }
            s.ga4 += block_sum(ga4);
            s.ga2_r += block_sum(ga2_r);
            s.r2 += block_sum(r2);
            s.ya2_ga2 += block_sum(ya2_ga2);
            t += len;
        }
        s
    }
}

// ---------------------------------------------------------------------------------------------
// Output of the sources.

/// Writes `s_r(t) = Σ_i vc[r][i] xc_i(t)` into a row-major `k × len` buffer.
pub struct SourcesKernel<'a, T> {
    pub mean: &'a [T],
    /// `k × n` row-major, conjugated extracting vectors in x-space.
    pub vc: &'a [T],
    pub k: usize,
    pub len: usize,
    pub out: OutPtr<T>,
}

/// Writes the `k × len` sources with [`SourcesKernel`] (any scalar type and channel count).
pub fn write_sources_blocked<T: Scalar>(
    x: &Samples<'_, T>,
    mean: &[T],
    vc: &[T],
    k: usize,
    out: &mut [T],
) {
    let kernel = SourcesKernel {
        mean,
        vc,
        k,
        len: x.len(),
        out: OutPtr(out.as_mut_ptr()),
    };
    map_chunks(x, &kernel);
}

/// Output pointer shared by chunks that write disjoint column ranges.
#[derive(Clone, Copy)]
pub struct OutPtr<T>(pub *mut T);
// SAFETY: each chunk writes only its own columns `t0..t1` of the output.
unsafe impl<T: Send> Send for OutPtr<T> {}
unsafe impl<T: Send> Sync for OutPtr<T> {}

impl<T: Scalar> ChunkKernel<T> for SourcesKernel<'_, T> {
    type Out = ();

    /// Block-wise: each output row of a block is a sum of scaled channel rows, written
    /// contiguously (the sum runs over channels in order, as a per-sample dot product would).
    #[inline(always)]
    fn chunk<B: Buf<T>, L: Loader<T>>(&self, n: usize, data: L, t0: usize, t1: usize) {
        let mut xb = vec![T::zero(); n * BLOCK];
        let mut t = t0;
        while t < t1 {
            let len = (t1 - t).min(BLOCK);
            load_block(data, self.mean, t, len, &mut xb);
            for r in 0..self.k {
                let coef = &self.vc[r * n..(r + 1) * n];
                // SAFETY: r < k, t + len <= len of the output: inside the k × len buffer;
                // columns t0..t1 belong to this chunk only.
                let out = unsafe {
                    std::slice::from_raw_parts_mut(self.out.0.add(r * self.len + t), len)
                };
                let first = &xb[..len];
                for b in 0..len {
                    out[b] = coef[0] * first[b];
                }
                for (i, row) in xb.chunks_exact(BLOCK).enumerate().skip(1) {
                    let c = coef[i];
                    for b in 0..len {
                        out[b] += c * row[b];
                    }
                }
            }
            t += len;
        }
    }
}
