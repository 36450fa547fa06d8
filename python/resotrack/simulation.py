"""The simulated test bench: the loop of Fig. 5 driven block by block.

The per-sample loop (plant, noise, reference, controller, RBS, estimator, pole
read-out) runs in the Rust core, one block of at most 10 ms per call. Between
blocks Python moves the plant's resonance along the thermal profile. Outputs
stream into per-block traces (min/max of u and eps, the frequencies), so an
hour of simulated time never holds an array per sample.
"""

from __future__ import annotations

import functools
import json
import math
import sys
import time
import warnings
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from . import _core
from .controller import DiscreteController, shipped
from .controller import check_for as check_controller_for
from .noise import NoiseModel
from .device import CONTROLLER_BAND, MAX_DELAY_SAMPLES, NOMINAL_DEVICE, Device
from .device import warn as _warn_device
from .plant import NOMINAL, TS, DriveMass
from .thermal import Profile, constant

MODES = ("fixed", "oracle", "adaptive")


RENAMED_SETTINGS = dict(_core.RENAMED_SETTINGS)
"""{former name: name} of the renamed tracker settings (the core's list, ``settings.rs``):
a former name is accepted for one release and never written."""


def _warn_renamed(old: str, new: str, stacklevel: int = 2):
    warnings.warn(f"{old}: renamed to {new} (the former name is accepted for one release)",
                  DeprecationWarning, stacklevel=stacklevel + 1)


def renamed_settings(settings: dict, *, warn: bool = True) -> dict:
    """``settings`` (a tracker's flat settings, or a sweep's inputs) with every former
    name of ``RENAMED_SETTINGS`` replaced by its name: warned (``warn``) for a caller's
    keyword, silent for a file written before the rename (a recording, a sweep's rows).
    Both names given with different values: ValueError naming the former."""
    out = dict(settings)
    for old, new in RENAMED_SETTINGS.items():
        if old in out:
            v = out.pop(old)
            if new in out and out[new] != v:
                raise ValueError(f"{old}: the former name of {new}: give {new} alone")
            if warn:
                _warn_renamed(old, new, stacklevel=3)
            out[new] = v
    return out


_PAPER = _core.tracker_presets()["paper"]
"""The paper's settings, from the core's presets (the defaults of every field below)."""


