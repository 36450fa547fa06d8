//! `resotrack._core`: a thin PyO3 layer over resotrack-core. It converts and
//! validates; all the arithmetic is in the core. Errors become `ValueError`s
//! that name the field, and a refused call leaves every object as it was.

mod settings;

use nalgebra::Complex;
use numpy::{
    AllowTypeChange, PyArray1, PyArray2, PyArrayDescr, PyArrayDescrMethods, PyArrayLike1,
    PyArrayMethods, PyReadonlyArray1, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyBytes, PyComplex, PyDict, PyFloat, PyInt, PyTuple};
use resotrack_core::closed_loop::{ClosedLoop as CoreLoop, Faults, LoopConfig, Traces, BENCH};
use resotrack_core::controller::Controller as CoreController;
use resotrack_core::estimator::{Estimator, Prefilter};
use resotrack_core::noise::Noise;
use resotrack_core::plant::zoh as core_zoh;
use resotrack_core::pole;
use resotrack_core::prefilter::{butter_bandpass as core_butter_bandpass, Biquad};
use resotrack_core::presets;
use resotrack_core::rbs::Rbs as CoreRbs;
use resotrack_core::readout::{ReadoutCounts, ReadoutEvent};
use resotrack_core::reference::ReferenceConfig;
use resotrack_core::rpe::{Counts as EstimatorCounts, Gain, PAPER_LAMBDA, PAPER_P0};
use resotrack_core::snapshot::{Reader, BAD_SNAPSHOT};
use resotrack_core::tracker::{samples, Tracker as CoreTracker, TrackerConfig, N_THETA};
use resotrack_core::tracker32::{Lock32State, Tracker32 as CoreTracker32};
use settings::{err, RpeKnobs};
use std::borrow::Cow;

/// `obj` as a 1-D float64 array: any array-like NumPy can cast to float64 (lists,
/// integer arrays) is accepted; anything else is a ValueError naming `name`.
/// Complex input is refused (NumPy would only warn and drop the imaginary part).
fn floats<'py>(
    name: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<PyArrayLike1<'py, f64, AllowTypeChange>> {
    refuse_complex(name, obj)?;
    obj.extract::<PyArrayLike1<'py, f64, AllowTypeChange>>()
        .map_err(|e| {
            PyValueError::new_err(format!(
                "{name}: expected a 1-D array of real numbers ({e})"
            ))
        })
}

