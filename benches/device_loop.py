"""Your own device in the loop (issue 22's aims): a device resotrack had never seen,
its controller designed by ``resotrack design``, simulated at its own sample rate and
noise floor along ramps over its whole operating range and through every fault of
``benches/faults.py``.

    python benches/device_loop.py [--device benches/devices/lab12k.toml] [--controller K.json]
                                  [--out out/device-loop] [--seeds 2] [--jobs 2]

Without --controller the controller is designed first (``resotrack.design.design_for``
over the device's window, 10 s nominal checks) and written to OUT/controller.json.
Prints three Markdown tables (docs/device-loop.md holds them):

1. the range ramps: from the bottom of the range to the top and back down (30 s holds
   at both ends, the device's max_temp_rate), each starting cold at one end of the range
   (the tracker starts at the device's nominal resonance): per tracker and precision
   omega_err_peak in half-widths (from 30 s, the bench's omega_err_from_s), u_peak
   against the oracle loop's on the same profile and seed (from the bench's peaks_from_s:
   the paper's 4 s in the device's resonator time constant, and from 30 s),
   lock_s and saturated_s;
2. the faults (``scenarios.FAULT_CASES``) at the reference temperature and along a ramp
   at max_temp_rate from 30 s: the worst recovered_s over the seeds;
3. the aims, each with its measured worst case.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from resotrack import scenarios, thermal
from resotrack.controller import load
from resotrack.device import Device
from resotrack.simulation import simulate

HERE = Path(__file__).resolve().parent
TRACKERS = ("pll", "robust")


def design(dev: Device, out: Path) -> Path:
    from resotrack.design import design_for
    from resotrack.synthesis import write_record
    from resotrack.verification import DesignTarget

    rec = design_for(DesignTarget(dev, dev.sample_period, dev.omega_window), duration=10.0)
    return write_record(rec, out / "controller.json")


def ramps(dev: Device) -> dict:
    lo, hi = dev.temperature_range
    rate = dev.max_temp_rate
    return {"up": thermal.through([lo, hi], hold_s=30.0, rate=rate, name=f"{lo:g} -> {hi:g} °C at {rate:g} °C/s"),
            "down": thermal.through([hi, lo], hold_s=30.0, rate=rate, name=f"{hi:g} -> {lo:g} °C at {rate:g} °C/s")}


def fault_conditions(dev: Device) -> dict:
    """benches/faults.py's two conditions for the device: its reference temperature held,
    and a ramp of 10 °C at its max_temp_rate from 30 s."""
    ref, rate = dev.reference_temperature, dev.max_temp_rate
    top = min(ref + 10.0, dev.temperature_range[1])
    ramp = thermal.through([ref, top], start_hold_s=30.0, rate=rate)
    return {f"{ref:g} °C": thermal.constant(ref, 200.0),
            f"ramp {rate:g} °C/s": thermal.Profile(ramp.times_s + (400.0,), ramp.temps_c + (top,), "ramp")}


def u_peak_from(res, t0: float) -> float:
    keep = res.t >= t0
    return float(np.maximum(np.abs(res.u_min), np.abs(res.u_max))[keep].max())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default=str(HERE / "devices" / "lab12k.toml"))
    ap.add_argument("--controller", default=None, help="a controller record (default: designed now)")
    ap.add_argument("--out", default="out/device-loop")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    dev = Device.load(args.device)
    kpath = Path(args.controller) if args.controller else design(dev, out)
    k = load(kpath)
    hw = dev.half_width
    print(f"device {dev.name}: omega_r {dev.resonance:.2f} rad/s, Q {1 / (2 * dev.damping):.0f}, half-width "
          f"{hw:.4f} rad/s, {dev.sample_rate:g} Hz, window {dev.omega_window[0]:.2f}..{dev.omega_window[1]:.2f} "
          f"rad/s ({(dev.omega_window[1] - dev.omega_window[0]) / hw:.1f} half-widths), floor {dev.noise_floor:g} V; "
          f"controller {kpath}", flush=True)

    def cfg(profile, tracker, mode="adaptive", seed=0, precision="f64", faults=(), duration=None):
        c = scenarios.make_config(tracker=tracker, mode=mode, seed=seed, device=dev, controller=k,
                                  precision=precision, faults=faults, duration_s=duration)
        return dataclasses.replace(c, profile=profile)

    jobs = {}
    for rname, prof in ramps(dev).items():
        for seed in range(args.seeds):
            jobs[("ramp", rname, "oracle", "f64", seed)] = cfg(prof, "paper", "oracle", seed)
            for t in TRACKERS:
                for prec in ("f64", "f32"):
                    if prec == "f32" and seed:
                        continue
                    jobs[("ramp", rname, t, prec, seed)] = cfg(prof, t, seed=seed, precision=prec)
    for cname, prof in fault_conditions(dev).items():
        for f, dur in scenarios.FAULT_CASES:
            for t in TRACKERS:
                for seed in range(args.seeds):
                    jobs[("fault", cname, t, f.kind, seed)] = cfg(prof, t, seed=seed, faults=(f,), duration=dur)
    print(f"{len(jobs)} runs", file=sys.stderr, flush=True)
    with ThreadPoolExecutor(args.jobs) as pool:
        res = dict(zip(jobs, pool.map(lambda c: simulate(c, progress=False), jobs.values())))

    worst = {}

    def note(aim, value, ok):
        """The worst value (larger is worse) of an aim so far, and whether every one met it."""
        v, met = worst.get(aim, (-float("inf"), True))
        worst[aim] = (max(v, value), met and ok)

    peaks_from = cfg(ramps(dev)["up"], "pll").peaks_from_s
    print(f"\n| ramp | tracker | precision | seed | omega_err_peak (half-widths) | u_peak (V) | u_peak / oracle's "
          f"(from peaks_from_s = {peaks_from:.3g} s) | from 30 s | lock_s | saturated_s | warnings |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for key, r in res.items():
        if key[0] != "ramp" or key[2] == "oracle":
            continue
        _, rname, t, prec, seed = key
        o = res[("ramp", rname, "oracle", "f64", seed)]
        m = r.metrics
        ratio4 = m["u_peak"] / o.metrics["u_peak"]
        ratio30 = u_peak_from(r, 30.0) / u_peak_from(o, 30.0)
        err = m["omega_err_peak_half_widths"]
        lock = m["lock_s"]
        print(f"| {rname} | {t} | {prec} | {seed} | {err:.4f} | {m['u_peak']:.4f} | {ratio4:.4f} | {ratio30:.4f} | "
              f"{'never' if lock is None else f'{lock:.2f}'} | {m['saturated_s']:.3f} | {len(m['warnings'])} |")
        note("omega_err_peak <= 0.01 half-widths", err, err <= 0.01)
        note("u_peak <= 1.02 oracle's (from peaks_from_s)", ratio4, ratio4 <= 1.02)
        note("u_peak <= 1.02 oracle's (from 30 s)", ratio30, ratio30 <= 1.02)
        note("lock_s <= 10 s", float("inf") if lock is None else lock, lock is not None and lock <= 10.0)
        note("saturated_s <= 1 s", m["saturated_s"], m["saturated_s"] <= 1.0)
    for rname in ramps(dev):
        o = res[("ramp", rname, "oracle", "f64", 0)].metrics
        print(f"| {rname} | oracle | f64 | 0 | {o['omega_err_peak_half_widths']:.4f} | {o['u_peak']:.4f} | 1 | 1 | "
              f"{o['lock_s']} | {o['saturated_s']:.3f} | {len(o['warnings'])} |")

    print("\n| condition | fault | tracker | worst recovered_s | max abs(omega_ref - omega_r) after (half-widths) |")
    print("|---|---|---|---|---|")
    rows = {}
    for key, r in res.items():
        if key[0] != "fault":
            continue
        _, cname, t, kind, _ = key
        after = r.t >= 40.0
        rows.setdefault((cname, kind, t), []).append(
            (r.metrics["faults"][0]["recovered_s"], float(np.abs(r.omega_ref - r.omega_r)[after].max()) / hw))
    for (cname, kind, t), items in rows.items():
        recs = [i[0] for i in items]
        bad = sum(x is None for x in recs)
        w = float("inf") if bad else max(recs)
        print(f"| {cname} | {kind} | {t} | {f'never ({bad} seeds)' if bad else f'{w:.2f}'} | "
              f"{max(i[1] for i in items):.2f} |")
        note("every fault recovered within 5 s", w, w <= 5.0)

    print("\n| aim | worst measured | met |")
    print("|---|---|---|")
    for aim, (v, ok) in worst.items():
        print(f"| {aim} | {v:.4g} | {'yes' if ok else 'NO'} |")


if __name__ == "__main__":
    main()
