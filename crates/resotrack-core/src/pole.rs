//! Poles of the monic cubic F(z) = z³ + f1 z² + f2 z + f3 of the output-error model:
//! the stability test used as the estimator's guard and the complex-pole solver of eq. (8).

use crate::error::{all_finite, finite, Error};
use nalgebra::Complex;

/// Jury's test: `true` if all three roots of z³ + f1 z² + f2 z + f3 lie strictly
/// inside the unit circle. Six multiplications, no roots computed.
///
/// ```
/// use resotrack_core::pole::is_stable;
/// assert!(is_stable(&[-1.191914, 1.317423, -0.401714]));
/// assert!(!is_stable(&[0.0, 0.0, 1.5]));
/// ```
#[inline]
pub fn is_stable(f: &[f64; 3]) -> bool {
    let [f1, f2, f3] = *f;
    // F(1) > 0, -F(-1) > 0, |f3| < 1, and the second Jury row |1 - f3²| > |f2 - f1 f3|.
    1.0 + f1 + f2 + f3 > 0.0
        && 1.0 - f1 + f2 - f3 > 0.0
        && f3.abs() < 1.0
        && 1.0 - f3 * f3 > (f2 - f1 * f3).abs()
}

/// The nominal complex pole e^{j ω Ts} on the unit circle, a warm start for [`complex_pole`].
#[inline]
pub fn unit_pole(omega: f64, ts: f64) -> Complex<f64> {
    let (s, c) = libm::sincos(omega * ts);
    Complex::new(c, s)
}

#[inline]
fn horner(f: &[f64; 3], z: Complex<f64>) -> (Complex<f64>, Complex<f64>) {
    // F(z) and F'(z) together.
    let [f1, f2, f3] = *f;
    let val = ((z + f1) * z + f2) * z + f3;
    let der = (z * 3.0 + 2.0 * f1) * z + f2;
    (val, der)
}

/// Newton's iteration limit before the closed-form fallback is used.
pub const NEWTON_MAX_ITER: usize = 12;

/// The complex pole of F(z) in the upper half plane (Im p > 0).
///
/// Newton-Raphson warm-started at `z0` (the previous or nominal pole), as the
/// paper does; when Newton does not converge in [`NEWTON_MAX_ITER`] steps or lands
/// on the real axis, the pole comes from the closed-form solution (Cardano for
/// the real root, deflation to a quadratic), polished by one Newton step.
/// Returns [`Error::NoComplexPole`] when F has three real roots.
pub fn complex_pole(f: &[f64; 3], z0: Complex<f64>) -> Result<Complex<f64>, Error> {
    all_finite("theta", f)?;
    finite("z0", z0.re)?;
    finite("z0", z0.im)?;
    let mut z = if z0.im < 0.0 { z0.conj() } else { z0 };
    if z.im > 0.0 {
        for _ in 0..NEWTON_MAX_ITER {
            let (val, der) = horner(f, z);
            if der.norm_sqr() == 0.0 {
                break;
            }
            let dz = val / der;
            z -= dz;
            if !(z.re.is_finite() && z.im.is_finite()) {
                break;
            }
            if dz.norm_sqr() <= 1e-30 * z.norm_sqr().max(1.0) {
                if z.im > 1e-12 * libm::sqrt(z.norm_sqr()) {
                    return Ok(z);
                }
                break;
            }
        }
    }
    closed_form_pole(f)
}

/// The complex pole in the upper half plane from the closed form (no iteration),
/// or [`Error::NoComplexPole`].
pub fn closed_form_pole(f: &[f64; 3]) -> Result<Complex<f64>, Error> {
    all_finite("theta", f)?;
    let r = real_root(f).ok_or(Error::NoComplexPole)?;
    // Deflate: F(z) = (z - r)(z² + c1 z + c0).
    let c1 = f[0] + r;
    let c0 = f[1] + r * c1;
    let disc = 4.0 * c0 - c1 * c1;
    if !(disc > 0.0) {
        return Err(Error::NoComplexPole);
    }
    let mut z = Complex::new(-0.5 * c1, 0.5 * libm::sqrt(disc));
    // One Newton polish on the full cubic removes the deflation's rounding.
    let (val, der) = horner(f, z);
    if der.norm_sqr() > 0.0 {
        let zn = z - val / der;
        if zn.im > 0.0 && zn.re.is_finite() && zn.im.is_finite() {
            z = zn;
        }
    }
    Ok(z)
}

