//! Centering, covariance (one pass, finite check folded in) and PCA whitening.
use crate::error::{CoreError, Result};
use crate::passes::{map_chunks, CovKernel, Samples};
use crate::scalar::{Dense, Scalar};
use faer::{MatRef, Side};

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

/// Mean and covariance in one pass over the samples, rejecting non-finite values.
///
/// Chunks are reduced about their own mean and merged pairwise in chunk order (Chan et al.),
/// which avoids the cancellation of `E{x x^H} − m m^H`.
pub fn moments<T: Scalar>(x: &Samples<'_, T>) -> Result<Moments<T>> {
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

/// PCA whitening `Z = M (X − mean)` with `M = Λ^{-1/2} U^H` (first `m` components).
#[derive(Clone, Debug)]
pub struct Whitening<T> {
    pub mean: Vec<T>,
    /// `m × n` whitening matrix `M`.
    pub matrix: Dense<T>,
    /// `n × m` dewhitening (PCA mixing) matrix `B = U Λ^{1/2}`.
    pub dewhitening: Dense<T>,
    /// All `n` eigenvalues of the covariance, descending.
    pub eigenvalues: Vec<f64>,
}

/// Eigendecomposition of a Hermitian matrix: eigenvalues descending, each eigenvector scaled so
/// that its entry of largest modulus (the first one on ties) is real and positive, which makes
/// the basis reproducible.
pub fn hermitian_eigen_desc<T: Scalar>(a: &Dense<T>) -> Result<(Vec<f64>, Dense<T>)> {
    let n = a.rows;
    let evd = a
        .to_faer()
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| CoreError::Eigen(format!("{e:?}")))?;
    let u = evd.U();
    let s = evd.S().column_vector();
    let mut values = Vec::with_capacity(n);
    let mut vectors = Dense::zeros(n, n);
    for (k, src) in (0..n).rev().enumerate() {
        values.push(s[src].re());
        let col: Vec<T> = (0..n).map(|i| u[(i, src)]).collect();
        let mut best = 0;
        for i in 1..n {
            if col[i].abs2() > col[best].abs2() {
                best = i;
            }
        }
        let pivot = col[best];
        let modulus = pivot.modulus();
        // conj(pivot)/|pivot| rotates the pivot onto the positive real axis.
        let phase = if modulus > 0.0 {
            pivot.conj().scale(1.0 / modulus)
        } else {
            T::one()
        };
        for (i, &c) in col.iter().enumerate() {
            vectors[(i, k)] = c * phase;
        }
    }
    Ok((values, vectors))
}

/// Whitening from precomputed moments.
pub fn whiten_moments<T: Scalar>(
    mom: &Moments<T>,
    n_components: Option<usize>,
    rcond: f64,
) -> Result<Whitening<T>> {
    let n = mom.mean.len();
    let m = n_components.unwrap_or(n);
    if m == 0 || m > n {
        return Err(CoreError::invalid(format!(
            "n_components must be between 1 and the number of channels ({n}), got {m}"
        )));
    }
    if !(rcond.is_finite() && (0.0..1.0).contains(&rcond)) {
        return Err(CoreError::invalid(format!(
            "rcond must be a finite number in [0, 1), got {rcond}"
        )));
    }
    let (values, vectors) = hermitian_eigen_desc(&mom.cov)?;
    let largest = values[0];
    let rank = values
        .iter()
        .take_while(|&&l| largest > 0.0 && l / largest >= rcond && l > 0.0)
        .count();
    for (k, &l) in values.iter().enumerate().take(m) {
        let ratio = if largest > 0.0 { l / largest } else { 0.0 };
        if !(largest > 0.0 && l > 0.0 && ratio >= rcond) {
            return Err(diagnose_singular(&mom.cov, k, ratio, rcond, rank));
        }
    }
    let matrix = Dense::from_fn(m, n, |k, i| {
        vectors[(i, k)].conj().scale(1.0 / values[k].sqrt())
    });
    let dewhitening = Dense::from_fn(n, m, |i, k| vectors[(i, k)].scale(values[k].sqrt()));
    Ok(Whitening {
        mean: mom.mean.clone(),
        matrix,
        dewhitening,
        eigenvalues: values,
    })
}

/// Names the most likely cause of a singular covariance.
fn diagnose_singular<T: Scalar>(
    cov: &Dense<T>,
    component: usize,
    ratio: f64,
    rcond: f64,
    rank: usize,
) -> CoreError {
    let n = cov.rows;
    let var: Vec<f64> = (0..n).map(|i| cov[(i, i)].re()).collect();
    let max_var = var.iter().cloned().fold(0.0, f64::max);
    let tiny = rcond.max(f64::EPSILON) * max_var;
    if let Some(channel) = (0..n).find(|&i| var[i] <= tiny) {
        return CoreError::ConstantChannel {
            channel,
            eigenvalue_ratio: ratio,
        };
    }
    let tol = rcond.max(1e-12);
    for i in 0..n {
        for j in i + 1..n {
            let corr2 = cov[(i, j)].abs2() / (var[i] * var[j]);
            if 1.0 - corr2 <= tol {
                return CoreError::DuplicateChannels {
                    first: i,
                    second: j,
                    eigenvalue_ratio: ratio,
                    rank: rank.max(1),
                };
            }
        }
    }
    CoreError::IllConditioned {
        component,
        eigenvalue_ratio: ratio,
        rcond,
        rank: rank.max(1),
    }
}

/// Whitening of `x` (channels × samples, any strides).
pub fn whiten<T: Scalar>(
    x: MatRef<'_, T>,
    n_components: Option<usize>,
    rcond: f64,
) -> Result<Whitening<T>> {
    let mom = moments(&Samples::new(x))?;
    mom.reject_constant()?;
    whiten_moments(&mom, n_components, rcond)
}
