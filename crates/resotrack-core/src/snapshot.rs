//! Snapshots: an object's whole state as a sequence of 64-bit words, from which
//! [`Reader`] rebuilds an object that continues bit for bit (the Python layer
//! pickles them). A snapshot starts with a tag naming its type and layout; a
//! snapshot of another type or layout, or one cut short, is refused with
//! [`Error::OutOfRange`] naming `state`, and every restored configuration is
//! validated as a new one would be.
//!
//! Writing goes to any `FnMut(u64)` (no allocation, so the core stays `no_std`).

use crate::error::Error;

/// The error of a snapshot that cannot be read.
pub const BAD_SNAPSHOT: Error = Error::OutOfRange {
    field: "state",
    expected: "a snapshot of this object's type and layout (from the same resotrack version)",
};

/// Reads the words of a snapshot in order.
#[derive(Debug)]
pub struct Reader<'a> {
    words: &'a [u64],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// A reader at the first word of `words`.
    pub fn new(words: &'a [u64]) -> Self {
        Self { words, pos: 0 }
    }
    /// The next word.
    pub fn word(&mut self) -> Result<u64, Error> {
        let w = *self.words.get(self.pos).ok_or(BAD_SNAPSHOT)?;
        self.pos += 1;
        Ok(w)
    }
    /// The next word as an f64 (its bits).
    pub fn f64(&mut self) -> Result<f64, Error> {
        Ok(f64::from_bits(self.word()?))
    }
    /// The next word as a bool (0 or 1).
    pub fn bool(&mut self) -> Result<bool, Error> {
        match self.word()? {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(BAD_SNAPSHOT),
        }
    }
    /// An optional f64: a presence word, then the value (0 if absent).
    pub fn opt_f64(&mut self) -> Result<Option<f64>, Error> {
        let some = self.bool()?;
        let v = self.f64()?;
        Ok(some.then_some(v))
    }
    /// `N` f64 words.
    pub fn f64s<const N: usize>(&mut self) -> Result<[f64; N], Error> {
        let mut out = [0.0; N];
        for v in out.iter_mut() {
            *v = self.f64()?;
        }
        Ok(out)
    }
    /// The next word as a u32 (refused if wider).
    pub fn u32(&mut self) -> Result<u32, Error> {
        u32::try_from(self.word()?).map_err(|_| BAD_SNAPSHOT)
    }
    /// The next word as an f32 (its bits, [`put_f32`]).
    pub fn f32(&mut self) -> Result<f32, Error> {
        Ok(f32::from_bits(self.u32()?))
    }
    /// `N` f32 words.
    pub fn f32s<const N: usize>(&mut self) -> Result<[f32; N], Error> {
        let mut out = [0.0; N];
        for v in out.iter_mut() {
            *v = self.f32()?;
        }
        Ok(out)
    }
    /// Refuses a tag other than `tag` (a snapshot of another type or layout).
    pub fn expect(&mut self, tag: u64) -> Result<(), Error> {
        if self.word()? == tag {
            Ok(())
        } else {
            Err(BAD_SNAPSHOT)
        }
    }
    /// Refuses words left over after the object.
    pub fn finish(&self) -> Result<(), Error> {
        if self.pos == self.words.len() {
            Ok(())
        } else {
            Err(BAD_SNAPSHOT)
        }
    }
}

/// Writes an f64 (its bits).
#[inline]
pub fn put_f64(out: &mut impl FnMut(u64), v: f64) {
    out(v.to_bits())
}

/// Writes an f32 (its bits in the low half of a word).
#[inline]
pub fn put_f32(out: &mut impl FnMut(u64), v: f32) {
    out(v.to_bits() as u64)
}

/// Writes f32 words.
pub fn put_f32s<'a>(out: &mut impl FnMut(u64), vs: impl IntoIterator<Item = &'a f32>) {
    for v in vs {
        out(v.to_bits() as u64)
    }
}

/// Writes f64 words.
pub fn put_f64s<'a>(out: &mut impl FnMut(u64), vs: impl IntoIterator<Item = &'a f64>) {
    for v in vs {
        out(v.to_bits())
    }
}

/// Writes an optional f64 as [`Reader::opt_f64`] reads it.
pub fn put_opt_f64(out: &mut impl FnMut(u64), v: Option<f64>) {
    out(v.is_some() as u64);
    out(v.unwrap_or(0.0).to_bits());
}

