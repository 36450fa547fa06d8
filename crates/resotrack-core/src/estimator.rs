//! The tracker's estimator stage: an optional front-end delay on u ([`InputDelay`])
//! and an optional prefilter L(q) on u and x in front of the RPE recursion of
//! [`crate::rpe`].
//!
//! The prefilter is a data path outside the recursion (a re-initialisation of the
//! estimator leaves it running), so it is a stage of its own here rather than an
//! option of [`RpeOe`]. A refused sample changes neither: the prefilter's new state
//! is committed only once the recursion has accepted the filtered sample.

use crate::error::{finite, Error};
use crate::prefilter::{Cascade, PairState};
use crate::real::Real;
use crate::rpe::{CovStore, Counts, DenseMil, KeepConfig, Plain, ResetTheta, Rpe, RpeConfig, RpeOe, ThetaStore};

/// Sections of the prefilter cascade: a second-order band-pass is two biquads.
pub const PREFILTER_SECTIONS: usize = 2;

/// The prefilter's coefficients (see [`crate::prefilter::butter_bandpass`]).
pub type Prefilter = Cascade<PREFILTER_SECTIONS>;

/// The trimmed front-end delay d as a setting of the estimator (issue 23 §2): the
/// regressor's u is u delayed by d, so the model (6) identifies the plant without
/// the delay and its pole is not moved to make up for it.
///
/// A two-tap fractional delay u_d(t) = h0 u(t) + h1 u(t−1), 0 ≤ d ≤ Ts, matched at
/// the frequency ω_m where the tracker starts (the resonance at trim):
/// H(e^{jω_m Ts}) = e^{−jω_m d} exactly (magnitude 1, phase −ω_m d), from
/// h0 + h1 e^{−jω_m Ts} = e^{−jω_m d}:
/// h1 = sin(ω_m d) / sin(ω_m Ts), h0 = sin(ω_m (Ts − d)) / sin(ω_m Ts).
/// The only causal two-tap filter exact at ω_m (a Lagrange tap pair (1 − d/Ts, d/Ts)
/// is exact at DC and 0.022 rad off at 0.19 of the sample rate for 2 µs at 62.5 kHz;
/// a Thiran all-pass of order 1 needs d ≥ Ts/2). Its error over the band is in
/// `docs/drifts.md`: at 2 µs and 62.5 kHz, ±5.6e-4 rad and ∓0.18 % at the edges of
/// the paper's prefilter band, 8.8e-3 rad and 4 % at 50000 rad/s.
/// Longer delays than one sample are refused ([`InputDelay::matched`]): the
/// estimator's u history holds one sample more.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputDelay {
    /// The delay d, s.
    pub delay_s: f64,
    /// The taps (h0, h1).
    pub taps: (f64, f64),
}

impl InputDelay {
    /// The two-tap delay of `delay_s` (s) at sampling time `ts` (s), exact at `omega`
    /// (rad/s, in (0, π/ts)); None for no delay (0). Refuses a non-finite or negative
    /// delay, and one longer than one sample (the longest the model holds), naming
    /// the setting `front_end_delay_s`.
    pub fn matched(delay_s: f64, ts: f64, omega: f64) -> Result<Option<Self>, Error> {
        let d = finite("front_end_delay_s", delay_s)?;
        if !(d >= 0.0 && d <= ts) {
            return Err(Error::OutOfRange {
                field: "front_end_delay_s",
                expected: "in [0, ts]: the estimator's two-tap delay holds at most one sample \
                           period (16 us at 62.5 kHz, 6.25 us at 160 kHz)",
            });
        }
        if d == 0.0 {
            return Ok(None);
        }
        let w = finite("omega_start", omega)?;
        let s = libm::sin(w * ts);
        if !(w > 0.0 && s > 0.0) {
            return Err(Error::OutOfRange {
                field: "omega_start",
                expected: "> 0 and below Nyquist (pi/ts)",
            });
        }
        Ok(Some(Self {
            delay_s: d,
            taps: (libm::sin(w * (ts - d)) / s, libm::sin(w * d) / s),
        }))
    }
}

