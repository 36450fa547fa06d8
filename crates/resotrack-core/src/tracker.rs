//! The tracker: the unit that goes to a drive card or to a lab recording.
//!
//! Composed of parts with one job each, every one replaceable:
//! the estimator stage ([`Estimator`]: prefilter L(q) + the RPE recursion of eqs.
//! (4)-(7)), the read-out policy ([`Readout`]: eq. (8) on schedule, interval, rate
//! limit, re-initialisation), the sensor guard ([`SensorGuard`], optional) and the
//! reference generator of eq. (9) ([`Reference`]). What the reference follows is
//! the [`Lock`]: the model's pole (the paper), or the phase of G = X/U measured by
//! a lock-in ([`crate::phase_lock`], the industry's drive loop), with a fixed
//! target phase or the model's (the hybrid). The [`Excitation`] it asks the loop
//! to add to u (the paper's RBS, a narrow band around the reference, or none) is a
//! tracker setting too.
//!
//! One call per sample, [`Tracker::step`]: it takes u(t−1) and x(t) and returns
//! x_ref(t) with a small status. It depends on nothing but u and x, so the same
//! tracker runs in the simulated loop, on a recording and on the card.
//!
//! Coefficients are built from physical units by [`TrackerConfig::from_settings`]
//! (see [`crate::presets`] for the named trackers).

use crate::error::{all_finite, finite, Error};
use crate::estimator::{InputDelay, ModelEstimator, Prefilter};
use crate::phase_lock::{model_response, Acquisition, PhaseDetector, PhaseLock, PhaseLoop, Target};
use crate::pole::resonance_frequency;
use crate::pole::unit_pole;
use crate::prefilter::butter_bandpass;
use crate::readout::{Readout, ReadoutConfig, ReadoutEvent, Reinit};
use crate::reference::{Reference, ReferenceConfig};
use crate::rpe::{ResetTheta, RpeConfig};
use crate::sensor_guard::{SensorGuard, SensorGuardState, SENSOR_HOLDOFF_S};

/// Parameters of the tracker's model: θ = (b1, b2, b3, f1, f2, f3) of eq. (6).
pub const N_THETA: usize = 6;

/// A tracker in physical units (s, rad/s, V): what a named preset is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerSettings {
    /// The recursion's tuning.
    pub estimator: RpeConfig,
    /// Pass band (low, high) of the second-order Butterworth band-pass L(q) on u and x,
    /// rad/s (None: no prefilter).
    pub prefilter_band: Option<(f64, f64)>,
    /// Read ω̂ every so many seconds.
    pub readout_period_s: f64,
    /// Re-initialise every so many seconds, and what that does with θ̂ (None: never).
    pub reset: Option<(f64, ResetTheta)>,
    /// A reading is used only inside this interval, rad/s (None: any).
    pub interval: Option<(f64, f64)>,
    /// Largest change of the reference frequency, rad/s per s (None: none).
    pub rate_limit: Option<f64>,
    /// The sensor guard's threshold on the tracking error |x_ref − x|, V (None: the
    /// sensor guard is off).
    pub sensor_guard_threshold: Option<f64>,
    /// The sensor guard's longest hold, s (None: no limit; unused when the guard is off).
    pub sensor_guard_max_hold_s: Option<f64>,
    /// What the reference follows.
    pub lock: Lock,
    /// The excitation the loop adds to u for this tracker (V).
    pub excitation: Excitation,
    /// The acquisition phase (phase lock only; None: none).
    pub acquisition: Option<Acquisition>,
    /// The trimmed front-end delay d the estimator's u is delayed by, s, in [0, Ts]
    /// (0: none, the paper; [`crate::estimator::InputDelay`]). The pole lock only: a
    /// phase loop's target already holds the trimmed delay.
    pub front_end_delay_s: f64,
    /// The model has the direct term b0 (a feedthrough of u into x: the form `N` = 7
    /// of [`crate::rpe`]), read out with b0 excluded. The pole lock only.
    pub direct_term: bool,
}

/// What the reference frequency follows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lock {
    /// The complex pole of the identified model, eq. (8) (the paper).
    Pole,
    /// The phase of G = X/U from a lock-in at the reference's phase, against the
    /// target phase; the loop's gains per read-out. With [`Target::Nominal`] the
    /// estimator does not run (its settings are unused).
    Phase(PhaseLoop, Target),
}

