//! The one error type of the core. `python.rs` maps it to Python exceptions in one place.
use std::fmt;

/// Which Python exception an error becomes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// Bad value (`ValueError`).
    Value,
    /// Bad type (`TypeError`).
    Type,
}

/// Everything that can go wrong in the core, each with a message naming the problem and the fix.
#[derive(Clone, Debug, PartialEq)]
pub enum CoreError {
    /// A NaN or infinity in the data (first one found in sample order within a chunk).
    NonFinite { channel: usize, sample: usize },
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
    /// The eigendecomposition did not converge.
    Eigen(String),
    /// An option or auxiliary argument is out of range.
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

impl fmt::Display for CoreError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CoreError::NonFinite { channel, sample } => write!(
                f,
                "X contains a non-finite value (NaN or inf) at channel {channel}, sample \
                 {sample}; remove or interpolate NaN/inf samples before separating"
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
                "covariance is singular (eigenvalue ratio {eigenvalue_ratio:.3e}): channel \
                 {channel} is constant (zero variance); remove it or pass n_components to \
                 reduce the dimension"
            ),
            CoreError::DuplicateChannels {
                first,
                second,
                eigenvalue_ratio,
                rank,
            } => write!(
                f,
                "covariance is singular (eigenvalue ratio {eigenvalue_ratio:.3e}): channels \
                 {first} and {second} are duplicates / linearly dependent (|corr| = 1); remove \
                 one of them or pass n_components={rank} to reduce instead"
            ),
            CoreError::IllConditioned {
                component,
                eigenvalue_ratio,
                rcond,
                rank,
            } => write!(
                f,
                "covariance is singular or ill-conditioned: eigenvalue {component} / largest = \
                 {eigenvalue_ratio:.3e} < rcond = {rcond:.1e}; the channels are linearly \
                 dependent (numerical rank {rank}); pass n_components={rank} to reduce instead"
            ),
            CoreError::Eigen(msg) => write!(f, "eigendecomposition failed: {msg}"),
            CoreError::InvalidArgument(msg) | CoreError::InvalidType(msg) => f.write_str(msg),
        }
    }
}

impl std::error::Error for CoreError {}

pub type Result<T> = std::result::Result<T, CoreError>;
