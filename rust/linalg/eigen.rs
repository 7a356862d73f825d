//! Eigendecomposition of a small Hermitian matrix in a reproducible basis.
use crate::error::{CoreError, Result};
use crate::linalg::dense::Dense;
use crate::scalar::Scalar;
use faer::Side;

/// Eigendecomposition of a Hermitian matrix: eigenvalues descending, each eigenvector scaled so
/// that its entry of largest modulus (the first one on ties) is real and positive, which makes
/// the basis reproducible.
pub fn hermitian_eigen_desc<T: Scalar>(a: &Dense<T>) -> Result<(Vec<f64>, Dense<T>)> {
    let n = a.rows;
    let evd = a
        .to_faer()
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| CoreError::Eigen(format!("{e:?}")))?;
    let u = evd.U();
    let s = evd.S().column_vector();
    let mut values = Vec::with_capacity(n);
    let mut vectors = Dense::zeros(n, n);
    for (k, src) in (0..n).rev().enumerate() {
        values.push(s[src].re());
        let col: Vec<T> = (0..n).map(|i| u[(i, src)]).collect();
        let mut best = 0;
        for i in 1..n {
            if col[i].abs2() > col[best].abs2() {
                best = i;
            }
        }
        let pivot = col[best];
        let modulus = pivot.modulus();
        // conj(pivot)/|pivot| rotates the pivot onto the positive real axis.
        let phase = if modulus > 0.0 {
            pivot.conj().scale(1.0 / modulus)
        } else {
            T::one()
        };
        for (i, &c) in col.iter().enumerate() {
            vectors[(i, k)] = c * phase;
        }
    }
    Ok((values, vectors))
}
