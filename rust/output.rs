//! Writing the separated sources `s_r(t) = Σ_i vc[r][i] (x_i(t) − mean_i)` of real data with up
//! to 8 channels: one pass over the samples, eight-lane vectors and stores that bypass the caches.
//!
//! The output is as large as the input and is not read again by the core, so ordinary stores
//! would first fetch every destination line from memory and evict the input from the cache on
//! the way; non-temporal stores write it once. Each value is the fused dot product in channel
//! order (`((0 + c_0 x_0) + c_1 x_1) + …`, every step one fused multiply-add), whether it falls
//! in a vector or in the unaligned head or tail of a row: results do not depend on the alignment
//! of the buffers, the strides of the input or the number of threads.
// Kernels index several per-channel arrays with the same index.
#![allow(clippy::needless_range_loop)]

use crate::lanes::{isa, Isa, Lanes, Portable, LANES};
#[cfg(target_arch = "x86_64")]
use crate::lanes::{Avx2, Avx512};
use crate::passes::{chunk_rows, map_chunks, Buf, ChunkKernel, Loader, OutPtr, Samples};

/// Largest channel count of the kernel (its per-sample values live in registers).
pub const MAX_CHANNELS: usize = 8;

/// Writes the `k × len` sources of `x` (`n ≤ MAX_CHANNELS` channels) into `out` (row-major).
///
/// # Panics
/// If `n > MAX_CHANNELS`, `vc` is not `k × n` or `out` is not `k × len`.
pub fn write_sources(x: &Samples<'_, f64>, mean: &[f64], vc: &[f64], k: usize, out: &mut [f64]) {
    let (n, len) = (x.channels(), x.len());
    assert!(n <= MAX_CHANNELS && mean.len() == n && vc.len() == k * n && out.len() == k * len);
    let kernel = OutputKernel {
        mean,
        vc,
        k,
        len,
        out: OutPtr(out.as_mut_ptr()),
        isa: isa(),
    };
    map_chunks(x, &kernel);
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
    type Out = ();

    fn chunk<B: Buf<f64>, L: Loader<f64>>(&self, n: usize, data: L, t0: usize, t1: usize) {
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
        dispatch(self.isa, job);
        drop(copy);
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

fn dispatch(isa: Isa, job: Job<'_>) {
    macro_rules! by_channels {
        ($v:ty, $job:ident) => {
            match $job.src.len() {
                1 => rows::<$v, 1>($job),
                2 => rows::<$v, 2>($job),
                3 => rows::<$v, 3>($job),
                4 => rows::<$v, 4>($job),
                5 => rows::<$v, 5>($job),
                6 => rows::<$v, 6>($job),
                7 => rows::<$v, 7>($job),
                _ => rows::<$v, 8>($job),
            }
        };
    }
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f")]
        unsafe fn avx512(job: Job<'_>) {
            // SAFETY: AVX-512F is enabled here.
            unsafe { by_channels!(Avx512, job) }
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn avx2(job: Job<'_>) {
            // SAFETY: AVX2 and FMA are enabled here.
            unsafe { by_channels!(Avx2, job) }
        }
        match isa {
            // SAFETY: `isa` was detected on this CPU.
            Isa::Avx512 => return unsafe { avx512(job) },
            Isa::Avx2Fma => return unsafe { avx2(job) },
            Isa::Portable => {}
        }
    }
    let _ = isa;
    // SAFETY: the portable lanes need no instruction set.
    unsafe { by_channels!(Portable, job) }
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

/// Every output row of one chunk.
///
/// # Safety
/// The instruction set of `V` is available; `job` describes valid memory (`N` source rows of
/// `count` values; `k` output rows of `count` values `stride` apart, owned by this chunk).
#[inline(always)]
unsafe fn rows<V: Lanes, const N: usize>(job: Job<'_>) {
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
    // SAFETY (whole body): the caller's promises; offsets stay below `count`.
    unsafe {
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
            // Elements before the first 64-byte boundary of the row, then whole vectors.
            let head = ((64 - row as usize % 64) % 64 / 8).min(count);
            for b in 0..head {
                *row.add(b) = one::<V, N>(&x, &m, c, b);
            }
            let mut b = head;
            while b + LANES <= count {
                let mut acc = V::splat(0.0);
                for i in 0..N {
                    acc = cv[i].mul_add(V::load(x[i].add(b)).sub(mv[i]), acc);
                }
                acc.stream(row.add(b));
                b += LANES;
            }
            for b in b..count {
                *row.add(b) = one::<V, N>(&x, &m, c, b);
            }
        }
        V::fence();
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
        for n in 1..=MAX_CHANNELS {
            for len in [1, 7, 8, 9, 100, 3 * crate::passes::CHUNK + 13] {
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
                    write_sources(&view, &mean, &vc, k, out);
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
                write_sources(&strided, &mean, &vc, k, &mut out);
                assert_eq!(reference.as_ref(), Some(&out));
            }
        }
    }
}
