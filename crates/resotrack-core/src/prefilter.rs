//! The band-pass prefilter: the coefficients of a cascade of biquads ([`Biquad`],
//! [`Cascade`]), their separate per-sample state ([`CascadeState`]), the
//! transposed-direct-form-II recursion, and the design [`butter_bandpass`] that turns
//! a band (rad/s) and a sampling time (s) into the coefficients of scipy's
//! second-order Butterworth band-pass.
//!
//! Style of quartiq's `idsp`: the coefficients are immutable, the state is separate
//! and mutable, and the physical parameters become coefficients in one design
//! function. [`Cascade::filter`] computes one output and the next state without
//! storing it, so a caller can commit the state only when it accepts the sample.
//!
//! Why a short hand-written design and not a crate: `idsp` has RBJ-cookbook biquads
//! (single sections from a Q and a corner frequency; its Butterworth/elliptic SOS
//! cascades are a TODO) but no Butterworth cascade design, and the project's numbers
//! must agree with `scipy.signal.butter(2, ..., btype="bandpass", output="sos")` to
//! 1e-12, section order and gain placement included. So [`butter_bandpass`] follows
//! scipy's own path step by step (buttap, prewarp, lp2bp_zpk, bilinear_zpk,
//! zpk2sos with 'nearest' pairing), with numpy's complex arithmetic written out by
//! hand on `libm` (operation order, its fused-multiply-add `square`, Smith division,
//! glibc's `csqrt` and correctly rounded `hypot`).
//!
//! Agreement with scipy 1.17.1 / numpy 2.4.6 over 5000 bands (1e-7 s ≤ ts ≤ 1 s, from
//! near DC to near π/ts, relative widths 1e-5 to ~1): 99 % bit-identical; the rest
//! differ only because `libm::tan` and numpy's SIMD `tan` round one ulp apart on a
//! band edge. The pole coefficients then agree to 3e-14 relative; the gain
//! coefficients b0..b2 of section 0 to 2e-15·max(1, ω0/bw) relative (ω0/bw the
//! prewarped centre over the width, so ~2e-11 for a 1 rad/s wide band at 72 788 rad/s,
//! where b0 ≈ 6e-11 and the absolute deviation is 1e-21).

use core::f64::consts::{FRAC_1_SQRT_2, PI};

use crate::error::{all_finite, finite, Error};
use crate::real::Real;

/// One second-order section `H(z) = (b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)`
/// (a0 = 1), run in transposed direct form II, in the float type `F` (float64 by
/// default; the float32 tracker runs the float64 design rounded, [`Cascade::cast`]).
/// The coefficients are dimensionless.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Biquad<F = f64> {
    /// Numerator coefficient of z⁰.
    pub b0: F,
    /// Numerator coefficient of z⁻¹.
    pub b1: F,
    /// Numerator coefficient of z⁻².
    pub b2: F,
    /// Denominator coefficient of z⁻¹ (a0 = 1).
    pub a1: F,
    /// Denominator coefficient of z⁻² (a0 = 1).
    pub a2: F,
}

impl<F: Real> Biquad<F> {
    /// The section that passes its input through unchanged (b0 = 1, all else 0).
    pub const IDENTITY: Self = Self::from_array([F::ONE, F::ZERO, F::ZERO, F::ZERO, F::ZERO]);

    /// From `[b0, b1, b2, a1, a2]` (scipy's sos row divided by a0, a0 dropped).
    #[inline]
    pub const fn from_array(c: [F; 5]) -> Self {
        Self {
            b0: c[0],
            b1: c[1],
            b2: c[2],
            a1: c[3],
            a2: c[4],
        }
    }

    /// `[b0, b1, b2, a1, a2]`.
    #[inline]
    pub const fn to_array(&self) -> [F; 5] {
        [self.b0, self.b1, self.b2, self.a1, self.a2]
    }

    /// One sample through the section in transposed direct form II; `z` is the
    /// section's state and is updated. The arithmetic is fixed (the project's results
    /// depend on it bit for bit):
    /// `y = b0 v + z0; z0 = b1 v - a1 y + z1; z1 = b2 v - a2 y`.
    #[inline]
    pub fn step(&self, z: &mut [F; 2], v: F) -> F {
        let y = self.b0 * v + z[0];
        z[0] = self.b1 * v - self.a1 * y + z[1];
        z[1] = self.b2 * v - self.a2 * y;
        y
    }
}