/// The excitation r(t) added to u in the adaptive loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Excitation {
    /// None.
    None,
    /// The paper's RBS: ±amplitude V, a new level every sample (white).
    Rbs {
        /// V.
        amplitude: f64,
    },
    /// A narrow band around the reference: an RBS level held for `hold_s` seconds
    /// modulating cos of the reference's phase, r = ±amplitude cos φ(t) (a band of
    /// about ±2π/hold_s rad/s around ω_ref).
    NarrowBand {
        /// V.
        amplitude: f64,
        /// The level's hold, s.
        hold_s: f64,
    },
}

/// The excitation in samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ExcitationConfig {
    /// None.
    None,
    /// ±amplitude (V) every sample.
    Rbs(f64),
    /// ±amplitude (V) held for `hold` samples, times cos φ(t).
    NarrowBand(f64, u64),
}

impl ExcitationConfig {
    /// The amplitude, V (0 for none).
    pub fn amplitude(&self) -> f64 {
        match *self {
            Self::None => 0.0,
            Self::Rbs(a) | Self::NarrowBand(a, _) => a,
        }
    }
}

/// The lock in samples: the phase loop carries the initial model at resonance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LockConfig {
    /// Eq. (8).
    Pole,
    /// The phase loop, its target and the initial model at resonance.
    Phase(PhaseLoop, Target, crate::phase_lock::Resonance),
}

/// The acquisition in samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AcquisitionConfig {
    /// The settings.
    pub settings: Acquisition,
    /// The largest step of the reference frequency per read-out while acquiring, rad/s.
    pub step: f64,
    /// The progress per sample of the reference's ramp (1 / its length in samples),
    /// and the progress at which its level is the acquisition's amplitude.
    pub level_step: f64,
    /// See `level_step`.
    pub hold_progress: f64,
    /// Samples without a used reading after which the level goes to the probe's,
    /// and the progress at which the level is the probe's.
    pub quiet: u64,
    /// See `quiet`.
    pub probe_progress: f64,
}

/// Samples in `s` seconds at `ts` (> 0), rounded to the nearest: the one conversion
/// of a physical time into a count, for the tracker, the bench and the bindings.
pub fn samples(field: &'static str, s: f64, ts: f64) -> Result<u64, Error> {
    let n = finite(field, s)? / ts;
    if !(0.0..1.8e19).contains(&n) {
        return Err(Error::OutOfRange {
            field,
            expected: ">= 0 s and representable in samples",
        });
    }
    Ok(libm::round(n) as u64)
}

/// The tracker's coefficients, in samples of `ts`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerConfig {
    /// Sampling time Ts, s.
    pub ts: f64,
    /// The initial model θ̂(0) (b1, b2, b3, f1, f2, f3).
    pub theta0: [f64; N_THETA],
    /// Where the reference starts, rad/s (and the first pole solve's warm start).
    pub omega_start: f64,
    /// The recursion.
    pub estimator: RpeConfig,
    /// The prefilter (None: none).
    pub prefilter: Option<Prefilter>,
    /// The read-out policy.
    pub readout: ReadoutConfig,
    /// The sensor guard (None: off).
    pub sensor_guard: Option<SensorGuard>,
    /// The reference generator.
    pub reference: ReferenceConfig,
    /// What the reference follows.
    pub lock: LockConfig,
    /// The excitation the loop adds to u.
    pub excitation: ExcitationConfig,
    /// The acquisition phase (None: none).
    pub acquisition: Option<AcquisitionConfig>,
    /// The front-end delay on the estimator's u (None: none).
    pub input_delay: Option<InputDelay>,
    /// The direct term's initial b0, V/V (None: the model without one).
    pub direct0: Option<f64>,
}

