//! The bench's noise model v_x(t) = low-frequency part + white floor, and its
//! deterministic random source (xoshiro256++ seeded by SplitMix64, normal numbers
//! by Marsaglia and Tsang's ziggurat).
//!
//! - Low-frequency part: white Gaussian noise through a second-order low-pass
//!   (coefficients chosen by the caller, by default a Butterworth at 100 rad/s)
//!   scaled so its stationary standard deviation is σ_lf (the paper: 0.0027 V with
//!   content in [0, 100] rad/s).
//! - Floor: white Gaussian noise of rms σ_floor (V), the read-out's broadband floor.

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
}

/// Layers of the ziggurat.
const ZIG_LAYERS: usize = 256;
/// Where the tail begins, for 256 layers (Marsaglia and Tsang 2000).
pub const ZIG_R: f64 = 3.654_152_885_361_008_8;
/// The area of every layer, for 256 layers.
const ZIG_V: f64 = 4.928_673_233_99e-3;

#[inline]
fn gauss(x: f64) -> f64 {
    libm::exp(-0.5 * x * x)
}

/// Standard normal numbers by the ziggurat of Marsaglia and Tsang (2000), 256 layers.
///
/// About 99 % of draws cost one 64-bit word, a table look-up, a multiplication and a
/// comparison (the low 8 bits pick the layer, the top 52 the abscissa); the rest
/// fall back to an exact rejection test on the layer's wedge or to the tail
/// |x| > [`ZIG_R`] by Marsaglia's exponential method. The tables are computed from
/// R and V at construction (4 KiB), not stored as literals.
#[derive(Clone, Debug, PartialEq)]
pub struct Ziggurat {
    /// Layer edges: x[0] = V/f(R) (the base strip), x[1] = R, …, x[256] = 0.
    x: [f64; ZIG_LAYERS + 1],
    /// f(x[i]) = exp(−x[i]²/2).
    f: [f64; ZIG_LAYERS + 1],
}

impl Default for Ziggurat {
    fn default() -> Self {
        Self::new()
    }
}

impl Ziggurat {
    /// The tables for 256 layers.
    pub fn new() -> Self {
        let mut x = [0.0; ZIG_LAYERS + 1];
        x[0] = ZIG_V / gauss(ZIG_R);
        x[1] = ZIG_R;
        for i in 1..ZIG_LAYERS - 1 {
            // Each layer's rectangle x[i] (f(x[i+1]) − f(x[i])) has area V.
            x[i + 1] = libm::sqrt(-2.0 * libm::log(ZIG_V / x[i] + gauss(x[i])));
        }
        x[ZIG_LAYERS] = 0.0;
        let mut f = [0.0; ZIG_LAYERS + 1];
        for i in 0..=ZIG_LAYERS {
            f[i] = gauss(x[i]);
        }
        Self { x, f }
    }

    /// One standard normal number drawn from `rng`.
    #[inline(always)]
    pub fn sample(&self, rng: &mut Xoshiro256) -> f64 {
        let bits = rng.next_u64();
        let i = (bits & 0xff) as usize;
        // The top 52 bits as the mantissa of a number in [2, 4), shifted to [−1, 1).
        let u = f64::from_bits((bits >> 12) | 0x4000_0000_0000_0000) - 3.0;
        let x = u * self.x[i];
        if x.abs() < self.x[i + 1] {
            return x; // inside the next layer's rectangle: accepted outright
        }
        self.sample_slow(rng, i, u, x)
    }

    /// The draws the rectangles do not accept: the tail, or the wedge's exact test
    /// (then a fresh draw if it rejects).
    #[cold]
    #[inline(never)]
    fn sample_slow(&self, rng: &mut Xoshiro256, mut i: usize, mut u: f64, mut x: f64) -> f64 {
        loop {
            if i == 0 {
                return Self::tail(rng, u);
            }
            // The wedge between the layer's rectangle and the curve: exact test.
            let y = self.f[i] + (self.f[i + 1] - self.f[i]) * rng.uniform_open0();
            if y < gauss(x) {
                return x;
            }
            let bits = rng.next_u64();
            i = (bits & 0xff) as usize;
            u = f64::from_bits((bits >> 12) | 0x4000_0000_0000_0000) - 3.0;
            x = u * self.x[i];
            if x.abs() < self.x[i + 1] {
                return x;
            }
        }
    }

