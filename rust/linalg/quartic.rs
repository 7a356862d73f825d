//! Roots of the real polynomial (degree ≤ 4) of the optimal step size, without allocation.
//!
//! The polynomial is made monic and its variable scaled by a power of two (exactly) so that its
//! roots are of order one. A quartic is then factored into two real quadratics: a first
//! factorization from the largest real root of Ferrari's resolvent cubic (closed form), refined
//! by Newton's method on the four equations that tie the factors' coefficients to the
//! polynomial's (which recovers the accuracy the depressed form loses); the quadratics are solved
//! without cancellation. A cubic has its real roots in closed form (Cardano or the trigonometric
//! form) and its complex pair from the real root. Every root is finally polished by Newton steps
//! on the polynomial, kept only when they reduce the residual (so repeated roots, where Newton
//! is slow, never get worse).
//!
//! The published reference (MATLAB `roots`) takes the eigenvalues of the companion matrix; the
//! roots agree with those to rounding (the tests compare both on random and ill-conditioned
//! polynomials), at a fraction of the cost and with no memory allocated.
// `!(a <= b)` is meant: it is true for NaN as well.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::scalar::C64;
use std::ops::Deref;

/// Leading coefficients below this fraction of the largest one are treated as zero: their roots
/// would lie beyond 1e100, where the step polynomial cannot be evaluated meaningfully.
const DEGREE_DROP: f64 = 1e-100;
const NEWTON_STEPS: usize = 4;
/// Newton steps at most on the factors of a quartic (it converges in two or three).
const FACTOR_STEPS: usize = 8;

/// Up to four complex roots, stored inline.
#[derive(Clone, Copy, Debug, Default)]
pub struct Roots {
    values: [C64; 4],
    len: usize,
}

impl Roots {
    fn push(&mut self, z: C64) {
        self.values[self.len] = z;
        self.len += 1;
    }
}

impl Deref for Roots {
    type Target = [C64];
    fn deref(&self) -> &[C64] {
        &self.values[..self.len]
    }
}

/// All complex roots of `coeffs[0] x^d + coeffs[1] x^{d-1} + … + coeffs[d]` (highest degree
/// first, `d ≤ 4`). Vanishing leading coefficients lower the degree, vanishing trailing ones
/// give roots at zero; the all-zero polynomial and non-finite coefficients give no roots.
pub fn poly_roots(coeffs: &[f64]) -> Roots {
    assert!(coeffs.len() <= 5, "polynomial degree above 4");
    let mut roots = Roots::default();
    if coeffs.iter().any(|c| !c.is_finite()) {
        return roots;
    }
    let largest = coeffs.iter().fold(0.0f64, |m, c| m.max(c.abs()));
    if largest == 0.0 {
        return roots;
    }
    let first = coeffs
        .iter()
        .position(|c| c.abs() > DEGREE_DROP * largest)
        .expect("a coefficient equals the maximum");
    let last = coeffs.iter().rposition(|&c| c != 0.0).expect("nonzero");
    for _ in last + 1..coeffs.len() {
        roots.push(C64::new(0.0, 0.0));
    }
    let degree = last - first;
    if degree == 0 {
        return roots;
    }
    // Monic with a nonzero constant term, then x = σ y with σ a power of two near the roots'
    // magnitude (the largest |p_k|^(1/k)): p(σ y)/σ^d has coefficients p_k / σ^k, of order one.
    let lead = coeffs[first];
    let mut p = [0.0f64; 5];
    for (pk, &c) in p.iter_mut().zip(&coeffs[first..=last]) {
        *pk = c / lead;
    }
    // One root far larger than the others (a leading coefficient near zero): it is −p₁ to
    // rounding, and the others are those of the polynomial without the leading term (the
    // perturbation is below rounding). Split before scaling, where the small roots' terms would
    // underflow.
    if degree >= 2 {
        let others = (2..=degree).fold(0.0f64, |m, k| {
            m.max((p[k].abs() / p[1].abs()).powf(1.0 / (k - 1) as f64))
        });
        if p[1] != 0.0 && p[1].abs() > ISOLATED_ROOT * others {
            roots.push(C64::new(-p[1], 0.0));
            for &z in poly_roots(&coeffs[first + 1..=last]).iter() {
                roots.push(z);
            }
            return roots;
        }
    }
    // The binary exponents suffice: σ = 2^max_k ⌊e_k / k⌉ with e_k that of p_k.
    let exponent = (1..=degree)
        .filter(|&k| p[k] != 0.0)
        .map(|k| (binary_exponent(p[k]) as f64 / k as f64).round() as i32)
        .max()
        .unwrap_or(0);
    let sigma = 2f64.powi(exponent);
    // Divided σ once per power: each intermediate lies between p_k and the result, so nothing
    // overflows, and dividing by a power of two is exact.
    for (k, pk) in p.iter_mut().enumerate().take(degree + 1) {
        for _ in 0..k {
            *pk /= sigma;
        }
    }
    let q = &p[..=degree];
    let mut found = [C64::new(0.0, 0.0); 4];
    match degree {
        1 => found[0] = C64::new(-q[1], 0.0),
        2 => found[..2].copy_from_slice(&quadratic(q[1], q[2])),
        3 => found[..3].copy_from_slice(&cubic(q[1], q[2], q[3])),
        _ => found.copy_from_slice(&quartic(q[1], q[2], q[3], q[4])),
    }
    let found = &mut found[..degree];
    for z in found.iter_mut() {
        *z = polish(q, *z);
    }
    let mut error = worst_backward_error(q, found);
    if degree > 2 && !(error <= ACCEPTED_BACKWARD_ERROR) {
        // Roots of very different magnitudes: the small ones are lost in the closed forms'
        // shifts, the largest is accurate. Divided out (from the constant term, the stable
        // direction for the largest root), the rest is solved at its own scale.
        let mut other = [C64::new(0.0, 0.0); 4];
        if deflate_largest(q, found, &mut other[..degree]) {
            let e = worst_backward_error(q, &other[..degree]);
            if e < error {
                found.copy_from_slice(&other[..degree]);
                error = e;
            }
        }
    }
    if degree > 2 && !(error <= ACCEPTED_BACKWARD_ERROR) {
        // Still not at rounding level (an unlucky cancellation): Aberth's simultaneous
        // iteration from the root radii of the Newton polygon, kept if it does better.
        let mut other = [C64::new(0.0, 0.0); 4];
        let other = &mut other[..degree];
        newton_polygon_start(q, other);
        aberth(q, other);
        if worst_backward_error(q, other) < error {
            found.copy_from_slice(other);
        }
    }
    for &z in found.iter() {
        if z.re.is_finite() && z.im.is_finite() {
            roots.push(z * sigma);
        }
    }
    roots
}

