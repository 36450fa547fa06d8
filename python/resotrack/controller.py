"""The drive loop's H-infinity controller K_x(z) (Fig. 1 and 2 of the paper).

The paper's coefficients are not public. resotrack ships a fourth-order
discrete controller synthesised from the nominal model by an H-infinity
mixed-sensitivity design (``resotrack.design``, needs the ``design`` extra);
its coefficients live in ``data/hinf_controller.json`` so that nothing at run
time needs slycot. ``load`` reads a controller record of the same layout written
by ``resotrack design --out`` for another device; such a record names the device,
sample rate and window it was designed for (its "device" entry, read by
``resotrack.verification.target_of``); ``check_for`` refuses a controller for
another rate or device.

``Controller`` is the core's difference equation built from (num, den), a
``scipy.signal.dlti`` or python-control system, or a state space
(``Controller.from_ss``), with the sampling time ``dt`` (s) it was designed for.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from . import _core
from .models import TS, _check_dt, _ss_arrays, _ss_to_tf, is_system, system_tf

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
        from scipy import signal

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

    def to_dlti(self):
        """This controller as a ``scipy.signal.dlti`` state space sampled every ``dt`` s."""
        from scipy import signal

        n = self.order
        return signal.dlti(self.A, self.B.reshape(n, 1), self.C.reshape(1, n), np.array([[self.D]]), dt=self.dt)


def _from_record(d, source: str) -> DiscreteController:
    """A DiscreteController from a controller record (dict), ``source`` naming it in errors."""
    if not isinstance(d, dict):
        raise ValueError(f"{source}: not a controller record (a JSON object with ts, A, B, C, D)")
    for key in ("ts", "A", "B", "C", "D"):
        if key not in d:
            raise ValueError(f"{source}: {key}: missing from the controller record")
    try:
        A = np.atleast_2d(np.array(d["A"], dtype=float))
        B = np.ravel(np.array(d["B"], dtype=float))
        C = np.ravel(np.array(d["C"], dtype=float))
        D = np.ravel(np.array(d["D"], dtype=float))
        ts = float(d["ts"])
    except (TypeError, ValueError):
        raise ValueError(f"{source}: ts, A, B, C, D: must be numbers (A a square matrix)") from None
    n = A.shape[0]
    for key, v, shape in (("A", A, (n, n)), ("B", B, (n,)), ("C", C, (n,)), ("D", D, (1,))):
        if v.shape != shape:
            raise ValueError(f"{source}: {key}: shape {v.shape}, expected {shape} for order {n}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{source}: {key}: must be finite")
    if not (math.isfinite(ts) and ts > 0):
        raise ValueError(f"{source}: ts: must be a finite number of seconds > 0, got {d['ts']!r}")
    return DiscreteController(A=A, B=B, C=C, D=float(D[0]), dt=ts,
                              info={k: d[k] for k in ("design", "report", "device", "checks") if k in d})


@lru_cache(maxsize=None)
def shipped() -> DiscreteController:
    """The shipped fourth-order H-infinity controller."""
    text = resources.files("resotrack").joinpath("data", SHIPPED).read_text()
    return _from_record(json.loads(text), SHIPPED)


def load(path) -> DiscreteController:
    """A controller record (JSON, the layout of ``resotrack design --out``) from ``path``.

    Raises
    ------
    ValueError
        One line naming the file and the field (missing, wrong shape, not finite);
        OSError if the file cannot be read.
    """
    try:
        d = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc.msg}, line {exc.lineno})") from None
    return _from_record(d, str(path))


class Controller(_core.Controller):
    """A discrete controller's difference equation, one ``step(e) -> u`` per sample.

    ``resotrack._core.Controller`` that also takes a system object and knows its
    sampling time. e = x_ref - x and u are in V.

    Parameters
    ----------
    num : array_like or scipy.signal.dlti or control.TransferFunction or control.StateSpace
        Numerator coefficients in descending powers of z (scipy.signal.lfilter's
        b), or a discrete SISO system (then ``den`` is omitted).
    den : array_like, optional
        Denominator coefficients in descending powers of z (lfilter's a), order at
        most 8; required with coefficients, refused with a system.
    dt : float, optional, keyword-only
        Sampling time in s the controller runs at; default Ts = 1.6e-5 s. A
        system's own sampling time must equal it (relative tolerance 1e-9); a
        system with ``dt=True`` (discrete, unspecified) is accepted.

    Raises
    ------
    ValueError
        Naming the field: ``num`` (a continuous-time, MIMO or unsupported system,
        or bad coefficients), ``den`` or ``dt``.

    Notes
    -----
    A system is converted to its transfer function (a state space by
    ``scipy.signal.ss2tf``) and realised in the transposed direct form II of
    ``scipy.signal.lfilter``. The same holds for ``from_ss``: the core's own
    state-space realisation, ``resotrack._core.Controller.from_ss``, cannot be
    given to a subclass. The outputs agree to rounding (about 2e-12 relative for
    the shipped fourth-order controller); for the bit-exact state-space
    realisation use ``shipped().core()`` or ``resotrack._core.Controller.from_ss``.
    """

    __slots__ = ("_dt",)

    def __new__(cls, num, den=None, *, dt: float = TS):
        dt = _check_dt(dt)
        if is_system(num):
            if den is not None:
                raise ValueError("den: must be omitted when num is a system (Controller(system, dt=...))")
            num, den = system_tf(num, dt=dt, name="num")
        elif den is None:
            raise ValueError(
                "den: missing; give Controller(num, den) with coefficients in descending powers of z, "
                "or Controller(system) with a scipy.signal.dlti or python-control system"
            )
        self = super().__new__(cls, num, den)
        self._dt = dt
        return self

    @classmethod
    def from_ss(cls, A, B, C, D, dt: float = TS) -> "Controller":
        """From a state space x(t+1) = A x + B e, u = C x + D e.

        Parameters
        ----------
        A : array_like, shape (n, n)
            State matrix, n at most 8.
        B : array_like, shape (n, 1) or (n,)
            Input matrix (V of e to state).
        C : array_like, shape (1, n) or (n,)
            Output matrix (state to V of u).
        D : float or array_like of shape (1, 1) or (1,)
            Feedthrough, V/V.
        dt : float, optional
            Sampling time in s; default Ts = 1.6e-5 s.

        Returns
        -------
        Controller
            The transfer function of (A, B, C, D) (``scipy.signal.ss2tf``), see
            the class notes on the realisation.

        Raises
        ------
        ValueError
            Naming ``A``, ``B``, ``C``, ``D`` (wrong shape, not numbers, not
            finite, order above the core's maximum) or ``dt``.
        """
        dt = _check_dt(dt)
        A, B, C, D = _ss_arrays(A, B, C, D)
        num, den = _ss_to_tf(A, B, C, D)
        try:
            return cls(num, den, dt=dt)
        except ValueError as exc:
            if str(exc).startswith("den:"):
                raise ValueError(f"A: order {A.shape[0]}: {exc}") from None
            raise

    @property
    def dt(self) -> float:
        """Sampling time in s."""
        return self._dt

    def copy(self) -> "Controller":
        """A copy with the same coefficients, state and dt."""
        import copy

        return copy.copy(self)

    def __getnewargs_ex__(self):
        # pickle and copy.deepcopy: made as an order-0 controller with this dt, then
        # the core's __setstate__ restores the coefficients and the state bit for bit.
        return (((0.0,),), {"den": (1.0,), "dt": self._dt})

    def __repr__(self) -> str:
        return f"Controller(order={self.order}, dt={self._dt!r})"


_DEVICE_FIELDS = ("resonance", "damping", "gain", "extra_pole")
"""The fields of a device a controller is designed for (its thermal law may differ: the band warning)."""


def _describe(device, ts: float) -> str:
    g = device.get if isinstance(device, dict) else lambda f: getattr(device, f)
    return (f"resonance {g('resonance'):.6g} rad/s, damping {g('damping'):.6g}, gain {g('gain'):.6g}, "
            f"extra pole {g('extra_pole'):.6g} rad/s, at {1.0 / ts:.6g} Hz (ts {ts:.6g} s)")


def check_for(controller: DiscreteController, device, ts: float) -> None:
    """Refuse a controller sampled at another rate, or designed for another device.

    Parameters
    ----------
    controller : DiscreteController
        Its ``dt`` and, if its record names one (``resotrack design``), its device.
    device : resotrack.device.Device
        The run's device.
    ts : float
        The run's sampling time, s.

    The rate is always checked (relative tolerance 1e-9). The device (resonance,
    damping, gain, extra pole; relative tolerance 1e-9) is checked when the
    controller's record names one: the shipped K_x names none and runs on any
    device, with the band warning of ``resotrack.device``.

    Raises
    ------
    ValueError
        One line starting ``controller:`` naming both the controller's and the
        run's device and rate.
    """
    rec = controller.info.get("device")
    same_rate = math.isclose(controller.dt, ts, rel_tol=1e-9)
    try:
        same_device = rec is None or all(math.isclose(float(rec[f]), getattr(device, f), rel_tol=1e-9)
                                         for f in _DEVICE_FIELDS)
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"controller: its record's device entry lacks one of {', '.join(_DEVICE_FIELDS)}") from None
    if same_rate and same_device:
        return
    if rec is None:
        raise ValueError(f"controller: sampled every {controller.dt:.6g} s ({1.0 / controller.dt:.6g} Hz), but the "
                         f"loop runs at ts {ts:.6g} s ({1.0 / ts:.6g} Hz)")
    raise ValueError(f"controller: designed for {_describe(rec, controller.dt)}; the run's device has "
                     f"{_describe(device, ts)}: design one for it (resotrack design)")


def unstable_poles(controller: DiscreteController, device, temperature_c: float) -> int:
    """Closed-loop poles outside the unit circle of the drive loop u = K (x_ref - x) around
    ``device`` at ``temperature_c`` (°C), with its front-end delay and feedthrough: the
    winding number of 1 + K H over the unit circle (Nyquist; K and the plant are stable),
    H = ``device.response_at`` on 50001 frequencies to Nyquist (3.9 rad/s apart at 62.5 kHz,
    70 across the controller's own resonance) and 4001 within 200 half-widths of the plant's.

    A feedthrough D adds a broadband K D to the loop gain: the shipped K_x, a resonant
    controller of gain 71 at resonance, loses stability at r = +0.0079 on the paper's
    device (and at -0.035): ``docs/drifts.md``.
    """
    if not np.all(np.abs(np.roots(controller.tf()[1])) < 1.0):
        raise ValueError("controller: has poles outside the unit circle, the Nyquist count assumes none")
    ts = controller.dt
    d = {k: float(np.asarray(v)) for k, v in device.drifts_at(temperature_c).items()}
    w0, sigma = d["omega_r"], d["xi"] * d["omega_r"]
    w = np.unique(np.r_[np.linspace(0.0, np.pi / ts, 50001), w0 + sigma * np.linspace(-200.0, 200.0, 4001)])
    w = w[(w >= 0) & (w <= np.pi / ts)]
    h = device.response_at(temperature_c, w)
    num, den = controller.tf()
    z = np.exp(1j * w * ts)
    r = 1.0 + np.polyval(num, z) / np.polyval(den, z) * h
    r = np.r_[np.conj(r[::-1]), r]  # -pi..pi
    turns = (np.unwrap(np.angle(r))[-1] - np.unwrap(np.angle(r))[0]) / (2 * np.pi)
    return int(round(-turns))


def check_drifts_stable(controller: DiscreteController, device, temperatures) -> None:
    """Refuses a device whose delay or feedthrough the drive loop with ``controller`` is
    unstable with at any of ``temperatures`` (°C), one line naming the field and the range
    the controller holds."""
    if not (device.coupled or device.delay_temp_coeff or device.feedthrough_temp_coeff):
        return
    from dataclasses import replace

    t_ref = device.reference_temperature if device.reference_temperature is not None else 30.0
    for t in [t_ref, *temperatures]:
        if unstable_poles(controller, device, float(t)) == 0:
            continue
        at_ref = t == t_ref
        if device.feedthrough:
            key = "feedthrough" if at_ref else "feedthrough_temp_coeff"
            probe = replace(device, delay_temp_coeff=0.0, feedthrough_temp_coeff=0.0, damping_temp_coeff=0.0,
                            gain_temp_coeff=0.0, extra_pole_temp_coeff=0.0)
            lo, hi = _stable_range(controller, probe, "feedthrough", 0.49)
            what = f"the controller holds a feedthrough r in ({lo:.3g}, {hi:.3g}) at {t_ref:g} °C"
        else:
            key = "delay" if at_ref else "delay_temp_coeff"
            probe = replace(device, delay_temp_coeff=0.0, feedthrough_temp_coeff=0.0)
            _, hi = _stable_range(controller, probe, "delay", 16 * device.sample_period, signed=False)
            what = f"the controller holds a delay up to {hi:.3g} s"
        raise ValueError(f"{key}: the drive loop is unstable at {t:g} °C ({what}; docs/drifts.md)")


GAIN_SEARCH_DECADES = (-9.0, 3.0)
"""The static gains |k| (V/V, decades) searched for the interval a controller holds (a refusal's message)."""


def check_gain_stable(controller: DiscreteController, device, design_gain: float) -> None:
    """Refuses a static gain the drive loop with ``controller`` is unstable with at the
    device's reference temperature (closed-loop poles by ``unstable_poles``), one line naming
    ``gain`` and the gains the controller holds for the device (else, when the device is
    unstable whatever its gain, ``device``). ``design_gain`` (V/V) is the gain the controller
    was designed for: the device with it is the reference the message compares with.
    """
    from dataclasses import replace

    t_ref = device.reference_temperature if device.reference_temperature is not None else 30.0
    n = unstable_poles(controller, device, t_ref)
    if n == 0:
        return
    label = "the controller" if controller.info.get("device") else "the shipped K_x"
    if unstable_poles(controller, replace(device, gain=design_gain), t_ref):
        raise ValueError(f"device: the drive loop with {label} is unstable for this device ({n} closed-loop poles "
                         f"outside the unit circle at {t_ref:g} °C): design a controller for it (resotrack design)")

    def stable(g):
        return unstable_poles(controller, replace(device, gain=float(g)), t_ref) == 0

    sign = math.copysign(1.0, design_gain)
    grid = sign * 10.0 ** np.arange(GAIN_SEARCH_DECADES[0], GAIN_SEARCH_DECADES[1] + 0.25, 0.5)
    ok = np.array([stable(g) for g in grid])
    j = int(np.argmin(np.abs(np.log(np.abs(grid) / abs(design_gain)))))
    if not ok[j]:
        j = int(np.flatnonzero(ok)[0]) if ok.any() else j

    def edge(step):
        i = j
        while 0 <= i + step < len(grid) and ok[i + step]:
            i += step
        if not 0 <= i + step < len(grid):
            return float(grid[i])
        good, bad = math.log(abs(grid[i])), math.log(abs(grid[i + step]))
        for _ in range(12):
            mid = 0.5 * (good + bad)
            if stable(sign * math.exp(mid)):
                good = mid
            else:
                bad = mid
        return sign * math.exp(good)

    small, large = edge(-1), edge(1)  # |k| ascending along the grid
    # a loop stable down to the search's smallest gain holds any gain of that sign below the largest
    a = 0.0 if small == grid[0] else small
    a, b = sorted((a, large))
    raise ValueError(f"gain: {device.gain:g} V/V makes the drive loop with {label} unstable ({n} closed-loop poles "
                     f"outside the unit circle at {t_ref:g} °C); it holds gains between {a:.3g} and {b:.3g} V/V "
                     f"(another gain needs its own controller: resotrack design)")


def _stable_range(controller, device, field: str, limit: float, signed: bool = True):
    """The interval of ``field`` around 0 in which the loop is stable at the reference temperature:
    the first unstable value of 64 steps out to ``limit`` on each side, then 12 bisections."""
    from dataclasses import replace

    t_ref = device.reference_temperature if device.reference_temperature is not None else 30.0

    def edge(sign):
        ok, bad = 0.0, None
        for v in sign * limit * (np.arange(1, 65) / 64.0) ** 2:
            if unstable_poles(controller, replace(device, **{field: float(v)}), t_ref):
                bad = float(v)
                break
            ok = float(v)
        if bad is None:
            return ok
        for _ in range(12):
            mid = 0.5 * (ok + bad)
            if unstable_poles(controller, replace(device, **{field: mid}), t_ref) == 0:
                ok = mid
            else:
                bad = mid
        return ok

    return (edge(-1.0) if signed else 0.0), edge(1.0)
