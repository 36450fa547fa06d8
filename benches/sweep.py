"""The sweep engine's scaling and overhead (a benchmark, not a test).

    python benches/sweep.py [--runs 16] [--duration 60] [--tracker NAME] [--repeat 3] [--json FILE]
    python benches/sweep.py --arms [ARM ...] [--runs 16] [--duration 60] [--tracker NAME] [--repeat 5] [--json FILE]
    python benches/sweep.py --idle [--repeat 3]

Scaling (the default): 16 runs of 60 s simulated time (the thermal scenario's first
minute, the default tracker or --tracker, seeds 0..15), called directly in this process
one after the other (the engine's own task, ``sweep.run_one``: resolve, then simulate),
then as a sweep on a LocalCluster of 1 worker and of 2 workers (a fresh output folder
each time, the cluster started beforehand and timed apart). Reports the 1 -> 2 workers
speed-up and the engine's overhead per run against the direct calls (resolve, ship,
write a Parquet part, consolidate). Each figure is the best of --repeat rounds. The
engine's own cost is the sweep's wall time less the runs' wall times measured inside
the worker; the runs' CPU time (thread time) inside the worker is compared with the
direct calls' too, as it is less sensitive to the other processes of a shared machine
than wall time is.

Arms (``--arms``): the same 16 runs in each arm, the arms interleaved within every round
(so that the machine's load falls on all of them alike), medians and spreads over the
rounds of the 16 runs' end-to-end wall time, their wall and CPU (thread) time inside the
task, the process CPU time of the process that ran them and its minor page faults. Arms:

- ``fresh``: the task in a fresh process without Dask (the reference: a direct call);
- ``direct``: the task in this process's main thread (beside the clients of the worker arms);
- ``thread``: the task in one non-main thread of this process (as a Dask worker runs it);
- ``trim``: ``fresh`` with glibc's ``MALLOC_TRIM_THRESHOLD_=65536`` (what Dask's nanny sets in a
  worker's environment, ``distributed.nanny.pre-spawn-environ``);
- ``worker``: a sweep on ``sweep.Cluster(workers=1)`` (the engine as shipped: ``sweep.WORKER_CONFIG``
  and ``sweep.WORKER_ENVIRON``);
- ``worker-dask``: the same with Dask's intervals and worker environment (the engine before
  2026-12-16: only the profiler off);
- ``worker-trim``: ``worker`` with Dask's ``MALLOC_TRIM_THRESHOLD_`` back in the worker's environment.

Idle (``--idle``): the CPU time per second of an idle 1-worker cluster's worker process, with
the engine's settings (``worker``) and with Dask's (``worker-dask``).

Run it in the quietest window found: ``uptime`` is printed beside it.
"""

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ARMS = ("fresh", "direct", "thread", "trim", "worker", "worker-dask", "worker-trim")
TRIM = {"MALLOC_TRIM_THRESHOLD_": "65536"}


def timed_run_one(raw, keep_traces=False):
    """The engine's task, with the CPU time of this thread for the run (s) added to the row."""
    from resotrack import sweep

    c0 = time.thread_time()
    row, tr = sweep.run_one(raw, keep_traces)
    row["cpu_s"] = time.thread_time() - c0
    return row, tr


def process_usage():
    """(process CPU time, s; minor page faults) of the calling process so far."""
    return time.process_time(), resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def runs_of(args):
    r = [{"scenario": "thermal", "duration": args.duration, "seed": s} for s in range(args.runs)]
    if args.tracker:
        for x in r:
            x["tracker"] = args.tracker
    return r


def direct(runs, in_thread=False):
    """The runs one after the other in this process: (wall s, [rows], process CPU s, minor faults)."""
    rows = []

    def go():
        for raw in runs:
            rows.append(timed_run_one(raw)[0])

    c0, f0 = process_usage()
    t0 = time.perf_counter()
    if in_thread:
        th = threading.Thread(target=go)
        th.start()
        th.join()
    else:
        go()
    wall = time.perf_counter() - t0
    c1, f1 = process_usage()
    return wall, rows, c1 - c0, f1 - f0