impl TrackerConfig {
    /// Coefficients from physical settings at sampling time `ts` (s), starting from
    /// the model `theta0` and the frequency `omega_start` (rad/s: below Nyquist, and
    /// inside the read-out interval when there is one). Refuses what cannot run,
    /// naming the field.
    pub fn from_settings(
        s: &TrackerSettings,
        ts: f64,
        theta0: [f64; N_THETA],
        omega_start: f64,
        reference: ReferenceConfig,
    ) -> Result<Self, Error> {
        // Each part in turn, so the first bad field is the one named (the order of
        // the checks is the settings' order).
        check_start(s, ts, omega_start)?;
        let prefilter = match s.prefilter_band {
            None => None,
            Some((lo, hi)) => Some(butter_bandpass(lo, hi, ts)?),
        };
        if !(finite("readout_period_s", s.readout_period_s)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "readout_period_s",
                expected: "> 0 s",
            });
        }
        let reinit = reinit_of(s.reset, ts)?;
        let sensor_guard = sensor_guard_of(s.sensor_guard_threshold, s.sensor_guard_max_hold_s, ts)?;
        let lock = match s.lock {
            Lock::Pole => LockConfig::Pole,
            Lock::Phase(lp, target) => {
                lp.validate()?;
                let start = unit_pole(finite("omega_start", omega_start)?, ts);
                LockConfig::Phase(lp, target, model_response(&theta0, ts, start)?)
            }
        };
        let input_delay = InputDelay::matched(s.front_end_delay_s, ts, omega_start)?;
        if input_delay.is_some() && !matches!(s.lock, Lock::Pole) {
            return Err(Error::OutOfRange {
                field: "front_end_delay_s",
                expected: "0 with a phase lock (its target phase already holds the trimmed delay; \
                           the delay is a setting of the pole lock's estimator)",
            });
        }
        if s.direct_term && !matches!(s.lock, Lock::Pole) {
            return Err(Error::OutOfRange {
                field: "direct_term",
                expected: "false with a phase lock (the direct term is a form of the pole lock's model)",
            });
        }
        if s.direct_term && input_delay.is_some() {
            return Err(Error::OutOfRange {
                field: "front_end_delay_s",
                expected: "0 with the direct term (its b0 multiplies the held u(t-1), which the \
                           estimator's delay would move)",
            });
        }
        let excitation = excitation_of(s.excitation, ts)?;
        let period = samples("readout_period_s", s.readout_period_s, ts)?;
        let acquisition = acquisition_of(s.acquisition, &lock, period, ts, &reference)?;
        let cfg = Self {
            lock,
            excitation,
            acquisition,
            ts,
            theta0,
            omega_start,
            estimator: s.estimator,
            prefilter,
            readout: ReadoutConfig {
                ts,
                period,
                reinit,
                interval: s.interval,
                rate_limit: s.rate_limit,
            },
            sensor_guard,
            reference,
            input_delay,
            direct0: s.direct_term.then_some(0.0),
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// These coefficients with the direct term starting at `b0` (V/V: the trimmed
    /// feedthrough); refused for a tracker without a direct term or a non-finite `b0`.
    pub fn with_direct0(mut self, b0: f64) -> Result<Self, Error> {
        if self.direct0.is_none() {
            return Err(Error::OutOfRange {
                field: "direct0",
                expected: "none: the tracker has no direct term (direct_term = false)",
            });
        }
        self.direct0 = Some(finite("direct0", b0)?);
        Ok(self)
    }

    /// Refuses coefficients that cannot run, naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        all_finite("theta0", &self.theta0)?;
        self.estimator.validate()?;
        if let Some(d) = &self.input_delay {
            let ok = InputDelay::matched(d.delay_s, self.ts, self.omega_start)?;
            all_finite("front_end_delay_s", &[d.taps.0, d.taps.1])?;
            if ok.is_none() {
                return Err(Error::OutOfRange {
                    field: "front_end_delay_s",
                    expected: "> 0 s when the delay is set (None: no delay)",
                });
            }
        }
        if let Some(pf) = &self.prefilter {
            pf.validate("prefilter")?;
        }
        self.readout.validate()?;
        if let Some(g) = &self.sensor_guard {
            g.validate()?;
        }
        if let LockConfig::Phase(lp, _, _) = &self.lock {
            lp.validate()?;
        }
        let a = self.excitation.amplitude();
        if !(finite("excitation_amplitude", a)? >= 0.0) {
            return Err(Error::OutOfRange {
                field: "excitation_amplitude",
                expected: ">= 0 V",
            });
        }
        self.reference.validate()
    }
}

/// Refuses a sampling time that is not positive and an `omega_start` that is not
/// positive, not below Nyquist or outside the read-out interval.
fn check_start(s: &TrackerSettings, ts: f64, omega_start: f64) -> Result<(), Error> {
    if !(finite("ts", ts)? > 0.0) {
        return Err(Error::OutOfRange {
            field: "ts",
            expected: "> 0 s",
        });
    }
    let start = finite("omega_start", omega_start)?;
    if !(start > 0.0 && start < core::f64::consts::PI / ts) {
        return Err(Error::OutOfRange {
            field: "omega_start",
            expected: "> 0 and below Nyquist (pi/ts)",
        });
    }
    if let Some((lo, hi)) = s.interval {
        if !(lo <= start && start <= hi) {
            return Err(Error::OutOfRange {
                field: "omega_start",
                expected: "inside the read-out interval (omega_min, omega_max)",
            });
        }
    }
    Ok(())
}

