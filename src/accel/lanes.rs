//! SIMD lanes for the watertight triangle test and the slab test, so one generic body of
//! each serves four lanes (SSE2, glam's `Vec4`), eight (AVX2, [`Lanes8`]) and sixteen
//! (AVX-512, [`Lanes16`]). A lane is one ray against one triangle or box: a single ray
//! tests four of a leaf's triangles at once, or eight on the AVX2 and AVX-512 kernels, and
//! a packet tests one triangle against four, eight or sixteen of its rays. Every operation
//! is the IEEE operation of its lane, with no fused multiply-add, so a lane's answer does
//! not depend on the width it ran at.

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Sub};

use glam::{BVec4A, Vec3A, Vec4};

/// A vector of `f32` lanes and the operations the triangle test uses. Not in closures or
/// `array::map`: they are not compiled for the caller's target features, so the AVX
/// operations in them would be calls rather than instructions; the callers use macros.
pub(super) trait Lanes:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// The result of a comparison, one bit a lane.
    type Mask: Copy + BitOr<Output = Self::Mask> + BitAnd<Output = Self::Mask>;
    /// The lanes as an array, for the lanes decided one by one.
    type Array: AsRef<[f32]> + AsMut<[f32]> + Default + Copy;
    /// How many lanes.
    const LANES: u32;

    fn splat(v: f32) -> Self;
    fn abs(self) -> Self;
    /// `maxps`: the second operand where either is NaN, as glam's `Vec4::max`.
    fn max(self, o: Self) -> Self;
    /// `minps`: the second operand where either is NaN, as glam's `Vec4::min`.
    fn min(self, o: Self) -> Self;
    fn cmplt(self, o: Self) -> Self::Mask;
    fn cmple(self, o: Self) -> Self::Mask;
    fn cmpgt(self, o: Self) -> Self::Mask;
    fn cmpge(self, o: Self) -> Self::Mask;
    fn cmpeq(self, o: Self) -> Self::Mask;
    /// Bit `i` set where lane `i` of `m` is true.
    fn bitmask(m: Self::Mask) -> u32;
    fn to_array(self) -> Self::Array;
    fn from_array(a: Self::Array) -> Self;
    /// The first `LANES` values of `s` (which must hold them).
    fn from_slice(s: &[f32]) -> Self;
    /// Lane `i`.
    #[inline(always)]
    fn lane(self, i: usize) -> f32 {
        self.to_array().as_ref()[i]
    }
}

/// Each component of `v` in all lanes.
#[inline(always)]
pub(super) fn splat3<L: Lanes>(v: Vec3A) -> [L; 3] {
    [L::splat(v.x), L::splat(v.y), L::splat(v.z)]
}

impl Lanes for Vec4 {
    type Mask = BVec4A;
    type Array = [f32; 4];
    const LANES: u32 = 4;

