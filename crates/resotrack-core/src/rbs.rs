//! The excitation r(t): a maximal-length pseudo-random binary sequence (PRBS-31,
//! x³¹ + x²⁸ + 1, period 2³¹ − 1 samples, 9.5 h at 62.5 kHz) of amplitude ±a.

/// A seedable, deterministic maximal-length RBS.
///
/// ```
/// use resotrack_core::rbs::Rbs;
/// let mut a = Rbs::new(0.02, 7);
/// let mut b = Rbs::new(0.02, 7);
/// for _ in 0..1000 { assert_eq!(a.next(), b.next()); }
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Rbs {
    state: u32,
    amplitude: f64,
}

impl Rbs {
    /// Amplitude `amplitude` in V; any `seed` gives a nonzero 31-bit start state.
    pub const fn new(amplitude: f64, seed: u64) -> Self {
        let mut s = (crate::noise::splitmix64(seed) as u32) & 0x7fff_ffff;
        if s == 0 {
            s = 1;
        }
        Self {
            state: s,
            amplitude,
        }
    }

    /// The next bit as a level of ±amplitude (V).
    #[inline]
    pub fn next(&mut self) -> f64 {
        let s = self.state;
        let bit = ((s >> 30) ^ (s >> 27)) & 1;
        self.state = ((s << 1) | bit) & 0x7fff_ffff;
        let a = self.amplitude;
        if bit == 1 {
            a
        } else {
            -a
        }
    }
}

/// Snapshots ([`crate::snapshot`]): the shift register and the amplitude.
impl Rbs {
    const TAG: u64 = crate::snapshot::tag(b"RBS v1  ");

    /// Writes the state as words; [`Rbs::restore`] reads it back.
    pub fn save(&self, out: &mut impl FnMut(u64)) {
        let Self { state, amplitude } = self;
        out(Self::TAG);
        out(u64::from(*state));
        out(amplitude.to_bits());
    }

    /// The sequence [`Rbs::save`] wrote, continuing where it was; refuses a
    /// snapshot of another type, a register outside 1..2^31 or a bad amplitude.
    pub fn restore(r: &mut crate::snapshot::Reader<'_>) -> Result<Self, crate::Error> {
        use crate::snapshot::BAD_SNAPSHOT;
        r.expect(Self::TAG)?;
        let state = r.word()?;
        if state == 0 || state > 0x7fff_ffff {
            return Err(BAD_SNAPSHOT);
        }
        let amplitude = r.f64()?;
        if !(amplitude.is_finite() && amplitude >= 0.0) {
            return Err(BAD_SNAPSHOT);
        }
        Ok(Self {
            state: state as u32,
            amplitude,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balanced_and_two_valued() {
        let mut r = Rbs::new(0.02, 1);
        let n = 100_000;
        let mut sum = 0.0;
        for _ in 0..n {
            let v = r.next();
            assert!(v == 0.02 || v == -0.02);
            sum += v;
        }
        assert!((sum / n as f64).abs() < 0.02 * 0.02);
    }
}
