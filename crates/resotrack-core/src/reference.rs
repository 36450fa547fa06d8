//! The sinusoidal reference of eq. (9): x_ref(t) = A(t) sin(Σ_{τ≤t} ω̂(τ) Ts),
//! the phase accumulated from the frequency in use and wrapped to [−π, π) so that
//! hours of running lose no precision, the amplitude ramped from 0 to A_x.

use core::f64::consts::PI;

/// Shape of the amplitude ramp from 0 to A_x.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ramp {
    /// A(t) = A_x · t / T (the paper's "progressively increased").
    Linear,
    /// A(t) = A_x · (1 − cos(π t / T)) / 2: no kink at either end, so no start-up transient.
    RaisedCosine,
}

/// The reference's coefficients.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceConfig {
    /// A_x in V (≥ 0; the paper: 0.5).
    pub amplitude: f64,
    /// Length of the amplitude ramp from 0, samples (the paper: 4 s).
    pub ramp_samples: u64,
    /// Shape of the ramp.
    pub ramp: Ramp,
}

impl Ramp {
    /// The ramp's level at progress `s` in [0, 1] (0 to 1).
    #[inline]
    pub fn at(self, s: f64) -> f64 {
        match self {
            Ramp::Linear => s,
            Ramp::RaisedCosine => 0.5 * (1.0 - libm::cos(PI * s)),
        }
    }

    /// The progress at which the ramp's level is `level` in [0, 1].
    pub fn progress_at(self, level: f64) -> f64 {
        match self {
            Ramp::Linear => level,
            Ramp::RaisedCosine => libm::acos(1.0 - 2.0 * level) / PI,
        }
    }
}

impl ReferenceConfig {
    /// The reference from the bench's physical settings: amplitude `amplitude` V
    /// reached after a ramp of `ramp_s` s of shape `ramp`, sampled every `ts` s (the
    /// one construction, for the float32 tracker and both bindings). Refuses a
    /// non-finite or non-positive `ts`, then a bad `ramp_s` or amplitude, naming
    /// the field.
    pub fn from_physical(
        amplitude: f64,
        ramp_s: f64,
        ramp: Ramp,
        ts: f64,
    ) -> Result<Self, crate::Error> {
        if !(crate::error::finite("ts", ts)? > 0.0) {
            return Err(crate::Error::OutOfRange {
                field: "ts",
                expected: "> 0 s",
            });
        }
        let r = Self {
            amplitude,
            ramp_samples: crate::tracker::samples("ramp_s", ramp_s, ts)?,
            ramp,
        };
        r.validate()?;
        Ok(r)
    }

    /// Refuses a negative or non-finite amplitude, naming the field.
    pub fn validate(&self) -> Result<(), crate::Error> {
        if !(crate::error::finite("amplitude", self.amplitude)? >= 0.0) {
            return Err(crate::Error::OutOfRange {
                field: "amplitude",
                expected: ">= 0 V",
            });
        }
        Ok(())
    }
}

/// The reference generator: amplitude `amplitude` in V reached after `ramp_samples`.
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    amplitude: f64,
    ramp_samples: u64,
    ramp: Ramp,
    phase: f64,
    t: u64,
}

impl Reference {
    /// A reference of amplitude A_x = `amplitude` (V) ramped over `ramp_samples` samples.
    pub const fn new(amplitude: f64, ramp_samples: u64, ramp: Ramp) -> Self {
        Self {
            amplitude,
            ramp_samples,
            ramp,
            phase: 0.0,
            t: 0,
        }
    }

    /// The amplitude at sample `t` (V).
    #[inline]
    pub fn amplitude_at(&self, t: u64) -> f64 {
        if t >= self.ramp_samples {
            return self.amplitude;
        }
        self.amplitude * self.ramp.at(t as f64 / self.ramp_samples as f64)
    }

    /// A reference at rest with the coefficients `cfg`.
    pub const fn from_config(cfg: &ReferenceConfig) -> Self {
        Self::new(cfg.amplitude, cfg.ramp_samples, cfg.ramp)
    }

    /// Advances the phase by ω·Ts (ω in rad/s, Ts in s) and returns x_ref(t) in V.
    #[inline(always)]
    pub fn next(&mut self, omega: f64, ts: f64) -> f64 {
        let mut ph = self.phase + omega * ts;
        if ph >= PI {
            ph -= 2.0 * PI;
        } else if ph < -PI {
            ph += 2.0 * PI;
        }
        self.phase = ph;
        self.t += 1;
        self.amplitude_at(self.t) * crate::trig::sin(ph)
    }

    /// The accumulated phase, wrapped to [−π, π), in rad.
    pub fn phase(&self) -> f64 {
        self.phase
    }
}

/// Snapshots ([`crate::snapshot`]): the phase and the sample count; amplitude and
/// ramp are the configuration's.
impl Reference {
    /// Writes the state (not the configuration) as words.
    pub fn save_state(&self, out: &mut impl FnMut(u64)) {
        out(self.phase.to_bits());
        out(self.t);
    }
    /// Reads what [`Reference::save_state`] wrote onto a reference of the same
    /// configuration.
    pub fn restore_state(
        &mut self,
        r: &mut crate::snapshot::Reader<'_>,
    ) -> Result<(), crate::error::Error> {
        let phase = r.f64()?;
        let t = r.word()?;
        self.phase = phase;
        self.t = t;
        Ok(())
    }
}