    #[inline(always)]
    fn splat(v: f32) -> Self {
        Vec4::splat(v)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Vec4::abs(self)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        Vec4::max(self, o)
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        Vec4::min(self, o)
    }
    #[inline(always)]
    fn cmplt(self, o: Self) -> BVec4A {
        Vec4::cmplt(self, o)
    }
    #[inline(always)]
    fn cmple(self, o: Self) -> BVec4A {
        Vec4::cmple(self, o)
    }
    #[inline(always)]
    fn cmpgt(self, o: Self) -> BVec4A {
        Vec4::cmpgt(self, o)
    }
    #[inline(always)]
    fn cmpge(self, o: Self) -> BVec4A {
        Vec4::cmpge(self, o)
    }
    #[inline(always)]
    fn cmpeq(self, o: Self) -> BVec4A {
        Vec4::cmpeq(self, o)
    }
    #[inline(always)]
    fn bitmask(m: BVec4A) -> u32 {
        m.bitmask()
    }
    #[inline(always)]
    fn to_array(self) -> [f32; 4] {
        Vec4::to_array(&self)
    }
    #[inline(always)]
    fn from_array(a: [f32; 4]) -> Self {
        Vec4::from_array(a)
    }
    #[inline(always)]
    fn from_slice(s: &[f32]) -> Self {
        Vec4::from_slice(s)
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f32 {
        self[i]
    }
}

/// One binary operation a lane of a wrapper of an x86 vector register: an `unsafe`
/// intrinsic, safe where the wrapper's operations may run (its module's doc).
#[cfg(target_arch = "x86_64")]
macro_rules! binary {
    ($lanes:ident: $trait:ident, $fn:ident, $op:ident) => {
        impl $trait for $lanes {
            type Output = $lanes;
            #[inline(always)]
            fn $fn(self, o: $lanes) -> $lanes {
                // SAFETY: only inlined into code compiled for the instructions of `$op`
                // (the module doc).
                unsafe { $lanes($op(self.0, o.0)) }
            }
        }
    };
}

/// The [`Lanes`] methods of a wrapper of an x86 vector register of `$n` lanes that only
/// forward to one intrinsic each (the others differ by width): safe where the wrapper's
/// operations may run (its module's doc).
#[cfg(target_arch = "x86_64")]
macro_rules! register {
    ($lanes:ident, $n:literal, $set1:ident, $max:ident, $min:ident, $store:ident, $load:ident) => {
        #[inline(always)]
        fn splat(v: f32) -> Self {
            // SAFETY: only inlined into code compiled for these instructions (the module
            // doc), as every method below.
            unsafe { $lanes($set1(v)) }
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            // SAFETY: as `splat`.
            unsafe { $lanes($max(self.0, o.0)) }
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            // SAFETY: as `splat`.
            unsafe { $lanes($min(self.0, o.0)) }
        }
        #[inline(always)]
        fn to_array(self) -> [f32; $n] {
            let mut a = [0.0; $n];
            // SAFETY: as `splat`; `a` holds `$n` floats.
            unsafe { $store(a.as_mut_ptr(), self.0) };
            a
        }
        #[inline(always)]
        fn from_array(a: [f32; $n]) -> Self {
            // SAFETY: as `to_array`.
            unsafe { $lanes($load(a.as_ptr())) }
        }
        #[inline(always)]
        fn from_slice(s: &[f32]) -> Self {
            let s = &s[..$n];
            // SAFETY: as `splat`; `s` holds `$n` floats.
            unsafe { $lanes($load(s.as_ptr())) }
        }
    };
}

#[cfg(target_arch = "x86_64")]
pub(super) use avx2::Lanes8;

/// Eight lanes in one 256-bit register: only inlined into code compiled for AVX2 (the
/// AVX2 and AVX-512 kernels), the one place its operations may run.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;
    use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Sub};

    use super::Lanes;

    #[derive(Clone, Copy)]
    pub(in crate::accel) struct Lanes8(__m256);

    #[derive(Clone, Copy)]
    pub(in crate::accel) struct Mask8(__m256);

    binary!(Lanes8: Add, add, _mm256_add_ps);
    binary!(Lanes8: Sub, sub, _mm256_sub_ps);
    binary!(Lanes8: Mul, mul, _mm256_mul_ps);
    binary!(Lanes8: Div, div, _mm256_div_ps);

    impl Neg for Lanes8 {
        type Output = Lanes8;
        /// The sign bit flipped, as glam's `Vec4` negates.
        #[inline(always)]
        fn neg(self) -> Lanes8 {
            // SAFETY: only inlined into code compiled for AVX2 (the module doc).
            unsafe { Lanes8(_mm256_xor_ps(self.0, _mm256_set1_ps(-0.0))) }
        }
    }

    impl BitOr for Mask8 {
        type Output = Mask8;
        #[inline(always)]
        fn bitor(self, o: Mask8) -> Mask8 {
            // SAFETY: only inlined into code compiled for AVX2 (the module doc).
            unsafe { Mask8(_mm256_or_ps(self.0, o.0)) }
        }
    }

    impl BitAnd for Mask8 {
        type Output = Mask8;
        #[inline(always)]
        fn bitand(self, o: Mask8) -> Mask8 {
            // SAFETY: only inlined into code compiled for AVX2 (the module doc).
            unsafe { Mask8(_mm256_and_ps(self.0, o.0)) }
        }
    }

    /// A comparison with the predicate SSE's `cmpps` of the same name uses (ordered:
    /// false where a lane is NaN, as in glam's four lanes).
    macro_rules! compare {
        ($fn:ident, $pred:ident) => {
            #[inline(always)]
            fn $fn(self, o: Lanes8) -> Mask8 {
                // SAFETY: only inlined into code compiled for AVX2 (the module doc).
                unsafe { Mask8(_mm256_cmp_ps::<$pred>(self.0, o.0)) }
            }
        };
    }

    impl Lanes for Lanes8 {
        type Mask = Mask8;
        type Array = [f32; 8];
        const LANES: u32 = 8;

        #[inline(always)]
        fn abs(self) -> Self {
            // SAFETY: only inlined into code compiled for AVX2 (the module doc).
            unsafe { Lanes8(_mm256_andnot_ps(_mm256_set1_ps(-0.0), self.0)) }
        }
        compare!(cmplt, _CMP_LT_OS);
        compare!(cmple, _CMP_LE_OS);
        compare!(cmpgt, _CMP_GT_OS);
        compare!(cmpge, _CMP_GE_OS);
        compare!(cmpeq, _CMP_EQ_OQ);
        #[inline(always)]
        fn bitmask(m: Mask8) -> u32 {
            // SAFETY: only inlined into code compiled for AVX2 (the module doc).
            unsafe { _mm256_movemask_ps(m.0) as u32 }
        }
        register!(
            Lanes8,
            8,
            _mm256_set1_ps,
            _mm256_max_ps,
            _mm256_min_ps,
            _mm256_storeu_ps,
            _mm256_loadu_ps
        );
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) use avx512::Lanes16;

