//! The simulated bench of Fig. 5 run sample by sample inside the core, a block at a
//! time: plant, front end (noise and sensor faults: [`front_end`](crate::front_end)),
//! controller K_x, excitation r, saturation, actuator faults and metrics around a
//! [`Tracker`] (prefilter, estimator (4)-(7), read-out (8), sensor guard and the
//! reference (9)), which sees nothing but u(t−1) and x(t).
//!
//! u(t) = sat(K_x(z)(x_ref(t) − x(t)) + r(t)), x(t) = x̆(t) + v_x(t).
//!
//! The tracker runs in float64 or in float32 ([`Precision`]: the [`Tracker32`] of a
//! drive card); the plant, the noise, the controller and the metrics stay float64,
//! as the physical world would: u(t−1) and x(t) are rounded to float32 going in,
//! x_ref(t) comes back exactly.

use crate::controller::Controller;
use crate::error::{finite, Error};
pub use crate::faults::{Faults, SPIKE_PERIOD, SPIKE_V};
use crate::front_end::{Coupling, FrontEnd, FrontEndConfig};
use crate::plant::{DrivePlant, PlantParams};
use crate::rbs::Rbs;
use crate::reference::Reference;
use crate::track::{AnyTracker, Track};
use crate::tracker::{ExcitationConfig, Tracker, TrackerConfig};
use crate::tracker32::Tracker32;

/// Order of the controller inside the closed loop (lower orders are zero-padded).
pub const LOOP_CONTROLLER_ORDER: usize = 4;

/// Which frequency the reference is generated at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RefMode {
    /// Always the nominal ω_r (Fig. 1, no excitation, no estimator).
    Fixed,
    /// The true ω_r(t) handed in with each block (no excitation, no estimator): the best any estimator could do.
    Oracle,
    /// The tracker's reference (Fig. 5).
    Adaptive,
}

/// The bench's defaults in physical units (the CLI's and `resotrack.simulation.SimConfig`'s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BenchSettings {
    /// Actuator saturation, V (a typical drive-electrode rail).
    pub u_limit: f64,
    /// Reference amplitude A_x, V (the paper: 0.5).
    pub amplitude: f64,
    /// Its ramp from 0, s (the paper: 4).
    pub ramp_s: f64,
    /// The ramp's shape.
    pub ramp: crate::reference::Ramp,
    /// u_peak and eps_peak count from here, s.
    pub peaks_from_s: f64,
    /// The frequency error counts from here, s.
    pub omega_err_from_s: f64,
}

/// The bench as the paper describes it, with a 10 V actuator rail.
pub const BENCH: BenchSettings = BenchSettings {
    u_limit: 10.0,
    amplitude: 0.5,
    ramp_s: 4.0,
    ramp: crate::reference::Ramp::RaisedCosine,
    peaks_from_s: 4.0,
    omega_err_from_s: 30.0,
};

/// The bench's inputs by name, the one list (the names the core's errors give them):
/// the loop's own (`ts`, `mode`, `omega_nominal`) and every field of [`BenchSettings`],
/// times in s. The bindings read it (`resotrack._core.BENCH_KEYS`: the keys
/// `ClosedLoop(bench=...)` takes, and what `resotrack.simulation.build_loop` fills).
pub const BENCH_KEYS: [&str; 9] = [
    "ts",
    "u_limit",
    "mode",
    "omega_nominal",
    "amplitude",
    "ramp_s",
    "ramp",
    "peaks_from_s",
    "omega_err_from_s",
];

/// The bench's settings (the tracker's are in its [`TrackerConfig`]); times in samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopConfig {
    /// Sampling time Ts in s.
    pub ts: f64,
    /// Actuator saturation |u| ≤ u_limit, in V.
    pub u_limit: f64,
    /// Reference mode.
    pub mode: RefMode,
    /// The fixed mode's frequency, rad/s.
    pub omega_nominal: f64,
    /// u_peak and eps_peak count samples from here (the CLI: 4 s).
    pub peaks_from: u64,
    /// The frequency error counts samples from here (the CLI: 30 s).
    pub omega_err_from: u64,
}

