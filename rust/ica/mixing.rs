//! The least-squares mixing matrix of the extracted sources.
use crate::error::{CoreError, Result};
use crate::linalg::Dense;
use crate::scalar::Scalar;
use faer::Side;

/// `H = C V (V^H C V)^+` (equal to `Xc S^H (S S^H)^+` with `S = V^H Xc`), pseudo-inverse with the
/// relative cutoff `max(k, k) · eps` like MATLAB's `pinv`.
pub fn mixing<T: Scalar>(cov: &Dense<T>, v: &Dense<T>) -> Result<Dense<T>> {
    let cv = cov.matmul(v);
    let gram = v.adjoint().matmul(&cv);
    let k = gram.rows;
    let evd = gram
        .to_faer()
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| CoreError::Eigen(format!("{e:?}")))?;
    let s = evd.S().column_vector();
    let u = Dense::from_faer(evd.U());
    let largest = (0..k).map(|i| s[i].re().abs()).fold(0.0, f64::max);
    let cutoff = k as f64 * f64::EPSILON * largest;
    let mut pinv = Dense::zeros(k, k);
    for m in 0..k {
        let d = s[m].re();
        if d.abs() > cutoff && d != 0.0 {
            for i in 0..k {
                for j in 0..k {
                    pinv[(i, j)] += (u[(i, m)] * u[(j, m)].conj()).scale(1.0 / d);
                }
            }
        }
    }
    Ok(cv.matmul(&pinv))
}
