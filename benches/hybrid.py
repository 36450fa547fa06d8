"""What the hybrid buys (issue 12): the phase-locked loop with a fixed target
phase against the hybrid (target from the running RPE model) and the pole-locked
robust tracker, on a bench where the instrumentation pole k_f drifts with
temperature, so the phase at resonance moves (by about 0.075 rad over the 30 °C
of the ramp at 0.5 %/°C, which biases a fixed-target loop by
xi omega_r tan(0.075) = 0.03 rad/s).

The profile is the issue's 600 s ramp 30 -> 0 °C after 30 s at 30 °C, 0.3 mV.

    python benches/hybrid.py [--seeds 21] [--json benches/results/hybrid.json]
"""

import argparse
import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

from resotrack import oracle, scenarios, thermal
from resotrack.plant import NOMINAL, OMEGA_R_NOMINAL, TS
from resotrack.simulation import simulate

PROFILE = thermal.through([30.0, 0.0], start_hold_s=30.0, name="30 -> 0 °C at 0.05 °C/s")
DRIFTS = (0.0, 0.005, -0.005)
TRACKERS = ("pll", "hybrid", "robust")


def run(tracker, drift, seed, mode="adaptive"):
    cfg = scenarios.make_config(tracker=tracker, mode=mode, noise_floor=3e-4, seed=seed)
    return simulate(replace(cfg, profile=PROFILE, extra_pole_drift=drift), progress=False).metrics


def phase_at_resonance(drift, temp):
    """The true phase of G at its resonance (rad) at ``temp`` °C with k_f drifting by ``drift`` per °C."""
    p = replace(NOMINAL, kf=NOMINAL.kf * (1 + drift * (temp - 30.0))).with_omega_r(OMEGA_R_NOMINAL + (30.0 - temp))
    return oracle.model_resonance(p.theta(TS), TS)[2]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="21")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    jobs = [(t, d, s) for d in DRIFTS for s in seeds for t in ("oracle",) + TRACKERS]
    with ThreadPoolExecutor(2) as pool:
        res = dict(zip(jobs, pool.map(
            lambda j: run("paper" if j[0] == "oracle" else j[0], j[1], j[2], "oracle" if j[0] == "oracle" else "adaptive"),
            jobs)))
    rows = []
    print(f"{PROFILE.name}, 0.3 mV, seeds {args.seeds} (worst over seeds)")
    print("| k_f drift (1/°C) | phase at resonance 30 -> 0 °C (rad) | tracker | omega_err_peak (rad/s) | omega_err_rms (rad/s) | u_peak / oracle |")
    print("|---|---|---|---|---|---|")
    for d in DRIFTS:
        dphi = phase_at_resonance(d, 0.0) - phase_at_resonance(d, 30.0)
        for t in TRACKERS:
            ms = [(res[(t, d, s)], res[("oracle", d, s)]) for s in seeds]
            row = dict(drift=d, dphase=dphi, tracker=t, omega_err_peak=max(m["omega_err_peak"] for m, _ in ms),
                       omega_err_rms=max(m["omega_err_rms"] for m, _ in ms),
                       u_ratio=max(m["u_peak"] / o["u_peak"] for m, o in ms))
            rows.append(row)
            print(f"| {d:+g} | {dphi:+.3f} | {t} | {row['omega_err_peak']:.4f} | {row['omega_err_rms']:.4f} | "
                  f"{row['u_ratio']:.3f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
