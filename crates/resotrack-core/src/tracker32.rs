//! The tracker in float32, for a card with a single-precision FPU (a Cortex-M4F):
//! [`Tracker32`], one call per sample with u(t−1) and x(t) as the float64
//! [`Tracker`](crate::tracker::Tracker), built from the same [`TrackerConfig`].
//!
//! Composed like the float64 tracker, with the state laid out so that float32 does
//! not lose what float64 keeps. Shared by every lock:
//!
//! - **The reference ([`Nco32`]): the phase is a 32-bit integer accumulator** (a
//!   numerically controlled oscillator: 2³² counts = 2π). Adding the per-sample
//!   increment is exact and wraps by itself, so hours of running lose nothing; the
//!   frequency resolution is 2π / 2³² / Ts = 9.1e-5 rad/s at 62.5 kHz. A float32
//!   phase accumulator would round ω·Ts ≈ 1.16 rad to 1.2e-7 rad every sample: a
//!   frequency error of up to 3.7e-3 rad/s, and the increments of a slowly moving
//!   frequency would vanish. sin and cos come from the integer phase
//!   ([`crate::trig::sincos_turn`]), once per sample, for the reference and for a
//!   lock that demodulates at its phase.
//! - **Frequencies are float32 offsets from omega_start** (|d| ≤ ~100 rad/s: a
//!   float32 step of 7.6e-6 rad/s there), turned into the integer increment at each
//!   used read-out ([`Readout32`]: the interval and the rate limit, the decision of
//!   [`crate::readout::decide`] that the float64 read-out makes too).
//! - The sensor guard ([`SensorGuard<f32>`], the float64 tracker's logic), the
//!   reference's level and its ramp ([`Level32`]: the ramp's progress is an integer
//!   sample count, its raised cosine a phase count: no division, no float64).
//!   Schedules are integers.
//!
//! What the reference follows is the lock ([`Lock32State`]): the phase lock at the
//! nominal target ([`PhaseLock32`]: the lock-in at the NCO's phase, the PI loop and
//! the acquisition of [`crate::phase_lock::loop_update`], which the float64 phase
//! lock runs too), or the model's pole ([`PoleLock32`]: the float32 estimator stage
//! of [`crate::rpe32`], eq. (8) in delta form, the re-initialisation schedule). The
//! hybrid is refused with `Error::OutOfRange { field: "lock", .. }`
//! ([`runs_in_float32`]). Each sample branches once on the lock and runs a body
//! with that lock's code only.
//!
//! The pole lock's read-out is spread over samples so that no sample carries it
//! whole ([`READOUT32_LEAD`]): the θ̂ snapshot 11 samples before the read-out is
//! due, one piece of the pole solve per sample after it ([`crate::rpe32::Solve32`]:
//! the Newton iterations, the angle, the damping), the decision at the read-out's
//! sample. The reading is the at-once solve's from that snapshot, to the bit; its
//! latency is 11 samples (176 µs at 62.5 kHz), the read-outs' samples are the
//! float64 tracker's. This is the float32 tracker's behaviour; the float64 tracker
//! (the paper's algorithm) solves at once from θ̂ at the read-out.
//!
//! Initialisation (the model at resonance, the increment of omega_start, θ₀'s pole
//! and margins) runs once in float64; nothing per sample does (the projecting
//! guard's rare path aside, see [`crate::rpe32`]).


use crate::error::Error;
use crate::sensor_guard::{SensorGuard, SensorGuardState};
use crate::phase_lock::{loop_update, LoopCoefficients, LoopState, Target, Thresholds};
use crate::readout::{decide, too_much_held, ReadoutCounts, ReadoutEvent};
use crate::readout::Reinit;
use crate::reference::{Ramp, ReferenceConfig};
use crate::rpe32::{Accumulation, Estimator32, Factor, Solve32, SOLVE32_PIECES};
use crate::tracker::{Lock, LockConfig, Status, TrackerConfig, TrackerSettings, N_THETA};
use crate::trig::sincos_turn;

/// Phase counts in one turn (2³²), as float64.
const TURN: f64 = 4_294_967_296.0;

/// The error of a lock the float32 tracker does not run.
pub const UNSUPPORTED_LOCK: Error = Error::OutOfRange {
    field: "lock",
    expected: "'pole' or 'phase' (the float32 tracker runs the model's pole, as robust, \
               and the phase lock at the nominal target, as pll; the hybrid runs in \
               float64 only)",
};

/// Whether the float32 tracker runs `settings` (the one rule, for the bindings
/// too): the phase lock at the nominal target and the pole lock (every estimator
/// form); not the hybrid.
pub fn runs_in_float32(settings: &TrackerSettings) -> bool {
    !matches!(settings.lock, Lock::Phase(_, Target::Model)) && settings.front_end_delay_s == 0.0
}

/// How the float32 pole lock holds θ̂ and P: the forms that follow float64 on the
/// thermal recording (`examples/replay32`, `benches/results/replay32.txt`).
pub const POLE_ACCUMULATION: (Accumulation, Factor) = (Accumulation::Compensated, Factor::Ud);

/// The pole lock's read-out is spread over the samples before it: the θ̂ snapshot
/// (and Newton's polynomial) is taken `READOUT32_LEAD` samples before the read-out
/// is due, the [`SOLVE32_PIECES`] pieces of the pole solve ([`Solve32`]: Newton
/// iterations, the angle, the damping) run one per sample after it, and at the
/// read-out sample itself only the decision (held share, interval, rate limit, the
/// NCO's increment). The reading applied at sample t is θ̂(t − 11)'s: a latency of
/// 11 samples, 176 µs at 62.5 kHz (11·Ts), the same for every decision. A read-out
/// period of at most `READOUT32_LEAD` samples solves at the read-out, at once.
/// The float64 tracker solves at once from θ̂(t) (the paper's read-out).
pub const READOUT32_LEAD: u32 = SOLVE32_PIECES as u32 + 1;

/// The acquisition's levels as positions of the reference's ramp of `ramp_n` samples.
fn hold_of(cfg: &TrackerConfig, ramp_n: u32) -> Option<Hold32> {
    cfg.acquisition.map(|a| Hold32 {
        hold_k: libm::round(a.hold_progress * ramp_n as f64) as u32,
        probe_k: libm::round(a.probe_progress * ramp_n as f64) as u32,
        quiet: a.quiet,
    })
}

/// The pole lock of eq. (8) in float32: the estimator stage of [`crate::rpe32`]
/// (θ̂ as a compensated deviation from θ₀, P as UD factors) and the paper's
/// re-initialisation schedule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoleLock32 {
    est: Estimator32,
    /// ω₀ of the read-out − omega_start, rad/s.
    origin: f32,
    reinit: Option<Reinit>,
    /// The next read-out's pole solve, begun [`READOUT32_LEAD`] samples before it
    /// (None: not begun); its pole warm-starts the solve after it once used.
    solve: Option<Solve32>,
}

impl PoleLock32 {
    /// The estimator stage.
    pub fn estimator(&self) -> &Estimator32 {
        &self.est
    }

    /// The estimator's sample (see [`Lock32State::sample`]). Out of line: inlined,
    /// its ~1,000 instructions made the phase lock's path 23 instructions longer
    /// per sample (callgrind, register spills of the larger function).
    #[inline(always)]
    fn sample(&mut self, u_prev: f32, x: f32, learn: bool) -> bool {
        let ok = self.est.step(u_prev, x, learn).is_some();
        if !ok {
            self.est.skipped();
        }
        ok
    }

    fn restart(&self) -> Self {
        let mut p = *self;
        p.est.restart();
        p.solve = None;
        p
    }

    /// The read-out's pieces before it is due, `to_go` samples from it: the θ̂
    /// snapshot at [`READOUT32_LEAD`], then one piece of the solve per sample.
    #[inline(always)]
    fn spread(&mut self, to_go: u32) {
        if to_go == READOUT32_LEAD {
            self.solve = Some(self.est.begin());
        } else if let Some(s) = &mut self.solve {
            if !s.is_done() {
                s.advance(self.est.pole());
            }
        }
    }

