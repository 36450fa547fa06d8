//! The named trackers, defined once. Python (`resotrack.scenarios.TRACKERS`), the
//! NumPy oracle's defaults, the Rust benches and the property tests all read them
//! from here; nothing else writes a setting out by hand.
//!
//! Every preset is a [`TrackerSettings`] in physical units, written for the paper's
//! device ([`DeviceParams::PAPER`]: 72788.73 rad/s at 30 °C, Ts = 1.6e-5 s).
//! [`for_device`] derives each device-dependent setting for another device
//! ([`DeviceParams`]) from the device's half-width ξω_r, window, drift rate, drive
//! amplitude, noise floor and sample period, by one rule per setting (see
//! [`derive`]); the paper's device gets every number below to the bit.

use crate::closed_loop::{BenchSettings, BENCH};
use crate::error::{finite, Error};
use crate::phase_lock::{Acquisition, PhaseLoop, Target};
use crate::rpe::{Clip, Gain, Regressor, ResetTheta, RpeConfig, StabilityGuard};
use crate::tracker::{Excitation, Lock, TrackerSettings};

/// The paper's excitation: an RBS of ±0.02 V added to u.
pub const PAPER_RBS: Excitation = Excitation::Rbs { amplitude: 0.02 };
/// The phase loop of `pll` and `hybrid`: a PI loop on the frequency, 0.1 half-widths
/// per radian proportional, 0.002 integral, per 10 ms read-out.
pub const PHASE_LOOP: PhaseLoop = PhaseLoop { kp: 0.1, ki: 0.002 };
/// The phase loop's acquisition: 20 rad/s per s at a tenth of the reference's
/// amplitude, entered after 5 read-outs (50 ms) beyond 1.2 rad of phase error
/// (about 1.1 rad/s from resonance), left after 5 within 0.5 rad (0.24 rad/s);
/// after 2 s without a used reading (a failed sensor) the amplitude goes down to a
/// 1 % probe: the open-loop drive at resonance is then K·5 mV = 0.35 V, not the
/// 3.5 V of the acquisition's tenth (which pumps the unobserved resonator to ~9 V).
pub const ACQUISITION: Acquisition = Acquisition {
    rate: 20.0,
    amplitude: 0.1,
    enter: 1.2,
    leave: 0.5,
    blocks: 5,
    quiet_s: 2.0,
    probe: 0.01,
    crossing: 1.0,
};

/// The acquisition's crossing share for a device other than the paper's ([`derive`]):
/// a bisection, the sweep's step halved each time it crosses the resonance.
pub const BISECTION: f64 = 0.5;

/// Pass band of the robust trackers' prefilter L(q), rad/s.
pub const BAND: (f64, f64) = (72000.0, 73600.0);
/// A read resonance outside this interval (rad/s) is not used by the robust trackers.
pub const PHYSICAL_INTERVAL: (f64, f64) = (72700.0, 72900.0);
/// The robust trackers' read-out period, s.
pub const CONTINUOUS_READOUT_S: f64 = 0.01;
/// The robust trackers' rate limit on the reference frequency, rad/s per s.
pub const RATE_LIMIT: f64 = 1.0;
/// The robust trackers' sensor guard threshold on |x_ref − x|, V.
pub const SENSOR_GUARD_THRESHOLD: f64 = 0.25;
/// The robust trackers' sensor guard: its longest hold, s.
pub const SENSOR_GUARD_MAX_HOLD_S: f64 = 15.0;
/// The robust trackers' Huber clip.
pub const CLIP: Clip = Clip {
    gate: 10.0,
    scale_time: 31250.0,
    sigma0: 5e-6,
};

/// Defaults of the knobs a preset leaves unused (shown in the flat Python form):
/// the Kalman form's r (V²).
pub const DEFAULT_NOISE_VARIANCE: f64 = 1.0;
/// The projecting stability guard's radius (the setting `stability_radius`).
pub const DEFAULT_STABILITY_RADIUS: f64 = 0.999999;
/// The former name of [`DEFAULT_STABILITY_RADIUS`] (until 2026-12-16; one release).
#[deprecated(note = "renamed to `DEFAULT_STABILITY_RADIUS`")]
pub const DEFAULT_RHO: f64 = DEFAULT_STABILITY_RADIUS;
/// The clip's scale time constant, samples (1 s).
pub const DEFAULT_SCALE_TIME: f64 = 62500.0;
/// The clip's initial scale and floor, V.
pub const DEFAULT_SIGMA0: f64 = crate::rpe::SIGMA0_DEFAULT;

