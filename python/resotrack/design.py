"""Synthesis and verification of the drive loop's fourth-order H-infinity controller K_x(z).

Loop of Fig. 1 of Morelli et al.: e = x_ref - x, u = K_x(z) e (+ excitation r),
x = G_x(z) u + v, sampled every TS = 1.6e-5 s. The plant is the exact
zero-order-hold discretisation of eq. (1),

    G(s) = k / ((s^2/wn^2 + 2 xi s/wn + 1) (s/kf + 1)),

xi = 5.9e-6, k = -5.46e-5, kf = 5.7e4 rad/s and wn = wr / sqrt(1 - 2 xi^2), the
resonance wr lying in [72748, 72828] rad/s (-10..70 C, nominal 72788.728864 rad/s
at 30 C).

Design (``synthesize_controller``), an S/KS mixed-sensitivity problem solved by
``control.mixsyn`` (slycot):

* w-plane: the exact ZOH plant is mapped to a continuous "w" plane by the
  bilinear (Tustin) map z = (1 + w Ts/2) / (1 - w Ts/2), which preserves
  H-infinity norms and stability; the controller is mapped back with the inverse
  map. The w-plane frequency is (2/Ts) tan(omega Ts/2), so the weights sit at the
  warped frequencies. w is further scaled by the warped nominal resonance
  (w-plane resonance at 1 rad/s), and the plant is put in a real modal form first:
  in physical coordinates the problem is too badly scaled for the Riccati solvers.
* W1 (on S): resonant weight at wr, peak 300, floor 0.5, damping 1e-4.
* W2 (on KS): c (s^2 + 2 za s + 1)/(s^2 + 2 zb s + 1), c = 5, zb = 0.05,
  za = zb/100: 100 times smaller at wr than at low AND high frequency, so that
  |K| stays below 1 at the 0..100 rad/s noise band and rolls off away from wr.
* Pole-region shift: the problem is posed for the shifted plant G_w(s - eps)
  (eps = 3e-4 in scaled w units, i.e. about 25 rad/s) and the controller shifted
  back, so every nominal closed-loop w-plane pole has real part < -eps. Without
  it the optimal S/KS controller cancels the plant's lightly damped poles (a
  sharp notch of K at the nominal wr, closed-loop poles left at radius
  0.99999313), which is fragile as wr moves.
* gamma: control.mixsyn gives gamma_opt; the controller kept is the central
  suboptimal one at 1.2 gamma_opt (better conditioned: no near pole/zero
  cancellation at wr, |K| ~ 0.006 at DC and < 0.3 above 80000 rad/s).
* Reduction: the seventh-order controller is reduced to order 4 by
  balanced residualization (singular perturbation of the balanced realisation,
  which keeps the DC gain and therefore the low-frequency noise path K(1)).

Verification: ``robustness_report`` (closed-loop poles for every ZOH plant with
wr on a grid, |K| and |S| at each resonance) and ``linear_nominal_run`` (the 70 s
nominal run of Section II.A, linear, by superposition, with the noise model
below). ``check_*`` functions turn the requirements into booleans for the tests.

Only numpy, scipy and matplotlib are imported at module import; python-control
and slycot are imported lazily by ``synthesize_controller``. Regenerate the
shipped coefficients with

    python -m resotrack.design --out python/resotrack/data/hinf_controller.json

Units are SI throughout: s, rad/s, V.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from scipy import linalg, signal

# ---------------------------------------------------------------------------
# Constants of the paper (Section II)
# ---------------------------------------------------------------------------
from .plant import NOMINAL, OMEGA_R_NOMINAL, TS  # noqa: E402  (the plant of eq. (1) lives in plant.py)
OMEGA_R_INTERVAL = (72748.0, 72828.0)  #: resonance interval over -10..70 C (rad/s)
X_REF_AMPLITUDE = 0.5  #: amplitude of x_ref (V)
RAMP_DURATION = 4.0  #: amplitude ramp duration (s)
RUN_DURATION = 70.0  #: nominal run length (s)
NOISE_STD = 0.0027  #: std of the low-frequency noise v (V)
NOISE_BANDWIDTH = 100.0  #: cut-off of the low-frequency noise (rad/s)
NOISE_FLOOR = 1e-4  #: rms of the white noise floor (V)

DEFAULT_CONTROLLER_PATH = Path(__file__).resolve().parent / "data" / "hinf_controller.json"

#: default weights of ``synthesize_controller`` (scaled w-plane, resonance at 1 rad/s)
DEFAULT_DESIGN = dict(
    order=4,
    w1_peak=300.0,
    w1_floor=0.5,
    w1_damping=1e-4,
    w2_gain=5.0,
    w2_ratio=100.0,
    w2_damping=0.05,
    shift=3e-4,
    gamma_factor=1.2,
)


# ---------------------------------------------------------------------------
# Plant
# ---------------------------------------------------------------------------
def natural_frequency(omega_r: float) -> float:
    """Natural frequency wn (rad/s) whose resonance wn sqrt(1 - 2 xi^2) is ``omega_r`` (rad/s)."""
    return NOMINAL.with_omega_r(float(omega_r)).omega_n


def continuous_plant(omega_r: float = OMEGA_R_NOMINAL):
    """Continuous state space (A, B, C, D) of eq. (1) with its resonance at ``omega_r`` (rad/s):
    ``resotrack.plant.DriveMass.continuous`` (states q, dq/dt / wn, x; input u and output x in V)."""
    return NOMINAL.with_omega_r(float(omega_r)).continuous()


def nominal_plant_zoh(omega_r: float = OMEGA_R_NOMINAL):
    """Exact zero-order-hold discretisation (sampling time TS = 1.6e-5 s) of eq. (1).

    ``omega_r`` is the resonance (rad/s), xi is kept fixed. Returns scipy-style
    discrete (A, B, C, D) in the physical coordinates of ``continuous_plant``
    (input u in V, output x in V, one sample per TS s). Its transfer function is
    (b1 z^-1 + b2 z^-2 + b3 z^-3) / (1 + f1 z^-1 + f2 z^-2 + f3 z^-3).
    """
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete(continuous_plant(omega_r), TS, method="zoh")
    return Ad, Bd, Cd, Dd


def real_modal_form(A, B, C, D):
    """Real modal realisation of a SISO state space (any time domain, same units as the input).

    One 2x2 block [[s, w], [-w, s]] per complex pair and one 1x1 block per real pole,
    each block scaled so that its input and output vectors have equal norms (and the
    complex blocks rotated so that their input vector is [b, 0]). This realisation is
    well conditioned where the physical one (entries 1e-5 .. 5e9) is not.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1, 1)
    C = np.asarray(C, float).reshape(1, -1)
    D = np.asarray(D, float).reshape(1, 1)
    ev, V = np.linalg.eig(A)
    n = len(ev)
    used = np.zeros(n, bool)
    cols, sizes = [], []
    for i in np.argsort(-np.abs(ev)):
        if used[i]:
            continue
        if abs(ev[i].imag) > 1e-12 * max(1.0, abs(ev[i])):
            cand = [k for k in range(n) if not used[k] and k != i]
            j = cand[int(np.argmin([abs(ev[k] - ev[i].conjugate()) for k in cand]))]
            used[i] = used[j] = True
            v = V[:, i] if ev[i].imag > 0 else V[:, j]
            cols.append(np.column_stack([v.real, v.imag]))
            sizes.append(2)
        else:
            used[i] = True
            cols.append(V[:, [i]].real)
            sizes.append(1)
    T = np.hstack(cols)
    Am = np.linalg.solve(T, A @ T)
    Bm = np.linalg.solve(T, B)
    Cm = C @ T
    S = np.eye(n)
    k = 0
    for nb in sizes:
        blk = slice(k, k + nb)
        b, c = Bm[blk, 0], Cm[0, blk]
        sc = math.sqrt(np.linalg.norm(b) / max(np.linalg.norm(c), 1e-300))
        if nb == 2:
            th = math.atan2(b[1], b[0])
            S[blk, blk] = sc * np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        else:
            S[blk, blk] = sc
        k += nb
    Am = np.linalg.solve(S, Am @ S)
    Bm = np.linalg.solve(S, Bm)
    Cm = Cm @ S
    # exact block structure: drop the round-off couplings between blocks
    mask = np.zeros((n, n), bool)
    k = 0
    for nb in sizes:
        mask[k : k + nb, k : k + nb] = True
        k += nb
    Am = np.where(mask, Am, 0.0)
    return Am, Bm, Cm, D.copy()


