//! The one place where Python's settings become the core's types: strings to enums,
//! None (or ∞) to "off", flat dictionaries to the structured configurations, and
//! back. Every unknown key or bad value is a ValueError naming the field.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use resotrack_core::closed_loop::{BenchSettings, Precision, RefMode};
use resotrack_core::noise::NoiseConfig;
use resotrack_core::phase_lock::{PhaseLoop, Target};
use resotrack_core::plant::PlantParams;
use resotrack_core::presets::{
    DeviceParams, DEFAULT_NOISE_VARIANCE, DEFAULT_SCALE_TIME, DEFAULT_SIGMA0,
    DEFAULT_STABILITY_RADIUS,
};
use resotrack_core::reference::Ramp;
use resotrack_core::rpe::{Clip, Gain, Regressor, ResetTheta, RpeConfig, StabilityGuard};
use resotrack_core::tracker::{Excitation, Lock, TrackerSettings};
use resotrack_core::Error;

/// A core error as a ValueError (its text names the field).
pub fn err(e: Error) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn bad(field: &str, what: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{field}: {what}"))
}

/// None and +∞ mean "off" (−∞ and NaN are passed on, for the core to refuse).
fn off_or(v: Option<f64>) -> Option<f64> {
    v.filter(|x| *x != f64::INFINITY)
}

/// The knobs of the recursion as Python names them (RpeEstimator's keywords, the
/// tracker's fields).
pub struct RpeKnobs<'a> {
    pub method: &'a str,
    pub forgetting_factor: f64,
    pub initial_covariance: f64,
    pub noise_variance: f64,
    pub drift_b: f64,
    pub drift_f: f64,
    pub max_trace: Option<f64>,
    pub stability_guard: &'a str,
    pub stability_radius: f64,
    pub a_posteriori: bool,
    pub equation_error: bool,
    pub outlier_gate: Option<f64>,
    pub scale_time: f64,
    pub sigma0: f64,
    pub max_step: Option<f64>,
}

impl RpeKnobs<'_> {
    /// The core configuration, validated.
    pub fn config(&self) -> PyResult<RpeConfig> {
        let gain = match self.method {
            "forgetting" => Gain::Forgetting {
                lambda: self.forgetting_factor,
            },
            "kalman" => Gain::Kalman {
                r: self.noise_variance,
                q_b: self.drift_b,
                q_f: self.drift_f,
            },
            other => {
                return Err(bad(
                    "method",
                    format!("must be 'forgetting' or 'kalman', got {other:?}"),
                ))
            }
        };
        let stability_guard = match self.stability_guard {
            "reject" => StabilityGuard::Reject,
            "project" => StabilityGuard::Project {
                stability_radius: self.stability_radius,
            },
            other => {
                return Err(bad(
                    "stability_guard",
                    format!("must be 'reject' or 'project', got {other:?}"),
                ))
            }
        };
        let regressor =
            match (self.equation_error, self.a_posteriori) {
                (false, false) => Regressor::OutputError,
                (false, true) => Regressor::OutputErrorAPosteriori,
                (true, false) => Regressor::EquationError,
                (true, true) => return Err(bad(
                    "a_posteriori",
                    "has no meaning with equation_error=True (the regressor holds measurements)",
                )),
            };
        let cfg = RpeConfig {
            gain,
            p0: self.initial_covariance,
            max_trace: off_or(self.max_trace),
            stability_guard,
            regressor,
            clip: off_or(self.outlier_gate).map(|gate| Clip {
                gate,
                scale_time: self.scale_time,
                sigma0: self.sigma0,
            }),
            max_step: off_or(self.max_step),
        };
        cfg.validate().map_err(err)?;
        // The knobs of an option that is off are checked too (drift_f=-1 with
        // method='forgetting' is a mistake even though nothing reads it): the same
        // configuration with every option on must validate.
        let shadow = |gain| RpeConfig {
            gain,
            stability_guard: StabilityGuard::Project {
                stability_radius: self.stability_radius,
            },
            clip: Some(Clip {
                gate: 1.0,
                scale_time: self.scale_time,
                sigma0: self.sigma0,
            }),
            ..cfg
        };
        shadow(Gain::Forgetting {
            lambda: self.forgetting_factor,
        })
        .validate()
        .map_err(err)?;
        shadow(Gain::Kalman {
            r: self.noise_variance,
            q_b: self.drift_b,
            q_f: self.drift_f,
        })
        .validate()
        .map_err(err)?;
        Ok(cfg)
    }
}

