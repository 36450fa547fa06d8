//! sin and cos for the small arguments the loop needs (|x| ≤ 4π): the reference's
//! wrapped phase and Box-Muller's angle.
//!
//! The argument is reduced by the nearest multiple of π/2 with a two-part
//! Cody-Waite constant (exact for |n| ≤ 8: π/2's head has 33 significant bits),
//! then fdlibm's minimax kernels on [−π/4, π/4] (the same polynomials as `libm`).
//! No table, no branch but the quadrant's; the absolute error is below 2⁻⁵³
//! (tested against `libm` over the range). Larger arguments go to `libm`.
//!
//! The float32 tracker's kernels ([`sincos_turn`], [`sincos32`]): sin and cos of a
//! 32-bit phase count (2³² counts = 2π: the quadrant from the top bits, exact) and
//! of a small float32 angle, by a float32 Taylor polynomial on ±π/4; no float64.

use core::f64::consts::FRAC_2_PI;

// π/2 = PIO2_HI + PIO2_LO; PIO2_HI has 33 significant bits so n·PIO2_HI is exact for small n.
const PIO2_HI: f64 = 1.570_796_326_734_125_614_17e0;
const PIO2_LO: f64 = 6.077_100_506_506_192_249_71e-11;

// fdlibm __kernel_sin and __kernel_cos coefficients.
const S1: f64 = -1.666_666_666_666_663_243_48e-1;
const S2: f64 = 8.333_333_333_322_489_461_24e-3;
const S3: f64 = -1.984_126_982_985_794_931_34e-4;
const S4: f64 = 2.755_731_370_707_006_767_89e-6;
const S5: f64 = -2.505_076_025_340_686_341_95e-8;
const S6: f64 = 1.589_690_995_211_550_102_21e-10;
const C1: f64 = 4.166_666_666_666_660_190_37e-2;
const C2: f64 = -1.388_888_888_887_410_957_49e-3;
const C3: f64 = 2.480_158_728_947_672_941_78e-5;
const C4: f64 = -2.755_731_435_139_066_330_35e-7;
const C5: f64 = 2.087_572_321_298_174_827_90e-9;
const C6: f64 = -1.135_964_755_778_819_482_65e-11;

/// The largest |x| handled by the reduction here (beyond it: `libm`).
const REDUCED_MAX: f64 = 12.566_370_614_359_172; // 4π

#[inline]
fn k_sin(x: f64) -> f64 {
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    x + z * x * (S1 + z * r)
}

#[inline]
fn k_cos(x: f64) -> f64 {
    let z = x * x;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let v = 1.0 - hz;
    v + (((1.0 - v) - hz) + z * r)
}

/// (x − nπ/2, n mod 4) with n the nearest integer to 2x/π, for |x| ≤ 4π.
#[inline]
fn reduce(x: f64) -> (f64, u32) {
    // Round to nearest by the 1.5·2⁵² shift (exact for |2x/π| < 2⁵¹).
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let n = (x * FRAC_2_PI + SHIFT) - SHIFT;
    let r = (x - n * PIO2_HI) - n * PIO2_LO;
    (r, (n as i64 & 3) as u32)
}

/// sin x.
#[inline(always)]
pub fn sin(x: f64) -> f64 {
    if !(x.abs() <= REDUCED_MAX) {
        return libm::sin(x);
    }
    let (r, q) = reduce(x);
    match q {
        0 => k_sin(r),
        1 => k_cos(r),
        2 => -k_sin(r),
        _ => -k_cos(r),
    }
}

