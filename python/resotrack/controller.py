"""The drive loop's H-infinity controller K_x(z) (Fig. 1 and 2 of the paper).

The paper's coefficients are not public. resotrack ships a fourth-order
discrete controller synthesised from the nominal model by an H-infinity
mixed-sensitivity design (``resotrack.design``, needs the ``design`` extra);
its coefficients live in ``data/hinf_controller.json`` so that nothing at run
time needs slycot.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np
from scipy import signal

from . import _core

SHIPPED = "hinf_controller.json"


@dataclass(frozen=True)
class DiscreteController:
    """A discrete controller x(t+1) = A x + B e, u = C x + D e, sampled every ``dt`` s.

    e = x_ref - x and u are in V.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: float
    dt: float
    info: dict

    @property
    def order(self) -> int:
        return self.A.shape[0]

    def tf(self):
        """(num, den) in descending powers of z, den[0] = 1."""
        num, den = signal.ss2tf(self.A, self.B.reshape(-1, 1), self.C.reshape(1, -1), np.array([[self.D]]))
        return np.ravel(num) / den[0], den / den[0]

    def frequency_response(self, omega):
        """K(e^{j omega dt}) at frequencies ``omega`` (rad/s)."""
        z = np.exp(1j * np.asarray(omega) * self.dt)
        n = self.order
        out = np.empty(z.shape, dtype=complex)
        for i, zi in np.ndenumerate(z):
            out[i] = self.C @ np.linalg.solve(zi * np.eye(n) - self.A, self.B) + self.D
        return out

    def core(self) -> "_core.Controller":
        """A fresh Rust controller with this difference equation (state zero)."""
        return _core.Controller.from_ss(self.A.tolist(), self.B.tolist(), self.C.tolist(), float(self.D))


@lru_cache(maxsize=None)
def shipped() -> DiscreteController:
    """The shipped fourth-order H-infinity controller."""
    text = resources.files("resotrack").joinpath("data", SHIPPED).read_text()
    d = json.loads(text)
    return DiscreteController(
        A=np.array(d["A"], dtype=float),
        B=np.ravel(np.array(d["B"], dtype=float)),
        C=np.ravel(np.array(d["C"], dtype=float)),
        D=float(np.ravel(d["D"])[0]),
        dt=float(d["ts"]),
        info={k: d[k] for k in ("design", "report") if k in d},
    )
