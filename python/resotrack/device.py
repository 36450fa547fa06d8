"""The device: one drive mode described once, in a TOML device file.

A device file (``resotrack ... --device FILE``, ``Device.load(path)``,
``Device.to_toml(path)``) holds flat keys, each the attribute of the same name
(SI units; the format with every key: ``docs/device-file.md``)::

    name = "my-gyro"                 # a label (optional)
    sample_rate = 250000.0           # Hz
    resonance = 94247.78             # omega_r at reference_temperature, rad/s
    damping = 1.6667e-5              # xi, in (0, 1/sqrt(2))
    gain = -5.46e-5                  # k, V/V
    extra_pole = 57000.0             # k_f, rad/s
    # the thermal law ...
    reference_temperature = 30.0     # °C
    temp_coeff = -1.0                # rad/s per °C
    temperature_range = [-10.0, 70.0]
    max_temp_rate = 0.05             # °C/s
    # ... or the window and the drift rate directly (they win over the law's)
    window = [94200.0, 94300.0]      # rad/s
    drift_rate = 0.1                 # rad/s per s
    drive_amplitude = 0.5            # A_x, V
    u_limit = 10.0                   # actuator rail, V
    noise_floor = 1e-4               # V rms (optional: unknown)
    model_theta = [b1, b2, b3, f1, f2, f3]   # eq. (6) at sample_rate (optional: ZOH)
    model_theta_sd = [...]           # its 6 standard deviations (optional: written by
                                     # resotrack identify; the trackers' P(0) follows)
    # the drifts of a real drive loop (optional, each 0 by default: docs/drifts.md)
    delay = 0.0                      # front-end delay at reference_temperature, s
    delay_temp_coeff = 0.0           # s per °C
    feedthrough = 0.0                # u -> x coupling, a signed ratio of |G| at resonance
    feedthrough_temp_coeff = 0.0     # relative, per °C
    damping_temp_coeff = 0.0         # relative, per °C
    gain_temp_coeff = 0.0            # relative, per °C
    extra_pole_temp_coeff = 0.0      # relative, per °C

The paper's device is ``resotrack/data/paper.toml`` (package data), the default
of every command, ``Device.paper(**overrides)``, and the default of ``Device()``'s
fields but its ``sample_rate``, which ``Device()`` requires (a rate is never assumed
for a device that is not named the paper's): read from there, nowhere else
(``tests/test_single_source.py`` checks the core's constants equal it). Unknown
keys are refused by name; impossible values naming the conflict (a resonance at or
above Nyquist, a damping outside (0, 1/sqrt(2)), a window crossing zero or Nyquist
or not holding the resonance).

A device drives a simulation (plant, thermal law, the tracker's starting model,
where the reference starts) and every tracker setting that depends on it
(``TrackerSettings.preset(name, device)``, derived in the core's ``presets.rs``,
``for_device``). The shipped controller was designed and checked for the paper's
device at 62.5 kHz over its operating range; a run whose resonance leaves that
band (``CONTROLLER_BAND``) gets a warning (``Device.warnings``), and a device
sampled at another rate cannot be simulated with it (refused, see
``resotrack.simulation.build_loop``).
"""

from __future__ import annotations

import math
import sys
import warnings
from dataclasses import asdict, dataclass, field, fields, replace
from importlib import resources
from pathlib import Path

import numpy as np

from . import _core, thermal
from .plant import NOMINAL, OMEGA_R_NOMINAL, DriveMass

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class DeviceWarning(UserWarning):
    """A device (or a run of it) outside the band the shipped controller was checked for."""


def _rr(xi: float) -> float:
    """omega_r / omega_n of a damping ratio xi."""
    return math.sqrt(1.0 - 2.0 * xi * xi)


def _read(path) -> dict:
    """The keys of a device file, TOML syntax errors as one ValueError line."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{p}: not a device file (TOML: {e})") from None


_PAPER_FILE = resources.files("resotrack") / "data" / "paper.toml"
"""The paper's device file (package data)."""
with _PAPER_FILE.open("rb") as _f:
    _PAPER = tomllib.load(_f)

_THERMAL = ("reference_temperature", "temp_coeff", "temperature_range", "max_temp_rate")
DRIFTS = ("delay", "delay_temp_coeff", "feedthrough", "feedthrough_temp_coeff", "damping_temp_coeff",
          "gain_temp_coeff", "extra_pole_temp_coeff")