@dataclass(frozen=True)
class TrackerSettings:
    """How the adaptive loop estimates the resonance; the defaults are the paper's
    scheme (section III), read from the core's presets (``resotrack-core``'s
    ``presets.rs`` is the one home of every named tracker).

    None switches an option off. Converted to the core's types in one place
    (``_core.normalize_tracker``), which refuses a bad value naming its field.

    Parameters
    ----------
    forgetting_factor : float
        lambda of eq. (7), in (0, 1].
    initial_covariance : float
        p0, P(0) = p0 I (the paper's R(0) = 0.01 I, so 100).
    reset_period_s : float or None
        Re-initialise the estimator every so many s (the paper: 30 s).
    reset_keep_theta : bool
        A re-initialisation keeps theta (True) or restores the nominal model.
    reset_kind : {'all', 'covariance'}
        What a re-initialisation resets: 'all' (the paper's reading: P = p0 I and the
        predictor, gradient and regressor states zeroed) or 'covariance' (P alone;
        theta and the filter states kept; needs reset_keep_theta=True).
    readout_period_s : float
        Read omega_hat from theta every so many s (the paper: 15 s: a staircase).
    omega_min, omega_max : float or None
        A read omega_hat is used only inside this interval, rad/s (the paper: any).
    omega_rate_limit : float or None
        Largest change of the reference frequency, rad/s per s (the paper: none).
    method : {'forgetting', 'kalman'}
        Eq. (7), or the random-walk model of theta (MATLAB recursiveOE's 'kf'),
        with noise_variance r (V^2) and drift_b, drift_f (random-walk variance per
        sample of each b and f parameter).
    max_trace : float or None
        Bound on trace(P).
    stability_guard : {'reject', 'project'}
        The paper's stability guard (keep theta(t-1)), or reflect unstable roots
        into radius ``stability_radius``.
    a_posteriori : bool
        A-posteriori prediction in the output-error regressor (Ljung's RPE).
    equation_error : bool
        The equation-error (ARX) form: the measured x in the regressor, no 1/F
        filtering (one minimum). Excludes ``a_posteriori``.
    prefilter_band : (float, float) or None
        (low, high) rad/s of a 2nd-order Butterworth band-pass L(q) on u and x.
    outlier_gate : float or None
        Huber clip: a prediction error beyond this many times its running scale
        enters the update clipped to it; ``scale_time`` (samples) and ``sigma0``
        (V) set that scale.
    max_step : float or None
        Largest change of any f coefficient per update.
    sensor_guard_threshold : float or None
        A tracking error |x_ref - x| above this (V) marks the measurement corrupt;
        the estimator does not learn from it nor from the next 20 ms.
    sensor_guard_max_hold_s : float or None
        A tracking error that stays above the threshold longer than this (s) is
        taken for a loop off its resonance and learning resumes (None: no limit).
    lock : {'pole', 'phase', 'hybrid'}
        What the reference follows: the model's complex pole (eq. 8, the paper),
        the phase of G = X/U from a lock-in at the reference's phase against the
        initial model's phase at resonance (the industry's phase-locked loop; the
        estimator does not run), or that phase loop aimed at the running model's
        phase at its resonance (the hybrid).
    phase_kp, phase_ki : float
        The phase loop's PI gains: frequency steps of kp half-widths (xi omega_r)
        per radian of phase error per read-out, and an integral growing by ki
        half-widths per radian per read-out.
    excitation : {'rbs', 'narrowband'} or None
        The excitation the loop adds to u: the paper's RBS (white, a new level
        each sample), a narrow band (an RBS level held ``excitation_hold_s`` s
        modulating cos of the reference's phase: about ±2 pi / hold rad/s around
        omega_ref) or none.
    excitation_amplitude : float
        Its amplitude, V (the paper: 0.02; 0 turns it off).
    excitation_hold_s : float
        The narrow band's level hold, s.
    acquisition_rate : float or None
        The phase loop's acquisition (lock 'phase' or 'hybrid' only): at power-on
        and whenever the phase error stays beyond 1.2 rad, the reference moves by
        Newton steps at up to this rate, rad/s per s, with its amplitude held at
        ``acquisition_amplitude`` (a fraction of A_x), until the phase error stays
        within 0.5 rad; then the normal loop, the amplitude ramping up (None: no
        acquisition).
    acquisition_amplitude : float
        The reference's amplitude while acquiring, a fraction of A_x in (0, 1].
    acquisition_quiet_s : float
        After this long without a used reading (a dead sensor), s, the reference's
        amplitude goes down to ``acquisition_probe``.
    acquisition_probe : float
        The reference's amplitude without a measurement, a fraction of A_x in (0, 1].
    acquisition_crossing : float
        The share of the acquisition's step kept each time its sweep crosses the
        resonance (the phase error's sign turns after two read-outs of one sign), in
        (0, 1]: 1 a fixed step (the presets, measured with the paper's drive loop),
        0.5 a bisection (the presets for any other plant: it converges whatever the
        drive loop's delay; docs/device-loop.md).
    front_end_delay_s : float
        The trimmed front-end delay d the estimator's u is delayed by, s, in [0, Ts]
        (0: none, the paper; lock 'pole' only): a two-tap fractional delay exact at
        the start frequency (the core's ``estimator::InputDelay``), so the model
        identifies the plant without the delay and its pole is not moved to make up
        for it. Derived from the device's ``delay`` for the pole-lock presets
        (``presets::for_device``); the starting model is then fitted through the same
        taps (``Device.theta(front_end_delay=...)``).
    direct_term : bool
        The model has a direct term b0 (lock 'pole' only): G = b0 z^-1 + B/F, b0
        multiplying the DAC's held u(t-1) outside 1/F, for a capacitive feedthrough
        of u into x (the core's form N = 7 of ``rpe.rs``). theta0 is then
        (b0, b1, b2, b3, f1, f2, f3) (``Device.theta(direct_term=True)``: b0 the
        trimmed feedthrough); the pole, damping and gain are read with b0 excluded.

    Notes
    -----
    Renamed settings (``RENAMED_SETTINGS``, the core's list): ``guard`` is now
    ``stability_guard``, ``rho`` ``stability_radius``, ``sensor_fault_threshold``
    ``sensor_guard_threshold`` and ``sensor_max_hold_s`` ``sensor_guard_max_hold_s``.
    A former name is accepted for one release as a keyword argument and read as an
    attribute, with a DeprecationWarning naming the new one; it is never written.
    Given with its new name (as ``dataclasses.replace`` does, passing every field),
    the former name's value is taken.
    """

    name: str = "paper"
    forgetting_factor: float = _PAPER["forgetting_factor"]
    initial_covariance: float = _PAPER["initial_covariance"]
    reset_period_s: float | None = _PAPER["reset_period_s"]
    reset_keep_theta: bool = _PAPER["reset_keep_theta"]
    reset_kind: str = _PAPER["reset_kind"]
    readout_period_s: float = _PAPER["readout_period_s"]
    omega_min: float | None = _PAPER["omega_min"]
    omega_max: float | None = _PAPER["omega_max"]
    omega_rate_limit: float | None = _PAPER["omega_rate_limit"]
    method: str = _PAPER["method"]
    noise_variance: float = _PAPER["noise_variance"]
    drift_b: float = _PAPER["drift_b"]
    drift_f: float = _PAPER["drift_f"]
    max_trace: float | None = _PAPER["max_trace"]
    stability_guard: str = _PAPER["stability_guard"]
    stability_radius: float = _PAPER["stability_radius"]
    a_posteriori: bool = _PAPER["a_posteriori"]
    prefilter_band: tuple | None = _PAPER["prefilter_band"]
    outlier_gate: float | None = _PAPER["outlier_gate"]
    scale_time: float = _PAPER["scale_time"]
    sigma0: float = _PAPER["sigma0"]
    max_step: float | None = _PAPER["max_step"]
    equation_error: bool = _PAPER["equation_error"]
    sensor_guard_threshold: float | None = _PAPER["sensor_guard_threshold"]
    sensor_guard_max_hold_s: float | None = _PAPER["sensor_guard_max_hold_s"]
    lock: str = _PAPER["lock"]
    phase_kp: float = _PAPER["phase_kp"]
    phase_ki: float = _PAPER["phase_ki"]
    excitation: str | None = _PAPER["excitation"]
    excitation_amplitude: float = _PAPER["excitation_amplitude"]
    excitation_hold_s: float = _PAPER["excitation_hold_s"]
    acquisition_rate: float | None = _PAPER["acquisition_rate"]
    acquisition_amplitude: float = _PAPER["acquisition_amplitude"]
    acquisition_quiet_s: float = _PAPER["acquisition_quiet_s"]
    acquisition_probe: float = _PAPER["acquisition_probe"]
    acquisition_crossing: float = _PAPER["acquisition_crossing"]
    front_end_delay_s: float = _PAPER["front_end_delay_s"]
    direct_term: bool = _PAPER["direct_term"]

    def __post_init__(self):
        if self.prefilter_band is not None:
            object.__setattr__(self, "prefilter_band", tuple(self.prefilter_band))
        _core.normalize_tracker(self.settings())  # refuses a bad value, naming it

    def settings(self) -> dict:
        """The flat settings dict the core takes (every field but ``name``)."""
        d = asdict(self)
        del d["name"]
        return d

    @classmethod
    def preset(cls, name: str, device: "Device | None" = None) -> "TrackerSettings":
        """The named tracker of the core's presets for ``device`` (default: the paper's):
        every device-dependent setting derived from the device's half-width, window,
        drift rate, drive amplitude, noise floor and sample period (the core's
        ``presets::for_device``; ``docs/device-presets.md``)."""
        presets = _core.tracker_presets(None if device is None else device.core_args())
        if name not in presets:
            raise ValueError(f"tracker: must be one of {', '.join(presets)}, got {name!r}")
        return cls(name=name, **presets[name])

    def prefilter_sections(self, ts: float = TS):
        """The prefilter as biquad sections [(b0, b1, b2, a1, a2), ...] (designed in
        the core, equal to scipy.signal.butter's), or None."""
        if self.prefilter_band is None:
            return None
        lo, hi = self.prefilter_band
        return [list(s) for s in _core.butter_bandpass(float(lo), float(hi), ts)]

    def estimator_kwargs(self, ts: float = TS) -> dict:
        """The keyword arguments of resotrack.RpeOe (and of the NumPy oracle) for this tracker."""
        return dict(
            forgetting_factor=self.forgetting_factor, initial_covariance=self.initial_covariance,
            method=self.method, noise_variance=self.noise_variance, drift_b=self.drift_b,
            drift_f=self.drift_f, max_trace=self.max_trace,
            stability_guard=self.stability_guard, stability_radius=self.stability_radius,
            a_posteriori=self.a_posteriori, prefilter=self.prefilter_sections(ts),
            outlier_gate=self.outlier_gate, scale_time=self.scale_time, sigma0=self.sigma0,
            max_step=self.max_step, equation_error=self.equation_error,
        )

    def theta0_for(self, device: Device, ts: float | None = None) -> np.ndarray:
        """This tracker's starting model for ``device`` at ``ts`` (default its rate): ``Device.theta``
        through the estimator's delay (``front_end_delay_s``) and with the direct term first
        (``direct_term``) when these settings have them."""
        return device.theta(ts, front_end_delay=self.front_end_delay_s, direct_term=self.direct_term)

    def build(self, device: Device, theta0=None, *, ts: float | None = None, omega_start: float | None = None,
              amplitude: float | None = None, ramp_s: float | None = None, ramp: str | None = None,
              precision: str = "f64") -> "_core.Tracker":
        """The core tracker unit with these settings, at rest, for ``device``.

        Parameters
        ----------
        device : resotrack.device.Device
            The drive mode the tracker runs on (required: its rate, model, resonance and
            drive are what a default would get wrong for another device); ``Device.paper()``
            is the paper's.
        theta0 : array_like, optional
            The initial model (default: the device's at ``ts``, ``Device.theta``).
        ts : float, optional
            The sampling time, s (default: the device's, 1 / sample_rate).
        omega_start : float, optional
            Where the reference starts, rad/s (default: the device's resonance).
        amplitude, ramp_s, ramp : optional
            The reference of eq. (9): amplitude (V), ramp time (s) and shape (default: the
            bench for the device, the core's ``presets::bench_for_device``: its drive
            amplitude, the ramp in its time constant; the paper's device gets the bench's).
        precision : {'f64', 'f32'}
            'f64', or 'f32' for the drive card's float32 tracker
            (``_core.Tracker(precision='f32')``; see ``float32_trackers()``).
        """
        if not isinstance(device, Device):
            raise ValueError(f"device: must be a resotrack.device.Device (Device.paper() for the paper's), "
                             f"got {device!r}")
        if precision not in _core.PRECISIONS:
            raise ValueError(f"precision: must be one of {', '.join(map(repr, _core.PRECISIONS))}, got {precision!r}")
        if precision == "f32" and not _core.runs_in_float32(self.settings()):
            raise ValueError(f"precision: the tracker {self.name!r} (lock={self.lock!r}) cannot run in float32; "
                             f"the trackers that can: {', '.join(float32_trackers())}")
        ts = device.sample_period if ts is None else ts
        bench = _core.bench_for_device(device.core_args())
        return _core.Tracker(
            self.settings(), list(self.theta0_for(device, ts) if theta0 is None else theta0), ts=ts,
            omega_start=device.resonance if omega_start is None else omega_start,
            amplitude=bench["amplitude"] if amplitude is None else amplitude,
            ramp_s=bench["ramp_s"] if ramp_s is None else ramp_s,
            ramp=bench["ramp"] if ramp is None else ramp, precision=precision,
        )


