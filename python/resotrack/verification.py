"""Verification of a drive-loop controller K_x(z) against the model of eq. (1) of its device.

Owns what a controller is designed and checked for (``DesignTarget``: the device,
its sample rate and its operating window of resonances; ``PAPER_TARGET`` is the
paper's, 62.5 kHz over [72748, 72828] rad/s), the device scales the weights and
limits follow (``device_scales``), and the checks a controller must pass before it
ships: its structure (discrete, at the target's Ts, fourth order), robust
stability over the window (``robustness_report``), the nominal performance of the
70 s run of Section II.A (``linear_nominal_run``), all of them at once with the
failed one named (``verify``), its transfer function and the Fig. 2 plot.

It owns no model of its own: the ZOH plant comes from ``resotrack.plant``
(computed in the Rust core), the shipped controller and every frequency response
from ``resotrack.controller.DiscreteController``, and the noise v from
``resotrack.noise.NoiseModel.sample`` (the very samples the bench draws).

Loop of Fig. 1: e = x_ref - x, u = K_x(z) e, x = G_x(z) u + v. A controller is
given either as a ``DiscreteController`` or as the matrices (A, B, C, D) of
x(t+1) = A x + B e, u = C x + D e (e and u in V). numpy and scipy only
(matplotlib, for ``plot_fig2``, is imported when it is called). Units are SI
throughout: s, rad/s, V.

The paper's limits are stated once, for the paper's device (``PAPER_LIMITS``), and
carried to any other device by the ratio of a device scale to the paper's
(``limits``): a limit in V/V or V of actuation scales with 1/|G(e^{j omega_r Ts})|,
the high-frequency band starts at the same multiple of the resonance. For the
paper's device every ratio is exactly 1, so its limits are the paper's to the bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import signal

from . import _core
from .controller import DiscreteController, shipped
from .device import NOMINAL_DEVICE, Device
from .noise import NoiseModel
from .plant import NOMINAL, OMEGA_R_NOMINAL, TS, DriveMass

OMEGA_R_INTERVAL = (72748.0, 72828.0)  #: the paper's resonance window over -10..70 C (rad/s)
X_REF_AMPLITUDE = _core.BENCH_DEFAULTS["amplitude"]  #: amplitude of x_ref (V), the bench's (0.5 V)
RAMP_DURATION = _core.BENCH_DEFAULTS["ramp_s"]  #: amplitude ramp duration (s), the bench's (4 s)
RUN_DURATION = 70.0  #: nominal run length (s): the paper's Figs. 3-4 (``scenarios``' nominal profile)

PAPER_LIMITS = dict(
    abs_k_min=20.0,  # |K(e^{j wr Ts})| over the window, V/V (scales with 1/|G(wr)|)
    abs_s_max=0.02,  # |S(e^{j wr Ts})| over the window (dimensionless, kept)
    u_max=0.25,  # nominal run's u_peak, V (Fig. 3; scales with 1/|G(wr)|)
    eps_max=0.02,  # nominal run's eps_peak, V (Fig. 4; dominated by the bench's noise in V, kept)
    high_frequency_from=80000.0,  # |K| reported above this, rad/s (scales with omega_r)
)
"""The paper device's limits of ``check_robust_stability`` and ``check_nominal_performance``."""


