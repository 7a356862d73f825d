//! The one instruction-set detection of the core and the one dispatch onto it.
//!
//! Every kernel that wants wider vectors implements [`SimdKernel`] (its body generic over the
//! lane type [`Lanes`], `#[inline(always)]`) and is run through [`dispatch`], which enters a
//! `#[target_feature]` function for the detected instruction set: the kernel's loops are
//! compiled there for that set. Kernels without explicit lanes (plain `f64` arithmetic, which
//! Rust never contracts into fused multiply-adds) ignore the lane type and are only vectorised
//! wider: their results do not depend on the instruction set.
#[cfg(target_arch = "x86_64")]
use crate::simd::lanes::{Avx2, Avx512};
use crate::simd::lanes::{Lanes, Portable};

/// Instruction set of the kernels on this CPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    Portable,
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    Avx2Fma,
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    Avx512,
}

/// The widest instruction set the kernels can use here (AVX2 counts only with FMA, which the
/// lane kernels need; the standard library caches the detection).
pub fn isa() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return Isa::Avx512;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return Isa::Avx2Fma;
        }
    }
    Isa::Portable
}

/// Every instruction set this CPU offers, narrowest first (for tests that compare them).
#[cfg(test)]
pub fn available() -> Vec<Isa> {
    let mut out = vec![Isa::Portable];
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            out.push(Isa::Avx2Fma);
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            out.push(Isa::Avx512);
        }
    }
    out
}

/// A kernel compiled once per instruction set.
pub trait SimdKernel {
    type Output;
    /// Runs the kernel with lane type `V`; implementations are `#[inline(always)]` so that they
    /// are compiled inside the `#[target_feature]` function of [`dispatch`].
    ///
    /// # Safety
    /// The instruction set of `V` is available.
    unsafe fn run<V: Lanes>(self) -> Self::Output;
}

/// Runs `kernel` with the lanes of `isa`, which must have been detected on this CPU ([`isa`],
/// [`available`]).
pub fn dispatch<K: SimdKernel>(isa: Isa, kernel: K) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f")]
        unsafe fn avx512<K: SimdKernel>(kernel: K) -> K::Output {
            // SAFETY: AVX-512F is enabled here.
            unsafe { kernel.run::<Avx512>() }
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn avx2<K: SimdKernel>(kernel: K) -> K::Output {
            // SAFETY: AVX2 and FMA are enabled here.
            unsafe { kernel.run::<Avx2>() }
        }
        match isa {
            // SAFETY: `isa` was detected on this CPU.
            Isa::Avx512 => return unsafe { avx512(kernel) },
            Isa::Avx2Fma => return unsafe { avx2(kernel) },
            Isa::Portable => {}
        }
    }
    let _ = isa;
    // SAFETY: the portable lanes need no instruction set.
    unsafe { kernel.run::<Portable>() }
}