impl<F: Real> Default for Biquad<F> {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// The coefficients of `M` biquads in series, the first section applied first
/// (scipy's sos row order), in the float type `F`. Immutable during filtering; the
/// state is a [`CascadeState`] (or a [`PairState`] for two signals).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cascade<const M: usize, F = f64> {
    /// The sections, applied in index order.
    pub sections: [Biquad<F>; M],
}

/// The state of a [`Cascade`]: the two transposed-direct-form-II delay values of
/// each section (in the units of the filtered signal). [`Default`] is all zeros.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CascadeState<const M: usize, F = f64>(pub [[F; 2]; M]);

impl<const M: usize, F: Real> CascadeState<M, F> {
    /// The rest state, all delays zero.
    pub const ZERO: Self = Self([[F::ZERO; 2]; M]);
}

impl<const M: usize, F: Real> Default for CascadeState<M, F> {
    fn default() -> Self {
        Self::ZERO
    }
}

/// The states of a [`Cascade`] run on two signals at once (u and x through the same
/// prefilter), interleaved per delay so that both lanes update in one vector
/// operation: `0[k][j][lane]`, lane 0 and 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairState<const M: usize, F = f64>(pub [[[F; 2]; 2]; M]);

impl<const M: usize, F: Real> PairState<M, F> {
    /// The rest state, all delays zero.
    pub const ZERO: Self = Self([[[F::ZERO; 2]; 2]; M]);
}

impl<const M: usize, F: Real> Default for PairState<M, F> {
    fn default() -> Self {
        Self::ZERO
    }
}

impl<const M: usize> Cascade<M> {
    /// `Ok(())` if every coefficient is finite and every section stable, else
    /// [`Error::NonFinite`] or [`Error::OutOfRange`] naming `field`. A section is
    /// stable when both roots of z² + a1 z + a2 lie strictly inside the unit
    /// circle: |a2| < 1 and |a1| < 1 + a2 (an unstable prefilter's output grows
    /// without bound).
    pub fn validate(&self, field: &'static str) -> Result<(), Error> {
        for s in &self.sections {
            all_finite(field, &s.to_array())?;
            if !(libm::fabs(s.a2) < 1.0 && libm::fabs(s.a1) < 1.0 + s.a2) {
                return Err(Error::OutOfRange {
                    field,
                    expected:
                        "stable: the poles of every section (roots of z^2 + a1 z + a2) strictly \
                               inside the unit circle, i.e. |a2| < 1 and |a1| < 1 + a2",
                });
            }
        }
        Ok(())
    }

    /// The coefficients rounded to the float type `G` (the float32 tracker's prefilter).
    pub fn cast<G: Real>(&self) -> Cascade<M, G> {
        Cascade {
            sections: self.sections.map(|s| Biquad::from_array(s.to_array().map(G::of))),
        }
    }
}

impl<const M: usize, F: Real> Cascade<M, F> {
    /// The cascade that passes its input through unchanged.
    pub const IDENTITY: Self = Self {
        sections: [Biquad::IDENTITY; M],
    };

    /// Two signals through the cascade, lane by lane with exactly the arithmetic of
    /// [`Biquad::step`] (so each lane equals [`Cascade::filter`] bit for bit), WITHOUT
    /// storing the new state: returns the outputs and the state after the sample.
    #[inline(always)]
    #[must_use]
    pub fn filter_pair(&self, state: &PairState<M, F>, v: [F; 2]) -> ([F; 2], PairState<M, F>) {
        let mut z = state.0;
        let mut y = v;
        for (c, zk) in self.sections.iter().zip(z.iter_mut()) {
            let vin = y;
            let out = [c.b0 * vin[0] + zk[0][0], c.b0 * vin[1] + zk[0][1]];
            zk[0] = [
                c.b1 * vin[0] - c.a1 * out[0] + zk[1][0],
                c.b1 * vin[1] - c.a1 * out[1] + zk[1][1],
            ];
            zk[1] = [c.b2 * vin[0] - c.a2 * out[0], c.b2 * vin[1] - c.a2 * out[1]];
            y = out;
        }
        (y, PairState(z))
    }

    /// Filters one sample `v` from `state` WITHOUT storing the new state: returns
    /// the output and the state after the sample. Commit it (`*state = next`) only
    /// if the sample is accepted.
    #[inline]
    #[must_use]
    pub fn filter(&self, state: &CascadeState<M, F>, v: F) -> (F, CascadeState<M, F>) {
        let mut next = *state;
        let y = self.step(&mut next, v);
        (y, next)
    }