/// Section III of the paper exactly: λ = 0.99998, P(0) = 100 I, read every 15 s,
/// re-initialised (θ̂ kept) every 30 s, no interval, no rate limit, no sensor guard.
pub const PAPER: TrackerSettings = TrackerSettings {
    estimator: RpeConfig::PAPER,
    prefilter_band: None,
    readout_period_s: 15.0,
    reset: Some((30.0, ResetTheta::Keep)),
    interval: None,
    rate_limit: None,
    sensor_guard_threshold: None,
    sensor_guard_max_hold_s: None,
    lock: Lock::Pole,
    excitation: PAPER_RBS,
    acquisition: None,
    front_end_delay_s: 0.0,
    direct_term: false,
};

/// The paper's scheme with the re-initialisation restoring the nominal model.
pub const PAPER_RESTORE: TrackerSettings = TrackerSettings {
    reset: Some((30.0, ResetTheta::Initial)),
    ..PAPER
};

/// Continuous read-out (10 ms, interval, rate limit), no reset, no sensor guard.
const CONTINUOUS: TrackerSettings = TrackerSettings {
    readout_period_s: CONTINUOUS_READOUT_S,
    reset: None,
    interval: Some(PHYSICAL_INTERVAL),
    rate_limit: Some(RATE_LIMIT),
    ..PAPER
};

/// Forgetting with the band-pass and a trace bound, continuous read-out.
pub const FORGETTING_BP: TrackerSettings = TrackerSettings {
    estimator: RpeConfig {
        p0: 1e-4,
        max_trace: Some(1e-3),
        ..RpeConfig::PAPER
    },
    prefilter_band: Some(BAND),
    ..CONTINUOUS
};

/// The Kalman (random-walk) update on the output-error model, continuous read-out.
pub const KALMAN: TrackerSettings = TrackerSettings {
    estimator: RpeConfig {
        gain: Gain::Kalman {
            r: DEFAULT_NOISE_VARIANCE,
            q_b: 0.0,
            q_f: 1e-12,
        },
        p0: 1e-4,
        ..RpeConfig::PAPER
    },
    ..CONTINUOUS
};

/// The default. The model of eq. (6) fitted in its equation-error (ARX) form, whose
/// criterion has one minimum, so the estimate comes back from any fault: Kalman
/// random-walk update (q_f/r = 1e-6 per sample on F, none on B), P(0) = I, the
/// band-pass 72000-73600 rad/s on u and x, ω̂ read every 10 ms and used only inside
/// [72700, 72900] rad/s, the reference moving at most 1 rad/s per s, no
/// re-initialisation; the sensor guard (0.25 V, 15 s) and the Huber clip at 10 σ̂.
pub const ROBUST: TrackerSettings = TrackerSettings {
    estimator: RpeConfig {
        gain: Gain::Kalman {
            r: DEFAULT_NOISE_VARIANCE,
            q_b: 0.0,
            q_f: 1e-6,
        },
        p0: 1.0,
        regressor: Regressor::EquationError,
        clip: Some(CLIP),
        ..RpeConfig::PAPER
    },
    prefilter_band: Some(BAND),
    sensor_guard_threshold: Some(SENSOR_GUARD_THRESHOLD),
    sensor_guard_max_hold_s: Some(SENSOR_GUARD_MAX_HOLD_S),
    ..CONTINUOUS
};

/// `robust` with the paper's output-error form (q_f/r = 1e-12, P(0) = 1e-4 I).
pub const ROBUST_OE: TrackerSettings = TrackerSettings {
    estimator: RpeConfig {
        gain: Gain::Kalman {
            r: DEFAULT_NOISE_VARIANCE,
            q_b: 0.0,
            q_f: 1e-12,
        },
        p0: 1e-4,
        regressor: Regressor::OutputError,
        ..ROBUST.estimator
    },
    ..ROBUST
};

/// `robust` without the sensor guard and the clip.
pub const ROBUST_UNGUARDED: TrackerSettings = TrackerSettings {
    estimator: RpeConfig {
        clip: None,
        ..ROBUST.estimator
    },
    sensor_guard_threshold: None,
    sensor_guard_max_hold_s: None,
    ..ROBUST
};

/// `robust` with the stability guard projecting instead of rejecting.
pub const ROBUST_PROJECT: TrackerSettings = TrackerSettings {
    estimator: RpeConfig {
        stability_guard: StabilityGuard::Project {
            stability_radius: DEFAULT_STABILITY_RADIUS,
        },
        ..ROBUST.estimator
    },
    ..ROBUST
};

/// `robust-oe` with the a-posteriori regressor.
pub const ROBUST_OE_APOSTERIORI: TrackerSettings = TrackerSettings {
    estimator: RpeConfig {
        regressor: Regressor::OutputErrorAPosteriori,
        ..ROBUST_OE.estimator
    },
    ..ROBUST_OE
};

