//! The bench's noise model v_x(t) = low-frequency part + white floor, and its
//! deterministic random source (xoshiro256++ seeded by SplitMix64, Box-Muller).
//!
//! - Low-frequency part: white Gaussian noise through a second-order low-pass
//!   (coefficients chosen by the caller, by default a Butterworth at 100 rad/s)
//!   scaled so its stationary standard deviation is σ_lf (the paper: 0.0027 V with
//!   content in [0, 100] rad/s).
//! - Floor: white Gaussian noise of rms σ_floor (V), the read-out's broadband floor.

use core::f64::consts::PI;

/// SplitMix64: turns any seed into well-mixed 64-bit words.
pub const fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// xoshiro256++ (Blackman and Vigna): fast, 256-bit state, seedable.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Xoshiro256 {
    s: [u64; 4],
}

impl Xoshiro256 {
    /// The generator for `seed` (its state filled by SplitMix64).
    pub const fn new(seed: u64) -> Self {
        let a = splitmix64(seed);
        let b = splitmix64(a);
        let c = splitmix64(b);
        let d = splitmix64(c);
        Self { s: [a, b, c, d] }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let r = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        r
    }

    /// A uniform number in (0, 1].
    #[inline]
    pub fn uniform_open0(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Two independent standard normal numbers (Box-Muller).
    #[inline]
    pub fn normal_pair(&mut self) -> (f64, f64) {
        let u1 = self.uniform_open0();
        let u2 = self.uniform_open0();
        let r = libm::sqrt(-2.0 * libm::log(u1));
        let (s, c) = libm::sincos(2.0 * PI * u2);
        (r * c, r * s)
    }
}

/// A biquad in transposed direct form II: (b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²).
#[derive(Clone, Debug, PartialEq)]
pub struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    z: [f64; 2],
}

impl Biquad {
    /// From numerator b = (b0, b1, b2) and denominator a = (a1, a2) (a0 = 1).
    pub const fn new(b: [f64; 3], a: [f64; 2]) -> Self {
        Self { b, a, z: [0.0; 2] }
    }

    /// One sample.
    #[inline]
    pub fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.z[0];
        self.z[0] = self.b[1] * x - self.a[0] * y + self.z[1];
        self.z[1] = self.b[2] * x - self.a[1] * y;
        y
    }

    /// Zeroes the state.
    pub fn reset(&mut self) {
        self.z = [0.0; 2];
    }
}

/// Parameters of the noise model (all in V).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseConfig {
    /// Low-pass numerator (b0, b1, b2) for the low-frequency part.
    pub lp_b: [f64; 3],
    /// Low-pass denominator (a1, a2).
    pub lp_a: [f64; 2],
    /// Gain that makes the filtered unit white noise have standard deviation σ_lf.
    pub lp_gain: f64,
    /// rms of the white floor σ_floor.
    pub floor_rms: f64,
    /// Samples run at construction so the low-pass starts in its stationary regime.
    pub warmup: u32,
}

/// The noise source v_x(t).
#[derive(Clone, Debug, PartialEq)]
pub struct Noise {
    rng: Xoshiro256,
    lp: Biquad,
    gain: f64,
    floor: f64,
}

impl Noise {
    /// The noise source for `seed`, its low-pass already warmed up.
    pub fn new(cfg: &NoiseConfig, seed: u64) -> Self {
        let mut n = Self {
            rng: Xoshiro256::new(seed),
            lp: Biquad::new(cfg.lp_b, cfg.lp_a),
            gain: cfg.lp_gain,
            floor: cfg.floor_rms,
        };
        for _ in 0..cfg.warmup {
            n.next();
        }
        n
    }

    /// The next noise sample v_x(t) in V.
    #[inline]
    pub fn next(&mut self) -> f64 {
        let (w1, w2) = self.rng.normal_pair();
        self.gain * self.lp.step(w1) + self.floor * w2
    }
}