    /// Filters one sample `v` and stores the new state in `state`; equal to
    /// [`filter`](Self::filter) followed by the commit.
    #[inline]
    pub fn step(&self, state: &mut CascadeState<M, F>, v: F) -> F {
        let mut y = v;
        for (s, z) in self.sections.iter().zip(state.0.iter_mut()) {
            y = s.step(z, y);
        }
        y
    }
}

impl<const M: usize, F: Real> Default for Cascade<M, F> {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// A complex number with numpy's operation order (no `std`, no allocation).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Cx {
    re: f64,
    im: f64,
}

impl Cx {
    const fn new(re: f64, im: f64) -> Self {
        Self { re, im }
    }

    fn add(self, o: Self) -> Self {
        Self::new(self.re + o.re, self.im + o.im)
    }

    fn sub(self, o: Self) -> Self {
        Self::new(self.re - o.re, self.im - o.im)
    }

    /// The plain product (what numpy's `prod` reduction and `convolve` compute).
    fn mul(self, o: Self) -> Self {
        Self::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }

    /// `self²` as numpy's SIMD `square` loop computes it: fused multiply-adds,
    /// `re = fma(re, re, -(im im))`, `im = fma(re, im, im re)`.
    fn square(self) -> Self {
        let (r, i) = (self.re, self.im);
        Self::new(libm::fma(r, r, -(i * i)), libm::fma(r, i, i * r))
    }

    /// numpy's complex division (Smith's method, as in its `divide` loop).
    fn div(self, o: Self) -> Self {
        let (ar, ai, br, bi) = (self.re, self.im, o.re, o.im);
        let (br_abs, bi_abs) = (libm::fabs(br), libm::fabs(bi));
        if br_abs >= bi_abs {
            if br_abs == 0.0 && bi_abs == 0.0 {
                Self::new(ar / br_abs, ai / br_abs)
            } else {
                let rat = bi / br;
                let scl = 1.0 / (br + bi * rat);
                Self::new((ar + ai * rat) * scl, (ai - ar * rat) * scl)
            }
        } else {
            let rat = br / bi;
            let scl = 1.0 / (bi + br * rat);
            Self::new((ar * rat + ai) * scl, (ai * rat - ar) * scl)
        }
    }

    /// |z| (correctly rounded [`hypot`]).
    fn norm(self) -> f64 {
        hypot(self.re, self.im)
    }

    /// Principal square root by glibc's `csqrt` algorithm for finite input (numpy
    /// calls glibc's), without its rescaling near the overflow and underflow limits,
    /// which the design's magnitudes never reach.
    fn csqrt(self) -> Self {
        let (x, y) = (self.re, self.im);
        if y == 0.0 {
            if x < 0.0 {
                Self::new(0.0, libm::copysign(libm::sqrt(-x), y))
            } else {
                Self::new(libm::fabs(libm::sqrt(x)), libm::copysign(0.0, y))
            }
        } else if x == 0.0 {
            let r = libm::sqrt(0.5 * libm::fabs(y));
            Self::new(r, libm::copysign(r, y))
        } else {
            let d = hypot(x, y);
            // 2 Re(√z) Im(√z) = Im z avoids the cancellation in d ∓ Re z.
            let (r, s) = if x > 0.0 {
                let r = libm::sqrt(0.5 * (d + x));
                (r, 0.5 * (y / r))
            } else {
                let s = libm::sqrt(0.5 * (d - x));
                (libm::fabs(0.5 * (y / s)), s)
            };
            Self::new(r, libm::copysign(s, y))
        }
    }
}

/// `sqrt(x² + y²)` by Borges' corrected algorithm ("An improved algorithm for
/// hypot(a, b)", 2019, the non-FMA variant with one Newton correction), with
/// power-of-two scaling away from overflow and underflow: glibc's `hypot` (≥ 2.35),
/// which numpy's complex `sqrt` uses; equal to glibc 2.36's on 600 000 random pairs.
/// `libm::hypot` (musl's) differs by one ulp on ~10 % of pairs, and the
/// ill-conditioned lower analog pole of a very wide band (ω_high/ω_low ~ 1e5)
/// amplifies that to ~1e-12 in its section's a1, a2.
fn hypot(x: f64, y: f64) -> f64 {
    const fn pow2(e: i64) -> f64 {
        f64::from_bits(((1023 + e) as u64) << 52)
    }
    const SCALE: f64 = pow2(-600);
    const LARGE: f64 = pow2(511);
    const TINY: f64 = pow2(-511);
    const EPS: f64 = pow2(-54);
    if !x.is_finite() || !y.is_finite() {
        if x.is_infinite() || y.is_infinite() {
            return f64::INFINITY;
        }
        return x + y;
    }
    let (x, y) = (libm::fabs(x), libm::fabs(y));
    let (ax, ay) = if x < y { (y, x) } else { (x, y) };
    if ax > LARGE {
        if ay <= ax * EPS {
            return ax + ay;
        }
        return hypot_kernel(ax * SCALE, ay * SCALE) / SCALE;
    }
    if ay < TINY {
        if ax >= ay / EPS {
            return ax + ay;
        }
        return hypot_kernel(ax / SCALE, ay / SCALE) * SCALE;
    }
    if ay <= ax * EPS {
        return ax + ay;
    }
    hypot_kernel(ax, ay)
}

