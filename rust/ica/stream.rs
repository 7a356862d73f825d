//! Online RobustICA: a stream separator whose state is the running moment sums of the batch
//! moment-tensor mode (`moments`), updated block by block.
//!
//! The stream is cut into fixed blocks of `update_every` samples at absolute positions
//! (`[j B, (j + 1) B)`), whatever the chunks it arrives in:
//! - every sample is centred on the pilot mean and added to the lane sums of its block by the
//!   batch accumulation kernels (`kernels::tensor::LaneAccumulator`), in groups of 8 counted from the
//!   block start, so the block sums do not depend on how the stream was cut;
//! - when a block is complete its sums join the memory (all blocks since the last detected
//!   change, an exact ring of the last blocks, or an exponentially weighted sum) and RobustICA
//!   iterates on the memory's moment tensor, warm-started from the previous separation;
//! - the new separating vectors are matched to the previous ones (assignment on their output
//!   correlations, then signs), and the output crossfades to them over the first
//!   `update_every / 4` samples of the next block.
//!
//! The pilot basis comes from the first `min(update_every, 4096)` samples, kept until then.
//! A chunk is checked (finite, bounded) before anything changes, so a bad chunk is rejected
//! whole. Between updates `push` allocates nothing; the block update's buffers (moments,
//! tensor, matching, model and transition, the iterations' vectors) are made with the separator
//! and are not part of its state, so the update allocates only inside the RobustICA run's
//! whitening and result matrices.
// Channel loops index several per-channel arrays with the same index.
#![allow(clippy::needless_range_loop)]
// `!(v <= limit)` is meant: it is true for NaN as well.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::data::{Samples, CHUNK};
use crate::error::{CoreError, Result};
use crate::ica::extraction::Buffers;
use crate::ica::mixing::mixing;
use crate::ica::options::{Checked, Deflation, Mode, Options};
use crate::ica::robustica::separate;
use crate::kernels::monomials::Monomials;
use crate::kernels::tensor::{
    LaneAccumulator, RawSums, TensorKernel, TilePlan, MAX_STREAM_CHANNELS,
};
use crate::linalg::Dense;
use crate::simd::{dispatch, isa, Lanes, SimdKernel};
use crate::stats::pilot::{pilot, Pilot};
use crate::stats::tensor::{from_weighted_sums_into, TensorMoments};
use crate::stats::Moments;
use faer::MatRef;
use std::marker::PhantomData;

/// Samples per piece of a chunk: the centred samples of a piece (`n × PIECE`) stay in L1/L2
/// between the output and the accumulation.
const PIECE: usize = 512;

/// Most blocks a window memory keeps (a ring of block sums, each a few KiB).
const MAX_WINDOW_BLOCKS: usize = 1 << 16;

/// Largest magnitude accepted in a chunk: fourth powers of larger values overflow float64 sums.
pub const MAX_ABS: f64 = 1e75;

/// The sample count that scales the termination tolerance (`tol / sqrt(T)`) stops growing here:
/// beyond it `tol²/(2T)` would fall below the rounding of the iteration's own test.
const TOL_SAMPLES_CAP: usize = 1 << 24;

/// How much of the past the moments remember.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Memory {
    /// Every sample since the start, restarted from the latest block when that block is
    /// inconsistent with the current separation (an abrupt change of the mixing).
    Adaptive,
    /// Exactly the last `samples` samples (a whole number of blocks): a ring of block sums.
    Window(usize),
    /// Sample weights `λ^age`, applied block-wise (each completed block multiplies the earlier
    /// sums by `λ^update_every`); `λ = 1` keeps every sample and never restarts.
    Forgetting(f64),
}

/// Options of a [`StreamSeparator`].
#[derive(Clone, Debug)]
pub struct StreamOptions {
    pub n_channels: usize,
    pub n_sources: Option<usize>,
    pub kurtsign: Option<Vec<f64>>,
    pub deflation: Deflation,
    pub memory: Memory,
    pub update_every: usize,
    pub tol: f64,
    pub max_iter: usize,
}

impl StreamOptions {
    /// Defaults for `n` channels.
    pub fn new(n_channels: usize) -> Self {
        Self {
            n_channels,
            n_sources: None,
            kurtsign: None,
            deflation: Deflation::Orthogonalization,
            memory: Memory::Adaptive,
            update_every: 4096,
            tol: 1e-3,
            max_iter: 200,
        }
    }

    /// The options of the RobustICA run at every update: the moment tensor of the memory,
    /// prewhitened, with the published stop.
    fn ica_options(&self) -> Options<f64> {
        Options {
            n_sources: self.n_sources,
            kurtsign: self.kurtsign.clone(),
            tol: self.tol,
            max_iter: self.max_iter,
            prewhiten: true,
            deflation: self.deflation,
            dimred: false,
            w_init: None,
            stop_on_small_gradient: false,
            rcond: 1e-10,
            mode: Mode::Moments,
        }
    }
}

/// Element type of the chunks and outputs of a stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Elem {
    F32,
    F64,
}

impl Elem {
    pub fn name(self) -> &'static str {
        match self {
            Elem::F32 => "float32",
            Elem::F64 => "float64",
        }
    }
}

/// `$call` with `$p` the address of `(row, t0)` in a type-erased view (`ptr`, `elem`, `rs`,
/// `cs`), typed `*$kind f64` or `*$kind f32` by `elem`: one match, each arm its own
/// monomorphised call. Unsafe: `(row, t0)` must lie inside the view.
macro_rules! at_typed {
    ($view:expr, $kind:tt, $row:expr, $t0:expr, |$p:ident| $call:expr) => {{
        let at = $row as isize * $view.rs + $t0 as isize * $view.cs;
        match $view.elem {
            Elem::F64 => {
                let $p = ($view.ptr as *$kind f64).offset(at);
                $call
            }
            Elem::F32 => {
                let $p = ($view.ptr as *$kind f32).offset(at);
                $call
            }
        }
    }};
}

/// A chunk: `n × len` samples of one element type, any strides, read in place.
#[derive(Clone, Copy)]
pub struct Chunk<'a> {
    ptr: *const u8,
    elem: Elem,
    n: usize,
    len: usize,
    rs: isize,
    cs: isize,
    _borrow: PhantomData<&'a [u8]>,
}

// SAFETY: a read-only view, like a shared borrow of the data.
unsafe impl Send for Chunk<'_> {}
unsafe impl Sync for Chunk<'_> {}

impl<'a> Chunk<'a> {
    pub fn f64(x: MatRef<'a, f64>) -> Self {
        Self::view(
            x.as_ptr().cast(),
            Elem::F64,
            x.nrows(),
            x.ncols(),
            x.row_stride(),
            x.col_stride(),
        )
    }

    pub fn f32(x: MatRef<'a, f32>) -> Self {
        Self::view(
            x.as_ptr().cast(),
            Elem::F32,
            x.nrows(),
            x.ncols(),
            x.row_stride(),
            x.col_stride(),
        )
    }

    fn view(ptr: *const u8, elem: Elem, n: usize, len: usize, rs: isize, cs: isize) -> Self {
        Self {
            ptr,
            elem,
            n,
            len,
            rs,
            cs,
            _borrow: PhantomData,
        }
    }

