//! The one error type of the core, and the one source of its texts: the Python binding maps it
//! to exceptions in one place (`python::errors`), and the Python validation of the wrappers and
//! of the NumPy reference (`effprof._validation`) formats its messages through the binding's
//! `error_message`, so every implementation raises the same words for the same problem.
use std::fmt;

/// Which Python exception an error becomes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// Bad value (`ValueError`).
    Value,
    /// Bad type (`TypeError`).
    Type,
}

/// Largest `max_iter` (the iteration counts are reported as signed 64-bit integers).
pub const MAX_ITER_LIMIT: u64 = i64::MAX as u64;

/// Everything that can go wrong in the core, each with a message naming the problem and the fix.
#[derive(Clone, Debug, PartialEq)]
pub enum CoreError {
    /// A NaN or infinity in the data (first one found in sample order within a chunk).
    NonFinite { channel: usize, sample: usize },
    /// Non-finite sources written from data that were finite when first read: the input
    /// changed during the call (another thread wrote to it while the GIL was released).
    NonFiniteSources { count: usize, total: usize },
    /// Finite data whose sums overflow.
    Overflow,
    /// Fewer samples than the computation needs.
    TooFewSamples { samples: usize, needed: usize },
    /// No channels at all.
    NoChannels,
    /// Channels whose samples are all equal.
    ConstantChannels(Vec<usize>),
    /// A channel with zero variance (found by the whitening).
    ConstantChannel {
        channel: usize,
        eigenvalue_ratio: f64,
    },
    /// Two channels with |corr| = 1.
    DuplicateChannels {
        first: usize,
        second: usize,
        eigenvalue_ratio: f64,
        rank: usize,
    },
    /// A kept eigenvalue is too small relative to the largest one.
    IllConditioned {
        component: usize,
        eigenvalue_ratio: f64,
        rcond: f64,
        rank: usize,
    },
    /// Channels whose scales differ too much for the whitening even after scaling them to unit
    /// variance (`ratio`: standard deviation of `small` over that of `large`).
    DynamicRange {
        small: usize,
        large: usize,
        ratio: f64,
    },
    /// The eigendecomposition did not converge.
    Eigen(String),
    /// `n_sources` / `n_components` outside `1..=channels`.
    CountOutOfRange {
        name: &'static str,
        /// The value as decimal text (it may not fit any integer type).
        value: String,
        channels: usize,
    },
    /// `rcond` outside `[0, 1)`.
    Rcond(f64),
    /// A non-finite `tol`.
    Tol(f64),
    /// `max_iter` outside `1..=MAX_ITER_LIMIT` (its decimal text: it may not fit any integer).
    MaxIter(String),
    /// A `deflation` other than the two known ones.
    UnknownDeflation(String),
    /// A `mode` other than the three known ones.
    UnknownMode(String),
    /// `dimred` without regression deflation.
    DimredNeedsRegression,
    /// `kurtsign` with the wrong number of entries (`shape`: its shape as text, e.g. `(2,)`).
    KurtsignLength { sources: usize, shape: String },
    /// `kurtsign` values outside {−1, 0, +1}.
    KurtsignValues(Vec<f64>),
    /// `w_init` of the wrong shape (`shape` as text).
    WInitShape {
        dim: usize,
        sources: usize,
        shape: String,
    },
    /// `w_init` with NaN or inf.
    WInitNonFinite,
    /// A `w_init` column (or the part of it that is used) that is zero.
    WInitZeroColumn { column: usize, reduced: bool },
    /// `mode="moments"` with complex data.
    MomentsNeedReal,
    /// The caller's sources buffer has the wrong length.
    SourcesBuffer {
        len: usize,
        sources: usize,
        samples: usize,
    },
    /// The extracting vector became zero or non-finite during the iterations.
    VanishedVector,
    /// Any other bad argument (the binding's conversions).
    InvalidArgument(String),
    /// An argument of the wrong type (dtype, ...).
    InvalidType(String),
}

impl CoreError {
    /// The Python exception class this error maps to.
    pub fn kind(&self) -> ErrorKind {
        match self {
            CoreError::InvalidType(_) => ErrorKind::Type,
            _ => ErrorKind::Value,
        }
    }

    pub(crate) fn invalid(msg: impl Into<String>) -> Self {
        CoreError::InvalidArgument(msg.into())
    }
}

