//! The phase-locked tracker, the industry's drive loop: a lock-in demodulates u and
//! x at the reference's own phase, the phase of G = X/U says which way and how far
//! the resonance is, and a PI loop moves the reference frequency. No excitation.
//!
//! At resonance a lightly damped mode's phase is its resonance phase φ_r (−90°
//! for the continuous resonator; the zero-order hold, the sample delay and the
//! instrumentation pole move it: φ_r is read from a model, [`model_response`]).
//! Near it, tan(φ − φ_r) ≈ (ω_r − ω)/(ξ ω_r), so the frequency error is the
//! half-power half-width σ = ξ ω_r times tan of the phase error:
//! [`PhaseDetector::resonance`].
//!
//! Demodulation: with u(t−1) demodulated at the phase of t−1 and x(t) at the
//! phase of t, X/U is G(e^{jωTs}) itself, the model's response including its
//! delay (rotating once more by ωTs would bias the phase by 1.16 rad).
//!
//! Not in the paper (its tracker reads the pole of an identified model).

use crate::error::{finite, Error};
use crate::pole::resonance_frequency;
use crate::real::Real;
use nalgebra::Complex;

/// A reading whose |G| is below this share of the model's |G| at resonance is not a
/// measurement of the mode and is refused: 40 rad/s (93 half-widths) from resonance
/// |G| is a hundredth of it, a frozen sensor's about 1e-4 (measured), a dead one's 0.
pub const MIN_GAIN_SHARE: f64 = 1e-3;

/// The phase loop's coefficients (dimensionless, per read-out).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseLoop {
    /// Proportional gain: a frequency step of `kp` σ per radian of phase error, per read-out.
    pub kp: f64,
    /// Integral gain: the frequency rate grows by `ki` σ per radian, per read-out (0: an
    /// integral-only loop on the frequency, which lags a ramp).
    pub ki: f64,
}

impl PhaseLoop {
    /// Refuses gains that are negative, non-finite, or an all-zero loop, naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        if !(finite("phase_kp", self.kp)? >= 0.0) {
            return Err(Error::OutOfRange {
                field: "phase_kp",
                expected: ">= 0 (half-widths per radian per read-out)",
            });
        }
        if !(finite("phase_ki", self.ki)? >= 0.0) {
            return Err(Error::OutOfRange {
                field: "phase_ki",
                expected: ">= 0 (half-widths per radian per read-out)",
            });
        }
        if self.kp == 0.0 && self.ki == 0.0 {
            return Err(Error::OutOfRange {
                field: "phase_kp",
                expected: "> 0 or phase_ki > 0 (a loop that moves)",
            });
        }
        Ok(())
    }
}

/// The acquisition phase: at power-on, and whenever the phase error stays large
/// (the loop found far from resonance), the reference moves at `rate` by Newton
/// steps ω + σ tan(e) with the reference's amplitude held at a fraction, until the
/// phase error stays small; then the normal loop, and the amplitude ramps up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Acquisition {
    /// The rate limit while acquiring, rad/s per s.
    pub rate: f64,
    /// The reference's amplitude while acquiring, a fraction of A_x in (0, 1].
    pub amplitude: f64,
    /// Acquire when |e| > `enter` rad for `blocks` read-outs in a row ...
    pub enter: f64,
    /// ... and lock again when |e| < `leave` rad for `blocks` read-outs in a row.
    pub leave: f64,
    /// Read-outs in a row that decide.
    pub blocks: u32,
    /// After this long without a used reading (a dead or frozen sensor: read-outs
    /// held or refused), s, the reference's ramp goes down to `probe`, so a loop
    /// without a measurement neither sits at the actuator's rail nor pumps the
    /// (now open-loop) resonator, while a sensor that comes back is still seen.
    pub quiet_s: f64,
    /// The reference's amplitude without a measurement, a fraction of A_x in (0, 1].
    pub probe: f64,
    /// The share of the sweep's step kept each time the sweep crosses the resonance,
    /// in (0, 1] (1: a fixed step; [`loop_update`]).
    pub crossing: f64,
}