/// The single real root of the cubic when it has one real root and a complex
/// pair (Cardano), `None` when it has three real roots.
pub fn real_root(f: &[f64; 3]) -> Option<f64> {
    let [a, b, c] = *f;
    // z = y - a/3: y³ + p y + q = 0.
    let p = b - a * a / 3.0;
    let q = 2.0 * a * a * a / 27.0 - a * b / 3.0 + c;
    let half_q = 0.5 * q;
    let third_p = p / 3.0;
    let delta = half_q * half_q + third_p * third_p * third_p;
    if !(delta > 0.0) {
        return None;
    }
    let sd = libm::sqrt(delta);
    // Avoid cancellation: take the larger-magnitude cube root and derive the other.
    let s = if half_q >= 0.0 {
        -half_q - sd
    } else {
        -half_q + sd
    };
    let u = libm::cbrt(s);
    let y = if u != 0.0 { u - third_p / u } else { 0.0 };
    let mut z = y - a / 3.0;
    // Two real Newton polishes.
    for _ in 0..2 {
        let val = ((z + a) * z + b) * z + c;
        let der = (3.0 * z + 2.0 * a) * z + b;
        if der != 0.0 {
            let zn = z - val / der;
            if zn.is_finite() {
                z = zn;
            }
        }
    }
    Some(z)
}

/// Damping ratio ξ of a discrete pole `p` (|p| < 1): with s = ln(p)/Ts its
/// continuous counterpart, ξ = −Re(s)/|s| = −ln|p| / √(ln²|p| + arg²(p)); Ts
/// cancels. The paper's drive mode: ξ = 5.9e-6.
pub fn damping(p: Complex<f64>) -> f64 {
    let re = libm::log(libm::hypot(p.re, p.im));
    let im = libm::atan2(p.im, p.re);
    -re / libm::hypot(re, im)
}

/// Resonance frequency ω̂ = arg(p)/Ts of eq. (8) in rad/s, with the pole p used.
///
/// `f` are the denominator coefficients (f1, f2, f3), `ts` the sampling time in s,
/// `z0` the warm start of Newton's iteration.
pub fn resonance_frequency(
    f: &[f64; 3],
    ts: f64,
    z0: Complex<f64>,
) -> Result<(f64, Complex<f64>), Error> {
    if !(finite("ts", ts)? > 0.0) {
        return Err(Error::OutOfRange {
            field: "ts",
            expected: "> 0 s",
        });
    }
    let p = complex_pole(f, z0)?;
    Ok((libm::atan2(p.im, p.re) / ts, p))
}

/// The roots of F(z): one real root and a complex pair, or three real roots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Roots {
    /// A real root and the complex pole with Im p > 0 (its conjugate is the third root).
    RealAndPair(f64, Complex<f64>),
    /// Three real roots.
    ThreeReal([f64; 3]),
}

/// All roots of z³ + f1 z² + f2 z + f3 in closed form (Cardano / Viète).
pub fn roots(f: &[f64; 3]) -> Result<Roots, Error> {
    all_finite("theta", f)?;
    if let Ok(p) = closed_form_pole(f) {
        let r = -f[2] / p.norm_sqr();
        let r = if r.is_finite() {
            r
        } else {
            real_root(f).unwrap_or(0.0)
        };
        return Ok(Roots::RealAndPair(r, p));
    }
    // Three real roots: Viète's trigonometric form of the depressed cubic.
    let [a, b, c] = *f;
    let p = b - a * a / 3.0;
    let q = 2.0 * a * a * a / 27.0 - a * b / 3.0 + c;
    let mut out = [-a / 3.0; 3];
    if p < 0.0 {
        let m = 2.0 * libm::sqrt(-p / 3.0);
        let arg = (3.0 * q / (p * m)).clamp(-1.0, 1.0);
        let phi = libm::acos(arg) / 3.0;
        for (k, o) in out.iter_mut().enumerate() {
            *o += m * libm::cos(phi - 2.0 * core::f64::consts::PI * k as f64 / 3.0);
        }
    }
    Ok(Roots::ThreeReal(out))
}

