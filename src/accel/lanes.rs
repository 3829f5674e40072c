//! Eight f32 lanes, the width of a leaf's triangle packet ([`super::triangle::Tri8`]): two
//! four-lane halves of glam's `Vec4` for the baseline kernel (SSE on x86-64, scalar
//! elsewhere), one 256-bit register for the AVX2 and AVX-512 kernels. The triangle test is
//! written once over [`Lanes`]; every operation is the IEEE operation on each lane (no FMA),
//! so both give the same bits.

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Sub};

use glam::{BVec4A, Vec4};

/// Eight f32 lanes and the operations the triangle test needs.
pub(super) trait Lanes:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self>
{
    /// A lane mask, as compares give it.
    type Mask: Copy + BitOr<Output = Self::Mask> + BitAnd<Output = Self::Mask>;
    fn splat(v: f32) -> Self;
    /// The eight lanes of a 32-byte aligned array.
    fn load(a: &[f32; 8]) -> Self;
    fn to_array(self) -> [f32; 8];
    fn abs(self) -> Self;
    fn max(self, o: Self) -> Self;
    fn lt(self, o: Self) -> Self::Mask;
    fn le(self, o: Self) -> Self::Mask;
    fn gt(self, o: Self) -> Self::Mask;
    fn ge(self, o: Self) -> Self::Mask;
    fn eq(self, o: Self) -> Self::Mask;
    /// Bit `i` set where lane `i` of `m` is.
    fn bits(m: Self::Mask) -> u32;
}

/// Two four-lane halves: lanes 0..4 and 4..8.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pair([Vec4; 2]);

/// A [`Pair`]'s mask.
#[derive(Debug, Clone, Copy)]
pub(super) struct PairMask([BVec4A; 2]);

macro_rules! pair_op {
    ($tr:ident, $f:ident, $ty:ident, $out:ident, $op:tt) => {
        impl $tr for $ty {
            type Output = $out;
            #[inline(always)]
            fn $f(self, o: $ty) -> $out {
                $out([self.0[0] $op o.0[0], self.0[1] $op o.0[1]])
            }
        }
    };
}
pair_op!(Add, add, Pair, Pair, +);
pair_op!(Sub, sub, Pair, Pair, -);
pair_op!(Mul, mul, Pair, Pair, *);
pair_op!(Div, div, Pair, Pair, /);
pair_op!(BitOr, bitor, PairMask, PairMask, |);
pair_op!(BitAnd, bitand, PairMask, PairMask, &);

impl Lanes for Pair {
    type Mask = PairMask;
    #[inline(always)]
    fn splat(v: f32) -> Pair {
        Pair([Vec4::splat(v); 2])
    }
    #[inline(always)]
    fn load(a: &[f32; 8]) -> Pair {
        Pair([Vec4::from_slice(&a[..4]), Vec4::from_slice(&a[4..])])
    }
    #[inline(always)]
    fn to_array(self) -> [f32; 8] {
        let (l, h) = (self.0[0].to_array(), self.0[1].to_array());
        [l[0], l[1], l[2], l[3], h[0], h[1], h[2], h[3]]
    }
    #[inline(always)]
    fn abs(self) -> Pair {
        Pair([self.0[0].abs(), self.0[1].abs()])
    }
    #[inline(always)]
    fn max(self, o: Pair) -> Pair {
        Pair([self.0[0].max(o.0[0]), self.0[1].max(o.0[1])])
    }
    #[inline(always)]
    fn lt(self, o: Pair) -> PairMask {
        PairMask([self.0[0].cmplt(o.0[0]), self.0[1].cmplt(o.0[1])])
    }
    #[inline(always)]
    fn le(self, o: Pair) -> PairMask {
        PairMask([self.0[0].cmple(o.0[0]), self.0[1].cmple(o.0[1])])
    }
    #[inline(always)]
    fn gt(self, o: Pair) -> PairMask {
        PairMask([self.0[0].cmpgt(o.0[0]), self.0[1].cmpgt(o.0[1])])
    }
    #[inline(always)]
    fn ge(self, o: Pair) -> PairMask {
        PairMask([self.0[0].cmpge(o.0[0]), self.0[1].cmpge(o.0[1])])
    }
    #[inline(always)]
    fn eq(self, o: Pair) -> PairMask {
        PairMask([self.0[0].cmpeq(o.0[0]), self.0[1].cmpeq(o.0[1])])
    }
    #[inline(always)]
    fn bits(m: PairMask) -> u32 {
        m.0[0].bitmask() | m.0[1].bitmask() << 4
    }
}

