"""Plain NumPy implementations of the paper's equations, written for clarity.

These are the oracles the Rust core is tested against: no speed tricks, one
sample at a time, the equations of the paper in the order the paper gives
them. They are slow (tens of microseconds per sample); use them on short runs.
"""

from __future__ import annotations

import math

import numpy as np


def f_is_stable(f) -> bool:
    """True if all roots of z^3 + f1 z^2 + f2 z + f3 are strictly inside the unit circle."""
    return bool(np.all(np.abs(np.roots(np.r_[1.0, f])) < 1.0))


class OracleRpeOe:
    """RPE for the output-error model G = B/F, eqs. (4)-(7), in plain NumPy.

    theta = (b1..b_nb, f1, f2, f3). Step t takes u(t-1) and x(t):

    - predictor (5)/(6) with theta(t-1):
      xhat(t) = sum_i b_i u(t-i) - sum_i f_i xhat(t-i)
    - gradient (5): psi_b_i(t) = [q^-i u / F](t),  psi_f_i(t) = -[q^-i xhat / F](t)
    - R(t) = lambda R(t-1) + psi psi^T (7), used through P = R^-1 and the
      matrix-inversion lemma: P(t) = (P - P psi psi^T P / (lambda + psi^T P psi)) / lambda
    - theta(t) = theta(t-1) + P(t) psi(t) (x(t) - xhat(t))  (4)
    - if F(theta(t)) is unstable, theta(t) = theta(t-1).
    """

    def __init__(self, theta0, forgetting_factor=0.99998, initial_covariance=100.0, nb=3, *,
                 method="forgetting", noise_variance=1.0, drift_b=0.0, drift_f=0.0, max_trace=None,
                 stability_guard="reject", stability_radius=0.999999, a_posteriori=False, prefilter=None,
                 outlier_gate=None, scale_time=62500.0, sigma0=1e-3, max_step=None, equation_error=False,
                 guard=None, rho=None):
        # guard, rho: the former names of stability_guard, stability_radius (one release)
        if guard is not None or rho is not None:
            from .simulation import renamed_settings

            named = renamed_settings({k: v for k, v in (("guard", guard), ("rho", rho)) if v is not None})
            stability_guard = named.get("stability_guard", stability_guard)
            stability_radius = named.get("stability_radius", stability_radius)
        self.nb = nb
        self.equation_error = equation_error
        self.n = nb + 3
        self.lam = float(forgetting_factor)
        self.p0 = float(initial_covariance)
        self.method = method
        self.r = float(noise_variance)
        self.Q = np.diag(np.r_[np.full(nb, drift_b), np.full(3, drift_f)]) if method == "kalman" else None
        self.max_trace = max_trace
        self.stability_guard = stability_guard
        self.stability_radius = stability_radius
        self.a_posteriori = a_posteriori
        # prefilter: biquad sections (b0, b1, b2, a1, a2), each with its own state for u and for x
        self.prefilter = None if prefilter is None else [np.asarray(sec, dtype=float) for sec in prefilter]
        self.pre_u = [np.zeros(2) for _ in self.prefilter or []]
        self.pre_x = [np.zeros(2) for _ in self.prefilter or []]
        # outlier clip (Huber): eps beyond gate * max(sigma, sigma0) enters clipped to it; sigma^2
        # is a running mean of the clipped eps^2
        self.gate = outlier_gate
        self.scale_time = scale_time
        self.sigma0 = sigma0
        self.sigma2 = sigma0**2
        self.gated = 0
        self.clipped = 0
        self.max_step = max_step
        self.theta0 = np.array(theta0, dtype=float)
        self.theta = self.theta0.copy()
        self.P = self.p0 * np.eye(self.n)
        self.rejected = 0
        self.reset_histories()

    @staticmethod
    def _biquad(c, z, v):
        y = c[0] * v + z[0]
        z[0] = c[1] * v - c[3] * y + z[1]
        z[1] = c[2] * v - c[4] * y
        return y

    def reset_histories(self):
        # Most recent first: u_hist[0] = u(t-1) after the shift, etc.
        self.u_hist = np.zeros(3)
        self.xhat_hist = np.zeros(3)   # xhat(t-1), xhat(t-2), xhat(t-3)
        self.uf_hist = np.zeros(3)     # (u/F)(t-1), (u/F)(t-2), (u/F)(t-3)
        self.xf_hist = np.zeros(3)     # (xhat/F)(t-1), ...

    def reset(self, keep_theta=True, keep_states=False):
        """P = p0 I and the filter states zeroed (theta kept or restored); keep_states=True:
        P alone (theta and the histories kept)."""
        self.P = self.p0 * np.eye(self.n)
        if keep_states:
            if not keep_theta:
                raise ValueError("reset_keep_theta: must be True with keep_states")
            return
        self.reset_histories()
        if not keep_theta:
            self.theta = self.theta0.copy()

    def step(self, u_prev, x, learn=True):
        """One sample; with learn=False the filters run but theta and P stay (a corrupt sample)."""
        if self.prefilter is not None:
            for c, zu, zx in zip(self.prefilter, self.pre_u, self.pre_x):
                u_prev = self._biquad(c, zu, u_prev)
                x = self._biquad(c, zx, x)
        nb = self.nb
        b = self.theta[:nb]
        f = self.theta[nb:]
        # shift u(t-1) into the input history
        self.u_hist = np.r_[u_prev, self.u_hist[:2]]
        xhat = b @ self.u_hist[:nb] - f @ self.xhat_hist
        # 1/F filtering of u and xhat, one new sample each
        uf_new = u_prev - f @ self.uf_hist
        xf_new = self.xhat_hist[0] - f @ self.xf_hist
        self.uf_hist = np.r_[uf_new, self.uf_hist[:2]]
        self.xf_hist = np.r_[xf_new, self.xf_hist[:2]]
        # equation error (ARX): psi = phi, the measured x in xhat_hist
        psi = np.r_[self.u_hist[:nb], -self.xhat_hist] if self.equation_error else np.r_[self.uf_hist[:nb], -self.xf_hist]
        eps = x - xhat
        if not learn:
            self.gated += 1
            self.xhat_hist = np.r_[x if self.equation_error else xhat, self.xhat_hist[:2]]
            return xhat
        if self.gate is not None:
            lim2 = self.gate**2 * max(self.sigma2, self.sigma0**2)
            if eps**2 > lim2:
                self.clipped += 1
                eps_in = math.copysign(math.sqrt(lim2), eps)
            else:
                eps_in = eps
            self.sigma2 += (min(eps**2, lim2) - self.sigma2) / self.scale_time
        else:
            eps_in = eps
        Ppsi = self.P @ psi
        if self.method == "kalman":
            # random-walk model theta(t) = theta(t-1) + w, cov(w) = Q; measurement noise variance r
            denom = self.r + psi @ Ppsi
            gain = Ppsi / denom
            P_new = self.P - np.outer(Ppsi, Ppsi) / denom + self.Q
        else:
            # eq. (7) through the matrix-inversion lemma
            denom = self.lam + psi @ Ppsi
            P_new = (self.P - np.outer(Ppsi, Ppsi) / denom) / self.lam
            gain = P_new @ psi if self.max_trace is None else Ppsi / denom   # eq. (4): P(t) psi(t)
        if self.max_trace is not None and np.trace(P_new) > self.max_trace:
            P_new = P_new * (self.max_trace / np.trace(P_new))
        delta = gain * eps_in
        if self.max_step is not None and np.abs(delta[nb:]).max() > self.max_step:
            delta = delta * (self.max_step / np.abs(delta[nb:]).max())   # bound the step of the f coefficients
        theta_new = self.theta + delta
        self.P = P_new
        if f_is_stable(theta_new[nb:]):
            self.theta = theta_new
        else:
            self.rejected += 1
            if self.stability_guard == "project":
                roots = np.roots(np.r_[1.0, theta_new[nb:]])
                mag = np.abs(roots)
                big = mag >= self.stability_radius
                roots[big] *= np.minimum(1.0 / mag[big], self.stability_radius) / mag[big]
                theta_new[nb:] = np.real(np.poly(roots))[1:]
                if f_is_stable(theta_new[nb:]):
                    self.theta = theta_new
        fed = x if self.equation_error else xhat
        if self.a_posteriori and not self.equation_error:
            fed = self.theta[:nb] @ self.u_hist[:nb] - self.theta[nb:] @ self.xhat_hist
        self.xhat_hist = np.r_[fed, self.xhat_hist[:2]]
        return xhat

    def run(self, u, x):
        """theta after each step, shape (N, n); step t uses u[t-1] (u[-1] = 0) and x[t]."""
        out = np.empty((len(x), self.n))
        for t in range(len(x)):
            self.step(u[t - 1] if t > 0 else 0.0, x[t])
            out[t] = self.theta
        return out


