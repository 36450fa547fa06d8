//! The C functions of a tracker, written once for both number formats: the
//! [`AbiTracker`] trait (what a format's tracker answers, as the C ABI holds it:
//! [`crate::Abi64`] in float64, [`crate::float32::Abi32`] in float32), the state
//! in the caller's bytes ([`State`]: the magic word, the refused field's name and
//! the tracker), the shared bodies (`init_*`, `step`, `reset`, ...), and the macro
//! [`tracker_abi!`] that declares one format's `extern "C"` functions over them.
//!
//! Every format refuses alike: the same codes and the same field for the same
//! input (a lock a format cannot run, e.g. the hybrid in float32, is
//! RESOTRACK_ERR_OUT_OF_RANGE naming `lock` from every `init`).

use core::ffi::{c_char, c_int};
use core::mem::{align_of, MaybeUninit};
use core::ptr;

use resotrack_core::presets;
use resotrack_core::readout::ReadoutEvent;
use resotrack_core::tracker::{Status, TrackerSettings, N_THETA};
use resotrack_core::Error;

use crate::{
    code_of, field_buf, field_of, read_name, read_theta, resotrack_device, resotrack_settings,
    settings_of, FIELD_LEN, RESOTRACK_ERR_ALIGN, RESOTRACK_ERR_NULL, RESOTRACK_ERR_UNINIT,
    RESOTRACK_ERR_UNKNOWN_PRESET, RESOTRACK_ERR_UNSUPPORTED, RESOTRACK_OK,
    RESOTRACK_STEP_ACQUIRING, RESOTRACK_STEP_HELD, RESOTRACK_STEP_NOT_LEARNED,
    RESOTRACK_STEP_READOUT, RESOTRACK_STEP_USED,
};

/// What one sample returned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step<R> {
    /// x_ref(t), V.
    pub x_ref: R,
    /// The RESOTRACK_STEP_* bits.
    pub bits: c_int,
}

/// A tracker of one number format as the C ABI holds it (the core's tracker and
/// the last read-out's reading): what the generated functions call.
pub trait AbiTracker: Sized {
    /// The format's float (`double` or `float` in C).
    type Real: Copy;
    /// The tracker for `settings` at `ts` (s), the reference from `omega_start`
    /// (rad/s) with amplitude `amplitude` (V) after a raised-cosine ramp of
    /// `ramp_s` (s), the initial model `theta0`.
    fn from_settings(
        settings: &TrackerSettings,
        ts: f64,
        omega_start: f64,
        theta0: [f64; N_THETA],
        amplitude: f64,
        ramp_s: f64,
    ) -> Result<Self, Error>;
    /// One sample: u(t−1) and x(t), V. Refused input changes nothing.
    fn step(&mut self, u_prev: Self::Real, x: Self::Real) -> Result<Step<Self::Real>, Error>;
    /// θ̂ now in float64 (θ₀ for a tracker that identifies nothing).
    fn theta(&self) -> [f64; N_THETA];
    /// The reference frequency, rad/s.
    fn omega_ref(&self) -> f64;
    /// The last resonance reading used, rad/s.
    fn omega_hat(&self) -> f64;
    /// The last read-out's reading, rad/s (NaN: held or none).
    fn last_reading(&self) -> f64;
    /// The damping ratio of the model's complex pole (NaN: no model).
    fn damping(&self) -> Self::Real;
    /// |G| = |X/U| at resonance, V/V.
    fn gain(&self) -> Self::Real;
    /// Samples run since init or the last reset.
    fn samples(&self) -> u64;
    /// Back to the state right after its construction.
    fn reset(&mut self) -> Result<(), Error>;
}

