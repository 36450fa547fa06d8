//! `resotrack._core`: a thin PyO3 layer over resotrack-core. It converts and
//! validates; all the arithmetic is in the core. Errors become `ValueError`s
//! that name the field, and a refused call leaves every object as it was.

use nalgebra::Complex;
use numpy::{AllowTypeChange, PyArray1, PyArray2, PyArrayLike1, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use resotrack_core::closed_loop::{ClosedLoop as CoreLoop, Faults, LoopConfig, RefMode, Traces};
use resotrack_core::controller::Controller as CoreController;
use resotrack_core::noise::{Noise, NoiseConfig};
use resotrack_core::plant::{zoh as core_zoh, PlantParams};
use resotrack_core::pole;
use resotrack_core::rbs::Rbs as CoreRbs;
use resotrack_core::reference::Ramp;
use resotrack_core::rpe::{Gain, Guard, Prefilter, ResetTheta, RpeConfig, RpeOe as CoreRpe};
use resotrack_core::Error;
use std::borrow::Cow;

fn err(e: Error) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// `obj` as a 1-D float64 array: any array-like NumPy can cast to float64 (lists,
/// integer arrays) is accepted; anything else is a ValueError naming `name`.
fn floats<'py>(
    name: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<PyArrayLike1<'py, f64, AllowTypeChange>> {
    obj.extract::<PyArrayLike1<'py, f64, AllowTypeChange>>()
        .map_err(|e| {
            PyValueError::new_err(format!("{name}: expected a 1-D array of numbers ({e})"))
        })
}

/// The values of a 1-D array, borrowed when it is contiguous, copied otherwise.
fn values<'a>(a: &'a PyReadonlyArray1<'_, f64>) -> Cow<'a, [f64]> {
    match a.as_slice() {
        Ok(s) => Cow::Borrowed(s),
        Err(_) => Cow::Owned(a.as_array().to_vec()),
    }
}

fn check_finite(name: &str, xs: &[f64]) -> PyResult<()> {
    match xs.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(PyValueError::new_err(format!(
            "{name}: must be finite (NaN or Inf at index {i})"
        ))),
    }
}

/// The gain update named by `method`.
fn parse_gain(method: &str, lambda: f64, r: f64, q_b: f64, q_f: f64) -> PyResult<Gain> {
    Ok(match method {
        "forgetting" => Gain::Forgetting { lambda },
        "kalman" => Gain::Kalman { r, q_b, q_f },
        other => {
            return Err(PyValueError::new_err(format!(
                "method: must be 'forgetting' or 'kalman', got {other:?}"
            )))
        }
    })
}

/// The stability guard named by `guard`.
fn parse_guard(guard: &str, rho: f64) -> PyResult<Guard> {
    Ok(match guard {
        "reject" => Guard::Reject,
        "project" => Guard::Project { rho },
        other => {
            return Err(PyValueError::new_err(format!(
                "guard: must be 'reject' or 'project', got {other:?}"
            )))
        }
    })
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
        if sec.len() != 5 {
            return Err(PyValueError::new_err(format!(
                "prefilter: section {k} must have 5 coefficients (b0, b1, b2, a1, a2), got {}",
                sec.len()
            )));
        }
        pf.sections[k].copy_from_slice(sec);
    }
    Ok(Some(pf))
}