/// A ValueError naming `name` if `obj` is complex: a Python complex, or a NumPy
/// array or scalar of a complex dtype.
fn refuse_complex(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<()> {
    let complex = if let Ok(a) = obj.cast::<PyUntypedArray>() {
        a.dtype().kind() == b'c'
    } else if obj.is_instance_of::<PyComplex>() {
        true
    } else if obj.is_instance_of::<PyFloat>() || obj.is_instance_of::<PyInt>() {
        false
    } else {
        // A NumPy scalar (np.complex64 is no Python complex) has a dtype.
        match obj.getattr(intern!(obj.py(), "dtype")) {
            Ok(d) => d.cast::<PyArrayDescr>().is_ok_and(|d| d.kind() == b'c'),
            Err(_) => false,
        }
    };
    if complex {
        return Err(PyValueError::new_err(format!(
            "{name}: expected real numbers, got complex values"
        )));
    }
    Ok(())
}

/// `obj` as one real number, or a ValueError naming `name` (arrays, strings,
/// None and complex numbers are refused; NaN passes, for the core to refuse).
fn real(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<f64> {
    if let Ok(f) = obj.cast::<PyFloat>() {
        return Ok(f.value());
    }
    refuse_complex(name, obj)?;
    if obj.cast::<PyUntypedArray>().is_ok() {
        return Err(PyValueError::new_err(format!(
            "{name}: expected one real number, got an array (one sample per call; run() takes arrays)"
        )));
    }
    obj.extract::<f64>().map_err(|_| {
        PyValueError::new_err(format!(
            "{name}: expected a real number, got {}",
            type_name(obj)
        ))
    })
}

/// `obj` as a count or seed in [0, 2**64), or a ValueError naming `name`.
fn unsigned(name: &str, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<u64> {
    if obj.is_instance_of::<PyBool>()
        || !obj.is_instance_of::<PyInt>() && obj.getattr(intern!(obj.py(), "__index__")).is_err()
    {
        return Err(PyValueError::new_err(format!(
            "{name}: {what} must be an integer in [0, 2**64), got {}",
            type_name(obj)
        )));
    }
    obj.extract::<u64>().map_err(|_| {
        let shown = obj.repr().map(|r| r.to_string()).unwrap_or_default();
        PyValueError::new_err(format!(
            "{name}: {what} must be an integer in [0, 2**64), got {shown}"
        ))
    })
}

/// Snapshot words as little-endian bytes (a pickle state).
fn words_to_bytes<'py>(py: Python<'py>, words: &[u64]) -> Bound<'py, PyBytes> {
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    PyBytes::new(py, &bytes)
}

/// The words of a pickle state from words_to_bytes; anything else is refused.
fn bytes_to_words(state: &Bound<'_, PyAny>) -> PyResult<Vec<u64>> {
    let b = state
        .cast::<PyBytes>()
        .map_err(|_| PyValueError::new_err("state: expected the bytes of __getstate__"))?
        .as_bytes();
    if b.len() % 8 != 0 {
        return Err(err(BAD_SNAPSHOT));
    }
    Ok(b.chunks_exact(8)
        .map(|c| u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
        .collect())
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// The values of a 1-D array, borrowed when it is contiguous, copied otherwise.
fn values<'a>(a: &'a PyReadonlyArray1<'_, f64>) -> Cow<'a, [f64]> {
    match a.as_slice() {
        Ok(s) => Cow::Borrowed(s),
        Err(_) => Cow::Owned(a.as_array().to_vec()),
    }
}

/// Refuses x of another length than u, naming x.
fn same_length(us: &[f64], xs: &[f64]) -> PyResult<()> {
    if us.len() != xs.len() {
        return Err(PyValueError::new_err(format!(
            "x: expected the length of u ({}), got {}",
            us.len(),
            xs.len()
        )));
    }
    Ok(())
}

/// The checks of a recording handed to a tracker's run, in order: lengths,
/// `u_before`, then every u and x finite (each naming its field).
fn check_recording(us: &[f64], xs: &[f64], u_before: f64) -> PyResult<()> {
    same_length(us, xs)?;
    if !u_before.is_finite() {
        return Err(PyValueError::new_err("u_before: must be finite"));
    }
    check_finite("u", us)?;
    check_finite("x", xs)
}

fn check_finite(name: &str, xs: &[f64]) -> PyResult<()> {
    match xs.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(PyValueError::new_err(format!(
            "{name}: must be finite (NaN or Inf at index {i})"
        ))),
    }
}

/// One or two biquad sections (b0, b1, b2, a1, a2), or none.
fn parse_prefilter(prefilter: Option<Vec<Vec<f64>>>) -> PyResult<Option<Prefilter>> {
    let Some(secs) = prefilter else {
        return Ok(None);
    };
    if secs.is_empty() || secs.len() > 2 {
        return Err(PyValueError::new_err(format!(
            "prefilter: must be 1 or 2 sections (b0, b1, b2, a1, a2), got {}",
            secs.len()
        )));
    }
    let mut pf = Prefilter::IDENTITY;
    for (k, sec) in secs.iter().enumerate() {
        let c: [f64; 5] = sec.as_slice().try_into().map_err(|_| {
            PyValueError::new_err(format!(
                "prefilter: section {k} must have 5 coefficients (b0, b1, b2, a1, a2), got {}",
                sec.len()
            ))
        })?;
        pf.sections[k] = Biquad::from_array(c);
    }
    pf.validate("prefilter").map_err(err)?;
    Ok(Some(pf))
}

#[derive(Clone)]
enum Rpe {
    Nb3(Estimator<6>),
    Nb2(Estimator<5>),
}

macro_rules! rpe_dispatch {
    ($self:expr, $e:ident => $body:expr) => {
        match $self {
            Rpe::Nb3($e) => $body,
            Rpe::Nb2($e) => $body,
        }
    };
}

/// Recursive prediction-error estimator of the output-error model, eqs. (4)-(7).
///
/// RpeOe(theta0, forgetting_factor=0.99998, initial_covariance=100.0, nb=3)
///
/// theta0: (b1, b2, [b3,] f1, f2, f3) of G(z) = B(z)/F(z), length nb + 3; F must be stable.
/// forgetting_factor: λ in (0, 1]. initial_covariance: p0 > 0, P(0) = p0·I
/// (the paper's R(0) = 0.01 I). nb: 3, or 2 for the paper's b3 = 0.
/// The defaults are the paper's algorithm and nothing else.
///
/// Keyword-only variants (none is the paper's): method='kalman' with
/// noise_variance r (V²), drift_b and drift_f (random-walk variance per sample of
/// each b and f parameter); max_trace (bound on trace P); guard='project' with
/// rho (reflect unstable roots into radius rho instead of rejecting);
/// a_posteriori=True (a-posteriori prediction in the regressor); prefilter
/// (1 or 2 biquad sections (b0, b1, b2, a1, a2) applied to u and x);
/// outlier_gate (Huber clip: an error beyond outlier_gate·σ̂ enters the update
/// clipped to it, σ̂ a running scale of the clipped errors with time constant
/// scale_time samples and floor sigma0 V); max_step
/// (largest change of any f coefficient per update); equation_error=True (the
/// ARX form: measured x in the regressor, no 1/F filtering).
#[pyclass(module = "resotrack._core", name = "RpeOe", subclass)]
#[derive(Clone)]
struct RpeOe {
    inner: Rpe,
}

#[pymethods]
impl RpeOe {
    #[new]
    #[pyo3(signature = (theta0, forgetting_factor=PAPER_LAMBDA, initial_covariance=PAPER_P0, nb=3, *,
        method="forgetting", noise_variance=presets::DEFAULT_NOISE_VARIANCE, drift_b=0.0, drift_f=0.0,
        max_trace=None, guard="reject", rho=presets::DEFAULT_RHO, a_posteriori=false, prefilter=None,
        outlier_gate=None, scale_time=presets::DEFAULT_SCALE_TIME, sigma0=presets::DEFAULT_SIGMA0,
        max_step=None, equation_error=false),
        // The defaults spelt out for help() and inspect (tests/test_single_source.py checks them).
        text_signature = "(theta0, forgetting_factor=0.99998, initial_covariance=100.0, nb=3, *, method='forgetting', noise_variance=1.0, drift_b=0.0, drift_f=0.0, max_trace=None, guard='reject', rho=0.999999, a_posteriori=False, prefilter=None, outlier_gate=None, scale_time=62500.0, sigma0=0.001, max_step=None, equation_error=False)")]
    #[allow(clippy::too_many_arguments)]
    fn new(
        theta0: &Bound<'_, PyAny>,
        forgetting_factor: f64,
        initial_covariance: f64,
        nb: usize,
        method: &str,
        noise_variance: f64,
        drift_b: f64,
        drift_f: f64,
        max_trace: Option<f64>,
        guard: &str,
        rho: f64,
        a_posteriori: bool,
        prefilter: Option<Vec<Vec<f64>>>,
        outlier_gate: Option<f64>,
        scale_time: f64,
        sigma0: f64,
        max_step: Option<f64>,
        equation_error: bool,
    ) -> PyResult<Self> {
        let cfg = RpeKnobs {
            method,
            forgetting_factor,
            initial_covariance,
            noise_variance,
            drift_b,
            drift_f,
            max_trace,
            guard,
            rho,
            a_posteriori,
            equation_error,
            outlier_gate,
            scale_time,
            sigma0,
            max_step,
        }
        .config()?;
        let pf = parse_prefilter(prefilter)?;
        let theta0 = floats("theta0", theta0)?;
        let theta0: Vec<f64> = values(&theta0).into_owned();
        let n = nb + 3;
        if nb != 2 && nb != 3 {
            return Err(PyValueError::new_err(format!(
                "nb: must be 2 or 3, got {nb}"
            )));
        }
        if theta0.len() != n {
            return Err(PyValueError::new_err(format!(
                "theta0: expected length nb + 3 = {n}, got {}",
                theta0.len()
            )));
        }
        let inner = if nb == 3 {
            Rpe::Nb3(Estimator::new(theta0.try_into().unwrap(), cfg, pf).map_err(err)?)
        } else {
            Rpe::Nb2(Estimator::new(theta0.try_into().unwrap(), cfg, pf).map_err(err)?)
        };
        Ok(Self { inner })
    }

    /// θ̂(t) as a new float64 array of length nb + 3.
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let v: Vec<f64> =
            rpe_dispatch!(&self.inner, e => e.rpe().theta().iter().copied().collect());
        PyArray1::from_vec(py, v)
    }

    /// θ̂(0), the initial estimate.
    #[getter]
    fn theta0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let v: Vec<f64> =
            rpe_dispatch!(&self.inner, e => e.rpe().theta0().iter().copied().collect());
        PyArray1::from_vec(py, v)
    }

    /// P(t) = R(t)⁻¹ as a new (n, n) float64 array.
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (n, v): (usize, Vec<f64>) = rpe_dispatch!(&self.inner, e => {
            let p = e.rpe().covariance();
            (p.nrows(), p.transpose().iter().copied().collect())
        });
        PyArray1::from_vec(py, v).reshape([n, n])
    }

    /// Number of model parameters n = nb + 3.
    #[getter]
    fn n(&self) -> usize {
        rpe_dispatch!(&self.inner, e => e.rpe().theta().len())
    }

    /// The forgetting factor λ (None for the Kalman form).
    #[getter]
    fn forgetting_factor(&self) -> Option<f64> {
        match rpe_dispatch!(&self.inner, e => e.rpe().config().gain) {
            Gain::Forgetting { lambda } => Some(lambda),
            Gain::Kalman { .. } => None,
        }
    }

    /// The initial covariance p0.
    #[getter]
    fn initial_covariance(&self) -> f64 {
        rpe_dispatch!(&self.inner, e => e.rpe().config().p0)
    }

    /// Samples run without learning so far (step_hold, the sensor guard).
    #[getter]
    fn held(&self) -> u64 {
        rpe_dispatch!(&self.inner, e => e.counts().held)
    }

    /// The same as `held` (its former name).
    #[getter]
    fn gated(&self) -> u64 {
        self.held()
    }

    /// Prediction errors that entered the update clipped by the Huber clip so far.
    #[getter]
    fn clipped(&self) -> u64 {
        rpe_dispatch!(&self.inner, e => e.counts().clipped)
    }

    /// Updates the stability guard rejected (or projected) so far.
    #[getter]
    fn unstable(&self) -> u64 {
        rpe_dispatch!(&self.inner, e => e.counts().unstable)
    }

    /// Updates refused because the gain, θ̂ or P would not be finite, so far.
    #[getter]
    fn degenerate(&self) -> u64 {
        rpe_dispatch!(&self.inner, e => e.counts().degenerate)
    }

    /// Samples skipped by run() because they would overflow, so far.
    #[getter]
    fn refused(&self) -> u64 {
        rpe_dispatch!(&self.inner, e => e.counts().refused)
    }

    /// unstable + degenerate + refused: every update that did not happen as computed.
    #[getter]
    fn rejected(&self) -> u64 {
        rpe_dispatch!(&self.inner, e => { let c = e.counts(); c.unstable + c.degenerate + c.refused })
    }

    /// The last prediction error ε(t) = x(t) − x̂(t), V (of the prefiltered data).
    #[getter]
    fn last_error(&self) -> f64 {
        rpe_dispatch!(&self.inner, e => e.rpe().last_error())
    }

    /// One sample without learning: the predictor and filters run, θ̂ and P stay
    /// (for a sample known to be corrupt). Returns x̂(t) (V).
    fn step_hold(&mut self, u_prev: &Bound<'_, PyAny>, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let (u_prev, x) = (real("u_prev", u_prev)?, real("x", x)?);
        rpe_dispatch!(&mut self.inner, e => e.step(u_prev, x, false)).map_err(err)
    }

    /// One sample: u_prev = u(t−1) (V), x = x(t) (V). Returns x̂(t) (V).
    fn step(&mut self, u_prev: &Bound<'_, PyAny>, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let (u_prev, x) = (real("u_prev", u_prev)?, real("x", x)?);
        rpe_dispatch!(&mut self.inner, e => e.step(u_prev, x, true)).map_err(err)
    }

    /// Runs t = 0..N−1: step t uses u[t−1] (u[−1] = 0) and x[t]. Returns θ̂ after
    /// steps every−1, 2·every−1, … as an (N // every, n) array (every=1: after each
    /// step). All inputs are checked before any step, so a refused call changes
    /// nothing. The GIL is released while it runs.
    #[pyo3(signature = (u, x, every=1))]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        x: &Bound<'py, PyAny>,
        every: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (u, x) = (floats("u", u)?, floats("x", x)?);
        let (us, xs) = (values(&u), values(&x));
        same_length(&us, &xs)?;
        if every == 0 {
            return Err(PyValueError::new_err("every: must be >= 1 sample"));
        }
        check_finite("u", &us)?;
        check_finite("x", &xs)?;
        let n = self.n();
        let rows = xs.len() / every;
        // Filled as it runs (no zeroing pass over a fresh allocation).
        let mut out = Vec::with_capacity(rows * n);
        let inner = &mut self.inner;
        py.detach(
            || rpe_dispatch!(inner, e => e.run(0.0, &us, &xs, every, |th| out.extend_from_slice(th))),
        )
        .map_err(err)?;
        PyArray1::from_vec(py, out).reshape([rows, n])
    }

    /// Re-initialises P = p0·I and the filter states; keep_theta=False restores θ̂(0);
    /// keep_states=True resets P alone (θ̂ and the filter states kept). The prefilter
    /// keeps running.
    #[pyo3(signature = (keep_theta=true, keep_states=false))]
    fn reset(&mut self, keep_theta: bool, keep_states: bool) -> PyResult<()> {
        let how = settings::reset_how(keep_theta, if keep_states { "covariance" } else { "all" })?;
        rpe_dispatch!(&mut self.inner, e => e.reset(how));
        Ok(())
    }

    fn copy(&self) -> Self {
        self.clone()
    }

    /// The whole state (coefficients, θ̂, P, filter states, counters) as bytes, for
    /// pickle and copy.deepcopy: a restored estimator continues bit for bit.
    fn __getstate__<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let mut words = vec![self.n() as u64];
        rpe_dispatch!(&self.inner, e => e.save(&mut |w| words.push(w)));
        words_to_bytes(py, &words)
    }

    /// Restores a state from __getstate__; a bad one is refused with nothing changed.
    fn __setstate__(&mut self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let words = bytes_to_words(state)?;
        let (&n, rest) = words.split_first().ok_or_else(|| err(BAD_SNAPSHOT))?;
        let mut r = Reader::new(rest);
        let inner = match n {
            6 => Rpe::Nb3(Estimator::restore(&mut r).map_err(err)?),
            5 => Rpe::Nb2(Estimator::restore(&mut r).map_err(err)?),
            _ => return Err(err(BAD_SNAPSHOT)),
        };
        r.finish().map_err(err)?;
        self.inner = inner;
        Ok(())
    }

    /// (theta0, nb): the arguments pickle makes the object from before __setstate__.
    fn __getnewargs_ex__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        let kw = PyDict::new(py);
        kw.set_item("nb", self.n() - 3)?;
        Ok((PyTuple::new(py, [self.theta0(py)])?, kw))
    }

    fn __repr__(&self) -> String {
        let (n, cfg) = rpe_dispatch!(&self.inner, e => (e.rpe().theta().len(), e.rpe().config()));
        format!(
            "RpeOe(nb={}, {:?}, initial_covariance={})",
            n - 3,
            cfg.gain,
            cfg.p0
        )
    }
}