impl LoopConfig {
    /// The bench's loop at the sampling time `ts` (s) in `mode`, the fixed mode at
    /// `omega_nominal` (rad/s); every other field from [`BENCH`] (its times in samples
    /// of `ts`). Override a field with `LoopConfig { field, ..LoopConfig::bench(..)? }`;
    /// a field added later gets its bench value here, once. Refuses what
    /// [`LoopConfig::validate`] refuses.
    pub fn bench(ts: f64, mode: RefMode, omega_nominal: f64) -> Result<Self, Error> {
        let pos = finite("ts", ts)?;
        if !(pos > 0.0) {
            return Err(Error::OutOfRange {
                field: "ts",
                expected: "> 0 s",
            });
        }
        let cfg = Self {
            ts,
            u_limit: BENCH.u_limit,
            mode,
            omega_nominal,
            peaks_from: crate::tracker::samples("peaks_from_s", BENCH.peaks_from_s, ts)?,
            omega_err_from: crate::tracker::samples(
                "omega_err_from_s",
                BENCH.omega_err_from_s,
                ts,
            )?,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Refuses settings that cannot run, naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        let pos = |field, v: f64, expected| -> Result<(), Error> {
            if finite(field, v)? > 0.0 {
                Ok(())
            } else {
                Err(Error::OutOfRange { field, expected })
            }
        };
        pos("ts", self.ts, "> 0 s")?;
        pos("u_limit", self.u_limit, "> 0 V")?;
        pos("omega_nominal", self.omega_nominal, "> 0 rad/s")?;
        Ok(())
    }
}

/// Min and max of u and ε over one block, and the frequencies at its end.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BlockStats {
    /// min u over the block, V.
    pub u_min: f64,
    /// max u over the block, V.
    pub u_max: f64,
    /// min ε = x_ref − x over the block, V.
    pub eps_min: f64,
    /// max ε over the block, V.
    pub eps_max: f64,
    /// The frequency the reference was generated at in the block's last sample, rad/s.
    pub omega_ref: f64,
    /// ω̂ of the current θ̂ at the block's end (NaN if it has no complex pole, or
    /// outside the adaptive mode), rad/s.
    pub omega_hat: f64,
}

/// Running figures of merit of the whole run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Metrics {
    /// max |u| since `peaks_from`, V.
    pub u_peak: f64,
    /// max |ε| since `peaks_from`, V.
    pub eps_peak: f64,
    /// max |ω_ref − ω_r| since `omega_err_from`, rad/s.
    pub omega_err_peak: f64,
    /// Σ (ω_ref − ω_r)² since `omega_err_from`, (rad/s)².
    pub omega_err_sumsq: f64,
    /// Samples in `omega_err_sumsq`.
    pub omega_err_count: u64,
    /// Samples where the actuator saturated.
    pub saturated: u64,
}

/// Optional per-sample traces of one block (each slice as long as the block).
pub struct Traces<'a> {
    /// u(t), V.
    pub u: &'a mut [f64],
    /// x(t) (measured, with noise), V.
    pub x: &'a mut [f64],
    /// x_ref(t), V.
    pub x_ref: &'a mut [f64],
    /// The frequency the reference used at t, rad/s.
    pub omega_ref: &'a mut [f64],
}

pub use crate::track::Precision;

/// The tracker inside the loop, in its precision: [`AnyTracker`] (the name
/// callers used before [`crate::track`]; kept as an alias for one release).
pub type LoopTracker<'a> = AnyTracker<'a>;