#[derive(Clone)]
enum Rpe {
    Nb3(CoreRpe<6>),
    Nb2(CoreRpe<5>),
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
    #[pyo3(signature = (theta0, forgetting_factor=0.99998, initial_covariance=100.0, nb=3, *,
        method="forgetting", noise_variance=1.0, drift_b=0.0, drift_f=0.0, max_trace=None,
        guard="reject", rho=0.999999, a_posteriori=false, prefilter=None, outlier_gate=None,
        scale_time=62500.0, sigma0=1e-3, max_step=None, equation_error=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        theta0: Vec<f64>,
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
        let cfg = RpeConfig {
            gain: parse_gain(method, forgetting_factor, noise_variance, drift_b, drift_f)?,
            p0: initial_covariance,
            max_trace: max_trace.unwrap_or(f64::INFINITY),
            guard: parse_guard(guard, rho)?,
            a_posteriori,
            prefilter: parse_prefilter(prefilter)?,
            outlier_gate: outlier_gate.unwrap_or(f64::INFINITY),
            scale_time,
            sigma0,
            max_step: max_step.unwrap_or(f64::INFINITY),
            equation_error,
        };
        cfg.validate().map_err(err)?;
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
            Rpe::Nb3(CoreRpe::new(theta0.try_into().unwrap(), cfg).map_err(err)?)
        } else {
            Rpe::Nb2(CoreRpe::new(theta0.try_into().unwrap(), cfg).map_err(err)?)
        };
        Ok(Self { inner })
    }

    /// θ̂(t) as a new float64 array of length nb + 3.
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let v: Vec<f64> = rpe_dispatch!(&self.inner, e => e.theta().iter().copied().collect());
        PyArray1::from_vec(py, v)
    }

    /// θ̂(0), the initial estimate.
    #[getter]
    fn theta0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let v: Vec<f64> = rpe_dispatch!(&self.inner, e => e.theta0().iter().copied().collect());
        PyArray1::from_vec(py, v)
    }

    /// P(t) = R(t)⁻¹ as a new (n, n) float64 array.
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (n, v): (usize, Vec<f64>) = rpe_dispatch!(&self.inner, e => {
            let p = e.covariance();
            (p.nrows(), p.transpose().iter().copied().collect())
        });
        PyArray1::from_vec(py, v).reshape([n, n])
    }

    /// Number of model parameters n = nb + 3.
    #[getter]
    fn n(&self) -> usize {
        rpe_dispatch!(&self.inner, e => e.theta().len())
    }

    /// The forgetting factor λ (None for the Kalman form).
    #[getter]
    fn forgetting_factor(&self) -> Option<f64> {
        match rpe_dispatch!(&self.inner, e => e.config().gain) {
            Gain::Forgetting { lambda } => Some(lambda),
            Gain::Kalman { .. } => None,
        }
    }

    /// The initial covariance p0.
    #[getter]
    fn initial_covariance(&self) -> f64 {
        rpe_dispatch!(&self.inner, e => e.config().p0)
    }

    /// Samples kept out of the update so far (step_hold: known corrupt).
    #[getter]
    fn gated(&self) -> u64 {
        rpe_dispatch!(&self.inner, e => e.gated())
    }

    /// Prediction errors clipped by the outlier clip so far.
    #[getter]
    fn clipped(&self) -> u64 {
        rpe_dispatch!(&self.inner, e => e.clipped())
    }

    /// Updates rejected by the stability guard so far.
    #[getter]
    fn rejected(&self) -> u64 {
        rpe_dispatch!(&self.inner, e => e.rejected())
    }

    /// The last prediction error ε(t) = x(t) − x̂(t), V.
    #[getter]
    fn last_error(&self) -> f64 {
        rpe_dispatch!(&self.inner, e => e.last_error())
    }

    /// One sample without learning: the predictor and filters run, θ̂ and P stay
    /// (for a sample known to be corrupt). Returns x̂(t) (V).
    fn step_hold(&mut self, u_prev: f64, x: f64) -> PyResult<f64> {
        rpe_dispatch!(&mut self.inner, e => e.step_hold(u_prev, x)).map_err(err)
    }

    /// One sample: u_prev = u(t−1) (V), x = x(t) (V). Returns x̂(t) (V).
    fn step(&mut self, u_prev: f64, x: f64) -> PyResult<f64> {
        rpe_dispatch!(&mut self.inner, e => e.step(u_prev, x)).map_err(err)
    }

    /// Runs t = 0..N−1: step t uses u[t−1] (u[−1] = 0) and x[t]. Returns θ̂ after
    /// each step as an (N, n) array. All inputs are checked before any step, so a
    /// refused call changes nothing. The GIL is released while it runs.
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (u, x) = (floats("u", u)?, floats("x", x)?);
        let (us, xs) = (values(&u), values(&x));
        if us.len() != xs.len() {
            return Err(PyValueError::new_err(format!(
                "x: expected the length of u ({}), got {}",
                us.len(),
                xs.len()
            )));
        }
        check_finite("u", &us)?;
        check_finite("x", &xs)?;
        let n = self.n();
        // Filled as it runs (no zeroing pass over a fresh allocation).
        let mut out = Vec::with_capacity(xs.len() * n);
        let inner = &mut self.inner;
        py.detach(
            || rpe_dispatch!(inner, e => e.run(0.0, &us, &xs, |th| out.extend_from_slice(th))),
        )
        .map_err(err)?;
        PyArray1::from_vec(py, out).reshape([xs.len(), n])
    }

    /// Re-initialises P = p0·I and the filter states; keep_theta=False restores θ̂(0).
    #[pyo3(signature = (keep_theta=true))]
    fn reset(&mut self, keep_theta: bool) {
        let how = if keep_theta {
            ResetTheta::Keep
        } else {
            ResetTheta::Initial
        };
        rpe_dispatch!(&mut self.inner, e => e.reset(how))
    }

    fn copy(&self) -> Self {
        self.clone()
    }

    fn __repr__(&self) -> String {
        let (n, cfg) = rpe_dispatch!(&self.inner, e => (e.theta().len(), e.config()));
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

/// Resonance frequency ω̂ = arg(p)/Ts of eq. (8), in rad/s.
///
/// theta: the model vector (its last three entries are f1, f2, f3). ts: sampling
/// time in s. z0: warm start of Newton's iteration (complex); default the nominal
/// pole e^{j ω_r Ts} at 72788.728864 rad/s.
#[pyfunction]
#[pyo3(signature = (theta, ts, z0=None))]
fn resonance_frequency(theta: Vec<f64>, ts: f64, z0: Option<Complex<f64>>) -> PyResult<f64> {
    let f = f_of(&theta)?;
    let z0 = z0.unwrap_or_else(|| pole::unit_pole(resotrack_core::OMEGA_R_NOMINAL, ts));
    pole::resonance_frequency(&f, ts, z0)
        .map(|r| r.0)
        .map_err(err)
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
    fn new(num: Vec<f64>, den: Vec<f64>) -> PyResult<Self> {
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
    fn step(&mut self, e: f64) -> PyResult<f64> {
        self.inner.step(e).map_err(err)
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
}

/// A maximal-length PRBS-31 random binary sequence of amplitude ±amplitude (V), seedable.
#[pyclass(module = "resotrack._core", name = "Rbs")]
struct Rbs {
    inner: CoreRbs,
}

#[pymethods]
impl Rbs {
    #[new]
    #[pyo3(signature = (amplitude=0.02, seed=0))]
    fn new(amplitude: f64, seed: u64) -> PyResult<Self> {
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
    fn take<'py>(&mut self, py: Python<'py>, n: usize) -> Bound<'py, PyArray1<f64>> {
        let v: Vec<f64> = (0..n).map(|_| self.inner.next()).collect();
        PyArray1::from_vec(py, v)
    }
}

fn noise_config(
    lp_b: [f64; 3],
    lp_a: [f64; 2],
    lp_gain: f64,
    floor_rms: f64,
    warmup: u32,
) -> PyResult<NoiseConfig> {
    check_finite("noise_lp_b", &lp_b)?;
    check_finite("noise_lp_a", &lp_a)?;
    if !(lp_gain.is_finite() && lp_gain >= 0.0) {
        return Err(PyValueError::new_err(
            "noise_lp_gain: must be finite and >= 0",
        ));
    }
    if !(floor_rms.is_finite() && floor_rms >= 0.0) {
        return Err(PyValueError::new_err(
            "noise_floor: must be finite and >= 0 V",
        ));
    }
    Ok(NoiseConfig {
        lp_b,
        lp_a,
        lp_gain,
        floor_rms,
        warmup,
    })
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
    let cfg = noise_config(lp_b, lp_a, lp_gain, floor_rms, warmup)?;
    let mut src = Noise::new(&cfg, seed);
    let v: Vec<f64> = py.detach(|| (0..n).map(|_| src.next()).collect());
    Ok(PyArray1::from_vec(py, v))
}

fn plant_params(xi: f64, omega_n: f64, k: f64, kf: f64) -> PyResult<PlantParams> {
    let p = PlantParams { xi, omega_n, k, kf };
    p.validate().map_err(err)?;
    Ok(p)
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
    let p = plant_params(xi, omega_n, k, kf)?;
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

/// The closed loop of Fig. 5 run inside the core, a block of samples per call.
/// Built by resotrack.simulation; see there for the meaning of every argument.
/// `estimator` is an RpeOe (nb = 3): the loop's own estimator starts from its
/// configuration and its theta0.
#[pyclass(module = "resotrack._core", name = "ClosedLoop")]
struct ClosedLoop {
    inner: CoreLoop,
}

fn parse_mode(mode: &str) -> PyResult<RefMode> {
    match mode {
        "fixed" => Ok(RefMode::Fixed),
        "oracle" => Ok(RefMode::Oracle),
        "adaptive" => Ok(RefMode::Adaptive),
        other => Err(PyValueError::new_err(format!(
            "mode: must be 'fixed', 'oracle' or 'adaptive', got {other:?}"
        ))),
    }
}

fn parse_ramp(ramp: &str) -> PyResult<Ramp> {
    match ramp {
        "linear" => Ok(Ramp::Linear),
        "raised-cosine" => Ok(Ramp::RaisedCosine),
        other => Err(PyValueError::new_err(format!(
            "ramp: must be 'linear' or 'raised-cosine', got {other:?}"
        ))),
    }
}

#[pymethods]
impl ClosedLoop {
    #[new]
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (*, ts, xi, omega_n, k, kf, ctrl_a, ctrl_b, ctrl_c, ctrl_d, estimator,
        amplitude, ramp_samples, ramp, rbs_amplitude,
        u_limit, mode, omega_nominal, reset_period, reset_keep_theta, readout_period,
        omega_min, omega_max, omega_rate_limit, sensor_fault_threshold, sensor_max_hold=u64::MAX,
        peaks_from, omega_err_from, noise_lp_b, noise_lp_a, noise_lp_gain, noise_floor, noise_warmup, seed))]
    fn new(
        ts: f64,
        xi: f64,
        omega_n: f64,
        k: f64,
        kf: f64,
        ctrl_a: Vec<Vec<f64>>,
        ctrl_b: Vec<f64>,
        ctrl_c: Vec<f64>,
        ctrl_d: f64,
        estimator: PyRef<'_, RpeOe>,
        amplitude: f64,
        ramp_samples: u64,
        ramp: &str,
        rbs_amplitude: f64,
        u_limit: f64,
        mode: &str,
        omega_nominal: f64,
        reset_period: u64,
        reset_keep_theta: bool,
        readout_period: u64,
        omega_min: f64,
        omega_max: f64,
        omega_rate_limit: f64,
        sensor_fault_threshold: f64,
        sensor_max_hold: u64,
        peaks_from: u64,
        omega_err_from: u64,
        noise_lp_b: [f64; 3],
        noise_lp_a: [f64; 2],
        noise_lp_gain: f64,
        noise_floor: f64,
        noise_warmup: u32,
        seed: u64,
    ) -> PyResult<Self> {
        let order = ctrl_a.len();
        if ctrl_a.iter().any(|r| r.len() != order) {
            return Err(PyValueError::new_err("ctrl_a: must be square"));
        }
        let flat: Vec<f64> = ctrl_a.into_iter().flatten().collect();
        let controller =
            CoreController::from_ss(&flat, &ctrl_b, &ctrl_c, ctrl_d, order).map_err(err)?;
        let cfg = LoopConfig {
            ts,
            amplitude,
            ramp_samples,
            ramp: parse_ramp(ramp)?,
            rbs_amplitude,
            u_limit,
            mode: parse_mode(mode)?,
            omega_nominal,
            reset_period,
            reset_theta: if reset_keep_theta {
                ResetTheta::Keep
            } else {
                ResetTheta::Initial
            },
            readout_period,
            omega_min,
            omega_max,
            omega_rate_limit,
            sensor_fault_threshold,
            sensor_max_hold,
            peaks_from,
            omega_err_from,
        };
        let noise = noise_config(
            noise_lp_b,
            noise_lp_a,
            noise_lp_gain,
            noise_floor,
            noise_warmup,
        )?;
        let plant = plant_params(xi, omega_n, k, kf)?;
        // The loop's estimator starts from the given one's configuration and theta0.
        let (theta0, rpe) = match &estimator.inner {
            Rpe::Nb3(e) => {
                let mut th = [0.0; 6];
                th.copy_from_slice(e.theta0().as_slice());
                (th, e.config())
            }
            Rpe::Nb2(_) => {
                return Err(PyValueError::new_err(
                    "estimator: the closed loop identifies the full model, nb = 3",
                ))
            }
        };
        let inner =
            CoreLoop::new(cfg, plant, controller, &noise, theta0, rpe, seed).map_err(err)?;
        Ok(Self { inner })
    }

    /// Runs n samples at the true resonance omega_r (rad/s). Returns the block's
    /// (u_min, u_max, eps_min, eps_max, omega_ref, omega_hat); with traces=True
    /// also a dict of per-sample arrays u, x, x_ref, omega_ref.
    #[pyo3(signature = (n, omega_r, traces=false, faults=0))]
    fn run_block<'py>(
        &mut self,
        py: Python<'py>,
        n: usize,
        omega_r: f64,
        traces: bool,
        faults: u32,
    ) -> PyResult<Bound<'py, PyAny>> {
        let inner = &mut self.inner;
        let faults = Faults::from_bits(faults);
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
            let t = (
                st.u_min,
                st.u_max,
                st.eps_min,
                st.eps_max,
                st.omega_ref,
                st.omega_hat,
            );
            Ok((t, d).into_pyobject(py)?.into_any())
        } else {
            let st = py
                .detach(|| inner.run_block(n, omega_r, faults, None))
                .map_err(err)?;
            let t = (
                st.u_min,
                st.u_max,
                st.eps_min,
                st.eps_max,
                st.omega_ref,
                st.omega_hat,
            );
            Ok(t.into_pyobject(py)?.into_any())
        }
    }

    /// The run's figures of merit so far, as a dict (V, rad/s, counts).
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = self.inner.metrics();
        let d = PyDict::new(py);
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
        d.set_item("readouts_used", m.readouts_used)?;
        d.set_item("readouts_refused", m.readouts_refused)?;
        d.set_item("readouts_held", m.readouts_held)?;
        d.set_item("estimator_gated", self.inner.estimator().gated())?;
        d.set_item("estimator_clipped", self.inner.estimator().clipped())?;
        d.set_item("estimator_rejected", self.inner.estimator().rejected())?;
        d.set_item("samples", self.inner.samples())?;
        Ok(d)
    }

    /// θ̂ of the estimator in the loop.
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.estimator().theta().iter().copied().collect())
    }

    /// Samples run so far.
    #[getter]
    fn samples(&self) -> u64 {
        self.inner.samples()
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<RpeOe>()?;
    m.add_class::<Controller>()?;
    m.add_class::<Rbs>()?;
    m.add_class::<ClosedLoop>()?;
    m.add_function(wrap_pyfunction!(resonance_frequency, m)?)?;
    m.add_function(wrap_pyfunction!(complex_pole, m)?)?;
    m.add_function(wrap_pyfunction!(is_stable, m)?)?;
    m.add_function(wrap_pyfunction!(noise_sequence, m)?)?;
    m.add_function(wrap_pyfunction!(plant_zoh, m)?)?;
    m.add("TS", resotrack_core::TS)?;
    m.add("OMEGA_R_NOMINAL", resotrack_core::OMEGA_R_NOMINAL)?;
    Ok(())
}