fn f_of(theta: &[f64]) -> PyResult<[f64; 3]> {
    if theta.len() < 3 {
        return Err(PyValueError::new_err(format!(
            "theta: needs at least the three F coefficients, got length {}",
            theta.len()
        )));
    }
    let k = theta.len();
    Ok([theta[k - 3], theta[k - 2], theta[k - 1]])
}

/// Rows of theta: a 1-D array (one model) or an (N, n) array (N models).
fn theta_rows(theta: &Bound<'_, PyAny>) -> PyResult<(Vec<[f64; 3]>, bool)> {
    if let Ok(a) = theta.extract::<numpy::PyArrayLike2<'_, f64, AllowTypeChange>>() {
        let a = a.as_array();
        if a.ncols() < 3 {
            return Err(PyValueError::new_err(format!(
                "theta: needs at least the three F coefficients per row, got {} columns",
                a.ncols()
            )));
        }
        let k = a.ncols();
        let rows = a
            .rows()
            .into_iter()
            .map(|r| [r[k - 3], r[k - 2], r[k - 1]])
            .collect();
        return Ok((rows, true));
    }
    let v = floats("theta", theta)?;
    Ok((vec![f_of(&values(&v))?], false))
}

/// ω̂ and ξ of each row (NaN where F has no complex pole), Newton warm-started at
/// the previous row's pole, and whether F is stable.
fn poles_of(rows: &[[f64; 3]], ts: f64, z0: Complex<f64>) -> PyResult<Vec<(f64, f64, bool)>> {
    if !(ts.is_finite() && ts > 0.0) {
        return Err(PyValueError::new_err("ts: must be finite and > 0 s"));
    }
    let mut z = z0;
    let mut out = Vec::with_capacity(rows.len());
    for (i, f) in rows.iter().enumerate() {
        if !f.iter().all(|v| v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "theta: must be finite (NaN or Inf in row {i})"
            )));
        }
        match pole::complex_pole(f, z) {
            Ok(p) => {
                z = p;
                out.push((p.im.atan2(p.re) / ts, pole::damping(p), pole::is_stable(f)));
            }
            Err(_) => out.push((f64::NAN, f64::NAN, pole::is_stable(f))),
        }
    }
    Ok(out)
}

