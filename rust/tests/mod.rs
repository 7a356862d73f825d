//! Unit tests of the core on synthetic mixtures (no Python needed).
// Expected values are pasted from numpy at full printed precision.
#![allow(clippy::excessive_precision)]

mod layers;
mod naive;

use crate::error::CoreError;
use crate::ica::{robustica, Deflation, Mode, Options, Output};
use crate::linalg::householder::complement_basis;
use crate::linalg::Dense;
use crate::scalar::{Scalar, C64};
use crate::stats::whiten;
use faer::linalg::solvers::DenseSolveCore;
use faer::MatRef;

/// Deterministic generator (SplitMix64), uniform in [0, 1).
pub(crate) struct Rng(u64);

impl Rng {
    pub(crate) fn new(seed: u64) -> Self {
        Rng(seed)
    }
    pub(crate) fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Laplacian (super-Gaussian, kurtosis +3).
    pub(crate) fn laplace(&mut self) -> f64 {
        let u = self.uniform() - 0.5;
        -u.signum() * (1.0 - 2.0 * u.abs()).max(1e-300).ln()
    }
    pub(crate) fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// Row-major `n × len` buffer and a contiguous view of it.
fn view<T: Scalar>(data: &[T], n: usize, len: usize) -> MatRef<'_, T> {
    MatRef::from_row_major_slice(data, n, len)
}

/// Real sources: uniform (sub-Gaussian), Laplacian (super-Gaussian), and a binary one.
fn real_sources(n: usize, len: usize, seed: u64) -> Vec<f64> {
    let mut rng = Rng::new(seed);
    let mut s = vec![0.0; n * len];
    for i in 0..n {
        for t in 0..len {
            s[i * len + t] = match i % 3 {
                0 => (rng.uniform() - 0.5) * 12f64.sqrt(),
                1 => rng.laplace() / 2f64.sqrt(),
                _ => {
                    if rng.uniform() < 0.5 {
                        -1.0
                    } else {
                        1.0
                    }
                }
            };
        }
    }
    s
}

fn mix<T: Scalar>(a: &Dense<T>, s: &[T], len: usize, offset: T) -> Vec<T> {
    let n = a.rows;
    let mut x = vec![T::zero(); n * len];
    for i in 0..n {
        for j in 0..a.cols {
            for t in 0..len {
                x[i * len + t] += a[(i, j)] * s[j * len + t];
            }
        }
        for t in 0..len {
            x[i * len + t] += offset;
        }
    }
    x
}

/// Amari index of the global matrix `G = V^H A` (0 = perfect separation, 1 = worst).
fn amari<T: Scalar>(a: &Dense<T>, demixing: &Dense<T>) -> f64 {
    // Rows normalised first: sources have arbitrary scale without prewhitening.
    let g = demixing.matmul(a);
    let k = g.rows;
    let row_max: Vec<f64> = (0..k)
        .map(|i| (0..k).map(|j| g[(i, j)].modulus()).fold(0.0, f64::max))
        .collect();
    let abs = |i: usize, j: usize| g[(i, j)].modulus() / row_max[i];
    let mut total = 0.0;
    for i in 0..k {
        let m = (0..k).map(|j| abs(i, j)).fold(0.0, f64::max);
        total += (0..k).map(|j| abs(i, j)).sum::<f64>() / m - 1.0;
    }
    for j in 0..k {
        let m = (0..k).map(|i| abs(i, j)).fold(0.0, f64::max);
        total += (0..k).map(|i| abs(i, j)).sum::<f64>() / m - 1.0;
    }
    total / (2.0 * k as f64 * (k as f64 - 1.0))
}