def _renamed_init(init):
    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        for old, new in RENAMED_SETTINGS.items():
            if old in kwargs:
                _warn_renamed(old, new, stacklevel=3)
                kwargs[new] = kwargs.pop(old)
        init(self, *args, **kwargs)

    return __init__


def _former(old, new):
    def get(self):
        _warn_renamed(old, new, stacklevel=3)
        return getattr(self, new)

    return property(get, doc=f"The former name of ``{new}`` (deprecated; accepted for one release).")


TrackerSettings.__init__ = _renamed_init(TrackerSettings.__init__)
for _old, _new in RENAMED_SETTINGS.items():
    setattr(TrackerSettings, _old, _former(_old, _new))
del _old, _new


def __getattr__(name):
    # ``Tracker`` is the former name of TrackerSettings, kept one release with a warning: the name
    # ``Tracker`` is the core's tracker unit (resotrack.Tracker, resotrack._core.Tracker), not its
    # settings (docs/names.md).
    if name == "Tracker":
        import warnings

        warnings.warn(f"{__name__}.Tracker is TrackerSettings (the settings of a tracker); the name Tracker "
                      "is the core's tracker unit (resotrack.Tracker) and goes here in the next release",
                      DeprecationWarning, stacklevel=2)
        return TrackerSettings
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


FAULT_BITS = dict(_core.FAULT_KINDS)
"""Fault kinds and their bits, from the core (freq-step, 0, moves the plant instead)."""

PAPER_HALF_WIDTH = NOMINAL_DEVICE.half_width
"""The paper's half-width xi omega_r, rad/s (0.4295): the bench's frequency rules were
written in rad/s for the paper's device; on any device they are the same number of its
half-widths (``device_rad_s``)."""
FREQ_STEP = 5.0
"""Jump of omega_r in a freq-step fault on the paper's device, rad/s (11.64 half-widths;
on another device ``device_rad_s(FREQ_STEP, device)``)."""
LOCK_TOLERANCE = 1.0
"""|omega_ref - omega_r| at most this counts as locked (``lock_s``) and as recovered
(``recovery_time``), rad/s on the paper's device (2.328 half-widths; on another device
``device_rad_s(LOCK_TOLERANCE, device)``)."""


RECOVERY_WINDOW_S = 1.0
"""A fault is recovered once a whole window this long (s) is within the rule (``recovery_time``)."""
RECOVERY_U_FACTOR = 1.2
"""... with max |u| at most this times its value in the window before the fault."""


def device_rad_s(paper_rad_s: float, device: Device) -> float:
    """A frequency rule written in rad/s for the paper's device, for ``device``: the same
    number of the device's half-widths, in rad/s (``paper_rad_s`` itself, to the bit, for
    the paper's device)."""
    return paper_rad_s * (device.half_width / PAPER_HALF_WIDTH)


def half_widths(paper_rad_s: float) -> float:
    """A frequency rule written in rad/s for the paper's device, in half-widths."""
    return paper_rad_s / PAPER_HALF_WIDTH


