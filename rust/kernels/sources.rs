//! Writing the separated sources `s_r(t) = Σ_i vc[r][i] (x_i(t) − mean_i)` in one pass over the
//! samples: for real data with up to [`STREAMED_MAX_CHANNELS`] channels with eight-lane vectors
//! and stores that bypass the caches, otherwise block-wise ([`write_sources_blocked`]).
//!
//! The output is as large as the input and is not read again by the core, so ordinary stores
//! would first fetch every destination line from memory and evict the input from the cache on
//! the way; non-temporal stores write it once. Each value is the fused dot product in channel
//! order (`((0 + c_0 x_0) + c_1 x_1) + …`, every step one fused multiply-add), whether it falls
//! in a vector or in the unaligned head or tail of a row: results do not depend on the alignment
//! of the buffers, the strides of the input or the number of threads.
// Kernels index several per-channel arrays with the same index.
#![allow(clippy::needless_range_loop)]

use crate::data::{chunk_rows, map_chunks, Buf, ChunkKernel, Loader, Samples};
use crate::kernels::blocks::{load_block, BLOCK};
use crate::scalar::{Scalar, C64};
use crate::simd::{self, Isa, Lanes, SimdKernel, LANES};

/// Largest channel count of the streaming kernel (its per-sample values live in registers).
pub const STREAMED_MAX_CHANNELS: usize = 8;

/// The scalar types whose sources can be written, each with its fastest writer.
pub trait SourceWriter: Scalar {
    /// Writes the `k × len` sources `s_r = Σ_i vc[r][i] (x_i − mean_i)` into `out` (row-major)
    /// in one pass; returns how many of them are not finite (an input that changed after its
    /// first pass, e.g. written by another thread while the GIL was released).
    fn write_sources(
        x: &Samples<'_, Self>,
        mean: &[Self],
        vc: &[Self],
        k: usize,
        out: &mut [Self],
    ) -> usize;
}

impl SourceWriter for f64 {
    fn write_sources(
        x: &Samples<'_, f64>,
        mean: &[f64],
        vc: &[f64],
        k: usize,
        out: &mut [f64],
    ) -> usize {
        if x.channels() <= STREAMED_MAX_CHANNELS {
            write_sources_streamed(x, mean, vc, k, out)
        } else {
            write_sources_blocked(x, mean, vc, k, out)
        }
    }
}

impl SourceWriter for C64 {
    fn write_sources(
        x: &Samples<'_, C64>,
        mean: &[C64],
        vc: &[C64],
        k: usize,
        out: &mut [C64],
    ) -> usize {
        write_sources_blocked(x, mean, vc, k, out)
    }
}

/// Writes the `k × len` sources of real `x` (`n ≤ STREAMED_MAX_CHANNELS` channels) into `out`
/// (row-major) with non-temporal stores; returns the number of non-finite values written.
///
/// # Panics
/// If `n > STREAMED_MAX_CHANNELS`, `vc` is not `k × n` or `out` is not `k × len`.
pub fn write_sources_streamed(
    x: &Samples<'_, f64>,
    mean: &[f64],
    vc: &[f64],
    k: usize,
    out: &mut [f64],
) -> usize {
    let (n, len) = (x.channels(), x.len());
    assert!(
        n <= STREAMED_MAX_CHANNELS && mean.len() == n && vc.len() == k * n && out.len() == k * len
    );
    let kernel = OutputKernel {
        mean,
        vc,
        k,
        len,
        out: OutPtr(out.as_mut_ptr()),
        isa: simd::isa(),
    };
    map_chunks(x, &kernel).into_iter().sum()
}

struct OutputKernel<'a> {
    mean: &'a [f64],
    vc: &'a [f64],
    k: usize,
    len: usize,
    out: OutPtr<f64>,
    isa: Isa,
}

impl ChunkKernel<f64> for OutputKernel<'_> {
    type Out = usize;

    fn chunk<B: Buf<f64>, L: Loader<f64>>(&self, n: usize, data: L, t0: usize, t1: usize) -> usize {
        let count = t1 - t0;
        let mut copy = Vec::new();
        let src = chunk_rows(data, n, t0, t1, &mut copy);
        let job = Job {
            src: &src,
            count,
            mean: self.mean,
            vc: self.vc,
            k: self.k,
            // SAFETY: column t0 of row 0 lies inside the k × len output.
            out: unsafe { self.out.0.add(t0) },
            stride: self.len,
        };
        let non_finite = simd::dispatch(self.isa, job);
        drop(copy);
        non_finite
    }
}

/// One chunk: `count` samples from each `src[i]`, written to `out + r · stride + b`.
struct Job<'a> {
    src: &'a [*const f64],
    count: usize,
    mean: &'a [f64],
    vc: &'a [f64],
    k: usize,
    out: *mut f64,
    stride: usize,
}

