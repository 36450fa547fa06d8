//! The read-out policy: when ω̂ is read from θ̂ by the pole of eq. (8), which
//! readings the reference may use, how fast the reference frequency may follow,
//! and when the estimator is re-initialised (section III.B).
//!
//! The paper's staircase is a read-out every 15 s with a re-initialisation every
//! 30 s and nothing else; the robust trackers read every 10 ms, use a reading only
//! inside a physical interval and move the reference at a bounded rate.

use crate::error::{finite, Error};
use crate::estimator::Estimator;
use crate::pole::{resonance_frequency, unit_pole};
use crate::real::Real;
use crate::rpe::ResetTheta;
use nalgebra::Complex;

/// A read-out is not used while more than 1 / `HELD_SHARE_DENOMINATOR` of the
/// samples since the last read-out were held by the sensor guard (the estimate was
/// formed on too little good data).
pub const HELD_SHARE_DENOMINATOR: u64 = 10;

/// The periodic re-initialisation of the estimator (section III.A).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Reinit {
    /// Every so many samples (> 0). The paper: 30 s.
    pub period: u64,
    /// What it does with θ̂ (the paper: keeps it, and zeroes P and the filter
    /// states); [`ResetTheta::CovarianceOnly`] resets P alone.
    pub theta: ResetTheta,
}

/// The policy's coefficients (times in samples of `ts`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReadoutConfig {
    /// Sampling time Ts, s.
    pub ts: f64,
    /// Read ω̂ every so many samples (0: never). The paper: 15 s.
    pub period: u64,
    /// Re-initialise the estimator on schedule (None: never).
    pub reinit: Option<Reinit>,
    /// A reading is used only inside [min, max] rad/s (None: any reading).
    pub interval: Option<(f64, f64)>,
    /// Largest change of the reference frequency, rad/s per s (None: none, the paper).
    pub rate_limit: Option<f64>,
}

impl ReadoutConfig {
    /// Refuses settings that cannot run, naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        if !(finite("ts", self.ts)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "ts",
                expected: "> 0 s",
            });
        }
        if let Some(r) = self.reinit {
            if r.period == 0 {
                return Err(Error::OutOfRange {
                    field: "reset_period",
                    expected: "> 0 samples (or None: never)",
                });
            }
        }
        if let Some((lo, hi)) = self.interval {
            finite("omega_min", lo)?;
            finite("omega_max", hi)?;
            if !(lo < hi) {
                return Err(Error::OutOfRange {
                    field: "omega_max",
                    expected: "> omega_min",
                });
            }
        }
        if let Some(r) = self.rate_limit {
            if !(finite("omega_rate_limit", r)? > 0.0) {
                return Err(Error::OutOfRange {
                    field: "omega_rate_limit",
                    expected: "> 0 rad/s per s (or None: none)",
                });
            }
        }
        Ok(())
    }
}

/// What one read-out did (the reading in the tracker's float type: f64, or for
/// [`crate::tracker32`] f32 as an offset from its omega_start).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ReadoutEvent<F = f64> {
    /// ω̂ (rad/s) was read and the reference moved towards it.
    Used(F),
    /// No complex pole, or ω̂ (rad/s, NaN without a pole) outside the interval.
    Refused(F),
    /// Not read: too much of the data since the last read-out was held.
    Held,
}

/// Read-outs so far, by outcome.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReadoutCounts {
    /// Read-outs used.
    pub used: u64,
    /// Read-outs refused (no complex pole, or outside the interval).
    pub refused: u64,
    /// Read-outs skipped because too much data was held ([`HELD_SHARE_DENOMINATOR`]).
    pub held: u64,
}

/// True (and counted as a held read-out in `counts`) when more than
/// 1 / [`HELD_SHARE_DENOMINATOR`] of the `period` samples since the last read-out
/// were held; `held` is the running total of held samples, `held_at_read` its value
/// at the last read-out (updated). For every tracker and float type.
#[inline]
pub fn too_much_held(
    held: u64,
    held_at_read: &mut u64,
    period: u64,
    counts: &mut ReadoutCounts,
) -> bool {
    let recent = held - *held_at_read;
    *held_at_read = held;
    if HELD_SHARE_DENOMINATOR * recent > period {
        counts.held += 1;
        return true;
    }
    false
}

