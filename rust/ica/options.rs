//! The options of RobustICA and their validation (once, before any pass over the data).
use crate::error::{CoreError, Result, MAX_ITER_LIMIT};
use crate::linalg::Dense;
use crate::scalar::Scalar;
use crate::stats::whitening::check_whitening;

/// How the contribution of extracted sources is removed before the next one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Deflation {
    /// `P = I − W W^H` (default).
    Orthogonalization,
    /// `Z ← Z − h s_k` (or, with dimension reduction, projection onto the complement of `h`).
    Regression,
}

impl std::str::FromStr for Deflation {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "orthogonalization" => Ok(Deflation::Orthogonalization),
            "regression" => Ok(Deflation::Regression),
            other => Err(CoreError::UnknownDeflation(other.into())),
        }
    }
}

/// Options of [`crate::ica::robustica`]; `Default` gives the reference defaults.
#[derive(Clone, Debug)]
pub struct Options<T> {
    /// Number of sources `k` (default: number of channels).
    pub n_sources: Option<usize>,
    /// Kurtosis sign per source in {−1, 0, +1} (default: all 0 = maximise |kurtosis|).
    pub kurtsign: Option<Vec<f64>>,
    pub tol: f64,
    pub max_iter: usize,
    pub prewhiten: bool,
    pub deflation: Deflation,
    /// Dimension reduction (regression deflation only).
    pub dimred: bool,
    /// `dim × k` initial extracting vectors (default: identity columns).
    pub w_init: Option<Dense<T>>,
    /// Stop before stepping when `‖g‖ < tol_s` (docs/algorithm.md, "The published behaviour
    /// and the reproducible stop"); default off = reference behaviour.
    pub stop_on_small_gradient: bool,
    /// Relative eigenvalue threshold of the whitening.
    pub rcond: f64,
    /// Data passes or moment tensor (same iterates up to rounding).
    pub mode: Mode,
}

impl<T> Default for Options<T> {
    fn default() -> Self {
        Self {
            n_sources: None,
            kurtsign: None,
            tol: 1e-3,
            max_iter: 1000,
            prewhiten: true,
            deflation: Deflation::Orthogonalization,
            dimred: false,
            w_init: None,
            stop_on_small_gradient: false,
            rcond: 1e-10,
            mode: Mode::Auto,
        }
    }
}

/// Which formulation evaluates the fourth-order statistics of each iteration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Mode {
    /// The moment tensor where it is faster (real data, up to [`AUTO_TENSOR_MAX_CHANNELS`]
    /// channels), the data passes otherwise.
    #[default]
    Auto,
    /// Two fused passes over the samples per iteration (docs/algorithm.md).
    DataPass,
    /// One pass accumulating the moment tensor, then iterations independent of `T`
    /// (docs/algorithm.md, "The moment-tensor form"; real data only).
    Moments,
}

/// Largest channel count for which `Mode::Auto` uses the moment tensor. The accumulation costs
/// ~n⁴/24 multiply-adds per sample once, the data passes ~4n per sample and iteration (memory
/// bound), with ~6 iterations per source. Measured (2-core x86-64, T = 1e5, default tol):
/// n = 8: 10 ms vs 42 ms, n = 16: 70 vs 156 ms, n = 24: 258 vs 360 ms; the crossover is near
/// n = 28.
pub const AUTO_TENSOR_MAX_CHANNELS: usize = 24;

impl std::str::FromStr for Mode {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "auto" => Ok(Mode::Auto),
            "datapass" => Ok(Mode::DataPass),
            "moments" => Ok(Mode::Moments),
            other => Err(CoreError::UnknownMode(other.into())),
        }
    }
}

/// The options after [`Options::validate`]: what the extraction needs, checked once.
#[derive(Clone, Debug)]
pub struct Checked {
    /// Number of sources `k`.
    pub sources: usize,
    /// Kurtosis sign per source.
    pub kurtsign: Vec<f64>,
    /// Dimension of the extracting vectors (`k` with prewhitening, `n` without).
    pub dim: usize,
}

impl<T: Scalar> Options<T> {
    /// Checks every option against data of `channels × samples` (complex or not), once and
    /// before any pass over the data; the errors name the option and its valid range.
    pub fn validate(&self, channels: usize, samples: usize) -> Result<Checked> {
        if channels == 0 {
            return Err(CoreError::NoChannels);
        }
        if samples < 2 {
            return Err(CoreError::TooFewSamples { samples, needed: 2 });
        }
        let k = self.n_sources.unwrap_or(channels);
        if k == 0 || k > channels {
            return Err(CoreError::CountOutOfRange {
                name: "n_sources",
                value: k.to_string(),
                channels,
            });
        }
        if self.dimred && self.deflation != Deflation::Regression {
            return Err(CoreError::DimredNeedsRegression);
        }
        if !self.tol.is_finite() {
            return Err(CoreError::Tol(self.tol));
        }
        if self.max_iter == 0 || self.max_iter as u64 > MAX_ITER_LIMIT {
            return Err(CoreError::MaxIter(self.max_iter.to_string()));
        }
        let kurtsign = match &self.kurtsign {
            None => vec![0.0; k],
            Some(s) => {
                if s.len() != k {
                    return Err(CoreError::KurtsignLength {
                        sources: k,
                        shape: format!("({},)", s.len()),
                    });
                }
                if s.iter().any(|v| ![-1.0, 0.0, 1.0].contains(v)) {
                    return Err(CoreError::KurtsignValues(s.clone()));
                }
                s.clone()
            }
        };
        let dim = if self.prewhiten { k } else { channels };
        if let Some(w0) = &self.w_init {
            // With regression and dimension reduction, source `j` uses entries `j..` only.
            let reduced = self.deflation == Deflation::Regression && self.dimred;
            check_warm_start(w0, dim, k, reduced)?;
        }
        if self.prewhiten {
            check_whitening(channels, Some(k), self.rcond)?;
        }
        if self.mode == Mode::Moments && T::COMPLEX {
            return Err(CoreError::MomentsNeedReal);
        }
        Ok(Checked {
            sources: k,
            kurtsign,
            dim,
        })
    }
}

/// A warm start (`dim × k`) is usable: finite, and no column zero in the part that is used
/// (entries `j..` of column `j` when `reduced`, else the whole column).
pub(crate) fn check_warm_start<T: Scalar>(
    w0: &Dense<T>,
    dim: usize,
    k: usize,
    reduced: bool,
) -> Result<()> {
    if w0.rows != dim || w0.cols != k {
        return Err(CoreError::WInitShape {
            dim,
            sources: k,
            shape: format!("({}, {})", w0.rows, w0.cols),
        });
    }
    if !w0.data.iter().all(|v| v.finite()) {
        return Err(CoreError::WInitNonFinite);
    }
    for column in 0..k {
        let first = if reduced { column } else { 0 };
        if (first..dim).all(|i| w0[(i, column)] == T::zero()) {
            return Err(CoreError::WInitZeroColumn { column, reduced });
        }
    }
    Ok(())
}
