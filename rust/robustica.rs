//! RobustICA (Zarzoso & Comon 2010) by deflation, exactly as robustica.md, with the data-pass
//! kernels of §5: the whitened/deflated data `Z = L Xc` are never formed; every pass reads the
//! raw samples and uses `v = L^H w`.
use crate::contrast::{gradient, optimal_step, step_polynomials, LineMoments};
use crate::error::{CoreError, Result};
use crate::householder::complement_basis;
use crate::moments::LineEngine;
use crate::passes::{map_chunks, Pass1Kernel, Pass2Kernel, Pass2Sums, Samples};
use crate::scalar::{dot, norm, Dense, Scalar};
use crate::whiten::{moments, whiten_moments, Moments, Whitening};
use faer::{MatRef, Side};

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
            other => Err(CoreError::invalid(format!(
                "deflation must be 'orthogonalization' or 'regression', got {other:?}"
            ))),
        }
    }
}

/// Options of [`robustica`]; `Default` gives the reference defaults.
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
    /// Stop before stepping when `‖g‖ < tol_s` (spec §7); default off = reference behaviour.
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
}

/// Outcome of one source's iterations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stop {
    Converged,
    MaxIter,
}

/// Which formulation evaluates the fourth-order statistics of each iteration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Mode {
    /// The moment tensor where it is faster (real data, up to [`AUTO_TENSOR_MAX_CHANNELS`]
    /// channels), the data passes otherwise.
    #[default]
    Auto,
    /// Two fused passes over the samples per iteration (robustica.md §5).
    DataPass,
    /// One pass accumulating the moment tensor, then iterations independent of `T` (§6; real
    /// data only).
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
            other => Err(CoreError::invalid(format!(
                "mode must be 'auto', 'datapass' or 'moments', got {other:?}"
            ))),
        }
    }
}

/// The data-pass engine: two fused passes per iteration over the raw samples.
struct DataPass<'a, T> {
    x: Samples<'a, T>,
    mean: Vec<T>,
}

impl<T: Scalar> LineEngine<T> for DataPass<'_, T> {
    fn first(&self, v: &[T]) -> (f64, Vec<T>) {
        let vc: Vec<T> = v.iter().map(|x| x.conj()).collect();
        let kernel = Pass1Kernel {
            mean: &self.mean,
            vc: &vc,
        };
        let mut sum_ya4 = 0.0;
        let mut sum_ax = vec![T::zero(); v.len()];
        for c in map_chunks(&self.x, &kernel) {
            sum_ya4 += c.sum_ya4;
            for (s, a) in sum_ax.iter_mut().zip(&c.sum_ya2_ycx) {
                *s += *a;
            }
        }
        let inv = 1.0 / self.x.len() as f64;
        (sum_ya4 * inv, sum_ax.iter().map(|s| s.scale(inv)).collect())
    }

    fn second(&self, v: &[T], u: &[T]) -> Pass2Sums {
        let vc: Vec<T> = v.iter().map(|x| x.conj()).collect();
        let uc: Vec<T> = u.iter().map(|x| x.conj()).collect();
        let kernel = Pass2Kernel {
            mean: &self.mean,
            vc: &vc,
            uc: &uc,
        };
        let mut s = Pass2Sums::default();
        for c in map_chunks(&self.x, &kernel) {
            s.ga4 += c.ga4;
            s.ga2_r += c.ga2_r;
            s.r2 += c.r2;
            s.ya2_ga2 += c.ya2_ga2;
        }
        let inv = 1.0 / self.x.len() as f64;
        Pass2Sums {
            ga4: s.ga4 * inv,
            ga2_r: s.ga2_r * inv,
            r2: s.r2 * inv,
            ya2_ga2: s.ya2_ga2 * inv,
        }
    }
}

/// Everything fixed during the extraction: engine, moments, thresholds.
struct Problem<'a, T> {
    engine: Box<dyn LineEngine<T> + 'a>,
    mom: Moments<T>,
    tol_s: f64,
    tol2: f64,
    max_iter: usize,
    stop_on_small_gradient: bool,
}