/// `robust` with the direct term b0 in its model (issue 23 §2: a capacitive feedthrough
/// of u into x, held exactly; the pole and the gain read with b0 excluded).
pub const ROBUST_B0: TrackerSettings = TrackerSettings {
    direct_term: true,
    ..ROBUST
};

/// `robust-oe` with the direct term b0 in its model.
pub const ROBUST_OE_B0: TrackerSettings = TrackerSettings {
    direct_term: true,
    ..ROBUST_OE
};

/// The industry's drive loop: a lock-in at the reference's phase and a PI loop
/// ([`PHASE_LOOP`]) on the phase of G = X/U against the initial model's phase at its
/// resonance; read every 10 ms, inside the physical interval, at the rate limit,
/// with the sensor guard; no excitation, no estimator.
pub const PLL: TrackerSettings = TrackerSettings {
    lock: Lock::Phase(PHASE_LOOP, Target::Nominal),
    excitation: Excitation::None,
    acquisition: Some(ACQUISITION),
    ..ROBUST
};

/// `pll` aiming at the running model's phase at its resonance: the `robust`
/// estimator runs beside the phase loop (without excitation) and re-targets it at
/// every read-out, so what moves the phase at resonance (an instrumentation pole,
/// a feedthrough) does not bias the lock.
pub const HYBRID: TrackerSettings = TrackerSettings {
    lock: Lock::Phase(PHASE_LOOP, Target::Model),
    ..PLL
};

/// Every named tracker, in the order the CLI lists them.
pub const PRESETS: [(&str, TrackerSettings); 13] = [
    ("paper", PAPER),
    ("paper-restore", PAPER_RESTORE),
    ("forgetting-bp", FORGETTING_BP),
    ("kalman", KALMAN),
    ("robust", ROBUST),
    ("robust-oe", ROBUST_OE),
    ("robust-unguarded", ROBUST_UNGUARDED),
    ("robust-project", ROBUST_PROJECT),
    ("robust-oe-aposteriori", ROBUST_OE_APOSTERIORI),
    ("robust-b0", ROBUST_B0),
    ("robust-oe-b0", ROBUST_OE_B0),
    ("pll", PLL),
    ("hybrid", HYBRID),
];

/// The presets that are the paper's scheme as written (section III): for another
/// device only what the paper leaves to the device changes (nothing but Ts).
pub const AS_WRITTEN: [&str; 2] = ["paper", "paper-restore"];

/// The default tracker of `simulate`, `run` and `evaluate`.
pub const DEFAULT: &str = "pll";

/// The preset called `name`.
pub fn preset(name: &str) -> Option<TrackerSettings> {
    PRESETS.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}

/// A drive mode as the presets need it, SI units (Python: `resotrack.device.Device.core_args()`,
/// C: `resotrack_device`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeviceParams {
    /// The sample period Ts, s.
    pub ts: f64,
    /// The resonance ω_r at the reference temperature, rad/s (below Nyquist, π/Ts).
    pub omega_r: f64,
    /// The damping ratio ξ, in (0, 1/√2).
    pub xi: f64,
    /// The static gain k, V/V (nonzero).
    pub k: f64,
    /// Where the resonance can be, (low, high) rad/s, inside (0, π/Ts), holding ω_r.
    pub window: (f64, f64),
    /// The resonance's fastest drift, rad/s per s (> 0).
    pub drift_rate: f64,
    /// The reference's amplitude A_x, V (> 0).
    pub amplitude: f64,
    /// The actuator's rail, V (> 0).
    pub u_limit: f64,
    /// The read-out's white floor, V rms (> 0; None: unknown, taken as the paper's
    /// relative to the drive amplitude, [`DeviceParams::noise`]).
    pub noise_floor: Option<f64>,
    /// How well the starting model is known: the standard deviations of its
    /// coefficients (b1, b2, b3, f1, f2, f3; dimensionless, as θ), from the fit that
    /// identified it (the device file's `model_theta_sd`, written by `resotrack
    /// identify`). None: a nominal model (a data sheet's), P(0) stays the preset's.
    pub model_theta_sd: Option<[f64; 6]>,
    /// The front-end delay d at the reference temperature, what a trim measures, s
    /// (≥ 0; 0: none). The pole lock's estimator delays its u by it
    /// ([`TrackerSettings::front_end_delay_s`]).
    pub delay: f64,
}

impl DeviceParams {
    /// The paper's device (`resotrack/data/paper.toml`): −1 rad/s per °C over
    /// −10..70 °C around 30 °C at up to 0.05 °C/s, A_x and the rail of the bench
    /// ([`crate::closed_loop::BENCH`]), a floor of 0.1 mV rms.
    pub const PAPER: Self = Self {
        ts: crate::TS,
        omega_r: crate::OMEGA_R_NOMINAL,
        xi: crate::plant::PlantParams::PAPER.xi,
        k: crate::plant::PlantParams::PAPER.k,
        window: (crate::OMEGA_R_NOMINAL - 40.0, crate::OMEGA_R_NOMINAL + 40.0),
        drift_rate: 0.05,
        amplitude: crate::closed_loop::BENCH.amplitude,
        u_limit: crate::closed_loop::BENCH.u_limit,
        noise_floor: Some(1e-4),
        model_theta_sd: None,
        delay: 0.0,
    };

