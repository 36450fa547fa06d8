"""Side-by-side evaluation of the trackers against the oracle loop.

Every combination of profile x noise floor x seed x tracker is simulated; the
oracle loop (reference at the true omega_r(t), no RBS) of the same profile,
floor and seed is the yardstick. A run *diverges* if the actuator saturates or
the reference frequency leaves the true resonance by more than 1 rad/s after
the first 30 s (on another device: the same number, 2.33, of its half-widths).
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from . import scenarios
from .jsonout import dumps
from .simulation import PAPER_HALF_WIDTH
from .scenarios import standard_profiles  # noqa: F401 (defined with the scenarios, where the sweep reads it)

DIVERGENCE_RAD_S = 1.0
"""A run diverges beyond this frequency error, rad/s on the paper's device; on any device
the same number of its half-widths (``simulation.device_rad_s``, a row's ``half_width_rad_s``)."""


def _key(profile, floor, seed, tracker):
    return f"{profile}|{floor:g}|{seed}|{tracker}"


def evaluate(profiles: dict, floors, seeds, trackers, jobs: int = 2, out: Path | None = None,
             keep_traces=lambda key: False, log=None, duration_s: float | None = None, cluster=None,
             device=None, controller=None):
    """Runs the matrix as a preset sweep on the sweep engine (``resotrack.sweep``, Dask);
    returns ({key: metrics}, {key: traces kept for plots}).

    profiles: {label: a name of ``standard_profiles()`` or a scenario, or a CSV path}.
    trackers: names of scenarios.TRACKERS, or 'fixed' / 'oracle'. The oracle is
    always run. Keys are 'profile|floor|seed|tracker'. Every run is kept in
    ``out``/results.parquet (and its parts, so an interrupted evaluation resumes);
    ``out``/runs.jsonl lists each run's key and metrics. ``jobs``: worker processes.
    ``log``: where progress lines go (default: ``sys.stderr`` at the time of the call).
    The kept traces are ``SimResult``s (the run's configuration, metrics and traces), what
    the figures of a ``simulate`` run are drawn from. ``device``: a device file's path
    (the sweep's ``device`` key; None: the paper's); ``controller``: a controller record's
    path (the sweep's ``controller`` key; None: the shipped K_x).
    """
    from . import sweep
    from .simulation import SimResult

    log = log or sys.stderr

    std = standard_profiles()
    names = list(dict.fromkeys(["oracle", *trackers]))
    raws, ekeys, configs = [], {}, {}
    for pname, ref in profiles.items():
        src = {"scenario": str(ref)} if str(ref) in std or str(ref) in scenarios.SCENARIOS else {"profile": str(ref)}
        for floor in floors:
            for seed in seeds:
                for t in names:
                    mode = t if t in ("fixed", "oracle") else "adaptive"
                    raw = {**src, "mode": mode, "tracker": t if mode == "adaptive" else "paper",
                           "noise_floor": float(floor), "seed": int(seed)}
                    if duration_s is not None:
                        raw["duration"] = float(duration_s)
                    if device is not None:
                        raw["device"] = str(device)
                    if controller is not None:
                        raw["controller"] = str(controller)
                    raws.append(raw)
                    inputs, cfg = sweep.resolve(raw)
                    key = sweep.key_of(inputs)
                    ekeys[key], configs[key] = _key(pname, floor, seed, t), cfg
    out = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="resotrack-evaluate-"))
    res = sweep.run_sweep(raws, out, cluster=cluster, workers=jobs, log=log,
                          keep=lambda inputs: keep_traces(ekeys[sweep.key_of(inputs)]))
    if res.failed:
        k, e = next(iter(res.failed.items()))
        raise sweep.RunsFailed(f"evaluate: {len(res.failed)} run(s) failed ({ekeys[k]}: {e}); re-run to retry them")
    runs, kept = {}, {}
    skip = set(sweep.SIM_KEYS) | set(sweep.TRACKER_KEYS) | {"key"}
    for row in res.rows:
        runs[ekeys[row["key"]]] = {k: v for k, v in row.items() if k not in skip}
    for k, tr in res.traces.items():
        kept[ekeys[k]] = SimResult(config=configs[k], metrics=runs[ekeys[k]], **tr)
    with open(out / "runs.jsonl", "w") as sink:
        for key in sorted(runs):
            sink.write(dumps({"key": key, **runs[key]}) + "\n")
    log.write(f"evaluate: {len(runs)} runs ({res.ran} run now), {res.wall_s:.0f} s\n")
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
            limit = DIVERGENCE_RAD_S * (m.get("half_width_rad_s") or PAPER_HALF_WIDTH) / PAPER_HALF_WIDTH
            if t != "oracle" and (m["saturated_samples"] > 0 or not math.isfinite(m["omega_err_peak"])
                                  or m["omega_err_peak"] > limit):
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


def print_table(rows, file=None):
    file = file or sys.stdout
    hdr = ("profile", "floor V", "tracker", "seeds", "u_peak", "u/orc", "eps_peak", "eps/orc", "w_err_pk", "w_err_rms", "div")
    print("| " + " | ".join(hdr) + " |", file=file)
    print("|" + "---|" * len(hdr), file=file)
    for r in rows:
        cells = [r["profile"], f"{r['floor_V']:g}", r["tracker"], str(r["seeds"]), f"{r['u_peak']:.4g}",
                 f"{r['u_ratio']:.3f}", f"{r['eps_peak']:.4g}", f"{r['eps_ratio']:.3f}",
                 f"{r['omega_err_peak']:.3g}", f"{r['omega_err_rms']:.3g}", str(r["divergences"])]
        print("| " + " | ".join(cells) + " |", file=file)