/// The names of a tracker's settings, in the order of `resotrack.simulation.TrackerSettings`.
pub const TRACKER_FIELDS: [&str; 38] = [
    "forgetting_factor",
    "initial_covariance",
    "reset_period_s",
    "reset_keep_theta",
    "reset_kind",
    "readout_period_s",
    "omega_min",
    "omega_max",
    "omega_rate_limit",
    "method",
    "noise_variance",
    "drift_b",
    "drift_f",
    "max_trace",
    "stability_guard",
    "stability_radius",
    "a_posteriori",
    "prefilter_band",
    "outlier_gate",
    "scale_time",
    "sigma0",
    "max_step",
    "equation_error",
    "sensor_guard_threshold",
    "sensor_guard_max_hold_s",
    "lock",
    "phase_kp",
    "phase_ki",
    "excitation",
    "excitation_amplitude",
    "excitation_hold_s",
    "acquisition_rate",
    "acquisition_amplitude",
    "acquisition_quiet_s",
    "acquisition_probe",
    "acquisition_crossing",
    "front_end_delay_s",
    "direct_term",
];

/// The settings renamed (issue 27: one name per concept), as (former name, name). A
/// former name is accepted for one release, with a DeprecationWarning naming the new
/// one, and mapped to it; it is never written. Python reads this list
/// (`_core.RENAMED_SETTINGS`) for its keyword arguments, attributes and stored files.
pub const RENAMED_SETTINGS: [(&str, &str); 4] = [
    ("guard", "stability_guard"),
    ("rho", "stability_radius"),
    ("sensor_fault_threshold", "sensor_guard_threshold"),
    ("sensor_max_hold_s", "sensor_guard_max_hold_s"),
];

/// A former setting's name used: the DeprecationWarning that names the new one.
pub fn warn_renamed(py: Python<'_>, old: &str, new: &str) -> PyResult<()> {
    let msg = std::ffi::CString::new(format!(
        "{old}: renamed to {new} (the former name is accepted for one release)"
    ))
    .expect("no NUL in a setting's name");
    PyErr::warn(
        py,
        &py.get_type::<pyo3::exceptions::PyDeprecationWarning>(),
        &msg,
        2,
    )
}

/// A former name's value and the new name's as one (a DeprecationWarning if the
/// former is given; both given: a ValueError naming the former).
pub fn one_of<T>(
    py: Python<'_>,
    old: &str,
    old_v: Option<T>,
    new: &str,
    new_v: Option<T>,
) -> PyResult<Option<T>> {
    match (old_v, new_v) {
        (Some(_), Some(_)) => Err(bad(
            old,
            format!("the former name of {new}: give {new} alone"),
        )),
        (Some(v), None) => {
            warn_renamed(py, old, new)?;
            Ok(Some(v))
        }
        (None, v) => Ok(v),
    }
}

/// `d` with every former name (`RENAMED_SETTINGS`) replaced by its new name, warned
/// (the caller's dictionary is not changed).
pub fn renamed_keys<'py>(d: &Bound<'py, PyDict>) -> PyResult<Bound<'py, PyDict>> {
    let out = d.copy()?;
    for (old, new) in RENAMED_SETTINGS {
        if let Some(v) = out.get_item(old)? {
            let given = out.get_item(new)?;
            one_of(d.py(), old, Some(v.clone()), new, given)?;
            out.del_item(old)?;
            out.set_item(new, v)?;
        }
    }
    Ok(out)
}

