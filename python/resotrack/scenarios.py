"""Named experiments of the paper and of the bench, as SimConfig factories.

- ``nominal``: 70 s at a constant 30 °C (the paper's Figs. 3 and 4).
- ``thermal``: the default chamber profile, 30 -> 70 °C at 0.05 °C/s (860 s).
"""

from __future__ import annotations

from . import thermal
from .device import NOMINAL_DEVICE, Device
from .noise import NoiseModel  # noqa: F401 (re-exported for scripts)
from . import _core
from .simulation import PAPER, Fault, SimConfig, TrackerSettings


SCENARIOS = {
    "nominal": lambda: thermal.constant(30.0, 70.0),
    "thermal": thermal.thermal_default,
}
"""The paper's device's scenarios; for any device ``scenario_profile`` (the same ones
from its thermal law: equal to these for the paper's)."""


def scenario_profile(name: str, device: Device = NOMINAL_DEVICE) -> thermal.Profile:
    """The scenario ``name`` for ``device``, from its thermal law: ``nominal`` 70 s at its
    reference temperature; ``thermal`` 30 s there, up to the top of its range at its
    ``max_temp_rate``, 30 s hold. For the paper's device (30 °C, -10..70 °C, 0.05 °C/s)
    these are ``SCENARIOS``' profiles. A device without a thermal law (window and
    drift rate only) has no temperature to hold: refused naming temp_coeff."""
    if name not in SCENARIOS:
        raise ValueError(f"scenario: must be one of {', '.join(SCENARIOS)}, got {name!r}")
    if device.temperature_range is None:
        raise ValueError(f"temp_coeff: the device {device.name!r} has no thermal law, so the scenario {name!r} "
                         f"(a temperature profile) cannot move its resonance; give a device with one")
    ref, top = device.reference_temperature, device.temperature_range[1]
    if name == "nominal":
        return thermal.constant(ref, 70.0)
    return thermal.through([ref, top], hold_s=30.0, rate=device.max_temp_rate)

PHYSICAL_INTERVAL = tuple(_core.PRESET_CONSTANTS["physical_interval"])
"""A read resonance outside this interval (rad/s) is not used by the robust trackers (the core's presets)."""
BAND = tuple(_core.PRESET_CONSTANTS["band"])
"""Pass band of the robust trackers' prefilter L(q), rad/s (the core's presets)."""

TRACKERS = {name: TrackerSettings(name=name, **d) for name, d in _core.tracker_presets().items()}
"""Estimation schemes selectable by name, read from the core's presets
(``crates/resotrack-core/src/presets.rs``, the one place they are written):

- ``paper``: section III exactly (lambda = 0.99998, P(0) = 100 I, read every 15 s,
  re-initialised every 30 s keeping theta); ``paper-restore`` restores the nominal
  model at each re-initialisation;
- ``robust``: the model of eq. (6) in its equation-error form, Kalman
  random-walk update, band-pass prefilter, read every 10 ms inside the physical
  interval at a bounded rate, the sensor guard and the Huber clip;
- ``robust-oe``: the same with the paper's output-error form;
- ``forgetting-bp``, ``kalman``, ``robust-unguarded``, ``robust-project``,
  ``robust-oe-aposteriori``: one ingredient each;
- ``pll``, ``hybrid``: a phase lock on the reference (``lock``), its target fixed or
  read from the model.

The default is the core's ``DEFAULT_TRACKER`` (``presets::DEFAULT``); ``resotrack
trackers`` lists every preset with its settings.
"""

ROBUST = TRACKERS["robust"]
"""The ``robust`` preset (see TRACKERS; the default is ``DEFAULT_TRACKER``)."""
ROBUST_OE = TRACKERS["robust-oe"]
"""``robust`` with the output-error form: the most accurate while it is locked, but a
sudden 5 rad/s change of the resonance can send it the wrong way (benches/faults.py)."""

DEFAULT_TRACKER = _core.DEFAULT_TRACKER
"""The default tracker's name, the core's (``presets::DEFAULT``)."""


