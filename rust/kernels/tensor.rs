//! One pass over the samples accumulating the raw moment sums of the pilot coordinates
//! `z = P (x − m0)` (see `stats::tensor`): the chunk kernels, and the sums they produce.
//!
//! Two kernels, both vectorised across samples with explicit eight-lane vectors (`lanes`), lane
//! sums carried over a whole chunk and reduced once at its end, in a fixed order (thread-count
//! independent):
//! - 2–4 channels: everything in registers. The monomials of degree 1–4 (34 for three
//!   channels) are accumulated in register sweeps of 17 over blocks of 512 samples; the first
//!   sweep loads and centres each 8-sample vector and maps it to pilot coordinates, which it
//!   leaves in an L1-sized stack buffer for the later sweeps over the same block.
//! - other channel counts: sub-blocks of `SUB` samples in cache; the pilot coordinates and pair
//!   products are stored once per sub-block and the third- and fourth-order sums computed as
//!   dense rectangles of dot products in 4 × 4 register tiles.
//!
//! Constant channels are found apart from these kernels (`stats::pilot::constant_channels`).
// Kernels index several per-channel arrays with the same index.
#![allow(clippy::needless_range_loop)]

use crate::data::{chunk_rows, first_non_finite, Buf, ChunkKernel, Loader};
use crate::kernels::monomials::Monomials;
use crate::simd::{self, Isa, Lanes, SimdKernel, LANES};

/// Raw sums of the monomials of `z = P (x − m0)` over a set of samples.
#[derive(Clone, Debug, PartialEq)]
pub struct RawSums {
    pub count: usize,
    pub s1: Vec<f64>,
    pub s2: Vec<f64>,
    pub s3: Vec<f64>,
    pub s4: Vec<f64>,
    /// First non-finite `(channel, sample)`, or `(usize::MAX, _)` for an overflow of the sums.
    pub bad: Option<(usize, usize)>,
}

impl RawSums {
    pub fn zeros(index: &Monomials) -> Self {
        Self {
            count: 0,
            s1: vec![0.0; index.n],
            s2: vec![0.0; index.pairs.len()],
            s3: vec![0.0; index.triples.len()],
            s4: vec![0.0; index.quads.len()],
            bad: None,
        }
    }

    /// Adds the sums of another (disjoint) set of samples; exact merge, fixed order.
    pub fn merge(&mut self, other: &RawSums) {
        if self.bad.is_none() {
            self.bad = other.bad;
        }
        self.count += other.count;
        for (a, b) in [
            (&mut self.s1, &other.s1),
            (&mut self.s2, &other.s2),
            (&mut self.s3, &other.s3),
            (&mut self.s4, &other.s4),
        ] {
            for (x, y) in a.iter_mut().zip(b) {
                *x += *y;
            }
        }
    }
}

/// Samples per sub-block of the accumulation (the block's products stay in L1/L2 cache).
pub const SUB: usize = 128;

/// How the products of one sub-block are grouped into register tiles.
///
/// Every distinct monomial `z_i z_j z_k z_l` (`i ≤ j ≤ k ≤ l`) is the product of the pair rows
/// `p_(i,j)` and `p_(k,l)` with `k ≥ j`. For a fixed `j`, the rows `p_(0,j) … p_(j,j)` all meet
/// the same contiguous run of pairs (those with first index `≥ j`, from `p_(j,j)` to the last):
/// a dense rectangle of dot products. Third-order monomials `p_(i,j) z_k` (`k ≥ j`) form the
/// rectangle of the same rows with `z_j … z_(n−1)`. Rectangles are computed in small register
/// tiles, so each loaded row segment serves several products (the dot products themselves, and
/// so the results, are those of a plain lane-split dot product).
#[derive(Clone, Debug)]
pub struct TilePlan {
    n: usize,
    /// Per `j`: the pair rows `pair(i, j)`, `i = 0..=j`.
    rows: Vec<Vec<usize>>,
    /// Per `j`: the first pair with first index `j` (`pair(j, j)`).
    start: Vec<usize>,
    /// Per `j`: position in `s4` of row `r`, column `c` of the rectangle (`r · cols + c`).
    out4: Vec<Vec<usize>>,
    /// Per `j`: position in `s3` of row `r`, column `k − j`.
    out3: Vec<Vec<usize>>,
}

impl TilePlan {
    pub fn new(index: &Monomials) -> Self {
        let n = index.n;
        let n_pairs = index.pairs.len();
        let mut quad_of = vec![usize::MAX; n_pairs * n_pairs];
        for (q, &(a, b)) in index.quad_pairs.iter().enumerate() {
            quad_of[a * n_pairs + b] = q;
        }
        let (mut rows, mut start, mut out4, mut out3) = (vec![], vec![], vec![], vec![]);
        for j in 0..n {
            let r: Vec<usize> = (0..=j).map(|i| index.pair(i, j)).collect();
            let s = index.pair(j, j);
            let mut o4 = Vec::new();
            let mut o3 = Vec::new();
            for &a in &r {
                let [i, _] = index.pairs[a];
                for b in s..n_pairs {
                    o4.push(quad_of[a * n_pairs + b]);
                }
                for k in j..n {
                    o3.push(index.triple(i, j, k));
                }
            }
            debug_assert!(o4.iter().all(|&q| q != usize::MAX));
            rows.push(r);
            start.push(s);
            out4.push(o4);
            out3.push(o3);
        }
        Self {
            n,
            rows,
            start,
            out4,
            out3,
        }
    }
}

