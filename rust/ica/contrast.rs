//! The kurtosis contrast: gradient, optimal-step polynomial and candidate selection
//! (docs/algorithm.md, "Extracting one source", steps 2–3), from sample moments (no data
//! access here).
use crate::linalg::quartic::poly_roots;
use crate::scalar::Scalar;

/// Moments of `y` and of `γ` (and their cross terms) along the search line `y + μ γ`.
#[derive(Clone, Copy, Debug)]
pub struct LineMoments<T> {
    /// `E|y|²`
    pub ya2: f64,
    /// `E{y²}`
    pub y2: T,
    /// `E|y|⁴`
    pub ya4: f64,
    /// `E|γ|²`
    pub ga2: f64,
    /// `E{γ²}`
    pub g2: T,
    /// `E|γ|⁴`
    pub ga4: f64,
    /// `E{y γ}`
    pub yg: T,
    /// `E{r}` with `r = Re(y γ*)`
    pub r: f64,
    /// `E{|γ|² r}`
    pub ga2_r: f64,
    /// `E{r²}`
    pub r2: f64,
    /// `E{|y|² |γ|²}`
    pub ya2_ga2: f64,
    /// `E{|y|² r}`
    pub ya2_r: f64,
}

/// Normalised kurtosis `(E|y|⁴ − 2 (E|y|²)² − |E{y²}|²) / (E|y|²)²`.
#[cfg(test)]
pub fn kurtosis<T: Scalar>(ya2: f64, y2: T, ya4: f64) -> f64 {
    (ya4 - 2.0 * ya2 * ya2 - y2.abs2()) / (ya2 * ya2)
}

/// Gradient `g = 4 ((a − b E{y²}*) p2 − p1 c) / p2³` with `p1 = E|y|⁴ − |E{y²}|²`,
/// `p2 = E|y|²`, `a = E{|y|² y* z}`, `b = E{y z}`, `c = E{y* z}`.
/// Written into `out`.
pub fn gradient<T: Scalar>(ya2: f64, y2: T, ya4: f64, a: &[T], b: &[T], c: &[T], out: &mut [T]) {
    let p1 = ya4 - y2.abs2();
    let p2 = ya2;
    let y2c = y2.conj();
    let factor = 4.0 / (p2 * p2 * p2);
    for (o, ((&ai, &bi), &ci)) in out.iter_mut().zip(a.iter().zip(b).zip(c)) {
        *o = ((ai - bi * y2c).scale(p2) - ci.scale(p1)).scale(factor);
    }
}

/// The step polynomials: numerator `h` (degree 4), denominator root `i` (degree 2) of
/// `K(μ) = P(μ)/Q(μ)² − 2`, and the numerator `a` of `dK/dμ` (degree 4); highest degree first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepPolynomials {
    pub h: [f64; 5],
    pub i: [f64; 3],
    pub a: [f64; 5],
}

pub fn step_polynomials<T: Scalar>(m: &LineMoments<T>) -> StepPolynomials {
    let h4 = m.ga4 - m.g2.abs2();
    let h3 = 4.0 * m.ga2_r - 4.0 * (m.g2 * m.yg.conj()).re();
    let h2 = 4.0 * m.r2 + 2.0 * m.ya2_ga2 - 4.0 * m.yg.abs2() - 2.0 * (m.y2 * m.g2.conj()).re();
    let h1 = 4.0 * m.ya2_r - 4.0 * (m.y2 * m.yg.conj()).re();
    let h0 = m.ya4 - m.y2.abs2();
    let i2 = m.ga2;
    let i1 = 2.0 * m.r;
    let i0 = m.ya2;
    let a4 = -h3 * i2 + 2.0 * h4 * i1;
    let a3 = -2.0 * h2 * i2 + h3 * i1 + 4.0 * h4 * i0;
    let a2 = -3.0 * h1 * i2 + 3.0 * h3 * i0;
    let a1 = -4.0 * h0 * i2 - h1 * i1 + 2.0 * h2 * i0;
    let a0 = -2.0 * h0 * i1 + h1 * i0;
    StepPolynomials {
        h: [h4, h3, h2, h1, h0],
        i: [i2, i1, i0],
        a: [a4, a3, a2, a1, a0],
    }
}

fn horner(c: &[f64], x: f64) -> f64 {
    c.iter().fold(0.0, |acc, &ci| acc * x + ci)
}

#[cfg(test)]
/// Kurtosis along the line at step `mu`, and whether `Q(μ)² > eps` (the candidate is usable).
pub fn line_kurtosis(p: &StepPolynomials, mu: f64) -> Option<f64> {
    line_kurtosis_above(p, mu, f64::EPSILON)
}

