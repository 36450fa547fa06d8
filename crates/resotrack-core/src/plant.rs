//! The drive-mass plant of eq. (1) and its exact zero-order-hold discretisation.
//!
//! G(s) = k / ((s²/ωn² + 2ξ s/ωn + 1)(s/k_f + 1)), realised in physical, well-scaled
//! coordinates: s1 = q (the resonator's deflection), s2 = q̇/ωn, s3 = y = x (the
//! instrumented read-out), so that
//!
//! ṡ1 = ωn s2, ṡ2 = −ωn s1 − 2ξωn s2 + k ωn u, ṡ3 = k_f (s1 − s3), x = s3.
//!
//! The zero-order hold is exp([[A, B], [0, 0]] Ts) of the 4×4 augmented matrix,
//! computed by scaling and squaring of its Taylor series; no allocation, no_std.

use crate::error::{finite, Error};
use nalgebra::{SMatrix, SVector};

/// Continuous parameters of eq. (1), SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantParams {
    /// Damping ratio ξ (the paper: 5.9e-6), 0 < ξ < 1/√2.
    pub xi: f64,
    /// Natural frequency ωn in rad/s (the paper: 72788.728866).
    pub omega_n: f64,
    /// Static gain k in V/V (the paper: −5.46e-5).
    pub k: f64,
    /// Instrumentation pole k_f in rad/s (the paper: 5.7e4).
    pub kf: f64,
}

impl PlantParams {
    /// The paper's nominal drive mass at 30 °C.
    pub const PAPER: Self = Self {
        xi: 5.9e-6,
        omega_n: 72788.728866,
        k: -5.46e-5,
        kf: 5.7e4,
    };

    /// Refuses parameters that do not describe a stable, lightly damped resonator.
    pub fn validate(&self) -> Result<(), Error> {
        let xi = finite("xi", self.xi)?;
        if !(xi > 0.0 && xi < core::f64::consts::FRAC_1_SQRT_2) {
            return Err(Error::OutOfRange {
                field: "xi",
                expected: "in (0, 1/sqrt(2))",
            });
        }
        if !(finite("omega_n", self.omega_n)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "omega_n",
                expected: "> 0 rad/s",
            });
        }
        if finite("k", self.k)? == 0.0 {
            return Err(Error::OutOfRange {
                field: "k",
                expected: "nonzero",
            });
        }
        if !(finite("kf", self.kf)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "kf",
                expected: "> 0 rad/s",
            });
        }
        Ok(())
    }

    /// Resonance frequency ω_r = ωn √(1 − 2ξ²) in rad/s.
    pub fn omega_r(&self) -> f64 {
        self.omega_n * libm::sqrt(1.0 - 2.0 * self.xi * self.xi)
    }

    /// The same plant with its resonance moved to `omega_r` (rad/s), ξ, k, k_f kept.
    pub fn with_omega_r(&self, omega_r: f64) -> Self {
        Self {
            omega_n: omega_r / libm::sqrt(1.0 - 2.0 * self.xi * self.xi),
            ..*self
        }
    }

    /// The continuous state space (A, B); C = (0, 0, 1), D = 0.
    pub fn continuous(&self) -> (SMatrix<f64, 3, 3>, SVector<f64, 3>) {
        let w = self.omega_n;
        let a = SMatrix::<f64, 3, 3>::new(
            0.0,
            w,
            0.0,
            -w,
            -2.0 * self.xi * w,
            0.0,
            self.kf,
            0.0,
            -self.kf,
        );
        let b = SVector::<f64, 3>::new(0.0, self.k * w, 0.0);
        (a, b)
    }
}

/// exp(M) of a 4×4 matrix by scaling and squaring of the Taylor series.
pub fn expm4(m: &SMatrix<f64, 4, 4>) -> SMatrix<f64, 4, 4> {
    // 1-norm (max column sum).
    let mut norm = 0.0f64;
    for j in 0..4 {
        let mut s = 0.0;
        for i in 0..4 {
            s += m[(i, j)].abs();
        }
        norm = norm.max(s);
    }
    // Scale to ‖M/2^s‖₁ ≤ 1/8; 18 Taylor terms then leave an error below 1e-35.
    let mut squarings = 0u32;
    let mut scale = 1.0;
    while norm * scale > 0.125 && squarings < 60 {
        scale *= 0.5;
        squarings += 1;
    }
    let a = m * scale;
    let mut term = SMatrix::<f64, 4, 4>::identity();
    let mut sum = term;
    for n in 1..=18 {
        term = term * a * (1.0 / n as f64);
        sum += term;
    }
    for _ in 0..squarings {
        sum = sum * sum;
    }
    sum
}