    /// The pole solve for the read-out due now: the spread one, its pieces left
    /// run now (none unless the period is shorter than [`READOUT32_LEAD`]: then the
    /// snapshot is θ̂ now).
    #[inline]
    fn finish_solve(&mut self) -> Option<crate::rpe32::Reading32> {
        let est = &self.est;
        let s = self.solve.get_or_insert_with(|| est.begin());
        while !s.advance(est.pole()) {}
        match s.stage() {
            crate::rpe32::SolveStage::Done(r) => r,
            _ => None,
        }
    }

    /// The solve under way (None: none begun).
    pub fn solve_in_progress(&self) -> Option<&Solve32> {
        self.solve.as_ref()
    }
}

/// What one float32 sample returned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Output32 {
    /// The reference x_ref(t), V.
    pub x_ref: f32,
    /// What happened (readings as offsets from omega_start, rad/s).
    pub status: Status<f32>,
}

/// The reference's level while the lock holds it down (with an acquisition), as
/// the float64 tracker's ([`crate::tracker::AcquisitionConfig`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hold32 {
    /// The ramp position (samples) where the level is the acquisition's amplitude.
    pub hold_k: u32,
    /// The ramp position where the level is the probe's (no measurement).
    pub probe_k: u32,
    /// Samples without a used reading after which the level goes to the probe's.
    pub quiet: u64,
}

/// The float32 tracker's shared coefficients (computed once, in float64).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config32 {
    /// Sampling time, s.
    pub ts: f64,
    /// Where the reference starts, rad/s: the origin of every float32 frequency.
    pub omega_start: f64,
    /// Phase counts per sample at omega_start, and counts per sample per rad/s.
    pub inc0: u32,
    /// See `inc0`.
    pub counts_per_rad_s: f32,
    /// A_x, V.
    pub amplitude: f32,
    /// The ramp's shape and length (samples, ≥ 1).
    pub ramp: Ramp,
    /// See `ramp`.
    pub ramp_n: u32,
    /// Phase counts (2³² = 2π) per ramp sample for the angle π k / n, 16.16 fixed point.
    pub ramp_step: u64,
    /// With an acquisition, the reference's ramp is the tracker's (None: the
    /// reference's own ramp).
    pub hold: Option<Hold32>,
    /// The sensor guard (None: off).
    pub sensor_guard: Option<SensorGuard<f32>>,
    /// Samples per read-out (0: never).
    pub period: u32,
    /// The interval of used readings as offsets from omega_start, rad/s (None: any).
    pub interval: Option<(f32, f32)>,
    /// The rate limit per read-out, rad/s (∞: none).
    pub max_step: f32,
    /// Samples between re-initialisations of the pole lock's estimator (0: never).
    pub reset_period: u64,
}

/// The reference: a 32-bit phase accumulator and the carrier e^{−jφ(t)} of this
/// sample (for a lock that demodulates at the reference's phase).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nco32 {
    /// φ(t), counts (2³² = 2π).
    pub phase: u32,
    /// Counts per sample.
    pub inc: u32,
    /// e^{−jφ(t)} as (re, im).
    pub carrier: (f32, f32),
}

/// The reference's level (a fraction of A_x) and its ramp position, samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Level32 {
    /// Ramp position, samples.
    pub k: u32,
    /// The level at `k`.
    pub value: f32,
}

/// The read-out's state: schedule, frequencies (offsets from omega_start, rad/s),
/// the last used reading's sample and the counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Readout32 {
    /// Samples to the next read-out.
    pub to_readout: u32,
    /// Held samples at the last read-out.
    pub held_at_read: u64,
    /// The reference frequency asked for, and the last reading used.
    pub d_ref: f32,
    /// See `d_ref`.
    pub d_hat: f32,
    /// The sample of the last used reading.
    pub last_used: u64,
    /// Read-outs so far.
    pub counts: ReadoutCounts,
}

/// The phase lock's coefficients (float32).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseConfig32 {
    /// Gains, target and acquisition thresholds.
    pub loop_: LoopCoefficients<f32>,
    /// The largest step per read-out while acquiring, rad/s.
    pub acquire_step: f32,
}

/// The phase lock at the nominal target: the lock-in (sums of x(t) e^{−jφ(t)} and
/// u(t−1) e^{−jφ(t−1)} over a read-out period, and the last sample's carrier) and
/// the phase loop's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseLock32 {
    cfg: PhaseConfig32,
    xs: (f32, f32),
    us: (f32, f32),
    carrier_prev: (f32, f32),
    summed: u32,
    state: LoopState<f32>,
}

impl PhaseLock32 {
    /// At rest (acquiring if it has an acquisition).
    pub fn new(cfg: PhaseConfig32) -> Self {
        Self {
            xs: (0.0, 0.0),
            us: (0.0, 0.0),
            carrier_prev: (1.0, 0.0),
            summed: 0,
            state: LoopState::new(cfg.loop_.gain, cfg.loop_.acquisition.is_some()),
            cfg,
        }
    }

    /// The coefficients.
    pub fn config(&self) -> &PhaseConfig32 {
        &self.cfg
    }
    /// The loop's state (integral, last phase error and |G|, acquisition).
    pub fn state(&self) -> &LoopState<f32> {
        &self.state
    }

    /// One sample: if `learn`, sums x(t) at the carrier of t and u(t−1) at that
    /// of t−1; the carrier moves on either way.
    #[inline(always)]
    fn add(&mut self, u_prev: f32, x: f32, nco: &Nco32, learn: bool) {
        let (c, p) = (nco.carrier, self.carrier_prev);
        if learn {
            self.xs.0 += x * c.0;
            self.xs.1 += x * c.1;
            self.us.0 += u_prev * p.0;
            self.us.1 += u_prev * p.1;
            self.summed += 1;
        }
        self.carrier_prev = c;
    }

    /// The period's G = X/U as (re, im) (None: nothing summed, U zero or not
    /// finite), and starts the next period.
    fn take(&mut self) -> Option<(f32, f32)> {
        let (x, u, n) = (self.xs, self.us, self.summed);
        self.xs = (0.0, 0.0);
        self.us = (0.0, 0.0);
        self.summed = 0;
        let den = u.0 * u.0 + u.1 * u.1;
        let g = ((x.0 * u.0 + x.1 * u.1) / den, (x.1 * u.0 - x.0 * u.1) / den);
        let g2 = g.0 * g.0 + g.1 * g.1;
        (n > 0 && g.0.is_finite() && g.1.is_finite() && g2 > 0.0).then_some(g)
    }
}

/// What the float32 reference follows, with its state.
#[derive(Clone, Copy, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)] // one per tracker, never moved per sample
pub enum Lock32State {
    /// The phase lock at the nominal target.
    Phase(PhaseLock32),
    /// The model's pole (eq. (8)).
    Pole(PoleLock32),
}

impl Lock32State {
    /// True while the lock holds the reference down (acquiring).
    #[inline(always)]
    pub fn acquiring(&self) -> bool {
        match self {
            Self::Phase(p) => p.state.acquiring,
            Self::Pole(_) => false,
        }
    }

    /// The re-initialisation the schedule asks for now (pole lock).
    #[cold]
    fn reinit(&mut self) {
        if let Self::Pole(p) = self {
            if let Some(r) = p.reinit {
                p.est.reset(r.theta);
            }
        }
    }

    /// The read-out's decision made (`used`: its proposal was): a used pole
    /// reading warm-starts the next solve; the solve is over either way.
    fn decided(&mut self, used: bool) {
        if let Self::Pole(p) = self {
            if let (true, Some(s)) = (used, &p.solve) {
                p.est.accept(s.w());
            }
            p.solve = None;
        }
    }

