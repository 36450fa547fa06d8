"""Recordings of a drive mode resotrack has never seen, written with numpy and scipy only.

    python benches/gen_device.py KIND OUT.npz [--seconds S] [--seed N] [--resonance RAD_S] [--q Q]
                                 [--rate HZ] [--drift HALF_WIDTHS] [--noise V] [...]

KIND is what a lab records:

``follow``
    The drive follows the resonance (a lab's own PLL): u = A cos(phi(t)) with
    phi' = omega_r(t), plus an RBS; the resonance drifts by ``--drift`` half-widths.
``fixed``
    The drive stays at the resonance of the recording's start, the resonance drifts.
``sweep``
    A slow linear swept sine from ``--span`` half-widths below to ``--span`` above the
    resonance (or ``--sweep FROM TO`` half-widths off it), plus the RBS; no drift by
    default (what a lab identifies from).
``still``
    ``follow`` without drift: one frequency, at the resonance (the notes' "steady locked
    drive", not informative).

This file owns its device model and its simulation; it imports nothing of resotrack
(not the plant, the noise, the simulation), so that a test of ``resotrack identify``
or ``resotrack track`` on its output is a test against an independent implementation.

The device is eq. (1)'s G(s) = k / ((s^2/wn^2 + 2 xi s/wn + 1)(s/kf + 1)), held at
the sample rate by a zero-order hold: u[t] is applied from sample t to t+1 and x[t]
is measured at sample t (resotrack's recording convention). G(s) is split into its
three first-order modes (partial fractions: the complex pole pair and the real pole
-kf); the exact ZOH of each mode is s[t+1] = p[t] s[t] + beta[t] u[t], with
p = exp(lambda ts) and beta = r (p - 1) / lambda taken at the resonance of sample t.
For a constant resonance this is the exact ZOH of G(s); with a drifting one it is the
frozen-time model. The recursion is solved in blocks by a cumulative sum (no Python
loop per sample): about 0.1 s per million samples.

The drive's amplitude A puts x at about ``--amplitude`` V at resonance
(|G(j omega_r)| A = amplitude; the hold's sinc lowers it by (omega_r ts)^2 / 24, 0.7 %
at 15 kHz and 250 kHz); the RBS is +-``--rbs`` times the drive's amplitude, a new random sign
every sample; white measurement noise of ``--noise`` V rms is added to x. The
recording starts with the oscillation settled (``--settle`` time constants
1/(xi omega_r) are simulated first and discarded), as a lab records a running device.

The .npz holds ``u``, ``x`` (V), ``ts`` (s) and the truth: ``truth_t`` (s) and
``truth_omega_r`` (rad/s) every ``truth_every`` samples, ``truth_xi``, ``truth_k``
(V/V), ``truth_kf`` (rad/s), ``truth_omega_n0`` (rad/s, at the start), plus
``kind``, ``seed`` and the drive frequency ``drive_omega`` at the truth's times.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

KINDS = ("follow", "fixed", "sweep", "still")
BLOCK = 1 << 15
"""Samples per block of the cumulative-sum recursion (the decay over a block stays near 1)."""


@dataclass(frozen=True)
class LabDevice:
    """A drive mode and how the lab records it (SI units).

    Attributes
    ----------
    resonance : omega_r at the recording's start, rad/s.
    q : quality factor 1 / (2 xi).
    gain : static gain k, V/V.
    extra_pole : instrumentation pole k_f, rad/s.
    rate : sample rate, Hz.
    amplitude : x's amplitude at resonance, V.
    rbs : the RBS's amplitude as a fraction of the drive's.
    noise : white measurement noise on x, V rms.
    """

    resonance: float = 2 * math.pi * 15_000.0
    q: float = 30_000.0
    gain: float = 2.0e-4
    extra_pole: float = 3.0e5
    rate: float = 250_000.0
    amplitude: float = 0.5
    rbs: float = 0.05
    noise: float = 1.0e-3

    @property
    def xi(self) -> float:
        return 1.0 / (2.0 * self.q)

    @property
    def half_width(self) -> float:
        """xi omega_r, rad/s."""
        return self.xi * self.resonance

    @property
    def ts(self) -> float:
        return 1.0 / self.rate

    def response(self, omega: float) -> complex:
        """G(j omega) at the start's resonance."""
        wn = self.resonance / math.sqrt(1.0 - 2.0 * self.xi ** 2)
        s = 1j * omega
        return self.gain / ((s * s / wn ** 2 + 2 * self.xi * s / wn + 1.0) * (s / self.extra_pole + 1.0))


