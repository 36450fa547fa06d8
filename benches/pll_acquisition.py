"""Why ``pll`` circled the resonance at high Q (issue 22, docs/device-loop.md "pll at high Q"):
the acquisition per read-out, the drive loop's lag, and the target phase at the range's ends.

    python benches/pll_acquisition.py [--device benches/devices/lab12k.toml --controller K.json]
                                      [--temperature C] [--seconds 1] [--crossing 1] [--every 1]

Without --device: the paper's device with its shipped K_x at -10 °C. Prints

1. the plant's phase at its own resonance at each end of the range and at the reference
   temperature, against the target pll locks to (the start model's phase at its resonance);
2. the drive loop's lag: the lock-in's phase reading, demodulated over pll's read-out as the
   tracker does, after the reference's frequency steps by one half-width onto the resonance
   (the linear closed loop of plant and controller, no noise), as the share of the final step
   reached after 1, 2, 3, ... read-outs; and the slowest closed-loop poles near the carrier;
3. ``pll`` started cold at the held temperature (``acquisition_crossing`` as given; 1: the
   fixed-step sweep of the presets before 2026-12-16), per read-out: the phase error e (rad),
   the acquisition's state (the reference's level: a tenth of A_x while acquiring),
   omega_ref - omega_r (half-widths) and max |u| (V), demodulated from the loop's own traces.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
from scipy import signal

from resotrack import scenarios, thermal
from resotrack.controller import load, shipped
from resotrack.device import NOMINAL_DEVICE, Device
from resotrack.simulation import build_loop


def response(theta, omega, ts):
    """B/F of the model theta = (b1, b2, b3, f1, f2, f3) at omega (rad/s)."""
    zi = np.exp(-1j * np.asarray(omega) * ts)
    b = ((zi * theta[2] + theta[1]) * zi + theta[0]) * zi
    return b / (((zi * theta[5] + theta[4]) * zi + theta[3]) * zi + 1.0)


def phase_at_resonance(theta, omega0, half_width, ts):
    """(omega at |G|'s peak, phase there) of the model, on a grid of 0.0005 half-widths."""
    w = omega0 + half_width * np.linspace(-5.0, 5.0, 20001)
    g = response(theta, w, ts)
    i = int(np.argmax(np.abs(g)))
    return float(w[i]), float(np.angle(g[i]))


def closed_loop(dev, k, temperature):
    """(numerator x_ref -> x, numerator x_ref -> u, denominator) in z^-1 of the drive loop."""
    num, den = k.tf()
    th = dev.plant_at(float(dev.omega_r_at(temperature))).theta(k.dt)
    b, f = np.r_[0.0, th[:3]], np.r_[1.0, th[3:]]
    nk = np.r_[np.zeros(len(den) - len(num)), num]
    return np.convolve(nk, b), np.convolve(nk, f), np.polyadd(np.convolve(den, f), np.convolve(nk, b))


def lag(dev, k, temperature, period, blocks=8):
    """The share of a frequency step's final phase change the lock-in reads in each read-out after it."""
    ts, wr, hw = k.dt, float(dev.omega_r_at(temperature)), dev.half_width
    tn, un, cd = closed_loop(dev, k, temperature)
    n0 = int(round(1.0 / ts)) // period * period
    w = np.r_[np.full(n0, wr - hw), np.full((blocks + 40) * period + 2, wr)]
    ph = np.concatenate([[0.0], np.cumsum(w[:-1] * ts)])
    xr = np.cos(ph)
    x, u = signal.lfilter(tn, cd, xr), signal.lfilter(un, cd, xr)
    car = np.exp(-1j * ph)
    e = []
    for j in range(-1, blocks + 40):
        a = n0 + j * period
        e.append(np.angle(np.sum(car[a + 1:a + period + 1] * x[a + 1:a + period + 1])
                          / np.sum(car[a:a + period] * u[a:a + period])))
    e = np.unwrap(e)
    return (e[1:blocks + 1] - e[0]) / (e[-1] - e[0])


def slow_poles(dev, k, temperature, n=2):
    """The n slowest closed-loop poles within 2000 rad/s of the carrier: (decay rad/s, offset rad/s)."""
    _, _, cd = closed_loop(dev, k, temperature)
    r = np.roots(cd)
    wr = float(dev.omega_r_at(temperature))
    near = [(-np.log(abs(z)) / k.dt, np.angle(z) / k.dt - wr) for z in r
            if np.angle(z) > 0 and abs(np.angle(z) / k.dt - wr) < 2000]
    return sorted(near)[:n]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default=None)
    ap.add_argument("--controller", default=None)
    ap.add_argument("--temperature", type=float, default=None, help="°C (default: the bottom of the range)")
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--crossing", type=float, default=None, help="acquisition_crossing (default: the preset's)")
    ap.add_argument("--every", type=int, default=1, help="print every n-th read-out")
    a = ap.parse_args(argv)
    dev = Device.load(a.device) if a.device else NOMINAL_DEVICE
    k = load(a.controller) if a.controller else shipped()
    temp = dev.temperature_range[0] if a.temperature is None else a.temperature
    kw = {} if a.device is None else dict(device=dev, controller=k)
    c = scenarios.make_config(tracker="pll", duration_s=a.seconds, omega_err_from_s=0.0, **kw)
    tr = c.tracker if a.crossing is None else dataclasses.replace(c.tracker, acquisition_crossing=a.crossing)
    c = dataclasses.replace(c, profile=thermal.constant(temp, a.seconds), tracker=tr)
    ts, hw = c.ts, dev.half_width
    period = int(round(tr.readout_period_s / ts))

    w0, target = phase_at_resonance(dev.theta(ts), dev.resonance, hw, ts)
    print(f"{dev.name}: half-width {hw:.4f} rad/s, read-out {period} samples ({period * ts * 1e3:.3f} ms), "
          f"acquisition {tr.acquisition_rate:.4g} rad/s per s ({tr.acquisition_rate * period * ts / hw:.3f} "
          f"half-widths per read-out), crossing share {tr.acquisition_crossing:g}")
    print(f"target phase (start model at its resonance {w0:.2f} rad/s): {target:+.5f} rad")
    for t in (dev.temperature_range[0], dev.reference_temperature, dev.temperature_range[1]):
        wr = float(dev.omega_r_at(t))
        _, ph = phase_at_resonance(dev.plant_at(wr).theta(ts), wr, hw, ts)
        share = " ".join(f"{v:.2f}" for v in lag(dev, k, t, period))
        poles = ", ".join(f"{d:.1f} rad/s at {o:+.1f}" for d, o in slow_poles(dev, k, t))
        print(f"  {t:g} °C: plant's phase at resonance {ph:+.5f} rad ({ph - target:+.5f} from the target); "
              f"lock-in's reading after a frequency step, per read-out: {share}; slowest closed-loop poles: {poles}")

    loop = build_loop(c)
    wr = float(dev.omega_r_at(temp))
    _, t_ = loop.run_block(int(round(a.seconds / ts)), wr, traces=True)
    u, x, xr, w = t_["u"], t_["x"], t_["x_ref"], t_["omega_ref"]
    car = np.exp(-1j * np.concatenate([[0.0], np.cumsum(w[:-1] * ts)]))
    print(f"\npll cold at {temp:g} °C ({(dev.resonance - wr) / hw:+.2f} half-widths from the truth at start)")
    print("| t (s) | e (rad) | acquiring | omega_ref - omega_r (half-widths) | max abs(u) (V) |")
    print("|---|---|---|---|---|")
    for j in range(1, len(u) // period):
        lo, hi = (j - 1) * period, j * period
        g = np.sum(car[lo + 1:hi + 1] * x[lo + 1:hi + 1]) / np.sum(car[lo:hi] * u[lo:hi])
        e = (np.angle(g) - target + np.pi) % (2 * np.pi) - np.pi
        level = np.abs(xr[lo:hi]).max() / c.amplitude
        if j % a.every == 0:
            print(f"| {hi * ts:.4f} | {e:+.3f} | {'yes' if level <= tr.acquisition_amplitude + 1e-3 else 'no'} | "
                  f"{(w[hi - 1] - wr) / hw:+.3f} | {np.abs(u[lo:hi]).max():.4f} |")


if __name__ == "__main__":
    main()