/// A narrow band's default hold when a preset has none, s (±50 rad/s around ω_ref).
pub const DEFAULT_EXCITATION_HOLD_S: f64 = 0.125;

/// A tracker's settings as the flat dictionary Python uses (None: off).
pub fn tracker_to_dict<'py>(py: Python<'py>, s: &TrackerSettings) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let e = &s.estimator;
    let (method, lambda, r, q_b, q_f) = match e.gain {
        Gain::Forgetting { lambda } => ("forgetting", lambda, DEFAULT_NOISE_VARIANCE, 0.0, 0.0),
        Gain::Kalman { r, q_b, q_f } => ("kalman", resotrack_core::rpe::PAPER_LAMBDA, r, q_b, q_f),
    };
    d.set_item("forgetting_factor", lambda)?;
    d.set_item("initial_covariance", e.p0)?;
    d.set_item("reset_period_s", s.reset.map(|r| r.0))?;
    d.set_item(
        "reset_keep_theta",
        s.reset.is_none_or(|r| r.1 != ResetTheta::Initial),
    )?;
    d.set_item("reset_kind", reset_kind_name(s.reset.map(|r| r.1)))?;
    d.set_item("readout_period_s", s.readout_period_s)?;
    d.set_item("omega_min", s.interval.map(|i| i.0))?;
    d.set_item("omega_max", s.interval.map(|i| i.1))?;
    d.set_item("omega_rate_limit", s.rate_limit)?;
    d.set_item("method", method)?;
    d.set_item("noise_variance", r)?;
    d.set_item("drift_b", q_b)?;
    d.set_item("drift_f", q_f)?;
    d.set_item("max_trace", e.max_trace)?;
    let (guard, radius) = match e.stability_guard {
        StabilityGuard::Reject => ("reject", DEFAULT_STABILITY_RADIUS),
        StabilityGuard::Project { stability_radius } => ("project", stability_radius),
    };
    d.set_item("stability_guard", guard)?;
    d.set_item("stability_radius", radius)?;
    d.set_item(
        "a_posteriori",
        e.regressor == Regressor::OutputErrorAPosteriori,
    )?;
    d.set_item(
        "prefilter_band",
        s.prefilter_band
            .map(|(lo, hi)| PyTuple::new(py, [lo, hi]))
            .transpose()?,
    )?;
    let (gate, scale_time, sigma0) = match e.clip {
        Some(c) => (Some(c.gate), c.scale_time, c.sigma0),
        None => (None, DEFAULT_SCALE_TIME, DEFAULT_SIGMA0),
    };
    d.set_item("outlier_gate", gate)?;
    d.set_item("scale_time", scale_time)?;
    d.set_item("sigma0", sigma0)?;
    d.set_item("max_step", e.max_step)?;
    d.set_item("equation_error", e.regressor == Regressor::EquationError)?;
    d.set_item("sensor_guard_threshold", s.sensor_guard_threshold)?;
    d.set_item("sensor_guard_max_hold_s", s.sensor_guard_max_hold_s)?;
    let (lock, lp) = match s.lock {
        Lock::Pole => ("pole", resotrack_core::presets::PHASE_LOOP),
        Lock::Phase(lp, Target::Nominal) => ("phase", lp),
        Lock::Phase(lp, Target::Model) => ("hybrid", lp),
    };
    d.set_item("lock", lock)?;
    d.set_item("phase_kp", lp.kp)?;
    d.set_item("phase_ki", lp.ki)?;
    let (kind, a, hold) = match s.excitation {
        Excitation::None => (None, 0.0, DEFAULT_EXCITATION_HOLD_S),
        Excitation::Rbs { amplitude } => (Some("rbs"), amplitude, DEFAULT_EXCITATION_HOLD_S),
        Excitation::NarrowBand { amplitude, hold_s } => (Some("narrowband"), amplitude, hold_s),
    };
    d.set_item("excitation", kind)?;
    d.set_item("excitation_amplitude", a)?;
    d.set_item("excitation_hold_s", hold)?;
    let acq = s
        .acquisition
        .unwrap_or(resotrack_core::presets::ACQUISITION);
    d.set_item("acquisition_rate", s.acquisition.map(|a| a.rate))?;
    d.set_item("acquisition_amplitude", acq.amplitude)?;
    d.set_item("acquisition_quiet_s", acq.quiet_s)?;
    d.set_item("acquisition_probe", acq.probe)?;
    d.set_item("acquisition_crossing", acq.crossing)?;
    d.set_item("front_end_delay_s", s.front_end_delay_s)?;
    d.set_item("direct_term", s.direct_term)?;
    Ok(d)
}

