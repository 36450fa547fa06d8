//! The bench's front end: what lies between the resonator and the ADC, the one place
//! where the measured x(t) is formed from the plant's output, in this order:
//!
//! 1. the instrumentation: the read-out pole k_f, which stays inside the plant's
//!    exact discretisation ([`DrivePlant::output`](crate::plant::DrivePlant::output)
//!    is its output y(t));
//! 2. the front-end delay d (a charge amplifier's and ADC's group delay, any fraction
//!    of a sample) and the capacitive feedthrough D (u coupled straight into x): the
//!    signal entering the noise stage is y(t − d) + D u_h(t − d), where u_h is the
//!    DAC's held u ([`Coupling`]). The delayed output is exact, not interpolated: the
//!    plant's state s(k) and u(k) of the last [`MAX_DELAY_SAMPLES`] samples are kept,
//!    and y(kTs + τ) = c(τ)·s(k) + g(τ) u(k) is the plant's own zero-order-hold
//!    response over the fraction τ of a sample ([`DrivePlant::intersample`]); an
//!    all-pass (Thiran) or Lagrange FIR would add a magnitude or phase error of its own
//!    at 0.19 of the sample rate, which is the size of what the bench measures.
//!    Idle (d = 0, D = 0) x(t) is y(t) to the bit;
//! 3. the read-out noise v_x(t) ([`noise`](crate::noise)): x = y + v_x;
//! 4. the sensor faults of a block ([`Faults`]): dropout (x reads 0), freeze (x holds
//!    its last value), spikes ([`Spikes`]: ±10 A_x every 10 ms, alternating; the paper's
//!    ±[`SPIKE_V`] every [`SPIKE_PERIOD`] samples).
//!
//! Every loop that simulates a measurement calls [`FrontEnd::measure`] once per
//! sample: the core's [`ClosedLoop`](crate::closed_loop::ClosedLoop), the C ABI's
//! `loop32` example and the float32 loop test. A new non-ideality (a delay, a
//! feedthrough from u) is one more stage here: its state a field of [`FrontEnd`],
//! its setting a field of [`FrontEndConfig`] whose [`FrontEndConfig::new`] value
//! leaves x unchanged, its line in [`FrontEnd::measure`] at its place in the chain.

use crate::error::{finite, Error};
use crate::faults::{Faults, Spikes};
#[cfg(test)]
use crate::faults::{SPIKE_PERIOD, SPIKE_V};
use crate::noise::{Noise, NoiseConfig};
use crate::plant::DrivePlant;

/// The longest front-end delay the bench holds, samples (256 µs at 62.5 kHz).
pub const MAX_DELAY_SAMPLES: usize = 16;

/// The delay and feedthrough stage's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coupling {
    /// The front-end delay d, s, in [0, [`MAX_DELAY_SAMPLES`] Ts].
    pub delay_s: f64,
    /// The direct coupling D from u to x, V/V (signed).
    pub feedthrough: f64,
}

impl Coupling {
    /// No delay, no feedthrough: x(t) is y(t) to the bit.
    pub const IDLE: Self = Self {
        delay_s: 0.0,
        feedthrough: 0.0,
    };

    /// Refuses a delay outside [0, [`MAX_DELAY_SAMPLES`] `ts`] or a non-finite value,
    /// naming the field.
    pub fn validate(&self, ts: f64) -> Result<(), Error> {
        let d = finite("delay_s", self.delay_s)?;
        if !(d >= 0.0 && d <= MAX_DELAY_SAMPLES as f64 * ts) {
            return Err(Error::OutOfRange {
                field: "delay_s",
                expected: "in [0, 16 samples] (MAX_DELAY_SAMPLES)",
            });
        }
        finite("feedthrough", self.feedthrough)?;
        Ok(())
    }

    /// Whether the stage does anything.
    pub fn is_idle(&self) -> bool {
        self.delay_s == 0.0 && self.feedthrough == 0.0
    }
}

