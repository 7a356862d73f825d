//! RobustICA (Zarzoso & Comon 2010) by deflation, as docs/algorithm.md describes it: the driver
//! over the sources and the deflation. With the data-pass engine the whitened/deflated data
//! `Z = L Xc` are never formed; every pass reads the raw samples and uses `v = L^H w`.
use crate::data::pages::advise_huge_pages;
use crate::data::Samples;
use crate::error::{CoreError, Result};
use crate::ica::engine::{data_pass, IcaScalar, LineEngine};
use crate::ica::extraction::{Buffers, Problem, Stop};
use crate::ica::mixing::mixing;
use crate::ica::options::{
    check_warm_start, Checked, Deflation, Mode, Options, AUTO_TENSOR_MAX_CHANNELS,
};
use crate::linalg::householder::complement_basis;
use crate::linalg::{norm, Dense};
use crate::scalar::Scalar;
use crate::stats::whitening::{whiten_moments, Whitening};
use crate::stats::Moments;
use faer::MatRef;

/// Largest ratio of the channels' standard deviations for which `Mode::Auto` uses the moment
/// tensor (beyond it the data passes; `Mode::Moments` refuses).
const TENSOR_MAX_SCALE_RATIO: f64 = 1e40;

/// Result of [`robustica`].
#[derive(Clone, Debug)]
pub struct Output<T> {
    /// `k × T` sources, row-major.
    pub sources: Vec<T>,
    pub n_sources: usize,
    pub samples: usize,
    /// `n × k` least-squares mixing `H = Xc S^H (S S^H)^+`.
    pub mixing: Dense<T>,
    pub n_iter: Vec<usize>,
    /// `dim × k` extracting vectors acting on `Z`.
    pub extracting: Dense<T>,
    pub converged: Vec<bool>,
    pub mean: Vec<T>,
    pub whitening: Option<Whitening<T>>,
    /// Largest channel variance of `x`: the scale the absolute thresholds meet without
    /// prewhitening.
    pub data_power: f64,
}

/// RobustICA of `x` (channels × samples, any strides).
pub fn robustica<T: IcaScalar>(x: MatRef<'_, T>, opts: &Options<T>) -> Result<Output<T>> {
    let k = opts.n_sources.unwrap_or(x.nrows());
    let mut sources = if k <= x.nrows() {
        vec![T::zero(); k * x.ncols()]
    } else {
        Vec::new() // invalid n_sources: reported below
    };
    let mut out = robustica_into(x, opts, &mut sources)?;
    out.sources = sources;
    Ok(out)
}

/// [`robustica`] writing the `k × T` sources (row-major) into a caller-provided buffer (e.g. a
/// freshly allocated numpy array, filled in one pass); `Output::sources` is then empty.
pub fn robustica_into<T: IcaScalar>(
    x: MatRef<'_, T>,
    opts: &Options<T>,
    sources: &mut [T],
) -> Result<Output<T>> {
    let samples = Samples::new(x);
    let (n, len) = (samples.channels(), samples.len());
    let checked = opts.validate(n, len)?;
    let k = checked.sources;
    if sources.len() != k * len {
        return Err(CoreError::SourcesBuffer {
            len: sources.len(),
            sources: k,
            samples: len,
        });
    }
    let tensor = match opts.mode {
        Mode::DataPass => None,
        Mode::Auto if n > AUTO_TENSOR_MAX_CHANNELS => None,
        Mode::Auto | Mode::Moments => T::tensor_engine(&samples),
    };
    let used_tensor = tensor.is_some();
    let (mut mom, mut engine) = match tensor {
        Some(result) => result?,
        None => data_pass(samples)?,
    };
    if used_tensor {
        // The fourth-order tensor of channels whose scales differ by tens of orders of
        // magnitude loses the small ones (its entries span the fourth power of the ratio).
        let sd: Vec<f64> = (0..n).map(|i| mom.cov[(i, i)].re().sqrt()).collect();
        let (small, large) = (0..n).fold((0, 0), |(s, l), i| {
            (
                if sd[i] < sd[s] { i } else { s },
                if sd[i] > sd[l] { i } else { l },
            )
        });
        // (A zero-variance channel is reported as constant by `separate`.)
        if sd[small] > 0.0 && sd[small] < sd[large] / TENSOR_MAX_SCALE_RATIO {
            if opts.mode == Mode::Moments {
                return Err(CoreError::DynamicRange {
                    small,
                    large,
                    ratio: sd[small] / sd[large],
                });
            }
            (mom, engine) = data_pass(samples)?;
        }
    }
    let mut buffers = Buffers::new(n, checked.dim);
    let (sep, mom) = separate(mom, &*engine, len, opts, &checked, None, &mut buffers, true)?;
    let vc_rows = sep.xspace.adjoint();
    advise_huge_pages(sources);
    let non_finite = T::write_sources(&samples, &mom.mean, &vc_rows.data, k, sources);
    if non_finite > 0 {
        return Err(CoreError::NonFiniteSources {
            count: non_finite,
            total: sources.len(),
        });
    }
    Ok(Output {
        sources: Vec::new(),
        n_sources: k,
        samples: len,
        mixing: sep.mixing,
        n_iter: sep.n_iter,
        extracting: sep.extracting,
        converged: sep.converged,
        data_power: (0..n).map(|i| mom.cov[(i, i)].re()).fold(0.0, f64::max),
        mean: mom.mean,
        whitening: sep.whitening,
    })
}