/// Sixteen lanes in one 512-bit register, comparisons into a 16-bit mask register: only
/// inlined into code compiled for AVX-512 (the AVX-512 kernel), the one place its
/// operations may run: the packets' leaf tests, sixteen rays against one triangle or box.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Neg, Sub};

    use super::Lanes;

    #[derive(Clone, Copy)]
    pub(in crate::accel) struct Lanes16(__m512);

    binary!(Lanes16: Add, add, _mm512_add_ps);
    binary!(Lanes16: Sub, sub, _mm512_sub_ps);
    binary!(Lanes16: Mul, mul, _mm512_mul_ps);
    binary!(Lanes16: Div, div, _mm512_div_ps);

    impl Neg for Lanes16 {
        type Output = Lanes16;
        /// The sign bit flipped, as glam's `Vec4` negates.
        #[inline(always)]
        fn neg(self) -> Lanes16 {
            // SAFETY: only inlined into code compiled for AVX-512 (the module doc).
            // By integer XOR: `_mm512_xor_ps` would need AVX-512 DQ, which the tests'
            // AVX-512 width does not enable.
            unsafe {
                Lanes16(_mm512_castsi512_ps(_mm512_xor_si512(
                    _mm512_castps_si512(self.0),
                    _mm512_set1_epi32(i32::MIN),
                )))
            }
        }
    }

    /// A comparison with the predicate SSE's `cmpps` of the same name uses (ordered:
    /// false where a lane is NaN, as in glam's four lanes).
    macro_rules! compare {
        ($fn:ident, $pred:ident) => {
            #[inline(always)]
            fn $fn(self, o: Lanes16) -> u16 {
                // SAFETY: only inlined into code compiled for AVX-512 (the module doc).
                unsafe { _mm512_cmp_ps_mask::<$pred>(self.0, o.0) }
            }
        };
    }

    impl Lanes for Lanes16 {
        type Mask = u16;
        type Array = [f32; 16];
        const LANES: u32 = 16;

        #[inline(always)]
        fn abs(self) -> Self {
            // SAFETY: only inlined into code compiled for AVX-512 (the module doc).
            unsafe { Lanes16(_mm512_abs_ps(self.0)) }
        }
        compare!(cmplt, _CMP_LT_OS);
        compare!(cmple, _CMP_LE_OS);
        compare!(cmpgt, _CMP_GT_OS);
        compare!(cmpge, _CMP_GE_OS);
        compare!(cmpeq, _CMP_EQ_OQ);
        #[inline(always)]
        fn bitmask(m: u16) -> u32 {
            m as u32
        }
        register!(
            Lanes16,
            16,
            _mm512_set1_ps,
            _mm512_max_ps,
            _mm512_min_ps,
            _mm512_storeu_ps,
            _mm512_loadu_ps
        );
    }
}
