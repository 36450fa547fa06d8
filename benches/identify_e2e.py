"""End to end on a device resotrack has never seen: identify from a sweep, then track (issue 21's aims).

    python benches/identify_e2e.py [--seconds 40] [--seed 0] [--tracker robust] [--json FILE]

The lab (benches/gen_device.py, 15 kHz, Q 30000, 250 kHz) records a 30 s sweep
(+-10 half-widths, no drift) and identifies its device from it
(``resotrack.identify``), then records 40 s with the resonance drifting by two
half-widths: once with the drive following the resonance, once at a fixed
frequency. The tracker runs on both with the identified device (its model theta
at the recording's rate, its resonance as the start; ``resotrack.Tracking``,
observing a foreign drive) and its omega_hat is compared with the truth at every
read-out after the first 10 s. Aims: the peak error within 1 % of the half-width
(xi omega_r) with the drive following, within 2.5 % with the fixed drive.
"""

from __future__ import annotations

import argparse
import json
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
    a = p.parse_args(argv)
    dev = gen.LabDevice()
    sweep = gen.generate("sweep", 30.0, dev, seed=a.seed + 100)
    model = ident.identify(sweep.u, sweep.x, sweep.ts)
    hw = dev.half_width
    print(f"identified: resonance {model.resonance:.4f} rad/s (truth {dev.resonance:.4f}, "
          f"{(model.resonance - dev.resonance) / hw:+.2e} half-widths), damping {model.damping:.5g} "
          f"({model.damping / dev.xi - 1:+.3%}), gain {model.gain:.5g}, extra pole {model.extra_pole:.5g} rad/s")
    device = model.to_device()
    out = dict(model=model.summary(), runs={})
    for kind in ("follow", "fixed"):
        rec = gen.generate(kind, a.seconds, dev, seed=a.seed)
        tr = resotrack.Tracking(a.tracker, ts=rec.ts, device=device, theta0=model.theta)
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