/// The re-initialisation schedule in samples of `ts` (None: never).
fn reinit_of(reset: Option<(f64, ResetTheta)>, ts: f64) -> Result<Option<Reinit>, Error> {
    let Some((period_s, theta)) = reset else {
        return Ok(None);
    };
    if !(finite("reset_period_s", period_s)? > 0.0) {
        return Err(Error::OutOfRange {
            field: "reset_period_s",
            expected: "> 0 s (or None: never)",
        });
    }
    Ok(Some(Reinit {
        period: samples("reset_period_s", period_s, ts)?,
        theta,
    }))
}

/// The sensor guard (`threshold` V, longest hold `max_hold_s` s) in samples of
/// `ts` (None: off).
fn sensor_guard_of(
    threshold: Option<f64>,
    max_hold_s: Option<f64>,
    ts: f64,
) -> Result<Option<SensorGuard>, Error> {
    let Some(threshold) = threshold else {
        return Ok(None);
    };
    let max_hold = match max_hold_s {
        None => None,
        Some(h) => {
            if !(finite("sensor_guard_max_hold_s", h)? > 0.0) {
                return Err(Error::OutOfRange {
                    field: "sensor_guard_max_hold_s",
                    expected: "> 0 s (or None: no limit)",
                });
            }
            Some(samples("sensor_guard_max_hold_s", h, ts)?)
        }
    };
    Ok(Some(SensorGuard {
        threshold,
        holdoff: samples("sensor_holdoff_s", SENSOR_HOLDOFF_S, ts)?,
        max_hold,
    }))
}

/// The excitation in samples of `ts`.
fn excitation_of(e: Excitation, ts: f64) -> Result<ExcitationConfig, Error> {
    Ok(match e {
        Excitation::None => ExcitationConfig::None,
        Excitation::Rbs { amplitude } => ExcitationConfig::Rbs(amplitude),
        Excitation::NarrowBand { amplitude, hold_s } => {
            let hold = samples("excitation_hold_s", hold_s, ts)?;
            if hold == 0 {
                return Err(Error::OutOfRange {
                    field: "excitation_hold_s",
                    expected: ">= one sample",
                });
            }
            ExcitationConfig::NarrowBand(amplitude, hold)
        }
    })
}

/// The acquisition in samples (read-outs of `period` samples of `ts`, the levels
/// as positions of `reference`'s ramp); refused with the pole lock.
fn acquisition_of(
    a: Option<Acquisition>,
    lock: &LockConfig,
    period: u64,
    ts: f64,
    reference: &ReferenceConfig,
) -> Result<Option<AcquisitionConfig>, Error> {
    let Some(a) = a else {
        return Ok(None);
    };
    if matches!(lock, LockConfig::Pole) {
        return Err(Error::OutOfRange {
            field: "acquisition_rate",
            expected: "None with lock='pole' (the acquisition is the phase loop's)",
        });
    }
    a.validate()?;
    Ok(Some(AcquisitionConfig {
        settings: a,
        step: a.rate * period as f64 * ts,
        level_step: 1.0 / reference.ramp_samples.max(1) as f64,
        hold_progress: reference.ramp.progress_at(a.amplitude),
        quiet: samples("acquisition_quiet_s", a.quiet_s, ts)?,
        probe_progress: reference.ramp.progress_at(a.probe),
    }))
}

/// What happened in one sample (the read-out's reading in the tracker's float
/// type: f64, or for [`crate::tracker32::Tracker32`] an f32 offset from omega_start).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Status<F = f64> {
    /// The estimator learnt from the sample (false: held by the sensor guard, or refused).
    pub learned: bool,
    /// The estimator refused the sample (a filter or the prediction would overflow);
    /// the reference ran on.
    pub refused: bool,
    /// A read-out took place after this sample.
    pub readout: Option<ReadoutEvent<F>>,
    /// The phase loop is acquiring (far from resonance; the reference's amplitude
    /// is held down).
    pub acquiring: bool,
}

