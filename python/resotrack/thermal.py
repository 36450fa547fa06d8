"""The thermal chamber: temperature profiles T(t) and the resonance they give.

The resonance falls by 1 rad/s per °C from 72788.728864 rad/s at 30 °C
(section II.B); the device must work from -10 to 70 °C at rates up to
0.05 °C/s. A profile is piecewise linear in time (seconds) and temperature
(°C). Profiles outside the range or faster than the rate are allowed but
warned about; malformed CSV files are refused with the line and the reason.
"""

from __future__ import annotations

import csv
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .plant import OMEGA_R_NOMINAL

T_NOMINAL = 30.0
"""Temperature of the nominal model, °C."""
T_MIN, T_MAX = -10.0, 70.0
"""Operating range, °C."""
MAX_RATE = 0.05
"""Largest rate of temperature change the device must tolerate, °C/s."""
SENSITIVITY = -1.0
"""d omega_r / dT, rad/s per °C."""


class ProfileError(ValueError):
    """A temperature profile that cannot be used; the message says where and why."""


class ProfileWarning(UserWarning):
    """A usable profile that leaves the device's specification (range or rate)."""


def omega_r_at(temperature_c, resonance: float = OMEGA_R_NOMINAL, temp_coeff: float = SENSITIVITY,
               reference_temperature: float = T_NOMINAL):
    """Resonance frequency (rad/s) at a temperature (°C): ``resonance`` at
    ``reference_temperature`` (°C, 30) moved by ``temp_coeff`` rad/s per °C (the paper's
    device: 72788.728864 - (T - 30)). The one thermal law; ``resotrack.device.Device``
    passes its own numbers."""
    return resonance + temp_coeff * (np.asarray(temperature_c, dtype=float) - reference_temperature)


@dataclass(frozen=True)
class Profile:
    """A piecewise-linear temperature profile.

    times_s : strictly increasing breakpoints, s (the first one 0).
    temps_c : temperature at each breakpoint, °C. Held constant after the last one.
    name : a label for tables and figures.
    """

    times_s: tuple
    temps_c: tuple
    name: str = "profile"

    def __post_init__(self):
        t = np.asarray(self.times_s, dtype=float)
        T = np.asarray(self.temps_c, dtype=float)
        if t.ndim != 1 or t.shape != T.shape or len(t) == 0:
            raise ProfileError("profile: times_s and temps_c must be 1-D and of equal, nonzero length")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(T))):
            raise ProfileError("profile: times and temperatures must be finite")
        if len(t) > 1 and np.any(np.diff(t) <= 0):
            raise ProfileError("profile: times_s must be strictly increasing")
        if t[0] != 0.0:
            raise ProfileError("profile: the first time must be 0 s")

    @property
    def duration_s(self) -> float:
        """Time of the last breakpoint, s."""
        return float(self.times_s[-1])

    def temperature(self, t_s):
        """Temperature (°C) at time(s) ``t_s`` (s), linear between breakpoints."""
        return np.interp(t_s, self.times_s, self.temps_c)

    def omega_r(self, t_s):
        """True resonance (rad/s) of the paper's device at time(s) ``t_s`` (another
        device: ``Device.omega_r_at(profile.temperature(t_s))``)."""
        return omega_r_at(self.temperature(t_s))

    def max_rate(self) -> float:
        """Largest |dT/dt| of the profile, °C/s."""
        if len(self.times_s) < 2:
            return 0.0
        return float(np.max(np.abs(np.diff(self.temps_c) / np.diff(self.times_s))))

    def check(self, device=None) -> list:
        """Warnings (as strings) for a profile outside the device's specification (its
        ``temperature_range`` and ``max_temp_rate``; default the paper's); also issued."""
        msgs = []
        t_min, t_max = (T_MIN, T_MAX) if device is None or device.temperature_range is None \
            else device.temperature_range
        max_rate = MAX_RATE if device is None or device.max_temp_rate is None else device.max_temp_rate
        lo, hi = min(self.temps_c), max(self.temps_c)
        if lo < t_min or hi > t_max:
            msgs.append(f"profile {self.name!r}: temperature {lo:g}..{hi:g} °C leaves the range {t_min:g}..{t_max:g} °C "
                        "the device and its resonance model are specified for")
        rate = self.max_rate()
        if rate > max_rate * (1 + 1e-9):
            msgs.append(f"profile {self.name!r}: rate {rate:g} °C/s exceeds the specified {max_rate:g} °C/s")
        for m in msgs:
            warnings.warn(m, ProfileWarning, stacklevel=2)
        return msgs


