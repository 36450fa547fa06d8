"""Power-on anywhere in the range (issue 15): the tracker started at a constant
-10, 0, 10, 50, 60 and 70 °C (its initial model is the 30 °C one, so the
resonance is up to 40 rad/s away), and during a 0.05 °C/s ramp from either end
of the range, at floors 0.1 and 0.3 mV and several seeds. With --device (and its
--controller) the same from its own range and rate (both ends and 10, 20 °C inside).

Prints per case the worst lock_s (the first time after which |omega_ref -
omega_r| <= 1 rad/s, 2.33 half-widths, holds to the end; None if never) and saturated_s (time at
the actuator's limit) over seeds and floors, for each tracker; writes the raw
runs as JSON and, with --figure, the cold start at -10 °C (u, eps and omega_ref
against omega_r over the first 20 s).

    python benches/startup.py [--trackers pll,paper] [--seeds 5] [--duration 40]
                              [--json benches/results/startup.json] [--figure docs/cold-start.png]
                              [--device FILE.toml --controller FILE.json]
"""

import argparse
import json
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from resotrack import scenarios, thermal
from resotrack.controller import load
from resotrack.device import NOMINAL_DEVICE, Device
from resotrack.simulation import simulate

FLOORS = (1e-4, 3e-4)


def temps(dev: Device) -> tuple:
    """Where the tracker is powered on: both ends of the device's range and 10 and 20 °C
    inside each (the paper's: -10, 0, 10, 50, 60, 70 °C)."""
    lo, hi = dev.temperature_range
    return (lo, lo + 10.0, lo + 20.0, hi - 20.0, hi - 10.0, hi)


def ramp_from(end: float, duration: float, dev: Device) -> thermal.Profile:
    """A ramp at the device's max_temp_rate from ``end`` (an end of its range) into the range, from t = 0."""
    to = end + (1 if end < dev.reference_temperature else -1) * dev.max_temp_rate * duration
    return thermal.Profile((0.0, duration), (end, to), f"ramp from {end:g} °C")


def cases(duration, dev: Device):
    out = [(f"{t:g} °C", thermal.constant(t, duration)) for t in temps(dev)]
    out += [(f"ramp from {e:g} °C", ramp_from(e, duration, dev)) for e in dev.temperature_range]
    return out


def run(tracker, profile, floor, seed, duration, dev: Device = NOMINAL_DEVICE, controller=None):
    cfg = scenarios.make_config(tracker=tracker, noise_floor=floor, seed=seed, duration_s=duration, device=dev,
                                controller=controller)
    return simulate(replace(cfg, profile=profile), progress=False)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trackers", default=f"{scenarios.DEFAULT_TRACKER},paper")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", default=None, metavar="FILE")
    ap.add_argument("--figure", default=None, metavar="PNG")
    ap.add_argument("--device", default=None, metavar="FILE.toml", help="the device (default the paper's)")
    ap.add_argument("--controller", default=None, metavar="FILE.json", help="its controller (resotrack design)")
    args = ap.parse_args(argv)
    dev = NOMINAL_DEVICE if args.device is None else Device.load(args.device)
    k = None if args.controller is None else load(args.controller)
    trackers = [t for t in args.trackers.split(",") if t]
    jobs = [(tr, name, prof, floor, seed) for tr in trackers for name, prof in cases(args.duration, dev)
            for floor in FLOORS for seed in range(args.seeds)]

    def one(job):
        tr, name, prof, floor, seed = job
        m = run(tr, prof, floor, seed, args.duration, dev, k).metrics
        return dict(tracker=tr, case=name, floor=floor, seed=seed, lock_s=m["lock_s"],
                    saturated_s=m["saturated_s"], u_peak=m["u_peak"])

    with ThreadPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, jobs))
    print(f"{args.seeds} seeds x floors {', '.join(f'{f * 1e3:g} mV' for f in FLOORS)}, {args.duration:g} s runs")
    print("| start | " + " | ".join(f"{t} lock_s (s) | {t} saturated_s (s)" for t in trackers) + " |")
    print("|---|" + "---|---|" * len(trackers))
    for name, _ in cases(args.duration, dev):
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
        figure(trackers, args.figure, dev, k)


def figure(trackers, path, dev: Device = NOMINAL_DEVICE, controller=None, seconds=20.0):
    """The cold start at the bottom of the device's range (resotrack.figures.plot_cold_start)."""
    from resotrack.figures import plot_cold_start

    cold = dev.temperature_range[0]
    prof = thermal.constant(cold, seconds)
    runs = {tr: run(tr, prof, 3e-4, 0, seconds, dev, controller) for tr in trackers}
    off = float(dev.omega_r_at(cold) - dev.resonance)
    label = "the paper's device" if dev == NOMINAL_DEVICE else f"device {dev.name}"
    plot_cold_start(runs, path, title=f"Cold start at {cold:g} °C, {label}, 0.3 mV floor, seed 0\n(resonance "
                                      f"{off:+.1f} rad/s, {off / dev.half_width:+.1f} half-widths, from the "
                                      f"initial model)")
    print(f"figure: {path}")


if __name__ == "__main__":
    main()
