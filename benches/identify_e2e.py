"""End to end on a device resotrack has never seen: identify from a sweep, then track (issue 21's aims).

    python benches/identify_e2e.py [--seconds 40] [--seed 0] [--tracker robust] [--json FILE]
                                   [--noise V] [--rbs FRACTION] [--resonance RAD_S] [--q Q] [--rate HZ]
                                   [--window-half-widths W] [--set KEY=VALUE ...]

The lab (benches/gen_device.py, 15 kHz, Q 30000, 250 kHz) records a 30 s sweep
(+-10 half-widths, no drift) and identifies its device from it
(``resotrack.identify``), then records 40 s with the resonance drifting by two
half-widths: once with the drive following the resonance, once at a fixed
frequency. The tracker runs on both with the identified device (its model theta
at the recording's rate, its resonance as the start; ``resotrack.Tracking``,
observing a foreign drive) and its omega_hat is compared with the truth at every
read-out after the first 10 s. Aims: the peak error within 1 % of the half-width
(xi omega_r) with the drive following, within 2.5 % with the fixed drive.

The device is what ``resotrack identify`` writes: the identified model, its
noise floor (the fit's residual), and what the recording cannot tell, given as
the lab knows it: the window (the identified resonance +- ``--window-half-widths``
half-widths), the fastest drift (the generator's, pi/2 * drift / seconds), the
drive amplitude (x's at resonance) and a 1 V rail. ``--noise``, ``--rbs``,
``--resonance``, ``--q`` and ``--rate`` change the lab's device and recording
(benches/gen_device.py); ``--set KEY=VALUE`` overrides one tracker setting (a float,
or None) after the device's presets, for the measurements of docs/identify.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import gen_device as gen  # noqa: E402

import resotrack  # noqa: E402
from resotrack import identify as ident  # noqa: E402

AIMS = {"follow": 0.01, "fixed": 0.025}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=40.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tracker", default=None, help="default: resotrack's for a foreign drive")
    p.add_argument("--json", default=None)
    lab = gen.LabDevice()
    p.add_argument("--noise", type=float, default=lab.noise, help=f"the read-out floor, V rms ({lab.noise:g})")
    p.add_argument("--rbs", type=float, default=lab.rbs, help=f"the lab's RBS, a fraction of the drive ({lab.rbs:g})")
    p.add_argument("--resonance", type=float, default=lab.resonance, help="rad/s")
    p.add_argument("--q", type=float, default=lab.q)
    p.add_argument("--rate", type=float, default=lab.rate, help="Hz")
    p.add_argument("--window-half-widths", type=float, default=25.0,
                   help="the device file's window: the identified resonance +- this many half-widths (25)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override a tracker setting")
    a = p.parse_args(argv)
    dev = gen.LabDevice(noise=a.noise, rbs=a.rbs, resonance=a.resonance, q=a.q, rate=a.rate)
    sweep = gen.generate("sweep", 30.0, dev, seed=a.seed + 100)
    model = ident.identify(sweep.u, sweep.x, sweep.ts)
    hw = dev.half_width
    print(f"identified: resonance {model.resonance:.4f} rad/s (truth {dev.resonance:.4f}, "
          f"{(model.resonance - dev.resonance) / hw:+.2e} half-widths), damping {model.damping:.5g} "
          f"({model.damping / dev.xi - 1:+.3%}), gain {model.gain:.5g}, extra pole {model.extra_pole:.5g} rad/s")
    drift = 2.0  # half-widths over the recording (gen_device's default for follow/fixed)
    w, mhw = model.resonance, model.half_width
    device = model.to_device(window=(w - a.window_half_widths * mhw, w + a.window_half_widths * mhw),
                             drift_rate=0.5 * math.pi * drift * hw / a.seconds, drive_amplitude=dev.amplitude,
                             u_limit=1.0)
    settings = resotrack.TrackerSettings.preset(a.tracker or resotrack.tracking.FOREIGN_DEFAULT, device)
    for kv in a.set:
        k, v = kv.split("=", 1)
        settings = dataclasses.replace(settings, **{k: None if v == "None" else float(v)})
    print(f"device: noise floor {device.noise_floor:.3g} V, window {device.omega_window[0]:.2f}.."
          f"{device.omega_window[1]:.2f} rad/s, drift rate {device.max_drift_rate:.3g} rad/s per s; "
          f"{settings.name}: P(0) {settings.initial_covariance:.3g}, q_f {settings.drift_f:.3g}")
    out = dict(model=model.summary(), device=dict(noise_floor=device.noise_floor, window=device.omega_window,
                                                   drift_rate=device.max_drift_rate),
               settings=dict(initial_covariance=settings.initial_covariance, drift_f=settings.drift_f,
                             overrides=a.set), runs={})
    for kind in ("follow", "fixed"):
        rec = gen.generate(kind, a.seconds, dev, seed=a.seed)
        tr = resotrack.Tracking(settings, ts=rec.ts, device=device, theta0=model.theta)
        tr.feed(rec.u, rec.x)
        res = tr.result()
        t_truth, w_truth = rec.truth["truth_t"], rec.truth["truth_omega_r"]
        t = np.asarray(res.t)
        used = (np.asarray(res.status) == 0) & (t >= 10.0)
        err = np.asarray(res.omega_hat)[used] - np.interp(t[used], t_truth, w_truth)
        peak = float(np.max(np.abs(err))) if err.size else float("nan")
        rms = float(np.sqrt(np.mean(err ** 2))) if err.size else float("nan")
        ok = peak <= AIMS[kind] * hw
        print(f"{kind:>6}: {tr.settings.name}, {int(used.sum())} of {int((t >= 10).sum())} read-outs after 10 s used, "
              f"peak |omega_hat - omega_r| {peak:.4g} rad/s = {peak / hw:.3%} of the half-width "
              f"(aim {AIMS[kind]:.1%}: {'met' if ok else 'MISSED'}), rms {rms:.3g} rad/s")
        out["runs"][kind] = dict(tracker=tr.settings.name, peak=peak, rms=rms, peak_half_widths=peak / hw,
                                 aim=AIMS[kind], met=bool(ok), readouts_used=int(used.sum()))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