impl Acquisition {
    /// Refuses settings that cannot run, naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        if !(finite("acquisition_rate", self.rate)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "acquisition_rate",
                expected: "> 0 rad/s per s (or None: no acquisition)",
            });
        }
        let a = finite("acquisition_amplitude", self.amplitude)?;
        if !(a > 0.0 && a <= 1.0) {
            return Err(Error::OutOfRange {
                field: "acquisition_amplitude",
                expected: "in (0, 1] (a fraction of the reference's amplitude)",
            });
        }
        let (enter, leave) = (
            finite("acquisition_enter", self.enter)?,
            finite("acquisition_leave", self.leave)?,
        );
        if !(leave > 0.0 && leave < enter && enter < core::f64::consts::PI) {
            return Err(Error::OutOfRange {
                field: "acquisition_leave",
                expected: "0 < leave < enter < pi rad",
            });
        }
        if self.blocks == 0 {
            return Err(Error::OutOfRange {
                field: "acquisition_blocks",
                expected: ">= 1 read-out",
            });
        }
        let p = finite("acquisition_probe", self.probe)?;
        if !(p > 0.0 && p <= 1.0) {
            return Err(Error::OutOfRange {
                field: "acquisition_probe",
                expected: "in (0, 1] (a fraction of the reference's amplitude)",
            });
        }
        if !(finite("acquisition_quiet_s", self.quiet_s)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "acquisition_quiet_s",
                expected: "> 0 s",
            });
        }
        let c = finite("acquisition_crossing", self.crossing)?;
        if !(c > 0.0 && c <= 1.0) {
            return Err(Error::OutOfRange {
                field: "acquisition_crossing",
                expected: "in (0, 1] (the share of the sweep's step kept at a crossing; 1: none)",
            });
        }
        Ok(())
    }
}

/// The acquisition's mode after one read-out, for any float type: `far` is
/// |e| > enter, `near` is |e| < leave. The mode toggles once the read-outs that ask
/// for it (far while locked, near while acquiring) reach `blocks` in a row; returns
/// (acquiring, streak).
#[inline]
pub fn acquisition_mode(
    acquiring: bool,
    streak: u32,
    blocks: u32,
    far: bool,
    near: bool,
) -> (bool, u32) {
    let switch = if acquiring { near } else { far };
    let streak = if switch { streak + 1 } else { 0 };
    if streak >= blocks {
        (!acquiring, 0)
    } else {
        (acquiring, streak)
    }
}

/// Where the target phase comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// The initial model's phase at its own resonance, fixed.
    Nominal,
    /// The running RPE model's phase at its own resonance, read at each read-out
    /// (the hybrid: the model sees what moves the phase, the phase loop tracks).
    Model,
}

/// The model θ = (b1, b2, b3, f1, f2, f3) at its own resonance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resonance {
    /// The resonance ω_r, rad/s (the complex pole's angle / Ts).
    pub omega: f64,
    /// The half-power half-width σ = ξ ω_r = −ln|p| / Ts, rad/s.
    pub sigma: f64,
    /// The phase of G(e^{jω_r Ts}), rad.
    pub phase: f64,
    /// |G(e^{jω_r Ts})|, V/V.
    pub gain: f64,
    /// The complex pole (a warm start for the next solve).
    pub pole: Complex<f64>,
}

/// The model's frequency response B/F at `omega` (rad/s), with the z-domain
/// model of eq. (6): B = b1 z⁻¹ + b2 z⁻² + b3 z⁻³, F = 1 + f1 z⁻¹ + f2 z⁻² + f3 z⁻³.
pub fn frequency_response(theta: &[f64; 6], omega: f64, ts: f64) -> Complex<f64> {
    let (s, c) = libm::sincos(omega * ts);
    let zi = Complex::new(c, -s); // z⁻¹
    let [b1, b2, b3, f1, f2, f3] = *theta;
    let b = ((zi * b3 + b2) * zi + b1) * zi;
    let f = ((zi * f3 + f2) * zi + f1) * zi + 1.0;
    b / f
}

/// The model at its own resonance: pole (warm-started at `z0`), half-width, phase
/// and gain. Refuses a model without a complex pole, or one outside the unit circle.
pub fn model_response(theta: &[f64; 6], ts: f64, z0: Complex<f64>) -> Result<Resonance, Error> {
    let f = [theta[3], theta[4], theta[5]];
    let (omega, pole) = resonance_frequency(&f, ts, z0)?;
    let r = libm::sqrt(pole.norm_sqr());
    if !(r < 1.0) {
        return Err(Error::OutOfRange {
            field: "theta",
            expected: "a complex pole inside the unit circle",
        });
    }
    let g = frequency_response(theta, omega, ts);
    Ok(Resonance {
        omega,
        sigma: -libm::log(r) / ts,
        phase: libm::atan2(g.im, g.re),
        gain: libm::sqrt(g.norm_sqr()),
        pole,
    })
}

