"""The nominal model from a recording: a prediction-error fit of eq. (6)'s third-order model.

This module owns ``resotrack identify``'s method: ``identify(u, x, ts)`` fits the
zero-order hold of eq. (1),

    G(s) = k / ((s^2/wn^2 + 2 xi s/wn + 1) (s/kf + 1)),

at the recording's sampling time to recorded u and x (open- or closed-loop data,
u[t] held from sample t to t+1, x[t] measured at t), and returns an
``IdentifiedModel``: resonance, damping, gain, instrumentation pole, theta at the
recording's rate, the variance explained, the standard deviations of the resonance
and the damping from the fit's covariance, the data's rate and length.

Method (``/work/shared/notes/identification.md``: the equation-error fit is biased
by the noise and the output-error criterion has local minima a few half-widths
apart):

1. The output-error criterion in the frequency domain, on the DFT bins where x's
   energy stands out of its noise floor (the data's band). For a discrete LTI model
   B/A the DFT over N samples obeys X_k = (B U_k + T_k) / A exactly, T a polynomial
   of degree 2 with real coefficients (the initial and final states); with white
   measurement noise the bins' errors are white, so the band-limited criterion is the
   output error of the band-passed signals (Parseval), without the start-up
   transient a settled recording does not have.
2. A coarse grid over (omega_n, xi) of the second-order resonator, the numerator and
   T solved linearly at each grid point (variable projection): the global minimum.
3. The instrumentation pole: a scan of kf with the third-order ZOH model, k and T
   solved linearly.
4. ``scipy.optimize.least_squares`` on the third-order output error from there
   (omega_n, log xi, log kf; k and T projected out), and the covariance
   s^2 (J^T J)^-1 of the reduced problem: the standard deviations of omega_r and xi.
5. The variance explained, 1 - var(x - x_hat) / var(x), in the time domain on the
   whole recording (x_hat the model's response to u plus its free response from the
   initial state fitted linearly, plus an offset).

Refusals are ``IdentificationError`` (a ``ValueError``), one line each: no energy
near any resonance, a fit that does not converge, a resonance at the edge of the
data's band or of the search, data not informative enough (standard deviations
above ``MAX_SD_RESONANCE`` half-widths or ``MAX_SD_DAMPING`` of the damping; the
numbers are in the message and on the exception's ``model``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Optional

import numpy as np

__all__ = ["IdentificationError", "IdentifiedModel", "identify", "identify_recording", "open_for_identify",
           "empirical_response", "plot_bode",
           "MAX_SD_RESONANCE", "MAX_SD_DAMPING"]

MAX_SD_RESONANCE = 0.03
"""Largest standard deviation of omega_r accepted, in half-widths (xi omega_r): a tenth of
the half-width is the identification's aim, so at most a third of it as one sigma."""
MAX_SD_DAMPING = 0.01
"""Largest relative standard deviation of xi accepted: 3 % is the aim, one sigma a third of it."""
FLOOR_FACTOR = 10.0
"""The data's band: the bins around x's spectral peak whose smoothed power exceeds this many
times the median (the noise floor) ..."""
BAND_DEPTH = 1e-5
"""... and exceeds this fraction of the peak (50 dB below it): the band where the drive put its energy."""
PEAK_MIN = 100.0
"""Least ratio of x's smoothed spectral peak to its median for a resonance to be looked for."""
XI_RANGE = (1e-7, 2e-2)
"""The damping ratios searched (Q from 25 to 5e6)."""
MAX_BINS = 3000
"""Most DFT bins fitted (a wider band is thinned evenly: every bin's equation is exact)."""
GRID_BINS = 300
"""Most DFT bins in the coarse search (thinned evenly from the fitted ones)."""
GRID_POINTS = 250
"""Most resonances per damping in the coarse search (then a finer search around the best)."""
MAX_MISFIT = 2.0
"""Largest residual power in the data's band, in noise floors, for the covariance to be trusted."""
MIN_SAMPLES = 1000
THERMAL_LAW = ("reference_temperature", "temp_coeff", "temperature_range", "max_temp_rate")
"""The device's thermal-law keys: a recording tells none of them."""