/// One sample's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Output {
    /// The reference x_ref(t), V.
    pub x_ref: f64,
    /// The frequency x_ref(t) was generated at, rad/s.
    pub omega: f64,
    /// What happened.
    pub status: Status,
}

/// The tracker of Fig. 5: estimator, read-out, sensor guard and reference.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracker {
    cfg: TrackerConfig,
    estimator: ModelEstimator,
    readout: Readout,
    guard_state: SensorGuardState,
    reference: Reference,
    /// The lock-in and the phase loop (used by [`LockConfig::Phase`] only).
    detector: PhaseDetector,
    phase_lock: Option<PhaseLock>,
    /// With an acquisition, the reference's ramp is the tracker's: its level (a
    /// fraction of A_x) and its progress (0 to 1), which stops at the acquisition's
    /// amplitude while acquiring and goes on once locked (the reference's own ramp
    /// is not used). Without, the level is 1.
    level: f64,
    level_progress: f64,
    /// The sample of the last used reading (phase lock).
    last_used: u64,
    /// The first sample at which the level can move ([`Tracker::level_due`], a
    /// function of the state above: no snapshot word).
    level_due: u64,
    t: u64,
    /// The configuration as the per-sample path reads it, resolved once by [`Tracker::new`].
    plan: SamplePlan,
}

/// What the per-sample path reads of a [`TrackerConfig`], resolved from it once, so
/// that a sample branches on no `Option` or `enum` of the configuration: the sensor
/// guard (when off, [`SensorGuard::OFF`], which never holds) and whether the
/// estimator runs ([`Tracker::identifies`]).
#[derive(Clone, Copy, Debug, PartialEq)]
struct SamplePlan {
    guard: SensorGuard,
    identifies: bool,
}

impl Tracker {
    /// A tracker at rest.
    pub fn new(cfg: TrackerConfig) -> Result<Self, Error> {
        cfg.validate()?;
        let mut tracker = Self {
            estimator: ModelEstimator::new(cfg.theta0, cfg.direct0, cfg.estimator, cfg.prefilter)?
                .with_input_delay(cfg.input_delay),
            readout: Readout::new(cfg.readout, cfg.omega_start)?,
            guard_state: SensorGuardState::default(),
            reference: Reference::from_config(&match cfg.acquisition {
                None => cfg.reference,
                Some(_) => ReferenceConfig {
                    ramp_samples: 0,
                    ..cfg.reference
                },
            }),
            detector: PhaseDetector::new(cfg.omega_start, cfg.ts),
            phase_lock: match cfg.lock {
                LockConfig::Pole => None,
                LockConfig::Phase(lp, target, r) => Some(PhaseLock::new(
                    lp,
                    target,
                    r,
                    cfg.acquisition.map(|a| a.settings),
                )?),
            },
            level: if cfg.acquisition.is_some() { 0.0 } else { 1.0 },
            level_progress: 0.0,
            last_used: 0,
            level_due: 0,
            t: 0,
            plan: SamplePlan {
                guard: cfg.sensor_guard.unwrap_or(SensorGuard::OFF),
                identifies: Self::identifies_with(&cfg.lock),
            },
            cfg,
        };
        tracker.level_due = tracker.level_due();
        Ok(tracker)
    }

    /// The coefficients.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }
    /// The estimator stage.
    pub fn estimator(&self) -> &ModelEstimator {
        &self.estimator
    }
    /// The read-out policy's state.
    pub fn readout(&self) -> &Readout {
        &self.readout
    }
    /// The reference generator.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }
    /// The phase loop (None for a pole-locked tracker).
    pub fn phase_lock(&self) -> Option<&PhaseLock> {
        self.phase_lock.as_ref()
    }
    /// Samples run so far.
    pub fn samples(&self) -> u64 {
        self.t
    }
    /// The frequency the next reference sample is generated at, rad/s.
    #[inline]
    pub fn omega_ref(&self) -> f64 {
        self.readout.omega_ref()
    }
    /// ω̂ of the current θ̂ (rad/s), warm-started at the last pole used; NaN if F has
    /// no complex pole. (Reads the model now; the reference follows read-outs only.)
    pub fn omega_hat_now(&self) -> f64 {
        if self.phase_lock.is_some() {
            // The resonance the last phase reading pointed at.
            return self.readout.omega_hat();
        }
        match resonance_frequency(&self.estimator.f(), self.cfg.ts, self.readout.pole()) {
            Ok((w, _)) => w,
            Err(_) => f64::NAN,
        }
    }

