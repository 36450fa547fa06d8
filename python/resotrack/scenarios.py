"""Named experiments of the paper and of the bench, as SimConfig factories.

- ``nominal``: 70 s at a constant 30 °C (the paper's Figs. 3 and 4).
- ``thermal``: the default chamber profile, 30 -> 70 °C at 0.05 °C/s (860 s).
"""

from __future__ import annotations

from dataclasses import replace

from . import thermal
from .noise import NoiseModel
from .simulation import PAPER, SimConfig, Tracker

SCENARIOS = {
    "nominal": lambda: thermal.constant(30.0, 70.0),
    "thermal": thermal.thermal_default,
}

TRACKERS = {"paper": PAPER}
"""Estimation schemes selectable by name; ``paper`` is section III exactly."""

DEFAULT_TRACKER = "paper"


def make_config(
    scenario: str = "nominal",
    profile_path=None,
    duration_s=None,
    mode: str = "adaptive",
    noise_floor: float = 1e-4,
    seed: int = 0,
    tracker: str | Tracker = DEFAULT_TRACKER,
    **overrides,
) -> SimConfig:
    """A SimConfig for a named scenario, or for a CSV profile (``profile_path``) instead.

    ``duration_s`` (s) overrides the profile's length; ``noise_floor`` is the white
    floor's rms (V); ``tracker`` names an entry of TRACKERS or is a Tracker.
    """
    if profile_path is not None:
        profile = thermal.read_csv(profile_path)
    else:
        if scenario not in SCENARIOS:
            raise ValueError(f"scenario: must be one of {', '.join(SCENARIOS)}, got {scenario!r}")
        profile = SCENARIOS[scenario]()
    if isinstance(tracker, str):
        if tracker not in TRACKERS:
            raise ValueError(f"tracker: must be one of {', '.join(TRACKERS)}, got {tracker!r}")
        tracker = TRACKERS[tracker]
    return SimConfig(
        profile=profile,
        mode=mode,
        tracker=tracker,
        noise=NoiseModel(floor=noise_floor),
        seed=seed,
        duration_s=duration_s,
        **overrides,
    )