def child(runs_json):
    """The body of the ``trim`` and ``fresh`` arms' process: the runs, then one JSON line."""
    from resotrack import sweep

    sweep._warm()
    wall, rows, cpu, flt = direct(json.loads(runs_json))
    print(json.dumps({"wall": wall, "rows": [{k: r[k] for k in ("wall_s", "cpu_s")} for r in rows],
                      "cpu": cpu, "minflt": flt}))


def in_fresh_process(runs, env):
    # (Dask's nanny leaves its pre-spawn environment in this process's os.environ: not inherited here.)
    base = {k: v for k, v in os.environ.items() if k not in TRIM}
    p = subprocess.run([sys.executable, __file__, "--child", json.dumps(runs)], env={**base, **env},
                       capture_output=True, text=True, check=True)
    d = json.loads(p.stdout.strip().splitlines()[-1])
    return d["wall"], d["rows"], d["cpu"], d["minflt"]


def start_cluster(arm):
    """A 1-worker sweep.Cluster for a worker arm, its variant's settings in place of the
    engine's (``sweep.WORKER_CONFIG``, ``sweep.WORKER_ENVIRON``) while it starts."""
    from resotrack import sweep

    cfg, environ = dict(sweep.WORKER_CONFIG), dict(sweep.WORKER_ENVIRON)
    if arm == "worker-dask":  # the engine before: Dask's intervals and environment, only the profiler off
        cfg = {k: cfg[k] for k in ("distributed.scheduler.worker-saturation", "distributed.worker.profile.enabled")}
        environ = {}
    if arm == "worker-trim":  # Dask's MALLOC_TRIM_THRESHOLD_ back in the worker's environment
        environ = {k: v for k, v in environ.items() if k not in TRIM}
    # A nanny leaves its environment in this process's os.environ: not inherited from the last one.
    for k in TRIM:
        os.environ.pop(k, None)
    saved = sweep.WORKER_CONFIG, sweep.WORKER_ENVIRON
    sweep.WORKER_CONFIG, sweep.WORKER_ENVIRON = cfg, environ
    try:
        return sweep.Cluster(workers=1)
    finally:
        sweep.WORKER_CONFIG, sweep.WORKER_ENVIRON = saved


def on_cluster(cl, runs):
    from resotrack import sweep

    (c0, f0), = cl.client.run(process_usage).values()
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = sweep.run_sweep(runs, Path(d) / "out", cluster=cl, progress=False, task=timed_run_one)
        wall = time.perf_counter() - t0
    assert res.ran == len(runs) and not res.failed
    (c1, f1), = cl.client.run(process_usage).values()
    return wall, res.rows, c1 - c0, f1 - f0