    pub fn channels(&self) -> usize {
        self.n
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn elem(&self) -> Elem {
        self.elem
    }

    /// Samples `t0..t0 + len` of channel `i` as float64, minus `shift`, into `dst`.
    #[inline(always)]
    fn load_row(&self, i: usize, t0: usize, shift: f64, dst: &mut [f64]) {
        debug_assert!(i < self.n && t0 + dst.len() <= self.len);
        // SAFETY: (i, t0 .. t0 + len) lies inside the viewed array.
        unsafe { at_typed!(self, const, i, t0, |p| load_shifted(p, self.cs, shift, dst)) }
    }

    /// Whether samples `t0..t0 + len` of channel `i` hold a value that is not finite or exceeds
    /// [`MAX_ABS`], read in place.
    #[inline(always)]
    fn row_is_bad(&self, i: usize, t0: usize, len: usize) -> bool {
        debug_assert!(i < self.n && t0 + len <= self.len);
        // SAFETY: (i, t0 .. t0 + len) lies inside the viewed array.
        unsafe { at_typed!(self, const, i, t0, |p| any_bad(p, self.cs, len)) }
    }

    /// Position `(channel, sample)` of the first value (in sample order) that is not finite or
    /// exceeds [`MAX_ABS`] in magnitude, if any.
    #[inline(always)]
    pub fn first_bad(&self) -> Option<(usize, usize)> {
        let mut row = [0.0f64; PIECE];
        let mut t0 = 0;
        while t0 < self.len {
            let len = (self.len - t0).min(PIECE);
            let mut bad = false;
            for i in 0..self.n {
                bad |= self.row_is_bad(i, t0, len);
            }
            if bad {
                for t in t0..t0 + len {
                    for i in 0..self.n {
                        self.load_row(i, t, 0.0, &mut row[..1]);
                        if !(row[0].abs() <= MAX_ABS) {
                            return Some((i, t));
                        }
                    }
                }
            }
            t0 += len;
        }
        None
    }
}

/// An element type of chunks and outputs: float64 or float32, converted to and from float64.
trait StreamElem: Copy {
    fn to_f64(self) -> f64;
    fn from_f64(v: f64) -> Self;
}

impl StreamElem for f64 {
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
}

impl StreamElem for f32 {
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
}

/// `dst[b] = base[b * cs] - shift` in float64.
///
/// # Safety
/// `base` addresses `dst.len()` readable values `cs` elements apart.
#[inline(always)]
unsafe fn load_shifted<T: StreamElem>(base: *const T, cs: isize, shift: f64, dst: &mut [f64]) {
    // SAFETY: the caller's promise.
    unsafe {
        if cs == 1 {
            let src = std::slice::from_raw_parts(base, dst.len());
            for (d, &s) in dst.iter_mut().zip(src) {
                *d = s.to_f64() - shift;
            }
        } else {
            for (b, d) in dst.iter_mut().enumerate() {
                *d = (*base.offset(b as isize * cs)).to_f64() - shift;
            }
        }
    }
}

/// `base[b * cs] = src[b]` in the element type.
///
/// # Safety
/// `base` addresses `src.len()` writable values `cs` elements apart, not aliased.
#[inline(always)]
unsafe fn store_converted<T: StreamElem>(base: *mut T, cs: isize, src: &[f64]) {
    // SAFETY: the caller's promise.
    unsafe {
        if cs == 1 {
            let dst = std::slice::from_raw_parts_mut(base, src.len());
            for (d, &v) in dst.iter_mut().zip(src) {
                *d = T::from_f64(v);
            }
        } else {
            for (b, &v) in src.iter().enumerate() {
                *base.offset(b as isize * cs) = T::from_f64(v);
            }
        }
    }
}

/// True if one of `len` values `cs` elements apart from `base` is NaN, infinite or larger than
/// [`MAX_ABS`] in magnitude (branch-free, so that it vectorises).
///
/// # Safety
/// `base` addresses `len` readable values `cs` elements apart.
#[inline(always)]
unsafe fn any_bad<T: StreamElem>(base: *const T, cs: isize, len: usize) -> bool {
    let mut bad = 0u8;
    // SAFETY: the caller's promise.
    unsafe {
        if cs == 1 {
            for &v in std::slice::from_raw_parts(base, len) {
                bad |= !(v.to_f64().abs() <= MAX_ABS) as u8;
            }
        } else {
            for b in 0..len {
                bad |= !((*base.offset(b as isize * cs)).to_f64().abs() <= MAX_ABS) as u8;
            }
        }
    }
    bad != 0
}

/// Where the sources of a chunk go: `k × len`, one element type, any strides.
pub struct Out<'a> {
    ptr: *mut u8,
    elem: Elem,
    k: usize,
    len: usize,
    rs: isize,
    cs: isize,
    _borrow: PhantomData<&'a mut [u8]>,
}

// SAFETY: an exclusive view, like a mutable borrow of the data.
unsafe impl Send for Out<'_> {}

impl<'a> Out<'a> {
    pub fn f64(y: faer::MatMut<'a, f64>) -> Self {
        let (k, len, rs, cs) = (y.nrows(), y.ncols(), y.row_stride(), y.col_stride());
        Self::view(y.as_ptr_mut().cast(), Elem::F64, k, len, rs, cs)
    }

    pub fn f32(y: faer::MatMut<'a, f32>) -> Self {
        let (k, len, rs, cs) = (y.nrows(), y.ncols(), y.row_stride(), y.col_stride());
        Self::view(y.as_ptr_mut().cast(), Elem::F32, k, len, rs, cs)
    }

    fn view(ptr: *mut u8, elem: Elem, k: usize, len: usize, rs: isize, cs: isize) -> Self {
        Self {
            ptr,
            elem,
            k,
            len,
            rs,
            cs,
            _borrow: PhantomData,
        }
    }

    /// Writes `src` as samples `t0..` of row `r`.
    #[inline(always)]
    fn store_row(&mut self, r: usize, t0: usize, src: &[f64]) {
        debug_assert!(r < self.k && t0 + src.len() <= self.len);
        // SAFETY: (r, t0 .. t0 + len) lies inside the viewed array, which we borrow mutably.
        unsafe { at_typed!(self, mut, r, t0, |p| store_converted(p, self.cs, src)) }
    }

    /// Direct address of row `r` from sample `t0` when the output is contiguous float64.
    #[inline(always)]
    fn direct_row(&mut self, r: usize, t0: usize) -> Option<*mut f64> {
        if self.elem == Elem::F64 && self.cs == 1 {
            // SAFETY: inside the viewed array.
            Some(unsafe { (self.ptr as *mut f64).offset(r as isize * self.rs + t0 as isize) })
        } else {
            None
        }
    }
}

/// The current separation: `y = W (x − m0) − c` with `W` (`k × n`, rows) and the offset
/// `c = W (mean − m0)`, `m0` the pilot mean.
#[derive(Clone, Debug, PartialEq)]
struct Model {
    /// `k × n` separating rows (x-space).
    w: Vec<f64>,
    c: Vec<f64>,
    /// `n × k` extracting vectors (columns), the warm start of the next update.
    xspace: Dense<f64>,
    mean: Vec<f64>,
    cov: Dense<f64>,
}

impl Model {
    fn zeros(n: usize, k: usize) -> Self {
        Self {
            w: vec![0.0; k * n],
            c: vec![0.0; k],
            xspace: Dense::zeros(n, k),
            mean: vec![0.0; n],
            cov: Dense::zeros(n, n),
        }
    }
}

/// The output's transition from one separation to the next over `len` samples from `start`:
/// `y = (W₀ xc − c₀) + α (D xc − d)`, `α = (t − start + 1) / len`.
#[derive(Clone, Debug, PartialEq)]
struct Fade {
    start: u64,
    len: u64,
    w0: Vec<f64>,
    c0: Vec<f64>,
    dw: Vec<f64>,
    dc: Vec<f64>,
}

impl Fade {
    fn zeros(n: usize, k: usize) -> Self {
        Self {
            start: 0,
            len: 1,
            w0: vec![0.0; k * n],
            c0: vec![0.0; k],
            dw: vec![0.0; k * n],
            dc: vec![0.0; k],
        }
    }
}

/// Online RobustICA over a stream of chunks (see the module documentation).
pub struct StreamSeparator {
    opts: StreamOptions,
    k: usize,
    /// The RobustICA options of every update, validated when the separator is made.
    ica: Options<f64>,
    checked: Checked,
    /// The vectors of the update's iterations, and its other buffers.
    buffers: Buffers<f64>,
    scratch: UpdateScratch,
    elem: Elem,
    index: Monomials,
    plan: TilePlan,
    /// The kernels see samples already centred on the pilot mean: their own mean is zero.
    zeros: Vec<f64>,
    pilot: Option<Pilot>,
    pilot_len: usize,
    /// Raw samples (`n × pilot_len`, row-major) until the pilot exists.
    warm: Vec<f64>,
    lanes: LaneAccumulator,
    /// The centred samples of an incomplete group of 8 (`n × 8`).
    pending: Vec<f64>,
    pos: u64,
    block: RawSums,
    /// Adaptive / forgetting memory: the (weighted) sums and their total weight.
    total: RawSums,
    weight: f64,
    /// Window memory: the last blocks' sums, oldest first from `ring_head`.
    ring: Vec<RawSums>,
    ring_head: usize,
    ring_len: usize,
    model: Option<Model>,
    fade: Option<Fade>,
    /// Centred samples of one piece (`n × PIECE`) and one piece of output rows (`k × PIECE`).
    xs: Vec<f64>,
    ys: Vec<f64>,
    tmp: Vec<f64>,
    n_updates: u64,
    n_restarts: u64,
    last_error: Option<String>,
}

