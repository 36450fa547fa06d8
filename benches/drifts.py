"""The drifts matrix (issue 23 part 3): pll, robust, hybrid (and any tracker named) over
the drifts of a real drive loop, at 0.3 mV, on the evaluation's profiles, against the
oracle loop of the same cell, profile and seed; runs on the sweep engine (Dask), resumable.

    python benches/drifts.py [--seeds 5] [--profiles full-cycle,slow-cycle,range-ends,chamber-log]
        [--trackers pll,robust,hybrid] [--cells all | "clean;delay 2 us, drift 0"] [--set drift_b=1e-8] [--out out/drifts]
        [--json benches/results/drifts.json]

Cells (the device's drift keys; docs/drifts.md): the clean bench; a 2 us front-end delay
trimmed at 30 °C drifting by 0, 0.5, 1, 2 us across the operating range (-10..70 °C);
a -40 dB feedthrough (r = -0.01; the shipped K_x is unstable at +0.01 and at -20 dB)
drifting by 0 and 1 %/°C; the damping drifting by 0.3 and 1 %/°C; the instrumentation
pole drifting by 0.5 %/°C (README's "Phase-locked loop" bench). Per row, worst over
seeds and profiles: omega_err_peak (rad/s), u_peak / oracle, damping_err_peak (relative),
and the phase loop's predicted bias (the largest |lock point - omega_r| along the
profile, ``Device.phase_loop_lock``) beside pll's measured omega_err_peak.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
US = 1e-6
SPAN = 80.0  # °C, the paper's operating range -10..70
CELLS = {
    "clean": {},
    "delay 2 us, drift 0": {"delay": 2 * US},
    "delay drift 0.5 us": {"delay": 2 * US, "delay_temp_coeff": 0.5 * US / SPAN},
    "delay drift 1 us": {"delay": 2 * US, "delay_temp_coeff": 1.0 * US / SPAN},
    "delay drift 2 us": {"delay": 2 * US, "delay_temp_coeff": 2.0 * US / SPAN},
    "feedthrough -40 dB": {"feedthrough": -0.01},
    "feedthrough -40 dB, 1 %/°C": {"feedthrough": -0.01, "feedthrough_temp_coeff": 0.01},
    "damping 0.3 %/°C": {"damping_temp_coeff": 0.003},
    "damping 1 %/°C": {"damping_temp_coeff": 0.01},
    "extra pole 0.5 %/°C": {"extra_pole_temp_coeff": 0.005},
}
NOT_RUN = {
    "feedthrough -40 dB at r = +0.01, and -20 dB, -10 dB of either sign (0 and 1 %/°C)":
        "the drive loop with the shipped K_x is unstable (it holds r in (-0.0172, 0.0070)); refused by simulate",
}


def profiles(names):
    """{name: (the sweep's profile keys, the Profile or None for a CSV)}: the evaluation's
    profiles, the scenarios (nominal, thermal), or a CSV of benches/profiles."""
    from resotrack.scenarios import SCENARIOS, standard_profiles

    std = {**standard_profiles(), **{k: f() for k, f in SCENARIOS.items()}}
    out = {}
    for n in names:
        out[n] = ({"scenario": n}, std[n]) if n in std else (
            {"profile": str(ROOT / "profiles" / f"{n}.csv")}, None)
    return out


def predicted_bias(cell: dict, profile) -> float:
    """The largest |lock point - omega_r| of a fixed-target phase loop along ``profile`` (rad/s)."""
    from resotrack.device import NOMINAL_DEVICE, Device

    dev = Device.paper(**cell) if cell else NOMINAL_DEVICE
    t = np.linspace(0.0, profile.duration_s, 400)
    temps = np.unique(np.round(profile.temperature(t), 1))
    return max(abs(dev.phase_loop_lock(float(T)) - float(dev.omega_r_at(float(T)))) for T in temps)


def main(argv=None):
    from resotrack import sweep, thermal

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--profiles", default="full-cycle,slow-cycle,range-ends,chamber-log")
    ap.add_argument("--trackers", default="pll,robust,hybrid")
    ap.add_argument("--cells", default="all",
                    help="cell names separated by ';' (or by ',' when none has a comma), or all")
    ap.add_argument("--floor", type=float, default=3e-4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="out/drifts")
    ap.add_argument("--json", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a tracker setting for every adaptive run (a sweep key, e.g. drift_b=1e-8)")
    args = ap.parse_args(argv)
    over = {k: float(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    sep = ";" if ";" in args.cells else ","  # some cells' names hold a comma ("delay 2 us, drift 0")
    cells = CELLS if args.cells == "all" else {c.strip(): CELLS[c.strip()] for c in args.cells.split(sep)}
    profs = profiles(args.profiles.split(","))
    trackers = args.trackers.split(",")
    raws, index = [], {}
    for cname, cell in cells.items():
        for pname, (src, _) in profs.items():
            for seed in range(args.seeds):
                for t in ["oracle", *trackers]:
                    raw = {**src, **cell, "noise_floor": args.floor, "seed": seed,
                           "mode": "oracle" if t == "oracle" else "adaptive", "tracker": "paper" if t == "oracle" else t,
                           **({} if t == "oracle" else over)}
                    raws.append(raw)
                    index[sweep.key_of(sweep.resolve(raw)[0])] = (cname, pname, seed, t)
    res = sweep.run_sweep(raws, args.out, workers=args.workers)
    if res.failed:
        print(f"{len(res.failed)} runs failed: {next(iter(res.failed.values()))}", file=sys.stderr)
    runs = {index[r["key"]]: r for r in res.rows if r["key"] in index}
    rows = []
    for cname, cell in cells.items():
        bias = max(predicted_bias(cell, p if p is not None else thermal.read_csv(src["profile"]))
                   for src, p in profs.values())
        pll = [runs[(cname, p, s, "pll")]["omega_err_peak"] for p in profs for s in range(args.seeds)
               if (cname, p, s, "pll") in runs]
        for t in trackers:
            got = [(runs.get((cname, p, s, t)), runs.get((cname, p, s, "oracle"))) for p in profs
                   for s in range(args.seeds)]
            got = [(m, o) for m, o in got if m is not None and o is not None]
            if not got:
                continue
            dmp = [m["damping_err_peak"] for m, _ in got if m.get("damping_err_peak") is not None]
            gn = [m["gain_err_peak"] for m, _ in got if m.get("gain_err_peak") is not None]
            # The reads averaged over read-outs (simulation.averaged_readout), where the rows hold them.
            dav = [m["damping_avg_err_peak"] for m, _ in got if m.get("damping_avg_err_peak") is not None]
            gav = [m["gain_avg_err_peak"] for m, _ in got if m.get("gain_avg_err_peak") is not None]
            rows.append(dict(cell=cname, tracker=t, runs=len(got),
                             omega_err_peak=max(m["omega_err_peak"] for m, _ in got),
                             u_ratio=max(m["u_peak"] / o["u_peak"] for m, o in got),
                             damping_err_peak=max(dmp) if dmp else None, gain_err_peak=max(gn) if gn else None,
                             damping_avg_err_peak=max(dav) if dav else None,
                             gain_avg_err_peak=max(gav) if gav else None,
                             pll_predicted_bias=bias, pll_measured=max(pll) if pll else None))
    print(f"0.3 mV, profiles {args.profiles}, seeds 0..{args.seeds - 1}, worst over seeds and profiles")
    print("| cell | tracker | omega_err_peak (rad/s) | u_peak / oracle | damping_err_peak | gain_err_peak "
          "| damping, averaged | gain, averaged | pll bias predicted (rad/s) | pll measured (rad/s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    f = lambda v, fmt: "null" if v is None else format(v, fmt)  # noqa: E731
    for r in rows:
        print(f"| {r['cell']} | {r['tracker']} | {r['omega_err_peak']:.4f} | {r['u_ratio']:.4f} | "
              f"{f(r['damping_err_peak'], '.3g')} | {f(r['gain_err_peak'], '.3g')} | "
              f"{f(r['damping_avg_err_peak'], '.3g')} | {f(r['gain_avg_err_peak'], '.3g')} | {r['pll_predicted_bias']:.4f} | "
              f"{f(r['pll_measured'], '.4f')} |")
    for k, why in NOT_RUN.items():
        print(f"| {k} | - | not run: {why} | | | | | | | |")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(profiles=args.profiles, seeds=args.seeds, floor=args.floor,
                                                   rows=rows, not_run=NOT_RUN), indent=1))


if __name__ == "__main__":
    main()