def resonance_frequency_roots(theta, ts):
    """omega = arg(p)/ts (eq. 8) from numpy.roots, the complex pole with Im p > 0."""
    r = np.roots(np.r_[1.0, np.asarray(theta)[-3:]])
    c = r[r.imag > 0]
    if len(c) == 0:
        raise ValueError("theta: F(z) has no complex pole")
    return float(np.angle(c[0]) / ts)


M64 = (1 << 64) - 1


def splitmix64(z: int) -> int:
    """SplitMix64 of a 64-bit integer (as the core's seeding)."""
    z = (z + 0x9E3779B97F4A7C15) & M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return z ^ (z >> 31)


def prbs31(amplitude: float, seed: int, n: int) -> np.ndarray:
    """The maximal-length PRBS-31 (x^31 + x^28 + 1) of the core, bit by bit."""
    s = splitmix64(seed) & 0x7FFFFFFF or 1
    out = np.empty(n)
    for t in range(n):
        bit = ((s >> 30) ^ (s >> 27)) & 1
        s = ((s << 1) | bit) & 0x7FFFFFFF
        out[t] = amplitude if bit else -amplitude
    return out


def amplitude_ramp(t: int, amplitude: float, ramp_samples: int, ramp: str) -> float:
    """A(t) of the reference: linear or raised-cosine from 0 to ``amplitude`` over ``ramp_samples``."""
    if t >= ramp_samples:
        return amplitude
    s = t / ramp_samples
    return amplitude * s if ramp == "linear" else amplitude * 0.5 * (1 - np.cos(np.pi * s))