/// The RESOTRACK_STEP_* bits of a sample's status; a read-out's reading is
/// written to `last` (`nan`: held). Written once for both formats.
#[inline(always)]
pub(crate) fn status_bits<R: Copy>(s: &Status<R>, last: &mut R, nan: R) -> c_int {
    let mut bits = 0;
    if !s.learned {
        bits |= RESOTRACK_STEP_NOT_LEARNED;
    }
    if s.acquiring {
        bits |= RESOTRACK_STEP_ACQUIRING;
    }
    if let Some(ev) = s.readout {
        bits |= RESOTRACK_STEP_READOUT;
        *last = match ev {
            ReadoutEvent::Used(w) => {
                bits |= RESOTRACK_STEP_USED;
                w
            }
            ReadoutEvent::Refused(w) => w,
            ReadoutEvent::Held => {
                bits |= RESOTRACK_STEP_HELD;
                nan
            }
        };
    }
    bits
}

/// What the opaque bytes of a state hold (either format).
#[repr(C)]
pub(crate) struct State<A> {
    magic: u64,
    /// The field the last refusal named, NUL-terminated ("" if none).
    field: [u8; FIELD_LEN],
    tracker: MaybeUninit<A>,
}

fn set_field<A>(s: *mut State<A>, field: &str) {
    // SAFETY: `s` is non-null and aligned (checked by the caller).
    unsafe { ptr::addr_of_mut!((*s).field).write(field_buf(field)) };
}

/// The aligned, non-null state pointer, or the code refusing it.
pub(crate) fn raw<S, A>(state: *mut S) -> Result<*mut State<A>, c_int> {
    if state.is_null() {
        return Err(RESOTRACK_ERR_NULL);
    }
    if !(state as usize).is_multiple_of(align_of::<S>()) {
        return Err(RESOTRACK_ERR_ALIGN);
    }
    Ok(state.cast())
}

/// An initialised state's tracker, to read.
pub(crate) unsafe fn get<'a, S, A>(state: *const S, magic: u64) -> Result<&'a A, c_int> {
    let s = raw::<S, A>(state as *mut S)?;
    // SAFETY: non-null, aligned, the caller's memory; the magic is written after the tracker.
    unsafe {
        if ptr::addr_of!((*s).magic).read() != magic {
            return Err(RESOTRACK_ERR_UNINIT);
        }
        Ok((*s).tracker.assume_init_ref())
    }
}

/// An initialised state, to change.
unsafe fn get_mut<'a, S, A>(state: *mut S, magic: u64) -> Result<&'a mut State<A>, c_int> {
    unsafe { get::<S, A>(state, magic) }?;
    // SAFETY: as `get`; the caller passed a mutable state.
    Ok(unsafe { &mut *state.cast::<State<A>>() })
}

/// Installs the tracker, or leaves the state uninitialised with the refusal's
/// field named.
unsafe fn install<S, A>(state: *mut S, magic: u64, tracker: Result<A, (c_int, &str)>) -> c_int {
    let s = match raw::<S, A>(state) {
        Ok(s) => s,
        Err(c) => return c,
    };
    // SAFETY: non-null, aligned, caller's memory; the old tracker (if any) is plain data.
    unsafe { ptr::addr_of_mut!((*s).magic).write(0) };
    match tracker {
        Ok(t) => {
            set_field(s, "");
            unsafe {
                ptr::addr_of_mut!((*s).tracker).write(MaybeUninit::new(t));
                ptr::addr_of_mut!((*s).magic).write(magic);
            }
            RESOTRACK_OK
        }
        Err((c, field)) => {
            set_field(s, field);
            c
        }
    }
}

/// The code and the field of a core error.
pub(crate) fn refusal(e: Error) -> (c_int, &'static str) {
    (code_of(&e), field_of(&e))
}

