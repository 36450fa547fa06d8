"""The closed loop's per-sample cost on the host, tracker against the fixed loop (a benchmark, not a test).

    cargo build --release -p resotrack-core --example loop_samples
    python benches/loop_cost.py [--bin target/release/examples/loop_samples ...] [--trackers fixed pll]
                                [--blocks 4000] [--repeat 7] [--callgrind]

Runs ``loop_samples BLOCKS TRACKER`` (the bench's closed loop, 450 blocks of 625 samples after
the start, then BLOCKS more) for every binary and tracker, interleaved, --repeat times, and
reports the CPU time (user + system of the child process) per sample, ns: the median and
range over the repetitions and the ratio of each tracker's median to the first tracker's
(``fixed``). CPU time, not wall time: on a shared machine a process waiting for a core
is not charged, so the ratio holds at a load where criterion's wall times do not (it still
shares the core's caches). With --callgrind, also the instructions per sample (the difference
of 200 and 0 blocks, / 125,000: deterministic, load-free). Several --bin (e.g. a copy of the
binary built before a change) are measured side by side.
"""

import argparse
import os
import resource
import statistics
import subprocess
import sys

WARMUP_BLOCKS = 450
BLOCK = 625


def cpu_ns_per_sample(binary, blocks, tracker):
    t0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([binary, str(blocks), tracker], stdout=subprocess.DEVNULL, check=True)
    t1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (t1.ru_utime + t1.ru_stime) - (t0.ru_utime + t0.ru_stime)
    return cpu / ((blocks + WARMUP_BLOCKS) * BLOCK) * 1e9


def instructions(binary, blocks, tracker):
    p = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", binary, str(blocks),
                        tracker], capture_output=True, text=True, check=True)
    line = next(ln for ln in p.stderr.splitlines() if "refs:" in ln)
    return int(line.split("refs:")[1].replace(",", ""))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", action="append", default=None,
                    help="a loop_samples binary (repeatable; default target/release/examples/loop_samples)")
    ap.add_argument("--trackers", nargs="+", default=["fixed", "pll"])
    ap.add_argument("--blocks", type=int, default=4000)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--callgrind", action="store_true")
    args = ap.parse_args()
    bins = args.bin or ["target/release/examples/loop_samples"]
    for b in bins:
        if not os.access(b, os.X_OK):
            sys.exit(f"--bin: no executable {b} (cargo build --release -p resotrack-core --example loop_samples)")
    ns = {(b, w): [] for b in bins for w in args.trackers}
    for _ in range(args.repeat):
        for b in bins:
            for w in args.trackers:
                ns[(b, w)].append(cpu_ns_per_sample(b, args.blocks, w))
    print(f"CPU time per sample, ns: median [min, max] of {args.repeat} interleaved runs of "
          f"{args.blocks} blocks; x: the ratio of medians to {args.trackers[0]}")
    for b in bins:
        ref = statistics.median(ns[(b, args.trackers[0])])
        cells = []
        for w in args.trackers:
            v = ns[(b, w)]
            m = statistics.median(v)
            cells.append(f"{w} {m:.1f} [{min(v):.1f}, {max(v):.1f}] x{m / ref:.3f}")
        print(f"  {b}: " + "; ".join(cells))
        if args.callgrind:
            ir = {w: (instructions(b, 200, w) - instructions(b, 0, w)) / (200 * BLOCK) for w in args.trackers}
            print("    instructions per sample: " + ", ".join(f"{w} {v:.1f}" for w, v in ir.items()))
    print(f"load average: {os.getloadavg()}")


if __name__ == "__main__":
    main()