def modes(wn, xi, k, kf):
    """Poles and residues of G(s) (arrays over samples): (lam_c, r_c) of the upper pole, (lam_r, r_r) of -kf."""
    wn = np.asarray(wn, dtype=float)
    wd = wn * np.sqrt(1.0 - xi * xi)
    lam = -xi * wn + 1j * wd
    num = k * wn * wn * kf
    r_c = num / ((lam - np.conj(lam)) * (lam + kf))
    lam_r = -kf
    r_r = num / ((lam_r - lam) * (lam_r - np.conj(lam)))
    return lam, r_c, lam_r, r_r


def zoh_response(u, wn, xi, k, kf, ts, state=None):
    """x[t] of the ZOH-held G(s) driven by u, with wn per sample (rad/s); returns (x, state).

    ``state`` is (s_c, s_r): the complex mode's and the real mode's state before u[0]
    (zeros when None). x[t] = 2 Re s_c[t] + s_r[t] depends on u up to t - 1.
    """
    n = len(u)
    wn = np.broadcast_to(np.asarray(wn, dtype=float), (n,))
    s_c, s_r = (0j, 0.0) if state is None else state
    x = np.empty(n)
    lam_r = -kf
    p_r = math.exp(lam_r * ts)
    for a in range(0, n, BLOCK):
        b = min(n, a + BLOCK)
        lam, r_c, _, r_r = modes(wn[a:b], xi, k, kf)
        logp = lam * ts  # log of p = exp(lambda ts)
        beta = r_c * np.expm1(logp) / lam
        # s[t] = P[t] (s[a] + sum_{m<t} beta_m u_m / P[m+1]),  P[t] = prod_{j<t} p_j (P[a] = 1)
        # the phase summed relative to the block's first pole: no rounding grows with the block's length
        L = np.concatenate(([0j], logp[0] * np.arange(1, b - a + 1) + np.cumsum(logp - logp[0])))
        terms = beta * u[a:b] * np.exp(-L[1:])
        acc = np.concatenate(([0j], np.cumsum(terms)))
        sc = np.exp(L) * (s_c + acc)  # states at samples a .. b
        # the real pole is constant (its residue follows wn): a first-order filter
        beta_r = np.real(r_r) * math.expm1(lam_r * ts) / lam_r
        sr = np.empty(b - a + 1)
        sr[0] = s_r
        sr[1:], _ = signal.lfilter([1.0], [1.0, -p_r], beta_r * u[a:b], zi=[p_r * s_r])
        x[a:b] = 2.0 * sc[:-1].real + sr[:-1]
        s_c, s_r = sc[-1], sr[-1]
    return x, (s_c, s_r)


def steady_state(amp, omega, n0, wn, xi, k, kf, ts):
    """The modes' states (s_c, s_r) at sample n0 in the steady state of u[n] = amp cos(omega n ts)."""
    lam, r_c, lam_r, r_r = modes(wn, xi, k, kf)
    lam, r_c, r_r = complex(lam), complex(r_c), float(np.real(r_r))
    e = np.exp(1j * omega * ts)
    out = []
    for lm, r in ((lam, r_c), (lam_r, r_r)):
        p = np.exp(lm * ts)
        beta = r * np.expm1(lm * ts) / lm
        # s[n] = c e^{j omega n ts} + c' e^{-j omega n ts}, c = beta amp / 2 / (e^{j omega ts} - p)
        s = beta * amp / 2 * (e ** n0 / (e - p) + e ** (-n0) / (1 / e - p))
        out.append(s)
    return complex(out[0]), float(np.real(out[1]))


@dataclass
class Recording:
    u: np.ndarray
    x: np.ndarray
    ts: float
    truth: dict = field(default_factory=dict)


def drift_profile(t, duration, drift_half_widths, dev: LabDevice):
    """omega_r(t), rad/s: a smooth (half-cosine) drift of ``drift_half_widths`` half-widths over the recording."""
    return dev.resonance + drift_half_widths * dev.half_width * 0.5 * (1.0 - np.cos(np.pi * t / duration))


