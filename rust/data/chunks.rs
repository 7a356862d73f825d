//! Chunked, deterministic reductions over the samples: every pass splits the samples into fixed
//! chunks of [`CHUNK`] columns, reduces each chunk serially (with the kernel compiled for the
//! detected instruction set), and hands the chunk results over in chunk order (in parallel for
//! long records, see [`crate::data::parallel`]), so results do not depend on the number of
//! threads.
use crate::data::buffers::{Buf, MAX_STACK_CHANNELS};
use crate::data::parallel;
use crate::data::samples::{Loader, Samples, Strided, UnitColStride};
use crate::scalar::Scalar;
use crate::simd::{self, Lanes, SimdKernel};
use std::marker::PhantomData;

/// Samples per chunk of every reduction.
pub const CHUNK: usize = 4096;
/// Parallel from this many chunks on (below it the thread hand-off costs more than it saves).
const PAR_MIN_CHUNKS: usize = 8;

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
    const _: () = assert!(
        MAX_STACK_CHANNELS == 8,
        "instantiate fixed!(..) up to MAX_STACK_CHANNELS"
    );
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
    let isa = simd::isa();
    let one = |c: usize| {
        let t0 = c * CHUNK;
        let t1 = (t0 + CHUNK).min(len);
        simd::dispatch(
            isa,
            OneChunk::<T, K, B, L> {
                kernel,
                n,
                data,
                t0,
                t1,
                _buf: PhantomData,
            },
        )
    };
    let helpers = if n_chunks >= PAR_MIN_CHUNKS {
        parallel::helpers()
    } else {
        0
    };
    parallel::fold_indexed(n_chunks, helpers, one, fold)
}

/// One chunk of a kernel, compiled for the detected instruction set (the kernels are
/// `#[inline(always)]`, so their loops are vectorised for the wider registers; they use no
/// explicit lanes, and their results do not depend on the instruction set).
struct OneChunk<'k, T, K, B, L> {
    kernel: &'k K,
    n: usize,
    data: L,
    t0: usize,
    t1: usize,
    _buf: PhantomData<(T, B)>,
}

impl<T: Scalar, K: ChunkKernel<T>, B: Buf<T>, L: Loader<T>> SimdKernel
    for OneChunk<'_, T, K, B, L>
{
    type Output = K::Out;
    #[inline(always)]
    unsafe fn run<V: Lanes>(self) -> K::Out {
        self.kernel
            .chunk::<B, L>(self.n, self.data, self.t0, self.t1)
    }
}