def arms_main(args):
    from resotrack import sweep

    arms = args.arms or list(ARMS)
    bad = [a for a in arms if a not in ARMS]
    if bad:
        sys.exit(f"--arms: must be among {', '.join(ARMS)}, got {', '.join(bad)}")
    runs = runs_of(args)
    sweep._warm()
    clusters = {a: start_cluster(a) for a in arms if a.startswith("worker")}
    rec = {a: {"wall": [], "run_wall": [], "run_cpu": [], "proc_cpu": [], "minflt": []} for a in arms}
    try:
        for rep in range(args.repeat):
            # the arms' order rotates from round to round
            order = arms[rep % len(arms):] + arms[:rep % len(arms)]
            for a in order:
                if a in ("direct", "thread"):
                    r = direct(runs, in_thread=a == "thread")
                elif a in ("trim", "fresh"):
                    r = in_fresh_process(runs, TRIM if a == "trim" else {})
                else:
                    r = on_cluster(clusters[a], runs)
                wall, rows, cpu, flt = r
                for k, v in (("wall", wall), ("run_wall", sum(x["wall_s"] for x in rows)),
                             ("run_cpu", sum(x["cpu_s"] for x in rows)), ("proc_cpu", cpu), ("minflt", flt)):
                    rec[a][k].append(v)
            print(f"round {rep + 1}: " + ", ".join(f"{a} {rec[a]['wall'][-1]:.2f} s ({rec[a]['run_cpu'][-1]:.2f} s CPU)"
                                                   for a in arms), flush=True)
    finally:
        for cl in clusters.values():
            cl.close()
    ref = "fresh" if "fresh" in arms else arms[0]
    out = {"runs": len(runs), "simulated_s_per_run": args.duration, "tracker": args.tracker or "default",
           "repeat": args.repeat, "reference_arm": ref, "arms": {}}
    print(f"{len(runs)} runs of {args.duration:g} s ({out['tracker']} tracker), {args.repeat} interleaved rounds; "
          f"median [min, max] over the rounds; ratio: the median of the per-round ratios to {ref}")
    for a in arms:
        s = {}
        for k, v in rec[a].items():
            s[k] = {"median": statistics.median(v), "min": min(v), "max": max(v), "rounds": v}
            if k != "minflt":
                ratios = [x / y for x, y in zip(v, rec[ref][k])]
                s[k]["ratio_to_ref"] = {"median": statistics.median(ratios), "min": min(ratios), "max": max(ratios)}
        out["arms"][a] = s
        f = lambda k: (f"{s[k]['median']:.3f} s [{s[k]['min']:.3f}, {s[k]['max']:.3f}] "
                       f"x{s[k]['ratio_to_ref']['median']:.3f} [{s[k]['ratio_to_ref']['min']:.3f}, "
                       f"{s[k]['ratio_to_ref']['max']:.3f}]")
        print(f"  {a:15s} end to end {f('wall')}; in the task: wall {f('run_wall')}, CPU {f('run_cpu')}; "
              f"process CPU {f('proc_cpu')}; minor faults {s['minflt']['median']:.0f}")
    out["uptime"] = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    out["cpus"] = os.cpu_count()
    print(f"load: {out['uptime']}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


def idle_main(args):
    """CPU time an idle 1-worker cluster's worker process uses per second (ms/s), with the
    engine's settings and with Dask's, --repeat times each, interleaved."""
    res = {a: [] for a in ("worker", "worker-dask")}
    for _ in range(args.repeat):
        for a in res:
            cl = start_cluster(a)
            try:
                time.sleep(1.0)
                (c0, _), = cl.client.run(process_usage).values()
                time.sleep(5.0)
                (c1, _), = cl.client.run(process_usage).values()
            finally:
                cl.close()
            res[a].append((c1 - c0) / 5.0 * 1000)
    for a, v in res.items():
        print(f"idle {a}: {statistics.median(v):.1f} ms of CPU per s [{min(v):.1f}, {max(v):.1f}]")
    print(f"load: {subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}")


def scaling_main(args):
    from resotrack import sweep

    runs = runs_of(args)
    sweep._warm()
    direct_s, one, two, start, inworker, cpu_direct, cpu_worker = [], [], [], {}, [], [], []
    for rep in range(args.repeat):
        wall, rows, _, _ = direct(runs)
        direct_s.append(wall)
        cpu_direct.append(sum(r["cpu_s"] for r in rows))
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
        print(f"round {rep + 1}: direct {direct_s[-1]:.2f} s, 1 worker {one[-1]:.2f} s, 2 workers {two[-1]:.2f} s")
    d, t1, t2 = min(direct_s), min(one), min(two)
    n = len(runs)
    out = {
        "runs": n, "simulated_s_per_run": args.duration, "tracker": args.tracker or "default", "repeat": args.repeat,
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


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        return child(sys.argv[2])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--tracker", default=None, help="a preset name (default: the sweep's default tracker)")
    ap.add_argument("--repeat", type=int, default=None, help="rounds (default 3; 5 with --arms)")
    ap.add_argument("--arms", nargs="*", default=None, help=f"side by side: some of {', '.join(ARMS)} (none: all)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--idle", action="store_true", help="an idle worker's CPU per second, the engine's and Dask's settings")
    args = ap.parse_args()
    if args.idle:
        args.repeat = args.repeat or 3
        return idle_main(args)
    if args.arms is not None:
        args.repeat = args.repeat or 5
        return arms_main(args)
    args.repeat = args.repeat or 3
    return scaling_main(args)


if __name__ == "__main__":
    main()