/// One sub-block row (`SUB` samples, zero-padded).
type Row = [f64; SUB];

/// `R × C` lane-split dot products of `rows[ri[r]]` with `cols[c]`, accumulated into the lane
/// accumulators `out[map[r · stride + c]]` (reduced once per chunk).
///
/// # Safety
/// The instruction set of `V` is available.
#[inline(always)]
unsafe fn tile<V: Lanes, const R: usize, const C: usize>(
    rows: &[Row],
    ri: &[usize],
    cols: &[Row],
    out: &mut [[f64; LANES]],
    map: &[usize],
    stride: usize,
) {
    let rr: [*const f64; R] = std::array::from_fn(|r| rows[ri[r]].as_ptr());
    let cc: [*const f64; C] = std::array::from_fn(|c| cols[c].as_ptr());
    let slot: [[usize; C]; R] =
        std::array::from_fn(|r| std::array::from_fn(|c| map[r * stride + c]));
    assert!(slot.iter().flatten().all(|&s| s < out.len()));
    // SAFETY: every row pointer addresses SUB values and offsets stay below SUB; the slots were
    // checked above.
    unsafe {
        // Loops, not closures: a closure would not inherit the caller's instruction set and
        // the intrinsics inside it would become function calls.
        let mut acc = [[V::splat(0.0); C]; R];
        for r in 0..R {
            for c in 0..C {
                acc[r][c] = V::load(out.as_ptr().add(slot[r][c]).cast());
            }
        }
        for o in (0..SUB).step_by(LANES) {
            let mut cv = [V::splat(0.0); C];
            for c in 0..C {
                cv[c] = V::load(cc[c].add(o));
            }
            for r in 0..R {
                let rv = V::load(rr[r].add(o));
                for c in 0..C {
                    acc[r][c] = rv.mul_add(cv[c], acc[r][c]);
                }
            }
        }
        for r in 0..R {
            for c in 0..C {
                acc[r][c].store(out.as_mut_ptr().add(slot[r][c]).cast());
            }
        }
    }
}

/// Largest register tile (rows × columns of accumulators): 4 × 4 needs 16 accumulator and 8
/// operand vectors, within AVX-512's 32 registers.
const TILE_ROWS: usize = 4;
const TILE_COLS: usize = 4;

/// The dense rectangle `rows[ri[..]] × cols[..]`, tile by tile.
///
/// # Safety
/// The instruction set of `V` is available.
#[inline(always)]
unsafe fn rectangle<V: Lanes>(
    rows: &[Row],
    ri: &[usize],
    cols: &[Row],
    out: &mut [[f64; LANES]],
    map: &[usize],
) {
    let stride = cols.len();
    let mut r0 = 0;
    while r0 < ri.len() {
        let nr = (ri.len() - r0).min(TILE_ROWS);
        let mut c0 = 0;
        while c0 < stride {
            let nc = (stride - c0).min(TILE_COLS);
            let (ri, cols, map) = (&ri[r0..], &cols[c0..], &map[r0 * stride + c0..]);
            macro_rules! go {
                ($($r:literal $c:literal),*) => {
                    match (nr, nc) {
                        // SAFETY: forwarded from the caller.
                        $(($r, $c) => unsafe { tile::<V, $r, $c>(rows, ri, cols, out, map, stride) },)*
                        _ => unreachable!("tiles are at most {TILE_ROWS} x {TILE_COLS}"),
                    }
                };
            }
            go!(1 1, 1 2, 1 3, 1 4, 2 1, 2 2, 2 3, 2 4, 3 1, 3 2, 3 3, 3 4, 4 1, 4 2, 4 3, 4 4);
            c0 += nc;
        }
        r0 += nr;
    }
}

/// Adds `row` to the lane accumulator `acc`.
///
/// # Safety
/// The instruction set of `V` is available.
#[inline(always)]
unsafe fn row_sum<V: Lanes>(row: &Row, acc: &mut [f64; LANES]) {
    // SAFETY: offsets stay below SUB; `acc` has LANES entries.
    unsafe {
        let mut a = V::load(acc.as_ptr());
        for o in (0..SUB).step_by(LANES) {
            a = a.add(V::load(row.as_ptr().add(o)));
        }
        a.store(acc.as_mut_ptr());
    }
}