def plant_modal(omega_r: float = OMEGA_R_NOMINAL):
    """ZOH plant (TS s) of resonance ``omega_r`` (rad/s) in the real modal form of ``real_modal_form``."""
    return real_modal_form(*nominal_plant_zoh(omega_r))


# ---------------------------------------------------------------------------
# w-plane (bilinear) maps and reduction
# ---------------------------------------------------------------------------
def prewarp(omega, ts: float = TS):
    """w-plane frequency (rad/s) of the discrete frequency ``omega`` (rad/s): (2/ts) tan(omega ts/2)."""
    return (2.0 / ts) * np.tan(np.asarray(omega, float) * ts / 2.0)


def discrete_to_w(A, B, C, D, alpha: float):
    """Bilinear map z = (alpha + w)/(alpha - w) of a discrete state space to the w plane.

    ``alpha`` = 2/Ts (1/s) for the plain Tustin map, or 2/(Ts w0) for a w plane
    whose frequencies are in units of w0 (rad/s). Gramians and H-infinity norm are
    preserved.
    """
    n = A.shape[0]
    eye = np.eye(n)
    M = np.linalg.inv(A + eye)
    r = math.sqrt(2.0 * alpha)
    return alpha * (A - eye) @ M, r * M @ B, r * C @ M, D - C @ M @ B


