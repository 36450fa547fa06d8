"""float32 against float64 (issue 14): the loop's tracker in float32
(``SimConfig(precision='f32')``, the drive card's ``Tracker32``) beside the same
tracker in float64, on the same runs (the same seeds, so the same noise): the full
thermal cycle 30 -> 70 -> -10 -> 30 °C at 0.05 °C/s (the evaluation's
``full-cycle``) and the faults matrix (every case of ``scenarios.FAULT_CASES`` in
both ``scenarios.fault_conditions``, as benches/faults.py), at floors 0.1 and 0.3
mV, seeds 0..N-1. The plant, the noise, the controller and the metrics are
float64 in both.

Per case and floor: omega_err_peak (rad/s, from 30 s) of float64 and float32 (worst
over seeds), the largest |difference| over seeds, the range of u_peak(f32) /
u_peak(f64), saturated samples, and divergences of each. A run *diverges* if a
figure is not finite, or the reference ends more than 1 rad/s off the resonance,
or (the full cycle, as ``resotrack.evaluation``) the actuator saturates or
omega_err_peak exceeds 1 rad/s, or (a fault) the loop never recovers
(``recovered_s`` None). The issue's aim: |difference| < 0.01 rad/s, u_peak within
2 %, no divergence.

    python benches/precision.py [--tracker pll] [--seeds 5] [--floors 1e-4,3e-4]
                                [--jobs 2] [--only cycle|faults] [--cycle-duration S]
                                [--json benches/results/precision.json]

Deterministic: the same arguments give the same rows (except wall_s).
"""

import argparse
import json
import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

from resotrack import evaluation, scenarios
from resotrack.jsonout import dumps
from resotrack.noise import NoiseModel
from resotrack.simulation import Progress, SimConfig, float32_trackers, simulate

OMEGA_AIM = 0.01
"""rad/s: |omega_err_peak f32 - f64| (the issue's aim)."""
U_AIM = 0.02
"""relative: |u_peak f32 / f64 - 1| (the issue's aim)."""
DEFAULT_JSON = Path(__file__).parent / "results" / "precision.json"


def cases(only, cycle_duration):
    """(case, condition, SimConfig without seed/floor/precision) of the full cycle and the faults matrix."""
    out = []
    if only in (None, "cycle"):
        prof = evaluation.standard_profiles()["full-cycle"]
        out.append(("full cycle", prof.name, dict(profile=prof, duration_s=cycle_duration)))
    if only in (None, "faults"):
        for cname, prof in scenarios.fault_conditions().items():
            for f, dur in scenarios.FAULT_CASES:
                out.append((f.kind, cname, dict(profile=prof, faults=(f,), duration_s=dur)))
    return out


def diverged(cfg, m):
    """Whether a run diverged (see the module)."""
    figures = (m["omega_err_peak"], m["u_peak"], m["omega_ref_final"])
    if not all(isinstance(v, float) and math.isfinite(v) for v in figures):
        return True
    if m["final_error"] > evaluation.DIVERGENCE_RAD_S:
        return True
    if not cfg.faults:
        return m["saturated_samples"] > 0 or m["omega_err_peak"] > evaluation.DIVERGENCE_RAD_S
    return any(f["recovered_s"] is None for f in m["faults"])


def run(tracker, kw, floor, seed, precision):
    cfg = SimConfig(tracker=tracker, noise=NoiseModel(floor=floor), seed=seed, precision=precision, **kw)
    res = simulate(cfg, progress=False)
    m = dict(res.metrics)
    m["final_error"] = abs(float(res.omega_ref[-1] - res.omega_r[-1]))
    m["diverged"] = diverged(cfg, m)
    keep = ("omega_err_peak", "omega_err_rms", "u_peak", "eps_peak", "saturated_samples", "omega_ref_final",
            "final_error", "readouts_used", "readouts_refused", "readouts_held", "diverged", "wall_s")
    out = {k: m[k] for k in keep}
    if cfg.faults:
        out["recovered_s"] = m["faults"][0]["recovered_s"]
    return out


def summarise(rows):
    """One row per (case, condition, floor): worst case over seeds."""
    groups = {}
    for r in rows:
        groups.setdefault((r["case"], r["condition"], r["floor_V"]), []).append(r)
    out = []
    for (case, cond, floor), rs in groups.items():
        ratios = [r["f32"]["u_peak"] / r["f64"]["u_peak"] for r in rs]
        out.append({
            "case": case, "condition": cond, "floor_V": floor, "seeds": len(rs),
            "omega_err_peak_f64": max(r["f64"]["omega_err_peak"] for r in rs),
            "omega_err_peak_f32": max(r["f32"]["omega_err_peak"] for r in rs),
            "d_omega_err_peak": max(abs(r["f32"]["omega_err_peak"] - r["f64"]["omega_err_peak"]) for r in rs),
            "u_peak_ratio_min": min(ratios), "u_peak_ratio_max": max(ratios),
            "saturated_f64": max(r["f64"]["saturated_samples"] for r in rs),
            "saturated_f32": max(r["f32"]["saturated_samples"] for r in rs),
            "divergences_f64": sum(r["f64"]["diverged"] for r in rs),
            "divergences_f32": sum(r["f32"]["diverged"] for r in rs),
        })
    return out


