//! The scalar abstraction shared by the real (`f64`) and complex (`c64`) code paths: arithmetic
//! only (the bottom layer of the core, it uses no other module).
use faer::traits::ComplexField;
use num_complex::Complex;
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// Complex double, the same type as `faer::c64`.
pub type C64 = Complex<f64>;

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
    #[inline(always)]
    fn modulus(self) -> f64 {
        self.re.hypot(self.im)
    }
}