"""The drifts of a real drive loop (issue 23, ``docs/drifts.md``), each 0 (none) unless given."""
NO_DRIFT = 0.0
"""Each drift's value when a device file leaves it out: none (the paper's device has none)."""
MAX_DELAY_SAMPLES = _core.MAX_DELAY_SAMPLES
"""The longest front-end delay the bench holds, samples (the core's ``front_end::MAX_DELAY_SAMPLES``)."""
FEEDTHROUGH_LIMIT = 0.5
"""|feedthrough ratio| at which the resonance's phase crossing disappears (|G_m + D| circle through 0)."""
_TRIM_POINTS = 41
"""Frequencies over the window the trimmed model is fitted at."""
_PAIRS = ("temperature_range", "window")


@dataclass(frozen=True)
class Device:
    """A drive mode: eq. (1)'s parameters, how its resonance moves, how it is driven.

    Parameters
    ----------
    name : str
        A label.
    sample_rate : float
        The rate u and x are sampled at, Hz (required: ``Device.paper()`` is the
        paper's device at its 62500 Hz).
    resonance : float
        omega_r at ``reference_temperature``, rad/s; below Nyquist, pi * sample_rate.
    damping : float
        xi, dimensionless, in (0, 1/sqrt(2)).
    gain : float
        k, V/V (nonzero).
    extra_pole : float
        k_f, the instrumentation pole, rad/s (> 0).
    reference_temperature : float or None
        The temperature ``resonance`` holds at, °C.
    temp_coeff : float or None
        d omega_r / dT, rad/s per °C.
    temperature_range : (float, float) or None
        The operating range, °C.
    max_temp_rate : float or None
        The fastest temperature change the device must tolerate, °C/s (> 0).
    window : (float, float) or None
        Where the resonance can be, rad/s (None: the thermal law over the range).
    drift_rate : float or None
        Its fastest drift, rad/s per s (None: |temp_coeff| * max_temp_rate).
    drive_amplitude : float
        A_x, the reference's amplitude, V (> 0).
    u_limit : float
        The actuator's rail, V (> 0).
    noise_floor : float or None
        The read-out's white floor, V rms (> 0; None: unknown).
    model_theta : tuple of 6 floats or None
        eq. (6)'s (b1, b2, b3, f1, f2, f3) at ``sample_rate`` (None: the ZOH of the
        continuous model, with the delay and feedthrough below fitted into B).
    model_theta_sd : tuple of 6 floats or None
        How well ``model_theta`` is known: its coefficients' standard deviations
        (dimensionless, >= 0, not all 0), from the fit that identified it (``resotrack
        identify`` writes them). The derived trackers start from P(0) = the largest
        variance over ``noise_floor``^2 (the core's ``DeviceParams::initial_covariance``);
        None (a nominal model, e.g. a data sheet's): the preset's P(0). Needs ``model_theta``.
    delay : float
        The front-end delay d at ``reference_temperature``, s, in [0, 16 samples]:
        x(t) = y(t - d) + D u(t - d) (0: none).
    delay_temp_coeff : float
        d delay / dT, s per °C.
    feedthrough : float
        The direct coupling D from u to x as a signed ratio r of the motional
        response's |G| at resonance at ``reference_temperature``: D = r sign(k) |G_r|;
        |r| < 0.5 over the operating range (0: none).
    feedthrough_temp_coeff : float
        Relative change of D per °C, 1/°C.
    damping_temp_coeff, gain_temp_coeff, extra_pole_temp_coeff : float
        Relative change of xi, k and k_f per °C from ``reference_temperature``, 1/°C.

    Either the thermal law (its four fields) or ``window`` and ``drift_rate`` must
    be given; given both, the window and the drift rate win.
    """

    damping: float = _PAPER["damping"]
    resonance: float = _PAPER["resonance"]
    temp_coeff: float | None = _PAPER["temp_coeff"]
    gain: float = _PAPER["gain"]
    extra_pole: float = _PAPER["extra_pole"]
    sample_rate: float | None = None
    reference_temperature: float | None = _PAPER["reference_temperature"]
    temperature_range: tuple | None = tuple(_PAPER["temperature_range"])
    max_temp_rate: float | None = _PAPER["max_temp_rate"]
    window: tuple | None = None
    drift_rate: float | None = None
    drive_amplitude: float = _PAPER["drive_amplitude"]
    u_limit: float = _PAPER["u_limit"]
    noise_floor: float | None = _PAPER["noise_floor"]
    model_theta: tuple | None = None
    model_theta_sd: tuple | None = None
    delay: float = NO_DRIFT
    delay_temp_coeff: float = NO_DRIFT
    feedthrough: float = NO_DRIFT
    feedthrough_temp_coeff: float = NO_DRIFT
    damping_temp_coeff: float = NO_DRIFT
    gain_temp_coeff: float = NO_DRIFT
    extra_pole_temp_coeff: float = NO_DRIFT
    name: str = field(default="", compare=False)

    FIELDS = ("damping", "resonance", "temp_coeff", "gain", "extra_pole") + DRIFTS
    """The fields the CLI's --damping/--resonance/--temp-coeff/--gain/--extra-pole (and --delay, ...,
    one option per drift) and a sweep's keys override."""

    def __post_init__(self):
        if self.sample_rate is None:
            raise ValueError("sample_rate: required, the rate u and x are sampled at (Hz); "
                             f"Device.paper(...) is the paper's device at its {_PAPER['sample_rate']:g} Hz")
        if not isinstance(self.name, str):
            raise ValueError(f"name: must be a string, got {self.name!r}")
        for f in fields(self):
            if f.name == "name":
                continue
            v = getattr(self, f.name)
            if v is None and f.name not in ("damping", "resonance", "gain", "extra_pole", "sample_rate",
                                             "drive_amplitude", "u_limit") + DRIFTS:
                continue
            n = 6 if f.name in ("model_theta", "model_theta_sd") else 2 if f.name in _PAIRS else 0
            if n:
                if isinstance(v, (str, bytes)) or not hasattr(v, "__len__") or len(v) != n:
                    raise ValueError(f"{f.name}: must be {n} numbers, got {v!r}")
                vals = tuple(v)
            else:
                vals = (v,)
            for x in vals:
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                    raise ValueError(f"{f.name}: must be {'finite numbers' if n else 'a finite number'}, got {v!r}")
            object.__setattr__(self, f.name, tuple(float(x) for x in vals) if n else float(v))
        if not self.sample_rate > 0:
            raise ValueError(f"sample_rate: must be > 0 Hz, got {self.sample_rate!r}")
        nyq = self.nyquist
        if not 0.0 < self.damping < 1.0 / math.sqrt(2.0):
            raise ValueError(f"damping: must be in (0, 0.7071) (a resonant mode), got {self.damping!r}")
        if self.resonance <= 0:
            raise ValueError(f"resonance: must be > 0 rad/s, got {self.resonance!r}")
        if self.resonance >= nyq:
            raise ValueError(f"resonance: {self.resonance:g} rad/s is at or above Nyquist, pi * sample_rate = "
                             f"{nyq:.2f} rad/s at {self.sample_rate:g} Hz")
        if self.gain == 0:
            raise ValueError("gain: must be nonzero")
        if self.extra_pole <= 0:
            raise ValueError(f"extra_pole: must be > 0 rad/s, got {self.extra_pole!r}")
        if self.model_theta_sd is not None:
            if self.model_theta is None:
                raise ValueError("model_theta_sd: given without model_theta (the standard deviations of which model?)")
            if min(self.model_theta_sd) < 0 or max(self.model_theta_sd) == 0:
                raise ValueError(f"model_theta_sd: must be standard deviations >= 0, not all 0, "
                                 f"got {self.model_theta_sd!r}")
        for k in ("drive_amplitude", "u_limit", "noise_floor", "max_temp_rate", "drift_rate"):
            v = getattr(self, k)
            if v is not None and not v > 0:
                raise ValueError(f"{k}: must be > 0, got {v!r}")
        law = [k for k in _THERMAL if getattr(self, k) is not None]
        if law and len(law) < len(_THERMAL):
            missing = [k for k in _THERMAL if getattr(self, k) is None]
            raise ValueError(f"{missing[0]}: missing; the thermal law needs {', '.join(_THERMAL)}")
        if not law and (self.window is None or self.drift_rate is None):
            missing = "window" if self.window is None else "drift_rate"
            raise ValueError(f"{missing}: missing; give the thermal law ({', '.join(_THERMAL)}) "
                             "or the window and drift_rate")
        if law and not self.temperature_range[0] < self.temperature_range[1]:
            raise ValueError(f"temperature_range: must be (low, high) with low < high, got {self.temperature_range}")
        if law and self.drift_rate is None and self.temp_coeff == 0:
            raise ValueError("temp_coeff: 0 gives no drift rate; give drift_rate (rad/s per s) directly")
        lo, hi = self.omega_window
        what = "window" if self.window is not None else "temperature_range"
        if not 0.0 < lo <= hi < nyq:
            raise ValueError(f"{what}: the window {lo:g}..{hi:g} rad/s crosses zero or Nyquist "
                             f"({nyq:.2f} rad/s at {self.sample_rate:g} Hz)")
        if not lo <= self.resonance <= hi:
            raise ValueError(f"resonance: {self.resonance:g} rad/s is outside the window {lo:g}..{hi:g} rad/s")
        self._check_drifts()

    def _check_drifts(self):
        """Refuses drifts the bench cannot hold over the operating range, one line naming the field."""
        if not any(getattr(self, k) for k in DRIFTS):
            return
        coeffs = [k for k in DRIFTS if k.endswith("_temp_coeff") and getattr(self, k)]
        if coeffs and self.temperature_range is None:
            raise ValueError(f"{coeffs[0]}: a drift with temperature needs the thermal law "
                             f"({', '.join(_THERMAL)}); this device has none")
        dmax = MAX_DELAY_SAMPLES * self.sample_period
        if not 0.0 <= self.delay <= dmax:
            raise ValueError(f"delay: must be in [0, {dmax:g}] s ({MAX_DELAY_SAMPLES} samples at "
                             f"{self.sample_rate:g} Hz, the longest the bench holds), got {self.delay!r}")
        if abs(self.feedthrough) >= FEEDTHROUGH_LIMIT:
            raise ValueError(f"feedthrough: |r| must be < {FEEDTHROUGH_LIMIT} (at 0.5 the coupling removes the "
                             f"resonance's phase crossing), got {self.feedthrough!r}")
        temps = (np.linspace(*self.temperature_range, 81) if self.temperature_range is not None
                 else np.array([0.0]))
        d = self.drifts_at(temps)
        for key, name, ok, what in (
                ("damping_temp_coeff", "xi", (d["xi"] > 0) & (d["xi"] < 1 / math.sqrt(2)), "in (0, 0.7071)"),
                ("gain_temp_coeff", "k", np.sign(d["k"]) == np.sign(self.gain), "nonzero with the sign of gain"),
                ("extra_pole_temp_coeff", "k_f", d["kf"] > 0, "> 0 rad/s"),
                ("delay_temp_coeff", "the delay", (d["delay"] >= 0) & (d["delay"] <= dmax), f"in [0, {dmax:g}] s")):
            if not ok.all():
                t = float(temps[np.flatnonzero(~ok)[0]])
                raise ValueError(f"{key}: {name} must stay {what} over the operating range "
                                 f"{self.temperature_range[0]:g}..{self.temperature_range[1]:g} °C, "
                                 f"and does not at {t:g} °C")
        if self.feedthrough:
            ratio = np.abs(d["feedthrough_v"]) / self.resonant_gain(d["xi"], d["k"], d["kf"], d["omega_r"])
            if not (ratio < FEEDTHROUGH_LIMIT).all():
                t = float(temps[np.flatnonzero(ratio >= FEEDTHROUGH_LIMIT)[0]])
                raise ValueError(f"feedthrough_temp_coeff: the feedthrough reaches {FEEDTHROUGH_LIMIT} of the "
                                 f"motional response at resonance at {t:g} °C inside the operating range "
                                 f"(there the resonance's phase crossing disappears)")

    # -- derived ----------------------------------------------------------------------------------
    @property
    def sample_period(self) -> float:
        """Ts = 1 / sample_rate, s (the paper's: 1.6e-5 exactly)."""
        return 1.0 / self.sample_rate

    @property
    def nyquist(self) -> float:
        """pi * sample_rate, rad/s."""
        return math.pi * self.sample_rate

    @property
    def omega_window(self) -> tuple:
        """Where the resonance can be, rad/s: ``window``, or the thermal law over the range."""
        if self.window is not None:
            return self.window
        a, b = (float(self.omega_r_at(t)) for t in self.temperature_range)
        return (min(a, b), max(a, b))

    @property
    def max_drift_rate(self) -> float:
        """The resonance's fastest drift, rad/s per s: ``drift_rate``, or |temp_coeff| * max_temp_rate."""
        return self.drift_rate if self.drift_rate is not None else abs(self.temp_coeff) * self.max_temp_rate

    @property
    def half_width(self) -> float:
        """xi * omega_r, rad/s: the resonance's half-width at half power (1 / the resonator's time constant)."""
        return self.damping * self.resonance

    def core_args(self) -> dict:
        """The device as the core takes it (``_core.tracker_presets(device=...)``, ``presets::DeviceParams``)."""
        return dict(ts=self.sample_period, omega_r=self.resonance, xi=self.damping, k=self.gain,
                    window=self.omega_window, drift_rate=self.max_drift_rate, amplitude=self.drive_amplitude,
                    u_limit=self.u_limit, noise_floor=self.noise_floor, model_theta_sd=self.model_theta_sd,
                    delay=self.delay)

    # -- the drifts (issue 23) -------------------------------------------------------------------
    @property
    def coupled(self) -> bool:
        """Whether the front end has a delay or a feedthrough at the reference temperature."""
        return bool(self.delay or self.feedthrough)

    @property
    def drifting(self) -> bool:
        """Whether any drift of ``DRIFTS`` is set."""
        return any(getattr(self, k) for k in DRIFTS)

    def resonant_gain(self, xi, k, kf, omega_r):
        """|G(e^{j omega_r Ts})| of the sampled motional path with its read-out pole (V/V), arrays
        broadcast: the continuous response at omega_r times the zero-order hold's sinc (the
        images the hold adds are 1e-5 of it near a resonance this sharp)."""
        xi, k, kf, w = (np.asarray(v, dtype=float) for v in (xi, k, kf, omega_r))
        wn = w / np.sqrt(1.0 - 2.0 * xi * xi)
        g = np.abs(k) / (np.abs(1.0 - (w / wn) ** 2 + 2j * xi * w / wn) * np.abs(1.0 + 1j * w / kf))
        x = 0.5 * w * self.sample_period
        return g * np.sin(x) / x

    @property
    def feedthrough_gain(self) -> float:
        """D at the reference temperature, V/V: the ratio ``feedthrough`` of the motional |G| at
        resonance (the exact sampled response), with the sign of the gain k."""
        if not self.feedthrough:
            return 0.0
        m = self.model()
        return float(self.feedthrough * math.copysign(abs(_response(m.theta(self.sample_period), self.resonance,
                                                                    self.sample_period)), self.gain))

    def drifts_at(self, temperature_c) -> dict:
        """The drifting quantities at temperature(s) (°C): xi, k (V/V), kf (rad/s), delay (s),
        feedthrough_v (D, V/V) and omega_r (rad/s); each ``x0 (1 + c (T - T_ref))`` (the delay:
        ``d0 + c (T - T_ref)``). Without a thermal law (no drift allowed), the values at T_ref."""
        t = np.asarray(temperature_c, dtype=float)
        dt = t - (self.reference_temperature if self.reference_temperature is not None else 0.0)
        w = self.omega_r_at(t) if self.temp_coeff is not None else np.full_like(t, self.resonance)
        return dict(xi=self.damping * (1.0 + self.damping_temp_coeff * dt),
                    k=self.gain * (1.0 + self.gain_temp_coeff * dt),
                    kf=self.extra_pole * (1.0 + self.extra_pole_temp_coeff * dt),
                    delay=self.delay + self.delay_temp_coeff * dt,
                    feedthrough_v=self.feedthrough_gain * (1.0 + self.feedthrough_temp_coeff * dt),
                    omega_r=w)

    def response_at(self, temperature_c: float, omega):
        """The sampled response x/u at ``omega`` (rad/s, a number or an array) at ``temperature_c``
        (°C), as the bench forms it: the plant's G(e^{j omega Ts}) delayed by d, plus D z^-(m+1)
        (m whole samples of d). The delay's factor e^{-j omega d} is exact for the response's
        fundamental; the hold's images it leaves out are 1e-5 of G near the resonance."""
        d = {k: float(np.asarray(v)) for k, v in self.drifts_at(temperature_c).items()}
        ts = self.sample_period
        m = DriveMass(xi=d["xi"], omega_n=d["omega_r"] / _rr(d["xi"]), k=d["k"], kf=d["kf"])
        return _coupled(_response(m.theta(ts), omega, ts), omega, d["delay"], d["feedthrough_v"], ts)

    def phase_at_resonance(self, temperature_c: float) -> float:
        """The phase of x/u at the true resonance at ``temperature_c`` (°C), rad: what a phase
        loop's target must be to lock there."""
        w = float(self.omega_r_at(temperature_c)) if self.temp_coeff is not None else self.resonance
        return float(np.angle(self.response_at(temperature_c, w)))

    def phase_loop_lock(self, temperature_c: float, target_phase: float | None = None) -> float:
        """Where a phase loop aimed at ``target_phase`` (rad; default: the trimmed model's phase at
        its resonance, the ``pll``'s target) locks at ``temperature_c`` (°C): the frequency (rad/s)
        near the resonance at which the bench's x/u has that phase (``scipy.optimize.brentq``
        within 1.9 half-widths: a feedthrough r gives the phase a second crossing at 1/r
        half-widths, beyond the one a loop starting at the resonance finds). Its distance from the resonance is the loop's predicted bias,
        about xi omega_r tan(dphi) for a phase error dphi."""
        from scipy.optimize import brentq

        from .oracle import model_resonance

        ts = self.sample_period
        if target_phase is None:
            target_phase = model_resonance(self.theta(ts), ts)[2]
        w0 = float(self.omega_r_at(temperature_c)) if self.temp_coeff is not None else self.resonance
        sigma = float(self.drifts_at(temperature_c)["xi"]) * w0

        def err(w):
            return float(np.angle(self.response_at(temperature_c, w) * np.exp(-1j * target_phase)))

        return float(brentq(err, w0 - 1.9 * sigma, w0 + 1.9 * sigma, xtol=1e-9))

    def _trimmed_theta(self, ts: float, front_end_delay: float = 0.0, direct_term: bool = False) -> np.ndarray:
        """The model a trim at the reference temperature measures: the plant's F, and B fitted
        (least squares in relative error over the window, ``_TRIM_POINTS`` frequencies, the
        resonance itself weighted 1e6) to the response with the delay and the feedthrough in it:
        its phase and gain at resonance are the true ones (what a phase loop's target needs);
        away from resonance a feedthrough is beyond three real b's (it needs a fourth, b0 z^-1 F).
        Refused if the phase at resonance is off by more than 1e-3 rad."""
        th = self.model().theta(ts)
        f = th[3:]
        lo, hi = self.omega_window
        ws = np.unique(np.r_[np.linspace(lo, hi, _TRIM_POINTS), self.resonance])
        zi = np.exp(-1j * np.outer(ws * ts, [1.0, 2.0, 3.0]))
        fz = 1.0 + zi @ f
        h = np.array([_coupled(_response(th, w, ts), w, self.delay, self.feedthrough_gain, ts) for w in ws])
        # The direct term holds the feedthrough D z^-1 (B is fitted to the rest): it arrives with u(t-1)
        # only behind less than a whole sample of delay.
        dd = self.feedthrough_gain if direct_term else 0.0
        if direct_term:
            if math.floor(self.delay / ts + 1e-9) >= 1:
                raise ValueError(f"direct_term: the direct term multiplies u(t-1), and a feedthrough behind a "
                                 f"delay of {self.delay:g} s (a whole sample or more at {1 / ts:g} Hz) arrives later")
            h = h - dd * np.exp(-1j * ws * ts)
        # The estimator's own delay on u (its taps H, exact at the resonance): B is fitted to h / H.
        taps = _core.input_delay_taps(float(front_end_delay), ts, self.resonance)
        hz = 1.0 if taps is None else taps[0] + taps[1] * np.exp(-1j * ws * ts)
        h = h / hz
        # The resonance weighs 1e6 times any other frequency: the trim's phase and gain at resonance
        # are held exactly (a real 3-tap B cannot follow a feedthrough's slope across the window).
        wgt = np.where(ws == self.resonance, 1e6, 1.0)
        a = zi / (h * fz)[:, None] * wgt[:, None]
        b, *_ = np.linalg.lstsq(np.r_[a.real, a.imag], np.r_[wgt, np.zeros(len(ws))], rcond=None)
        out = np.r_[b, f]
        h_r = 1.0 if taps is None else taps[0] + taps[1] * np.exp(-1j * self.resonance * ts)
        model_r = _response(out, self.resonance, ts) * h_r + dd * np.exp(-1j * self.resonance * ts)
        err = abs(np.angle(model_r / _coupled(_response(th, self.resonance, ts), self.resonance, self.delay,
                                              self.feedthrough_gain, ts)))
        if not err < 1e-3:
            raise ValueError(f"delay: the model's three b's cannot hold a delay of {self.delay:g} s with a "
                             f"feedthrough of {self.feedthrough:g} (phase error {err:.3g} rad at resonance)")
        return np.r_[dd, out] if direct_term else out

    # -- files ------------------------------------------------------------------------------------
    @classmethod
    def load(cls, path, **overrides) -> "Device":
        """The device of a TOML device file; ``overrides`` replace fields (e.g. the CLI's --resonance).

        Unknown keys are refused by name, a missing one names what is needed.
        """
        d = _read(path)
        known = [f.name for f in fields(cls)]
        for k in d:
            if k not in known:
                raise ValueError(f"{k}: unknown device key in {path} (known: {', '.join(known)})")
        optional = ("name", "window", "drift_rate", "noise_floor", "model_theta", "model_theta_sd") + _THERMAL + DRIFTS
        for k in known:
            if k not in d and k not in optional:
                raise ValueError(f"{k}: missing in {path}")
        kw = {k: d.get(k) for k in known if k != "name" and (k in d or k not in DRIFTS)}
        kw["name"] = d.get("name", Path(path).stem)
        kw.update(overrides)
        return cls(**kw)

    def to_toml(self, path) -> Path:
        """Writes the device file (``Device.load`` reads it back equal); None fields are left out."""
        import tomli_w

        d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items() if v is not None}
        p = Path(path)
        p.write_text("# resotrack device file (docs/device-file.md)\n" + tomli_w.dumps(d))
        return p

    def asdict(self) -> dict:
        return asdict(self)

    # -- the model --------------------------------------------------------------------------------
    @classmethod
    def from_plant(cls, plant: DriveMass, temp_coeff: float = thermal.SENSITIVITY) -> "Device":
        """The device of a DriveMass at 30 °C (the inverse of ``model``): the paper's device
        (its rate, thermal range, drive) with the plant's parameters, the bench a
        ``plant=`` override runs on."""
        resonance = OMEGA_R_NOMINAL * (plant.omega_r / NOMINAL.omega_r)
        return cls.paper(damping=plant.xi, resonance=resonance, temp_coeff=temp_coeff, gain=plant.k,
                         extra_pole=plant.kf)

    def model(self) -> DriveMass:
        """The drive mass at the reference temperature: what the trackers start from.

        The paper gives omega_n = 72788.728866 and omega_r = 72788.728864 rad/s, each
        rounded (2.5e-7 rad/s from exact agreement); the model keeps that ratio, so
        the paper's device is ``plant.NOMINAL`` to the bit.
        """
        scale = (self.resonance / OMEGA_R_NOMINAL) * (_rr(NOMINAL.xi) / _rr(self.damping))
        return DriveMass(xi=self.damping, omega_n=NOMINAL.omega_n * scale, k=self.gain, kf=self.extra_pole)

    def theta(self, ts: float | None = None, front_end_delay: float = 0.0, direct_term: bool = False) -> np.ndarray:
        """The tracker's starting model (b1, b2, b3, f1, f2, f3) at ``ts`` s (default the
        device's sample period): ``model_theta`` at its own rate, else the ZOH of ``model()``.

        ``front_end_delay`` (s): the delay the tracker's estimator puts on its u (its
        setting ``front_end_delay_s``, the trimmed ``delay``): the model is then fitted
        through the estimator's taps, so it holds the plant without that delay.
        ``direct_term``: the model with the direct term (the tracker setting of that
        name), (b0, b1, b2, b3, f1, f2, f3), b0 the trimmed feedthrough D and B fitted
        to the response without it."""
        ts = self.sample_period if ts is None else ts
        if self.model_theta is not None and ts == self.sample_period and not (front_end_delay or direct_term):
            return np.array(self.model_theta)
        if self.coupled:
            return self._trimmed_theta(ts, front_end_delay, direct_term)
        th = self.model().theta(ts)
        return np.r_[0.0, th] if direct_term else th

    def omega_r_at(self, temperature_c):
        """Resonance (rad/s) at temperature(s) (°C), by ``thermal.omega_r_at``'s law."""
        if self.temp_coeff is None:
            raise ValueError(f"temp_coeff: the device {self.name!r} has no thermal law (window and drift_rate "
                             "only), so its resonance at a temperature is unknown")
        return thermal.omega_r_at(temperature_c, self.resonance, self.temp_coeff, self.reference_temperature)

    def plant_at(self, omega_r: float) -> DriveMass:
        """The drive mass with its resonance at ``omega_r`` rad/s."""
        return self.model().with_omega_r(omega_r)

    @classmethod
    def paper(cls, **overrides) -> "Device":
        """The paper's device (``resotrack/data/paper.toml``, 62500 Hz), with the fields in
        ``overrides`` replaced and validated again (e.g. ``Device.paper(resonance=72810.0)``:
        the paper's design at another resonance)."""
        return replace(NOMINAL_DEVICE, **overrides) if overrides else NOMINAL_DEVICE

    def with_overrides(self, **kw) -> "Device":
        """This device with the fields in ``kw`` replaced (None values ignored), validated again."""
        kw = {k: v for k, v in kw.items() if v is not None}
        return replace(self, **kw) if kw else self

    def warnings(self, omega_lo: float, omega_hi: float, band=None, controller: str = "the shipped controller") -> list:
        """Warnings (strings) for a run whose resonance spans [omega_lo, omega_hi] rad/s.

        ``band`` (rad/s) is the window ``controller`` was checked for, default the
        shipped one's (``CONTROLLER_BAND``); a designed controller's is its record's
        window (``resotrack design``)."""
        lo, hi = CONTROLLER_BAND if band is None else band
        tol = 1e-6
        if omega_lo >= lo - tol and omega_hi <= hi + tol:
            return []
        return [f"device: resonance {omega_lo:.2f}..{omega_hi:.2f} rad/s leaves the band {controller} "
                f"was checked for, {lo:.2f}..{hi:.2f} rad/s: results are outside its validation"]