    /// Refuses a device that cannot be, naming the field and the conflict.
    pub fn validate(&self) -> Result<(), Error> {
        let ts = finite("ts", self.ts)?;
        if !(ts > 0.0) {
            return Err(Error::OutOfRange {
                field: "ts",
                expected: "> 0 s",
            });
        }
        let nyquist = core::f64::consts::PI / ts;
        let xi = finite("damping", self.xi)?;
        if !(xi > 0.0 && xi < core::f64::consts::FRAC_1_SQRT_2) {
            return Err(Error::OutOfRange {
                field: "damping",
                expected: "in (0, 1/sqrt(2))",
            });
        }
        if finite("gain", self.k)? == 0.0 {
            return Err(Error::OutOfRange {
                field: "gain",
                expected: "nonzero",
            });
        }
        let w = finite("resonance", self.omega_r)?;
        if !(w > 0.0 && w < nyquist) {
            return Err(Error::OutOfRange {
                field: "resonance",
                expected: "> 0 and below Nyquist (pi/ts)",
            });
        }
        let (lo, hi) = (
            finite("window", self.window.0)?,
            finite("window", self.window.1)?,
        );
        if !(lo > 0.0 && lo <= hi && hi < nyquist) {
            return Err(Error::OutOfRange {
                field: "window",
                expected: "0 < low <= high < pi/ts (it must not cross zero or Nyquist)",
            });
        }
        if !(lo <= w && w <= hi) {
            return Err(Error::OutOfRange {
                field: "resonance",
                expected: "inside the window",
            });
        }
        if let Some(sd) = self.model_theta_sd {
            let mut largest = 0.0f64;
            for v in sd {
                let v = finite("model_theta_sd", v)?;
                if !(v >= 0.0) {
                    return Err(Error::OutOfRange {
                        field: "model_theta_sd",
                        expected: ">= 0 (standard deviations)",
                    });
                }
                largest = largest.max(v);
            }
            if !(largest > 0.0) {
                return Err(Error::OutOfRange {
                    field: "model_theta_sd",
                    expected: "not all 0 (a model known exactly gives no P(0))",
                });
            }
        }
        if !(finite("delay", self.delay)? >= 0.0) {
            return Err(Error::OutOfRange {
                field: "delay",
                expected: ">= 0 s",
            });
        }
        for (field, v) in [
            ("drift_rate", self.drift_rate),
            ("drive_amplitude", self.amplitude),
            ("u_limit", self.u_limit),
            ("noise_floor", self.noise_floor.unwrap_or(1.0)),
        ] {
            if !(finite(field, v)? > 0.0) {
                return Err(Error::OutOfRange {
                    field,
                    expected: "> 0",
                });
            }
        }
        Ok(())
    }

    /// The half-width at half power ξω_r, rad/s (1 / the resonator's time constant).
    pub fn half_width(&self) -> f64 {
        self.xi * self.omega_r
    }

    /// The noise floor, V rms: the device's, or (unknown) the paper's relative to
    /// the drive amplitude (0.1 mV per 0.5 V).
    pub fn noise(&self) -> f64 {
        match self.noise_floor {
            Some(n) => n,
            None => self.amplitude * (PAPER_NOISE_FLOOR / Self::PAPER.amplitude),
        }
    }

    /// The random walk's scale: the per-sample change of F's coefficients at the
    /// fastest drift, ∂f/∂ω·drift·Ts ∝ drift·Ts²·sin(ω_r Ts), over the noise floor.
    fn walk(&self) -> f64 {
        self.drift_rate * self.ts * self.ts * libm::sin(self.omega_r * self.ts) / self.noise()
    }

    /// P(0) of a starting model whose coefficients' standard deviations are known
    /// ([`DeviceParams::model_theta_sd`]): the largest variance over the noise floor²,
    /// in the estimator's units (its r = 1, as q's rule in [`derive`]); None for a
    /// nominal model.
    pub fn initial_covariance(&self) -> Option<f64> {
        self.model_theta_sd.map(|sd| {
            let largest = sd.iter().fold(0.0f64, |m, v| m.max(*v));
            let n = self.noise();
            (largest * largest) / (n * n)
        })
    }