    /// A read-out: ends the lock's period and, unless `held` (too much of it held by
    /// the guard: the lock learns nothing from it), proposes (the next reference
    /// frequency, the resonance read, the largest step now) as offsets from
    /// omega_start, from the reference's `d_ref` and the rate limit `max_step`.
    #[inline]
    fn propose(&mut self, held: bool, d_ref: f32, max_step: f32) -> Option<(f32, f32, f32)> {
        match self {
            Self::Phase(p) => {
                let g = p.take();
                if held {
                    return None;
                }
                let (c, step) = (p.cfg.loop_, p.cfg.acquire_step);
                g.and_then(|g| loop_update(&mut p.state, &c, g, d_ref, max_step, step))
            }
            Self::Pole(p) => {
                if held {
                    p.solve = None;
                    return None;
                }
                // The reading is a proposal like the phase loop's: ω̂ itself, at the
                // rate limit (the float64 read-out's rule), of the spread solve.
                let r = p.finish_solve()?;
                let w_hat = p.origin + r.offset;
                Some((w_hat, w_hat, max_step))
            }
        }
    }

    /// Back to rest.
    fn reset(&self) -> Self {
        match self {
            Self::Phase(p) => Self::Phase(PhaseLock32::new(p.cfg)),
            Self::Pole(p) => Self::Pole(p.restart()),
        }
    }
}

/// The tracker in float32 (see the module).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tracker32 {
    cfg: Config32,
    nco: Nco32,
    level: Level32,
    guard: SensorGuardState,
    /// Samples not learnt from (held by the guard), since the start.
    held_total: u64,
    readout: Readout32,
    /// Samples to the next re-initialisation (0: none).
    to_reset: u64,
    lock: Lock32State,
    t: u64,
}

impl Tracker32 {
    /// The float32 tracker of `cfg` (the float64 tracker's coefficients: the same
    /// validation). Refuses a lock it does not run ([`UNSUPPORTED_LOCK`]).
    pub fn new(cfg: &TrackerConfig) -> Result<Self, Error> {
        cfg.validate()?;
        if let LockConfig::Phase(_, Target::Model, _) = cfg.lock {
            return Err(UNSUPPORTED_LOCK);
        }
        if cfg.input_delay.is_some() {
            return Err(Error::OutOfRange {
                field: "front_end_delay_s",
                expected: "0 in the float32 tracker (the estimator's front-end delay runs in float64 only)",
            });
        }
        let (ts, omega_start) = (cfg.ts, cfg.omega_start);
        let counts_per_rad_s = TURN * ts / core::f64::consts::TAU;
        let inc0 = libm::round(libm::fmod(omega_start * counts_per_rad_s, TURN)) as u64 as u32;
        let ramp_n = cfg.reference.ramp_samples.clamp(1, u32::MAX as u64) as u32;
        let period = cfg.readout.period.min(u32::MAX as u64) as u32;
        if let Some(h) = hold_of(cfg, ramp_n) {
            // The level's positions are the ramp's samples: a ramp too short to hold
            // the probe's level would hold 0 and never acquire (float64 holds any level).
            if h.hold_k == 0 || h.probe_k == 0 {
                return Err(Error::OutOfRange {
                    field: "ramp_s",
                    expected: "long enough that the float32 acquisition's levels are at least one \
                               ramp sample (a few tens of samples; the bench's 4 s is 250,000)",
                });
            }
        }
        let c = Config32 {
            ts,
            omega_start,
            inc0,
            counts_per_rad_s: counts_per_rad_s as f32,
            amplitude: cfg.reference.amplitude as f32,
            ramp: cfg.reference.ramp,
            ramp_n,
            ramp_step: libm::round(2147483648.0 * 65536.0 / ramp_n as f64) as u64,
            hold: hold_of(cfg, ramp_n),
            sensor_guard: cfg.sensor_guard.map(|g| g.to_f32()),
            period,
            interval: cfg
                .readout
                .interval
                .map(|(lo, hi)| ((lo - omega_start) as f32, (hi - omega_start) as f32)),
            max_step: cfg
                .readout
                .rate_limit
                .map_or(f32::INFINITY, |r| (r * period as f64 * ts) as f32),
            reset_period: match cfg.lock {
                LockConfig::Pole => cfg.readout.reinit.map_or(0, |r| r.period),
                _ => 0,
            },
        };
        let lock = match cfg.lock {
            LockConfig::Phase(lp, _, r) => Lock32State::Phase(PhaseLock32::new(PhaseConfig32 {
                loop_: LoopCoefficients {
                kp: lp.kp as f32,
                ki: lp.ki as f32,
                sigma: r.sigma as f32,
                phase: r.phase as f32,
                gain: r.gain as f32,
                acquisition: cfg.acquisition.map(|a| Thresholds {
                    enter: a.settings.enter as f32,
                    leave: a.settings.leave as f32,
                    blocks: a.settings.blocks,
                    crossing: a.settings.crossing as f32,
                }),
            },
            acquire_step: cfg.acquisition.map_or(0.0, |a| a.step as f32),
            })),
            LockConfig::Pole => {
                let (acc, factor) = POLE_ACCUMULATION;
                let est = Estimator32::new(
                    cfg.theta0,
                    cfg.estimator,
                    acc,
                    factor,
                    cfg.prefilter.as_ref(),
                    ts,
                    omega_start,
                )?;
                Lock32State::Pole(PoleLock32 {
                    origin: (est.omega0() - omega_start) as f32,
                    est,
                    reinit: cfg.readout.reinit,
                    solve: None,
                })
            }
        };
        Ok(Self::at_rest(c, lock))
    }

    /// The float32 tracker for `settings` at `ts` (s), the reference from
    /// `omega_start` (rad/s) with amplitude `amplitude` (V) after a raised-cosine
    /// ramp of `ramp_s` (s) (the bench's), the initial model `theta0`. Refuses what
    /// the float64 tracker refuses, and the locks it does not run.
    pub fn from_settings(
        settings: &TrackerSettings,
        ts: f64,
        omega_start: f64,
        theta0: [f64; N_THETA],
        amplitude: f64,
        ramp_s: f64,
    ) -> Result<Self, Error> {
        let reference = ReferenceConfig::from_physical(amplitude, ramp_s, Ramp::RaisedCosine, ts)?;
        let cfg = TrackerConfig::from_settings(settings, ts, theta0, omega_start, reference)?;
        Self::new(&cfg)
    }

    fn at_rest(cfg: Config32, lock: Lock32State) -> Self {
        Self {
            nco: Nco32 {
                phase: 0,
                inc: cfg.inc0,
                carrier: (1.0, 0.0),
            },
            level: Level32 {
                k: 0,
                value: if cfg.hold.is_some() { 0.0 } else { 1.0 },
            },
            guard: SensorGuardState::default(),
            held_total: 0,
            readout: Readout32 {
                to_readout: cfg.period,
                held_at_read: 0,
                d_ref: 0.0,
                d_hat: 0.0,
                last_used: 0,
                counts: ReadoutCounts::default(),
            },
            to_reset: cfg.reset_period,
            lock,
            t: 0,
            cfg,
        }
    }

    /// Back to the state right after construction.
    pub fn reset(&mut self) {
        *self = Self::at_rest(self.cfg, self.lock.reset());
    }

