//! The sensor guard: a tracking error |x_ref − x| too large for the loop to be
//! locked marks the measurement as corrupt (dropout, freeze, spike), and the
//! estimator does not learn from it nor from the next `holdoff` samples, so the
//! prefilter's ringing does not enter the criterion either. An error that lasts
//! longer than `max_hold` is taken for a loop off its resonance (a start far from the
//! model, a saturated actuator), not for a failed sensor, and learning resumes.
//!
//! Not in the paper (its scheme has no guard).

use crate::error::{finite, Error};
use crate::real::Real;

/// How long the estimator keeps not learning after a corrupt measurement, s (1250
/// samples at 62.5 kHz), so the prefilter's ringing does not enter the criterion.
pub const SENSOR_HOLDOFF_S: f64 = 0.02;

/// The guard's coefficients (times in samples), with the threshold in the tracker's
/// float type (f64; f32 for [`crate::tracker32`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorGuard<F = f64> {
    /// A tracking error |x_ref − x| above this marks the measurement corrupt, V (> 0).
    pub threshold: F,
    /// Samples not learnt from after the last corrupt one.
    pub holdoff: u64,
    /// Longest hold, samples (None: no limit).
    pub max_hold: Option<u64>,
}

impl SensorGuard {
    /// No guard: an error is never above an infinite threshold (nor is a NaN), so
    /// every sample is learnt from, as without a guard (the tracker's per-sample path
    /// runs this one rather than branch on an `Option`).
    pub const OFF: SensorGuard = SensorGuard {
        threshold: f64::INFINITY,
        holdoff: 0,
        max_hold: None,
    };

    /// The same guard with its threshold in float32.
    pub fn to_f32(&self) -> SensorGuard<f32> {
        SensorGuard {
            threshold: self.threshold as f32,
            holdoff: self.holdoff,
            max_hold: self.max_hold,
        }
    }

    /// Refuses a threshold that is not > 0 (NaN included), naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        if !(finite("sensor_guard_threshold", self.threshold)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "sensor_guard_threshold",
                expected: "> 0 V (or None: off)",
            });
        }
        if self.max_hold == Some(0) {
            return Err(Error::OutOfRange {
                field: "sensor_guard_max_hold_s",
                expected: "> 0 samples (or None: no limit)",
            });
        }
        Ok(())
    }
}

impl<F: Real> SensorGuard<F> {
    /// Whether the estimator may learn from sample `t` whose tracking error is `e` (V);
    /// updates the guard's state.
    #[inline]
    pub fn learn(&self, st: &mut SensorGuardState, t: u64, e: F) -> bool {
        if e.abs() > self.threshold {
            if t >= st.hold_until {
                st.hold_since = t; // a new episode of corrupt data
            }
            st.hold_until = t + self.holdoff;
        }
        t >= st.hold_until
            || match self.max_hold {
                Some(m) => t - st.hold_since >= m,
                None => false,
            }
    }
}

/// The guard's mutable part.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SensorGuardState {
    hold_until: u64,
    hold_since: u64,
}

impl SensorGuardState {
    /// True while sample `t` falls in a hold.
    pub fn holding(&self, t: u64) -> bool {
        t < self.hold_until
    }
}

/// Snapshots ([`crate::snapshot`]).
impl SensorGuardState {
    /// Writes the state as words.
    pub fn save(&self, out: &mut impl FnMut(u64)) {
        out(self.hold_until);
        out(self.hold_since);
    }
    /// Reads what [`SensorGuardState::save`] wrote.
    pub fn restore(r: &mut crate::snapshot::Reader<'_>) -> Result<Self, Error> {
        Ok(Self {
            hold_until: r.word()?,
            hold_since: r.word()?,
        })
    }
}