    /// One sample: `u_prev` = u(t−1), the actuation applied (after saturation), and
    /// `x` = x(t), the measurement, both in V. Returns x_ref(t).
    ///
    /// Non-finite input, and finite input so large that the estimator would
    /// overflow, is refused with nothing changed (a loop that must run on uses
    /// [`Tracker::step_skipping`], which skips such a sample in the estimator only).
    pub fn step(&mut self, u_prev: f64, x: f64) -> Result<Output, Error> {
        finite("u_prev", u_prev)?;
        finite("x", x)?;
        self.advance_strict(u_prev, x)
            .ok_or(Error::Overflow("x_hat"))
    }

    /// The path of a loop that must run on (the simulated bench, a recording):
    /// finite inputs; a sample the estimator refuses is skipped by it (counted in
    /// its [`crate::rpe::Counts::refused`]) while the reference and the schedule run on.
    #[inline(always)]
    pub fn step_skipping(&mut self, u_prev: f64, x: f64) -> Output {
        let (x_ref, omega) = self.reference_next();
        let status = self.observe(u_prev, x, x_ref);
        Output {
            x_ref,
            omega,
            status,
        }
    }

    /// The first half of [`Tracker::step_skipping`]: x_ref(t) (V) and the frequency it
    /// was generated at (rad/s). The closed loop calls it before the controller and
    /// [`Tracker::observe`] once u is known, so the controller's short dependency
    /// chain is not queued behind the estimator's long one (measured: up to 13 % of
    /// the loop's time).
    #[inline(always)]
    pub(crate) fn reference_next(&mut self) -> (f64, f64) {
        let omega = self.readout.omega_ref();
        (self.level * self.reference.next(omega, self.cfg.ts), omega)
    }

    /// The reference's level now (a fraction of A_x; below 1 while acquiring).
    pub fn level(&self) -> f64 {
        self.level
    }

    /// The second half: the guard, the estimator (a refused sample skipped) and the
    /// read-out schedule, for the sample whose reference was `x_ref`.
    #[inline(always)]
    pub(crate) fn observe(&mut self, u_prev: f64, x: f64, x_ref: f64) -> Status {
        let learn = self.sensor_guard(x, x_ref);
        let refused =
            self.runs_estimator() && self.estimator.step_finite(u_prev, x, learn).is_none();
        if refused {
            self.estimator.skipped();
        }
        self.demodulate(u_prev, x, learn && !refused);
        self.finish(learn, refused)
    }

    /// Whether the estimator runs (all but a phase loop with a fixed target).
    #[inline(always)]
    fn runs_estimator(&self) -> bool {
        self.plan.identifies
    }

    /// Whether the tracker identifies a model, i.e. runs the RPE estimator: every
    /// lock but the phase lock at the nominal target (the one rule; the bindings
    /// read it through [`crate::track::Track::identifies`]).
    #[inline(always)]
    pub fn identifies(&self) -> bool {
        Self::identifies_with(&self.cfg.lock)
    }

    /// [`Tracker::identifies`] for the lock `lock`.
    fn identifies_with(lock: &LockConfig) -> bool {
        !matches!(lock, LockConfig::Phase(_, Target::Nominal, _))
    }

    /// The lock-in's sample (phase-locked trackers only).
    #[inline(always)]
    fn demodulate(&mut self, u_prev: f64, x: f64, learn: bool) {
        if let LockConfig::Phase(..) = self.cfg.lock {
            self.detector.add(u_prev, x, learn);
        }
    }

    /// Whether the estimator may learn from this sample (the sensor guard, if any,
    /// updates its state).
    #[inline(always)]
    fn sensor_guard(&mut self, x: f64, x_ref: f64) -> bool {
        self.plan
            .guard
            .learn(&mut self.guard_state, self.t, x_ref - x)
    }

