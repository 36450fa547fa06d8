"""The information limit of identify_e2e's recordings: how well a random-walk tracker can follow the drift.

    python benches/information_limit.py [--seconds 20] [--noise V] [--rbs FRACTION] [--resonance RAD_S]
                                        [--q Q] [--rate HZ] [--robust] [--check] [--json FILE]

For the recordings of ``benches/identify_e2e.py`` (``benches/gen_device.py``'s lab
device: the resonance drifting by two half-widths along a half-cosine; the drive
following it or fixed at its start; an RBS of ``--rbs`` times the drive; white noise
of ``--noise`` V rms on x) this computes, at every time after the first 10 s:

1. The Fisher information per sample about omega_r in x, the rest of the model
   (damping, gain, instrumentation pole: the identified ones) known:
   J = [A_u^2 |dG/domega_r (nu)|^2 / 2 + a^2 <|dG/domega_r|^2>] / sigma^2, the first
   term the drive's (amplitude A_u at nu, the drive's frequency), the second the
   RBS's (white, variance a^2: the mean of |dG/domega_r|^2 over the band, which for a
   sharp resonance is |G_r|^2 Ts / (2 xi omega_r), ``rbs_closed_form``).
2. The best a tracker with a random-walk model of omega_r (robust's structure: an
   exponential smoother of gain K in steady state) can do on a ramp of delta rad/s per
   sample: mse(K) = (delta (1 - K) / K)^2 (the lag) + K / (2 - K) / J (the noise),
   minimised over K (about (4 delta^2 J)^(1/3)); its random walk
   q_omega = K^2 / ((1 - K) J) (rad/s)^2 per sample, which goes as walk^(4/3) (walk =
   delta: the presets' q goes as walk^2).

Printed: the bound (the smoother's optimum, rms over t >= 10 s and its worst local
value, in half-widths) with the drive's and the RBS's information, and with the RBS's
alone (the argument docs/identify.md made before), beside the aims (1 % following,
2.5 % fixed; peak >= rms, so an rms bound above an aim makes it infeasible for this
tracker class) and, with ``--robust``, what ``robust`` reaches (identify_e2e run in the
same process on the same recordings). ``--check`` simulates the scalar smoother at the
optimum on y = omega_r + noise of variance 1/J to check the closed form.

This bound is for a first-order (random-walk) tracker; one with a drift-rate state
tracks a ramp without lag and is bounded by the drift's acceleration instead.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy import optimize, signal

sys.path.insert(0, str(Path(__file__).resolve().parent))
import gen_device as gen  # noqa: E402

AIMS = {"follow": 0.01, "fixed": 0.025}
"""identify_e2e's aims: the peak error after 10 s in half-widths."""
FROM_S = 10.0
"""The aims count from this time, s."""
DRIFT_HALF_WIDTHS = 2.0
"""The recordings' drift (gen_device's default for follow/fixed)."""
RBS_SPAN = 400.0
"""Half-widths around the resonance the RBS's mean |dG/domega_r|^2 is integrated over (the rest is 1e-8 of it)."""


def response(dev: gen.LabDevice, nu, omega_r, xi=None):
    """G(j nu) of the lab device with its resonance at omega_r (rad/s) and damping xi (default
    the device's), arrays broadcast."""
    xi = dev.xi if xi is None else xi
    wn = np.asarray(omega_r, dtype=float) / np.sqrt(1.0 - 2.0 * xi ** 2)
    s = 1j * np.asarray(nu, dtype=float)
    return dev.gain / ((s * s / wn ** 2 + 2 * xi * s / wn + 1.0) * (s / dev.extra_pole + 1.0))


def dg_domega(dev: gen.LabDevice, nu, omega_r):
    """dG(j nu)/d omega_r, per rad/s (central difference of 1e-4 half-widths)."""
    h = 1e-4 * dev.half_width
    return (response(dev, nu, omega_r + h) - response(dev, nu, omega_r - h)) / (2 * h)


def dg_dlogxi(dev: gen.LabDevice, nu, omega_r):
    """dG(j nu)/d ln xi (central difference of 1e-4), omega_r held."""
    h = 1e-4
    up, down = (response(dev, nu, omega_r, dev.xi * math.exp(s * h)) for s in (1.0, -1.0))
    return (up - down) / (2 * h)


