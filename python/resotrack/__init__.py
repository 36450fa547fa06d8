"""resotrack: resonance-frequency tracking for MEMS gyroscope drive loops.

A Rust core (``resotrack._core``) implements, per sample at 62.5 kHz, the
recursive prediction-error identification of the third-order output-error
model of Morelli et al. (eqs. 4-7), the complex-pole read-out of the resonance
(eq. 8), the controller's difference equation and the adaptive reference
(eq. 9). This package adds the drive-mass plant, the thermal chamber, the
scenarios of the paper and the ``resotrack`` command.

Units are SI throughout: s, rad/s, V, °C.
"""

from ._core import (
    OMEGA_R_NOMINAL,
    TS,
    Rbs,
    complex_pole,
    is_stable,
    resonance_frequency,
)
from .controller import Controller
from .models import RpeOe, tf_to_theta, theta_from, theta_to_tf, to_dlti

__all__ = [
    "OMEGA_R_NOMINAL",
    "TS",
    "Controller",
    "Rbs",
    "RpeOe",
    "complex_pole",
    "is_stable",
    "resonance_frequency",
    "theta_from",
    "theta_to_tf",
    "tf_to_theta",
    "to_dlti",
]

__version__ = "0.1.0"
