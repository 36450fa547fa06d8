//! `Tracker`: the tracker of Fig. 5 on a recording, in float64 or float32
//! (`precision=`), with `run` written once over both formats; `Tracker32`, its
//! former float32 class, kept for one release as a subclass that defaults to
//! `precision="f32"`; and the read-out columns `run` returns.

use crate::conversion::{bytes_to_words, check_recording, floats, real, values, words_to_bytes};
use crate::settings;
use crate::settings::err;
use numpy::PyArray1;
use numpy::PyArrayMethods;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use resotrack_core::snapshot::Reader;
use resotrack_core::tracker::TrackerSettings;
use resotrack_core::closed_loop::BENCH;
use resotrack_core::readout::{ReadoutCounts, ReadoutEvent};
use resotrack_core::reference::ReferenceConfig;
use resotrack_core::rpe::Counts as EstimatorCounts;
use resotrack_core::track::{Precision, Track};
use resotrack_core::tracker::{Tracker as CoreTracker, TrackerConfig, N_THETA};
use resotrack_core::tracker32::{Lock32State, Tracker32 as CoreTracker32};
use pyo3::PyClassInitializer;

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
    // With the direct term, theta0 is (b0, b1, b2, b3, f1, f2, f3): b0 first.
    let n = N_THETA + s.direct_term as usize;
    if theta0.len() != n {
        return Err(PyValueError::new_err(format!(
            "theta0: the tracker identifies the full model{}, length {n}, got {}",
            if s.direct_term { " with its direct term b0 first" } else { "" },
            theta0.len()
        )));
    }
    let motional: [f64; N_THETA] = theta0[n - N_THETA..].try_into().expect("length checked");
    let cfg = TrackerConfig::from_settings(s, ts, motional, omega_start, reference).map_err(err)?;
    if s.direct_term {
        cfg.with_direct0(theta0[0]).map_err(err)
    } else {
        Ok(cfg)
    }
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
    precision: Precision,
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

/// An error of a state's contents, named `state`.
fn in_state(py: Python<'_>, e: PyErr) -> PyErr {
    PyValueError::new_err(format!("state: {}", e.value(py)))
}

/// A state that is not a tracker's of this type.
fn bad_state(kind: &str) -> PyErr {
    PyValueError::new_err(format!(
        "state: expected the state of a {kind}'s __getstate__ (settings, theta0, ts, \
         omega_start, amplitude, ramp_s, ramp, precision, bytes)"
    ))
}

/// Items of a state tuple.
const STATE_LEN: usize = 9;