/// Wraps an angle to [−π, π) (defined in [`crate::trig`], below [`crate::real`]).
pub use crate::trig::wrap;

/// The lock-in: sums of x(t) e^{−jφ(t)} and u(t−1) e^{−jφ(t−1)} over one read-out
/// period (a boxcar low-pass; 10 ms hold 116 periods of 11.6 kHz, so the 2ω
/// residue is below 1e-3 of the tone).
///
/// The carrier e^{−jφ(t)} is rotated by e^{−jωTs} each sample (one complex
/// multiplication instead of a sine and a cosine) and re-synchronised to the
/// reference's exact phase at every read-out ([`PhaseDetector::sync`]), so its
/// rounding never builds up beyond one period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseDetector {
    x: Complex<f64>,
    u: Complex<f64>,
    /// e^{−jφ(t−1)}: the last sample's carrier (for u(t−1)), and e^{−jωTs}.
    carrier: Complex<f64>,
    rotation: Complex<f64>,
    /// Samples summed in this period, and samples held (not summed) so far.
    summed: u64,
    held_total: u64,
}

impl PhaseDetector {
    /// A detector at rest for a reference starting at phase 0 and frequency
    /// `omega` (rad/s), sampled every `ts` s.
    pub fn new(omega: f64, ts: f64) -> Self {
        let mut d = Self {
            x: Complex::new(0.0, 0.0),
            u: Complex::new(0.0, 0.0),
            carrier: Complex::new(1.0, 0.0),
            rotation: Complex::new(1.0, 0.0),
            summed: 0,
            held_total: 0,
        };
        d.sync(0.0, omega, ts);
        d
    }

    /// Re-synchronises the carrier to the reference's `phase` now (rad) and its
    /// frequency from the next sample on, `omega` (rad/s).
    pub fn sync(&mut self, phase: f64, omega: f64, ts: f64) {
        let (s, c) = libm::sincos(phase);
        self.carrier = Complex::new(c, -s);
        let (s, c) = libm::sincos(omega * ts);
        self.rotation = Complex::new(c, -s);
    }

    /// Adds one sample: u(t−1) and x(t) in V; a held sample (`learn` false) is not
    /// summed but the carrier moves on.
    #[inline(always)]
    pub fn add(&mut self, u_prev: f64, x: f64, learn: bool) {
        let prev = self.carrier;
        let carrier = prev * self.rotation;
        if learn {
            self.x += carrier * x;
            self.u += prev * u_prev;
            self.summed += 1;
        } else {
            self.held_total += 1;
        }
        self.carrier = carrier;
    }

    /// Samples not summed so far (held by the sensor guard).
    pub fn held(&self) -> u64 {
        self.held_total
    }

    /// The measured G = X/U of this period, and starts the next. None when nothing
    /// was summed or U is zero (no actuation at the reference's frequency).
    pub fn take(&mut self) -> Option<Complex<f64>> {
        let (x, u, n) = (self.x, self.u, self.summed);
        self.x = Complex::new(0.0, 0.0);
        self.u = Complex::new(0.0, 0.0);
        self.summed = 0;
        let g = x / u;
        (n > 0 && g.re.is_finite() && g.im.is_finite() && g.norm_sqr() > 0.0).then_some(g)
    }

    /// The resonance the measured `g` at `omega` (rad/s) points at, for a mode of
    /// half-width `sigma` (rad/s) and resonance phase `phase` (rad): ω + σ tan(φ − φ_r),
    /// with the phase error (rad).
    #[inline]
    pub fn resonance(g: Complex<f64>, omega: f64, sigma: f64, phase: f64) -> (f64, f64) {
        resonance_of((g.re, g.im), omega, sigma, phase)
    }
}

/// [`PhaseDetector::resonance`] for any float type, `g` as (re, im): the phase
/// error e = φ − φ_r wrapped to [−π, π) and ω + σ tan(e), tan saturated beyond
/// ±1.4 rad (far from resonance the loop moves at its rate limit).
#[inline]
pub fn resonance_of<F: Real>(g: (F, F), omega: F, sigma: F, phase: F) -> (F, F) {
    let e = (F::atan2(g.1, g.0) - phase).wrap_phase();
    (omega + sigma * e.tan_saturated(), e)
}