/// Lane accumulators of one chunk: lane `l` sums the samples `≡ l (mod 8)` of the chunk; the
/// monomials of degree 1, 2, 3, 4 one after the other (`s1 ‖ s2 ‖ s3 ‖ s4`).
struct LaneSums {
    acc: Vec<[f64; LANES]>,
    /// Start of `s2`, `s3`, `s4` in `acc`.
    split: [usize; 3],
}

impl LaneSums {
    fn zeros(index: &Monomials) -> Self {
        let s2 = index.n;
        let s3 = s2 + index.pairs.len();
        let s4 = s3 + index.triples.len();
        Self {
            acc: vec![[0.0; LANES]; s4 + index.quads.len()],
            split: [s2, s3, s4],
        }
    }

    /// `(s1, s2, s3, s4)`.
    #[allow(clippy::type_complexity)]
    fn parts(
        &mut self,
    ) -> (
        &mut [[f64; LANES]],
        &mut [[f64; LANES]],
        &mut [[f64; LANES]],
        &mut [[f64; LANES]],
    ) {
        let [a, b, c] = self.split;
        let (s1, rest) = self.acc.split_at_mut(a);
        let (s2, rest) = rest.split_at_mut(b - a);
        let (s3, s4) = rest.split_at_mut(c - b);
        (s1, s2, s3, s4)
    }

    /// The chunk's sums (lanes added in order).
    fn reduce(mut self, count: usize) -> RawSums {
        let r = |v: &[[f64; LANES]]| -> Vec<f64> { v.iter().map(|l| l.iter().sum()).collect() };
        let (s1, s2, s3, s4) = self.parts();
        RawSums {
            count,
            s1: r(s1),
            s2: r(s2),
            s3: r(s3),
            s4: r(s4),
            bad: None,
        }
    }
}

/// Inputs of one sub-block and its scratch.
struct Block<'a> {
    plan: &'a TilePlan,
    pairs: &'a [[usize; 2]],
    pilot_mean: &'a [f64],
    pilot: &'a [f64],
    /// Raw samples of each channel (`len` valid values at each address).
    src: &'a [*const f64],
    /// The samples centred on the pilot mean (zero-padded).
    xb: &'a mut [Row],
    len: usize,
    z: &'a mut [Row],
    p: &'a mut [Row],
}

/// Sums of one sub-block: centring on the pilot mean, `z = P xb`, the
/// pair rows, then every monomial of degree 1–4.
///
/// # Safety
/// The instruction set of `V` is available.
#[inline(always)]
unsafe fn block_sums<V: Lanes>(blk: Block<'_>, sums: &mut LaneSums) {
    let Block {
        plan,
        pairs,
        pilot_mean,
        pilot,
        src,
        xb,
        len,
        z,
        p,
    } = blk;
    let n = plan.n;
    // SAFETY (whole body): offsets stay below SUB; the instruction set is the caller's promise.
    unsafe {
        for (i, row) in xb.iter_mut().enumerate() {
            if len == SUB {
                let m = V::splat(pilot_mean[i]);
                for o in (0..SUB).step_by(LANES) {
                    V::load(src[i].add(o)).sub(m).store(row.as_mut_ptr().add(o));
                }
            } else {
                // The last, partial sub-block of the record.
                for b in 0..len {
                    row[b] = *src[i].add(b) - pilot_mean[i];
                }
                // Zero padding contributes nothing to monomials of degree ≥ 1.
                row[len..].fill(0.0);
            }
        }
        for (i, zr) in z.iter_mut().enumerate() {
            let coef = &pilot[i * n..(i + 1) * n];
            for o in (0..SUB).step_by(LANES) {
                // In channel order: ((0 + c_0 x_0) + c_1 x_1) + …, fused.
                let mut acc = V::splat(0.0);
                for (&c, xr) in coef.iter().zip(xb.iter()) {
                    acc = V::splat(c).mul_add(V::load(xr.as_ptr().add(o)), acc);
                }
                acc.store(zr.as_mut_ptr().add(o));
            }
        }
        for (pr, &[i, j]) in p.iter_mut().zip(pairs) {
            let (zi, zj) = (z[i].as_ptr(), z[j].as_ptr());
            for o in (0..SUB).step_by(LANES) {
                V::load(zi.add(o))
                    .mul(V::load(zj.add(o)))
                    .store(pr.as_mut_ptr().add(o));
            }
        }
        let (s1, s2, s3, s4) = sums.parts();
        for (s, zr) in s1.iter_mut().zip(z.iter()) {
            row_sum::<V>(zr, s);
        }
        for (s, pr) in s2.iter_mut().zip(p.iter()) {
            row_sum::<V>(pr, s);
        }
        let (z, p) = (&*z, &*p);
        for j in 0..n {
            let ri = &plan.rows[j];
            rectangle::<V>(p, ri, &z[j..], s3, &plan.out3[j]);
            rectangle::<V>(p, ri, &p[plan.start[j]..], s4, &plan.out4[j]);
        }
    }
}

/// [`block_sums`] as a kernel of [`simd::dispatch`].
struct BlockSums<'a, 'b> {
    blk: Block<'a>,
    sums: &'b mut LaneSums,
}