    #[cold]
    fn tail(rng: &mut Xoshiro256, u: f64) -> f64 {
        loop {
            let x = libm::log(rng.uniform_open0()) / ZIG_R;
            let y = libm::log(rng.uniform_open0());
            if -2.0 * y >= x * x {
                return if u < 0.0 { x - ZIG_R } else { ZIG_R - x };
            }
        }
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
    normal: Ziggurat,
    lp: Biquad,
    gain: f64,
    floor: f64,
}

impl Noise {
    /// The noise source for `seed`, its low-pass already warmed up.
    pub fn new(cfg: &NoiseConfig, seed: u64) -> Self {
        let mut n = Self {
            rng: Xoshiro256::new(seed),
            normal: Ziggurat::new(),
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
        let w1 = self.normal.sample(&mut self.rng);
        let w2 = self.normal.sample(&mut self.rng);
        self.gain * self.lp.step(w1) + self.floor * w2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ziggurat_tables_are_consistent() {
        let z = Ziggurat::new();
        // The top layer, computed by the recursion's last step, also has area V.
        let top = z.x[ZIG_LAYERS - 1] * (1.0 - z.f[ZIG_LAYERS - 1]);
        assert!((top / ZIG_V - 1.0).abs() < 1e-6, "top layer area {top:e}");
        // The base strip: the rectangle R f(R) plus the tail ∫_R^∞ f = V.
        let tail =
            libm::sqrt(core::f64::consts::PI / 2.0) * libm::erfc(ZIG_R / core::f64::consts::SQRT_2);
        assert!(((ZIG_R * gauss(ZIG_R) + tail) / ZIG_V - 1.0).abs() < 1e-9);
        assert!(z.x.windows(2).skip(1).all(|w| w[0] > w[1]));
    }

    #[test]
    fn ziggurat_draws_are_standard_normal() {
        let z = Ziggurat::new();
        let mut rng = Xoshiro256::new(7);
        let n = 2_000_000;
        let mut v: Vec<f64> = (0..n).map(|_| z.sample(&mut rng)).collect();
        let nf = n as f64;
        let mean = v.iter().sum::<f64>() / nf;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / nf;
        let m4 = v.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / nf;
        assert!(mean.abs() < 5.0 / libm::sqrt(nf), "mean {mean}");
        assert!(
            (var - 1.0).abs() < 5.0 * libm::sqrt(2.0 / nf),
            "variance {var}"
        );
        assert!(
            (m4 - 3.0).abs() < 5.0 * libm::sqrt(96.0 / nf),
            "fourth moment {m4}"
        );
        // The tail beyond R holds its share 2(1 − Φ(R)) = erfc(R/√2).
        let p = libm::erfc(ZIG_R / core::f64::consts::SQRT_2);
        let beyond = v.iter().filter(|x| x.abs() > ZIG_R).count() as f64;
        assert!(
            (beyond - nf * p).abs() < 5.0 * libm::sqrt(nf * p),
            "{beyond} beyond R, expected {}",
            nf * p
        );
        // Kolmogorov-Smirnov against Φ (1 % critical value 1.63/√n).
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let mut d = 0.0f64;
        for (k, x) in v.iter().enumerate() {
            let cdf = 0.5 * libm::erfc(-x / core::f64::consts::SQRT_2);
            d = d
                .max((cdf - k as f64 / nf).abs())
                .max(((k + 1) as f64 / nf - cdf).abs());
        }
        assert!(d < 1.63 / libm::sqrt(nf), "KS distance {d:e}");
    }

    #[test]
    fn same_seed_same_noise() {
        let cfg = NoiseConfig {
            lp_b: [0.1, 0.2, 0.1],
            lp_a: [-0.5, 0.1],
            lp_gain: 1.0,
            floor_rms: 0.5,
            warmup: 10,
        };
        let (mut a, mut b, mut c) = (
            Noise::new(&cfg, 3),
            Noise::new(&cfg, 3),
            Noise::new(&cfg, 4),
        );
        let (va, vb, vc): (Vec<f64>, Vec<f64>, Vec<f64>) = (
            (0..100).map(|_| a.next()).collect(),
            (0..100).map(|_| b.next()).collect(),
            (0..100).map(|_| c.next()).collect(),
        );
        assert_eq!(va, vb);
        assert_ne!(va, vc);
    }
}