/// The exact zero-order hold (A_d, B_d) of `params` at sampling time `ts` (s).
pub fn zoh(params: &PlantParams, ts: f64) -> (SMatrix<f64, 3, 3>, SVector<f64, 3>) {
    let (a, b) = params.continuous();
    let mut m = SMatrix::<f64, 4, 4>::zeros();
    for i in 0..3 {
        for j in 0..3 {
            m[(i, j)] = a[(i, j)] * ts;
        }
        m[(i, 3)] = b[i] * ts;
    }
    let e = expm4(&m);
    let ad = e.fixed_view::<3, 3>(0, 0).into_owned();
    let bd = e.fixed_view::<3, 1>(0, 3).into_owned();
    (ad, bd)
}

/// The sampled drive mass: x(t) = s3(t), s(t+1) = A_d s(t) + B_d u(t).
#[derive(Clone, Debug, PartialEq)]
pub struct DrivePlant {
    params: PlantParams,
    ts: f64,
    ad: SMatrix<f64, 3, 3>,
    bd: SVector<f64, 3>,
    s: SVector<f64, 3>,
}

impl DrivePlant {
    /// The plant at rest for `params` sampled every `ts` seconds.
    pub fn new(params: PlantParams, ts: f64) -> Result<Self, Error> {
        params.validate()?;
        if !(finite("ts", ts)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "ts",
                expected: "> 0 s",
            });
        }
        let (ad, bd) = zoh(&params, ts);
        Ok(Self {
            params,
            ts,
            ad,
            bd,
            s: SVector::zeros(),
        })
    }

    /// The continuous parameters in use.
    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// The discrete matrices (A_d, B_d).
    pub fn discrete(&self) -> (&SMatrix<f64, 3, 3>, &SVector<f64, 3>) {
        (&self.ad, &self.bd)
    }

    /// Moves the resonance to `omega_r` (rad/s) and re-discretises. The physical
    /// state (deflection, velocity, read-out) is carried over unchanged.
    pub fn set_omega_r(&mut self, omega_r: f64) -> Result<(), Error> {
        if !(finite("omega_r", omega_r)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "omega_r",
                expected: "> 0 rad/s",
            });
        }
        let new = self.params.with_omega_r(omega_r);
        // s2 = q̇/ωn: keep q̇.
        self.s[1] *= self.params.omega_n / new.omega_n;
        self.params = new;
        let (ad, bd) = zoh(&new, self.ts);
        self.ad = ad;
        self.bd = bd;
        Ok(())
    }

    /// Moves the instrumentation pole to `kf` (rad/s) and re-discretises; the state
    /// is kept.
    pub fn set_extra_pole(&mut self, kf: f64) -> Result<(), Error> {
        let new = PlantParams { kf, ..self.params };
        new.validate()?;
        self.params = new;
        let (ad, bd) = zoh(&new, self.ts);
        self.ad = ad;
        self.bd = bd;
        Ok(())
    }

    /// Moves the damping ratio to `xi` and the static gain to `k` (a temperature
    /// drift), the resonance ω_r kept, and re-discretises; the state is kept. A
    /// refused value (what [`PlantParams::validate`] refuses) changes nothing.
    pub fn set_damping_gain(&mut self, xi: f64, k: f64) -> Result<(), Error> {
        let omega_r = self.params.omega_r();
        let probe = PlantParams {
            xi,
            k,
            ..self.params
        };
        probe.validate()?;
        let new = probe.with_omega_r(omega_r);
        self.s[1] *= self.params.omega_n / new.omega_n;
        self.params = new;
        let (ad, bd) = zoh(&new, self.ts);
        self.ad = ad;
        self.bd = bd;
        Ok(())
    }

    /// The output between samples: y(k Ts + τ) = c·s(k) + g u(k) for 0 ≤ τ ≤ Ts under
    /// the zero-order hold, exactly (the third rows of the ZOH at τ): (c, g).
    pub fn intersample(&self, tau: f64) -> ([f64; 3], f64) {
        let (ad, bd) = zoh(&self.params, tau);
        ([ad[(2, 0)], ad[(2, 1)], ad[(2, 2)]], bd[2])
    }

    /// The sampled response C (zI − A_d)⁻¹ B_d at z = e^{jωTs}, `omega` in rad/s
    /// (the motional path and the read-out pole; no front-end delay or feedthrough).
    pub fn response(&self, omega: f64) -> nalgebra::Complex<f64> {
        use nalgebra::Complex;
        let (s, c) = libm::sincos(omega * self.ts);
        let z = Complex::new(c, s);
        let m = SMatrix::<Complex<f64>, 3, 3>::from_fn(|i, j| {
            let d = if i == j { z } else { Complex::new(0.0, 0.0) };
            d - Complex::new(self.ad[(i, j)], 0.0)
        });
        let b = SVector::<Complex<f64>, 3>::from_fn(|i, _| Complex::new(self.bd[i], 0.0));
        match m.lu().solve(&b) {
            Some(v) => v[2],
            None => Complex::new(f64::NAN, f64::NAN),
        }
    }

    /// The sampling time Ts, s.
    pub fn ts(&self) -> f64 {
        self.ts
    }

    /// The noise-free output x̆(t) in V (depends on u up to t−1 only).
    #[inline]
    pub fn output(&self) -> f64 {
        self.s[2]
    }

    /// Applies u(t) (V) for one sample.
    #[inline]
    pub fn advance(&mut self, u: f64) {
        self.s = self.ad * self.s + self.bd * u;
    }

    /// The state (q, q̇/ωn, y).
    pub fn state(&self) -> &SVector<f64, 3> {
        &self.s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_damping_and_gain_drift_keeps_the_resonance_and_the_state() {
        let mut p = DrivePlant::new(PlantParams::PAPER, crate::TS).unwrap();
        for t in 0..500 {
            p.advance((t as f64 * 1.164).sin());
        }
        let (w, q) = (p.params().omega_r(), p.state()[0]);
        p.set_damping_gain(1.3 * PlantParams::PAPER.xi, 0.9 * PlantParams::PAPER.k)
            .unwrap();
        assert!((p.params().omega_r() - w).abs() < 1e-9 * w);
        assert_eq!(p.state()[0], q);
        assert_eq!(p.params().xi, 1.3 * PlantParams::PAPER.xi);
        // The new ZOH is the one of the new parameters.
        let fresh = DrivePlant::new(*p.params(), crate::TS).unwrap();
        assert_eq!(p.discrete(), fresh.discrete());
    }

    #[test]
    fn a_refused_drift_changes_nothing() {
        let mut p = DrivePlant::new(PlantParams::PAPER, crate::TS).unwrap();
        p.advance(1.0);
        let before = p.clone();
        assert!(p.set_damping_gain(0.0, PlantParams::PAPER.k).is_err());
        assert!(p.set_damping_gain(PlantParams::PAPER.xi, 0.0).is_err());
        assert!(p.set_damping_gain(f64::NAN, PlantParams::PAPER.k).is_err());
        assert_eq!(p, before);
    }

    #[test]
    fn the_response_at_resonance_is_the_continuous_one_through_the_hold() {
        // G_d(e^{jwT}) = G(jw) (1 - e^{-jwT}) / (jwT) up to the hold's images, which are
        // 1e-5 of it at a resonance this sharp.
        use nalgebra::Complex;
        let pp = PlantParams::PAPER;
        let p = DrivePlant::new(pp, crate::TS).unwrap();
        for w in [pp.omega_r(), pp.omega_r() + 2.0, pp.omega_r() - 5.0] {
            let s = Complex::new(0.0, w);
            let wn = pp.omega_n;
            let g = Complex::new(pp.k, 0.0)
                / ((s * s / (wn * wn) + s * (2.0 * pp.xi / wn) + 1.0) * (s / pp.kf + 1.0));
            let (sn, cs) = libm::sincos(w * crate::TS);
            let hold = (Complex::new(1.0, 0.0) - Complex::new(cs, -sn)) / (s * crate::TS);
            let want = g * hold;
            let got = p.response(w);
            let rel = libm::sqrt((got - want).norm_sqr() / want.norm_sqr());
            assert!(rel < 1e-4, "at {w} rad/s: {got} against {want}");
        }
    }
}