/// The demixing `V^H` (k × n) with `sources = V^H Xc`, by regressing the sources on the data
/// (independent of how the core composed its maps).
fn demixing<T: Scalar>(out: &Output<T>, x: &[T], n: usize, len: usize) -> Dense<T> {
    let k = out.n_sources;
    let mean: Vec<T> = out.mean.clone();
    let mut sx = Dense::<T>::zeros(k, n);
    let mut xx = Dense::<T>::zeros(n, n);
    for t in 0..len {
        for i in 0..n {
            let xi = x[i * len + t] - mean[i];
            for r in 0..k {
                sx[(r, i)] += out.sources[r * len + t] * xi.conj();
            }
            for j in 0..n {
                xx[(i, j)] += xi * (x[j * len + t] - mean[j]).conj();
            }
        }
    }
    let inv = Dense::from_faer(xx.to_faer().as_ref().partial_piv_lu().inverse().as_ref());
    sx.matmul(&inv)
}

fn real_mixing3() -> Dense<f64> {
    Dense {
        rows: 3,
        cols: 3,
        data: vec![1.0, 0.6, -0.3, -0.4, 1.0, 0.5, 0.2, -0.7, 1.0],
    }
}

#[test]
fn whitening_gives_identity_covariance_and_descending_eigenvalues() {
    let len = 20_000;
    let s = real_sources(3, len, 1);
    let a = real_mixing3();
    let x = mix(&a, &s, len, 5.0);
    let wh = whiten(view(&x, 3, len), None, 1e-10).unwrap();
    assert!(wh.eigenvalues.windows(2).all(|p| p[0] >= p[1]));
    assert!(wh.mean.iter().all(|m| (m - 5.0).abs() < 0.1));
    // Z Z^T / T = I with Z = M (X - mean), computed explicitly.
    let mut zz = Dense::<f64>::zeros(3, 3);
    for t in 0..len {
        let xc: Vec<f64> = (0..3).map(|i| x[i * len + t] - wh.mean[i]).collect();
        let z = wh.matrix.mul_vec(&xc);
        for i in 0..3 {
            for j in 0..3 {
                zz[(i, j)] += z[i] * z[j] / len as f64;
            }
        }
    }
    for i in 0..3 {
        for j in 0..3 {
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((zz[(i, j)] - want).abs() < 1e-10, "{zz:?}");
        }
    }
    // M B = I
    let mb = wh.matrix.matmul(&wh.dewhitening);
    for i in 0..3 {
        for j in 0..3 {
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((mb[(i, j)] - want).abs() < 1e-12);
        }
    }
    // reduction keeps the leading components
    let wh2 = whiten(view(&x, 3, len), Some(2), 1e-10).unwrap();
    assert_eq!((wh2.matrix.rows, wh2.matrix.cols), (2, 3));
    assert_eq!((wh2.dewhitening.rows, wh2.dewhitening.cols), (3, 2));
    assert_eq!(wh2.eigenvalues, wh.eigenvalues);
    for j in 0..3 {
        assert_eq!(wh2.matrix[(0, j)], wh.matrix[(0, j)]);
    }
}

#[test]
fn complex_whitening_identity() {
    let len = 5000;
    let mut rng = Rng::new(9);
    let x: Vec<C64> = (0..3 * len)
        .map(|i| C64::new(rng.gauss() * (1 + i % 3) as f64, rng.uniform() - 0.5))
        .collect();
    let wh = whiten(view(&x, 3, len), None, 1e-10).unwrap();
    let mut zz = Dense::<C64>::zeros(3, 3);
    for t in 0..len {
        let xc: Vec<C64> = (0..3).map(|i| x[i * len + t] - wh.mean[i]).collect();
        let z = wh.matrix.mul_vec(&xc);
        for i in 0..3 {
            for j in 0..3 {
                zz[(i, j)] += z[i] * z[j].conj() / len as f64;
            }
        }
    }
    for i in 0..3 {
        for j in 0..3 {
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((zz[(i, j)] - C64::from(want)).norm() < 1e-10);
        }
    }
}