/// One sample of a tracker inside the loop, in float64 at its boundary: the
/// loop's sample is written once over it, and each precision runs its own copy
/// (no branch on the precision per sample).
trait InLoop {
    /// x_ref(t) (V) and the frequency it was generated at (rad/s).
    fn reference_next(&mut self) -> (f64, f64);
    /// The tracker's second half for the sample whose reference was `x_ref`.
    fn observe(&mut self, u_prev: f64, x: f64, x_ref: f64);
    /// The reference's phase now, rad (the narrow-band excitation's carrier).
    fn phase(&self) -> f64;
}

impl InLoop for Tracker {
    #[inline(always)]
    fn reference_next(&mut self) -> (f64, f64) {
        Tracker::reference_next(self)
    }
    #[inline(always)]
    fn observe(&mut self, u_prev: f64, x: f64, x_ref: f64) {
        Tracker::observe(self, u_prev, x, x_ref);
    }
    #[inline(always)]
    fn phase(&self) -> f64 {
        self.reference().phase()
    }
}

impl InLoop for Tracker32 {
    #[inline(always)]
    fn reference_next(&mut self) -> (f64, f64) {
        let omega = self.omega_generated();
        (Tracker32::reference_next(self) as f64, omega)
    }
    #[inline(always)]
    fn observe(&mut self, u_prev: f64, x: f64, x_ref: f64) {
        // x_ref came from float32: exact. A value beyond float32's range is skipped.
        let (u, x) = (u_prev as f32, x as f32);
        if u.is_finite() && x.is_finite() {
            Tracker32::observe(self, u, x, x_ref as f32);
        } else {
            self.skip();
        }
    }
    #[inline(always)]
    fn phase(&self) -> f64 {
        Tracker32::phase(self)
    }
}

/// The closed loop of Fig. 5.
#[derive(Clone, Debug)]
pub struct ClosedLoop {
    inner: Inner,
}

/// The loop around the tracker of its precision: one copy of the sample loop per
/// precision (no branch on it per sample), the tracker inside the loop's struct as
/// before float32 joined (the float64 sample's instruction count: pll 452.9, fixed
/// 357.0, robust 986.0, against 455.8, 354.0 and 990.0 before).
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)] // no heap (no_std); built once, never moved per sample
enum Inner {
    F64(Loop<Tracker>),
    F32(Loop<Tracker32>),
}

/// One sample's values: u(t) applied (V), ε = x_ref − x (V), the measured x (V),
/// x_ref (V) and the frequency the reference used (rad/s).
struct Sample {
    u: f64,
    e: f64,
    x: f64,
    x_ref: f64,
    omega: f64,
}

/// The loop around a tracker `T`.
#[derive(Clone, Debug)]
struct Loop<T> {
    cfg: LoopConfig,
    plant: DrivePlant,
    controller: Controller<LOOP_CONTROLLER_ORDER>,
    tracker: T,
    /// The reference of the fixed and oracle modes (the tracker's coefficients).
    open_reference: Reference,
    /// The excitation the tracker asks for, and its RBS levels (a narrow band's
    /// level and the samples it has left).
    excitation: ExcitationConfig,
    rbs: Rbs,
    level: f64,
    level_left: u64,
    front_end: FrontEnd,
    u_prev: f64,
    t: u64,
    metrics: Metrics,
}

impl ClosedLoop {
    /// A loop at rest around the tracker `tracker` (used in the adaptive mode; the
    /// others take its reference coefficients only), in float64.
    pub fn new(
        cfg: LoopConfig,
        plant: PlantParams,
        controller: Controller<LOOP_CONTROLLER_ORDER>,
        fe: &FrontEndConfig,
        tracker: TrackerConfig,
        seed: u64,
    ) -> Result<Self, Error> {
        Self::with_precision(cfg, plant, controller, fe, tracker, seed, Precision::F64)
    }