def fisher(dev: gen.LabDevice, nu, omega_r, rbs_only: bool = False) -> np.ndarray:
    """The per-sample Fisher information of x about (omega_r, ln xi), 2 x 2 (per (rad/s)^2, ...),
    at a drive frequency nu with the resonance at omega_r: the drive's A_u^2 Re(g_i* g_j) / 2 plus
    the RBS's a^2 <Re(g_i* g_j)> over the band, over sigma^2 (g = dG/d(omega_r, ln xi))."""
    a_u = dev.amplitude / abs(dev.response(dev.resonance))
    a = dev.rbs * a_u
    hw = dev.half_width
    grid = omega_r + np.linspace(-RBS_SPAN, RBS_SPAN, 40001) * hw
    gb = [dg_domega(dev, grid, omega_r), dg_dlogxi(dev, grid, omega_r)]
    gd = [dg_domega(dev, nu, omega_r), dg_dlogxi(dev, nu, omega_r)]
    out = np.zeros((2, 2))
    for i in range(2):
        for j in range(2):
            rbs = a * a * np.trapezoid(np.real(np.conj(gb[i]) * gb[j]), grid) / (math.pi / dev.ts)
            drive = 0.0 if rbs_only else a_u ** 2 * float(np.real(np.conj(gd[i]) * gd[j])) / 2
            out[i, j] = (rbs + drive) / dev.noise ** 2
    return out


def rbs_information(dev: gen.LabDevice, omega_r: float) -> float:
    """a^2 <|dG/domega_r|^2> / sigma^2 per sample: a white RBS of amplitude a (V), its
    power spread evenly over (0, pi/Ts) (sampled: the mean over that band)."""
    a = dev.rbs * dev.amplitude / abs(dev.response(dev.resonance))
    hw = dev.half_width
    d = np.linspace(-RBS_SPAN, RBS_SPAN, 400001) * hw
    nu = omega_r + d
    mean = np.trapezoid(np.abs(dg_domega(dev, nu, omega_r)) ** 2, nu) / (math.pi / dev.ts)
    return a * a * mean / dev.noise ** 2


def rbs_closed_form(dev: gen.LabDevice) -> float:
    """The same, for a sharp resonance: a^2 |G_r|^2 Ts / (2 xi omega_r) / sigma^2."""
    a = dev.rbs * dev.amplitude / abs(dev.response(dev.resonance))
    g = abs(dev.response(dev.resonance))
    return a * a * g * g * dev.ts / (2 * dev.half_width) / dev.noise ** 2


def smoother_optimum(delta: float, J: float):
    """The steady-state exponential smoother's best gain on a ramp of ``delta`` rad/s per sample
    seen through white noise of variance 1/J: (rms error rad/s, lag rad/s, K, q_omega)."""
    def mse(logk):
        k = math.exp(logk)
        return (delta * (1 - k) / k) ** 2 + k / (2 - k) / J

    r = optimize.minimize_scalar(mse, bounds=(math.log(1e-15), math.log(0.999)), method="bounded",
                                 options=dict(xatol=1e-10))
    k = math.exp(r.x)
    return math.sqrt(mse(r.x)), delta * (1 - k) / k, k, k * k / ((1 - k) * J)


def bound(kind: str, dev: gen.LabDevice, seconds: float, rbs_only: bool = False, xi_known: bool = True,
          points: int = 41) -> dict:
    """The smoother's optimum along the recording ``kind`` after FROM_S, in half-widths: with the
    damping known (J the Fisher information about omega_r alone) or not (its Schur complement
    J_ww - J_wx^2 / J_xx: xi free at every sample, as robust's walking F lets it be)."""
    hw = dev.half_width
    t = np.linspace(FROM_S, seconds, points)
    omega = gen.drift_profile(t, seconds, DRIFT_HALF_WIDTHS, dev)
    rate = DRIFT_HALF_WIDTHS * hw * 0.5 * (math.pi / seconds) * np.sin(math.pi * t / seconds)
    nu = omega if kind == "follow" else np.full_like(omega, dev.resonance)
    J = []
    for n_, w_ in zip(nu, omega):
        m = fisher(dev, float(n_), float(w_), rbs_only)
        J.append(m[0, 0] if xi_known else m[0, 0] - m[0, 1] ** 2 / m[1, 1])
    J = np.array(J)
    opt = [smoother_optimum(max(r * dev.ts, 1e-300), j) for r, j in zip(rate, J)]
    rms = np.array([o[0] for o in opt])
    i = int(np.argmax(rms))
    return dict(rms_half_widths=float(np.sqrt(np.mean(rms ** 2)) / hw), worst_half_widths=float(rms[i] / hw),
                worst_t=float(t[i]), lag_half_widths=float(opt[i][1] / hw), gain=float(opt[i][2]),
                q_omega=float(opt[i][3]), information=float(J[i]))