/// The separation found from the moments of the data: whitening, extracting vectors (in the
/// whitened space and in x-space) and mixing, without touching the samples.
#[derive(Clone, Debug)]
pub(crate) struct Separation<T> {
    /// `dim × k` extracting vectors acting on `Z`.
    pub extracting: Dense<T>,
    /// `n × k` extracting vectors in x-space: source `r` is `xspace[:, r]^H (x − mean)`.
    pub xspace: Dense<T>,
    /// `n × k` least-squares mixing.
    pub mixing: Dense<T>,
    pub n_iter: Vec<usize>,
    pub converged: Vec<bool>,
    pub whitening: Option<Whitening<T>>,
}

/// RobustICA from the moments of `len` samples and an engine for their fourth-order statistics
/// (data passes or moment tensor), with options already checked by [`Options::validate`].
/// `xspace_init` (`n × k`, x-space vectors) overrides `opts.w_init` as the starting point: a
/// warm start from an earlier separation. The iterations work in `buffers`. Without
/// `with_mixing` the separation's `mixing` is left empty (`0 × 0`; see [`mixing`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn separate<T: Scalar>(
    mom: Moments<T>,
    engine: &dyn LineEngine<T>,
    len: usize,
    opts: &Options<T>,
    checked: &Checked,
    xspace_init: Option<&Dense<T>>,
    buffers: &mut Buffers<T>,
    with_mixing: bool,
) -> Result<(Separation<T>, Moments<T>)> {
    let (n, k) = (mom.mean.len(), checked.sources);
    mom.reject_constant()?;
    let whitening = if opts.prewhiten {
        Some(whiten_moments(&mom, k, opts.rcond)?)
    } else {
        None
    };
    let mut l = match &whitening {
        Some(w) => w.matrix.clone(),
        None => Dense::identity(n),
    };
    let dim0 = l.rows;
    debug_assert_eq!(dim0, checked.dim);
    // A warm start given in x-space (`y = v^H xc`) becomes `w = B^H v` in the whitened space
    // (`B` the dewhitening), so that `w^H Z` is the same projection of the data.
    let warm: Option<Dense<T>> = match (xspace_init, &whitening) {
        (Some(v), Some(wh)) => Some(wh.dewhitening.adjoint().matmul(v)),
        (Some(v), None) => Some(v.clone()),
        (None, _) => None,
    };
    if let Some(w0) = &warm {
        // Mapped into the whitened space, so the whole column is used.
        check_warm_start(w0, dim0, k, false)?;
    }
    let w_init = warm.as_ref().or(opts.w_init.as_ref());
    let tol_s = opts.tol / (len as f64).sqrt();
    let problem = Problem {
        engine,
        tol_s,
        tol2: tol_s.signum() * tol_s * tol_s / 2.0,
        mom,
        max_iter: opts.max_iter,
        stop_on_small_gradient: opts.stop_on_small_gradient,
    };
    let mut extracting = Dense::zeros(dim0, k);
    let mut xspace = Dense::zeros(n, k);
    let mut n_iter = Vec::with_capacity(k);
    let mut converged = Vec::with_capacity(k);
    let mut projector: Option<Dense<T>> = None;
    for src in 0..k {
        let dim = l.rows;
        let column: Vec<T> = match w_init {
            Some(w0) => w0.col(src),
            None => (0..dim0)
                .map(|i| if i == src { T::one() } else { T::zero() })
                .collect(),
        };
        let mut w = column[dim0 - dim..].to_vec();
        // Non-zero: checked by `Options::validate` or `check_warm_start` (the used part only
        // grows shorter).
        let nw = norm(&w);
        for x in w.iter_mut() {
            *x = x.scale(1.0 / nw);
        }
        if let Some(p) = &projector {
            w = p.mul_vec(&w);
        }
        let (w, iters, stop) =
            problem.extract(&l, projector.as_ref(), w, checked.kurtsign[src], buffers)?;
        for (i, &wi) in w.iter().enumerate() {
            extracting[(i, src)] = wi;
        }
        let v = l.adjoint_mul_vec(&w);
        xspace.set_col(src, &v);
        n_iter.push(iters);
        converged.push(stop == Stop::Converged);
        if src + 1 == k {
            break;
        }
        match opts.deflation {
            Deflation::Orthogonalization => {
                let ww = extracting.matmul(&extracting.adjoint());
                let mut p = Dense::identity(dim0);
                for (pi, wi) in p.data.iter_mut().zip(&ww.data) {
                    *pi -= *wi;
                }
                projector = Some(p);
            }
            Deflation::Regression => {
                let (power, _) = problem.second_order(&v);
                if power * len as f64 > f64::EPSILON {
                    // h = Z s^H / (s s^H) = L C v / (v^H C v)
                    let h: Vec<T> = l
                        .mul_vec(&problem.mom.cov.mul_vec(&v))
                        .into_iter()
                        .map(|x| x.scale(1.0 / power))
                        .collect();
                    if opts.dimred {
                        l = complement_basis(&h).adjoint().matmul(&l);
                    } else {
                        for i in 0..l.rows {
                            for j in 0..n {
                                let d = h[i] * v[j].conj();
                                l[(i, j)] -= d;
                            }
                        }
                    }
                }
            }
        }
    }
    let mixing = if with_mixing {
        mixing(&problem.mom.cov, &xspace)?
    } else {
        Dense::zeros(0, 0)
    };
    Ok((
        Separation {
            extracting,
            xspace,
            mixing,
            n_iter,
            converged,
            whitening,
        },
        problem.mom,
    ))
}
