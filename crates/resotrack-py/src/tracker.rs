//! `Tracker` and `Tracker32`: the tracker of Fig. 5 on a recording, in float64
//! and float32, and the read-out columns their `run` returns.

use crate::conversion::{bytes_to_words, check_recording, floats, real, values, words_to_bytes};
use crate::settings;
use crate::settings::err;
use numpy::PyArray1;
use numpy::PyArrayMethods;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use resotrack_core::closed_loop::BENCH;
use resotrack_core::readout::{ReadoutCounts, ReadoutEvent};
use resotrack_core::reference::ReferenceConfig;
use resotrack_core::rpe::Counts as EstimatorCounts;
use resotrack_core::snapshot::Reader;
use resotrack_core::track::Track;
use resotrack_core::tracker::TrackerSettings;
use resotrack_core::tracker::{Tracker as CoreTracker, TrackerConfig, N_THETA};
use resotrack_core::tracker32::{Lock32State, Tracker32 as CoreTracker32};

/// Reference coefficients from the bench's physical settings.
pub(crate) fn reference_config(
    amplitude: f64,
    ramp_s: f64,
    ramp: &str,
    ts: f64,
) -> PyResult<ReferenceConfig> {
    ReferenceConfig::from_physical(amplitude, ramp_s, settings::parse_ramp(ramp)?, ts).map_err(err)
}

/// The tracker's coefficients from its flat settings and its context.
pub(crate) fn tracker_config(
    tracker: &Bound<'_, PyDict>,
    theta0: Vec<f64>,
    ts: f64,
    omega_start: f64,
    reference: ReferenceConfig,
) -> PyResult<TrackerConfig> {
    let s = settings::tracker_from_dict(tracker)?;
    config_from_settings(&s, theta0, ts, omega_start, reference)
}

/// The tracker's coefficients from its settings and its context.
fn config_from_settings(
    s: &TrackerSettings,
    theta0: Vec<f64>,
    ts: f64,
    omega_start: f64,
    reference: ReferenceConfig,
) -> PyResult<TrackerConfig> {
    let theta0: [f64; N_THETA] = theta0.as_slice().try_into().map_err(|_| {
        PyValueError::new_err(format!(
            "theta0: the tracker identifies the full model, length {N_THETA}, got {}",
            theta0.len()
        ))
    })?;
    TrackerConfig::from_settings(s, ts, theta0, omega_start, reference).map_err(err)
}

/// What a tracker was built from (the settings as validated, and the arguments of
/// its constructor): pickle rebuilds the tracker from them through the same
/// constructor, then restores the state of every stage.
#[derive(Clone, Debug)]
pub(crate) struct Inputs {
    settings: TrackerSettings,
    theta0: Vec<f64>,
    ts: f64,
    omega_start: f64,
    amplitude: f64,
    ramp_s: f64,
    ramp: String,
}

/// A fingerprint of a configuration: FNV-1a of its Debug text (every float in
/// its shortest round-trip form, so equal text is equal coefficients). A state's
/// words carry the one of the configuration they were saved under, and are
/// refused onto another.
fn fingerprint(cfg: &impl core::fmt::Debug) -> u64 {
    format!("{cfg:?}")
        .bytes()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
        })
}

