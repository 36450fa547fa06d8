//! # resotrack-core
//!
//! Resonance-frequency tracking for a MEMS gyroscope's drive mode by recursive
//! identification (Morelli et al.): the recursive prediction-error estimator of a
//! third-order output-error model ([`rpe`]), the complex-pole read-out of the
//! resonance ([`pole`]), the controller's difference equation ([`controller`]),
//! the adaptive sinusoidal reference ([`reference`](mod@reference)), the excitation ([`rbs`]), and
//! for simulation the drive-mass plant ([`plant`]), the noise model ([`noise`]) and
//! the closed loop of Fig. 5 ([`closed_loop`]); [`trig`] holds the small-argument
//! sine and cosine the reference and the noise use.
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
pub mod noise;
pub mod plant;
pub mod pole;
pub mod rbs;
pub mod reference;
pub mod rpe;
pub mod trig;

pub use error::Error;

/// Sampling time of the paper's electronic card, Ts = 1.6e-5 s (62.5 kHz).
pub const TS: f64 = 1.6e-5;
/// The nominal resonance ω_r at 30 °C, rad/s.
pub const OMEGA_R_NOMINAL: f64 = 72788.728864;