    /// Refuses a reference start outside the device's window, or at or above Nyquist.
    pub fn check_start(&self, omega_start: f64) -> Result<(), Error> {
        let w = finite("omega_start", omega_start)?;
        if !(self.window.0 <= w && w <= self.window.1) {
            return Err(Error::OutOfRange {
                field: "omega_start",
                expected: "inside the device's window",
            });
        }
        Ok(())
    }
}

/// The paper's noise floor, V rms (the CLI's default `--noise-floor`).
pub const PAPER_NOISE_FLOOR: f64 = 1e-4;

/// The preset called `name` for the device `d`: see [`derive`]. None: no preset of
/// that name; Err: a device that cannot be, or whose derived band or window would
/// cross zero or Nyquist (naming the field).
pub fn for_device(name: &str, d: &DeviceParams) -> Option<Result<TrackerSettings, Error>> {
    preset(name).map(|s| derive(s, d, AS_WRITTEN.contains(&name)))
}

/// `s`, written for [`DeviceParams::PAPER`], for the device `d`. One rule per setting,
/// each the paper's number times the device's ratio to the paper's (so the paper's
/// device gets `s` to the bit):
///
/// - frequencies, in half-widths ξω_r beyond the window: the band-pass and the read-out
///   interval keep their margins beyond the window, scaled by ξω_r;
/// - times, in the resonator's time constant 1/(ξω_r): the read-out period, the
///   acquisition's quiet time (and the reference's ramp, [`bench_for_device`]); the
///   sensor guard's longest hold, the longest sensor fault it rides out, stays the
///   paper's 15 s and grows by 1/(ξω_r) only for a resonator slower than the paper's;
/// - the rate limit by the drift rate; the acquisition's rate by (ξω_r)² (a sweep
///   the resonator follows); its probe level by 1/|G(jω_r)| ∝ ξ/|k| (the same open-loop
///   response), at most the acquisition's amplitude;
/// - the acquisition's sweep: the presets' fixed step (crossing share 1) was measured
///   with the paper's drive loop (the shipped K_x on the paper's plant, whose phase
///   reading lags the reference by about 1.2 read-outs); any other plant has its own
///   drive controller, whose lag the presets cannot see (lab12k's designed loop: 2.4-3
///   read-outs), and there the sweep bisects ([`BISECTION`]), which converges
///   whatever the lag (docs/device-loop.md, "pll at high Q");
/// - the sensor guard's threshold by the drive amplitude;
/// - the excitation's amplitude (the RBS's ±0.02 V, added to u) by the drive at
///   resonance, A_x/|G(jω_r)| ∝ A_x ξ/|k|: the paper's ±0.02 V are 10.8 % of its
///   0.186 V at resonance, and every device gets that share (an absolute 0.02 V is
///   6 % of lab12k's 0.325 V, 200 % of a 10 mV drive); the narrow band's hold stays;
/// - the random walk's q by (drift·Ts²·sin(ω_r Ts) / noise floor)²: the per-sample
///   change of F's coefficients at the fastest drift over the noise;
/// - the Huber clip's scale time kept in seconds (samples by Ts), its σ₀ by the noise floor;
/// - P(0) from how well the starting model is known, when the device says so
///   ([`DeviceParams::initial_covariance`]: an identified model's largest coefficient
///   variance over the floor²); a nominal model keeps the preset's P(0).
/// - the pole lock's front-end delay is the device's trimmed delay (`delay`): the
///   estimator's u delayed by it (a phase lock's target already holds it; a model with
///   the direct term keeps its u undelayed, its b0 multiplies the held u(t−1)).
///
/// Unchanged: the phase loop's gains (already in half-widths per read-out), the
/// acquisition's phase thresholds, λ, the excitation, P(0). `as_written` (the
/// paper's scheme, [`AS_WRITTEN`]): `s` unchanged, as section III writes it.
pub fn derive(
    s: TrackerSettings,
    d: &DeviceParams,
    as_written: bool,
) -> Result<TrackerSettings, Error> {
    d.validate()?;
    if as_written {
        return Ok(s);
    }
    let p = &DeviceParams::PAPER;
    let width = d.half_width() / p.half_width();
    let time = p.half_width() / d.half_width();
    let walk = d.walk() / p.walk();
    // The drive at resonance, A_x / |G(jω_r)| with |G(jω_r)| ∝ |k|/ξ, over the paper's.
    let drive = (d.amplitude / p.amplitude) * ((d.xi / d.k.abs()) / (p.xi / p.k.abs()));
    let nyquist = core::f64::consts::PI / d.ts;
    let around = |field: &'static str, (lo, hi): (f64, f64)| {
        let b = (
            d.window.0 + (lo - p.window.0) * width,
            d.window.1 + (hi - p.window.1) * width,
        );
        if b.0 > 0.0 && b.0 < b.1 && b.1 < nyquist {
            Ok(b)
        } else {
            Err(Error::OutOfRange {
                field,
                expected: "inside (0, pi/ts): the device's window widened by the preset's margins crosses zero or Nyquist",
            })
        }
    };
    let gain = match s.estimator.gain {
        Gain::Kalman { r, q_b, q_f } => Gain::Kalman {
            r,
            q_b: q_b * (walk * walk),
            q_f: q_f * (walk * walk),
        },
        g => g,
    };
    Ok(TrackerSettings {
        estimator: RpeConfig {
            gain,
            p0: d.initial_covariance().unwrap_or(s.estimator.p0),
            clip: s.estimator.clip.map(|c| Clip {
                scale_time: c.scale_time * (p.ts / d.ts),
                sigma0: c.sigma0 * (d.noise() / p.noise()),
                ..c
            }),
            ..s.estimator
        },
        prefilter_band: s
            .prefilter_band
            .map(|b| around("prefilter_band", b))
            .transpose()?,
        readout_period_s: s.readout_period_s * time,
        interval: s
            .interval
            .map(|b| around("omega_interval", b))
            .transpose()?,
        rate_limit: s.rate_limit.map(|r| r * (d.drift_rate / p.drift_rate)),
        excitation: match s.excitation {
            Excitation::None => Excitation::None,
            Excitation::Rbs { amplitude } => Excitation::Rbs {
                amplitude: amplitude * drive,
            },
            Excitation::NarrowBand { amplitude, hold_s } => Excitation::NarrowBand {
                amplitude: amplitude * drive,
                hold_s,
            },
        },
        sensor_guard_threshold: s
            .sensor_guard_threshold
            .map(|th| th * (d.amplitude / p.amplitude)),
        // The longest hold is the longest sensor fault the guard rides out (a property
        // of the read-out chain, in seconds: the paper's 15 s over the 10 s faults of
        // benches/faults.py), and a loop off resonance only needs it finite; only a
        // resonator slower than the paper's needs it longer (its amplitude settles
        // after the fault in its time constant).
        sensor_guard_max_hold_s: s.sensor_guard_max_hold_s.map(|h| h * time.max(1.0)),
        acquisition: s.acquisition.map(|a| Acquisition {
            rate: a.rate * (width * width),
            quiet_s: a.quiet_s * time,
            probe: (a.probe * ((p.k.abs() / p.xi) / (d.k.abs() / d.xi))).min(a.amplitude),
            crossing: if (d.ts, d.omega_r, d.xi, d.k) == (p.ts, p.omega_r, p.xi, p.k) {
                a.crossing
            } else {
                BISECTION
            },
            ..a
        }),
        front_end_delay_s: match s.lock {
            Lock::Pole if !s.direct_term => d.delay,
            _ => s.front_end_delay_s,
        },
        ..s
    })
}