    /// The end of every sample: count it, run the read-out schedule.
    #[inline(always)]
    fn finish(&mut self, learn: bool, refused: bool) -> Status {
        self.t += 1;
        if self.t >= self.level_due {
            self.move_level();
        }
        let readout = match self.phase_lock.as_mut() {
            None => self.estimator.tick(&mut self.readout),
            Some(pl) => {
                let (read, reset) = self.readout.due();
                let ev = read.then(|| {
                    let g = self.detector.take();
                    let acquire_step = self.cfg.acquisition.map_or(0.0, |a| a.step);
                    let ev = Self::read_phase(
                        &mut self.readout,
                        &self.estimator,
                        &self.detector,
                        pl,
                        g,
                        self.cfg.ts,
                        acquire_step,
                    );
                    let (phase, omega) = (self.reference.phase(), self.readout.omega_ref());
                    self.detector.sync(phase, omega, self.cfg.ts);
                    if let ReadoutEvent::Used(_) = ev {
                        self.last_used = self.t;
                    }
                    ev
                });
                if let Some(theta) = reset {
                    self.estimator.reset(theta);
                }
                ev
            }
        };
        if readout.is_some() {
            self.level_due = self.level_due(); // the read-out moves the level's target
        }
        Status {
            learned: learn && !refused,
            refused,
            readout,
            acquiring: self.phase_lock.as_ref().is_some_and(|p| p.acquiring()),
        }
    }

    /// The acquisition's level target for sample `t`: towards 1 once locked; while
    /// acquiring, towards the acquisition's amplitude, and without a used reading for
    /// `quiet` samples, towards the probe's (from either side).
    #[inline(always)]
    fn level_target(&self, a: &AcquisitionConfig, t: u64) -> f64 {
        let acquiring = self.phase_lock.as_ref().is_some_and(|p| p.acquiring());
        if t - self.last_used > a.quiet {
            a.probe_progress
        } else if acquiring {
            a.hold_progress
        } else {
            1.0
        }
    }

    /// One step of the level towards its target at the ramp's pace (sample `self.t`),
    /// then the next sample at which it can move.
    #[cold]
    fn move_level(&mut self) {
        if let Some(a) = &self.cfg.acquisition {
            let (p, target) = (self.level_progress, self.level_target(a, self.t));
            if p != target {
                let p = if p < target {
                    (p + a.level_step).min(target)
                } else {
                    (p - a.level_step).max(target)
                };
                self.level_progress = p;
                self.level = self.cfg.reference.ramp.at(p);
            }
        }
        self.level_due = self.level_due();
    }

    /// The first sample after `self.t` at which the level can move, if no read-out
    /// comes first (a read-out recomputes it): the next while it is off its target;
    /// else the first quiet sample if that is still to come; else never. A function of
    /// the state only, so a restored tracker holds the value the running one did.
    fn level_due(&self) -> u64 {
        let Some(a) = &self.cfg.acquisition else {
            return u64::MAX;
        };
        let next = self.t + 1;
        let first_quiet = self.last_used.saturating_add(a.quiet).saturating_add(1);
        if self.level_progress != self.level_target(a, next) {
            next
        } else if first_quiet >= next {
            first_quiet
        } else {
            u64::MAX
        }
    }

    /// A phase-locked read-out of the measured `g` (None: nothing measured).
    #[cold]
    fn read_phase(
        readout: &mut Readout,
        estimator: &ModelEstimator,
        detector: &PhaseDetector,
        pl: &mut PhaseLock,
        g: Option<nalgebra::Complex<f64>>,
        ts: f64,
        acquire_step: f64,
    ) -> ReadoutEvent {
        if readout.too_much_held(detector.held()) {
            return ReadoutEvent::Held; // the loop learns nothing from it
        }
        if pl.target() == Target::Model {
            let theta: [f64; N_THETA] = estimator.theta();
            pl.retarget(&theta, ts, readout.config().interval);
        }
        let (omega, max_step) = (readout.omega_ref(), readout.max_step());
        readout.offer(g.and_then(|g| pl.update(g, omega, max_step, acquire_step)))
    }

    /// One sample; a refused sample returns None and changes nothing (the reference
    /// and the guard, advanced before the estimator, are restored).
    #[inline]
    fn advance_strict(&mut self, u_prev: f64, x: f64) -> Option<Output> {
        let saved = (self.reference.clone(), self.guard_state);
        let (x_ref, omega) = self.reference_next();
        let learn = self.sensor_guard(x, x_ref);
        if self.runs_estimator() && self.estimator.step_finite(u_prev, x, learn).is_none() {
            (self.reference, self.guard_state) = saved;
            return None;
        }
        self.demodulate(u_prev, x, learn);
        Some(Output {
            x_ref,
            omega,
            status: self.finish(learn, false),
        })
    }

