"""The bench's noise model v_x(t) (drawn in the Rust core, configured here).

v_x = low-frequency part + white floor:

- low-frequency part: standard deviation 0.0027 V with its content in
  [0, 100] rad/s (the paper's identification result): unit white Gaussian
  noise through a second-order Butterworth low-pass with cut-off 100 rad/s,
  scaled to the stationary standard deviation ``sigma_lf``;
- floor: white Gaussian noise of rms ``floor`` V (default 1e-4 V), the
  broadband floor any real read-out has. Without it a band-pass around the
  resonance would see noise-free data.

Both are seeded; the same seed gives the same bits.

For a device other than the paper's (``NoiseModel.for_device``) the floor is the
device file's ``noise_floor`` (V rms) and the low-frequency part keeps its place
relative to the device: its standard deviation the same fraction of the drive
amplitude A_x (0.0027 V of 0.5 V, the paper's signal-to-noise ratio) and its
cut-off the same fraction of the resonance (100 rad/s of 72788.73 rad/s, where
the controller's weights put it: they are written in units of the resonance).
For the paper's device both ratios are 1 and the model is ``NoiseModel()``, to the bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _core
from .plant import TS


@dataclass(frozen=True)
class NoiseModel:
    """sigma_lf: V (std of the low-frequency part); band: rad/s (its cut-off);
    floor: V rms (the white floor)."""

    sigma_lf: float = 0.0027
    band: float = 100.0
    floor: float = 1e-4

    def __post_init__(self):
        for name in ("sigma_lf", "band", "floor"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"noise {name}: must be finite and >= 0, got {v!r}")
        if self.band <= 0:
            raise ValueError(f"noise band: must be > 0 rad/s, got {self.band!r}")

    @classmethod
    def for_device(cls, device, floor: float | None = None) -> "NoiseModel":
        """The bench's noise for ``device`` (``resotrack.device.Device``): the white floor
        ``floor`` V rms (default the device file's ``noise_floor``), the low-frequency
        part scaled to the device (the module's notes). Refuses a device that states no
        floor when none is given, naming ``noise_floor``."""
        from .device import NOMINAL_DEVICE

        if floor is None:
            floor = device.noise_floor
        if floor is None:
            raise ValueError(f"noise_floor: the device {device.name!r} states none (docs/device-file.md); give the "
                             f"read-out's white floor, V rms (--noise-floor V)")
        paper = cls()
        return cls(sigma_lf=paper.sigma_lf * (device.drive_amplitude / NOMINAL_DEVICE.drive_amplitude),
                   band=paper.band * (device.resonance / NOMINAL_DEVICE.resonance), floor=floor)

    def core_args(self, ts: float = TS) -> dict:
        """Keyword arguments of the core's noise source (filter, gain, warm-up) at ``ts`` s;
        refuses a cut-off at or above Nyquist, pi / ts."""
        if self.band >= np.pi / ts:
            raise ValueError(f"noise band: must be below Nyquist, pi/Ts = {np.pi / ts:.6g} rad/s, got {self.band!r}")
        from scipy import signal  # here, not at import: `resotrack track` needs no scipy (docs/cli-timings.md)

        b, a = signal.butter(2, self.band / (2 * np.pi), fs=1.0 / ts)
        b, a = b / a[0], a / a[0]
        h = signal.lfilter(b, a, np.r_[1.0, np.zeros(int(40 / (self.band * ts)))])
        gain = self.sigma_lf / np.sqrt(np.sum(h**2))
        return {
            "lp_b": [float(v) for v in b],
            "lp_a": [float(a[1]), float(a[2])],
            "lp_gain": float(gain),
            "floor_rms": float(self.floor),
            "warmup": int(20 / (self.band * ts)),
        }

    def sample(self, n: int, seed: int, ts: float = TS) -> np.ndarray:
        """The first n samples (V) the closed loop draws for ``seed``."""
        return _core.noise_sequence(n, seed, **self.core_args(ts))