/// The delay line: the plant's state and u of the last samples, and the coefficients
/// of the delayed output.
#[derive(Clone, Debug)]
struct DelayLine {
    /// (s1, s2, s3, u) of samples t−1, t−2, … (index 0 the newest), a ring.
    hist: [[f64; 4]; MAX_DELAY_SAMPLES + 1],
    /// Where index 0 is in `hist`.
    head: usize,
    /// Whole samples of delay m (d = (m + φ) Ts, 0 ≤ φ < 1).
    whole: usize,
    /// φ > 0: the output between samples t−m−1 and t−m.
    fractional: bool,
    /// c(τ) and g(τ) at τ = (1 − φ) Ts.
    c: [f64; 3],
    g: f64,
}

impl DelayLine {
    #[inline(always)]
    fn at(&self, back: usize) -> &[f64; 4] {
        &self.hist[(self.head + back) % (MAX_DELAY_SAMPLES + 1)]
    }
}

/// The front end's settings: one field per stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrontEndConfig {
    /// The read-out noise v_x.
    pub noise: NoiseConfig,
    /// The delay and the feedthrough ([`Coupling::IDLE`]: none).
    pub coupling: Coupling,
}

impl FrontEndConfig {
    /// The front end with the noise `noise` and every other stage idle (x = y + v_x
    /// outside faults): a stage added later keeps this value's x unchanged.
    pub const fn new(noise: NoiseConfig) -> Self {
        Self {
            noise,
            coupling: Coupling::IDLE,
        }
    }
}

/// The front end's state: the noise source and the faults' memory.
#[derive(Clone, Debug)]
pub struct FrontEnd {
    noise: Noise,
    /// The last x formed (what a freeze holds), V.
    x_last: f64,
    /// The sign of the next spike.
    spike_sign: f64,
    /// The spike fault's period and amplitude.
    spikes: Spikes,
    /// The delay and feedthrough stage's settings.
    coupling: Coupling,
    /// Its memory (used when the stage is not idle).
    line: DelayLine,
}

impl FrontEnd {
    /// The front end at rest, its noise seeded with `seed` (its low-pass warmed up).
    pub fn new(cfg: &FrontEndConfig, seed: u64) -> Self {
        Self {
            noise: Noise::new(&cfg.noise, seed),
            x_last: 0.0,
            spike_sign: 1.0,
            spikes: Spikes::PAPER,
            coupling: Coupling::IDLE,
            line: DelayLine {
                hist: [[0.0; 4]; MAX_DELAY_SAMPLES + 1],
                head: 0,
                whole: 0,
                fractional: false,
                c: [0.0; 3],
                g: 0.0,
            },
        }
    }

    /// The delay and feedthrough in use.
    pub fn coupling(&self) -> Coupling {
        self.coupling
    }

    /// Sets the spike fault's period and amplitude (a new front end has the paper's,
    /// [`Spikes::PAPER`]; the closed loop sets its bench's, [`Spikes::of`]).
    pub fn set_spikes(&mut self, spikes: Spikes) {
        self.spikes = spikes;
    }

    /// Sets the delay and the feedthrough for `plant` (its coefficients are the
    /// plant's: call again when the plant moves). A refused setting changes nothing.
    pub fn set_coupling(&mut self, coupling: Coupling, plant: &DrivePlant) -> Result<(), Error> {
        let ts = plant.ts();
        coupling.validate(ts)?;
        let samples = coupling.delay_s / ts;
        let mut whole = libm::floor(samples);
        let mut phi = samples - whole;
        // A delay within 1e-9 of a whole number of samples is that number.
        if phi > 1.0 - 1e-9 {
            whole += 1.0;
            phi = 0.0;
        } else if phi < 1e-9 {
            phi = 0.0;
        }
        let whole = (whole as usize).min(MAX_DELAY_SAMPLES);
        let (c, g) = if phi > 0.0 {
            plant.intersample((1.0 - phi) * ts)
        } else {
            ([0.0, 0.0, 1.0], 0.0)
        };
        self.coupling = coupling;
        self.line.whole = whole;
        self.line.fractional = phi > 0.0 && whole < MAX_DELAY_SAMPLES;
        self.line.c = c;
        self.line.g = g;
        Ok(())
    }

    /// Re-reads the delay's coefficients from `plant` (after it moved).
    pub fn replant(&mut self, plant: &DrivePlant) {
        if !self.coupling.is_idle() {
            // The setting was accepted for this ts: it is accepted again.
            let _ = self.set_coupling(self.coupling, plant);
        }
    }

