//! The one error type of the core: every refusal names the field it is about.

use core::fmt;

/// Why the core refused an input or could not produce a result.
///
/// Every variant names the offending field so that the Python layer can turn
/// it into a `ValueError` that says what to fix. A refused call never changes
/// the state of the object it was called on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error {
    /// The field holds NaN or an infinity.
    NonFinite(&'static str),
    /// The field is finite but outside its allowed range; `expected` says the range.
    OutOfRange {
        /// The field.
        field: &'static str,
        /// What the field must be.
        expected: &'static str,
    },
    /// A slice or array has the wrong length.
    Length {
        /// The field.
        field: &'static str,
        /// The length it must have.
        expected: usize,
        /// The length it has.
        got: usize,
    },
    /// The polynomial F(z) of the field has a root on or outside the unit circle.
    Unstable(&'static str),
    /// F(z) has three real roots, so there is no resonance to read.
    NoComplexPole,
    /// Finite input so large that the named result would overflow; refused.
    Overflow(&'static str),
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::NonFinite(field) => write!(f, "{field}: must be finite (got NaN or Inf)"),
            Error::OutOfRange { field, expected } => write!(f, "{field}: must be {expected}"),
            Error::Length {
                field,
                expected,
                got,
            } => write!(f, "{field}: expected length {expected}, got {got}"),
            Error::Unstable(field) => write!(
                f,
                "{field}: F(z) must be stable (all roots strictly inside the unit circle)"
            ),
            Error::Overflow(field) => write!(
                f,
                "{field}: would overflow (input too large); the sample was refused"
            ),
            Error::NoComplexPole => write!(
                f,
                "theta: F(z) has no complex pole (three real roots), so no resonance can be read"
            ),
        }
    }
}

#[cfg(feature = "std")]
extern crate std;
#[cfg(feature = "std")]
impl std::error::Error for Error {}

/// `Ok(x)` if `x` is finite, else [`Error::NonFinite`] naming `field`.
#[inline]
pub fn finite(field: &'static str, x: f64) -> Result<f64, Error> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(Error::NonFinite(field))
    }
}

/// Checks that every element of `xs` is finite.
#[inline]
pub fn all_finite(field: &'static str, xs: &[f64]) -> Result<(), Error> {
    if xs.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::NonFinite(field))
    }
}