impl SimdKernel for BlockSums<'_, '_> {
    type Output = ();
    #[inline(always)]
    unsafe fn run<V: Lanes>(self) {
        // SAFETY: the instruction set of `V` is available (the caller's promise).
        unsafe { block_sums::<V>(self.blk, self.sums) }
    }
}

/// Samples ahead of the current position that are requested from memory early: the arithmetic
/// between two loads is too long for the hardware prefetcher to keep several interleaved channel
/// streams flowing (measured: a third of the time went to waiting for the data).
const PREFETCH_AHEAD: usize = 16 * SUB;

/// Asks for the cache line at `ptr` (a hint: it never faults, whatever the address).
#[inline(always)]
fn prefetch_line(ptr: *const f64) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        // SAFETY: prefetching is a hint without memory access semantics.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(ptr as *const i8) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = ptr;
}

/// Asks for the cache lines of one sub-block `PREFETCH_AHEAD` samples after `ptr`.
#[inline(always)]
fn prefetch_ahead(ptr: *const f64) {
    let ahead = ptr.wrapping_add(PREFETCH_AHEAD);
    for line in (0..SUB).step_by(LANES) {
        prefetch_line(ahead.wrapping_add(line));
    }
}

// ---------------------------------------------------------------------------------------------
// Fixed channel counts (2–4): everything in registers.

/// "No second factor" in [`FixedTables::MONO`] (degree-1 and degree-2 sums).
const ONE: usize = usize::MAX;

/// Accumulators per register sweep over a chunk: with the `n` centred values, the `n` pilot
/// coordinates and the pair products of one 8-sample vector, they fill AVX-512's 32 registers.
const SWEEP: usize = 17;

/// Vectors per block of the register sweeps: the pilot coordinates of a block (at most
/// `Z_BLOCK · 4 · 8` values, 16 KiB) stay in L1 between the sweeps.
const Z_BLOCK: usize = 64;

/// Largest channel count with a register kernel.
pub const MAX_REGISTER_CHANNELS: usize = 4;

/// Compile-time monomial tables for `N` channels (`NP` pairs, `NM` monomials of degree 1–4), in
/// the order of [`Monomials`] (`s1`, `s2`, `s3`, `s4` concatenated). Factor `k < N` is `z_k`,
/// factor `N + q` the pair product `p_q`.
struct FixedTables<const N: usize, const NP: usize, const NM: usize>;

impl<const N: usize, const NP: usize, const NM: usize> FixedTables<N, NP, NM> {
    const PAIRS: [[usize; 2]; NP] = fixed_pairs::<N, NP>();
    const MONO: [[usize; 2]; NM] = fixed_monomials::<N, NP, NM>();
}

const fn fixed_pairs<const N: usize, const NP: usize>() -> [[usize; 2]; NP] {
    let mut out = [[0; 2]; NP];
    let (mut q, mut i) = (0, 0);
    while i < N {
        let mut j = i;
        while j < N {
            out[q] = [i, j];
            q += 1;
            j += 1;
        }
        i += 1;
    }
    assert!(q == NP, "NP must be N (N + 1) / 2");
    out
}

/// Lexicographic position of the pair `(i, j)`, `i ≤ j < n`.
const fn pair_position(n: usize, i: usize, j: usize) -> usize {
    i * n - (i * i - i) / 2 + (j - i)
}

const fn fixed_monomials<const N: usize, const NP: usize, const NM: usize>() -> [[usize; 2]; NM] {
    let mut out = [[0; 2]; NM];
    let mut m = 0;
    let mut k = 0;
    while k < N {
        out[m] = [k, ONE];
        m += 1;
        k += 1;
    }
    let mut q = 0;
    while q < NP {
        out[m] = [N + q, ONE];
        m += 1;
        q += 1;
    }
    let mut i = 0;
    while i < N {
        let mut j = i;
        while j < N {
            let mut k = j;
            while k < N {
                out[m] = [N + pair_position(N, i, j), k];
                m += 1;
                k += 1;
            }
            j += 1;
        }
        i += 1;
    }
    let mut i = 0;
    while i < N {
        let mut j = i;
        while j < N {
            let mut k = j;
            while k < N {
                let mut l = k;
                while l < N {
                    out[m] = [N + pair_position(N, i, j), N + pair_position(N, k, l)];
                    m += 1;
                    l += 1;
                }
                k += 1;
            }
            j += 1;
        }
        i += 1;
    }
    assert!(m == NM, "NM must be the number of monomials of degree 1-4");
    out
}