/// `init_preset`: the preset `name`.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn init_preset<S, A: AbiTracker>(
    state: *mut S,
    magic: u64,
    name: *const c_char,
    ts: f64,
    omega_start: f64,
    theta0: *const f64,
    amplitude: f64,
    ramp_s: f64,
) -> c_int {
    if let Err(c) = raw::<S, A>(state) {
        return c;
    }
    let t = (|| {
        let n = unsafe { read_name(name) }.map_err(|c| (c, "name"))?;
        let p = presets::preset(n).ok_or((RESOTRACK_ERR_UNKNOWN_PRESET, "name"))?;
        let th = unsafe { read_theta(theta0) }.map_err(|c| (c, "theta0"))?;
        A::from_settings(&p, ts, omega_start, th, amplitude, ramp_s).map_err(refusal)
    })();
    unsafe { install(state, magic, t) }
}

/// `init_device`: the preset `name` derived for `device`.
pub(crate) unsafe fn init_device<S, A: AbiTracker>(
    state: *mut S,
    magic: u64,
    name: *const c_char,
    device: *const resotrack_device,
    omega_start: f64,
    theta0: *const f64,
) -> c_int {
    if let Err(c) = raw::<S, A>(state) {
        return c;
    }
    let t = unsafe { crate::device_preset(name, device, omega_start) }.and_then(
        |(p, amplitude, ramp_s, ts)| {
            let th = unsafe { read_theta(theta0) }.map_err(|c| (c, "theta0"))?;
            A::from_settings(&p, ts, omega_start, th, amplitude, ramp_s).map_err(refusal)
        },
    );
    unsafe { install(state, magic, t) }
}

/// `init`: explicit settings (an unknown lock kind: RESOTRACK_ERR_UNSUPPORTED).
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn init<S, A: AbiTracker>(
    state: *mut S,
    magic: u64,
    settings: *const resotrack_settings,
    ts: f64,
    omega_start: f64,
    theta0: *const f64,
    amplitude: f64,
    ramp_s: f64,
) -> c_int {
    if let Err(c) = raw::<S, A>(state) {
        return c;
    }
    let t = (|| {
        if settings.is_null() {
            return Err((RESOTRACK_ERR_NULL, "settings"));
        }
        let th = unsafe { read_theta(theta0) }.map_err(|c| (c, "theta0"))?;
        let s = settings_of(unsafe { &*settings }).ok_or((RESOTRACK_ERR_UNSUPPORTED, "lock"))?;
        A::from_settings(&s, ts, omega_start, th, amplitude, ramp_s).map_err(refusal)
    })();
    unsafe { install(state, magic, t) }
}

/// `step`: one sample, x_ref(t) written to `*x_ref` (if not NULL); the bits, or
/// a negative code with the field named and nothing else changed.
#[inline(always)]
pub(crate) unsafe fn step<S, A: AbiTracker>(
    state: *mut S,
    magic: u64,
    u_prev: A::Real,
    x: A::Real,
    x_ref: *mut A::Real,
) -> c_int {
    let s = match unsafe { get_mut::<S, A>(state, magic) } {
        Ok(s) => s,
        Err(c) => return c,
    };
    // SAFETY: the magic says the tracker was written.
    match unsafe { s.tracker.assume_init_mut() }.step(u_prev, x) {
        Ok(o) => {
            if !x_ref.is_null() {
                unsafe { x_ref.write(o.x_ref) };
            }
            o.bits
        }
        Err(e) => {
            s.field = field_buf(field_of(&e));
            code_of(&e)
        }
    }
}

/// `error_field`: the field the last refusal named ("state": the state itself).
pub(crate) unsafe fn error_field<S, A>(state: *const S) -> *const c_char {
    match raw::<S, A>(state as *mut S) {
        // SAFETY: aligned and non-null; the buffer is NUL-terminated by field_buf.
        Ok(s) => unsafe { ptr::addr_of!((*s).field).cast::<c_char>() },
        Err(_) => c"state".as_ptr(),
    }
}

/// `theta`: θ̂ written to `theta` (6 doubles).
pub(crate) unsafe fn theta<S, A: AbiTracker>(state: *const S, magic: u64, theta: *mut f64) -> c_int {
    let t = match unsafe { get::<S, A>(state, magic) } {
        Ok(t) => t,
        Err(c) => return c,
    };
    if theta.is_null() {
        return RESOTRACK_ERR_NULL;
    }
    unsafe { ptr::write_unaligned(theta.cast::<[f64; N_THETA]>(), t.theta()) };
    RESOTRACK_OK
}