/// Reads the words after the fingerprint: Σ ε² and its count, then the tracker's
/// (restored by `restore`); refuses words saved under another configuration.
fn read_words(
    words: &[u64],
    fp: u64,
    restore: impl FnOnce(&mut Reader<'_>) -> Result<(), resotrack_core::Error>,
) -> PyResult<(f64, u64)> {
    let mut r = Reader::new(words);
    if r.word().map_err(err)? != fp {
        return Err(err(resotrack_core::snapshot::BAD_SNAPSHOT));
    }
    let err2 = (r.f64().map_err(err)?, r.word().map_err(err)?);
    restore(&mut r).map_err(err)?;
    r.finish().map_err(err)?;
    Ok(err2)
}

/// An error of a state's contents, named `state`.
fn in_state(py: Python<'_>, e: PyErr) -> PyErr {
    PyValueError::new_err(format!("state: {}", e.value(py)))
}

/// A state that is not a tracker's of this type.
fn bad_state(kind: &str) -> PyErr {
    PyValueError::new_err(format!(
        "state: expected the state of a {kind}'s __getstate__ (settings, theta0, ts, \
         omega_start, amplitude, ramp_s, ramp, bytes)"
    ))
}

impl Inputs {
    /// The inputs of a constructor call, checked.
    #[allow(clippy::too_many_arguments)]
    fn new(
        settings: &Bound<'_, PyDict>,
        theta0: Vec<f64>,
        ts: f64,
        omega_start: f64,
        amplitude: f64,
        ramp_s: f64,
        ramp: &str,
    ) -> PyResult<(Self, TrackerConfig)> {
        let inputs = Self {
            settings: settings::tracker_from_dict(settings)?,
            theta0,
            ts,
            omega_start,
            amplitude,
            ramp_s,
            ramp: ramp.to_string(),
        };
        let cfg = inputs.config()?;
        Ok((inputs, cfg))
    }
    /// The configuration, validated as a new one.
    fn config(&self) -> PyResult<TrackerConfig> {
        let r = reference_config(self.amplitude, self.ramp_s, &self.ramp, self.ts)?;
        config_from_settings(
            &self.settings,
            self.theta0.clone(),
            self.ts,
            self.omega_start,
            r,
        )
    }
    /// ((settings, theta0), {ts, omega_start, amplitude, ramp_s, ramp}).
    fn newargs<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        let kw = PyDict::new(py);
        kw.set_item("ts", self.ts)?;
        kw.set_item("omega_start", self.omega_start)?;
        kw.set_item("amplitude", self.amplitude)?;
        kw.set_item("ramp_s", self.ramp_s)?;
        kw.set_item("ramp", &self.ramp)?;
        let d = settings::tracker_to_dict(py, &self.settings)?;
        Ok((
            PyTuple::new(
                py,
                [
                    d.into_any(),
                    self.theta0.clone().into_pyobject(py)?.into_any(),
                ],
            )?,
            kw,
        ))
    }
    /// The state tuple: the inputs, then the words as bytes.
    fn state<'py>(&self, py: Python<'py>, words: &[u64]) -> PyResult<Bound<'py, PyTuple>> {
        let d = settings::tracker_to_dict(py, &self.settings)?;
        PyTuple::new(
            py,
            [
                d.into_any(),
                self.theta0.clone().into_pyobject(py)?.into_any(),
                self.ts.into_pyobject(py)?.into_any(),
                self.omega_start.into_pyobject(py)?.into_any(),
                self.amplitude.into_pyobject(py)?.into_any(),
                self.ramp_s.into_pyobject(py)?.into_any(),
                self.ramp.as_str().into_pyobject(py)?.into_any(),
                words_to_bytes(py, words).into_any(),
            ],
        )
    }
    /// The inputs, the configuration (validated as a new one) and the words of a
    /// state tuple; anything else is refused naming `state`.
    fn from_state(
        state: &Bound<'_, PyAny>,
        kind: &str,
    ) -> PyResult<(Self, TrackerConfig, Vec<u64>)> {
        let t = state.cast::<PyTuple>().map_err(|_| bad_state(kind))?;
        if t.len() != 8 {
            return Err(bad_state(kind));
        }
        let d = t.get_item(0)?;
        let d = d.cast::<PyDict>().map_err(|_| bad_state(kind))?;
        let (inputs, cfg) = Self::new(
            d,
            t.get_item(1)?.extract().map_err(|_| bad_state(kind))?,
            t.get_item(2)?.extract().map_err(|_| bad_state(kind))?,
            t.get_item(3)?.extract().map_err(|_| bad_state(kind))?,
            t.get_item(4)?.extract().map_err(|_| bad_state(kind))?,
            t.get_item(5)?.extract().map_err(|_| bad_state(kind))?,
            &t.get_item(6)?
                .extract::<String>()
                .map_err(|_| bad_state(kind))?,
        )
        .map_err(|e| in_state(state.py(), e))?;
        let words = bytes_to_words(&t.get_item(7)?)?;
        Ok((inputs, cfg, words))
    }
}