/// Wilson–Hilferty approximation of the χ² quantile with `dof` degrees of freedom at `z`
/// standard deviations.
fn chi2_quantile(dof: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * dof);
    dof * (1.0 - a + z * a.sqrt()).powi(3)
}

/// The buffers of [`assignment`] for `k × k` matrices; `perm[r]` is the column given to row `r`.
struct Assignment {
    u: Vec<f64>,
    v: Vec<f64>,
    owner: Vec<usize>,
    way: Vec<usize>,
    minv: Vec<f64>,
    used: Vec<bool>,
    perm: Vec<usize>,
}

impl Assignment {
    fn new(k: usize) -> Self {
        Self {
            u: vec![0.0; k + 1],
            v: vec![0.0; k + 1],
            owner: vec![0; k + 1],
            way: vec![0; k + 1],
            minv: vec![0.0; k + 1],
            used: vec![false; k + 1],
            perm: vec![0; k],
        }
    }
}

/// Maximum-weight assignment on a `k × k` matrix (Hungarian method, `O(k³)`) into `a.perm`.
fn assignment(weight: &[f64], k: usize, a: &mut Assignment) {
    // Minimum cost with cost = −weight, potentials u (rows), v (columns), 1-based internally.
    let inf = f64::INFINITY;
    let cost = |i: usize, j: usize| -weight[(i - 1) * k + (j - 1)];
    let Assignment {
        u,
        v,
        owner,
        way,
        minv,
        used,
        perm,
    } = a;
    u.fill(0.0);
    v.fill(0.0);
    owner.fill(0);
    way.fill(0);
    for i in 1..=k {
        owner[0] = i;
        let mut j0 = 0;
        minv.fill(inf);
        used.fill(false);
        loop {
            used[j0] = true;
            let i0 = owner[j0];
            let mut delta = inf;
            let mut j1 = 0;
            for j in 1..=k {
                if !used[j] {
                    let cur = cost(i0, j) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=k {
                if used[j] {
                    u[owner[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if owner[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            owner[j0] = owner[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    for j in 1..=k {
        perm[owner[j] - 1] = j - 1;
    }
}

impl StreamSeparator {
    pub fn new(opts: StreamOptions, elem: Elem) -> Result<Self> {
        let n = opts.n_channels;
        if n == 0 || n > MAX_STREAM_CHANNELS {
            return Err(CoreError::invalid(format!(
                "n_channels must be between 1 and {MAX_STREAM_CHANNELS}, got {n}"
            )));
        }
        let least = (4 * n).max(16);
        if opts.update_every < least {
            return Err(CoreError::invalid(format!(
                "update_every must be at least {least} samples (4 per channel, 16 at least) for \
                 {n} channels, got {}",
                opts.update_every
            )));
        }
        // The options the stream shares with the batch RobustICA are checked by its validation,
        // with its words.
        let ica = opts.ica_options();
        let checked = ica.validate(n, opts.update_every)?;
        let k = checked.sources;
        let blocks = match opts.memory {
            Memory::Adaptive => 0,
            Memory::Window(w) => {
                if w < opts.update_every || w % opts.update_every != 0 {
                    return Err(CoreError::invalid(format!(
                        "window must be a positive multiple of update_every ({}), got {w}; \
                         e.g. window={}",
                        opts.update_every,
                        w.div_ceil(opts.update_every).max(1) * opts.update_every
                    )));
                }
                let blocks = w / opts.update_every;
                if blocks > MAX_WINDOW_BLOCKS {
                    return Err(CoreError::invalid(format!(
                        "window={w} holds {blocks} blocks of update_every={} samples, at most \
                         {MAX_WINDOW_BLOCKS} are kept (one moment sum each); raise update_every \
                         or use forgetting={} for a memory of about that many samples",
                        opts.update_every,
                        1.0 - 1.0 / w as f64
                    )));
                }
                blocks
            }
            Memory::Forgetting(l) => {
                if !(l > 0.0 && l <= 1.0) {
                    return Err(CoreError::invalid(format!(
                        "forgetting must be a per-sample factor in (0, 1] (e.g. 0.99999: a memory \
                         of about 1e5 samples), got {l}"
                    )));
                }
                0
            }
        };
        let index = Monomials::new(n);
        let plan = TilePlan::new(&index);
        let pilot_len = opts.update_every.min(CHUNK);
        Ok(Self {
            k,
            buffers: Buffers::new(n, checked.dim),
            scratch: UpdateScratch::new(&index, k),
            ica,
            checked,
            elem,
            zeros: vec![0.0; n],
            pilot: None,
            pilot_len,
            warm: vec![0.0; n * pilot_len],
            lanes: LaneAccumulator::new(&index),
            pending: vec![0.0; n * 8],
            pos: 0,
            block: RawSums::zeros(&index),
            total: RawSums::zeros(&index),
            weight: 0.0,
            ring: (0..blocks).map(|_| RawSums::zeros(&index)).collect(),
            ring_head: 0,
            ring_len: 0,
            model: None,
            fade: None,
            xs: vec![0.0; n * PIECE],
            ys: vec![0.0; k * PIECE],
            tmp: vec![0.0; PIECE],
            n_updates: 0,
            n_restarts: 0,
            last_error: None,
            index,
            plan,
            opts,
        })
    }

    pub fn options(&self) -> &StreamOptions {
        &self.opts
    }

    pub fn n_sources(&self) -> usize {
        self.k
    }

    pub fn elem(&self) -> Elem {
        self.elem
    }

    /// Samples pushed so far.
    pub fn n_seen(&self) -> u64 {
        self.pos
    }

    /// Whether the output is a separation (false: NaN until the first update succeeds).
    pub fn ready(&self) -> bool {
        self.model.is_some()
    }

    /// Updates run so far, and how many of them restarted the memory after a change.
    pub fn n_updates(&self) -> u64 {
        self.n_updates
    }

    pub fn n_restarts(&self) -> u64 {
        self.n_restarts
    }

    /// Why the latest update did not produce a separation (None if it did).
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    /// The separating matrix in effect for the next sample (`k × n`, row-major):
    /// `y = W (x − mean)`; None before the first update.
    pub fn separating(&self) -> Option<Vec<f64>> {
        let model = self.model.as_ref()?;
        let (w, _) = self.effective(self.pos, model);
        Some(w)
    }

    /// The separation in effect at absolute sample `t`: `(W, c)` with `y = W (x − m0) − c`.
    fn effective(&self, t: u64, model: &Model) -> (Vec<f64>, Vec<f64>) {
        match &self.fade {
            Some(f) if t < f.start + f.len => {
                let a = ((t + 1).saturating_sub(f.start)) as f64 / f.len as f64;
                let w = f.w0.iter().zip(&f.dw).map(|(w, d)| w + a * d).collect();
                let c = f.c0.iter().zip(&f.dc).map(|(c, d)| c + a * d).collect();
                (w, c)
            }
            _ => (model.w.clone(), model.c.clone()),
        }
    }

    /// The mean removed before separating (`n`), of the latest update.
    pub fn mean(&self) -> Option<Vec<f64>> {
        self.model.as_ref().map(|m| m.mean.clone())
    }

    /// The mixing matrix of the latest update (`n × k`, row-major): the least-squares mixing
    /// of its extracting vectors and covariance, computed when asked for (the updates do not
    /// need it).
    pub fn mixing(&self) -> Option<Vec<f64>> {
        let m = self.model.as_ref()?;
        Some(match mixing(&m.cov, &m.xspace) {
            Ok(h) => h.data,
            Err(_) => vec![f64::NAN; m.xspace.data.len()],
        })
    }

    /// Back to the state of a new separator (same options).
    pub fn reset(&mut self) {
        let fresh = Self::new(self.opts.clone(), self.elem).expect("options were valid");
        *self = fresh;
    }

    /// Checks `x` against this separator (channels, element type, finite and bounded values):
    /// the state is untouched whatever the answer.
    #[inline(always)]
    pub fn check(&self, x: &Chunk<'_>) -> Result<()> {
        let n = self.opts.n_channels;
        if x.channels() != n {
            return Err(CoreError::invalid(format!(
                "chunk has {} channels (rows), this StreamSeparator was made for {n}; chunks are \
                 channels x samples (pass chunk.T for samples x channels data)",
                x.channels()
            )));
        }
        if x.elem() != self.elem {
            return Err(CoreError::InvalidType(format!(
                "chunk has dtype {}, this StreamSeparator was made with dtype={}; convert the \
                 chunk (chunk.astype(np.{})) or make the separator with dtype=np.{}",
                x.elem().name(),
                self.elem.name(),
                self.elem.name(),
                x.elem().name()
            )));
        }
        if let Some((channel, sample)) = x.first_bad() {
            return Err(CoreError::invalid(format!(
                "chunk contains a non-finite or huge value (NaN, inf or |x| > {MAX_ABS:e}) at \
                 channel {channel}, sample {sample} of the chunk; the chunk was rejected and the \
                 stream's state is unchanged: remove or interpolate the bad samples and push \
                 it again"
            )));
        }
        Ok(())
    }

    /// Separates the samples of `x` into `out` (`k × len`) and learns from them.
    ///
    /// The per-sample loops (check, centring, writing the sources) run compiled for the
    /// detected instruction set ([`crate::simd::dispatch`]); they are plain `f64` arithmetic,
    /// so the output does not depend on it.
    pub fn push(&mut self, x: &Chunk<'_>, out: &mut Out<'_>) -> Result<()> {
        dispatch(isa(), PushKernel { sep: self, x, out })
    }

    #[inline(always)]
    fn push_here(&mut self, x: &Chunk<'_>, out: &mut Out<'_>) -> Result<()> {
        self.check(x)?;
        if x.is_empty() {
            return Ok(());
        }
        if out.k != self.k || out.len != x.len() || out.elem != self.elem {
            return Err(CoreError::invalid(format!(
                "out must be a {} array of shape ({}, {}), got {} ({}, {})",
                self.elem.name(),
                self.k,
                x.len(),
                out.elem.name(),
                out.k,
                out.len
            )));
        }
        let b = self.opts.update_every as u64;
        let mut t = 0usize;
        while t < x.len() {
            // Segments end at block ends, at the pilot position and where a transition ends,
            // so that each is processed the same way whatever the chunking.
            let mut end = (self.pos / b + 1) * b;
            if self.pilot.is_none() {
                end = end.min(self.pilot_len as u64);
            }
            if let Some(f) = &self.fade {
                let stop = f.start + f.len;
                if self.pos < stop {
                    end = end.min(stop);
                }
            }
            let take = ((end - self.pos) as usize).min(x.len() - t);
            self.segment(x, t, take, out);
            t += take;
            self.pos += take as u64;
            if self.pilot.is_none() && self.pos == self.pilot_len as u64 {
                self.start_pilot();
            }
            if self.pos.is_multiple_of(b) {
                self.complete_block();
            }
        }
        Ok(())
    }

    /// Samples `t0..t0 + len` of `x` (one segment), piece by piece.
    #[inline(always)]
    fn segment(&mut self, x: &Chunk<'_>, t0: usize, len: usize, out: &mut Out<'_>) {
        let n = self.opts.n_channels;
        let mut done = 0;
        while done < len {
            let m = (len - done).min(PIECE);
            let t = t0 + done;
            let abs = self.pos + done as u64;
            match &self.pilot {
                None => {
                    let at = abs as usize;
                    for i in 0..n {
                        let row = &mut self.warm[i * self.pilot_len..][at..at + m];
                        x.load_row(i, t, 0.0, row);
                    }
                }
                Some(p) => {
                    for i in 0..n {
                        x.load_row(i, t, p.mean[i], &mut self.xs[i * PIECE..i * PIECE + m]);
                    }
                    self.accumulate_piece(abs, m);
                }
            }
            self.output_piece(abs, t, m, out);
            done += m;
        }
    }

    /// Adds the `m` centred samples in `xs` (absolute start `abs`) to the block's lane sums, in
    /// groups of 8 counted from the block start (a group split between chunks waits in
    /// `pending`).
    #[inline(always)]
    fn accumulate_piece(&mut self, abs: u64, m: usize) {
        let n = self.opts.n_channels;
        let b = self.opts.update_every as u64;
        let mut off = ((abs % b) % 8) as usize;
        let kernel = TensorKernel {
            index: &self.index,
            plan: &self.plan,
            pilot_mean: &self.zeros,
            pilot: &self.pilot.as_ref().expect("pilot").whitening.data,
        };
        let xs = &self.xs;
        let mut ptrs = [std::ptr::null::<f64>(); MAX_STREAM_CHANNELS];
        let mut t = 0;
        if off > 0 {
            let fill = (8 - off).min(m);
            for i in 0..n {
                self.pending[i * 8 + off..i * 8 + off + fill]
                    .copy_from_slice(&xs[i * PIECE..i * PIECE + fill]);
            }
            t += fill;
            off += fill;
            if off == 8 {
                for i in 0..n {
                    ptrs[i] = self.pending[i * 8..].as_ptr();
                }
                // SAFETY: each pending row holds 8 values.
                unsafe { self.lanes.add(&kernel, &ptrs[..n], 8) };
            }
        }
        let bulk = (m - t) / 8 * 8;
        if bulk > 0 {
            for i in 0..n {
                ptrs[i] = xs[i * PIECE + t..].as_ptr();
            }
            // SAFETY: each row of the piece has `bulk` values from `t`.
            unsafe { self.lanes.add(&kernel, &ptrs[..n], bulk) };
            t += bulk;
        }
        let rest = m - t;
        if rest > 0 {
            for i in 0..n {
                self.pending[i * 8..i * 8 + rest]
                    .copy_from_slice(&xs[i * PIECE + t..i * PIECE + t + rest]);
            }
        }
    }

    /// Writes the sources of the `m` centred samples in `xs` (absolute start `abs`) to
    /// `out[:, t .. t + m]`; NaN before the first update.
    #[inline(always)]
    fn output_piece(&mut self, abs: u64, t: usize, m: usize, out: &mut Out<'_>) {
        let (n, k) = (self.opts.n_channels, self.k);
        let Some(model) = &self.model else {
            self.ys[..m].fill(f64::NAN);
            for r in 0..k {
                out.store_row(r, t, &self.ys[..m]);
            }
            return;
        };
        let fade = self.fade.as_ref().filter(|f| abs < f.start + f.len);
        for r in 0..k {
            let direct = out.direct_row(r, t);
            let row = &mut self.ys[r * PIECE..r * PIECE + m];
            let dst: &mut [f64] = match direct {
                // SAFETY: a contiguous float64 output row with m values from t, not aliasing
                // the separator's buffers.
                Some(p) => unsafe { std::slice::from_raw_parts_mut(p, m) },
                None => row,
            };
            match fade {
                None => {
                    let w = &model.w[r * n..(r + 1) * n];
                    rows_combination(&self.xs, n, w, model.c[r], dst);
                }
                Some(f) => {
                    let w0 = &f.w0[r * n..(r + 1) * n];
                    let dw = &f.dw[r * n..(r + 1) * n];
                    let tmp = &mut self.tmp[..m];
                    rows_combination(&self.xs, n, w0, f.c0[r], dst);
                    rows_combination(&self.xs, n, dw, f.dc[r], tmp);
                    // α = (t − start + 1) / len per absolute sample.
                    let inv = 1.0 / f.len as f64;
                    let first = (abs + 1 - f.start) as f64;
                    for (b, (d, &e)) in dst.iter_mut().zip(tmp.iter()).enumerate() {
                        let a = ((first + b as f64) * inv).min(1.0);
                        *d += a * e;
                    }
                }
            }
            if direct.is_none() {
                out.store_row(r, t, &self.ys[r * PIECE..r * PIECE + m]);
            }
        }
    }

    /// The warm-up samples are complete: the pilot basis from them, then their sums.
    #[inline(never)]
    fn start_pilot(&mut self) {
        let n = self.opts.n_channels;
        let len = self.pilot_len;
        let view = Samples::new(MatRef::from_row_major_slice(&self.warm, n, len));
        let p = pilot(&view);
        let mean = p.mean.clone();
        self.pilot = Some(p);
        let mut t = 0;
        while t < len {
            let m = (len - t).min(PIECE);
            for i in 0..n {
                let src = &self.warm[i * len + t..i * len + t + m];
                for (d, &v) in self.xs[i * PIECE..i * PIECE + m].iter_mut().zip(src) {
                    *d = v - mean[i];
                }
            }
            self.accumulate_piece(t as u64, m);
            t += m;
        }
        self.warm = Vec::new();
    }

    /// The block that ends at `pos` is complete: its sums join the memory, then an update.
    #[inline(never)]
    fn complete_block(&mut self) {
        let n = self.opts.n_channels;
        let b = self.opts.update_every;
        let rest = b % 8;
        if rest > 0 {
            let kernel = TensorKernel {
                index: &self.index,
                plan: &self.plan,
                pilot_mean: &self.zeros,
                pilot: &self.pilot.as_ref().expect("pilot").whitening.data,
            };
            let mut ptrs = [std::ptr::null::<f64>(); MAX_STREAM_CHANNELS];
            for i in 0..n {
                ptrs[i] = self.pending[i * 8..].as_ptr();
            }
            // SAFETY: each pending row holds 8 values, `rest` of them this block's.
            unsafe { self.lanes.add(&kernel, &ptrs[..n], rest) };
        }
        self.lanes.reduce_into(&mut self.block, b);
        self.lanes.clear();
        let finite = [
            &self.block.s1,
            &self.block.s2,
            &self.block.s3,
            &self.block.s4,
        ]
        .iter()
        .all(|s| s.iter().all(|v| v.is_finite()));
        if !finite {
            self.last_error = Some(
                "a block's moment sums overflowed (the data grew far beyond the scale of the \
                 first samples); the block was left out"
                    .into(),
            );
            return;
        }
        if self.opts.memory == Memory::Adaptive && self.changed() {
            self.weight = 0.0;
            for s in [
                &mut self.total.s1,
                &mut self.total.s2,
                &mut self.total.s3,
                &mut self.total.s4,
            ] {
                s.fill(0.0);
            }
            self.n_restarts += 1;
        }
        match self.opts.memory {
            Memory::Adaptive => {
                merge_scaled(&mut self.total, 1.0, &self.block);
                self.weight += b as f64;
            }
            Memory::Forgetting(l) => {
                let decay = l.powi(b as i32);
                merge_scaled(&mut self.total, decay, &self.block);
                self.weight = self.weight * decay + b as f64;
            }
            Memory::Window(_) => {
                let cap = self.ring.len();
                let slot = (self.ring_head + self.ring_len) % cap;
                copy_sums(&mut self.ring[slot], &self.block);
                if self.ring_len < cap {
                    self.ring_len += 1;
                } else {
                    self.ring_head = (self.ring_head + 1) % cap;
                }
                // Summed afresh, oldest first: exact, no drift from subtracting old blocks.
                for s in [
                    &mut self.total.s1,
                    &mut self.total.s2,
                    &mut self.total.s3,
                    &mut self.total.s4,
                ] {
                    s.fill(0.0);
                }
                for j in 0..self.ring_len {
                    let slot = (self.ring_head + j) % cap;
                    merge_scaled(&mut self.total, 1.0, &self.ring[slot]);
                }
                self.weight = (self.ring_len * b) as f64;
            }
        }
        self.update();
    }

    /// Whether the completed block contradicts the current separation: its outputs correlated
    /// beyond chance (a χ² test on the off-diagonal output correlations, far tail).
    fn changed(&mut self) -> bool {
        let Some(model) = &self.model else {
            return false;
        };
        let k = self.k;
        if k < 2 {
            return false;
        }
        let pilot = self.pilot.as_ref().expect("pilot");
        let s = &mut self.scratch;
        let (mom, tensor) = (&mut s.block_moments, &mut s.block_tensor);
        let count = self.block.count as f64;
        if from_weighted_sums_into(&self.index, pilot, &self.block, count, mom, tensor).is_err() {
            return false;
        }
        let n = self.opts.n_channels;
        // C = (W Cov) W^T, in the order of `Dense::matmul`.
        let (wc, c) = (&mut s.wc, &mut s.kk);
        wc.fill(0.0);
        for i in 0..k {
            for l in 0..n {
                let a = model.w[i * n + l];
                for j in 0..n {
                    wc[i * n + j] += a * mom.cov[(l, j)];
                }
            }
        }
        c.fill(0.0);
        for i in 0..k {
            for l in 0..n {
                let a = wc[i * n + l];
                for j in 0..k {
                    c[i * k + j] += a * model.w[j * n + l];
                }
            }
        }
        let mut stat = 0.0;
        for i in 0..k {
            for j in i + 1..k {
                let r2 = c[i * k + j] * c[i * k + j] / (c[i * k + i] * c[j * k + j]);
                stat += r2;
            }
        }
        stat *= count;
        let dof = (k * (k - 1) / 2) as f64;
        // Far tail (z = 7), doubled: whitened outputs that are not exactly independent have
        // E{y_i² y_j²} somewhat above 1.
        !(stat <= 2.0 * chi2_quantile(dof, 7.0))
    }

    /// RobustICA on the memory's moments, warm-started; matched to the previous separation.
    fn update(&mut self) {
        self.n_updates += 1;
        let pilot = self.pilot.as_ref().expect("pilot");
        let s = &mut self.scratch;
        let mut mom = s
            .moments
            .take()
            .unwrap_or_else(|| moments_for(self.opts.n_channels));
        if let Err(e) = from_weighted_sums_into(
            &self.index,
            pilot,
            &self.total,
            self.weight,
            &mut mom,
            &mut s.tensor,
        ) {
            s.moments = Some(mom);
            self.last_error = Some(e.to_string());
            return;
        }
        let samples = (self.weight.round() as usize).clamp(2, TOL_SAMPLES_CAP);
        let warm = self.model.as_ref().map(|m| &m.xspace);
        let (sep, mom) = match separate(
            mom,
            &s.tensor,
            samples,
            &self.ica,
            &self.checked,
            warm,
            &mut self.buffers,
            false,
        ) {
            Ok(r) => r,
            Err(e) => {
                self.last_error = Some(e.to_string());
                return;
            }
        };
        self.last_error = None;
        let (n, k) = (self.opts.n_channels, self.k);
        let mut xspace = sep.xspace;
        if let Some(old) = &self.model {
            // Output correlations of new source r with old source s: v_r^T C v_s (unit
            // variances), matched by assignment, then signs.
            let (cv, corr) = (&mut s.nk, &mut s.kk);
            // C V_old (n × k), then V_new^T (C V_old) (k × k), in the order of `Dense::matmul`.
            cv.fill(0.0);
            for i in 0..n {
                for l in 0..n {
                    let a = mom.cov[(i, l)];
                    for j in 0..k {
                        cv[i * k + j] += a * old.xspace[(l, j)];
                    }
                }
            }
            corr.fill(0.0);
            for i in 0..k {
                for l in 0..n {
                    let a = xspace[(l, i)];
                    for j in 0..k {
                        corr[i * k + j] += a * cv[l * k + j];
                    }
                }
            }
            for (a, &c) in s.abs.iter_mut().zip(corr.iter()) {
                *a = c.abs();
            }
            assignment(&s.abs, k, &mut s.assign);
            // The matched columns, written in place (`vx` holds the previous ones).
            s.vx.copy_from_slice(&xspace.data);
            for (r, &c) in s.assign.perm.iter().enumerate() {
                let sign = if corr[r * k + c] < 0.0 { -1.0 } else { 1.0 };
                for i in 0..n {
                    xspace[(i, c)] = sign * s.vx[i * k + r];
                }
            }
        }
        let m0 = &pilot.mean;
        // The new model in the buffers of the oldest one (the fade keeps the previous).
        let mut model = s.spare.take().unwrap_or_else(|| Model::zeros(n, k));
        model.c.fill(0.0);
        for r in 0..k {
            for i in 0..n {
                model.w[r * n + i] = xspace[(i, r)];
                model.c[r] += xspace[(i, r)] * (mom.mean[i] - m0[i]);
            }
        }
        model.xspace = xspace;
        model.mean.copy_from_slice(&mom.mean);
        model.cov.data.copy_from_slice(&mom.cov.data);
        s.moments = Some(mom);
        match &self.model {
            Some(old) => {
                let f = self.fade.get_or_insert_with(|| Fade::zeros(n, k));
                f.start = self.pos;
                f.len = (self.opts.update_every as u64 / 4).max(1);
                f.w0.copy_from_slice(&old.w);
                f.c0.copy_from_slice(&old.c);
                for ((d, a), b) in f.dw.iter_mut().zip(&model.w).zip(&old.w) {
                    *d = a - b;
                }
                for ((d, a), b) in f.dc.iter_mut().zip(&model.c).zip(&old.c) {
                    *d = a - b;
                }
            }
            None => self.fade = None,
        }
        s.spare = self.model.replace(model);
    }
}

/// Zeroed first and second moments of `n` channels (an output of `from_weighted_sums_into`).
fn moments_for(n: usize) -> Moments<f64> {
    Moments {
        samples: 0,
        mean: vec![0.0; n],
        cov: Dense::zeros(n, n),
        pcov: Dense::zeros(n, n),
        constant: Vec::new(),
    }
}

/// The buffers of the block update, made with the separator (none of them is part of its
/// state): the update allocates only inside the RobustICA run itself.
struct UpdateScratch {
    /// The memory's moments and tensor (the moments lent to the RobustICA run and returned).
    moments: Option<Moments<f64>>,
    tensor: TensorMoments,
    /// The completed block's, for the change test.
    block_moments: Moments<f64>,
    block_tensor: TensorMoments,
    /// `k × n`, `k × k`, `n × k` products; `|corr|`; the previous columns while matching.
    wc: Vec<f64>,
    kk: Vec<f64>,
    nk: Vec<f64>,
    abs: Vec<f64>,
    vx: Vec<f64>,
    assign: Assignment,
    /// The model before the current one, its buffers reused by the next update.
    spare: Option<Model>,
}

impl UpdateScratch {
    fn new(index: &Monomials, k: usize) -> Self {
        let n = index.n;
        Self {
            moments: Some(moments_for(n)),
            tensor: TensorMoments::zeros(index),
            block_moments: moments_for(n),
            block_tensor: TensorMoments::zeros(index),
            wc: vec![0.0; k * n],
            kk: vec![0.0; k * k],
            nk: vec![0.0; n * k],
            abs: vec![0.0; k * k],
            vx: vec![0.0; n * k],
            assign: Assignment::new(k),
            spare: Some(Model::zeros(n, k)),
        }
    }
}

/// [`StreamSeparator::push`] compiled for one instruction set.
struct PushKernel<'s, 'x, 'o, 'a, 'b> {
    sep: &'s mut StreamSeparator,
    x: &'x Chunk<'a>,
    out: &'o mut Out<'b>,
}

impl SimdKernel for PushKernel<'_, '_, '_, '_, '_> {
    type Output = Result<()>;

    #[inline(always)]
    unsafe fn run<V: Lanes>(self) -> Result<()> {
        self.sep.push_here(self.x, self.out)
    }
}

/// One entry of a saved stream state.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Int(i64),
    Float(f64),
    Array(Vec<f64>),
    Text(String),
    Missing,
}

/// Format version of [`StreamSeparator::state`].
pub const STATE_VERSION: i64 = 1;

fn concat_sums(s: &RawSums) -> Vec<f64> {
    [&s.s1, &s.s2, &s.s3, &s.s4]
        .iter()
        .flat_map(|v| v.iter().copied())
        .collect()
}

fn split_sums(dst: &mut RawSums, values: &[f64]) -> bool {
    let sizes = [dst.s1.len(), dst.s2.len(), dst.s3.len(), dst.s4.len()];
    if values.len() != sizes.iter().sum::<usize>() {
        return false;
    }
    let mut at = 0;
    for (v, len) in [&mut dst.s1, &mut dst.s2, &mut dst.s3, &mut dst.s4]
        .into_iter()
        .zip(sizes)
    {
        v.copy_from_slice(&values[at..at + len]);
        at += len;
    }
    true
}

impl StreamSeparator {
    /// Everything needed to resume the stream elsewhere with bit-identical output.
    pub fn state(&self) -> Vec<(&'static str, Value)> {
        use Value::*;
        let o = &self.opts;
        let (memory, window, forgetting) = match o.memory {
            Memory::Adaptive => ("adaptive", Missing, Missing),
            Memory::Window(w) => ("window", Int(w as i64), Missing),
            Memory::Forgetting(l) => ("forgetting", Missing, Float(l)),
        };
        let opt_array = |v: Option<Vec<f64>>| v.map_or(Missing, Array);
        let mut out = vec![
            ("version", Int(STATE_VERSION)),
            ("n_channels", Int(o.n_channels as i64)),
            ("n_sources", Int(self.k as i64)),
            ("kurtsign", opt_array(o.kurtsign.clone())),
            (
                "deflation",
                Text(
                    match o.deflation {
                        Deflation::Orthogonalization => "orthogonalization",
                        Deflation::Regression => "regression",
                    }
                    .into(),
                ),
            ),
            ("memory", Text(memory.into())),
            ("window", window),
            ("forgetting", forgetting),
            ("update_every", Int(o.update_every as i64)),
            ("tol", Float(o.tol)),
            ("max_iter", Int(o.max_iter as i64)),
            ("dtype", Text(self.elem.name().into())),
            ("n_seen", Int(self.pos as i64)),
            ("n_updates", Int(self.n_updates as i64)),
            ("n_restarts", Int(self.n_restarts as i64)),
            ("last_error", self.last_error.clone().map_or(Missing, Text)),
            (
                "lanes",
                Array(self.lanes.lanes().iter().flatten().copied().collect()),
            ),
            ("pending", Array(self.pending_valid())),
            ("total", Array(concat_sums(&self.total))),
            ("weight", Float(self.weight)),
        ];
        let ring: Vec<f64> = (0..self.ring_len)
            .flat_map(|j| concat_sums(&self.ring[(self.ring_head + j) % self.ring.len()]))
            .collect();
        out.push(("ring", Array(ring)));
        match &self.pilot {
            Some(p) => {
                out.push(("pilot_mean", Array(p.mean.clone())));
                out.push(("pilot_whitening", Array(p.whitening.data.clone())));
                out.push(("pilot_inverse", Array(p.inverse.data.clone())));
                out.push(("warm", Missing));
            }
            None => {
                out.push(("pilot_mean", Missing));
                out.push(("pilot_whitening", Missing));
                out.push(("pilot_inverse", Missing));
                out.push(("warm", Array(self.warm.clone())));
            }
        }
        match &self.model {
            Some(m) => {
                out.push(("model_w", Array(m.w.clone())));
                out.push(("model_c", Array(m.c.clone())));
                out.push(("model_xspace", Array(m.xspace.data.clone())));
                out.push(("model_mixing", Array(self.mixing().expect("model"))));
                out.push(("model_mean", Array(m.mean.clone())));
                out.push(("model_cov", Array(m.cov.data.clone())));
            }
            None => {
                for key in [
                    "model_w",
                    "model_c",
                    "model_xspace",
                    "model_mixing",
                    "model_mean",
                    "model_cov",
                ] {
                    out.push((key, Missing));
                }
            }
        }
        match &self.fade {
            Some(f) => {
                out.push(("fade_start", Int(f.start as i64)));
                out.push(("fade_len", Int(f.len as i64)));
                out.push(("fade_w0", Array(f.w0.clone())));
                out.push(("fade_c0", Array(f.c0.clone())));
                out.push(("fade_dw", Array(f.dw.clone())));
                out.push(("fade_dc", Array(f.dc.clone())));
            }
            None => {
                for key in [
                    "fade_start",
                    "fade_len",
                    "fade_w0",
                    "fade_c0",
                    "fade_dw",
                    "fade_dc",
                ] {
                    out.push((key, Missing));
                }
            }
        }
        out
    }

    /// The pending group with the slots not yet filled in this group zeroed (they hold values
    /// of an earlier group, overwritten before use), so that equal streams save equal states.
    fn pending_valid(&self) -> Vec<f64> {
        let off = ((self.pos % self.opts.update_every as u64) % 8) as usize;
        let mut p = self.pending.clone();
        for (j, v) in p.iter_mut().enumerate() {
            if j % 8 >= off {
                *v = 0.0;
            }
        }
        p
    }

    /// A separator resumed from [`state`](Self::state); `get` looks an entry up by name.
    pub fn from_state(get: &dyn Fn(&str) -> Option<Value>) -> Result<Self> {
        let bad = |what: &str| {
            CoreError::invalid(format!(
                "not a StreamSeparator state (entry {what:?} is missing or malformed); pass a \
                 dict made by StreamSeparator.state_dict()"
            ))
        };
        let int = |key: &str| match get(key) {
            Some(Value::Int(v)) if v >= 0 => Ok(v as u64),
            _ => Err(bad(key)),
        };
        let float = |key: &str| match get(key) {
            Some(Value::Float(v)) => Ok(v),
            Some(Value::Int(v)) => Ok(v as f64),
            _ => Err(bad(key)),
        };
        let text = |key: &str| match get(key) {
            Some(Value::Text(v)) => Ok(v),
            _ => Err(bad(key)),
        };
        let array = |key: &str, len: usize| match get(key) {
            Some(Value::Array(v)) if v.len() == len => Ok(Some(v)),
            Some(Value::Missing) | None => Ok(None),
            _ => Err(bad(key)),
        };
        let version = int("version")?;
        if version != STATE_VERSION as u64 {
            return Err(CoreError::invalid(format!(
                "StreamSeparator state version {version} is not supported (this effprof reads \
                 version {STATE_VERSION})"
            )));
        }
        let n = int("n_channels")? as usize;
        let k = int("n_sources")? as usize;
        let memory = match text("memory")?.as_str() {
            "adaptive" => Memory::Adaptive,
            "window" => Memory::Window(int("window")? as usize),
            "forgetting" => Memory::Forgetting(float("forgetting")?),
            _ => return Err(bad("memory")),
        };
        let opts = StreamOptions {
            n_channels: n,
            n_sources: Some(k),
            kurtsign: array("kurtsign", k)?,
            deflation: text("deflation")?.parse()?,
            memory,
            update_every: int("update_every")? as usize,
            tol: float("tol")?,
            max_iter: int("max_iter")? as usize,
        };
        let elem = match text("dtype")?.as_str() {
            "float32" => Elem::F32,
            "float64" => Elem::F64,
            _ => return Err(bad("dtype")),
        };
        let mut s = Self::new(opts, elem)?;
        s.pos = int("n_seen")?;
        s.n_updates = int("n_updates")?;
        s.n_restarts = int("n_restarts")?;
        s.last_error = match get("last_error") {
            Some(Value::Text(t)) => Some(t),
            _ => None,
        };
        let lanes = array("lanes", s.lanes.lanes().len() * 8)?.ok_or_else(|| bad("lanes"))?;
        s.lanes.set_lanes(&lanes);
        s.pending = array("pending", n * 8)?.ok_or_else(|| bad("pending"))?;
        let monomials = concat_sums(&s.total).len();
        let total = array("total", monomials)?.ok_or_else(|| bad("total"))?;
        split_sums(&mut s.total, &total);
        s.weight = float("weight")?;
        let ring = match get("ring") {
            Some(Value::Array(v)) if v.len() % monomials.max(1) == 0 => v,
            _ => return Err(bad("ring")),
        };
        let blocks = ring.len() / monomials;
        if blocks > s.ring.len() {
            return Err(bad("ring"));
        }
        for (j, part) in ring.chunks_exact(monomials).enumerate() {
            split_sums(&mut s.ring[j], part);
            s.ring[j].count = s.opts.update_every;
        }
        s.ring_len = blocks;
        if let Some(mean) = array("pilot_mean", n)? {
            let whitening =
                array("pilot_whitening", n * n)?.ok_or_else(|| bad("pilot_whitening"))?;
            let inverse = array("pilot_inverse", n * n)?.ok_or_else(|| bad("pilot_inverse"))?;
            s.pilot = Some(Pilot {
                mean,
                whitening: Dense {
                    rows: n,
                    cols: n,
                    data: whitening,
                },
                inverse: Dense {
                    rows: n,
                    cols: n,
                    data: inverse,
                },
                steady: vec![false; n],
            });
            s.warm = Vec::new();
        } else {
            s.warm = array("warm", n * s.pilot_len)?.ok_or_else(|| bad("warm"))?;
        }
        if let Some(w) = array("model_w", k * n)? {
            let dense = |key: &str, rows: usize, cols: usize| -> Result<Dense<f64>> {
                let data = array(key, rows * cols)?.ok_or_else(|| bad(key))?;
                Ok(Dense { rows, cols, data })
            };
            // Saved for readers of the state; it is recomputed from the vectors and covariance.
            dense("model_mixing", n, k)?;
            s.model = Some(Model {
                w,
                c: array("model_c", k)?.ok_or_else(|| bad("model_c"))?,
                xspace: dense("model_xspace", n, k)?,
                mean: array("model_mean", n)?.ok_or_else(|| bad("model_mean"))?,
                cov: dense("model_cov", n, n)?,
            });
        }
        if let Some(w0) = array("fade_w0", k * n)? {
            s.fade = Some(Fade {
                start: int("fade_start")?,
                len: int("fade_len")?.max(1),
                w0,
                c0: array("fade_c0", k)?.ok_or_else(|| bad("fade_c0"))?,
                dw: array("fade_dw", k * n)?.ok_or_else(|| bad("fade_dw"))?,
                dc: array("fade_dc", k)?.ok_or_else(|| bad("fade_dc"))?,
            });
        }
        if s.pilot.is_none() && s.pos > s.pilot_len as u64 || s.model.is_some() && s.pilot.is_none()
        {
            return Err(bad("pilot_mean"));
        }
        Ok(s)
    }
}

/// `dst = λ dst + src` over the sums (count and `bad` untouched).
fn merge_scaled(dst: &mut RawSums, decay: f64, src: &RawSums) {
    for (a, b) in [
        (&mut dst.s1, &src.s1),
        (&mut dst.s2, &src.s2),
        (&mut dst.s3, &src.s3),
        (&mut dst.s4, &src.s4),
    ] {
        for (x, y) in a.iter_mut().zip(b) {
            *x = decay * *x + *y;
        }
    }
}

fn copy_sums(dst: &mut RawSums, src: &RawSums) {
    dst.count = src.count;
    dst.s1.copy_from_slice(&src.s1);
    dst.s2.copy_from_slice(&src.s2);
    dst.s3.copy_from_slice(&src.s3);
    dst.s4.copy_from_slice(&src.s4);
}

/// Samples per tile of [`rows_combination`]: its partial sums stay in vector registers.
const TILE: usize = 8;

/// `dst[b] = Σ_i w[i] xs[i][b] − c` (channels in order), a tile of samples at a time: one pass
/// over `dst`, the same operations in the same order as channel by channel.
#[inline(always)]
fn rows_combination(xs: &[f64], n: usize, w: &[f64], c: f64, dst: &mut [f64]) {
    let m = dst.len();
    let w0 = w[0];
    let mut tiles = dst.chunks_exact_mut(TILE);
    for (j, tile) in (&mut tiles).enumerate() {
        let b = j * TILE;
        let mut d = [0.0f64; TILE];
        for (d, &x) in d.iter_mut().zip(&xs[b..b + TILE]) {
            *d = w0 * x;
        }
        for (&wi, i) in w[1..n].iter().zip(1..) {
            let row = &xs[i * PIECE + b..i * PIECE + b + TILE];
            for (d, &x) in d.iter_mut().zip(row) {
                *d += wi * x;
            }
        }
        for (o, &d) in tile.iter_mut().zip(&d) {
            *o = d - c;
        }
    }
    let start = m / TILE * TILE;
    for (b, o) in tiles.into_remainder().iter_mut().enumerate() {
        let b = start + b;
        let mut d = w0 * xs[b];
        for (&wi, i) in w[1..n].iter().zip(1..) {
            d += wi * xs[i * PIECE + b];
        }
        *o = d - c;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Independent non-Gaussian sources mixed into `n` offset channels, row-major `n × len`.
    fn mixture(n: usize, len: usize, seed: u64) -> Vec<f64> {
        let mut s = seed | 1;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let sources: Vec<f64> = (0..n * len)
            .map(|j| match (j / len) % 3 {
                0 => next() * 3.4,                  // uniform
                1 => (next() * 12.0).round() / 4.0, // discrete
                _ => {
                    let u = next() + 0.5;
                    (-(u.max(1e-12)).ln()) * if next() > 0.0 { 1.0 } else { -1.0 }
                    // Laplace
                }
            })
            .collect();
        let mut x = vec![0.0; n * len];
        for i in 0..n {
            for j in 0..n {
                let a = if i == j {
                    1.0
                } else {
                    0.3 + 0.1 * ((i * 7 + j * 3) % 5) as f64
                };
                for t in 0..len {
                    x[i * len + t] += a * sources[j * len + t];
                }
            }
            for t in 0..len {
                x[i * len + t] += 5.0 + i as f64;
            }
        }
        x
    }

    fn run(sep: &mut StreamSeparator, x: &[f64], n: usize, len: usize, cuts: &[usize]) -> Vec<f64> {
        let k = sep.n_sources();
        let mut y = vec![0.0; k * len];
        let all = MatRef::from_row_major_slice(x, n, len);
        let mut t = 0;
        for &c in cuts.iter().chain(std::iter::once(&len)) {
            let c = c.min(len);
            if c <= t {
                continue;
            }
            let mut part = vec![0.0; k * (c - t)];
            let chunk = Chunk::f64(all.subcols(t, c - t));
            let mut out = Out::f64(faer::MatMut::from_row_major_slice_mut(&mut part, k, c - t));
            sep.push(&chunk, &mut out).unwrap();
            for r in 0..k {
                y[r * len + t..r * len + c].copy_from_slice(&part[r * (c - t)..(r + 1) * (c - t)]);
            }
            t = c;
        }
        y
    }

    fn random_cuts(len: usize, seed: u64, max: usize) -> Vec<usize> {
        let mut s = seed | 1;
        let mut cuts = Vec::new();
        let mut t = 0;
        while t < len {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            t += 1 + (s % max as u64) as usize;
            cuts.push(t);
        }
        cuts
    }

    #[test]
    fn assignment_is_the_best_permutation() {
        let w = [0.1, 0.9, 0.3, 0.8, 0.7, 0.2, 0.5, 0.6, 0.95];
        let mut a3 = Assignment::new(3);
        assignment(&w, 3, &mut a3);
        assert_eq!(a3.perm, vec![1, 0, 2]);
        let w4: Vec<f64> = (0..16).map(|j| ((j * 37) % 11) as f64).collect();
        let mut a4 = Assignment::new(4);
        assignment(&w4, 4, &mut a4);
        // the buffers' earlier contents do not matter
        assignment(&w4, 4, &mut a4);
        let perm = a4.perm.clone();
        let score = |p: &[usize]| {
            p.iter()
                .enumerate()
                .map(|(r, &c)| w4[r * 4 + c])
                .sum::<f64>()
        };
        let mut best = 0.0f64;
        for a in 0..4 {
            for b in 0..4 {
                for c in 0..4 {
                    for d in 0..4 {
                        let p = [a, b, c, d];
                        let mut seen = [false; 4];
                        if p.iter().all(|&v| !std::mem::replace(&mut seen[v], true)) {
                            best = best.max(score(&p));
                        }
                    }
                }
            }
        }
        assert_eq!(score(&perm), best);
    }

    /// The memory's sums equal the direct sums of the pilot coordinates' monomials over the
    /// samples each memory keeps (every sample, the last window, exponential weights).
    #[test]
    fn memory_sums_match_direct_sums() {
        let (n, len, b) = (3, 10 * 256 + 100, 256);
        let x = mixture(n, len, 7);
        for memory in [
            Memory::Forgetting(1.0),
            Memory::Window(3 * b),
            Memory::Forgetting(0.999),
        ] {
            let mut opts = StreamOptions::new(n);
            opts.update_every = b;
            opts.memory = memory;
            let mut sep = StreamSeparator::new(opts, Elem::F64).unwrap();
            run(&mut sep, &x, n, len, &random_cuts(len, 3, 300));
            let p = sep.pilot.as_ref().unwrap();
            let blocks = len / b;
            let index = &sep.index;
            let mut direct = RawSums::zeros(index);
            let mut weight = 0.0;
            for t in 0..blocks * b {
                let block = t / b;
                let w = match memory {
                    Memory::Window(wl) if block < blocks - wl / b => continue,
                    Memory::Forgetting(l) => l.powi(((blocks - 1 - block) * b) as i32),
                    _ => 1.0,
                };
                weight += w;
                let d: Vec<f64> = (0..n).map(|i| x[i * len + t] - p.mean[i]).collect();
                let z = p.whitening.mul_vec(&d);
                for i in 0..n {
                    direct.s1[i] += w * z[i];
                }
                for (q, &[i, j]) in index.pairs.iter().enumerate() {
                    direct.s2[q] += w * z[i] * z[j];
                }
                for (r, &(q, k)) in index.triples.iter().enumerate() {
                    let [i, j] = index.pairs[q];
                    direct.s3[r] += w * z[i] * z[j] * z[k];
                }
                for (r, &[i, j, k, l]) in index.quads.iter().enumerate() {
                    direct.s4[r] += w * z[i] * z[j] * z[k] * z[l];
                }
            }
            assert!((sep.weight - weight).abs() <= 1e-9 * weight, "{memory:?}");
            for (a, b) in concat_sums(&sep.total)
                .iter()
                .zip(concat_sums(&direct).iter())
            {
                assert!(
                    (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                    "{memory:?}: {a} vs {b}"
                );
            }
        }
    }

    /// One sample at a time, random cuts and one piece give the same output and state, bit for
    /// bit (and a resumed state continues identically).
    #[test]
    fn output_and_state_do_not_depend_on_the_chunking() {
        for (n, b) in [(3, 200), (5, 100)] {
            let len = 7 * b + 33;
            let x = mixture(n, len, 11);
            let make = || {
                let mut opts = StreamOptions::new(n);
                opts.update_every = b;
                StreamSeparator::new(opts, Elem::F64).unwrap()
            };
            let mut whole = make();
            let y_whole = run(&mut whole, &x, n, len, &[]);
            assert!(whole.ready());
            for r in 0..n {
                let row = &y_whole[r * len..(r + 1) * len];
                assert!(row[..b].iter().all(|v| v.is_nan()));
                assert!(row[b..].iter().all(|v| v.is_finite()));
            }
            let mut single = make();
            let ones: Vec<usize> = (1..len).collect();
            let y_single = run(&mut single, &x, n, len, &ones);
            let mut random = make();
            let y_random = run(&mut random, &x, n, len, &random_cuts(len, 5, 97));
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&y_whole), bits(&y_single), "n = {n}");
            assert_eq!(bits(&y_whole), bits(&y_random), "n = {n}");
            assert_eq!(whole.state(), single.state());
            // resume half-way from a saved state
            let half = 3 * b + 17;
            let mut a = make();
            let xa: Vec<f64> = (0..n)
                .flat_map(|i| x[i * len..i * len + half].to_vec())
                .collect();
            run(&mut a, &xa, n, half, &[]);
            let saved: std::collections::HashMap<&str, Value> = a.state().into_iter().collect();
            let mut resumed = StreamSeparator::from_state(&|k| saved.get(k).cloned()).unwrap();
            assert_eq!(resumed.state(), a.state());
            let rest = len - half;
            let xb: Vec<f64> = (0..n)
                .flat_map(|i| x[i * len + half..(i + 1) * len].to_vec())
                .collect();
            let y_rest = run(&mut resumed, &xb, n, rest, &[]);
            for r in 0..n {
                assert_eq!(
                    bits(&y_rest[r * rest..(r + 1) * rest]),
                    bits(&y_whole[r * len + half..(r + 1) * len])
                );
            }
        }
    }

    #[test]
    fn a_bad_chunk_changes_nothing() {
        let (n, len) = (3, 3000);
        let mut x = mixture(n, len, 13);
        let mut opts = StreamOptions::new(n);
        opts.update_every = 512;
        let mut sep = StreamSeparator::new(opts, Elem::F64).unwrap();
        run(&mut sep, &x[..], n, len, &[1500]);
        let before = sep.state();
        x[len + 700] = f64::NAN;
        let mut y = vec![0.0; n * len];
        let chunk = Chunk::f64(MatRef::from_row_major_slice(&x, n, len));
        let mut out = Out::f64(faer::MatMut::from_row_major_slice_mut(&mut y, n, len));
        let err = sep.push(&chunk, &mut out).unwrap_err().to_string();
        assert!(err.contains("channel 1, sample 700"), "{err}");
        assert_eq!(sep.state(), before);
        let wrong = Chunk::f64(MatRef::from_row_major_slice(&x[..2 * len], 2, len));
        assert!(sep.push(&wrong, &mut out).is_err());
        assert_eq!(sep.state(), before);
    }

    /// An abrupt change of the mixing is detected and the separation recovers.
    #[test]
    fn an_abrupt_change_restarts_the_memory() {
        let (n, len, b) = (3, 40 * 1024, 1024);
        let x1 = mixture(n, len, 17);
        let mut opts = StreamOptions::new(n);
        opts.update_every = b;
        let mut sep = StreamSeparator::new(opts, Elem::F64).unwrap();
        run(&mut sep, &x1, n, len, &[]);
        assert_eq!(sep.n_restarts(), 0, "no restart on stationary data");
        // the same sources remixed: channels permuted and combined anew
        let mut x2 = vec![0.0; n * len];
        for t in 0..len {
            let (a, b2, c) = (x1[t], x1[len + t], x1[2 * len + t]);
            x2[t] = c - 0.5 * a;
            x2[len + t] = a + 0.8 * b2;
            x2[2 * len + t] = b2 - 0.7 * c;
        }
        run(&mut sep, &x2, n, len, &[]);
        assert!(sep.n_restarts() >= 1);
    }
}