/// The bench for the device `d`: its drive amplitude and rail, the reference's ramp
/// in the resonator's time constant (the paper's 4 s for the paper's device), and
/// u_peak and eps_peak counted from the ramp's end likewise (the paper's 4 s: the
/// peaks of the locked loop, not of its start). The frequency error's start (30 s)
/// stays in seconds (a time of the scenarios' holds, not of the resonator).
pub fn bench_for_device(d: &DeviceParams) -> Result<BenchSettings, Error> {
    d.validate()?;
    let p = &DeviceParams::PAPER;
    let time = p.half_width() / d.half_width();
    Ok(BenchSettings {
        amplitude: d.amplitude,
        u_limit: d.u_limit,
        ramp_s: BENCH.ramp_s * time,
        peaks_from_s: BENCH.peaks_from_s * time,
        ..BENCH
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_device_gets_every_preset_to_the_bit() {
        for (name, s) in PRESETS {
            assert_eq!(
                for_device(name, &DeviceParams::PAPER),
                Some(Ok(s)),
                "{name}"
            );
        }
        assert_eq!(bench_for_device(&DeviceParams::PAPER), Ok(BENCH));
        assert_eq!(for_device("nope", &DeviceParams::PAPER), None);
    }

    /// issue 23: the device's trimmed delay is the pole lock's estimator setting, not a
    /// phase lock's (its target holds it) nor the direct-term form's; a negative one is refused.
    #[test]
    fn the_trimmed_delay_goes_to_the_pole_locks_estimator() {
        let d = DeviceParams {
            delay: 2e-6,
            ..DeviceParams::PAPER
        };
        let get = |n| for_device(n, &d).unwrap().unwrap().front_end_delay_s;
        assert_eq!(get("robust"), 2e-6);
        assert_eq!(get("robust-oe"), 2e-6);
        for n in ["pll", "hybrid", "robust-b0", "robust-oe-b0", "paper"] {
            assert_eq!(get(n), 0.0, "{n}");
        }
        let bad = DeviceParams {
            delay: -1e-9,
            ..DeviceParams::PAPER
        };
        assert!(matches!(bad.validate(), Err(Error::OutOfRange { field: "delay", .. })));
    }

    /// The other device of issue 21: 94247.78 rad/s, Q 30000, 250 kHz.
    fn other() -> DeviceParams {
        DeviceParams {
            ts: 4e-6,
            omega_r: 94247.78,
            xi: 1.0 / 60000.0,
            window: (94200.0, 94300.0),
            drift_rate: 0.2,
            ..DeviceParams::PAPER
        }
    }

    #[test]
    fn another_device_gets_settings_by_its_half_width_window_drift_and_rate() {
        let d = other();
        let hw = d.half_width() / DeviceParams::PAPER.half_width();
        let s = for_device("robust", &d).unwrap().unwrap();
        let (lo, hi) = s.prefilter_band.unwrap();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
        assert!(close(lo, 94200.0 - (72748.728864 - 72000.0) * hw), "{lo}");
        assert!(close(hi, 94300.0 + (73600.0 - 72828.728864) * hw), "{hi}");
        let (a, b) = s.interval.unwrap();
        assert!(a < 94200.0 && b > 94300.0);
        assert!(close(s.readout_period_s, 0.01 / hw));
        assert!(close(s.rate_limit.unwrap(), 1.0 * 0.2 / 0.05));
        assert!(close(s.sensor_guard_threshold.unwrap(), 0.25));
        // The RBS: the paper's share of the drive at resonance (∝ A_x ξ/|k|; here ξ is 2.8
        // times the paper's, A_x and k the paper's).
        let p = DeviceParams::PAPER;
        let share = (d.xi / d.k.abs()) / (p.xi / p.k.abs());
        assert_eq!(
            s.excitation,
            Excitation::Rbs {
                amplitude: 0.02 * share
            }
        );
        assert!(close(share, (1.0 / 60000.0) / p.xi) && share > 2.8);
        let half = DeviceParams {
            amplitude: 0.25,
            ..d
        };
        let h = for_device("robust", &half).unwrap().unwrap();
        assert_eq!(
            h.excitation,
            Excitation::Rbs {
                amplitude: 0.02 * (0.25 / 0.5) * share
            }
        );
        assert_eq!(
            for_device("pll", &d).unwrap().unwrap().excitation,
            Excitation::None
        );
        // A faster resonator keeps the paper's 15 s hold; a slower one, 15 s in its time constant.
        assert!(hw > 1.0 && close(s.sensor_guard_max_hold_s.unwrap(), 15.0));
        let slow = DeviceParams {
            xi: d.xi / 10.0,
            ..d
        };
        let h = for_device("robust", &slow).unwrap().unwrap();
        let ratio = DeviceParams::PAPER.half_width() / slow.half_width();
        assert!(ratio > 1.0 && close(h.sensor_guard_max_hold_s.unwrap(), 15.0 * ratio));
        let c = s.estimator.clip.unwrap();
        assert!(close(c.scale_time, 31250.0 * 4.0) && close(c.sigma0, 5e-6));
        let pll = for_device("pll", &d).unwrap().unwrap();
        let acq = pll.acquisition.unwrap();
        assert!(close(acq.rate, 20.0 * hw * hw) && close(acq.quiet_s, 2.0 / hw));
        assert!(acq.probe > 0.0 && acq.probe <= acq.amplitude);
        // Another plant bisects its sweep; the paper's plant at another floor keeps the fixed step.
        assert_eq!((ACQUISITION.crossing, acq.crossing), (1.0, BISECTION));
        let floor = DeviceParams {
            noise_floor: Some(3e-4),
            ..DeviceParams::PAPER
        };
        let same = for_device("pll", &floor).unwrap().unwrap();
        assert_eq!(same.acquisition.unwrap().crossing, 1.0);
        assert_eq!(pll.lock, PLL.lock);
        // The paper's scheme stays as written.
        assert_eq!(for_device("paper", &d), Some(Ok(PAPER)));
        let b = bench_for_device(&d).unwrap();
        assert!(close(b.ramp_s, 4.0 / hw) && close(b.peaks_from_s, 4.0 / hw));
        assert_eq!(b.omega_err_from_s, BENCH.omega_err_from_s);
        // Every derived preset builds a tracker at the device's rate.
        for (name, _) in PRESETS {
            let s = for_device(name, &d).unwrap().unwrap();
            let r = crate::reference::ReferenceConfig {
                amplitude: 0.5,
                ramp_samples: 1000,
                ramp: crate::reference::Ramp::RaisedCosine,
            };
            let th = [
                0.0,
                0.0,
                0.0,
                -2.0 * libm::cos(d.omega_r * d.ts),
                1.0 - 1e-6,
                0.0,
            ];
            let cfg = crate::tracker::TrackerConfig::from_settings(&s, d.ts, th, d.omega_r, r);
            assert!(
                cfg.is_ok() || matches!(cfg, Err(Error::NoComplexPole | Error::Unstable(_))),
                "{name}: {cfg:?}"
            );
        }
    }

    #[test]
    fn an_identified_models_sd_sets_p0_and_a_nominal_one_keeps_the_presets() {
        let d = other();
        let sd = [1e-11, 2e-11, 1e-12, 3e-9, 2e-9, 1e-9];
        let id = DeviceParams {
            noise_floor: Some(1e-3),
            model_theta_sd: Some(sd),
            ..d
        };
        let p0 = (3e-9f64 * 3e-9) / (1e-3 * 1e-3);
        assert_eq!(id.initial_covariance(), Some(p0));
        assert_eq!(d.initial_covariance(), None);
        for (name, preset) in PRESETS {
            let s = for_device(name, &id).unwrap().unwrap();
            let nominal = for_device(
                name,
                &DeviceParams {
                    model_theta_sd: None,
                    ..id
                },
            )
            .unwrap()
            .unwrap();
            // P(0) is the one setting the model's provenance changes, and only where derived.
            let expect = if AS_WRITTEN.contains(&name) {
                preset.estimator.p0
            } else {
                p0
            };
            assert_eq!(s.estimator.p0, expect, "{name}");
            assert_eq!(nominal.estimator.p0, preset.estimator.p0, "{name}");
            let same = TrackerSettings {
                estimator: RpeConfig {
                    p0: nominal.estimator.p0,
                    ..s.estimator
                },
                ..s
            };
            assert_eq!(same, nominal, "{name}");
        }
        // Unknown floor: the paper's relative to the drive amplitude (the same noise() as q's).
        let unknown = DeviceParams {
            noise_floor: None,
            ..id
        };
        let n = unknown.noise();
        assert_eq!(unknown.initial_covariance(), Some((3e-9 * 3e-9) / (n * n)));
        // Bad standard deviations are refused by name.
        for bad in [
            [0.0; 6],
            [-1e-9, 0.0, 0.0, 1e-9, 0.0, 0.0],
            [f64::NAN, 0.0, 0.0, 1e-9, 0.0, 0.0],
            [f64::INFINITY, 0.0, 0.0, 1e-9, 0.0, 0.0],
        ] {
            let dev = DeviceParams {
                model_theta_sd: Some(bad),
                ..d
            };
            match for_device("robust", &dev).unwrap() {
                Err(Error::OutOfRange { field, .. }) | Err(Error::NonFinite(field)) => {
                    assert_eq!(field, "model_theta_sd", "{bad:?}")
                }
                other => panic!("{bad:?}: {other:?}"),
            }
        }
    }

    #[test]
    fn an_impossible_device_is_refused_naming_the_conflict() {
        let field = |d: DeviceParams| match for_device("robust", &d).unwrap() {
            Err(Error::OutOfRange { field, .. }) | Err(Error::NonFinite(field)) => field,
            other => panic!("{other:?}"),
        };
        let p = DeviceParams::PAPER;
        let nyq = core::f64::consts::PI / p.ts;
        assert_eq!(
            field(DeviceParams {
                omega_r: 2e5,
                window: (1.9e5, 2.1e5),
                ..p
            }),
            "resonance"
        );
        assert_eq!(field(DeviceParams { omega_r: nyq, ..p }), "resonance");
        assert_eq!(field(DeviceParams { xi: 0.0, ..p }), "damping");
        assert_eq!(field(DeviceParams { xi: 0.71, ..p }), "damping");
        assert_eq!(
            field(DeviceParams {
                window: (-1.0, 72800.0),
                ..p
            }),
            "window"
        );
        assert_eq!(
            field(DeviceParams {
                window: (72700.0, 2e5),
                ..p
            }),
            "window"
        );
        assert_eq!(
            field(DeviceParams {
                window: (72800.0, 72900.0),
                ..p
            }),
            "resonance"
        );
        assert_eq!(
            field(DeviceParams {
                drift_rate: 0.0,
                ..p
            }),
            "drift_rate"
        );
        assert_eq!(
            field(DeviceParams {
                noise_floor: Some(f64::NAN),
                ..p
            }),
            "noise_floor"
        );
        assert_eq!(field(DeviceParams { ts: f64::NAN, ..p }), "ts");
        // A window that fits, whose band would cross Nyquist.
        assert_eq!(
            field(DeviceParams {
                omega_r: nyq - 10.0,
                window: (nyq - 20.0, nyq - 5.0),
                ..p
            }),
            "prefilter_band"
        );
        assert!(p.check_start(p.omega_r).is_ok());
        assert!(p.check_start(1e9).is_err() && p.check_start(f64::NAN).is_err());
    }
}