/// One register sweep (number `S`) over `groups` 8-sample vectors of a chunk, accumulating the
/// monomials `S · NM / sweeps ..` of this sweep. Sweep 0 centres every vector, maps it to pilot
/// coordinates `z` and, when later sweeps follow, leaves `z` in `zbuf` (it also prefetches
/// ahead); later sweeps load `z` from there (3 loads instead of 3 loads, 3 subtractions and 9
/// fused multiply-adds for 3 channels). Every sweep forms the pair products itself.
///
/// # Safety
/// The instruction set of `V` is available; each `src[j]` addresses `groups · 8` values; with later
/// sweeps, `zbuf` has room for `groups · N · 8` values (written by sweep 0 before they read them).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn fixed_sweep<
    V: Lanes,
    const N: usize,
    const NP: usize,
    const NM: usize,
    const S: usize,
>(
    src: &[*const f64; N],
    groups: usize,
    mean: &[f64; N],
    pilot: &[[f64; N]; N],
    acc: &mut [[f64; LANES]],
    zbuf: *mut f64,
    prefetch: bool,
) {
    let sweeps = NM.div_ceil(SWEEP);
    if S >= sweeps {
        return;
    }
    let (m0, m1) = (S * NM / sweeps, (S + 1) * NM / sweeps);
    // SAFETY: the caller's promises; slot indices stay below NM <= acc.len().
    unsafe {
        // Loops, not closures: a closure would not inherit the caller's instruction set and
        // the intrinsics inside it would become function calls.
        let mut a = [V::splat(0.0); SWEEP];
        for g in 0..SWEEP {
            if m0 + g < m1 {
                a[g] = V::load(acc[m0 + g].as_ptr());
            }
        }
        let mut mv = [V::splat(0.0); N];
        let mut pv = [[V::splat(0.0); N]; N];
        for i in 0..N {
            mv[i] = V::splat(mean[i]);
            for j in 0..N {
                pv[i][j] = V::splat(pilot[i][j]);
            }
        }
        for g8 in 0..groups {
            let o = g8 * LANES;
            // Only dereferenced with later sweeps (when `zbuf` is a real buffer).
            let zs = zbuf.wrapping_add(g8 * N * LANES);
            // f = [z ‖ p]: the pilot coordinates, then the pair products.
            let mut f = [V::splat(0.0); 16];
            if S == 0 {
                if prefetch {
                    for j in 0..N {
                        prefetch_line(src[j].wrapping_add(o + PREFETCH_AHEAD));
                    }
                }
                let mut x = [V::splat(0.0); N];
                for j in 0..N {
                    x[j] = V::load(src[j].add(o));
                }
                for j in 0..N {
                    x[j] = x[j].sub(mv[j]);
                }
                // In channel order: ((0 + c_0 x_0) + c_1 x_1) + …, fused.
                for i in 0..N {
                    let mut t = V::splat(0.0);
                    for j in 0..N {
                        t = pv[i][j].mul_add(x[j], t);
                    }
                    f[i] = t;
                }
                if sweeps > 1 {
                    for i in 0..N {
                        f[i].store(zs.add(i * LANES));
                    }
                }
            } else {
                for i in 0..N {
                    f[i] = V::load(zs.add(i * LANES));
                }
            }
            let pairs = &FixedTables::<N, NP, NM>::PAIRS;
            for q in 0..NP {
                let [i, j] = pairs[q];
                f[N + q] = f[i].mul(f[j]);
            }
            // Spelled out slot by slot: as a loop, the compiler kept it rolled and moved the
            // accumulators to memory.
            macro_rules! slots {
                ($($g:literal)*) => {$(
                    if m0 + $g < m1 {
                        let [u, v] = FixedTables::<N, NP, NM>::MONO[m0 + $g];
                        a[$g] = if v == ONE { a[$g].add(f[u]) } else { f[u].mul_add(f[v], a[$g]) };
                    }
                )*};
            }
            slots!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16);
        }
        for g in 0..SWEEP {
            if m0 + g < m1 {
                a[g].store(acc[m0 + g].as_mut_ptr());
            }
        }
    }
}

/// All sweeps of one chunk for `N` channels.
///
/// # Safety
/// As [`fixed_sweep`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn fixed_chunk<V: Lanes, const N: usize, const NP: usize, const NM: usize>(
    src: &[*const f64; N],
    groups: usize,
    mean: &[f64; N],
    pilot: &[[f64; N]; N],
    acc: &mut [[f64; LANES]],
    z: *mut f64,
    prefetch: bool,
) {
    assert!(acc.len() >= NM && NM.div_ceil(SWEEP) <= 5);
    // SAFETY: forwarded.
    unsafe {
        fixed_sweep::<V, N, NP, NM, 0>(src, groups, mean, pilot, acc, z, prefetch);
        fixed_sweep::<V, N, NP, NM, 1>(src, groups, mean, pilot, acc, z, prefetch);
        fixed_sweep::<V, N, NP, NM, 2>(src, groups, mean, pilot, acc, z, prefetch);
        fixed_sweep::<V, N, NP, NM, 3>(src, groups, mean, pilot, acc, z, prefetch);
        fixed_sweep::<V, N, NP, NM, 4>(src, groups, mean, pilot, acc, z, prefetch);
    }
}