class IdentificationError(ValueError):
    """A recording the nominal model cannot be identified from (one line; ``model`` holds a fit if one was made)."""

    def __init__(self, message: str, model: Optional["IdentifiedModel"] = None):
        super().__init__(message)
        self.model = model


@dataclass(frozen=True)
class IdentifiedModel:
    """eq. (1)'s model identified from a recording.

    Attributes
    ----------
    resonance : float
        omega_r = omega_n sqrt(1 - 2 xi^2), rad/s.
    damping : float
        xi, dimensionless.
    gain : float
        k, V/V.
    extra_pole : float
        k_f, rad/s.
    theta : tuple of 6 floats
        eq. (6)'s (b1, b2, b3, f1, f2, f3), the model's ZOH at ``ts``.
    ts : float
        The recording's sampling time, s.
    samples : int
        The recording's length, samples.
    variance_explained : float
        1 - var(x - x_hat) / var(x) over the whole recording (time domain).
    sd_resonance : float
        Standard deviation of omega_r from the fit's covariance, rad/s.
    sd_damping : float
        Standard deviation of xi from the fit's covariance.
    band : (float, float)
        The data's band, rad/s: where x's energy stands out of its noise floor.
    noise_rms : float
        rms of x - x_hat, V.
    misfit : float
        The residual's power in the data's band over the noise floor's (about 1 for a
        model the data does not contradict).
    sd_theta : tuple of 6 floats
        Standard deviations of ``theta``'s coefficients from the fit's covariance
        (dimensionless, as theta): how well the starting model is known (the device
        file's ``model_theta_sd``, from which the trackers' P(0) is derived).
    """

    resonance: float
    damping: float
    gain: float
    extra_pole: float
    theta: tuple
    ts: float
    samples: int
    variance_explained: float
    sd_resonance: float
    sd_damping: float
    band: tuple
    noise_rms: float
    misfit: float
    sd_theta: tuple

    @property
    def natural_frequency(self) -> float:
        """omega_n, rad/s."""
        return self.resonance / math.sqrt(1.0 - 2.0 * self.damping ** 2)

    @property
    def half_width(self) -> float:
        """xi omega_r, rad/s."""
        return self.damping * self.resonance

    @property
    def sample_rate(self) -> float:
        """1 / ts, Hz."""
        return 1.0 / self.ts

    @property
    def duration(self) -> float:
        """samples * ts, s."""
        return self.samples * self.ts

    def plant(self):
        """The model as a ``resotrack.plant.DriveMass``."""
        from .plant import DriveMass

        return DriveMass(xi=self.damping, omega_n=self.natural_frequency, k=self.gain, kf=self.extra_pole)

    def frequency_response(self, omega) -> np.ndarray:
        """The identified discrete model's G(e^{j omega ts}) at ``omega`` (rad/s)."""
        zi = np.exp(-1j * np.asarray(omega, dtype=float) * self.ts)
        b, f = np.asarray(self.theta[:3]), np.asarray(self.theta[3:])
        return (b[0] * zi + b[1] * zi ** 2 + b[2] * zi ** 3) / (1 + f[0] * zi + f[1] * zi ** 2 + f[2] * zi ** 3)

    def summary(self) -> dict:
        """The fit as plain numbers (for JSON)."""
        d = asdict(self)
        d.update(theta=list(self.theta), band=list(self.band), sd_theta=list(self.sd_theta), half_width=self.half_width,
                 natural_frequency=self.natural_frequency, sample_rate=self.sample_rate, duration=self.duration,
                 sd_resonance_half_widths=self.sd_resonance / self.half_width,
                 sd_damping_relative=self.sd_damping / self.damping)
        return d

    def device_fields(self) -> dict:
        """What the recording tells of the device, as ``resotrack.device.Device`` keys."""
        return dict(resonance=self.resonance, damping=self.damping, gain=self.gain, extra_pole=self.extra_pole,
                    sample_rate=self.sample_rate, model_theta=tuple(self.theta), model_theta_sd=tuple(self.sd_theta))

    def to_device(self, **more):
        """The ``resotrack.device.Device`` of this model; ``more`` gives what a recording cannot tell.

        A recording tells the resonance at its temperature, the damping, the gain, the
        instrumentation pole, the rate, theta and the noise floor (``noise_rms``, unless
        ``noise_floor`` is given); how far and how fast the resonance moves (``window``
        and ``drift_rate``, or the thermal law: ``reference_temperature``, ``temp_coeff``,
        ``temperature_range``, ``max_temp_rate``), the drive's amplitude
        (``drive_amplitude``, V) and the actuator's limit (``u_limit``, V) are the user's
        to give: each is required, none is taken from the paper's device.

        Raises
        ------
        ValueError
            A key the device does not have, or one of those missing (named).
        """
        from .device import Device

        known = {f.name for f in fields(Device)}
        unknown = sorted(set(more) - known)
        if unknown:
            raise ValueError(f"{unknown[0]}: not a device key (known: {', '.join(sorted(known))})")
        motion = ("window", "drift_rate") if ("window" in more or "drift_rate" in more
                                              or not set(THERMAL_LAW) & set(more)) else THERMAL_LAW
        for k in (*motion, "drive_amplitude", "u_limit"):
            if more.get(k) is None:
                raise ValueError(f"{k}: required (a recording cannot tell it; the paper's is not assumed)")
        kw = {k: v for k, v in self.device_fields().items() if k in known}
        kw["noise_floor"] = self.noise_rms
        if motion != THERMAL_LAW:
            # the window and drift rate describe the motion: no thermal law is known (none defaulted)
            kw.update({k: None for k in THERMAL_LAW if k in known})
        kw.update(more)
        return Device(**kw)