    /// The coefficients.
    pub fn config(&self) -> &Config32 {
        &self.cfg
    }
    /// The lock and its state.
    pub fn lock(&self) -> &Lock32State {
        &self.lock
    }
    /// The reference (NCO).
    pub fn nco(&self) -> &Nco32 {
        &self.nco
    }
    /// The pole lock (None: the phase lock).
    pub fn pole_lock(&self) -> Option<&PoleLock32> {
        match &self.lock {
            Lock32State::Pole(p) => Some(p),
            Lock32State::Phase(_) => None,
        }
    }
    /// Whether it identifies a model (the pole lock; the phase lock at the nominal
    /// target identifies nothing), as [`crate::tracker::Tracker::identifies`].
    pub fn identifies(&self) -> bool {
        self.pole_lock().is_some()
    }
    /// The read-out's state.
    pub fn readout(&self) -> &Readout32 {
        &self.readout
    }
    /// Samples run.
    pub fn samples(&self) -> u64 {
        self.t
    }
    /// The reference frequency asked for, rad/s (omega_start + the float32 offset, in float64).
    pub fn omega_ref(&self) -> f64 {
        self.cfg.omega_start + self.readout.d_ref as f64
    }
    /// The reference frequency's offset from omega_start, rad/s.
    pub fn omega_ref_offset(&self) -> f32 {
        self.readout.d_ref
    }
    /// The frequency the NCO generates, rad/s: its increment's (within 4.6e-5 rad/s,
    /// half a count, of [`Tracker32::omega_ref`]), computed in float64.
    #[inline]
    pub fn omega_generated(&self) -> f64 {
        self.nco.inc as f64 * (core::f64::consts::TAU / TURN) / self.cfg.ts
    }
    /// The reference's phase φ(t), rad in [−π, π) (float64, from the count).
    #[inline]
    pub fn phase(&self) -> f64 {
        (self.nco.phase as i32) as f64 * (core::f64::consts::TAU / TURN)
    }
    /// The last reading used, rad/s.
    pub fn omega_hat(&self) -> f64 {
        self.cfg.omega_start + self.readout.d_hat as f64
    }
    /// The phase lock: the last measured |X/U| (the model's at resonance before the
    /// first); the pole lock: the model's |B/F| at its resonance; V/V.
    pub fn gain(&self) -> f32 {
        match &self.lock {
            Lock32State::Phase(p) => p.state.gain,
            // The model's |B/F| at its resonance (computed in float64 when asked:
            // a report, not a per-sample quantity).
            Lock32State::Pole(p) => crate::phase_lock::model_response(
                &p.est.rpe().theta(),
                self.cfg.ts,
                crate::pole::unit_pole(self.omega_hat(), self.cfg.ts),
            )
            .map_or(f32::NAN, |r| r.gain as f32),
        }
    }
    /// The damping ratio of the model's pole now (pole lock; NaN for the phase
    /// lock, which has no model, or when F has no complex pole).
    pub fn damping(&self) -> f32 {
        match &self.lock {
            Lock32State::Phase(_) => f32::NAN,
            Lock32State::Pole(p) => p.est.solve().map_or(f32::NAN, |(r, _)| r.damping),
        }
    }
    /// True while acquiring.
    pub fn acquiring(&self) -> bool {
        self.lock.acquiring()
    }
    /// The reference's level now (a fraction of A_x).
    pub fn level(&self) -> f32 {
        self.level.value
    }

    /// The ramp's level at position k of its n samples: raised cosine
    /// 0.5 (1 − cos(π k / n)) with the angle as a phase count, k · 2³¹/n in 16.16
    /// fixed point (one integer multiply, no division, no float64); or linear k / n.
    #[inline]
    fn ramp_at(&self, k: u32) -> f32 {
        let c = &self.cfg;
        if k >= c.ramp_n {
            return 1.0;
        }
        match c.ramp {
            Ramp::RaisedCosine => {
                let counts = ((k as u64 * c.ramp_step) >> 16) as u32;
                0.5 * (1.0 - sincos_turn(counts).1)
            }
            Ramp::Linear => k as f32 / c.ramp_n as f32,
        }
    }

    /// One sample: `u_prev` = u(t−1) and `x` = x(t), V. Returns x_ref(t). Non-finite
    /// input is refused (naming it) with nothing changed.
    #[inline]
    pub fn step(&mut self, u_prev: f32, x: f32) -> Result<Output32, Error> {
        if !u_prev.is_finite() {
            return Err(Error::NonFinite("u_prev"));
        }
        if !x.is_finite() {
            return Err(Error::NonFinite("x"));
        }
        let x_ref = self.reference_next();
        let status = self.observe(u_prev, x, x_ref);
        Ok(Output32 { x_ref, status })
    }

    /// The first half of [`Tracker32::step`]: advances the NCO and returns x_ref(t), V.
    #[inline(always)]
    pub(crate) fn reference_next(&mut self) -> f32 {
        let nco = &mut self.nco;
        nco.phase = nco.phase.wrapping_add(nco.inc);
        let (s, co) = sincos_turn(nco.phase);
        nco.carrier = (co, -s);
        let c = &self.cfg;
        let amp = match c.hold {
            Some(_) => self.level.value * c.amplitude,
            None => c.amplitude * self.ramp_at((self.t + 1).min(u32::MAX as u64) as u32),
        };
        amp * s
    }

    /// The second half: the guard, the lock's sample, the level and the read-out
    /// schedule, for the sample whose reference was `x_ref`; finite input.
    #[inline(always)]
    pub(crate) fn observe(&mut self, u_prev: f32, x: f32, x_ref: f32) -> Status<f32> {
        // One branch on the lock, then a body with that lock's code only: the pole
        // lock's estimator inlined beside the phase lock's path cost the phase lock
        // 18 instructions per sample (callgrind: 158 instead of 140), its matches
        // and the larger function's register spills.
        match self.lock {
            Lock32State::Phase(_) => self.observe_as::<false>(u_prev, x, x_ref),
            Lock32State::Pole(_) => self.observe_as::<true>(u_prev, x, x_ref),
        }
    }

    /// [`Tracker32::observe`] for the phase lock (`POLE` false) or the pole lock.
    #[inline(always)]
    fn observe_as<const POLE: bool>(&mut self, u_prev: f32, x: f32, x_ref: f32) -> Status<f32> {
        let learn = match &self.cfg.sensor_guard {
            None => true,
            Some(g) => g.learn(&mut self.guard, self.t, x_ref - x),
        };
        // The pole lock's estimator refuses a sample its prediction or a filter
        // would overflow on: skipped (and counted) like an unusable one.
        let refused = match &mut self.lock {
            Lock32State::Pole(p) if POLE => !p.sample(u_prev, x, learn),
            Lock32State::Phase(p) if !POLE => {
                p.add(u_prev, x, &self.nco, learn);
                false
            }
            _ => false,
        };
        let learn = learn && !refused;
        if !learn {
            self.held_total += 1;
        }
        self.finish::<POLE>(learn, refused)
    }

    /// A whole sample whose input cannot be used (a float64 value beyond float32's
    /// range, on a recording): the reference advances, nothing is learnt (counted
    /// as held), the schedule runs on.
    pub fn skip_sample(&mut self) -> Status<f32> {
        self.reference_next();
        self.skip()
    }

    /// The second half for a sample whose input cannot be used (a float64 value
    /// beyond float32's range, in the simulated loop): not learnt from (counted as
    /// held), the reference and the schedule run on.
    pub(crate) fn skip(&mut self) -> Status<f32> {
        self.held_total += 1;
        match &mut self.lock {
            Lock32State::Phase(p) => {
                p.add(0.0, 0.0, &self.nco, false);
                self.finish::<false>(false, true)
            }
            Lock32State::Pole(p) => {
                p.est.skipped();
                self.finish::<true>(false, true)
            }
        }
    }

    /// The end of every sample: count it, the level, the read-out schedule, the
    /// re-initialisation schedule (pole lock).
    #[inline(always)]
    fn finish<const POLE: bool>(&mut self, learn: bool, refused: bool) -> Status<f32> {
        self.t += 1;
        let c = &self.cfg;
        if let Some(h) = c.hold {
            // Without a used reading for `quiet` samples towards the probe's level,
            // while acquiring towards the acquisition's, else towards 1, a ramp
            // sample at a time (the float64 tracker's rule).
            let quiet = self.t - self.readout.last_used > h.quiet;
            let target = if quiet {
                h.probe_k
            } else if !POLE && self.lock.acquiring() {
                h.hold_k
            } else {
                c.ramp_n
            };
            if self.level.k != target {
                self.level.k = if self.level.k < target {
                    self.level.k + 1
                } else {
                    self.level.k - 1
                };
                self.level.value = self.ramp_at(self.level.k);
            }
        }
        let mut readout = None;
        if c.period > 0 {
            self.readout.to_readout -= 1;
            if self.readout.to_readout == 0 {
                self.readout.to_readout = c.period;
                readout = Some(self.read());
            } else if POLE {
                // The pole solve's pieces, one per sample before the read-out.
                if let Lock32State::Pole(p) = &mut self.lock {
                    p.spread(self.readout.to_readout);
                }
            }
        }
        // The re-initialisation schedule (pole lock; 0: none), after the read-out.
        if POLE && self.to_reset > 0 {
            self.to_reset -= 1;
            if self.to_reset == 0 {
                self.to_reset = self.cfg.reset_period;
                self.lock.reinit();
            }
        }
        Status {
            learned: learn,
            refused,
            readout,
            acquiring: !POLE && self.lock.acquiring(),
        }
    }

