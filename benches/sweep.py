"""The sweep engine's scaling and overhead (a benchmark, not a test).

    python benches/sweep.py [--runs 16] [--duration 60] [--repeat 3] [--json FILE]

16 runs of 60 s simulated time (the thermal scenario's first minute, the default
tracker, seeds 0..15): called directly in this process one after the other, then
as a sweep on a LocalCluster of 1 worker and of 2 workers (a fresh output folder
each time, the cluster started beforehand and timed apart). Reports the 1 -> 2
workers speed-up and the engine's overhead per run against the direct calls
(resolve, ship, write a Parquet part, consolidate). Each figure is the best of
--repeat rounds. The engine's own cost is the sweep's wall time less the runs'
wall times measured inside the worker; the runs' CPU time (thread time) inside
the worker is compared with the direct calls' too, as it is less sensitive to
the other processes of a shared machine than wall time is. Run it on an idle machine: `uptime` is printed beside it.
"""

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path


def timed_run_one(raw, keep_traces=False):
    """The engine's task, with the CPU time of this thread for the run (s) added to the row."""
    from resotrack import sweep

    c0 = time.thread_time()
    row, tr = sweep.run_one(raw, keep_traces)
    row["cpu_s"] = time.thread_time() - c0
    return row, tr


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    from resotrack import sweep
    from resotrack.simulation import simulate

    runs = [{"scenario": "thermal", "duration": args.duration, "seed": s} for s in range(args.runs)]
    cfgs = [sweep.resolve(r)[1] for r in runs]
    direct, one, two, start, inworker, cpu_direct, cpu_worker = [], [], [], {}, [], [], []
    for rep in range(args.repeat):
        t0, c0 = time.perf_counter(), time.thread_time()
        for c in cfgs:
            simulate(c, progress=False)
        direct.append(time.perf_counter() - t0)
        cpu_direct.append(time.thread_time() - c0)
        for n, sink in ((1, one), (2, two)):
            t0 = time.perf_counter()
            with sweep.Cluster(workers=n) as cl:
                start.setdefault(n, []).append(time.perf_counter() - t0)
                with tempfile.TemporaryDirectory() as d:
                    t0 = time.perf_counter()
                    res = sweep.run_sweep(runs, Path(d) / "out", cluster=cl, progress=False, task=timed_run_one)
                    sink.append(time.perf_counter() - t0)
                    assert res.ran == len(runs) and not res.failed
                    if n == 1:
                        inworker.append(sum(r["wall_s"] for r in res.rows))
                        cpu_worker.append(sum(r["cpu_s"] for r in res.rows))
        print(f"round {rep + 1}: direct {direct[-1]:.2f} s, 1 worker {one[-1]:.2f} s, 2 workers {two[-1]:.2f} s")
    d, t1, t2 = min(direct), min(one), min(two)
    n = len(runs)
    out = {
        "runs": n, "simulated_s_per_run": args.duration, "repeat": args.repeat,
        "direct_s": d, "direct_s_per_run": d / n,
        "one_worker_s": t1, "two_workers_s": t2, "speedup_1_to_2": t1 / t2,
        "overhead_s_per_run": (t1 - d) / n, "overhead_pct": 100 * (t1 - d) / d,
        "one_worker_run_s": inworker[one.index(t1)],
        "engine_s_per_run": (t1 - inworker[one.index(t1)]) / n,
        "cpu_direct_s": min(cpu_direct), "cpu_in_worker_s": min(cpu_worker),
        "cpu_ratio_worker_to_direct": min(cpu_worker) / min(cpu_direct),
        "cluster_start_s": {k: statistics.median(v) for k, v in start.items()},
        "uptime": subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip(),
        "cpus": os.cpu_count(),
    }
    print(f"{n} runs of {args.duration:g} s: direct {d:.2f} s ({d / n * 1000:.0f} ms per run); "
          f"1 worker {t1:.2f} s, 2 workers {t2:.2f} s: speed-up {t1 / t2:.2f}x; "
          f"overhead per run {(t1 - d) / n * 1000:.1f} ms ({out['overhead_pct']:.2f} %: the runs themselves "
          f"{(out['one_worker_run_s'] - d) / n * 1000:.1f} ms slower in the worker, the engine "
          f"{out['engine_s_per_run'] * 1000:.1f} ms); "
          f"cluster start {out['cluster_start_s'][1]:.1f} s (1 worker), {out['cluster_start_s'][2]:.1f} s (2)")
    print(f"CPU time of the 16 runs: {out['cpu_direct_s']:.2f} s direct, {out['cpu_in_worker_s']:.2f} s in the worker "
          f"(x{out['cpu_ratio_worker_to_direct']:.3f})")
    print(f"load: {out['uptime']}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
