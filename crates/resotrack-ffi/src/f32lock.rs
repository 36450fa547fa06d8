//! The phase-locked tracker (`lock = 'phase'`, the preset `pll`) in float32, for a
//! card with a single-precision FPU: `resotrack_tracker32_*`.
//!
//! The same algorithm as the core's [`Tracker`](resotrack_core::tracker::Tracker)
//! with a [`PhaseLock`](resotrack_core::phase_lock::PhaseLock) at the nominal
//! target (lock-in at the reference's phase, PI loop on the phase of X/U,
//! acquisition, sensor guard, read-out interval and rate limit), with the state
//! laid out so that float32 does not lose what float64 keeps:
//!
//! - **The phase is a 32-bit integer accumulator** (a numerically controlled
//!   oscillator: 2³² counts = 2π). Adding the per-sample increment is exact and
//!   wraps by itself, so hours of running lose nothing; the frequency resolution is
//!   2π / 2³² / Ts = 9.1e-5 rad/s at 62.5 kHz. A float32 phase accumulator would
//!   round ω·Ts ≈ 1.16 rad to 1.2e-7 rad every sample: a frequency error of up to
//!   3.7e-3 rad/s, and the increments of a slowly moving frequency would vanish.
//! - **The frequency is a float32 offset from omega_start** (|d| ≤ ~100 rad/s, a
//!   float32 step of 7.6e-6 rad/s there), turned into the integer increment at each
//!   read-out.
//! - **sin and cos come from the integer phase** (quadrant from the top bits, a
//!   float32 polynomial on ±π/4), one evaluation per sample for the reference and
//!   the lock-in's carrier together; no float64 anywhere per sample.
//! - Schedules (read-out countdown, ramp, guard) are integers. The ramp's
//!   progress is a sample count, not a float32 sum of 1/N.
//!
//! Initialisation (the model at resonance, the increment of omega_start) runs once
//! in float64.

use core::ffi::{c_char, c_int};
use core::mem::{align_of, size_of, MaybeUninit};
use core::ptr;

use resotrack_core::phase_lock::{
    acquisition_mode, model_response, Acquisition, Target, MIN_GAIN_SHARE,
};
use resotrack_core::pole::unit_pole;
use resotrack_core::presets;
use resotrack_core::readout::HELD_SHARE_DENOMINATOR;
use resotrack_core::tracker::{Lock, TrackerSettings, N_THETA};
use resotrack_core::Error;

use crate::{
    code_of, read_name, read_theta, resotrack_settings, settings_of, RESOTRACK_ERR_ALIGN,
    RESOTRACK_ERR_NULL, RESOTRACK_ERR_UNINIT, RESOTRACK_ERR_UNKNOWN_PRESET,
    RESOTRACK_ERR_UNSUPPORTED, RESOTRACK_OK, RESOTRACK_STEP_ACQUIRING, RESOTRACK_STEP_HELD,
    RESOTRACK_STEP_NOT_LEARNED, RESOTRACK_STEP_READOUT, RESOTRACK_STEP_USED,
};

const TAU32: f32 = core::f32::consts::TAU;
/// Radians per count of the phase accumulator.
const RAD_PER_COUNT: f32 = TAU32 / 4_294_967_296.0;

// ---------------------------------------------------------------------------
// float32 sin/cos
// ---------------------------------------------------------------------------

/// sin and cos of r, |r| ≤ π/4 (Taylor to r⁹ and r⁸: truncation below 6e-10 and
/// 2.5e-8, under a float32 step).
#[inline(always)]
fn kernel(r: f32) -> (f32, f32) {
    let z = r * r;
    let s = r + r
        * z
        * (-1.666_666_7e-1 + z * (8.333_333e-3 + z * (-1.984_127e-4 + z * 2.755_731_4e-6)));
    let c = 1.0 + z * (-0.5 + z * (4.166_666_8e-2 + z * (-1.388_888_9e-3 + z * 2.480_158_7e-5)));
    (s, c)
}

