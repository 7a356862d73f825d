//! The scalar abstraction shared by the real (`f64`) and complex (`c64`) code paths, and a tiny
//! dense matrix type for the `O(n²)` bookkeeping (n is the number of channels, typically 3).
use crate::error::Result;
use crate::moments::LineEngine;
use crate::passes::{write_sources_blocked, Samples};
use crate::whiten::Moments;
use faer::traits::ComplexField;
use num_complex::Complex;
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// Complex double, the same type as `faer::c64`.
pub type C64 = Complex<f64>;

/// Moments of the data and the engine that evaluates the fourth-order statistics from them.
pub type TensorEngine<'a, T> = (Moments<T>, Box<dyn LineEngine<T> + 'a>);

/// `f64` or `Complex<f64>`: everything the algorithm needs, with `conj` the identity for reals.
pub trait Scalar:
    Copy
    + Send
    + Sync
    + Debug
    + PartialEq
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + ComplexField<Real = f64>
{
    /// True for complex scalars.
    const COMPLEX: bool;
    fn zero() -> Self;
    fn one() -> Self;
    fn from_re(re: f64) -> Self;
    fn re(self) -> f64;
    fn im(self) -> f64;
    fn conj(self) -> Self;
    /// `|x|²`
    fn abs2(self) -> f64;
    /// Multiplication by a real factor.
    fn scale(self, factor: f64) -> Self;
    fn finite(self) -> bool;
    /// Mean/covariance and the moment-tensor engine (robustica.md §6) from one pass over `x`,
    /// for the scalar types that have that formulation (real data); `None` otherwise.
    fn tensor_engine<'a>(x: &Samples<'a, Self>) -> Option<Result<TensorEngine<'a, Self>>>;
    /// Writes the `k × len` sources `s_r = Σ_i vc[r][i] (x_i − mean_i)` into `out` (row-major)
    /// in one pass.
    fn write_sources(
        x: &Samples<'_, Self>,
        mean: &[Self],
        vc: &[Self],
        k: usize,
        out: &mut [Self],
    ) {
        write_sources_blocked(x, mean, vc, k, out);
    }
    /// `|x|`
    #[inline(always)]
    fn modulus(self) -> f64 {
        self.abs2().sqrt()
    }
}

impl Scalar for f64 {
    const COMPLEX: bool = false;
    #[inline(always)]
    fn zero() -> Self {
        0.0
    }
    #[inline(always)]
    fn one() -> Self {
        1.0
    }
    #[inline(always)]
    fn from_re(re: f64) -> Self {
        re
    }
    #[inline(always)]
    fn re(self) -> f64 {
        self
    }
    #[inline(always)]
    fn im(self) -> f64 {
        0.0
    }
    #[inline(always)]
    fn conj(self) -> Self {
        self
    }
    #[inline(always)]
    fn abs2(self) -> f64 {
        self * self
    }
    #[inline(always)]
    fn scale(self, factor: f64) -> Self {
        self * factor
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.is_finite()
    }
    fn write_sources(
        x: &Samples<'_, Self>,
        mean: &[Self],
        vc: &[Self],
        k: usize,
        out: &mut [Self],
    ) {
        if x.channels() <= crate::output::MAX_CHANNELS {
            crate::output::write_sources(x, mean, vc, k, out);
        } else {
            write_sources_blocked(x, mean, vc, k, out);
        }
    }
    fn tensor_engine<'a>(x: &Samples<'a, Self>) -> Option<Result<TensorEngine<'a, Self>>> {
        Some(crate::moments::tensor_moments(x).map(|(m, t)| {
            let engine: Box<dyn LineEngine<f64> + 'a> = Box::new(t);
            (m, engine)
        }))
    }
    #[inline(always)]
    fn modulus(self) -> f64 {
        self.abs()
    }
}

