//! The model's pole: resonance frequency (eq. (8)), damping, the complex pole
//! and stability of F(z), for one model or an array of them.

use crate::conversion::{check_finite, floats, values};
use crate::settings::err;
use nalgebra::Complex;
use numpy::{AllowTypeChange, PyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use resotrack_core::pole;

pub(crate) fn f_of(theta: &[f64]) -> PyResult<[f64; 3]> {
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
pub(crate) fn theta_rows(theta: &Bound<'_, PyAny>) -> PyResult<(Vec<[f64; 3]>, bool)> {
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
pub(crate) fn poles_of(
    rows: &[[f64; 3]],
    ts: f64,
    z0: Complex<f64>,
) -> PyResult<Vec<(f64, f64, bool)>> {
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

/// A single model given to resonance_frequency or damping: finite, and F(z) stable
/// (else a ValueError naming theta; an array's rows are NaN instead).
fn stable_row(theta: &[f64; 3]) -> PyResult<()> {
    check_finite("theta", theta)?;
    if !pole::is_stable(theta) {
        return Err(err(resotrack_core::Error::Unstable("theta")));
    }
    Ok(())
}

/// Resonance frequency ω̂ = arg(p)/Ts of eq. (8), in rad/s.
///
/// theta: the model vector (its last three entries are f1, f2, f3), or an (N, n)
/// array of them (e.g. RpeEstimator.run's), giving an (N,) array with NaN where F has no
/// complex pole or is unstable (a root on or outside the unit circle: no
/// resonance of a damped resonator). A single unstable or pole-less model is a
/// ValueError naming theta. ts: sampling time in s. z0: warm start of Newton's iteration
/// (complex); default the nominal pole e^{j ω_r Ts} at 72788.728864 rad/s (each
/// row of an array starts from the previous row's pole).
#[pyfunction]
#[pyo3(signature = (theta, ts, z0=None))]
pub(crate) fn resonance_frequency<'py>(
    py: Python<'py>,
    theta: &Bound<'py, PyAny>,
    ts: f64,
    z0: Option<Complex<f64>>,
) -> PyResult<Bound<'py, PyAny>> {
    let (rows, many) = theta_rows(theta)?;
    let z0 = z0.unwrap_or_else(|| pole::unit_pole(resotrack_core::OMEGA_R_NOMINAL, ts));
    if !many {
        stable_row(&rows[0])?;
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
/// theta: one model or an (N, n) array, giving an (N,) array with NaN where F
/// has no complex pole or is unstable (a root on or outside the unit circle: no
/// damped resonator), as resonance_frequency's. A single unstable or pole-less
/// model is a ValueError naming theta. ts: sampling time in s.
#[pyfunction]
#[pyo3(signature = (theta, ts, z0=None))]
pub(crate) fn damping<'py>(
    py: Python<'py>,
    theta: &Bound<'py, PyAny>,
    ts: f64,
    z0: Option<Complex<f64>>,
) -> PyResult<Bound<'py, PyAny>> {
    let (rows, many) = theta_rows(theta)?;
    let z0 = z0.unwrap_or_else(|| pole::unit_pole(resotrack_core::OMEGA_R_NOMINAL, ts));
    if !many {
        if !(ts.is_finite() && ts > 0.0) {
            return Err(PyValueError::new_err("ts: must be finite and > 0 s"));
        }
        stable_row(&rows[0])?;
        let p = pole::complex_pole(&rows[0], z0).map_err(err)?;
        return Ok(pole::damping(p).into_pyobject(py)?.into_any());
    }
    let v: Vec<f64> = poles_of(&rows, ts, z0)?
        .into_iter()
        .map(|p| if p.2 { p.1 } else { f64::NAN })
        .collect();
    Ok(PyArray1::from_vec(py, v).into_any())
}

/// The complex pole of F(z) with Im p > 0, by Newton from z0 with the closed-form fallback.
#[pyfunction]
#[pyo3(signature = (theta, z0=None))]
pub(crate) fn complex_pole(theta: Vec<f64>, z0: Option<Complex<f64>>) -> PyResult<Complex<f64>> {
    let f = f_of(&theta)?;
    let z0 =
        z0.unwrap_or_else(|| pole::unit_pole(resotrack_core::OMEGA_R_NOMINAL, resotrack_core::TS));
    pole::complex_pole(&f, z0).map_err(err)
}

/// True if all roots of z³ + f1 z² + f2 z + f3 (the last three entries of theta) are inside the unit circle.
#[pyfunction]
pub(crate) fn is_stable(theta: Vec<f64>) -> PyResult<bool> {
    let f = f_of(&theta)?;
    check_finite("theta", &f)?;
    Ok(pole::is_stable(&f))
}
