//! The drive loop of Fig. 5 run sample by sample inside the core, a block at a time:
//! plant, noise, reference (9), controller K_x, excitation r, estimator (4)-(7)
//! and the pole read-out (8) on schedule.
//!
//! u(t) = sat(K_x(z)(x_ref(t) − x(t)) + r(t)), x(t) = x̆(t) + v_x(t).

use crate::controller::Controller;
use crate::error::{finite, Error};
use crate::noise::{Noise, NoiseConfig};
use crate::plant::{DrivePlant, PlantParams};
use crate::pole::{resonance_frequency, unit_pole};
use crate::rbs::Rbs;
use crate::reference::{Ramp, Reference};
use crate::rpe::{ResetTheta, RpeConfig, RpeOe};
use nalgebra::Complex;

/// Order of the controller inside the closed loop (lower orders are zero-padded).
pub const LOOP_CONTROLLER_ORDER: usize = 4;

/// Which frequency the reference is generated at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RefMode {
    /// Always the nominal ω_r (Fig. 1, no excitation, no estimator).
    Fixed,
    /// The true ω_r(t) handed in with each block (no excitation, no estimator): the best any estimator could do.
    Oracle,
    /// The estimate ω̂ read from the RPE model on schedule (Fig. 5).
    Adaptive,
}

/// The loop's settings; times are in samples of `ts`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopConfig {
    /// Sampling time Ts in s.
    pub ts: f64,
    /// Reference amplitude A_x in V (the paper: 0.5).
    pub amplitude: f64,
    /// Length of the amplitude ramp (the paper: 4 s).
    pub ramp_samples: u64,
    /// Shape of the ramp.
    pub ramp: Ramp,
    /// RBS amplitude a in V (the paper: 0.02).
    pub rbs_amplitude: f64,
    /// Actuator saturation |u| ≤ u_limit, in V.
    pub u_limit: f64,
    /// Reference mode.
    pub mode: RefMode,
    /// The nominal resonance, the fixed mode's frequency and the adaptive start, rad/s.
    pub omega_nominal: f64,
    /// Re-initialise the estimator every so many samples (0: never). The paper: 30 s.
    pub reset_period: u64,
    /// What a re-initialisation does with θ̂.
    pub reset_theta: ResetTheta,
    /// Read ω̂ from θ̂ every so many samples (0: never). The paper: 15 s.
    pub readout_period: u64,
    /// A read ω̂ is used only inside [omega_min, omega_max] (rad/s).
    pub omega_min: f64,
    /// See `omega_min`.
    pub omega_max: f64,
    /// Largest change of the reference frequency, rad/s per s (∞: none; the paper: none).
    pub omega_rate_limit: f64,
    /// A tracking error |x_ref − x| above this (V) marks the measurement as corrupt
    /// (dropout, freeze, spike): the estimator does not learn from it nor from the
    /// next `SENSOR_HOLDOFF` samples (∞: off; the paper: off).
    pub sensor_fault_threshold: f64,
    /// Longest hold, in samples: a tracking error that stays above the threshold
    /// longer than this is taken for a loop off its resonance (a start far from the
    /// nominal model, a saturated actuator), not for a failed sensor, and the
    /// estimator learns again (u64::MAX: no limit).
    pub sensor_max_hold: u64,
    /// u_peak and eps_peak count samples from here (the CLI: 4 s).
    pub peaks_from: u64,
    /// The frequency error counts samples from here (the CLI: 30 s).
    pub omega_err_from: u64,
}

impl LoopConfig {
    /// Refuses settings that cannot run, naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        let pos = |field, v: f64, expected| -> Result<(), Error> {
            if finite(field, v)? > 0.0 {
                Ok(())
            } else {
                Err(Error::OutOfRange { field, expected })
            }
        };
        pos("ts", self.ts, "> 0 s")?;
        pos("u_limit", self.u_limit, "> 0 V")?;
        pos("omega_nominal", self.omega_nominal, "> 0 rad/s")?;
        if finite("amplitude", self.amplitude)? < 0.0 {
            return Err(Error::OutOfRange {
                field: "amplitude",
                expected: ">= 0 V",
            });
        }
        if finite("rbs_amplitude", self.rbs_amplitude)? < 0.0 {
            return Err(Error::OutOfRange {
                field: "rbs_amplitude",
                expected: ">= 0 V",
            });
        }
        finite("omega_min", self.omega_min)?;
        finite("omega_max", self.omega_max)?;
        if !(self.sensor_fault_threshold > 0.0) || self.sensor_fault_threshold.is_nan() {
            return Err(Error::OutOfRange {
                field: "sensor_fault_threshold",
                expected: "> 0 V (or infinite)",
            });
        }
        if !(self.omega_rate_limit > 0.0) {
            return Err(Error::OutOfRange {
                field: "omega_rate_limit",
                expected: "> 0 rad/s per s (or infinite)",
            });
        }
        if !(self.omega_min < self.omega_max) {
            return Err(Error::OutOfRange {
                field: "omega_max",
                expected: "> omega_min",
            });
        }
        Ok(())
    }
}

