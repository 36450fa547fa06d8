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

__all__ = [
    "OMEGA_R_NOMINAL",
    "TS",
    "Controller",
    "Rbs",
    "RpeEstimator",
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

_LAZY = {
    **dict.fromkeys(("OMEGA_R_NOMINAL", "TS", "Rbs", "Tracker", "complex_pole", "damping", "is_stable",
                     "resonance_frequency"), "_core"),
    "Controller": "controller",
    **dict.fromkeys(("RpeEstimator", "RpeOe", "tf_to_theta", "theta_from", "theta_to_tf", "to_dlti"), "models"),
    **dict.fromkeys(("track", "Tracking", "TrackResult"), "tracking"),
    "TrackerSettings": "simulation",
}
"""Where each public name lives: ``resotrack.NAME`` imports its module on first use, so that
``import resotrack`` (and ``resotrack --version``) loads neither the core nor numpy. The recordings'
function ``track`` lives in ``resotrack.tracking``: a submodule named ``track`` would replace the
function on the package when imported."""


def __getattr__(name):
    import importlib.util

    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value  # resolved once
        return value
    if not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f".{name}", __name__)  # a submodule: resotrack.plant, ...
    raise AttributeError(f"module 'resotrack' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
