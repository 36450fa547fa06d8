//! `ClosedLoop` and `BlockStats`: the simulated bench of Fig. 5 run in the core.

use crate::controller::Controller;
use crate::settings;
use crate::settings::err;
use crate::tracker::{counts_dict, reference_config, tracker_config};
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use resotrack_core::closed_loop::{ClosedLoop as CoreLoop, Faults, LoopConfig, Traces};
use resotrack_core::front_end::{Coupling, FrontEndConfig};
use resotrack_core::track::Track;
use resotrack_core::tracker::{samples, N_THETA};

/// One block's results: min and max of u and ε = x_ref − x (V), the frequency the
/// reference used in the block's last sample and ω̂ of the model at its end (rad/s).
#[pyclass(module = "resotrack._core", name = "BlockStats", frozen, get_all)]
pub(crate) struct BlockStats {
    pub(crate) u_min: f64,
    pub(crate) u_max: f64,
    pub(crate) eps_min: f64,
    pub(crate) eps_max: f64,
    pub(crate) omega_ref: f64,
    pub(crate) omega_hat: f64,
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
/// drive card, in the adaptive mode: the pole lock, as robust, and the phase lock at
/// the nominal target, as pll; not the hybrid; the plant, noise, controller and
/// metrics stay float64). Built by resotrack.simulation.build_loop.
#[pyclass(module = "resotrack._core", name = "ClosedLoop")]
pub(crate) struct ClosedLoop {
    pub(crate) inner: CoreLoop,
    /// The initial model (θ̂ of a tracker without a running estimator).
    pub(crate) theta0: [f64; N_THETA],
}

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
        settings::check_keys(bench, "bench", &resotrack_core::closed_loop::BENCH_KEYS)?;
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
        // A loop setting the dict does not hold is the bench's (LoopConfig::bench).
        let cfg = LoopConfig {
            u_limit: num("u_limit")?,
            peaks_from: secs("peaks_from_s")?,
            omega_err_from: secs("omega_err_from_s")?,
            ..LoopConfig::bench(ts, settings::parse_mode(&mode)?, num("omega_nominal")?)
                .map_err(err)?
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
        let front_end = FrontEndConfig::new(settings::noise_from_dict(noise)?);
        let plant = settings::plant_from_dict(plant)?;
        let theta0 = tr.theta0;
        let inner = CoreLoop::with_precision(cfg, plant, k, &front_end, tr, seed, precision)
            .map_err(err)?;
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

    /// Moves the plant's damping ratio to xi and its static gain to k (V/V), the
    /// resonance kept; the state is kept. A refused value changes nothing.
    fn set_damping_gain(&mut self, xi: f64, k: f64) -> PyResult<()> {
        self.inner.set_damping_gain(xi, k).map_err(err)
    }

    /// Sets the front end's delay (s, in [0, 16 samples]) and its feedthrough D
    /// from u to x (V/V): x(t) = y(t - delay_s) + D u_held(t - delay_s) + noise.
    /// A refused value changes nothing.
    fn set_coupling(&mut self, delay_s: f64, feedthrough: f64) -> PyResult<()> {
        self.inner
            .set_coupling(Coupling {
                delay_s,
                feedthrough,
            })
            .map_err(err)
    }

    /// The model's read-out now: (omega_hat rad/s, damping xi, |G| at its
    /// resonance V/V) of the tracker's current theta (NaNs for a theta without a
    /// damped complex pole), or None for a tracker that identifies no model.
    fn model_readout(&self) -> Option<(f64, f64, f64)> {
        let t = self.inner.tracker();
        if !t.identifies() {
            return None;
        }
        let nan = (f64::NAN, f64::NAN, f64::NAN);
        let Some(theta) = t.theta() else {
            return Some(nan);
        };
        let ts = self.inner.plant().ts();
        let z0 = resotrack_core::pole::unit_pole(t.omega_ref(), ts);
        Some(
            resotrack_core::phase_lock::model_response(&theta, ts, z0)
                .map(|r| (r.omega, resotrack_core::pole::damping(r.pole), r.gain))
                .unwrap_or(nan),
        )
    }

    /// The true plant now: (omega_r rad/s, damping xi, |G| at omega_r V/V of the
    /// motional path with its read-out pole; no delay, no feedthrough).
    fn plant_readout(&self) -> (f64, f64, f64) {
        let p = self.inner.plant();
        let w = p.params().omega_r();
        (w, p.params().xi, p.response(w).norm())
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
        let d = counts_dict(py, &t.readout_counts(), &t.estimator_counts())?;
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

    /// θ̂ of the estimator in the loop, in either precision (a tracker that
    /// identifies nothing, the phase lock at the nominal target: its initial model).
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let theta = self.inner.tracker().theta().unwrap_or(self.theta0);
        PyArray1::from_vec(py, theta.to_vec())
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
