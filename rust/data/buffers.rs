//! Per-channel accumulator storage of the chunk kernels: stack arrays for the channel counts up
//! to [`MAX_STACK_CHANNELS`] (the loops over channels unroll and the accumulators stay in
//! registers), heap vectors beyond.
use crate::scalar::Scalar;

/// Largest channel count with a fixed-size (stack array) instantiation of the chunk kernels.
pub const MAX_STACK_CHANNELS: usize = 8;

/// Per-channel accumulator storage: `[T; N]` for fixed `N`, `Vec<T>` otherwise.
pub trait Buf<T: Scalar>: Send {
    /// Matching `n × n` storage.
    type Square: SquareBuf<T>;
    fn zeroed(n: usize) -> Self;
    fn from_slice(v: &[T]) -> Self;
    fn s(&self) -> &[T];
    fn m(&mut self) -> &mut [T];
}

/// `n × n` accumulator storage.
pub trait SquareBuf<T: Scalar>: Send {
    fn zeroed(n: usize) -> Self;
    fn at(&mut self, i: usize, j: usize) -> &mut T;
    fn get(&self, i: usize, j: usize) -> T;
}

impl<T: Scalar, const N: usize> Buf<T> for [T; N] {
    type Square = [[T; N]; N];
    #[inline(always)]
    fn zeroed(_n: usize) -> Self {
        [T::zero(); N]
    }
    #[inline(always)]
    fn from_slice(v: &[T]) -> Self {
        let mut out = [T::zero(); N];
        out.copy_from_slice(v);
        out
    }
    #[inline(always)]
    fn s(&self) -> &[T] {
        self
    }
    #[inline(always)]
    fn m(&mut self) -> &mut [T] {
        self
    }
}

impl<T: Scalar, const N: usize> SquareBuf<T> for [[T; N]; N] {
    #[inline(always)]
    fn zeroed(_n: usize) -> Self {
        [[T::zero(); N]; N]
    }
    #[inline(always)]
    fn at(&mut self, i: usize, j: usize) -> &mut T {
        &mut self[i][j]
    }
    #[inline(always)]
    fn get(&self, i: usize, j: usize) -> T {
        self[i][j]
    }
}

impl<T: Scalar> Buf<T> for Vec<T> {
    type Square = FlatSquare<T>;
    fn zeroed(n: usize) -> Self {
        vec![T::zero(); n]
    }
    fn from_slice(v: &[T]) -> Self {
        v.to_vec()
    }
    fn s(&self) -> &[T] {
        self
    }
    fn m(&mut self) -> &mut [T] {
        self
    }
}

/// Heap `n × n` storage for channel counts above [`MAX_STACK_CHANNELS`].
pub struct FlatSquare<T> {
    n: usize,
    data: Vec<T>,
}

impl<T: Scalar> SquareBuf<T> for FlatSquare<T> {
    fn zeroed(n: usize) -> Self {
        Self {
            n,
            data: vec![T::zero(); n * n],
        }
    }
    fn at(&mut self, i: usize, j: usize) -> &mut T {
        &mut self.data[i * self.n + j]
    }
    fn get(&self, i: usize, j: usize) -> T {
        self.data[i * self.n + j]
    }
}