/// Resonance frequency ω̂ = arg(p)/Ts of eq. (8), in rad/s.
///
/// theta: the model vector (its last three entries are f1, f2, f3), or an (N, n)
/// array of them (e.g. RpeOe.run's), giving an (N,) array with NaN where F has no
/// complex pole or is unstable (a root on or outside the unit circle: no
/// resonance of a damped resonator). A single unstable or pole-less model is a
/// ValueError naming theta. ts: sampling time in s. z0: warm start of Newton's iteration
/// (complex); default the nominal pole e^{j ω_r Ts} at 72788.728864 rad/s (each
/// row of an array starts from the previous row's pole).
#[pyfunction]
#[pyo3(signature = (theta, ts, z0=None))]
fn resonance_frequency<'py>(
    py: Python<'py>,
    theta: &Bound<'py, PyAny>,
    ts: f64,
    z0: Option<Complex<f64>>,
) -> PyResult<Bound<'py, PyAny>> {
    let (rows, many) = theta_rows(theta)?;
    let z0 = z0.unwrap_or_else(|| pole::unit_pole(resotrack_core::OMEGA_R_NOMINAL, ts));
    if !many {
        check_finite("theta", &rows[0])?;
        if !pole::is_stable(&rows[0]) {
            return Err(err(resotrack_core::Error::Unstable("theta")));
        }
        let w = pole::resonance_frequency(&rows[0], ts, z0)
            .map(|r| r.0)
            .map_err(err)?;
        return Ok(w.into_pyobject(py)?.into_any());
    }
    let v: Vec<f64> = poles_of(&rows, ts, z0)?
        .into_iter()
        .map(|p| if p.2 { p.0 } else { f64::NAN })
        .collect();
    Ok(PyArray1::from_vec(py, v).into_any())
}

/// Damping ratio ξ of the model's complex pole p: with s = ln(p)/Ts the continuous
/// pole, ξ = −Re(s)/|s| (dimensionless; the paper's device: 5.9e-6).
///
/// theta: one model or an (N, n) array (NaN where F has no complex pole for an
/// array; an error for a single model). ts: sampling time in s.
#[pyfunction]
#[pyo3(signature = (theta, ts, z0=None))]
fn damping<'py>(
    py: Python<'py>,
    theta: &Bound<'py, PyAny>,
    ts: f64,
    z0: Option<Complex<f64>>,
) -> PyResult<Bound<'py, PyAny>> {
    let (rows, many) = theta_rows(theta)?;
    let z0 = z0.unwrap_or_else(|| pole::unit_pole(resotrack_core::OMEGA_R_NOMINAL, ts));
    if !many {
        let p = pole::complex_pole(&rows[0], z0).map_err(err)?;
        if !(ts.is_finite() && ts > 0.0) {
            return Err(PyValueError::new_err("ts: must be finite and > 0 s"));
        }
        return Ok(pole::damping(p).into_pyobject(py)?.into_any());
    }
    let v: Vec<f64> = poles_of(&rows, ts, z0)?.into_iter().map(|p| p.1).collect();
    Ok(PyArray1::from_vec(py, v).into_any())
}

/// The complex pole of F(z) with Im p > 0, by Newton from z0 with the closed-form fallback.
#[pyfunction]
#[pyo3(signature = (theta, z0=None))]
fn complex_pole(theta: Vec<f64>, z0: Option<Complex<f64>>) -> PyResult<Complex<f64>> {
    let f = f_of(&theta)?;
    let z0 =
        z0.unwrap_or_else(|| pole::unit_pole(resotrack_core::OMEGA_R_NOMINAL, resotrack_core::TS));
    pole::complex_pole(&f, z0).map_err(err)
}

/// True if all roots of z³ + f1 z² + f2 z + f3 (the last three entries of theta) are inside the unit circle.
#[pyfunction]
fn is_stable(theta: Vec<f64>) -> PyResult<bool> {
    let f = f_of(&theta)?;
    check_finite("theta", &f)?;
    Ok(pole::is_stable(&f))
}

/// Largest controller order of the standalone Controller.
const MAX_ORDER: usize = 8;

/// A discrete controller's difference equation, one step(e) -> u per sample.
///
/// Controller(num, den): a transfer function in descending powers of z, as
/// scipy.signal.lfilter's (b, a); order at most 8. Controller.from_ss(A, B, C, D)
/// for a state space. e and u in V.
#[pyclass(module = "resotrack._core", name = "Controller", subclass)]
#[derive(Clone)]
struct Controller {
    inner: CoreController<MAX_ORDER>,
    order: usize,
}