    /// Re-initialises the estimator as the paper's schedule does (P = p0 I, filter
    /// states zero, θ̂ as `theta` says); the reference, the read-out state and the
    /// prefilter run on.
    pub fn reset_estimator(&mut self, theta: ResetTheta) {
        self.estimator.reset(theta);
    }
}

/// Reports of the model, computed when asked (a Newton solve each, not per
/// sample): what the bindings (the C ABI, Python) read, written once here.
impl Tracker {
    /// The damping ratio ξ of the current model's complex pole (warm-started at the
    /// last pole used); NaN for a tracker that identifies nothing (a phase lock at
    /// the nominal target) and without a complex pole.
    pub fn damping(&self) -> f64 {
        if !self.identifies() {
            return f64::NAN;
        }
        let z0 = match &self.phase_lock {
            Some(pl) => pl.resonance().pole,
            None => self.readout.pole(),
        };
        resonance_frequency(&self.estimator.f(), self.cfg.ts, z0)
            .map_or(f64::NAN, |(_, p)| crate::pole::damping(p))
    }

    /// The gain |G| = |X/U| (V/V) at resonance: for a pole lock the current model's
    /// |B/F| at its own resonance; for a phase lock the last |X/U| the lock-in
    /// measured at the reference frequency (the initial model's at resonance before
    /// the first reading). NaN without a complex pole.
    pub fn gain(&self) -> f64 {
        if let Some(pl) = &self.phase_lock {
            return pl.gain();
        }
        let theta: [f64; N_THETA] = self.estimator.theta();
        model_response(&theta, self.cfg.ts, self.readout.pole()).map_or(f64::NAN, |r| r.gain)
    }
}

/// Snapshots ([`crate::snapshot`]): the state of every stage (the estimator's whole
/// snapshot, the read-out's, the guard's, the reference's, the lock-in's, the phase
/// loop's, the level and the counts). The configuration is not written: a snapshot
/// is restored onto a tracker built by [`Tracker::new`] from the same configuration,
/// and an estimator of another configuration is refused.
impl Tracker {
    const TAG: u64 = crate::snapshot::tag(b"TRK v2  ");

    /// Writes the state (not the configuration) as words; [`Tracker::restore_state`]
    /// reads it back.
    pub fn save_state(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::put_f64;
        out(Self::TAG);
        self.estimator.save(out);
        self.readout.save_state(out);
        self.guard_state.save(out);
        self.reference.save_state(out);
        self.detector.save(out);
        out(self.phase_lock.is_some() as u64);
        if let Some(pl) = &self.phase_lock {
            pl.save_state(out);
        }
        put_f64(out, self.level);
        put_f64(out, self.level_progress);
        out(self.last_used);
        out(self.t);
    }

    /// Reads what [`Tracker::save_state`] wrote onto this tracker (built from the
    /// same configuration); refuses a snapshot of another type, layout or
    /// configuration, or cut short, with [`crate::snapshot::BAD_SNAPSHOT`], and
    /// then changes nothing. Words after the tracker's are left to the caller
    /// ([`crate::snapshot::Reader::finish`]).
    pub fn restore_state(&mut self, r: &mut crate::snapshot::Reader<'_>) -> Result<(), Error> {
        use crate::snapshot::BAD_SNAPSHOT;
        r.expect(Self::TAG)?;
        let mut n = self.clone();
        let est = ModelEstimator::restore(r)?;
        if est.config() != self.estimator.config()
            || est.prefilter() != self.estimator.prefilter()
            || est.input_delay_taps() != self.estimator.input_delay_taps()
            || est.theta0() != self.estimator.theta0()
        {
            return Err(BAD_SNAPSHOT);
        }
        n.estimator = est;
        n.readout.restore_state(r)?;
        n.guard_state = SensorGuardState::restore(r)?;
        if n.cfg.sensor_guard.is_none() && n.guard_state != SensorGuardState::default() {
            return Err(BAD_SNAPSHOT); // a guarded tracker's: another configuration
        }
        n.reference.restore_state(r)?;
        n.detector = PhaseDetector::restore(r)?;
        if r.bool()? != n.phase_lock.is_some() {
            return Err(BAD_SNAPSHOT);
        }
        if let Some(pl) = n.phase_lock.as_mut() {
            pl.restore_state(r)?;
        }
        n.level = r.f64()?;
        n.level_progress = r.f64()?;
        n.last_used = r.word()?;
        n.t = r.word()?;
        n.level_due = n.level_due();
        *self = n;
        Ok(())
    }
}