    /// A read-out: the lock's proposal, the interval and the step; a used reading
    /// moves the NCO's increment.
    #[cold]
    fn read(&mut self) -> ReadoutEvent<f32> {
        let c = self.cfg;
        let r = &mut self.readout;
        let held = too_much_held(
            self.held_total,
            &mut r.held_at_read,
            c.period as u64,
            &mut r.counts,
        );
        let proposal = self.lock.propose(held, r.d_ref, c.max_step);
        if held {
            return ReadoutEvent::Held;
        }
        let ev = decide(
            proposal,
            c.interval,
            &mut r.d_ref,
            &mut r.d_hat,
            &mut r.counts,
        );
        let used = matches!(ev, ReadoutEvent::Used(_));
        self.lock.decided(used);
        if used {
            r.last_used = self.t;
            self.nco.inc = c
                .inc0
                .wrapping_add(libm::roundf(r.d_ref * c.counts_per_rad_s) as i32 as u32);
        }
        ev
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets;
    use crate::tracker::Tracker;
    use crate::{OMEGA_R_NOMINAL, TS};

    /// The bench's rounded nominal model (benches/fixture.rs).
    const THETA0: [f64; 6] = [
        -8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714,
    ];

    fn pll() -> Tracker32 {
        Tracker32::from_settings(&presets::PLL, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 4.0).unwrap()
    }

    /// x of a resonator at `omega_r` driven by a tone at the tracker's frequency:
    /// the model's response, the phase from the tracker's own reference.
    fn drive(tr: &mut Tracker32, omega_r: f64, n: usize) -> (u32, u32) {
        // A plant at resonance omega_r: the tracker's own read-out converges there.
        let th = model(omega_r);
        let mut u_prev = 0.0f32;
        let (mut used, mut reads) = (0, 0);
        let mut phase = 0.0f64;
        for _ in 0..n {
            let w = tr.omega_generated();
            phase += w * TS;
            let g = crate::phase_lock::frequency_response(&th, w, TS);
            let x = (libm::sqrt(g.norm_sqr()) * libm::sin(phase + libm::atan2(g.im, g.re))) as f32;
            let o = tr.step(u_prev, x).unwrap();
            u_prev = libm::sin(phase) as f32;
            if let Some(ev) = o.status.readout {
                reads += 1;
                if let ReadoutEvent::Used(_) = ev {
                    used += 1;
                }
            }
        }
        (used, reads)
    }

    /// THETA0 with its resonance moved to `omega_r` (the complex pole rotated).
    fn model(omega_r: f64) -> [f64; 6] {
        let r0 = crate::phase_lock::model_response(
            &THETA0,
            TS,
            crate::pole::unit_pole(OMEGA_R_NOMINAL, TS),
        )
        .unwrap();
        let rad = libm::sqrt(r0.pole.norm_sqr());
        let c = libm::cos(omega_r * TS);
        // F = (1 - 2 rad c z^-1 + rad^2 z^-2)(1 - q z^-1) with THETA0's real pole q.
        let q = -(THETA0[5]) / (rad * rad);
        let mut th = THETA0;
        th[3] = -2.0 * rad * c - q;
        th[4] = rad * rad + 2.0 * q * rad * c;
        th[5] = -q * rad * rad;
        th
    }

    /// u(t) a tone at `omega` (rad/s) plus an LCG's noise, x the output of the model
    /// `theta` to it (float64), with a little measurement noise: data of a model
    /// with a complex pole, sampled at `ts` (s).
    fn model_data(theta: [f64; 6], ts: f64, omega: f64, n: usize) -> (Vec<f32>, Vec<f32>) {
        let [b1, b2, b3, f1, f2, f3] = theta;
        let (mut u, mut x) = (vec![0.0f64; n], vec![0.0f64; n]);
        let mut z = 12345u64;
        let mut noise = || {
            z = z.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((z >> 33) % 2001) as f64 / 1000.0 - 1.0
        };
        for t in 0..n {
            u[t] = 0.02 * libm::sin(omega * ts * t as f64) + 0.02 * noise();
            let at = |v: &[f64], k: usize| if t >= k { v[t - k] } else { 0.0 };
            x[t] = -f1 * at(&x, 1) - f2 * at(&x, 2) - f3 * at(&x, 3)
                + b1 * at(&u, 1)
                + b2 * at(&u, 2)
                + b3 * at(&u, 3);
        }
        let x = x.iter().map(|&v| (v + 1e-4 * noise()) as f32).collect();
        (u.iter().map(|&v| v as f32).collect(), x)
    }

    /// Runs `s` (its read-out every `period` samples) on (u, x) and checks every
    /// read-out against the at-once solve from the θ̂ snapshot READOUT32_LEAD
    /// samples before it: the same reading, damping and pole to the bit, applied at
    /// the read-out's sample. Returns (read-outs, used).
    fn check_spread(
        name: &str,
        tr: &mut Tracker32,
        u: &[f32],
        x: &[f32],
        period: u32,
    ) -> (u32, u32) {
        let mut snapshot: Option<Tracker32> = None;
        let (mut reads, mut used) = (0, 0);
        for (t, (&up, &xt)) in core::iter::once(&0.0).chain(u).zip(x).enumerate() {
            let before = *tr;
            let o = tr.step(up, xt).unwrap();
            let to_go = tr.readout().to_readout;
            let p = tr.pole_lock().unwrap();
            if to_go == READOUT32_LEAD {
                // The snapshot: θ̂ after this sample, the warm start now.
                snapshot = Some(*tr);
                assert!(p.solve_in_progress().is_some(), "{name}");
            } else if o.status.readout.is_none() {
                // Between: the reference has not moved.
                assert_eq!(tr.readout().d_ref, before.readout().d_ref, "{name} {t}");
            }
            let Some(snap) = snapshot else { continue };
            let sp = snap.pole_lock().unwrap();
            let at_once = sp.estimator().solve();
            if to_go == 1 {
                // Every piece has run: the same reading, damping and pole, to the bit.
                let spread = p.solve_in_progress().unwrap().result().unwrap();
                assert_eq!(spread, at_once, "{name} {t}");
            }
            if let Some(ev) = o.status.readout {
                reads += 1;
                assert_eq!(t as u32 + 1, period * reads, "{name}: the read-out's sample");
                let want = at_once.map(|(r, _)| sp.origin + r.offset);
                match (ev, want) {
                    (ReadoutEvent::Used(w), Ok(v)) => {
                        used += 1;
                        assert_eq!(w.to_bits(), v.to_bits(), "{name} {t}");
                        // The warm start moved to the spread solve's pole.
                        let mut pole = *sp.estimator().pole();
                        pole.accept(at_once.unwrap().1);
                        assert_eq!(tr.pole_lock().unwrap().estimator().pole(), &pole);
                    }
                    (ReadoutEvent::Refused(w), Ok(v)) => assert_eq!(w.to_bits(), v.to_bits()),
                    (ReadoutEvent::Refused(w), Err(_)) => assert!(w.is_nan()),
                    other => panic!("{name} {t}: {other:?}"),
                }
                assert!(tr.pole_lock().unwrap().solve_in_progress().is_none());
                snapshot = None;
            }
        }
        (reads, used)
    }

    #[test]
    fn the_spread_read_out_equals_the_solve_at_once_from_its_snapshot() {
        // Every preset that reads a pole, with a 10 ms read-out (the paper's 15 s
        // made short) and a re-initialisation 620 samples apart, so that it falls
        // between a read-out's snapshot and the read-out (a reset of θ̂ there must
        // not change the reading); no sensor guard (the data is not a closed loop).
        let (u, x) = model_data(THETA0, TS, 72_790.0, 625 * 8);
        let mut presets_checked = 0;
        for (name, s) in presets::PRESETS {
            if !matches!(s.lock, Lock::Pole) {
                continue;
            }
            let s = TrackerSettings {
                readout_period_s: 625.0 * TS,
                reset: s.reset.map(|(_, th)| (620.0 * TS, th)),
                sensor_guard_threshold: None,
                sensor_guard_max_hold_s: None,
                ..s
            };
            let mut tr = Tracker32::from_settings(&s, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 0.01).unwrap();
            let (reads, used) = check_spread(name, &mut tr, &u, &x, 625);
            assert_eq!(reads, 8, "{name}");
            assert!(used >= 4, "{name}: {used} of {reads} used");
            presets_checked += 1;
        }
        assert!(presets_checked >= 6, "{presets_checked}");
    }

    #[test]
    fn the_spread_read_out_on_another_device_and_a_period_shorter_than_its_lead() {
        // A 15 kHz resonator at Q 50,000 sampled at 250 kHz: a 10 ms read-out is
        // 2,500 samples, the latency the same 11 samples (44 µs).
        let (ts, omega) = (4e-6, core::f64::consts::TAU * 15_000.0);
        let (rad, q) = (libm::exp(-1e-5 * omega * ts), 0.3);
        let c = libm::cos(omega * ts);
        let theta = [
            2e-4,
            -1e-4,
            -0.5e-4,
            -2.0 * rad * c - q,
            rad * rad + 2.0 * q * rad * c,
            -q * rad * rad,
        ];
        let (u, x) = model_data(theta, ts, omega + 3.0, 2500 * 4);
        for (name, s) in [("robust", presets::ROBUST), ("kalman", presets::KALMAN)] {
            let s = TrackerSettings {
                prefilter_band: s.prefilter_band.map(|_| (omega - 2000.0, omega + 2000.0)),
                interval: Some((omega - 100.0, omega + 100.0)),
                sensor_guard_threshold: None,
                sensor_guard_max_hold_s: None,
                ..s
            };
            let mut tr = Tracker32::from_settings(&s, ts, omega, theta, 0.5, 0.01).unwrap();
            assert_eq!(tr.config().period, 2500);
            let (reads, used) = check_spread(name, &mut tr, &u, &x, 2500);
            assert_eq!(reads, 4, "{name}");
            assert!(used >= 2, "{name}: {used} of {reads} used");
        }
        // A read-out every 8 samples (shorter than the lead): solved at once from θ̂
        // at the read-out, as the tracker whose spread never begins.
        let s = TrackerSettings {
            readout_period_s: 8.0 * TS,
            sensor_guard_threshold: None,
            sensor_guard_max_hold_s: None,
            ..presets::ROBUST
        };
        let mut tr = Tracker32::from_settings(&s, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 0.01).unwrap();
        let (u, x) = model_data(THETA0, TS, 72_790.0, 800);
        let mut up = 0.0;
        for (k, &xt) in x.iter().enumerate() {
            let at_once = tr;
            let o = tr.step(up, xt).unwrap();
            assert!(tr.pole_lock().unwrap().solve_in_progress().is_none());
            if let Some(ReadoutEvent::Used(w)) = o.status.readout {
                // The same sample on a copy, then eq. (8) on its θ̂ at once.
                let mut p = match at_once.lock {
                    Lock32State::Pole(p) => p,
                    _ => unreachable!(),
                };
                assert!(p.sample(up, xt, true));
                let (r, _) = p.estimator().solve().unwrap();
                assert_eq!(w.to_bits(), (p.origin + r.offset).to_bits(), "{k}");
            }
            up = u[k];
        }
        assert!(tr.readout().counts.used >= 50, "{:?}", tr.readout().counts);
    }

    #[test]
    fn a_snapshot_taken_mid_solve_continues_bit_for_bit() {
        let (u, x) = model_data(THETA0, TS, 72_790.0, 700);
        let s = TrackerSettings {
            sensor_guard_threshold: None,
            sensor_guard_max_hold_s: None,
            ..presets::ROBUST
        };
        let mut tr = Tracker32::from_settings(&s, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 0.01).unwrap();
        let mut up = 0.0;
        for k in 0..619 {
            tr.step(up, x[k]).unwrap();
            up = u[k];
        }
        // 619 samples: the snapshot was taken at 614, four pieces have run.
        assert!(tr.pole_lock().unwrap().solve_in_progress().is_some());
        let mut words = [0u64; 1024];
        let mut n = 0;
        tr.save_state(&mut |w| {
            words[n] = w;
            n += 1;
        });
        let mut r = Tracker32::from_settings(&s, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 0.01).unwrap();
        let mut rd = crate::snapshot::Reader::new(&words[..n]);
        r.restore_state(&mut rd).unwrap();
        rd.finish().unwrap();
        assert_eq!(r, tr);
        for k in 619..700 {
            assert_eq!(tr.step(up, x[k]), r.step(up, x[k]));
            up = u[k];
        }
        assert_eq!(r, tr);
        assert_eq!(tr.readout().counts.used + tr.readout().counts.refused, 1);
    }

    #[test]
    fn refuses_the_locks_it_does_not_run_naming_the_field() {
        let e = Tracker32::from_settings(&presets::HYBRID, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 4.0);
        assert_eq!(e, Err(UNSUPPORTED_LOCK));
        assert!(!runs_in_float32(&presets::HYBRID));
        assert!(runs_in_float32(&presets::ROBUST_PROJECT));
        for s in [presets::PLL, presets::ROBUST, presets::PAPER] {
            assert!(runs_in_float32(&s));
            assert!(Tracker32::from_settings(&s, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 4.0).is_ok());
        }
        // Every estimator form runs; a bad one is refused by its field.
        let bad = TrackerSettings {
            estimator: crate::rpe::RpeConfig {
                stability_guard: crate::rpe::StabilityGuard::Project { stability_radius: 2.0 },
                ..presets::ROBUST.estimator
            },
            ..presets::ROBUST
        };
        let e = Tracker32::from_settings(&bad, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 4.0);
        assert!(matches!(e, Err(Error::OutOfRange { field: "stability_radius", .. })));
        // What the float64 tracker refuses, it refuses too (first).
        let bad = TrackerSettings {
            readout_period_s: -1.0,
            ..presets::PLL
        };
        assert!(matches!(
            Tracker32::from_settings(&bad, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 4.0),
            Err(Error::OutOfRange {
                field: "readout_period_s",
                ..
            })
        ));
        assert!(Tracker32::from_settings(&presets::PLL, TS, f64::NAN, THETA0, 0.5, 4.0).is_err());
    }

    #[test]
    fn the_ramp_ends_at_one_and_non_finite_input_changes_nothing() {
        let mut l = pll();
        assert_eq!(l.ramp_at(0), 0.0);
        assert!((l.ramp_at(l.cfg.ramp_n / 2) - 0.5).abs() < 1e-6);
        assert_eq!(l.ramp_at(l.cfg.ramp_n), 1.0);
        let before = l;
        assert_eq!(l.step(f32::NAN, 0.0), Err(Error::NonFinite("u_prev")));
        assert_eq!(l.step(0.0, f32::INFINITY), Err(Error::NonFinite("x")));
        assert_eq!(format!("{l:?}"), format!("{before:?}")); // (NaN fields: as printed)
        let o = l.step(0.0, 0.0).unwrap();
        assert_eq!(o.x_ref, 0.0); // level 0 at the start of the acquisition
        assert!(o.status.acquiring && o.status.learned && o.status.readout.is_none());
        assert_eq!(l.samples(), 1);
        l.reset();
        assert_eq!(format!("{l:?}"), format!("{before:?}"));
        // A linear ramp is linear.
        let cfg = TrackerConfig::from_settings(
            &TrackerSettings {
                acquisition: None,
                ..presets::PLL
            },
            TS,
            THETA0,
            OMEGA_R_NOMINAL,
            ReferenceConfig {
                amplitude: 0.5,
                ramp_samples: 1000,
                ramp: Ramp::Linear,
            },
        )
        .unwrap();
        let l = Tracker32::new(&cfg).unwrap();
        assert_eq!(l.ramp_at(250), 0.25);
    }

    #[test]
    fn the_pole_lock_refuses_bad_input_with_nothing_changed_and_resets() {
        let mut l =
            Tracker32::from_settings(&presets::ROBUST, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 4.0).unwrap();
        let fresh = l;
        for k in 0..2000 {
            let ph = k as f32 * 1.1646;
            l.step(0.02 * libm::sinf(ph), 0.5 * libm::cosf(ph)).unwrap();
        }
        let before = l;
        for (u, x) in [(f32::NAN, 0.0), (0.0, f32::INFINITY), (f32::NEG_INFINITY, 1.0)] {
            assert!(matches!(l.step(u, x), Err(Error::NonFinite(_))));
            assert_eq!(format!("{l:?}"), format!("{before:?}"));
        }
        // A finite sample at float32's limit: the guard holds it (not learnt), the
        // filters run on it, nothing becomes NaN or infinite.
        let held = |l: &Tracker32| match l.lock() {
            Lock32State::Pole(p) => p.estimator().counts().held,
            _ => unreachable!(),
        };
        let h0 = held(&l);
        let o = l.step(0.0, 3e38).unwrap();
        assert!(!o.status.learned);
        assert_eq!(held(&l), h0 + 1);
        match l.lock() {
            Lock32State::Pole(p) => {
                assert!(p.estimator().rpe().theta().iter().all(|v| v.is_finite()));
            }
            _ => unreachable!(),
        }
        assert!(l.damping().is_finite() && l.gain().is_finite());
        l.reset();
        assert_eq!(format!("{l:?}"), format!("{fresh:?}"));
    }

    #[test]
    fn a_ramp_too_short_for_the_acquisitions_levels_is_refused() {
        // ramp_s = 0 (one sample): the levels would round to 0 and never acquire.
        let e = Tracker32::from_settings(&presets::PLL, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 0.0);
        assert!(matches!(e, Err(Error::OutOfRange { field: "ramp_s", .. })), "{e:?}");
        // Without an acquisition any ramp runs; with the bench's 4 s it runs.
        let s = TrackerSettings {
            acquisition: None,
            ..presets::PLL
        };
        assert!(Tracker32::from_settings(&s, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 0.0).is_ok());
        assert!(Tracker32::from_settings(&presets::PLL, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 0.01).is_ok());
    }

    #[test]
    fn the_nco_is_the_float64_reference_to_a_count() {
        let l = pll();
        assert!((l.omega_generated() - OMEGA_R_NOMINAL).abs() <= 0.5 * 9.2e-5);
        assert!((l.omega_ref() - OMEGA_R_NOMINAL).abs() == 0.0);
        // The phase after n samples is n increments, wrapped (exact, no drift).
        let mut l = pll();
        let mut r = crate::reference::Reference::new(0.5, 0, Ramp::Linear);
        for _ in 0..100_000 {
            l.reference_next();
            r.next(l.omega_generated(), TS);
        }
        let d = crate::phase_lock::wrap(l.phase() - r.phase());
        assert!(d.abs() < 1e-6, "{d}");
    }

    #[test]
    fn locks_on_a_resonance_off_the_model_like_the_float64_tracker() {
        // 3 rad/s above the model's resonance: the acquisition then the PI loop (no
        // sensor guard: the tone here is not the closed loop's x ≈ x_ref).
        let target = OMEGA_R_NOMINAL + 3.0;
        let s = TrackerSettings {
            sensor_guard_threshold: None,
            sensor_guard_max_hold_s: None,
            ..presets::PLL
        };
        let mut l = Tracker32::from_settings(&s, TS, OMEGA_R_NOMINAL, THETA0, 0.5, 4.0).unwrap();
        let (used, reads) = drive(&mut l, target, 625 * 600);
        assert_eq!(reads, 600);
        assert!(used > 550, "{used}");
        assert!(!l.acquiring());
        assert!((l.omega_ref() - target).abs() < 0.02, "{}", l.omega_ref());
        assert!((l.omega_hat() - target).abs() < 0.05, "{}", l.omega_hat());
        assert_eq!(l.readout().counts.used as u32, used);
        // The float64 tracker on the same tone ends at the same place.
        let mut f = Tracker::new(
            TrackerConfig::from_settings(
                &s,
                TS,
                THETA0,
                OMEGA_R_NOMINAL,
                ReferenceConfig {
                    amplitude: 0.5,
                    ramp_samples: 250_000,
                    ramp: Ramp::RaisedCosine,
                },
            )
            .unwrap(),
        )
        .unwrap();
        let th = model(target);
        let (mut u_prev, mut phase) = (0.0, 0.0);
        for _ in 0..625 * 600 {
            let w = f.omega_ref();
            phase += w * TS;
            let g = crate::phase_lock::frequency_response(&th, w, TS);
            let x = libm::sqrt(g.norm_sqr()) * libm::sin(phase + libm::atan2(g.im, g.re));
            f.step(u_prev, x).unwrap();
            u_prev = libm::sin(phase);
        }
        assert!((f.omega_ref() - l.omega_ref()).abs() < 0.01);
    }

    #[test]
    fn the_level_follows_the_float64_trackers_through_a_dead_sensor() {
        // No measurement at all: acquiring (the level ramps to the acquisition's 0.1),
        // then no used reading for 2 s (down to the probe's 0.01), as float64.
        let mut l = pll();
        let mut f = Tracker::new(
            TrackerConfig::from_settings(
                &presets::PLL,
                TS,
                THETA0,
                OMEGA_R_NOMINAL,
                ReferenceConfig {
                    amplitude: 0.5,
                    ramp_samples: 250_000,
                    ramp: Ramp::RaisedCosine,
                },
            )
            .unwrap(),
        )
        .unwrap();
        let mut worst = 0.0f64;
        for t in 1..=300_000u32 {
            l.step(0.0, 0.0).unwrap();
            f.step(0.0, 0.0).unwrap();
            worst = worst.max((l.level() as f64 - f.level()).abs());
            if t == 100_000 {
                assert!((l.level() - 0.1).abs() < 1e-5, "{}", l.level());
            }
        }
        assert!((l.level() - 0.01).abs() < 1e-5, "{}", l.level());
        assert!(worst < 2e-5, "{worst}");
    }

    #[test]
    fn a_held_read_out_learns_nothing_and_a_guard_holds_large_errors() {
        let mut l = pll();
        // x far from x_ref for a whole period: every sample held, the read-out held.
        for _ in 0..625 {
            let o = l.step(0.1, 5.0).unwrap();
            assert!(!o.status.learned);
            if let Some(ev) = o.status.readout {
                assert_eq!(ev, ReadoutEvent::Held);
            }
        }
        assert_eq!(l.readout().counts.held, 1);
        assert_eq!(l.readout().d_ref, 0.0);
        // A sample the loop cannot hand over (a float64 beyond float32's range):
        // refused, not learnt from, counted.
        l.reference_next();
        let (t, held) = (l.samples(), l.held_total);
        let s = l.skip();
        assert!(s.refused && !s.learned);
        assert_eq!((l.samples(), l.held_total), (t + 1, held + 1));
    }
}

/// Snapshots ([`crate::snapshot`]): the state of every stage (the reference's
/// accumulator and level, the guard's, the read-out's, the lock's: the float32
/// estimator's or the phase lock's, and the counts). The configuration is not
/// written: a snapshot is restored onto a tracker built by [`Tracker32::new`] from
/// the same configuration.
impl Tracker32 {
    const TAG: u64 = crate::snapshot::tag(b"TRK32 v4"); // changed layouts: v2 the recursions' low parts (rpe32), v3 the spread read-out, v4 the acquisition's crossing state