/// Faults injected into one block (section "faults" of the bench).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Faults {
    /// The measured x reads 0.
    pub dropout: bool,
    /// The measured x holds its last value.
    pub freeze: bool,
    /// Isolated outliers of ±5 V on x at 100 Hz.
    pub spike: bool,
    /// The actuator limit drops to a tenth.
    pub saturate: bool,
    /// The RBS excitation is off.
    pub no_excitation: bool,
}

impl Faults {
    /// No fault.
    pub const NONE: Self = Self {
        dropout: false,
        freeze: false,
        spike: false,
        saturate: false,
        no_excitation: false,
    };

    /// From a bit mask: 1 dropout, 2 freeze, 4 spike, 8 saturate, 16 no-excitation.
    pub const fn from_bits(bits: u32) -> Self {
        Self {
            dropout: bits & 1 != 0,
            freeze: bits & 2 != 0,
            spike: bits & 4 != 0,
            saturate: bits & 8 != 0,
            no_excitation: bits & 16 != 0,
        }
    }
}

/// Samples the estimator keeps not learning after a corrupt measurement (20 ms),
/// so the prefilter's ringing does not enter the criterion.
pub const SENSOR_HOLDOFF: u64 = 1250;

/// Amplitude of an injected spike, V.
pub const SPIKE_V: f64 = 5.0;
/// Samples between injected spikes (100 Hz at 62.5 kHz).
pub const SPIKE_PERIOD: u64 = 625;

/// Min and max of u and ε over one block, and the frequencies at its end.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BlockStats {
    /// min u over the block, V.
    pub u_min: f64,
    /// max u over the block, V.
    pub u_max: f64,
    /// min ε = x_ref − x over the block, V.
    pub eps_min: f64,
    /// max ε over the block, V.
    pub eps_max: f64,
    /// The frequency the reference was generated at in the block's last sample, rad/s.
    pub omega_ref: f64,
    /// ω̂ of the current θ̂ at the block's end (NaN if it has no complex pole), rad/s.
    pub omega_hat: f64,
}

/// Running figures of merit of the whole run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Metrics {
    /// max |u| since `peaks_from`, V.
    pub u_peak: f64,
    /// max |ε| since `peaks_from`, V.
    pub eps_peak: f64,
    /// max |ω_ref − ω_r| since `omega_err_from`, rad/s.
    pub omega_err_peak: f64,
    /// Σ (ω_ref − ω_r)² since `omega_err_from`, (rad/s)².
    pub omega_err_sumsq: f64,
    /// Samples in `omega_err_sumsq`.
    pub omega_err_count: u64,
    /// Samples where the actuator saturated.
    pub saturated: u64,
    /// Read-outs of ω̂ that were refused (no complex pole, or outside the interval).
    pub readouts_refused: u64,
    /// Read-outs of ω̂ used.
    pub readouts_used: u64,
    /// Read-outs skipped because more than a tenth of the samples since the last one
    /// were kept out of the update (the sensor guard).
    pub readouts_held: u64,
}

/// Optional per-sample traces of one block (each slice as long as the block).
pub struct Traces<'a> {
    /// u(t), V.
    pub u: &'a mut [f64],
    /// x(t) (measured, with noise), V.
    pub x: &'a mut [f64],
    /// x_ref(t), V.
    pub x_ref: &'a mut [f64],
    /// The frequency the reference used at t, rad/s.
    pub omega_ref: &'a mut [f64],
}

