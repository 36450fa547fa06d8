"""Start-up away from the nominal model: the default tracker started at a constant
-10, 10, 50 and 70 °C (the estimator's initial model is the 30 °C one), 90 s each.

Prints the largest |omega_ref - omega_r| after 60 s, the last time it exceeded
0.2 rad/s and u_peak.

    python benches/startup.py [--tracker robust] [--seed 0]
"""

import argparse
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from resotrack import scenarios, thermal
from resotrack.simulation import SimConfig, simulate


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tracker", default="robust", choices=sorted(scenarios.TRACKERS))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    tr = scenarios.TRACKERS[args.tracker]

    def run(temp):
        r = simulate(SimConfig(profile=thermal.constant(temp, 90.0), tracker=tr, seed=args.seed), progress=False)
        err = np.abs(r.omega_ref - r.omega_r)
        above = np.flatnonzero(err > 0.2)
        return temp, float(err[r.t > 60].max()), float(r.t[above[-1]]) if len(above) else 0.0, r.metrics["u_peak"]

    print(f"tracker {args.tracker}, seed {args.seed}")
    print("| start (°C) | max abs(omega_ref - omega_r) after 60 s (rad/s) | last time above 0.2 rad/s (s) | u_peak (V) |")
    print("|---|---|---|---|")
    with ThreadPoolExecutor(2) as pool:
        for temp, emax, last, up in pool.map(run, [-10.0, 10.0, 50.0, 70.0]):
            print(f"| {temp:g} | {emax:.3f} | {last:.1f} | {up:.3f} |")


if __name__ == "__main__":
    main()
