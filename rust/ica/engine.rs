//! The engines that evaluate the fourth-order statistics of an iteration: two fused passes over
//! the samples, or contractions of the moment tensor (real data).
use crate::data::{map_chunks, Samples};
use crate::error::Result;
use crate::kernels::{Pass1Kernel, Pass2Kernel, Pass2Sums, SourceWriter};
use crate::scalar::{Scalar, C64};
use crate::stats::{moments, tensor_moments, Moments, TensorMoments};

/// What the iteration needs from the fourth-order statistics of the data, whichever way they are
/// computed (data passes or moment tensor). Vectors are in x-space: `y = v^H (x − mean)`,
/// `γ = u^H (x − mean)`.
pub trait LineEngine<T: Scalar>: Sync {
    /// `E|y|⁴`, and `E{|y|² y* (x − mean)}` into `ax`.
    fn first(&self, v: &[T], ax: &mut [T]) -> f64;
    /// Means of `|γ|⁴`, `|γ|² r`, `r²` and `|y|² |γ|²` with `r = Re(y γ*)`.
    fn second(&self, v: &[T], u: &[T]) -> Pass2Sums;
}

/// Moments of the data and the engine that evaluates the fourth-order statistics from them.
pub type MomentsAndEngine<'a, T> = (Moments<T>, Box<dyn LineEngine<T> + 'a>);

/// The scalar types RobustICA runs on, each with the engines it has.
pub trait IcaScalar: SourceWriter {
    /// Mean/covariance and the moment-tensor engine from one pass over `x`, for the scalar
    /// types that have that formulation (real data); `None` otherwise.
    fn tensor_engine<'a>(x: &Samples<'a, Self>) -> Option<Result<MomentsAndEngine<'a, Self>>>;
}

impl IcaScalar for f64 {
    fn tensor_engine<'a>(x: &Samples<'a, Self>) -> Option<Result<MomentsAndEngine<'a, Self>>> {
        Some(tensor_moments(x).map(|(m, t)| {
            let engine: Box<dyn LineEngine<f64> + 'a> = Box::new(t);
            (m, engine)
        }))
    }
}

impl IcaScalar for C64 {
    fn tensor_engine<'a>(_x: &Samples<'a, Self>) -> Option<Result<MomentsAndEngine<'a, Self>>> {
        None
    }
}

impl LineEngine<f64> for TensorMoments {
    fn first(&self, v: &[f64], ax: &mut [f64]) -> f64 {
        TensorMoments::first_into(self, v, ax)
    }
    fn second(&self, v: &[f64], u: &[f64]) -> Pass2Sums {
        TensorMoments::second(self, v, u)
    }
}

/// The data-pass engine with the moments of its first pass.
pub fn data_pass<'a, T: Scalar>(x: Samples<'a, T>) -> Result<MomentsAndEngine<'a, T>> {
    let mom = moments(&x)?;
    let engine = Box::new(DataPass {
        x,
        mean: mom.mean.clone(),
    });
    Ok((mom, engine))
}

/// The data-pass engine: two fused passes per iteration over the raw samples.
struct DataPass<'a, T> {
    x: Samples<'a, T>,
    mean: Vec<T>,
}

impl<T: Scalar> LineEngine<T> for DataPass<'_, T> {
    fn first(&self, v: &[T], ax: &mut [T]) -> f64 {
        let vc: Vec<T> = v.iter().map(|x| x.conj()).collect();
        let kernel = Pass1Kernel {
            mean: &self.mean,
            vc: &vc,
        };
        let mut sum_ya4 = 0.0;
        let mut sum_ax = vec![T::zero(); v.len()];
        for c in map_chunks(&self.x, &kernel) {
            sum_ya4 += c.sum_ya4;
            for (s, a) in sum_ax.iter_mut().zip(&c.sum_ya2_ycx) {
                *s += *a;
            }
        }
        let inv = 1.0 / self.x.len() as f64;
        for (o, s) in ax.iter_mut().zip(&sum_ax) {
            *o = s.scale(inv);
        }
        sum_ya4 * inv
    }

    fn second(&self, v: &[T], u: &[T]) -> Pass2Sums {
        let vc: Vec<T> = v.iter().map(|x| x.conj()).collect();
        let uc: Vec<T> = u.iter().map(|x| x.conj()).collect();
        let kernel = Pass2Kernel {
            mean: &self.mean,
            vc: &vc,
            uc: &uc,
        };
        let mut s = Pass2Sums::default();
        for c in map_chunks(&self.x, &kernel) {
            s.ga4 += c.ga4;
            s.ga2_r += c.ga2_r;
            s.r2 += c.r2;
            s.ya2_ga2 += c.ya2_ga2;
        }
        let inv = 1.0 / self.x.len() as f64;
        Pass2Sums {
            ga4: s.ga4 * inv,
            ga2_r: s.ga2_r * inv,
            r2: s.r2 * inv,
            ya2_ga2: s.ya2_ga2 * inv,
        }
    }
}
