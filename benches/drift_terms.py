"""The trackers' own terms against a trimmed drift (issue 23 §2, docs/drifts.md): short runs at a
constant 30 °C, seed 0, the reference's mean offset from the resonance after 30 s.

    python benches/drift_terms.py delay [--delay 2e-6] [--floors 3e-4,3e-5] [--trackers robust,robust-oe]
    python benches/drift_terms.py feedthrough [--feedthrough -0.01] [--trackers robust,robust-oe]
    python benches/drift_terms.py readout [--trackers robust,robust-oe-b0]

``delay``: each tracker on the paper's device with no delay, with a trimmed delay and its estimator's
delay off (front_end_delay_s = 0), and with it on (the preset's, presets::for_device), at each floor.
``feedthrough``: each tracker without and with the direct term (direct_term) on the clean bench and
with the trimmed feedthrough. ``readout``: the full-cycle profile (3230 s) on the clean bench, the
model's damping and gain read-outs raw and averaged (``simulation.averaged_readout``), their mean
relative error and their read-to-read scatter after 30 s.
"""

import argparse
from dataclasses import replace

import numpy as np

from resotrack.device import Device
from resotrack.noise import NoiseModel
from resotrack.simulation import SimConfig, TrackerSettings, simulate
from resotrack.thermal import constant


def run(dev, tracker, floor, seconds):
    cfg = SimConfig(profile=constant(30.0, seconds), tracker=tracker, device=dev,
                    noise=NoiseModel.for_device(dev, floor), seed=0)
    r = simulate(cfg, progress=False)
    off = (r.omega_ref - r.omega_r)[r.t >= 30.0]
    m = r.metrics
    return (f"mean offset {off.mean():+.4f} rad/s, omega_err_peak {m['omega_err_peak']:.4f}, u_peak {m['u_peak']:.4f}, "
            f"damping_err_peak {m['damping_err_peak']:.3g}, gain_err_peak {m['gain_err_peak']:.3g}")


def readout(name, floor):
    from resotrack.scenarios import standard_profiles
    from resotrack.simulation import averaged_readout, readout_average_s

    dev = Device.paper()
    cfg = SimConfig(profile=standard_profiles()["full-cycle"], tracker=TrackerSettings.preset(name, dev),
                    noise=NoiseModel(floor=floor), seed=0)
    r = simulate(cfg, progress=False)
    late = r.t >= cfg.omega_err_from_s
    out = []
    for what, hat, true in (("damping", r.damping_hat, r.damping), ("gain", r.gain_hat, r.gain)):
        rel = hat[late] / true[late]
        avg = averaged_readout(r.t[late], hat[late], readout_average_s(dev)) / true[late]
        out.append(f"{what}: raw peak {np.nanmax(np.abs(rel - 1)):.4f}, averaged peak {np.max(np.abs(avg - 1)):.4f}, "
                   f"mean {np.nanmean(rel) - 1:+.4f}, scatter {np.nanstd(rel):.4f}")
    return "; ".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", choices=("delay", "feedthrough", "readout"))
    ap.add_argument("--delay", type=float, default=2e-6)
    ap.add_argument("--feedthrough", type=float, default=-0.01)
    ap.add_argument("--floors", default="3e-4")
    ap.add_argument("--trackers", default="robust,robust-oe")
    ap.add_argument("--seconds", type=float, default=60.0)
    a = ap.parse_args(argv)
    for name in a.trackers.split(","):
        for floor in map(float, a.floors.split(",")):
            if a.case == "readout":
                print(f"{name}, floor {floor:g} V, full-cycle: {readout(name, floor)}", flush=True)
                continue
            if a.case == "delay":
                clean = Device.paper()
                dev = Device.paper(delay=a.delay)
                on = TrackerSettings.preset(name, dev)
                cases = [("no delay", clean, TrackerSettings.preset(name, clean)),
                         (f"delay {a.delay:g} s, estimator's delay off", dev, replace(on, front_end_delay_s=0.0)),
                         (f"delay {a.delay:g} s, estimator's delay {on.front_end_delay_s:g} s", dev, on)]
            else:
                dev = Device.paper(feedthrough=a.feedthrough)
                cases = [(f"r {r:g}, direct_term {b}", d, replace(TrackerSettings.preset(name, d), direct_term=b))
                         for r, d in ((0.0, Device.paper()), (a.feedthrough, dev)) for b in (False, True)]
            for label, d, tr in cases:
                print(f"{name}, floor {floor:g} V: {label}: {run(d, tr, floor, a.seconds)}", flush=True)


if __name__ == "__main__":
    main()