/// Every output row of one chunk, for each channel count.
impl SimdKernel for Job<'_> {
    type Output = usize;
    #[inline(always)]
    unsafe fn run<V: Lanes>(self) -> usize {
        const _: () = assert!(
            STREAMED_MAX_CHANNELS == 8,
            "instantiate rows::<_, N> up to 8"
        );
        // SAFETY: forwarded from the caller (the instruction set of `V` is available).
        unsafe {
            match self.src.len() {
                1 => rows::<V, 1>(self),
                2 => rows::<V, 2>(self),
                3 => rows::<V, 3>(self),
                4 => rows::<V, 4>(self),
                5 => rows::<V, 5>(self),
                6 => rows::<V, 6>(self),
                7 => rows::<V, 7>(self),
                _ => rows::<V, 8>(self),
            }
        }
    }
}

/// One output value, rounded as the vector path rounds it (a function, not a closure, so that
/// it is compiled for the caller's instruction set).
///
/// # Safety
/// As [`rows`]; `b < count`.
#[inline(always)]
unsafe fn one<V: Lanes, const N: usize>(
    x: &[*const f64; N],
    m: &[f64; N],
    c: &[f64],
    b: usize,
) -> f64 {
    let mut acc = 0.0;
    for i in 0..N {
        // SAFETY: the caller's promises.
        acc = unsafe { V::mul_add_one(c[i], *x[i].add(b) - m[i], acc) };
    }
    acc
}

/// Every output row of one chunk; returns the number of non-finite values written.
///
/// # Safety
/// The instruction set of `V` is available; `job` describes valid memory (`N` source rows of
/// `count` values; `k` output rows of `count` values `stride` apart, owned by this chunk).
#[inline(always)]
unsafe fn rows<V: Lanes, const N: usize>(job: Job<'_>) -> usize {
    let Job {
        src,
        count,
        mean,
        vc,
        k,
        out,
        stride,
    } = job;
    let mut x = [std::ptr::null::<f64>(); N];
    x.copy_from_slice(&src[..N]);
    let mut m = [0.0; N];
    m.copy_from_slice(&mean[..N]);
    let mut non_finite = 0;
    // SAFETY (whole body): the caller's promises; offsets stay below `count`.
    unsafe {
        let zero = V::splat(0.0);
        let mut mv = [V::splat(0.0); N];
        for i in 0..N {
            mv[i] = V::splat(m[i]);
        }
        for r in 0..k {
            let c = &vc[r * N..(r + 1) * N];
            let mut cv = [V::splat(0.0); N];
            for i in 0..N {
                cv[i] = V::splat(c[i]);
            }
            let row = out.add(r * stride);
            // `value * 0` is 0 for a finite value and NaN otherwise: one fused multiply-add per
            // vector tells whether the row holds a non-finite value; counting is left to then.
            let mut poison = 0.0;
            // Elements before the first 64-byte boundary of the row, then whole vectors.
            let head = ((64 - row as usize % 64) % 64 / 8).min(count);
            for b in 0..head {
                let v = one::<V, N>(&x, &m, c, b);
                poison += v * 0.0;
                *row.add(b) = v;
            }
            let mut b = head;
            let mut poison_v = zero;
            while b + LANES <= count {
                let mut acc = V::splat(0.0);
                for i in 0..N {
                    acc = cv[i].mul_add(V::load(x[i].add(b)).sub(mv[i]), acc);
                }
                poison_v = acc.mul_add(zero, poison_v);
                acc.stream(row.add(b));
                b += LANES;
            }
            for b in b..count {
                let v = one::<V, N>(&x, &m, c, b);
                poison += v * 0.0;
                *row.add(b) = v;
            }
            if poison.is_nan() || poison_v.to_array().iter().any(|p| p.is_nan()) {
                V::fence();
                non_finite += std::slice::from_raw_parts(row, count)
                    .iter()
                    .filter(|v| !v.is_finite())
                    .count();
            }
        }
        V::fence();
    }
    non_finite
}

// ---------------------------------------------------------------------------------------------
// Any scalar type and channel count, block-wise.

/// Writes `s_r(t) = Σ_i vc[r][i] xc_i(t)` into a row-major `k × len` buffer.
pub struct SourcesKernel<'a, T> {
    pub mean: &'a [T],
    /// `k × n` row-major, conjugated extracting vectors in x-space.
    pub vc: &'a [T],
    pub k: usize,
    pub len: usize,
    pub out: OutPtr<T>,
}

/// Writes the `k × len` sources with [`SourcesKernel`] (any scalar type and channel count);
/// returns the number of non-finite values written.
pub fn write_sources_blocked<T: Scalar>(
    x: &Samples<'_, T>,
    mean: &[T],
    vc: &[T],
    k: usize,
    out: &mut [T],
) -> usize {
    let kernel = SourcesKernel {
        mean,
        vc,
        k,
        len: x.len(),
        out: OutPtr(out.as_mut_ptr()),
    };
    map_chunks(x, &kernel).into_iter().sum()
}

/// Output pointer shared by chunks that write disjoint column ranges.
#[derive(Clone, Copy)]
pub struct OutPtr<T>(pub *mut T);
// SAFETY: each chunk writes only its own columns `t0..t1` of the output.
unsafe impl<T: Send> Send for OutPtr<T> {}
unsafe impl<T: Send> Sync for OutPtr<T> {}

