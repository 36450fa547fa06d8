//! The whole float32 C ABI (`resotrack_tracker32_*`, the state `resotrack_tracker32`)
//! over the core's [`Tracker32`](resotrack_core::tracker32::Tracker32), for a card
//! with a single-precision FPU: the pole locks (as `robust`) and the phase lock at
//! the nominal target (as `pll`); the hybrid is refused naming `lock` by every
//! `init`. The core's module says how the state is laid out so that float32 loses
//! nothing (the integer phase accumulator, frequencies as float32 offsets from
//! omega_start, sin/cos from the integer phase, integer schedules; initialisation
//! in float64, once).
//!
//! [`Abi32`] is the float32 tracker as the ABI holds it (formerly `Lock32`, a name
//! kept one release); its functions are the float64 ABI's, declared by the same
//! macro ([`crate::abi`]), plus `resotrack_tracker32_omega_ref_offset`.

use resotrack_core::track::Track;
use resotrack_core::tracker::{TrackerSettings, N_THETA};
use resotrack_core::tracker32::Tracker32;
use resotrack_core::Error;

/// The float32 sin/cos kernels (the core's).
pub use resotrack_core::trig::{sincos32, sincos_turn};

use crate::abi::{status_bits, tracker_abi, AbiTracker, Step};

/// The float32 tracker as the C ABI holds it: the core's tracker, the last
/// read-out's reading and the initial model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Abi32 {
    tracker: Tracker32,
    /// The last read-out's reading as an offset from omega_start, rad/s (NaN: held or none).
    last_reading: f32,
    /// The initial model (θ̂ of the phase lock, which identifies nothing).
    theta0: [f64; N_THETA],
}

/// The former name of [`Abi32`] (kept for one release).
pub type Lock32 = Abi32;
/// What one float32 sample returned (x_ref in V, the RESOTRACK_STEP_* bits).
pub type Step32 = Step<f32>;

impl Abi32 {
    /// The float32 tracker for `settings` (a pole lock or a phase lock at the nominal
    /// target); see [`AbiTracker::from_settings`]. Refuses what the float64 tracker
    /// refuses, and the hybrid (RESOTRACK_ERR_OUT_OF_RANGE naming `lock`).
    pub fn from_settings(
        settings: &TrackerSettings,
        ts: f64,
        omega_start: f64,
        theta0: [f64; N_THETA],
        amplitude: f64,
        ramp_s: f64,
    ) -> Result<Self, Error> {
        Tracker32::from_settings(settings, ts, omega_start, theta0, amplitude, ramp_s).map(|tracker| {
            Self {
                tracker,
                last_reading: f32::NAN,
                theta0,
            }
        })
    }
    /// The core's tracker.
    pub fn tracker(&self) -> &Tracker32 {
        &self.tracker
    }
    /// One sample: u(t−1) and x(t), V. Non-finite input is refused (the error
    /// names the field), nothing changed.
    #[inline(always)]
    pub fn step(&mut self, u_prev: f32, x: f32) -> Result<Step32, Error> {
        let o = self.tracker.step(u_prev, x)?;
        let bits = status_bits(&o.status, &mut self.last_reading, f32::NAN);
        Ok(Step { x_ref: o.x_ref, bits })
    }
    /// The reference frequency, rad/s (omega_start + the float32 offset, in float64).
    pub fn omega_ref(&self) -> f64 {
        self.tracker.omega_ref()
    }
    /// The reference frequency's offset from omega_start, rad/s.
    pub fn omega_ref_offset(&self) -> f32 {
        self.tracker.omega_ref_offset()
    }
    /// The last reading used, rad/s.
    pub fn omega_hat(&self) -> f64 {
        self.tracker.omega_hat()
    }
    /// The last read-out's reading, rad/s (NaN: held or none).
    pub fn last_reading(&self) -> f64 {
        self.tracker.config().omega_start + self.last_reading as f64
    }
    /// See [`Tracker32::gain`].
    pub fn gain(&self) -> f32 {
        self.tracker.gain()
    }
    /// See [`Tracker32::damping`].
    pub fn damping(&self) -> f32 {
        self.tracker.damping()
    }
    /// Samples run.
    pub fn samples(&self) -> u64 {
        self.tracker.samples()
    }
    /// Back to the state right after its construction.
    pub fn reset(&mut self) {
        self.tracker.reset();
        self.last_reading = f32::NAN;
    }
}