def constant(temperature_c: float = T_NOMINAL, duration_s: float = 70.0) -> Profile:
    """A constant temperature (°C) for ``duration_s`` seconds."""
    return Profile((0.0, float(duration_s)), (float(temperature_c),) * 2, name=f"constant {temperature_c:g} °C")


def through(points, hold_s: float = 0.0, rate: float = MAX_RATE, start_hold_s: float = 30.0, name=None) -> Profile:
    """Ramps through the temperatures ``points`` (°C) at ``rate`` °C/s.

    Holds the first temperature for ``start_hold_s`` seconds and each later one
    for ``hold_s`` seconds.
    """
    if not (rate > 0 and math.isfinite(rate)):
        raise ProfileError("rate: must be finite and > 0 °C/s")
    times, temps = [0.0], [float(points[0])]
    if start_hold_s > 0:
        times.append(start_hold_s)
        temps.append(float(points[0]))
    for T in points[1:]:
        times.append(times[-1] + abs(float(T) - temps[-1]) / rate)
        temps.append(float(T))
        if hold_s > 0:
            times.append(times[-1] + hold_s)
            temps.append(float(T))
    label = name or " -> ".join(f"{p:g}" for p in points) + f" °C at {rate:g} °C/s"
    return Profile(tuple(times), tuple(temps), name=label)


def full_cycle(rate: float = MAX_RATE, hold_s: float = 0.0) -> Profile:
    """The full-range cycle 30 -> 70 -> -10 -> 30 °C at ``rate`` °C/s (3200 s at 0.05 °C/s)."""
    return through([30.0, 70.0, -10.0, 30.0], hold_s=hold_s, rate=rate, name=f"full cycle at {rate:g} °C/s")


def thermal_default() -> Profile:
    """The ``thermal`` scenario's chamber: 30 s at 30 °C, up to 70 °C at 0.05 °C/s, 30 s hold (860 s).

    The hot half of the range at the fastest specified rate: the resonance
    moves 40 rad/s, about 90 half-power bandwidths of the resonator.
    """
    return through([30.0, 70.0], hold_s=30.0, name="30 -> 70 °C at 0.05 °C/s")


def read_csv(path) -> Profile:
    """Reads a profile from a CSV file with the header ``time_s,temperature_c``.

    Raises ProfileError naming the file, the line and what is wrong.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ProfileError(f"{p}: cannot read the profile: {e.strerror or e}") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise ProfileError(f"{p}: line 1: empty file, expected the header 'time_s,temperature_c'")
    header = [h.strip() for h in rows[0]]
    if header != ["time_s", "temperature_c"]:
        raise ProfileError(f"{p}: line 1: header must be 'time_s,temperature_c', got {','.join(header)!r}")
    times, temps = [], []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 2:
            raise ProfileError(f"{p}: line {lineno}: expected 2 fields (time_s, temperature_c), got {len(row)}")
        try:
            t, T = float(row[0]), float(row[1])
        except ValueError:
            raise ProfileError(f"{p}: line {lineno}: not a number: {','.join(row)!r}") from None
        if not (math.isfinite(t) and math.isfinite(T)):
            raise ProfileError(f"{p}: line {lineno}: values must be finite, got {','.join(row)!r}")
        if times and t <= times[-1]:
            raise ProfileError(f"{p}: line {lineno}: time {t:g} s is not after the previous {times[-1]:g} s")
        if not times and t != 0.0:
            raise ProfileError(f"{p}: line {lineno}: the first time must be 0 s, got {t:g}")
        times.append(t)
        temps.append(T)
    if len(times) < 2:
        raise ProfileError(f"{p}: needs at least two data rows after the header")
    return Profile(tuple(times), tuple(temps), name=p.name)