/// Refuses keys that are not in `known`, naming the first.
pub fn check_keys(d: &Bound<'_, PyDict>, what: &str, known: &[&str]) -> PyResult<()> {
    for k in d.keys() {
        let k: String = k.extract().map_err(|_| bad(what, "keys must be strings"))?;
        if !known.contains(&k.as_str()) {
            return Err(bad(
                &k,
                format!("unknown {what} setting (known: {})", known.join(", ")),
            ));
        }
    }
    Ok(())
}

/// d[key] as T, `default` if absent; a bad type names the key.
fn get<'py, T>(d: &Bound<'py, PyDict>, key: &str, default: T) -> PyResult<T>
where
    T: FromPyObjectOwned<'py>,
    for<'a> <T as FromPyObject<'a, 'py>>::Error: Into<PyErr>,
{
    match d.get_item(key)? {
        None => Ok(default),
        Some(v) => v.extract::<T>().map_err(|e| {
            let e: PyErr = e.into();
            bad(key, format!("wrong type ({e})"))
        }),
    }
}

/// A tracker's settings from the flat dictionary (missing keys: the paper's values).
/// The key `name` is allowed and ignored (a label). The keys are read stage by
/// stage, in this order (the first bad one is the one named): the estimator, the
/// re-initialisation, the read-out's interval, the sensor guard, the prefilter,
/// the lock, the excitation, the acquisition, then the read-out's period and
/// rate limit.
pub fn tracker_from_dict(d: &Bound<'_, PyDict>) -> PyResult<TrackerSettings> {
    let d = &renamed_keys(d)?;
    let mut known: Vec<&str> = TRACKER_FIELDS.to_vec();
    known.push("name");
    check_keys(d, "tracker", &known)?;
    let paper = resotrack_core::presets::PAPER;
    let estimator = estimator_from_dict(d)?;
    let reset = reset_from_dict(d, paper.reset.map(|r| r.0))?;
    let interval = interval_from_dict(d)?;
    let threshold: Option<f64> = off_or(get(d, "sensor_guard_threshold", None)?);
    let max_hold: Option<f64> = off_or(get(d, "sensor_guard_max_hold_s", None)?);
    let band: Option<(f64, f64)> = get(d, "prefilter_band", None)?;
    let lock = lock_from_dict(d)?;
    let excitation = excitation_from_dict(d, paper.excitation)?;
    let acquisition = acquisition_from_dict(d)?;
    Ok(TrackerSettings {
        acquisition,
        lock,
        excitation,
        estimator,
        prefilter_band: band,
        readout_period_s: get(d, "readout_period_s", paper.readout_period_s)?,
        reset,
        interval,
        rate_limit: off_or(get(d, "omega_rate_limit", None)?),
        sensor_guard_threshold: threshold,
        sensor_guard_max_hold_s: max_hold,
        front_end_delay_s: get(d, "front_end_delay_s", paper.front_end_delay_s)?,
        direct_term: get(d, "direct_term", paper.direct_term)?,
    })
}