/// A float as Python's `repr` writes it (`nan`, `inf`, `1e-10`, `2.0`).
pub fn py_float(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        let s = format!("{v:?}");
        // Rust writes 1e300 and 1e-7 where Python writes 1e+300 and 1e-07.
        match s.split_once('e') {
            Some((mantissa, exp)) => {
                let (sign, digits) = match exp.strip_prefix('-') {
                    Some(d) => ('-', d),
                    None => ('+', exp),
                };
                format!("{mantissa}e{sign}{digits:0>2}")
            }
            None => s,
        }
    }
}

/// A string as Python's `repr` writes it.
pub fn py_str(s: &str) -> String {
    if s.contains('\'') && !s.contains('"') {
        format!("\"{s}\"")
    } else {
        format!("'{}'", s.replace('\\', "\\\\").replace('\'', "\\'"))
    }
}

/// `{:.Ne}` as Python writes it (`1.234e-05`, `0.000e+00`).
pub fn py_exp(v: f64, digits: usize) -> String {
    let s = format!("{v:.digits$e}");
    match s.split_once('e') {
        Some((mantissa, exp)) => {
            let (sign, d) = match exp.strip_prefix('-') {
                Some(d) => ('-', d),
                None => ('+', exp),
            };
            format!("{mantissa}e{sign}{d:0>2}")
        }
        None => s, // NaN, inf
    }
}

