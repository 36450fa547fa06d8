//! The bench's signals and plant: the `Rbs` excitation, the noise sequence and
//! the plant's zero-order hold.

use crate::conversion::{bytes_to_words, unsigned, words_to_bytes};
use crate::settings;
use crate::settings::err;
use numpy::PyArrayMethods;
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use resotrack_core::noise::Noise;
use resotrack_core::plant::zoh as core_zoh;
use resotrack_core::rbs::Rbs as CoreRbs;
use resotrack_core::snapshot::Reader;

/// A maximal-length PRBS-31 random binary sequence of amplitude ±amplitude (V), seedable.
#[pyclass(module = "resotrack._core", name = "Rbs")]
#[derive(Clone)]
pub(crate) struct Rbs {
    pub(crate) inner: CoreRbs,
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
pub(crate) fn noise_sequence<'py>(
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
pub(crate) fn plant_zoh<'py>(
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

/// The plant's parameters as the dict `ClosedLoop` takes (xi, omega_n in rad/s, k in
/// V/V, kf in rad/s): `PAPER_PLANT` is the core's `PlantParams::PAPER` through it.
pub(crate) fn plant_dict<'py>(
    py: Python<'py>,
    p: &resotrack_core::plant::PlantParams,
) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
    let d = pyo3::types::PyDict::new(py);
    d.set_item("xi", p.xi)?;
    d.set_item("omega_n", p.omega_n)?;
    d.set_item("k", p.k)?;
    d.set_item("kf", p.kf)?;
    Ok(d)
}