/// Status codes of a read-out in Tracker.run's result.
pub(crate) const READOUT_USED: u8 = 0;
pub(crate) const READOUT_REFUSED: u8 = 1;
pub(crate) const READOUT_HELD: u8 = 2;

/// The tracker of Fig. 5 as one unit: prefilter, estimator, read-out, sensor guard
/// and the reference of eq. (9). It sees nothing but u(t−1) and x(t).
///
/// Tracker(settings, theta0, *, ts=TS, omega_start=OMEGA_R_NOMINAL, amplitude=0.5,
/// ramp_s=4.0, ramp="raised-cosine")
///
/// settings: the flat dict of a tracker (resotrack.scenarios.TRACKERS[name].settings(),
/// or tracker_presets()[name]); theta0: the initial model (b1, b2, b3, f1, f2, f3);
/// ts in s; omega_start: where the reference starts, rad/s; amplitude in V; ramp_s in s.
#[pyclass(module = "resotrack._core", name = "Tracker")]
#[derive(Clone)]
pub(crate) struct Tracker {
    pub(crate) inner: CoreTracker,
    /// Σ ε² and the samples in it since the last read-out (across run() calls).
    pub(crate) err2: (f64, u64),
    /// What it was built from (for pickle).
    pub(crate) inputs: Inputs,
}