#[pymethods]
impl Controller {
    #[new]
    fn new(num: &Bound<'_, PyAny>, den: &Bound<'_, PyAny>) -> PyResult<Self> {
        let (num, den) = (floats("num", num)?, floats("den", den)?);
        let (num, den) = (values(&num), values(&den));
        if den.len() > MAX_ORDER + 1 {
            return Err(PyValueError::new_err(format!(
                "den: order {} exceeds the maximum controller order {MAX_ORDER} (at most {} coefficients)",
                den.len() - 1,
                MAX_ORDER + 1
            )));
        }
        let inner = CoreController::from_tf(&num, &den).map_err(err)?;
        Ok(Self {
            inner,
            order: den.len().saturating_sub(1),
        })
    }

    /// From a state space: A (order × order, nested lists or array), B, C (length order), D (scalar).
    #[staticmethod]
    #[pyo3(name = "from_ss")]
    fn from_ss(a: Vec<Vec<f64>>, b: Vec<f64>, c: Vec<f64>, d: f64) -> PyResult<Self> {
        let order = a.len();
        if order > MAX_ORDER {
            return Err(PyValueError::new_err(format!(
                "A: order {order} exceeds the maximum controller order {MAX_ORDER}"
            )));
        }
        if let Some(bad) = a.iter().position(|r| r.len() != order) {
            return Err(PyValueError::new_err(format!(
                "A: row {bad} has not {order} entries (A must be square)"
            )));
        }
        let flat: Vec<f64> = a.into_iter().flatten().collect();
        let inner = CoreController::from_ss(&flat, &b, &c, d, order).map_err(err)?;
        Ok(Self { inner, order })
    }

    /// The order of the controller.
    #[getter]
    fn order(&self) -> usize {
        self.order
    }

    /// One sample: u(t) for e(t).
    fn step(&mut self, e: &Bound<'_, PyAny>) -> PyResult<f64> {
        self.inner.step(real("e", e)?).map_err(err)
    }

    /// u for a whole error sequence e (checked finite before the first step).
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        e: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let e = floats("e", e)?;
        let es = values(&e);
        check_finite("e", &es)?;
        let inner = &mut self.inner;
        let out: Vec<f64> = py.detach(|| {
            es.iter()
                .map(|&v| inner.step(v).unwrap_or(f64::NAN))
                .collect()
        });
        Ok(PyArray1::from_vec(py, out))
    }

    /// Zeroes the state.
    fn reset(&mut self) {
        self.inner.reset()
    }

    /// A copy with the same coefficients and state.
    fn copy(&self) -> Self {
        self.clone()
    }

    /// The coefficients and the state as bytes, for pickle and copy.deepcopy: a
    /// restored controller continues bit for bit.
    fn __getstate__<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let mut words = vec![self.order as u64];
        self.inner.save(&mut |w| words.push(w));
        words_to_bytes(py, &words)
    }

    /// Restores a state from __getstate__; a bad one is refused with nothing changed.
    fn __setstate__(&mut self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let words = bytes_to_words(state)?;
        let (&order, rest) = words.split_first().ok_or_else(|| err(BAD_SNAPSHOT))?;
        let mut r = Reader::new(rest);
        let inner = CoreController::restore(&mut r).map_err(err)?;
        r.finish().map_err(err)?;
        if order > MAX_ORDER as u64 {
            return Err(err(BAD_SNAPSHOT));
        }
        self.inner = inner;
        self.order = order as usize;
        Ok(())
    }

    /// The arguments pickle makes the object from before __setstate__.
    fn __getnewargs__(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![0.0], vec![1.0])
    }
}

/// A maximal-length PRBS-31 random binary sequence of amplitude ±amplitude (V), seedable.
#[pyclass(module = "resotrack._core", name = "Rbs")]
#[derive(Clone)]
struct Rbs {
    inner: CoreRbs,
}

#[pymethods]
impl Rbs {
    #[new]
    #[pyo3(signature = (amplitude=0.02, seed=None), text_signature = "(amplitude=0.02, seed=0)")]
    fn new(amplitude: f64, seed: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let seed = match seed {
            None => 0,
            Some(s) => unsigned("seed", s, "the seed")?,
        };
        if !(amplitude.is_finite() && amplitude >= 0.0) {
            return Err(PyValueError::new_err(
                "amplitude: must be finite and >= 0 V",
            ));
        }
        Ok(Self {
            inner: CoreRbs::new(amplitude, seed),
        })
    }

    /// The next n levels.
    fn take<'py>(
        &mut self,
        py: Python<'py>,
        n: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let n = usize::try_from(unsigned("n", n, "the number of levels")?)
            .map_err(|_| PyValueError::new_err("n: too many levels for this machine"))?;
        let v: Vec<f64> = (0..n).map(|_| self.inner.next()).collect();
        Ok(PyArray1::from_vec(py, v))
    }

    /// A copy that continues the same sequence.
    fn copy(&self) -> Self {
        self.clone()
    }

    /// The register and the amplitude as bytes, for pickle and copy.deepcopy.
    fn __getstate__<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let mut words = Vec::new();
        self.inner.save(&mut |w| words.push(w));
        words_to_bytes(py, &words)
    }

    /// Restores a state from __getstate__; a bad one is refused with nothing changed.
    fn __setstate__(&mut self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let words = bytes_to_words(state)?;
        let mut r = Reader::new(&words);
        let inner = CoreRbs::restore(&mut r).map_err(err)?;
        r.finish().map_err(err)?;
        self.inner = inner;
        Ok(())
    }
}

/// n samples of the bench's noise v_x (V) for a seed: the same sequence the closed loop draws.
#[pyfunction]
#[pyo3(signature = (n, seed, lp_b, lp_a, lp_gain, floor_rms, warmup))]
fn noise_sequence<'py>(
    py: Python<'py>,
    n: usize,
    seed: u64,
    lp_b: [f64; 3],
    lp_a: [f64; 2],
    lp_gain: f64,
    floor_rms: f64,
    warmup: u32,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let cfg = settings::noise_config(lp_b, lp_a, lp_gain, floor_rms, warmup)?;
    let mut src = Noise::new(&cfg, seed);
    let v: Vec<f64> = py.detach(|| (0..n).map(|_| src.next()).collect());
    Ok(PyArray1::from_vec(py, v))
}

