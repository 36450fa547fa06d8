"""Fault table: every fault kind at 30 °C and during a 0.05 °C/s ramp, several seeds.

Each run holds 30 °C (or ramps 30 -> 40 °C at 0.05 °C/s from t = 30 s), injects
one fault at t = 40 s and runs to t = 75 s (110 s for the 60 s no-excitation
window). Prints, per kind and condition, the worst recovered_s over the seeds
(None if any seed never recovers), the range omega_ref took after the fault and
the largest |omega_ref - omega_r| after it.

    python benches/faults.py [--seeds 5] [--tracker robust] [--figure faults.png]
    python benches/faults.py --long [--floor 3e-4]   # dead/frozen sensor for 60 s and 10 min

With --long: a dead (dropout) and a frozen sensor for 60 s and for 10 minutes at
30 °C and inside a 0.005 °C/s ramp; prints also how far omega_ref moved during
the fault and the time spent at the actuator's limit.
"""

import argparse
import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from resotrack import scenarios
from resotrack.simulation import SimConfig, simulate

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--tracker", default=scenarios.DEFAULT_TRACKER, choices=sorted(scenarios.TRACKERS))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--figure", default=None, metavar="PNG",
                    help="also plot omega_ref - omega_r through every fault in the ramp, seed 0, "
                         "for this tracker and robust-oe")
    ap.add_argument("--long", action="store_true", help="the long sensor faults instead")
    ap.add_argument("--floor", type=float, default=1e-4, help="noise floor, V rms (1e-4)")
    ap.add_argument("--set", default="", help="tracker overrides, e.g. 'equation_error=True,outlier_gate=None'")
    args = ap.parse_args(argv)
    tr = scenarios.TRACKERS[args.tracker]
    if args.set:
        # Literals only: numbers, strings, True/False/None and inf.
        tr = dataclasses.replace(tr, **eval(f"dict({args.set})", {"__builtins__": {}}, {"dict": dict, "inf": math.inf}))
    if args.long:
        return long_faults(tr, args)
    jobs = []
    for cname, prof in scenarios.fault_conditions().items():
        for f, dur in scenarios.FAULT_CASES:
            for seed in range(args.seeds):
                jobs.append(((cname, f.kind, seed), SimConfig(profile=prof, tracker=tr, faults=(f,), duration_s=dur,
                                                              seed=seed, noise=scenarios.NoiseModel(floor=args.floor))))
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(lambda j: (j[0], simulate(j[1], progress=False)), jobs))
    rows = {}
    for (cname, kind, _), r in results:
        m = r.metrics
        after = r.t >= 40
        rows.setdefault((cname, kind), []).append((m["faults"][0]["recovered_s"], m["omega_ref_range_after_faults"],
                                         float(np.abs(r.omega_ref - r.omega_r)[after].max())))
    print(f"tracker {args.tracker}, {args.seeds} seeds")
    print("| condition | fault | worst recovered_s | omega_ref after (rad/s) | max abs(omega_ref - omega_r) after |")
    print("|---|---|---|---|---|")
    for (cname, kind), items in rows.items():
        recs = [i[0] for i in items]
        worst = "never (" + str(sum(x is None for x in recs)) + " seeds)" if None in recs else f"{max(recs):.2f}"
        lo = min(i[1][0] for i in items)
        hi = max(i[1][1] for i in items)
        print(f"| {cname} | {kind} | {worst} | {lo:.1f} .. {hi:.1f} | {max(i[2] for i in items):.2f} |")

    if args.figure:
        from resotrack.figures import plot_faults

        ramp = "ramp 0.05 °C/s"
        prof = scenarios.fault_conditions()[ramp]
        done = dict(results)  # seed 0 of this tracker is already run; only robust-oe is added
        runs = {f.kind: {args.tracker: done[(ramp, f.kind, 0)]} for f, _ in scenarios.FAULT_CASES}
        if args.tracker != "robust-oe":
            for f, dur in scenarios.FAULT_CASES:
                runs[f.kind]["robust-oe"] = simulate(SimConfig(profile=prof, tracker=scenarios.TRACKERS["robust-oe"],
                                                               faults=(f,), duration_s=dur), progress=False)
        print(plot_faults(runs, args.figure, title="faults inside a 0.05 °C/s ramp (seed 0)"))


def long_faults(tr, args):
    jobs = []
    for cname, prof in scenarios.long_fault_conditions().items():
        for f, dur in scenarios.LONG_FAULT_CASES:
            for seed in range(args.seeds):
                jobs.append(((cname, f, seed), SimConfig(profile=prof, tracker=tr, faults=(f,), duration_s=dur, seed=seed,
                                                         noise=scenarios.NoiseModel(floor=args.floor))))
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(lambda j: (j[0], simulate(j[1], progress=False)), jobs))
    rows = {}
    for (cname, f, _), r in results:
        m = r.metrics
        during = (r.t >= f.start_s) & (r.t < f.end_s)
        rec = m["faults"][0]["recovered_s"]
        after = r.t >= f.end_s + (rec if rec is not None else 0.0)
        rows.setdefault((cname, f.kind, f.duration_s), []).append(
            (rec, float(np.ptp(r.omega_ref[during])), float(np.abs(r.omega_ref - r.omega_r)[during].max()),
             float(np.abs(r.omega_ref - r.omega_r)[after].max()), m["saturated_s"]))
    print(f"tracker {args.tracker}, {args.seeds} seeds, floor {args.floor:g} V")
    print("| condition | fault | duration (s) | worst recovered_s | omega_ref moved during (rad/s) | "
          "max abs(omega_ref - omega_r) during | after recovery | saturated_s |")
    print("|---|---|---|---|---|---|---|---|")
    for (cname, kind, d), items in rows.items():
        recs = [i[0] for i in items]
        worst = "never (" + str(sum(x is None for x in recs)) + " seeds)" if None in recs else f"{max(recs):.2f}"
        print(f"| {cname} | {kind} | {d:g} | {worst} | {max(i[1] for i in items):.3f} | {max(i[2] for i in items):.2f} | "
              f"{max(i[3] for i in items):.3f} | {max(i[4] for i in items):.2f} |")


if __name__ == "__main__":
    main()
