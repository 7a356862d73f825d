//! Eight-lane `f64` vectors for the moment-tensor kernels, one implementation per instruction set.
//!
//! Lane `l` of an accumulator always holds the samples `b ≡ l (mod 8)`, and every operation is
//! one IEEE operation, `mul_add` a fused multiply-add: the AVX-512, AVX2+FMA and portable
//! implementations give bit-identical results wherever the portable one has a hardware FMA
//! (aarch64, x86 with FMA); on an x86 CPU without FMA the portable `mul_add` rounds twice. Explicit
//! intrinsics, rather than auto-vectorisation, keep register tiles in registers (the vectoriser
//! spilled them).
//!
//! The methods are `unsafe`: the x86 ones require their instruction set, which
//! [`crate::simd::dispatch`] checks at run time before entering a `#[target_feature]` function
//! that inlines them.

/// Number of lanes.
pub const LANES: usize = 8;

/// An eight-lane vector of `f64`.
pub trait Lanes: Copy {
    /// # Safety
    /// `p` points to 8 readable `f64`; the instruction set is available.
    unsafe fn load(p: *const f64) -> Self;
    /// # Safety
    /// `p` points to 8 writable `f64`; the instruction set is available.
    unsafe fn store(self, p: *mut f64);
    /// # Safety
    /// The instruction set is available.
    unsafe fn splat(v: f64) -> Self;
    /// # Safety
    /// The instruction set is available.
    unsafe fn add(self, o: Self) -> Self;
    /// # Safety
    /// The instruction set is available.
    unsafe fn sub(self, o: Self) -> Self;
    /// # Safety
    /// The instruction set is available.
    unsafe fn mul(self, o: Self) -> Self;
    /// `self · b + c`, rounded once.
    ///
    /// # Safety
    /// The instruction set is available.
    unsafe fn mul_add(self, b: Self, c: Self) -> Self;
    /// `a · b + c` for one value, rounded as [`Lanes::mul_add`] rounds.
    ///
    /// # Safety
    /// The instruction set is available.
    unsafe fn mul_add_one(a: f64, b: f64, c: f64) -> f64;
    /// Stores bypassing the caches (the data are not read again soon), where the instruction set
    /// has such stores; [`Lanes::fence`] orders them before later stores.
    ///
    /// # Safety
    /// `p` points to 8 writable `f64` and is 64-byte aligned; the instruction set is available.
    unsafe fn stream(self, p: *mut f64);
    /// Makes earlier [`Lanes::stream`] stores visible before any later store.
    ///
    /// # Safety
    /// The instruction set is available.
    unsafe fn fence();

    /// The lanes in order.
    ///
    /// # Safety
    /// The instruction set is available.
    #[inline(always)]
    unsafe fn to_array(self) -> [f64; LANES] {
        let mut out = [0.0; LANES];
        // SAFETY: `out` has 8 entries.
        unsafe { self.store(out.as_mut_ptr()) };
        out
    }
}

