"""Power-on anywhere in the range (issue 15): the tracker started at a constant
-10, 0, 10, 50, 60 and 70 °C (its initial model is the 30 °C one, so the
resonance is up to 40 rad/s away), and during a 0.05 °C/s ramp from either end
of the range, at floors 0.1 and 0.3 mV and several seeds.

Prints per case the worst lock_s (the first time after which |omega_ref -
omega_r| <= 1 rad/s holds to the end; None if never) and saturated_s (time at
the actuator's limit) over seeds and floors, for each tracker; writes the raw
runs as JSON and, with --figure, the cold start at -10 °C (u, eps and omega_ref
against omega_r over the first 20 s).

    python benches/startup.py [--trackers pll,paper] [--seeds 5] [--duration 40]
                              [--json benches/results/startup.json] [--figure docs/cold-start.png]
"""

import argparse
import json
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from resotrack import scenarios, thermal
from resotrack.simulation import simulate

TEMPS = (-10.0, 0.0, 10.0, 50.0, 60.0, 70.0)
FLOORS = (1e-4, 3e-4)


def ramp_from(end: float, duration: float) -> thermal.Profile:
    """A 0.05 °C/s ramp from ``end`` (-10 or 70 °C) into the range, from t = 0."""
    to = end + (1 if end < 30 else -1) * thermal.MAX_RATE * duration
    return thermal.Profile((0.0, duration), (end, to), f"ramp from {end:g} °C")


def cases(duration):
    out = [(f"{t:g} °C", thermal.constant(t, duration)) for t in TEMPS]
    out += [(f"ramp from {e:g} °C", ramp_from(e, duration)) for e in (-10.0, 70.0)]
    return out


def run(tracker, profile, floor, seed, duration):
    cfg = scenarios.make_config(tracker=tracker, noise_floor=floor, seed=seed, duration_s=duration)
    return simulate(replace(cfg, profile=profile), progress=False)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trackers", default=f"{scenarios.DEFAULT_TRACKER},paper")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", default=None, metavar="FILE")
    ap.add_argument("--figure", default=None, metavar="PNG")
    args = ap.parse_args(argv)
    trackers = [t for t in args.trackers.split(",") if t]
    jobs = [(tr, name, prof, floor, seed) for tr in trackers for name, prof in cases(args.duration)
            for floor in FLOORS for seed in range(args.seeds)]

    def one(job):
        tr, name, prof, floor, seed = job
        m = run(tr, prof, floor, seed, args.duration).metrics
        return dict(tracker=tr, case=name, floor=floor, seed=seed, lock_s=m["lock_s"],
                    saturated_s=m["saturated_s"], u_peak=m["u_peak"])

    with ThreadPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, jobs))
    print(f"{args.seeds} seeds x floors {', '.join(f'{f * 1e3:g} mV' for f in FLOORS)}, {args.duration:g} s runs")
    print("| start | " + " | ".join(f"{t} lock_s (s) | {t} saturated_s (s)" for t in trackers) + " |")
    print("|---|" + "---|---|" * len(trackers))
    for name, _ in cases(args.duration):
        cells = []
        for t in trackers:
            rs = [r for r in rows if r["tracker"] == t and r["case"] == name]
            locks = [r["lock_s"] for r in rs]
            worst = "never" if any(v is None for v in locks) else f"{max(locks):.2f}"
            nev = sum(v is None for v in locks)
            cells += [worst + (f" ({nev}/{len(rs)} never)" if nev else ""), f"{max(r['saturated_s'] for r in rs):.2f}"]
        print(f"| {name} | " + " | ".join(cells) + " |")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    if args.figure:
        figure(trackers, args.figure)


def figure(trackers, path, seconds=20.0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prof = thermal.constant(-10.0, seconds)
    fig, ax = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for i, tr in enumerate(trackers):
        r = run(tr, prof, 3e-4, 0, seconds)
        c = f"C{i}"
        ax[0].semilogy(r.t, np.maximum(np.abs(r.u_min), np.abs(r.u_max)), color=c, lw=1.2, label=tr)
        ax[1].semilogy(r.t, np.maximum(np.abs(r.eps_min), np.abs(r.eps_max)), color=c, lw=1.2, label=tr)
        d = r.omega_ref - r.omega_r
        ax[2].plot(r.t, np.clip(d, -45, 10), color=c, lw=1.2, label=f"{tr}: omega_ref - omega_r")
        if np.any(d > 10):
            t_off = r.t[np.argmax(d > 10)]
            ax[2].annotate(f"{tr}: {d.max():+.0f} rad/s (off scale)", (t_off, 8), color=c, fontsize=8, ha="right")
        lock = r.metrics["lock_s"]
        if lock is not None:
            ax[2].axvline(lock, color=c, ls=":", lw=1)
            ax[2].annotate(f"{tr} locked at {lock:.1f} s", (lock, -30), color=c, fontsize=8, rotation=90, va="bottom")
    u_limit = scenarios.make_config().u_limit
    ax[0].axhline(u_limit, color="r", ls="--", lw=0.8, label=f"actuator limit {u_limit:g} V")
    ax[2].axhline(0.0, color="k", lw=0.8)
    ax[2].axhspan(-1, 1, color="k", alpha=0.08, label="±1 rad/s (locked)")
    ax[0].set_ylabel("max |u| per 10 ms (V)")
    ax[1].set_ylabel("max |x_ref - x|\nper 10 ms (V)")
    ax[2].set_ylabel("omega_ref - omega_r (rad/s)")
    ax[2].set_ylim(-45, 10)
    ax[2].set_xlabel("time since power-on (s)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="lower right", fontsize=8)
    fig.suptitle("Cold start at -10 °C (resonance 40 rad/s above the initial model), 0.3 mV floor, seed 0")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"figure: {path}")


if __name__ == "__main__":
    main()