#[test]
fn whitening_errors_name_the_problem() {
    let len = 10_000;
    let s = real_sources(3, len, 2);
    let mut x = mix(&real_mixing3(), &s, len, 0.0);
    // non-finite: channel and sample named
    let mut bad = x.clone();
    bad[len + 5000] = f64::NAN;
    match whiten(view(&bad, 3, len), None, 1e-10) {
        Err(CoreError::NonFinite { channel, sample }) => assert_eq!((channel, sample), (1, 5000)),
        other => panic!("{other:?}"),
    }
    bad[len + 5000] = 0.0;
    bad[2 * len + 17] = f64::NEG_INFINITY;
    let err = whiten(view(&bad, 3, len), None, 1e-10).unwrap_err();
    assert_eq!(
        err,
        CoreError::NonFinite {
            channel: 2,
            sample: 17
        }
    );
    assert!(err.to_string().contains("channel 2, sample 17"));
    // constant channel
    let mut constant = x.clone();
    constant[2 * len..].iter_mut().for_each(|v| *v = 3.0);
    let err = whiten(view(&constant, 3, len), None, 1e-10).unwrap_err();
    assert_eq!(err, CoreError::ConstantChannels(vec![2]));
    assert!(err.to_string().contains("channel 2 is constant"));
    // ... also without whitening, in both ways of computing the statistics
    for mode in [Mode::DataPass, Mode::Moments] {
        let opts = Options::<f64> {
            prewhiten: false,
            mode,
            ..Default::default()
        };
        let err = robustica(view(&constant, 3, len), &opts).unwrap_err();
        assert_eq!(err, CoreError::ConstantChannels(vec![2]), "{mode:?}");
    }
    // a nearly constant channel: found by the whitening
    for (t, v) in constant[2 * len..].iter_mut().enumerate() {
        *v += 1e-12 * (t % 7) as f64;
    }
    let err = whiten(view(&constant, 3, len), None, 1e-10).unwrap_err();
    assert!(
        matches!(err, CoreError::ConstantChannel { channel: 2, .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("channel 2 is constant"));
    // duplicate channel
    let (first, rest) = x.split_at_mut(len);
    rest[..len].copy_from_slice(first);
    let err = whiten(view(&x, 3, len), None, 1e-10).unwrap_err();
    assert!(
        matches!(
            err,
            CoreError::DuplicateChannels {
                first: 0,
                second: 1,
                rank: 2,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("n_components=2"));
    // linear dependence without duplicates: x2 = x0 + x1
    let mut dep = mix(&real_mixing3(), &s, len, 0.0);
    for t in 0..len {
        dep[2 * len + t] = dep[t] - 2.0 * dep[len + t];
    }
    let err = whiten(view(&dep, 3, len), None, 1e-10).unwrap_err();
    assert!(
        matches!(err, CoreError::IllConditioned { rank: 2, .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("eigenvalue 2 / largest"));
    // ... and the suggested reduction works
    assert!(whiten(view(&dep, 3, len), Some(2), 1e-10).is_ok());
    // too few samples, bad options
    assert!(matches!(
        whiten(view(&dep[..3], 3, 1), None, 1e-10),
        Err(CoreError::TooFewSamples { .. })
    ));
    assert!(whiten(view(&dep, 3, len), Some(4), 1e-10).is_err());
    assert!(whiten(view(&dep, 3, len), None, f64::NAN).is_err());
}

fn separate_real(opts: &Options<f64>, seed: u64) -> (Output<f64>, f64) {
    let len = 20_000;
    let s = real_sources(3, len, seed);
    let a = real_mixing3();
    let x = mix(&a, &s, len, -1.5);
    let out = robustica(view(&x, 3, len), opts).unwrap();
    let v = demixing(&out, &x, 3, len);
    let index = amari(&a, &v);
    (out, index)
}

#[test]
fn real_mixture_is_separated_by_every_deflation() {
    for (deflation, dimred) in [
        (Deflation::Orthogonalization, false),
        (Deflation::Regression, false),
        (Deflation::Regression, true),
    ] {
        let opts = Options {
            deflation,
            dimred,
            ..Options::default()
        };
        let (out, index) = separate_real(&opts, 3);
        assert!(index < 0.03, "{deflation:?} {dimred}: amari {index}");
        assert!(out.converged.iter().all(|&c| c), "{:?}", out.n_iter);
        assert!(out.n_iter.iter().all(|&i| (1..100).contains(&i)));
        // sources: zero mean; unit variance unless regression without dimension reduction
        // (which leaves the later sources scaled by the deflation)
        for r in 0..3 {
            let row = &out.sources[r * out.samples..(r + 1) * out.samples];
            let m = row.iter().sum::<f64>() / row.len() as f64;
            let var = row.iter().map(|v| v * v).sum::<f64>() / row.len() as f64;
            assert!(m.abs() < 1e-12, "{m}");
            if deflation == Deflation::Orthogonalization || dimred || r == 0 {
                assert!((var - 1.0).abs() < 1e-9, "{var}");
            }
        }
    }
}

#[test]
fn two_source_real_mixture_and_no_prewhitening() {
    let len = 20_000;
    let s = real_sources(2, len, 4);
    let a = Dense {
        rows: 2,
        cols: 2,
        data: vec![1.0, 0.8, 0.3, 1.0],
    };
    let x = mix(&a, &s, len, 0.0);
    // Without prewhitening only regression deflation is consistent for non-orthogonal mixing.
    for (prewhiten, deflation) in [
        (true, Deflation::Orthogonalization),
        (false, Deflation::Regression),
    ] {
        let opts = Options {
            prewhiten,
            deflation,
            ..Options::default()
        };
        let out = robustica(view(&x, 2, len), &opts).unwrap();
        let v = demixing(&out, &x, 2, len);
        let index = amari(&a, &v);
        assert!(index < 0.03, "prewhiten={prewhiten}: {index}");
        assert_eq!(out.whitening.is_some(), prewhiten);
        // H = Xc S^H (S S^H)^+ reproduces the data from the sources
        let mut err = 0.0f64;
        for t in (0..len).step_by(97) {
            for i in 0..2 {
                let rec: f64 = (0..2)
                    .map(|r| out.mixing[(i, r)] * out.sources[r * len + t])
                    .sum();
                err = err.max((rec + out.mean[i] - x[i * len + t]).abs());
            }
        }
        assert!(err < 1e-8, "{err}");
    }
}

fn complex_sources(len: usize, seed: u64) -> Vec<C64> {
    let mut rng = Rng::new(seed);
    let mut s = vec![C64::new(0.0, 0.0); 2 * len];
    for t in 0..len {
        // QPSK (sub-Gaussian, circular) and a complex Laplacian-like (super-Gaussian) source
        let q = |b: bool| if b { 1.0 } else { -1.0 };
        s[t] = C64::new(q(rng.uniform() < 0.5), q(rng.uniform() < 0.5)) / 2f64.sqrt();
        let r = rng.laplace().abs();
        let phase = std::f64::consts::TAU * rng.uniform();
        s[len + t] = C64::from_polar(r, phase) / 2f64.sqrt();
    }
    s
}

#[test]
fn complex_mixture_is_separated() {
    let len = 20_000;
    let s = complex_sources(len, 5);
    let a = Dense {
        rows: 2,
        cols: 2,
        data: vec![
            C64::new(1.0, 0.2),
            C64::new(0.5, -0.6),
            C64::new(-0.3, 0.4),
            C64::new(0.9, 0.1),
        ],
    };
    let x = mix(&a, &s, len, C64::new(0.3, -0.2));
    for deflation in [Deflation::Orthogonalization, Deflation::Regression] {
        let opts = Options {
            deflation,
            dimred: deflation == Deflation::Regression,
            ..Options::default()
        };
        let out = robustica(view(&x, 2, len), &opts).unwrap();
        let v = demixing(&out, &x, 2, len);
        let index = amari(&a, &v);
        assert!(index < 0.03, "{deflation:?}: amari {index}");
        assert!(out.converged.iter().all(|&c| c));
    }
}

#[test]
fn kernels_match_the_naive_materialised_algorithm() {
    let len = 6000;
    let s = real_sources(3, len, 6);
    let x = mix(&real_mixing3(), &s, len, 2.0);
    let w_init = Dense {
        rows: 3,
        cols: 3,
        data: vec![0.3, -1.0, 0.2, 0.8, 0.1, -0.5, -0.2, 0.4, 1.0],
    };
    for (deflation, dimred, prewhiten) in [
        (Deflation::Orthogonalization, false, true),
        (Deflation::Orthogonalization, false, false),
        (Deflation::Regression, false, true),
        (Deflation::Regression, true, true),
        (Deflation::Regression, true, false),
    ] {
        let opts = Options {
            deflation,
            dimred,
            prewhiten,
            w_init: Some(w_init.clone()),
            kurtsign: Some(vec![0.0, 1.0, -1.0]),
            tol: 1e-4,
            ..Options::default()
        };
        // Reference behaviour: identical up to rounding until a source's last step is taken
        // along a numerically-zero (noise) gradient (docs/algorithm.md, the reproducible stop), so compare the first source.
        let fast = robustica(view(&x, 3, len), &opts).unwrap();
        let slow = naive::robustica(&x, 3, len, &opts);
        assert_eq!(fast.n_iter, slow.n_iter);
        for i in 0..3 {
            let (f, s) = (fast.extracting[(i, 0)], slow.extracting[(i, 0)]);
            assert!((f - s).abs() < 1e-10);
        }
        // Stopping before noise steps makes every source reproducible.
        let opts = Options {
            stop_on_small_gradient: true,
            ..opts
        };
        let fast = robustica(view(&x, 3, len), &opts).unwrap();
        let slow = naive::robustica(&x, 3, len, &opts);
        let case = format!("{deflation:?} dimred={dimred} prewhiten={prewhiten}");
        assert_eq!(fast.n_iter, slow.n_iter, "{case}");
        for (f, s) in fast.extracting.data.iter().zip(&slow.extracting.data) {
            assert!(
                (f - s).abs() < 1e-8,
                "{case}: {:?} vs {:?}",
                fast.extracting,
                slow.extracting
            );
        }
        for (f, s) in fast.sources.iter().zip(&slow.sources) {
            assert!((f - s).abs() < 1e-7, "{case}");
        }
    }
}

#[test]
fn complex_kernels_match_the_naive_algorithm() {
    let len = 4000;
    let s = complex_sources(len, 7);
    let a = Dense {
        rows: 2,
        cols: 2,
        data: vec![
            C64::new(1.0, 0.2),
            C64::new(0.5, -0.6),
            C64::new(-0.3, 0.4),
            C64::new(0.9, 0.1),
        ],
    };
    let x = mix(&a, &s, len, C64::new(0.3, -0.2));
    let w_init = Dense {
        rows: 2,
        cols: 2,
        data: vec![
            C64::new(0.3, 0.5),
            C64::new(-1.0, 0.0),
            C64::new(0.2, -0.1),
            C64::new(0.8, 0.3),
        ],
    };
    for (deflation, dimred) in [
        (Deflation::Orthogonalization, false),
        (Deflation::Regression, false),
        (Deflation::Regression, true),
    ] {
        let opts = Options {
            deflation,
            dimred,
            w_init: Some(w_init.clone()),
            tol: 1e-4,
            stop_on_small_gradient: true,
            ..Options::default()
        };
        let fast = robustica(view(&x, 2, len), &opts).unwrap();
        let slow = naive::robustica(&x, 2, len, &opts);
        assert_eq!(fast.n_iter, slow.n_iter, "{deflation:?}");
        for (f, s) in fast.extracting.data.iter().zip(&slow.extracting.data) {
            assert!((*f - *s).norm() < 1e-8, "{deflation:?}");
        }
    }
}

#[test]
fn negative_tol_runs_exactly_max_iter() {
    // Data passes: the last source's projected gradient is pure rounding noise (a 1-D
    // subspace), whose norm lands above eps here; the tensor's rounding may put it below (then
    // the step is zero and the source stops early, as the spec allows).
    let opts = Options {
        tol: -1.0,
        max_iter: 7,
        mode: Mode::DataPass,
        ..Options::default()
    };
    let (out, _) = separate_real(&opts, 8);
    assert_eq!(out.n_iter, vec![7, 7, 7]);
    assert!(out.converged.iter().all(|&c| !c));
    // the small-gradient option can only stop earlier, never later
    let opts = Options {
        stop_on_small_gradient: true,
        ..Options::default()
    };
    let (early, index) = separate_real(&opts, 8);
    let (reference, _) = separate_real(&Options::default(), 8);
    assert!(index < 0.03);
    for (e, r) in early.n_iter.iter().zip(&reference.n_iter) {
        assert!(e <= r);
    }
}

#[test]
fn complement_basis_matches_lapack_numpy() {
    // numpy.linalg.qr(np.column_stack([h, np.eye(d)[:, :d-1]]), mode="complete")[0][:, 1:]
    let q = complement_basis(&[0.3, -1.2, 0.5]);
    let want = [
        -9.7439119569461974e-01,
        1.0085784525263579e-16,
        -2.0756262156808497e-01,
        3.8461538461538464e-01,
        8.6484425653368793e-02,
        9.2307692307692302e-01,
    ];
    for (g, w) in q.data.iter().zip(&want) {
        assert!((g - w).abs() < 1e-14, "{q:?}");
    }
    // real data: LAPACK leaves the last 1 × 1 block unreflected (+1, not -1)
    let q = complement_basis(&[-2.0, 0.0, 0.0, 1.0]);
    let want = [
        -0.4472135954999579,
        0.0,
        0.0,
        0.0,
        -1.0,
        0.0,
        0.0,
        0.0,
        1.0,
        -0.8944271909999159,
        0.0,
        0.0,
    ];
    for (g, w) in q.data.iter().zip(&want) {
        assert!((g - w).abs() < 1e-15, "{q:?}");
    }
    let q = complement_basis(&[C64::new(0.3, 0.1), C64::new(-1.2, 0.4), C64::new(0.5, -0.7)]);
    let want = [
        C64::new(-9.7929382385605968e-01, 0.0),
        C64::new(0.0, 0.0),
        C64::new(-1.3392052292048662e-01, 1.0044039219036505e-01),
        C64::new(-5.6235159485798214e-01, 0.0),
        C64::new(3.3480130730121682e-02, -1.0881042487289538e-01),
        C64::new(-6.6874243712841130e-01, 4.8635813609339007e-01),
    ];
    for (g, w) in q.data.iter().zip(&want) {
        assert!((*g - *w).norm() < 1e-14, "{q:?}");
    }
}

#[test]
fn strided_and_negative_stride_views_equal_contiguous_results() {
    let len = 40_000; // > 8 chunks: the parallel path
    let s = real_sources(3, len, 10);
    let x = mix(&real_mixing3(), &s, len, 1.0);
    let reference = robustica(view(&x, 3, len), &Options::default()).unwrap();
    // column-major (sample-major) storage
    let mut fortran = vec![0.0; 3 * len];
    for i in 0..3 {
        for t in 0..len {
            fortran[t * 3 + i] = x[i * len + t];
        }
    }
    let f_view = MatRef::from_column_major_slice(&fortran, 3, len);
    // reversed storage read with negative strides, and a non-contiguous slice (every other)
    let reversed: Vec<f64> = x.iter().rev().cloned().collect();
    let mut padded = vec![f64::NAN; 3 * 2 * len];
    for i in 0..3 {
        for t in 0..len {
            padded[i * 2 * len + 2 * t] = x[i * len + t];
        }
    }
    // SAFETY: pointers/strides stay inside the buffers for all (i < 3, t < len).
    let views = unsafe {
        [
            f_view,
            MatRef::from_raw_parts(
                reversed.as_ptr().add(3 * len - 1),
                3,
                len,
                -(len as isize),
                -1,
            ),
            MatRef::from_raw_parts(padded.as_ptr(), 3, len, 2 * len as isize, 2),
        ]
    };
    for v in views {
        let out = robustica(v, &Options::default()).unwrap();
        assert_eq!(out.n_iter, reference.n_iter);
        assert_eq!(out.extracting, reference.extracting);
        assert_eq!(out.sources, reference.sources);
        assert_eq!(out.mixing, reference.mixing);
    }
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let len = 50_000;
    let s = real_sources(3, len, 11);
    let x = mix(&real_mixing3(), &s, len, 0.0);
    for mode in [Mode::DataPass, Mode::Moments] {
        let opts = Options {
            mode,
            ..Options::default()
        };
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| robustica(view(&x, 3, len), &opts).unwrap())
        };
        let one = run(1);
        let three = run(3);
        assert_eq!(one.n_iter, three.n_iter);
        assert_eq!(one.extracting, three.extracting);
        assert_eq!(one.sources, three.sources);
    }
}

#[test]
fn moment_tensor_and_data_passes_give_the_same_iterates() {
    for n in [2usize, 3, 5, 10] {
        let len = 30_000;
        let s = real_sources(n, len, 40 + n as u64);
        let mut rng = Rng::new(n as u64);
        let mut a = Dense::identity(n);
        for (idx, v) in a.data.iter_mut().enumerate() {
            *v = if idx % (n + 1) == 0 {
                2.0
            } else {
                rng.uniform() - 0.5
            };
        }
        let x = mix(&a, &s, len, 3.0);
        for deflation in [Deflation::Orthogonalization, Deflation::Regression] {
            let run = |mode| {
                let opts = Options {
                    mode,
                    deflation,
                    dimred: deflation == Deflation::Regression,
                    stop_on_small_gradient: true,
                    ..Options::default()
                };
                robustica(view(&x, n, len), &opts).unwrap()
            };
            let (tensor, passes) = (run(Mode::Moments), run(Mode::DataPass));
            assert_eq!(tensor.n_iter, passes.n_iter, "n = {n}, {deflation:?}");
            for (p, q) in tensor.extracting.data.iter().zip(&passes.extracting.data) {
                assert!((p - q).abs() < 1e-9, "n = {n}, {deflation:?}: {p} vs {q}");
            }
        }
    }
}

#[test]
fn many_channels_use_the_generic_kernel() {
    // n = 10 > MAX_FIXED: heap accumulators, same algorithm.
    let len = 20_000;
    let n = 10;
    let s = real_sources(n, len, 12);
    let mut rng = Rng::new(13);
    let mut a = Dense::identity(n);
    for (idx, v) in a.data.iter_mut().enumerate() {
        *v = if idx % (n + 1) == 0 {
            2.0
        } else {
            rng.uniform() - 0.5
        };
    }
    let x = mix(&a, &s, len, 0.0);
    let out = robustica(view(&x, n, len), &Options::default()).unwrap();
    let v = demixing(&out, &x, n, len);
    assert!(amari(&a, &v) < 0.05);
}

#[test]
fn bad_options_are_rejected() {
    let len = 1000;
    let s = real_sources(2, len, 14);
    let x = mix(
        &Dense {
            rows: 2,
            cols: 2,
            data: vec![1.0, 0.5, 0.5, 1.0],
        },
        &s,
        len,
        0.0,
    );
    let v = view(&x, 2, len);
    let bad = [
        Options {
            n_sources: Some(3),
            ..Options::default()
        },
        Options {
            kurtsign: Some(vec![2.0, 0.0]),
            ..Options::default()
        },
        Options {
            kurtsign: Some(vec![1.0]),
            ..Options::default()
        },
        Options {
            tol: f64::NAN,
            ..Options::default()
        },
        Options {
            max_iter: 0,
            ..Options::default()
        },
        Options {
            dimred: true,
            ..Options::default()
        },
        Options {
            w_init: Some(Dense::zeros(2, 2)),
            ..Options::default()
        },
        Options {
            w_init: Some(Dense::zeros(3, 2)),
            ..Options::default()
        },
    ];
    for o in &bad {
        let err = robustica(v, o).unwrap_err();
        assert!(!err.to_string().is_empty());
    }
}