@dataclass(frozen=True)
class DesignTarget:
    """What a drive controller is designed and checked for.

    Parameters
    ----------
    device : resotrack.device.Device
        The drive mode (eq. (1) at 30 °C): resonance, damping, gain, pole.
    ts : float
        Sampling time of the controller and of the plant's ZOH, s (> 0, with the
        window below the Nyquist frequency pi/ts).
    window : (float, float)
        The operating window (omega_lo, omega_hi) of resonances, rad/s, containing
        the device's resonance: the controller must stabilise every plant in it.

    Raises
    ------
    ValueError
        Naming the field (``device``, ``ts``, ``window``).
    """

    device: Device = NOMINAL_DEVICE
    ts: float = TS
    window: tuple = OMEGA_R_INTERVAL

    def __post_init__(self):
        if not isinstance(self.device, Device):
            raise ValueError(f"device: must be a resotrack.device.Device, got {type(self.device).__name__}")
        ts = self.ts
        if isinstance(ts, bool) or not isinstance(ts, (int, float)) or not math.isfinite(ts) or ts <= 0:
            raise ValueError(f"ts: must be a finite number of seconds > 0, got {ts!r}")
        object.__setattr__(self, "ts", float(ts))
        try:
            lo, hi = (float(w) for w in self.window)
        except (TypeError, ValueError):
            raise ValueError(f"window: must be two numbers (omega_lo, omega_hi) in rad/s, got {self.window!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
            raise ValueError(f"window: must be finite with 0 < omega_lo < omega_hi rad/s, got ({lo!r}, {hi!r})")
        nyquist = math.pi / self.ts
        if hi >= nyquist:
            raise ValueError(f"window: omega_hi {hi:.6g} rad/s is not below the Nyquist frequency pi/ts = "
                             f"{nyquist:.6g} rad/s of ts = {self.ts:g} s")
        if not lo <= self.device.resonance <= hi:
            raise ValueError(f"window: ({lo:.6g}, {hi:.6g}) rad/s does not contain the device's resonance "
                             f"{self.device.resonance:.6g} rad/s")
        object.__setattr__(self, "window", (lo, hi))

    @property
    def resonance(self) -> float:
        """The device's resonance omega_r at 30 °C, rad/s (the design's nominal plant)."""
        return self.device.resonance

    @property
    def half_width(self) -> float:
        """The resonance's half-width xi omega_r, rad/s (half the -3 dB bandwidth)."""
        return self.device.damping * self.device.resonance

    def model(self) -> DriveMass:
        """The nominal drive mass (``Device.model``)."""
        return self.device.model()

    def asdict(self) -> dict:
        """JSON-ready record: the device's fields, ts (s), sample rate (Hz), window (rad/s), half-width (rad/s)."""
        return {**self.device.asdict(), "ts": self.ts, "sample_rate_hz": 1.0 / self.ts,
                "window_rad_s": list(self.window), "half_width_rad_s": self.half_width}


PAPER_TARGET = DesignTarget()
"""The paper's device at 62.5 kHz over [72748, 72828] rad/s: what the shipped K_x was designed for."""


def target_of(controller: DiscreteController) -> DesignTarget:
    """The ``DesignTarget`` a controller was designed for: its record's "device" entry
    (``resotrack design --out``), or the paper's for a record without one (the shipped K_x).

    Raises
    ------
    ValueError
        Naming ``device`` if the entry is malformed.
    """
    rec = controller.info.get("device")
    if rec is None:
        return PAPER_TARGET
    try:
        dev = Device.paper(**{f: rec[f] for f in Device.FIELDS})
        return DesignTarget(dev, rec["ts"], tuple(rec["window_rad_s"]))
    except (KeyError, TypeError) as exc:
        raise ValueError(f"device: the controller's record lacks {exc} (needs {', '.join(Device.FIELDS)}, "
                         "ts, window_rad_s)") from None


def prewarp(omega, ts: float = TS):
    """w-plane frequency (rad/s) of the discrete frequency ``omega`` (rad/s): (2/ts) tan(omega ts/2).

    ``ts`` is the sampling time (s).
    """
    return (2.0 / ts) * np.tan(np.asarray(omega, float) * ts / 2.0)


@lru_cache(maxsize=32)
def device_scales(target: DesignTarget = PAPER_TARGET) -> dict:
    """The scales a design and its limits are expressed in, for ``target``.

    Returns
    -------
    dict
        "w0": the warped resonance (2/Ts) tan(omega_r Ts/2), rad/s (the unit of the
        scaled w plane); "window": half the window's span (omega_hi - omega_lo)/2
        and "half_width": the half-width xi omega_r, both in scaled w units at the
        resonance (times dw/domega = 1 + (w0 Ts/2)^2, over w0; so a window
        shifted along omega has the same scale);
        "gain": |G(e^{j omega_r Ts})| of the nominal ZOH plant at its resonance, V/V;
        "resonance": omega_r, rad/s.
    """
    w0 = float(prewarp(target.resonance, target.ts))
    lo, hi = target.window
    per_rad_s = (1.0 + (w0 * target.ts / 2.0) ** 2) / w0  # scaled w units per rad/s of omega at omega_r
    window = (hi - lo) / 2.0 * per_rad_s
    half_width = target.half_width * per_rad_s
    gain = float(abs(plant_response(target.resonance, target.resonance, target.ts, target.model())[0]))
    return {"w0": w0, "window": window, "half_width": half_width, "gain": gain, "resonance": target.resonance}


def scale_ratio(target: DesignTarget, name: str) -> float:
    """``device_scales(target)[name]`` over the paper's (exactly 1.0 for ``PAPER_TARGET``)."""
    return device_scales(target)[name] / device_scales(PAPER_TARGET)[name]


def limits(target: DesignTarget = PAPER_TARGET) -> dict:
    """``PAPER_LIMITS`` carried to ``target``: the paper's for the paper's device, to the bit."""
    gain = scale_ratio(target, "gain")
    return dict(
        abs_k_min=PAPER_LIMITS["abs_k_min"] / gain,
        abs_s_max=PAPER_LIMITS["abs_s_max"],
        u_max=PAPER_LIMITS["u_max"] / gain,
        eps_max=PAPER_LIMITS["eps_max"],
        high_frequency_from=PAPER_LIMITS["high_frequency_from"] * scale_ratio(target, "resonance"),
    )


_PLANT_C = np.array([[0.0, 0.0, 1.0]])  # x is the third state of resotrack.plant.DriveMass


# ---------------------------------------------------------------------------
# Models (adapters to plant.py and controller.py)
# ---------------------------------------------------------------------------
def as_controller(A, B=None, C=None, D=None, ts: float = TS) -> DiscreteController:
    """The controller as a ``DiscreteController``.

    Parameters
    ----------
    A : DiscreteController or array (n, n)
        A controller (returned as is), or the state matrix of x(t+1) = A x + B e.
    B, C, D : arrays (n,) or (n, 1), (n,) or (1, n), scalar or (1, 1)
        Input, output and feed-through of the state space (e and u in V);
        ignored when ``A`` is a ``DiscreteController``.
    ts : float
        Sampling time of the state space (s).
    """
    if isinstance(A, DiscreteController):
        return A
    A = np.atleast_2d(np.asarray(A, float))
    return DiscreteController(A=A, B=np.ravel(np.asarray(B, float)), C=np.ravel(np.asarray(C, float)),
                              D=float(np.ravel(np.asarray(D, float))[0]), dt=float(ts), info={})


def state_space(k: DiscreteController):
    """(A (n, n), B (n, 1), C (1, n), D (1, 1)) of a SISO ``DiscreteController`` (e, u in V)."""
    n = k.order
    return (np.asarray(k.A, float), np.asarray(k.B, float).reshape(n, 1),
            np.asarray(k.C, float).reshape(1, n), np.array([[float(k.D)]]))


def plant_zoh(omega_r: float = OMEGA_R_NOMINAL, ts: float = TS, plant: DriveMass = NOMINAL):
    """Exact ZOH discretisation of eq. (1) with resonance ``omega_r`` (rad/s), xi fixed.

    The discretisation is ``resotrack.plant.DriveMass.zoh`` (Rust core).

    Parameters
    ----------
    omega_r : float
        Resonance frequency (rad/s).
    ts : float
        Sampling time (s).
    plant : DriveMass
        The drive mass whose resonance is moved to ``omega_r`` (xi, k, kf kept);
        default the paper's (``resotrack.plant.NOMINAL``).

    Returns
    -------
    (A (3, 3), B (3, 1), C (1, 3), D (1, 1))
        States (q, dq/dt / wn, x) of ``DriveMass.continuous``; input u (V), output x (V).
    """
    Ad, Bd = plant.with_omega_r(float(omega_r)).zoh(ts)
    return np.asarray(Ad, float), np.asarray(Bd, float).reshape(3, 1), _PLANT_C.copy(), np.zeros((1, 1))


def plant_response(omega_r: float, omega, ts: float = TS, plant: DriveMass = NOMINAL) -> np.ndarray:
    """G(e^{j omega ts}) (V/V) of the ZOH plant of resonance ``omega_r`` (rad/s) at ``omega`` (rad/s).

    ``plant`` as in ``plant_zoh``. Evaluated by ``DiscreteController.frequency_response``
    (any discrete SISO state space).
    """
    return as_controller(*plant_zoh(omega_r, ts, plant), ts=ts).frequency_response(np.atleast_1d(omega))


def closed_loop(plant, controller):
    """Discrete closed loop of Fig. 1 from d = x_ref - v (V) to the outputs [e; u] (V).

    Parameters
    ----------
    plant : (A, B, C, D)
        Discrete plant with D = 0 (strictly proper, as the ZOH plant); u and x in V.
    controller : DiscreteController or (A, B, C, D)
        Same sampling time as ``plant``.

    Returns
    -------
    (Acl, Bcl, Ccl, Dcl)
        Since e = S (x_ref - v) and u = K S (x_ref - v), this realisation gives both
        the error and the control signal.
    """
    A, B, C, D = state_space(as_controller(*plant))
    k = controller if isinstance(controller, DiscreteController) else as_controller(*controller)
    Ak, Bk, Ck, Dk = state_space(k)
    if np.any(D != 0):
        raise ValueError("plant must be strictly proper")
    nk = Ak.shape[0]
    Acl = np.block([[A - B @ Dk @ C, B @ Ck], [-Bk @ C, Ak]])
    Bcl = np.vstack([B @ Dk, Bk])
    Ccl = np.vstack([np.hstack([-C, np.zeros((1, nk))]), np.hstack([-Dk @ C, Ck])])
    Dcl = np.array([[1.0], [Dk[0, 0]]])
    return Acl, Bcl, Ccl, Dcl


def modal_filter(A, B, C, D, x):
    """Filter the input sequence ``x`` through a discrete single-input state space (zero initial state).

    The system is split into its eigen-modes and each (complex pair, real pole) is
    run as a first- or second-order section with ``scipy.signal.lfilter``: exact up
    to round-off and well conditioned for poles at radius 0.99999, unlike one
    high-order polynomial.

    Returns
    -------
    array (n_outputs, len(x))
        In the output units (V for ``closed_loop``).
    """
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(A.shape[0], 1)
    C = np.atleast_2d(np.asarray(C, float))
    D = np.asarray(D, float).reshape(C.shape[0], 1)
    x = np.asarray(x, float)
    ev, V = np.linalg.eig(A)
    if np.linalg.cond(V) > 1e8:
        raise np.linalg.LinAlgError("nearly defective closed loop; modal filtering would be inaccurate")
    bm = np.linalg.solve(V, B[:, 0])
    cm = C @ V
    y = np.outer(D[:, 0], x)
    done = np.zeros(len(ev), bool)
    for i, lam in enumerate(ev):
        if done[i]:
            continue
        if abs(lam.imag) > 0.0:
            dist = np.abs(ev - lam.conjugate())
            dist[i] = np.inf
            dist[done] = np.inf
            j = int(np.argmin(dist))
            done[i] = done[j] = True
            den = [1.0, -2.0 * lam.real, abs(lam) ** 2]
            for o in range(C.shape[0]):
                r = cm[o, i] * bm[i]
                y[o] += signal.lfilter([0.0, 2.0 * r.real, -2.0 * (r * lam.conjugate()).real], den, x)
        else:
            done[i] = True
            for o in range(C.shape[0]):
                y[o] += signal.lfilter([0.0, (cm[o, i] * bm[i]).real], [1.0, -lam.real], x)
    return y


# ---------------------------------------------------------------------------
# Robust stability and nominal performance
# ---------------------------------------------------------------------------
def robustness_report(A, B=None, C=None, D=None, omegas=None, target: DesignTarget = PAPER_TARGET):
    """Robustness of a discrete controller over the resonances ``omegas``.

    For every ZOH plant of the target's device with its resonance at omega: the
    largest closed-loop pole modulus, |K(e^{j omega ts})| and |S(e^{j omega ts})| =
    |1/(1 + G K)| at that plant's resonance omega.

    Parameters
    ----------
    A, B, C, D : DiscreteController, or the controller's matrices (see ``as_controller``)
    omegas : array of float, optional
        Resonances (rad/s); default 161 points over the target's window.
    target : DesignTarget
        Device, sampling time (of the plant, and of the matrices if given) and window;
        default the paper's.

    Returns
    -------
    dict
        Scalars (moduli dimensionless, |K| in V/V) and per-omega lists;
        "abs_K_max_high_frequency" is max |K| from "high_frequency_from_rad_s"
        (``limits(target)``, 80000 rad/s for the paper's device) to Nyquist.
    """
    ts = target.ts
    plant = target.model()
    k = as_controller(A, B, C, D, ts)
    if omegas is None:
        omegas = np.linspace(*target.window, 161)
    omegas = np.atleast_1d(np.asarray(omegas, float))
    kw = k.frequency_response(omegas)
    kmag = np.abs(kw)
    radii, smag = [], []
    for w, kv in zip(omegas, kw):
        radii.append(float(np.abs(np.linalg.eigvals(closed_loop(plant_zoh(w, ts, plant), k)[0])).max()))
        smag.append(float(abs(1.0 / (1.0 + plant_response(w, w, ts, plant)[0] * kv))))
    kpoles = np.linalg.eigvals(k.A)
    wr = target.resonance
    k_nom = k.frequency_response(np.array([wr]))[0]
    g_nom = plant_response(wr, wr, ts, plant)[0]
    hf_from = min(limits(target)["high_frequency_from"], math.pi / ts)
    hf = np.linspace(hf_from, math.pi / ts, 400)
    return {
        "omegas_rad_s": omegas.tolist(),
        "closed_loop_radius": radii,
        "abs_K": kmag.tolist(),
        "abs_S": smag,
        "worst_closed_loop_pole_radius": max(radii),
        "stability_margin": 1.0 - max(radii),
        "abs_K_min": float(kmag.min()),
        "abs_K_max": float(kmag.max()),
        "abs_S_max": max(smag),
        "abs_S_nominal": float(abs(1.0 / (1.0 + g_nom * k_nom))),
        "abs_K_nominal": float(abs(k_nom)),
        "abs_K_dc": float(abs(k.frequency_response(np.array([0.0]))[0])),
        "high_frequency_from_rad_s": float(hf_from),
        "abs_K_max_high_frequency": float(np.abs(k.frequency_response(hf)).max()),
        "controller_pole_radius_max": float(np.abs(kpoles).max()),
        "controller_stable": bool(np.abs(kpoles).max() < 1.0),
    }


def linear_nominal_run(A=None, B=None, C=None, D=None, omega_r: float | None = None,
                       duration: float = RUN_DURATION, amplitude: float = X_REF_AMPLITUDE,
                       ramp: float = RAMP_DURATION, noise: NoiseModel = NoiseModel(), seed: int = 0,
                       target: DesignTarget = PAPER_TARGET, return_signals: bool = False):
    """Linear nominal run of Section II.A (``duration`` s, default 70 s) with a discrete controller.

    x_ref(t) = a(t) sin(omega_r t), a(t) a raised-cosine ramp from 0 to ``amplitude``
    over ``ramp`` s; the target's plant ``plant_zoh(omega_r)``; noise v = ``noise.sample(n, seed)``,
    the samples the bench (``resotrack.simulation``, Rust core) draws for that seed.
    No saturation, so e = S (x_ref - v) and u = K S (x_ref - v) are obtained exactly
    by filtering x_ref - v through ``closed_loop`` (``modal_filter``).

    Parameters
    ----------
    A, B, C, D : DiscreteController, or the controller's matrices; default the shipped controller.
    omega_r : float, optional
        Resonance of the plant and frequency of x_ref (rad/s); default the target's
        device's resonance.
    duration, ramp : float
        Run length and ramp duration (s).
    amplitude : float
        Final amplitude of x_ref (V).
    noise : NoiseModel
        The noise v (V); default ``NoiseModel()`` (0.0027 V in 0..100 rad/s, 1e-4 V floor).
    seed : int
        Noise seed.
    target : DesignTarget
        Device and sampling time (s); default the paper's.
    return_signals : bool
        Also return the signals.

    Returns
    -------
    dict
        "u_peak" = max |u| (V) and "eps_peak" = max |e| (V) for t >= ``ramp`` s (noise
        included), plus, if ``return_signals``, the arrays "t" (s), "u" (V), "e" (V),
        "x_ref" (V), "v" (V).
    """
    ts = target.ts
    omega_r = target.resonance if omega_r is None else float(omega_r)
    k = shipped() if A is None else as_controller(A, B, C, D, ts)
    n = int(round(duration / ts))
    t = np.arange(n) * ts
    amp = np.where(t < ramp, amplitude * 0.5 * (1.0 - np.cos(np.pi * t / ramp)), amplitude)
    x_ref = amp * np.sin(omega_r * t)
    v = noise.sample(n, seed, ts)
    y = modal_filter(*closed_loop(plant_zoh(omega_r, ts, target.model()), k), x_ref - v)
    keep = t >= ramp
    out = {"u_peak": float(np.abs(y[1, keep]).max()), "eps_peak": float(np.abs(y[0, keep]).max())}
    if return_signals:
        out.update(t=t, u=y[1], e=y[0], x_ref=x_ref, v=v)
    return out


def transfer_function(A, B=None, C=None, D=None):
    """(num, den) of the controller (see ``as_controller``), descending powers of z, den[0] = 1."""
    return as_controller(A, B, C, D).tf()


# ---------------------------------------------------------------------------
# Requirement checks (become tests)
# ---------------------------------------------------------------------------
def check_structure(A, B=None, C=None, D=None, ts: float | None = None, order: int = 4,
                    target: DesignTarget = PAPER_TARGET):
    """Requirement 1: K is discrete with the target's sampling time (1.6e-5 s for the paper's) and of order ``order``.

    ``ts`` (s) is the sampling time of the matrices (default the target's; a
    ``DiscreteController`` brings its own). Controller stability is reported, not required.

    Returns
    -------
    (bool, dict)
    """
    k = as_controller(A, B, C, D, target.ts if ts is None else ts)
    ok = k.A.shape == (order, order) and math.isclose(k.dt, target.ts, rel_tol=1e-9, abs_tol=0.0)
    return ok, {"order": k.order, "ts": k.dt, "controller_stable": bool(np.abs(np.linalg.eigvals(k.A)).max() < 1)}


def check_robust_stability(A, B=None, C=None, D=None, omegas=None, abs_k_min: float | None = None,
                           abs_s_max: float | None = None, target: DesignTarget = PAPER_TARGET):
    """Requirement 2: every ZOH plant with resonance in ``omegas`` (rad/s) is stabilised.

    Also |K(e^{j wr Ts})| >= ``abs_k_min`` (V/V) and |S| <= ``abs_s_max`` at every
    resonance wr. ``omegas`` defaults to 161 points over the target's window, the
    limits to ``limits(target)`` (20 V/V and 0.02 for the paper's device).

    Returns
    -------
    (bool, dict)
        The verdict and the ``robustness_report``.
    """
    lim = limits(target)
    abs_k_min = lim["abs_k_min"] if abs_k_min is None else abs_k_min
    abs_s_max = lim["abs_s_max"] if abs_s_max is None else abs_s_max
    rep = robustness_report(A, B, C, D, omegas, target=target)
    ok = rep["worst_closed_loop_pole_radius"] < 1.0 and rep["abs_K_min"] >= abs_k_min and rep["abs_S_max"] <= abs_s_max
    return ok, rep


def check_nominal_performance(A=None, B=None, C=None, D=None, u_max: float | None = None,
                              eps_max: float | None = None, target: DesignTarget = PAPER_TARGET, **run_kwargs):
    """Requirement 3: the nominal run gives u_peak <= ``u_max`` (V) and eps_peak <= ``eps_max`` (V) for t >= 4 s.

    The limits default to ``limits(target)`` (0.25 V and 0.02 V for the paper's
    device); ``run_kwargs`` go to ``linear_nominal_run``. Returns (bool, its result dict).
    """
    lim = limits(target)
    u_max = lim["u_max"] if u_max is None else u_max
    eps_max = lim["eps_max"] if eps_max is None else eps_max
    res = linear_nominal_run(A, B, C, D, target=target, **run_kwargs)
    return res["u_peak"] <= u_max and res["eps_peak"] <= eps_max, res


def verify(controller, target: DesignTarget = PAPER_TARGET, order: int = 4, n_grid: int = 161,
           duration: float = RUN_DURATION, noise: NoiseModel = NoiseModel(), seed: int = 0) -> dict:
    """Every check of a controller for ``target``, each named, with its value and limit.

    Parameters
    ----------
    controller : DiscreteController or (A, B, C, D)
        The matrices are taken at the target's sampling time.
    target : DesignTarget
        Device, sampling time and window; default the paper's.
    order : int
        Required controller order.
    n_grid : int
        Resonances over the window for the stability checks.
    duration : float
        Length of the nominal run, s (the paper's 70 s by default).
    noise, seed
        The nominal run's noise (default ``NoiseModel()``) and seed.

    Returns
    -------
    dict
        "ok" (every check passed), "failed" (the first failed check's one-line
        description, or None), "checks" (list of {"name", "ok", "value", "limit",
        "text"}), "limits" (``limits(target)``), "report" (``robustness_report``)
        and "nominal_run" (``linear_nominal_run``'s "u_peak", "eps_peak", V).
    """
    k = controller if isinstance(controller, DiscreteController) else as_controller(*controller, ts=target.ts)
    lim = limits(target)
    lo, hi = target.window
    where = f"over the window {lo:.6g}..{hi:.6g} rad/s"
    rep = robustness_report(k, omegas=np.linspace(lo, hi, n_grid), target=target)
    run = linear_nominal_run(k, duration=duration, noise=noise, seed=seed, target=target)
    ok_struct, struct = check_structure(k, order=order, target=target)
    checks = [
        ("structure", ok_struct, f"order {struct['order']}, ts {struct['ts']:.6g} s",
         f"order {order}, ts {target.ts:.6g} s", "discrete controller of the required order at the target's ts"),
        ("closed-loop stability", rep["worst_closed_loop_pole_radius"] < 1.0, rep["worst_closed_loop_pole_radius"],
         1.0, f"largest closed-loop pole radius {where} must be < 1"),
        ("loop gain", rep["abs_K_min"] >= lim["abs_k_min"], rep["abs_K_min"], lim["abs_k_min"],
         f"min |K(e^(j wr Ts))| {where}, V/V, must be >= the limit"),
        ("sensitivity", rep["abs_S_max"] <= lim["abs_s_max"], rep["abs_S_max"], lim["abs_s_max"],
         f"max |S(e^(j wr Ts))| {where} must be <= the limit"),
        ("nominal actuation", run["u_peak"] <= lim["u_max"], run["u_peak"], lim["u_max"],
         f"u_peak of the nominal {duration:g} s run (t >= {RAMP_DURATION:g} s), V, must be <= the limit"),
        ("nominal tracking error", run["eps_peak"] <= lim["eps_max"], run["eps_peak"], lim["eps_max"],
         f"eps_peak of the nominal {duration:g} s run (t >= {RAMP_DURATION:g} s), V, must be <= the limit"),
    ]
    rows = [{"name": n, "ok": bool(ok), "value": v, "limit": lm, "text": t} for n, ok, v, lm, t in checks]
    failed = next((r for r in rows if not r["ok"]), None)
    return {
        "ok": failed is None,
        "failed": None if failed is None else (f"check {failed['name']!r} failed: {failed['text']}; got "
                                               f"{_fmt(failed['value'])}, limit {_fmt(failed['limit'])}"),
        "checks": rows,
        "limits": lim,
        "report": rep,
        "nominal_run": {"u_peak": run["u_peak"], "eps_peak": run["eps_peak"]},
    }


def _fmt(v):
    return f"{v:.6g}" if isinstance(v, float) else str(v)


# ---------------------------------------------------------------------------
# Figure
# ---------------------------------------------------------------------------
def plot_fig2(path, controller=None, target: DesignTarget = PAPER_TARGET):
    """Fig. 2 of the paper: |G(e^{j w Ts})| and |K(e^{j w Ts})| in dB versus w (rad/s), written to ``path``.

    Left: 10 rad/s .. Nyquist (pi/Ts rad/s), log axis; right: zoom on the target's
    window (shaded; [72748, 72828] rad/s for the paper's) with the plants at its ends.
    The paper's axes are carried to another device as its limits are: offsets from
    the window's centre scaled by the window's half-span, the fine grid around each
    plant by the half-width (the paper's figure is unchanged).

    Parameters
    ----------
    path : str or Path
        Output image (PNG).
    controller : DiscreteController or (A, B, C, D), optional
        Default the shipped controller.
    target : DesignTarget
        Device, sampling time and window; default the paper's.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if controller is None:
        K = shipped()
    elif isinstance(controller, DiscreteController):
        K = controller
    else:
        K = as_controller(*controller, ts=target.ts)
    ts, plant, wr0, (lo, hi) = target.ts, target.model(), target.resonance, target.window
    nyq = math.pi / ts
    p_lo, p_hi = PAPER_TARGET.window
    c_p, c = (p_lo + p_hi) / 2.0, (lo + hi) / 2.0
    span = (hi - lo) / (p_hi - p_lo)  # 1.0 for the paper's window
    hw = target.half_width / PAPER_TARGET.half_width  # 1.0 for the paper's device
    at = lambda x: c + (x - c_p) * span  # noqa: E731  (the paper's axis point x on this window)
    # The paper's resonance is 2 xi omega_r ~ 0.9 rad/s wide (half power): sampled every 2 mrad/s
    # within +-2 rad/s (4.7 half-widths) of each plant drawn and geometrically coarser away from it,
    # so the peak drawn is the true one, not a sample beside it.
    away = np.geomspace(2.0, 2000.0, 400) * hw
    near = lambda wr: wr + np.r_[np.linspace(-2.0, 2.0, 2001) * hw, away, -away]  # noqa: E731
    dense = np.concatenate([near(wr) for wr in (wr0, lo, hi)])
    w = np.unique(np.r_[np.logspace(1, math.log10(nyq), 2000), np.linspace(at(72000.0), at(73600.0), 1500), dense])
    w = w[(w > 0) & (w < nyq)]
    z_lo, z_hi = at(72600.0), at(72980.0)
    wz = np.unique(np.r_[np.linspace(z_lo, z_hi, 3001), dense])
    wz = wz[(wz >= z_lo) & (wz <= z_hi)]
    db = lambda h: 20.0 * np.log10(np.abs(h))  # noqa: E731
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax1.semilogx(w, db(plant_response(wr0, w, ts, plant)), "b", label=r"$\hat G_x$")
    ax1.semilogx(w, db(K.frequency_response(w)), "r", label=r"$K_x$")
    ax1.set_xlabel(r"$\omega$ (rad/s)")
    ax1.set_ylabel("magnitude (dB)")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend()
    ax2.axvspan(lo, hi, color="0.9")
    for wr in (lo, hi):
        ax2.plot(wz, db(plant_response(wr, wz, ts, plant)), "b:", lw=0.8)
    ax2.plot(wz, db(plant_response(wr0, wz, ts, plant)), "b", label=r"$\hat G_x$")
    ax2.plot(wz, db(K.frequency_response(wz)), "r", label=r"$K_x$")
    ax2.set_xlabel(r"$\omega$ (rad/s)")
    ax2.set_ylabel("magnitude (dB)")
    ax2.ticklabel_format(axis="x", style="plain", useOffset=False)
    ax2.legend(fontsize=8, loc="center left")
    ax2.grid(True, alpha=0.3)
    ax1.set_title("10 rad/s to Nyquist", fontsize=9)
    ax2.set_title(f"zoom: interval {lo:.0f}-{hi:.0f} rad/s (shaded), "
                  "dotted: plants at its ends", fontsize=9)
    fig.suptitle(r"Fig. 2: the plant $|\hat G_x(e^{j\omega T_s})|$ and the controller $|K_x(e^{j\omega T_s})|$")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
