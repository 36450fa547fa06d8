"""The device under test: the drive mass of eq. (1) and its thermal law, named as
``resotrack simulate``'s options and a sweep's keys (``damping``, ``resonance``,
``temp_coeff``, ``gain``, ``extra_pole``).

The defaults are the paper's device, read from their one home:
``resotrack.plant.NOMINAL`` (xi, k, kf), the core's nominal resonance at 30 °C
(``plant.OMEGA_R_NOMINAL``) and ``thermal.SENSITIVITY``. The device drives a
simulation: the plant and its resonance along the profile, the tracker's starting
model (``theta``), where the reference starts, the fixed loop's frequency, and each
tracker preset's band-pass and window (``TrackerSettings.preset(name, device)``).

The shipped controller was designed and checked for the paper's device over its
operating range (-10..70 °C); a run whose resonance leaves that band
(``CONTROLLER_BAND``) gets a warning (``Device.warnings``), in the JSON of
``resotrack simulate`` and in a sweep's rows.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, fields

import numpy as np

from . import thermal
from .plant import NOMINAL, OMEGA_R_NOMINAL, TS, DriveMass


class DeviceWarning(UserWarning):
    """A device (or a run of it) outside the band the shipped controller was checked for."""


def _rr(xi: float) -> float:
    """omega_r / omega_n of a damping ratio xi."""
    return math.sqrt(1.0 - 2.0 * xi * xi)


@dataclass(frozen=True)
class Device:
    """A drive mode: eq. (1)'s parameters at 30 °C and its thermal law.

    damping : xi (dimensionless, in (0, 1/sqrt(2))).
    resonance : omega_r at 30 °C, rad/s.
    temp_coeff : d omega_r / dT, rad/s per °C.
    gain : k, V/V (nonzero).
    extra_pole : k_f, the instrumentation pole, rad/s (> 0).
    """

    damping: float = NOMINAL.xi
    resonance: float = OMEGA_R_NOMINAL
    temp_coeff: float = thermal.SENSITIVITY
    gain: float = NOMINAL.k
    extra_pole: float = NOMINAL.kf

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{f.name}: must be a finite number, got {v!r}")
            object.__setattr__(self, f.name, float(v))
        if not 0.0 < self.damping < 1.0 / math.sqrt(2.0):
            raise ValueError(f"damping: must be in (0, 0.7071) (a resonant mode), got {self.damping!r}")
        if self.resonance <= 0:
            raise ValueError(f"resonance: must be > 0 rad/s, got {self.resonance!r}")
        if self.gain == 0:
            raise ValueError("gain: must be nonzero")
        if self.extra_pole <= 0:
            raise ValueError(f"extra_pole: must be > 0 rad/s, got {self.extra_pole!r}")

    FIELDS = ("damping", "resonance", "temp_coeff", "gain", "extra_pole")

    def asdict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_plant(cls, plant: DriveMass, temp_coeff: float = thermal.SENSITIVITY) -> "Device":
        """The device of a DriveMass at 30 °C (the inverse of ``model``)."""
        resonance = OMEGA_R_NOMINAL * (plant.omega_r / NOMINAL.omega_r)
        return cls(damping=plant.xi, resonance=resonance, temp_coeff=temp_coeff, gain=plant.k, extra_pole=plant.kf)

    def model(self) -> DriveMass:
        """The drive mass at 30 °C: what the trackers start from.

        The paper gives omega_n = 72788.728866 and omega_r = 72788.728864 rad/s, each
        rounded (2.5e-7 rad/s from exact agreement); the model keeps that ratio, so
        the paper's device is ``plant.NOMINAL`` to the bit.
        """
        scale = (self.resonance / OMEGA_R_NOMINAL) * (_rr(NOMINAL.xi) / _rr(self.damping))
        return DriveMass(xi=self.damping, omega_n=NOMINAL.omega_n * scale, k=self.gain, kf=self.extra_pole)

    def theta(self, ts: float = TS) -> np.ndarray:
        """The tracker's starting model (b1, b2, b3, f1, f2, f3) at ``ts``."""
        return self.model().theta(ts)

    def omega_r_at(self, temperature_c):
        """Resonance (rad/s) at temperature(s) (°C), by ``thermal.omega_r_at``'s law."""
        return thermal.omega_r_at(temperature_c, self.resonance, self.temp_coeff)

    def plant_at(self, omega_r: float) -> DriveMass:
        """The drive mass with its resonance at ``omega_r`` rad/s."""
        return self.model().with_omega_r(omega_r)

    def warnings(self, omega_lo: float, omega_hi: float, band=None, controller: str = "the shipped controller") -> list:
        """Warnings (strings) for a run whose resonance spans [omega_lo, omega_hi] rad/s.

        ``band`` (rad/s) is the window ``controller`` was checked for, default the
        shipped one's (``CONTROLLER_BAND``); a designed controller's is its record's
        window (``resotrack design``)."""
        lo, hi = CONTROLLER_BAND if band is None else band
        tol = 1e-6
        if omega_lo >= lo - tol and omega_hi <= hi + tol:
            return []
        return [f"device: resonance {omega_lo:.2f}..{omega_hi:.2f} rad/s leaves the band {controller} "
                f"was checked for, {lo:.2f}..{hi:.2f} rad/s: results are outside its validation"]


NOMINAL_DEVICE = Device()
"""The paper's device."""

CONTROLLER_BAND = (float(NOMINAL_DEVICE.omega_r_at(thermal.T_MAX)), float(NOMINAL_DEVICE.omega_r_at(thermal.T_MIN)))
"""The resonances the shipped controller was designed and checked for: the paper's device
over -10..70 °C, 72748.73..72828.73 rad/s (``resotrack.verification``'s robustness report
samples [72748, 72828] rad/s)."""


def warn(messages):
    """Issues each message as a DeviceWarning."""
    for m in messages:
        warnings.warn(m, DeviceWarning, stacklevel=3)
