"""Bit-for-bit snapshot of the bench, for refactors that must change no result.

    python benches/snapshot.py before.npz            # on the old commit
    python benches/snapshot.py after.npz             # on the new one
    python benches/snapshot.py --compare before.npz after.npz

Runs every preset plus the fixed and oracle loops, 46 s each along a 30 -> 32 °C
ramp, at two floors, without faults and with spike, dropout and freq-step faults
(22 runs, about 6 s), and stores each run's per-block u, eps, omega_ref and
omega_hat and its metrics. --compare prints every difference (counters renamed
since are matched through RENAMED) and exits 1 if there is one.
"""

import argparse
import json
import sys

import numpy as np

RENAMED = {"estimator_gated": "estimator_held"}
"""Old metric name -> new (estimator_rejected became unstable + degenerate + refused)."""


def snapshot(path):
    from resotrack import scenarios, thermal
    from resotrack.simulation import Fault, simulate

    out = {}
    prof = thermal.through([30.0, 32.0], start_hold_s=5.0)
    cases = [(n, "adaptive") for n in scenarios.TRACKERS] + [("paper", "fixed"), ("paper", "oracle")]
    for name, mode in cases:
        for floor, faults in ((1e-4, ()), (3e-4, (Fault("spike", 12, 3), Fault("dropout", 20, 2),
                                                  Fault("freq-step", 25, 0)))):
            cfg = scenarios.make_config(tracker=name, mode=mode, duration_s=46.0, noise_floor=floor, seed=3,
                                        faults=faults)
            cfg = type(cfg)(**{**cfg.__dict__, "profile": prof})
            r = simulate(cfg, progress=False)
            key = f"{name}-{mode}-{floor}-{len(faults)}"
            out[key] = np.column_stack([r.u_min, r.u_max, r.eps_min, r.eps_max, r.omega_ref, r.omega_hat])
            m = {k: v for k, v in r.metrics.items() if k != "wall_s"}
            out[key + "-m"] = np.array(json.dumps(m, sort_keys=True))
    np.savez(path, **out)
    print(f"{len(out) // 2} runs in {path}")


def compare(a_path, b_path) -> int:
    a, b = np.load(a_path), np.load(b_path)
    bad = 0
    for k in a.files:
        if k not in b.files:
            print(f"{k}: missing in {b_path}")
            bad += 1
        elif k.endswith("-m"):
            ma, mb = json.loads(str(a[k])), json.loads(str(b[k]))
            for name, v in ma.items():
                if name == "estimator_rejected" and "estimator_unstable" in mb:
                    w = mb["estimator_unstable"] + mb["estimator_degenerate"] + mb["estimator_refused"]
                else:
                    w = mb.get(RENAMED.get(name, name), mb.get(name))
                if w != v:
                    print(f"{k[:-2]}: {name} {v} -> {w}")
                    bad += 1
        elif not np.array_equal(a[k], b[k], equal_nan=True):
            print(f"{k}: block stats differ by up to {np.nanmax(np.abs(a[k] - b[k])):.3g}")
            bad += 1
    print(f"{len(a.files) // 2} runs compared, {bad} differences")
    return 1 if bad else 0


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--compare", action="store_true", help="compare two snapshots")
    args = ap.parse_args()
    if args.compare:
        if len(args.paths) != 2:
            ap.error("--compare takes two files")
        sys.exit(compare(*args.paths))
    snapshot(args.paths[0])
