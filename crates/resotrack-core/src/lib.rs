//! # resotrack-core
//!
//! Resonance-frequency tracking for a MEMS gyroscope's drive mode by recursive
//! identification (Morelli et al.).
//!
//! The deployable unit is the [`tracker`]: one call per sample with u(t−1) and
//! x(t), composed of stages with one job each: the [`prefilter`] L(q) and the
//! recursive prediction-error estimator of the third-order model ([`rpe`], eqs.
//! (4)-(7), behind the prefilter in [`estimator`]), the read-out policy
//! ([`readout`]: the complex-pole read-out of [`pole`], eq. (8), on schedule), the
//! [`sensor_guard`] and the sinusoidal reference ([`reference`](mod@reference), eq. (9)).
//! The named trackers are defined once in [`presets`]. [`tracker32`] is the
//! tracker in float32 for a card with a single-precision FPU (the pole lock over
//! the float32 estimator stage of [`rpe32`], and the phase lock; not the hybrid);
//! what both float types share is written once over [`real::Real`], and what both
//! trackers answer is the [`track::Track`] trait.
//!
//! Around it, for simulation: the controller's difference equation
//! ([`controller`]), the excitation ([`rbs`]), the drive-mass plant ([`plant`]),
//! the noise model ([`noise`]), the [`front_end`] that forms the measured x, the
//! injected [`faults`] and the bench of Fig. 5 ([`closed_loop`], its tracker in
//! either float type); [`trig`] holds the small-argument sine and cosine the
//! reference and the noise use, and the float32 tracker's kernels.
//!
//! `no_std`, no heap, fixed-size `nalgebra` matrices, `libm` for the math. Every
//! public per-sample function refuses non-finite input with a [`Error`] and leaves
//! its object unchanged.
#![cfg_attr(not(any(feature = "std", test)), no_std)]
#![deny(missing_docs)]
// `!(x > 0.0)` is deliberate throughout: it refuses NaN as well as the out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod closed_loop;
pub mod controller;
pub mod error;
pub mod estimator;
pub mod faults;
pub mod front_end;
pub mod noise;
pub mod phase_lock;
pub mod plant;
pub mod pole;
pub mod prefilter;
pub mod presets;
pub mod rbs;
pub mod readout;
pub mod real;
pub mod reference;
pub mod rpe;
pub mod rpe32;
pub mod sensor_guard;
pub mod snapshot;
pub mod track;
pub mod tracker;
pub mod tracker32;
pub mod trig;

pub use error::Error;

/// The former name of [`sensor_guard`] (until 2026-12-16; one release).
#[deprecated(
    note = "renamed to `resotrack_core::sensor_guard` (one name per concept: the sensor guard)"
)]
pub mod guard {
    pub use crate::sensor_guard::*;
}

/// Sampling time of the paper's electronic card, Ts = 1.6e-5 s (62.5 kHz).
pub const TS: f64 = 1.6e-5;
/// The nominal resonance ω_r at 30 °C, rad/s.
pub const OMEGA_R_NOMINAL: f64 = 72788.728864;
