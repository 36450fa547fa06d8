"""The measurements of docs/design.md: ``resotrack design``'s checks on the paper's device and on
devices resotrack has not seen (the paper's gain and pole, other resonances, Q and rates).

    python benches/design_devices.py [--duration S]

Each device is synthesised (``resotrack.synthesis.synthesize_controller``) and checked
(``resotrack.verification.verify``, nominal runs of --duration s, default the paper's 70 s)
exactly as ``resotrack design`` does; one row per device, with the shipped K_x checked for
the paper's as the reference. Needs the design extra. About 1-2 min per device on a loaded
2-core machine.
"""

import argparse
import time

from resotrack import synthesis
from resotrack import verification as v
from resotrack.controller import shipped
from resotrack.device import NOMINAL_DEVICE, Device


def window(device, half_widths):
    hw = device.damping * device.resonance * half_widths
    return (device.resonance - hw, device.resonance + hw)


Q30K = Device.paper(damping=1.6667e-5, resonance=94247.78)
Q100K = Device.paper(damping=5e-6, resonance=150000.0)
Q10K = Device.paper(damping=5e-5, resonance=50000.0)
CASES = {
    "paper, 62.5 kHz, 72748..72828": v.PAPER_TARGET,
    "94247.78 rad/s Q 30k, 250 kHz, +-60 hw": v.DesignTarget(Q30K, 1 / 250e3, window(Q30K, 60)),
    "150000 rad/s Q 100k, 500 kHz, +-100 hw": v.DesignTarget(Q100K, 1 / 500e3, window(Q100K, 100)),
    "paper, 250 kHz, 72748..72828": v.DesignTarget(NOMINAL_DEVICE, 1 / 250e3, v.OMEGA_R_INTERVAL),
    "50000 rad/s Q 10k, 100 kHz, +-60 hw": v.DesignTarget(Q10K, 1 / 100e3, window(Q10K, 60)),
}


def row(name, ver, rate, seconds=None):
    r, n = ver["report"], ver["nominal_run"]
    lim = ver["limits"]
    print(f"{name:<40} {'ok' if ver['ok'] else 'FAILED':<6} radius {r['worst_closed_loop_pole_radius']:.6f} "
          f"({(1 - r['worst_closed_loop_pole_radius']) * rate:.0f} 1/s)  |K|min {r['abs_K_min']:.1f} "
          f"(>= {lim['abs_k_min']:.1f})  |S|max {r['abs_S_max']:.5f}  u_peak {n['u_peak']:.4f} V "
          f"(<= {lim['u_max']:.4f})  eps_peak {n['eps_peak']:.4f} V  |K(0)| {r['abs_K_dc']:.4f}"
          + (f"  [{seconds:.0f} s]" if seconds is not None else ""))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=v.RUN_DURATION, help="nominal run length, s (70)")
    args = p.parse_args()
    row("shipped K_x, paper", v.verify(shipped(), duration=args.duration), 1 / v.PAPER_TARGET.ts)
    for name, tgt in CASES.items():
        t0 = time.perf_counter()
        res = synthesis.synthesize_controller(target=tgt)
        ver = v.verify((res["A"], res["B"], res["C"], res["D"]), tgt, duration=args.duration)
        row(name, ver, 1 / tgt.ts, time.perf_counter() - t0)


if __name__ == "__main__":
    main()