    /// Writes the state (not the configuration) as words;
    /// [`Tracker32::restore_state`] reads it back.
    pub fn save_state(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::{put_f32, put_f32s};
        out(Self::TAG);
        out(self.nco.phase as u64);
        out(self.nco.inc as u64);
        put_f32s(out, [self.nco.carrier.0, self.nco.carrier.1].iter());
        out(self.level.k as u64);
        put_f32(out, self.level.value);
        self.guard.save(out);
        out(self.held_total);
        let ro = &self.readout;
        out(ro.to_readout as u64);
        out(ro.held_at_read);
        put_f32s(out, [ro.d_ref, ro.d_hat].iter());
        out(ro.last_used);
        for w in [ro.counts.used, ro.counts.refused, ro.counts.held] {
            out(w);
        }
        out(self.to_reset);
        match &self.lock {
            Lock32State::Phase(p) => {
                out(0);
                put_f32s(out, [p.xs.0, p.xs.1, p.us.0, p.us.1].iter());
                put_f32s(out, [p.carrier_prev.0, p.carrier_prev.1].iter());
                out(p.summed as u64);
                let s = &p.state;
                put_f32s(out, [s.integral, s.error, s.gain].iter());
                out(s.acquiring as u64);
                out(s.streak as u64);
                put_f32s(out, [s.sweep].iter());
                out(s.run as u64);
            }
            Lock32State::Pole(p) => {
                out(1);
                p.est.save_state(out);
                out(p.solve.is_some() as u64);
                if let Some(s) = &p.solve {
                    s.save_state(out);
                }
            }
        }
        out(self.t);
    }