/// `reset`: back to the state right after its `init`.
pub(crate) unsafe fn reset<S, A: AbiTracker>(state: *mut S, magic: u64) -> c_int {
    let s = match unsafe { get_mut::<S, A>(state, magic) } {
        Ok(s) => s,
        Err(c) => return c,
    };
    // SAFETY: the magic says the tracker was written.
    let (c, field) = match unsafe { s.tracker.assume_init_mut() }.reset() {
        Ok(()) => (RESOTRACK_OK, ""),
        Err(e) => refusal(e),
    };
    s.field = field_buf(field);
    c
}

/// Declares one number format's C functions (`resotrack_tracker_*` or
/// `resotrack_tracker32_*`) over the shared bodies of this module: the names are
/// spelt out (they are what C callers grep for), the documentation is shared, the
/// format's C float is `$real`. cbindgen reads the expanded crate (tests/header.rs).
macro_rules! tracker_abi {
    (
        format: $fmt:literal, c_float: $cf:literal, tracker: $abi:ty, real: $real:ty,
        state: $st:ident, magic: $magic:expr,
        size: $size:ident, align: $align:ident, used_size: $used:ident,
        init_preset: $init_preset:ident, init_device: $init_device:ident, init: $init:ident,
        step: $step:ident, error_field: $error_field:ident, theta: $theta:ident,
        omega_ref: $omega_ref:ident, omega_hat: $omega_hat:ident,
        last_reading: $last_reading:ident, damping: $damping:ident, gain: $gain:ident,
        samples: $samples:ident, reset: $reset:ident $(,)?
    ) => {
        const _: () = assert!(
            core::mem::size_of::<$crate::abi::State<$abi>>() <= core::mem::size_of::<$st>()
        );
        const _: () = assert!(
            core::mem::align_of::<$crate::abi::State<$abi>>() <= core::mem::align_of::<$st>()
        );

        #[doc = concat!(" Bytes of a `", stringify!($st), "` (= `sizeof(", stringify!($st), ")`), for a")]
        /// caller that allocates the state itself.
        #[no_mangle]
        pub extern "C" fn $size() -> usize {
            core::mem::size_of::<$st>()
        }

        #[doc = concat!(" Alignment of a `", stringify!($st), "`, bytes.")]
        #[no_mangle]
        pub extern "C" fn $align() -> usize {
            core::mem::align_of::<$st>()
        }

        #[doc = concat!(" Bytes of the ", $fmt, " tracker the state holds (≤ `", stringify!($size), "()`):")]
        /// the real memory cost per tracker.
        #[no_mangle]
        pub extern "C" fn $used() -> usize {
            core::mem::size_of::<$crate::abi::State<$abi>>()
        }

        #[doc = concat!(" Initialises `state` as a ", $fmt, " tracker of the preset `name` (`\"robust\"`,")]
        /// `"pll"`, ...: the core's `presets::PRESETS`; a lock the format cannot run:
        /// RESOTRACK_ERR_OUT_OF_RANGE naming `lock`) at sampling time `ts` (s), the
        /// reference starting at `omega_start` (rad/s) from phase 0, the initial model
        /// `theta0` = (b1, b2, b3, f1, f2, f3) (6 doubles), the reference's amplitude A_x
        /// `amplitude` (V) reached after a raised-cosine ramp of `ramp_s` (s); computed
        /// once, in float64.
        ///
        /// The same tracker as Python's `TrackerSettings.preset(name).build(theta0,
        /// ts=ts, omega_start=omega_start, amplitude=amplitude, ramp_s=ramp_s,
        /// precision=...)`. Returns RESOTRACK_OK or a negative code (the state is then
        /// uninitialised and `error_field` names the field).
        #[no_mangle]
        pub unsafe extern "C" fn $init_preset(
            state: *mut $st,
            name: *const core::ffi::c_char,
            ts: f64,
            omega_start: f64,
            theta0: *const f64,
            amplitude: f64,
            ramp_s: f64,
        ) -> core::ffi::c_int {
            unsafe {
                $crate::abi::init_preset::<$st, $abi>(
                    state, $magic, name, ts, omega_start, theta0, amplitude, ramp_s,
                )
            }
        }

        #[doc = concat!(" Initialises `state` as a ", $fmt, " tracker of the preset `name` derived for")]
        /// `device` (the core's `presets::for_device`: band, window, read-out period, rate
        /// limit, guard, random walk, acquisition from the device's numbers; Ts = 1 /
        /// sample_rate; the reference's amplitude the device's drive amplitude after a
        /// raised-cosine ramp in its resonator's time constant), starting at `omega_start`
        /// (rad/s, inside the device's window) from the model `theta0` (6 doubles, at the
        /// device's rate).
        ///
        /// The same tracker as Python's `TrackerSettings.preset(name, device)`. Returns
        /// RESOTRACK_OK or a negative code (an `omega_start` outside the window:
        /// RESOTRACK_ERR_OUT_OF_RANGE, field "omega_start"; the state is then
        /// uninitialised and `error_field` names the field).
        #[no_mangle]
        pub unsafe extern "C" fn $init_device(
            state: *mut $st,
            name: *const core::ffi::c_char,
            device: *const $crate::resotrack_device,
            omega_start: f64,
            theta0: *const f64,
        ) -> core::ffi::c_int {
            unsafe {
                $crate::abi::init_device::<$st, $abi>(state, $magic, name, device, omega_start, theta0)
            }
        }

        #[doc = concat!(" Initialises `state` as a ", $fmt, " tracker from explicit `settings` (see")]
        /// `resotrack_settings` for what they start from; an unknown lock kind:
        /// RESOTRACK_ERR_UNSUPPORTED naming `lock`; a lock the format cannot run:
        /// RESOTRACK_ERR_OUT_OF_RANGE naming `lock`, as from `init_preset`); the other
        #[doc = concat!(" arguments as `", stringify!($init_preset), "`.")]
        #[no_mangle]
        pub unsafe extern "C" fn $init(
            state: *mut $st,
            settings: *const $crate::resotrack_settings,
            ts: f64,
            omega_start: f64,
            theta0: *const f64,
            amplitude: f64,
            ramp_s: f64,
        ) -> core::ffi::c_int {
            unsafe {
                $crate::abi::init::<$st, $abi>(
                    state, $magic, settings, ts, omega_start, theta0, amplitude, ramp_s,
                )
            }
        }

        #[doc = concat!(" One sample in ", $fmt, ": `u_prev` = u(t−1), the actuation applied (after")]
        #[doc = concat!(" saturation), and `x` = x(t), the measurement, both V (`", $cf, "`). Writes the")]
        /// reference x_ref(t) (V) to `*x_ref` (if not NULL) and returns a non-negative set
        /// of `RESOTRACK_STEP_*` bits, or a negative code with nothing changed (NaN/Inf
        /// input: RESOTRACK_ERR_NON_FINITE, an overflowing sample, a bad state;
        /// `error_field` names the field).
        #[no_mangle]
        pub unsafe extern "C" fn $step(
            state: *mut $st,
            u_prev: $real,
            x: $real,
            x_ref: *mut $real,
        ) -> core::ffi::c_int {
            unsafe { $crate::abi::step::<$st, $abi>(state, $magic, u_prev, x, x_ref) }
        }

        /// The NUL-terminated name of the field the last refusal of `init`, `step` or
        /// `reset` on this state named ("" if none; "state" when `state` itself was
        /// refused). The pointer is into the state and valid while it is.
        #[no_mangle]
        pub unsafe extern "C" fn $error_field(state: *const $st) -> *const core::ffi::c_char {
            unsafe { $crate::abi::error_field::<$st, $abi>(state) }
        }

        /// The current model θ̂ = (b1, b2, b3, f1, f2, f3) in float64, written to
        /// `theta` (6 doubles); a tracker that identifies nothing (the phase lock at
        /// the nominal target) writes its θ₀.
        #[no_mangle]
        pub unsafe extern "C" fn $theta(state: *const $st, theta: *mut f64) -> core::ffi::c_int {
            unsafe { $crate::abi::theta::<$st, $abi>(state, $magic, theta) }
        }

        /// The frequency the next reference sample is generated at, rad/s (NaN for a
        /// bad state).
        #[no_mangle]
        pub unsafe extern "C" fn $omega_ref(state: *const $st) -> f64 {
            unsafe { $crate::abi::get::<$st, $abi>(state, $magic) }
                .map_or(f64::NAN, |t| $crate::abi::AbiTracker::omega_ref(t))
        }

        /// The last resonance reading used, rad/s (omega_start before the first; NaN
        /// for a bad state). No computation: the value the read-out stored.
        #[no_mangle]
        pub unsafe extern "C" fn $omega_hat(state: *const $st) -> f64 {
            unsafe { $crate::abi::get::<$st, $abi>(state, $magic) }
                .map_or(f64::NAN, |t| $crate::abi::AbiTracker::omega_hat(t))
        }

        /// The reading of the last read-out, rad/s (used or refused; NaN if it was
        /// held, if the model had no complex pole, before the first read-out, or for a
        /// bad state).
        #[no_mangle]
        pub unsafe extern "C" fn $last_reading(state: *const $st) -> f64 {
            unsafe { $crate::abi::get::<$st, $abi>(state, $magic) }
                .map_or(f64::NAN, |t| $crate::abi::AbiTracker::last_reading(t))
        }

        /// Damping ratio ξ of the current model's complex pole (RPE trackers: pole locks
        #[doc = concat!(" and the hybrid; a Newton solve), `", $cf, "`; NaN for a pure phase lock (no")]
        /// model), without a complex pole, or for a bad state. The paper's drive mode:
        /// 5.9e-6.
        #[no_mangle]
        pub unsafe extern "C" fn $damping(state: *const $st) -> $real {
            unsafe { $crate::abi::get::<$st, $abi>(state, $magic) }
                .map_or(<$real>::NAN, |t| $crate::abi::AbiTracker::damping(t))
        }

        #[doc = concat!(" The gain |G| = |X/U| (V/V, `", $cf, "`) at resonance: for a pole lock the")]
        /// current model's |B/F| at its own resonance (a Newton solve); for a phase lock
        /// the last |X/U| measured by the lock-in at the reference frequency (the initial
        /// model's at resonance before the first reading). NaN for a bad state or without
        /// a complex pole.
        #[no_mangle]
        pub unsafe extern "C" fn $gain(state: *const $st) -> $real {
            unsafe { $crate::abi::get::<$st, $abi>(state, $magic) }
                .map_or(<$real>::NAN, |t| $crate::abi::AbiTracker::gain(t))
        }

        /// Samples run since init or the last reset (0 for a bad state).
        #[no_mangle]
        pub unsafe extern "C" fn $samples(state: *const $st) -> u64 {
            unsafe { $crate::abi::get::<$st, $abi>(state, $magic) }
                .map_or(0, |t| $crate::abi::AbiTracker::samples(t))
        }

        /// Back to the state right after its `init` (same settings): the reference at
        /// phase 0 and omega_start, the model at theta0, every filter and counter at rest.
        #[no_mangle]
        pub unsafe extern "C" fn $reset(state: *mut $st) -> core::ffi::c_int {
            unsafe { $crate::abi::reset::<$st, $abi>(state, $magic) }
        }
    };
}
pub(crate) use tracker_abi;
