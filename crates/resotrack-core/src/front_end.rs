//! The bench's front end: what lies between the resonator and the ADC, the one place
//! where the measured x(t) is formed from the plant's output, in this order:
//!
//! 1. the instrumentation: the read-out pole k_f, which stays inside the plant's
//!    exact discretisation ([`DrivePlant::output`](crate::plant::DrivePlant::output)
//!    is its output y(t));
//! 2. the read-out noise v_x(t) ([`noise`](crate::noise)): x = y + v_x;
//! 3. the sensor faults of a block ([`Faults`]): dropout (x reads 0), freeze (x holds
//!    its last value), spikes (±[`SPIKE_V`] every [`SPIKE_PERIOD`] samples, alternating).
//!
//! Every loop that simulates a measurement calls [`FrontEnd::measure`] once per
//! sample: the core's [`ClosedLoop`](crate::closed_loop::ClosedLoop), the C ABI's
//! `loop32` example and the float32 loop test. A new non-ideality (a delay, a
//! feedthrough from u) is one more stage here: its state a field of [`FrontEnd`],
//! its setting a field of [`FrontEndConfig`] whose [`FrontEndConfig::new`] value
//! leaves x unchanged, its line in [`FrontEnd::measure`] at its place in the chain.

use crate::faults::{Faults, SPIKE_PERIOD, SPIKE_V};
use crate::noise::{Noise, NoiseConfig};

/// The front end's settings: one field per stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrontEndConfig {
    /// The read-out noise v_x.
    pub noise: NoiseConfig,
}

impl FrontEndConfig {
    /// The front end with the noise `noise` and every other stage idle (x = y + v_x
    /// outside faults): a stage added later keeps this value's x unchanged.
    pub const fn new(noise: NoiseConfig) -> Self {
        Self { noise }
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
}

impl FrontEnd {
    /// The front end at rest, its noise seeded with `seed` (its low-pass warmed up).
    pub fn new(cfg: &FrontEndConfig, seed: u64) -> Self {
        Self {
            noise: Noise::new(&cfg.noise, seed),
            x_last: 0.0,
            spike_sign: 1.0,
        }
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
        if faults.spike && t % SPIKE_PERIOD == 0 {
            x += self.spike_sign * SPIKE_V;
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