    /// Reads what [`Tracker32::save_state`] wrote onto this tracker (built from the
    /// same configuration); refuses a snapshot of another type, layout or lock, or
    /// cut short, with [`crate::snapshot::BAD_SNAPSHOT`], and then changes nothing.
    /// Words after the tracker's are left to the caller.
    pub fn restore_state(&mut self, r: &mut crate::snapshot::Reader<'_>) -> Result<(), Error> {
        use crate::snapshot::BAD_SNAPSHOT;
        r.expect(Self::TAG)?;
        let mut n = *self;
        n.nco = Nco32 {
            phase: r.u32()?,
            inc: r.u32()?,
            carrier: (r.f32()?, r.f32()?),
        };
        n.level = Level32 {
            k: r.u32()?,
            value: r.f32()?,
        };
        if n.level.k > self.cfg.ramp_n.max(self.level.k) {
            return Err(BAD_SNAPSHOT);
        }
        n.guard = SensorGuardState::restore(r)?;
        n.held_total = r.word()?;
        n.readout = Readout32 {
            to_readout: r.u32()?,
            held_at_read: r.word()?,
            d_ref: r.f32()?,
            d_hat: r.f32()?,
            last_used: r.word()?,
            counts: ReadoutCounts {
                used: r.word()?,
                refused: r.word()?,
                held: r.word()?,
            },
        };
        if !(1..=self.cfg.period).contains(&n.readout.to_readout) {
            return Err(BAD_SNAPSHOT);
        }
        n.to_reset = r.word()?;
        if n.to_reset > self.cfg.reset_period {
            return Err(BAD_SNAPSHOT);
        }
        let form = r.word()?;
        match &mut n.lock {
            Lock32State::Phase(p) => {
                if form != 0 {
                    return Err(BAD_SNAPSHOT);
                }
                let [x0, x1, u0, u1, c0, c1] = r.f32s()?;
                p.xs = (x0, x1);
                p.us = (u0, u1);
                p.carrier_prev = (c0, c1);
                p.summed = r.u32()?;
                if p.summed > self.cfg.period {
                    return Err(BAD_SNAPSHOT);
                }
                let [integral, error, gain] = r.f32s()?;
                p.state = LoopState {
                    integral,
                    error,
                    gain,
                    acquiring: r.bool()?,
                    streak: r.u32()?,
                    sweep: {
                        let [sweep] = r.f32s()?;
                        if !(sweep > 0.0 && sweep <= 1.0) {
                            return Err(BAD_SNAPSHOT);
                        }
                        sweep
                    },
                    run: r.u32()?,
                };
            }
            Lock32State::Pole(p) => {
                if form != 1 {
                    return Err(BAD_SNAPSHOT);
                }
                p.est.restore_state(r)?;
                p.solve = if r.bool()? { Some(Solve32::restore_state(r)?) } else { None };
            }
        }
        n.t = r.word()?;
        *self = n;
        Ok(())
    }
}

#[cfg(test)]
mod snapshot_tests {
    use crate::presets;
    use crate::reference::{Ramp, ReferenceConfig};
    use crate::snapshot::{Reader, BAD_SNAPSHOT};
    use crate::tracker::{Tracker, TrackerConfig, TrackerSettings};
    use crate::tracker32::Tracker32;
    use crate::{OMEGA_R_NOMINAL, TS};

