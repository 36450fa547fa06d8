"""What the excitation buys (issue 12, section 2): the RPE trackers' accuracy
against the excitation's amplitude and kind, and its cost in u_peak and eps_peak
against the oracle loop of the same seed; then what closes the gap without
excitation (the band, q/r) and the phase-locked tracker beside them.

The profile is the issue's: a 600 s ramp 30 -> 0 °C (0.05 °C/s) after 30 s at
30 °C, at a 0.3 mV floor.

    python benches/excitation.py [--seeds 21,22,23] [--json benches/results/excitation.json]
"""

import argparse
import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

from resotrack import scenarios, thermal
from resotrack.simulation import TrackerSettings, simulate

PROFILE = thermal.through([30.0, 0.0], start_hold_s=30.0, name="30 -> 0 °C at 0.05 °C/s")


def variants():
    """(label, tracker settings): excitation kinds and amplitudes, then tunings without it."""
    out = []
    for name in ("robust", "robust-oe"):
        base = TrackerSettings.preset(name)
        for a in (0.02, 0.005, 0.001, 0.0):
            out.append((f"{name}, RBS {a:g} V", replace(base, excitation="rbs" if a else None, excitation_amplitude=a)))
        for a in (0.02, 0.005):
            out.append((f"{name}, narrow band {a:g} V", replace(base, excitation="narrowband", excitation_amplitude=a)))
    quiet = replace(TrackerSettings.preset("robust"), excitation=None, excitation_amplitude=0.0)
    for q in (1e-7, 1e-5):
        out.append((f"robust, none, q_f/r {q:g}", replace(quiet, drift_f=q)))
    out.append(("robust, none, band 72400-73200", replace(quiet, prefilter_band=(72400.0, 73200.0))))
    out.append(("robust, none, no band-pass", replace(quiet, prefilter_band=None)))
    out.append(("pll (no excitation)", TrackerSettings.preset("pll")))
    return out


def run(tracker, seed, mode="adaptive"):
    cfg = scenarios.make_config(tracker=tracker, mode=mode, noise_floor=3e-4, seed=seed)
    return simulate(replace(cfg, profile=PROFILE), progress=False).metrics


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="21,22,23")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    vs = variants()
    jobs = [(None, "oracle", s) for s in seeds] + [(tr, label, s) for label, tr in vs for s in seeds]
    with ThreadPoolExecutor(args.jobs) as pool:
        res = list(pool.map(lambda j: (j[1], j[2], run(j[0] or "paper", j[2], "oracle" if j[0] is None else "adaptive")),
                            jobs))
    oracle = {s: m for label, s, m in res if label == "oracle"}
    rows = []
    for label, _ in vs:
        ms = [(s, m) for lab, s, m in res if lab == label]
        rows.append(dict(
            tracker=label,
            omega_err_peak=max(m["omega_err_peak"] for _, m in ms),
            omega_err_rms=max(m["omega_err_rms"] for _, m in ms),
            u_ratio=max(m["u_peak"] / oracle[s]["u_peak"] for s, m in ms),
            eps_ratio=max(m["eps_peak"] / oracle[s]["eps_peak"] for s, m in ms),
        ))
    print(f"{PROFILE.name}, 0.3 mV, seeds {args.seeds} (worst over seeds); oracle u_peak "
          f"{max(m['u_peak'] for m in oracle.values()):.4f} V")
    print("| tracker, excitation | omega_err_peak (rad/s) | omega_err_rms (rad/s) | u_peak / oracle | eps_peak / oracle |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['tracker']} | {r['omega_err_peak']:.4f} | {r['omega_err_rms']:.4f} | {r['u_ratio']:.3f} | "
              f"{r['eps_ratio']:.3f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(seeds=seeds, rows=rows), indent=1) + "\n")


if __name__ == "__main__":
    main()
