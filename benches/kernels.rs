//! Micro-benchmarks of the core kernels: `cargo bench --bench kernels`.
mod common;
use _core::bench::{
    map_chunks, pilot, poly_roots, raw_sums, tensor_moments, Monomials, Pass1Kernel, Pass2Kernel,
    Samples,
};
use _core::{moments, robustica, whiten, Mode, Options, C64};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use faer::MatRef;
use std::hint::black_box;
use std::time::Duration;

/// Deterministic test mixture (n × len, row-major): uniform, Laplacian-like, binary sources.
fn mixture(n: usize, len: usize) -> Vec<f64> {
    let s = common::sources(n, len);
    let mut x = vec![0.0; n * len];
    for i in 0..n {
        for j in 0..n {
            let a = if i == j {
                1.0
            } else {
                0.3 * (i as f64 - j as f64).sin()
            };
            for t in 0..len {
                x[i * len + t] += a * s[j * len + t];
            }
        }
    }
    x
}

const LEN: usize = 200_000;

fn bench_passes(c: &mut Criterion) {
    let mut group = c.benchmark_group("pass");
    group.throughput(Throughput::Elements(LEN as u64));
    for n in [3usize, 6, 12, 16] {
        let x = mixture(n, LEN);
        let view = Samples::new(MatRef::from_row_major_slice(&x, n, LEN));
        let mean = vec![0.01; n];
        let vc: Vec<f64> = (0..n).map(|i| 1.0 / (1.0 + i as f64)).collect();
        let uc: Vec<f64> = (0..n).map(|i| (i as f64).cos()).collect();
        group.bench_with_input(BenchmarkId::new("moments", n), &n, |b, _| {
            b.iter(|| moments(black_box(&view)).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("pass1", n), &n, |b, _| {
            let k = Pass1Kernel {
                mean: &mean,
                vc: &vc,
            };
            b.iter(|| map_chunks(black_box(&view), &k))
        });
        group.bench_with_input(BenchmarkId::new("pass2", n), &n, |b, _| {
            let k = Pass2Kernel {
                mean: &mean,
                vc: &vc,
                uc: &uc,
            };
            b.iter(|| map_chunks(black_box(&view), &k))
        });
    }
    // strided (sample-major) layout, n = 3
    let x = mixture(3, LEN);
    let mut f = vec![0.0; 3 * LEN];
    for i in 0..3 {
        for t in 0..LEN {
            f[t * 3 + i] = x[i * LEN + t];
        }
    }
    let view = Samples::new(MatRef::from_column_major_slice(&f, 3, LEN));
    let mean = vec![0.0; 3];
    let vc = vec![0.5, -0.3, 0.8];
    group.bench_function("pass1_sample_major/3", |b| {
        let k = Pass1Kernel {
            mean: &mean,
            vc: &vc,
        };
        b.iter(|| map_chunks(black_box(&view), &k))
    });
    group.finish();
}

/// The moment-tensor formulation: one accumulation pass, then T-independent iterations.
fn bench_tensor(c: &mut Criterion) {
    let mut group = c.benchmark_group("tensor");
    for n in [3usize, 8, 16] {
        let x = mixture(n, LEN);
        let view = Samples::new(MatRef::from_row_major_slice(&x, n, LEN));
        let index = Monomials::new(n);
        let basis = pilot(&view);
        group.throughput(Throughput::Elements(LEN as u64));
        group.bench_with_input(BenchmarkId::new("accumulate", n), &n, |b, _| {
            b.iter(|| raw_sums(black_box(&view), &index, &basis).unwrap())
        });
        group.throughput(Throughput::Elements(1));
        let (_, tensor) = tensor_moments(&view).unwrap();
        let v: Vec<f64> = (0..n).map(|i| 1.0 / (1.0 + i as f64)).collect();
        let u: Vec<f64> = (0..n).map(|i| (i as f64).cos()).collect();
        // the two contractions of one iteration (gradient, then step polynomial)
        let mut ax = vec![0.0; n];
        group.bench_with_input(BenchmarkId::new("iteration", n), &n, |b, _| {
            b.iter(|| {
                let first = tensor.first_into(black_box(&v), &mut ax);
                let second = tensor.second(black_box(&v), black_box(&u));
                (first, second)
            })
        });
    }
    group.finish();
}

fn bench_iteration(c: &mut Criterion) {
    let mut group = c.benchmark_group("robustica");
    let n = 3;
    let x = mixture(n, LEN);
    let xc: Vec<C64> = x.iter().map(|&v| C64::new(v, 0.5 * v * v)).collect();
    let opts = |iters| Options::<f64> {
        n_sources: Some(1),
        tol: -1.0,
        max_iter: iters,
        mode: Mode::DataPass,
        ..Options::default()
    };
    // 10 iterations of one source minus 1 iteration isolates the per-iteration cost.
    for iters in [1usize, 10] {
        group.bench_with_input(
            BenchmarkId::new("real_iterations", iters),
            &iters,
            |b, &it| {
                let o = opts(it);
                b.iter(|| {
                    robustica(MatRef::from_row_major_slice(black_box(&x), n, LEN), &o).unwrap()
                })
            },
        );
    }
    group.bench_function("complex_iterations/10", |b| {
        let o = Options::<C64> {
            n_sources: Some(1),
            tol: -1.0,
            max_iter: 10,
            ..Options::default()
        };
        b.iter(|| robustica(MatRef::from_row_major_slice(black_box(&xc), n, LEN), &o).unwrap())
    });
    group.bench_function("whiten/3", |b| {
        b.iter(|| {
            whiten(
                MatRef::from_row_major_slice(black_box(&x), n, LEN),
                None,
                1e-10,
            )
            .unwrap()
        })
    });
    for (name, mode) in [
        ("full_fit_datapass/3", Mode::DataPass),
        ("full_fit_moments/3", Mode::Moments),
    ] {
        group.bench_function(name, |b| {
            let o = Options::<f64> {
                mode,
                ..Options::default()
            };
            b.iter(|| robustica(MatRef::from_row_major_slice(black_box(&x), n, LEN), &o).unwrap())
        });
    }
    group.finish();
}

fn bench_quartic(c: &mut Criterion) {
    let polys: [[f64; 5]; 4] = [
        [1.0, -2.0, -13.0, 38.0, -24.0],
        [1.0, 2.0, -3.0, -4.0, 4.0],
        [0.0, 1.0, -6.0, 11.0, -6.0],
        [3.2e-3, -1.5, 0.7, 2.0, -0.01],
    ];
    c.bench_function("quartic/poly_roots", |b| {
        b.iter(|| {
            for p in &polys {
                black_box(poly_roots(black_box(p)));
            }
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    targets = bench_passes, bench_tensor, bench_iteration, bench_quartic
}
criterion_main!(benches);