/// The largest root of `found` (real, or a complex pair) divided out of the monic `p`, the
/// quotient's roots by [`poly_roots`]: all roots into `out`; false if nothing could be divided.
fn deflate_largest(p: &[f64], found: &[C64], out: &mut [C64]) -> bool {
    let d = p.len() - 1;
    let big = (0..found.len()).fold(0, |b, i| {
        if found[i].norm() > found[b].norm() {
            i
        } else {
            b
        }
    });
    let z = found[big];
    let pair = z.im != 0.0;
    // Divisor x − r, or x² + α x + β for the pair; quotient from the constant term up.
    let (alpha, beta) = if pair {
        (-2.0 * z.re, z.norm_sqr())
    } else {
        (-z.re, 0.0)
    };
    let divisor = if pair { beta } else { alpha };
    if !(divisor != 0.0 && divisor.is_finite()) || d < 3 {
        return false;
    }
    let m = if pair { d - 2 } else { d - 1 };
    let mut s = [0.0f64; 5];
    // p_k = s_k + α s_{k-1} + β s_{k-2} (pair) or p_k = s_k + α s_{k-1} (linear), so from
    // the bottom: s_{k-2} = (p_k − s_k − α s_{k-1}) / β, or s_{k-1} = (p_k − s_k) / α.
    let at = |s: &[f64; 5], k: usize| if k <= m { s[k] } else { 0.0 };
    if pair {
        for k in (2..=d).rev() {
            s[k - 2] = (p[k] - at(&s, k) - alpha * at(&s, k - 1)) / beta;
        }
    } else {
        for k in (1..=d).rev() {
            s[k - 1] = (p[k] - at(&s, k)) / alpha;
        }
    }
    let rest = poly_roots(&s[..=m]);
    if rest.len() != m {
        return false;
    }
    out[..m].copy_from_slice(&rest);
    out[m] = z;
    if pair {
        out[m + 1] = z.conj();
    }
    for o in out.iter_mut() {
        *o = polish(p, *o);
    }
    true
}

/// A root this many times larger than all the others is split off directly.
const ISOLATED_ROOT: f64 = 1e17;

/// Backward errors up to this are accepted from the closed forms (a few units of rounding).
const ACCEPTED_BACKWARD_ERROR: f64 = 8.0 * f64::EPSILON;
/// Sweeps at most of [`aberth`] (it converges in a handful, linearly at repeated roots).
const ABERTH_STEPS: usize = 100;

/// The largest backward error `|p(z)| / Σ |p_k| |z|^k` of the roots `z`.
fn worst_backward_error(p: &[f64], roots: &[C64]) -> f64 {
    let mut worst = 0.0f64;
    for &z in roots {
        let (v, s) = if z.im == 0.0 {
            let (mut v, mut s) = (0.0f64, 0.0);
            let r = z.re.abs();
            for &c in p {
                v = v * z.re + c;
                s = s * r + c.abs();
            }
            (v.abs(), s)
        } else {
            let (mut v, mut s) = (C64::new(0.0, 0.0), 0.0);
            let r = z.norm();
            for &c in p {
                v = v * z + c;
                s = s * r + c.abs();
            }
            (v.norm(), s)
        };
        let e = if s > 0.0 { v / s } else { 0.0 };
        if !(e <= worst) {
            worst = e; // NaN propagates
        }
    }
    worst
}

