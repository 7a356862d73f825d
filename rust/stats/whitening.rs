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
            value: m as i128,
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
pub fn whiten_moments<T: Scalar>(mom: &Moments<T>, m: usize, rcond: f64) -> Result<Whitening<T>> {
    let n = mom.mean.len();
    debug_assert!((1..=n).contains(&m) && (0.0..1.0).contains(&rcond));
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
    if x.nrows() == 0 {
        return Err(CoreError::NoChannels);
    }
    let m = check_whitening(x.nrows(), n_components, rcond)?;
    let mom = moments(&Samples::new(x))?;
    mom.reject_constant()?;
    whiten_moments(&mom, m, rcond)
}