def print_table(summary, file=sys.stdout):
    print("| case | condition | floor (mV) | omega_err_peak f64 / f32 (rad/s) | largest abs diff (rad/s) | "
          "u_peak f32/f64 | saturated f64 / f32 | divergences f64 / f32 |", file=file)
    print("|---|---|---|---|---|---|---|---|", file=file)
    for s in summary:
        print(f"| {s['case']} | {s['condition']} | {s['floor_V'] * 1e3:g} | {s['omega_err_peak_f64']:.4g} / "
              f"{s['omega_err_peak_f32']:.4g} | {s['d_omega_err_peak']:.2g} | {s['u_peak_ratio_min']:.6f}-"
              f"{s['u_peak_ratio_max']:.6f} | {s['saturated_f64']} / {s['saturated_f32']} | "
              f"{s['divergences_f64']} / {s['divergences_f32']} |", file=file)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tracker", default=scenarios.DEFAULT_TRACKER, choices=sorted(scenarios.TRACKERS),
                    help=f"the tracker (default {scenarios.DEFAULT_TRACKER}); it must run in float32 "
                         f"(now: {', '.join(float32_trackers())})")
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 (5)")
    ap.add_argument("--floors", default="1e-4,3e-4", help="noise floors, V rms (1e-4,3e-4)")
    ap.add_argument("--jobs", type=int, default=2, help="runs in parallel (2)")
    ap.add_argument("--only", choices=("cycle", "faults"), default=None, help="only the full cycle or the faults")
    ap.add_argument("--cycle-duration", type=float, default=None, metavar="S",
                    help="cut the full cycle to S seconds (default: all 3230 s)")
    ap.add_argument("--json", default=str(DEFAULT_JSON), metavar="FILE", help="(benches/results/precision.json)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.tracker not in float32_trackers():
        ap.error(f"--tracker {args.tracker}: cannot run in float32 yet; the trackers that can: "
                 f"{', '.join(float32_trackers())}")
    floors = [float(f) for f in args.floors.split(",") if f]
    tracker = scenarios.TRACKERS[args.tracker]
    jobs = [(case, cond, kw, floor, seed) for case, cond, kw in cases(args.only, args.cycle_duration)
            for floor in floors for seed in range(args.seeds)]
    # Progress in simulated seconds (both precisions of a job).
    weight = [2.0 * (kw["duration_s"] or kw["profile"].duration_s) for _, _, kw, _, _ in jobs]
    bar = Progress(sum(weight), f"precision {args.tracker}", enabled=not args.quiet)
    done = [0.0]

    def one(i):
        case, cond, kw, floor, seed = jobs[i]
        r = {"case": case, "condition": cond, "floor_V": floor, "seed": seed,
             "duration_s": kw["duration_s"] or kw["profile"].duration_s,
             "f64": run(tracker, kw, floor, seed, "f64"), "f32": run(tracker, kw, floor, seed, "f32")}
        done[0] += weight[i]
        bar.update(done[0])
        return r

    t0 = time.perf_counter()
    # Longest first, so the two workers finish together; rows come back in job order.
    order = sorted(range(len(jobs)), key=lambda i: -weight[i])
    with ThreadPoolExecutor(args.jobs) as pool:
        by_index = dict(zip(order, pool.map(one, order)))
    bar.close()
    rows = [by_index[i] for i in range(len(jobs))]
    wall = time.perf_counter() - t0
    summary = summarise(rows)
    print(f"tracker {args.tracker}, float32 against float64, {args.seeds} seeds, floors "
          f"{', '.join(f'{f * 1e3:g} mV' for f in floors)}, {len(rows)} pairs of runs, {wall:.0f} s")
    print_table(summary)
    worst = {
        "d_omega_err_peak": max(s["d_omega_err_peak"] for s in summary),
        "u_peak_ratio_deviation": max(max(abs(s["u_peak_ratio_min"] - 1), abs(s["u_peak_ratio_max"] - 1))
                                      for s in summary),
        "divergences_f64": sum(s["divergences_f64"] for s in summary),
        "divergences_f32": sum(s["divergences_f32"] for s in summary),
    }
    worst["aim_met"] = bool(worst["d_omega_err_peak"] < OMEGA_AIM and worst["u_peak_ratio_deviation"] < U_AIM
                            and worst["divergences_f32"] == 0)
    print(f"worst |d omega_err_peak| {worst['d_omega_err_peak']:.3g} rad/s (aim < {OMEGA_AIM:g}), worst "
          f"|u_peak ratio - 1| {worst['u_peak_ratio_deviation']:.3g} (aim < {U_AIM:g}), divergences "
          f"f64 {worst['divergences_f64']}, f32 {worst['divergences_f32']} (aim 0): "
          f"{'aim met' if worst['aim_met'] else 'aim NOT met'}")
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        meta = {"tracker": args.tracker, "seeds": list(range(args.seeds)), "floors_V": floors,
                "cycle_duration_s": args.cycle_duration, "only": args.only, "wall_s": wall,
                "aim": {"d_omega_err_peak_rad_s": OMEGA_AIM, "u_peak_rel": U_AIM}}
        out.write_text(dumps({"meta": meta, "worst": worst, "summary": summary, "runs": rows}, indent=1) + "\n")
        print(f"wrote {out}")
    return 0 if worst["aim_met"] else 1


if __name__ == "__main__":
    sys.exit(main())