/// Starting points for [`aberth`]: on circles of the radii the Newton polygon of the
/// coefficients' magnitudes gives (as many roots on each as its edge spans), spread in angle.
fn newton_polygon_start(p: &[f64], z: &mut [C64]) {
    let d = p.len() - 1;
    // Points (j, log|a_j|) of the coefficient of x^j; the upper convex hull from j = 0 to d.
    let log = |j: usize| p[d - j].abs().ln();
    let mut hull = [0usize; 5];
    let mut len = 0;
    for j in 0..=d {
        if p[d - j] == 0.0 {
            continue;
        }
        while len >= 2 {
            let (a, b) = (hull[len - 2], hull[len - 1]);
            // b lies on or below the chord from a to j: not a hull vertex
            let cross = (log(b) - log(a)) * (j - a) as f64 - (log(j) - log(a)) * (b - a) as f64;
            if cross <= 0.0 {
                len -= 1;
            } else {
                break;
            }
        }
        hull[len] = j;
        len += 1;
    }
    let mut k = 0;
    for e in 1..len {
        let (j1, j2) = (hull[e - 1], hull[e]);
        let radius = ((log(j1) - log(j2)) / (j2 - j1) as f64).exp();
        for _ in j1..j2 {
            let angle = std::f64::consts::TAU * k as f64 / d as f64 + 0.4;
            z[k] = C64::from_polar(radius, angle);
            k += 1;
        }
    }
}

/// Aberth–Ehrlich simultaneous iteration on all roots (updated in place, in turn).
fn aberth(p: &[f64], z: &mut [C64]) {
    let d = z.len();
    for _ in 0..ABERTH_STEPS {
        let mut moved = false;
        for i in 0..d {
            let (v, dv) = eval_with_derivative(p, z[i]);
            if v.norm_sqr() == 0.0 {
                continue;
            }
            let mut repulsion = C64::new(0.0, 0.0);
            for j in (0..d).filter(|&j| j != i) {
                let gap = z[i] - z[j];
                if gap.norm_sqr() > 0.0 {
                    repulsion += gap.inv();
                }
            }
            let newton = v / dv;
            let step = newton / (C64::new(1.0, 0.0) - newton * repulsion);
            if !(step.re.is_finite() && step.im.is_finite()) {
                continue;
            }
            z[i] -= step;
            moved |= step.norm() > 4.0 * f64::EPSILON * z[i].norm();
        }
        if !moved {
            break;
        }
    }
}

/// The binary exponent of a finite nonzero `x` (`⌊log2 |x|⌋`, subnormals included).
fn binary_exponent(x: f64) -> i32 {
    let biased = ((x.to_bits() >> 52) & 0x7ff) as i32;
    if biased == 0 {
        // subnormal: scaled into the normal range first
        binary_exponent(x * 2f64.powi(64)) - 64
    } else {
        biased - 1023
    }
}

/// Roots of `x² + b x + c` without cancellation.
fn quadratic(b: f64, c: f64) -> [C64; 2] {
    let disc = b * b - 4.0 * c;
    if disc >= 0.0 {
        let q = -0.5 * (b + disc.sqrt().copysign(b));
        if q == 0.0 {
            [C64::new(0.0, 0.0); 2]
        } else {
            [C64::new(q, 0.0), C64::new(c / q, 0.0)]
        }
    } else {
        let im = 0.5 * (-disc).sqrt();
        [C64::new(-0.5 * b, im), C64::new(-0.5 * b, -im)]
    }
}

/// `x³ + a x² + b x + c` and its derivative at a real `x`.
fn cubic_value(a: f64, b: f64, c: f64, x: f64) -> (f64, f64) {
    (((x + a) * x + b) * x + c, (3.0 * x + 2.0 * a) * x + b)
}

/// Newton steps on the cubic from a real `x`, kept while they reduce the residual.
fn polish_cubic(a: f64, b: f64, c: f64, mut x: f64) -> f64 {
    let (mut value, mut deriv) = cubic_value(a, b, c, x);
    for _ in 0..NEWTON_STEPS {
        if value == 0.0 || deriv == 0.0 {
            break;
        }
        let candidate = x - value / deriv;
        let (v, d) = cubic_value(a, b, c, candidate);
        if !(v.abs() < value.abs()) {
            break;
        }
        (x, value, deriv) = (candidate, v, d);
    }
    x
}