/// Exact zero-order hold of eq. (1) at ts (s): returns (Ad (3, 3), Bd (3,)) in the
/// coordinates (q, q̇/ωn, x); C = (0, 0, 1), D = 0.
#[pyfunction]
#[pyo3(signature = (xi, omega_n, k, kf, ts))]
fn plant_zoh<'py>(
    py: Python<'py>,
    xi: f64,
    omega_n: f64,
    k: f64,
    kf: f64,
    ts: f64,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>)> {
    let p = settings::plant_params(xi, omega_n, k, kf)?;
    if !(ts.is_finite() && ts > 0.0) {
        return Err(PyValueError::new_err("ts: must be finite and > 0 s"));
    }
    let (ad, bd) = core_zoh(&p, ts);
    let a: Vec<f64> = ad.transpose().iter().copied().collect();
    Ok((
        PyArray1::from_vec(py, a).reshape([3, 3])?,
        PyArray1::from_vec(py, bd.iter().copied().collect()),
    ))
}

/// Reference coefficients from the bench's physical settings.
fn reference_config(amplitude: f64, ramp_s: f64, ramp: &str, ts: f64) -> PyResult<ReferenceConfig> {
    if !(ts.is_finite() && ts > 0.0) {
        return Err(PyValueError::new_err("ts: must be finite and > 0 s"));
    }
    let r = ReferenceConfig {
        amplitude,
        ramp_samples: samples("ramp_s", ramp_s, ts).map_err(err)?,
        ramp: settings::parse_ramp(ramp)?,
    };
    r.validate().map_err(err)?;
    Ok(r)
}

/// The tracker's coefficients from its flat settings and its context.
fn tracker_config(
    tracker: &Bound<'_, PyDict>,
    theta0: Vec<f64>,
    ts: f64,
    omega_start: f64,
    reference: ReferenceConfig,
) -> PyResult<TrackerConfig> {
    let s = settings::tracker_from_dict(tracker)?;
    let theta0: [f64; N_THETA] = theta0.as_slice().try_into().map_err(|_| {
        PyValueError::new_err(format!(
            "theta0: the tracker identifies the full model, length {N_THETA}, got {}",
            theta0.len()
        ))
    })?;
    TrackerConfig::from_settings(&s, ts, theta0, omega_start, reference).map_err(err)
}