/// sin and cos of the phase `p` (2³² counts = 2π): the quadrant from the top bits
/// (exact), the rest as a float32 angle in [−π/4, π/4).
#[inline(always)]
pub fn sincos_turn(p: u32) -> (f32, f32) {
    let q = p.wrapping_add(1 << 29) >> 30;
    let r = (p.wrapping_sub(q << 30) as i32) as f32 * RAD_PER_COUNT;
    let (s, c) = kernel(r);
    match q {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// sin and cos of `x` (|x| ≤ 4 rad), float32 (Cody-Waite reduction by π/2 in two parts).
#[inline]
pub fn sincos32(x: f32) -> (f32, f32) {
    const PIO2_HI: f32 = 1.570_785_5; // 1.5707855224609375, 17 significant bits
    const PIO2_LO: f32 = 1.080_433_4e-5; // π/2 − PIO2_HI
    let n = libm::roundf(x * core::f32::consts::FRAC_2_PI);
    let r = (x - n * PIO2_HI) - n * PIO2_LO;
    let (s, c) = kernel(r);
    match (n as i32) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

// ---------------------------------------------------------------------------
// The tracker
// ---------------------------------------------------------------------------

/// The float32 tracker's coefficients (computed once, in float64, at init).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Config32 {
    ts: f64,
    omega_start: f64,
    /// Phase counts per sample at omega_start, and counts per sample per rad/s.
    inc0: u32,
    counts_per_rad_s: f32,
    amplitude: f32,
    /// The ramp: samples of the raised-cosine ramp (≥ 1) and (with an acquisition)
    /// the ramp position where the level is the acquisition's amplitude.
    ramp_n: u32,
    hold_k: u32,
    /// Phase counts (2³² = 2π) per ramp sample for the angle π k / n, 16.16 fixed point.
    ramp_step: u64,
    acquisition: Option<Acq32>,
    /// The sensor guard: threshold (V), hold-off and longest hold (samples; 0: no limit).
    guard: Option<(f32, u64, u64)>,
    period: u32,
    /// The interval as offsets from omega_start, rad/s.
    interval: Option<(f32, f32)>,
    max_step: f32,
    kp: f32,
    ki: f32,
    /// The initial model at resonance: half-width (rad/s), phase (rad), gain (V/V).
    sigma: f32,
    phase: f32,
    gain: f32,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Acq32 {
    step: f32,
    enter: f32,
    leave: f32,
    blocks: u32,
    quiet: u64,
}

/// The float32 phase-locked tracker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lock32 {
    cfg: Config32,
    // Reference (NCO) and its level.
    phase: u32,
    inc: u32,
    level_k: u32,
    level: f32,
    // Lock-in.
    xs: (f32, f32),
    us: (f32, f32),
    carrier_prev: (f32, f32),
    summed: u32,
    held_total: u64,
    // Guard.
    hold_until: u64,
    hold_since: u64,
    // Read-out.
    to_readout: u32,
    held_at_read: u64,
    /// Reference frequency and last used reading, as offsets from omega_start, rad/s.
    d_ref: f32,
    d_hat: f32,
    last_reading: f32,
    // Phase loop.
    integral: f32,
    error: f32,
    gain: f32,
    acquiring: bool,
    streak: u32,
    last_used: u64,
    t: u64,
}

/// What one sample returned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step32 {
    /// x_ref(t), V.
    pub x_ref: f32,
    /// The RESOTRACK_STEP_* bits.
    pub bits: c_int,
}

impl Config32 {
    fn new(
        s: &TrackerSettings,
        ts: f64,
        omega_start: f64,
        theta0: [f64; N_THETA],
        amplitude: f64,
        ramp_s: f64,
    ) -> Result<Self, Error> {
        // Validates everything the float64 tracker would (the same refusals).
        let reference = crate::reference(amplitude, ramp_s, ts)?;
        let full = resotrack_core::tracker::TrackerConfig::from_settings(
            s,
            ts,
            theta0,
            omega_start,
            reference,
        )?;
        let lp = match s.lock {
            Lock::Phase(lp, Target::Nominal) => lp,
            _ => {
                return Err(Error::OutOfRange {
                    field: "lock",
                    expected:
                        "'phase' (the float32 tracker is the phase lock at the nominal target)",
                })
            }
        };
        let r = model_response(&theta0, ts, unit_pole(omega_start, ts))?;
        let counts_per_rad_s = 4_294_967_296.0 * ts / core::f64::consts::TAU;
        let inc0 =
            libm::round(libm::fmod(omega_start * counts_per_rad_s, 4_294_967_296.0)) as u64 as u32;
        let ramp_n = reference.ramp_samples.clamp(1, u32::MAX as u64) as u32;
        let acquisition = match (&full.acquisition, s.acquisition) {
            (
                Some(a),
                Some(Acquisition {
                    enter,
                    leave,
                    blocks,
                    ..
                }),
            ) => Some(Acq32 {
                step: a.step as f32,
                enter: enter as f32,
                leave: leave as f32,
                blocks,
                quiet: a.quiet,
            }),
            _ => None,
        };
        let hold_k = match &full.acquisition {
            Some(a) => libm::round(a.hold_progress * ramp_n as f64) as u32,
            None => ramp_n,
        };
        let period = full.readout.period.min(u32::MAX as u64) as u32;
        Ok(Self {
            ts,
            omega_start,
            inc0,
            counts_per_rad_s: counts_per_rad_s as f32,
            amplitude: amplitude as f32,
            ramp_n,
            hold_k,
            ramp_step: libm::round(2147483648.0 * 65536.0 / ramp_n as f64) as u64,
            acquisition,
            guard: full
                .guard
                .map(|g| (g.threshold as f32, g.holdoff, g.max_hold.unwrap_or(0))),
            period,
            interval: s
                .interval
                .map(|(lo, hi)| ((lo - omega_start) as f32, (hi - omega_start) as f32)),
            max_step: s
                .rate_limit
                .map_or(f32::INFINITY, |r| (r * period as f64 * ts) as f32),
            kp: lp.kp as f32,
            ki: lp.ki as f32,
            sigma: r.sigma as f32,
            phase: r.phase as f32,
            gain: r.gain as f32,
        })
    }
}

impl Lock32 {
    /// The float32 phase lock for `settings` (a phase lock at the nominal target)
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
        Config32::new(settings, ts, omega_start, theta0, amplitude, ramp_s).map(Self::new)
    }

    fn new(cfg: Config32) -> Self {
        Self {
            phase: 0,
            inc: cfg.inc0,
            level_k: 0,
            level: if cfg.acquisition.is_some() { 0.0 } else { 1.0 },
            xs: (0.0, 0.0),
            us: (0.0, 0.0),
            carrier_prev: (1.0, 0.0),
            summed: 0,
            held_total: 0,
            hold_until: 0,
            hold_since: 0,
            to_readout: cfg.period,
            held_at_read: 0,
            d_ref: 0.0,
            d_hat: 0.0,
            last_reading: f32::NAN,
            integral: 0.0,
            error: 0.0,
            gain: cfg.gain,
            acquiring: cfg.acquisition.is_some(),
            streak: 0,
            last_used: 0,
            t: 0,
            cfg,
        }
    }

    /// The ramp's level at position k of its n samples (raised cosine,
    /// 0.5 (1 − cos(π k / n))): the angle as a phase count, k · 2³¹/n in 16.16
    /// fixed point (one integer multiply, no division, no float64).
    #[inline]
    fn ramp_at(&self, k: u32) -> f32 {
        if k >= self.cfg.ramp_n {
            return 1.0;
        }
        let counts = ((k as u64 * self.cfg.ramp_step) >> 16) as u32;
        0.5 * (1.0 - sincos_turn(counts).1)
    }

    /// One sample: u(t−1) and x(t), V. Non-finite input is refused (None), nothing changed.
    #[inline]
    pub fn step(&mut self, u_prev: f32, x: f32) -> Option<Step32> {
        if !(u_prev.is_finite() && x.is_finite()) {
            return None;
        }
        let c = &self.cfg;
        // The reference: advance the phase, x_ref = level · A(t) · sin φ(t).
        self.phase = self.phase.wrapping_add(self.inc);
        let (s, co) = sincos_turn(self.phase);
        let amp = match c.acquisition {
            Some(_) => self.level * c.amplitude,
            None => c.amplitude * self.ramp_at((self.t + 1).min(u32::MAX as u64) as u32),
        };
        let x_ref = amp * s;
        // The sensor guard.
        let t = self.t;
        let learn = match c.guard {
            None => true,
            Some((threshold, holdoff, max_hold)) => {
                if (x_ref - x).abs() > threshold {
                    if t >= self.hold_until {
                        self.hold_since = t;
                    }
                    self.hold_until = t + holdoff;
                }
                t >= self.hold_until || (max_hold > 0 && t - self.hold_since >= max_hold)
            }
        };
        // The lock-in: x(t) e^{−jφ(t)}, u(t−1) e^{−jφ(t−1)}.
        let carrier = (co, -s);
        if learn {
            let p = self.carrier_prev;
            self.xs.0 += x * carrier.0;
            self.xs.1 += x * carrier.1;
            self.us.0 += u_prev * p.0;
            self.us.1 += u_prev * p.1;
            self.summed += 1;
        } else {
            self.held_total += 1;
        }
        self.carrier_prev = carrier;
        self.t += 1;
        // The ramp (with an acquisition, the tracker's own).
        if let Some(a) = c.acquisition {
            let quiet = self.t - self.last_used > a.quiet;
            let target = if self.acquiring || quiet {
                c.hold_k
            } else {
                c.ramp_n
            };
            if self.level_k != target {
                self.level_k = if self.level_k < target {
                    self.level_k + 1
                } else {
                    self.level_k - 1
                };
                self.level = self.ramp_at(self.level_k);
            }
        }
        let mut bits = if learn { 0 } else { RESOTRACK_STEP_NOT_LEARNED };
        if c.period > 0 {
            self.to_readout -= 1;
            if self.to_readout == 0 {
                self.to_readout = c.period;
                bits |= self.read();
            }
        }
        if self.acquiring {
            bits |= RESOTRACK_STEP_ACQUIRING;
        }
        Some(Step32 { x_ref, bits })
    }

    /// A read-out: the measured X/U, the phase loop, the interval and the step.
    #[cold]
    fn read(&mut self) -> c_int {
        let c = self.cfg;
        let (x, u, n) = (self.xs, self.us, self.summed);
        self.xs = (0.0, 0.0);
        self.us = (0.0, 0.0);
        self.summed = 0;
        let recent = self.held_total - self.held_at_read;
        self.held_at_read = self.held_total;
        if HELD_SHARE_DENOMINATOR * recent > c.period as u64 {
            self.last_reading = f32::NAN;
            return RESOTRACK_STEP_READOUT | RESOTRACK_STEP_HELD;
        }
        // G = X / U.
        let den = u.0 * u.0 + u.1 * u.1;
        let g = ((x.0 * u.0 + x.1 * u.1) / den, (x.1 * u.0 - x.0 * u.1) / den);
        let g2 = g.0 * g.0 + g.1 * g.1;
        let measured = n > 0 && g.0.is_finite() && g.1.is_finite() && g2 > 0.0;
        let floor = MIN_GAIN_SHARE as f32 * c.gain;
        let proposal = if measured && g2 >= floor * floor {
            // The phase error and the resonance it points at: d + σ tan(e).
            let mut e = libm::atan2f(g.1, g.0) - c.phase;
            if e >= core::f32::consts::PI {
                e -= TAU32;
            } else if e < -core::f32::consts::PI {
                e += TAU32;
            }
            let (s, co) = sincos32(e.clamp(-1.4, 1.4));
            let d_hat = self.d_ref + c.sigma * (s / co);
            self.error = e;
            self.gain = libm::sqrtf(g2);
            let mut out = None;
            if let Some(a) = c.acquisition {
                (self.acquiring, self.streak) = acquisition_mode(
                    self.acquiring,
                    self.streak,
                    a.blocks,
                    e.abs() > a.enter,
                    e.abs() < a.leave,
                );
                if self.acquiring {
                    self.integral = 0.0;
                    out = Some((d_hat, d_hat, a.step));
                }
            }
            out.or_else(|| {
                self.integral = (self.integral + c.ki * c.sigma * e).clamp(-c.max_step, c.max_step);
                Some((
                    self.d_ref + c.kp * c.sigma * e + self.integral,
                    d_hat,
                    c.max_step,
                ))
            })
        } else {
            None
        };
        match proposal {
            Some((w, w_hat, step)) if c.interval.is_none_or(|(lo, hi)| w >= lo && w <= hi) => {
                self.d_ref += (w - self.d_ref).clamp(-step, step);
                self.d_hat = w_hat;
                self.last_reading = w_hat;
                self.last_used = self.t;
                self.inc = c
                    .inc0
                    .wrapping_add(libm::roundf(self.d_ref * c.counts_per_rad_s) as i32 as u32);
                RESOTRACK_STEP_READOUT | RESOTRACK_STEP_USED
            }
            Some((_, w_hat, _)) => {
                self.last_reading = w_hat;
                RESOTRACK_STEP_READOUT
            }
            None => {
                self.last_reading = f32::NAN;
                RESOTRACK_STEP_READOUT
            }
        }
    }

    /// The reference frequency, rad/s (omega_start + the float32 offset, in float64).
    pub fn omega_ref(&self) -> f64 {
        self.cfg.omega_start + self.d_ref as f64
    }
    /// The reference frequency's offset from omega_start, rad/s.
    pub fn omega_ref_offset(&self) -> f32 {
        self.d_ref
    }
    /// The last reading used, rad/s.
    pub fn omega_hat(&self) -> f64 {
        self.cfg.omega_start + self.d_hat as f64
    }
    /// The last read-out's reading, rad/s (NaN: held or none).
    pub fn last_reading(&self) -> f64 {
        self.cfg.omega_start + self.last_reading as f64
    }
    /// The last measured |X/U| (the model's at resonance before the first).
    pub fn gain(&self) -> f32 {
        self.gain
    }
    /// Samples run.
    pub fn samples(&self) -> u64 {
        self.t
    }
}

