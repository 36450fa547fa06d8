"""The README's side-by-side evaluation table (issue 12), from the stored
`resotrack evaluate` summaries in benches/results/: `robust` (5 seeds at 0, 0.1
and 1 mV from 2026-12-13, still bit-identical, and at 0.3 mV), `pll` (5 seeds,
every floor), `hybrid` and `paper` (1 seed). Worst case over seeds; u/oracle is
u_peak over the oracle loop's of the same profile, floor and seed.

    python benches/evaluation_table.py
"""

import json
from pathlib import Path

R = str(Path(__file__).parent / "results") + "/"
rows = []
rows += json.load(open(R + "evaluate-robust-summary.json"))
rows += json.load(open(R + "evaluate-pll/summary-0.3mV.json"))
rows += json.load(open(R + "evaluate-pll/summary-0-0.1-1mV.json"))
try:
    rows += json.load(open(R + "evaluate-pll/summary-hybrid-paper.json"))
except FileNotFoundError:
    pass
cell = {}
for r in rows:
    if r["tracker"] == "oracle":
        continue
    cell[(r["profile"], r["floor_V"], r["tracker"])] = r
trackers = ["pll", "robust", "hybrid", "paper"]
profiles = ["full-cycle", "slow-cycle", "range-ends", "chamber-log"]
floors = [0.0, 1e-4, 3e-4, 1e-3]
hdr = "| profile | floor (mV) | " + " | ".join(f"{t}: err_peak (rad/s), u/oracle, div" for t in trackers) + " |"
print(hdr)
print("|---|---|" + "---|" * len(trackers))
worst = {t: [0, 0, 0, 0] for t in trackers}
for p in profiles:
    for f in floors:
        cells = []
        for t in trackers:
            r = cell.get((p, f, t))
            if r is None:
                cells.append("-")
                continue
            err = r["omega_err_peak"]
            cells.append(f"{err:.3g}, {r['u_ratio']:.3f}, {r['divergences']}" + ("" if r["seeds"] == 5 else f" ({r['seeds']} seed)"))
            w = worst[t]
            w[0] = max(w[0], err); w[1] = max(w[1], r["u_ratio"]); w[2] += r["divergences"]; w[3] += r["seeds"]
        print(f"| {p} | {f*1e3:g} | " + " | ".join(cells) + " |")
print()
for t, w in worst.items():
    print(t, "worst err", w[0], "worst u ratio", w[1], "divergences", w[2], "of", w[3])