/// [`line_kurtosis`] with the candidate usable when `Q(μ)² > q2_floor`.
pub fn line_kurtosis_above(p: &StepPolynomials, mu: f64, q2_floor: f64) -> Option<f64> {
    let q = horner(&p.i, mu);
    let q2 = q * q;
    if q2 <= q2_floor || !q2.is_finite() {
        return None;
    }
    let k = horner(&p.h, mu) / q2 - 2.0;
    k.is_finite().then_some(k)
}

/// Optimal step size: the real part of each root of `a`, keeping the candidate that maximises
/// `s · K(μ)` (`s = ±1`) or `|K(μ)|` (`s = 0`); the first one on ties; 0 when none is usable.
#[cfg(test)]
pub fn optimal_step(p: &StepPolynomials, kurtsign: f64) -> f64 {
    optimal_step_above(p, kurtsign, f64::EPSILON)
}

/// [`optimal_step`] with candidates usable when `Q(μ)² > q2_floor` (a scale-relative floor
/// instead of the published absolute `eps`).
pub fn optimal_step_above(p: &StepPolynomials, kurtsign: f64, q2_floor: f64) -> f64 {
    let mut best: Option<(f64, f64)> = None;
    for root in poly_roots(&p.a).iter() {
        let mu = root.re;
        let Some(k) = line_kurtosis_above(p, mu, q2_floor) else {
            continue;
        };
        let score = if kurtsign == 0.0 {
            k.abs()
        } else {
            kurtsign * k
        };
        if best.is_none_or(|(_, s)| score > s) {
            best = Some((mu, score));
        }
    }
    best.map_or(0.0, |(mu, _)| mu)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scalar::C64;

    /// Moments of the line `y + μ γ` for explicit sample vectors (the slow, obvious way).
    fn line_moments(y: &[C64], g: &[C64]) -> LineMoments<C64> {
        let t = y.len() as f64;
        let mean = |f: &dyn Fn(C64, C64) -> C64| -> C64 {
            y.iter().zip(g).map(|(&a, &b)| f(a, b)).sum::<C64>() / t
        };
        let r = |a: C64, b: C64| (a * b.conj()).re;
        LineMoments {
            ya2: mean(&|a, _| C64::from(a.norm_sqr())).re,
            y2: mean(&|a, _| a * a),
            ya4: mean(&|a, _| C64::from(a.norm_sqr().powi(2))).re,
            ga2: mean(&|_, b| C64::from(b.norm_sqr())).re,
            g2: mean(&|_, b| b * b),
            ga4: mean(&|_, b| C64::from(b.norm_sqr().powi(2))).re,
            yg: mean(&|a, b| a * b),
            r: mean(&|a, b| C64::from(r(a, b))).re,
            ga2_r: mean(&|a, b| C64::from(b.norm_sqr() * r(a, b))).re,
            r2: mean(&|a, b| C64::from(r(a, b).powi(2))).re,
            ya2_ga2: mean(&|a, b| C64::from(a.norm_sqr() * b.norm_sqr())).re,
            ya2_r: mean(&|a, b| C64::from(a.norm_sqr() * r(a, b))).re,
        }
    }

    fn samples(seed: u64, len: usize) -> Vec<C64> {
        let mut s = seed;
        (0..len)
            .map(|_| {
                let mut next = || {
                    s = s
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
                };
                C64::new(next(), next().powi(3))
            })
            .collect()
    }

    #[test]
    fn polynomial_matches_direct_kurtosis_on_the_line() {
        let y = samples(1, 500);
        let g = samples(2, 500);
        let p = step_polynomials(&line_moments(&y, &g));
        for &mu in &[-2.0, -0.3, 0.0, 0.7, 3.0] {
            let line: Vec<C64> = y.iter().zip(&g).map(|(&a, &b)| a + b * mu).collect();
            let m = line_moments(&line, &line);
            let direct = kurtosis(m.ya2, m.y2, m.ya4);
            let poly = line_kurtosis(&p, mu).unwrap();
            assert!((direct - poly).abs() < 1e-10, "mu={mu}: {direct} vs {poly}");
        }
    }

    #[test]
    fn optimal_step_is_a_stationary_point_and_the_best_candidate() {
        let y = samples(3, 400);
        let g = samples(4, 400);
        let p = step_polynomials(&line_moments(&y, &g));
        for s in [-1.0, 0.0, 1.0] {
            let mu = optimal_step(&p, s);
            let score = |m: f64| {
                let k = line_kurtosis(&p, m).unwrap();
                if s == 0.0 {
                    k.abs()
                } else {
                    s * k
                }
            };
            let best = score(mu);
            // no point on a fine grid beats the exact line search by more than rounding
            for j in -400..=400 {
                let m = j as f64 * 0.05;
                assert!(score(m) <= best + 1e-9, "s={s}: mu={mu} beaten at {m}");
            }
        }
    }
}
