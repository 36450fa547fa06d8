"""Fault table: every fault kind at 30 °C and during a 0.05 °C/s ramp, several seeds.

Each run holds 30 °C (or ramps 30 -> 40 °C at 0.05 °C/s from t = 30 s), injects
one fault at t = 40 s and runs to t = 75 s (110 s for the 60 s no-excitation
window). Prints, per kind and condition, the worst recovered_s over the seeds
(None if any seed never recovers), the range omega_ref took after the fault and
the largest |omega_ref - omega_r| after it.

    python benches/faults.py [--seeds 5] [--tracker robust] [--figure faults.png]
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
    ap.add_argument("--tracker", default="robust", choices=sorted(scenarios.TRACKERS))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--figure", default=None, metavar="PNG",
                    help="also plot omega_ref - omega_r through every fault in the ramp, seed 0, "
                         "for this tracker and robust-oe")
    ap.add_argument("--set", default="", help="tracker overrides, e.g. 'equation_error=True,outlier_gate=None'")
    args = ap.parse_args(argv)
    tr = scenarios.TRACKERS[args.tracker]
    if args.set:
        # Literals only: numbers, strings, True/False/None and inf.
        tr = dataclasses.replace(tr, **eval(f"dict({args.set})", {"__builtins__": {}}, {"dict": dict, "inf": math.inf}))
    jobs = []
    for cname, prof in scenarios.fault_conditions().items():
        for f, dur in scenarios.FAULT_CASES:
            for seed in range(args.seeds):
                jobs.append(((cname, f.kind, seed), SimConfig(profile=prof, tracker=tr, faults=(f,), duration_s=dur, seed=seed)))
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


if __name__ == "__main__":
    main()
