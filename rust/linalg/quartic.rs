//! Roots of the real polynomial (degree ≤ 4) of the optimal step size.
//!
//! Like the published reference (MATLAB `roots`), roots are the eigenvalues of the companion
//! matrix; they are then polished by Newton steps on the polynomial (kept only when they reduce
//! the residual, so repeated roots — where Newton is slow — never get worse).
use crate::scalar::C64;
use faer::Mat;

/// Leading coefficients below this fraction of the largest one are treated as zero: their roots
/// would lie beyond 1e100, where the step polynomial cannot be evaluated meaningfully.
const DEGREE_DROP: f64 = 1e-100;
const NEWTON_STEPS: usize = 4;

/// All complex roots of `coeffs[0] x^d + coeffs[1] x^{d-1} + … + coeffs[d]` (highest degree
/// first, `d ≤ 4`). Vanishing leading coefficients lower the degree, vanishing trailing ones
/// give roots at zero; the all-zero polynomial and non-finite coefficients give no roots.
pub fn poly_roots(coeffs: &[f64]) -> Vec<C64> {
    assert!(coeffs.len() <= 5, "polynomial degree above 4");
    if coeffs.iter().any(|c| !c.is_finite()) {
        return Vec::new();
    }
    let scale = coeffs.iter().fold(0.0f64, |m, c| m.max(c.abs()));
    if scale == 0.0 {
        return Vec::new();
    }
    let first = coeffs
        .iter()
        .position(|c| c.abs() > DEGREE_DROP * scale)
        .expect("a coefficient equals the maximum");
    let last = coeffs.iter().rposition(|&c| c != 0.0).expect("nonzero");
    let mut roots = vec![C64::new(0.0, 0.0); coeffs.len() - 1 - last];
    // Monic polynomial with nonzero constant term.
    let lead = coeffs[first];
    let p: Vec<f64> = coeffs[first..=last].iter().map(|c| c / lead).collect();
    let degree = p.len() - 1;
    let mut found = match degree {
        0 => Vec::new(),
        1 => vec![C64::new(-p[1], 0.0)],
        2 => quadratic(p[1], p[2]).to_vec(),
        _ => companion_roots(&p),
    };
    for r in &mut found {
        *r = polish(&p, *r);
    }
    roots.extend(found);
    roots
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

/// Eigenvalues of the companion matrix of the monic polynomial `p` (`p[0] = 1`).
fn companion_roots(p: &[f64]) -> Vec<C64> {
    let d = p.len() - 1;
    let companion = Mat::<f64>::from_fn(d, d, |i, j| {
        if i == 0 {
            -p[j + 1]
        } else if i == j + 1 {
            1.0
        } else {
            0.0
        }
    });
    match companion.eigenvalues() {
        Ok(values) => values
            .into_iter()
            .filter(|v| v.re.is_finite() && v.im.is_finite())
            .collect(),
        Err(_) => Vec::new(),
    }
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

fn polish(p: &[f64], mut x: C64) -> C64 {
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
    }

    #[test]
    fn zero_roots_and_degenerate_polynomials() {
        // x²(x-1)(x+1) = x⁴ - x²
        let r = poly_roots(&[1.0, 0.0, -1.0, 0.0, 0.0]);
        assert_close(&real_sorted(&r), &[-1.0, 0.0, 0.0, 1.0], 1e-14);
        assert!(poly_roots(&[0.0; 5]).is_empty());
        assert!(poly_roots(&[0.0, 0.0, 0.0, 0.0, 3.0]).is_empty());
        assert!(poly_roots(&[1.0, f64::NAN, 0.0, 0.0, 1.0]).is_empty());
    }

    #[test]
    fn wide_dynamic_range() {
        // roots 1e-6, 1, 1e3, 1e6
        let roots = [1e-6, 1.0, 1e3, 1e6];
        let mut c = vec![1.0];
        for &r in &roots {
            let mut next = vec![0.0; c.len() + 1];
            for (i, &ci) in c.iter().enumerate() {
                next[i] += ci;
                next[i + 1] -= ci * r;
            }
            c = next;
        }
        let got = real_sorted(&poly_roots(&c));
        for (g, w) in got.iter().zip(&roots) {
            assert!((g - w).abs() <= 1e-9 * w, "{got:?}");
        }
    }
}
