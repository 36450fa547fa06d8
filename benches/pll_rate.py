"""The locked phase loop's rate limit against the acquisition (issue 22's follow-up,
docs/device-loop.md): ``pll`` started cold at a held temperature, its reference's rate
limit set by hand, the frequency error and u after the run.

    python benches/pll_rate.py [--device benches/devices/lab12k.toml --controller K.json]
                               [--temperature C] [--seconds 4] [--rates 7.5,19.3,30,60,0]

Without --device: the paper's device (its shipped K_x) at -10 °C, the bottom of its range.
A rate of 0 is no limit. Prints one Markdown row per rate: |omega_ref - omega_r| at the
end and its largest value over the second half (half-widths), u_max of the last block
(V; the acquisition holds it at a tenth of A_x) and lock_s.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from resotrack import scenarios, thermal
from resotrack.controller import load
from resotrack.device import Device
from resotrack.simulation import simulate


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default=None)
    ap.add_argument("--controller", default=None)
    ap.add_argument("--temperature", type=float, default=None, help="°C (default: the bottom of the range)")
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--rates", default="7.5,19.3,30,60,0", help="rad/s per s, comma-separated (0: none)")
    a = ap.parse_args(argv)
    kw = {}
    if a.device:
        kw = dict(device=Device.load(a.device), controller=load(a.controller) if a.controller else None)
    temp = a.temperature
    if temp is None:
        temp = kw["device"].temperature_range[0] if a.device else -10.0
    print("| rate limit (rad/s per s) | err at end (half-widths) | max err, 2nd half | u_max at end (V) | lock_s |")
    print("|---|---|---|---|---|")
    for r in (float(x) for x in a.rates.split(",")):
        c = scenarios.make_config(tracker="pll", duration_s=a.seconds, omega_err_from_s=1.0, **kw)
        c = dataclasses.replace(c, profile=thermal.constant(temp, a.seconds),
                                tracker=dataclasses.replace(c.tracker, omega_rate_limit=r or None))
        res = simulate(c, progress=False)
        err = np.abs(res.omega_ref - res.omega_r) / res.metrics["half_width_rad_s"]
        print(f"| {r:g} | {err[-1]:.4f} | {err[len(err) // 2:].max():.4f} | {res.u_max[-1]:.4f} | "
              f"{res.metrics['lock_s']} |", flush=True)


if __name__ == "__main__":
    main()