impl AbiTracker for Abi32 {
    type Real = f32;
    fn from_settings(
        settings: &TrackerSettings,
        ts: f64,
        omega_start: f64,
        theta0: [f64; N_THETA],
        amplitude: f64,
        ramp_s: f64,
    ) -> Result<Self, Error> {
        Abi32::from_settings(settings, ts, omega_start, theta0, amplitude, ramp_s)
    }
    #[inline(always)]
    fn step(&mut self, u_prev: f32, x: f32) -> Result<Step32, Error> {
        Abi32::step(self, u_prev, x)
    }
    fn theta(&self) -> [f64; N_THETA] {
        // The pole lock's estimate (θ₀ plus its compensated deviation); θ₀ for the phase lock.
        Track::theta(&self.tracker).unwrap_or(self.theta0)
    }
    fn omega_ref(&self) -> f64 {
        Abi32::omega_ref(self)
    }
    fn omega_hat(&self) -> f64 {
        Abi32::omega_hat(self)
    }
    fn last_reading(&self) -> f64 {
        Abi32::last_reading(self)
    }
    fn damping(&self) -> f32 {
        Abi32::damping(self)
    }
    fn gain(&self) -> f32 {
        Abi32::gain(self)
    }
    fn samples(&self) -> u64 {
        Abi32::samples(self)
    }
    fn reset(&mut self) -> Result<(), Error> {
        Abi32::reset(self);
        Ok(())
    }
}

// ---------------------------------------------------------------------------
// C ABI
// ---------------------------------------------------------------------------

/// Bytes of a `resotrack_tracker32` (1152 until 2026-12-16: the float32 UD update's
/// spare factors, the recursions' low parts and the spread read-out took it to 1176).
pub const RESOTRACK_TRACKER32_SIZE: usize = 1280;
/// `RESOTRACK_TRACKER32_SIZE` in 8-byte words.
pub const RESOTRACK_TRACKER32_WORDS: usize = 160;
const MAGIC32: u64 = 0x7265_736f_7472_6b32; // "resotrk2"

/// A float32 tracker's state (a pole lock such as `robust` or the phase lock `pll`,
/// or settings with `RESOTRACK_LOCK_POLE` / `RESOTRACK_LOCK_PHASE`), allocated by
/// the caller; opaque, aligned as `uint64_t`.
#[repr(C)]
pub struct resotrack_tracker32 {
    /// The bytes (opaque).
    pub opaque: [u64; RESOTRACK_TRACKER32_WORDS],
}

const _: () = assert!(core::mem::size_of::<resotrack_tracker32>() == RESOTRACK_TRACKER32_SIZE);

tracker_abi! {
    format: "float32", c_float: "float", tracker: Abi32, real: f32,
    state: resotrack_tracker32, magic: MAGIC32,
    size: resotrack_tracker32_size, align: resotrack_tracker32_align,
    used_size: resotrack_tracker32_used_size,
    init_preset: resotrack_tracker32_init_preset, init_device: resotrack_tracker32_init_device,
    init: resotrack_tracker32_init, step: resotrack_tracker32_step,
    error_field: resotrack_tracker32_error_field, theta: resotrack_tracker32_theta,
    omega_ref: resotrack_tracker32_omega_ref, omega_hat: resotrack_tracker32_omega_hat,
    last_reading: resotrack_tracker32_last_reading, damping: resotrack_tracker32_damping,
    gain: resotrack_tracker32_gain, samples: resotrack_tracker32_samples,
    reset: resotrack_tracker32_reset,
}

/// The reference frequency's offset from omega_start, rad/s, float32 (NaN: bad state).
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_omega_ref_offset(
    state: *const resotrack_tracker32,
) -> f32 {
    unsafe { crate::abi::get::<resotrack_tracker32, Abi32>(state, MAGIC32) }
        .map_or(f32::NAN, |l| l.omega_ref_offset())
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::ffi::c_int;
    use crate::{
        RESOTRACK_STEP_ACQUIRING, RESOTRACK_STEP_HELD, RESOTRACK_STEP_NOT_LEARNED,
        RESOTRACK_STEP_READOUT,
    };
    use resotrack_core::presets;

    #[test]
    fn the_bits_follow_the_status() {
        let th = [
            -8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714,
        ];
        let mut l = Abi32::from_settings(
            &presets::PLL,
            resotrack_core::TS,
            resotrack_core::OMEGA_R_NOMINAL,
            th,
            0.5,
            4.0,
        )
        .unwrap();
        let before = format!("{l:?}"); // (NaN fields: compare the printed state)
        assert!(l.step(f32::NAN, 0.0).is_err());
        assert!(l.step(0.0, f32::INFINITY).is_err());
        assert_eq!(format!("{l:?}"), before);
        for t in 1..=625 {
            let b: c_int = l.step(0.0, 5.0).unwrap().bits; // every sample held by the guard
            assert!(b & RESOTRACK_STEP_NOT_LEARNED != 0 && b & RESOTRACK_STEP_ACQUIRING != 0);
            assert_eq!(b & RESOTRACK_STEP_READOUT != 0, t == 625);
            if t == 625 {
                assert!(b & RESOTRACK_STEP_HELD != 0 && l.last_reading().is_nan());
            }
        }
        l.reset();
        assert_eq!(format!("{l:?}"), before);
    }
}