/// A tag of eight ASCII bytes (type and layout version), e.g. `tag(b"RPE6 v1 ")`.
pub const fn tag(name: &[u8; 8]) -> u64 {
    u64::from_le_bytes(*name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::Controller;
    use crate::estimator::Estimator;
    use crate::prefilter::butter_bandpass;
    use crate::rbs::Rbs;
    use crate::rpe::{Clip, Gain, Regressor, RpeConfig, StabilityGuard};

    const THETA0: [f64; 6] = [
        -8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714,
    ];

    fn words(save: impl FnOnce(&mut dyn FnMut(u64))) -> [u64; 256] {
        let mut out = [0u64; 256];
        let mut n = 0;
        save(&mut |w| {
            out[n] = w;
            n += 1;
        });
        out[255] = n as u64;
        out
    }

    #[test]
    fn restored_objects_continue_bit_for_bit() {
        let cfg = RpeConfig {
            gain: Gain::Kalman {
                r: 1.0,
                q_b: 1e-12,
                q_f: 1e-9,
            },
            p0: 100.0,
            max_trace: Some(1e4),
            stability_guard: StabilityGuard::Project {
                stability_radius: 0.9999,
            },
            regressor: Regressor::EquationError,
            clip: Some(Clip {
                gate: 3.0,
                scale_time: 100.0,
                sigma0: 1e-3,
            }),
            max_step: Some(0.01),
        };
        let pf = butter_bandpass(72000.0, 73600.0, crate::TS).unwrap();
        let mut e = Estimator::<6>::new(THETA0, cfg, Some(pf)).unwrap();
        let mut k = Controller::<4>::from_tf(&[0.1, 0.2, 0.0], &[1.0, -0.5, 0.1]).unwrap();
        let mut rbs = Rbs::new(0.02, 7);
        for t in 0..500 {
            let u = rbs.next();
            let x = k.step(0.01 * (t as f64 * 0.3).sin()).unwrap();
            let _ = e.step(u, x, t % 7 != 0);
        }
        let we = words(|out| e.save(&mut |w| out(w)));
        let wk = words(|out| k.save(&mut |w| out(w)));
        let wr = words(|out| rbs.save(&mut |w| out(w)));
        let (ne, nk, nr) = (we[255] as usize, wk[255] as usize, wr[255] as usize);
        let mut r = Reader::new(&we[..ne]);
        let mut e2 = Estimator::<6>::restore(&mut r).unwrap();
        r.finish().unwrap();
        let mut r = Reader::new(&wk[..nk]);
        let mut k2 = Controller::<4>::restore(&mut r).unwrap();
        let mut r = Reader::new(&wr[..nr]);
        let mut rbs2 = Rbs::restore(&mut r).unwrap();
        assert_eq!(e2, e);
        assert_eq!(k2, k);
        assert_eq!(rbs2, rbs);
        for t in 0..500 {
            let u = rbs.next();
            assert_eq!(u.to_bits(), rbs2.next().to_bits());
            let x = k.step(0.01 * (t as f64 * 0.7).cos()).unwrap();
            assert_eq!(
                x.to_bits(),
                k2.step(0.01 * (t as f64 * 0.7).cos()).unwrap().to_bits()
            );
            let a = e.step(u, x, true).map(f64::to_bits);
            assert_eq!(a, e2.step(u, x, true).map(f64::to_bits));
        }
        assert_eq!(e2, e);
        // another type's snapshot, a cut one, a controller of another size: refused
        assert_eq!(
            Estimator::<6>::restore(&mut Reader::new(&wk[..nk])),
            Err(BAD_SNAPSHOT)
        );
        assert_eq!(
            Estimator::<6>::restore(&mut Reader::new(&we[..ne - 1])),
            Err(BAD_SNAPSHOT)
        );
        assert_eq!(
            Estimator::<5>::restore(&mut Reader::new(&we[..ne])),
            Err(BAD_SNAPSHOT)
        );
        assert_eq!(
            Controller::<8>::restore(&mut Reader::new(&wk[..nk])),
            Err(BAD_SNAPSHOT)
        );
    }

    #[test]
    fn short_or_long_or_foreign_snapshots_are_refused() {
        let words = [tag(b"ABCDEFGH"), 2, 1.5f64.to_bits()];
        let mut r = Reader::new(&words);
        assert_eq!(r.expect(tag(b"XXXXXXXX")), Err(BAD_SNAPSHOT));
        let mut r = Reader::new(&words);
        r.expect(tag(b"ABCDEFGH")).unwrap();
        assert_eq!(r.bool(), Err(BAD_SNAPSHOT));
        let mut r = Reader::new(&words[..2]);
        r.word().unwrap();
        r.word().unwrap();
        assert_eq!(r.f64(), Err(BAD_SNAPSHOT));
        let mut r = Reader::new(&words);
        r.word().unwrap();
        assert_eq!(r.finish(), Err(BAD_SNAPSHOT));
    }
}