/// The phase loop's running state, in the tracker's float type: the integral (a
/// frequency step per read-out, rad/s), the last phase error (rad) and measured
/// |G| (V/V), the acquisition's mode and streak ([`acquisition_mode`]), and the
/// share of the acquisition's step the sweep is allowed now ([`loop_update`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopState<F> {
    /// rad/s per read-out.
    pub integral: F,
    /// rad.
    pub error: F,
    /// V/V.
    pub gain: F,
    /// True while acquiring.
    pub acquiring: bool,
    /// Read-outs in a row that ask for the other mode.
    pub streak: u32,
    /// The acquisition's step now, a share of its full step in (0, 1]: 1 on entering
    /// the acquisition, times the crossing share each time the sweep crosses the resonance.
    pub sweep: F,
    /// Read-outs in a row, while acquiring, whose phase error had the sign of the last.
    pub run: u32,
}

impl<F: Real> LoopState<F> {
    /// At rest: no integral, no error, the model's `gain`; acquiring if `acquiring`
    /// (at the acquisition's full step).
    pub fn new(gain: F, acquiring: bool) -> Self {
        Self {
            integral: F::ZERO,
            error: F::ZERO,
            gain,
            acquiring,
            streak: 0,
            sweep: F::ONE,
            run: 0,
        }
    }
}

/// The read-outs of one sign in a row that make the next reading of the other sign a
/// crossing ([`loop_update`]): a single reading of the other sign between (noise, or the
/// drive loop's start-up) is not one.
pub const CROSSING_RUN: u32 = 2;

/// The acquisition's thresholds in the tracker's float type: |e| above `enter`
/// rad, below `leave` rad, for `blocks` read-outs in a row ([`Acquisition`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Thresholds<F> {
    /// rad.
    pub enter: F,
    /// rad.
    pub leave: F,
    /// Read-outs.
    pub blocks: u32,
    /// The share of the sweep's step kept at a crossing ([`Acquisition::crossing`]).
    pub crossing: F,
}

/// The phase loop's coefficients at one read-out, in the tracker's float type.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopCoefficients<F> {
    /// Gains per read-out ([`PhaseLoop`]).
    pub kp: F,
    /// See `kp`.
    pub ki: F,
    /// The target: half-width (rad/s), resonance phase (rad) and |G| (V/V) of the
    /// model at resonance.
    pub sigma: F,
    /// See `sigma`.
    pub phase: F,
    /// See `sigma`.
    pub gain: F,
    /// The acquisition (None: none).
    pub acquisition: Option<Thresholds<F>>,
}

/// One read-out of the phase loop, for the float64 and the float32 trackers alike
/// ([`PhaseLock::update`]): from the measured `g` = X/U as (re, im) at the reference's
/// `omega` (rad/s; the float32 tracker passes offsets from its omega_start), the
/// proposed next reference frequency, the resonance it points at and the largest
/// step allowed now: `max_step` while locked, while acquiring `acquire_step` times
/// the sweep's share (`LoopState::sweep`; at least `max_step`, or `acquire_step` if smaller). The integral is
/// bounded by `max_step` and cleared while acquiring. A reading below
/// [`MIN_GAIN_SHARE`] of the model's gain is refused (None) and changes nothing.
///
/// The sweep's share is 1 on entering the acquisition and is multiplied by the
/// acquisition's `crossing` share whenever, while acquiring, a phase error has the
/// other sign than the [`CROSSING_RUN`] read-outs before it (the sweep crossed the
/// resonance). The phase read through the
/// drive loop lags the reference's frequency by the loop's settling (a few
/// read-outs on a designed controller at Q 20,000), and a sweep at a fixed step
/// then circles the resonance with that lag times the step (measured: ±1.3
/// half-widths, phase errors up to 0.95 rad, never below the leave threshold);
/// shrinking the step at each crossing (a bisection at 0.5) shrinks that circle
/// until the loop locks. A crossing share of 1 is the fixed step.
#[inline]
pub fn loop_update<F: Real>(
    st: &mut LoopState<F>,
    c: &LoopCoefficients<F>,
    g: (F, F),
    omega: F,
    max_step: F,
    acquire_step: F,
) -> Option<(F, F, F)> {
    let floor = F::of(MIN_GAIN_SHARE) * c.gain;
    let g2 = g.0 * g.0 + g.1 * g.1;
    if !(g2 >= floor * floor) {
        return None;
    }
    let (w_hat, e) = resonance_of(g, omega, c.sigma, c.phase);
    let previous = st.error;
    st.error = e;
    st.gain = g2.sqrt();
    if let Some(a) = c.acquisition {
        let was_acquiring = st.acquiring;
        (st.acquiring, st.streak) = acquisition_mode(
            st.acquiring,
            st.streak,
            a.blocks,
            e.abs() > a.enter,
            e.abs() < a.leave,
        );
        if st.acquiring {
            st.integral = F::ZERO;
            if !was_acquiring {
                (st.sweep, st.run) = (F::ONE, 0);
            } else if previous * e < F::ZERO {
                if st.run >= CROSSING_RUN {
                    st.sweep = st.sweep * a.crossing;
                }
                st.run = 1;
            } else {
                st.run = st.run.saturating_add(1);
            }
            let least = if max_step < acquire_step {
                max_step
            } else {
                acquire_step
            };
            return Some((w_hat, w_hat, (acquire_step * st.sweep).max(least)));
        }
    }
    st.integral = (st.integral + c.ki * c.sigma * e).bound(-max_step, max_step);
    Some((omega + c.kp * c.sigma * e + st.integral, w_hat, max_step))
}