# ------------------------------------------------------------------ checks


def _signal(name: str, a) -> np.ndarray:
    """A recorded signal as a finite 1-D float64 array (``resotrack.models._vector``, the one check,
    with its signal messages)."""
    from .models import SIGNAL_MESSAGES, _vector

    return _vector(name, a, SIGNAL_MESSAGES)


def _check(u, x, ts):
    u, x = _signal("u", u), _signal("x", x)
    if len(u) != len(x):
        raise ValueError(f"u, x: differ in length ({len(u)} and {len(x)})")
    if len(u) < MIN_SAMPLES:
        raise ValueError(f"u, x: {len(u)} samples, at least {MIN_SAMPLES} needed")
    if isinstance(ts, bool) or not isinstance(ts, (int, float, np.floating)) or not (math.isfinite(ts) and ts > 0):
        raise ValueError(f"ts: must be a positive sampling time in s, got {ts!r}")
    if not np.any(u != u[0]):
        raise IdentificationError("u: constant; the drive carries no information")
    return u, x, float(ts)


# ------------------------------------------------------------------ the models in the frequency domain


def _resonator(wn, xi, ts):
    """(a1, a2) of the ZOH resonator's denominator 1 + a1 z^-1 + a2 z^-2 (arrays)."""
    r = np.exp(-xi * wn * ts)
    return -2.0 * r * np.cos(wn * np.sqrt(1.0 - xi * xi) * ts), r * r


def _theta(wn, xi, k, kf, ts) -> np.ndarray:
    """eq. (6)'s theta of the ZOH of G(s) at ts (resotrack.plant's ZOH, the one source)."""
    from .plant import DriveMass

    return np.asarray(DriveMass(xi=float(xi), omega_n=float(wn), k=float(k), kf=float(kf)).theta(ts))


