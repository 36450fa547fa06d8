//! The float types the tracker runs in: float64 ([`crate::tracker`]) and float32
//! ([`crate::tracker32`]). The logic both share (the phase loop's read-out, the
//! read-out's decision, the sensor guard, the Huber clip of the RPE recursion) is
//! written once over [`Real`], which
//! names the few operations it needs; each type supplies its own math for them
//! (`libm`'s float64 functions, the float32 kernels of [`crate::trig`]), so the
//! float64 path computes exactly what it did before it was shared.

use core::fmt::Debug;
use core::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// A float type the tracker's shared logic runs in (f64 or f32).
pub trait Real:
    nalgebra::Scalar
    + Copy
    + Debug
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// NaN.
    const NAN: Self;
    /// +∞.
    const INFINITY: Self;
    /// The nearest value of a float64 constant.
    fn of(v: f64) -> Self;
    /// The value as float64 (exact).
    fn to_f64(self) -> f64;
    /// Neither infinite nor NaN.
    fn is_finite(self) -> bool;
    /// |self|.
    fn abs(self) -> Self;
    /// self bounded to [lo, hi] (lo ≤ hi).
    fn bound(self, lo: Self, hi: Self) -> Self;
    /// The square root.
    fn sqrt(self) -> Self;
    /// |self| with the sign of `sign`.
    fn copysign(self, sign: Self) -> Self;
    /// The larger of self and `other` (IEEE maxNum: a NaN operand loses).
    fn max(self, other: Self) -> Self;
    /// atan2(y, x), rad.
    fn atan2(y: Self, x: Self) -> Self;
    /// A phase difference (of two angles in [−π, π]) wrapped to [−π, π), rad.
    fn wrap_phase(self) -> Self;
    /// tan of a phase error saturated at ±1.4 rad (far from resonance the loop
    /// moves at its rate limit).
    fn tan_saturated(self) -> Self;
}

/// The phase error's saturation, rad.
pub const TAN_SATURATION: f64 = 1.4;

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const NAN: Self = f64::NAN;
    const INFINITY: Self = f64::INFINITY;
    #[inline(always)]
    fn of(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn bound(self, lo: Self, hi: Self) -> Self {
        self.clamp(lo, hi)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        libm::sqrt(self)
    }
    #[inline(always)]
    fn copysign(self, sign: Self) -> Self {
        libm::copysign(self, sign)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        f64::max(self, other)
    }
    #[inline(always)]
    fn atan2(y: Self, x: Self) -> Self {
        libm::atan2(y, x)
    }
    #[inline(always)]
    fn wrap_phase(self) -> Self {
        crate::trig::wrap(self)
    }
    #[inline(always)]
    fn tan_saturated(self) -> Self {
        libm::tan(self.clamp(-TAN_SATURATION, TAN_SATURATION))
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const NAN: Self = f32::NAN;
    const INFINITY: Self = f32::INFINITY;
    #[inline(always)]
    fn of(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f32::is_finite(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f32::abs(self)
    }
    #[inline(always)]
    fn bound(self, lo: Self, hi: Self) -> Self {
        self.clamp(lo, hi)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        libm::sqrtf(self)
    }
    #[inline(always)]
    fn copysign(self, sign: Self) -> Self {
        libm::copysignf(self, sign)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        f32::max(self, other)
    }
    #[inline(always)]
    fn atan2(y: Self, x: Self) -> Self {
        libm::atan2f(y, x)
    }
    /// One step of 2π (the difference of two angles in [−π, π] is within ±2π).
    #[inline(always)]
    fn wrap_phase(self) -> Self {
        use core::f32::consts::{PI, TAU};
        if self >= PI {
            self - TAU
        } else if self < -PI {
            self + TAU
        } else {
            self
        }
    }
    /// sin / cos of the float32 kernel (no float64 anywhere).
    #[inline(always)]
    fn tan_saturated(self) -> Self {
        let t = TAN_SATURATION as f32;
        let (s, c) = crate::trig::sincos32(self.clamp(-t, t));
        s / c
    }
}