impl<T: Scalar> Problem<'_, T> {
    /// `E{(v^H xc)²}` and `E|v^H xc|²` from the covariance.
    fn second_order(&self, v: &[T]) -> (f64, T) {
        let vc: Vec<T> = v.iter().map(|x| x.conj()).collect();
        let ya2 = dot(v, &self.mom.cov.mul_vec(v)).re();
        let y2 = dot(v, &self.mom.pcov.mul_vec(&vc));
        (ya2, y2)
    }

    /// Iterates one extracting vector `w` (in the space of `Z = L Xc`) to convergence.
    fn extract(
        &self,
        l: &Dense<T>,
        projector: Option<&Dense<T>>,
        mut w: Vec<T>,
        kurtsign: f64,
    ) -> Result<(Vec<T>, usize, Stop)> {
        let eps = f64::EPSILON;
        let project = |v: Vec<T>| match projector {
            Some(p) => p.mul_vec(&v),
            None => v,
        };
        let mut iterations = 0;
        loop {
            iterations += 1;
            // Step 1: y = w^H Z = v^H Xc.
            let v = l.adjoint_mul_vec(&w);
            let vc: Vec<T> = v.iter().map(|x| x.conj()).collect();
            let (ya2, y2) = self.second_order(&v);
            let (ya4, ax) = self.engine.first(&v);
            let mut norm_g = 0.0;
            let mut mu = 0.0;
            let mut g = vec![T::zero(); w.len()];
            if ya2 >= eps {
                // Step 3: gradient, from x-space sums mapped by L.
                let a = l.mul_vec(&ax);
                let b = l.mul_vec(&self.mom.pcov.mul_vec(&vc));
                let c = l.mul_vec(&self.mom.cov.mul_vec(&v));
                g = project(gradient(ya2, y2, ya4, &a, &b, &c));
                norm_g = norm(&g);
                if self.stop_on_small_gradient && norm_g < self.tol_s {
                    return Ok((w, iterations, Stop::Converged));
                }
                if norm_g >= eps {
                    for gi in g.iter_mut() {
                        *gi = gi.scale(1.0 / norm_g);
                    }
                    // Step 4: second pass for the fourth-order moments of the line.
                    let u = l.adjoint_mul_vec(&g);
                    let uc: Vec<T> = u.iter().map(|x| x.conj()).collect();
                    let s = self.engine.second(&v, &u);
                    let cu = self.mom.cov.mul_vec(&u);
                    let pcu = self.mom.pcov.mul_vec(&uc);
                    let line = LineMoments {
                        ya2,
                        y2,
                        ya4,
                        ga2: dot(&u, &cu).re(),
                        g2: dot(&u, &pcu),
                        ga4: s.ga4,
                        yg: dot(&v, &pcu),
                        r: dot(&v, &cu).re(),
                        ga2_r: s.ga2_r,
                        r2: s.r2,
                        ya2_ga2: s.ya2_ga2,
                        // E{|y|² Re(y γ*)} = Re(a^H g): already known from pass 1.
                        ya2_r: dot(&a, &g).re(),
                    };
                    mu = optimal_step(&step_polynomials(&line), kurtsign);
                }
            }
            // Step 5: update.
            let stepped: Vec<T> = w
                .iter()
                .zip(&g)
                .map(|(&wi, &gi)| wi + gi.scale(mu))
                .collect();
            let mut w_new = project(stepped);
            let nw = norm(&w_new);
            if !(nw > 0.0 && nw.is_finite()) {
                return Err(CoreError::invalid(
                    "the extracting vector vanished (it lies in the span of the sources already \
                     extracted); use another w_init",
                ));
            }
            for x in w_new.iter_mut() {
                *x = x.scale(1.0 / nw);
            }
            let th = (1.0 - dot(&w_new, &w).modulus()).abs();
            w = w_new;
            // Step 6.
            let converged = th < self.tol2 || norm_g < self.tol_s || mu == 0.0;
            if converged {
                return Ok((w, iterations, Stop::Converged));
            }
            if iterations >= self.max_iter {
                return Ok((w, iterations, Stop::MaxIter));
            }
        }
    }
}

