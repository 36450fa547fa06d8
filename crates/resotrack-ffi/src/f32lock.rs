//! The tracker in float32 (the pole lock as `robust`, the phase lock as `pll`), for
//! a card with a single-precision FPU: `resotrack_tracker32_*`, over the core's
//! [`Tracker32`](resotrack_core::tracker32::Tracker32) (its module says how the
//! state is laid out so that float32 loses nothing: the integer phase accumulator,
//! frequencies as float32 offsets from omega_start, sin/cos from the integer phase,
//! integer schedules; initialisation in float64, once).
//!
//! This module turns its status into the `RESOTRACK_STEP_*` bits and keeps the last
//! read-out's reading, as the float64 ABI does.

use core::ffi::{c_char, c_int};
use core::mem::{align_of, size_of, MaybeUninit};
use core::ptr;

use resotrack_core::presets;
use resotrack_core::readout::ReadoutEvent;
use resotrack_core::track::Track;
use resotrack_core::tracker::{TrackerSettings, N_THETA};
use resotrack_core::tracker32::Tracker32;
use resotrack_core::Error;

/// The float32 sin/cos kernels (the core's).
pub use resotrack_core::trig::{sincos32, sincos_turn};

use crate::{
    code_of, field_buf, field_of, read_name, read_theta, resotrack_settings, settings_of,
    FIELD_LEN, RESOTRACK_ERR_ALIGN, RESOTRACK_ERR_NULL, RESOTRACK_ERR_UNINIT,
    RESOTRACK_ERR_UNKNOWN_PRESET, RESOTRACK_ERR_UNSUPPORTED, RESOTRACK_OK,
    RESOTRACK_STEP_ACQUIRING, RESOTRACK_STEP_HELD, RESOTRACK_STEP_NOT_LEARNED,
    RESOTRACK_STEP_READOUT, RESOTRACK_STEP_USED,
};

// ---------------------------------------------------------------------------
// The tracker
// ---------------------------------------------------------------------------

/// The float32 tracker as the C ABI holds it: the core's tracker and
/// the last read-out's reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lock32 {
    tracker: Tracker32,
    /// The last read-out's reading as an offset from omega_start, rad/s (NaN: held or none).
    last_reading: f32,
    /// The initial model (θ̂ of the phase lock, which identifies nothing).
    theta0: [f64; N_THETA],
}

/// What one sample returned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step32 {
    /// x_ref(t), V.
    pub x_ref: f32,
    /// The RESOTRACK_STEP_* bits.
    pub bits: c_int,
}

impl Lock32 {
    /// The float32 tracker for `settings` (a pole lock or a phase lock at the nominal target)
    /// at `ts` (s), the reference from `omega_start` (rad/s) with amplitude
    /// `amplitude` (V) after a raised-cosine ramp of `ramp_s` (s), the initial model
    /// `theta0`. Refuses what the float64 tracker refuses, and other locks.
    pub fn from_settings(
        settings: &TrackerSettings,
        ts: f64,
        omega_start: f64,
        theta0: [f64; N_THETA],
        amplitude: f64,
        ramp_s: f64,
    ) -> Result<Self, Error> {
        Tracker32::from_settings(settings, ts, omega_start, theta0, amplitude, ramp_s)
            .map(|t| Self::new(t, theta0))
    }

    fn new(tracker: Tracker32, theta0: [f64; N_THETA]) -> Self {
        Self {
            tracker,
            last_reading: f32::NAN,
            theta0,
        }
    }

    /// The core's tracker.
    pub fn tracker(&self) -> &Tracker32 {
        &self.tracker
    }

