//! Householder QR with LAPACK's conventions (`xGEQR2` + `xORG2R`/`xUNG2R`), so that the basis used
//! by regression deflation with dimension reduction is the one `numpy.linalg.qr(a,
//! mode="complete")` returns, signs included.
use crate::linalg::dense::Dense;
use crate::scalar::Scalar;

/// `xLARFG`: reflector `H = I − τ v v^H` with `v = [1; x']` such that `H^H [α; x] = [β; 0]`,
/// `β` real. Overwrites `x` with `x'`, returns `(β, τ)`. For real data an already-reduced
/// vector (`x = 0`) gives `τ = 0`; for complex data only when `α` is also real.
fn larfg<T: Scalar>(alpha: T, x: &mut [T]) -> (T, T) {
    let xnorm = x.iter().map(|v| v.abs2()).sum::<f64>().sqrt();
    let (alphr, alphi) = (alpha.re(), alpha.im());
    if xnorm == 0.0 && alphi == 0.0 {
        return (alpha, T::zero());
    }
    let norm = (alphr * alphr + alphi * alphi + xnorm * xnorm).sqrt();
    // Fortran SIGN(norm, alphr): +norm for alphr >= 0.
    let beta = if alphr.is_sign_negative() {
        norm
    } else {
        -norm
    };
    // ((β − αr)/β, −αi/β) in ZLARFG, (β − α)/β in DLARFG: the same expression.
    let tau = (T::from_re(beta) - alpha).scale(1.0 / beta);
    let scal = T::one() / (alpha - T::from_re(beta));
    for v in x.iter_mut() {
        *v = scal * *v;
    }
    (T::from_re(beta), tau)
}

/// Full `m × m` orthogonal/unitary `Q` of the QR factorisation of the square matrix `a`.
pub fn qr_complete_q<T: Scalar>(a: &Dense<T>) -> Dense<T> {
    let m = a.rows;
    assert_eq!(a.cols, m, "square input expected");
    let mut r = a.clone();
    let mut taus = Vec::with_capacity(m);
    let mut vs: Vec<Vec<T>> = Vec::with_capacity(m);
    for i in 0..m {
        let mut x: Vec<T> = (i + 1..m).map(|row| r[(row, i)]).collect();
        let (beta, tau) = larfg(r[(i, i)], &mut x);
        r[(i, i)] = beta;
        let mut v = vec![T::one()];
        v.extend_from_slice(&x);
        for (off, &xv) in x.iter().enumerate() {
            r[(i + 1 + off, i)] = xv;
        }
        // Apply H^H = I − conj(τ) v v^H to the trailing columns.
        let tc = tau.conj();
        for j in i + 1..m {
            let mut s = T::zero();
            for (off, &vk) in v.iter().enumerate() {
                s += vk.conj() * r[(i + off, j)];
            }
            let s = tc * s;
            for (off, &vk) in v.iter().enumerate() {
                r[(i + off, j)] -= vk * s;
            }
        }
        taus.push(tau);
        vs.push(v);
    }
    // Q = H_0 H_1 … H_{m−1} applied to the identity, innermost first.
    let mut q = Dense::identity(m);
    for i in (0..m).rev() {
        let (v, tau) = (&vs[i], taus[i]);
        if tau == T::zero() {
            continue;
        }
        for j in 0..m {
            let mut s = T::zero();
            for (off, &vk) in v.iter().enumerate() {
                s += vk.conj() * q[(i + off, j)];
            }
            let s = tau * s;
            for (off, &vk) in v.iter().enumerate() {
                q[(i + off, j)] -= vk * s;
            }
        }
    }
    q
}

/// Orthonormal basis of the orthogonal complement of `h` (`dim × (dim − 1)`), as the reference
/// builds it: the complete QR of `[h, first dim − 1 columns of I]`, without `Q`'s first column.
pub fn complement_basis<T: Scalar>(h: &[T]) -> Dense<T> {
    let dim = h.len();
    let a = Dense::from_fn(dim, dim, |i, j| {
        if j == 0 {
            h[i]
        } else if i == j - 1 {
            T::one()
        } else {
            T::zero()
        }
    });
    let q = qr_complete_q(&a);
    Dense::from_fn(dim, dim - 1, |i, j| q[(i, j + 1)])
}