/// A read-out's decision, for every tracker and float type: `proposal` is (the
/// next reference frequency asked for, the resonance read, the largest step now),
/// or None (nothing measured). The proposal is used inside `interval` (None: any),
/// at most that step away from `omega_ref`, which moves; `omega_hat` becomes the
/// reading used. Frequencies in one unit and origin (rad/s; offsets for float32).
#[inline]
pub fn decide<F: Real>(
    proposal: Option<(F, F, F)>,
    interval: Option<(F, F)>,
    omega_ref: &mut F,
    omega_hat: &mut F,
    counts: &mut ReadoutCounts,
) -> ReadoutEvent<F> {
    match proposal {
        Some((w, w_hat, step)) if interval.is_none_or(|(lo, hi)| w >= lo && w <= hi) => {
            let d = w - *omega_ref;
            *omega_ref += d.bound(-step, step);
            *omega_hat = w_hat;
            counts.used += 1;
            ReadoutEvent::Used(w_hat)
        }
        Some((_, w_hat, _)) => {
            counts.refused += 1;
            ReadoutEvent::Refused(w_hat)
        }
        None => {
            counts.refused += 1;
            ReadoutEvent::Refused(F::NAN)
        }
    }
}

/// The policy's state: the schedule, the frequency handed to the reference, the
/// last ω̂ used and the pole that warm-starts the next solve.
#[derive(Clone, Debug, PartialEq)]
pub struct Readout {
    cfg: ReadoutConfig,
    /// Largest step of the reference frequency per read-out, rad/s (∞: none).
    max_step: f64,
    omega_ref: f64,
    omega_hat: f64,
    pole: Complex<f64>,
    held_at_read: u64,
    to_readout: u64,
    to_reset: u64,
    counts: ReadoutCounts,
}

