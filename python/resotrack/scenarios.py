"""Named experiments of the paper and of the bench, as SimConfig factories.

- ``nominal``: 70 s at a constant 30 °C (the paper's Figs. 3 and 4).
- ``thermal``: the default chamber profile, 30 -> 70 °C at 0.05 °C/s (860 s).
"""

from __future__ import annotations

import math

from . import thermal
from .noise import NoiseModel  # noqa: F401 (re-exported for scripts)
from .simulation import PAPER, Fault, SimConfig, Tracker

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

_GUARDS = dict(sensor_fault_threshold=0.25, sensor_max_hold_s=15.0, outlier_gate=10.0, sigma0=5e-6, scale_time=31250.0)

ROBUST_OE = Tracker(
    name="robust-oe", method="kalman", noise_variance=1.0, drift_f=1e-12, drift_b=0.0, initial_covariance=1e-4,
    prefilter_band=BAND, **_GUARDS, **_CONTINUOUS,
)
"""The paper's output-error model with a Kalman random-walk update (q_f/r = 1e-12
per sample on F, none on B), P(0) = 1e-4 I, the band-pass, continuous read-out and
the fault guards of ``robust``. The most accurate while it is locked, but a sudden
5 rad/s change of the resonance can send it the wrong way (benches/faults.py)."""

ROBUST = Tracker(
    name="robust", method="kalman", equation_error=True, noise_variance=1.0, drift_f=1e-6, drift_b=0.0,
    initial_covariance=1.0, prefilter_band=BAND, **_GUARDS, **_CONTINUOUS,
)
"""The default. The model of eq. (6) (nb = 3, na = 3) fitted in its equation-error
(ARX) form, whose criterion has one minimum, so the estimate comes back from any
fault: Kalman random-walk update (q_f/r = 1e-6 per sample on F, none on B),
P(0) = I, a second-order Butterworth band-pass 72000-73600 rad/s on u and x (which
also keeps the equation error's noise bias small), omega_hat read every 10 ms,
used only inside [72700, 72900] rad/s, the reference frequency moving at most
1 rad/s per s. No re-initialisation. Fault guards: a tracking error above 0.25 V
marks the measurement corrupt (no learning from it nor the next 20 ms; an error
that lasts beyond 15 s is taken for a loop off its resonance and learning resumes);
prediction errors beyond 10 times their running scale enter the update clipped
(Huber), and a read-out is not used while more than a tenth of its data was
kept out."""

TRACKERS = {
    "paper": PAPER,
    "paper-restore": Tracker(name="paper-restore", reset_keep_theta=False),
    "forgetting-bp": Tracker(name="forgetting-bp", forgetting_factor=0.99998, initial_covariance=1e-4,
                             max_trace=1e-3, prefilter_band=BAND, **_CONTINUOUS),
    "kalman": Tracker(name="kalman", method="kalman", drift_f=1e-12, initial_covariance=1e-4, **_CONTINUOUS),
    "robust": ROBUST,
    "robust-oe": ROBUST_OE,
    "robust-unguarded": Tracker(**{**ROBUST.__dict__, "name": "robust-unguarded", "sensor_fault_threshold": math.inf,
                                   "outlier_gate": None}),
    "robust-project": Tracker(**{**ROBUST.__dict__, "name": "robust-project", "guard": "project"}),
    "robust-oe-aposteriori": Tracker(**{**ROBUST_OE.__dict__, "name": "robust-oe-aposteriori", "a_posteriori": True}),
}
"""Estimation schemes selectable by name. ``paper`` is section III exactly (its
re-initialisation keeps theta; ``paper-restore`` restores the nominal model);
``robust`` is the default; ``robust-oe`` is the same with the paper's output-error
form; the others isolate one ingredient each."""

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


FAULT_CASES = (
    (Fault("dropout", 40, 10), 75.0),
    (Fault("freeze", 40, 10), 75.0),
    (Fault("spike", 40, 10), 75.0),
    (Fault("saturate", 40, 10), 75.0),
    (Fault("freq-step", 40, 0), 75.0),
    (Fault("no-excitation", 40, 60), 110.0),
)
"""Every fault kind once, at t = 40 s, with the run's length in s: 10 s windows, the
5 rad/s step for good, the 60 s window without excitation."""


def fault_conditions() -> dict:
    """The two conditions faults are tested in: a constant 30 °C, and a ramp
    30 -> 40 °C at 0.05 °C/s from t = 30 s (so every fault falls inside the ramp)."""
    ramp = thermal.through([30.0, 40.0], start_hold_s=30.0)
    return {"30 °C": thermal.constant(30.0, 200.0),
            "ramp 0.05 °C/s": thermal.Profile(ramp.times_s + (400.0,), ramp.temps_c + (40.0,), "ramp")}