    /// The signal entering the noise stage at sample `t`: y(t − d) + D u_h(t − d)
    /// from the plant's output now and the delay line (the plant's own y(t) when the
    /// stage is idle).
    #[inline(always)]
    pub fn coupled_output(&self, plant: &DrivePlant) -> f64 {
        if self.coupling.is_idle() {
            return plant.output();
        }
        let l = &self.line;
        let y = if l.fractional {
            let h = l.at(l.whole);
            l.c[0] * h[0] + l.c[1] * h[1] + l.c[2] * h[2] + l.g * h[3]
        } else if l.whole == 0 {
            plant.output()
        } else {
            l.at(l.whole - 1)[2]
        };
        // The DAC's u held at t − d: u(t − m − 1).
        y + self.coupling.feedthrough * l.at(l.whole.min(MAX_DELAY_SAMPLES))[3]
    }

    /// Stores the plant's state s(t) and the u(t) about to be applied (before the
    /// plant advances); nothing to do when the stage is idle.
    #[inline(always)]
    pub fn push(&mut self, plant: &DrivePlant, u: f64) {
        if self.coupling.is_idle() {
            return;
        }
        let s = plant.state();
        self.line.head = (self.line.head + MAX_DELAY_SAMPLES) % (MAX_DELAY_SAMPLES + 1);
        self.line.hist[self.line.head] = [s[0], s[1], s[2], u];
    }

    /// [`FrontEnd::measure`] of [`FrontEnd::coupled_output`]: the measured x(t).
    #[inline(always)]
    pub fn sense(&mut self, plant: &DrivePlant, t: u64, faults: Faults) -> f64 {
        let y = self.coupled_output(plant);
        self.measure(y, t, faults)
    }

