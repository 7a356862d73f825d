//! Block-wise helpers of the many-channel kernels: a block of every channel is loaded (centred)
//! into a small scratch, and reductions over it run in a fixed lane order.
// Block loops index several arrays with the same index.
#![allow(clippy::needless_range_loop)]

use crate::data::Loader;
use crate::scalar::Scalar;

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
pub fn project_block<T: Scalar>(vc: &[T], xb: &[T], y: &mut [T]) {
    y.fill(T::zero());
    for (i, row) in xb.chunks_exact(BLOCK).enumerate() {
        let c = vc[i];
        for b in 0..BLOCK {
            y[b] += c * row[b];
        }
    }
}
