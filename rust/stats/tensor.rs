//! The moment-tensor formulation of the RobustICA iteration for real data (docs/algorithm.md,
//! "The moment-tensor form").
//!
//! One pass over the samples accumulates the raw moments of orders 1–4 in a well-conditioned
//! pilot basis `z = P (x − m0)` (pilot mean `m0` and pilot whitening `P` from the first chunk),
//! storing only the distinct monomials: `n` first-order, `C(n+1, 2)` second-, `C(n+2, 3)` third-
//! and `C(n+3, 4)` fourth-order ones. The tensor is then re-centred exactly on the sample mean
//! (a translation, which needs the third-order moments), once. Every iteration afterwards
//! contracts the central fourth-order tensor with the extracting vector `v` and the search
//! direction `u`, mapped into the pilot basis (`v_z = Q^T v`, `Q = P^{-1}`): `O(n⁴)` work,
//! independent of the number of samples. The whitening and deflation maps act on these vectors
//! only; the tensor itself is never transformed through an ill-conditioned matrix.
//!
//! Chunk sums are accumulated by the kernels of `kernels::tensor` (vectorised across samples) and
//! merged in chunk order: the result does not depend on the number of threads.
// Monomial loops index several per-channel arrays with the same index.
#![allow(clippy::needless_range_loop)]

use crate::data::{fold_chunks, Samples, CHUNK};
use crate::error::{CoreError, Result};
use crate::kernels::monomials::{multiplicity, Monomials};
use crate::kernels::tensor::{RawSums, TensorKernel, TilePlan};
use crate::kernels::Pass2Sums;
use crate::linalg::Dense;
use crate::stats::moments::{moment_channels, Moments};
use crate::stats::pilot::{constant_channels, pilot, Pilot};

/// The central fourth-order moment tensor of the data in the pilot basis, ready to contract.
#[derive(Clone, Debug)]
pub struct TensorMoments {
    pub n: usize,
    pub quads: Vec<[usize; 4]>,
    /// Multiplicity × `E{zc_i zc_j zc_k zc_l}` per distinct monomial (`zc = z − E{z}`).
    pub weighted: Vec<f64>,
    /// `Q = P^{-1}`: `v_z = Q^T v` maps an x-space vector into the pilot basis.
    pub inverse: Dense<f64>,
}

/// Chunks per parallel pass of [`raw_sums`]: bounds the chunk sums that can wait for merging
/// (normally one or two, when a thread is descheduled more) to `GROUP_CHUNKS · C(n+3, 4)`
/// values, whatever the length of the record.
const GROUP_CHUNKS: usize = 64;

/// Exact raw sums of a whole record (one pass, chunk-parallel, merged in chunk order).
pub fn raw_sums(x: &Samples<'_, f64>, index: &Monomials, pilot: &Pilot) -> Result<RawSums> {
    let plan = TilePlan::new(index);
    let kernel = TensorKernel {
        index,
        plan: &plan,
        pilot_mean: &pilot.mean,
        pilot: &pilot.whitening.data,
    };
    let mut total = RawSums::zeros(index);
    let group = GROUP_CHUNKS * CHUNK;
    for start in (0..x.len()).step_by(group) {
        // Groups start on chunk boundaries: the same chunks, merged in the same order.
        let part = x.columns(start, (start + group).min(x.len()));
        // Merged as they come in: only chunk sums finished ahead of an earlier chunk wait.
        fold_chunks(&part, &kernel, |mut c: RawSums| {
            if let Some((_, sample)) = c.bad.as_mut() {
                *sample += start; // positions are relative to the group
            }
            total.merge(&c);
        });
    }
    if let Some((channel, sample)) = total.bad {
        return Err(if channel == usize::MAX {
            CoreError::Overflow
        } else {
            CoreError::NonFinite { channel, sample }
        });
    }
    Ok(total)
}

/// Mean, covariance (x-space) and central fourth-order tensor (pilot basis) in one pass.
pub fn tensor_moments(x: &Samples<'_, f64>) -> Result<(Moments<f64>, TensorMoments)> {
    let n = moment_channels(x)?;
    let index = Monomials::new(n);
    let pilot = pilot(x);
    let sums = raw_sums(x, &index, &pilot)?;
    let constant = constant_channels(x, &pilot);
    from_raw_sums(&index, &pilot, &sums, constant)
}

