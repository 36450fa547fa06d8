"""What robust's RBS amplitude buys and costs on a device (issue 22, docs/device-loop.md
"robust's RBS"): robust along a short ramp with the RBS set by hand, its frequency error and
u_peak against the oracle loop's on the same profile and seed.

    python benches/rbs_amplitude.py [--device benches/devices/lab12k.toml --controller K.json]
                                    [--amplitudes 0.001,0.005,0.02] [--seed 0]

The profile: 10 s at the reference temperature minus 5 °C, a ramp of 10 °C at the device's
max_temp_rate, 10 s held; omega_err_peak (half-widths) and u_peak both from 10 s. Without
--amplitudes: 0.001, 0.0025, 0.005, 0.01, 0.02 V and the preset's own.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from resotrack import scenarios, thermal
from resotrack.controller import load
from resotrack.device import NOMINAL_DEVICE, Device
from resotrack.simulation import simulate


def u_peak_from(res, t0: float) -> float:
    keep = res.t >= t0
    return float(np.maximum(np.abs(res.u_min), np.abs(res.u_max))[keep].max())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default=None)
    ap.add_argument("--controller", default=None)
    ap.add_argument("--amplitudes", default=None, help="V, comma-separated")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    dev = Device.load(a.device) if a.device else NOMINAL_DEVICE
    kw = {} if a.device is None else dict(device=dev, controller=load(a.controller) if a.controller else None)
    t0 = dev.reference_temperature - 5.0
    prof = thermal.through([t0, t0 + 10.0], start_hold_s=10.0, rate=dev.max_temp_rate, hold_s=10.0)
    oracle = simulate(dataclasses.replace(scenarios.make_config(tracker="paper", mode="oracle", seed=a.seed, **kw),
                                          profile=prof), progress=False)
    base = scenarios.make_config(tracker="robust", seed=a.seed, omega_err_from_s=10.0, **kw)
    own = base.tracker.excitation_amplitude
    amps = [float(v) for v in a.amplitudes.split(",")] if a.amplitudes else [0.001, 0.0025, 0.005, 0.01, 0.02, own]
    print(f"{dev.name}: robust's preset RBS {own:.4g} V; {prof.name or 'ramp'}, seed {a.seed}")
    print("| RBS (V) | omega_err_peak (half-widths) | u_peak / oracle's |")
    print("|---|---|---|")
    for amp in amps:
        c = dataclasses.replace(base, profile=prof,
                                tracker=dataclasses.replace(base.tracker, excitation_amplitude=amp))
        r = simulate(c, progress=False)
        print(f"| {amp:.4g} | {r.metrics['omega_err_peak_half_widths']:.4f} | "
              f"{u_peak_from(r, 10.0) / u_peak_from(oracle, 10.0):.4f} |", flush=True)


if __name__ == "__main__":
    main()