def make_config(
    scenario: str = "nominal",
    profile_path=None,
    duration_s=None,
    mode: str = "adaptive",
    noise_floor: float | None = None,
    seed: int = 0,
    tracker: str | TrackerSettings = DEFAULT_TRACKER,
    device: Device | None = None,
    **overrides,
) -> SimConfig:
    """A SimConfig for a named scenario, or for a CSV profile (``profile_path``) instead.

    ``duration_s`` (s) overrides the profile's length; ``noise_floor`` is the white
    floor's rms (V; default the device file's, refused if it states none; the
    low-frequency part is scaled to the device: ``NoiseModel.for_device``); ``tracker`` names an entry of TRACKERS (its preset for the
    device: band-pass and window moved with the device's resonance) or is a
    TrackerSettings (used as given); ``device`` is the drive mode (default the
    paper's). ``plant=DriveMass(...)`` (at 30 °C) is accepted for ``device`` too.
    ``amplitude``, ``ramp_s``, ``u_limit`` and ``peaks_from_s`` not given (or None) are the
    device's (``_core.bench_for_device``: its drive amplitude and rail, the ramp and the
    peaks' start in its resonator's time constant; the paper's device: 0.5 V, 4 s, 10 V, 4 s).
    """
    if "plant" in overrides:
        if device is not None:
            raise ValueError("plant: give a device or a plant, not both")
        device = Device.from_plant(overrides.pop("plant"))
    device = NOMINAL_DEVICE if device is None else device
    if profile_path is not None:
        profile = thermal.read_csv(profile_path)
    else:
        profile = scenario_profile(scenario, device)
    bench = _core.bench_for_device(device.core_args())
    for k in ("amplitude", "ramp_s", "u_limit", "peaks_from_s"):
        if overrides.get(k) is None:
            overrides[k] = bench[k]
    if isinstance(tracker, str):
        if tracker not in TRACKERS:
            raise ValueError(f"tracker: must be one of {', '.join(TRACKERS)}, got {tracker!r}")
        tracker = TRACKERS[tracker] if device == NOMINAL_DEVICE else TrackerSettings.preset(tracker, device)
    return SimConfig(
        profile=profile,
        mode=mode,
        tracker=tracker,
        noise=NoiseModel.for_device(device, noise_floor),
        seed=seed,
        duration_s=duration_s,
        device=device,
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


LONG_FAULT_CASES = tuple(
    (Fault(kind, 40, d), 40.0 + d + 20.0) for d in (60.0, 600.0) for kind in ("dropout", "freeze")
)
"""Sensor faults longer than the guard's 15 s window: a dead (dropout) and a frozen
sensor for 60 s and for 10 minutes from t = 40 s, with the run's length in s (20 s
after the fault)."""


def long_fault_conditions() -> dict:
    """The conditions of the long faults: a constant 30 °C, and a slow ramp of
    0.005 °C/s from t = 30 s (3 °C, so 3 rad/s, in 10 minutes)."""
    ramp = thermal.through([30.0, 34.0], rate=0.005, start_hold_s=30.0, name="ramp 0.005 °C/s")
    return {"30 °C": thermal.constant(30.0, 700.0), "ramp 0.005 °C/s": ramp}


def fault_conditions() -> dict:
    """The two conditions faults are tested in: a constant 30 °C, and a ramp
    30 -> 40 °C at 0.05 °C/s from t = 30 s (so every fault falls inside the ramp)."""
    ramp = thermal.through([30.0, 40.0], start_hold_s=30.0)
    return {"30 °C": thermal.constant(30.0, 200.0),
            "ramp 0.05 °C/s": thermal.Profile(ramp.times_s + (400.0,), ramp.temps_c + (40.0,), "ramp")}


def standard_profiles(device: Device = NOMINAL_DEVICE) -> dict:
    """The evaluation's profiles for ``device`` (within its range and rate), by name, the
    sweep's scenario names beside SCENARIOS; from its thermal law: ``full-cycle`` its
    reference temperature -> top -> bottom of its range -> back at its ``max_temp_rate``;
    ``slow-cycle`` halfway to the top, halfway to the bottom and back at half that rate;
    ``range-ends`` to the top and the bottom with 200 s holds. For the paper's device
    (30 °C, -10..70 °C, 0.05 °C/s) the profiles the evaluation has always run."""
    if device.temperature_range is None:
        raise ValueError(f"temp_coeff: the device {device.name!r} has no thermal law, so the evaluation's "
                         "profiles (temperatures) cannot move its resonance; give a device with one")
    ref, (lo, hi), rate = device.reference_temperature, device.temperature_range, device.max_temp_rate
    up, down = ref + (hi - ref) / 2, ref - (ref - lo) / 2
    return {
        "full-cycle": thermal.through([ref, hi, lo, ref], rate=rate, name=f"full cycle at {rate:g} °C/s"),
        "slow-cycle": thermal.through([ref, up, down, ref], rate=rate / 2,
                                      name=f"{ref:g} -> {up:g} -> {down:g} -> {ref:g} °C at {rate / 2:g} °C/s"),
        "range-ends": thermal.through([ref, hi, lo, ref], hold_s=200.0, rate=rate,
                                      name=f"to {hi:g} and {lo:g} °C, 200 s holds"),
    }


def __getattr__(name):
    # ``Tracker``: the former name of TrackerSettings, as in resotrack.simulation (kept one release).
    if name == "Tracker":
        from . import simulation

        return simulation.__getattr__(name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
