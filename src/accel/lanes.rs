//! SIMD lanes for the watertight triangle test, so one generic body of it serves four
//! lanes (one ray, four triangles: SSE2, glam's `Vec4`) and eight (two rays, four
//! triangles each: AVX2, [`Lanes8`]). Every operation is the IEEE operation of its lane,
//! with no fused multiply-add, so a lane's answer does not depend on the width it ran at.

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Sub};

use glam::{BVec4A, Vec4};

/// A vector of `f32` lanes and the operations the triangle test uses.
pub(super) trait Lanes:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self>
{
    /// The result of a comparison, one bit a lane.
    type Mask: Copy + BitOr<Output = Self::Mask> + BitAnd<Output = Self::Mask>;
    /// The lanes as an array, for the lanes decided one by one.
    type Array: AsRef<[f32]> + AsMut<[f32]>;
    /// How many lanes.
    const LANES: u32;

    fn splat(v: f32) -> Self;
    fn abs(self) -> Self;
    /// `maxps`: the second operand where either is NaN, as glam's `Vec4::max`.
    fn max(self, o: Self) -> Self;
    fn cmplt(self, o: Self) -> Self::Mask;
    fn cmple(self, o: Self) -> Self::Mask;
    fn cmpgt(self, o: Self) -> Self::Mask;
    fn cmpge(self, o: Self) -> Self::Mask;
    fn cmpeq(self, o: Self) -> Self::Mask;
    /// Bit `i` set where lane `i` of `m` is true.
    fn bitmask(m: Self::Mask) -> u32;
    fn to_array(self) -> Self::Array;
    fn from_array(a: Self::Array) -> Self;
    /// Lane `i`.
    #[inline(always)]
    fn lane(self, i: usize) -> f32 {
        self.to_array().as_ref()[i]
    }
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
    fn lane(self, i: usize) -> f32 {
        self[i]
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) use avx2::Lanes8;

/// Eight lanes in one 256-bit register: only inlined into code compiled for AVX2 (the
/// AVX2 and AVX-512 kernels), the one place its operations may run.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;
    use std::ops::{Add, BitAnd, BitOr, Div, Mul, Sub};

    use glam::Vec4;

    use super::Lanes;

    #[derive(Clone, Copy)]
    pub(in crate::accel) struct Lanes8(__m256);

    #[derive(Clone, Copy)]
    pub(in crate::accel) struct Mask8(__m256);

    impl Lanes8 {
        /// Lanes 0..4 from `lo`, 4..8 from `hi`.
        #[inline(always)]
        pub(in crate::accel) fn halves(lo: Vec4, hi: Vec4) -> Lanes8 {
            // SAFETY: only inlined into code compiled for AVX2 (the module doc).
            unsafe { Lanes8(_mm256_set_m128(hi.into(), lo.into())) }
        }

        /// Each of three vectors in both halves.
        #[inline(always)]
        pub(in crate::accel) fn both(v: &[Vec4; 3]) -> [Lanes8; 3] {
            [
                Lanes8::halves(v[0], v[0]),
                Lanes8::halves(v[1], v[1]),
                Lanes8::halves(v[2], v[2]),
            ]
        }

        /// Three pairs of vectors, `lo[i]` in the lower half and `hi[i]` in the upper.
        #[inline(always)]
        pub(in crate::accel) fn pairs(lo: &[Vec4; 3], hi: &[Vec4; 3]) -> [Lanes8; 3] {
            [
                Lanes8::halves(lo[0], hi[0]),
                Lanes8::halves(lo[1], hi[1]),
                Lanes8::halves(lo[2], hi[2]),
            ]
        }
    }

    /// One binary operation a lane: an `unsafe` intrinsic, safe where AVX2 code runs.
    macro_rules! binary {
        ($trait:ident, $fn:ident, $op:ident) => {
            impl $trait for Lanes8 {
                type Output = Lanes8;
                #[inline(always)]
                fn $fn(self, o: Lanes8) -> Lanes8 {
                    // SAFETY: only inlined into code compiled for AVX2 (the module doc).
                    unsafe { Lanes8($op(self.0, o.0)) }
                }
            }
        };
    }
    binary!(Add, add, _mm256_add_ps);
    binary!(Sub, sub, _mm256_sub_ps);
    binary!(Mul, mul, _mm256_mul_ps);
    binary!(Div, div, _mm256_div_ps);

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
        fn splat(v: f32) -> Self {
            // SAFETY: only inlined into code compiled for AVX2 (the module doc).
            unsafe { Lanes8(_mm256_set1_ps(v)) }
        }
        #[inline(always)]
        fn abs(self) -> Self {
            // SAFETY: only inlined into code compiled for AVX2 (the module doc).
            unsafe { Lanes8(_mm256_andnot_ps(_mm256_set1_ps(-0.0), self.0)) }
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            // SAFETY: only inlined into code compiled for AVX2 (the module doc).
            unsafe { Lanes8(_mm256_max_ps(self.0, o.0)) }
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
        #[inline(always)]
        fn to_array(self) -> [f32; 8] {
            let mut a = [0.0; 8];
            // SAFETY: only inlined into code compiled for AVX2 (the module doc); `a` holds
            // eight floats.
            unsafe { _mm256_storeu_ps(a.as_mut_ptr(), self.0) };
            a
        }
        #[inline(always)]
        fn from_array(a: [f32; 8]) -> Self {
            // SAFETY: as `to_array`.
            unsafe { Lanes8(_mm256_loadu_ps(a.as_ptr())) }
        }
    }
}