/// The estimator's configuration from the recursion's keys (`method`,
/// `forgetting_factor`, ..., `max_step`).
fn estimator_from_dict(d: &Bound<'_, PyDict>) -> PyResult<RpeConfig> {
    let method: String = get(d, "method", "forgetting".to_string())?;
    let guard: String = get(d, "stability_guard", "reject".to_string())?;
    RpeKnobs {
        method: &method,
        forgetting_factor: get(d, "forgetting_factor", resotrack_core::rpe::PAPER_LAMBDA)?,
        initial_covariance: get(d, "initial_covariance", resotrack_core::rpe::PAPER_P0)?,
        noise_variance: get(d, "noise_variance", DEFAULT_NOISE_VARIANCE)?,
        drift_b: get(d, "drift_b", 0.0)?,
        drift_f: get(d, "drift_f", 0.0)?,
        max_trace: get(d, "max_trace", None)?,
        stability_guard: &guard,
        stability_radius: get(d, "stability_radius", DEFAULT_STABILITY_RADIUS)?,
        a_posteriori: get(d, "a_posteriori", false)?,
        equation_error: get(d, "equation_error", false)?,
        outlier_gate: get(d, "outlier_gate", None)?,
        scale_time: get(d, "scale_time", DEFAULT_SCALE_TIME)?,
        sigma0: get(d, "sigma0", DEFAULT_SIGMA0)?,
        max_step: get(d, "max_step", None)?,
    }
    .config()
}

/// The re-initialisation schedule (`reset_period_s`, default `paper_period`;
/// `reset_keep_theta`, `reset_kind`): None for none.
fn reset_from_dict(
    d: &Bound<'_, PyDict>,
    paper_period: Option<f64>,
) -> PyResult<Option<(f64, ResetTheta)>> {
    let reset_period: Option<f64> = get(d, "reset_period_s", paper_period)?;
    let keep: bool = get(d, "reset_keep_theta", true)?;
    let kind: String = get(d, "reset_kind", "all".to_string())?;
    let how = reset_how(keep, &kind)?;
    Ok(reset_period.map(|p| (p, how)))
}

/// The interval of used readings (`omega_min`, `omega_max`, rad/s; either open).
fn interval_from_dict(d: &Bound<'_, PyDict>) -> PyResult<Option<(f64, f64)>> {
    let omega_min: Option<f64> = off_or(get(d, "omega_min", None)?);
    let omega_max: Option<f64> = off_or(get(d, "omega_max", None)?);
    Ok(match (omega_min, omega_max) {
        (None, None) => None,
        (lo, hi) => Some((lo.unwrap_or(0.0), hi.unwrap_or(f64::MAX))),
    })
}

/// The lock (`lock`: 'pole', 'phase' or 'hybrid'; a phase loop's `phase_kp`,
/// `phase_ki`, validated).
fn lock_from_dict(d: &Bound<'_, PyDict>) -> PyResult<Lock> {
    let lp = PhaseLoop {
        kp: get(d, "phase_kp", resotrack_core::presets::PHASE_LOOP.kp)?,
        ki: get(d, "phase_ki", resotrack_core::presets::PHASE_LOOP.ki)?,
    };
    let lock_name: String = get(d, "lock", "pole".to_string())?;
    let lock = match lock_name.as_str() {
        "pole" => Lock::Pole,
        "phase" => Lock::Phase(lp, Target::Nominal),
        "hybrid" => Lock::Phase(lp, Target::Model),
        other => {
            return Err(bad(
                "lock",
                format!("must be 'pole', 'phase' or 'hybrid', got {other:?}"),
            ))
        }
    };
    if !matches!(lock, Lock::Pole) {
        lp.validate().map_err(err)?;
    }
    Ok(lock)
}

