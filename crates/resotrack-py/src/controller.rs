//! `Controller`: a discrete controller's difference equation.

use crate::conversion::{bytes_to_words, check_finite, floats, real, values, words_to_bytes};
use crate::settings::err;
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use resotrack_core::controller::Controller as CoreController;
use resotrack_core::snapshot::{Reader, BAD_SNAPSHOT};

/// Largest controller order of the standalone Controller.
pub(crate) const MAX_ORDER: usize = 8;

/// A discrete controller's difference equation, one step(e) -> u per sample.
///
/// Controller(num, den): a transfer function in descending powers of z, as
/// scipy.signal.lfilter's (b, a); order at most 8. Controller.from_ss(A, B, C, D)
/// for a state space. e and u in V.
#[pyclass(module = "resotrack._core", name = "Controller", subclass)]
#[derive(Clone)]
pub(crate) struct Controller {
    pub(crate) inner: CoreController<MAX_ORDER>,
    pub(crate) order: usize,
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
