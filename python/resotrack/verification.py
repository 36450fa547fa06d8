"""Verification of a drive-loop controller K_x(z) against the nominal model of eq. (1).

Owns the checks a controller must pass before it ships: its structure (discrete,
Ts = 1.6e-5 s, fourth order), robust stability over the resonance interval
[72748, 72828] rad/s (``robustness_report``), the nominal performance of the
70 s run of Section II.A (``linear_nominal_run``), its transfer function and the
Fig. 2 plot. ``check_*`` turn the requirements into booleans for the tests.

It owns no model of its own: the ZOH plant comes from ``resotrack.plant``
(computed in the Rust core), the shipped controller and every frequency response
from ``resotrack.controller.DiscreteController``, and the noise v from
``resotrack.noise.NoiseModel.sample`` (the very samples the bench draws).

Loop of Fig. 1: e = x_ref - x, u = K_x(z) e, x = G_x(z) u + v. A controller is
given either as a ``DiscreteController`` or as the matrices (A, B, C, D) of
x(t+1) = A x + B e, u = C x + D e (e and u in V). numpy and scipy only
(matplotlib, for ``plot_fig2``, is imported when it is called). Units are SI
throughout: s, rad/s, V.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from .controller import DiscreteController, shipped
from .noise import NoiseModel
from .plant import NOMINAL, OMEGA_R_NOMINAL, TS

OMEGA_R_INTERVAL = (72748.0, 72828.0)  #: resonance interval over -10..70 C (rad/s)
X_REF_AMPLITUDE = 0.5  #: amplitude of x_ref (V)
RAMP_DURATION = 4.0  #: amplitude ramp duration (s)
RUN_DURATION = 70.0  #: nominal run length (s)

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


def plant_zoh(omega_r: float = OMEGA_R_NOMINAL, ts: float = TS):
    """Exact ZOH discretisation of eq. (1) with resonance ``omega_r`` (rad/s), xi fixed.

    The discretisation is ``resotrack.plant.DriveMass.zoh`` (Rust core).

    Parameters
    ----------
    omega_r : float
        Resonance frequency (rad/s).
    ts : float
        Sampling time (s).

    Returns
    -------
    (A (3, 3), B (3, 1), C (1, 3), D (1, 1))
        States (q, dq/dt / wn, x) of ``DriveMass.continuous``; input u (V), output x (V).
    """
    Ad, Bd = NOMINAL.with_omega_r(float(omega_r)).zoh(ts)
    return np.asarray(Ad, float), np.asarray(Bd, float).reshape(3, 1), _PLANT_C.copy(), np.zeros((1, 1))


def plant_response(omega_r: float, omega, ts: float = TS) -> np.ndarray:
    """G(e^{j omega ts}) (V/V) of the ZOH plant of resonance ``omega_r`` (rad/s) at ``omega`` (rad/s).

    Evaluated by ``DiscreteController.frequency_response`` (any discrete SISO state space).
    """
    return as_controller(*plant_zoh(omega_r, ts), ts=ts).frequency_response(np.atleast_1d(omega))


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
def robustness_report(A, B=None, C=None, D=None, omegas=None, ts: float = TS):
    """Robustness of a discrete controller over the resonances ``omegas``.

    For every ZOH plant ``plant_zoh(omega)``: the largest closed-loop pole modulus,
    |K(e^{j omega ts})| and |S(e^{j omega ts})| = |1/(1 + G K)| at that plant's
    resonance omega.

    Parameters
    ----------
    A, B, C, D : DiscreteController, or the controller's matrices (see ``as_controller``)
    omegas : array of float, optional
        Resonances (rad/s); default 161 points over [72748, 72828] rad/s.
    ts : float
        Sampling time (s) of the plant (and of the matrices, if given).

    Returns
    -------
    dict
        Scalars (moduli dimensionless, |K| in V/V) and per-omega lists.
    """
    k = as_controller(A, B, C, D, ts)
    if omegas is None:
        omegas = np.linspace(*OMEGA_R_INTERVAL, 161)
    omegas = np.atleast_1d(np.asarray(omegas, float))
    kw = k.frequency_response(omegas)
    kmag = np.abs(kw)
    radii, smag = [], []
    for w, kv in zip(omegas, kw):
        radii.append(float(np.abs(np.linalg.eigvals(closed_loop(plant_zoh(w, ts), k)[0])).max()))
        smag.append(float(abs(1.0 / (1.0 + plant_response(w, w, ts)[0] * kv))))
    kpoles = np.linalg.eigvals(k.A)
    k_nom = k.frequency_response(np.array([OMEGA_R_NOMINAL]))[0]
    g_nom = plant_response(OMEGA_R_NOMINAL, OMEGA_R_NOMINAL, ts)[0]
    hf = np.linspace(80000.0, math.pi / ts, 400)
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
        "abs_K_max_above_80000_rad_s": float(np.abs(k.frequency_response(hf)).max()),
        "controller_pole_radius_max": float(np.abs(kpoles).max()),
        "controller_stable": bool(np.abs(kpoles).max() < 1.0),
    }


def linear_nominal_run(A=None, B=None, C=None, D=None, omega_r: float = OMEGA_R_NOMINAL,
                       duration: float = RUN_DURATION, amplitude: float = X_REF_AMPLITUDE,
                       ramp: float = RAMP_DURATION, noise: NoiseModel = NoiseModel(), seed: int = 0,
                       ts: float = TS, return_signals: bool = False):
    """Linear nominal run of Section II.A (``duration`` s, default 70 s) with a discrete controller.

    x_ref(t) = a(t) sin(omega_r t), a(t) a raised-cosine ramp from 0 to ``amplitude``
    over ``ramp`` s; plant ``plant_zoh(omega_r)``; noise v = ``noise.sample(n, seed)``,
    the samples the bench (``resotrack.simulation``, Rust core) draws for that seed.
    No saturation, so e = S (x_ref - v) and u = K S (x_ref - v) are obtained exactly
    by filtering x_ref - v through ``closed_loop`` (``modal_filter``).

    Parameters
    ----------
    A, B, C, D : DiscreteController, or the controller's matrices; default the shipped controller.
    omega_r : float
        Resonance of the plant and frequency of x_ref (rad/s).
    duration, ramp : float
        Run length and ramp duration (s).
    amplitude : float
        Final amplitude of x_ref (V).
    noise : NoiseModel
        The noise v (V); default ``NoiseModel()`` (0.0027 V in 0..100 rad/s, 1e-4 V floor).
    seed : int
        Noise seed.
    ts : float
        Sampling time (s).
    return_signals : bool
        Also return the signals.

    Returns
    -------
    dict
        "u_peak" = max |u| (V) and "eps_peak" = max |e| (V) for t >= ``ramp`` s (noise
        included), plus, if ``return_signals``, the arrays "t" (s), "u" (V), "e" (V),
        "x_ref" (V), "v" (V).
    """
    k = shipped() if A is None else as_controller(A, B, C, D, ts)
    n = int(round(duration / ts))
    t = np.arange(n) * ts
    amp = np.where(t < ramp, amplitude * 0.5 * (1.0 - np.cos(np.pi * t / ramp)), amplitude)
    x_ref = amp * np.sin(omega_r * t)
    v = noise.sample(n, seed, ts)
    y = modal_filter(*closed_loop(plant_zoh(omega_r, ts), k), x_ref - v)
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
def check_structure(A, B=None, C=None, D=None, ts: float = TS, order: int = 4):
    """Requirement 1: K is discrete with sampling time 1.6e-5 s and of order ``order``.

    ``ts`` (s) is the sampling time of the matrices (a ``DiscreteController`` brings
    its own). Controller stability is reported, not required.

    Returns
    -------
    (bool, dict)
    """
    k = as_controller(A, B, C, D, ts)
    ok = k.A.shape == (order, order) and abs(k.dt - 1.6e-5) <= 1e-20
    return ok, {"order": k.order, "ts": k.dt, "controller_stable": bool(np.abs(np.linalg.eigvals(k.A)).max() < 1)}


def check_robust_stability(A, B=None, C=None, D=None, omegas=None, abs_k_min: float = 20.0,
                           abs_s_max: float = 0.02):
    """Requirement 2: every ZOH plant with resonance in ``omegas`` (rad/s) is stabilised.

    Also |K(e^{j wr Ts})| >= ``abs_k_min`` (V/V) and |S| <= ``abs_s_max`` at every
    resonance wr. ``omegas`` defaults to 161 points over [72748, 72828] rad/s.

    Returns
    -------
    (bool, dict)
        The verdict and the ``robustness_report``.
    """
    rep = robustness_report(A, B, C, D, omegas)
    ok = rep["worst_closed_loop_pole_radius"] < 1.0 and rep["abs_K_min"] >= abs_k_min and rep["abs_S_max"] <= abs_s_max
    return ok, rep


def check_nominal_performance(A=None, B=None, C=None, D=None, u_max: float = 0.25, eps_max: float = 0.02,
                              **run_kwargs):
    """Requirement 3: the nominal run gives u_peak <= ``u_max`` (V) and eps_peak <= ``eps_max`` (V) for t >= 4 s.

    ``run_kwargs`` go to ``linear_nominal_run``. Returns (bool, its result dict).
    """
    res = linear_nominal_run(A, B, C, D, **run_kwargs)
    return res["u_peak"] <= u_max and res["eps_peak"] <= eps_max, res


# ---------------------------------------------------------------------------
# Figure
# ---------------------------------------------------------------------------
def plot_fig2(path, controller=None):
    """Fig. 2 of the paper: |G(e^{j w Ts})| and |K(e^{j w Ts})| in dB versus w (rad/s), written to ``path``.

    Left: 10 rad/s .. Nyquist (pi/Ts rad/s), log axis; right: zoom on the resonance
    interval [72748, 72828] rad/s (shaded) with the plants at its ends.

    Parameters
    ----------
    path : str or Path
        Output image (PNG).
    controller : DiscreteController or (A, B, C, D), optional
        Default the shipped controller.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if controller is None:
        K = shipped()
    elif isinstance(controller, DiscreteController):
        K = controller
    else:
        K = as_controller(*controller)
    # The resonance is 2 xi omega_r ~ 0.9 rad/s wide (half power): sampled every 2 mrad/s
    # within +-2 rad/s of each plant drawn and geometrically coarser away from it, so the
    # peak drawn is the true one, not a sample beside it.
    away = np.geomspace(2.0, 2000.0, 400)
    near = lambda wr: wr + np.r_[np.linspace(-2.0, 2.0, 2001), away, -away]  # noqa: E731
    dense = np.concatenate([near(wr) for wr in (OMEGA_R_NOMINAL, *OMEGA_R_INTERVAL)])
    w = np.unique(np.r_[np.logspace(1, math.log10(math.pi / TS), 2000), np.linspace(72000, 73600, 1500), dense])
    w = w[(w > 0) & (w < math.pi / TS)]
    wz = np.unique(np.r_[np.linspace(72600.0, 72980.0, 3001), dense])
    wz = wz[(wz >= 72600.0) & (wz <= 72980.0)]
    db = lambda h: 20.0 * np.log10(np.abs(h))  # noqa: E731
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax1.semilogx(w, db(plant_response(OMEGA_R_NOMINAL, w)), "b", label=r"$\hat G_x$")
    ax1.semilogx(w, db(K.frequency_response(w)), "r", label=r"$K_x$")
    ax1.set_xlabel(r"$\omega$ (rad/s)")
    ax1.set_ylabel("magnitude (dB)")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend()
    ax2.axvspan(*OMEGA_R_INTERVAL, color="0.9")
    for wr in OMEGA_R_INTERVAL:
        ax2.plot(wz, db(plant_response(wr, wz)), "b:", lw=0.8)
    ax2.plot(wz, db(plant_response(OMEGA_R_NOMINAL, wz)), "b", label=r"$\hat G_x$")
    ax2.plot(wz, db(K.frequency_response(wz)), "r", label=r"$K_x$")
    ax2.set_xlabel(r"$\omega$ (rad/s)")
    ax2.set_ylabel("magnitude (dB)")
    ax2.ticklabel_format(axis="x", style="plain", useOffset=False)
    ax2.legend(fontsize=8, loc="center left")
    ax2.grid(True, alpha=0.3)
    ax1.set_title("10 rad/s to Nyquist", fontsize=9)
    ax2.set_title(f"zoom: interval {OMEGA_R_INTERVAL[0]:.0f}-{OMEGA_R_INTERVAL[1]:.0f} rad/s (shaded), "
                  "dotted: plants at its ends", fontsize=9)
    fig.suptitle(r"Fig. 2: the plant $|\hat G_x(e^{j\omega T_s})|$ and the controller $|K_x(e^{j\omega T_s})|$")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