    /// [`ClosedLoop::new`] with the tracker in `precision`. float32 runs in the
    /// adaptive mode only (the others have no tracker), and refuses a lock the
    /// float32 tracker does not run (field `lock`).
    pub fn with_precision(
        cfg: LoopConfig,
        plant: PlantParams,
        controller: Controller<LOOP_CONTROLLER_ORDER>,
        fe: &FrontEndConfig,
        tracker: TrackerConfig,
        seed: u64,
        precision: Precision,
    ) -> Result<Self, Error> {
        cfg.validate()?;
        if tracker.ts != cfg.ts {
            return Err(Error::OutOfRange {
                field: "tracker.ts",
                expected: "equal to the loop's ts",
            });
        }
        let inner = match precision {
            Precision::F64 => {
                let t = Tracker::new(tracker)?;
                Inner::F64(Loop::new(cfg, plant, controller, fe, &tracker, t, seed)?)
            }
            Precision::F32 => {
                if cfg.mode != RefMode::Adaptive {
                    return Err(Error::OutOfRange {
                        field: "precision",
                        expected: "'f64' in the fixed and oracle modes (no tracker runs there)",
                    });
                }
                let t = Tracker32::new(&tracker)?;
                Inner::F32(Loop::new(cfg, plant, controller, fe, &tracker, t, seed)?)
            }
        };
        Ok(Self { inner })
    }

    /// Samples run so far.
    pub fn samples(&self) -> u64 {
        match &self.inner {
            Inner::F64(l) => l.t,
            Inner::F32(l) => l.t,
        }
    }
    /// The figures of merit so far.
    pub fn metrics(&self) -> &Metrics {
        match &self.inner {
            Inner::F64(l) => &l.metrics,
            Inner::F32(l) => &l.metrics,
        }
    }
    /// The tracker inside the loop.
    pub fn tracker(&self) -> LoopTracker<'_> {
        match &self.inner {
            Inner::F64(l) => AnyTracker::F64(&l.tracker),
            Inner::F32(l) => AnyTracker::F32(&l.tracker),
        }
    }
    /// The precision the tracker runs in.
    pub fn precision(&self) -> Precision {
        self.tracker().precision()
    }
    /// The plant inside the loop.
    pub fn plant(&self) -> &DrivePlant {
        match &self.inner {
            Inner::F64(l) => &l.plant,
            Inner::F32(l) => &l.plant,
        }
    }

    /// Moves the plant's instrumentation pole to `kf` (rad/s), e.g. with temperature.
    pub fn set_extra_pole(&mut self, kf: f64) -> Result<(), Error> {
        match &mut self.inner {
            Inner::F64(l) => l.replant(|p| p.set_extra_pole(kf)),
            Inner::F32(l) => l.replant(|p| p.set_extra_pole(kf)),
        }
    }

    /// Moves the plant's damping ratio to `xi` and its static gain to `k` (V/V), the
    /// resonance kept, e.g. with temperature. A refused value changes nothing.
    pub fn set_damping_gain(&mut self, xi: f64, k: f64) -> Result<(), Error> {
        match &mut self.inner {
            Inner::F64(l) => l.replant(|p| p.set_damping_gain(xi, k)),
            Inner::F32(l) => l.replant(|p| p.set_damping_gain(xi, k)),
        }
    }

    /// Sets the front end's delay and feedthrough ([`Coupling`]), e.g. with
    /// temperature. A refused value changes nothing.
    pub fn set_coupling(&mut self, coupling: Coupling) -> Result<(), Error> {
        match &mut self.inner {
            Inner::F64(l) => l.front_end.set_coupling(coupling, &l.plant),
            Inner::F32(l) => l.front_end.set_coupling(coupling, &l.plant),
        }
    }

    /// The front end's delay and feedthrough in use.
    pub fn coupling(&self) -> Coupling {
        match &self.inner {
            Inner::F64(l) => l.front_end.coupling(),
            Inner::F32(l) => l.front_end.coupling(),
        }
    }

    /// Runs `n` samples with the true resonance `omega_r` (rad/s) held over the
    /// block: the plant is re-discretised if it moved. Writes per-sample traces
    /// when given (each slice at least `n` long).
    pub fn run_block(
        &mut self,
        n: usize,
        omega_r: f64,
        faults: Faults,
        traces: Option<Traces<'_>>,
    ) -> Result<BlockStats, Error> {
        let mut st = match &mut self.inner {
            Inner::F64(l) => l.run_block(n, omega_r, faults, traces)?,
            Inner::F32(l) => l.run_block(n, omega_r, faults, traces)?,
        };
        st.omega_hat = self.tracker().omega_hat_now();
        Ok(st)
    }
}