/// The real roots of `x³ + a x² + b x + c` in closed form, largest first, polished; one root
/// when the other two are a complex pair.
fn real_cubic_roots(a: f64, b: f64, c: f64) -> ([f64; 3], usize) {
    // x = t − a/3: t³ + P t + Q.
    let shift = a / 3.0;
    let p = b - a * shift;
    let q = (2.0 * shift * shift - b) * shift + c;
    let half_q = 0.5 * q;
    let third_p = p / 3.0;
    let disc = half_q * half_q + third_p * third_p * third_p;
    if disc > 0.0 || p >= 0.0 {
        // One real root (Cardano), with the cube root taken where nothing cancels.
        let u = (-half_q - disc.max(0.0).sqrt().copysign(half_q)).cbrt();
        let t = if u != 0.0 { u - third_p / u } else { 0.0 };
        ([polish_cubic(a, b, c, t - shift), 0.0, 0.0], 1)
    } else {
        // Three real roots: t = 2ρ cos(φ − 2πk/3) with cos 3φ = −Q / (2ρ³).
        let rho = (-third_p).sqrt();
        let cos3 = (-half_q / (rho * rho * rho)).clamp(-1.0, 1.0);
        let phi = cos3.acos() / 3.0;
        let third = 2.0 * std::f64::consts::FRAC_PI_3;
        let mut r = [0.0; 3];
        for (k, rk) in r.iter_mut().enumerate() {
            let t = 2.0 * rho * (phi - third * k as f64).cos();
            *rk = polish_cubic(a, b, c, t - shift);
        }
        (r, 3)
    }
}

/// Roots of `x³ + a x² + b x + c` (`c ≠ 0`).
fn cubic(a: f64, b: f64, c: f64) -> [C64; 3] {
    let (real, count) = real_cubic_roots(a, b, c);
    if count == 3 {
        return real.map(|r| C64::new(r, 0.0));
    }
    // The other two from (x − r)(x² + e x + f): e = a + r, f = −c / r (forward for the linear
    // coefficient, backward for the constant, where neither cancels).
    let r = real[0];
    let e = a + r;
    let f = if r != 0.0 { -c / r } else { b };
    let [z1, z2] = quadratic(e, f);
    [C64::new(r, 0.0), z1, z2]
}

/// Roots of `x⁴ + a x³ + b x² + c x + d` (`d ≠ 0`, coefficients of order one).
fn quartic(a: f64, b: f64, c: f64, d: f64) -> [C64; 4] {
    let mut f = first_factors(a, b, c, d);
    refine_factors(a, b, c, d, &mut f);
    let [a1, b1, a2, b2] = f;
    let [z1, z2] = quadratic(a1, b1);
    let [z3, z4] = quadratic(a2, b2);
    [z1, z2, z3, z4]
}

/// A factorization `(x² + α₁ x + β₁)(x² + α₂ x + β₂)` of the quartic by Ferrari's method, as
/// `[α₁, β₁, α₂, β₂]`.
fn first_factors(a: f64, b: f64, c: f64, d: f64) -> [f64; 4] {
    // x = z − a/4: z⁴ + p z² + q z + r.
    let s4 = 0.25 * a;
    let s2 = s4 * s4;
    let p = b - 6.0 * s2;
    let q = c - 2.0 * b * s4 + 8.0 * s2 * s4;
    let r = d - c * s4 + b * s2 - 3.0 * s2 * s2;
    // z⁴ + p z² + q z + r = (z² + m)² − (s z − q/(2s))² with s² = 2m − p, where m is a root of
    // the resolvent m³ − (p/2) m² − r m + (p r/2 − q²/8); its largest root has 2m ≥ p.
    let (res, _) = real_cubic_roots(-0.5 * p, -r, 0.5 * p * r - 0.125 * q * q);
    let m = res[0].max(0.5 * p);
    let s_sq = 2.0 * m - p;
    let s = s_sq.sqrt();
    // β₂ − β₁ = q / s; where s is at rounding level (q ≈ 0) from β₁ β₂ = r instead.
    let tiny = f64::EPSILON.sqrt() * (m.abs() + p.abs());
    let half_gap = if s_sq > tiny {
        0.5 * q / s
    } else {
        (m * m - r).max(0.0).sqrt().copysign(q)
    };
    let (beta1, beta2) = (m - half_gap, m + half_gap);
    // Back to x: (x + a/4)² ± s (x + a/4) + β.
    [
        2.0 * s4 + s,
        s2 + s * s4 + beta1,
        2.0 * s4 - s,
        s2 - s * s4 + beta2,
    ]
}

/// Residual of the factorization `f = [α₁, β₁, α₂, β₂]` against the quartic's coefficients.
fn factor_residual(a: f64, b: f64, c: f64, d: f64, f: &[f64; 4]) -> [f64; 4] {
    let [a1, b1, a2, b2] = *f;
    [
        a1 + a2 - a,
        b1 + b2 + a1 * a2 - b,
        a1 * b2 + a2 * b1 - c,
        b1 * b2 - d,
    ]
}

