"""Benchmark of `resotrack track` on a long recording: ns per sample and peak memory.

    python benches/track.py [--minutes 10] [--tracker robust] [--keep DIR]

Records a run of the thermal scenario with `resotrack simulate --record` (once,
kept in DIR if given), then runs `resotrack track` on it as a separate process
and reports its wall time per sample (reading included) and its peak resident
memory (ru_maxrss of the child), against the issue's aims: 150 ns per sample and
300 MB whatever the length.
"""

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--tracker", default=None, help="a preset (default: the command's default tracker)")
    ap.add_argument("--keep", metavar="DIR", help="keep the recording here (reused if present)")
    args = ap.parse_args()
    d = Path(args.keep) if args.keep else Path(tempfile.mkdtemp())
    d.mkdir(parents=True, exist_ok=True)
    rec = d / f"thermal-{args.minutes:g}min.npz"
    cli = [sys.executable, "-m", "resotrack.cli"]
    if not rec.exists():
        t0 = time.perf_counter()
        subprocess.run(cli + ["simulate", "--scenario", "thermal", "--duration", str(60 * args.minutes),
                              "--record", str(rec), "--quiet", "--json", str(d / "sim.json")], check=True,
                       stdout=subprocess.DEVNULL)
        print(f"recorded {rec} ({rec.stat().st_size / 1e6:.0f} MB) in {time.perf_counter() - t0:.1f} s")
    out = d / "track.json"
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    chosen = [] if args.tracker is None else ["--tracker", args.tracker]
    subprocess.run(cli + ["track", str(rec), *chosen, "--json", str(out), "--quiet"], check=True,
                   stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    s = json.loads(out.read_text())
    n = s["samples"]
    print(f"track {s['tracker']}: {n} samples ({n * 1.6e-5 / 60:g} min) in {wall:.2f} s of process time: "
          f"{1e9 * wall / n:.1f} ns per sample end to end (start-up, reading, tracking; "
          f"{s['ns_per_sample']:.1f} ns of it in the tracker); peak resident {peak_mb:.0f} MB"
          + ("" if before == 0 else " (a child ran before: the peak may be the recorder's)"))
    print(json.dumps({"samples": n, "wall_s": wall, "ns_per_sample": 1e9 * wall / n, "peak_mb": peak_mb,
                      "omega_ref_final": s["omega_ref_final"], "readouts": s["readouts"]}))


if __name__ == "__main__":
    main()