    /// The measured x(t) (V) from the plant's output `y` (V) at sample `t`, under the
    /// block's `faults` (only the sensor's are read: dropout, freeze, spike). Draws
    /// one noise sample whatever the faults, so a fault does not shift the noise.
    #[inline(always)]
    pub fn measure(&mut self, y: f64, t: u64, faults: Faults) -> f64 {
        let mut x = y + self.noise.next();
        if faults.dropout {
            x = 0.0;
        } else if faults.freeze {
            x = self.x_last;
        }
        if faults.spike && t % self.spikes.period == 0 {
            x += self.spike_sign * self.spikes.amplitude;
            self.spike_sign = -self.spike_sign;
        }
        self.x_last = x;
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOISE: NoiseConfig = NoiseConfig {
        lp_b: [1e-6, 2e-6, 1e-6],
        lp_a: [-1.99, 0.99],
        lp_gain: 0.1,
        floor_rms: 1e-4,
        warmup: 10,
    };

    #[test]
    fn without_faults_x_is_y_plus_the_noise() {
        let mut fe = FrontEnd::new(&FrontEndConfig::new(NOISE), 3);
        let mut v = Noise::new(&NOISE, 3);
        for t in 0..2000 {
            let y = 0.5 * (t as f64 * 0.01).sin();
            assert_eq!(fe.measure(y, t, Faults::NONE), y + v.next());
        }
    }

    const QUIET: NoiseConfig = NoiseConfig {
        lp_b: [0.0, 0.0, 0.0],
        lp_a: [0.0, 0.0],
        lp_gain: 0.0,
        floor_rms: 0.0,
        warmup: 0,
    };

    /// x of a plant at `ts` under the front end with `coupling`, for the input sequence `u`.
    fn run(coupling: Coupling, ts: f64, u: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let plant0 = DrivePlant::new(crate::plant::PlantParams::PAPER, ts).unwrap();
        let mut plant = plant0.clone();
        let mut fe = FrontEnd::new(&FrontEndConfig::new(QUIET), 1);
        fe.set_coupling(coupling, &plant).unwrap();
        let (mut xs, mut ys) = (Vec::new(), Vec::new());
        for (t, &ut) in u.iter().enumerate() {
            xs.push(fe.sense(&plant, t as u64, Faults::NONE));
            ys.push(plant.output());
            fe.push(&plant, ut);
            plant.advance(ut);
        }
        (xs, ys)
    }

    fn input(n: usize) -> Vec<f64> {
        (0..n)
            .map(|t| (t as f64 * 1.164).sin() + 0.3 * ((t * 7919) % 13) as f64 / 13.0)
            .collect()
    }

    #[test]
    fn an_idle_stage_leaves_x_the_plants_output_to_the_bit() {
        let (x, y) = run(Coupling::IDLE, crate::TS, &input(500));
        assert_eq!(x, y);
    }

    #[test]
    fn a_whole_sample_delay_is_the_output_m_samples_back_and_feedthrough_adds_d_u() {
        let u = input(400);
        let (x, y) = run(
            Coupling {
                delay_s: 3.0 * crate::TS,
                feedthrough: 0.25,
            },
            crate::TS,
            &u,
        );
        for t in 4..u.len() {
            assert_eq!(x[t], y[t - 3] + 0.25 * u[t - 4]);
        }
        assert_eq!(x[2], 0.0); // the plant at rest before the delay line fills
    }

    #[test]
    fn a_fractional_delay_is_the_plant_between_samples_exactly() {
        // The oracle: the same plant sampled twice as fast, each u held for two of its
        // samples; half a sample of delay is its odd samples, a quarter its samples at
        // a quarter rate (four times as fast).
        let ts = crate::TS;
        let u = input(300);
        for (k, frac) in [(2usize, 0.5), (4, 0.25), (4, 1.75)] {
            let fine: Vec<f64> = u.iter().flat_map(|&v| core::iter::repeat_n(v, k)).collect();
            let (_, yf) = run(Coupling::IDLE, ts / k as f64, &fine);
            let (x, _) = run(
                Coupling {
                    delay_s: frac * ts,
                    feedthrough: 0.0,
                },
                ts,
                &u,
            );
            let back = (frac * k as f64).round() as usize;
            for t in 3..u.len() {
                let want = yf[k * t - back];
                assert!(
                    (x[t] - want).abs() <= 1e-9 * want.abs().max(1e-6),
                    "delay {frac} Ts, t {t}: {} against {want}",
                    x[t]
                );
            }
        }
    }

    #[test]
    fn a_refused_coupling_changes_nothing() {
        let plant = DrivePlant::new(crate::plant::PlantParams::PAPER, crate::TS).unwrap();
        let mut fe = FrontEnd::new(&FrontEndConfig::new(QUIET), 1);
        let ok = Coupling {
            delay_s: 1e-6,
            feedthrough: 0.1,
        };
        fe.set_coupling(ok, &plant).unwrap();
        for bad in [
            Coupling {
                delay_s: -1e-9,
                feedthrough: 0.0,
            },
            Coupling {
                delay_s: 17.0 * crate::TS,
                feedthrough: 0.0,
            },
            Coupling {
                delay_s: 0.0,
                feedthrough: f64::NAN,
            },
        ] {
            assert!(fe.set_coupling(bad, &plant).is_err());
            assert_eq!(fe.coupling(), ok);
        }
    }

    #[test]
    fn faults_act_on_x_and_keep_the_noise_in_step() {
        let cfg = FrontEndConfig::new(NOISE);
        let (mut fe, mut v) = (FrontEnd::new(&cfg, 5), Noise::new(&NOISE, 5));
        let x0 = fe.measure(0.3, 1, Faults::NONE);
        assert_eq!(x0, 0.3 + v.next());
        let drop = Faults::from_bits(1);
        assert_eq!(fe.measure(0.3, 2, drop), 0.0);
        v.next();
        let freeze = Faults::from_bits(2);
        assert_eq!(fe.measure(0.7, 3, freeze), 0.0); // holds the dropout's 0
        v.next();
        let spike = Faults::from_bits(4);
        // Spikes on multiples of the period only, alternating in sign.
        let a = fe.measure(0.1, SPIKE_PERIOD, spike);
        assert_eq!(a, 0.1 + v.next() + SPIKE_V);
        let b = fe.measure(0.1, SPIKE_PERIOD + 1, spike);
        assert_eq!(b, 0.1 + v.next());
        let c = fe.measure(0.1, 2 * SPIKE_PERIOD, spike);
        assert_eq!(c, 0.1 + v.next() - SPIKE_V);
        // Back without faults: x = y + v again.
        assert_eq!(fe.measure(0.2, 9, Faults::NONE), 0.2 + v.next());
    }
}