impl Inputs {
    /// The inputs of a constructor call, checked, and the configuration.
    #[allow(clippy::too_many_arguments)]
    fn new(
        settings: &Bound<'_, PyDict>,
        theta0: Vec<f64>,
        ts: f64,
        omega_start: f64,
        amplitude: f64,
        ramp_s: f64,
        ramp: &str,
        precision: &str,
    ) -> PyResult<(Self, TrackerConfig)> {
        let inputs = Self {
            settings: settings::tracker_from_dict(settings)?,
            theta0,
            ts,
            omega_start,
            amplitude,
            ramp_s,
            ramp: ramp.to_string(),
            precision: settings::parse_precision(precision)?,
        };
        let cfg = inputs.config()?;
        Ok((inputs, cfg))
    }
    /// The configuration, validated as a new one.
    fn config(&self) -> PyResult<TrackerConfig> {
        let r = reference_config(self.amplitude, self.ramp_s, &self.ramp, self.ts)?;
        config_from_settings(&self.settings, self.theta0.clone(), self.ts, self.omega_start, r)
    }
    /// ((settings, theta0), {ts, omega_start, amplitude, ramp_s, ramp, precision}).
    fn newargs<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        let kw = PyDict::new(py);
        kw.set_item("ts", self.ts)?;
        kw.set_item("omega_start", self.omega_start)?;
        kw.set_item("amplitude", self.amplitude)?;
        kw.set_item("ramp_s", self.ramp_s)?;
        kw.set_item("ramp", &self.ramp)?;
        kw.set_item("precision", settings::precision_name(self.precision))?;
        let d = settings::tracker_to_dict(py, &self.settings)?;
        Ok((
            PyTuple::new(py, [d.into_any(), self.theta0.clone().into_pyobject(py)?.into_any()])?,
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
                settings::precision_name(self.precision).into_pyobject(py)?.into_any(),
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
        if t.len() != STATE_LEN {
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
            &t.get_item(6)?.extract::<String>().map_err(|_| bad_state(kind))?,
            &t.get_item(7)?.extract::<String>().map_err(|_| bad_state(kind))?,
        )
        .map_err(|e| in_state(state.py(), e))?;
        let words = bytes_to_words(&t.get_item(8)?)?;
        Ok((inputs, cfg, words))
    }
}

/// Status codes of a read-out in Tracker.run's result.
pub(crate) const READOUT_USED: u8 = 0;
pub(crate) const READOUT_REFUSED: u8 = 1;
pub(crate) const READOUT_HELD: u8 = 2;

/// The core's float32 tracker and its initial model (θ̂ of the phase lock, which
/// identifies nothing).
#[derive(Clone)]
pub(crate) struct Float32 {
    inner: CoreTracker32,
    theta0: [f64; N_THETA],
}

/// The core's tracker in the format chosen at construction (one per Python object,
/// held inline: `run`'s loop reads the tracker without an indirection).
#[derive(Clone)]
#[allow(clippy::large_enum_variant)]
pub(crate) enum Engine {
    /// float64: the core's `Tracker`.
    F64(CoreTracker),
    /// float32: the core's `Tracker32` (the drive card's arithmetic).
    F32(Float32),
}

impl Engine {
    /// A tracker at rest of `cfg` in `precision`.
    fn new(cfg: TrackerConfig, precision: Precision) -> Result<Self, resotrack_core::Error> {
        Ok(match precision {
            Precision::F64 => Self::F64(CoreTracker::new(cfg)?),
            Precision::F32 => Self::F32(Float32 {
                inner: CoreTracker32::new(&cfg)?,
                theta0: cfg.theta0,
            }),
        })
    }
    /// The tracker behind the core's `Track` (what both formats answer alike).
    fn track(&self) -> &dyn Track {
        match self {
            Self::F64(t) => t,
            Self::F32(t) => &t.inner,
        }
    }
    /// The fingerprint of its configuration.
    fn fingerprint(&self) -> u64 {
        match self {
            Self::F64(t) => fingerprint(t.config()),
            Self::F32(t) => fingerprint(t.inner.config()),
        }
    }
    fn save_state(&self, out: &mut impl FnMut(u64)) {
        match self {
            Self::F64(t) => t.save_state(out),
            Self::F32(t) => t.inner.save_state(out),
        }
    }
    fn restore_state(&mut self, r: &mut Reader<'_>) -> Result<(), resotrack_core::Error> {
        match self {
            Self::F64(t) => t.restore_state(r),
            Self::F32(t) => t.inner.restore_state(r),
        }
    }
}

/// One sample of a recording as `run` and `step` see either format, in float64 at
/// its boundary: what differs between the formats in a run, and nothing else.
trait RecordingStep: Send {
    /// One checked sample (refused input changes nothing): x_ref(t) (V) and whether
    /// a read-out was made after it.
    fn step_checked(&mut self, u_prev: f64, x: f64) -> Result<(f64, bool), resotrack_core::Error>;
    /// One sample of a run: x_ref(t) (V), the frequency it was generated at (rad/s),
    /// the read-out if one was made (absolute rad/s) and whether it is acquiring.
    fn sample(&mut self, u_prev: f64, x: f64) -> (f64, f64, Option<ReadoutEvent>, bool);
    /// The last prediction error, V (NaN: none).
    fn last_error(&self) -> f64;
    /// A read-out row's sample index, reference frequency (rad/s) and θ̂.
    fn row(&self) -> (u64, f64, [f64; N_THETA]);
    /// θ̂ now.
    fn theta_now(&self) -> [f64; N_THETA];
    /// The frequency the reference is asked to run at, rad/s.
    fn omega_ref(&self) -> f64;
    /// The last ω̂ the read-out used, rad/s.
    fn omega_hat(&self) -> f64;
    /// The model's damping ratio now (NaN: no model).
    fn damping(&self) -> f64;
}

impl RecordingStep for CoreTracker {
    fn step_checked(&mut self, u_prev: f64, x: f64) -> Result<(f64, bool), resotrack_core::Error> {
        let o = self.step(u_prev, x)?;
        Ok((o.x_ref, o.status.readout.is_some()))
    }
    #[inline]
    fn sample(&mut self, u_prev: f64, x: f64) -> (f64, f64, Option<ReadoutEvent>, bool) {
        let o = self.step_skipping(u_prev, x);
        (o.x_ref, o.omega, o.status.readout, o.status.acquiring)
    }
    #[inline]
    fn last_error(&self) -> f64 {
        self.estimator().last_error()
    }
    fn row(&self) -> (u64, f64, [f64; N_THETA]) {
        // The read-out follows the sample the tracker has just counted.
        (self.samples() - 1, CoreTracker::omega_ref(self), self.theta_now())
    }
    fn theta_now(&self) -> [f64; N_THETA] {
        self.estimator().theta()
    }
    fn omega_ref(&self) -> f64 {
        CoreTracker::omega_ref(self)
    }
    fn omega_hat(&self) -> f64 {
        self.readout().omega_hat()
    }
    fn damping(&self) -> f64 {
        CoreTracker::damping(self)
    }
}

impl RecordingStep for Float32 {
    fn step_checked(&mut self, u_prev: f64, x: f64) -> Result<(f64, bool), resotrack_core::Error> {
        let o = self.inner.step(u_prev as f32, x as f32)?;
        Ok((o.x_ref as f64, o.status.readout.is_some()))
    }
    #[inline]
    fn sample(&mut self, u_prev: f64, x: f64) -> (f64, f64, Option<ReadoutEvent>, bool) {
        let w = self.inner.omega_generated();
        // Finite float64 input beyond float32's range arrives as ±inf: not learnt from.
        let (xr, ev, acquiring) = match self.inner.step(u_prev as f32, x as f32) {
            Ok(o) => (o.x_ref as f64, o.status.readout, o.status.acquiring),
            Err(_) => {
                let st = self.inner.skip_sample();
                (f64::NAN, st.readout, st.acquiring)
            }
        };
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
        match self.inner.lock() {
            Lock32State::Pole(p) => p.estimator().rpe().last_error() as f64,
            Lock32State::Phase(_) => f64::NAN,
        }
    }
    fn row(&self) -> (u64, f64, [f64; N_THETA]) {
        (self.inner.samples() - 1, self.inner.omega_ref(), self.theta_now())
    }
    fn theta_now(&self) -> [f64; N_THETA] {
        // The pole lock's estimate (θ₀ plus its compensated deviation); θ₀ for the phase lock.
        Track::theta(&self.inner).unwrap_or(self.theta0)
    }
    fn omega_ref(&self) -> f64 {
        self.inner.omega_ref()
    }
    fn omega_hat(&self) -> f64 {
        self.inner.omega_hat()
    }
    fn damping(&self) -> f64 {
        self.inner.damping() as f64
    }
}

/// Calls `$f` on the engine's tracker, whatever its format (the one place the
/// class dispatches on the format).
macro_rules! on_engine {
    ($engine:expr, $t:ident => $body:expr) => {
        match $engine {
            Engine::F64($t) => $body,
            Engine::F32($t) => $body,
        }
    };
}

/// The tracker of Fig. 5 as one unit: prefilter, estimator, read-out, sensor guard
/// and the reference of eq. (9), in float64 or float32. It sees nothing but u(t−1)
/// and x(t).
///
/// Tracker(settings, theta0, *, ts, omega_start, amplitude=0.5,
/// ramp_s=4.0, ramp="raised-cosine", precision="f64")
///
/// settings: the flat dict of a tracker (resotrack.scenarios.TRACKERS[name].settings(),
/// or tracker_presets()[name]); theta0: the initial model (b1, b2, b3, f1, f2, f3);
/// ts in s and omega_start, where the reference starts, rad/s (both required: the
/// paper's are resotrack_core::TS and OMEGA_R_NOMINAL); amplitude in V; ramp_s in s;
/// precision: "f64", or "f32" for the drive card's float32 arithmetic
/// (`resotrack_core::tracker32`: the pole locks and the phase lock at the nominal
/// target; the hybrid is refused naming `lock`; inputs are rounded to float32 going
/// in, the outputs are float64 values of its float32 results).
#[pyclass(module = "resotrack._core", name = "Tracker", subclass)]
#[derive(Clone)]
pub(crate) struct Tracker {
    pub(crate) engine: Engine,
    /// Σ ε² and the samples in it since the last read-out (across run() and step()).
    pub(crate) err2: (f64, u64),
    /// What it was built from (for pickle).
    pub(crate) inputs: Inputs,
}

impl Tracker {
    /// The tracker of a constructor call.
    #[allow(clippy::too_many_arguments)]
    fn build(
        settings: &Bound<'_, PyDict>,
        theta0: Vec<f64>,
        ts: f64,
        omega_start: f64,
        amplitude: f64,
        ramp_s: f64,
        ramp: &str,
        precision: &str,
    ) -> PyResult<Self> {
        let (inputs, cfg) =
            Inputs::new(settings, theta0, ts, omega_start, amplitude, ramp_s, ramp, precision)?;
        Ok(Self {
            engine: Engine::new(cfg, inputs.precision).map_err(err)?,
            err2: (0.0, 0),
            inputs,
        })
    }