impl<T: Scalar> ChunkKernel<T> for SourcesKernel<'_, T> {
    type Out = usize;

    /// Block-wise: each output row of a block is a sum of scaled channel rows, written
    /// contiguously (the sum runs over channels in order, as a per-sample dot product would).
    #[inline(always)]
    fn chunk<B: Buf<T>, L: Loader<T>>(&self, n: usize, data: L, t0: usize, t1: usize) -> usize {
        let mut xb = vec![T::zero(); n * BLOCK];
        let mut non_finite = 0;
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
                // the block is still in the cache
                non_finite += out.iter().filter(|v| !v.finite()).count();
            }
            t += len;
        }
        non_finite
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::MatRef;

    fn data(n: usize, len: usize) -> Vec<f64> {
        (0..n * len)
            .map(|k| ((k as f64) * 0.618_033_988_7).fract() * 2.0 - 1.0 + (k % 7) as f64)
            .collect()
    }

    #[test]
    fn sources_match_direct_sums_for_any_alignment_and_layout() {
        for n in 1..=STREAMED_MAX_CHANNELS {
            for len in [1, 7, 8, 9, 100, 3 * crate::data::CHUNK + 13] {
                let k = n.div_ceil(2);
                let x = data(n, len);
                let mean: Vec<f64> = (0..n).map(|i| 0.1 * i as f64).collect();
                let vc: Vec<f64> = (0..k * n).map(|j| 1.0 / (1.0 + j as f64)).collect();
                let view = Samples::new(MatRef::from_row_major_slice(&x, n, len));
                let mut reference: Option<Vec<f64>> = None;
                // Output buffers at every offset modulo 64 bytes.
                for shift in 0..8 {
                    let mut buffer = vec![f64::NAN; k * len + 8];
                    let out = &mut buffer[shift..shift + k * len];
                    write_sources_streamed(&view, &mean, &vc, k, out);
                    for r in 0..k {
                        for t in 0..len {
                            let direct: f64 = (0..n)
                                .map(|i| vc[r * n + i] * (x[i * len + t] - mean[i]))
                                .sum();
                            let got = out[r * len + t];
                            assert!((got - direct).abs() <= 1e-12 * (1.0 + direct.abs()));
                        }
                    }
                    match &reference {
                        None => reference = Some(out.to_vec()),
                        Some(first) => assert_eq!(first, &out.to_vec(), "n {n} len {len}"),
                    }
                }
                // Column-major storage (a copy per chunk): the same values, bit for bit.
                let cm: Vec<f64> = (0..n * len).map(|j| x[(j % n) * len + j / n]).collect();
                let strided = Samples::new(MatRef::from_column_major_slice(&cm, n, len));
                let mut out = vec![0.0; k * len];
                write_sources_streamed(&strided, &mean, &vc, k, &mut out);
                assert_eq!(reference.as_ref(), Some(&out));
            }
        }
    }

    #[test]
    fn non_finite_sources_are_counted_by_both_writers() {
        for n in [3, STREAMED_MAX_CHANNELS + 1] {
            for len in [5, 100, 3 * crate::data::CHUNK + 13] {
                let k = 2;
                let mut x = data(n, len);
                let mean = vec![0.0; n];
                let vc = vec![1.0; k * n];
                let mut out = vec![0.0; k * len];
                let clean = Samples::new(MatRef::from_row_major_slice(&x, n, len));
                assert_eq!(
                    write_sources_streamed_or_blocked(&clean, &mean, &vc, k, &mut out),
                    0
                );
                // A NaN in channel 0 and an infinity in channel 1, at the start, in the middle
                // (inside a vector) and at the end: every source row gets each of them.
                let bad = [0, len / 2, len - 1];
                for (j, &t) in bad.iter().enumerate() {
                    x[t] = f64::NAN;
                    x[len + (t + 1) % len] = if j % 2 == 0 {
                        f64::INFINITY
                    } else {
                        -f64::INFINITY
                    };
                }
                let marked = (0..len)
                    .filter(|&t| !(x[t] + x[len + t]).is_finite() || x[t].is_nan())
                    .count();
                let view = Samples::new(MatRef::from_row_major_slice(&x, n, len));
                let got = write_sources_streamed_or_blocked(&view, &mean, &vc, k, &mut out);
                assert_eq!(got, k * marked, "n {n} len {len}");
                assert_eq!(got, out.iter().filter(|v| !v.is_finite()).count());
                let blocked = write_sources_blocked(&view, &mean, &vc, k, &mut out);
                assert_eq!(blocked, got);
            }
        }
    }

    fn write_sources_streamed_or_blocked(
        x: &Samples<'_, f64>,
        mean: &[f64],
        vc: &[f64],
        k: usize,
        out: &mut [f64],
    ) -> usize {
        <f64 as SourceWriter>::write_sources(x, mean, vc, k, out)
    }
}