def w_to_discrete(A, B, C, D, alpha: float):
    """Inverse of ``discrete_to_w``: w = alpha (z - 1)/(z + 1) (alpha in the units of ``discrete_to_w``)."""
    n = A.shape[0]
    eye = np.eye(n)
    M = np.linalg.inv(alpha * eye - A)
    r = math.sqrt(2.0 * alpha)
    return (alpha * eye + A) @ M, r * M @ B, r * C @ M, D + C @ M @ B


def _psd_sqrt(M):
    w, V = np.linalg.eigh((M + M.T) / 2.0)
    return V * np.sqrt(np.clip(w, 1e-300, None))


def balanced_residualization(A, B, C, D, order: int):
    """Balanced residualization (singular perturbation approximation) of a stable continuous system.

    Keeps ``order`` states of the balanced realisation and residualises the others
    (their derivatives set to zero), which preserves the DC gain. Returns
    (Ar, Br, Cr, Dr, hankel_singular_values); time unit that of the input system.
    """
    P = linalg.solve_continuous_lyapunov(A, -B @ B.T)
    Q = linalg.solve_continuous_lyapunov(A.T, -C.T @ C)
    R, L = _psd_sqrt(P), _psd_sqrt(Q)
    U, hsv, Vt = np.linalg.svd(L.T @ R)
    S = np.diag(hsv**-0.5)
    T = R @ Vt.T @ S
    Ti = S @ U.T @ L.T
    Ab, Bb, Cb = Ti @ A @ T, Ti @ B, C @ T
    r = order
    A11, A12, A21, A22 = Ab[:r, :r], Ab[:r, r:], Ab[r:, :r], Ab[r:, r:]
    X = np.linalg.solve(A22, A21)
    Y = np.linalg.solve(A22, Bb[r:])
    return A11 - A12 @ X, Bb[:r] - A12 @ Y, Cb[:, :r] - Cb[:, r:] @ X, D - Cb[:, r:] @ Y, hsv


