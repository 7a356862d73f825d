//! The iterations of one source: the kurtosis gradient, the optimal step along it and the
//! termination tests (docs/algorithm.md, "Extracting one source"), in the space of the
//! whitened/deflated data.
use crate::error::{CoreError, Result};
use crate::ica::contrast::{gradient, optimal_step_above, step_polynomials, LineMoments};
use crate::ica::engine::LineEngine;
use crate::linalg::{dot, norm, Dense};
use crate::scalar::Scalar;
use crate::stats::Moments;

/// Outcome of one source's iterations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    Converged,
    MaxIter,
}

/// Everything fixed during the extraction: engine, moments, thresholds.
pub struct Problem<'a, T> {
    pub engine: &'a dyn LineEngine<T>,
    pub mom: Moments<T>,
    pub tol_s: f64,
    pub tol2: f64,
    pub max_iter: usize,
    pub stop_on_small_gradient: bool,
}

impl<T: Scalar> Problem<'_, T> {
    /// `E{(v^H xc)²}` and `E|v^H xc|²` from the covariance.
    pub fn second_order(&self, v: &[T]) -> (f64, T) {
        let vc: Vec<T> = v.iter().map(|x| x.conj()).collect();
        let ya2 = dot(v, &self.mom.cov.mul_vec(v)).re();
        let y2 = dot(v, &self.mom.pcov.mul_vec(&vc));
        (ya2, y2)
    }

    /// Largest power `E|z_i|²` of the rows of `Z = L Xc`.
    fn largest_power(&self, l: &Dense<T>) -> f64 {
        (0..l.rows)
            .map(|i| {
                let v: Vec<T> = (0..l.cols).map(|j| l[(i, j)].conj()).collect();
                self.second_order(&v).0
            })
            .fold(0.0, f64::max)
    }

    /// Iterates one extracting vector `w` (in the space of `Z = L Xc`) to convergence, with
    /// the vectors of `buf` (the iterations allocate nothing).
    pub fn extract(
        &self,
        l: &Dense<T>,
        projector: Option<&Dense<T>>,
        mut w: Vec<T>,
        kurtsign: f64,
        buf: &mut Buffers<T>,
    ) -> Result<(Vec<T>, usize, Stop)> {
        let eps = f64::EPSILON;
        let (n, dim) = (l.cols, l.rows);
        buf.fit(n, dim);
        let Buffers {
            v,
            vc,
            cv,
            pv,
            ax,
            u,
            uc,
            cu,
            pcu,
            a,
            b,
            c,
            g,
            next,
            tmp,
        } = buf;
        let (v, vc, cv, pv, ax) = (
            &mut v[..n],
            &mut vc[..n],
            &mut cv[..n],
            &mut pv[..n],
            &mut ax[..n],
        );
        let (u, uc, cu, pcu) = (&mut u[..n], &mut uc[..n], &mut cu[..n], &mut pcu[..n]);
        let (a, b, c, g) = (&mut a[..dim], &mut b[..dim], &mut c[..dim], &mut g[..dim]);
        let (next, tmp) = (&mut next[..dim], &mut tmp[..dim]);
        let project = |x: &mut [T], tmp: &mut [T]| {
            if let Some(p) = projector {
                p.mul_vec_into(x, tmp);
                x.copy_from_slice(tmp);
            }
        };
        let conj = |dst: &mut [T], src: &[T]| {
            for (d, s) in dst.iter_mut().zip(src) {
                *d = s.conj();
            }
        };
        // The published tests (E|y|² ≥ eps, Q(μ)² > eps) are absolute: data of a small scale
        // without prewhitening stop at once. Where effprof chooses the stop
        // (stop_on_small_gradient) they are relative to the power of the data being separated.
        let relative = self.stop_on_small_gradient;
        let power_floor = if relative {
            eps * self.largest_power(l)
        } else {
            eps
        };
        let mut iterations = 0;
        loop {
            iterations += 1;
            // Step 1: y = w^H Z = v^H Xc; E|y|² = v^H C v, E{y²} = v^H C' v*.
            l.adjoint_mul_vec_into(&w, v);
            conj(vc, v);
            self.mom.cov.mul_vec_into(v, cv);
            self.mom.pcov.mul_vec_into(vc, pv);
            let ya2 = dot(v, cv).re();
            let y2 = dot(v, pv);
            let ya4 = self.engine.first(v, ax);
            let mut norm_g = 0.0;
            let mut mu = 0.0;
            g.fill(T::zero());
            if ya2 >= power_floor {
                // Step 3: gradient, from x-space sums mapped by L.
                l.mul_vec_into(ax, a);
                l.mul_vec_into(pv, b);
                l.mul_vec_into(cv, c);
                gradient(ya2, y2, ya4, a, b, c, g);
                project(g, tmp);
                norm_g = norm(g);
                if self.stop_on_small_gradient && norm_g < self.tol_s {
                    return Ok((w, iterations, Stop::Converged));
                }
                if norm_g >= eps {
                    for gi in g.iter_mut() {
                        *gi = gi.scale(1.0 / norm_g);
                    }
                    // Step 4: second pass for the fourth-order moments of the line.
                    l.adjoint_mul_vec_into(g, u);
                    conj(uc, u);
                    let s = self.engine.second(v, u);
                    self.mom.cov.mul_vec_into(u, cu);
                    self.mom.pcov.mul_vec_into(uc, pcu);
                    let line = LineMoments {
                        ya2,
                        y2,
                        ya4,
                        ga2: dot(u, cu).re(),
                        g2: dot(u, pcu),
                        ga4: s.ga4,
                        yg: dot(v, pcu),
                        r: dot(v, cu).re(),
                        ga2_r: s.ga2_r,
                        r2: s.r2,
                        ya2_ga2: s.ya2_ga2,
                        // E{|y|² Re(y γ*)} = Re(a^H g): already known from pass 1.
                        ya2_r: dot(a, g).re(),
                    };
                    let q2_floor = if relative { eps * ya2 * ya2 } else { eps };
                    mu = optimal_step_above(&step_polynomials(&line), kurtsign, q2_floor);
                }
            }
            // Step 5: update.
            for ((x, &wi), &gi) in next.iter_mut().zip(&w).zip(g.iter()) {
                *x = wi + gi.scale(mu);
            }
            project(next, tmp);
            let nw = norm(next);
            if !(nw > 0.0 && nw.is_finite()) {
                return Err(CoreError::VanishedVector);
            }
            for x in next.iter_mut() {
                *x = x.scale(1.0 / nw);
            }
            let th = (1.0 - dot(next, &w).modulus()).abs();
            w.copy_from_slice(next);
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

/// The vectors of one source's iterations, made once (x-space ones of `n` values, whitened-space
/// ones of `dim`), so that the iterations allocate nothing.
#[derive(Clone, Debug, Default)]
pub struct Buffers<T> {
    v: Vec<T>,
    vc: Vec<T>,
    cv: Vec<T>,
    pv: Vec<T>,
    ax: Vec<T>,
    u: Vec<T>,
    uc: Vec<T>,
    cu: Vec<T>,
    pcu: Vec<T>,
    a: Vec<T>,
    b: Vec<T>,
    c: Vec<T>,
    g: Vec<T>,
    next: Vec<T>,
    tmp: Vec<T>,
}

impl<T: Scalar> Buffers<T> {
    pub fn new(n: usize, dim: usize) -> Self {
        let mut b = Self {
            v: Vec::new(),
            vc: Vec::new(),
            cv: Vec::new(),
            pv: Vec::new(),
            ax: Vec::new(),
            u: Vec::new(),
            uc: Vec::new(),
            cu: Vec::new(),
            pcu: Vec::new(),
            a: Vec::new(),
            b: Vec::new(),
            c: Vec::new(),
            g: Vec::new(),
            next: Vec::new(),
            tmp: Vec::new(),
        };
        b.fit(n, dim);
        b
    }

    /// Grown (never shrunk) to `n` and `dim` values: a no-op once sized.
    fn fit(&mut self, n: usize, dim: usize) {
        for x in [
            &mut self.v,
            &mut self.vc,
            &mut self.cv,
            &mut self.pv,
            &mut self.ax,
            &mut self.u,
            &mut self.uc,
            &mut self.cu,
            &mut self.pcu,
        ] {
            if x.len() < n {
                x.resize(n, T::zero());
            }
        }
        for x in [
            &mut self.a,
            &mut self.b,
            &mut self.c,
            &mut self.g,
            &mut self.next,
            &mut self.tmp,
        ] {
            if x.len() < dim {
                x.resize(dim, T::zero());
            }
        }
    }
}
