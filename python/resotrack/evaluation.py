"""Side-by-side evaluation of the trackers against the oracle loop.

Every combination of profile x noise floor x seed x tracker is simulated; the
oracle loop (reference at the true omega_r(t), no RBS) of the same profile,
floor and seed is the yardstick. A run *diverges* if the actuator saturates or
the reference frequency leaves the true resonance by more than 1 rad/s after
the first 30 s.
"""

from __future__ import annotations

import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from . import scenarios, thermal
from .jsonout import dumps
from .noise import NoiseModel
from .simulation import SimConfig, simulate

DIVERGENCE_RAD_S = 1.0


def standard_profiles() -> dict:
    """The evaluation's profiles (all within 0.05 °C/s and -10..70 °C)."""
    return {
        "full-cycle": thermal.full_cycle(),
        "slow-cycle": thermal.through([30.0, 50.0, 10.0, 30.0], rate=0.025, name="30 -> 50 -> 10 -> 30 °C at 0.025 °C/s"),
        "range-ends": thermal.through([30.0, 70.0, -10.0, 30.0], hold_s=200.0, name="to 70 and -10 °C, 200 s holds"),
    }


def _key(profile, floor, seed, tracker):
    return f"{profile}|{floor:g}|{seed}|{tracker}"


def evaluate(profiles: dict, floors, seeds, trackers, jobs: int = 2, out: Path | None = None,
             keep_traces=lambda key: False, log=sys.stderr, duration_s: float | None = None):
    """Runs the matrix; returns ({key: metrics}, {key: SimResult kept for plots}).

    trackers: names of scenarios.TRACKERS, or 'fixed' / 'oracle'. The oracle is
    always run. Results are appended to ``out``/runs.jsonl as they finish.
    """
    names = list(dict.fromkeys(["oracle", *trackers]))
    jobs_list = []
    for pname, prof in profiles.items():
        for floor in floors:
            for seed in seeds:
                for t in names:
                    mode = t if t in ("fixed", "oracle") else "adaptive"
                    tr = scenarios.TRACKERS[t] if mode == "adaptive" else scenarios.TRACKERS["paper"]
                    cfg = SimConfig(profile=prof, mode=mode, tracker=tr, noise=NoiseModel(floor=floor), seed=seed,
                                    duration_s=duration_s)
                    jobs_list.append((_key(pname, floor, seed, t), cfg))
    runs, kept = {}, {}
    sink = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        sink = open(out / "runs.jsonl", "a")
    t0 = time.perf_counter()
    total_s = sum(c.duration for _, c in jobs_list)
    done_s = 0.0
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futs = {pool.submit(simulate, cfg, False): (key, cfg) for key, cfg in jobs_list}
        for fut in as_completed(futs):
            key, cfg = futs[fut]
            res = fut.result()
            runs[key] = res.metrics
            if keep_traces(key):
                kept[key] = res
            done_s += cfg.duration
            if sink:
                sink.write(dumps({"key": key, **res.metrics}) + "\n")
                sink.flush()
            el = time.perf_counter() - t0
            log.write(f"evaluate: {len(runs)}/{len(jobs_list)} runs, {100 * done_s / total_s:5.1f}% of simulated time, "
                      f"{el:6.0f} s, ~{el * (total_s / done_s - 1):5.0f} s left  ({key})\n")
            log.flush()
    if sink:
        sink.close()
    return runs, kept


def summarise(runs: dict) -> list:
    """One row per (profile, floor, tracker): worst case over seeds, ratios to the oracle of the same seed."""
    groups = {}
    for key, m in runs.items():
        p, floor, seed, t = key.split("|")
        groups.setdefault((p, floor, t), []).append((seed, m))
    rows = []
    for (p, floor, t), items in sorted(groups.items()):
        ur, er, div = [], [], 0
        for seed, m in items:
            o = runs.get(f"{p}|{floor}|{seed}|oracle")
            if o:
                ur.append(m["u_peak"] / o["u_peak"])
                er.append(m["eps_peak"] / o["eps_peak"])
            if t != "oracle" and (m["saturated_samples"] > 0 or not math.isfinite(m["omega_err_peak"])
                                  or m["omega_err_peak"] > DIVERGENCE_RAD_S):
                div += 1
        rows.append({
            "profile": p, "floor_V": float(floor), "tracker": t, "seeds": len(items),
            "u_peak": max(m["u_peak"] for _, m in items), "u_ratio": max(ur) if ur else float("nan"),
            "eps_peak": max(m["eps_peak"] for _, m in items), "eps_ratio": max(er) if er else float("nan"),
            "omega_err_peak": max(m["omega_err_peak"] for _, m in items),
            "omega_err_rms": float(np.mean([m["omega_err_rms"] for _, m in items])),
            "divergences": div,
        })
    return rows


def print_table(rows, file=sys.stdout):
    hdr = ("profile", "floor V", "tracker", "seeds", "u_peak", "u/orc", "eps_peak", "eps/orc", "w_err_pk", "w_err_rms", "div")
    print("| " + " | ".join(hdr) + " |", file=file)
    print("|" + "---|" * len(hdr), file=file)
    for r in rows:
        cells = [r["profile"], f"{r['floor_V']:g}", r["tracker"], str(r["seeds"]), f"{r['u_peak']:.4g}",
                 f"{r['u_ratio']:.3f}", f"{r['eps_peak']:.4g}", f"{r['eps_ratio']:.3f}",
                 f"{r['omega_err_peak']:.3g}", f"{r['omega_err_rms']:.3g}", str(r["divergences"])]
        print("| " + " | ".join(cells) + " |", file=file)
