//! First and second sample moments: centering and covariance in one pass, finite check folded in.
use crate::data::{map_chunks, Samples};
use crate::error::{CoreError, Result};
use crate::kernels::covariance::CovKernel;
use crate::linalg::Dense;
use crate::scalar::Scalar;

/// First and second sample moments of the data.
#[derive(Clone, Debug)]
pub struct Moments<T> {
    pub samples: usize,
    /// `E{x}` per channel.
    pub mean: Vec<T>,
    /// `C = E{xc xc^H}` (Hermitian, divided by `T`).
    pub cov: Dense<T>,
    /// `E{xc xc^T}` (the pseudo-covariance; equal to `cov` for real data).
    pub pcov: Dense<T>,
    /// Channels whose samples are all equal (exact test).
    pub constant: Vec<usize>,
}

impl<T> Moments<T> {
    /// An error naming the constant channels, if there are any: they carry no signal and make
    /// the covariance singular, whatever is done next.
    pub fn reject_constant(&self) -> Result<()> {
        if self.constant.is_empty() {
            Ok(())
        } else {
            Err(CoreError::ConstantChannels(self.constant.clone()))
        }
    }
}

/// The channel count of data that moments can be taken of: at least one channel, two samples.
pub(crate) fn moment_channels<T: Scalar>(x: &Samples<'_, T>) -> Result<usize> {
    let n = x.channels();
    if n == 0 {
        return Err(CoreError::NoChannels);
    }
    if x.len() < 2 {
        return Err(CoreError::TooFewSamples {
            samples: x.len(),
            needed: 2,
        });
    }
    Ok(n)
}

/// Mean and covariance in one pass over the samples, rejecting non-finite values.
///
/// Chunks are reduced about their own mean and merged pairwise in chunk order (Chan et al.),
/// which avoids the cancellation of `E{x x^H} − m m^H`.
pub fn moments<T: Scalar>(x: &Samples<'_, T>) -> Result<Moments<T>> {
    let n = moment_channels(x)?;
    let chunks = map_chunks(x, &CovKernel);
    let mut count = 0usize;
    let mut mean = vec![T::zero(); n];
    let mut m2 = vec![T::zero(); n * n];
    let mut pm2 = vec![T::zero(); if T::COMPLEX { n * n } else { 0 }];
    let mut steady = vec![true; n];
    for c in &chunks {
        if let Some((channel, sample)) = c.bad {
            return Err(if channel == usize::MAX {
                CoreError::Overflow
            } else {
                CoreError::NonFinite { channel, sample }
            });
        }
        for (i, s) in steady.iter_mut().enumerate() {
            *s &= !c.varies[i] && c.first[i] == chunks[0].first[i];
        }
        let total = count + c.count;
        let w = (count as f64) * (c.count as f64) / total as f64;
        let delta: Vec<T> = (0..n).map(|i| c.mean[i] - mean[i]).collect();
        for i in 0..n {
            for j in i..n {
                m2[i * n + j] += c.m2[i * n + j] + (delta[i] * delta[j].conj()).scale(w);
                if T::COMPLEX {
                    pm2[i * n + j] += c.pm2[i * n + j] + (delta[i] * delta[j]).scale(w);
                }
            }
        }
        let frac = c.count as f64 / total as f64;
        for i in 0..n {
            mean[i] += delta[i].scale(frac);
        }
        count = total;
    }
    let inv = 1.0 / count as f64;
    let cov = Dense::from_fn(n, n, |i, j| {
        if i <= j {
            m2[i * n + j].scale(inv)
        } else {
            m2[j * n + i].scale(inv).conj()
        }
    });
    let pcov = if T::COMPLEX {
        Dense::from_fn(n, n, |i, j| pm2[i.min(j) * n + i.max(j)].scale(inv))
    } else {
        cov.clone()
    };
    if !cov.data.iter().chain(&pcov.data).all(|v| v.finite()) {
        return Err(CoreError::Overflow);
    }
    Ok(Moments {
        samples: count,
        mean,
        cov,
        pcov,
        constant: (0..n).filter(|&i| steady[i]).collect(),
    })
}
