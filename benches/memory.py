"""Peak resident memory and wall time of a 1600 s full-range simulation.

The first 1600 s of the full cycle 30 -> 70 -> -10 -> 30 °C at 0.05 °C/s (30 -> 70 -> 40 °C,
100 million samples), with the default tracker. The loop streams: only the
per-10-ms traces are kept (160,000 rows), never an array per sample.

    python benches/memory.py
"""

import resource
import sys
import time

from resotrack import scenarios, thermal
from resotrack.simulation import SimConfig, simulate


def main():
    prof = thermal.full_cycle()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    res = simulate(SimConfig(profile=prof, tracker=scenarios.ROBUST, duration_s=1600.0), progress=False)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    m = res.metrics
    print(f"{prof.name}: {m['samples']} samples in {wall:.1f} s ({1e9 * wall / m['samples']:.0f} ns/sample)")
    print(f"peak resident memory {peak:.0f} MB (after imports {before:.0f} MB); traces {len(res.t)} rows")
    print(f"u_peak {m['u_peak']:.4f} V, eps_peak {m['eps_peak']:.4f} V, omega_err_peak {m['omega_err_peak']:.4f} rad/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