impl<T: InLoop> Loop<T> {
    fn new(
        cfg: LoopConfig,
        plant: PlantParams,
        controller: Controller<LOOP_CONTROLLER_ORDER>,
        fe: &FrontEndConfig,
        tc: &TrackerConfig,
        tracker: T,
        seed: u64,
    ) -> Result<Self, Error> {
        let rbs = Rbs::new(tc.excitation.amplitude(), seed ^ 0x5eed_0f_2b5);
        let plant = DrivePlant::new(plant, cfg.ts)?;
        let mut front_end = FrontEnd::new(fe, seed);
        front_end.set_coupling(fe.coupling, &plant)?;
        // The spike fault in the bench's units: every 10 ms, 10 A_x (the paper's 625 samples, 5 V).
        front_end.set_spikes(crate::faults::Spikes::of(cfg.ts, tc.reference.amplitude)?);
        Ok(Self {
            cfg,
            plant,
            controller,
            open_reference: Reference::from_config(&tc.reference),
            excitation: tc.excitation,
            tracker,
            rbs,
            level: 0.0,
            level_left: 0,
            front_end,
            u_prev: 0.0,
            t: 0,
            metrics: Metrics::default(),
        })
    }

    /// Changes the plant by `change`, then the front end's delay coefficients with it.
    fn replant(
        &mut self,
        change: impl FnOnce(&mut DrivePlant) -> Result<(), Error>,
    ) -> Result<(), Error> {
        change(&mut self.plant)?;
        self.front_end.replant(&self.plant);
        Ok(())
    }

    /// [`ClosedLoop::run_block`]: the block's checks, then each sample
    /// ([`Loop::sample`]) and its account ([`Loop::account`]).
    #[inline(always)]
    fn run_block(
        &mut self,
        n: usize,
        omega_r: f64,
        faults: Faults,
        mut traces: Option<Traces<'_>>,
    ) -> Result<BlockStats, Error> {
        self.start_block(n, omega_r, &traces)?;
        let mut st = BlockStats {
            u_min: f64::INFINITY,
            u_max: f64::NEG_INFINITY,
            eps_min: f64::INFINITY,
            eps_max: f64::NEG_INFINITY,
            ..BlockStats::default()
        };
        let mut m = self.metrics;
        let u_limit = if faults.saturate {
            0.1 * self.cfg.u_limit
        } else {
            self.cfg.u_limit
        };
        let excite = self.cfg.mode == RefMode::Adaptive && !faults.no_excitation;
        for i in 0..n {
            let s = self.sample(omega_r, faults, u_limit, excite, &mut m);
            self.account(&s, omega_r, &mut st, &mut m);
            if let Some(tr) = traces.as_mut() {
                tr.u[i] = s.u;
                tr.x[i] = s.x;
                tr.x_ref[i] = s.x_ref;
                tr.omega_ref[i] = s.omega;
            }
            self.t += 1;
        }
        self.metrics = m;
        Ok(st)
    }

