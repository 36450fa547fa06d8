"""H-infinity synthesis of the drive loop's fourth-order controller K_x(z), and its JSON record.

Owns the design of K_x: the weights of any device (``design_weights``: the paper's,
carried to the device by its scales), the w-plane (bilinear) transforms, the
real modal form that makes the plant solvable, the S/KS mixed-sensitivity
problem (``synthesize_controller``), the balanced residualisation to order 4,
and the record written to ``python/resotrack/data/hinf_controller.json`` or by
``resotrack design`` (``build_record``, ``write_record``). What a design is for
(device, sample rate, operating window: ``DesignTarget``), its checks and the
prewarp are those of ``resotrack.verification``; the plant is
``resotrack.plant``'s ZOH (Rust core).

Needs the optional ``design`` extra (python-control and slycot,
``pip install resotrack[design]``), imported by ``synthesize_controller`` only:
importing this module needs numpy and scipy alone.

Loop of Fig. 1 of Morelli et al.: e = x_ref - x, u = K_x(z) e, x = G_x(z) u + v,
sampled every TS = 1.6e-5 s. The plant is the exact zero-order-hold
discretisation of eq. (1),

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
* W1 (on S): resonant weight at wr, peak 300, floor 0.5, damping 1e-4 (13.3
  half-widths xi omega_r, 1/7 of the window's half-span).
* W2 (on KS): c (s^2 + 2 za s + 1)/(s^2 + 2 zb s + 1), c = 5, zb = 0.05,
  za = zb/100: 100 times smaller at wr than at low AND high frequency, so that
  |K| stays below 1 at the 0..100 rad/s noise band and rolls off away from wr.
* Pole-region shift: the problem is posed for the shifted plant G_w(s - eps)
  (eps = 3e-4 in scaled w units, i.e. about 25 rad/s, 40 half-widths) and the controller shifted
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

Any other device (``design_weights``): the numbers above are the paper's
(``DEFAULT_DESIGN``), and each is carried to the device by the ratio of one of its
scales (``resotrack.verification.device_scales``) to the paper's: W1's damping by
the window's half-span, the shift by the half-width xi omega_r (both in scaled w
units, so the sample rate enters through the prewarp), W2's gain by
|G(e^{j omega_r Ts})| (a plant k times larger wants a K k times smaller); the
peak, floor, W2's ratio and damping (relative to the resonance), gamma factor and
order are dimensionless and kept. For the paper's device every ratio is exactly
1: ``design_weights(PAPER_TARGET) == DEFAULT_DESIGN``.

Regenerate the shipped coefficients with

    python -m resotrack.design --out python/resotrack/data/hinf_controller.json

Units are SI throughout: s, rad/s, V.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy import linalg

from .noise import NoiseModel
from .plant import NOMINAL, OMEGA_R_NOMINAL, TS, DriveMass
from .verification import (  # noqa: F401  (prewarp re-exported)
    PAPER_TARGET,
    RAMP_DURATION,
    RUN_DURATION,
    DesignTarget,
    device_scales,
    linear_nominal_run,
    plant_zoh,
    prewarp,
    scale_ratio,
    transfer_function,
    verify,
)


#: the paper's weights of ``synthesize_controller`` (scaled w-plane, resonance at 1 rad/s)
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

#: the device scale (``verification.device_scales``) each weight of ``DEFAULT_DESIGN`` follows
WEIGHT_SCALES = dict(w1_damping="window", shift="half_width", w2_gain="gain")


def design_weights(target: DesignTarget = PAPER_TARGET) -> dict:
    """The weights of ``synthesize_controller`` for ``target``.

    ``DEFAULT_DESIGN`` (the paper's), each weight named in ``WEIGHT_SCALES``
    multiplied by the ratio of the target's scale to the paper's; the others kept.
    The paper's target gives back ``DEFAULT_DESIGN`` exactly.

    Returns
    -------
    dict
        The keys of ``DEFAULT_DESIGN``.
    """
    return {k: (v * scale_ratio(target, WEIGHT_SCALES[k]) if k in WEIGHT_SCALES else v)
            for k, v in DEFAULT_DESIGN.items()}


def relative_weights(weights: dict, target: DesignTarget = PAPER_TARGET) -> dict:
    """The scaled weights of ``weights`` in the device's own units, for the record.

    "w1_damping_half_widths", "w1_damping_window" (fractions of the window's
    half-span), "shift_half_widths", "shift_rad_s" (the w-plane decay rate,
    rad/s) and "w2_gain_over_abs_G" (W2's gain over |G(e^{j omega_r Ts})|, 1/(V/V)).
    """
    sc = device_scales(target)
    return {
        "w1_damping_half_widths": weights["w1_damping"] / sc["half_width"],
        "w1_damping_window": weights["w1_damping"] / sc["window"],
        "shift_half_widths": weights["shift"] / sc["half_width"],
        "shift_rad_s": weights["shift"] * sc["w0"],
        "w2_gain_over_abs_G": weights["w2_gain"] / sc["gain"],
    }


# ---------------------------------------------------------------------------
# Plant in real modal form
# ---------------------------------------------------------------------------
def real_modal_form(A, B, C, D):
    """Real modal realisation of a SISO state space (continuous or discrete).

    One 2x2 block [[s, w], [-w, s]] per complex pair and one 1x1 block per real pole,
    each block scaled so that its input and output vectors have equal norms (and the
    complex blocks rotated so that their input vector is [b, 0]). This realisation is
    well conditioned where the physical one (entries 1e-5 .. 5e9) is not.

    Parameters
    ----------
    A, B, C, D : arrays (n, n), (n, 1), (1, n), (1, 1)
        The state space; time unit and signal units are kept.

    Returns
    -------
    (Am, Bm, Cm, Dm)
        The same transfer function in real modal coordinates.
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


def plant_modal(omega_r: float = OMEGA_R_NOMINAL, ts: float = TS, plant: DriveMass = NOMINAL):
    """ZOH plant of resonance ``omega_r`` (rad/s), sampled every ``ts`` s, in real modal form.

    The ZOH is ``resotrack.verification.plant_zoh`` of ``plant`` (``resotrack.plant``,
    Rust core; default the paper's drive mass); the realisation that of
    ``real_modal_form`` (input u in V, output x in V).
    """
    return real_modal_form(*plant_zoh(omega_r, ts, plant))


# ---------------------------------------------------------------------------
# w-plane (bilinear) maps and reduction
# ---------------------------------------------------------------------------
def discrete_to_w(A, B, C, D, alpha: float):
    """Bilinear map z = (alpha + w)/(alpha - w) of a discrete state space to the w plane.

    Gramians and H-infinity norm are preserved.

    Parameters
    ----------
    A, B, C, D : arrays
        Discrete state space (one step per Ts s).
    alpha : float
        2/Ts (1/s) for the plain Tustin map, or 2/(Ts w0) (dimensionless) for a w
        plane whose frequencies are in units of w0 (rad/s).

    Returns
    -------
    (Aw, Bw, Cw, Dw)
        Continuous state space in the w plane.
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
    (their derivatives set to zero), which preserves the DC gain.

    Parameters
    ----------
    A, B, C, D : arrays
        Stable continuous state space (any time unit, kept).
    order : int
        Number of states kept.

    Returns
    -------
    (Ar, Br, Cr, Dr, hankel_singular_values)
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
    omega_r: float | None = None,
    order: int | None = None,
    w1_peak: float | None = None,
    w1_floor: float | None = None,
    w1_damping: float | None = None,
    w2_gain: float | None = None,
    w2_ratio: float | None = None,
    w2_damping: float | None = None,
    shift: float | None = None,
    gamma_factor: float | None = None,
    target: DesignTarget = PAPER_TARGET,
):
    """H-infinity S/KS mixed-sensitivity synthesis of the discrete controller K_x(z) at the target's Ts.

    The frequency-like parameters are in the scaled w plane, where 1 is the warped
    resonance (2/Ts) tan(omega_r Ts/2) rad/s and, for the paper's device, 1e-4 is
    about 8 rad/s. A weight left out is ``design_weights(target)``'s (the paper's
    for the paper's target). Needs python-control and slycot
    (``pip install resotrack[design]``), imported here.

    Parameters
    ----------
    omega_r : float, optional
        Nominal resonance of the design model (rad/s); default the target's.
    order : int
        Order of the shipped (reduced) controller.
    w1_peak, w1_floor : float
        |W1| at the resonance and far from it (dimensionless).
    w1_damping : float
        Damping d of W1's poles (dimensionless);
        W1 = floor (s^2 + 2 (peak/floor) d s + 1)/(s^2 + 2 d s + 1).
    w2_gain : float
        |W2| at low and high frequency (dimensionless).
    w2_ratio : float
        |W2| far from the resonance divided by |W2| at it (dimensionless).
    w2_damping : float
        Damping zb of W2's poles (dimensionless);
        W2 = gain (s^2 + 2 (zb/ratio) s + 1)/(s^2 + 2 zb s + 1).
    shift : float
        Pole-region shift eps (scaled w units: 1 is w0, about 8.23e4 rad/s): design
        for G_w(s - eps), so the nominal closed-loop w-plane poles satisfy Re < -eps.
    gamma_factor : float
        The shipped controller is the central suboptimal controller at
        gamma = gamma_factor * gamma_opt (gamma_opt from ``control.mixsyn``); near
        gamma_opt the central controller is ill-conditioned (DC gain at its bound,
        near pole/zero cancellations at wr). 1 gives mixsyn's own controller.
    target : DesignTarget
        Device (its drive mass), sampling time and window; default the paper's.

    Returns
    -------
    dict
        "A", "B", "C", "D" (discrete K of order ``order``, input e in V, output u in
        V, balanced realisation), "ts" (s), "target" (the ``DesignTarget``),
        "weights" (the weights used), "gamma" (H-infinity level of the
        shifted problem met by the full-order controller), "gamma_opt",
        "full_order", "hankel_singular_values" (w plane), "full" (the discrete
        full-order controller as (A, B, C, D)) and "design" (a JSON-ready
        description of the weights).

    Raises
    ------
    ImportError
        Without python-control or slycot.
    """
    ct = _import_control()
    given = dict(order=order, w1_peak=w1_peak, w1_floor=w1_floor, w1_damping=w1_damping, w2_gain=w2_gain,
                 w2_ratio=w2_ratio, w2_damping=w2_damping, shift=shift, gamma_factor=gamma_factor)
    weights = {k: (v if given[k] is None else given[k]) for k, v in design_weights(target).items()}
    order, shift = weights["order"], weights["shift"]
    ts = target.ts
    omega_r = target.resonance if omega_r is None else float(omega_r)
    w0 = float(prewarp(omega_r, ts))  # warped resonance (rad/s)
    alpha = (2.0 / ts) / w0  # bilinear constant of the scaled w plane
    Aw, Bw, Cw, Dw = discrete_to_w(*plant_modal(omega_r, ts, target.model()), alpha)
    G = ct.ss(Aw + shift * np.eye(3), Bw, Cw, Dw)
    W1, W2 = _weighting_filters(ct, weights)
    (Ak, Bk, Ck, Dk), gamma, gamma_opt = _central_controller(ct, G, W1, W2, weights["gamma_factor"])
    Ak = Ak - shift * np.eye(Ak.shape[0])
    if np.linalg.eigvals(Ak).real.max() >= 0:
        raise ValueError("synthesis: the full-order controller is not stable; balanced residualization "
                         "needs a stable K")
    Ar, Br, Cr, Dr, hsv = balanced_residualization(Ak, Bk, Ck, Dk, order)
    Ad, Bd, Cd, Dd = w_to_discrete(Ar, Br, Cr, Dr, alpha)
    full = w_to_discrete(Ak, Bk, Ck, Dk, alpha)
    design = _design_description(weights, omega_r, w0, gamma, gamma_opt, int(Ak.shape[0]), hsv)
    if target != PAPER_TARGET:
        design["weights"] = dict(weights)
        design["weights_in_device_units"] = relative_weights(weights, target)
    return {
        "A": Ad,
        "B": Bd,
        "C": Cd,
        "D": Dd,
        "ts": ts,
        "target": target,
        "weights": weights,
        "gamma": gamma,
        "gamma_opt": gamma_opt,
        "full_order": int(Ak.shape[0]),
        "hankel_singular_values": hsv,
        "full": full,
        "design": design,
    }


def _import_control():
    """python-control (and slycot, which its mixsyn needs), or an ImportError saying how to install them."""
    try:
        import control as ct
        import slycot  # noqa: F401  (control.mixsyn needs it)
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "resotrack.synthesis.synthesize_controller needs python-control and slycot: "
            "pip install resotrack[design]"
        ) from exc
    return ct


def _w1_zero_damping(w: dict) -> float:
    """The damping of W1's zeros, d * peak / floor (dimensionless)."""
    return w["w1_damping"] * w["w1_peak"] / w["w1_floor"]


def _w2_zero_damping(w: dict) -> float:
    """The damping of W2's zeros, zb / ratio (dimensionless)."""
    return w["w2_damping"] / w["w2_ratio"]


def _weighting_filters(ct, w: dict):
    """W1 (on S) and W2 (on KS) of the weights ``w``, as python-control state space in the scaled w plane."""
    s = ct.tf("s")
    W1 = ct.ss(w["w1_floor"] * (s**2 + 2 * _w1_zero_damping(w) * s + 1) / (s**2 + 2 * w["w1_damping"] * s + 1))
    W2 = ct.ss(w["w2_gain"] * (s**2 + 2 * _w2_zero_damping(w) * s + 1) / (s**2 + 2 * w["w2_damping"] * s + 1))
    return W1, W2


def _central_controller(ct, G, W1, W2, gamma_factor: float):
    """The full-order H-infinity S/KS controller of the shifted plant ``G``: mixsyn's own at
    ``gamma_factor`` 1, else the central suboptimal one at gamma_factor * gamma_opt (slycot sb10ad,
    job 4, on control.augw's generalised plant). Returns ((A, B, C, D), gamma, gamma_opt)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        K, _cl, info = ct.mixsyn(G, W1, W2, None)
    gamma_opt = float(info[0])
    if gamma_factor == 1.0:
        return tuple(np.asarray(M) for M in (K.A, K.B, K.C, K.D)), gamma_opt, gamma_opt
    from slycot import sb10ad

    gamma = gamma_factor * gamma_opt
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        P = ct.augw(G, W1, W2, None)  # the generalised plant mixsyn uses
    out = sb10ad(P.nstates, P.ninputs, P.noutputs, 1, 1, gamma, P.A, P.B, P.C, P.D, job=4)
    return tuple(out[1:5]), gamma, gamma_opt


def _design_description(w: dict, omega_r: float, w0: float, gamma: float, gamma_opt: float, full_order: int,
                        hsv) -> dict:
    """The JSON-ready description of a synthesis (method, weights as formulas, gamma, reduction)."""
    zn, za = _w1_zero_damping(w), _w2_zero_damping(w)
    return {
        "method": "H-infinity S/KS mixed sensitivity, control.mixsyn (slycot sb10ad), in the w plane",
        "w_plane": "bilinear map z = (1 + w Ts/2)/(1 - w Ts/2) of the exact ZOH plant, w scaled by "
        "w0 = (2/Ts) tan(omega_r Ts/2); controller mapped back by the inverse bilinear map",
        "omega_r_design_rad_s": float(omega_r),
        "w0_warped_rad_s": w0,
        "W1": f"{w['w1_floor']!r} (s^2 + 2*{zn!r} s + 1)/(s^2 + 2*{w['w1_damping']!r} s + 1), s = w/w0 "
        f"(peak {w['w1_peak']!r} at wr, floor {w['w1_floor']!r})",
        "W2": f"{w['w2_gain']!r} (s^2 + 2*{za!r} s + 1)/(s^2 + 2*{w['w2_damping']!r} s + 1), s = w/w0 "
        f"({w['w2_ratio']!r}x smaller at wr than at low and high frequency)",
        "shift": f"design on G_w(s - {w['shift']!r}) (s = w/w0), controller shifted back: nominal "
        f"closed-loop w-plane poles have Re(w) < -{w['shift'] * w0!r} rad/s",
        "gamma_opt": gamma_opt,
        "gamma": gamma,
        "controller": f"central suboptimal H-infinity controller at gamma = {w['gamma_factor']!r} * gamma_opt "
        "(slycot sb10ad, job 4, on control.augw's generalised plant)",
        "full_order": full_order,
        "reduction": f"balanced residualization (DC-preserving) in the w plane to order {w['order']}",
        "hankel_singular_values_full": [float(x) for x in hsv],
    }


def build_record(result, seed: int = 0, n_grid: int = 161, floors=(1e-4, 1e-3), duration: float = RUN_DURATION):
    """JSON-ready record (dict) of a ``synthesize_controller`` result with its verification report.

    Parameters
    ----------
    result : dict
        From ``synthesize_controller`` (needs "A", "B", "C", "D", "design"; its
        "target", default the paper's, is what the checks are run for).
    seed : int
        Noise seed of the nominal runs.
    n_grid : int
        Number of resonances over the target's window for the robustness report.
    floors : tuple of float
        White noise floors (V rms) of the nominal runs (``resotrack.noise.NoiseModel``
        otherwise at its defaults); the first is the one ``verification.verify`` checks.
    duration : float
        Length of the nominal runs, s (the paper's 70 s).

    Returns
    -------
    dict
        The layout of ``data/hinf_controller.json``: "ts" (s), "A", "B", "C", "D",
        "num", "den" (descending powers of z), "order", "realization", "design",
        "report" (``resotrack.verification.robustness_report`` and
        ``linear_nominal_run`` results, V and rad/s), "device"
        (``DesignTarget.asdict``: what the controller was designed and checked for),
        "checks" (``verify``'s named checks) and "verified" (all passed) and
        "failed" (``verify``'s one line on the first failed check, or None).
    """
    target = result.get("target", PAPER_TARGET)
    A, B, C, D = (np.asarray(x, float) for x in (result["A"], result["B"], result["C"], result["D"]))
    base = NoiseModel()
    noises = {fl: NoiseModel(base.sigma_lf, base.band, fl) for fl in floors}
    ver = verify((A, B, C, D), target, order=int(A.shape[0]), n_grid=n_grid, duration=duration,
                 noise=noises[floors[0]], seed=seed)
    rep = ver["report"]
    runs = {floors[0]: ver["nominal_run"]}
    runs.update({fl: linear_nominal_run(A, B, C, D, duration=duration, noise=noises[fl], seed=seed, target=target)
                 for fl in floors[1:]})
    num, den = transfer_function(A, B, C, D)
    lo, hi = target.window
    hf = rep["high_frequency_from_rad_s"]
    report = {
        "omega_r_grid": f"{n_grid} points over [{lo!r}, {hi!r}] rad/s",
        "worst_closed_loop_pole_radius": rep["worst_closed_loop_pole_radius"],
        "abs_K_min_over_interval": rep["abs_K_min"],
        "abs_K_max_over_interval": rep["abs_K_max"],
        "abs_S_at_wr_max_over_interval": rep["abs_S_max"],
        "abs_S_at_wr_nominal": rep["abs_S_nominal"],
        "abs_K_dc": rep["abs_K_dc"],
        f"abs_K_max_above_{hf:.0f}_rad_s": rep["abs_K_max_high_frequency"],
        "controller_stable": rep["controller_stable"],
        "controller_pole_radius_max": rep["controller_pole_radius_max"],
        "nominal_run": {
            "duration_s": duration,
            "noise": f"resotrack.noise.NoiseModel (Rust core): std {base.sigma_lf!r} V, 2nd-order Butterworth "
            f"0..{base.band!r} rad/s, plus white floor; seed {seed}",
            "peaks_for_t_ge_s": RAMP_DURATION,
            **{f"floor_{fl:.0e}".replace("e-0", "e-"): {"u_peak": r["u_peak"], "eps_peak": r["eps_peak"]}
               for fl, r in runs.items()},
        },
    }
    record = {
        "ts": target.ts,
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
    record["device"] = target.asdict()
    record["checks"] = ver["checks"]
    record["verified"] = ver["ok"]
    record["failed"] = ver["failed"]
    return record


def write_record(record: dict, path) -> Path:
    """Write a ``build_record`` record as JSON (indent 1, trailing newline) to ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1) + "\n")
    return path