/// Reflects every root of F on or outside the circle of radius `rho` (< 1) to
/// radius min(1/|z|, rho), keeping its angle, and returns the new (f1, f2, f3):
/// the stability projection used as an alternative to rejecting an update.
pub fn project_stable(f: &[f64; 3], rho: f64) -> Result<[f64; 3], Error> {
    let refl = |m: f64| if m >= rho { (1.0 / m).min(rho) } else { m };
    Ok(match roots(f)? {
        Roots::RealAndPair(r, p) => {
            let rm = r.abs();
            let r = if rm >= rho { r.signum() * refl(rm) } else { r };
            let pm = libm::sqrt(p.norm_sqr());
            let p = if pm >= rho { p * (refl(pm) / pm) } else { p };
            let a1 = -2.0 * p.re;
            let a0 = p.norm_sqr();
            [a1 - r, a0 - r * a1, -r * a0]
        }
        Roots::ThreeReal(z) => {
            let z = z.map(|v| {
                if v.abs() >= rho {
                    v.signum() * refl(v.abs())
                } else {
                    v
                }
            });
            [
                -(z[0] + z[1] + z[2]),
                z[0] * z[1] + z[0] * z[2] + z[1] * z[2],
                -z[0] * z[1] * z[2],
            ]
        }
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn damping_of_a_sampled_continuous_pole_is_its_xi() {
        for &(xi, wn) in &[(5.9e-6, 72788.728866), (1e-3, 1000.0), (0.3, 50000.0)] {
            let ts = 1.6e-5;
            let (re, im) = (-xi * wn * ts, wn * libm::sqrt(1.0 - xi * xi) * ts);
            let m = libm::exp(re);
            let p = Complex::new(m * libm::cos(im), m * libm::sin(im));
            let got = damping(p);
            assert!((got - xi).abs() <= 1e-9 * xi, "{got} vs {xi}");
        }
    }

    use super::*;

    fn poly_from_roots(r: f64, p: Complex<f64>) -> [f64; 3] {
        // (z - r)(z² - 2 Re p z + |p|²)
        let a1 = -2.0 * p.re;
        let a0 = p.norm_sqr();
        [a1 - r, a0 - r * a1, -r * a0]
    }

    #[test]
    fn nominal_pole_from_paper_coefficients() {
        let f = [-1.191914, 1.317423, -0.401714];
        let (w, p) = resonance_frequency(&f, 1.6e-5, unit_pole(72788.728864, 1.6e-5)).unwrap();
        // Rounded coefficients: a few rad/s from the exact 72788.73.
        assert!((w - 72788.7).abs() < 200.0, "{w}");
        assert!(p.norm_sqr() < 1.0);
        assert!(is_stable(&f));
    }

    #[test]
    fn newton_and_closed_form_agree() {
        let p = Complex::new(
            0.99999313 * libm::cos(1.1646),
            0.99999313 * libm::sin(1.1646),
        );
        let f = poly_from_roots(0.4017, p);
        let a = complex_pole(&f, unit_pole(72700.0, 1.6e-5)).unwrap();
        let b = closed_form_pole(&f).unwrap();
        assert!((a - p).norm_sqr() < 1e-24, "{a} {p}");
        assert!((b - p).norm_sqr() < 1e-24, "{b} {p}");
    }

    #[test]
    fn three_real_roots_is_an_error() {
        let f = [
            -(0.1 + 0.2 + 0.3),
            0.1 * 0.2 + 0.1 * 0.3 + 0.2 * 0.3,
            -0.006,
        ];
        assert_eq!(closed_form_pole(&f), Err(Error::NoComplexPole));
        assert_eq!(
            complex_pole(&f, Complex::new(0.3, 0.5)),
            Err(Error::NoComplexPole)
        );
    }

    #[test]
    fn non_finite_is_refused() {
        assert_eq!(
            complex_pole(&[f64::NAN, 0.0, 0.0], Complex::new(0.0, 1.0)),
            Err(Error::NonFinite("theta"))
        );
        assert!(resonance_frequency(&[0.0, 0.0, 0.0], 0.0, Complex::new(0.0, 1.0)).is_err());
    }
}
