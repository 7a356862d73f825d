//! PCA whitening from the second moments.
use crate::data::Samples;
use crate::error::{CoreError, Result};
use crate::linalg::eigen::hermitian_eigen_desc;
use crate::linalg::Dense;
use crate::scalar::Scalar;
use crate::stats::moments::{moments, Moments};
use faer::MatRef;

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

/// Checks the whitening options for `channels` channels; returns the number of components.
pub fn check_whitening(channels: usize, n_components: Option<usize>, rcond: f64) -> Result<usize> {
    let m = n_components.unwrap_or(channels);
    if m == 0 || m > channels {
        return Err(CoreError::CountOutOfRange {
            name: "n_components",
            value: m.to_string(),
            channels,
        });
    }
    if !(rcond.is_finite() && (0.0..1.0).contains(&rcond)) {
        return Err(CoreError::Rcond(rcond));
    }
    Ok(m)
}

/// Whitening to `m` components from precomputed moments (options checked by
/// [`check_whitening`]).
///
/// When the published whitening finds the covariance singular only because the channels'
/// scales differ by orders of magnitude (a channel in other units), the whitening of the
/// channels scaled to unit variance is used instead (its `eigenvalues` are then those of the
/// correlation matrix): wherever the published whitening works its results are unchanged. A
/// channel whose spread is tiny relative to its own level (a constant sensor with rounding-level
/// noise) is still reported as constant.
pub fn whiten_moments<T: Scalar>(mom: &Moments<T>, m: usize, rcond: f64) -> Result<Whitening<T>> {
    let error = match whiten_covariance(&mom.cov, m, rcond) {
        Ok((matrix, dewhitening, eigenvalues)) => {
            return Ok(Whitening {
                mean: mom.mean.clone(),
                matrix,
                dewhitening,
                eigenvalues,
            })
        }
        Err(e) => e,
    };
    let n = mom.mean.len();
    let sd: Vec<f64> = (0..n).map(|i| mom.cov[(i, i)].re().sqrt()).collect();
    let (small, large) = extreme_channels(&sd);
    let spread = rcond.sqrt();
    let scales_differ = sd[small] > 0.0 && sd[large].is_finite() && sd[small] < spread * sd[large];
    // A channel that barely moves about its own level is constant whatever its units.
    let flat = (0..n).any(|i| sd[i] <= spread * mom.mean[i].modulus());
    let singular = matches!(
        error,
        CoreError::ConstantChannel { .. } | CoreError::IllConditioned { .. }
    );
    if !(singular && scales_differ) || flat {
        return Err(error);
    }
    let scaled = Dense::from_fn(n, n, |i, j| mom.cov[(i, j)].scale(1.0 / sd[i] / sd[j]));
    let (unit_matrix, unit_dewhitening, eigenvalues) = match whiten_covariance(&scaled, m, rcond) {
        Ok(w) => w,
        Err(e @ CoreError::DuplicateChannels { .. }) => return Err(e),
        Err(_) => {
            return Err(CoreError::DynamicRange {
                small,
                large,
                ratio: sd[small] / sd[large],
            })
        }
    };
    Ok(Whitening {
        mean: mom.mean.clone(),
        matrix: Dense::from_fn(m, n, |k, i| unit_matrix[(k, i)].scale(1.0 / sd[i])),
        dewhitening: Dense::from_fn(n, m, |i, k| unit_dewhitening[(i, k)].scale(sd[i])),
        eigenvalues,
    })
}

/// The channels of the smallest and the largest standard deviation.
fn extreme_channels(sd: &[f64]) -> (usize, usize) {
    let mut small = 0;
    let mut large = 0;
    for (i, &v) in sd.iter().enumerate() {
        if v < sd[small] {
            small = i;
        }
        if v > sd[large] {
            large = i;
        }
    }
    (small, large)
}

/// Whitening and dewhitening matrices and eigenvalues of the covariance `cov`.
#[allow(clippy::type_complexity)]
fn whiten_covariance<T: Scalar>(
    cov: &Dense<T>,
    m: usize,
    rcond: f64,
) -> Result<(Dense<T>, Dense<T>, Vec<f64>)> {
    let n = cov.rows;
    debug_assert!((1..=n).contains(&m) && (0.0..1.0).contains(&rcond));
    let (values, vectors) = hermitian_eigen_desc(cov)?;
    let largest = values[0];
    let rank = values
        .iter()
        .take_while(|&&l| largest > 0.0 && l / largest >= rcond && l > 0.0)
        .count();
    for (k, &l) in values.iter().enumerate().take(m) {
        let ratio = if largest > 0.0 { l / largest } else { 0.0 };
        if !(largest > 0.0 && l > 0.0 && ratio >= rcond) {
            return Err(diagnose_singular(cov, k, ratio, rcond, rank));
        }
    }
    let matrix = Dense::from_fn(m, n, |k, i| {
        vectors[(i, k)].conj().scale(1.0 / values[k].sqrt())
    });
    let dewhitening = Dense::from_fn(n, m, |i, k| vectors[(i, k)].scale(values[k].sqrt()));
    Ok((matrix, dewhitening, values))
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
    if x.nrows() == 0 {
        return Err(CoreError::NoChannels);
    }
    let m = check_whitening(x.nrows(), n_components, rcond)?;
    let mom = moments(&Samples::new(x))?;
    mom.reject_constant()?;
    whiten_moments(&mom, m, rcond)
}