    const THETA0: [f64; 6] = [
        -8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714,
    ];

    fn config(s: &TrackerSettings) -> TrackerConfig {
        let r = ReferenceConfig::from_physical(0.5, 0.01, Ramp::RaisedCosine, TS).unwrap();
        TrackerConfig::from_settings(s, TS, THETA0, OMEGA_R_NOMINAL, r).unwrap()
    }

    /// A deterministic (u, x) pair per sample: a tone near resonance plus an LCG's noise.
    fn sample(k: u64) -> (f64, f64) {
        let mut z = k.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        z ^= z >> 29;
        let noise = (z % 2001) as f64 / 1000.0 - 1.0;
        let ph = 73_000.0 * TS * k as f64;
        (0.1 * libm::sin(ph) + 0.02 * noise, 0.3 * libm::cos(ph) + 1e-3 * noise)
    }

    fn save(f: impl FnOnce(&mut dyn FnMut(u64))) -> ([u64; 2048], usize) {
        let mut out = [0u64; 2048];
        let mut n = 0;
        f(&mut |w| {
            out[n] = w;
            n += 1;
        });
        (out, n)
    }

    const SETTINGS: [TrackerSettings; 5] = [
        presets::ROBUST,
        presets::PLL,
        presets::KALMAN,
        presets::PAPER,
        presets::HYBRID,
    ];

    #[test]
    fn a_restored_tracker_equals_the_original_and_continues_bit_for_bit() {
        for s in &SETTINGS {
            let cfg = config(s);
            let mut t = Tracker::new(cfg).unwrap();
            for k in 1..4000 {
                let (u, x) = sample(k);
                t.step_skipping(u, x);
            }
            let (w, n) = save(|o| t.save_state(&mut |x| o(x)));
            let mut r = Tracker::new(cfg).unwrap();
            let mut rd = Reader::new(&w[..n]);
            r.restore_state(&mut rd).unwrap();
            rd.finish().unwrap();
            assert_eq!(r, t);
            for k in 4000..6000 {
                let (u, x) = sample(k);
                assert_eq!(t.step_skipping(u, x), r.step_skipping(u, x));
            }
            assert_eq!(r, t);
            // cut short, or onto a tracker of another lock: refused, nothing changed
            let fresh = Tracker::new(cfg).unwrap();
            let mut f = fresh.clone();
            assert_eq!(f.restore_state(&mut Reader::new(&w[..n - 1])), Err(BAD_SNAPSHOT));
            assert_eq!(f, fresh);

            let Ok(mut t) = Tracker32::new(&cfg) else {
                continue;
            };
            for k in 1..4000 {
                let (u, x) = sample(k);
                let _ = t.step(u as f32, x as f32);
            }
            let (w, n) = save(|o| t.save_state(&mut |x| o(x)));
            let mut r = Tracker32::new(&cfg).unwrap();
            let mut rd = Reader::new(&w[..n]);
            r.restore_state(&mut rd).unwrap();
            rd.finish().unwrap();
            assert_eq!(r, t);
            for k in 4000..6000 {
                let (u, x) = sample(k);
                assert_eq!(t.step(u as f32, x as f32), r.step(u as f32, x as f32));
            }
            assert_eq!(r, t);
            let fresh = Tracker32::new(&cfg).unwrap();
            let mut f = fresh;
            assert_eq!(f.restore_state(&mut Reader::new(&w[..n - 1])), Err(BAD_SNAPSHOT));
            assert_eq!(f, fresh);
        }
    }

    #[test]
    fn a_snapshot_of_the_other_lock_or_type_is_refused() {
        let pole = Tracker32::new(&config(&presets::ROBUST)).unwrap();
        let mut phase = Tracker32::new(&config(&presets::PLL)).unwrap();
        let before = phase;
        let (w, n) = save(|o| pole.save_state(&mut |x| o(x)));
        assert_eq!(phase.restore_state(&mut Reader::new(&w[..n])), Err(BAD_SNAPSHOT));
        assert_eq!(phase, before);
        let mut t = Tracker::new(config(&presets::ROBUST)).unwrap();
        let t0 = t.clone();
        assert_eq!(t.restore_state(&mut Reader::new(&w[..n])), Err(BAD_SNAPSHOT));
        assert_eq!(t, t0);
    }
}