/// Accumulates a chunk of `N` channels into `lanes` (flat `s1 ‖ s2 ‖ s3 ‖ s4` lane sums) with
/// the widest instruction set of this CPU; `samples` values per channel from `src`, the last
/// `samples % 8` through a padded copy (padding = the pilot mean, so its centred value is 0).
#[allow(clippy::too_many_arguments)]
fn fixed_dispatch<const N: usize, const NP: usize, const NM: usize>(
    width: Isa,
    src: &[*const f64],
    samples: usize,
    mean: &[f64],
    pilot: &[f64],
    acc: &mut [[f64; LANES]],
) {
    let src: [*const f64; N] = src.try_into().expect("N source rows");
    let mean: [f64; N] = mean.try_into().expect("N means");
    let pilot: [[f64; N]; N] = std::array::from_fn(|i| std::array::from_fn(|j| pilot[i * N + j]));
    let groups = samples / LANES;
    let rest = samples % LANES;
    let mut pad = [[0.0; LANES]; N];
    for j in 0..N {
        pad[j] = [mean[j]; LANES];
        for b in 0..rest {
            // SAFETY: src[j] addresses `samples` values.
            pad[j][b] = unsafe { *src[j].add(groups * LANES + b) };
        }
    }
    let tail: [*const f64; N] = std::array::from_fn(|j| pad[j].as_ptr());
    let job = FixedJob {
        src: &src,
        tail: &tail,
        groups,
        rest,
        mean: &mean,
        pilot: &pilot,
        acc,
    };
    simd::dispatch(width, FixedRun::<N, NP, NM>(job))
}

/// [`fixed_job`] as a kernel of [`simd::dispatch`].
struct FixedRun<'a, const N: usize, const NP: usize, const NM: usize>(FixedJob<'a, N>);

impl<const N: usize, const NP: usize, const NM: usize> SimdKernel for FixedRun<'_, N, NP, NM> {
    type Output = ();
    #[inline(always)]
    unsafe fn run<V: Lanes>(self) {
        // SAFETY: the instruction set of `V` is available (the caller's promise).
        unsafe { fixed_job::<V, N, NP, NM>(self.0) }
    }
}

/// One chunk for [`fixed_dispatch`]: whole vectors from `src`, then the padded `tail`.
struct FixedJob<'a, const N: usize> {
    src: &'a [*const f64; N],
    tail: &'a [*const f64; N],
    groups: usize,
    rest: usize,
    mean: &'a [f64; N],
    pilot: &'a [[f64; N]; N],
    acc: &'a mut [[f64; LANES]],
}

/// # Safety
/// The instruction set of `V` is available; the rows hold what the counts say.
#[inline(always)]
unsafe fn fixed_job<V: Lanes, const N: usize, const NP: usize, const NM: usize>(
    job: FixedJob<'_, N>,
) {
    let FixedJob {
        src,
        tail,
        groups,
        rest,
        mean,
        pilot,
        acc,
    } = job;
    // The pilot coordinates of one block, left by sweep 0 for the later sweeps (on the stack and
    // in L1: no allocation per chunk). The sweeps run block by block, their accumulators
    // continuing across blocks, so every lane adds the same values in the same order as one
    // sweep over the whole chunk would.
    let mut zbuf =
        [std::mem::MaybeUninit::<f64>::uninit(); Z_BLOCK * MAX_REGISTER_CHANNELS * LANES];
    let z = zbuf.as_mut_ptr().cast::<f64>();
    assert!(N <= MAX_REGISTER_CHANNELS);
    // SAFETY: forwarded from the caller; every call covers at most Z_BLOCK vectors, for which
    // `zbuf` has room.
    unsafe {
        let mut g0 = 0;
        while g0 < groups {
            let count = (groups - g0).min(Z_BLOCK);
            let block: [*const f64; N] = std::array::from_fn(|j| src[j].add(g0 * LANES));
            fixed_chunk::<V, N, NP, NM>(&block, count, mean, pilot, acc, z, true);
            g0 += count;
        }
        if rest > 0 {
            fixed_chunk::<V, N, NP, NM>(tail, 1, mean, pilot, acc, z, false);
        }
    }
}

impl TensorKernel<'_> {
    /// The chunk's sums; locates the first non-finite value if there is one.
    fn finish<L: Loader<f64>>(
        &self,
        lanes: LaneSums,
        n: usize,
        data: L,
        t0: usize,
        t1: usize,
    ) -> RawSums {
        let mut sums = lanes.reduce(t1 - t0);
        let finite = sums.s1.iter().chain(&sums.s4).all(|v| v.is_finite());
        if !finite {
            // Locate the culprit (error path only).
            sums.bad = Some(first_non_finite(data, n, t0, t1));
        }
        sums
    }
}

/// Accumulates [`RawSums`] over one chunk.
pub struct TensorKernel<'a> {
    pub index: &'a Monomials,
    pub plan: &'a TilePlan,
    /// Pilot mean `m0`.
    pub pilot_mean: &'a [f64],
    /// Pilot whitening `P`, `n × n` row-major.
    pub pilot: &'a [f64],
}

