//! The two passes of one data-pass RobustICA iteration: projections of the centred samples on
//! the extracting vector (and the search direction) and the fourth-order sums along the line.
// Channel loops index several per-channel arrays at once with a compile-time `n`.
#![allow(clippy::needless_range_loop)]

use crate::data::{Buf, ChunkKernel, Loader};
use crate::kernels::blocks::{block_dot, block_sum, load_block, project_block, BLOCK};
use crate::scalar::Scalar;

/// From this many channels on, the iteration passes run block-wise (row operations over a block
/// of samples) rather than per sample with unrolled channel loops (measured faster).
const BLOCKED_FROM: usize = 4;
/// Independent accumulators per chunk (see the pass kernels).
const ACCUMULATORS: usize = 4;

// Within a chunk, samples are dealt round-robin to ACCUMULATORS independent accumulators (combined in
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
        let mut acc: [B; ACCUMULATORS] = std::array::from_fn(|_| B::zeroed(n));
        let mut ya4 = [0.0; ACCUMULATORS];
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
        let full = t0 + (t1 - t0) / ACCUMULATORS * ACCUMULATORS;
        for t in (t0..full).step_by(ACCUMULATORS) {
            for lane in 0..ACCUMULATORS {
                sample(t + lane, &mut xc, &mut acc[lane], &mut ya4[lane]);
            }
        }
        for t in full..t1 {
            sample(t, &mut xc, &mut acc[0], &mut ya4[0]);
        }
        let mut sum_ya4 = 0.0;
        let mut total = vec![T::zero(); n];
        for lane in 0..ACCUMULATORS {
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
        let mut lanes = [Pass2Sums::default(); ACCUMULATORS];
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
        let full = t0 + (t1 - t0) / ACCUMULATORS * ACCUMULATORS;
        for t in (t0..full).step_by(ACCUMULATORS) {
            for lane in 0..ACCUMULATORS {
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