# ---------------------------------------------------------------------------
# Synthesis
# ---------------------------------------------------------------------------
def synthesize_controller(
    omega_r: float = OMEGA_R_NOMINAL,
    order: int = DEFAULT_DESIGN["order"],
    w1_peak: float = DEFAULT_DESIGN["w1_peak"],
    w1_floor: float = DEFAULT_DESIGN["w1_floor"],
    w1_damping: float = DEFAULT_DESIGN["w1_damping"],
    w2_gain: float = DEFAULT_DESIGN["w2_gain"],
    w2_ratio: float = DEFAULT_DESIGN["w2_ratio"],
    w2_damping: float = DEFAULT_DESIGN["w2_damping"],
    shift: float = DEFAULT_DESIGN["shift"],
    gamma_factor: float = DEFAULT_DESIGN["gamma_factor"],
):
    """H-infinity S/KS mixed-sensitivity synthesis of the discrete controller K_x(z) (Ts = 1.6e-5 s).

    Parameters (the frequency-like ones are in the scaled w plane, where 1 is the
    warped resonance (2/Ts) tan(omega_r Ts/2) rad/s and 1e-4 is about 8 rad/s):

    omega_r : nominal resonance of the design model (rad/s).
    order : order of the shipped (reduced) controller.
    w1_peak, w1_floor : |W1| at the resonance and far from it (-).
    w1_damping : damping of W1's poles (-); W1 = floor (s^2 + 2 (peak/floor) d s + 1)/(s^2 + 2 d s + 1).
    w2_gain : |W2| at low and high frequency (-).
    w2_ratio : |W2| far from the resonance divided by |W2| at it (-).
    w2_damping : damping zb of W2's poles (-); W2 = gain (s^2 + 2 (zb/ratio) s + 1)/(s^2 + 2 zb s + 1).
    shift : pole-region shift eps (scaled w units, 1/s): design for G_w(s - eps), so the
        nominal closed-loop w-plane poles satisfy Re < -eps.
    gamma_factor : the shipped controller is the central suboptimal controller at
        gamma = gamma_factor * gamma_opt (gamma_opt from ``control.mixsyn``); near
        gamma_opt the central controller is ill-conditioned (DC gain at its bound,
        near pole/zero cancellations at wr). 1 gives mixsyn's own controller.

    Returns a dict: "A", "B", "C", "D" (discrete K of order ``order``, input e in V,
    output u in V, balanced realisation), "ts" (s), "gamma" (H-infinity level of the
    shifted problem met by the full-order controller), "gamma_opt", "full_order", "hankel_singular_values" (w plane),
    "full" (the discrete full-order controller as (A, B, C, D)) and "design"
    (a JSON-ready description of the weights).

    Needs python-control and slycot (``pip install resotrack[design]``).
    """
    try:
        import control as ct
        import slycot  # noqa: F401  (control.mixsyn needs it)
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "resotrack.design.synthesize_controller needs python-control and slycot: "
            "pip install resotrack[design]"
        ) from exc
    import warnings

    w0 = float(prewarp(omega_r))  # warped resonance (rad/s)
    alpha = (2.0 / TS) / w0  # bilinear constant of the scaled w plane
    Aw, Bw, Cw, Dw = discrete_to_w(*plant_modal(omega_r), alpha)
    G = ct.ss(Aw + shift * np.eye(3), Bw, Cw, Dw)
    s = ct.tf("s")
    zn = w1_damping * w1_peak / w1_floor
    W1 = ct.ss(w1_floor * (s**2 + 2 * zn * s + 1) / (s**2 + 2 * w1_damping * s + 1))
    za = w2_damping / w2_ratio
    W2 = ct.ss(w2_gain * (s**2 + 2 * za * s + 1) / (s**2 + 2 * w2_damping * s + 1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        K, _cl, info = ct.mixsyn(G, W1, W2, None)
    gamma_opt = float(info[0])
    if gamma_factor == 1.0:
        gamma = gamma_opt
        Ak, Bk, Ck, Dk = (np.asarray(M) for M in (K.A, K.B, K.C, K.D))
    else:
        from slycot import sb10ad

        gamma = gamma_factor * gamma_opt
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            P = ct.augw(G, W1, W2, None)  # the generalised plant mixsyn uses
        out = sb10ad(P.nstates, P.ninputs, P.noutputs, 1, 1, gamma, P.A, P.B, P.C, P.D, job=4)
        Ak, Bk, Ck, Dk = out[1:5]
    Ak = Ak - shift * np.eye(Ak.shape[0])
    if np.linalg.eigvals(Ak).real.max() >= 0:
        raise RuntimeError("full-order controller is not stable; balanced residualization needs a stable K")
    Ar, Br, Cr, Dr, hsv = balanced_residualization(Ak, Bk, Ck, Dk, order)
    Ad, Bd, Cd, Dd = w_to_discrete(Ar, Br, Cr, Dr, alpha)
    full = w_to_discrete(Ak, Bk, Ck, Dk, alpha)
    design = {
        "method": "H-infinity S/KS mixed sensitivity, control.mixsyn (slycot sb10ad), in the w plane",
        "w_plane": "bilinear map z = (1 + w Ts/2)/(1 - w Ts/2) of the exact ZOH plant, w scaled by "
        "w0 = (2/Ts) tan(omega_r Ts/2); controller mapped back by the inverse bilinear map",
        "omega_r_design_rad_s": float(omega_r),
        "w0_warped_rad_s": w0,
        "W1": f"{w1_floor!r} (s^2 + 2*{zn!r} s + 1)/(s^2 + 2*{w1_damping!r} s + 1), s = w/w0 "
        f"(peak {w1_peak!r} at wr, floor {w1_floor!r})",
        "W2": f"{w2_gain!r} (s^2 + 2*{za!r} s + 1)/(s^2 + 2*{w2_damping!r} s + 1), s = w/w0 "
        f"({w2_ratio!r}x smaller at wr than at low and high frequency)",
        "shift": f"design on G_w(s - {shift!r}) (s = w/w0), controller shifted back: nominal "
        f"closed-loop w-plane poles have Re(w) < -{shift * w0!r} rad/s",
        "gamma_opt": gamma_opt,
        "gamma": gamma,
        "controller": f"central suboptimal H-infinity controller at gamma = {gamma_factor!r} * gamma_opt "
        "(slycot sb10ad, job 4, on control.augw's generalised plant)",
        "full_order": int(Ak.shape[0]),
        "reduction": f"balanced residualization (DC-preserving) in the w plane to order {order}",
        "hankel_singular_values_full": [float(x) for x in hsv],
    }
    return {
        "A": Ad,
        "B": Bd,
        "C": Cd,
        "D": Dd,
        "ts": TS,
        "gamma": gamma,
        "gamma_opt": gamma_opt,
        "full_order": int(Ak.shape[0]),
        "hankel_singular_values": hsv,
        "full": full,
        "design": design,
    }


# ---------------------------------------------------------------------------
# Analysis (numpy/scipy only)
# ---------------------------------------------------------------------------
def _as_ss(A, B, C, D):
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0]
    return A, np.asarray(B, float).reshape(n, 1), np.asarray(C, float).reshape(1, n), np.asarray(D, float).reshape(1, 1)


def frequency_response(A, B, C, D, omega, ts: float = TS):
    """H(e^{j omega ts}) of a SISO discrete state space at the frequencies ``omega`` (rad/s)."""
    A, B, C, D = _as_ss(A, B, C, D)
    n = A.shape[0]
    om = np.atleast_1d(np.asarray(omega, float))
    out = np.empty(om.shape, complex)
    eye = np.eye(n)
    for i, w in np.ndenumerate(om):
        out[i] = (C @ np.linalg.solve(np.exp(1j * w * ts) * eye - A, B))[0, 0] + D[0, 0]
    return out


def closed_loop(plant, controller):
    """Discrete closed loop of Fig. 1 from d = x_ref - v (V) to the outputs [e; u] (V).

    ``plant`` = (A, B, C, D) with D = 0 (strictly proper, as the ZOH plant),
    ``controller`` = (A, B, C, D). Since e = S (x_ref - v) and u = K S (x_ref - v),
    this realisation gives both the error and the control signal.
    """
    A, B, C, D = _as_ss(*plant)
    Ak, Bk, Ck, Dk = _as_ss(*controller)
    if np.any(D != 0):
        raise ValueError("plant must be strictly proper")
    nk = Ak.shape[0]
    Acl = np.block([[A - B @ Dk @ C, B @ Ck], [-Bk @ C, Ak]])
    Bcl = np.vstack([B @ Dk, Bk])
    Ccl = np.vstack([np.hstack([-C, np.zeros((1, nk))]), np.hstack([-Dk @ C, Ck])])
    Dcl = np.array([[1.0], [Dk[0, 0]]])
    return Acl, Bcl, Ccl, Dcl


def robustness_report(A, B, C, D, omegas=None, ts: float = TS):
    """Robustness of the discrete controller (A, B, C, D) (Ts = ``ts`` s) over resonances ``omegas`` (rad/s).

    For every ZOH plant ``nominal_plant_zoh(omega)`` (in real modal form), computes
    the largest closed-loop pole modulus, |K(e^{j omega ts})| and
    |S(e^{j omega ts})| = |1/(1 + G K)| at that plant's resonance omega. Default
    ``omegas``: 161 points over [72748, 72828] rad/s. Returns a dict of floats
    (moduli are dimensionless, |K| in V/V) and per-omega lists.
    """
    A, B, C, D = _as_ss(A, B, C, D)
    if omegas is None:
        omegas = np.linspace(*OMEGA_R_INTERVAL, 161)
    omegas = np.atleast_1d(np.asarray(omegas, float))
    radii, kmag, smag = [], [], []
    for w in omegas:
        P = plant_modal(w)
        radii.append(float(np.abs(np.linalg.eigvals(closed_loop(P, (A, B, C, D))[0])).max()))
        k = frequency_response(A, B, C, D, w, ts)[0]
        g = frequency_response(*P, w, ts)[0]
        kmag.append(float(abs(k)))
        smag.append(float(abs(1.0 / (1.0 + g * k))))
    kpoles = np.linalg.eigvals(A)
    nominal = plant_modal(OMEGA_R_NOMINAL)
    k_nom = frequency_response(A, B, C, D, OMEGA_R_NOMINAL, ts)[0]
    g_nom = frequency_response(*nominal, OMEGA_R_NOMINAL, ts)[0]
    hf = np.linspace(80000.0, math.pi / ts, 400)
    return {
        "omegas_rad_s": omegas.tolist(),
        "closed_loop_radius": radii,
        "abs_K": kmag,
        "abs_S": smag,
        "worst_closed_loop_pole_radius": max(radii),
        "stability_margin": 1.0 - max(radii),
        "abs_K_min": min(kmag),
        "abs_K_max": max(kmag),
        "abs_S_max": max(smag),
        "abs_S_nominal": float(abs(1.0 / (1.0 + g_nom * k_nom))),
        "abs_K_nominal": float(abs(k_nom)),
        "abs_K_dc": float(abs(frequency_response(A, B, C, D, 0.0, ts)[0])),
        "abs_K_max_above_80000_rad_s": float(np.abs(frequency_response(A, B, C, D, hf, ts)).max()),
        "controller_pole_radius_max": float(np.abs(kpoles).max()),
        "controller_stable": bool(np.abs(kpoles).max() < 1.0),
    }


def modal_filter(A, B, C, D, x):
    """Filter the input sequence ``x`` through a discrete single-input state space (zero initial state).

    The system is split into its eigen-modes and each (complex pair, real pole) is
    run as a first- or second-order section with ``scipy.signal.lfilter``: exact up
    to round-off and well conditioned for poles at radius 0.99999, unlike one
    high-order polynomial. Returns an array (n_outputs, len(x)) in the output units.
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


def measurement_noise(n: int, seed: int = 0, std: float = NOISE_STD, floor: float = NOISE_FLOOR,
                      bandwidth: float = NOISE_BANDWIDTH, ts: float = TS):
    """Noise v (V), ``n`` samples every ``ts`` s: low-pass part plus white floor.

    White Gaussian noise through a digital second-order Butterworth low-pass with
    cut-off ``bandwidth`` (rad/s), scaled to standard deviation ``std`` (V) over
    the ``n`` samples, plus independent white noise of rms ``floor`` (V). Seeded
    by ``seed`` (numpy default_rng).
    """
    rng = np.random.default_rng(seed)
    b, a = signal.butter(2, bandwidth, fs=2.0 * math.pi / ts)
    low = signal.lfilter(b, a, rng.standard_normal(n))
    low *= std / low.std()
    return low + floor * rng.standard_normal(n)


def linear_nominal_run(A=None, B=None, C=None, D=None, omega_r: float = OMEGA_R_NOMINAL,
                       duration: float = RUN_DURATION, amplitude: float = X_REF_AMPLITUDE,
                       ramp: float = RAMP_DURATION, noise_std: float = NOISE_STD,
                       noise_floor: float = NOISE_FLOOR, seed: int = 0, ts: float = TS,
                       return_signals: bool = False):
    """Linear 70 s nominal run of Section II.A with the controller (A, B, C, D) (Ts = ``ts`` s).

    x_ref(t) = a(t) sin(omega_r t) with a(t) a raised-cosine ramp from 0 to
    ``amplitude`` (V) over ``ramp`` s; plant = ZOH model of resonance ``omega_r``
    (rad/s); noise v from ``measurement_noise`` (``noise_std`` V in 0..100 rad/s plus
    a ``noise_floor`` V rms white floor, seed ``seed``). No saturation, so
    e = S (x_ref - v) and u = K S (x_ref - v) are obtained exactly by filtering
    x_ref - v through the closed loop (``modal_filter``). Controller defaults to the
    shipped one.

    Returns a dict with "u_peak" = max |u| (V) and "eps_peak" = max |e| (V) for
    t >= ``ramp`` s (both including noise), plus, if ``return_signals``, the arrays
    "t" (s), "u" (V), "e" (V), "x_ref" (V), "v" (V).
    """
    if A is None:
        A, B, C, D = load_controller()
    n = int(round(duration / ts))
    t = np.arange(n) * ts
    amp = np.where(t < ramp, amplitude * 0.5 * (1.0 - np.cos(np.pi * t / ramp)), amplitude)
    x_ref = amp * np.sin(omega_r * t)
    v = measurement_noise(n, seed=seed, std=noise_std, floor=noise_floor, ts=ts)
    y = modal_filter(*closed_loop(plant_modal(omega_r), (A, B, C, D)), x_ref - v)
    keep = t >= ramp
    out = {"u_peak": float(np.abs(y[1, keep]).max()), "eps_peak": float(np.abs(y[0, keep]).max())}
    if return_signals:
        out.update(t=t, u=y[1], e=y[0], x_ref=x_ref, v=v)
    return out


# ---------------------------------------------------------------------------
# Shipped controller I/O
# ---------------------------------------------------------------------------
def load_controller(path=None):
    """(A, B, C, D) of the discrete controller stored in ``path`` (default: the shipped JSON); Ts in its "ts" (s)."""
    d = json.loads(Path(path or DEFAULT_CONTROLLER_PATH).read_text())
    A = np.array(d["A"], float)
    n = A.shape[0]
    return A, np.array(d["B"], float).reshape(n, 1), np.array(d["C"], float).reshape(1, n), np.array(d["D"], float).reshape(1, 1)


def transfer_function(A, B, C, D):
    """(num, den) of the SISO discrete state space, descending powers of z, den[0] = 1."""
    num, den = signal.ss2tf(*_as_ss(A, B, C, D))
    return np.ravel(num) / den[0], np.asarray(den) / den[0]


# ---------------------------------------------------------------------------
# Requirement checks (become tests)
# ---------------------------------------------------------------------------
def check_structure(A, B, C, D, ts: float = TS, order: int = 4):
    """Requirement 1: K is discrete with sampling time ``ts`` = 1.6e-5 s and of order ``order``.

    Controller stability is reported, not required. Returns (ok, details).
    """
    A, B, C, D = _as_ss(A, B, C, D)
    ok = A.shape == (order, order) and abs(ts - 1.6e-5) <= 1e-20
    return ok, {"order": A.shape[0], "ts": ts, "controller_stable": bool(np.abs(np.linalg.eigvals(A)).max() < 1)}


def check_robust_stability(A, B, C, D, omegas=None, abs_k_min: float = 20.0, abs_s_max: float = 0.02):
    """Requirement 2: every ZOH plant with wr (rad/s) in ``omegas`` is stabilised.

    Also |K(e^{j wr Ts})| >= ``abs_k_min`` (V/V) and |S| <= ``abs_s_max`` at every
    resonance. Returns (ok, robustness_report dict).
    """
    rep = robustness_report(A, B, C, D, omegas)
    ok = rep["worst_closed_loop_pole_radius"] < 1.0 and rep["abs_K_min"] >= abs_k_min and rep["abs_S_max"] <= abs_s_max
    return ok, rep


def check_nominal_performance(A, B, C, D, u_max: float = 0.25, eps_max: float = 0.02, **run_kwargs):
    """Requirement 3: nominal 70 s run gives u_peak <= ``u_max`` (V) and eps_peak <= ``eps_max`` (V) for t >= 4 s."""
    res = linear_nominal_run(A, B, C, D, **run_kwargs)
    return res["u_peak"] <= u_max and res["eps_peak"] <= eps_max, res


# ---------------------------------------------------------------------------
# Figure
# ---------------------------------------------------------------------------
def plot_fig2(path, controller=None):
    """Fig. 2 of the paper: |G(e^{j w Ts})| and |K(e^{j w Ts})| in dB versus w (rad/s), written to ``path``.

    Left: 10 rad/s .. Nyquist (pi/Ts rad/s), log axis; right: zoom on the resonance
    interval [72748, 72828] rad/s (shaded) with the plants at its ends.
    ``controller`` = (A, B, C, D), default the shipped one.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    K = controller if controller is not None else load_controller()
    G = nominal_plant_zoh()
    w = np.unique(np.r_[np.logspace(1, math.log10(math.pi / TS), 2000), np.linspace(72000, 73600, 1500)])
    wz = np.linspace(72600.0, 72980.0, 3001)
    db = lambda h: 20.0 * np.log10(np.abs(h))  # noqa: E731
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax1.semilogx(w, db(frequency_response(*G, w)), "b", label=r"$\hat G_x$")
    ax1.semilogx(w, db(frequency_response(*K, w)), "r", label=r"$K_x$")
    ax1.set_xlabel(r"$\omega$ (rad/s)")
    ax1.set_ylabel("magnitude (dB)")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend()
    ax2.axvspan(*OMEGA_R_INTERVAL, color="0.9")
    for wr, ls in ((OMEGA_R_INTERVAL[0], ":"), (OMEGA_R_INTERVAL[1], ":")):
        ax2.plot(wz, db(frequency_response(*nominal_plant_zoh(wr), wz)), "b" + ls, lw=0.8)
    ax2.plot(wz, db(frequency_response(*G, wz)), "b", label=r"$\hat G_x$")
    ax2.plot(wz, db(frequency_response(*K, wz)), "r", label=r"$K_x$")
    ax2.set_xlabel(r"$\omega$ (rad/s)")
    ax2.grid(True, alpha=0.3)
    ax2.set_title("resonance interval (dotted: plants at its ends)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------
def build_record(result, seed: int = 0, n_grid: int = 161):
    """JSON-ready record (dict) of a ``synthesize_controller`` result with its verification report."""
    A, B, C, D = (np.asarray(x, float) for x in (result["A"], result["B"], result["C"], result["D"]))
    rep = robustness_report(A, B, C, D, np.linspace(*OMEGA_R_INTERVAL, n_grid))
    runs = {f"{fl!r}": linear_nominal_run(A, B, C, D, noise_floor=fl, seed=seed) for fl in (1e-4, 1e-3)}
    num, den = transfer_function(A, B, C, D)
    report = {
        "omega_r_grid": f"{n_grid} points over [{OMEGA_R_INTERVAL[0]!r}, {OMEGA_R_INTERVAL[1]!r}] rad/s",
        "worst_closed_loop_pole_radius": rep["worst_closed_loop_pole_radius"],
        "abs_K_min_over_interval": rep["abs_K_min"],
        "abs_K_max_over_interval": rep["abs_K_max"],
        "abs_S_at_wr_max_over_interval": rep["abs_S_max"],
        "abs_S_at_wr_nominal": rep["abs_S_nominal"],
        "abs_K_dc": rep["abs_K_dc"],
        "abs_K_max_above_80000_rad_s": rep["abs_K_max_above_80000_rad_s"],
        "controller_stable": rep["controller_stable"],
        "controller_pole_radius_max": rep["controller_pole_radius_max"],
        "nominal_run": {
            "duration_s": RUN_DURATION,
            "noise": f"std {NOISE_STD!r} V, 2nd-order Butterworth 0..{NOISE_BANDWIDTH!r} rad/s, plus white floor; seed {seed}",
            "peaks_for_t_ge_s": RAMP_DURATION,
            "floor_1e-4": {"u_peak": runs["0.0001"]["u_peak"], "eps_peak": runs["0.0001"]["eps_peak"]},
            "floor_1e-3": {"u_peak": runs["0.001"]["u_peak"], "eps_peak": runs["0.001"]["eps_peak"]},
        },
    }
    return {
        "ts": TS,
        "A": A.tolist(),
        "B": B.ravel().tolist(),
        "C": C.ravel().tolist(),
        "D": float(D.ravel()[0]),
        "num": num.tolist(),
        "den": den.tolist(),
        "order": int(A.shape[0]),
        "realization": "balanced (balanced residualization in the w plane, mapped by the gramian-preserving bilinear map)",
        "design": result["design"],
        "report": report,
    }


def main(argv=None):
    """Synthesise K_x, verify it, optionally write the JSON record (``--out``) and Fig. 2 (``--fig``)."""
    p = argparse.ArgumentParser(prog="python -m resotrack.design", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="write the controller record (JSON) here")
    p.add_argument("--fig", type=Path, help="write Fig. 2 (PNG) here")
    p.add_argument("--seed", type=int, default=0, help="noise seed of the nominal runs")
    args = p.parse_args(argv)
    res = synthesize_controller()
    rec = build_record(res, seed=args.seed)
    rep = rec["report"]
    print(f"gamma_opt = {res['gamma_opt']:.6g}, gamma (shifted problem) = {res['gamma']:.6g}, full order {res['full_order']} -> order {rec['order']}")
    print("Hankel singular values (full):", np.array2string(res["hankel_singular_values"], precision=4))
    print(f"worst closed-loop pole radius over the interval = {rep['worst_closed_loop_pole_radius']!r} "
          f"(margin {1 - rep['worst_closed_loop_pole_radius']:.3e})")
    print(f"|K| over the interval: {rep['abs_K_min_over_interval']:.3f} .. {rep['abs_K_max_over_interval']:.3f}; "
          f"|K(1)| = {rep['abs_K_dc']:.4f}; max |K| above 80000 rad/s = {rep['abs_K_max_above_80000_rad_s']:.3f}")
    print(f"|S(wr)|: nominal {rep['abs_S_at_wr_nominal']:.5f}, max over interval {rep['abs_S_at_wr_max_over_interval']:.5f}")
    print(f"controller stable: {rep['controller_stable']} (max pole radius {rep['controller_pole_radius_max']!r})")
    for key in ("floor_1e-4", "floor_1e-3"):
        r = rep["nominal_run"][key]
        print(f"nominal run, {key}: u_peak = {r['u_peak']:.5f} V, eps_peak = {r['eps_peak']:.5f} V")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(rec, indent=1) + "\n")
        print("wrote", args.out)
    if args.fig:
        plot_fig2(args.fig, (np.array(rec["A"]), np.array(rec["B"]), np.array(rec["C"]), rec["D"]))
        print("wrote", args.fig)
    return rec


if __name__ == "__main__":
    main()
