//! [`Track`]: what every tracker answers, whatever its number format, read in
//! float64 at its boundary. Implemented by the float64 [`Tracker`] and the
//! float32 [`Tracker32`]; [`AnyTracker`] is the one place a caller chooses the
//! format at run time (the bench's [`crate::closed_loop::ClosedLoop`]).
//!
//! The rule "does this tracker identify a model" lives here and in the two
//! trackers' `identifies`; every binding reads it through this trait.

use crate::readout::ReadoutCounts;
use crate::rpe::Counts;
use crate::tracker::{Tracker, N_THETA};
use crate::tracker32::Tracker32;

/// The number format a tracker runs in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Precision {
    /// float64: [`Tracker`].
    #[default]
    F64,
    /// float32: [`Tracker32`] (the pole lock and the phase lock at the nominal
    /// target; not the hybrid).
    F32,
}

/// A tracker's read-outs, whatever its number format (frequencies absolute, in
/// rad/s, as float64).
pub trait Track {
    /// The number format it runs in.
    fn precision(&self) -> Precision;
    /// Whether it identifies a model (runs the RPE estimator): every lock but the
    /// phase lock at the nominal target.
    fn identifies(&self) -> bool;
    /// θ̂ now, (b1, b2, b3, f1, f2, f3); None when it identifies nothing (its
    /// model stays the initial θ₀).
    fn theta(&self) -> Option<[f64; N_THETA]>;
    /// The estimator's counters (all zero when it identifies nothing).
    fn estimator_counts(&self) -> Counts;
    /// Read-outs so far, by outcome.
    fn readout_counts(&self) -> ReadoutCounts;
    /// The frequency the next reference sample is generated at, rad/s (float32:
    /// its NCO's, [`Tracker32::omega_generated`]).
    fn omega_ref(&self) -> f64;
    /// The resonance read now, rad/s ([`Tracker::omega_hat_now`]; float32: the
    /// last reading used).
    fn omega_hat_now(&self) -> f64;
    /// Samples run so far.
    fn samples(&self) -> u64;
}

impl Track for Tracker {
    fn precision(&self) -> Precision {
        Precision::F64
    }
    fn identifies(&self) -> bool {
        Tracker::identifies(self)
    }
    fn theta(&self) -> Option<[f64; N_THETA]> {
        // The motional part (b0 of the direct term excluded).
        self.identifies().then(|| self.estimator().theta())
    }
    fn estimator_counts(&self) -> Counts {
        *self.estimator().counts()
    }
    fn readout_counts(&self) -> ReadoutCounts {
        *self.readout().counts()
    }
    fn omega_ref(&self) -> f64 {
        Tracker::omega_ref(self)
    }
    fn omega_hat_now(&self) -> f64 {
        Tracker::omega_hat_now(self)
    }
    fn samples(&self) -> u64 {
        Tracker::samples(self)
    }
}

impl Track for Tracker32 {
    fn precision(&self) -> Precision {
        Precision::F32
    }
    fn identifies(&self) -> bool {
        Tracker32::identifies(self)
    }
    fn theta(&self) -> Option<[f64; N_THETA]> {
        self.pole_lock().map(|p| p.estimator().rpe().theta())
    }
    fn estimator_counts(&self) -> Counts {
        self.pole_lock()
            .map_or_else(Counts::default, |p| *p.estimator().counts())
    }
    fn readout_counts(&self) -> ReadoutCounts {
        self.readout().counts
    }
    fn omega_ref(&self) -> f64 {
        self.omega_generated()
    }
    fn omega_hat_now(&self) -> f64 {
        self.omega_hat()
    }
    fn samples(&self) -> u64 {
        Tracker32::samples(self)
    }
}

/// A tracker in the number format chosen at run time, borrowed.
#[derive(Clone, Copy, Debug)]
pub enum AnyTracker<'a> {
    /// float64.
    F64(&'a Tracker),
    /// float32.
    F32(&'a Tracker32),
}

impl<'a> AnyTracker<'a> {
    /// The float64 tracker (None: float32).
    pub fn as_f64(self) -> Option<&'a Tracker> {
        match self {
            Self::F64(t) => Some(t),
            Self::F32(_) => None,
        }
    }
    /// The float32 tracker (None: float64).
    pub fn as_f32(self) -> Option<&'a Tracker32> {
        match self {
            Self::F64(_) => None,
            Self::F32(t) => Some(t),
        }
    }
    /// The tracker behind [`Track`].
    pub fn track(self) -> &'a dyn Track {
        match self {
            Self::F64(t) => t,
            Self::F32(t) => t,
        }
    }
}

macro_rules! any_dispatch {
    ($($name:ident -> $ty:ty),* $(,)?) => {
        impl Track for AnyTracker<'_> {
            $(fn $name(&self) -> $ty {
                match self {
                    Self::F64(t) => Track::$name(*t),
                    Self::F32(t) => Track::$name(*t),
                }
            })*
        }
    };
}

any_dispatch!(
    precision -> Precision,
    identifies -> bool,
    theta -> Option<[f64; N_THETA]>,
    estimator_counts -> Counts,
    readout_counts -> ReadoutCounts,
    omega_ref -> f64,
    omega_hat_now -> f64,
    samples -> u64,
);
