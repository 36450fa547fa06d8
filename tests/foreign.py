"""Recordings of a drive mode resotrack has never seen, made without resotrack's simulation.

``foreign_recording`` integrates eq. (1)'s structure (a mass-spring-damper and the
instrumentation pole) exactly for a zero-order-hold input, mode by mode (numpy's
eigendecomposition and scipy.signal.lfilter), at a sample rate and resonance of the
caller's choice, with the resonance drifting linearly, a drive that either follows
the resonance or stays at a fixed frequency, a small RBS and a white read-out
floor. Seeded, so every test is deterministic. Used by tests/test_foreign.py and
benches/foreign.py (the default tracker for a foreign drive).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter


@dataclass(frozen=True)
class ForeignDevice:
    """A drive mode: resonance omega_r (rad/s) at the start, damping xi, gain k (V/V),
    instrumentation pole kf (rad/s), sample rate (Hz)."""

    resonance: float = 2 * np.pi * 15_000.0  # 94247.78 rad/s
    damping: float = 2.5e-5                  # Q = 20000
    gain: float = 1.0e-4
    extra_pole: float = 2.0e6
    rate: float = 250_000.0

    @property
    def ts(self) -> float:
        return 1.0 / self.rate

    @property
    def half_width(self) -> float:
        """xi omega_r, rad/s."""
        return self.damping * self.resonance

    def omega_n(self, omega_r):
        return omega_r / np.sqrt(1.0 - 2.0 * self.damping ** 2)

    def resotrack_device(self):
        """The same drive mode as resotrack.device.Device (resonance, damping, gain, pole, sample rate)."""
        from resotrack.device import Device

        return Device(damping=self.damping, resonance=self.resonance, gain=self.gain, extra_pole=self.extra_pole,
                      sample_rate=self.rate)


def _matrices(dev: ForeignDevice, omega_r: float):
    wn = dev.omega_n(omega_r)
    # states: position q, velocity q', instrument output y; x = y
    a = np.array([[0.0, 1.0, 0.0],
                  [-wn * wn, -2.0 * dev.damping * wn, 0.0],
                  [dev.extra_pole, 0.0, -dev.extra_pole]])
    b = np.array([0.0, dev.gain * wn * wn, 0.0])
    return a, b


def foreign_recording(dev: ForeignDevice = ForeignDevice(), seconds: float = 1.0, *, drift_half_widths: float = 0.0,
                      follow: bool = True, detune_half_widths: float = 0.0, drive_amplitude: float | None = None,
                      rbs: float = 0.02, noise: float = 1e-4, seed: int = 0, segment_s: float = 2e-3):
    """u, x (V) and the true resonance at each sample (rad/s).

    Parameters
    ----------
    dev : ForeignDevice
    seconds : float
        Length, s.
    drift_half_widths : float
        The resonance moves linearly by this many half-widths over the recording.
    follow : bool
        The drive's frequency follows the true resonance (True) or stays at the
        start's resonance plus ``detune_half_widths`` half-widths (False).
    drive_amplitude : float, optional
        V (default: what gives about 0.5 V of x at resonance).
    rbs : float
        The RBS added to u, V (a new +-rbs level each sample).
    noise : float
        White read-out floor on x, V rms.
    seed : int
    segment_s : float
        The plant is held constant over segments of this length, s (its state carried exactly).
    """
    rng = np.random.default_rng(seed)
    n = int(round(seconds * dev.rate))
    ts = dev.ts
    t = np.arange(n) * ts
    omega_true = dev.resonance + drift_half_widths * dev.half_width * t / max(seconds, ts)
    omega_drive = omega_true if follow else np.full(n, dev.resonance + detune_half_widths * dev.half_width)
    amp = 0.5 * 2.0 * dev.damping / abs(dev.gain) if drive_amplitude is None else drive_amplitude
    phase = np.concatenate([[0.0], np.cumsum(omega_drive[:-1] * ts)])
    u = amp * np.cos(phase) + rbs * rng.choice([-1.0, 1.0], n)
    x = np.empty(n)
    state = np.zeros(3, complex)
    seg = max(1, int(round(segment_s * dev.rate)))
    for s in range(0, n, seg):
        e = min(n, s + seg)
        a, b = _matrices(dev, float(omega_true[(s + e) // 2]))
        lam, v = np.linalg.eig(a)
        vinv = np.linalg.inv(v)
        z0 = vinv @ state
        beta = (vinv @ b) * (np.exp(lam * ts) - 1.0) / lam
        cv = v[2]  # x = y, the third state
        out = np.zeros(e - s)
        z_end = np.empty(3, complex)
        for i in range(3):
            ld = np.exp(lam[i] * ts)
            w, _ = lfilter([beta[i]], [1.0, -ld], u[s:e].astype(complex), zi=[ld * z0[i]])
            z = np.concatenate([[z0[i]], w[:-1]])
            out += np.real(cv[i] * z)
            z_end[i] = w[-1]
        x[s:e] = out
        state = v @ z_end
    x += noise * rng.standard_normal(n)
    return u, x, omega_true