/// The excitation (`excitation`: 'rbs', 'narrowband' or None;
/// `excitation_amplitude`, V; `excitation_hold_s`, s); missing keys: `paper`'s.
fn excitation_from_dict(d: &Bound<'_, PyDict>, paper: Excitation) -> PyResult<Excitation> {
    let (paper_kind, paper_a) = match paper {
        Excitation::Rbs { amplitude } => (Some("rbs".to_string()), amplitude),
        _ => (None, 0.0),
    };
    let kind: Option<String> = get(d, "excitation", paper_kind)?;
    let amplitude: f64 = get(d, "excitation_amplitude", paper_a)?;
    if !(amplitude.is_finite() && amplitude >= 0.0) {
        return Err(bad(
            "excitation_amplitude",
            format!("must be finite and >= 0 V, got {amplitude}"),
        ));
    }
    let hold_s: f64 = get(d, "excitation_hold_s", DEFAULT_EXCITATION_HOLD_S)?;
    Ok(match kind.as_deref() {
        None | Some("none") => Excitation::None,
        Some("rbs" | "narrowband") if amplitude == 0.0 => Excitation::None,
        Some("rbs") => Excitation::Rbs { amplitude },
        Some("narrowband") => {
            if !(hold_s.is_finite() && hold_s > 0.0) {
                return Err(bad(
                    "excitation_hold_s",
                    format!("must be finite and > 0 s, got {hold_s}"),
                ));
            }
            Excitation::NarrowBand { amplitude, hold_s }
        }
        Some(other) => {
            return Err(bad(
                "excitation",
                format!("must be 'rbs', 'narrowband' or None, got {other:?}"),
            ))
        }
    })
}

/// The phase lock's acquisition (`acquisition_rate`, rad/s per s: None or +inf
/// for none; `acquisition_amplitude`, `acquisition_quiet_s`, `acquisition_probe`,
/// `acquisition_crossing`).
fn acquisition_from_dict(
    d: &Bound<'_, PyDict>,
) -> PyResult<Option<resotrack_core::phase_lock::Acquisition>> {
    let base = resotrack_core::presets::ACQUISITION;
    let amplitude: f64 = get(d, "acquisition_amplitude", base.amplitude)?;
    let quiet_s: f64 = get(d, "acquisition_quiet_s", base.quiet_s)?;
    let probe: f64 = get(d, "acquisition_probe", base.probe)?;
    let crossing: f64 = get(d, "acquisition_crossing", base.crossing)?;
    Ok(off_or(get(d, "acquisition_rate", None)?).map(|rate| {
        resotrack_core::phase_lock::Acquisition {
            rate,
            amplitude,
            quiet_s,
            probe,
            crossing,
            ..base
        }
    }))
}

/// What a re-initialisation does, from `reset_keep_theta` and `reset_kind`
/// ('all': P and the filter states, θ̂ kept or restored; 'covariance': P alone, θ̂
/// and the filter states kept).
pub fn reset_how(keep_theta: bool, kind: &str) -> PyResult<ResetTheta> {
    match (kind, keep_theta) {
        ("all", true) => Ok(ResetTheta::Keep),
        ("all", false) => Ok(ResetTheta::Initial),
        ("covariance", true) => Ok(ResetTheta::CovarianceOnly),
        ("covariance", false) => Err(bad(
            "reset_keep_theta",
            "must be True with reset_kind='covariance' (a reset of P alone keeps theta and the filter states)",
        )),
        (other, _) => Err(bad("reset_kind", format!("must be 'all' or 'covariance', got {other:?}"))),
    }
}

/// The name of a re-initialisation's kind ('all' when there is none).
pub fn reset_kind_name(how: Option<ResetTheta>) -> &'static str {
    match how {
        Some(ResetTheta::CovarianceOnly) => "covariance",
        _ => "all",
    }
}

/// The bench's settings as a dictionary.
pub fn bench_to_dict<'py>(py: Python<'py>, b: &BenchSettings) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("u_limit", b.u_limit)?;
    d.set_item("amplitude", b.amplitude)?;
    d.set_item("ramp_s", b.ramp_s)?;
    d.set_item("ramp", ramp_name(b.ramp))?;
    d.set_item("peaks_from_s", b.peaks_from_s)?;
    d.set_item("omega_err_from_s", b.omega_err_from_s)?;
    Ok(d)
}