def closed_loop(plant_ad, plant_bd, ctrl, noise, rbs, *, ts, amplitude, ramp_samples, ramp,
                u_limit, omega_nominal, estimator=None, readout_period=0, reset_period=0,
                reset_keep_theta=True, omega_min=0.0, omega_max=np.inf):
    """The loop of Fig. 5 sample by sample (plant fixed), in plain NumPy.

    plant_ad (3, 3), plant_bd (3,): the discrete plant, output its third state.
    ctrl: (A, B, C, D) of the controller. noise, rbs: arrays of length N (V).
    With ``estimator`` (an OracleRpeOe) the reference follows eq. (9) at the
    frequency read from the estimate every ``readout_period`` samples; the
    estimator is re-initialised every ``reset_period`` samples (after the read).
    Returns dict(u, x, x_ref, eps, omega_ref) of arrays.
    """
    A, B, C, D = (np.asarray(m, dtype=float) for m in ctrl)
    s = np.zeros(3)
    xc = np.zeros(len(B))
    n = len(noise)
    out = {k: np.empty(n) for k in ("u", "x", "x_ref", "eps", "omega_ref")}
    u_prev, phase, omega = 0.0, 0.0, omega_nominal
    for t in range(n):
        phase += omega * ts                      # eq. (9): sum of omega * Ts
        if phase >= np.pi:
            phase -= 2 * np.pi
        x_ref = amplitude_ramp(t + 1, amplitude, ramp_samples, ramp) * np.sin(phase)
        x = s[2] + noise[t]
        e = x_ref - x
        uc = C @ xc + D * e
        xc = A @ xc + B * e
        u = min(max(uc + rbs[t], -u_limit), u_limit)
        if estimator is not None:
            estimator.step(u_prev, x)
        s = plant_ad @ s + plant_bd * u
        u_prev = u
        for k, v in (("u", u), ("x", x), ("x_ref", x_ref), ("eps", e), ("omega_ref", omega)):
            out[k][t] = v
        if estimator is not None:
            if readout_period and (t + 1) % readout_period == 0:
                try:
                    w = resonance_frequency_roots(estimator.theta, ts)
                    if omega_min <= w <= omega_max:
                        omega = w
                except ValueError:
                    pass
            if reset_period and (t + 1) % reset_period == 0:
                estimator.reset(keep_theta=reset_keep_theta)
    return out


