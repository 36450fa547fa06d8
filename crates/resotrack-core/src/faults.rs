//! The faults the bench injects into a block: the sensor's (dropout, freeze, spikes:
//! applied by the [`front_end`](crate::front_end)) and the actuator's and the
//! excitation's (applied by the [`closed_loop`](crate::closed_loop)), by name and bit.

/// Amplitude of an injected spike, V.
pub const SPIKE_V: f64 = 5.0;
/// Samples between injected spikes (100 Hz at 62.5 kHz).
pub const SPIKE_PERIOD: u64 = 625;

/// Faults injected into one block (section "faults" of the bench).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Faults {
    /// The measured x reads 0.
    pub dropout: bool,
    /// The measured x holds its last value.
    pub freeze: bool,
    /// Isolated outliers of ±5 V on x at 100 Hz.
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