def q_f(dev: gen.LabDevice, q_omega: float) -> float:
    """The random walk of F's coefficients (estimator's units: over sigma^2, r = 1) that q_omega
    (rad/s)^2 per sample of omega_r makes, its largest coefficient's (the presets' q_f is one for all)."""
    def f(omega_r):
        wn = omega_r / math.sqrt(1 - 2 * dev.xi ** 2)
        lam = -dev.xi * wn + 1j * wn * math.sqrt(1 - dev.xi ** 2)
        p = np.exp(np.array([lam, np.conj(lam), -dev.extra_pole]) * dev.ts)
        return np.real(np.poly(p))[1:]

    h = 1e-4 * dev.half_width
    df = (f(dev.resonance + h) - f(dev.resonance - h)) / (2 * h)
    return float(np.max(df ** 2) * q_omega / dev.noise ** 2)


def check(delta: float, J: float, n: int = 2_000_000, seed: int = 0) -> float:
    """The scalar smoother at the optimum on y = ramp + noise (variance 1/J): its rms error over the
    second half, over the closed form's."""
    rms, _, k, _ = smoother_optimum(delta, J)
    rng = np.random.default_rng(seed)
    w = delta * np.arange(n)
    y = w + rng.standard_normal(n) / math.sqrt(J)
    est = signal.lfilter([k], [1, -(1 - k)], y, zi=[(1 - k) * (w[0] - delta * (1 - k) / k)])[0]
    e = (est - w)[n // 2:]
    return float(np.sqrt(np.mean(e ** 2)) / rms)


def effective_noise(dev: gen.LabDevice, seconds: float) -> float:
    """robust's equation error's variance over sigma^2 for this device (as identify_e2e derives its
    presets from the truth's model): the mean of |L F|^2 over (0, pi), L the prefilter, F the
    model's denominator. The presets' q and P(0) are in units of sigma^2; the recursion's r = 1
    stands for this."""
    import resotrack
    from resotrack.device import Device

    hw, w = dev.half_width, dev.resonance
    d = Device(sample_rate=dev.rate, resonance=w, damping=dev.xi, gain=dev.gain, extra_pole=dev.extra_pole,
               window=(w - 25 * hw, w + 25 * hw), drift_rate=0.5 * math.pi * DRIFT_HALF_WIDTHS * hw / seconds,
               drive_amplitude=dev.amplitude, u_limit=1.0, noise_floor=dev.noise, reference_temperature=None,
               temp_coeff=None, temperature_range=None, max_temp_rate=None)
    sos = resotrack.TrackerSettings.preset("robust", d).prefilter_sections(d.sample_period)
    th = d.theta()
    nu = np.linspace(0.0, math.pi, 2_000_001)
    z = np.exp(-1j * nu)
    lf = 1 + th[3] * z + th[4] * z ** 2 + th[5] * z ** 3
    for b0, b1, b2, a1, a2 in sos:
        lf = lf * (b0 + b1 * z + b2 * z * z) / (1 + a1 * z + a2 * z * z)
    return float(np.trapezoid(np.abs(lf) ** 2, nu) / math.pi)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    lab = gen.LabDevice()
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--noise", type=float, default=lab.noise, help=f"V rms ({lab.noise:g})")
    p.add_argument("--rbs", type=float, default=lab.rbs, help=f"fraction of the drive ({lab.rbs:g})")
    p.add_argument("--resonance", type=float, default=lab.resonance, help="rad/s")
    p.add_argument("--q", type=float, default=lab.q)
    p.add_argument("--rate", type=float, default=lab.rate, help="Hz")
    p.add_argument("--robust", action="store_true", help="run identify_e2e on the same recordings beside")
    p.add_argument("--check", action="store_true", help="simulate the scalar smoother at the optimum")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    dev = gen.LabDevice(noise=a.noise, rbs=a.rbs, resonance=a.resonance, q=a.q, rate=a.rate)
    hw = dev.half_width
    print(f"device: {dev.resonance:.2f} rad/s, Q {dev.q:g}, {dev.rate:g} Hz, half-width {hw:.4g} rad/s; floor "
          f"{dev.noise:g} V, RBS {dev.rbs:g} of the drive; drift {DRIFT_HALF_WIDTHS:g} half-widths over "
          f"{a.seconds:g} s (fastest {0.5 * math.pi * DRIFT_HALF_WIDTHS * hw / a.seconds:.3g} rad/s per s)")
    jr, jc = rbs_information(dev, dev.resonance), rbs_closed_form(dev)
    print(f"RBS information per sample about omega_r: {jr:.4g} per (rad/s)^2 (closed form {jc:.4g}, "
          f"ratio {jr / jc:.4f})")
    r_eff = effective_noise(dev, a.seconds)
    print(f"robust's equation error (prefilter L, model F): variance {r_eff:.3g} sigma^2")
    robust = {}
    if a.robust:
        import identify_e2e

        with tempfile.TemporaryDirectory() as d:
            out = Path(d) / "e2e.json"
            identify_e2e.main(["--seconds", str(a.seconds), "--noise", str(a.noise), "--rbs", str(a.rbs),
                               "--resonance", str(a.resonance), "--q", str(a.q), "--rate", str(a.rate),
                               "--json", str(out)])
            e2e = json.loads(out.read_text())
            robust = e2e["runs"]
            print(f"robust's q_f (the presets' rule): {e2e['settings']['drift_f']:.3g}")
    result = dict(device=dict(resonance=dev.resonance, q=dev.q, rate=dev.rate, noise=dev.noise, rbs=dev.rbs,
                              half_width=hw), seconds=a.seconds, rbs_information=jr, equation_error_variance=r_eff,
                  runs={})
    cases = (("drive + RBS, xi known", dict()), ("drive + RBS, xi free", dict(xi_known=False)),
             ("RBS alone, xi free", dict(rbs_only=True, xi_known=False)))
    for kind in ("follow", "fixed"):
        row = dict(aim=AIMS[kind], bounds={})
        print(f"{kind} (aim: peak within {AIMS[kind]:.1%} of the half-width after {FROM_S:g} s):")
        for label, kw in cases:
            b = bound(kind, dev, a.seconds, **kw)
            b["q_f"] = q_f(dev, b["q_omega"]) / r_eff
            row["bounds"][label] = b
            verdict = "the aim is below it: infeasible" if b["rms_half_widths"] > AIMS[kind] else "the aim is above it"
            print(f"  bound, {label:<22}: rms {b['rms_half_widths']:.3%} (worst {b['worst_half_widths']:.3%} at "
                  f"{b['worst_t']:.1f} s; its q_f {b['q_f']:.3g} in robust's units): {verdict}")
        if kind in robust:
            r = robust[kind]
            row["robust"] = r
            full = row["bounds"]["drive + RBS, xi free"]["rms_half_widths"]
            print(f"  robust: peak {r['peak_half_widths']:.3%}, rms {r['rms'] / hw:.3%} "
                  f"({r['rms'] / hw / full:.3g} times the drive + RBS, xi free bound's rms)")
        if a.check:
            worst_rate = 0.5 * math.pi * DRIFT_HALF_WIDTHS * hw / a.seconds
            row["check_ratio"] = check(worst_rate * dev.ts, row["bounds"]["RBS alone, xi free"]["information"])
            print(f"  the scalar smoother simulated at the optimum (RBS alone): rms {row['check_ratio']:.3f} times "
                  f"the closed form")
        result["runs"][kind] = row
    if a.json:
        Path(a.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
