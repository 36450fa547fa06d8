"""Commands that synthesise the drive loop's H-infinity controller K_x(z) and verify it.

Owns ``python -m resotrack.design [--out FILE] [--fig FILE] [--seed N]`` (the
paper's device: regenerates the shipped coefficients) and ``design_for``, the work
of ``resotrack design`` (any device, rate and window: synthesis, the named checks,
the record, refused with the failed check named). Synthesis and the JSON record
live in ``resotrack.synthesis`` (needs the ``design`` extra: python-control and
slycot), the checks and Fig. 2 in ``resotrack.verification`` (numpy/scipy).
Regenerate the shipped coefficients with

    python -m resotrack.design --out python/resotrack/data/hinf_controller.json

The names below are re-exported so that ``resotrack.design.<name>`` keeps
working. Units are SI throughout: s, rad/s, V.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .synthesis import (  # noqa: F401  (re-exported)
    DEFAULT_DESIGN,
    balanced_residualization,
    build_record,
    discrete_to_w,
    plant_modal,
    prewarp,
    real_modal_form,
    synthesize_controller,
    w_to_discrete,
    write_record,
)
from .verification import (  # noqa: F401  (re-exported)
    OMEGA_R_INTERVAL,
    PAPER_TARGET,
    DesignTarget,
    RAMP_DURATION,
    RUN_DURATION,
    X_REF_AMPLITUDE,
    check_nominal_performance,
    check_robust_stability,
    check_structure,
    closed_loop,
    linear_nominal_run,
    modal_filter,
    plot_fig2,
    robustness_report,
    transfer_function,
)


class DesignError(ValueError):
    """A synthesis that failed, or whose result failed a check: one line naming it."""


def design_for(target: DesignTarget, seed: int = 0, duration: float = RUN_DURATION, n_grid: int = 161) -> dict:
    """Synthesise and verify the controller of ``target``; the record if every check passes.

    Parameters
    ----------
    target : DesignTarget
        Device, sampling time (s) and window (rad/s).
    seed : int
        Noise seed of the nominal runs.
    duration : float
        Length of the nominal runs, s (the paper's 70 s).
    n_grid : int
        Resonances over the window for the stability checks.

    Returns
    -------
    dict
        ``resotrack.synthesis.build_record``'s record ("verified" is True).

    Raises
    ------
    ImportError
        Without python-control or slycot.
    DesignError
        The synthesis failed ("synthesis: ...") or a check failed ("check '...'
        failed: ..."), in one line.
    """
    try:
        res = synthesize_controller(target=target)
    except ImportError:
        raise
    except (ArithmeticError, ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DesignError(text if text.startswith("synthesis:") else f"synthesis: {text}") from None
    rec = build_record(res, seed=seed, n_grid=n_grid, duration=duration)
    if not rec["verified"]:
        raise DesignError(rec["failed"])
    return rec


def main(argv=None):
    """Synthesise K_x, verify it, optionally write the JSON record (``--out``) and Fig. 2 (``--fig``).

    Returns the record (dict, see ``resotrack.synthesis.build_record``).
    """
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
    hf = next(k for k in rep if k.startswith("abs_K_max_above_"))
    print(f"|K| over the interval: {rep['abs_K_min_over_interval']:.3f} .. {rep['abs_K_max_over_interval']:.3f}; "
          f"|K(1)| = {rep['abs_K_dc']:.4f}; max |K| {hf[len('abs_K_max_'):].replace('_', ' ')} = {rep[hf]:.3f}")
    print(f"|S(wr)|: nominal {rep['abs_S_at_wr_nominal']:.5f}, max over interval {rep['abs_S_at_wr_max_over_interval']:.5f}")
    print(f"controller stable: {rep['controller_stable']} (max pole radius {rep['controller_pole_radius_max']!r})")
    for key in ("floor_1e-4", "floor_1e-3"):
        r = rep["nominal_run"][key]
        print(f"nominal run, {key}: u_peak = {r['u_peak']:.5f} V, eps_peak = {r['eps_peak']:.5f} V")
    if args.out:
        print("wrote", write_record(rec, args.out))
    if args.fig:
        plot_fig2(args.fig, (np.array(rec["A"]), np.array(rec["B"]), np.array(rec["C"]), rec["D"]))
        print("wrote", args.fig)
    return rec


if __name__ == "__main__":
    main()