/// `a · b + c`: fused where the target has the instruction, else (x86 without FMA, where the
/// library call would be emulated in software) multiplied and added.
#[inline(always)]
fn fused(a: f64, b: f64, c: f64) -> f64 {
    if cfg!(any(target_feature = "fma", target_arch = "aarch64")) {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// Portable implementation (any target).
#[derive(Clone, Copy)]
pub struct Portable([f64; LANES]);

impl Lanes for Portable {
    #[inline(always)]
    unsafe fn load(p: *const f64) -> Self {
        // SAFETY: the caller guarantees 8 readable values.
        Portable(unsafe { std::ptr::read_unaligned(p as *const [f64; LANES]) })
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f64) {
        // SAFETY: the caller guarantees 8 writable values.
        unsafe { std::ptr::write_unaligned(p as *mut [f64; LANES], self.0) }
    }
    #[inline(always)]
    unsafe fn splat(v: f64) -> Self {
        Portable([v; LANES])
    }
    #[inline(always)]
    unsafe fn add(self, o: Self) -> Self {
        Portable(std::array::from_fn(|l| self.0[l] + o.0[l]))
    }
    #[inline(always)]
    unsafe fn sub(self, o: Self) -> Self {
        Portable(std::array::from_fn(|l| self.0[l] - o.0[l]))
    }
    #[inline(always)]
    unsafe fn mul(self, o: Self) -> Self {
        Portable(std::array::from_fn(|l| self.0[l] * o.0[l]))
    }
    #[inline(always)]
    unsafe fn mul_add(self, b: Self, c: Self) -> Self {
        Portable(std::array::from_fn(|l| fused(self.0[l], b.0[l], c.0[l])))
    }
    #[inline(always)]
    unsafe fn mul_add_one(a: f64, b: f64, c: f64) -> f64 {
        fused(a, b, c)
    }
    #[inline(always)]
    unsafe fn stream(self, p: *mut f64) {
        // SAFETY: the caller guarantees 8 writable values.
        unsafe { self.store(p) }
    }
    #[inline(always)]
    unsafe fn fence() {}
}

#[cfg(target_arch = "x86_64")]
pub use x86::{Avx2, Avx512};

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Lanes;
    use std::arch::x86_64::*;

    /// One AVX-512 register.
    #[derive(Clone, Copy)]
    pub struct Avx512(__m512d);

    impl Lanes for Avx512 {
        #[inline(always)]
        unsafe fn load(p: *const f64) -> Self {
            // SAFETY: caller: 8 readable values, AVX-512F available.
            Avx512(unsafe { _mm512_loadu_pd(p) })
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f64) {
            // SAFETY: caller: 8 writable values, AVX-512F available.
            unsafe { _mm512_storeu_pd(p, self.0) }
        }
        #[inline(always)]
        unsafe fn splat(v: f64) -> Self {
            // SAFETY: caller: AVX-512F available.
            Avx512(unsafe { _mm512_set1_pd(v) })
        }
        #[inline(always)]
        unsafe fn add(self, o: Self) -> Self {
            // SAFETY: caller: AVX-512F available.
            Avx512(unsafe { _mm512_add_pd(self.0, o.0) })
        }
        #[inline(always)]
        unsafe fn sub(self, o: Self) -> Self {
            // SAFETY: caller: AVX-512F available.
            Avx512(unsafe { _mm512_sub_pd(self.0, o.0) })
        }
        #[inline(always)]
        unsafe fn mul(self, o: Self) -> Self {
            // SAFETY: caller: AVX-512F available.
            Avx512(unsafe { _mm512_mul_pd(self.0, o.0) })
        }
        #[inline(always)]
        unsafe fn mul_add(self, b: Self, c: Self) -> Self {
            // SAFETY: caller: AVX-512F available.
            Avx512(unsafe { _mm512_fmadd_pd(self.0, b.0, c.0) })
        }
        #[inline(always)]
        unsafe fn mul_add_one(a: f64, b: f64, c: f64) -> f64 {
            // SAFETY: caller: AVX-512F (which includes FMA) available.
            unsafe { _mm_cvtsd_f64(_mm_fmadd_sd(_mm_set_sd(a), _mm_set_sd(b), _mm_set_sd(c))) }
        }
        #[inline(always)]
        unsafe fn stream(self, p: *mut f64) {
            // SAFETY: caller: 64-byte aligned, 8 writable values, AVX-512F available.
            unsafe { _mm512_stream_pd(p, self.0) }
        }
        #[inline(always)]
        unsafe fn fence() {
            // SAFETY: SSE is part of x86_64.
            unsafe { _mm_sfence() }
        }
    }

    /// Two AVX2 registers (lanes 0–3 and 4–7); `mul_add` needs FMA as well.
    #[derive(Clone, Copy)]
    pub struct Avx2(__m256d, __m256d);

    impl Lanes for Avx2 {
        #[inline(always)]
        unsafe fn load(p: *const f64) -> Self {
            // SAFETY: caller: 8 readable values, AVX available.
            unsafe { Avx2(_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4))) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f64) {
            // SAFETY: caller: 8 writable values, AVX available.
            unsafe {
                _mm256_storeu_pd(p, self.0);
                _mm256_storeu_pd(p.add(4), self.1);
            }
        }
        #[inline(always)]
        unsafe fn splat(v: f64) -> Self {
            // SAFETY: caller: AVX available.
            unsafe { Avx2(_mm256_set1_pd(v), _mm256_set1_pd(v)) }
        }
        #[inline(always)]
        unsafe fn add(self, o: Self) -> Self {
            // SAFETY: caller: AVX available.
            unsafe { Avx2(_mm256_add_pd(self.0, o.0), _mm256_add_pd(self.1, o.1)) }
        }
        #[inline(always)]
        unsafe fn sub(self, o: Self) -> Self {
            // SAFETY: caller: AVX available.
            unsafe { Avx2(_mm256_sub_pd(self.0, o.0), _mm256_sub_pd(self.1, o.1)) }
        }
        #[inline(always)]
        unsafe fn mul(self, o: Self) -> Self {
            // SAFETY: caller: AVX available.
            unsafe { Avx2(_mm256_mul_pd(self.0, o.0), _mm256_mul_pd(self.1, o.1)) }
        }
        #[inline(always)]
        unsafe fn mul_add(self, b: Self, c: Self) -> Self {
            // SAFETY: caller: FMA available.
            unsafe {
                Avx2(
                    _mm256_fmadd_pd(self.0, b.0, c.0),
                    _mm256_fmadd_pd(self.1, b.1, c.1),
                )
            }
        }
        #[inline(always)]
        unsafe fn mul_add_one(a: f64, b: f64, c: f64) -> f64 {
            // SAFETY: caller: FMA available.
            unsafe { _mm_cvtsd_f64(_mm_fmadd_sd(_mm_set_sd(a), _mm_set_sd(b), _mm_set_sd(c))) }
        }
        #[inline(always)]
        unsafe fn stream(self, p: *mut f64) {
            // SAFETY: caller: 64-byte aligned (so both halves are 32-byte aligned), AVX available.
            unsafe {
                _mm256_stream_pd(p, self.0);
                _mm256_stream_pd(p.add(4), self.1);
            }
        }
        #[inline(always)]
        unsafe fn fence() {
            // SAFETY: SSE is part of x86_64.
            unsafe { _mm_sfence() }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `hardware_fma`: `mul_add` must round once (the x86 implementations always do).
    fn check<V: Lanes>(hardware_fma: bool) {
        let a: Vec<f64> = (0..8).map(|i| 0.1 * i as f64 - 0.3).collect();
        let b: Vec<f64> = (0..8).map(|i| 1.7 - 0.37 * i as f64).collect();
        // SAFETY: 8 values each; the instruction set was checked by the caller.
        unsafe {
            let (va, vb) = (V::load(a.as_ptr()), V::load(b.as_ptr()));
            let expect = |f: fn(f64, f64) -> f64| -> Vec<f64> {
                a.iter().zip(&b).map(|(&x, &y)| f(x, y)).collect()
            };
            assert_eq!(va.add(vb).to_array().to_vec(), expect(|x, y| x + y));
            assert_eq!(va.sub(vb).to_array().to_vec(), expect(|x, y| x - y));
            assert_eq!(va.mul(vb).to_array().to_vec(), expect(|x, y| x * y));
            let vc = V::splat(0.1);
            let fma = |x: f64, y: f64| {
                if hardware_fma {
                    x.mul_add(y, 0.1)
                } else {
                    super::fused(x, y, 0.1)
                }
            };
            let fused: Vec<f64> = a.iter().zip(&b).map(|(&x, &y)| fma(x, y)).collect();
            assert_eq!(va.mul_add(vb, vc).to_array().to_vec(), fused);
            let one: Vec<f64> = a
                .iter()
                .zip(&b)
                .map(|(&x, &y)| V::mul_add_one(x, y, 0.1))
                .collect();
            assert_eq!(one, fused);
            let mut aligned = [[0.0f64; 8]; 3];
            let p = aligned.as_mut_ptr() as *mut f64;
            let p = p.add((8 - (p as usize % 64) / 8) % 8);
            va.stream(p);
            V::fence();
            assert_eq!(std::slice::from_raw_parts(p, 8), &a[..]);
            assert_eq!(V::splat(2.5).to_array(), [2.5; 8]);
        }
    }

    #[test]
    fn every_instruction_set_computes_the_same_lanes() {
        use crate::simd::isa::{available, Isa};
        for isa in available() {
            match isa {
                Isa::Portable => check::<Portable>(false),
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2Fma => check::<Avx2>(true),
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => check::<Avx512>(true),
                #[cfg(not(target_arch = "x86_64"))]
                _ => unreachable!(),
            }
        }
    }
}