/// Borges' kernel for `ax >= ay >= 0`, both in range: `h = sqrt(ax² + ay²)`
/// rounded, then one correction by the exactly computed residual.
fn hypot_kernel(ax: f64, ay: f64) -> f64 {
    let mut h = libm::sqrt(ax * ax + ay * ay);
    let (t1, t2) = if h <= 2.0 * ay {
        let delta = h - ay;
        (ax * (2.0 * delta - ax), (delta - 2.0 * (ax - ay)) * delta)
    } else {
        let delta = h - ax;
        (
            2.0 * delta * (ax - 2.0 * ay),
            (4.0 * delta - ay) * ay + delta * delta,
        )
    };
    h -= (t1 + t2) / (2.0 * h);
    h
}

/// `-cos(π/4)` and `sin(π/4)` exactly as numpy evaluates `buttap(2)`'s poles
/// `-exp(±jπ/4)` in f64: cos of the rounded π/4 rounds to 1/√2 (0.7071067811865476),
/// its sin to the double just below (0.7071067811865475).
const BUTTAP2_RE: f64 = -FRAC_1_SQRT_2;
const BUTTAP2_IM: f64 = f64::from_bits(FRAC_1_SQRT_2.to_bits() - 1);

/// The second-order Butterworth band-pass (4 poles) as a cascade of two biquads:
/// band edges `low`, `high` in rad/s (the −3 dB points), sampling time `ts` in s.
///
/// Equal to `scipy.signal.butter(2, [low/(2π), high/(2π)], btype="bandpass",
/// fs=1/ts, output="sos")` with each row divided by its a0 (which is 1): the same
/// section order (the last section holds the pole pair nearest the unit circle and
/// the double zero, at z = 1 or z = −1, nearest to it) and the gain in the first
/// section's numerator. The path is scipy's: prototype poles `-exp(±jπ/4)`, prewarp
/// `4 tan(π Wn / 2)` with Wn normalised to Nyquist, `lp2bp_zpk`, `bilinear_zpk` with
/// fs = 2, `zpk2sos`.
///
/// Refuses, naming `"ts"`, a `ts` that is not finite and > 0, and, naming
/// `"prefilter_band"`, a band that is not finite with 0 < low < high < π/ts (also
/// checked after the normalisation to Nyquist, as scipy does), or so narrow or so
/// close to 0 or π/ts that a section's poles round onto or outside the unit circle
/// (scipy would return that marginal filter; this function does not).
pub fn butter_bandpass(low: f64, high: f64, ts: f64) -> Result<Cascade<2>, Error> {
    const BAND: &str = "prefilter_band";
    let band_err = Error::OutOfRange {
        field: BAND,
        expected: "0 < low < high < pi/ts (rad/s)",
    };
    let ts = finite("ts", ts)?;
    if !(ts > 0.0) {
        return Err(Error::OutOfRange {
            field: "ts",
            expected: "> 0 s",
        });
    }
    all_finite(BAND, &[low, high])?;
    if !(low > 0.0 && low < high && high < PI / ts) {
        return Err(band_err);
    }

    // butter(fs=1/ts): Wn = [low/(2π), high/(2π)] / (fs/2), then scipy's internal fs = 2.
    let fs = 1.0 / ts;
    let half = fs / 2.0;
    let wn0 = (low / (2.0 * PI)) / half;
    let wn1 = (high / (2.0 * PI)) / half;
    if !(wn0 > 0.0 && wn0 < wn1 && wn1 < 1.0) {
        return Err(band_err);
    }
    // Prewarp: warped = 2 fs tan(π Wn / fs) with fs = 2.
    let w0 = 4.0 * libm::tan((PI * wn0) / 2.0);
    let w1 = 4.0 * libm::tan((PI * wn1) / 2.0);
    if !(w0 > 0.0 && w0 < w1 && w1.is_finite()) {
        return Err(band_err);
    }
    let bw = w1 - w0;
    let wo = libm::sqrt(w0 * w1);

    // lp2bp_zpk: p_lp = p bw / 2; p_bp = p_lp ± sqrt(p_lp² − wo²); k = bw^degree (2).
    let proto = [
        Cx::new(BUTTAP2_RE, BUTTAP2_IM),
        Cx::new(BUTTAP2_RE, -BUTTAP2_IM),
    ];
    let wo2 = wo * wo;
    let mut plus = [Cx::new(0.0, 0.0); 2];
    let mut minus = [Cx::new(0.0, 0.0); 2];
    for (i, p) in proto.iter().enumerate() {
        let p_lp = Cx::new((p.re * bw) * 0.5, (p.im * bw) * 0.5);
        let root = p_lp.square().sub(Cx::new(wo2, 0.0)).csqrt();
        plus[i] = p_lp.add(root);
        minus[i] = p_lp.sub(root);
    }
    let p_bp = [plus[0], plus[1], minus[0], minus[1]];
    let k_bp = bw * bw;

    // bilinear_zpk, fs2 = 4: z = (4 + s)/(4 − s); the 2 analog zeros at 0 go to z = 1,
    // the 2 at infinity to z = −1; k_z = k Re(Π(4 − z_a) / Π(4 − p_a)) = k Re(16 / Π(4 − p_a)).
    let four = Cx::new(4.0, 0.0);
    let mut p_z = [Cx::new(0.0, 0.0); 4];
    let mut prod = Cx::new(0.0, 0.0);
    for (i, p) in p_bp.iter().enumerate() {
        let den = four.sub(*p);
        p_z[i] = four.add(*p).div(den);
        prod = if i == 0 { den } else { prod.mul(den) };
    }
    let k = k_bp * Cx::new(16.0, 0.0).div(prod).re;

    // zpk2sos ('nearest'): one pole of each conjugate pair (p_bp[1] and p_bp[2] carry
    // the upper halves, p_bp[0] and p_bp[3] their exact conjugates), sorted by real
    // part, then |imag|, as _cplxreal does.
    let up = |c: Cx| Cx::new(c.re, libm::fabs(c.im));
    let (a, b) = (up(p_z[1]), up(p_z[2]));
    let (first, second) = if b.re < a.re || (b.re == a.re && b.im < a.im) {
        (b, a)
    } else {
        (a, b)
    };
    // The pair closest to the unit circle goes last (argmin: the first wins a tie).
    let near = |c: Cx| libm::fabs(1.0 - c.norm());
    let (worst, other) = if near(second) < near(first) {
        (second, first)
    } else {
        (first, second)
    };
    // Its zeros: the double zero nearest to it; a tie goes to z = −1, first in the
    // sorted zero list [−1, −1, 1, 1].
    let zero_last = if Cx::new(1.0, 0.0).sub(worst).norm() < Cx::new(-1.0, 0.0).sub(worst).norm() {
        1.0
    } else {
        -1.0
    };
    // numpy's poly([p, p*]) = [1, -2 Re p, Re² + Im²] (plain products), times the gain.
    let section = |p: Cx, zero: f64, gain: f64| {
        Biquad::from_array([
            gain,
            (-2.0 * zero) * gain,
            gain,
            -2.0 * p.re,
            p.re * p.re + p.im * p.im,
        ])
    };
    let cascade = Cascade {
        sections: [
            section(other, -zero_last, k),
            section(worst, zero_last, 1.0),
        ],
    };

    cascade.validate(BAND)?;
    // Stability triangle |a2| < 1, |a1| < 1 + a2.
    for s in &cascade.sections {
        if !(libm::fabs(s.a2) < 1.0 && libm::fabs(s.a1) < 1.0 + s.a2) {
            return Err(Error::OutOfRange {
                field: BAND,
                expected: "a band whose poles stay inside the unit circle in f64 \
                           (not this narrow, nor this close to 0 or pi/ts rad/s)",
            });
        }
    }
    Ok(cascade)
}