/// Prefilter (optional) + RPE recursion, in the float type `F` (θ̂ held as `T`, P as
/// `C`, `N` parameters, `K` what the recursion keeps of its configuration, see
/// [`crate::rpe::Rpe`]): the stage both trackers run. [`Estimator`] is the float64
/// one; the float32 [`crate::rpe32::Estimator32`] adds its pole read-out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stage<F: Real, T: ThetaStore<F, N>, C, const N: usize, K> {
    /// The front-end delay's taps (h0, h1) on u (None: none, the paper).
    delay: Option<(F, F)>,
    /// u(t−2), the delay's second tap's input (0 without a delay).
    u_last: F,
    prefilter: Option<Cascade<PREFILTER_SECTIONS, F>>,
    /// The prefilter's states for u (lane 0) and x (lane 1).
    pub(crate) pre: PairState<PREFILTER_SECTIONS, F>,
    pub(crate) rpe: Rpe<F, T, C, N, K>,
}

/// Prefilter (optional) + RPE recursion in float64, `N` parameters (6: nb = 3, 5: nb = 2).
pub type Estimator<const N: usize> = Stage<f64, Plain<f64, N>, DenseMil<f64, N>, N, RpeConfig>;

impl<F: Real, T: ThetaStore<F, N>, C: CovStore<F, N>, const N: usize, K: KeepConfig> Stage<F, T, C, N, K> {
    /// The recursion `rpe` behind `prefilter` (validated by the caller), at rest.
    pub(crate) fn of(prefilter: Option<Cascade<PREFILTER_SECTIONS, F>>, rpe: Rpe<F, T, C, N, K>) -> Self {
        Self {
            delay: None,
            u_last: F::ZERO,
            prefilter,
            pre: PairState::ZERO,
            rpe,
        }
    }

    /// This stage with u delayed by `delay` in front of everything (None: none).
    pub fn with_input_delay(mut self, delay: Option<InputDelay>) -> Self {
        self.delay = delay.map(|d| (F::of(d.taps.0), F::of(d.taps.1)));
        self.u_last = F::ZERO;
        self
    }

    /// The front-end delay's taps (h0, h1), if any.
    pub fn input_delay_taps(&self) -> Option<(F, F)> {
        self.delay
    }

    /// The recursion.
    #[inline]
    pub fn rpe(&self) -> &Rpe<F, T, C, N, K> {
        &self.rpe
    }
    /// The prefilter, if any.
    pub fn prefilter(&self) -> Option<&Cascade<PREFILTER_SECTIONS, F>> {
        self.prefilter.as_ref()
    }
    /// What happened to the samples so far.
    #[inline]
    pub fn counts(&self) -> &Counts {
        self.rpe.counts()
    }

    /// Re-initialises the recursion (P, its filter states, θ̂ as `theta` says); the
    /// prefilter keeps running.
    pub fn reset(&mut self, theta: ResetTheta) {
        self.rpe.reset(theta);
    }

    /// Back to the state right after construction (the prefilter at rest too).
    pub fn restart(&mut self) {
        self.pre = PairState::ZERO;
        self.u_last = F::ZERO;
        self.rpe.restart();
    }

    /// One sample of finite inputs (V), `learn` = false for a sample known to be
    /// corrupt; `None`: refused, nothing changed (the caller that skips the sample
    /// counts it with [`Self::skipped`]).
    #[inline(always)]
    pub(crate) fn step_finite(&mut self, u_prev: F, x: F, learn: bool) -> Option<F> {
        let u_raw = u_prev;
        // The front-end delay on u (committed, like the prefilter, only once the
        // recursion has accepted the sample); without one, u as given.
        let u_prev = match self.delay {
            None => u_prev,
            Some((h0, h1)) => h0 * u_prev + h1 * self.u_last,
        };
        let out = match &self.prefilter {
            None => self.rpe.step_inner(u_prev, x, learn),
            Some(pf) => {
                let ([uf, xf], next) = pf.filter_pair(&self.pre, [u_prev, x]);
                if !(uf.is_finite() && xf.is_finite()) {
                    return None;
                }
                let st = self.rpe.prepare(uf, xf)?;
                // Committed only once the recursion has accepted the sample (and
                // before its update, so the new states need not be held across it).
                self.pre = next;
                Some(self.rpe.apply(st, learn))
            }
        };
        if self.delay.is_some() && out.is_some() {
            self.u_last = u_raw;
        }
        out
    }