impl ChunkKernel<f64> for TensorKernel<'_> {
    type Out = RawSums;

    #[inline(always)]
    fn chunk<B: Buf<f64>, L: Loader<f64>>(
        &self,
        n: usize,
        data: L,
        t0: usize,
        t1: usize,
    ) -> RawSums {
        let index = self.index;
        let mut lanes = LaneSums::zeros(index);
        let width = simd::isa();
        if (2..=MAX_REGISTER_CHANNELS).contains(&n) {
            // Whole chunk at once, from the data in place or from a copy of the chunk.
            let len = t1 - t0;
            let mut copy = Vec::new();
            let src = chunk_rows(data, n, t0, t1, &mut copy);
            let acc = &mut lanes.acc;
            let (m, pl) = (self.pilot_mean, self.pilot);
            match n {
                2 => fixed_dispatch::<2, 3, 14>(width, &src, len, m, pl, acc),
                3 => fixed_dispatch::<3, 6, 34>(width, &src, len, m, pl, acc),
                _ => fixed_dispatch::<4, 10, 69>(width, &src, len, m, pl, acc),
            }
            drop(copy);
            return self.finish(lanes, n, data, t0, t1);
        }
        // Fixed-size scratch (one sub-block), never a length-T temporary.
        let mut xb = vec![[0.0; SUB]; n];
        let mut raw = vec![[0.0; SUB]; n];
        let mut src = vec![std::ptr::null::<f64>(); n];
        let mut z = vec![[0.0; SUB]; n];
        let mut p = vec![[0.0; SUB]; index.pairs.len()];
        for t in (t0..t1).step_by(SUB) {
            let len = (t1 - t).min(SUB);
            for i in 0..n {
                // SAFETY: i < n, t < t1 <= len of the view.
                src[i] = match unsafe { data.contiguous(i, t) } {
                    Some(ptr) if len == SUB => {
                        prefetch_ahead(ptr);
                        ptr
                    }
                    _ => {
                        for b in 0..len {
                            // SAFETY: i < n, t + b < t1.
                            raw[i][b] = unsafe { data.load(i, t + b) };
                        }
                        raw[i].as_ptr()
                    }
                };
            }
            let blk = Block {
                plan: self.plan,
                pairs: &index.pairs,
                pilot_mean: self.pilot_mean,
                pilot: self.pilot,
                src: &src,
                xb: &mut xb,
                len,
                z: &mut z,
                p: &mut p,
            };
            simd::dispatch(
                width,
                BlockSums {
                    blk,
                    sums: &mut lanes,
                },
            );
        }
        self.finish(lanes, n, data, t0, t1)
    }
}

/// Lane sums carried from one call to the next: the streaming form of one chunk's accumulation.
///
/// Samples added in consecutive pieces whose lengths are multiples of 8 (only the last piece of
/// a block may be shorter) give the same lane sums, bit for bit, as one pass over all of them:
/// every lane adds the same products in the same order (the zero padding of a short piece or
/// sub-block adds exact zeros). The scratch of the tiled kernel is allocated once, here.
pub(crate) struct LaneAccumulator {
    lanes: LaneSums,
    xb: Vec<Row>,
    z: Vec<Row>,
    p: Vec<Row>,
}

impl LaneAccumulator {
    pub(crate) fn new(index: &Monomials) -> Self {
        let n = index.n;
        let tiled = !(2..=MAX_REGISTER_CHANNELS).contains(&n);
        let rows = |count: usize| vec![[0.0; SUB]; if tiled { count } else { 0 }];
        Self {
            lanes: LaneSums::zeros(index),
            xb: rows(n),
            z: rows(n),
            p: rows(index.pairs.len()),
        }
    }

    /// Adds `samples` samples of every channel from the rows `src` (`src[i]` channel `i`).
    ///
    /// # Safety
    /// Each `src[i]` addresses `samples` readable values; `src.len()` is the kernel's channel
    /// count.
    pub(crate) unsafe fn add(
        &mut self,
        kernel: &TensorKernel<'_>,
        src: &[*const f64],
        samples: usize,
    ) {
        let n = kernel.index.n;
        assert_eq!(src.len(), n);
        if samples == 0 {
            return;
        }
        let width = simd::isa();
        let (m, pl) = (kernel.pilot_mean, kernel.pilot);
        if (2..=MAX_REGISTER_CHANNELS).contains(&n) {
            let acc = &mut self.lanes.acc;
            match n {
                2 => fixed_dispatch::<2, 3, 14>(width, src, samples, m, pl, acc),
                3 => fixed_dispatch::<3, 6, 34>(width, src, samples, m, pl, acc),
                _ => fixed_dispatch::<4, 10, 69>(width, src, samples, m, pl, acc),
            }
            return;
        }
        let mut rows = [std::ptr::null::<f64>(); MAX_STREAM_CHANNELS];
        assert!(n <= MAX_STREAM_CHANNELS);
        let mut t = 0;
        while t < samples {
            let len = (samples - t).min(SUB);
            for i in 0..n {
                // SAFETY: t < samples, within the caller's rows.
                rows[i] = unsafe { src[i].add(t) };
            }
            let blk = Block {
                plan: kernel.plan,
                pairs: &kernel.index.pairs,
                pilot_mean: m,
                pilot: pl,
                src: &rows[..n],
                xb: &mut self.xb,
                len,
                z: &mut self.z,
                p: &mut self.p,
            };
            simd::dispatch(
                width,
                BlockSums {
                    blk,
                    sums: &mut self.lanes,
                },
            );
            t += len;
        }
    }