/// One 256-bit register. Its operations are AVX instructions: only used inside the AVX2
/// and AVX-512 kernels, which run where the CPU has AVX2 (see [`super::bvh::Kernel`]).
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy)]
pub(super) struct Avx(std::arch::x86_64::__m256);

#[cfg(target_arch = "x86_64")]
mod avx {
    use std::arch::x86_64::*;
    use std::ops::{Add, BitAnd, BitOr, Div, Mul, Sub};

    use super::{Avx, Lanes};

    /// An [`Avx`] mask (all ones in a set lane).
    #[derive(Debug, Clone, Copy)]
    pub(in crate::accel) struct AvxMask(__m256);

    macro_rules! avx_op {
        ($tr:ident, $f:ident, $ty:ident, $intr:ident) => {
            impl $tr for $ty {
                type Output = $ty;
                #[inline(always)]
                fn $f(self, o: $ty) -> $ty {
                    // SAFETY: `Avx` values exist only inside the AVX2 and AVX-512 kernels.
                    $ty(unsafe { $intr(self.0, o.0) })
                }
            }
        };
    }
    avx_op!(Add, add, Avx, _mm256_add_ps);
    avx_op!(Sub, sub, Avx, _mm256_sub_ps);
    avx_op!(Mul, mul, Avx, _mm256_mul_ps);
    avx_op!(Div, div, Avx, _mm256_div_ps);
    avx_op!(BitOr, bitor, AvxMask, _mm256_or_ps);
    avx_op!(BitAnd, bitand, AvxMask, _mm256_and_ps);

    macro_rules! cmp {
        ($f:ident, $pred:ident) => {
            #[inline(always)]
            fn $f(self, o: Avx) -> AvxMask {
                // SAFETY: as for the operators above.
                AvxMask(unsafe { _mm256_cmp_ps::<$pred>(self.0, o.0) })
            }
        };
    }

    // SAFETY (every method): `Avx` values exist only inside the AVX2 and AVX-512 kernels.
    impl Lanes for Avx {
        type Mask = AvxMask;
        #[inline(always)]
        fn splat(v: f32) -> Avx {
            Avx(unsafe { _mm256_set1_ps(v) })
        }
        #[inline(always)]
        fn load(a: &[f32; 8]) -> Avx {
            debug_assert!((a.as_ptr() as usize).is_multiple_of(32));
            // SAFETY: callers pass the 32-byte aligned lanes of a `Tri8`.
            Avx(unsafe { _mm256_load_ps(a.as_ptr()) })
        }
        #[inline(always)]
        fn to_array(self) -> [f32; 8] {
            let mut a = [0.0; 8];
            unsafe { _mm256_storeu_ps(a.as_mut_ptr(), self.0) };
            a
        }
        #[inline(always)]
        fn abs(self) -> Avx {
            Avx(unsafe { _mm256_andnot_ps(_mm256_set1_ps(-0.0), self.0) })
        }
        #[inline(always)]
        fn max(self, o: Avx) -> Avx {
            Avx(unsafe { _mm256_max_ps(self.0, o.0) })
        }
        cmp!(lt, _CMP_LT_OQ);
        cmp!(le, _CMP_LE_OQ);
        cmp!(gt, _CMP_GT_OQ);
        cmp!(ge, _CMP_GE_OQ);
        cmp!(eq, _CMP_EQ_OQ);
        #[inline(always)]
        fn bits(m: AvxMask) -> u32 {
            unsafe { _mm256_movemask_ps(m.0) as u32 }
        }
    }
}