    /// A Python object of this tracker, of the class of `like` (Tracker or Tracker32).
    fn wrap_like(self, like: &Bound<'_, Self>) -> PyResult<Py<PyAny>> {
        let py = like.py();
        if like.is_instance_of::<Tracker32>() {
            Ok(Py::new(py, PyClassInitializer::from(self).add_subclass(Tracker32))?.into_any())
        } else {
            Ok(Py::new(py, self)?.into_any())
        }
    }
}

#[pymethods]
impl Tracker {
    #[new]
    // ts and omega_start have no default: no rate or resonance is assumed for the
    // device a tracker is built for (TrackerSettings.build names the paper's).
    #[pyo3(signature = (settings, theta0, *, ts, omega_start,
        amplitude=BENCH.amplitude, ramp_s=BENCH.ramp_s, ramp=settings::ramp_name(BENCH.ramp), precision=settings::PRECISIONS[0]),
        // The defaults spelt out for help() and inspect (tests/test_single_source.py checks them).
        text_signature = "(settings, theta0, *, ts, omega_start, amplitude=0.5, ramp_s=4.0, ramp='raised-cosine', precision='f64')")]
    #[allow(clippy::too_many_arguments)]
    fn new(
        settings: &Bound<'_, PyDict>,
        theta0: Vec<f64>,
        ts: f64,
        omega_start: f64,
        amplitude: f64,
        ramp_s: f64,
        ramp: &str,
        precision: &str,
    ) -> PyResult<Self> {
        Self::build(settings, theta0, ts, omega_start, amplitude, ramp_s, ramp, precision)
    }

    /// The number format it runs in: "f64" or "f32".
    #[getter]
    fn precision(&self) -> &'static str {
        settings::precision_name(self.inputs.precision)
    }

    /// One sample: u_prev = u(t−1), the actuation applied (V), x = x(t), the
    /// measurement (V). Returns x_ref(t) (V). Refused input changes nothing.
    fn step(&mut self, u_prev: &Bound<'_, PyAny>, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let (u, x) = (real("u_prev", u_prev)?, real("x", x)?);
        let ((x_ref, read), e) = on_engine!(&mut self.engine, t => {
            (t.step_checked(u, x).map_err(err)?, t.last_error())
        });
        // Σ ε² restarts at a read-out, as in `run`.
        self.err2 = if read {
            (0.0, 0)
        } else {
            (self.err2.0 + e * e, self.err2.1 + 1)
        };
        Ok(x_ref)
    }

    /// Runs a recording, or the next chunk of one: step t uses u[t−1] (`u_before`
    /// for the first sample: the last u of the previous chunk, 0 at the start) and
    /// x[t]. Returns a dict of the read-outs: "sample" (the index, counted from the
    /// tracker's first sample, of the sample after which it happened), "omega_hat"
    /// (rad/s, NaN if none), "omega_ref" (the reference frequency after it, rad/s),
    /// "status" (0 used, 1 refused, 2 held), "acquiring" (the phase loop was acquiring
    /// after it; False for the other locks), "theta" (the model then, (K, 6); the
    /// initial model for a tracker that identifies nothing) and "error_rms" (rms of
    /// the estimator's prediction error since the previous read-out, V, of the
    /// prefiltered data; NaN for the float32 phase lock); with traces=True also
    /// per-sample "x_ref" (V) and "omega" (rad/s, the frequency x_ref[t] was
    /// generated at). Inputs are checked before the first step; a sample the
    /// estimator refuses (overflow) is skipped by it while the reference runs on.
    #[pyo3(signature = (u, x, u_before=0.0, traces=false))]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        x: &Bound<'py, PyAny>,
        u_before: f64,
        traces: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let err2 = &mut self.err2;
        on_engine!(&mut self.engine, t => run_recording(t, err2, py, u, x, u_before, traces))
    }

    /// The frequency the reference is asked to run at (the next sample's), rad/s.
    #[getter]
    fn omega_ref(&self) -> f64 {
        on_engine!(&self.engine, t => t.omega_ref())
    }

    /// The last ω̂ the read-out used, rad/s.
    #[getter]
    fn omega_hat(&self) -> f64 {
        on_engine!(&self.engine, t => t.omega_hat())
    }

    /// θ̂ now (float32: the float64 sum of its float32 parts; the initial model for
    /// a tracker that identifies nothing).
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, on_engine!(&self.engine, t => t.theta_now()).to_vec())
    }

    /// The damping ratio of the model's complex pole now (NaN for a tracker that
    /// identifies nothing, or without a complex pole).
    #[getter]
    fn damping(&self) -> f64 {
        on_engine!(&self.engine, t => t.damping())
    }

    /// Samples run so far.
    #[getter]
    fn samples(&self) -> u64 {
        self.engine.track().samples()
    }

    /// Whether it identifies a model (runs the estimator): every lock but the phase
    /// lock at the nominal target (the core's one rule, `Track::identifies`).
    #[getter]
    fn identifies(&self) -> bool {
        self.engine.track().identifies()
    }

    /// The tracker's counters: read-outs used/refused/held and the estimator's
    /// held/clipped/unstable/degenerate/refused samples (zero for a tracker that
    /// identifies nothing).
    fn counts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = self.engine.track();
        counts_dict(py, &t.readout_counts(), &t.estimator_counts())
    }

    /// A copy (of the same class).
    fn copy(slf: &Bound<'_, Self>) -> PyResult<Py<PyAny>> {
        slf.borrow().clone().wrap_like(slf)
    }

    /// The whole state, for pickle and copy.deepcopy: what it was built from
    /// (settings, theta0, ts, omega_start, amplitude, ramp_s, ramp, precision) and
    /// the state of every stage as bytes. A restored tracker continues bit for bit.
    fn __getstate__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let mut words = vec![self.engine.fingerprint(), self.err2.0.to_bits(), self.err2.1];
        self.engine.save_state(&mut |w| words.push(w));
        self.inputs.state(py, &words)
    }

    /// Restores a state from __getstate__: the tracker is rebuilt from its inputs
    /// through the constructor (validated as a new one), then every stage's state
    /// is restored. A bad state (or, on a Tracker32, a float64 one) is refused
    /// naming `state`, with nothing changed.
    fn __setstate__(slf: &Bound<'_, Self>, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let f32_only = slf.is_instance_of::<Tracker32>();
        let kind = if f32_only { "Tracker32" } else { "Tracker" };
        let (inputs, cfg, words) = Inputs::from_state(state, kind)?;
        if f32_only && inputs.precision != Precision::F32 {
            return Err(bad_state(kind));
        }
        let mut engine =
            Engine::new(cfg, inputs.precision).map_err(|e| in_state(state.py(), err(e)))?;
        let mut r = Reader::new(&words);
        if r.word().map_err(err)? != engine.fingerprint() {
            return Err(err(resotrack_core::snapshot::BAD_SNAPSHOT));
        }
        let err2 = (r.f64().map_err(err)?, r.word().map_err(err)?);
        engine.restore_state(&mut r).map_err(err)?;
        r.finish().map_err(err)?;
        *slf.borrow_mut() = Self { engine, err2, inputs };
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

/// The former float32 class, kept for one release: `Tracker32(settings, theta0, ...)`
/// is `Tracker(settings, theta0, ..., precision="f32")` (the same results; an
/// instance of both). Use `Tracker(precision="f32")`.
#[pyclass(module = "resotrack._core", name = "Tracker32", extends = Tracker)]
pub(crate) struct Tracker32;

#[pymethods]
impl Tracker32 {
    #[new]
    #[pyo3(signature = (settings, theta0, *, ts, omega_start,
        amplitude=BENCH.amplitude, ramp_s=BENCH.ramp_s, ramp=settings::ramp_name(BENCH.ramp), precision="f32"),
        text_signature = "(settings, theta0, *, ts, omega_start, amplitude=0.5, ramp_s=4.0, ramp='raised-cosine', precision='f32')")]
    #[allow(clippy::too_many_arguments)]
    fn new(
        settings: &Bound<'_, PyDict>,
        theta0: Vec<f64>,
        ts: f64,
        omega_start: f64,
        amplitude: f64,
        ramp_s: f64,
        ramp: &str,
        precision: &str,
    ) -> PyResult<PyClassInitializer<Self>> {
        if precision != "f32" {
            return Err(PyValueError::new_err(format!(
                "precision: Tracker32 is the float32 tracker (\"f32\"; Tracker(precision=...) \
                 runs either), got {precision:?}"
            )));
        }
        let t = Tracker::build(settings, theta0, ts, omega_start, amplitude, ramp_s, ramp, precision)?;
        Ok(PyClassInitializer::from(t).add_subclass(Self))
    }
}

/// `run` of either format, written once: checks the recording, steps every
/// sample with the GIL released, and returns the read-outs (and the traces).
fn run_recording<'py, T: RecordingStep>(
    t: &mut T,
    err2: &mut (f64, u64),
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
        let (mut e2, mut ne) = *err2;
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
        *err2 = (e2, ne);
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