#[pymethods]
impl Tracker {
    #[new]
    #[pyo3(signature = (settings, theta0, *, ts=resotrack_core::TS, omega_start=resotrack_core::OMEGA_R_NOMINAL,
        amplitude=BENCH.amplitude, ramp_s=BENCH.ramp_s, ramp=settings::ramp_name(BENCH.ramp)),
        // The defaults spelt out for help() and inspect (tests/test_single_source.py checks them).
        text_signature = "(settings, theta0, *, ts=1.6e-05, omega_start=72788.728864, amplitude=0.5, ramp_s=4.0, ramp='raised-cosine')")]
    fn new(
        settings: &Bound<'_, PyDict>,
        theta0: Vec<f64>,
        ts: f64,
        omega_start: f64,
        amplitude: f64,
        ramp_s: f64,
        ramp: &str,
    ) -> PyResult<Self> {
        let (inputs, cfg) =
            Inputs::new(settings, theta0, ts, omega_start, amplitude, ramp_s, ramp)?;
        Ok(Self {
            inner: CoreTracker::new(cfg).map_err(err)?,
            err2: (0.0, 0),
            inputs,
        })
    }

    /// One sample: u_prev = u(t−1), the actuation applied (V), x = x(t), the
    /// measurement (V). Returns x_ref(t) (V). Refused input changes nothing.
    fn step(&mut self, u_prev: &Bound<'_, PyAny>, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let o = self
            .inner
            .step(real("u_prev", u_prev)?, real("x", x)?)
            .map_err(err)?;
        let e = self.inner.estimator().rpe().last_error();
        self.err2 = if o.status.readout.is_some() {
            (0.0, 0)
        } else {
            (self.err2.0 + e * e, self.err2.1 + 1)
        };
        Ok(o.x_ref)
    }

    /// Runs a recording, or the next chunk of one: step t uses u[t−1] (`u_before`
    /// for the first sample: the last u of the previous chunk, 0 at the start) and
    /// x[t]. Returns a dict of the read-outs: "sample" (the index, counted from the
    /// tracker's first sample, of the sample after which it happened), "omega_hat"
    /// (rad/s, NaN if none), "omega_ref" (the reference frequency after it, rad/s),
    /// "status" (0 used, 1 refused, 2 held), "acquiring" (the phase loop was acquiring
    /// after it; False for the other locks), "theta" (the model then, (K, 6)) and
    /// "error_rms" (rms of the estimator's prediction error since the previous
    /// read-out, V, of the prefiltered data); with traces=True also per-sample
    /// "x_ref" (V) and "omega" (rad/s, the frequency x_ref[t] was generated at).
    /// Inputs are checked before the first step; a sample the estimator refuses
    /// (overflow) is skipped by it while the reference runs on.
    #[pyo3(signature = (u, x, u_before=0.0, traces=false))]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        x: &Bound<'py, PyAny>,
        u_before: f64,
        traces: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        run_recording(self, py, u, x, u_before, traces)
    }

    /// The frequency the next reference sample is generated at, rad/s.
    #[getter]
    fn omega_ref(&self) -> f64 {
        self.inner.omega_ref()
    }

    /// The last ω̂ the read-out used, rad/s.
    #[getter]
    fn omega_hat(&self) -> f64 {
        self.inner.readout().omega_hat()
    }

    /// θ̂ of the estimator now.
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(
            py,
            self.inner
                .estimator()
                .rpe()
                .theta()
                .iter()
                .copied()
                .collect(),
        )
    }

    /// Samples run so far.
    #[getter]
    fn samples(&self) -> u64 {
        self.inner.samples()
    }

    /// Whether it identifies a model (runs the estimator): every lock but the phase
    /// lock at the nominal target (the core's one rule, `Track::identifies`).
    #[getter]
    fn identifies(&self) -> bool {
        self.inner.identifies()
    }

    /// The tracker's counters: read-outs used/refused/held and the estimator's
    /// held/clipped/unstable/degenerate/refused samples.
    fn counts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        counts_dict(
            py,
            self.inner.readout().counts(),
            self.inner.estimator().counts(),
        )
    }

    fn copy(&self) -> Self {
        self.clone()
    }

    /// The whole state, for pickle and copy.deepcopy: what it was built from
    /// (settings, theta0, ts, omega_start, amplitude, ramp_s, ramp) and the state of
    /// every stage as bytes. A restored tracker continues bit for bit.
    fn __getstate__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let mut words = vec![
            fingerprint(self.inner.config()),
            self.err2.0.to_bits(),
            self.err2.1,
        ];
        self.inner.save_state(&mut |w| words.push(w));
        self.inputs.state(py, &words)
    }

    /// Restores a state from __getstate__: the tracker is rebuilt from its inputs
    /// through the constructor (validated as a new one), then every stage's state
    /// is restored. A bad state is refused naming `state`, with nothing changed.
    fn __setstate__(&mut self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let (inputs, cfg, words) = Inputs::from_state(state, "Tracker")?;
        let mut inner = CoreTracker::new(cfg).map_err(|e| in_state(state.py(), err(e)))?;
        let fp = fingerprint(inner.config());
        let err2 = read_words(&words, fp, |r| inner.restore_state(r))?;
        *self = Self {
            inner,
            err2,
            inputs,
        };
        Ok(())
    }

    /// The constructor's arguments, from which pickle builds the object before
    /// __setstate__.
    fn __getnewargs_ex__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        self.inputs.newargs(py)
    }
}

/// The tracker in float32 (the drive card's arithmetic: `resotrack_core::tracker32`),
/// for a recording: the pole lock (robust and the other RPE trackers float32 writes)
/// and the phase lock (pll); the hybrid is refused naming `lock`.
///
/// Tracker32(settings, theta0, *, ts=TS, omega_start=OMEGA_R_NOMINAL, amplitude=0.5,
/// ramp_s=4.0, ramp="raised-cosine"): as Tracker. Inputs are rounded to float32 going
/// in; the outputs are float64 values of its float32 results.
#[pyclass(module = "resotrack._core", name = "Tracker32")]
#[derive(Clone)]
pub(crate) struct Tracker32 {
    pub(crate) inner: CoreTracker32,
    pub(crate) theta0: [f64; N_THETA],
    pub(crate) err2: (f64, u64),
    /// What it was built from (for pickle).
    pub(crate) inputs: Inputs,
}

