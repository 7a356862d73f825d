//! The algorithm written the obvious way (whitened data materialised, every moment a plain mean
//! over explicit sample vectors), to check the fused, folded kernels against.
use crate::ica::contrast::{optimal_step, step_polynomials, LineMoments};
use crate::ica::{Deflation, Options};
use crate::linalg::householder::complement_basis;
use crate::linalg::{dot, norm, Dense};
use crate::scalar::Scalar;
use crate::stats::whiten;
use faer::MatRef;

pub(crate) struct Naive<T> {
    pub n_iter: Vec<usize>,
    pub extracting: Dense<T>,
    pub sources: Vec<T>,
}

fn mean<T: Scalar>(v: impl Iterator<Item = T>, len: usize) -> T {
    let mut s = T::zero();
    for x in v {
        s += x;
    }
    s.scale(1.0 / len as f64)
}

fn project<T: Scalar>(w: &[T], z: &[Vec<T>]) -> Vec<T> {
    let len = z[0].len();
    (0..len)
        .map(|t| (0..w.len()).fold(T::zero(), |a, i| a + w[i].conj() * z[i][t]))
        .collect()
}

pub(crate) fn robustica<T: Scalar>(x: &[T], n: usize, len: usize, o: &Options<T>) -> Naive<T> {
    let k = o.n_sources.unwrap_or(n);
    let mut z: Vec<Vec<T>> = if o.prewhiten {
        let wh = whiten(MatRef::from_row_major_slice(x, n, len), Some(k), o.rcond).unwrap();
        (0..k)
            .map(|r| {
                (0..len)
                    .map(|t| {
                        (0..n).fold(T::zero(), |a, i| {
                            a + wh.matrix[(r, i)] * (x[i * len + t] - wh.mean[i])
                        })
                    })
                    .collect()
            })
            .collect()
    } else {
        (0..n)
            .map(|i| {
                let row = &x[i * len..(i + 1) * len];
                let m = mean(row.iter().cloned(), len);
                row.iter().map(|&v| v - m).collect()
            })
            .collect()
    };
    let dim0 = z.len();
    let eps = f64::EPSILON;
    let tol_s = o.tol / (len as f64).sqrt();
    let tol2 = tol_s.signum() * tol_s * tol_s / 2.0;
    let mut extracting = Dense::zeros(dim0, k);
    let mut p = Dense::<T>::identity(dim0);
    let mut n_iter = vec![];
    let mut sources = vec![];
    let kurtsign = o.kurtsign.clone().unwrap_or(vec![0.0; k]);
    for src in 0..k {
        let dim = z.len();
        let col = o.w_init.as_ref().unwrap().col(src);
        let mut w: Vec<T> = col[dim0 - dim..].to_vec();
        let nw = norm(&w);
        w.iter_mut().for_each(|v| *v = v.scale(1.0 / nw));
        if dim == dim0 {
            w = p.mul_vec(&w);
        }
        let pd = if dim == dim0 {
            p.clone()
        } else {
            Dense::identity(dim)
        };
        let mut it = 0;
        loop {
            it += 1;
            let y = project(&w, &z);
            let ya2 = mean(y.iter().map(|v| T::from_re(v.abs2())), len).re();
            let y2 = mean(y.iter().map(|&v| v * v), len);
            let ya4 = mean(y.iter().map(|v| T::from_re(v.abs2() * v.abs2())), len).re();
            let mut g = vec![T::zero(); dim];
            let mut norm_g = 0.0;
            let mut mu = 0.0;
            if ya2 >= eps {
                let zm =
                    |f: &dyn Fn(T) -> T, i: usize| mean((0..len).map(|t| f(y[t]) * z[i][t]), len);
                let a: Vec<T> = (0..dim)
                    .map(|i| zm(&|v: T| v.conj().scale(v.abs2()), i))
                    .collect();
                let b: Vec<T> = (0..dim).map(|i| zm(&|v| v, i)).collect();
                let c: Vec<T> = (0..dim).map(|i| zm(&|v: T| v.conj(), i)).collect();
                let p1 = ya4 - y2.abs2();
                let p2 = ya2;
                let raw: Vec<T> = (0..dim)
                    .map(|i| {
                        ((a[i] - b[i] * y2.conj()).scale(p2) - c[i].scale(p1))
                            .scale(4.0 / (p2 * p2 * p2))
                    })
                    .collect();
                g = pd.mul_vec(&raw);
                norm_g = norm(&g);
                if o.stop_on_small_gradient && norm_g < tol_s {
                    break;
                }
                if norm_g >= eps {
                    g.iter_mut().for_each(|v| *v = v.scale(1.0 / norm_g));
                    let gam = project(&g, &z);
                    let r: Vec<f64> = (0..len).map(|t| (y[t] * gam[t].conj()).re()).collect();
                    let m = |f: &dyn Fn(usize) -> f64| {
                        mean((0..len).map(|t| T::from_re(f(t))), len).re()
                    };
                    let line = LineMoments {
                        ya2,
                        y2,
                        ya4,
                        ga2: m(&|t| gam[t].abs2()),
                        g2: mean(gam.iter().map(|&v| v * v), len),
                        ga4: m(&|t| gam[t].abs2().powi(2)),
                        yg: mean((0..len).map(|t| y[t] * gam[t]), len),
                        r: m(&|t| r[t]),
                        ga2_r: m(&|t| gam[t].abs2() * r[t]),
                        r2: m(&|t| r[t] * r[t]),
                        ya2_ga2: m(&|t| y[t].abs2() * gam[t].abs2()),
                        ya2_r: m(&|t| y[t].abs2() * r[t]),
                    };
                    mu = optimal_step(&step_polynomials(&line), kurtsign[src]);
                }
            }
            let stepped: Vec<T> = (0..dim).map(|i| w[i] + g[i].scale(mu)).collect();
            let mut wn = pd.mul_vec(&stepped);
            let nn = norm(&wn);
            wn.iter_mut().for_each(|v| *v = v.scale(1.0 / nn));
            let th = (1.0 - dot(&wn, &w).modulus()).abs();
            w = wn;
            if th < tol2 || norm_g < tol_s || mu == 0.0 || it >= o.max_iter {
                break;
            }
        }
        n_iter.push(it);
        for (i, &wi) in w.iter().enumerate() {
            extracting[(i, src)] = wi;
        }
        let s = project(&w, &z);
        sources.extend_from_slice(&s);
        match o.deflation {
            Deflation::Orthogonalization => {
                let ww = extracting.matmul(&extracting.adjoint());
                p = Dense::identity(dim0);
                for (a, b) in p.data.iter_mut().zip(&ww.data) {
                    *a -= *b;
                }
            }
            Deflation::Regression if src + 1 < k => {
                let ss: f64 = s.iter().map(|v| v.abs2()).sum();
                if ss > eps {
                    let h: Vec<T> = (0..dim)
                        .map(|i| {
                            (0..len)
                                .fold(T::zero(), |a, t| a + z[i][t] * s[t].conj())
                                .scale(1.0 / ss)
                        })
                        .collect();
                    if o.dimred {
                        let q = complement_basis(&h);
                        z = (0..dim - 1)
                            .map(|r| {
                                (0..len)
                                    .map(|t| {
                                        (0..dim)
                                            .fold(T::zero(), |a, i| a + q[(i, r)].conj() * z[i][t])
                                    })
                                    .collect()
                            })
                            .collect();
                    } else {
                        for i in 0..dim {
                            for t in 0..len {
                                let d = h[i] * s[t];
                                z[i][t] -= d;
                            }
                        }
                    }
                }
            }
            Deflation::Regression => {}
        }
    }
    Naive {
        n_iter,
        extracting,
        sources,
    }
}
