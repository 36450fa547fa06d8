//! `RpeEstimator` (formerly `RpeOe`, an alias kept one release): the recursive
//! prediction-error estimator on its own (eqs. (4)-(7)), output-error or equation-error form.

use crate::conversion::{
    bytes_to_words, check_finite, floats, parse_prefilter, real, same_length, unsigned, values,
    words_to_bytes,
};
use crate::settings;
use crate::settings::{err, one_of, RpeKnobs};
use numpy::PyArrayMethods;
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyTuple};
use resotrack_core::estimator::Estimator;
use resotrack_core::presets;
use resotrack_core::rpe::{Gain, PAPER_LAMBDA, PAPER_P0};
use resotrack_core::snapshot::{Reader, BAD_SNAPSHOT};

#[derive(Clone)]
pub(crate) enum Rpe {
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

/// Recursive prediction-error estimator of eqs. (4)-(7): the output-error model as
/// the paper writes it, or its equation-error (ARX) form (`equation_error=True`);
/// `RpeOe`, its former name (it runs both forms), is kept one release as an alias.
///
/// RpeEstimator(theta0, forgetting_factor=0.99998, initial_covariance=100.0, nb=3)
///
/// theta0: (b1, b2, [b3,] f1, f2, f3) of G(z) = B(z)/F(z), length nb + 3; F must be stable.
/// forgetting_factor: λ in (0, 1]. initial_covariance: p0 > 0, P(0) = p0·I
/// (the paper's R(0) = 0.01 I). nb: 3, or 2 for the paper's b3 = 0.
/// The defaults are the paper's algorithm and nothing else.
///
/// Keyword-only variants (none is the paper's): method='kalman' with
/// noise_variance r (V²), drift_b and drift_f (random-walk variance per sample of
/// each b and f parameter); max_trace (bound on trace P); stability_guard='project'
/// with stability_radius (reflect unstable roots into that radius instead of
/// rejecting; the former names guard and rho are accepted for one release, with a
/// DeprecationWarning);
/// a_posteriori=True (a-posteriori prediction in the regressor); prefilter
/// (1 or 2 biquad sections (b0, b1, b2, a1, a2) applied to u and x);
/// outlier_gate (Huber clip: an error beyond outlier_gate·σ̂ enters the update
/// clipped to it, σ̂ a running scale of the clipped errors with time constant
/// scale_time samples and floor sigma0 V); max_step
/// (largest change of any f coefficient per update); equation_error=True (the
/// ARX form: measured x in the regressor, no 1/F filtering).
#[pyclass(module = "resotrack._core", name = "RpeEstimator", subclass)]
#[derive(Clone)]
pub(crate) struct RpeEstimator {
    pub(crate) inner: Rpe,
}

#[pymethods]
impl RpeEstimator {
    #[new]
    #[pyo3(signature = (theta0, forgetting_factor=PAPER_LAMBDA, initial_covariance=PAPER_P0, nb=3, *,
        method="forgetting", noise_variance=presets::DEFAULT_NOISE_VARIANCE, drift_b=0.0, drift_f=0.0,
        max_trace=None, stability_guard=None, stability_radius=None, a_posteriori=false, prefilter=None,
        outlier_gate=None, scale_time=presets::DEFAULT_SCALE_TIME, sigma0=presets::DEFAULT_SIGMA0,
        max_step=None, equation_error=false, guard=None, rho=None),
        // The defaults spelt out for help() and inspect (tests/test_single_source.py checks them).
        text_signature = "(theta0, forgetting_factor=0.99998, initial_covariance=100.0, nb=3, *, method='forgetting', noise_variance=1.0, drift_b=0.0, drift_f=0.0, max_trace=None, stability_guard='reject', stability_radius=0.999999, a_posteriori=False, prefilter=None, outlier_gate=None, scale_time=62500.0, sigma0=0.001, max_step=None, equation_error=False, guard=None, rho=None)")]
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
        stability_guard: Option<String>,
        stability_radius: Option<f64>,
        a_posteriori: bool,
        prefilter: Option<Vec<Vec<f64>>>,
        outlier_gate: Option<f64>,
        scale_time: f64,
        sigma0: f64,
        max_step: Option<f64>,
        equation_error: bool,
        guard: Option<String>,
        rho: Option<f64>,
    ) -> PyResult<Self> {
        let py = theta0.py();
        let stability_guard = one_of(py, "guard", guard, "stability_guard", stability_guard)?
            .unwrap_or_else(|| "reject".into());
        let stability_radius = one_of(py, "rho", rho, "stability_radius", stability_radius)?
            .unwrap_or(presets::DEFAULT_STABILITY_RADIUS);
        let cfg = RpeKnobs {
            method,
            forgetting_factor,
            initial_covariance,
            noise_variance,
            drift_b,
            drift_f,
            max_trace,
            stability_guard: &stability_guard,
            stability_radius,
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
    #[pyo3(signature = (u, x, every=None), text_signature = "($self, u, x, every=1)")]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        x: &Bound<'py, PyAny>,
        every: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (u, x) = (floats("u", u)?, floats("x", x)?);
        let (us, xs) = (values(&u), values(&x));
        same_length(&us, &xs)?;
        // 1 (a row after each step) when not given.
        let every = match every {
            None => Some(1),
            Some(e) => unsigned("every", e, "the spacing of the rows")
                .ok()
                .and_then(|v| usize::try_from(v).ok()),
        }
        .filter(|&v| v >= 1)
        .ok_or_else(|| {
            let shown = every
                .map(|e| e.repr().map(|r| r.to_string()).unwrap_or_default())
                .unwrap_or_default();
            PyValueError::new_err(format!(
                "every: must be an integer in [1, 2**64) (samples per row), got {shown}"
            ))
        })?;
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
            "RpeEstimator(nb={}, {:?}, initial_covariance={})",
            n - 3,
            cfg.gain,
            cfg.p0
        )
    }
}