/// Status codes of a read-out in Tracker.run's result.
const READOUT_USED: u8 = 0;
const READOUT_REFUSED: u8 = 1;
const READOUT_HELD: u8 = 2;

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
struct Tracker {
    inner: CoreTracker,
    /// Σ ε² and the samples in it since the last read-out (across run() calls).
    err2: (f64, u64),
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
        let r = reference_config(amplitude, ramp_s, ramp, ts)?;
        let cfg = tracker_config(settings, theta0, ts, omega_start, r)?;
        Ok(Self {
            inner: CoreTracker::new(cfg).map_err(err)?,
            err2: (0.0, 0),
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
        let (u, x) = (floats("u", u)?, floats("x", x)?);
        let (us, xs) = (values(&u), values(&x));
        check_recording(&us, &xs, u_before)?;
        let n = xs.len();
        let inner = &mut self.inner;
        let acc = &mut self.err2;
        let mut r = Readouts::default();
        let (mut x_ref, mut omega) = if traces {
            (Vec::with_capacity(n), Vec::with_capacity(n))
        } else {
            (Vec::new(), Vec::new())
        };
        py.detach(|| {
            let mut up = u_before;
            let (mut e2, mut ne) = *acc;
            for (&ut, &xt) in us.iter().zip(xs.iter()) {
                let o = inner.step_skipping(up, xt);
                let e = inner.estimator().rpe().last_error();
                e2 += e * e;
                ne += 1;
                if traces {
                    x_ref.push(o.x_ref);
                    omega.push(o.omega);
                }
                if let Some(ev) = o.status.readout {
                    r.push(inner, ev, o.status.acquiring, (e2 / ne as f64).sqrt());
                    e2 = 0.0;
                    ne = 0;
                }
                up = ut;
            }
            *acc = (e2, ne);
        });
        let d = r.into_dict(py)?;
        if traces {
            d.set_item("x_ref", PyArray1::from_vec(py, x_ref))?;
            d.set_item("omega", PyArray1::from_vec(py, omega))?;
        }
        Ok(d)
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
struct Tracker32 {
    inner: CoreTracker32,
    theta0: [f64; N_THETA],
    err2: (f64, u64),
}

impl Tracker32 {
    /// θ̂ now (the pole lock's estimate; the initial model for the phase lock).
    fn theta_now(&self) -> [f64; N_THETA] {
        match self.inner.lock() {
            Lock32State::Pole(p) => p.estimator().rpe().theta(),
            Lock32State::Phase(_) => self.theta0,
        }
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
        let r = reference_config(amplitude, ramp_s, ramp, ts)?;
        let cfg = tracker_config(settings, theta0, ts, omega_start, r)?;
        Ok(Self {
            inner: CoreTracker32::new(&cfg).map_err(err)?,
            theta0: cfg.theta0,
            err2: (0.0, 0),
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
        let o = self
            .inner
            .step(u as f32, x as f32)
            .map_err(err)?;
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
        let me = &mut *self;
        py.detach(|| {
            let mut up = u_before;
            let (mut e2, mut ne) = me.err2;
            for (&ut, &xt) in us.iter().zip(xs.iter()) {
                let w = me.inner.omega_generated();
                let (xr, ev, acquiring) = me.advance(up as f32, xt as f32);
                let e = me.last_error();
                e2 += e * e;
                ne += 1;
                if traces {
                    x_ref.push(xr);
                    omega.push(w);
                }
                if let Some(ev) = ev {
                    let ev64 = match ev {
                        ReadoutEvent::Used(w) => ReadoutEvent::Used(me.inner.config().omega_start + w as f64),
                        ReadoutEvent::Refused(w) => ReadoutEvent::Refused(me.inner.config().omega_start + w as f64),
                        ReadoutEvent::Held => ReadoutEvent::Held,
                    };
                    r.push_parts(
                        me.inner.samples() - 1,
                        ev64,
                        me.inner.omega_ref(),
                        &me.theta_now(),
                        acquiring,
                        (e2 / ne as f64).sqrt(),
                    );
                    e2 = 0.0;
                    ne = 0;
                }
                up = ut;
            }
            me.err2 = (e2, ne);
        });
        let d = r.into_dict(py)?;
        if traces {
            d.set_item("x_ref", PyArray1::from_vec(py, x_ref))?;
            d.set_item("omega", PyArray1::from_vec(py, omega))?;
        }
        Ok(d)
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
    /// The counters, as Tracker.counts().
    fn counts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let none = EstimatorCounts::default();
        let c = match self.inner.lock() {
            Lock32State::Pole(p) => p.estimator().counts(),
            Lock32State::Phase(_) => &none,
        };
        counts_dict(py, &self.inner.readout().counts, c)
    }

    fn copy(&self) -> Self {
        self.clone()
    }
}

/// The read-outs of a Tracker.run, column by column.
#[derive(Default)]
struct Readouts {
    sample: Vec<u64>,
    omega_hat: Vec<f64>,
    omega_ref: Vec<f64>,
    status: Vec<u8>,
    theta: Vec<f64>,
    error_rms: Vec<f64>,
    acquiring: Vec<bool>,
}

impl Readouts {
    fn push(&mut self, t: &CoreTracker, ev: ReadoutEvent, acquiring: bool, error_rms: f64) {
        // The read-out follows the sample the tracker has just counted.
        let theta: [f64; N_THETA] = (*t.estimator().rpe().theta()).into();
        self.push_parts(t.samples() - 1, ev, t.omega_ref(), &theta, acquiring, error_rms);
    }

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
fn counts_dict<'py>(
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

/// One block's results: min and max of u and ε = x_ref − x (V), the frequency the
/// reference used in the block's last sample and ω̂ of the model at its end (rad/s).
#[pyclass(module = "resotrack._core", name = "BlockStats", frozen, get_all)]
struct BlockStats {
    u_min: f64,
    u_max: f64,
    eps_min: f64,
    eps_max: f64,
    omega_ref: f64,
    omega_hat: f64,
}

#[pymethods]
impl BlockStats {
    /// (u_min, u_max, eps_min, eps_max, omega_ref, omega_hat).
    fn as_tuple(&self) -> (f64, f64, f64, f64, f64, f64) {
        (
            self.u_min,
            self.u_max,
            self.eps_min,
            self.eps_max,
            self.omega_ref,
            self.omega_hat,
        )
    }
    fn __repr__(&self) -> String {
        format!(
            "BlockStats(u_min={}, u_max={}, eps_min={}, eps_max={}, omega_ref={}, omega_hat={})",
            self.u_min, self.u_max, self.eps_min, self.eps_max, self.omega_ref, self.omega_hat
        )
    }
}

/// The simulated bench of Fig. 5 run inside the core, a block of samples per call.
///
/// ClosedLoop(*, bench, plant, controller, noise, tracker, theta0, omega_start, seed,
/// precision="f64")
///
/// bench: {ts, u_limit, mode, omega_nominal, amplitude, ramp_s, ramp,
/// peaks_from_s, omega_err_from_s} (s, V, rad/s); plant: {xi, omega_n, k, kf};
/// controller: a Controller of order <= 4; noise: NoiseModel.core_args(); tracker:
/// the tracker's flat settings; theta0: its initial model; omega_start: rad/s;
/// precision: the tracker's float type, "f64" or "f32" (the float32 tracker of a
/// drive card: the phase lock, lock="phase", in the adaptive mode; the plant, noise,
/// controller and metrics stay float64). Built by resotrack.simulation.build_loop.
#[pyclass(module = "resotrack._core", name = "ClosedLoop")]
struct ClosedLoop {
    inner: CoreLoop,
    /// The initial model (θ̂ of a tracker without a running estimator).
    theta0: [f64; N_THETA],
}

const BENCH_KEYS: [&str; 9] = [
    "ts",
    "u_limit",
    "mode",
    "omega_nominal",
    "amplitude",
    "ramp_s",
    "ramp",
    "peaks_from_s",
    "omega_err_from_s",
];

#[pymethods]
impl ClosedLoop {
    #[new]
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (*, bench, plant, controller, noise, tracker, theta0, omega_start, seed, precision="f64"))]
    fn new(
        bench: &Bound<'_, PyDict>,
        plant: &Bound<'_, PyDict>,
        controller: PyRef<'_, Controller>,
        noise: &Bound<'_, PyDict>,
        tracker: &Bound<'_, PyDict>,
        theta0: Vec<f64>,
        omega_start: f64,
        seed: u64,
        precision: &str,
    ) -> PyResult<Self> {
        let precision = settings::parse_precision(precision)?;
        settings::check_keys(bench, "bench", &BENCH_KEYS)?;
        let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
            bench
                .get_item(k)?
                .ok_or_else(|| PyValueError::new_err(format!("{k}: missing bench setting")))
        };
        let num = |k: &str| -> PyResult<f64> {
            get(k)?
                .extract::<f64>()
                .map_err(|e| PyValueError::new_err(format!("{k}: wrong type ({e})")))
        };
        let ts = num("ts")?;
        if !(ts.is_finite() && ts > 0.0) {
            return Err(PyValueError::new_err("ts: must be finite and > 0 s"));
        }
        let secs = |k: &'static str| -> PyResult<u64> { samples(k, num(k)?, ts).map_err(err) };
        let mode: String = get("mode")?.extract()?;
        let ramp: String = get("ramp")?.extract()?;
        let cfg = LoopConfig {
            ts,
            u_limit: num("u_limit")?,
            mode: settings::parse_mode(&mode)?,
            omega_nominal: num("omega_nominal")?,
            peaks_from: secs("peaks_from_s")?,
            omega_err_from: secs("omega_err_from_s")?,
        };
        cfg.validate().map_err(err)?;
        if controller.order > resotrack_core::closed_loop::LOOP_CONTROLLER_ORDER {
            return Err(PyValueError::new_err(format!(
                "controller: the loop runs controllers of order <= {}, got {}",
                resotrack_core::closed_loop::LOOP_CONTROLLER_ORDER,
                controller.order
            )));
        }
        let k = controller
            .inner
            .resized::<{ resotrack_core::closed_loop::LOOP_CONTROLLER_ORDER }>()
            .map_err(err)?;
        let reference = reference_config(num("amplitude")?, num("ramp_s")?, &ramp, ts)?;
        let tr = tracker_config(tracker, theta0, ts, omega_start, reference)?;
        let noise = settings::noise_from_dict(noise)?;
        let plant = settings::plant_from_dict(plant)?;
        let theta0 = tr.theta0;
        let inner =
            CoreLoop::with_precision(cfg, plant, k, &noise, tr, seed, precision).map_err(err)?;
        Ok(Self { inner, theta0 })
    }

    /// The tracker's float type: "f64" or "f32".
    #[getter]
    fn precision(&self) -> &'static str {
        settings::precision_name(self.inner.precision())
    }

    /// Moves the plant's instrumentation pole to kf (rad/s, > 0); the state is kept.
    fn set_extra_pole(&mut self, kf: f64) -> PyResult<()> {
        self.inner.set_extra_pole(kf).map_err(err)
    }

    /// Runs n samples at the true resonance omega_r (rad/s) with the faults of the
    /// bit mask `faults` (FAULT_KINDS). Returns the block's BlockStats; with
    /// traces=True also a dict of per-sample arrays u, x, x_ref, omega_ref.
    #[pyo3(signature = (n, omega_r, traces=false, faults=0))]
    fn run_block<'py>(
        &mut self,
        py: Python<'py>,
        n: usize,
        omega_r: f64,
        traces: bool,
        faults: u32,
    ) -> PyResult<Bound<'py, PyAny>> {
        if faults >= 32 {
            return Err(PyValueError::new_err(format!(
                "faults: a bit mask of FAULT_KINDS (< 32), got {faults}"
            )));
        }
        let inner = &mut self.inner;
        let faults = Faults::from_bits(faults);
        let stats = |st: resotrack_core::closed_loop::BlockStats| BlockStats {
            u_min: st.u_min,
            u_max: st.u_max,
            eps_min: st.eps_min,
            eps_max: st.eps_max,
            omega_ref: st.omega_ref,
            omega_hat: st.omega_hat,
        };
        if traces {
            let (mut u, mut x, mut xr, mut w) =
                (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            let st = py
                .detach(|| {
                    inner.run_block(
                        n,
                        omega_r,
                        faults,
                        Some(Traces {
                            u: &mut u,
                            x: &mut x,
                            x_ref: &mut xr,
                            omega_ref: &mut w,
                        }),
                    )
                })
                .map_err(err)?;
            let d = PyDict::new(py);
            d.set_item("u", PyArray1::from_vec(py, u))?;
            d.set_item("x", PyArray1::from_vec(py, x))?;
            d.set_item("x_ref", PyArray1::from_vec(py, xr))?;
            d.set_item("omega_ref", PyArray1::from_vec(py, w))?;
            Ok((Bound::new(py, stats(st))?, d)
                .into_pyobject(py)?
                .into_any())
        } else {
            let st = py
                .detach(|| inner.run_block(n, omega_r, faults, None))
                .map_err(err)?;
            Ok(Bound::new(py, stats(st))?.into_any())
        }
    }

    /// The run's figures of merit so far, as a dict (V, rad/s, counts).
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = self.inner.metrics();
        let t = self.inner.tracker();
        let est = t
            .as_f64()
            .map_or_else(EstimatorCounts::default, |t| *t.estimator().counts());
        let d = counts_dict(py, &t.readout_counts(), &est)?;
        d.set_item("u_peak", m.u_peak)?;
        d.set_item("eps_peak", m.eps_peak)?;
        d.set_item("omega_err_peak", m.omega_err_peak)?;
        let rms = if m.omega_err_count > 0 {
            (m.omega_err_sumsq / m.omega_err_count as f64).sqrt()
        } else {
            f64::NAN
        };
        d.set_item("omega_err_rms", rms)?;
        d.set_item("saturated_samples", m.saturated)?;
        d.set_item("samples", self.inner.samples())?;
        Ok(d)
    }