/// The closed loop of Fig. 5.
#[derive(Clone, Debug)]
pub struct ClosedLoop {
    cfg: LoopConfig,
    plant: DrivePlant,
    controller: Controller<LOOP_CONTROLLER_ORDER>,
    reference: Reference,
    rbs: Rbs,
    noise: Noise,
    estimator: RpeOe<6>,
    pole: Complex<f64>,
    omega_ref: f64,
    omega_hat: f64,
    u_prev: f64,
    t: u64,
    metrics: Metrics,
    x_last: f64,
    spike_sign: f64,
    gated_at_read: u64,
    hold_until: u64,
    hold_since: u64,
    /// Samples left until the next read-out (0: read-outs off).
    to_readout: u64,
    /// Samples left until the next re-initialisation (0: off).
    to_reset: u64,
}

impl ClosedLoop {
    /// A loop at rest. `theta0` is the nominal OE model (b1, b2, b3, f1, f2, f3).
    pub fn new(
        cfg: LoopConfig,
        plant: PlantParams,
        controller: Controller<LOOP_CONTROLLER_ORDER>,
        noise: &NoiseConfig,
        theta0: [f64; 6],
        rpe: RpeConfig,
        seed: u64,
    ) -> Result<Self, Error> {
        cfg.validate()?;
        let estimator = RpeOe::new(theta0, rpe)?;
        let plant = DrivePlant::new(plant, cfg.ts)?;
        Ok(Self {
            cfg,
            plant,
            controller,
            reference: Reference::new(cfg.amplitude, cfg.ramp_samples, cfg.ramp),
            rbs: Rbs::new(cfg.rbs_amplitude, seed ^ 0x5eed_0f_2b5),
            noise: Noise::new(noise, seed),
            estimator,
            pole: unit_pole(cfg.omega_nominal, cfg.ts),
            omega_ref: cfg.omega_nominal,
            omega_hat: cfg.omega_nominal,
            u_prev: 0.0,
            t: 0,
            metrics: Metrics::default(),
            x_last: 0.0,
            spike_sign: 1.0,
            gated_at_read: 0,
            hold_until: 0,
            hold_since: 0,
            to_readout: cfg.readout_period,
            to_reset: cfg.reset_period,
        })
    }

    /// Samples run so far.
    pub fn samples(&self) -> u64 {
        self.t
    }
    /// The figures of merit so far.
    pub fn metrics(&self) -> &Metrics {
        &self.metrics
    }
    /// The estimator inside the loop.
    pub fn estimator(&self) -> &RpeOe<6> {
        &self.estimator
    }
    /// The plant inside the loop.
    pub fn plant(&self) -> &DrivePlant {
        &self.plant
    }
    /// The last ω̂ used by the reference, rad/s.
    pub fn omega_hat(&self) -> f64 {
        self.omega_hat
    }

