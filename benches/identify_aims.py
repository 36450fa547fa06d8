"""The aims of `resotrack identify` (issue 21, part 3), measured on benches/gen_device.py's recordings.

    python benches/identify_aims.py [--seeds 3] [--json benches/results/identify_aims.json]

Devices: the lab's (15 kHz, Q 30000, 250 kHz), a second one (60000 rad/s, Q 10000,
100 kHz) and the paper's (eq. (1)'s numbers, 62.5 kHz). Recordings (the notes'
table, /work/shared/notes/identification.md): a sweep +-10 half-widths (30 s), a
sweep from 8.7 to 2 half-widths below the resonance (10 s), one drive frequency at
the resonance (10 s, no drift), the drive following a resonance that drifts by two
half-widths (20 s) and a fixed drive under the same drift (20 s). For each: the
errors of omega_r (half-widths) and xi (relative), the standard deviations the fit
reports, the misfit, and whether identify accepts the data (aims: on a non-drifting
sweep, xi within 3 % and omega_r within a tenth of the half-width; on data that
does not tell, a refusal).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import gen_device as gen  # noqa: E402

from resotrack import identify as ident  # noqa: E402

DEVICES = {
    "lab 15 kHz Q30000 250 kHz": gen.LabDevice(),
    "60000 rad/s Q10000 100 kHz": gen.LabDevice(resonance=60000.0, q=10000.0, rate=100000.0),
    "paper 62.5 kHz": gen.LabDevice(resonance=72788.728864, q=1 / (2 * 5.9e-6), gain=-5.46e-5, extra_pole=5.7e4,
                                    rate=62500.0),
}
CASES = {  # name: (kind, seconds, generate's keywords)
    "sweep +-10 hw": ("sweep", 30.0, {}),
    "sweep -8.7..-2 hw": ("sweep", 10.0, {"sweep": (-8.7, -2.0)}),
    "one frequency": ("still", 10.0, {}),
    "follow, drift 2 hw": ("follow", 20.0, {}),
    "fixed, drift 2 hw": ("fixed", 20.0, {}),
}


def run(dev_name, case, seed):
    dev = DEVICES[dev_name]
    kind, seconds, kw = CASES[case]
    rec = gen.generate(kind, seconds, dev, seed=seed, **kw)
    t0 = time.perf_counter()
    refused = None
    try:
        m = ident.identify(rec.u, rec.x, rec.ts)
    except ident.IdentificationError as e:
        m, refused = e.model, str(e)
    wall = time.perf_counter() - t0
    w0 = float(rec.truth["truth_omega_r"][0])
    hw = dev.xi * w0
    row = dict(device=dev_name, case=case, seed=seed, seconds=seconds, rate=dev.rate, samples=len(rec.u),
               accepted=refused is None, refused=refused, wall_s=wall)
    if m is not None:
        row.update(omega_err_hw=(m.resonance - w0) / hw, xi_err=m.damping / dev.xi - 1,
                   sd_omega_hw=m.sd_resonance / hw, sd_xi=m.sd_damping / m.damping, misfit=m.misfit,
                   k_err=m.gain / dev.gain - 1, kf_err=m.extra_pole / dev.extra_pole - 1,
                   variance_explained=m.variance_explained)
    return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    rows = []
    print(f"{'device':<28}{'case':<20}{'seed':>4}{'omega err (hw)':>16}{'xi err':>10}{'sd omega (hw)':>15}"
          f"{'sd xi':>9}{'misfit':>9}  verdict")
    for d in DEVICES:
        for c in CASES:
            for s in range(a.seeds):
                r = run(d, c, s)
                rows.append(r)
                f = lambda k, fmt: (fmt.format(r[k]) if k in r and math.isfinite(r[k]) else "-")
                verdict = "accepted" if r["accepted"] else "refused: " + r["refused"].split(":")[0]
                print(f"{d:<28}{c:<20}{s:>4}{f('omega_err_hw', '{:+.2e}'):>16}{f('xi_err', '{:+.2%}'):>10}"
                      f"{f('sd_omega_hw', '{:.2e}'):>15}{f('sd_xi', '{:.2%}'):>9}{f('misfit', '{:.3g}'):>9}  {verdict}",
                      flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