impl Tracker32 {
    /// θ̂ now (the pole lock's estimate; the initial model for the phase lock).
    fn theta_now(&self) -> [f64; N_THETA] {
        self.inner.theta().unwrap_or(self.theta0)
    }
    /// The pole lock's last prediction error, V (NaN for the phase lock).
    fn last_error(&self) -> f64 {
        match self.inner.lock() {
            Lock32State::Pole(p) => p.estimator().rpe().last_error() as f64,
            Lock32State::Phase(_) => f64::NAN,
        }
    }
    /// One sample of finite float32 input.
    fn advance(&mut self, u_prev: f32, x: f32) -> (f64, Option<ReadoutEvent<f32>>, bool) {
        // Finite float64 input beyond float32's range arrives as ±inf: not learnt from.
        let o = match self.inner.step(u_prev, x) {
            Ok(o) => o,
            Err(_) => {
                let st = self.inner.skip_sample();
                return (f64::NAN, st.readout, st.acquiring);
            }
        };
        (o.x_ref as f64, o.status.readout, o.status.acquiring)
    }
}

#[pymethods]
impl Tracker32 {
    #[new]
    #[pyo3(signature = (settings, theta0, *, ts=resotrack_core::TS, omega_start=resotrack_core::OMEGA_R_NOMINAL,
        amplitude=BENCH.amplitude, ramp_s=BENCH.ramp_s, ramp=settings::ramp_name(BENCH.ramp)),
        text_signature = "(settings, theta0, *, ts=1.6e-05, omega_start=72788.728864, amplitude=0.5, ramp_s=4.0, ramp='raised-cosine')")]
    fn new(
        settings: &Bound<'_, PyDict>,
        theta0: Vec<f64>,
        ts: f64,
        omega_start: f64,
        amplitude: f64,
        ramp_s: f64,
        ramp: &str,
    ) -> PyResult<Self> {
        let (inputs, cfg) =
            Inputs::new(settings, theta0, ts, omega_start, amplitude, ramp_s, ramp)?;
        Ok(Self {
            inner: CoreTracker32::new(&cfg).map_err(err)?,
            theta0: cfg.theta0,
            err2: (0.0, 0),
            inputs,
        })
    }

    /// "f32".
    #[getter]
    fn precision(&self) -> &'static str {
        "f32"
    }

    /// One sample (V, rounded to float32): x_ref(t) (V). Refused input changes nothing.
    fn step(&mut self, u_prev: &Bound<'_, PyAny>, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let (u, x) = (real("u_prev", u_prev)?, real("x", x)?);
        let o = self.inner.step(u as f32, x as f32).map_err(err)?;
        Ok(o.x_ref as f64)
    }

    /// As Tracker.run (the same dict; "error_rms" NaN for the phase lock, "theta"
    /// the initial model for it).
    #[pyo3(signature = (u, x, u_before=0.0, traces=false))]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        x: &Bound<'py, PyAny>,
        u_before: f64,
        traces: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        run_recording(self, py, u, x, u_before, traces)
    }

    /// The frequency the reference is asked to run at, rad/s.
    #[getter]
    fn omega_ref(&self) -> f64 {
        self.inner.omega_ref()
    }
    /// The last reading used, rad/s.
    #[getter]
    fn omega_hat(&self) -> f64 {
        self.inner.omega_hat()
    }
    /// θ̂ now (float64 sum of the float32 parts; the initial model for the phase lock).
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.theta_now().to_vec())
    }
    /// The model's damping ratio now (pole lock; NaN for the phase lock).
    #[getter]
    fn damping(&self) -> f64 {
        self.inner.damping() as f64
    }
    /// Samples run so far.
    #[getter]
    fn samples(&self) -> u64 {
        self.inner.samples()
    }
    /// Whether it identifies a model, as Tracker.identifies (the pole lock).
    #[getter]
    fn identifies(&self) -> bool {
        self.inner.identifies()
    }
    /// The counters, as Tracker.counts().
    fn counts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        counts_dict(
            py,
            &self.inner.readout_counts(),
            &self.inner.estimator_counts(),
        )
    }

    fn copy(&self) -> Self {
        self.clone()
    }

    /// As Tracker.__getstate__ (the float32 stages' state).
    fn __getstate__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let mut words = vec![
            fingerprint(self.inner.config()),
            self.err2.0.to_bits(),
            self.err2.1,
        ];
        self.inner.save_state(&mut |w| words.push(w));
        self.inputs.state(py, &words)
    }

    /// As Tracker.__setstate__: rebuilt from its inputs through the constructor,
    /// then every stage's state restored; a bad state is refused naming `state`,
    /// with nothing changed.
    fn __setstate__(&mut self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let (inputs, cfg, words) = Inputs::from_state(state, "Tracker32")?;
        let mut inner = CoreTracker32::new(&cfg).map_err(|e| in_state(state.py(), err(e)))?;
        let fp = fingerprint(inner.config());
        let err2 = read_words(&words, fp, |r| inner.restore_state(r))?;
        *self = Self {
            inner,
            theta0: cfg.theta0,
            err2,
            inputs,
        };
        Ok(())
    }

    /// The constructor's arguments, from which pickle builds the object before
    /// __setstate__.
    fn __getnewargs_ex__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        self.inputs.newargs(py)
    }
}