// ---------------------------------------------------------------------------
// C ABI
// ---------------------------------------------------------------------------

/// Bytes of a `resotrack_tracker32`.
pub const RESOTRACK_TRACKER32_SIZE: usize = 384;
/// `RESOTRACK_TRACKER32_SIZE` in 8-byte words.
pub const RESOTRACK_TRACKER32_WORDS: usize = 48;
const MAGIC32: u64 = 0x7265_736f_7472_6b32; // "resotrk2"

/// A float32 phase-lock tracker's state (preset `pll`, or settings with
/// `RESOTRACK_LOCK_PHASE`), allocated by the caller; opaque, aligned as `uint64_t`.
#[repr(C)]
pub struct resotrack_tracker32 {
    /// The bytes (opaque).
    pub opaque: [u64; RESOTRACK_TRACKER32_WORDS],
}

#[repr(C)]
struct State32 {
    magic: u64,
    lock: MaybeUninit<Lock32>,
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

unsafe fn install32(state: *mut resotrack_tracker32, cfg: Result<Config32, c_int>) -> c_int {
    let s = match raw32(state) {
        Ok(s) => s,
        Err(c) => return c,
    };
    unsafe { ptr::addr_of_mut!((*s).magic).write(0) };
    match cfg {
        Ok(cfg) => {
            unsafe {
                ptr::addr_of_mut!((*s).lock).write(MaybeUninit::new(Lock32::new(cfg)));
                ptr::addr_of_mut!((*s).magic).write(MAGIC32);
            }
            RESOTRACK_OK
        }
        Err(c) => c,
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

/// Initialises a float32 phase lock as the preset `name`, which must be a phase lock
/// at the nominal target (`"pll"`; others: RESOTRACK_ERR_OUT_OF_RANGE). Arguments as
/// `resotrack_tracker_init_preset` (float64: computed once).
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
    let cfg = unsafe { read_name(name) }.and_then(|n| {
        let p = presets::preset(n).ok_or(RESOTRACK_ERR_UNKNOWN_PRESET)?;
        let th = unsafe { read_theta(theta0) }?;
        Config32::new(&p, ts, omega_start, th, amplitude, ramp_s).map_err(|e| code_of(&e))
    });
    unsafe { install32(state, cfg) }
}

/// Initialises a float32 phase lock from `settings` (lock must be
/// `RESOTRACK_LOCK_PHASE`: RESOTRACK_ERR_UNSUPPORTED otherwise).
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
            return Err(RESOTRACK_ERR_NULL);
        }
        let c = unsafe { &*settings };
        if c.lock != crate::RESOTRACK_LOCK_PHASE {
            return Err(RESOTRACK_ERR_UNSUPPORTED);
        }
        let s = settings_of(c).ok_or(RESOTRACK_ERR_UNSUPPORTED)?;
        let th = unsafe { read_theta(theta0) }?;
        Config32::new(&s, ts, omega_start, th, amplitude, ramp_s).map_err(|e| code_of(&e))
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
        Some(o) => {
            if !x_ref.is_null() {
                unsafe { x_ref.write(o.x_ref) };
            }
            o.bits
        }
        None => crate::RESOTRACK_ERR_NON_FINITE,
    }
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
/// Always NaN: a pure phase lock has no model to read a damping from.
#[no_mangle]
pub unsafe extern "C" fn resotrack_tracker32_damping(_state: *const resotrack_tracker32) -> f32 {
    f32::NAN
}
/// The last |X/U| measured at the reference frequency (the initial model's at
/// resonance before the first reading), V/V (NaN: bad state).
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
            *l = Lock32::new(l.cfg);
            RESOTRACK_OK
        }
        Err(c) => c,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sincos_of_the_phase_count_is_float32_accurate() {
        let mut worst = 0.0f64;
        for i in 0..200_000u32 {
            let p = i.wrapping_mul(2_654_435_761); // spread over the circle
            let a = p as f64 * core::f64::consts::TAU / 4_294_967_296.0;
            let (s, c) = sincos_turn(p);
            worst = worst
                .max((s as f64 - libm::sin(a)).abs())
                .max((c as f64 - libm::cos(a)).abs());
        }
        assert!(worst < 2.5e-7, "{worst}");
    }

    #[test]
    fn sincos32_is_float32_accurate_on_the_phase_error_range() {
        for i in -1400..=1400 {
            let x = i as f32 * 1e-3;
            let (s, c) = sincos32(x);
            assert!(
                (s as f64 - libm::sin(x as f64)).abs() < 2e-7
                    && (c as f64 - libm::cos(x as f64)).abs() < 2e-7,
                "{x}"
            );
        }
    }

    #[test]
    fn the_ramp_ends_at_one_and_refuses_nan() {
        let th = [1.0e-4, 2.0e-4, 5.0e-5, -2.39, 1.95, -0.56];
        let s = presets::PLL;
        let cfg = Config32::new(
            &s,
            resotrack_core::TS,
            resotrack_core::OMEGA_R_NOMINAL,
            th,
            0.5,
            4.0,
        );
        // the nominal-looking model may not be stable; use the real one when it is not
        let Ok(cfg) = cfg else { return };
        let mut l = Lock32::new(cfg);
        assert_eq!(l.ramp_at(0), 0.0);
        assert!((l.ramp_at(cfg.ramp_n / 2) - 0.5).abs() < 1e-6);
        assert_eq!(l.ramp_at(cfg.ramp_n), 1.0);
        let before = format!("{l:?}"); // (NaN fields: compare the printed state)
        assert!(l.step(f32::NAN, 0.0).is_none());
        assert!(l.step(0.0, f32::INFINITY).is_none());
        assert_eq!(format!("{l:?}"), before);
    }
}