def generate(kind: str, seconds: float, dev: LabDevice = LabDevice(), seed: int = 0, drift: float | None = None,
             span: float = 10.0, settle: float = 3.0, truth_every: int = 1000,
             sweep: tuple | None = None) -> Recording:
    """One recording of ``dev``.

    Parameters
    ----------
    kind : "follow", "fixed", "sweep" or "still".
    seconds : length of the recording, s.
    dev : the device and the lab's settings.
    seed : seeds the RBS and the measurement noise.
    drift : the resonance's drift over the recording, half-widths (default 2 for
        follow/fixed, 0 for sweep/still).
    span : sweep only: from ``span`` half-widths below to ``span`` above the resonance.
    sweep : sweep only: (from, to) in half-widths from the resonance instead of +-span.
    settle : time constants 1/(xi omega_r) simulated before the recording starts.
    truth_every : samples between the truth's samples.
    """
    if kind not in KINDS:
        raise ValueError(f"kind: one of {', '.join(KINDS)}, got {kind!r}")
    if drift is None:
        drift = 2.0 if kind in ("follow", "fixed") else 0.0
    ts = dev.ts
    n = int(round(seconds / ts))
    rng = np.random.default_rng(seed)
    t = np.arange(n) * ts
    omega_r = drift_profile(t, seconds, drift, dev)
    wn = omega_r / math.sqrt(1.0 - 2.0 * dev.xi ** 2)
    hw = dev.half_width
    drive_amp = dev.amplitude / abs(dev.response(dev.resonance))
    if kind in ("follow", "still"):
        w_drive = omega_r
    elif kind == "fixed":
        w_drive = np.full(n, dev.resonance)
    else:  # sweep
        a, b = (-span, span) if sweep is None else sweep
        w_drive = dev.resonance + hw * (a + (b - a) * t / seconds)
    phase = np.concatenate(([0.0], np.cumsum(w_drive[:-1]) * ts))
    # before t = 0: the steady state of the drive at its first frequency, then ``settle``
    # time constants of that drive plus the RBS (the RBS's response builds up)
    n_pre = int(round(settle / hw / ts))
    w0 = float(w_drive[0])
    t_pre = (np.arange(n_pre) - n_pre) * ts
    rbs = dev.rbs * drive_amp
    u_pre = drive_amp * np.cos(w0 * t_pre) + rbs * rng.choice([-1.0, 1.0], n_pre)
    u = drive_amp * np.cos(phase) + rbs * rng.choice([-1.0, 1.0], n)
    state0 = steady_state(drive_amp, w0, -n_pre, wn[0], dev.xi, dev.gain, dev.extra_pole, ts)
    _, state = zoh_response(u_pre, wn[0], dev.xi, dev.gain, dev.extra_pole, ts, state0)
    clean, _ = zoh_response(u, wn, dev.xi, dev.gain, dev.extra_pole, ts, state)
    x = clean + dev.noise * rng.standard_normal(n)
    idx = np.arange(0, n, truth_every)
    truth = dict(truth_t=t[idx], truth_omega_r=omega_r[idx], truth_xi=dev.xi, truth_k=dev.gain,
                 truth_kf=dev.extra_pole, truth_omega_n0=float(wn[0]), drive_omega=w_drive[idx],
                 kind=kind, seed=seed, truth_noise=dev.noise)
    return Recording(u=u, x=x, ts=ts, truth=truth)


def save(rec: Recording, path) -> None:
    """Writes ``u``, ``x``, ``ts`` and the truth to an uncompressed .npz."""
    np.savez(path, u=rec.u, x=rec.x, ts=np.float64(rec.ts), **rec.truth)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("kind", choices=KINDS)
    p.add_argument("out", metavar="OUT.npz")
    d = LabDevice()
    p.add_argument("--seconds", type=float, default=40.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resonance", type=float, default=d.resonance, help=f"rad/s ({d.resonance:.2f})")
    p.add_argument("--q", type=float, default=d.q)
    p.add_argument("--gain", type=float, default=d.gain)
    p.add_argument("--extra-pole", type=float, default=d.extra_pole)
    p.add_argument("--rate", type=float, default=d.rate, help="Hz")
    p.add_argument("--amplitude", type=float, default=d.amplitude, help="x at resonance, V")
    p.add_argument("--rbs", type=float, default=d.rbs, help="fraction of the drive")
    p.add_argument("--noise", type=float, default=d.noise, help="V rms")
    p.add_argument("--drift", type=float, default=None, help="half-widths over the recording")
    p.add_argument("--span", type=float, default=10.0, help="sweep: half-widths each side")
    p.add_argument("--sweep", type=float, nargs=2, default=None, metavar=("FROM", "TO"),
                   help="sweep: from FROM to TO half-widths off the resonance (instead of --span)")
    a = p.parse_args(argv)
    dev = LabDevice(resonance=a.resonance, q=a.q, gain=a.gain, extra_pole=a.extra_pole, rate=a.rate,
                    amplitude=a.amplitude, rbs=a.rbs, noise=a.noise)
    rec = generate(a.kind, a.seconds, dev, seed=a.seed, drift=a.drift, span=a.span,
                   sweep=None if a.sweep is None else tuple(a.sweep))
    save(rec, a.out)
    print(f"{a.out}: {a.kind}, {len(rec.u)} samples at {a.rate:g} Hz, resonance {dev.resonance:.3f} rad/s, "
          f"xi {dev.xi:.4g} (half-width {dev.half_width:.4g} rad/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