    /// Counts a refused sample that the caller skipped.
    #[cold]
    pub(crate) fn skipped(&mut self) {
        self.rpe.skipped();
    }
}

impl<const N: usize> Estimator<N> {
    /// The recursion at θ̂(0) = `theta0` behind `prefilter` (None: the data as given).
    ///
    /// Refuses a bad configuration, a non-finite θ0, an unstable F(θ0) and a
    /// non-finite prefilter, naming the field.
    pub fn new(
        theta0: [f64; N],
        cfg: RpeConfig,
        prefilter: Option<Prefilter>,
    ) -> Result<Self, Error> {
        if let Some(pf) = &prefilter {
            pf.validate("prefilter")?;
        }
        Ok(Self::of(prefilter, RpeOe::new(theta0, cfg)?))
    }

    /// The denominator (f1, f2, f3) of θ̂(t).
    #[inline]
    pub fn f(&self) -> [f64; 3] {
        self.rpe.f()
    }

    /// One sample: `u_prev` = u(t-1), `x` = x(t) in V; `learn` = false for a sample
    /// known to be corrupt (the filters run, θ̂ and P stay). Returns x̂(t) in V.
    /// Non-finite input, and finite input so large that a filter or the prediction
    /// would overflow, is refused with nothing changed.
    #[inline]
    pub fn step(&mut self, u_prev: f64, x: f64, learn: bool) -> Result<f64, Error> {
        finite("u_prev", u_prev)?;
        finite("x", x)?;
        self.step_finite(u_prev, x, learn)
            .ok_or(Error::Overflow("x_hat"))
    }

    /// Runs a block: step t uses u(t−1) = `u[t−1]` (`u_before` for t = 0) and
    /// x(t) = `x[t]`, and hands θ̂(t) to `sink` every `every` steps (after steps
    /// `every`−1, 2·`every`−1, …; 1: after each). Every input is checked before the
    /// first step, so a refused block changes nothing; a sample that would overflow
    /// is skipped (counted in [`Counts::refused`]).
    pub fn run(
        &mut self,
        u_before: f64,
        u: &[f64],
        x: &[f64],
        every: usize,
        mut sink: impl FnMut(&[f64; N]),
    ) -> Result<(), Error> {
        if u.len() != x.len() {
            return Err(Error::Length {
                field: "x",
                expected: u.len(),
                got: x.len(),
            });
        }
        if every == 0 {
            return Err(Error::OutOfRange {
                field: "every",
                expected: ">= 1 sample",
            });
        }
        finite("u_before", u_before)?;
        crate::error::all_finite("u", u)?;
        crate::error::all_finite("x", x)?;
        let mut up = u_before;
        let mut left = every;
        for (&ut, &xt) in u.iter().zip(x) {
            if self.step_finite(up, xt, true).is_none() {
                self.skipped();
            }
            left -= 1;
            if left == 0 {
                sink(&self.rpe.theta().data.0[0]);
                left = every;
            }
            up = ut;
        }
        Ok(())
    }
}

/// Snapshots ([`crate::snapshot`]): the prefilter's coefficients and states, then
/// the recursion's.
impl<const N: usize> Estimator<N> {
    const TAG: u64 = crate::snapshot::tag(b"EST v2  ");

    /// Writes the whole state as words; [`Estimator::restore`] reads it back.
    pub fn save(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::put_f64s;
        let Self {
            delay,
            u_last,
            prefilter,
            pre,
            rpe,
        } = self;
        out(Self::TAG);
        out(delay.is_some() as u64);
        let (h0, h1) = delay.unwrap_or((0.0, 0.0));
        put_f64s(out, [h0, h1, *u_last].iter());
        out(prefilter.is_some() as u64);
        let pf = prefilter.unwrap_or(Prefilter::IDENTITY);
        for s in &pf.sections {
            put_f64s(out, s.to_array().iter());
        }
        for sec in &pre.0 {
            for delay in sec {
                put_f64s(out, delay.iter());
            }
        }
        rpe.save(out);
    }