fn validate_kurtsign(kurtsign: Option<&[f64]>, k: usize) -> Result<Vec<f64>> {
    match kurtsign {
        None => Ok(vec![0.0; k]),
        Some(s) => {
            if s.len() != k {
                return Err(CoreError::invalid(format!(
                    "kurtsign must have one entry per source ({k}), got {}",
                    s.len()
                )));
            }
            if let Some(bad) = s.iter().find(|v| ![-1.0, 0.0, 1.0].contains(*v)) {
                return Err(CoreError::invalid(format!(
                    "kurtsign values must be -1, 0 or +1, got {bad}"
                )));
            }
            Ok(s.to_vec())
        }
    }
}

/// `H = C V (V^H C V)^+` (equal to `Xc S^H (S S^H)^+` with `S = V^H Xc`), pseudo-inverse with the
/// relative cutoff `max(k, k) · eps` like MATLAB's `pinv`.
fn mixing<T: Scalar>(cov: &Dense<T>, v: &Dense<T>) -> Result<Dense<T>> {
    let cv = cov.matmul(v);
    let gram = v.adjoint().matmul(&cv);
    let k = gram.rows;
    let evd = gram
        .to_faer()
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| CoreError::Eigen(format!("{e:?}")))?;
    let s = evd.S().column_vector();
    let u = Dense::from_faer(evd.U());
    let largest = (0..k).map(|i| s[i].re().abs()).fold(0.0, f64::max);
    let cutoff = k as f64 * f64::EPSILON * largest;
    let mut pinv = Dense::zeros(k, k);
    for m in 0..k {
        let d = s[m].re();
        if d.abs() > cutoff && d != 0.0 {
            for i in 0..k {
                for j in 0..k {
                    pinv[(i, j)] += (u[(i, m)] * u[(j, m)].conj()).scale(1.0 / d);
                }
            }
        }
    }
    Ok(cv.matmul(&pinv))
}

/// Asks the kernel to back a large, not yet written output buffer with transparent huge pages:
/// its first write then takes a few hundred page faults instead of one per 4 KiB (measured:
/// 3 × 1e6 float64 written fresh in 2.1 ms instead of 3.4 ms). Only a hint; errors are ignored.
fn advise_huge_pages<T>(buffer: &mut [T]) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 1 << 21;
        let bytes = std::mem::size_of_val(buffer);
        if bytes < 4 * HUGE {
            return;
        }
        let start = (buffer.as_mut_ptr() as usize).div_ceil(HUGE) * HUGE;
        let end = (buffer.as_mut_ptr() as usize + bytes) / HUGE * HUGE;
        if end > start {
            // SAFETY: [start, end) lies inside `buffer`, which we borrow mutably; MADV_HUGEPAGE
            // does not change the contents or the validity of the mapping.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = buffer;
}