class _Band:
    """The DFT bins fitted: z^-1, U, X on them."""

    def __init__(self, u, x, ts):
        n = len(u)
        self.n = n
        U, X = np.fft.rfft(u), np.fft.rfft(x)
        omega = 2 * np.pi * np.fft.rfftfreq(n, ts)
        nyq = np.pi / ts
        valid = (omega > 0.002 * nyq) & (omega < 0.995 * nyq)
        m = max(1, n // 20000)  # smoothing: about 10^4 bins across the Nyquist band
        px = np.convolve(np.abs(X) ** 2, np.ones(2 * m + 1) / (2 * m + 1), mode="same")
        pv = np.where(valid, px, 0.0)
        floor = float(np.median(px[valid]))
        kpk = int(np.argmax(pv))
        self.peak_ratio = float(pv[kpk] / floor) if floor > 0 else math.inf
        # white noise: |X_k|^2 is exponential with mean sigma^2 N, its median ln 2 times that
        self.noise_power = float(np.median((np.abs(X) ** 2)[valid])) / math.log(2.0)
        self.peak_omega = float(omega[kpk])
        lo = hi = kpk
        level = max(FLOOR_FACTOR * floor, BAND_DEPTH * pv[kpk])
        while lo > 0 and valid[lo - 1] and pv[lo - 1] > level:
            lo -= 1
        while hi < len(pv) - 1 and valid[hi + 1] and pv[hi + 1] > level:
            hi += 1
        self.band = (float(omega[lo]), float(omega[hi]))
        # fit a margin of half the band's width (at least 20 bins) each side
        pad = max(20, (hi - lo) // 2)
        a, b = max(1, lo - pad), min(len(omega) - 2, hi + pad)
        idx = np.arange(a, b + 1)
        if len(idx) > MAX_BINS:
            idx = idx[np.linspace(0, len(idx) - 1, MAX_BINS).round().astype(int)]
        self.idx = idx
        self.omega = omega[idx]
        self.zi = np.exp(-1j * self.omega * ts)
        self.U, self.X = U[idx], X[idx]
        self.fit_range = (float(self.omega[0]), float(self.omega[-1]))
        self.dw = 2 * np.pi / (n * ts)


def _grid(band: _Band, ts):
    """The coarse search: the (omega_n, xi) of the second-order resonator with the least output error.

    For every damping of a geometric grid (factor 2), resonances across the fitted bins
    (steps of half the half-width, at most ``GRID_POINTS``), then a finer search around
    the five best; the numerator (b1, b2) and the transient (t0, t1) solved linearly.
    """
    sel = np.arange(len(band.zi))
    if len(sel) > GRID_BINS:
        sel = sel[np.linspace(0, len(sel) - 1, GRID_BINS).round().astype(int)]
    zi, U, X = band.zi[sel], band.U[sel], band.X[sel]
    # columns w_i / A: z^-1 U, z^-2 U (the numerator), 1, z^-1 (the transient)
    W = np.stack([zi * U, zi * zi * U, np.ones_like(zi), zi])
    W = W / np.sqrt(np.mean(np.abs(W) ** 2, axis=1))[:, None]
    WW16 = np.real(np.conj(W)[:, None, :] * W[None, :, :]).reshape(16, -1)
    WX = np.conj(W) * X
    xx = float(np.sum(np.abs(X) ** 2))

    def costs(wn, xi):
        a1, a2 = _resonator(wn[:, None], xi[:, None], ts)
        A = 1.0 + a1 * zi + a2 * zi * zi
        g2 = 1.0 / (A.real ** 2 + A.imag ** 2)  # |1/A|^2
        G = (WW16 @ g2.T).T.reshape(len(wn), 4, 4)
        h = np.real((WX @ (A * g2).T).T)  # conj(1/A) = A |1/A|^2
        out = np.full(len(wn), np.inf)
        for c in range(0, len(wn), 200):
            s_ = slice(c, c + 200)
            try:
                sol = np.linalg.solve(G[s_], h[s_][..., None])[..., 0]
            except np.linalg.LinAlgError:
                continue
            out[s_] = xx - np.einsum("wi,wi->w", h[s_], sol)
        return out

    lo, hi = band.fit_range
    wns, xis = [], []
    levels = np.geomspace(*XI_RANGE, int(round(np.log2(XI_RANGE[1] / XI_RANGE[0]))) + 1)
    for xi in levels:
        step = max(0.5 * xi * band.peak_omega, (hi - lo) / GRID_POINTS)
        w = np.arange(lo, hi + step, step)
        wns.append(w)
        xis.append(np.full(len(w), xi))
    wn, xi = np.concatenate(wns), np.concatenate(xis)
    cost = costs(wn, xi)
    best = (math.inf, None, None)
    for j in np.argsort(cost)[:5]:
        if not np.isfinite(cost[j]):
            continue
        step = max(0.5 * xi[j] * band.peak_omega, (hi - lo) / GRID_POINTS)
        w2 = wn[j] + step * np.linspace(-2, 2, 41)
        x2 = np.clip(xi[j] * 2.0 ** np.linspace(-1, 1, 9), *XI_RANGE)
        W2, X2 = (a.ravel() for a in np.meshgrid(w2, x2))
        c2 = costs(W2, X2)
        k = int(np.argmin(c2))
        if c2[k] < best[0]:
            best = (float(c2[k]), float(W2[k]), float(X2[k]))
    return best


def _projected(band: _Band, ts):
    """The third-order output error with k and T projected out: residual(wn, xi, kf) -> (r, k, t)."""
    zi, U, X = band.zi, band.U, band.X
    Z = np.stack([np.ones_like(zi), zi, zi * zi])  # the transient's columns (times 1/A)

    y = np.concatenate([X.real, X.imag])

    def columns(wn, xi, kf):
        """The linear problem's columns at (wn, xi, kf): k's (B U / A) and T's (z^-i / A), (2M, 4)."""
        th = _theta(wn, xi, 1.0, kf, ts)
        B = th[0] * zi + th[1] * zi ** 2 + th[2] * zi ** 3
        A = 1.0 + th[3] * zi + th[4] * zi ** 2 + th[5] * zi ** 3
        cols = np.vstack([B * U, Z]) / A  # (4, M)
        return np.hstack([cols.real, cols.imag]).T, th

    def solve(wn, xi, kf):
        M, th = columns(wn, xi, kf)
        sc = np.sqrt(np.sum(M * M, axis=0))
        sc[sc == 0] = 1.0
        c, *_ = np.linalg.lstsq(M / sc, y, rcond=None)
        c = c / sc
        return y - M @ c, c, th

    solve.columns = columns
    return solve


THETA_STEP = 1e-4
"""The central differences' step of the theta covariance, in each parameter's own scale (a
half-width for omega_n, relative for xi, kf and k)."""


def _theta_covariance(solve, unpack, p, c, s2, ts) -> np.ndarray:
    """Cov(theta) (6 x 6) of the fit at the reduced parameters ``p`` and the linear ones ``c``.

    The full problem's Jacobian over (p, k, T) (p = (omega_n offset in half-widths, log xi,
    log kf); k and T enter linearly, so their columns are the problem's own) gives
    Cov = s^2 (J^T J)^-1; theta = (k b(omega_n, xi, kf), f(omega_n, xi, kf)) is mapped through
    its Jacobian G (central differences over p, exact in k): Cov(theta) = G Cov[:4, :4] G^T.
    """
    def mc(q):
        return solve.columns(*unpack(q))[0] @ c

    n = len(p)
    cols = []
    for i in range(n):
        d = np.zeros(n)
        d[i] = THETA_STEP
        cols.append(-(mc(p + d) - mc(p - d)) / (2 * THETA_STEP))
    M, _ = solve.columns(*unpack(p))
    J = np.column_stack(cols + [-M])
    sc = np.sqrt(np.sum(J * J, axis=0))
    sc[sc == 0] = 1.0
    Js = J / sc
    cov = s2 * np.linalg.pinv(Js.T @ Js) / np.outer(sc, sc)

    def th(q):
        wn, xi, kf = unpack(q)
        return _theta(wn, xi, 1.0, kf, ts)

    gain = np.r_[c[0], c[0], c[0], 1.0, 1.0, 1.0]  # theta = (k b, f): B scales with k, F does not
    G = np.zeros((6, n + 1))
    for i in range(n):
        d = np.zeros(n)
        d[i] = THETA_STEP
        G[:, i] = (th(p + d) - th(p - d)) / (2 * THETA_STEP) * gain
    G[:3, n] = th(p)[:3]  # d theta / d k: B at unit gain
    return G @ cov[:n + 1, :n + 1] @ G.T


def _time_domain(u, x, theta):
    """x_hat (forced response + the free response from a fitted initial state + an offset) and its residual."""
    from scipy import signal

    b = np.r_[0.0, theta[:3]]
    a = np.r_[1.0, theta[3:]]
    xf = signal.lfilter(b, a, u)
    n = len(u)
    imp = np.zeros(n)
    imp[0] = 1.0
    h = signal.lfilter([1.0], a, imp)
    cols = [h, np.r_[0.0, h[:-1]], np.r_[0.0, 0.0, h[:-2]], np.ones(n)]
    r0 = x - xf
    G = np.array([[c1 @ c2 for c2 in cols] for c1 in cols])
    g = np.array([c @ r0 for c in cols])
    c, *_ = np.linalg.lstsq(G, g, rcond=None)
    xh = xf + sum(ci * col for ci, col in zip(c, cols))
    return xh, x - xh


def identify(u, x, ts, *, max_sd_resonance: float = MAX_SD_RESONANCE, max_sd_damping: float = MAX_SD_DAMPING,
             check_information: bool = True) -> IdentifiedModel:
    """Identify eq. (1)'s model (its ZOH at ``ts``) from recorded u and x.

    Parameters
    ----------
    u, x : array_like
        The drive applied (held from sample t to t+1) and the motion measured, V, 1-D,
        same length (at least ``MIN_SAMPLES``).
    ts : float
        Sampling time, s (the recording's: never assumed).
    max_sd_resonance : float
        Largest standard deviation of omega_r accepted, in half-widths.
    max_sd_damping : float
        Largest relative standard deviation of xi accepted.
    check_information : bool
        False returns the fit of data that is not informative enough instead of
        refusing it (the standard deviations say how little it tells).

    Returns
    -------
    IdentifiedModel

    Raises
    ------
    ValueError
        u, x or ts malformed (the message names the field).
    IdentificationError
        No energy near any resonance, a fit that does not converge, a resonance at the
        edge of the data's band or the search, data not informative enough.
    """
    from scipy import optimize

    u, x, ts = _check(u, x, ts)
    band = _Band(u, x, ts)
    if band.peak_ratio < PEAK_MIN:
        raise IdentificationError(
            f"no energy near any resonance: x's spectral peak ({band.peak_omega:.2f} rad/s) is "
            f"{band.peak_ratio:.3g} times its median, at least {PEAK_MIN:g} needed")
    cost, wn0, xi0 = _grid(band, ts)
    if wn0 is None:
        raise IdentificationError("the coarse search found no model (singular at every grid point)")
    if xi0 <= XI_RANGE[0] * 1.2 or xi0 >= XI_RANGE[1] / 1.2:
        raise IdentificationError(f"not informative enough: the best damping is at the edge of the search "
                                  f"({xi0:.3g}, searched {XI_RANGE[0]:g}..{XI_RANGE[1]:g}): the data resolves no "
                                  f"resonance (one that drifted during the recording, or none)")
    solve = _projected(band, ts)
    # the instrumentation pole: the best of a scan (k and T linear at each)
    kfs = wn0 * np.geomspace(0.03, 100.0, 18)
    kf0 = min(kfs, key=lambda kf: float(np.sum(solve(wn0, xi0, kf)[0] ** 2)))
    hw0 = xi0 * wn0

    def unpack(p):
        return wn0 + p[0] * hw0, xi0 * math.exp(min(p[1], 50.0)), kf0 * math.exp(min(p[2], 50.0))

    bad = np.full(2 * len(band.X), 10.0 * math.sqrt(float(np.mean(np.abs(band.X) ** 2))))

    def resid(p):
        r = solve(*unpack(p))[0]
        return r if np.all(np.isfinite(r)) else bad  # a model with no finite response: far off

    try:
        sol = optimize.least_squares(resid, np.zeros(3), method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12,
                                     gtol=1e-12, max_nfev=200)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise IdentificationError(f"the output-error fit failed ({e})") from None
    if not np.all(np.isfinite(sol.x)):
        raise IdentificationError(f"the output-error fit did not converge ({sol.message}, {sol.nfev} evaluations)")
    wn, xi, kf = unpack(sol.x)
    if not 0 < xi < 1 / math.sqrt(2) or not kf > 0:
        raise IdentificationError(f"the output-error fit left the resonant models (damping {xi:.3g})")
    r, c, _ = solve(wn, xi, kf)
    k = float(c[0])
    theta = _theta(wn, xi, k, kf, ts)
    # covariance of the reduced problem: p = (dwn / hw0, log xi, log kf)
    J = sol.jac
    dof = max(1, len(r) - 3 - 4)
    s2 = float(r @ r) / dof
    try:
        cov = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.full((3, 3), np.inf)
    rr = math.sqrt(1.0 - 2.0 * xi * xi)
    omega_r = wn * rr
    # omega_r = wn sqrt(1 - 2 xi^2): d/dp0 = hw0 rr, d/dp1 = -2 xi^2 wn / rr
    gvec = np.array([hw0 * rr, -2.0 * xi * xi * wn / rr, 0.0])
    ok = np.all(np.isfinite(cov))
    cov_theta = _theta_covariance(solve, unpack, sol.x, c, s2, ts) if ok else np.full((6, 6), np.inf)
    sd_theta = tuple(float(math.sqrt(max(v, 0.0))) for v in np.diag(cov_theta))
    sd_w = float(math.sqrt(max(gvec @ cov @ gvec, 0.0))) if ok else math.inf
    sd_xi = float(xi * math.sqrt(max(cov[1, 1], 0.0))) if ok else math.inf
    # the band's residual against the noise floor: a model the data contradicts (a drifting
    # resonance, another structure) has no covariance to trust
    misfit = float(r @ r) / (len(r) / 2) / band.noise_power if band.noise_power > 0 else math.inf
    xh, e = _time_domain(u, x, theta)
    var_x = float(np.var(x))
    model = IdentifiedModel(resonance=float(omega_r), damping=float(xi), gain=k, extra_pole=float(kf),
                            theta=tuple(float(t) for t in theta), ts=ts, samples=len(u),
                            variance_explained=1.0 - float(np.var(e)) / var_x if var_x > 0 else 0.0,
                            sd_resonance=sd_w, sd_damping=sd_xi, band=band.band,
                            noise_rms=float(np.sqrt(np.mean(e * e))), misfit=misfit, sd_theta=sd_theta)
    hw = model.half_width
    sds = (f"resonance {omega_r:.3f} +- {sd_w:.3g} rad/s ({sd_w / hw:.3g} half-widths, at most "
           f"{max_sd_resonance:g}), damping {xi:.4g} +- {sd_xi / xi:.3g} relative (at most {max_sd_damping:g})")
    uninformative = sd_w > max_sd_resonance * hw or sd_xi > max_sd_damping * xi
    if check_information and misfit > MAX_MISFIT:
        raise IdentificationError(
            f"not informative enough: the model leaves {misfit:.3g} times the noise floor unexplained in the "
            f"data's band (at most {MAX_MISFIT:g}: the resonance moved during the recording, or the model does "
            f"not fit), so its standard deviations ({sds}) cannot be trusted", model)
    if check_information and uninformative:
        crawl = "" if sol.status > 0 else f", and the fit was still moving after {sol.nfev} evaluations"
        raise IdentificationError(f"not informative enough: {sds}{crawl}; record a slow sweep across the resonance",
                                  model)
    if sol.status <= 0:
        raise IdentificationError(f"the output-error fit did not converge ({sol.message}, {sol.nfev} evaluations; "
                                  f"{sds})", model)
    lo, hi = band.band
    if not lo + hw <= omega_r <= hi - hw:
        raise IdentificationError(
            f"the resonance {omega_r:.3f} rad/s is at the edge of the data's band {lo:.3f}..{hi:.3f} rad/s "
            f"(half-width {hw:.3g} rad/s): the data does not reach across it", model)
    return model


def open_for_identify(path, rate: Optional[float] = None, scale: Optional[float] = None):
    """The recording at ``path`` and its sampling time (s), by ``resotrack.recording``'s one rule
    (``sampling_time``): the stored rate, or ``rate`` (Hz) where the file stores none; a
    ``rate`` that contradicts the stored one, or none at all, is refused.
    """
    from .recording import open_recording, sampling_time

    rec = open_recording(path, scale=scale)
    if rate is not None and (isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate > 0
                             or not math.isfinite(rate)):
        raise ValueError(f"rate: must be a finite sample rate > 0 Hz, got {rate!r}")
    return rec, sampling_time(rec, None if rate is None else 1.0 / rate)


def identify_recording(path, rate: Optional[float] = None, **kw) -> IdentifiedModel:
    """``identify`` on a recording file (``resotrack.recording``'s reader).

    Parameters
    ----------
    path : str or os.PathLike
        The recording.
    rate : float, optional
        Its sample rate, Hz, when the file stores none (.npy, .csv); a rate that
        contradicts the stored one is refused.
    **kw
        Passed to ``identify``.
    """
    rec, ts = open_for_identify(path, rate)
    u, x = rec.read()
    return identify(u, x, ts, **kw)


def empirical_response(u, x, ts, band, segments: int = 3):
    """The measured frequency response around ``band`` (rad/s): csd(u, x) / welch(u).

    Returns ``(omega, G)`` (rad/s, complex) at the bins inside ``band``. Segments are as
    long as the data allows (``segments`` of 2 N / (segments + 1) samples, 50 % overlap,
    Hann window): a
    resonance narrower than 2 pi / (segment length) is smeared, as any averaged
    estimate of it is.
    """
    from scipy import signal

    n = len(u)
    nper = max(256, int(2 * n / (segments + 1)))
    fs = 1.0 / ts
    f, puu = signal.welch(u, fs=fs, nperseg=nper)
    _, pux = signal.csd(u, x, fs=fs, nperseg=nper)
    omega = 2 * np.pi * f
    sel = (omega >= band[0]) & (omega <= band[1])
    return omega[sel], pux[sel] / puu[sel]


def plot_bode(model: IdentifiedModel, u, x, path, title: str = ""):
    """The measured frequency response around the resonance with the model's over it (magnitude, phase)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hw = model.half_width
    lo, hi = model.band
    half = min(max(0.5 * (hi - lo), 10 * hw), 40 * hw)
    band = (model.resonance - half, model.resonance + half)
    w, g = empirical_response(u, x, model.ts, band)
    wm = np.linspace(band[0], band[1], 4000)
    gm = model.frequency_response(wm)
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    ref = model.resonance
    a1.plot(w - ref, 20 * np.log10(np.abs(g)), ".", ms=3, label="measured (csd / welch)")
    a1.plot(wm - ref, 20 * np.log10(np.abs(gm)), "-", lw=1.2, label="identified model")
    a1.set_ylabel("|G| (dB)")
    a1.legend(loc="best", fontsize=8)
    a1.grid(alpha=0.3)
    phm = np.unwrap(np.angle(gm))
    # the measured phase drawn next to the model's (its difference wrapped to +-180 deg)
    ph = np.interp(w, wm, phm) + np.angle(g / model.frequency_response(w))
    a2.plot(w - ref, np.degrees(ph), ".", ms=3)
    a2.plot(wm - ref, np.degrees(phm), "-", lw=1.2)
    a2.set_ylabel("phase (deg)")
    a2.set_xlabel(f"omega - {ref:.3f} rad/s (half-width {hw:.3g} rad/s)")
    a2.grid(alpha=0.3)
    a1.set_title(title or f"omega_r {ref:.3f} rad/s, xi {model.damping:.4g}, k {model.gain:.4g}, "
                          f"kf {model.extra_pole:.4g} rad/s", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
