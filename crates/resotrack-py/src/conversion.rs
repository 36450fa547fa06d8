//! Conversion and checking of Python values: arrays, numbers, counts, pickle
//! words and recordings, each refusal a ValueError naming the field.

use crate::settings::err;
use numpy::{AllowTypeChange, PyArrayDescr, PyArrayLike1, PyReadonlyArray1, PyUntypedArray};
use numpy::{PyArrayDescrMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyBytes, PyComplex, PyFloat, PyInt};
use resotrack_core::estimator::Prefilter;
use resotrack_core::prefilter::Biquad;
use resotrack_core::snapshot::BAD_SNAPSHOT;
use std::borrow::Cow;

/// `obj` as a 1-D float64 array: any array-like NumPy can cast to float64 (lists,
/// integer arrays) is accepted; anything else is a ValueError naming `name`.
/// Complex input is refused (NumPy would only warn and drop the imaginary part).
pub(crate) fn floats<'py>(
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
pub(crate) fn refuse_complex(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<()> {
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
pub(crate) fn real(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<f64> {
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
pub(crate) fn unsigned(name: &str, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<u64> {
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
pub(crate) fn words_to_bytes<'py>(py: Python<'py>, words: &[u64]) -> Bound<'py, PyBytes> {
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    PyBytes::new(py, &bytes)
}

/// The words of a pickle state from words_to_bytes; anything else is refused.
pub(crate) fn bytes_to_words(state: &Bound<'_, PyAny>) -> PyResult<Vec<u64>> {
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

pub(crate) fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// The values of a 1-D array, borrowed when it is contiguous, copied otherwise.
pub(crate) fn values<'a>(a: &'a PyReadonlyArray1<'_, f64>) -> Cow<'a, [f64]> {
    match a.as_slice() {
        Ok(s) => Cow::Borrowed(s),
        Err(_) => Cow::Owned(a.as_array().to_vec()),
    }
}

/// Refuses x of another length than u, naming x.
pub(crate) fn same_length(us: &[f64], xs: &[f64]) -> PyResult<()> {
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
pub(crate) fn check_recording(us: &[f64], xs: &[f64], u_before: f64) -> PyResult<()> {
    same_length(us, xs)?;
    if !u_before.is_finite() {
        return Err(PyValueError::new_err("u_before: must be finite"));
    }
    check_finite("u", us)?;
    check_finite("x", xs)
}

pub(crate) fn check_finite(name: &str, xs: &[f64]) -> PyResult<()> {
    match xs.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(PyValueError::new_err(format!(
            "{name}: must be finite (NaN or Inf at index {i})"
        ))),
    }
}

/// One or two biquad sections (b0, b1, b2, a1, a2), or none.
pub(crate) fn parse_prefilter(prefilter: Option<Vec<Vec<f64>>>) -> PyResult<Option<Prefilter>> {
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