impl Scalar for C64 {
    const COMPLEX: bool = true;
    #[inline(always)]
    fn zero() -> Self {
        Complex::new(0.0, 0.0)
    }
    #[inline(always)]
    fn one() -> Self {
        Complex::new(1.0, 0.0)
    }
    #[inline(always)]
    fn from_re(re: f64) -> Self {
        Complex::new(re, 0.0)
    }
    #[inline(always)]
    fn re(self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn im(self) -> f64 {
        self.im
    }
    #[inline(always)]
    fn conj(self) -> Self {
        Complex::new(self.re, -self.im)
    }
    #[inline(always)]
    fn abs2(self) -> f64 {
        self.re * self.re + self.im * self.im
    }
    #[inline(always)]
    fn scale(self, factor: f64) -> Self {
        Complex::new(self.re * factor, self.im * factor)
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.re.is_finite() && self.im.is_finite()
    }
    fn tensor_engine<'a>(_x: &Samples<'a, Self>) -> Option<Result<TensorEngine<'a, Self>>> {
        None
    }
    #[inline(always)]
    fn modulus(self) -> f64 {
        self.re.hypot(self.im)
    }
}

/// Small dense row-major matrix (`rows × cols`), for the `O(n²)` algebra around the data passes.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense<T> {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<T>,
}

impl<T: Scalar> Dense<T> {
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            data: vec![T::zero(); rows * cols],
        }
    }

    pub fn identity(n: usize) -> Self {
        let mut m = Self::zeros(n, n);
        for i in 0..n {
            m[(i, i)] = T::one();
        }
        m
    }

    pub fn from_fn(rows: usize, cols: usize, f: impl Fn(usize, usize) -> T) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(f(i, j));
            }
        }
        Self { rows, cols, data }
    }

    /// Conjugate transpose.
    pub fn adjoint(&self) -> Self {
        Self::from_fn(self.cols, self.rows, |i, j| self[(j, i)].conj())
    }

    pub fn matmul(&self, other: &Self) -> Self {
        assert_eq!(self.cols, other.rows);
        let mut out = Self::zeros(self.rows, other.cols);
        for i in 0..self.rows {
            for l in 0..self.cols {
                let a = self[(i, l)];
                for j in 0..other.cols {
                    out[(i, j)] += a * other[(l, j)];
                }
            }
        }
        out
    }

    /// `self · v`
    pub fn mul_vec(&self, v: &[T]) -> Vec<T> {
        assert_eq!(self.cols, v.len());
        (0..self.rows)
            .map(|i| {
                let row = &self.data[i * self.cols..(i + 1) * self.cols];
                row.iter()
                    .zip(v)
                    .fold(T::zero(), |acc, (&a, &b)| acc + a * b)
            })
            .collect()
    }

    /// `self^H · v`
    pub fn adjoint_mul_vec(&self, v: &[T]) -> Vec<T> {
        assert_eq!(self.rows, v.len());
        let mut out = vec![T::zero(); self.cols];
        for (i, &vi) in v.iter().enumerate() {
            for (j, o) in out.iter_mut().enumerate() {
                *o += self[(i, j)].conj() * vi;
            }
        }
        out
    }

    pub fn col(&self, j: usize) -> Vec<T> {
        (0..self.rows).map(|i| self[(i, j)]).collect()
    }

    pub fn set_col(&mut self, j: usize, v: &[T]) {
        for (i, &x) in v.iter().enumerate() {
            self[(i, j)] = x;
        }
    }

    pub fn to_faer(&self) -> faer::Mat<T> {
        faer::Mat::from_fn(self.rows, self.cols, |i, j| self[(i, j)])
    }

    pub fn from_faer(m: faer::MatRef<'_, T>) -> Self {
        Self::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
    }
}

impl<T> std::ops::Index<(usize, usize)> for Dense<T> {
    type Output = T;
    #[inline(always)]
    fn index(&self, (i, j): (usize, usize)) -> &T {
        &self.data[i * self.cols + j]
    }
}

impl<T> std::ops::IndexMut<(usize, usize)> for Dense<T> {
    #[inline(always)]
    fn index_mut(&mut self, (i, j): (usize, usize)) -> &mut T {
        &mut self.data[i * self.cols + j]
    }
}

/// `a^H b`
pub fn dot<T: Scalar>(a: &[T], b: &[T]) -> T {
    a.iter()
        .zip(b)
        .fold(T::zero(), |acc, (&x, &y)| acc + x.conj() * y)
}

/// Euclidean norm.
pub fn norm<T: Scalar>(a: &[T]) -> f64 {
    a.iter().map(|x| x.abs2()).sum::<f64>().sqrt()
}