impl fmt::Display for CoreError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CoreError::NonFinite { channel, sample } => write!(
                f,
                "X contains a non-finite value (NaN or inf) at channel {channel}, sample \
                 {sample}; remove or interpolate NaN/inf samples before separating"
            ),
            CoreError::NonFiniteSources { count, total } => write!(
                f,
                "{count} of the {total} source values written are NaN or inf although X was \
                 finite when first read: X changed during the call (mutating the input while \
                 robustica runs is undefined); pass an array nothing else writes to, e.g. a copy"
            ),
            CoreError::ConstantChannels(channels) => {
                if let [one] = channels.as_slice() {
                    write!(f, "channel {one} is")?;
                } else {
                    write!(f, "channels {channels:?} are")?;
                }
                write!(
                    f,
                    " constant in X (zero variance): a constant channel carries no signal and \
                     makes the covariance singular; remove it (e.g. a disconnected sensor)"
                )
            }
            CoreError::Overflow => write!(
                f,
                "input values are so large that their sums overflow float64; rescale the data"
            ),
            CoreError::TooFewSamples { samples, needed } => write!(
                f,
                "too few samples: got {samples}, need at least {needed} (the data must be \
                 channels x samples)"
            ),
            CoreError::NoChannels => write!(f, "the data have no channels (0 rows)"),
            CoreError::ConstantChannel {
                channel,
                eigenvalue_ratio,
            } => write!(
                f,
                "covariance is singular (eigenvalue ratio {}): channel {channel} is constant \
                 (zero variance); remove it or pass n_components to reduce the dimension",
                py_exp(*eigenvalue_ratio, 3)
            ),
            CoreError::DuplicateChannels {
                first,
                second,
                eigenvalue_ratio,
                rank,
            } => write!(
                f,
                "covariance is singular (eigenvalue ratio {}): channels {first} and {second} \
                 are duplicates / linearly dependent (|corr| = 1); remove one of them or pass \
                 n_components={rank} to reduce instead",
                py_exp(*eigenvalue_ratio, 3)
            ),
            CoreError::IllConditioned {
                component,
                eigenvalue_ratio,
                rcond,
                rank,
            } => write!(
                f,
                "covariance is singular or ill-conditioned: eigenvalue {component} / largest = \
                 {} < rcond = {}; the channels are linearly dependent (numerical rank {rank}); \
                 pass n_components={rank} to reduce instead",
                py_exp(*eigenvalue_ratio, 3),
                py_exp(*rcond, 1)
            ),
            CoreError::DynamicRange {
                small,
                large,
                ratio,
            } => write!(
                f,
                "dynamic range too large: channel {small} has {} times the standard deviation of \
                 channel {large}, and the covariance is singular even with the channels scaled \
                 to unit variance; convert the channels to comparable units, or remove one",
                py_exp(*ratio, 1)
            ),
            CoreError::Eigen(msg) => write!(f, "eigendecomposition failed: {msg}"),
            CoreError::CountOutOfRange {
                name,
                value,
                channels,
            } => write!(
                f,
                "{name}={value} is out of range: it must be between 1 and the number of \
                 channels ({channels})"
            ),
            CoreError::Rcond(v) => write!(
                f,
                "rcond={} must be a finite number in [0, 1), e.g. 1e-10",
                py_float(*v)
            ),
            CoreError::Tol(v) => write!(
                f,
                "tol={} must be finite (e.g. 1e-3; a negative value runs exactly max_iter \
                 iterations per source)",
                py_float(*v)
            ),
            CoreError::MaxIter(v) => write!(
                f,
                "max_iter={v} must be at least 1 and at most 2**63 - 1 ({MAX_ITER_LIMIT}): \
                 an integer number of iterations per source"
            ),
            CoreError::UnknownDeflation(v) => write!(
                f,
                "unknown deflation {}; expected 'orthogonalization' or 'regression'",
                py_str(v)
            ),
            CoreError::UnknownMode(v) => write!(
                f,
                "mode must be one of 'auto', 'datapass', 'moments', got {}",
                py_str(v)
            ),
            CoreError::DimredNeedsRegression => write!(
                f,
                "dimred=True (dimension reduction) only applies to deflation='regression'; pass \
                 deflation='regression' or dimred=False"
            ),
            CoreError::KurtsignLength { sources, shape } => write!(
                f,
                "kurtsign must have one entry per source, length {sources}; got shape {shape} \
                 (use e.g. [0] * {sources})"
            ),
            CoreError::KurtsignValues(values) => {
                let list: Vec<String> = values.iter().map(|&v| py_float(v)).collect();
                write!(
                    f,
                    "kurtsign values must be -1 (sub-Gaussian), +1 (super-Gaussian) or 0 \
                     (either); got [{}]",
                    list.join(", ")
                )
            }
            CoreError::WInitShape {
                dim,
                sources,
                shape,
            } => write!(
                f,
                "w_init must have shape (dim, n_sources) = ({dim}, {sources}) (dim = n_sources \
                 with prewhitening, the number of channels without); got shape {shape}"
            ),
            CoreError::WInitNonFinite => write!(f, "w_init contains NaN or inf"),
            CoreError::WInitZeroColumn { column, reduced } => {
                if *reduced {
                    write!(f, "w_init entries {column}.. of column {column} is zero")?;
                } else {
                    write!(f, "w_init column {column} is zero")?;
                }
                write!(f, "; every initial extracting vector must be non-zero")
            }
            CoreError::MomentsNeedReal => write!(
                f,
                "mode='moments' supports real data only; use mode='auto' or 'datapass' for \
                 complex data"
            ),
            CoreError::SourcesBuffer {
                len,
                sources,
                samples,
            } => write!(
                f,
                "the sources buffer has {len} entries, expected {sources} x {samples}"
            ),
            CoreError::VanishedVector => write!(
                f,
                "the extracting vector vanished (it lies in the span of the sources already \
                 extracted); use another w_init"
            ),
            CoreError::InvalidArgument(msg) | CoreError::InvalidType(msg) => f.write_str(msg),
        }
    }
}

impl std::error::Error for CoreError {}

pub type Result<T> = std::result::Result<T, CoreError>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_and_strings_are_written_as_python_writes_them() {
        assert_eq!(py_float(1e-10), "1e-10");
        assert_eq!(py_float(1e300), "1e+300");
        assert_eq!(py_float(1e-7), "1e-07");
        assert_eq!(py_float(2.0), "2.0");
        assert_eq!(py_float(-0.5), "-0.5");
        assert_eq!(py_float(f64::NAN), "nan");
        assert_eq!(py_float(f64::NEG_INFINITY), "-inf");
        assert_eq!(py_exp(1.234e-5, 3), "1.234e-05");
        assert_eq!(py_exp(0.0, 3), "0.000e+00");
        assert_eq!(py_exp(1e-10, 1), "1.0e-10");
        assert_eq!(py_exp(2.5e123, 3), "2.500e+123");
        assert_eq!(py_str("ortho"), "'ortho'");
        assert_eq!(py_str("it's"), "\"it's\"");
    }
}