    /// One sample: u(t−1) and x(t), V. Non-finite input is refused (the error
    /// names the field), nothing changed.
    #[inline]
    pub fn step(&mut self, u_prev: f32, x: f32) -> Result<Step32, Error> {
        let o = self.tracker.step(u_prev, x)?;
        let s = o.status;
        let mut bits = if s.learned {
            0
        } else {
            RESOTRACK_STEP_NOT_LEARNED
        };
        if let Some(ev) = s.readout {
            bits |= RESOTRACK_STEP_READOUT;
            self.last_reading = match ev {
                ReadoutEvent::Used(w) => {
                    bits |= RESOTRACK_STEP_USED;
                    w
                }
                ReadoutEvent::Refused(w) => w,
                ReadoutEvent::Held => {
                    bits |= RESOTRACK_STEP_HELD;
                    f32::NAN
                }
            };
        }
        if s.acquiring {
            bits |= RESOTRACK_STEP_ACQUIRING;
        }
        Ok(Step32 {
            x_ref: o.x_ref,
            bits,
        })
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

// ---------------------------------------------------------------------------
// C ABI
// ---------------------------------------------------------------------------

/// Bytes of a `resotrack_tracker32`.
pub const RESOTRACK_TRACKER32_SIZE: usize = 1152;
/// `RESOTRACK_TRACKER32_SIZE` in 8-byte words.
pub const RESOTRACK_TRACKER32_WORDS: usize = 144;
const MAGIC32: u64 = 0x7265_736f_7472_6b32; // "resotrk2"

/// A float32 tracker's state (a pole lock such as `robust` or the phase lock `pll`,
/// or settings with `RESOTRACK_LOCK_POLE` / `RESOTRACK_LOCK_PHASE`), allocated by
/// the caller; opaque, aligned as `uint64_t`.
#[repr(C)]
pub struct resotrack_tracker32 {
    /// The bytes (opaque).
    pub opaque: [u64; RESOTRACK_TRACKER32_WORDS],
}

#[repr(C)]
struct State32 {
    magic: u64,
    /// The field the last refusal named, NUL-terminated ("" if none).
    field: [u8; FIELD_LEN],
    lock: MaybeUninit<Lock32>,
}

fn set_field32(s: *mut State32, field: &str) {
    // SAFETY: `s` is non-null and aligned (checked by the caller).
    unsafe { ptr::addr_of_mut!((*s).field).write(field_buf(field)) };
}

const _: () = assert!(size_of::<State32>() <= size_of::<resotrack_tracker32>());
const _: () = assert!(align_of::<State32>() <= align_of::<resotrack_tracker32>());
const _: () = assert!(size_of::<resotrack_tracker32>() == RESOTRACK_TRACKER32_SIZE);

fn raw32(state: *mut resotrack_tracker32) -> Result<*mut State32, c_int> {
    if state.is_null() {
        return Err(RESOTRACK_ERR_NULL);
    }
    if !(state as usize).is_multiple_of(align_of::<resotrack_tracker32>()) {
        return Err(RESOTRACK_ERR_ALIGN);
    }
    Ok(state.cast())
}

unsafe fn get32<'a>(state: *const resotrack_tracker32) -> Result<&'a Lock32, c_int> {
    let s = raw32(state as *mut resotrack_tracker32)?;
    // SAFETY: non-null, aligned, the caller's memory; the magic is written after the lock.
    unsafe {
        if ptr::addr_of!((*s).magic).read() != MAGIC32 {
            return Err(RESOTRACK_ERR_UNINIT);
        }
        Ok((*s).lock.assume_init_ref())
    }
}

unsafe fn get32_mut<'a>(state: *mut resotrack_tracker32) -> Result<&'a mut Lock32, c_int> {
    unsafe { get32(state) }?;
    // SAFETY: as `get32`; the caller passed a mutable state.
    Ok(unsafe { (*state.cast::<State32>()).lock.assume_init_mut() })
}

/// Installs the tracker, or leaves the state uninitialised with the refusal's
/// field named (as the float64 ABI's `install`).
unsafe fn install32(state: *mut resotrack_tracker32, cfg: Result<Lock32, (c_int, &str)>) -> c_int {
    let s = match raw32(state) {
        Ok(s) => s,
        Err(c) => return c,
    };
    unsafe { ptr::addr_of_mut!((*s).magic).write(0) };
    match cfg {
        Ok(cfg) => {
            set_field32(s, "");
            unsafe {
                ptr::addr_of_mut!((*s).lock).write(MaybeUninit::new(cfg));
                ptr::addr_of_mut!((*s).magic).write(MAGIC32);
            }
            RESOTRACK_OK
        }
        Err((c, field)) => {
            set_field32(s, field);
            c
        }
    }
}

/// Bytes of a `resotrack_tracker32`.
#[no_mangle]
pub extern "C" fn resotrack_tracker32_size() -> usize {
    size_of::<resotrack_tracker32>()
}
/// Alignment of a `resotrack_tracker32`, bytes.
#[no_mangle]
pub extern "C" fn resotrack_tracker32_align() -> usize {
    align_of::<resotrack_tracker32>()
}
/// Bytes of the float32 tracker the state holds (its real memory cost).
#[no_mangle]
pub extern "C" fn resotrack_tracker32_used_size() -> usize {
    size_of::<State32>()
}

/// Initialises a float32 tracker as the preset `name` (a pole lock such as
/// `"robust"`, or the phase lock `"pll"`; the hybrid: RESOTRACK_ERR_OUT_OF_RANGE
/// naming `lock`).
/// Arguments as `resotrack_tracker_init_preset` (float64: computed once).
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_init_preset(
    state: *mut resotrack_tracker32,
    name: *const c_char,
    ts: f64,
    omega_start: f64,
    theta0: *const f64,
    amplitude: f64,
    ramp_s: f64,
) -> c_int {
    if let Err(c) = raw32(state) {
        return c;
    }
    let cfg = (|| {
        let n = unsafe { read_name(name) }.map_err(|c| (c, "name"))?;
        let p = presets::preset(n).ok_or((RESOTRACK_ERR_UNKNOWN_PRESET, "name"))?;
        let th = unsafe { read_theta(theta0) }.map_err(|c| (c, "theta0"))?;
        Lock32::from_settings(&p, ts, omega_start, th, amplitude, ramp_s)
            .map_err(|e| (code_of(&e), field_of(&e)))
    })();
    unsafe { install32(state, cfg) }
}

/// Initialises a float32 tracker as the preset `name` derived for `device`; the
/// arguments as `resotrack_tracker_init_device` (an `omega_start` outside the
/// device's window: RESOTRACK_ERR_OUT_OF_RANGE).
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_init_device(
    state: *mut resotrack_tracker32,
    name: *const c_char,
    device: *const crate::resotrack_device,
    omega_start: f64,
    theta0: *const f64,
) -> c_int {
    if let Err(c) = raw32(state) {
        return c;
    }
    let cfg = unsafe { crate::device_preset(name, device, omega_start) }.and_then(
        |(p, amplitude, ramp_s, ts)| {
            let th = unsafe { read_theta(theta0) }.map_err(|c| (c, "theta0"))?;
            Lock32::from_settings(&p, ts, omega_start, th, amplitude, ramp_s)
                .map_err(|e| (code_of(&e), field_of(&e)))
        },
    );
    unsafe { install32(state, cfg) }
}

/// Initialises a float32 tracker from `settings` (lock `RESOTRACK_LOCK_POLE` or
/// `RESOTRACK_LOCK_PHASE`; the hybrid: RESOTRACK_ERR_OUT_OF_RANGE naming `lock`,
/// as `resotrack_tracker32_init_preset`; an unknown lock kind:
/// RESOTRACK_ERR_UNSUPPORTED).
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_init(
    state: *mut resotrack_tracker32,
    settings: *const resotrack_settings,
    ts: f64,
    omega_start: f64,
    theta0: *const f64,
    amplitude: f64,
    ramp_s: f64,
) -> c_int {
    if let Err(c) = raw32(state) {
        return c;
    }
    let cfg = (|| {
        if settings.is_null() {
            return Err((RESOTRACK_ERR_NULL, "settings"));
        }
        let th = unsafe { read_theta(theta0) }.map_err(|c| (c, "theta0"))?;
        // The hybrid is refused by the core (OUT_OF_RANGE, `lock`), as by init_preset.
        let s = settings_of(unsafe { &*settings }).ok_or((RESOTRACK_ERR_UNSUPPORTED, "lock"))?;
        Lock32::from_settings(&s, ts, omega_start, th, amplitude, ramp_s)
            .map_err(|e| (code_of(&e), field_of(&e)))
    })();
    unsafe { install32(state, cfg) }
}

/// One sample in float32: `u_prev` = u(t−1), `x` = x(t), V; writes x_ref(t) to
/// `*x_ref` (if not NULL). Returns the RESOTRACK_STEP_* bits, or a negative code
/// (NaN/Inf input: RESOTRACK_ERR_NON_FINITE, nothing changed).
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_step(
    state: *mut resotrack_tracker32,
    u_prev: f32,
    x: f32,
    x_ref: *mut f32,
) -> c_int {
    let l = match unsafe { get32_mut(state) } {
        Ok(l) => l,
        Err(c) => return c,
    };
    match l.step(u_prev, x) {
        Ok(o) => {
            if !x_ref.is_null() {
                unsafe { x_ref.write(o.x_ref) };
            }
            o.bits
        }
        Err(e) => {
            set_field32(state.cast(), field_of(&e));
            code_of(&e)
        }
    }
}

/// The NUL-terminated name of the field the last refusal of `init` or `step` on
/// this float32 state named ("" if none; "state" when `state` itself was
/// refused), as `resotrack_tracker_error_field`.
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_error_field(
    state: *const resotrack_tracker32,
) -> *const c_char {
    match raw32(state as *mut resotrack_tracker32) {
        // SAFETY: aligned and non-null; the buffer is NUL-terminated by field_buf.
        Ok(s) => unsafe { ptr::addr_of!((*s).field).cast::<c_char>() },
        Err(_) => c"state".as_ptr(),
    }
}

/// The current model θ̂ = (b1, b2, b3, f1, f2, f3) in float64, written to
/// `theta` (6 doubles): the pole lock's estimate (θ₀ plus its compensated
/// deviation); the phase lock identifies nothing and writes θ₀.
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_theta(
    state: *const resotrack_tracker32,
    theta: *mut f64,
) -> c_int {
    let l = match unsafe { get32(state) } {
        Ok(l) => l,
        Err(c) => return c,
    };
    if theta.is_null() {
        return RESOTRACK_ERR_NULL;
    }
    let th = l.tracker.theta().unwrap_or(l.theta0);
    unsafe { ptr::write_unaligned(theta.cast::<[f64; N_THETA]>(), th) };
    RESOTRACK_OK
}

/// The reference frequency, rad/s (omega_start + its float32 offset; NaN: bad state).
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_omega_ref(state: *const resotrack_tracker32) -> f64 {
    unsafe { get32(state) }.map_or(f64::NAN, |l| l.omega_ref())
}
/// The reference frequency's offset from omega_start, rad/s, float32 (NaN: bad state).
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_omega_ref_offset(
    state: *const resotrack_tracker32,
) -> f32 {
    unsafe { get32(state) }.map_or(f32::NAN, |l| l.omega_ref_offset())
}
/// The last resonance reading used, rad/s (NaN: bad state).
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_omega_hat(state: *const resotrack_tracker32) -> f64 {
    unsafe { get32(state) }.map_or(f64::NAN, |l| l.omega_hat())
}
/// The last read-out's reading, rad/s (NaN: held, nothing measured, or bad state).
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_last_reading(
    state: *const resotrack_tracker32,
) -> f64 {
    unsafe { get32(state) }.map_or(f64::NAN, |l| l.last_reading())
}
/// The damping ratio of the model's pole (pole lock); NaN for the phase lock, which
/// has no model, and for a bad state.
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_damping(state: *const resotrack_tracker32) -> f32 {
    unsafe { get32(state) }.map_or(f32::NAN, |l| l.damping())
}
/// Phase lock: the last |X/U| measured at the reference frequency (the initial
/// model's at resonance before the first reading); pole lock: the model's |B/F| at
/// its resonance; V/V (NaN: bad state).
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_gain(state: *const resotrack_tracker32) -> f32 {
    unsafe { get32(state) }.map_or(f32::NAN, |l| l.gain())
}
/// Samples run since init or the last reset.
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_samples(state: *const resotrack_tracker32) -> u64 {
    unsafe { get32(state) }.map_or(0, |l| l.samples())
}
/// Back to the state right after its `init`.
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_reset(state: *mut resotrack_tracker32) -> c_int {
    match unsafe { get32_mut(state) } {
        Ok(l) => {
            l.reset();
            RESOTRACK_OK
        }
        Err(c) => c,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_state_fits_and_the_bits_follow_the_status() {
        const _: () = assert!(size_of::<State32>() <= RESOTRACK_TRACKER32_SIZE);
        let th = [
            -8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714,
        ];
        let mut l = Lock32::from_settings(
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
            let b = l.step(0.0, 5.0).unwrap().bits; // every sample held by the guard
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