/// Re-centres raw pilot-basis sums on the sample mean and maps the first two moments to x-space
/// (`constant`: the constant channels, from [`constant_channels`]).
pub fn from_raw_sums(
    index: &Monomials,
    pilot: &Pilot,
    sums: &RawSums,
    constant: Vec<usize>,
) -> Result<(Moments<f64>, TensorMoments)> {
    from_weighted_sums(index, pilot, sums, sums.count as f64, constant)
}

/// [`from_raw_sums`] for sums whose samples carry weights (exponential forgetting): `weight` is
/// the total weight, which takes the place of the sample count.
pub fn from_weighted_sums(
    index: &Monomials,
    pilot: &Pilot,
    sums: &RawSums,
    weight: f64,
    constant: Vec<usize>,
) -> Result<(Moments<f64>, TensorMoments)> {
    let n = index.n;
    let mut mom = Moments {
        samples: 0,
        mean: vec![0.0; n],
        cov: Dense::zeros(n, n),
        pcov: Dense::zeros(n, n),
        constant,
    };
    let mut tensor = TensorMoments::zeros(index);
    from_weighted_sums_into(index, pilot, sums, weight, &mut mom, &mut tensor)?;
    Ok((mom, tensor))
}

/// [`from_weighted_sums`] into moments and a tensor made for `index` (by
/// [`TensorMoments::zeros`]), without allocating; `mom.constant` is left as it is. On error
/// the outputs hold partial values.
pub fn from_weighted_sums_into(
    index: &Monomials,
    pilot: &Pilot,
    sums: &RawSums,
    weight: f64,
    mom: &mut Moments<f64>,
    tensor: &mut TensorMoments,
) -> Result<()> {
    let n = index.n;
    let inv = 1.0 / weight;
    let mu = |i: usize| sums.s1[i] * inv;
    let pair = |i: usize, j: usize| sums.s2[index.pair(i, j)] * inv;
    let triple = |i: usize, j: usize, k: usize| sums.s3[index.triple(i, j, k)] * inv;
    // E{∏(z_t − μ_t)} = E4 − Σ μ E3 + Σ μμ E2 − 3 μμμμ (with E{z} = μ).
    for ((q, &s4), out) in index.quads.iter().zip(&sums.s4).zip(&mut tensor.weighted) {
        let [i, j, k, l] = *q;
        let (a, b, c, d) = (mu(i), mu(j), mu(k), mu(l));
        let central = s4 * inv
            - (a * triple(j, k, l)
                + b * triple(i, k, l)
                + c * triple(i, j, l)
                + d * triple(i, j, k))
            + (a * b * pair(k, l)
                + a * c * pair(j, l)
                + a * d * pair(j, k)
                + b * c * pair(i, l)
                + b * d * pair(i, k)
                + c * d * pair(i, j))
            - 3.0 * a * b * c * d;
        *out = multiplicity(q) * central;
    }
    let q = &pilot.inverse;
    // cov = Q M Q^T (M the central second moments), symmetrised; `pcov` holds M, then Q M.
    for i in 0..n {
        for j in 0..n {
            mom.pcov[(i, j)] = pair(i, j) - mu(i) * mu(j);
        }
    }
    // Q M, in the order of `Dense::matmul`.
    mom.cov.data.fill(0.0);
    for i in 0..n {
        for l in 0..n {
            let a = q[(i, l)];
            for j in 0..n {
                mom.cov[(i, j)] += a * mom.pcov[(l, j)];
            }
        }
    }
    // (Q M) Q^T, the same order.
    mom.pcov.data.fill(0.0);
    for i in 0..n {
        for l in 0..n {
            let a = mom.cov[(i, l)];
            for j in 0..n {
                mom.pcov[(i, j)] += a * q[(j, l)];
            }
        }
    }
    for i in 0..n {
        for j in 0..n {
            mom.cov[(i, j)] = 0.5 * (mom.pcov[(i, j)] + mom.pcov[(j, i)]);
        }
    }
    mom.pcov.data.copy_from_slice(&mom.cov.data);
    for i in 0..n {
        let row = &q.data[i * n..(i + 1) * n];
        let shift = row
            .iter()
            .enumerate()
            .fold(0.0, |acc, (j, &qij)| acc + qij * mu(j));
        mom.mean[i] = pilot.mean[i] + shift;
    }
    tensor.inverse.data.copy_from_slice(&q.data);
    mom.samples = weight.round() as usize;
    if !mom
        .cov
        .data
        .iter()
        .chain(&mom.mean)
        .chain(&tensor.weighted)
        .all(|v| v.is_finite())
    {
        return Err(CoreError::Overflow);
    }
    Ok(())
}