/// The separation found from precomputed moments: whitening, extracting vectors (in the whitened
/// space and in x-space) and mixing, without touching the samples.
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
/// (data passes or moment tensor). `xspace_init` (`n × k`, x-space vectors) overrides
/// `opts.w_init` as the starting point: a warm start from an earlier separation.
pub(crate) fn separate<'a, T: Scalar>(
    mom: Moments<T>,
    engine: Box<dyn LineEngine<T> + 'a>,
    len: usize,
    opts: &Options<T>,
    xspace_init: Option<&Dense<T>>,
) -> Result<(Separation<T>, Moments<T>)> {
    mom.reject_constant()?;
    let n = mom.mean.len();
    let k = opts.n_sources.unwrap_or(n);
    if k == 0 || k > n {
        return Err(CoreError::invalid(format!(
            "n_sources must be between 1 and the number of channels ({n}), got {k}"
        )));
    }
    if !opts.tol.is_finite() {
        return Err(CoreError::invalid(format!(
            "tol must be finite (negative disables the termination tests), got {}",
            opts.tol
        )));
    }
    if opts.max_iter == 0 {
        return Err(CoreError::invalid("max_iter must be at least 1"));
    }
    if opts.dimred && opts.deflation != Deflation::Regression {
        return Err(CoreError::invalid(
            "dimred=True needs deflation='regression' (orthogonalization keeps the dimension)",
        ));
    }
    let kurtsign = validate_kurtsign(opts.kurtsign.as_deref(), k)?;
    let whitening = if opts.prewhiten {
        Some(whiten_moments(&mom, Some(k), opts.rcond)?)
    } else {
        None
    };
    let mut l = match &whitening {
        Some(w) => w.matrix.clone(),
        None => Dense::identity(n),
    };
    let dim0 = l.rows;
    // A warm start given in x-space (`y = v^H xc`) becomes `w = B^H v` in the whitened space
    // (`B` the dewhitening), so that `w^H Z` is the same projection of the data.
    let warm: Option<Dense<T>> = match (xspace_init, &whitening) {
        (Some(v), Some(wh)) => Some(wh.dewhitening.adjoint().matmul(v)),
        (Some(v), None) => Some(v.clone()),
        (None, _) => None,
    };
    let w_init = warm.as_ref().or(opts.w_init.as_ref());
    if let Some(w0) = w_init {
        if w0.rows != dim0 || w0.cols != k {
            return Err(CoreError::invalid(format!(
                "w_init must have shape ({dim0}, {k}) (dimension x sources), got ({}, {})",
                w0.rows, w0.cols
            )));
        }
        if !w0.data.iter().all(|v| v.finite()) {
            return Err(CoreError::invalid("w_init contains NaN or inf"));
        }
    }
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
        let nw = norm(&w);
        if nw == 0.0 {
            return Err(CoreError::invalid(format!(
                "w_init column {src} is zero{}; give a nonzero initial vector",
                if dim < dim0 {
                    format!(" in its last {dim} entries (used after dimension reduction)")
                } else {
                    String::new()
                }
            )));
        }
        for x in w.iter_mut() {
            *x = x.scale(1.0 / nw);
        }
        if let Some(p) = &projector {
            w = p.mul_vec(&w);
        }
        let (w, iters, stop) = problem.extract(&l, projector.as_ref(), w, kurtsign[src])?;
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
    let mixing = mixing(&problem.mom.cov, &xspace)?;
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

/// RobustICA of `x` (channels × samples, any strides).
pub fn robustica<T: Scalar>(x: MatRef<'_, T>, opts: &Options<T>) -> Result<Output<T>> {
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
pub fn robustica_into<T: Scalar>(
    x: MatRef<'_, T>,
    opts: &Options<T>,
    sources: &mut [T],
) -> Result<Output<T>> {
    let samples = Samples::new(x);
    let n = samples.channels();
    let tensor = match opts.mode {
        Mode::DataPass => None,
        Mode::Auto if n > AUTO_TENSOR_MAX_CHANNELS => None,
        Mode::Auto => T::tensor_engine(&samples),
        Mode::Moments => Some(T::tensor_engine(&samples).ok_or_else(|| {
            CoreError::invalid(
                "mode='moments' supports real data only; use mode='auto' or 'datapass' for \
                 complex data",
            )
        })?),
    };
    let (mom, engine): (Moments<T>, Box<dyn LineEngine<T>>) = match tensor {
        Some(result) => result?,
        None => {
            let mom = moments(&samples)?;
            let engine = Box::new(DataPass {
                x: samples,
                mean: mom.mean.clone(),
            });
            (mom, engine)
        }
    };
    let len = samples.len();
    let (sep, mom) = separate(mom, engine, len, opts, None)?;
    let k = sep.xspace.cols;
    let vc_rows = sep.xspace.adjoint();
    if sources.len() != k * len {
        return Err(CoreError::invalid(format!(
            "the sources buffer has {} entries, expected {k} x {len}",
            sources.len()
        )));
    }
    advise_huge_pages(sources);
    T::write_sources(&samples, &mom.mean, &vc_rows.data, k, sources);
    Ok(Output {
        sources: Vec::new(),
        n_sources: k,
        samples: len,
        mixing: sep.mixing,
        n_iter: sep.n_iter,
        extracting: sep.extracting,
        converged: sep.converged,
        mean: mom.mean,
        whitening: sep.whitening,
    })
}