def _response(theta, omega, ts: float):
    """B/F of eq. (6)'s theta at e^{j omega Ts} (omega a number or an array, rad/s)."""
    w = np.asarray(omega, dtype=float)
    zi = np.exp(-1j * np.multiply.outer(w * ts, np.array([1.0, 2.0, 3.0])))
    g = zi @ np.asarray(theta[:3]) / (1.0 + zi @ np.asarray(theta[3:]))
    return complex(g) if g.ndim == 0 else g


def _coupled(g, omega, delay: float, d: float, ts: float):
    """The front end's response from the plant's g at omega: g e^{-j omega delay} + D z^-(m+1)."""
    m = math.floor(delay / ts + 1e-9)
    w = np.asarray(omega, dtype=float)
    h = g * np.exp(-1j * w * delay) + d * np.exp(-1j * w * ts * (m + 1))
    return complex(h) if np.ndim(h) == 0 else h


PAPER_DEVICE_FILE = _PAPER_FILE
"""The paper's device file, ``resotrack/data/paper.toml``."""

NOMINAL_DEVICE = Device.load(_PAPER_FILE)
"""The paper's device, read from its file."""

CONTROLLER_BAND = NOMINAL_DEVICE.omega_window
"""The resonances the shipped controller was designed and checked for: the paper's device
over -10..70 °C, 72748.73..72828.73 rad/s (``resotrack.verification``'s robustness report
samples [72748, 72828] rad/s)."""


def warn(messages):
    """Issues each message as a DeviceWarning."""
    for m in messages:
        warnings.warn(m, DeviceWarning, stacklevel=3)