def model_resonance(theta, ts):
    """(omega_r, sigma, phase, gain) of the model B/F at its own resonance, from
    numpy.roots: omega_r = arg(p)/ts, the half-width sigma = -ln|p|/ts, phase and
    gain = arg and |G(e^{j omega_r ts})|."""
    theta = np.asarray(theta, dtype=float)
    r = np.roots(np.r_[1.0, theta[3:]])
    p = r[r.imag > 0][0]
    w = float(np.angle(p) / ts)
    zi = np.exp(-1j * w * ts)
    g = (theta[0] * zi + theta[1] * zi**2 + theta[2] * zi**3) / (1 + theta[3] * zi + theta[4] * zi**2 + theta[5] * zi**3)
    return w, float(-np.log(abs(p)) / ts), float(np.angle(g)), float(abs(g))


def phase_lock_track(u, x, theta0, *, ts, omega_start, amplitude, ramp_samples, ramp, readout_period,
                     kp, ki, omega_min, omega_max, rate_limit, threshold=None, holdoff=0, max_hold=None,
                     acquisition=None, min_gain_share=1e-3):
    """The phase-locked tracker (lock='phase') on a recording, sample by sample.

    Step t takes u[t-1] (0 before the first) and x[t]. The reference of eq. (9)
    advances its phase by omega*ts; the sensor guard holds samples with
    |x_ref - x| > threshold (and the next ``holdoff``) unless the episode is
    longer than ``max_hold``; held samples are not demodulated. Every
    ``readout_period`` samples: G = X/U with X = sum x(t) e^{-j phi(t)},
    U = sum u(t-1) e^{-j phi(t-1)}; e = wrap(arg G - phase_r); the integral
    I = clip(I + ki sigma e, +-max_step); the proposal omega + kp sigma e + I is
    used inside [omega_min, omega_max] at most max_step = rate_limit * period * ts
    away. A read-out is held when more than a tenth of its samples were held, and
    refused when |G| is below ``min_gain_share`` of the model's at resonance.

    ``acquisition`` = dict(rate, amplitude, enter, leave, blocks): the loop starts
    acquiring; it toggles after ``blocks`` read-outs in a row with |e| > enter
    (locked) or |e| < leave (acquiring); while acquiring the proposal is the
    Newton step omega + sigma tan(clip(e, +-1.4)) at most rate * period * ts away
    times the sweep's share (at least max_step, or the full step if smaller), and
    the integral is 0; the share is 1 on entering the acquisition and is multiplied
    by ``crossing`` (default 1) when, while acquiring, e has the other sign than the
    two read-outs before it. The reference's ramp is then the tracker's: its
    progress p moves by 1/ramp_samples per sample towards 1 when locked and
    towards the acquisition amplitude's progress when acquiring, and towards the
    ``probe``'s when no reading was used for ``quiet_s``; x_ref is
    amplitude * ramp(p) * sin(phi).
    Returns dict(x_ref, omega): per sample, and the frequency x_ref was made at.
    """
    _, sigma, phase_r, gain_r = model_resonance(theta0, ts)
    max_step = rate_limit * readout_period * ts
    shape = (lambda s: s) if ramp == "linear" else (lambda s: 0.5 * (1 - np.cos(np.pi * s)))
    acquiring, streak, level, progress, last_used = acquisition is not None, 0, 1.0, 0.0, 0
    sweep, run, e_last = 1.0, 0, 0.0
    if acquisition is not None:
        level = 0.0
        a = acquisition["amplitude"]
        hold = a if ramp == "linear" else np.arccos(1 - 2 * a) / np.pi
        acquire_step = acquisition["rate"] * readout_period * ts
    n = len(x)
    out = {"x_ref": np.empty(n), "omega": np.empty(n)}
    omega, phase, integral = omega_start, 0.0, 0.0
    X = U = 0j
    carrier_prev = 1 + 0j
    held_total = held_at_read = 0
    hold_until = hold_since = 0
    for t in range(n):
        phase += omega * ts
        if phase >= np.pi:
            phase -= 2 * np.pi
        elif phase < -np.pi:
            phase += 2 * np.pi
        if acquisition is None:
            x_ref = amplitude_ramp(t + 1, amplitude, ramp_samples, ramp) * np.sin(phase)
        else:
            x_ref = level * amplitude * np.sin(phase)
        out["x_ref"][t], out["omega"][t] = x_ref, omega
        learn = True
        if threshold is not None:
            if abs(x_ref - x[t]) > threshold:
                if t >= hold_until:
                    hold_since = t
                hold_until = t + holdoff
            learn = t >= hold_until or (max_hold is not None and t - hold_since >= max_hold)
        carrier = np.exp(-1j * phase)
        if learn:
            X += x[t] * carrier
            U += (u[t - 1] if t > 0 else 0.0) * carrier_prev
        else:
            held_total += 1
        carrier_prev = carrier
        if acquisition is not None:
            quiet = (t + 1) - last_used > round(acquisition["quiet_s"] / ts)
            probe = acquisition["probe"] if ramp == "linear" else np.arccos(1 - 2 * acquisition["probe"]) / np.pi
            target = probe if quiet else hold if acquiring else 1.0
            if progress != target:
                step = 1.0 / max(ramp_samples, 1)
                progress = min(progress + step, target) if progress < target else max(progress - step, target)
                level = shape(progress)
        if (t + 1) % readout_period == 0:
            g = X / U if U != 0 else None
            X = U = 0j
            recent, held_at_read = held_total - held_at_read, held_total
            if 10 * recent > readout_period or g is None or abs(g) < min_gain_share * gain_r:
                continue
            e = (np.angle(g) - phase_r + np.pi) % (2 * np.pi) - np.pi
            step = max_step
            was_acquiring, previous, e_last = acquiring, e_last, e
            if acquisition is not None:
                switch = abs(e) < acquisition["leave"] if acquiring else abs(e) > acquisition["enter"]
                streak = streak + 1 if switch else 0
                if streak >= acquisition["blocks"]:
                    acquiring, streak = not acquiring, 0
            if acquiring:
                integral = 0.0
                if not was_acquiring:
                    sweep, run = 1.0, 0
                elif previous * e < 0:
                    if run >= 2:
                        sweep *= acquisition.get("crossing", 1.0)
                    run = 1
                else:
                    run += 1
                w = omega + sigma * np.tan(np.clip(e, -1.4, 1.4))
                step = max(acquire_step * sweep, min(max_step, acquire_step))
            else:
                integral = float(np.clip(integral + ki * sigma * e, -max_step, max_step))
                w = omega + kp * sigma * e + integral
            if omega_min <= w <= omega_max:
                omega += float(np.clip(w - omega, -step, step))
                last_used = t + 1
    return out
