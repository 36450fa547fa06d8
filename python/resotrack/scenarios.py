"""Named experiments of the paper and of the bench, as SimConfig factories.

- ``nominal``: 70 s at a constant 30 °C (the paper's Figs. 3 and 4).
- ``thermal``: the default chamber profile, 30 -> 70 °C at 0.05 °C/s (860 s).
"""

from __future__ import annotations

import math

from . import thermal
from .noise import NoiseModel  # noqa: F401 (re-exported for scripts)
from .simulation import PAPER, SimConfig, Tracker

SCENARIOS = {
    "nominal": lambda: thermal.constant(30.0, 70.0),
    "thermal": thermal.thermal_default,
}

PHYSICAL_INTERVAL = (72700.0, 72900.0)
"""A read resonance outside this interval (rad/s) is not used by the robust trackers."""
BAND = (72000.0, 73600.0)
"""Pass band of the robust trackers' prefilter L(q), rad/s."""

_CONTINUOUS = dict(reset_period_s=None, readout_period_s=0.01, omega_min=PHYSICAL_INTERVAL[0],
                   omega_max=PHYSICAL_INTERVAL[1], omega_rate_limit=1.0)

ROBUST = Tracker(
    name="robust", method="kalman", noise_variance=1.0, drift_f=1e-12, drift_b=0.0, initial_covariance=1e-4,
    prefilter_band=BAND, sensor_fault_threshold=0.25, outlier_gate=10.0, sigma0=5e-6, scale_time=31250.0,
    **_CONTINUOUS,
)
"""The default: Kalman random-walk update (q_f/r = 1e-12 per sample on F, none on B),
P(0) = 1e-4 I, a second-order Butterworth band-pass 72000-73600 rad/s on u and x,
omega_hat read every 10 ms, used only inside [72700, 72900] rad/s, the reference
frequency moving at most 1 rad/s per s. No re-initialisation. Fault guards: a
tracking error above 0.25 V marks the measurement corrupt (no learning from it
nor the next 20 ms); prediction errors above 10 times their running scale are
kept out of the update (the scale grows by e per 0.5 s while they are), and a
read-out is not used while more than a tenth of its data was kept out."""

TRACKERS = {
    "paper": PAPER,
    "paper-restore": Tracker(name="paper-restore", reset_keep_theta=False),
    "forgetting-bp": Tracker(name="forgetting-bp", forgetting_factor=0.99998, initial_covariance=1e-4,
                             max_trace=1e-3, prefilter_band=BAND, **_CONTINUOUS),
    "kalman": Tracker(name="kalman", method="kalman", drift_f=1e-12, initial_covariance=1e-4, **_CONTINUOUS),
    "robust": ROBUST,
    "robust-unguarded": Tracker(**{**ROBUST.__dict__, "name": "robust-unguarded", "sensor_fault_threshold": math.inf,
                                   "outlier_gate": None}),
    "robust-project": Tracker(**{**ROBUST.__dict__, "name": "robust-project", "guard": "project"}),
    "robust-aposteriori": Tracker(**{**ROBUST.__dict__, "name": "robust-aposteriori", "a_posteriori": True}),
}
"""Estimation schemes selectable by name. ``paper`` is section III exactly (its
re-initialisation keeps theta; ``paper-restore`` restores the nominal model);
``robust`` is the default; the others isolate one ingredient each."""

DEFAULT_TRACKER = "robust"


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
