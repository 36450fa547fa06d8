//! The faults the bench injects into a block: the sensor's (dropout, freeze, spikes:
//! applied by the [`front_end`](crate::front_end)) and the actuator's and the
//! excitation's (applied by the [`closed_loop`](crate::closed_loop)), by name and bit.

use crate::error::{finite, Error};

/// Amplitude of an injected spike on the paper's bench, V ([`Spikes::PAPER`]).
pub const SPIKE_V: f64 = 5.0;
/// Samples between injected spikes on the paper's bench (100 Hz at 62.5 kHz).
pub const SPIKE_PERIOD: u64 = 625;
/// Time between injected spikes, s (100 Hz: the paper's 625 samples at 62.5 kHz).
pub const SPIKE_PERIOD_S: f64 = 0.01;
/// A spike's amplitude over the reference's amplitude A_x (the paper's 5 V at 0.5 V).
pub const SPIKE_SHARE: f64 = 10.0;

/// The spike fault of a bench: ±`amplitude` V on x every `period` samples, alternating.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spikes {
    /// Samples between spikes (≥ 1).
    pub period: u64,
    /// V.
    pub amplitude: f64,
}

impl Spikes {
    /// The paper's bench: 5 V every 625 samples (`Spikes::of(1.6e-5, 0.5)`).
    pub const PAPER: Self = Self {
        period: SPIKE_PERIOD,
        amplitude: SPIKE_V,
    };

    /// The spikes of a bench sampled every `ts` s with the reference's amplitude
    /// `amplitude` (A_x, V): every [`SPIKE_PERIOD_S`] in samples (rounded), of
    /// [`SPIKE_SHARE`] A_x. Refuses a period below one sample or a non-positive
    /// amplitude, naming the field.
    pub fn of(ts: f64, amplitude: f64) -> Result<Self, Error> {
        let period = crate::tracker::samples("spike_period_s", SPIKE_PERIOD_S, ts)?;
        if period == 0 {
            return Err(Error::OutOfRange {
                field: "spike_period_s",
                expected: ">= 1 sample",
            });
        }
        if !(finite("amplitude", amplitude)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "amplitude",
                expected: "> 0 V",
            });
        }
        Ok(Self {
            period,
            amplitude: SPIKE_SHARE * amplitude,
        })
    }
}

/// Faults injected into one block (section "faults" of the bench).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Faults {
    /// The measured x reads 0.
    pub dropout: bool,
    /// The measured x holds its last value.
    pub freeze: bool,
    /// Isolated outliers on x ([`Spikes`]: ±10 A_x at 100 Hz; the paper's ±5 V).
    pub spike: bool,
    /// The actuator limit drops to a tenth.
    pub saturate: bool,
    /// The RBS excitation is off.
    pub no_excitation: bool,
}

impl Faults {
    /// No fault.
    pub const NONE: Self = Self {
        dropout: false,
        freeze: false,
        spike: false,
        saturate: false,
        no_excitation: false,
    };

    /// The kinds by name with their bits ([`Faults::from_bits`]); a freq-step moves the
    /// plant instead (bit 0).
    pub const KINDS: [(&'static str, u32); 6] = [
        ("dropout", 1),
        ("freeze", 2),
        ("spike", 4),
        ("saturate", 8),
        ("no-excitation", 16),
        ("freq-step", 0),
    ];

    /// The faults of the kind `name` ([`Faults::KINDS`]; `freq-step` is none of
    /// these), None for a name not there.
    pub fn named(name: &str) -> Option<Self> {
        Self::KINDS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|&(_, bits)| Self::from_bits(bits))
    }

    /// From a bit mask: 1 dropout, 2 freeze, 4 spike, 8 saturate, 16 no-excitation.
    pub const fn from_bits(bits: u32) -> Self {
        Self {
            dropout: bits & 1 != 0,
            freeze: bits & 2 != 0,
            spike: bits & 4 != 0,
            saturate: bits & 8 != 0,
            no_excitation: bits & 16 != 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spikes_are_a_time_and_a_share_of_the_drive_the_papers_to_the_bit() {
        assert_eq!(Spikes::of(crate::TS, 0.5), Ok(Spikes::PAPER));
        // lab12k: 160 kHz, A_x 0.5 V; a 0.1 V drive gets 1 V spikes.
        assert_eq!(
            Spikes::of(1.0 / 160e3, 0.1),
            Ok(Spikes {
                period: 1600,
                amplitude: 1.0
            })
        );
        assert!(Spikes::of(0.1, 0.5).is_err()); // a period below one sample
        assert!(Spikes::of(crate::TS, 0.0).is_err());
        assert!(Spikes::of(crate::TS, f64::NAN).is_err());
    }
}