/// Newton's method on the factors' coefficients, kept while the residual decreases.
fn refine_factors(a: f64, b: f64, c: f64, d: f64, f: &mut [f64; 4]) {
    let size = |v: &[f64; 4]| v.iter().map(|x| x * x).sum::<f64>();
    let mut res = factor_residual(a, b, c, d, f);
    let mut err = size(&res);
    // Residuals at the rounding of the coefficients themselves cannot improve.
    let floor = (4.0 * f64::EPSILON).powi(2) * (1.0 + a * a + b * b + c * c + d * d);
    for _ in 0..FACTOR_STEPS {
        if !(err > floor) {
            break;
        }
        let [a1, b1, a2, b2] = *f;
        let jacobian = [
            [1.0, 0.0, 1.0, 0.0],
            [a2, 1.0, a1, 1.0],
            [b2, a2, b1, a1],
            [0.0, b2, 0.0, b1],
        ];
        let Some(step) = solve4(jacobian, res) else {
            break;
        };
        let mut next = *f;
        for (x, s) in next.iter_mut().zip(step) {
            *x -= s;
        }
        let next_res = factor_residual(a, b, c, d, &next);
        let next_err = size(&next_res);
        if !(next_err < err) {
            break;
        }
        (*f, res, err) = (next, next_res, next_err);
    }
}