/// One sample of a recording as `run` sees either tracker, in float64 at its
/// boundary: what differs between Tracker and Tracker32 in a run, and nothing else.
trait RecordingStep: Send {
    /// One sample: x_ref(t) (V), the frequency it was generated at (rad/s), the
    /// read-out if one was made (absolute rad/s) and whether it is acquiring.
    fn sample(&mut self, u_prev: f64, x: f64) -> (f64, f64, Option<ReadoutEvent>, bool);
    /// The last prediction error, V (NaN: none).
    fn last_error(&self) -> f64;
    /// A read-out row's sample index, reference frequency (rad/s) and θ̂.
    fn row(&self) -> (u64, f64, [f64; N_THETA]);
    /// Σ ε² and the samples in it since the last read-out (across run() calls).
    fn err2(&mut self) -> &mut (f64, u64);
}

impl RecordingStep for Tracker {
    #[inline]
    fn sample(&mut self, u_prev: f64, x: f64) -> (f64, f64, Option<ReadoutEvent>, bool) {
        let o = self.inner.step_skipping(u_prev, x);
        (o.x_ref, o.omega, o.status.readout, o.status.acquiring)
    }
    #[inline]
    fn last_error(&self) -> f64 {
        self.inner.estimator().rpe().last_error()
    }
    fn row(&self) -> (u64, f64, [f64; N_THETA]) {
        // The read-out follows the sample the tracker has just counted.
        let theta: [f64; N_THETA] = (*self.inner.estimator().rpe().theta()).into();
        (self.inner.samples() - 1, self.inner.omega_ref(), theta)
    }
    fn err2(&mut self) -> &mut (f64, u64) {
        &mut self.err2
    }
}

impl RecordingStep for Tracker32 {
    #[inline]
    fn sample(&mut self, u_prev: f64, x: f64) -> (f64, f64, Option<ReadoutEvent>, bool) {
        let w = self.inner.omega_generated();
        let (xr, ev, acquiring) = self.advance(u_prev as f32, x as f32);
        let w0 = self.inner.config().omega_start;
        let ev = ev.map(|ev| match ev {
            ReadoutEvent::Used(d) => ReadoutEvent::Used(w0 + d as f64),
            ReadoutEvent::Refused(d) => ReadoutEvent::Refused(w0 + d as f64),
            ReadoutEvent::Held => ReadoutEvent::Held,
        });
        (xr, w, ev, acquiring)
    }
    #[inline]
    fn last_error(&self) -> f64 {
        Tracker32::last_error(self)
    }
    fn row(&self) -> (u64, f64, [f64; N_THETA]) {
        (
            self.inner.samples() - 1,
            self.inner.omega_ref(),
            self.theta_now(),
        )
    }
    fn err2(&mut self) -> &mut (f64, u64) {
        &mut self.err2
    }
}

