"""The drive-mass plant of eq. (1) and its exact zero-order-hold discretisation.

    G(s) = k / ((s^2/wn^2 + 2 xi s/wn + 1) (s/kf + 1))

The paper's numbers (xi, wn in rad/s, k, kf in rad/s) are the core's
``PlantParams::PAPER``, read here as ``_core.PAPER_PLANT``; the card samples at
``_core.TS`` (the paper: 1.6e-5 s, 62.5 kHz). The zero-order hold is
computed in the Rust core (``resotrack._core.plant_zoh``) and matches
``scipy.signal.cont2discrete`` to 1e-12 (see tests/test_plant.py).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import _core

TS = _core.TS
"""Sampling time of the card, s."""
OMEGA_R_NOMINAL = _core.OMEGA_R_NOMINAL
"""Resonance frequency of the nominal model at 30 °C, rad/s."""
_PAPER = _core.PAPER_PLANT
"""The paper's drive mass at 30 °C, from the core (``PlantParams::PAPER``)."""


@dataclass(frozen=True)
class DriveMass:
    """Continuous drive-mass model of eq. (1).

    Attributes
    ----------
    xi : damping ratio (dimensionless).
    omega_n : natural frequency, rad/s.
    k : static gain, V/V.
    kf : instrumentation pole, rad/s.

    Each defaults to the paper's (``_core.PAPER_PLANT``).
    """

    xi: float = _PAPER["xi"]
    omega_n: float = _PAPER["omega_n"]
    k: float = _PAPER["k"]
    kf: float = _PAPER["kf"]

    @property
    def omega_r(self) -> float:
        """Resonance frequency omega_r = omega_n sqrt(1 - 2 xi^2), rad/s."""
        return self.omega_n * np.sqrt(1.0 - 2.0 * self.xi**2)

    def with_omega_r(self, omega_r: float) -> "DriveMass":
        """The same plant with its resonance at ``omega_r`` (rad/s)."""
        return replace(self, omega_n=omega_r / np.sqrt(1.0 - 2.0 * self.xi**2))

    def continuous(self):
        """State space (A, B, C, D) in the coordinates (q, q_dot/omega_n, x)."""
        w, xi, k, kf = self.omega_n, self.xi, self.k, self.kf
        A = np.array([[0.0, w, 0.0], [-w, -2 * xi * w, 0.0], [kf, 0.0, -kf]])
        B = np.array([[0.0], [k * w], [0.0]])
        C = np.array([[0.0, 0.0, 1.0]])
        D = np.array([[0.0]])
        return A, B, C, D

    def zoh(self, ts: float = TS):
        """Exact zero-order hold (Ad (3, 3), Bd (3,)) at ``ts`` seconds, from the Rust core."""
        return _core.plant_zoh(self.xi, self.omega_n, self.k, self.kf, ts)

    def transfer_function(self, ts: float = TS):
        """Discrete G(z) = (b1 z^-1 + b2 z^-2 + b3 z^-3) / (1 + f1 z^-1 + f2 z^-2 + f3 z^-3).

        Returns (b, f), each of length 3.
        """
        Ad, Bd = self.zoh(ts)
        # scipy.signal.ss2tf's own formula (D = 0): den = poly(A), num = poly(A - B C) - den,
        # written with numpy so that `resotrack track` does not import scipy (docs/cli-timings.md);
        # equal to ss2tf to the bit (tests/test_plant.py)
        den = np.poly(Ad)
        num = np.poly(Ad - np.outer(Bd, np.array([0.0, 0.0, 1.0]))) + (0.0 - 1.0) * den
        return num[1:] / den[0], den[1:] / den[0]

    def theta(self, ts: float = TS, nb: int = 3) -> np.ndarray:
        """The OE parameter vector (b1, b2, [b3,] f1, f2, f3) of eq. (6)."""
        b, f = self.transfer_function(ts)
        return np.r_[b[:nb], f]


NOMINAL = DriveMass()
"""The paper's drive mass at 30 °C."""
