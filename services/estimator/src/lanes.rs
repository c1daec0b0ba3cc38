//! The number type of the kernels: one trial (`f64`) or several trials in lockstep
//! ([`Lanes`]).
//!
//! The scheme kernels ([`crate::scheme::kernel`]) are written once, generic over [`Real`]. The
//! encoders, decoders and networked nodes run them on `f64`; the simulator also runs them on
//! [`Lanes4`], four independent trials side by side in SIMD registers, so that each arithmetic
//! instruction serves several trials. Every lane performs
//! exactly the operations of the `f64` path in the same order, so a lane computes bit for bit
//! what the single-trial code computes (a test checks it).

use std::ops::{Add, Div, Mul, Sub};

/// What the kernels need of a number: IEEE arithmetic, `sqrt`, and sign tests with masks.
pub trait Real:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> + 'static
{
    /// One boolean per lane.
    type Mask: Copy;
    /// Trials per value.
    const LANES: usize;
    fn splat(x: f64) -> Self;
    fn lane(self, b: usize) -> f64;
    fn set_lane(&mut self, b: usize, x: f64);
    /// Lane-wise `self > other`.
    fn gt(self, other: Self) -> Self::Mask;
    fn all(mask: Self::Mask) -> bool;
    fn sqrt(self) -> Self;
    fn floor(self) -> Self;
    /// `self >= 0` (the paper's `sign(0) = +1`).
    fn non_negative(self) -> Self::Mask;
    /// `self > threshold && self` is finite.
    fn finite_above(self, threshold: f64) -> Self::Mask;
    /// Lane-wise `if mask { a } else { b }`.
    fn select(mask: Self::Mask, a: Self, b: Self) -> Self;
    fn mask_ne(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    fn mask_and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    fn mask_or(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    fn any(mask: Self::Mask) -> bool;
}

impl Real for f64 {
    type Mask = bool;
    const LANES: usize = 1;
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn lane(self, _b: usize) -> f64 {
        self
    }
    #[inline(always)]
    fn set_lane(&mut self, _b: usize, x: f64) {
        *self = x;
    }
    #[inline(always)]
    fn gt(self, other: Self) -> bool {
        self > other
    }
    #[inline(always)]
    fn all(mask: bool) -> bool {
        mask
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn floor(self) -> Self {
        f64::floor(self)
    }
    #[inline(always)]
    fn non_negative(self) -> bool {
        self >= 0.0
    }
    #[inline(always)]
    fn finite_above(self, threshold: f64) -> bool {
        self > threshold && self.is_finite()
    }
    #[inline(always)]
    fn select(mask: bool, a: Self, b: Self) -> Self {
        if mask { a } else { b }
    }
    #[inline(always)]
    fn mask_ne(a: bool, b: bool) -> bool {
        a != b
    }
    #[inline(always)]
    fn mask_and(a: bool, b: bool) -> bool {
        a && b
    }
    #[inline(always)]
    fn mask_or(a: bool, b: bool) -> bool {
        a || b
    }
    #[inline(always)]
    fn any(mask: bool) -> bool {
        mask
    }
}

/// Four trials side by side, in a `wide::f64x4` (SIMD: two SSE2 registers, or one AVX
/// register where the target has it). Lane arithmetic is plain IEEE `+ - * / sqrt`, exactly as
/// in the `f64` path (no fused multiply-add), so every lane matches the scalar result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lanes4(pub wide::f64x4);

impl Lanes4 {
    #[inline(always)]
    pub fn from_array(a: [f64; 4]) -> Self {
        Self(wide::f64x4::from(a))
    }

    #[inline(always)]
    pub fn to_array(self) -> [f64; 4] {
        self.0.to_array()
    }
}

macro_rules! lane_op {
    ($tr:ident, $f:ident) => {
        impl $tr for Lanes4 {
            type Output = Self;
            #[inline(always)]
            fn $f(self, other: Self) -> Self {
                Self($tr::$f(self.0, other.0))
            }
        }
    };
}
lane_op!(Add, add);
lane_op!(Sub, sub);
lane_op!(Mul, mul);
lane_op!(Div, div);

impl Real for Lanes4 {
    /// All-ones lanes for `true`.
    type Mask = wide::f64x4;
    const LANES: usize = 4;
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Self(wide::f64x4::splat(x))
    }
    #[inline(always)]
    fn lane(self, b: usize) -> f64 {
        self.to_array()[b]
    }
    #[inline(always)]
    fn set_lane(&mut self, b: usize, x: f64) {
        let mut a = self.to_array();
        a[b] = x;
        *self = Self::from_array(a);
    }
    #[inline(always)]
    fn gt(self, other: Self) -> wide::f64x4 {
        self.0.simd_gt(other.0)
    }
    #[inline(always)]
    fn all(mask: wide::f64x4) -> bool {
        mask.all()
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        Self(self.0.sqrt())
    }
    #[inline(always)]
    fn floor(self) -> Self {
        Self(self.0.floor())
    }
    #[inline(always)]
    fn non_negative(self) -> wide::f64x4 {
        self.0.simd_ge(wide::f64x4::ZERO)
    }
    #[inline(always)]
    fn finite_above(self, threshold: f64) -> wide::f64x4 {
        self.0.simd_gt(wide::f64x4::splat(threshold)) & self.0.is_finite()
    }
    #[inline(always)]
    fn select(mask: wide::f64x4, a: Self, b: Self) -> Self {
        Self(mask.bitselect(a.0, b.0))
    }
    #[inline(always)]
    fn mask_ne(a: wide::f64x4, b: wide::f64x4) -> wide::f64x4 {
        a ^ b
    }
    #[inline(always)]
    fn mask_and(a: wide::f64x4, b: wide::f64x4) -> wide::f64x4 {
        a & b
    }
    #[inline(always)]
    fn mask_or(a: wide::f64x4, b: wide::f64x4) -> wide::f64x4 {
        a | b
    }
    #[inline(always)]
    fn any(mask: wide::f64x4) -> bool {
        mask.any()
    }
}

/// What the kernels read of an iteration's projection: `C(t)` row-major (`r x m`), the NLMS
/// gain `K = C^T (C C^T)^-1` column-major (`m x r`, empty unless reduced-dim), and `||c(t)||^2`.
#[derive(Debug, Clone, Copy)]
pub struct ProjectionView<'a, R> {
    /// The iteration `t`.
    pub t: u64,
    pub rows: &'a [R],
    pub gain: &'a [R],
    pub first_row_norm_sq: R,
    pub m: usize,
}

impl<R> ProjectionView<'_, R> {
    /// Row `l` of `C(t)`.
    #[inline(always)]
    pub fn row(&self, l: usize) -> &[R] {
        &self.rows[l * self.m..(l + 1) * self.m]
    }

    /// `c(t)`, row 0.
    #[inline(always)]
    pub fn first_row(&self) -> &[R] {
        &self.rows[..self.m]
    }
}