    /// The estimator [`Estimator::save`] wrote; refuses what [`Estimator::new`]
    /// refuses and a snapshot of another type or cut short.
    pub fn restore(r: &mut crate::snapshot::Reader<'_>) -> Result<Self, Error> {
        use crate::prefilter::Biquad;
        r.expect(Self::TAG)?;
        let has_delay = r.bool()?;
        let [h0, h1, u_last] = r.f64s()?;
        crate::error::all_finite("state", &[h0, h1, u_last])?;
        let has_pf = r.bool()?;
        let mut pf = Prefilter::IDENTITY;
        for s in pf.sections.iter_mut() {
            *s = Biquad::from_array(r.f64s()?);
        }
        let prefilter = has_pf.then_some(pf);
        if let Some(p) = &prefilter {
            p.validate("prefilter")?;
        }
        let mut pre = PairState::<PREFILTER_SECTIONS>::default();
        for sec in pre.0.iter_mut() {
            for delay in sec.iter_mut() {
                *delay = r.f64s()?;
            }
        }
        let mut e = Self::of(prefilter, RpeOe::restore(r)?);
        e.pre = pre;
        e.delay = has_delay.then_some((h0, h1));
        e.u_last = u_last;
        Ok(e)
    }
}

/// The tracker's estimator: the model (6) (`N` = 6), or the form with the direct term
/// b0 (`N` = 7, [`crate::rpe`]: a feedthrough of u into x). Everything the tracker
/// reads of it is the motional part (b1, b2, b3, f1, f2, f3): the pole, the damping
/// and the gain are read with b0 excluded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ModelEstimator {
    /// θ = (b1, b2, b3, f1, f2, f3).
    Motional(Estimator<6>),
    /// θ = (b0, b1, b2, b3, f1, f2, f3).
    Direct(Estimator<7>),
}

/// `$body` with `$e` the estimator of either form.
macro_rules! either {
    ($self:expr, $e:ident => $body:expr) => {
        match $self {
            ModelEstimator::Motional($e) => $body,
            ModelEstimator::Direct($e) => $body,
        }
    };
}

impl ModelEstimator {
    /// The estimator at θ̂(0) = `theta0` (the motional model) with the direct term
    /// starting at `direct0` (None: the model (6) without one).
    pub fn new(
        theta0: [f64; 6],
        direct0: Option<f64>,
        cfg: RpeConfig,
        prefilter: Option<Prefilter>,
    ) -> Result<Self, Error> {
        Ok(match direct0 {
            None => Self::Motional(Estimator::new(theta0, cfg, prefilter)?),
            Some(b0) => {
                let [b1, b2, b3, f1, f2, f3] = theta0;
                Self::Direct(Estimator::new([finite("direct0", b0)?, b1, b2, b3, f1, f2, f3], cfg, prefilter)?)
            }
        })
    }

    /// With u delayed by `delay` in front ([`Stage::with_input_delay`]).
    pub fn with_input_delay(self, delay: Option<InputDelay>) -> Self {
        match self {
            Self::Motional(e) => Self::Motional(e.with_input_delay(delay)),
            Self::Direct(e) => Self::Direct(e.with_input_delay(delay)),
        }
    }

