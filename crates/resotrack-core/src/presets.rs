//! The named trackers, defined once. Python (`resotrack.scenarios.TRACKERS`), the
//! NumPy oracle's defaults, the Rust benches and the property tests all read them
//! from here; nothing else writes a setting out by hand.
//!
//! Every preset is a [`TrackerSettings`] in physical units, written for the paper's
//! device (72788.73 rad/s at 30 °C, Ts = 1.6e-5 s). Its band-pass and its window
//! are relative to the device's nominal resonance: [`for_resonance`] moves them to
//! another device's (for the paper's device, exactly the numbers below).

use crate::phase_lock::{Acquisition, PhaseLoop, Target};
use crate::rpe::{Clip, Gain, Guard, Regressor, ResetTheta, RpeConfig};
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
};

/// Pass band of the robust trackers' prefilter L(q), rad/s.
pub const BAND: (f64, f64) = (72000.0, 73600.0);
/// A read resonance outside this interval (rad/s) is not used by the robust trackers.
pub const PHYSICAL_INTERVAL: (f64, f64) = (72700.0, 72900.0);
/// The robust trackers' read-out period, s.
pub const CONTINUOUS_READOUT_S: f64 = 0.01;
/// The robust trackers' rate limit on the reference frequency, rad/s per s.
pub const RATE_LIMIT: f64 = 1.0;
/// The robust trackers' sensor guard: threshold (V) and longest hold (s).
pub const SENSOR_GUARD: (f64, Option<f64>) = (0.25, Some(15.0));
/// The robust trackers' Huber clip.
pub const CLIP: Clip = Clip {
    gate: 10.0,
    scale_time: 31250.0,
    sigma0: 5e-6,
};

/// Defaults of the knobs a preset leaves unused (shown in the flat Python form):
/// the Kalman form's r (V²).
pub const DEFAULT_NOISE_VARIANCE: f64 = 1.0;
/// The projection guard's radius.
pub const DEFAULT_RHO: f64 = 0.999999;
/// The clip's scale time constant, samples (1 s).
pub const DEFAULT_SCALE_TIME: f64 = 62500.0;
/// The clip's initial scale and floor, V.
pub const DEFAULT_SIGMA0: f64 = crate::rpe::SIGMA0_DEFAULT;

/// Section III of the paper exactly: λ = 0.99998, P(0) = 100 I, read every 15 s,
/// re-initialised (θ̂ kept) every 30 s, no interval, no rate limit, no guard.
pub const PAPER: TrackerSettings = TrackerSettings {
    estimator: RpeConfig::PAPER,
    prefilter_band: None,
    readout_period_s: 15.0,
    reset: Some((30.0, ResetTheta::Keep)),
    interval: None,
    rate_limit: None,
    sensor_guard: None,
    lock: Lock::Pole,
    excitation: PAPER_RBS,
    acquisition: None,
};

/// The paper's scheme with the re-initialisation restoring the nominal model.
pub const PAPER_RESTORE: TrackerSettings = TrackerSettings {
    reset: Some((30.0, ResetTheta::Initial)),
    ..PAPER
};

/// Continuous read-out (10 ms, interval, rate limit), no reset, no guard.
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
    sensor_guard: Some(SENSOR_GUARD),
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
    sensor_guard: None,
    ..ROBUST
};

/// `robust` with the stability guard projecting instead of rejecting.
pub const ROBUST_PROJECT: TrackerSettings = TrackerSettings {
    estimator: RpeConfig {
        guard: Guard::Project { rho: DEFAULT_RHO },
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
pub const PRESETS: [(&str, TrackerSettings); 11] = [
    ("paper", PAPER),
    ("paper-restore", PAPER_RESTORE),
    ("forgetting-bp", FORGETTING_BP),
    ("kalman", KALMAN),
    ("robust", ROBUST),
    ("robust-oe", ROBUST_OE),
    ("robust-unguarded", ROBUST_UNGUARDED),
    ("robust-project", ROBUST_PROJECT),
    ("robust-oe-aposteriori", ROBUST_OE_APOSTERIORI),
    ("pll", PLL),
    ("hybrid", HYBRID),
];

/// The default tracker of `simulate`, `run` and `evaluate`.
pub const DEFAULT: &str = "pll";

/// The preset called `name`.
pub fn preset(name: &str) -> Option<TrackerSettings> {
    PRESETS.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}

/// A preset for a device whose nominal resonance (at 30 °C) is `omega_nominal`
/// rad/s: the prefilter band and the interval of used read-outs keep their offsets
/// from the nominal resonance ([`crate::OMEGA_R_NOMINAL`] for the numbers above);
/// everything else is unchanged. The paper's device gets the preset to the bit
/// (the offset is 0). A non-finite `omega_nominal` gives a band that
/// [`crate::tracker::TrackerConfig::from_settings`] refuses.
pub fn for_resonance(s: TrackerSettings, omega_nominal: f64) -> TrackerSettings {
    let d = omega_nominal - crate::OMEGA_R_NOMINAL;
    let shift = |(lo, hi): (f64, f64)| (lo + d, hi + d);
    TrackerSettings {
        prefilter_band: s.prefilter_band.map(shift),
        interval: s.interval.map(shift),
        ..s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nominal_device_gets_every_preset_to_the_bit() {
        for (name, s) in PRESETS {
            assert_eq!(for_resonance(s, crate::OMEGA_R_NOMINAL), s, "{name}");
        }
    }

    #[test]
    fn another_device_moves_band_and_window_only() {
        let s = for_resonance(ROBUST, crate::OMEGA_R_NOMINAL + 20.0);
        let (lo, hi) = s.prefilter_band.unwrap();
        assert!((lo - (BAND.0 + 20.0)).abs() < 1e-9 && (hi - (BAND.1 + 20.0)).abs() < 1e-9);
        let (a, b) = s.interval.unwrap();
        assert!(
            (a - (PHYSICAL_INTERVAL.0 + 20.0)).abs() < 1e-9
                && (b - (PHYSICAL_INTERVAL.1 + 20.0)).abs() < 1e-9
        );
        assert_eq!(
            TrackerSettings {
                prefilter_band: ROBUST.prefilter_band,
                interval: ROBUST.interval,
                ..s
            },
            ROBUST
        );
        assert_eq!(for_resonance(PAPER, 1e5), PAPER);
    }
}