/// (sin x, cos x).
#[inline]
pub fn sincos(x: f64) -> (f64, f64) {
    if !(x.abs() <= REDUCED_MAX) {
        return libm::sincos(x);
    }
    let (r, q) = reduce(x);
    let (s, c) = (k_sin(r), k_cos(r));
    match q {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

// ---------------------------------------------------------------------------
// float32
// ---------------------------------------------------------------------------

/// Radians per count of a 32-bit phase accumulator (2³² counts = 2π).
pub const RAD_PER_COUNT: f32 = core::f32::consts::TAU / 4_294_967_296.0;

/// sin and cos of r, |r| ≤ π/4 (Taylor to r⁹ and r⁸: truncation below 6e-10 and
/// 2.5e-8, under a float32 step).
#[inline(always)]
fn kernel32(r: f32) -> (f32, f32) {
    let z = r * r;
    let s = r + r
        * z
        * (-1.666_666_7e-1 + z * (8.333_333e-3 + z * (-1.984_127e-4 + z * 2.755_731_4e-6)));
    let c = 1.0 + z * (-0.5 + z * (4.166_666_8e-2 + z * (-1.388_888_9e-3 + z * 2.480_158_7e-5)));
    (s, c)
}

/// sin and cos of the phase `p` (2³² counts = 2π): the quadrant from the top bits
/// (exact), the rest as a float32 angle in [−π/4, π/4). Error below 2.5e-7.
#[inline(always)]
pub fn sincos_turn(p: u32) -> (f32, f32) {
    let q = p.wrapping_add(1 << 29) >> 30;
    let r = (p.wrapping_sub(q << 30) as i32) as f32 * RAD_PER_COUNT;
    let (s, c) = kernel32(r);
    match q {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// sin and cos of `x` (|x| ≤ 4 rad), float32 (Cody-Waite reduction by π/2 in two parts).
#[inline]
pub fn sincos32(x: f32) -> (f32, f32) {
    const PIO2_HI: f32 = 1.570_785_5; // 1.5707855224609375, 17 significant bits
    const PIO2_LO: f32 = 1.080_433_4e-5; // π/2 − PIO2_HI
    let n = libm::roundf(x * core::f32::consts::FRAC_2_PI);
    let r = (x - n * PIO2_HI) - n * PIO2_LO;
    let (s, c) = kernel32(r);
    match (n as i32) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// Wraps an angle to [−π, π).
#[inline]
pub fn wrap(a: f64) -> f64 {
    use core::f64::consts::PI;
    let w = a - 2.0 * PI * libm::floor((a + PI) / (2.0 * PI));
    if w >= PI {
        w - 2.0 * PI
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agrees_with_libm_over_the_range() {
        let n = 200_000;
        let mut worst = 0.0f64;
        for i in 0..=n {
            let x = -REDUCED_MAX + 2.0 * REDUCED_MAX * i as f64 / n as f64;
            let (s, c) = sincos(x);
            worst = worst
                .max((s - libm::sin(x)).abs())
                .max((c - libm::cos(x)).abs())
                .max((sin(x) - libm::sin(x)).abs());
        }
        assert!(worst <= 2.3e-16, "worst |error| {worst:e}");
        // Multiples of π/2 and the ends, where the reduction cancels.
        for k in -8..=8 {
            let x = k as f64 * core::f64::consts::FRAC_PI_2;
            assert!((sin(x) - libm::sin(x)).abs() < 1e-16, "sin({k} pi/2)");
            assert!((sincos(x).1 - libm::cos(x)).abs() < 1e-16, "cos({k} pi/2)");
        }
        assert_eq!(sin(1e6), libm::sin(1e6));
        assert!(sin(f64::NAN).is_nan() && sincos(f64::INFINITY).0.is_nan());
    }

    #[test]
    fn sincos_of_the_phase_count_is_float32_accurate() {
        let mut worst = 0.0f64;
        for i in 0..200_000u32 {
            let p = i.wrapping_mul(2_654_435_761); // spread over the circle
            let a = p as f64 * core::f64::consts::TAU / 4_294_967_296.0;
            let (s, c) = sincos_turn(p);
            worst = worst
                .max((s as f64 - libm::sin(a)).abs())
                .max((c as f64 - libm::cos(a)).abs());
        }
        assert!(worst < 2.5e-7, "{worst}");
    }

    #[test]
    fn sincos32_is_float32_accurate_on_the_phase_error_range() {
        for i in -1400..=1400 {
            let x = i as f32 * 1e-3;
            let (s, c) = sincos32(x);
            assert!(
                (s as f64 - libm::sin(x as f64)).abs() < 2e-7
                    && (c as f64 - libm::cos(x as f64)).abs() < 2e-7,
                "{x}"
            );
        }
    }
}