impl Readout {
    /// The policy at rest, the reference starting at `omega_start` rad/s (also the
    /// warm start of the first pole solve).
    pub fn new(cfg: ReadoutConfig, omega_start: f64) -> Result<Self, Error> {
        cfg.validate()?;
        if !(finite("omega_start", omega_start)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "omega_start",
                expected: "> 0 rad/s",
            });
        }
        Ok(Self {
            cfg,
            max_step: match cfg.rate_limit {
                Some(r) => r * cfg.period as f64 * cfg.ts,
                None => f64::INFINITY,
            },
            omega_ref: omega_start,
            omega_hat: omega_start,
            pole: unit_pole(omega_start, cfg.ts),
            held_at_read: 0,
            to_readout: cfg.period,
            to_reset: cfg.reinit.map_or(0, |r| r.period),
            counts: ReadoutCounts::default(),
        })
    }

    /// The coefficients.
    pub fn config(&self) -> &ReadoutConfig {
        &self.cfg
    }
    /// The frequency the reference is generated at, rad/s.
    #[inline]
    pub fn omega_ref(&self) -> f64 {
        self.omega_ref
    }
    /// The last ω̂ used, rad/s.
    pub fn omega_hat(&self) -> f64 {
        self.omega_hat
    }
    /// The warm start of the next pole solve (the last pole used).
    pub fn pole(&self) -> Complex<f64> {
        self.pole
    }
    /// Read-outs so far.
    pub fn counts(&self) -> &ReadoutCounts {
        &self.counts
    }

    /// After each sample: read first, then re-initialise, at every multiple of their
    /// periods (count-downs, not a division per sample).
    #[inline]
    pub fn tick<const N: usize>(&mut self, est: &mut Estimator<N>) -> Option<ReadoutEvent> {
        let (read, reset) = self.due();
        let ev = read.then(|| self.read(est));
        if let Some(theta) = reset {
            est.reset(theta);
        }
        ev
    }

    /// Advances the schedule by one sample: whether to read now, and whether to
    /// re-initialise now (and how), read first.
    #[inline(always)]
    pub fn due(&mut self) -> (bool, Option<ResetTheta>) {
        let mut read = false;
        if self.to_readout > 0 {
            self.to_readout -= 1;
            if self.to_readout == 0 {
                self.to_readout = self.cfg.period;
                read = true;
            }
        }
        let mut reset = None;
        if self.to_reset > 0 {
            self.to_reset -= 1;
            if self.to_reset == 0 {
                if let Some(r) = self.cfg.reinit {
                    self.to_reset = r.period;
                    reset = Some(r.theta);
                }
            }
        }
        (read, reset)
    }

    /// Largest step of the reference frequency per read-out, rad/s (∞: no rate limit).
    pub fn max_step(&self) -> f64 {
        self.max_step
    }

    /// True (and counted as a held read-out) when more than a tenth of the samples
    /// since the last read-out were held; `held` is the running total of held samples.
    pub fn too_much_held(&mut self, held: u64) -> bool {
        too_much_held(
            held,
            &mut self.held_at_read,
            self.cfg.period,
            &mut self.counts,
        )
    }

    /// A read-out's decision (after [`Readout::too_much_held`] said no): `proposal` is
    /// (the next reference frequency asked for, the resonance read, the largest step
    /// now), all rad/s, or None (nothing measured). The proposal is used inside the
    /// interval, at most that step away. The pole read-out of eq. (8) proposes ω̂
    /// itself at the rate limit; a phase loop its PI step.
    #[cold]
    pub fn offer(&mut self, proposal: Option<(f64, f64, f64)>) -> ReadoutEvent {
        decide(
            proposal,
            self.cfg.interval,
            &mut self.omega_ref,
            &mut self.omega_hat,
            &mut self.counts,
        )
    }

    /// Reads ω̂ from θ̂ (eq. (8)) and moves the reference frequency towards it.
    #[cold]
    fn read<const N: usize>(&mut self, est: &Estimator<N>) -> ReadoutEvent {
        if self.too_much_held(est.counts().held) {
            return ReadoutEvent::Held;
        }
        // The reading is a proposal like a phase loop's: used inside the interval at
        // the rate limit; its pole warm-starts the next solve once used.
        match resonance_frequency(&est.f(), self.cfg.ts, self.pole) {
            Ok((w, p)) => {
                let ev = self.offer(Some((w, w, self.max_step)));
                if let ReadoutEvent::Used(_) = ev {
                    self.pole = p;
                }
                ev
            }
            Err(_) => self.offer(None),
        }
    }
}

/// Snapshots ([`crate::snapshot`]): the mutable part; the configuration is the
/// tracker's, rebuilt by [`Readout::new`].
impl Readout {
    /// Writes the state (not the configuration) as words.
    pub fn save_state(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::put_f64;
        put_f64(out, self.omega_ref);
        put_f64(out, self.omega_hat);
        put_f64(out, self.pole.re);
        put_f64(out, self.pole.im);
        out(self.held_at_read);
        out(self.to_readout);
        out(self.to_reset);
        out(self.counts.used);
        out(self.counts.refused);
        out(self.counts.held);
    }

    /// Reads what [`Readout::save_state`] wrote onto a policy of the same
    /// configuration; refuses counters this configuration cannot reach.
    pub fn restore_state(&mut self, r: &mut crate::snapshot::Reader<'_>) -> Result<(), Error> {
        use crate::snapshot::BAD_SNAPSHOT;
        let omega_ref = r.f64()?;
        let omega_hat = r.f64()?;
        let pole = Complex::new(r.f64()?, r.f64()?);
        let held_at_read = r.word()?;
        let to_readout = r.word()?;
        let to_reset = r.word()?;
        let counts = ReadoutCounts {
            used: r.word()?,
            refused: r.word()?,
            held: r.word()?,
        };
        let reset_period = self.cfg.reinit.map_or(0, |ri| ri.period);
        if to_readout > self.cfg.period || to_reset > reset_period {
            return Err(BAD_SNAPSHOT);
        }
        self.omega_ref = omega_ref;
        self.omega_hat = omega_hat;
        self.pole = pole;
        self.held_at_read = held_at_read;
        self.to_readout = to_readout;
        self.to_reset = to_reset;
        self.counts = counts;
        Ok(())
    }
}