#[cfg(test)]
mod pair_tests {
    use super::*;

    #[test]
    fn the_pair_filter_is_two_filters_bit_for_bit() {
        let c = butter_bandpass(72000.0, 73600.0, 1.6e-5).unwrap();
        let (mut su, mut sx, mut sp) =
            (CascadeState::ZERO, CascadeState::ZERO, PairState::default());
        let mut s = 7u64;
        for t in 0..5000 {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            let x = libm::sin(t as f64 * 1.1646);
            let (yu, nu) = c.filter(&su, u);
            let (yx, nx) = c.filter(&sx, x);
            let (yp, np) = c.filter_pair(&sp, [u, x]);
            assert_eq!(yp[0].to_bits(), yu.to_bits());
            assert_eq!(yp[1].to_bits(), yx.to_bits());
            su = nu;
            sx = nx;
            sp = np;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 1.6e-5;

    /// The reference arithmetic, verbatim.
    fn biquad(c: &[f64; 5], z: &mut [f64; 2], v: f64) -> f64 {
        let y = c[0] * v + z[0];
        z[0] = c[1] * v - c[3] * y + z[1];
        z[1] = c[2] * v - c[4] * y;
        y
    }

    /// Every coefficient within 1e-12 relative of scipy's (none of these is 0).
    fn assert_sos(got: &Cascade<2>, want: &[[f64; 5]; 2]) {
        for (s, w) in got.sections.iter().zip(want) {
            let g = s.to_array();
            for j in 0..5 {
                let d = libm::fabs(g[j] - w[j]);
                assert!(d <= 1e-12 * libm::fabs(w[j]), "{j}: got {g:?}, scipy {w:?}");
            }
        }
    }

    /// |H(e^{jω ts})| of the cascade.
    fn gain(c: &Cascade<2>, omega: f64, ts: f64) -> f64 {
        let z1 = Cx::new(libm::cos(omega * ts), -libm::sin(omega * ts)); // z⁻¹
        let z2 = z1.mul(z1);
        let mut h = Cx::new(1.0, 0.0);
        for s in &c.sections {
            let num = Cx::new(s.b0, 0.0)
                .add(z1.mul(Cx::new(s.b1, 0.0)))
                .add(z2.mul(Cx::new(s.b2, 0.0)));
            let den = Cx::new(1.0, 0.0)
                .add(z1.mul(Cx::new(s.a1, 0.0)))
                .add(z2.mul(Cx::new(s.a2, 0.0)));
            h = h.mul(num.div(den));
        }
        h.norm()
    }

    // Known answers from scipy 1.17.1 (numpy 2.4.6; this design reproduces them bit
    // for bit):
    // scipy.signal.butter(2, [low/(2*np.pi), high/(2*np.pi)], btype="bandpass",
    //                     fs=1/ts, output="sos"), printed with repr.
    const KNOWN: &[(f64, f64, f64, [[f64; 5]; 2])] = &[
        // The project's band: the upper pair is nearer the unit circle.
        (
            72000.0,
            73600.0,
            TS,
            [
                [
                    0.0001609184356694281,
                    0.0003218368713388562,
                    0.0001609184356694281,
                    -0.7662749211028665,
                    0.981991742635016,
                ],
                [1.0, -2.0, 1.0, -0.7992938639592557, 0.9821301071253499],
            ],
        ),
        // Low band: both pairs close to z = 1, the lower one nearest the circle.
        (
            100.0,
            500.0,
            TS,
            [
                [
                    1.0193833338888323e-05,
                    2.0387666677776647e-05,
                    1.0193833338888323e-05,
                    -1.9927703146117202,
                    0.9928201213881503,
                ],
                [1.0, -2.0, 1.0, -1.998153237825216, 0.9981565124998119],
            ],
        ),
        // Wide band, nearly DC to nearly Nyquist.
        (
            100.0,
            190000.0,
            TS,
            [
                [
                    0.929627255289892,
                    1.859254510579784,
                    0.929627255289892,
                    1.856547748085251,
                    0.8661706851735241,
                ],
                [1.0, -2.0, 1.0, -1.997737259071055, 0.9977398163854798],
            ],
        ),
        // Near Nyquist: the upper pair is nearest the circle and takes the zeros at -1.
        (
            190000.0,
            196000.0,
            TS,
            [
                [
                    0.002156095183390057,
                    -0.004312190366780114,
                    0.002156095183390057,
                    1.8711312644951956,
                    0.8798863250063567,
                ],
                [1.0, 2.0, 1.0, 1.9921941947370232, 0.9922286968440844],
            ],
        ),
        // Around a quarter of the sampling rate (pi/(2 ts) = 98175 rad/s).
        (
            98000.0,
            99000.0,
            TS,
            [
                [
                    6.328270316896004e-05,
                    -0.00012656540633792008,
                    6.328270316896004e-05,
                    -0.0009013980792279869,
                    0.9887497215253921,
                ],
                [1.0, 2.0, 1.0, 0.021598919066741343, 0.9887503801574266],
            ],
        ),
        // Another sampling time: 1-2 kHz at 48 kHz.
        (
            6283.185307179586,
            12566.370614359172,
            2.0833333333333333e-05,
            [
                [
                    0.0039161266605473675,
                    0.007832253321094735,
                    0.0039161266605473675,
                    -1.8372329215153742,
                    0.8909782117032502,
                ],
                [1.0, -2.0, 1.0, -1.912826617451726, 0.9326890135261048],
            ],
        ),
    ];

    #[test]
    fn known_answers_from_scipy() {
        for (low, high, ts, want) in KNOWN {
            let c = butter_bandpass(*low, *high, *ts).unwrap();
            assert_sos(&c, want);
        }
    }

    #[test]
    fn prototype_poles_are_numpys() {
        // numpy: -exp(1j*pi*m/4), m = -1, 1 -> (-0.7071067811865476 +/- 0.7071067811865475j).
        assert_eq!(BUTTAP2_RE, -libm::cos(PI / 4.0));
        assert_eq!(BUTTAP2_IM, libm::sin(PI / 4.0));
    }

    #[test]
    fn hypot_is_correctly_rounded_on_known_cases() {
        // Cases where musl's (libm's) hypot is one ulp off glibc's; values from glibc 2.36.
        for (x, y, want) in [
            (-832974357.0806855, -303129152.1368495, 886416133.8949031),
            (
                3.078389175529913e272,
                -1.3309822019706418e269,
                3.0783894632637634e272,
            ),
            (
                -6.486371218539235e-125,
                4.982317782591021e-120,
                4.982317783013244e-120,
            ),
            (
                1.2018726050489948e-07 - 8.5,
                -686603376.9716574,
                686603376.9716574,
            ),
        ] {
            assert_eq!(hypot(x, y), want, "{x} {y}");
        }
        assert_eq!(hypot(3.0, 4.0), 5.0);
        assert_eq!(hypot(0.0, -0.0), 0.0);
        assert_eq!(hypot(f64::NAN, f64::INFINITY), f64::INFINITY);
        assert!(hypot(f64::NAN, 1.0).is_nan());
        assert_eq!(hypot(f64::MAX, f64::MAX), f64::INFINITY);
    }

    #[test]
    fn refuses_bad_inputs() {
        let band = Error::OutOfRange {
            field: "prefilter_band",
            expected: "0 < low < high < pi/ts (rad/s)",
        };
        let nyq = PI / TS;
        for (low, high) in [
            (0.0, 100.0),
            (-1.0, 100.0),
            (100.0, 100.0),
            (200.0, 100.0),
            (72000.0, nyq),
            (72000.0, 2.0 * nyq),
            (-0.0, 1.0),
        ] {
            assert_eq!(butter_bandpass(low, high, TS), Err(band), "{low} {high}");
        }
        for (low, high) in [
            (f64::NAN, 100.0),
            (1.0, f64::NAN),
            (1.0, f64::INFINITY),
            (f64::NEG_INFINITY, 1.0),
        ] {
            assert_eq!(
                butter_bandpass(low, high, TS),
                Err(Error::NonFinite("prefilter_band"))
            );
        }
        for ts in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(
                butter_bandpass(72000.0, 73600.0, ts),
                Err(Error::NonFinite("ts"))
            );
        }
        for ts in [0.0, -0.0, -TS] {
            assert_eq!(
                butter_bandpass(72000.0, 73600.0, ts),
                Err(Error::OutOfRange {
                    field: "ts",
                    expected: "> 0 s"
                })
            );
        }
        // ts so small that 1/ts overflows: Wn rounds to 0.
        assert_eq!(butter_bandpass(1.0, 2.0, 1e-310), Err(band));
        // Bands so narrow and low that a pole rounds onto the unit circle (scipy returns
        // a1 = -1.9999999999999858 = -(1 + a2) for the second: a root at z = 1).
        for (low, high) in [(1e-12, 2e-12), (1e-9, 2e-9)] {
            assert!(matches!(
                butter_bandpass(low, high, TS),
                Err(Error::OutOfRange {
                    field: "prefilter_band",
                    expected,
                }) if expected.contains("unit circle")
            ));
        }
        // Just inside: accepted.
        assert!(butter_bandpass(1e-3, 2e-3, TS).is_ok());
    }

    #[test]
    fn never_panics_and_is_stable_or_refused() {
        let nyq = PI / TS;
        let edges = [
            f64::MIN_POSITIVE,
            1e-300,
            1e-9,
            1e-3,
            1.0,
            100.0,
            72000.0,
            nyq * 0.5,
            nyq * (1.0 - 1e-9),
            nyq * (1.0 - 1e-15),
            nyq,
            f64::MAX,
        ];
        for &low in &edges {
            for &high in &edges {
                for ts in [TS, 1e-300, 1e300, 1.0] {
                    if let Ok(c) = butter_bandpass(low, high, ts) {
                        c.validate("c").unwrap();
                        for s in &c.sections {
                            assert!(libm::fabs(s.a2) < 1.0 && libm::fabs(s.a1) < 1.0 + s.a2);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn biquad_is_the_reference_arithmetic() {
        let c = butter_bandpass(72000.0, 73600.0, TS).unwrap();
        let mut state = CascadeState::<2>::default();
        let mut z = [[0.0; 2]; 2];
        for n in 0..2000 {
            let v = libm::sin(0.37 * n as f64) + 0.1 * (n % 7) as f64;
            let y = c.step(&mut state, v);
            let y0 = biquad(&c.sections[0].to_array(), &mut z[0], v);
            let y1 = biquad(&c.sections[1].to_array(), &mut z[1], y0);
            assert_eq!(y.to_bits(), y1.to_bits());
            assert_eq!(state.0, z);
        }
    }

    #[test]
    fn filter_does_not_mutate_and_step_is_filter_plus_commit() {
        let c = butter_bandpass(72000.0, 73600.0, TS).unwrap();
        let mut a = CascadeState::<2>::ZERO;
        let mut b = CascadeState::<2>::default();
        for n in 0..500 {
            let v = libm::cos(0.9 * n as f64);
            let before = b;
            let (y, next) = c.filter(&b, v);
            assert_eq!(b, before);
            let y_step = c.step(&mut a, v);
            assert_eq!(y.to_bits(), y_step.to_bits());
            b = next;
            assert_eq!(a, b);
        }
    }

    #[test]
    fn identity_and_array_round_trip() {
        let mut s = CascadeState::<3>::default();
        for v in [1.5, -2.0, 0.0, 1e300] {
            assert_eq!(Cascade::<3>::IDENTITY.step(&mut s, v), v);
        }
        assert_eq!(s, CascadeState::ZERO);
        let arr = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(Biquad::from_array(arr).to_array(), arr);
        let mut c = Cascade::<2>::IDENTITY;
        assert_eq!(c.validate("x"), Ok(()));
        c.sections[1].a2 = f64::NAN;
        assert_eq!(c.validate("x"), Err(Error::NonFinite("x")));
    }

    #[test]
    fn gains_dc_nyquist_centre_and_edges() {
        let nyq = PI / TS;
        for (low, high) in [
            (72000.0, 73600.0),
            (100.0, 500.0),
            (1000.0, 150000.0),
            (150000.0, 196000.0),
            (190000.0, 196300.0),
        ] {
            let c = butter_bandpass(low, high, TS).unwrap();
            assert!(gain(&c, 0.0, TS) < 1e-12, "DC {low} {high}");
            assert!(gain(&c, nyq, TS) < 1e-9, "Nyquist {low} {high}");
            // Unity gain at the centre of the prewarped band...
            let t = |w: f64| libm::tan(w * TS / 2.0);
            let centre = 2.0 / TS * libm::atan(libm::sqrt(t(low) * t(high)));
            assert!(
                libm::fabs(gain(&c, centre, TS) - 1.0) < 1e-9,
                "{low} {high}"
            );
            // ...-3 dB at the band edges...
            for edge in [low, high] {
                let g = gain(&c, edge, TS);
                assert!(libm::fabs(g - core::f64::consts::FRAC_1_SQRT_2) < 1e-9);
            }
            // ...and about 1 at sqrt(low high), closer the narrower the band.
            let g = gain(&c, libm::sqrt(low * high), TS);
            assert!(
                g > core::f64::consts::FRAC_1_SQRT_2 && g <= 1.0 + 1e-9,
                "{low} {high} {g}"
            );
        }
        let c = butter_bandpass(72000.0, 73600.0, TS).unwrap();
        assert!(libm::fabs(gain(&c, libm::sqrt(72000.0 * 73600.0), TS) - 1.0) < 1e-4);
    }
}
