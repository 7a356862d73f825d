//! Eigendecomposition of a small Hermitian matrix in a reproducible basis.
use crate::error::{CoreError, Result};
use crate::linalg::dense::Dense;
use crate::scalar::Scalar;
use faer::Side;

/// Entries of largest modulus inside this range leave the matrix unscaled.
const SAFE_LOW: f64 = 1e-150;
const SAFE_HIGH: f64 = 1e150;

/// Eigendecomposition of a Hermitian matrix: eigenvalues descending, each eigenvector scaled so
/// that its entry of largest modulus (the first one on ties) is real and positive, which makes
/// the basis reproducible.
///
/// A matrix whose largest entry is far outside the normal range (data scaled by 1e-160 have a
/// subnormal covariance) is decomposed scaled by a power of two, exactly, and its eigenvalues
/// scaled back; any other matrix is decomposed as it is, so ordinary results are unchanged.
pub fn hermitian_eigen_desc<T: Scalar>(a: &Dense<T>) -> Result<(Vec<f64>, Dense<T>)> {
    let n = a.rows;
    let largest = a.data.iter().map(|v| v.modulus()).fold(0.0, f64::max);
    let exponent = if largest > 0.0 && !(SAFE_LOW..=SAFE_HIGH).contains(&largest) {
        -largest.log2().round() as i32
    } else {
        0
    };
    let scaled;
    let target = if exponent == 0 {
        a
    } else {
        let (f1, f2) = pow2_halves(exponent);
        scaled = Dense::from_fn(n, n, |i, j| a[(i, j)].scale(f1).scale(f2));
        &scaled
    };
    let evd = target
        .to_faer()
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| CoreError::Eigen(format!("{e:?}")))?;
    let (u1, u2) = pow2_halves(-exponent);
    let u = evd.U();
    let s = evd.S().column_vector();
    let mut values = Vec::with_capacity(n);
    let mut vectors = Dense::zeros(n, n);
    for (k, src) in (0..n).rev().enumerate() {
        values.push(if exponent == 0 {
            s[src].re()
        } else {
            s[src].re() * u1 * u2
        });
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

/// `2^e` as two factors that are each representable (`e` up to about ±2000).
fn pow2_halves(e: i32) -> (f64, f64) {
    (2f64.powi(e / 2), 2f64.powi(e - e / 2))
}
