//! The named trackers' settings from the core's presets, their normalisation,
//! the band-pass design and the float32 rule.

use crate::settings;
use crate::settings::err;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use resotrack_core::closed_loop::BENCH;
use resotrack_core::prefilter::butter_bandpass as core_butter_bandpass;
use resotrack_core::presets;
use resotrack_core::reference::ReferenceConfig;
use resotrack_core::tracker::TrackerConfig;

/// Every named tracker's settings as flat dicts (None: off), from the core's presets,
/// for `device` (the dict of `resotrack.device.Device.core_args()`; None: the paper's):
/// every device-dependent setting derived by `presets::for_device`.
#[pyfunction]
#[pyo3(signature = (device=None))]
pub(crate) fn tracker_presets<'py>(
    py: Python<'py>,
    device: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let dev = match device {
        None => presets::DeviceParams::PAPER,
        Some(d) => settings::device_from_dict(d)?,
    };
    let d = PyDict::new(py);
    for (name, _) in presets::PRESETS.iter() {
        let s = presets::for_device(name, &dev)
            .expect("a preset of PRESETS")
            .map_err(|e| PyValueError::new_err(format!("device: {e}")))?;
        d.set_item(*name, settings::tracker_to_dict(py, &s)?)?;
    }
    Ok(d)
}

/// The bench's settings (`BENCH_DEFAULTS`) for `device` (as `tracker_presets`): its drive
/// amplitude and rail, the reference's ramp in the resonator's time constant.
#[pyfunction]
pub(crate) fn bench_for_device<'py>(
    py: Python<'py>,
    device: &Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyDict>> {
    let dev = settings::device_from_dict(device)?;
    let b = presets::bench_for_device(&dev)
        .map_err(|e| PyValueError::new_err(format!("device: {e}")))?;
    settings::bench_to_dict(py, &b)
}

/// The flat settings dict normalised by the core (unknown keys and bad values
/// refused, naming the field): what the core will run.
#[pyfunction]
pub(crate) fn normalize_tracker<'py>(
    py: Python<'py>,
    settings: &Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = settings::tracker_from_dict(settings)?;
    // Everything the coefficients need is checked too (band, periods, guard), at Ts.
    let reference = ReferenceConfig {
        amplitude: BENCH.amplitude,
        ramp_samples: 0,
        ramp: BENCH.ramp,
    };
    // A stand-in model with a damped complex pole at a resonance the settings allow
    // (the read-out interval's middle, else the nominal; a phase loop reads its target
    // from theta0), sampled at Ts or, for a device above its Nyquist, fast enough for
    // the band and the interval: only the settings are checked here.
    let omega = s
        .interval
        .map_or(resotrack_core::OMEGA_R_NOMINAL, |(lo, hi)| 0.5 * (lo + hi));
    let top = [
        s.prefilter_band.map(|b| b.1),
        s.interval.map(|i| i.1),
        Some(omega),
    ]
    .into_iter()
    .flatten()
    .fold(0.0f64, f64::max);
    let ts = if top.is_finite() && top >= 0.5 * core::f64::consts::PI / resotrack_core::TS {
        0.25 * core::f64::consts::PI / top
    } else {
        resotrack_core::TS
    };
    let (r, c) = (0.99999, (omega * ts).cos());
    let theta0 = [1.0, 0.0, 0.0, -2.0 * r * c, r * r, 0.0];
    TrackerConfig::from_settings(&s, ts, theta0, omega, reference)
    .map_err(err)?;
    settings::tracker_to_dict(py, &s)
}

/// The second-order Butterworth band-pass (low, high in rad/s, ts in s) as two
/// biquad sections [[b0, b1, b2, a1, a2], ...] (a0 = 1), equal to
/// scipy.signal.butter(2, ..., btype="bandpass", output="sos").
#[pyfunction]
pub(crate) fn butter_bandpass(low: f64, high: f64, ts: f64) -> PyResult<Vec<[f64; 5]>> {
    let c = core_butter_bandpass(low, high, ts).map_err(err)?;
    Ok(c.sections.iter().map(|s| s.to_array()).collect())
}

/// Whether the tracker of the flat settings `tracker` runs in float32
/// (precision="f32"): the phase lock at the nominal target (lock="phase") and the
/// pole lock (lock="pole"), every estimator form; not the hybrid.
#[pyfunction]
pub(crate) fn runs_in_float32(tracker: &Bound<'_, PyDict>) -> PyResult<bool> {
    let s = settings::tracker_from_dict(tracker)?;
    Ok(resotrack_core::tracker32::runs_in_float32(&s))
}

/// The presets' constants as a dict (`_core.PRESET_CONSTANTS`): the band, the
/// physical interval and the acquisition's settings.
pub(crate) fn preset_constants(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let lim = PyDict::new(py);
    lim.set_item("band", presets::BAND)?;
    lim.set_item("physical_interval", presets::PHYSICAL_INTERVAL)?;
    let acq = PyDict::new(py);
    let a = presets::ACQUISITION;
    acq.set_item("rate", a.rate)?;
    acq.set_item("amplitude", a.amplitude)?;
    acq.set_item("enter", a.enter)?;
    acq.set_item("leave", a.leave)?;
    acq.set_item("blocks", a.blocks)?;
    acq.set_item("quiet_s", a.quiet_s)?;
    acq.set_item("probe", a.probe)?;
    acq.set_item("crossing", a.crossing)?;
    lim.set_item("acquisition", acq)?;
    Ok(lim)
}

/// The estimator's front-end delay taps (h0, h1) for a delay of `delay_s` s at `ts` s,
/// exact at `omega` rad/s (`estimator::InputDelay::matched`), None for no delay: what
/// the trim fits the model's B through (`Device.theta(front_end_delay=...)`).
#[pyfunction]
pub(crate) fn input_delay_taps(delay_s: f64, ts: f64, omega: f64) -> PyResult<Option<(f64, f64)>> {
    resotrack_core::estimator::InputDelay::matched(delay_s, ts, omega)
        .map(|d| d.map(|d| d.taps))
        .map_err(crate::settings::err)
}