    /// The sums so far (lanes added in order) into `out`, without allocating.
    pub(crate) fn reduce_into(&self, out: &mut RawSums, count: usize) {
        let [a, b, c] = self.lanes.split;
        let acc = &self.lanes.acc;
        let parts: [(&mut Vec<f64>, &[[f64; LANES]]); 4] = [
            (&mut out.s1, &acc[..a]),
            (&mut out.s2, &acc[a..b]),
            (&mut out.s3, &acc[b..c]),
            (&mut out.s4, &acc[c..]),
        ];
        for (dst, src) in parts {
            for (d, l) in dst.iter_mut().zip(src) {
                *d = l.iter().sum();
            }
        }
        out.count = count;
        out.bad = None;
    }

    /// Back to no samples.
    pub(crate) fn clear(&mut self) {
        self.lanes.acc.iter_mut().for_each(|l| *l = [0.0; LANES]);
    }

    /// The lane accumulators (monomial-major, 8 lanes each), e.g. to save a stream's state.
    pub(crate) fn lanes(&self) -> &[[f64; LANES]] {
        &self.lanes.acc
    }

    /// Restores lane accumulators saved with [`lanes`](Self::lanes); false if the count differs.
    pub(crate) fn set_lanes(&mut self, values: &[f64]) -> bool {
        if values.len() != self.lanes.acc.len() * LANES {
            return false;
        }
        for (l, v) in self.lanes.acc.iter_mut().zip(values.chunks_exact(LANES)) {
            l.copy_from_slice(v);
        }
        true
    }
}

/// Largest channel count of a [`LaneAccumulator`] (its row pointers live on the stack).
pub(crate) const MAX_STREAM_CHANNELS: usize = 64;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::monomials::monomial_count;

    /// The fixed-channel kernels give bit-identical sums with every instruction set this CPU
    /// has, whatever the number of sweeps and the length of the tail (the portable lanes too
    /// when this build has hardware FMA; without it their `mul_add` rounds twice).
    #[test]
    fn fixed_kernels_agree_bitwise_across_instruction_sets() {
        let mut isas = simd::available();
        if !cfg!(any(target_feature = "fma", target_arch = "aarch64")) {
            isas.retain(|&isa| isa != Isa::Portable);
        }
        if isas.len() < 2 {
            return; // nothing to compare on this machine
        }
        for n in 2..=MAX_REGISTER_CHANNELS {
            for len in [5, 8, 1000, 4096, 4093] {
                let x: Vec<f64> = (0..n * len)
                    .map(|k| ((k * 7919) % 1013) as f64 / 101.0 - 4.0 + (k % n) as f64)
                    .collect();
                let src: Vec<*const f64> = (0..n).map(|i| x[i * len..].as_ptr()).collect();
                let mean: Vec<f64> = (0..n).map(|i| 0.5 + i as f64).collect();
                let pilot: Vec<f64> = (0..n * n)
                    .map(|k| {
                        if k % (n + 1) == 0 {
                            1.5
                        } else {
                            0.1 * k as f64
                        }
                    })
                    .collect();
                let monomials = monomial_count(n, 1)
                    + monomial_count(n, 2)
                    + monomial_count(n, 3)
                    + monomial_count(n, 4);
                let run = |width: Isa| {
                    let mut acc = vec![[0.0; LANES]; monomials];
                    match n {
                        2 => fixed_dispatch::<2, 3, 14>(width, &src, len, &mean, &pilot, &mut acc),
                        3 => fixed_dispatch::<3, 6, 34>(width, &src, len, &mean, &pilot, &mut acc),
                        _ => fixed_dispatch::<4, 10, 69>(width, &src, len, &mean, &pilot, &mut acc),
                    }
                    acc
                };
                let expected = run(isas[0]);
                assert!(expected.iter().flatten().all(|v| v.is_finite()));
                assert!(expected.iter().all(|lanes| lanes.iter().any(|v| *v != 0.0)));
                for &width in &isas[1..] {
                    let got = run(width);
                    for (a, b) in got.iter().flatten().zip(expected.iter().flatten()) {
                        assert_eq!(a.to_bits(), b.to_bits(), "n = {n}, len = {len}, {width:?}");
                    }
                }
            }
        }
    }
}
