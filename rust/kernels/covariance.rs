//! The mean/covariance pass (with the finite check folded in): per chunk, the count, the chunk
//! mean and the sums of centred products about it (merged by `stats::moments`).
// Channel loops index several per-channel arrays at once with a compile-time `n`.
#![allow(clippy::needless_range_loop)]

use crate::data::{first_non_finite, Buf, ChunkKernel, Loader, SquareBuf, MAX_STACK_CHANNELS};
use crate::scalar::Scalar;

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
        if n > MAX_STACK_CHANNELS {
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
/// triangle loop does not pay off beyond [`MAX_STACK_CHANNELS`] channels).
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
