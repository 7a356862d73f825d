//! The pilot basis of the moment tensor (mean and whitening of the first chunk) and the
//! constant channels it reveals.
// Channel loops index several per-channel arrays with the same index.
#![allow(clippy::needless_range_loop)]

use crate::data::{Samples, CHUNK};
use crate::linalg::eigen::hermitian_eigen_desc;
use crate::linalg::Dense;

/// Pilot eigenvalues below this fraction of the largest are raised to it, so that `P` and
/// `Q = P^{-1}` stay finite for a rank-deficient first chunk (they remain exact inverses).
const PILOT_FLOOR: f64 = 1e-12;

/// The pilot basis from the first chunk: mean `m0`, whitening `P` and its inverse `Q`.
pub struct Pilot {
    pub mean: Vec<f64>,
    pub whitening: Dense<f64>,
    pub inverse: Dense<f64>,
    /// Channels with a single value over the pilot chunk: the only ones that can be constant.
    pub steady: Vec<bool>,
}

/// Pilot estimate from the first `min(CHUNK, T)` samples. Falls back to the identity basis when
/// that chunk is not usable (non-finite or constant); the basis only has to be well-conditioned
/// for typical data, the result is exact for any invertible `P`.
pub fn pilot(x: &Samples<'_, f64>) -> Pilot {
    let n = x.channels();
    let len = x.len().min(CHUNK);
    let steady: Vec<bool> = (0..n)
        .map(|i| len > 0 && (1..len).all(|t| x.get(i, t) == x.get(i, 0)))
        .collect();
    let identity = |mean: Vec<f64>| Pilot {
        mean,
        whitening: Dense::identity(n),
        inverse: Dense::identity(n),
        steady: steady.clone(),
    };
    if len == 0 {
        return identity(vec![0.0; n]);
    }
    let mut mean = vec![0.0; n];
    for (i, m) in mean.iter_mut().enumerate() {
        *m = (0..len).map(|t| x.get(i, t)).sum::<f64>() / len as f64;
    }
    if !mean.iter().all(|m| m.is_finite()) {
        return identity(vec![0.0; n]);
    }
    let mut cov = Dense::<f64>::zeros(n, n);
    let mut d = vec![0.0; n];
    for t in 0..len {
        for i in 0..n {
            d[i] = x.get(i, t) - mean[i];
        }
        for i in 0..n {
            for j in i..n {
                cov[(i, j)] += d[i] * d[j];
            }
        }
    }
    for i in 0..n {
        for j in i..n {
            let c = cov[(i, j)] / len as f64;
            cov[(i, j)] = c;
            cov[(j, i)] = c;
        }
    }
    if !cov.data.iter().all(|c| c.is_finite()) {
        return identity(mean);
    }
    let Ok((values, vectors)) = hermitian_eigen_desc(&cov) else {
        return identity(mean);
    };
    let largest = values[0];
    if !(largest > 0.0 && largest.is_finite()) {
        return identity(mean);
    }
    let scale: Vec<f64> = values
        .iter()
        .map(|&l| l.max(PILOT_FLOOR * largest).sqrt())
        .collect();
    // P = Λ^{-1/2} U^T, Q = U Λ^{1/2}.
    let whitening = Dense::from_fn(n, n, |k, i| vectors[(i, k)] / scale[k]);
    let inverse = Dense::from_fn(n, n, |i, k| vectors[(i, k)] * scale[k]);
    Pilot {
        mean,
        whitening,
        inverse,
        steady,
    }
}

/// The constant channels of `x`: those steady over the pilot chunk whose remaining samples all
/// equal the first (a scan of those channels only, so the accumulation kernels need not track
/// every channel's range).
pub fn constant_channels(x: &Samples<'_, f64>, pilot: &Pilot) -> Vec<usize> {
    let start = x.len().min(CHUNK);
    (0..x.channels())
        .filter(|&i| pilot.steady[i] && (start..x.len()).all(|t| x.get(i, t) == x.get(i, 0)))
        .collect()
}
