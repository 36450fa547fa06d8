"""Which tracker observes a foreign drive best: the default of `resotrack track` for a
recording resotrack's loop did not drive (``resotrack.tracking.FOREIGN_DEFAULT``).

    python benches/foreign.py [--seconds 20] [--seeds 3] [--json FILE]

Recordings from tests/foreign.py (scipy.signal, not resotrack's simulation) of two
devices resotrack has never seen: 15 kHz at Q 20000 sampled at 250 kHz, and 30 kHz
at Q 50000 sampled at 100 kHz. The resonance drifts by two half-widths (xi omega_r)
over the recording; the drive either follows it or stays at the start's resonance
plus one half-width; a +-0.02 V RBS and a 1e-4 V rms floor. The tracker is given the
user's nominal model: one half-width above the truth, damping 10 % high. Every
pole-locked preset (the phase locks are refused on a foreign drive) observes each
recording; reported per tracker and drive: the largest |omega_hat - omega_r| over the
used read-outs after the first 10 s (or after half the recording if shorter), in
half-widths, the worst over devices and seeds, and the read-outs used.
"""

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from foreign import ForeignDevice, foreign_recording  # noqa: E402

DEVICES = {
    "15kHz-Q20k-250kHz": ForeignDevice(),
    "30kHz-Q50k-100kHz": ForeignDevice(resonance=2 * np.pi * 30_000.0, damping=1e-5, gain=4e-5, extra_pole=1.5e6,
                                       rate=100_000.0),
}


def main():
    from resotrack import scenarios
    from resotrack.tracking import FOREIGN_DEFAULT, track

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    names = [n for n, t in scenarios.TRACKERS.items() if t.lock == "pole"]
    after = min(10.0, args.seconds / 2)
    worst = {(n, d): 0.0 for n in names for d in ("follow", "fixed")}
    used = {(n, d): [0, 0] for n in names for d in ("follow", "fixed")}
    for dev_name, dev in DEVICES.items():
        nominal = dataclasses.replace(dev.resotrack_device(), resonance=dev.resonance + dev.half_width,
                                      damping=1.1 * dev.damping)
        for drive in ("follow", "fixed"):
            for seed in range(args.seeds):
                u, x, omega = foreign_recording(dev, args.seconds, seed=seed, follow=drive == "follow",
                                                detune_half_widths=1.0, drift_half_widths=2.0)
                for n in names:
                    r = track(u, x, n, ts=dev.ts, device=nominal)
                    ok = (r.status == 0) & (r.t > after)
                    err = np.abs(r.omega_hat[ok] - omega[r.sample[ok]]) / dev.half_width
                    e = float(err.max()) if len(err) else float("inf")
                    worst[n, drive] = max(worst[n, drive], e)
                    used[n, drive][0] += int((r.status == 0).sum())
                    used[n, drive][1] += len(r.status)
            print(f"{dev_name} {drive}: done", file=sys.stderr)
    print(f"largest |omega_hat - omega_r| after {after:g} s, in half-widths (worst of {len(DEVICES)} devices x "
          f"{args.seeds} seeds, {args.seconds:g} s each); read-outs used")
    print(f"{'tracker':<24}{'follow':>12}{'fixed':>12}{'used':>10}")
    rows = {}
    for n in names:
        u_ = used[n, "follow"][0] + used[n, "fixed"][0]
        t_ = used[n, "follow"][1] + used[n, "fixed"][1]
        rows[n] = {"follow": worst[n, "follow"], "fixed": worst[n, "fixed"], "used": u_ / t_ if t_ else 0.0}
        mark = "  (FOREIGN_DEFAULT)" if n == FOREIGN_DEFAULT else ""
        print(f"{n:<24}{worst[n, 'follow']:>12.4f}{worst[n, 'fixed']:>12.4f}{100 * rows[n]['used']:>9.1f}%{mark}")
    best = min(rows, key=lambda n: max(rows[n]["follow"], rows[n]["fixed"]))
    print(f"best: {best} (the larger of its two columns is the smallest)")
    if args.json:
        Path(args.json).write_text(json.dumps({"seconds": args.seconds, "seeds": args.seeds, "after_s": after,
                                               "rows": rows, "best": best}, indent=2) + "\n")


if __name__ == "__main__":
    main()