    /// Runs `n` samples with the true resonance `omega_r` (rad/s) held over the
    /// block: the plant is re-discretised if it moved. Writes per-sample traces
    /// when given (each slice at least `n` long).
    pub fn run_block(
        &mut self,
        n: usize,
        omega_r: f64,
        faults: Faults,
        mut traces: Option<Traces<'_>>,
    ) -> Result<BlockStats, Error> {
        finite("omega_r", omega_r)?;
        if let Some(tr) = &traces {
            let m =
                tr.u.len()
                    .min(tr.x.len())
                    .min(tr.x_ref.len())
                    .min(tr.omega_ref.len());
            if m < n {
                return Err(Error::Length {
                    field: "traces",
                    expected: n,
                    got: m,
                });
            }
        }
        if omega_r != self.plant.params().omega_r() {
            self.plant.set_omega_r(omega_r)?;
        }
        let cfg = self.cfg;
        let adaptive = cfg.mode == RefMode::Adaptive;
        let mut st = BlockStats {
            u_min: f64::INFINITY,
            u_max: f64::NEG_INFINITY,
            eps_min: f64::INFINITY,
            eps_max: f64::NEG_INFINITY,
            ..BlockStats::default()
        };
        let mut m = self.metrics;
        let u_limit = if faults.saturate {
            0.1 * cfg.u_limit
        } else {
            cfg.u_limit
        };
        let excite = adaptive && !faults.no_excitation;
        for i in 0..n {
            let omega = match cfg.mode {
                RefMode::Fixed => cfg.omega_nominal,
                RefMode::Oracle => omega_r,
                RefMode::Adaptive => self.omega_ref,
            };
            let x_ref = self.reference.next(omega, cfg.ts);
            let mut x = self.plant.output() + self.noise.next();
            if faults.dropout {
                x = 0.0;
            } else if faults.freeze {
                x = self.x_last;
            }
            if faults.spike && self.t % SPIKE_PERIOD == 0 {
                x += self.spike_sign * SPIKE_V;
                self.spike_sign = -self.spike_sign;
            }
            self.x_last = x;
            let e = x_ref - x;
            let mut u = self.controller.step_finite(e);
            if adaptive {
                // The sequence runs on when switched off, so a fault does not shift it.
                let r = self.rbs.next();
                if excite {
                    u += r;
                }
            }
            if u > u_limit {
                u = u_limit;
                m.saturated += 1;
            } else if u < -u_limit {
                u = -u_limit;
                m.saturated += 1;
            }
            if adaptive {
                if e.abs() > cfg.sensor_fault_threshold {
                    if self.t >= self.hold_until {
                        self.hold_since = self.t; // a new episode of corrupt data
                    }
                    self.hold_until = self.t + SENSOR_HOLDOFF;
                }
                let learn =
                    self.t >= self.hold_until || self.t - self.hold_since >= cfg.sensor_max_hold;
                if self.estimator.step_inner(self.u_prev, x, learn).is_none() {
                    self.estimator.skipped();
                }
            }
            self.plant.advance(u);
            self.u_prev = u;

            st.u_min = st.u_min.min(u);
            st.u_max = st.u_max.max(u);
            st.eps_min = st.eps_min.min(e);
            st.eps_max = st.eps_max.max(e);
            if self.t >= cfg.peaks_from {
                m.u_peak = m.u_peak.max(u.abs());
                m.eps_peak = m.eps_peak.max(e.abs());
            }
            if self.t >= cfg.omega_err_from {
                let d = omega - omega_r;
                m.omega_err_peak = m.omega_err_peak.max(d.abs());
                m.omega_err_sumsq += d * d;
                m.omega_err_count += 1;
            }
            if let Some(tr) = traces.as_mut() {
                tr.u[i] = u;
                tr.x[i] = x;
                tr.x_ref[i] = x_ref;
                tr.omega_ref[i] = omega;
            }
            st.omega_ref = omega;
            self.t += 1;
            if adaptive {
                self.schedule(&mut m);
            }
        }
        self.metrics = m;
        st.omega_hat = match resonance_frequency(&self.estimator.f(), cfg.ts, self.pole) {
            Ok((w, _)) => w,
            Err(_) => f64::NAN,
        };
        Ok(st)
    }

    /// Read-out and re-initialisation on schedule (section III.B): read first, then
    /// reset, at every multiple of their periods (count-downs, not a division per sample).
    #[inline]
    fn schedule(&mut self, m: &mut Metrics) {
        if self.to_readout > 0 {
            self.to_readout -= 1;
            if self.to_readout == 0 {
                self.to_readout = self.cfg.readout_period;
                self.readout(m);
            }
        }
        if self.to_reset > 0 {
            self.to_reset -= 1;
            if self.to_reset == 0 {
                self.to_reset = self.cfg.reset_period;
                self.estimator.reset(self.cfg.reset_theta);
            }
        }
    }

    /// Reads ω̂ from θ̂ and moves the reference frequency towards it (eq. (8)).
    #[cold]
    fn readout(&mut self, m: &mut Metrics) {
        let cfg = &self.cfg;
        // An estimate formed while more than a tenth of the data since the last
        // read-out was kept out of the update (the sensor guard) is not used.
        let gated = self.estimator.gated();
        let recent = gated - self.gated_at_read;
        self.gated_at_read = gated;
        if 10 * recent > cfg.readout_period {
            m.readouts_held += 1;
            return;
        }
        match resonance_frequency(&self.estimator.f(), cfg.ts, self.pole) {
            Ok((w, p)) if w >= cfg.omega_min && w <= cfg.omega_max => {
                let step = cfg.omega_rate_limit * cfg.readout_period as f64 * cfg.ts;
                self.omega_ref += (w - self.omega_ref).clamp(-step, step);
                self.omega_hat = w;
                self.pole = p;
                m.readouts_used += 1;
            }
            _ => m.readouts_refused += 1,
        }
    }
}
