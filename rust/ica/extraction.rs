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
    pub engine: Box<dyn LineEngine<T> + 'a>,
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

    /// Iterates one extracting vector `w` (in the space of `Z = L Xc`) to convergence.
    pub fn extract(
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
            // Step 1: y = w^H Z = v^H Xc.
            let v = l.adjoint_mul_vec(&w);
            let vc: Vec<T> = v.iter().map(|x| x.conj()).collect();
            let (ya2, y2) = self.second_order(&v);
            let (ya4, ax) = self.engine.first(&v);
            let mut norm_g = 0.0;
            let mut mu = 0.0;
            let mut g = vec![T::zero(); w.len()];
            if ya2 >= power_floor {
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
                    let q2_floor = if relative { eps * ya2 * ya2 } else { eps };
                    mu = optimal_step_above(&step_polynomials(&line), kurtsign, q2_floor);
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
                return Err(CoreError::VanishedVector);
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