impl TensorMoments {
    /// A tensor of zeros for the monomials of `index` (an output of
    /// [`from_weighted_sums_into`]).
    pub fn zeros(index: &Monomials) -> Self {
        let n = index.n;
        Self {
            n,
            quads: index.quads.clone(),
            weighted: vec![0.0; index.quads.len()],
            inverse: Dense::zeros(n, n),
        }
    }
}

/// Channels up to which the contractions keep their pilot-basis vectors on the stack.
const STACK_CHANNELS: usize = 64;

/// `f` with two zeroed buffers of `n` values: on the stack up to [`STACK_CHANNELS`].
#[inline(always)]
fn with_two<R>(n: usize, f: impl FnOnce(&mut [f64], &mut [f64]) -> R) -> R {
    let mut stack = [0.0f64; 2 * STACK_CHANNELS];
    let mut heap = Vec::new();
    let buf = if n <= STACK_CHANNELS {
        &mut stack[..2 * n]
    } else {
        heap.resize(2 * n, 0.0);
        &mut heap[..]
    };
    let (a, b) = buf.split_at_mut(n);
    f(a, b)
}

impl TensorMoments {
    /// `E|y|⁴` and `E{|y|² y* (x − mean)}` for `y = v^T (x − mean)` (x-space `v`).
    #[cfg(test)]
    pub fn first(&self, v: &[f64]) -> (f64, Vec<f64>) {
        let mut a = vec![0.0; self.n];
        let ya4 = self.first_into(v, &mut a);
        (ya4, a)
    }

    /// `E|y|⁴`, and `E{|y|² y* (x − mean)}` into `ax` (no allocation up to 64 channels).
    pub fn first_into(&self, v: &[f64], ax: &mut [f64]) -> f64 {
        with_two(self.n, |vz, a| {
            // v_z = Q^T v
            self.inverse.adjoint_mul_vec_into(v, vz);
            let ya4 = self.contract_first(vz, a);
            // E{y³ x_c} = Q E{y³ z_c}.
            self.inverse.mul_vec_into(a, ax);
            ya4
        })
    }

    fn contract_first(&self, v: &[f64], a: &mut [f64]) -> f64 {
        let mut ya4 = 0.0;
        for (q, &w) in self.quads.iter().zip(&self.weighted) {
            let [i, j, k, l] = *q;
            let ij = v[i] * v[j];
            let kl = v[k] * v[l];
            ya4 += w * ij * kl;
            // ∂(v_i v_j v_k v_l)/∂v_m, one term per position; E{y³ z} = ∂E{y⁴}/∂v / 4.
            let wkl = 0.25 * w * kl;
            let wij = 0.25 * w * ij;
            a[i] += wkl * v[j];
            a[j] += wkl * v[i];
            a[k] += wij * v[l];
            a[l] += wij * v[k];
        }
        ya4
    }

    /// Means of `|γ|⁴`, `|γ|² r`, `r²` and `|y|² |γ|²` with `r = y γ`, `γ = u^T (x − mean)`.
    pub fn second(&self, v: &[f64], u: &[f64]) -> Pass2Sums {
        with_two(self.n, |vz, uz| {
            self.inverse.adjoint_mul_vec_into(v, vz);
            self.inverse.adjoint_mul_vec_into(u, uz);
            self.contract_second(vz, uz)
        })
    }