/// `run` of either tracker, written once: checks the recording, steps every
/// sample with the GIL released, and returns the read-outs (and the traces).
fn run_recording<'py, T: RecordingStep>(
    t: &mut T,
    py: Python<'py>,
    u: &Bound<'py, PyAny>,
    x: &Bound<'py, PyAny>,
    u_before: f64,
    traces: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (u, x) = (floats("u", u)?, floats("x", x)?);
    let (us, xs) = (values(&u), values(&x));
    check_recording(&us, &xs, u_before)?;
    let n = xs.len();
    let mut r = Readouts::default();
    let (mut x_ref, mut omega) = if traces {
        (Vec::with_capacity(n), Vec::with_capacity(n))
    } else {
        (Vec::new(), Vec::new())
    };
    py.detach(|| {
        let mut up = u_before;
        let (mut e2, mut ne) = *t.err2();
        for (&ut, &xt) in us.iter().zip(xs.iter()) {
            let (xr, w, ev, acquiring) = t.sample(up, xt);
            let e = t.last_error();
            e2 += e * e;
            ne += 1;
            if traces {
                x_ref.push(xr);
                omega.push(w);
            }
            if let Some(ev) = ev {
                let (k, w_ref, theta) = t.row();
                r.push_parts(k, ev, w_ref, &theta, acquiring, (e2 / ne as f64).sqrt());
                e2 = 0.0;
                ne = 0;
            }
            up = ut;
        }
        *t.err2() = (e2, ne);
    });
    let d = r.into_dict(py)?;
    if traces {
        d.set_item("x_ref", PyArray1::from_vec(py, x_ref))?;
        d.set_item("omega", PyArray1::from_vec(py, omega))?;
    }
    Ok(d)
}

/// The read-outs of a Tracker.run, column by column.
#[derive(Default)]
pub(crate) struct Readouts {
    pub(crate) sample: Vec<u64>,
    pub(crate) omega_hat: Vec<f64>,
    pub(crate) omega_ref: Vec<f64>,
    pub(crate) status: Vec<u8>,
    pub(crate) theta: Vec<f64>,
    pub(crate) error_rms: Vec<f64>,
    pub(crate) acquiring: Vec<bool>,
}

impl Readouts {
    fn push_parts(
        &mut self,
        sample: u64,
        ev: ReadoutEvent,
        omega_ref: f64,
        theta: &[f64; N_THETA],
        acquiring: bool,
        error_rms: f64,
    ) {
        self.acquiring.push(acquiring);
        self.sample.push(sample);
        let (w, code) = match ev {
            ReadoutEvent::Used(w) => (w, READOUT_USED),
            ReadoutEvent::Refused(w) => (w, READOUT_REFUSED),
            ReadoutEvent::Held => (f64::NAN, READOUT_HELD),
        };
        self.omega_hat.push(w);
        self.omega_ref.push(omega_ref);
        self.status.push(code);
        self.theta.extend(theta.iter());
        self.error_rms.push(error_rms);
    }

    fn into_dict<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let k = self.sample.len();
        let d = PyDict::new(py);
        d.set_item("sample", PyArray1::from_vec(py, self.sample))?;
        d.set_item("omega_hat", PyArray1::from_vec(py, self.omega_hat))?;
        d.set_item("omega_ref", PyArray1::from_vec(py, self.omega_ref))?;
        d.set_item("status", PyArray1::from_vec(py, self.status))?;
        d.set_item(
            "theta",
            PyArray1::from_vec(py, self.theta).reshape([k, N_THETA])?,
        )?;
        d.set_item("error_rms", PyArray1::from_vec(py, self.error_rms))?;
        d.set_item("acquiring", PyArray1::from_vec(py, self.acquiring))?;
        Ok(d)
    }
}

/// The read-out's and the estimator's counters as a dict (an estimator that does
/// not run, or a float32 phase lock's, counts nothing).
pub(crate) fn counts_dict<'py>(
    py: Python<'py>,
    r: &ReadoutCounts,
    c: &EstimatorCounts,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("readouts_used", r.used)?;
    d.set_item("readouts_refused", r.refused)?;
    d.set_item("readouts_held", r.held)?;
    d.set_item("estimator_held", c.held)?;
    d.set_item("estimator_clipped", c.clipped)?;
    d.set_item("estimator_unstable", c.unstable)?;
    d.set_item("estimator_degenerate", c.degenerate)?;
    d.set_item("estimator_refused", c.refused)?;
    Ok(d)
}