/// The ramp named `ramp`.
pub fn parse_ramp(ramp: &str) -> PyResult<Ramp> {
    match ramp {
        "linear" => Ok(Ramp::Linear),
        "raised-cosine" => Ok(Ramp::RaisedCosine),
        other => Err(bad(
            "ramp",
            format!("must be 'linear' or 'raised-cosine', got {other:?}"),
        )),
    }
}

/// The name of a ramp.
pub fn ramp_name(r: Ramp) -> &'static str {
    match r {
        Ramp::Linear => "linear",
        Ramp::RaisedCosine => "raised-cosine",
    }
}

/// The reference mode named `mode`.
pub fn parse_mode(mode: &str) -> PyResult<RefMode> {
    match mode {
        "fixed" => Ok(RefMode::Fixed),
        "oracle" => Ok(RefMode::Oracle),
        "adaptive" => Ok(RefMode::Adaptive),
        other => Err(bad(
            "mode",
            format!("must be 'fixed', 'oracle' or 'adaptive', got {other:?}"),
        )),
    }
}

/// The precisions the loop's tracker runs in, by name (the default first).
pub const PRECISIONS: [&str; 2] = ["f64", "f32"];

/// The precision named `precision` ('f64' or 'f32').
pub fn parse_precision(precision: &str) -> PyResult<Precision> {
    match precision {
        "f64" => Ok(Precision::F64),
        "f32" => Ok(Precision::F32),
        other => Err(bad(
            "precision",
            format!("must be 'f64' or 'f32', got {other:?}"),
        )),
    }
}

/// The name of a precision.
pub fn precision_name(p: Precision) -> &'static str {
    match p {
        Precision::F64 => "f64",
        Precision::F32 => "f32",
    }
}

/// The plant (eq. (1)) from {xi, omega_n, k, kf}.
pub fn plant_from_dict(d: &Bound<'_, PyDict>) -> PyResult<PlantParams> {
    check_keys(d, "plant", &["xi", "omega_n", "k", "kf"])?;
    let need = |k: &str| -> PyResult<f64> {
        d.get_item(k)?
            .ok_or_else(|| bad(k, "missing plant setting"))?
            .extract::<f64>()
            .map_err(|e| bad(k, format!("wrong type ({e})")))
    };
    plant_params(need("xi")?, need("omega_n")?, need("k")?, need("kf")?)
}

/// The plant (eq. (1)) from its parameters, validated.
pub fn plant_params(xi: f64, omega_n: f64, k: f64, kf: f64) -> PyResult<PlantParams> {
    let p = PlantParams { xi, omega_n, k, kf };
    p.validate().map_err(err)?;
    Ok(p)
}

/// The noise source from {lp_b, lp_a, lp_gain, floor_rms, warmup}
/// (`resotrack.noise.NoiseModel.core_args()`).
pub fn noise_from_dict(d: &Bound<'_, PyDict>) -> PyResult<NoiseConfig> {
    check_keys(
        d,
        "noise",
        &["lp_b", "lp_a", "lp_gain", "floor_rms", "warmup"],
    )?;
    let item = |k: &str| -> PyResult<Bound<'_, PyAny>> {
        d.get_item(k)?
            .ok_or_else(|| bad(k, "missing noise setting"))
    };
    let lp_b: [f64; 3] = item("lp_b")?.extract().map_err(|e| bad("noise_lp_b", e))?;
    let lp_a: [f64; 2] = item("lp_a")?.extract().map_err(|e| bad("noise_lp_a", e))?;
    let lp_gain: f64 = item("lp_gain")?
        .extract()
        .map_err(|e| bad("noise_lp_gain", e))?;
    let floor_rms: f64 = item("floor_rms")?
        .extract()
        .map_err(|e| bad("noise_floor", e))?;
    let warmup: u32 = item("warmup")?
        .extract()
        .map_err(|e| bad("noise_warmup", e))?;
    noise_config(lp_b, lp_a, lp_gain, floor_rms, warmup)
}