    fn contract_second(&self, v: &[f64], u: &[f64]) -> Pass2Sums {
        // Coefficients c_p of E{(y + s γ)⁴} = Σ_p s^p C(4, p) E{y^(4−p) γ^p}.
        let mut c = [0.0; 5];
        for (q, &w) in self.quads.iter().zip(&self.weighted) {
            let [i, j, k, l] = *q;
            let lo = [v[i] * v[j], v[i] * u[j] + u[i] * v[j], u[i] * u[j]];
            let hi = [v[k] * v[l], v[k] * u[l] + u[k] * v[l], u[k] * u[l]];
            c[0] += w * lo[0] * hi[0];
            c[1] += w * (lo[0] * hi[1] + lo[1] * hi[0]);
            c[2] += w * (lo[0] * hi[2] + lo[1] * hi[1] + lo[2] * hi[0]);
            c[3] += w * (lo[1] * hi[2] + lo[2] * hi[1]);
            c[4] += w * lo[2] * hi[2];
        }
        let y2g2 = c[2] / 6.0;
        Pass2Sums {
            ga4: c[4],
            ga2_r: c[3] / 4.0,
            r2: y2g2,
            ya2_ga2: y2g2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::monomials::monomial_count;
    use faer::MatRef;

    fn data(n: usize, len: usize) -> Vec<f64> {
        let mut s = 0x1234_5678_9abc_def0u64;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        // Correlated, offset channels with a non-Gaussian shape.
        let base: Vec<f64> = (0..n * len).map(|_| next().powi(3) + next()).collect();
        let mut x = vec![0.0; n * len];
        for i in 0..n {
            for t in 0..len {
                let mut v = 10.0 + i as f64;
                for j in 0..=i {
                    v += (1.0 + 0.3 * j as f64) * base[j * len + t];
                }
                x[i * len + t] = v;
            }
        }
        x
    }

    #[test]
    fn monomial_counts_are_binomial() {
        for n in 1..7 {
            let m = Monomials::new(n);
            assert_eq!(m.pairs.len(), monomial_count(n, 2));
            assert_eq!(m.triples.len(), monomial_count(n, 3));
            assert_eq!(m.quads.len(), monomial_count(n, 4));
            let total: f64 = m.quads.iter().map(multiplicity).sum();
            assert_eq!(total, (n * n * n * n) as f64);
        }
        assert_eq!(monomial_count(3, 4), 15);
    }

    #[test]
    fn accumulation_matches_naive_sums() {
        // Register kernels (n = 2..4), tiled kernels (other n); rows in place, a strided copy
        // (column-major storage) and a last chunk that is not a multiple of 8 samples.
        for n in [1, 2, 3, 4, 5, 9] {
            for column_major in [false, true] {
                let len = 3 * CHUNK + 77;
                let x = data(n, len);
                let stored: Vec<f64> = if column_major {
                    (0..n * len).map(|k| x[(k % n) * len + k / n]).collect()
                } else {
                    x.clone()
                };
                let view = if column_major {
                    MatRef::from_column_major_slice(&stored, n, len)
                } else {
                    MatRef::from_row_major_slice(&stored, n, len)
                };
                check_against_naive(n, len, &x, &Samples::new(view));
            }
        }
    }

    fn check_against_naive(n: usize, len: usize, x: &[f64], view: &Samples<'_, f64>) {
        let index = Monomials::new(n);
        let p = pilot(view);
        let sums = raw_sums(view, &index, &p).unwrap();
        let mut naive = RawSums::zeros(&index);
        naive.count = len;
        for t in 0..len {
            let d: Vec<f64> = (0..n).map(|i| x[i * len + t] - p.mean[i]).collect();
            let z = p.whitening.mul_vec(&d);
            for i in 0..n {
                naive.s1[i] += z[i];
            }
            for (q, &[i, j]) in index.pairs.iter().enumerate() {
                naive.s2[q] += z[i] * z[j];
            }
            for (r, &(q, k)) in index.triples.iter().enumerate() {
                let [i, j] = index.pairs[q];
                naive.s3[r] += z[i] * z[j] * z[k];
            }
            for (r, &[i, j, k, l]) in index.quads.iter().enumerate() {
                naive.s4[r] += z[i] * z[j] * z[k] * z[l];
            }
        }
        assert_eq!(sums.count, naive.count);
        for (a, b) in [
            (&sums.s1, &naive.s1),
            (&sums.s2, &naive.s2),
            (&sums.s3, &naive.s3),
            (&sums.s4, &naive.s4),
        ] {
            for (u, w) in a.iter().zip(b) {
                assert!(
                    (u - w).abs() <= 1e-9 * (1.0 + w.abs()),
                    "n = {n}: {u} vs {w}"
                );
            }
        }
    }

    #[test]
    fn constant_channels_are_exactly_those_with_one_value() {
        // Steady over the pilot chunk but varying later (by one ulp, late in the record), steady
        // throughout, and a short record (pilot chunk = whole record); 3 channels use the
        // fixed-channel kernel, 6 the tiled one.
        for n in [3, 6] {
            for len in [CHUNK / 2, 3 * CHUNK + 77] {
                let mut x = data(n, len);
                x[len..2 * len].fill(2.5);
                x[2 * len..3 * len].fill(-1.0);
                x[2 * len + len - 3] = f64::from_bits((-1.0f64).to_bits() + 1);
                let view = Samples::new(MatRef::from_row_major_slice(&x, n, len));
                let (mom, _) = tensor_moments(&view).unwrap();
                assert_eq!(mom.constant, vec![1], "n = {n}, len = {len}");
                let p = pilot(&view);
                // channel 2 differs in sample len - 3: within the pilot chunk only if len < CHUNK
                assert_eq!(
                    p.steady,
                    [false, true, len > CHUNK, false, false, false][..n]
                );
            }
        }
    }

    #[test]
    fn merging_chunk_sums_equals_one_pass() {
        let (n, len) = (4, 2 * CHUNK + 500);
        let x = data(n, len);
        let index = Monomials::new(n);
        let whole = Samples::new(MatRef::from_row_major_slice(&x, n, len));
        let p = pilot(&whole);
        let all = raw_sums(&whole, &index, &p).unwrap();
        // The same samples as two records (split at a chunk boundary) merged.
        let split = CHUNK;
        let left = MatRef::from_row_major_slice(&x, n, len).subcols(0, split);
        let right = MatRef::from_row_major_slice(&x, n, len).subcols(split, len - split);
        let mut merged = raw_sums(&Samples::new(left), &index, &p).unwrap();
        merged.merge(&raw_sums(&Samples::new(right), &index, &p).unwrap());
        assert_eq!(merged.count, all.count);
        for (a, b) in [
            (&merged.s4, &all.s4),
            (&merged.s3, &all.s3),
            (&merged.s1, &all.s1),
        ] {
            for (u, w) in a.iter().zip(b) {
                assert!((u - w).abs() <= 1e-10 * (1.0 + w.abs()), "{u} vs {w}");
            }
        }
    }

    #[test]
    fn central_moments_and_contractions_match_direct_computation() {
        let (n, len) = (3, 20_000);
        let x = data(n, len);
        let view = Samples::new(MatRef::from_row_major_slice(&x, n, len));
        let (mom, tensor) = tensor_moments(&view).unwrap();
        let direct = crate::stats::moments::moments(&view).unwrap();
        for i in 0..n {
            assert!((mom.mean[i] - direct.mean[i]).abs() < 1e-12 * (1.0 + direct.mean[i].abs()));
        }
        for (a, b) in mom.cov.data.iter().zip(&direct.cov.data) {
            assert!((a - b).abs() < 1e-11 * (1.0 + b.abs()), "{a} vs {b}");
        }
        let v = [0.3, -1.1, 0.7];
        let u = [-0.5, 0.2, 0.9];
        let (mut ya4, mut a) = (0.0, vec![0.0; n]);
        let mut s = Pass2Sums::default();
        for t in 0..len {
            let xc: Vec<f64> = (0..n).map(|i| x[i * len + t] - direct.mean[i]).collect();
            let y: f64 = (0..n).map(|i| v[i] * xc[i]).sum();
            let g: f64 = (0..n).map(|i| u[i] * xc[i]).sum();
            ya4 += y.powi(4);
            for i in 0..n {
                a[i] += y.powi(3) * xc[i];
            }
            s.ga4 += g.powi(4);
            s.ga2_r += g.powi(3) * y;
            s.r2 += (y * g).powi(2);
        }
        let inv = 1.0 / len as f64;
        let (t_ya4, t_a) = tensor.first(&v);
        let close = |p: f64, q: f64| (p - q).abs() <= 1e-10 * (1.0 + q.abs());
        assert!(close(t_ya4, ya4 * inv), "{t_ya4} vs {}", ya4 * inv);
        for i in 0..n {
            assert!(close(t_a[i], a[i] * inv), "{} vs {}", t_a[i], a[i] * inv);
        }
        let t_s = tensor.second(&v, &u);
        assert!(close(t_s.ga4, s.ga4 * inv));
        assert!(close(t_s.ga2_r, s.ga2_r * inv));
        assert!(close(t_s.r2, s.r2 * inv));
        assert_eq!(t_s.r2, t_s.ya2_ga2);
    }

    #[test]
    fn non_finite_values_are_located() {
        // beyond the first group of chunks, so that positions are made absolute
        let (n, len) = (3, (GROUP_CHUNKS + 2) * CHUNK);
        let mut x = data(n, len);
        let at = (GROUP_CHUNKS + 1) * CHUNK + 5;
        x[2 * len + at] = f64::NAN;
        let view = Samples::new(MatRef::from_row_major_slice(&x, n, len));
        let err = tensor_moments(&view).unwrap_err();
        assert_eq!(
            err,
            CoreError::NonFinite {
                channel: 2,
                sample: at
            }
        );
    }
}