    /// Refuses a block that cannot run (a resonance not finite, traces shorter than
    /// `n`) and moves the plant to `omega_r` (rad/s) if it moved.
    fn start_block(
        &mut self,
        n: usize,
        omega_r: f64,
        traces: &Option<Traces<'_>>,
    ) -> Result<(), Error> {
        finite("omega_r", omega_r)?;
        if let Some(tr) = traces {
            let m =
                tr.u.len()
                    .min(tr.x.len())
                    .min(tr.x_ref.len())
                    .min(tr.omega_ref.len());
            if m < n {
                return Err(Error::Length {
                    field: "traces",
                    expected: n,
                    got: m,
                });
            }
        }
        if omega_r != self.plant.params().omega_r() {
            self.replant(|p| p.set_omega_r(omega_r))?;
        }
        Ok(())
    }

    /// One sample of the loop: the measurement, the reference of the mode, the
    /// controller, the excitation (added when `excite`), the rail `u_limit` (V; a
    /// saturated sample counted in `m`), the tracker's second half and the plant's step.
    #[inline(always)]
    fn sample(
        &mut self,
        omega_r: f64,
        faults: Faults,
        u_limit: f64,
        excite: bool,
        m: &mut Metrics,
    ) -> Sample {
        let cfg = self.cfg;
        let adaptive = cfg.mode == RefMode::Adaptive;
        let x = self.front_end.sense(&self.plant, self.t, faults);
        // The tracker's sample in two halves: the reference now, the estimator
        // once u is known (Tracker::observe).
        let (x_ref, omega) = match cfg.mode {
            RefMode::Adaptive => self.tracker.reference_next(),
            RefMode::Fixed => (
                self.open_reference.next(cfg.omega_nominal, cfg.ts),
                cfg.omega_nominal,
            ),
            RefMode::Oracle => (self.open_reference.next(omega_r, cfg.ts), omega_r),
        };
        let e = x_ref - x;
        let mut u = self.controller.step_finite(e);
        if adaptive {
            // The sequence runs on when switched off, so a fault does not shift it.
            let r = self.excitation_next();
            if excite {
                u += r;
            }
        }
        if u > u_limit {
            u = u_limit;
            m.saturated += 1;
        } else if u < -u_limit {
            u = -u_limit;
            m.saturated += 1;
        }
        if adaptive {
            self.tracker.observe(self.u_prev, x, x_ref);
        }
        self.front_end.push(&self.plant, u);
        self.plant.advance(u);
        self.u_prev = u;
        Sample {
            u,
            e,
            x,
            x_ref,
            omega,
        }
    }

    /// The excitation's next value r(t), V (drawn whether or not it is added).
    #[inline(always)]
    fn excitation_next(&mut self) -> f64 {
        match self.excitation {
            ExcitationConfig::None => 0.0,
            ExcitationConfig::Rbs(_) => self.rbs.next(),
            ExcitationConfig::NarrowBand(_, hold) => {
                if self.level_left == 0 {
                    self.level = self.rbs.next();
                    self.level_left = hold;
                }
                self.level_left -= 1;
                self.level * crate::trig::sincos(self.tracker.phase()).1
            }
        }
    }

    /// A sample into the block's stats `st` and the run's metrics `m` (the peaks from
    /// `peaks_from`, the frequency error against `omega_r` from `omega_err_from`).
    #[inline(always)]
    fn account(&self, s: &Sample, omega_r: f64, st: &mut BlockStats, m: &mut Metrics) {
        st.u_min = st.u_min.min(s.u);
        st.u_max = st.u_max.max(s.u);
        st.eps_min = st.eps_min.min(s.e);
        st.eps_max = st.eps_max.max(s.e);
        if self.t >= self.cfg.peaks_from {
            m.u_peak = m.u_peak.max(s.u.abs());
            m.eps_peak = m.eps_peak.max(s.e.abs());
        }
        if self.t >= self.cfg.omega_err_from {
            let d = s.omega - omega_r;
            m.omega_err_peak = m.omega_err_peak.max(d.abs());
            m.omega_err_sumsq += d * d;
            m.omega_err_count += 1;
        }
        st.omega_ref = s.omega;
    }
}