/// Checks the noise source's coefficients, naming the field.
pub fn noise_config(
    lp_b: [f64; 3],
    lp_a: [f64; 2],
    lp_gain: f64,
    floor_rms: f64,
    warmup: u32,
) -> PyResult<NoiseConfig> {
    if !(lp_b.iter().chain(&lp_a).all(|v| v.is_finite())) {
        return Err(bad("noise_lp", "filter coefficients must be finite"));
    }
    if !(lp_gain.is_finite() && lp_gain >= 0.0) {
        return Err(bad("noise_lp_gain", "must be finite and >= 0"));
    }
    if !(floor_rms.is_finite() && floor_rms >= 0.0) {
        return Err(bad("noise_floor", "must be finite and >= 0 V"));
    }
    Ok(NoiseConfig {
        lp_b,
        lp_a,
        lp_gain,
        floor_rms,
        warmup,
    })
}

/// The keys of a device as the core takes it (`resotrack.device.Device.core_args()`).
pub const DEVICE_FIELDS: [&str; 11] = [
    "ts",
    "omega_r",
    "xi",
    "k",
    "window",
    "drift_rate",
    "amplitude",
    "u_limit",
    "noise_floor",
    "model_theta_sd",
    "delay",
];

/// The device (`presets::DeviceParams`) from its dict: every key of DEVICE_FIELDS
/// (noise_floor and model_theta_sd may be None), validated; a refusal names the key.
pub fn device_from_dict(d: &Bound<'_, PyDict>) -> PyResult<DeviceParams> {
    check_keys(d, "device", &DEVICE_FIELDS)?;
    let item = |k: &str| -> PyResult<Bound<'_, PyAny>> {
        d.get_item(k)?
            .ok_or_else(|| bad(k, "missing device setting"))
    };
    let num = |k: &str| -> PyResult<f64> {
        item(k)?
            .extract::<f64>()
            .map_err(|e| bad(k, format!("wrong type ({e})")))
    };
    let window: (f64, f64) = item("window")?
        .extract()
        .map_err(|e| bad("window", format!("must be (low, high) in rad/s ({e})")))?;
    let noise_floor: Option<f64> = item("noise_floor")?
        .extract()
        .map_err(|e| bad("noise_floor", format!("wrong type ({e})")))?;
    let model_theta_sd: Option<[f64; 6]> = item("model_theta_sd")?
        .extract()
        .map_err(|e| bad("model_theta_sd", format!("must be 6 numbers or None ({e})")))?;
    let dev = DeviceParams {
        ts: num("ts")?,
        omega_r: num("omega_r")?,
        xi: num("xi")?,
        k: num("k")?,
        window,
        drift_rate: num("drift_rate")?,
        amplitude: num("amplitude")?,
        u_limit: num("u_limit")?,
        noise_floor,
        model_theta_sd,
        delay: num("delay")?,
    };
    dev.validate().map_err(err)?;
    Ok(dev)
}

/// The device as its dict (the inverse of `device_from_dict`).
pub fn device_to_dict<'py>(py: Python<'py>, d: &DeviceParams) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("ts", d.ts)?;
    out.set_item("omega_r", d.omega_r)?;
    out.set_item("xi", d.xi)?;
    out.set_item("k", d.k)?;
    out.set_item("window", PyTuple::new(py, [d.window.0, d.window.1])?)?;
    out.set_item("drift_rate", d.drift_rate)?;
    out.set_item("amplitude", d.amplitude)?;
    out.set_item("u_limit", d.u_limit)?;
    out.set_item("noise_floor", d.noise_floor)?;
    out.set_item("model_theta_sd", d.model_theta_sd)?;
    out.set_item("delay", d.delay)?;
    Ok(out)
}