@dataclass(frozen=True)
class Fault:
    """A fault injected from ``start_s`` for ``duration_s`` seconds.

    kind : dropout (x reads 0), freeze (x holds its last value), spike (±10 A_x
    outliers on x every 10 ms, alternating: the paper's ±5 V every 625 samples;
    the core's ``faults::Spikes``), saturate (actuator
    limit / 10), freq-step (omega_r + 11.64 half-widths, ``FREQ_STEP``: 5 rad/s
    on the paper's device; duration 0 means for the rest of the run),
    no-excitation (RBS off).
    """

    kind: str
    start_s: float
    duration_s: float

    def __post_init__(self):
        if self.kind not in FAULT_BITS:
            raise ValueError(f"fault kind: must be one of {', '.join(FAULT_BITS)}, got {self.kind!r}")
        for name in ("start_s", "duration_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"fault {name}: must be finite and >= 0 s, got {v!r}")
        if self.kind != "freq-step" and self.duration_s <= 0:
            raise ValueError(f"fault duration_s: must be > 0 s for {self.kind}, got {self.duration_s!r}")

    @property
    def end_s(self) -> float:
        """When the fault ends (a permanent freq-step ends at its start)."""
        return self.start_s + self.duration_s

    def active(self, t_s: float) -> bool:
        if self.kind == "freq-step" and self.duration_s == 0:
            return t_s >= self.start_s
        return self.start_s <= t_s < self.end_s

    @classmethod
    def parse(cls, text: str) -> "Fault":
        """From 'KIND:START:DURATION' (seconds), e.g. 'dropout:40:2'."""
        parts = text.split(":")
        if len(parts) != 3:
            raise ValueError(f"--fault: expected KIND:START:DURATION, got {text!r}")
        kind, start, dur = parts
        try:
            start_s, duration_s = float(start), float(dur)
        except ValueError:
            raise ValueError(f"--fault: START and DURATION must be numbers (s), got {text!r}") from None
        return cls(kind.strip(), start_s, duration_s)


PAPER = TrackerSettings()
"""Section III of the paper: lambda = 0.99998, P(0) = 100 I, re-initialised every 30 s, read every 15 s."""

DEFAULT = TrackerSettings.preset(_core.DEFAULT_TRACKER)
"""The default tracker of SimConfig, make_config and the CLI: the core's
``DEFAULT_TRACKER`` (``presets::DEFAULT``), the one place the default is named."""

_BENCH = _core.BENCH_DEFAULTS
"""The bench's defaults, from the core."""


@dataclass(frozen=True)
class SimConfig:
    """One simulated run.

    profile : the chamber's temperature profile (°C against s).
    mode : 'fixed' (reference at the device's resonance at 30 °C, no RBS),
        'oracle' (reference at the true omega_r(t), no RBS) or 'adaptive' (Fig. 5).
    tracker : the adaptive loop's estimation scheme; default the core's
        DEFAULT_TRACKER (``presets::DEFAULT``), as make_config and the CLI.
    duration_s : simulated time, s (default: the profile's duration).
    The defaults of u_limit, amplitude, ramp_s, ramp, peaks_from_s and
    omega_err_from_s are the core's (``_core.BENCH_DEFAULTS``).
    device : the drive mode (``resotrack.device.Device``, default the paper's): the
        plant, its thermal law, the tracker's starting model and where the
        reference starts. The tracker is used as given (absolute rad/s): a preset
        for the device is ``TrackerSettings.preset(name, device)``
        (``scenarios.make_config`` does that for a tracker named). The loop runs at
        the device's sample rate (``ts``).
    noise : the bench's noise (default ``NoiseModel.for_device(device)``: the device
        file's floor, the low-frequency part scaled to the device; the paper's
        device: ``NoiseModel()``). A device that states no floor needs one given.
    controller : the drive controller K_x (``resotrack.controller.load``, a record of
        ``resotrack design``); default the shipped K_x, which is the paper's device's
        at 62.5 kHz: a device at another rate without a controller is refused (one
        line: design one), and one designed for another device or rate is refused
        naming both (``resotrack.controller.check_for``).

    u_limit : actuator saturation, V. Default 10 V, a typical drive-electrode rail.
    amplitude : A_x, V (0.5). ramp_s : its ramp from 0, s (4). ramp : 'raised-cosine' or 'linear'.
    rbs_amplitude : the excitation's amplitude, V (None: the tracker's; 0 turns it off).
    excitation : 'rbs', 'narrowband' or 'none' (None: the tracker's). Both override
        the tracker's ``excitation`` settings (``effective_tracker``).
    block_s : simulated time per core call, s (at most 0.01).
    peaks_from_s : u_peak and eps_peak count from here, s (4; ``make_config``: the device's,
        4 s in its resonator's time constant, ``_core.bench_for_device``; the JSON's ``peaks_from_s``).
    omega_err_from_s : the frequency error counts from here, s (30).
    extra_pole_drift : relative change of the instrumentation pole k_f per °C from
        30 °C, 1/°C (0: fixed; a bench where the phase at resonance drifts). The former
        name of the device's ``extra_pole_temp_coeff`` (set into the device here; the
        device's other drifts, ``resotrack.device.DRIFTS``, have no other name).
    precision : the float type the loop's tracker runs in, 'f64' (default) or 'f32'
        (the float32 tracker of a drive card, the core's ``Tracker32``: the trackers
        ``_core.runs_in_float32`` accepts, listed by ``float32_trackers()``; adaptive
        mode only). The plant,
        the noise, the controller and the metrics stay float64, as the physical
        world would: u(t-1) and x(t) (V) are rounded to float32 going into the
        tracker, x_ref (V) comes back exactly, and omega_ref (rad/s) is the
        frequency its phase accumulator generates (2^32 counts per turn: steps of
        9.1e-5 rad/s).
    """

    profile: Profile = field(default_factory=lambda: constant(30.0, 70.0))
    mode: str = "adaptive"
    tracker: TrackerSettings = DEFAULT
    noise: NoiseModel | None = None
    seed: int = 0
    duration_s: float | None = None
    u_limit: float = _BENCH["u_limit"]
    amplitude: float = _BENCH["amplitude"]
    ramp_s: float = _BENCH["ramp_s"]
    ramp: str = _BENCH["ramp"]
    rbs_amplitude: float | None = None
    excitation: str | None = None
    block_s: float = 0.01
    peaks_from_s: float = _BENCH["peaks_from_s"]
    omega_err_from_s: float = _BENCH["omega_err_from_s"]
    device: Device = NOMINAL_DEVICE
    faults: tuple = ()
    extra_pole_drift: float = 0.0
    precision: str = "f64"
    controller: DiscreteController | None = field(default=None, compare=False)

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode: must be one of {', '.join(MODES)}, got {self.mode!r}")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**64):
            raise ValueError(f"seed: must be an integer in [0, 2**64), got {self.seed!r}")
        d = self.duration
        if not (math.isfinite(d) and d > 0):
            raise ValueError(f"duration_s: must be finite and > 0 s, got {d!r}")
        if not (0 < self.block_s <= 0.01 + 1e-12):
            raise ValueError(f"block_s: must be in (0, 0.01] s, got {self.block_s!r}")
        for name in ("u_limit", "amplitude", "ramp_s", "rbs_amplitude", "peaks_from_s", "omega_err_from_s"):
            v = getattr(self, name)
            if v is None and name == "rbs_amplitude":
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")
        if self.u_limit <= 0:
            raise ValueError(f"u_limit: must be > 0 V, got {self.u_limit!r}")
        if not all(isinstance(f, Fault) for f in self.faults):
            raise ValueError("faults: must be a tuple of Fault")
        for f in self.faults:
            if f.start_s >= d:
                raise ValueError(f"faults: {f.kind} starts at {f.start_s:g} s, not before the run's end at {d:g} s "
                                 f"(duration_s); it would never happen")
        if not isinstance(self.tracker, TrackerSettings):
            raise ValueError("tracker: must be a TrackerSettings")
        if self.excitation not in (None, "rbs", "narrowband", "none"):
            raise ValueError(f"excitation: must be 'rbs', 'narrowband' or 'none', got {self.excitation!r}")
        if not isinstance(self.device, Device):
            raise ValueError("device: must be a resotrack.device.Device")
        if self.extra_pole_drift:
            c = self.device.extra_pole_temp_coeff
            if c and c != self.extra_pole_drift:
                raise ValueError(f"extra_pole_drift: {self.extra_pole_drift!r} conflicts with the device's "
                                 f"extra_pole_temp_coeff {c!r} (the same drift; give one)")
            object.__setattr__(self, "device", replace(self.device, extra_pole_temp_coeff=self.extra_pole_drift))
            object.__setattr__(self, "extra_pole_drift", 0.0)
        if self.noise is None:
            object.__setattr__(self, "noise", NoiseModel.for_device(self.device))
        if not isinstance(self.noise, NoiseModel):
            raise ValueError("noise: must be a resotrack.noise.NoiseModel")
        self.noise.core_args(self.ts)  # a cut-off at or above the device's Nyquist is refused here
        if self.controller is not None and not isinstance(self.controller, DiscreteController):
            raise ValueError("controller: must be a resotrack.controller.DiscreteController (controller.load(FILE))")
        check_loop_controller(self.controller, self.device)
        if self.precision not in _core.PRECISIONS:
            raise ValueError(f"precision: must be one of {', '.join(map(repr, _core.PRECISIONS))}, "
                             f"got {self.precision!r}")
        if self.precision != "f64":
            if self.mode != "adaptive":
                raise ValueError(f"precision: {self.precision!r} runs the adaptive loop's tracker; "
                                 f"mode {self.mode!r} has none (use 'f64')")
            if not _core.runs_in_float32(self.effective_tracker().settings()):
                raise ValueError(f"precision: the tracker {self.tracker.name!r} (lock={self.tracker.lock!r}) "
                                 f"cannot run in float32; the trackers that can: "
                                 f"{', '.join(float32_trackers())}")

    def effective_tracker(self) -> TrackerSettings:
        """The tracker with the run's excitation overrides applied."""
        t = self.tracker
        kind = t.excitation if self.excitation is None else (None if self.excitation == "none" else self.excitation)
        if kind is None and self.rbs_amplitude and self.excitation is None:
            kind = "rbs"  # an amplitude asked of a tracker without excitation: the RBS
        amp = t.excitation_amplitude if self.rbs_amplitude is None else float(self.rbs_amplitude)
        if (kind, amp) == (t.excitation, t.excitation_amplitude):
            return t
        return replace(t, excitation=kind, excitation_amplitude=amp)

    @property
    def ts(self) -> float:
        """The loop's sampling time, s: the device's (the paper's: 1.6e-5)."""
        return self.device.sample_period

    @property
    def drive_controller(self) -> DiscreteController:
        """The controller the loop runs: ``controller``, else the shipped K_x."""
        return shipped() if self.controller is None else self.controller

    @property
    def plant(self) -> DriveMass:
        """The device's drive mass at 30 °C."""
        return self.device.model()

    @property
    def duration(self) -> float:
        return float(self.duration_s if self.duration_s is not None else self.profile.duration_s)


def float32_trackers() -> list:
    """The named trackers that run in float32 (``SimConfig(precision='f32')``), by the
    core's rule (``_core.runs_in_float32``)."""
    return [name for name, s in _core.tracker_presets().items() if _core.runs_in_float32(s)]


def _samples(seconds: float, ts: float = TS) -> int:
    return int(round(seconds / ts))


def check_loop_controller(controller: DiscreteController | None, device: Device) -> None:
    """Refuse a loop whose controller cannot drive ``device``: a controller designed for
    another device or rate (naming both, ``resotrack.controller.check_for``), or none
    given for a device sampled at another rate than the shipped K_x's (the paper's
    device's), with the command that designs one."""
    if controller is not None:
        check_controller_for(controller, device, device.sample_period)
        return
    k = shipped()
    if not math.isclose(k.dt, device.sample_period, rel_tol=1e-9):
        label = f"the device {device.name!r}" if device.name else "the device"
        raise ValueError(f"controller: none given, and the shipped K_x (designed for the paper's device at "
                         f"{1.0 / k.dt:g} Hz) cannot drive {label} at {device.sample_rate:g} Hz: design one "
                         f"(resotrack design --device FILE --out K.json) and pass it (--controller K.json)")


def build_loop(cfg: SimConfig, controller: DiscreteController | None = None) -> "_core.ClosedLoop":
    """The Rust closed loop for ``cfg`` at its device's sampling time (at rest, nothing
    run yet); ``controller`` (default ``cfg``'s) is checked against the device."""
    dev = cfg.device
    if controller is not None:
        check_loop_controller(controller, dev)
    k = controller or cfg.drive_controller
    ts = cfg.ts
    plant0 = dev.plant_at(float(dev.omega_r_at(cfg.profile.temperature(0.0))))
    # The core's one list of bench inputs (_core.BENCH_KEYS): the loop's own three, and
    # every other read from the SimConfig field of its name (a bench key the core adds
    # is a SimConfig field, and nothing here changes).
    loop_own = dict(ts=ts, mode=cfg.mode, omega_nominal=dev.resonance)
    bench = {k: loop_own[k] if k in loop_own else getattr(cfg, k) for k in _core.BENCH_KEYS}
    plant = dict(xi=plant0.xi, omega_n=plant0.omega_n, k=plant0.k, kf=plant0.kf)
    loop = _core.ClosedLoop(
        bench=bench, plant=plant, controller=k.core(), noise=cfg.noise.core_args(ts),
        tracker=cfg.effective_tracker().settings(), theta0=list(cfg.effective_tracker().theta0_for(dev, ts)),
        omega_start=dev.resonance,
        seed=cfg.seed, precision=cfg.precision,
    )
    if dev.drifting:  # the drifts at the profile's start (simulate moves them block by block)
        d = {k: float(np.asarray(v)) for k, v in dev.drifts_at(cfg.profile.temperature(0.0)).items()}
        if dev.extra_pole_temp_coeff:
            loop.set_extra_pole(d["kf"])
        if dev.damping_temp_coeff or dev.gain_temp_coeff:
            loop.set_damping_gain(d["xi"], d["k"])
        loop.set_coupling(d["delay"], d["feedthrough_v"])
    return loop


class Progress:
    """A progress bar on stderr, shown only for runs that take more than a second."""

    def __init__(self, total: float, label: str, enabled: bool = True, stream=None):
        self.total, self.label, self.enabled = total, label, enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.last = self.t0
        self.shown = False
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.next_pct = 25

    def update(self, done: float):
        if not self.enabled:
            return
        now = time.perf_counter()
        el = now - self.t0
        frac = done / self.total if self.total else 1.0
        if not self.shown:
            # Show once the run is known to last more than a second.
            if el < 0.25 or (frac > 0 and el / frac < 1.0):
                return
            self.shown = True
        if self.tty:
            if now - self.last < 0.1 and frac < 1:
                return
            n = int(30 * frac)
            eta = el / frac - el if frac > 0 else float("nan")
            self.stream.write(f"\r{self.label} [{'#' * n}{'-' * (30 - n)}] {100 * frac:5.1f}% {el:5.1f} s, ~{eta:4.0f} s left")
            self.stream.flush()
        elif 100 * frac >= self.next_pct or frac >= 1:
            self.stream.write(f"{self.label}: {100 * frac:3.0f}% ({el:.1f} s)\n")
            self.next_pct = 25 * (int(100 * frac) // 25 + 1)
        self.last = now

    def close(self):
        if self.enabled and self.shown and self.tty:
            self.stream.write("\n")
            self.stream.flush()


@dataclass
class SimResult:
    """Per-block traces (one row per block of ``block_s``) and the run's figures of merit.

    t : block start times, s. u_min/u_max, eps_min/eps_max : V over each block.
    omega_ref : frequency the reference was generated at, rad/s. omega_hat : the
    estimate of the current theta (rad/s, NaN if none). omega_r : true resonance, rad/s.
    temperature : °C. damping_hat, gain_hat : the model's damping ratio and |G| at its
    resonance (V/V) at each block's end, beside the true plant's damping and gain (NaN
    for a tracker that identifies no model, and outside the adaptive mode).
    metrics : u_peak, eps_peak (V, t >= 4 s), omega_err_peak,
    omega_err_rms (rad/s, t >= 30 s), damping_err_peak and gain_err_peak (the model's
    damping ratio and abs(G) at its resonance against the true plant's, relative, largest
    after t >= 30 s; None for a tracker that identifies no model), damping_avg_err_peak and
    gain_avg_err_peak (the same reads from 30 s on, low-passed over read-outs with the time
    constant readout_average_s: ``averaged_readout``), samples, wall_s,
    counters and warnings (a
    device outside the shipped controller's band, see ``resotrack.device``).
    """

    config: SimConfig
    t: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    eps_min: np.ndarray
    eps_max: np.ndarray
    omega_ref: np.ndarray
    omega_hat: np.ndarray
    omega_r: np.ndarray
    temperature: np.ndarray
    metrics: dict
    damping_hat: np.ndarray | None = None
    damping: np.ndarray | None = None
    gain_hat: np.ndarray | None = None
    gain: np.ndarray | None = None

    TRACES = ("t", "u_min", "u_max", "eps_min", "eps_max", "omega_ref", "omega_hat", "omega_r", "temperature",
              "damping_hat", "damping", "gain_hat", "gain")

    def save_npz(self, path):
        """Writes the traces and the metrics (as strict JSON text) to an .npz file."""
        from .jsonout import dumps

        np.savez_compressed(path, **{k: getattr(self, k) for k in self.TRACES}, metrics=dumps(self.metrics))

    def summary(self) -> dict:
        """The JSON record: metrics plus the configuration that produced them."""
        c = self.config
        return {
            **self.metrics,
            "mode": c.mode,
            "tracker": asdict(c.tracker) if c.mode == "adaptive" else None,
            "precision": c.precision,
            "profile": c.profile.name,
            "duration_s": c.duration,
            "seed": c.seed,
            "noise": asdict(c.noise),
            "u_limit": c.u_limit,
            "device": c.device.asdict(),
            "rate_hz": c.device.sample_rate,
            "controller": controller_description(c.drive_controller),
            "faults_injected": [asdict(f) for f in c.faults],
        }


def controller_description(k: DiscreteController) -> dict:
    """What drove the run, for the JSON: the shipped K_x, or the device and window a
    designed controller's record names (``resotrack design``), with its sampling time."""
    rec = k.info.get("device")
    if rec is None:
        return {"designed_for": "the paper's device (the shipped K_x)", "ts": k.dt, "window_rad_s": list(CONTROLLER_BAND)}
    return {"designed_for": {f: rec.get(f) for f in ("resonance", "damping", "gain", "extra_pole")}, "ts": k.dt,
            "window_rad_s": rec.get("window_rad_s")}


def _block_edges(cfg: SimConfig, total: int, block: int) -> np.ndarray:
    """Sample indices where blocks start: every ``block`` samples and at every fault edge."""
    edges = set(range(0, total, block))
    for f in cfg.faults:
        for t in (f.start_s, f.end_s):
            k = _samples(t, cfg.ts)
            if 0 < k < total:
                edges.add(k)
    return np.array(sorted(edges) + [total], dtype=np.int64)


def recovery_time(res: "SimResult", fault: Fault, window_s: float = RECOVERY_WINDOW_S,
                  omega_tol: float | None = None, u_factor: float = RECOVERY_U_FACTOR):
    """Seconds after ``fault`` ends until, over a whole ``window_s`` window, |omega_ref - omega_r|
    <= omega_tol and max |u| <= u_factor times its value in the ``window_s`` before the fault.
    None if that never happens. ``omega_tol`` (rad/s) defaults to ``LOCK_TOLERANCE`` in the
    run's device's half-widths (1 rad/s on the paper's device)."""
    if omega_tol is None:
        omega_tol = device_rad_s(LOCK_TOLERANCE, res.config.device)
    t, u = res.t, np.maximum(np.abs(res.u_min), np.abs(res.u_max))
    err = np.abs(res.omega_ref - res.omega_r)
    pre = (t >= fault.start_s - window_s) & (t < fault.start_s)
    if not pre.any():
        return None
    u_pre = u[pre].max()
    good = (err <= omega_tol) & (u <= u_factor * u_pre)
    # the first block after the end from which a whole window is good
    bad_after = np.flatnonzero(~good)
    for i in np.flatnonzero(t >= fault.end_s):
        w_end = t[i] + window_s
        if w_end > t[-1]:
            return None
        nxt = bad_after[bad_after >= i]
        if len(nxt) == 0 or t[nxt[0]] >= w_end:
            return float(t[i] - fault.end_s)
    return None


def lock_time(t, omega_ref, omega_r, tol: float = LOCK_TOLERANCE):
    """The first block start (s) from which |omega_ref - omega_r| <= ``tol`` (rad/s)
    holds in every block to the end of the run; None if the last block is off."""
    off = np.flatnonzero(np.abs(np.asarray(omega_ref) - np.asarray(omega_r)) > tol)
    if len(off) == 0:
        return float(t[0]) if len(t) else None
    if off[-1] == len(t) - 1:
        return None
    return float(t[off[-1] + 1])


def _loop_description(cfg: SimConfig) -> dict:
    """What drove a recorded run (``resotrack.recording.Recording.loop``): the mode, the
    tracker and its settings, the device and the reference, as ``build_loop`` sets them."""
    adaptive = cfg.mode == "adaptive"
    dev = cfg.device
    return {"mode": cfg.mode, "tracker": cfg.tracker.name if adaptive else None,
            "settings": cfg.effective_tracker().settings() if adaptive else None,
            "precision": cfg.precision, "device": dev.asdict(), "omega_start": dev.resonance,
            "amplitude": cfg.amplitude, "ramp_s": cfg.ramp_s, "ramp": cfg.ramp,
            "theta0": [float(v) for v in (cfg.effective_tracker().theta0_for(dev, cfg.ts) if adaptive
                                          else dev.theta(cfg.ts))]}


@dataclass
class _Plan:
    """The blocks of a run and what each is handed: where they start (samples), the
    chamber's temperature and the true resonance at their middles (rad/s, a freq-step
    included), the fault bits, the instrumentation pole (rad/s) and the device warnings."""

    total: int
    edges: np.ndarray
    lengths: np.ndarray
    t: np.ndarray
    temperature: np.ndarray
    omega_r: np.ndarray
    bits: np.ndarray
    kf: np.ndarray
    warnings: list
    drift: dict | None = None
    """The device's drifting quantities at each block (``Device.drifts_at``), None without drifts."""
    coupling: np.ndarray | None = None
    """(delay s, feedthrough V/V) per block when the front end has either, else None."""
    plant_drift: bool = False
    kf_drift: bool = False


def _plan(cfg: SimConfig, controller: DiscreteController | None) -> _Plan:
    """The run's blocks and their inputs, at the device's sampling time; warns for a
    resonance outside the band the controller was checked for."""
    ts = cfg.ts
    total = _samples(cfg.duration, ts)
    edges = _block_edges(cfg, total, max(1, _samples(cfg.block_s, ts)))
    lengths = np.diff(edges)
    t = edges[:-1] * ts
    temperature = cfg.profile.temperature(t + 0.5 * lengths * ts)
    omega_r = cfg.device.omega_r_at(temperature)
    k = controller if controller is not None else cfg.controller
    designed = k.info.get("device") if k is not None else None  # resotrack design's record
    band = dict(band=tuple(designed["window_rad_s"]), controller="the controller") if designed else {}
    device_warnings = cfg.device.warnings(float(omega_r.min()), float(omega_r.max()), **band) if len(omega_r) else []
    dev = cfg.device
    design_gain = float(designed["gain"]) if designed else NOMINAL_DEVICE.gain
    if dev.gain != design_gain:  # a gain the controller was not designed for: refused if its loop is unstable
        from .controller import check_gain_stable

        check_gain_stable(controller or cfg.drive_controller, dev, design_gain)
    _warn_device(device_warnings)
    drift = dev.drifts_at(temperature) if dev.drifting else None
    if drift is not None:
        for key, name, bad in (("extra_pole_temp_coeff", "k_f", ~(drift["kf"] > 0)),
                               ("damping_temp_coeff", "xi", ~((drift["xi"] > 0) & (drift["xi"] < 2 ** -0.5))),
                               ("gain_temp_coeff", "k", np.sign(drift["k"]) != np.sign(dev.gain)),
                               ("delay_temp_coeff", "the delay",
                                ~((drift["delay"] >= 0) & (drift["delay"] <= MAX_DELAY_SAMPLES * ts)))):
            if bad.any():
                raise ValueError(f"{key}: {name} leaves its range over the profile (first at "
                                 f"{float(temperature[np.flatnonzero(bad)[0]]):g} °C)")
    if drift is not None:
        from .controller import check_drifts_stable

        # Over the device's operating range (a device the loop cannot hold there is refused, whatever
        # the profile) and the profile's own span.
        span = [*(np.linspace(*dev.temperature_range, 5) if dev.temperature_range is not None else []),
                float(temperature.min()), float(temperature.max())]
        check_drifts_stable(controller or cfg.drive_controller, dev, span)
    coupling = (np.column_stack([drift["delay"], drift["feedthrough_v"]])
                if drift is not None and (dev.coupled or dev.delay_temp_coeff or dev.feedthrough_temp_coeff) else None)
    kf = drift["kf"] if drift is not None else np.full(len(t), cfg.plant.kf)
    bits = np.zeros(len(t), dtype=np.int64)
    step = device_rad_s(FREQ_STEP, cfg.device)
    for f in cfg.faults:
        on = np.array([f.active(x) for x in t])
        if f.kind == "freq-step":
            omega_r = omega_r + step * on
        else:
            bits |= FAULT_BITS[f.kind] * on
    return _Plan(total, edges, lengths, t, temperature, omega_r, bits, kf, device_warnings, drift=drift,
                 coupling=coupling, plant_drift=drift is not None and bool(dev.damping_temp_coeff or dev.gain_temp_coeff),
                 kf_drift=drift is not None and bool(dev.extra_pole_temp_coeff))


def _run_blocks(loop, cfg: SimConfig, plan: _Plan, progress: bool, record) -> tuple:
    """Runs every block of ``plan`` through ``loop``; the per-block stats (n, 6), the model's
    read-out beside the plant's (n, 6: omega, xi, |G| of each; NaN for a tracker that
    identifies no model) and the wall time, s. ``record``: the per-sample u and x streamed to this .npz (removed if
    the run is interrupted)."""
    stats = np.empty((len(plan.t), 6))
    readout = cfg.mode == "adaptive"
    reads = np.full((len(plan.t), 6), np.nan)  # the model's (omega, xi, |G|) and the plant's beside them
    label = cfg.tracker.name if cfg.mode == "adaptive" else cfg.mode
    bar = Progress(cfg.duration, f"simulate {label}", enabled=progress)
    writer = None
    if record is not None:
        from .recording import RecordingWriter

        writer = RecordingWriter(record, plan.total, cfg.ts, loop=_loop_description(cfg))
    t0 = time.perf_counter()
    try:
        for i in range(len(plan.t)):
            if plan.kf_drift and (i == 0 or plan.kf[i] != plan.kf[i - 1]):
                loop.set_extra_pole(float(plan.kf[i]))
            xi, k = (plan.drift["xi"], plan.drift["k"]) if plan.plant_drift else (None, None)
            if plan.plant_drift and (i == 0 or xi[i] != xi[i - 1] or k[i] != k[i - 1]):
                loop.set_damping_gain(float(xi[i]), float(k[i]))
            c = plan.coupling
            if c is not None and (i == 0 or (c[i] != c[i - 1]).any()):
                loop.set_coupling(float(c[i, 0]), float(c[i, 1]))
            n, w, bits = int(plan.lengths[i]), float(plan.omega_r[i]), int(plan.bits[i])
            if writer is None:
                st = loop.run_block(n, w, faults=bits)
            else:
                st, tr = loop.run_block(n, w, traces=True, faults=bits)
                writer.write(tr["u"], tr["x"])
            stats[i] = st.as_tuple()
            if readout:
                r = loop.model_readout()
                if r is None:  # a tracker that identifies no model (the phase loop)
                    readout = False
                else:
                    reads[i, :3] = r
                    reads[i, 3:] = loop.plant_readout()
            if i % 200 == 0 or i == len(plan.t) - 1:
                bar.update(plan.edges[i + 1] * cfg.ts)
        if writer is not None:
            writer.close()
            writer = None
    finally:
        if writer is not None:  # interrupted: leave no half-written file
            try:
                writer.close()
            except ValueError:
                pass
            writer.path.unlink(missing_ok=True)
    bar.close()
    return stats, reads, time.perf_counter() - t0


def _metrics(cfg: SimConfig, loop, plan: _Plan, stats: np.ndarray, reads: np.ndarray, wall: float) -> dict:
    """The run's figures of merit (the JSON's), from the loop's and the per-block stats."""
    m = dict(loop.metrics())
    # The frequency the reference is handed at the end: the tracker's, or the mode's own.
    m["omega_ref_final"] = float(loop.omega_ref) if cfg.mode == "adaptive" else float(stats[-1, 4])
    m["wall_s"] = wall
    for k in ("u_peak", "eps_peak", "omega_err_peak", "omega_err_rms"):
        m[k] = float(m[k])
    # A figure of merit over a window that holds no sample is no number (NaN, written
    # as null in JSON), not the 0 the empty maximum starts from; the notes say why.
    notes = []
    for keys, name, from_s in ((("u_peak", "eps_peak"), "peaks_from_s", cfg.peaks_from_s),
                               (("omega_err_peak", "omega_err_rms"), "omega_err_from_s", cfg.omega_err_from_s)):
        if plan.total <= _samples(from_s, cfg.ts):
            for k in keys:
                m[k] = float("nan")
            notes.append(f"{' and '.join(keys)}: no value, they count from {name} = {from_s:g} s "
                         f"and the run lasts {cfg.duration:g} s")
    if notes:
        m["notes"] = notes
    # Before the first injected fault (a spike is a reading beyond the range by design, and
    # a loop knocked off its resonance may pump x past it: the fault's doing, reported as such).
    device_warnings = plan.warnings
    clean = plan.t < min((f.start_s for f in cfg.faults), default=math.inf)
    eps_max = float(np.abs(stats[clean, 2:4]).max()) if clean.any() else 0.0
    if eps_max > cfg.u_limit:  # the card reads x within its rail: beyond it the run means nothing
        note = (f"x: the tracking error reached {eps_max:.4g} V, beyond the measurement range (the card's "
                f"±{cfg.u_limit:g} V): the device (gain {cfg.device.gain:g} V/V) does not fit this bench, its results "
                f"are not measurements")
        device_warnings = [*device_warnings, note]
        _warn_device([note])
    hw = cfg.device.half_width
    tol = device_rad_s(LOCK_TOLERANCE, cfg.device)
    m["saturated_s"] = m["saturated_samples"] * cfg.ts
    m["lock_s"] = lock_time(plan.t, stats[:, 4], plan.omega_r, tol)
    m["half_width_rad_s"] = hw
    m["omega_err_peak_half_widths"] = m["omega_err_peak"] / hw
    m["lock_tolerance_half_widths"] = half_widths(LOCK_TOLERANCE)
    m["lock_tolerance_rad_s"] = tol
    m["peaks_from_s"] = cfg.peaks_from_s  # u_peak's and eps_peak's start (the device's: bench_for_device)
    m["warnings"] = device_warnings
    # The model's damping and gain against the truth along the profile (relative), from the
    # frequency error's start; no value (null) for a tracker that identifies no model.
    late = plan.t >= cfg.omega_err_from_s
    for name, col in (("damping_err_peak", 1), ("gain_err_peak", 2)):
        rel = np.abs(reads[late, col] / reads[late, col + 3] - 1.0)
        m[name] = float(np.nanmax(rel)) if late.any() and np.isfinite(rel).any() else None
    # The same read averaged over read-outs (issue 23 §2): a slow quantity read through a low-pass.
    tau = readout_average_s(cfg.device)
    m["readout_average_s"] = tau
    for name, col in (("damping_avg_err_peak", 1), ("gain_avg_err_peak", 2)):
        avg = averaged_readout(plan.t[late], reads[late, col], tau)
        m[name] = (float(np.max(np.abs(avg / reads[late, col + 3] - 1.0)))
                   if avg is not None else None)
    return m


READOUT_AVERAGE_S = 3.0
"""The time constant of the averaged damping and gain read-outs on the paper's device, s (1.3 of
its resonator's time constants 1 / (xi omega_r)): the reads scatter by 0.2-0.8 % (gain) read-out to
read-out and the true gain moves by less than 0.01 % in 3 s along the profiles (docs/drifts.md)."""


def readout_average_s(device: Device) -> float:
    """``READOUT_AVERAGE_S`` for ``device``, in its resonator's time constants (s)."""
    return READOUT_AVERAGE_S * (NOMINAL_DEVICE.half_width / device.half_width)


def averaged_readout(t, reads, tau_s: float):
    """The read-outs ``reads`` (at times ``t``, s; NaN where none) low-passed by a first-order filter of
    time constant ``tau_s`` (``scipy.signal.lfilter``), started at the first finite read (None: none)."""
    from scipy.signal import lfilter

    t = np.asarray(t, dtype=float)
    r = np.asarray(reads, dtype=float)
    ok = np.isfinite(r)
    if len(r) < 2 or not ok.any():
        return None
    r = r.copy()
    r[~ok] = np.interp(t[~ok], t[ok], r[ok])  # a missing read holds the neighbours' line
    a = min(1.0, float(t[1] - t[0]) / tau_s)
    return lfilter([a], [1.0, a - 1.0], r - r[0]) + r[0]


def simulate(cfg: SimConfig, progress: bool = True, controller: DiscreteController | None = None,
             record=None) -> SimResult:
    """Runs ``cfg`` at its device's sampling time and returns its traces and metrics.
    Deterministic for a given seed.

    controller : DiscreteController, optional
        The drive controller (default ``cfg.controller``, else the shipped K_x),
        refused for another device or rate.
    record : path, optional
        Also write the per-sample u (the actuation applied, after saturation, V)
        and x (the measurement, V) with ts to this .npz, streamed as the run goes
        (``resotrack track`` replays it).
    """
    cfg.profile.check(cfg.device)  # warns (ProfileWarning) if the profile leaves the device's range or rate
    loop = build_loop(cfg, controller)
    plan = _plan(cfg, controller)
    stats, reads, wall = _run_blocks(loop, cfg, plan, progress, record)
    m = _metrics(cfg, loop, plan, stats, reads, wall)
    res = SimResult(cfg, plan.t, stats[:, 0], stats[:, 1], stats[:, 2], stats[:, 3], stats[:, 4], stats[:, 5],
                    plan.omega_r, plan.temperature, m, damping_hat=reads[:, 1], damping=reads[:, 4],
                    gain_hat=reads[:, 2], gain=reads[:, 5])
    if cfg.faults:
        m["faults"] = [{"kind": f.kind, "start_s": f.start_s, "duration_s": f.duration_s,
                        "recovered_s": recovery_time(res, f)} for f in cfg.faults]
        # the rule of recovered_s (recovery_time): its frequency tolerance is lock_tolerance_*
        m["recovery_window_s"] = RECOVERY_WINDOW_S
        m["recovery_u_factor"] = RECOVERY_U_FACTOR
        w = res.omega_ref[plan.t >= min(f.start_s for f in cfg.faults)]
        m["omega_ref_range_after_faults"] = [float(w.min()), float(w.max())] if len(w) else None
    return res