/// `J⁻¹ r` by Gaussian elimination with partial pivoting; None when `J` is singular.
fn solve4(mut j: [[f64; 4]; 4], mut r: [f64; 4]) -> Option<[f64; 4]> {
    for col in 0..4 {
        let pivot = (col..4).fold(col, |best, row| {
            if j[row][col].abs() > j[best][col].abs() {
                row
            } else {
                best
            }
        });
        if !(j[pivot][col].abs() > 0.0) {
            return None;
        }
        j.swap(col, pivot);
        r.swap(col, pivot);
        for row in col + 1..4 {
            let factor = j[row][col] / j[col][col];
            let pivot_row = j[col];
            for (x, &p) in j[row].iter_mut().zip(&pivot_row).skip(col) {
                *x -= factor * p;
            }
            r[row] -= factor * r[col];
        }
    }
    let mut x = [0.0; 4];
    for row in (0..4).rev() {
        let mut s = r[row];
        for k in row + 1..4 {
            s -= j[row][k] * x[k];
        }
        x[row] = s / j[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// [`polish`] for a real root.
fn polish_real(p: &[f64], mut x: f64) -> f64 {
    let eval = |x: f64| {
        let (mut value, mut deriv) = (p[0], 0.0);
        for &c in &p[1..] {
            deriv = deriv * x + value;
            value = value * x + c;
        }
        (value, deriv)
    };
    let (mut value, mut deriv) = eval(x);
    for _ in 0..NEWTON_STEPS {
        if value == 0.0 || deriv == 0.0 {
            break;
        }
        let candidate = x - value / deriv;
        let (v, d) = eval(candidate);
        if !(v.abs() < value.abs()) {
            break;
        }
        (x, value, deriv) = (candidate, v, d);
    }
    x
}

/// `(p(x), p'(x))` by Horner's rule.
fn eval_with_derivative(p: &[f64], x: C64) -> (C64, C64) {
    let mut value = C64::new(p[0], 0.0);
    let mut deriv = C64::new(0.0, 0.0);
    for &c in &p[1..] {
        deriv = deriv * x + value;
        value = value * x + c;
    }
    (value, deriv)
}

/// Newton steps on `p` from `x`, kept while they reduce the residual (in real arithmetic for a
/// real `x`).
fn polish(p: &[f64], mut x: C64) -> C64 {
    if x.im == 0.0 {
        return C64::new(polish_real(p, x.re), 0.0);
    }
    let (mut value, mut deriv) = eval_with_derivative(p, x);
    for _ in 0..NEWTON_STEPS {
        if value.norm_sqr() == 0.0 || deriv.norm_sqr() == 0.0 {
            break;
        }
        let candidate = x - value / deriv;
        let (v, d) = eval_with_derivative(p, candidate);
        let better = v.norm_sqr() < value.norm_sqr();
        if !better {
            break;
        }
        x = candidate;
        value = v;
        deriv = d;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    /// The published method: eigenvalues of the companion matrix (faer), polished the same way
    /// (the solver this module replaced).
    fn companion_roots(coeffs: &[f64]) -> Vec<C64> {
        let scale = coeffs.iter().fold(0.0f64, |m, c| m.max(c.abs()));
        let first = coeffs
            .iter()
            .position(|c| c.abs() > DEGREE_DROP * scale)
            .unwrap();
        let last = coeffs.iter().rposition(|&c| c != 0.0).unwrap();
        let mut roots = vec![C64::new(0.0, 0.0); coeffs.len() - 1 - last];
        let p: Vec<f64> = coeffs[first..=last]
            .iter()
            .map(|c| c / coeffs[first])
            .collect();
        let d = p.len() - 1;
        if d == 0 {
            return roots;
        }
        let companion = Mat::<f64>::from_fn(d, d, |i, j| {
            if i == 0 {
                -p[j + 1]
            } else if i == j + 1 {
                1.0
            } else {
                0.0
            }
        });
        for v in companion.eigenvalues().unwrap() {
            roots.push(polish(&p, v));
        }
        roots
    }

    fn real_sorted(roots: &[C64]) -> Vec<f64> {
        let mut r: Vec<f64> = roots.iter().map(|z| z.re).collect();
        r.sort_by(|a, b| a.partial_cmp(b).unwrap());
        r
    }

    fn assert_close(got: &[f64], want: &[f64], tol: f64) {
        assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
        for (g, w) in got.iter().zip(want) {
            assert!(
                (g - w).abs() <= tol * (1.0 + w.abs()),
                "{got:?} vs {want:?}"
            );
        }
    }

    /// Coefficients (highest degree first) of `lead · Π (x − r)` for real and conjugate-pair
    /// roots (`(re, im)` with `im > 0` standing for the pair).
    fn from_roots(lead: f64, real: &[f64], pairs: &[(f64, f64)]) -> Vec<f64> {
        let mut c = vec![lead];
        let mut times = |factor: &[f64]| {
            let mut next = vec![0.0; c.len() + factor.len() - 1];
            for (i, &ci) in c.iter().enumerate() {
                for (j, &fj) in factor.iter().enumerate() {
                    next[i + j] += ci * fj;
                }
            }
            c = next;
        };
        for &r in real {
            times(&[1.0, -r]);
        }
        for &(re, im) in pairs {
            times(&[1.0, -2.0 * re, re * re + im * im]);
        }
        c
    }

    /// Backward error of a root: `|p(z)| / Σ |p_k| |z|^k`.
    fn backward_error(coeffs: &[f64], z: C64) -> f64 {
        let (mut v, mut s) = (C64::new(0.0, 0.0), 0.0);
        for &c in coeffs {
            v = v * z + c;
            s = s * z.norm() + c.abs();
        }
        if s == 0.0 {
            0.0
        } else {
            v.norm() / s
        }
    }

    /// The largest distance between the two root sets under their best matching.
    fn matched_distance(a: &[C64], b: &[C64]) -> f64 {
        assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
        let n = a.len();
        let mut perm: Vec<usize> = (0..n).collect();
        let mut best = f64::INFINITY;
        // Heap's algorithm over at most 4! orders.
        fn visit(k: usize, perm: &mut Vec<usize>, f: &mut dyn FnMut(&[usize])) {
            if k <= 1 {
                f(perm);
                return;
            }
            for i in 0..k {
                visit(k - 1, perm, f);
                let j = if k.is_multiple_of(2) { i } else { 0 };
                perm.swap(j, k - 1);
            }
        }
        visit(n, &mut perm, &mut |p| {
            let d = (0..n)
                .map(|i| (a[i] - b[p[i]]).norm() / (1.0 + b[p[i]].norm()))
                .fold(0.0, f64::max);
            best = best.min(d);
        });
        best
    }

    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (u, v) = (self.uniform().max(1e-300), self.uniform());
            (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
        }
    }

    /// Both solvers on one polynomial: the same number of roots, each of ours with a backward
    /// error at rounding level or no worse than the companion's, and (for well-separated roots)
    /// the same roots.
    fn compare(coeffs: &[f64], separated: bool) {
        let ours = poly_roots(coeffs);
        let theirs = companion_roots(coeffs);
        assert_eq!(
            ours.len(),
            theirs.len(),
            "{coeffs:?}: {ours:?} vs {theirs:?}"
        );
        let worst = |r: &[C64]| {
            r.iter()
                .map(|&z| backward_error(coeffs, z))
                .fold(0.0, f64::max)
        };
        let (mine, ref_err) = (worst(&ours), worst(&theirs));
        assert!(
            mine <= 1e-14f64.max(4.0 * ref_err),
            "{coeffs:?}: backward error {mine:e} vs companion {ref_err:e}: {ours:?} vs {theirs:?}"
        );
        if separated {
            let d = matched_distance(&ours, &theirs);
            assert!(d <= 1e-9, "{coeffs:?}: {ours:?} vs {theirs:?} ({d:e})");
        }
    }

    #[test]
    fn four_distinct_real_roots() {
        // (x-1)(x-2)(x-3)(x+4) = x⁴ - 2x³ - 13x² + 38x - 24
        let r = poly_roots(&[1.0, -2.0, -13.0, 38.0, -24.0]);
        assert_close(&real_sorted(&r), &[-4.0, 1.0, 2.0, 3.0], 1e-12);
        assert!(r.iter().all(|z| z.im.abs() < 1e-12));
    }

    #[test]
    fn scaled_coefficients_same_roots() {
        let r = poly_roots(&[-3e-7, 6e-7, 39e-7, -114e-7, 72e-7]);
        assert_close(&real_sorted(&r), &[-4.0, 1.0, 2.0, 3.0], 1e-12);
    }

    #[test]
    fn complex_pair() {
        // (x² + 1)(x - 2)(x + 0.5) = x⁴ - 1.5x³ + 0x² - 1.5x - 1
        let r = poly_roots(&[1.0, -1.5, 0.0, -1.5, -1.0]);
        assert_eq!(r.len(), 4);
        let imag: Vec<f64> = r
            .iter()
            .filter(|z| z.im.abs() > 0.5)
            .map(|z| z.im)
            .collect();
        assert_eq!(imag.len(), 2);
        assert!(imag.iter().all(|v| (v.abs() - 1.0).abs() < 1e-12));
        assert_close(&real_sorted(&r), &[-0.5, 0.0, 0.0, 2.0], 1e-12);
    }

    #[test]
    fn repeated_roots() {
        // (x-1)²(x+2)² = x⁴ + 2x³ - 3x² - 4x + 4
        let r = poly_roots(&[1.0, 2.0, -3.0, -4.0, 4.0]);
        assert_close(&real_sorted(&r), &[-2.0, -2.0, 1.0, 1.0], 1e-7);
        // quadruple root at 0.5: (x - 0.5)⁴
        let r = poly_roots(&[1.0, -2.0, 1.5, -0.5, 0.0625]);
        assert_close(&real_sorted(&r), &[0.5; 4], 1e-3);
        // a repeated complex pair: (x² + 1)²
        let r = poly_roots(&[1.0, 0.0, 2.0, 0.0, 1.0]);
        assert_close(&real_sorted(&r), &[0.0; 4], 1e-7);
        assert!(r.iter().all(|z| (z.im.abs() - 1.0).abs() < 1e-7), "{r:?}");
    }

    #[test]
    fn degree_drop() {
        // leading zero: cubic (x-1)(x-2)(x-3)
        let r = poly_roots(&[0.0, 1.0, -6.0, 11.0, -6.0]);
        assert_close(&real_sorted(&r), &[1.0, 2.0, 3.0], 1e-12);
        // two leading zeros: quadratic 2x² - 8
        let r = poly_roots(&[0.0, 0.0, 2.0, 0.0, -8.0]);
        assert_close(&real_sorted(&r), &[-2.0, 2.0], 1e-14);
        // linear
        let r = poly_roots(&[0.0, 0.0, 0.0, 4.0, -2.0]);
        assert_close(&real_sorted(&r), &[0.5], 1e-15);
        // negligible leading coefficient
        let r = poly_roots(&[1e-300, 1.0, -6.0, 11.0, -6.0]);
        assert_close(&real_sorted(&r), &[1.0, 2.0, 3.0], 1e-12);
        // small but not negligible: one huge root, three ordinary ones
        let r = poly_roots(&[1e-20, 1.0, -6.0, 11.0, -6.0]);
        assert_close(&real_sorted(&r), &[-1e20, 1.0, 2.0, 3.0], 1e-12);
    }

    #[test]
    fn zero_roots_and_degenerate_polynomials() {
        // x²(x-1)(x+1) = x⁴ - x²
        let r = poly_roots(&[1.0, 0.0, -1.0, 0.0, 0.0]);
        assert_close(&real_sorted(&r), &[-1.0, 0.0, 0.0, 1.0], 1e-14);
        assert!(poly_roots(&[0.0; 5]).is_empty());
        assert!(poly_roots(&[0.0, 0.0, 0.0, 0.0, 3.0]).is_empty());
        assert!(poly_roots(&[1.0, f64::NAN, 0.0, 0.0, 1.0]).is_empty());
        // x⁴ = 0 and x⁴ + 1 (biquadratic, no real root)
        assert_close(
            &real_sorted(&poly_roots(&[2.0, 0.0, 0.0, 0.0, 0.0])),
            &[0.0; 4],
            0.0,
        );
        let r = poly_roots(&[1.0, 0.0, 0.0, 0.0, 1.0]);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert_close(&real_sorted(&r), &[-h, -h, h, h], 1e-14);
    }

    #[test]
    fn wide_dynamic_range() {
        // roots 1e-6, 1, 1e3, 1e6
        let roots = [1e-6, 1.0, 1e3, 1e6];
        let c = from_roots(1.0, &roots, &[]);
        let got = real_sorted(&poly_roots(&c));
        for (g, w) in got.iter().zip(&roots) {
            assert!((g - w).abs() <= 1e-9 * w, "{got:?}");
        }
    }

    #[test]
    fn huge_and_tiny_scales() {
        // roots scaled by 1e-70 … 1e20 (coefficients down to 1e-280, up to 1e80; beyond, the
        // leading coefficient falls under DEGREE_DROP of the largest)
        for scale in [1e-70, 1e-20, 1e20] {
            let c = from_roots(1.0, &[-2.0 * scale, 0.5 * scale], &[(scale, 0.25 * scale)]);
            let got: Vec<f64> = real_sorted(&poly_roots(&c))
                .iter()
                .map(|v| v / scale)
                .collect();
            assert_close(&got, &[-2.0, 0.5, 1.0, 1.0], 1e-12);
            compare(&c, false);
        }
        // the coefficients' common scale never matters
        for lead in [1e-300, 1e-30, 1e30, 1e300] {
            let c = from_roots(lead, &[-2.0, 0.5], &[(1.0, 0.25)]);
            let r = poly_roots(&c);
            assert_close(&real_sorted(&r), &[-2.0, 0.5, 1.0, 1.0], 1e-12);
        }
    }

    #[test]
    fn agrees_with_the_companion_matrix_on_random_polynomials() {
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        for _ in 0..1000 {
            // random coefficients of random magnitudes (degrees 1 … 4 by leading zeros)
            let mut c = [0.0; 5];
            for v in c.iter_mut() {
                *v = rng.normal() * 10f64.powf(4.0 * (rng.uniform() - 0.5));
            }
            let zeros = (rng.uniform() * 6.0) as usize;
            if zeros < 4 && rng.uniform() < 0.3 {
                c[..zeros].fill(0.0);
            }
            compare(&c, false);
        }
        for _ in 0..1000 {
            // from well-separated roots: real, pairs, mixed, spread over decades
            let kind = (rng.uniform() * 3.0) as usize;
            let mut real = Vec::new();
            let mut pairs = Vec::new();
            let mag = |rng: &mut Rng| rng.normal() * 10f64.powf(2.0 * (rng.uniform() - 0.5));
            match kind {
                0 => real.extend((0..4).map(|_| mag(&mut rng))),
                1 => {
                    real.extend((0..2).map(|_| mag(&mut rng)));
                    pairs.push((mag(&mut rng), mag(&mut rng).abs() + 1e-3));
                }
                _ => {
                    for _ in 0..2 {
                        pairs.push((mag(&mut rng), mag(&mut rng).abs() + 1e-3));
                    }
                }
            }
            let all: Vec<C64> = real
                .iter()
                .map(|&r| C64::new(r, 0.0))
                .chain(
                    pairs
                        .iter()
                        .flat_map(|&(re, im)| [C64::new(re, im), C64::new(re, -im)]),
                )
                .collect();
            // well separated: every gap at least 1e-2 of the roots' size
            let separated = all.iter().enumerate().all(|(i, a)| {
                all[i + 1..]
                    .iter()
                    .all(|b| (a - b).norm() > 1e-2 * (1.0 + a.norm().max(b.norm())))
            });
            let c = from_roots(rng.normal(), &real, &pairs);
            compare(&c, separated);
        }
    }

    #[test]
    fn agrees_with_the_companion_matrix_on_ill_conditioned_polynomials() {
        let mut rng = Rng(0x2545_F491_4F6C_DD1D);
        for _ in 0..500 {
            let r = rng.normal();
            let s = rng.normal();
            let eps = 10f64.powf(-1.0 - 10.0 * rng.uniform());
            let cases = [
                // double, triple and quadruple real roots, nearly repeated roots
                from_roots(1.0, &[r, r, s, s + 1.0], &[]),
                from_roots(1.0, &[r, r, r, s], &[]),
                from_roots(1.0, &[r; 4], &[]),
                from_roots(1.0, &[r, r + eps, s, s - eps], &[]),
                // a repeated complex pair, a pair close to the real axis
                from_roots(1.0, &[], &[(r, s.abs() + 0.1), (r, s.abs() + 0.1)]),
                from_roots(1.0, &[r, s], &[(r, eps)]),
                // leading coefficient near zero: lower degree or one huge root
                {
                    let mut c = from_roots(1.0, &[r, s, s + 2.0], &[]);
                    c.insert(0, eps * 1e-90 * rng.normal());
                    c
                },
                {
                    let mut c = from_roots(1.0, &[r, s, s + 2.0], &[]);
                    c.insert(0, eps * rng.normal());
                    c
                },
                // a tiny constant: a root near zero
                from_roots(1.0, &[r, s, s + 2.0, eps * 1e-6], &[]),
            ];
            for c in &cases {
                compare(c, false);
            }
            // an isolated huge root: all four roots found (not one small root three times)
            let (r2, s2) = (r.abs() + 0.5, -(s.abs() + 0.5));
            let mut c = from_roots(1.0, &[r2, s2, r2 + 1.0], &[]);
            c.insert(0, 10f64.powf(-20.0 - 80.0 * rng.uniform()) * rng.normal());
            compare(&c, true);
        }
    }
}
