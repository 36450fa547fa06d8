"""resotrack: resonance-frequency tracking for MEMS gyroscope drive loops.

A Rust core (``resotrack._core``) implements, per sample at 62.5 kHz, the
recursive prediction-error identification of the third-order output-error
model of Morelli et al. (eqs. 4-7), the complex-pole read-out of the resonance
(eq. 8), the controller's difference equation and the adaptive reference
(eq. 9), composed into one ``Tracker`` unit. This package adds the drive-mass
plant, the thermal chamber, the scenarios of the paper, recordings
(``resotrack.track(u, x, tracker="robust")``) and the ``resotrack`` command.

Units are SI throughout: s, rad/s, V, °C.
"""

from ._core import (
    OMEGA_R_NOMINAL,
    TS,
    Rbs,
    Tracker,
    complex_pole,
    damping,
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
    "Tracker",
    "TrackerSettings",
    "TrackResult",
    "Tracking",
    "complex_pole",
    "damping",
    "is_stable",
    "resonance_frequency",
    "track",
    "theta_from",
    "theta_to_tf",
    "tf_to_theta",
    "to_dlti",
]

def _version() -> str:
    # The installed distribution's version: pyproject.toml is the one place it is written.
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("resotrack")
    except PackageNotFoundError:  # a source tree that was never installed
        return "unknown"


__version__ = _version()

_LAZY = {"track": "track", "Tracking": "track", "TrackResult": "track", "TrackerSettings": "simulation"}


def __getattr__(name):
    # The recording and simulation layers load scipy: imported on first use only.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'resotrack' has no attribute {name!r}")