    /// θ̂ of the estimator in the loop (the float32 phase lock has none: its
    /// initial model).
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let theta = match self.inner.tracker().as_f64() {
            Some(t) => t.estimator().rpe().theta().iter().copied().collect(),
            None => self.theta0.to_vec(),
        };
        PyArray1::from_vec(py, theta)
    }

    /// The frequency the tracker hands to the reference now, rad/s (float32: the
    /// frequency its phase accumulator generates).
    #[getter]
    fn omega_ref(&self) -> f64 {
        self.inner.tracker().omega_ref()
    }

    /// Samples run so far.
    #[getter]
    fn samples(&self) -> u64 {
        self.inner.samples()
    }
}

/// Every named tracker's settings as flat dicts (None: off), from the core's presets,
/// for `device` (the dict of `resotrack.device.Device.core_args()`; None: the paper's):
/// every device-dependent setting derived by `presets::for_device`.
#[pyfunction]
#[pyo3(signature = (device=None))]
fn tracker_presets<'py>(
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
fn bench_for_device<'py>(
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
fn normalize_tracker<'py>(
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
fn butter_bandpass(low: f64, high: f64, ts: f64) -> PyResult<Vec<[f64; 5]>> {
    let c = core_butter_bandpass(low, high, ts).map_err(err)?;
    Ok(c.sections.iter().map(|s| s.to_array()).collect())
}

/// Whether the tracker of the flat settings `tracker` runs in float32
/// (precision="f32"): the phase lock at the nominal target (lock="phase") and the
/// pole lock (lock="pole"), every estimator form; not the hybrid.
#[pyfunction]
fn runs_in_float32(tracker: &Bound<'_, PyDict>) -> PyResult<bool> {
    let s = settings::tracker_from_dict(tracker)?;
    Ok(resotrack_core::tracker32::runs_in_float32(&s))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<RpeOe>()?;
    m.add_class::<Controller>()?;
    m.add_class::<Rbs>()?;
    m.add_class::<Tracker>()?;
    m.add_class::<Tracker32>()?;
    m.add_class::<BlockStats>()?;
    m.add_class::<ClosedLoop>()?;
    m.add_function(wrap_pyfunction!(resonance_frequency, m)?)?;
    m.add_function(wrap_pyfunction!(damping, m)?)?;
    m.add_function(wrap_pyfunction!(complex_pole, m)?)?;
    m.add_function(wrap_pyfunction!(is_stable, m)?)?;
    m.add_function(wrap_pyfunction!(noise_sequence, m)?)?;
    m.add_function(wrap_pyfunction!(plant_zoh, m)?)?;
    m.add_function(wrap_pyfunction!(tracker_presets, m)?)?;
    m.add_function(wrap_pyfunction!(bench_for_device, m)?)?;
    m.add("PAPER_DEVICE", settings::device_to_dict(py, &presets::DeviceParams::PAPER)?)?;
    m.add_function(wrap_pyfunction!(normalize_tracker, m)?)?;
    m.add_function(wrap_pyfunction!(butter_bandpass, m)?)?;
    m.add_function(wrap_pyfunction!(runs_in_float32, m)?)?;
    m.add("TS", resotrack_core::TS)?;
    m.add("OMEGA_R_NOMINAL", resotrack_core::OMEGA_R_NOMINAL)?;
    m.add("DEFAULT_TRACKER", presets::DEFAULT)?;
    m.add("TRACKER_FIELDS", settings::TRACKER_FIELDS.to_vec())?;
    m.add("PRECISIONS", settings::PRECISIONS.to_vec())?;
    m.add("BENCH_DEFAULTS", settings::bench_to_dict(py, &BENCH)?)?;
    let kinds = PyDict::new(py);
    for (name, bits) in Faults::KINDS {
        kinds.set_item(name, bits)?;
    }
    m.add("FAULT_KINDS", kinds)?;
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
    lim.set_item("acquisition", acq)?;
    m.add("PRESET_CONSTANTS", lim)?;
    Ok(())
}