    /// One sample (see [`Stage::step_finite`]).
    #[inline(always)]
    pub(crate) fn step_finite(&mut self, u_prev: f64, x: f64, learn: bool) -> Option<f64> {
        either!(self, e => e.step_finite(u_prev, x, learn))
    }
    /// Counts a refused sample that the caller skipped.
    #[cold]
    pub(crate) fn skipped(&mut self) {
        either!(self, e => e.skipped())
    }
    /// The denominator (f1, f2, f3) of θ̂(t).
    #[inline]
    pub fn f(&self) -> [f64; 3] {
        either!(self, e => e.f())
    }
    /// The motional part of θ̂(t), (b1, b2, b3, f1, f2, f3).
    pub fn theta(&self) -> [f64; 6] {
        match self {
            Self::Motional(e) => (*e.rpe().theta()).into(),
            Self::Direct(e) => {
                let t = e.rpe().theta();
                [t[1], t[2], t[3], t[4], t[5], t[6]]
            }
        }
    }
    /// The direct term b0 of θ̂(t) (None: the form without one).
    pub fn direct(&self) -> Option<f64> {
        match self {
            Self::Motional(_) => None,
            Self::Direct(e) => Some(e.rpe().theta()[0]),
        }
    }
    /// The last prediction error ε(t), V.
    pub fn last_error(&self) -> f64 {
        either!(self, e => e.rpe().last_error())
    }
    /// What happened to the samples so far.
    #[inline]
    pub fn counts(&self) -> &Counts {
        either!(self, e => e.counts())
    }
    /// Re-initialises the recursion ([`Stage::reset`]).
    pub fn reset(&mut self, theta: ResetTheta) {
        either!(self, e => e.reset(theta))
    }
    /// The recursion's configuration.
    pub fn config(&self) -> RpeConfig {
        either!(self, e => e.rpe().config())
    }
    /// The prefilter, if any.
    pub fn prefilter(&self) -> Option<&Prefilter> {
        either!(self, e => e.prefilter())
    }
    /// The front-end delay's taps, if any.
    pub fn input_delay_taps(&self) -> Option<(f64, f64)> {
        either!(self, e => e.input_delay_taps())
    }
    /// θ̂(0), the direct term first if there is one.
    pub fn theta0(&self) -> ([f64; 6], Option<f64>) {
        match self {
            Self::Motional(e) => ((*e.rpe().theta0()).into(), None),
            Self::Direct(e) => {
                let t = e.rpe().theta0();
                ([t[1], t[2], t[3], t[4], t[5], t[6]], Some(t[0]))
            }
        }
    }
    /// Runs the read-out policy's tick on the estimator of either form.
    #[inline]
    pub(crate) fn tick(&mut self, r: &mut crate::readout::Readout) -> Option<crate::readout::ReadoutEvent> {
        either!(self, e => r.tick(e))
    }

    /// Writes the whole state: the form (0: motional, 1: direct), then its estimator's.
    pub fn save(&self, out: &mut impl FnMut(u64)) {
        match self {
            Self::Motional(e) => {
                out(0);
                e.save(out)
            }
            Self::Direct(e) => {
                out(1);
                e.save(out)
            }
        }
    }
    /// The estimator [`ModelEstimator::save`] wrote.
    pub fn restore(r: &mut crate::snapshot::Reader<'_>) -> Result<Self, Error> {
        Ok(match r.word()? {
            0 => Self::Motional(Estimator::restore(r)?),
            1 => Self::Direct(Estimator::restore(r)?),
            _ => return Err(crate::snapshot::BAD_SNAPSHOT),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The two taps are the delay exactly at the frequency they are matched at (magnitude
    /// 1, phase −ω d), none for no delay, and a delay beyond one sample is refused by name.
    #[test]
    fn the_input_delay_is_exact_at_its_frequency() {
        let (ts, w) = (crate::TS, crate::OMEGA_R_NOMINAL);
        for d in [0.4e-6, 2e-6, 0.5 * ts, ts] {
            let (h0, h1) = InputDelay::matched(d, ts, w).unwrap().unwrap().taps;
            let (re, im) = (h0 + h1 * libm::cos(w * ts), -h1 * libm::sin(w * ts));
            assert!((re - libm::cos(w * d)).abs() < 1e-12 && (im + libm::sin(w * d)).abs() < 1e-12, "{d}");
        }
        assert_eq!(InputDelay::matched(0.0, ts, w), Ok(None));
        for bad in [-1e-9, 1.01 * ts, f64::NAN] {
            let e = InputDelay::matched(bad, ts, w).unwrap_err();
            assert!(matches!(e, Error::OutOfRange { field: "front_end_delay_s", .. } | Error::NonFinite("front_end_delay_s")), "{e:?}");
        }
    }

    /// A sample the recursion refuses leaves the delay's state as it was: the next
    /// accepted sample sees the same u(t−2) as without the refused one.
    #[test]
    fn a_refused_sample_leaves_the_delay_unchanged() {
        let th = [-8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714];
        let d = InputDelay::matched(2e-6, crate::TS, crate::OMEGA_R_NOMINAL).unwrap();
        let mut e = Estimator::<6>::new(th, RpeConfig::PAPER, None).unwrap().with_input_delay(d);
        for t in 0..50 {
            e.step(libm::sin(t as f64), 0.01, true).unwrap();
        }
        let before = e;
        assert!(e.step(f64::MAX, -f64::MAX, true).is_err());
        assert_eq!(e, before);
    }
}