/// The phase loop's state: the integral (a frequency step per read-out, rad/s),
/// the target (phase and half-width of the model at resonance), and the last
/// phase error and gain seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseLock {
    cfg: PhaseLoop,
    target: Target,
    /// The model at its resonance the loop aims at.
    resonance: Resonance,
    /// The integral, the last phase error and |G|, the acquisition's mode.
    state: LoopState<f64>,
    acquisition: Option<Acquisition>,
    /// The hybrid's state: the initial model's phase, the running model's first
    /// phase and its low-passed change since, and the pole warm start.
    nominal_phase: f64,
    model_phase0: Option<f64>,
    model_phase: f64,
    model_pole: Complex<f64>,
}

/// The hybrid's low-pass of the model's phase per read-out (1/1000: 10 s at 10 ms).
pub const HYBRID_SMOOTHING: f64 = 1e-3;

impl PhaseLock {
    /// A loop at rest aiming at `resonance` (from the initial model).
    /// With an `acquisition`, the loop starts acquiring.
    pub fn new(
        cfg: PhaseLoop,
        target: Target,
        resonance: Resonance,
        acquisition: Option<Acquisition>,
    ) -> Result<Self, Error> {
        cfg.validate()?;
        if let Some(a) = &acquisition {
            a.validate()?;
        }
        finite("phase_target", resonance.phase)?;
        if !(finite("sigma", resonance.sigma)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "theta0",
                expected: "a damped complex pole (half-width > 0)",
            });
        }
        Ok(Self {
            cfg,
            target,
            resonance,
            state: LoopState::new(resonance.gain, acquisition.is_some()),
            acquisition,
            nominal_phase: resonance.phase,
            model_phase0: None,
            model_phase: 0.0,
            model_pole: resonance.pole,
        })
    }

    /// True while acquiring.
    #[inline]
    pub fn acquiring(&self) -> bool {
        self.state.acquiring
    }
    /// The acquisition's settings (None: none).
    pub fn acquisition(&self) -> Option<&Acquisition> {
        self.acquisition.as_ref()
    }

    /// Where the target comes from.
    pub fn target(&self) -> Target {
        self.target
    }
    /// The model at resonance the loop aims at (for the hybrid, the last good reading).
    pub fn resonance(&self) -> &Resonance {
        &self.resonance
    }
    /// The last phase error, rad.
    pub fn error(&self) -> f64 {
        self.state.error
    }
    /// The last measured |G| at the reference's frequency, V/V.
    pub fn gain(&self) -> f64 {
        self.state.gain
    }

    /// The hybrid's new target: the model's resonance when it is a usable reading
    /// (a damped complex pole inside `interval`), else the last one is kept.
    pub fn retarget(&mut self, theta: &[f64; 6], ts: f64, interval: Option<(f64, f64)>) {
        if let Ok(r) = model_response(theta, ts, self.model_pole) {
            let inside = interval.is_none_or(|(lo, hi)| r.omega >= lo && r.omega <= hi);
            if inside && r.sigma > 0.0 && r.phase.is_finite() {
                self.model_pole = r.pole;
                // The model's phase at its resonance, low-passed (its noise per read-out
                // is far above the drift it is there to see); the target moves by its
                // change since the first reading, so the model's own bias cancels.
                let first = *self.model_phase0.get_or_insert(r.phase);
                self.model_phase += HYBRID_SMOOTHING * (wrap(r.phase - first) - self.model_phase);
                self.resonance.phase = self.nominal_phase + self.model_phase;
            }
        }
    }

    /// One read-out: from the measured `g` at the reference's `omega` (rad/s), the
    /// proposed next reference frequency (rad/s), the resonance it points at
    /// (rad/s), and the largest step allowed now (rad/s): `max_step` (the rate
    /// limit per read-out) while locked, the acquisition's `acquire_step` while
    /// acquiring. The integral is bounded by `max_step`, so it does not wind up
    /// while the reference is rate-limited, and is cleared while acquiring.
    /// A reading below [`MIN_GAIN_SHARE`] of the model's gain is refused (None) and
    /// changes nothing.
    #[inline]
    pub fn update(
        &mut self,
        g: Complex<f64>,
        omega: f64,
        max_step: f64,
        acquire_step: f64,
    ) -> Option<(f64, f64, f64)> {
        let Resonance {
            sigma, phase, gain, ..
        } = self.resonance;
        let c = LoopCoefficients {
            kp: self.cfg.kp,
            ki: self.cfg.ki,
            sigma,
            phase,
            gain,
            acquisition: self.acquisition.map(|a| Thresholds {
                enter: a.enter,
                leave: a.leave,
                blocks: a.blocks,
                crossing: a.crossing,
            }),
        };
        loop_update(
            &mut self.state,
            &c,
            (g.re, g.im),
            omega,
            max_step,
            acquire_step,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{OMEGA_R_NOMINAL, TS};

    /// A model with its complex pole at ω0 (rad/s) with half-width σ (rad/s), a real
    /// pole at 0.4 and a few-sample numerator (the shape of the drive mass's ZOH).
    fn model(omega0: f64, sigma: f64) -> [f64; 6] {
        let r = libm::exp(-sigma * TS);
        let c = libm::cos(omega0 * TS);
        let q = 0.4;
        [
            1e-4,
            2e-4,
            5e-5,
            -2.0 * r * c - q,
            r * r + 2.0 * q * r * c,
            -q * r * r,
        ]
    }

    #[test]
    fn model_resonance_is_the_pole() {
        let th = model(OMEGA_R_NOMINAL, 0.43);
        let r = model_response(&th, TS, crate::pole::unit_pole(OMEGA_R_NOMINAL, TS)).unwrap();
        assert!((r.omega - OMEGA_R_NOMINAL).abs() < 1e-6, "{}", r.omega);
        assert!((r.sigma - 0.43).abs() < 1e-6, "{}", r.sigma);
        assert!(r.phase.is_finite() && r.gain > 0.0);
        // Outside the unit circle: refused.
        assert!(model_response(&model(OMEGA_R_NOMINAL, -0.43), TS, r.pole).is_err());
    }

    #[test]
    fn detector_reads_the_resonance_of_a_pure_tone() {
        // x = G u in steady state for a tone at ω near resonance: the detector
        // demodulating u(t−1) at φ(t−1) and x(t) at φ(t) points back at ω_r.
        let th = model(OMEGA_R_NOMINAL, 0.43);
        let r = model_response(&th, TS, crate::pole::unit_pole(OMEGA_R_NOMINAL, TS)).unwrap();
        for dw in [-0.3, -0.05, 0.0, 0.1, 0.4] {
            let w = r.omega + dw;
            let g = frequency_response(&th, w, TS);
            let mut d = PhaseDetector::new(w, TS);
            let mut u_prev = 0.0;
            for t in 1..626u64 {
                let ph = w * TS * t as f64;
                let u = libm::cos(ph + 0.3);
                let x = libm::sqrt(g.norm_sqr()) * libm::cos(ph + 0.3 + libm::atan2(g.im, g.re));
                d.add(u_prev, x, t > 1);
                u_prev = u;
            }
            let gm = d.take().unwrap();
            let (w_hat, e) = PhaseDetector::resonance(gm, w, r.sigma, r.phase);
            assert!(
                (w_hat - r.omega).abs() < 2e-3 + 0.02 * dw.abs(),
                "dw {dw}: {w_hat} vs {} (e {e})",
                r.omega
            );
            assert_eq!(d.held(), 1);
        }
    }

    #[test]
    fn loop_moves_towards_the_resonance_and_bounds_its_integral() {
        let th = model(OMEGA_R_NOMINAL, 0.43);
        let r = model_response(&th, TS, crate::pole::unit_pole(OMEGA_R_NOMINAL, TS)).unwrap();
        let mut pl =
            PhaseLock::new(PhaseLoop { kp: 0.1, ki: 0.01 }, Target::Nominal, r, None).unwrap();
        for dw in [-0.5, 0.5] {
            let w = r.omega + dw;
            let (next, w_hat, _) = pl
                .update(frequency_response(&th, w, TS), w, 0.01, 1.0)
                .unwrap();
            assert!((next - w) * dw < 0.0, "moves towards ω_r: {next} from {w}");
            assert!((w_hat - r.omega).abs() < 0.01, "{w_hat}");
        }
        for _ in 0..1000 {
            pl.update(
                frequency_response(&th, r.omega - 2.0, TS),
                r.omega - 2.0,
                0.01,
                1.0,
            );
        }
        assert!(pl.state.integral.abs() <= 0.01);
    }

    #[test]
    fn acquisition_enters_far_and_leaves_near() {
        let th = model(OMEGA_R_NOMINAL, 0.43);
        let r = model_response(&th, TS, crate::pole::unit_pole(OMEGA_R_NOMINAL, TS)).unwrap();
        let a = Acquisition {
            rate: 50.0,
            amplitude: 0.1,
            enter: 1.2,
            leave: 0.5,
            blocks: 3,
            quiet_s: 2.0,
            probe: 0.01,
            crossing: 1.0,
        };
        let mut pl = PhaseLock::new(
            PhaseLoop { kp: 0.1, ki: 0.002 },
            Target::Nominal,
            r,
            Some(a),
        )
        .unwrap();
        assert!(pl.acquiring());
        // Near resonance for three read-outs: locked, the normal step.
        for i in 0..3 {
            let (_, _, step) = pl
                .update(
                    frequency_response(&th, r.omega + 0.01, TS),
                    r.omega + 0.01,
                    0.01,
                    0.5,
                )
                .unwrap();
            assert_eq!(step, if i < 2 { 0.5 } else { 0.01 });
        }
        assert!(!pl.acquiring());
        // Far off (20 half-widths) for three read-outs: acquiring, Newton steps towards ω_r.
        let w = r.omega - 20.0 * 0.43;
        for _ in 0..3 {
            pl.update(frequency_response(&th, w, TS), w, 0.01, 0.5);
        }
        assert!(pl.acquiring());
        let (next, _, step) = pl
            .update(frequency_response(&th, w, TS), w, 0.01, 0.5)
            .unwrap();
        assert!(next > w + 1.0 && step == 0.5, "{next}");
        // A reading with a thousandth of the model's gain (a frozen sensor) is refused.
        let before = pl;
        let g = frequency_response(&th, w, TS) * 1e-4;
        assert!(pl.update(g, w, 0.01, 0.5).is_none());
        assert_eq!(pl, before);
        assert!(Acquisition { leave: 1.3, ..a }.validate().is_err());
        assert!(Acquisition {
            amplitude: 0.0,
            ..a
        }
        .validate()
        .is_err());
    }

    /// Acquires from 20 half-widths below through a drive loop whose reading is the
    /// response at the reference's frequency `lag` read-outs ago; (still acquiring,
    /// |ω − ω_r| in half-widths) after `n` read-outs.
    fn acquire_through_a_lag(crossing: f64, lag: usize, n: usize) -> (bool, f64) {
        let sigma = 0.43;
        let th = model(OMEGA_R_NOMINAL, sigma);
        let r = model_response(&th, TS, crate::pole::unit_pole(OMEGA_R_NOMINAL, TS)).unwrap();
        let a = Acquisition {
            crossing,
            ..crate::presets::ACQUISITION
        };
        let mut pl = PhaseLock::new(PHASE_LOOP_TEST, Target::Nominal, r, Some(a)).unwrap();
        let mut w = vec![r.omega - 20.0 * sigma; lag + 1];
        let (acquire_step, max_step) = (0.47 * sigma, 0.01 * sigma);
        for _ in 0..n {
            let now = *w.last().unwrap();
            let seen = w[w.len() - 1 - lag];
            let (next, _, step) = pl
                .update(
                    frequency_response(&th, seen, TS),
                    now,
                    max_step,
                    acquire_step,
                )
                .unwrap();
            w.push(now + (next - now).clamp(-step, step));
        }
        (pl.acquiring(), (w.last().unwrap() - r.omega).abs() / sigma)
    }

    const PHASE_LOOP_TEST: PhaseLoop = crate::presets::PHASE_LOOP;

    #[test]
    fn a_bisecting_sweep_locks_through_a_lagging_drive_loop_where_a_fixed_step_circles() {
        // A reading one read-out old: the fixed step locks (the paper's drive loop).
        let (acquiring, err) = acquire_through_a_lag(1.0, 1, 400);
        assert!(!acquiring && err < 0.05, "{err}");
        // Three read-outs old (lab12k's designed loop): the fixed step circles the
        // resonance for good, the bisection locks.
        let (acquiring, err) = acquire_through_a_lag(1.0, 3, 2000);
        assert!(acquiring && err > 0.3, "{err}");
        let (acquiring, err) = acquire_through_a_lag(crate::presets::BISECTION, 3, 400);
        assert!(!acquiring && err < 0.05, "{err}");
        // A crossing share outside (0, 1] is refused, naming it.
        for c in [0.0, 1.5, f64::NAN] {
            let a = Acquisition {
                crossing: c,
                ..crate::presets::ACQUISITION
            };
            assert!(
                matches!(
                    a.validate(),
                    Err(Error::OutOfRange {
                        field: "acquisition_crossing",
                        ..
                    }) | Err(Error::NonFinite("acquisition_crossing"))
                ),
                "{c}"
            );
        }
    }

    #[test]
    fn wrap_is_in_range() {
        for a in [-10.0, -3.2, -3.14159, 0.0, 3.14159, 3.2, 10.0, 100.0] {
            let w = wrap(a);
            assert!((-core::f64::consts::PI..core::f64::consts::PI).contains(&w));
            assert!((libm::sin(w) - libm::sin(a)).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_gains_refused() {
        assert!(PhaseLoop { kp: -1.0, ki: 0.0 }.validate().is_err());
        assert!(PhaseLoop { kp: 0.0, ki: 0.0 }.validate().is_err());
        assert!(PhaseLoop {
            kp: f64::NAN,
            ki: 0.0
        }
        .validate()
        .is_err());
        assert!(PhaseLoop { kp: 0.1, ki: 0.0 }.validate().is_ok());
    }
}

/// Snapshots ([`crate::snapshot`]): the detector's sums, carrier and counts.
impl PhaseDetector {
    /// Writes the state as words.
    pub fn save(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::put_f64s;
        for c in [self.x, self.u, self.carrier, self.rotation] {
            put_f64s(out, [c.re, c.im].iter());
        }
        out(self.summed);
        out(self.held_total);
    }
    /// Reads what [`PhaseDetector::save`] wrote.
    pub fn restore(r: &mut crate::snapshot::Reader<'_>) -> Result<Self, Error> {
        let mut c = [Complex::new(0.0, 0.0); 4];
        for v in c.iter_mut() {
            *v = Complex::new(r.f64()?, r.f64()?);
        }
        Ok(Self {
            x: c[0],
            u: c[1],
            carrier: c[2],
            rotation: c[3],
            summed: r.word()?,
            held_total: r.word()?,
        })
    }
}

/// Snapshots ([`crate::snapshot`]): the loop's state and the hybrid's; the
/// loop's settings, target and resonance are the configuration's.
impl PhaseLock {
    /// Writes the state (not the configuration) as words.
    pub fn save_state(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::{put_f64, put_opt_f64};
        put_f64(out, self.state.integral);
        put_f64(out, self.state.error);
        put_f64(out, self.state.gain);
        out(self.state.acquiring as u64);
        out(self.state.streak as u64);
        put_f64(out, self.state.sweep);
        out(self.state.run as u64);
        put_f64(out, self.nominal_phase);
        put_opt_f64(out, self.model_phase0);
        put_f64(out, self.model_phase);
        put_f64(out, self.model_pole.re);
        put_f64(out, self.model_pole.im);
    }
    /// Reads what [`PhaseLock::save_state`] wrote onto a loop of the same
    /// configuration.
    pub fn restore_state(&mut self, r: &mut crate::snapshot::Reader<'_>) -> Result<(), Error> {
        let integral = r.f64()?;
        let error = r.f64()?;
        let gain = r.f64()?;
        let acquiring = r.bool()?;
        let streak = u32::try_from(r.word()?).map_err(|_| crate::snapshot::BAD_SNAPSHOT)?;
        let sweep = r.f64()?;
        if !(sweep > 0.0 && sweep <= 1.0) {
            return Err(crate::snapshot::BAD_SNAPSHOT);
        }
        let run = u32::try_from(r.word()?).map_err(|_| crate::snapshot::BAD_SNAPSHOT)?;
        let nominal_phase = r.f64()?;
        let model_phase0 = r.opt_f64()?;
        let model_phase = r.f64()?;
        let model_pole = Complex::new(r.f64()?, r.f64()?);
        self.state = LoopState {
            integral,
            error,
            gain,
            acquiring,
            streak,
            sweep,
            run,
        };
        self.nominal_phase = nominal_phase;
        self.model_phase0 = model_phase0;
        self.model_phase = model_phase;
        self.model_pole = model_pole;
        Ok(())
    }
}
