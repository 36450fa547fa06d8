"""The simulated test bench: the loop of Fig. 5 driven block by block.

The per-sample loop (plant, noise, reference, controller, RBS, estimator, pole
read-out) runs in the Rust core, one block of at most 10 ms per call. Between
blocks Python moves the plant's resonance along the thermal profile. Outputs
stream into per-block traces (min/max of u and eps, the frequencies), so an
hour of simulated time never holds an array per sample.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from . import _core
from .controller import DiscreteController, shipped
from .noise import NoiseModel
from .plant import NOMINAL, OMEGA_R_NOMINAL, TS, DriveMass
from .thermal import Profile, constant

MODES = ("fixed", "oracle", "adaptive")


@dataclass(frozen=True)
class Tracker:
    """How the adaptive loop estimates the resonance (the paper's scheme by default).

    forgetting_factor : lambda of eq. (7).
    initial_covariance : p0, P(0) = p0 I (the paper's R(0) = 0.01 I).
    reset_period_s : re-initialise the estimator every so many s (None: never). The paper: 30 s.
    reset_keep_theta : a re-initialisation keeps theta (True) or restores the nominal model.
    readout_period_s : read omega_hat from theta every so many s. The paper: 15 s
        (15 s after each re-initialisation and just before the next: a staircase).
    omega_min, omega_max : a read omega_hat is used only inside this interval, rad/s
        (the paper: no interval).
    omega_rate_limit : largest change of the reference frequency, rad/s per s (the paper: none).
    method : 'forgetting' (eq. 7) or 'kalman' (random-walk model of theta, as
        MATLAB's recursiveOE 'kf'); for 'kalman', noise_variance r (V^2) and
        drift_b, drift_f (random-walk variance per sample of each b and f parameter).
    max_trace : bound on trace(P) (None: none).
    guard : 'reject' (the paper: keep theta(t-1)) or 'project' (reflect unstable
        roots into radius rho).
    a_posteriori : a-posteriori prediction in the regressor (Ljung's RPE).
    equation_error : the equation-error (ARX) form: the measured x in the
        regressor instead of the model's x-hat, no 1/F filtering (one minimum).
    prefilter_band : (low, high) rad/s of a 2nd-order Butterworth band-pass L(q)
        applied to u and x before the estimator (None: none).
    outlier_gate : Huber clip: a prediction error beyond this many times its
        running scale enters the update clipped to it (None: off); scale_time
        (samples) and sigma0 (V) set that scale. max_step : largest change of any f coefficient per update (None: none).
    sensor_fault_threshold : a tracking error |x_ref - x| above this (V) marks the
        measurement as corrupt; the estimator does not learn from it nor from the
        next 20 ms (inf: off). sensor_max_hold_s : a tracking error that stays
        above the threshold longer than this (s) is taken for a loop off its
        resonance, not a failed sensor, and learning resumes (inf: no limit).
    """

    name: str = "paper"
    forgetting_factor: float = 0.99998
    initial_covariance: float = 100.0
    reset_period_s: float | None = 30.0
    reset_keep_theta: bool = True
    readout_period_s: float = 15.0
    omega_min: float = 0.0
    omega_max: float = math.pi / TS
    omega_rate_limit: float = math.inf
    method: str = "forgetting"
    noise_variance: float = 1.0
    drift_b: float = 0.0
    drift_f: float = 0.0
    max_trace: float | None = None
    guard: str = "reject"
    rho: float = 0.999999
    a_posteriori: bool = False
    prefilter_band: tuple | None = None
    outlier_gate: float | None = None
    scale_time: float = 62500.0
    sigma0: float = 1e-3
    max_step: float | None = None
    equation_error: bool = False
    sensor_fault_threshold: float = math.inf
    sensor_max_hold_s: float = math.inf

    def prefilter_sections(self, ts: float = TS):
        """The prefilter as biquad sections [(b0, b1, b2, a1, a2), ...], or None."""
        if self.prefilter_band is None:
            return None
        lo, hi = self.prefilter_band
        if not (0 < lo < hi < math.pi / ts):
            raise ValueError(f"prefilter_band: must satisfy 0 < low < high < pi/Ts rad/s, got {self.prefilter_band!r}")
        from scipy import signal

        sos = signal.butter(2, [lo / (2 * math.pi), hi / (2 * math.pi)], btype="bandpass", fs=1.0 / ts, output="sos")
        return [[float(r[0] / r[3]), float(r[1] / r[3]), float(r[2] / r[3]), float(r[4] / r[3]), float(r[5] / r[3])]
                for r in sos]

    def estimator_kwargs(self, ts: float = TS) -> dict:
        """The keyword arguments of resotrack.RpeOe for this tracker."""
        return dict(
            forgetting_factor=self.forgetting_factor, initial_covariance=self.initial_covariance,
            method=self.method, noise_variance=self.noise_variance, drift_b=self.drift_b,
            drift_f=self.drift_f, max_trace=self.max_trace, guard=self.guard, rho=self.rho,
            a_posteriori=self.a_posteriori, prefilter=self.prefilter_sections(ts),
            outlier_gate=self.outlier_gate, scale_time=self.scale_time, sigma0=self.sigma0,
            max_step=self.max_step, equation_error=self.equation_error,
        )


FAULT_BITS = {"dropout": 1, "freeze": 2, "spike": 4, "saturate": 8, "no-excitation": 16, "freq-step": 0}
"""Fault kinds; the bits are the core's (freq-step moves the plant instead)."""
FREQ_STEP = 5.0
"""Jump of omega_r in a freq-step fault, rad/s."""


@dataclass(frozen=True)
class Fault:
    """A fault injected from ``start_s`` for ``duration_s`` seconds.

    kind : dropout (x reads 0), freeze (x holds its last value), spike (±5 V
    outliers on x at 100 Hz), saturate (actuator limit / 10), freq-step
    (omega_r + 5 rad/s; duration 0 means for the rest of the run),
    no-excitation (RBS off).
    """

    kind: str
    start_s: float
    duration_s: float

    def __post_init__(self):
        if self.kind not in FAULT_BITS:
            raise ValueError(f"fault kind: must be one of {', '.join(FAULT_BITS)}, got {self.kind!r}")
        for name in ("start_s", "duration_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"fault {name}: must be finite and >= 0 s, got {v!r}")
        if self.kind != "freq-step" and self.duration_s <= 0:
            raise ValueError(f"fault duration_s: must be > 0 s for {self.kind}, got {self.duration_s!r}")

    @property
    def end_s(self) -> float:
        """When the fault ends (a permanent freq-step ends at its start)."""
        return self.start_s + self.duration_s

    def active(self, t_s: float) -> bool:
        if self.kind == "freq-step" and self.duration_s == 0:
            return t_s >= self.start_s
        return self.start_s <= t_s < self.end_s

    @classmethod
    def parse(cls, text: str) -> "Fault":
        """From 'KIND:START:DURATION' (seconds), e.g. 'dropout:40:2'."""
        parts = text.split(":")
        if len(parts) != 3:
            raise ValueError(f"--fault: expected KIND:START:DURATION, got {text!r}")
        kind, start, dur = parts
        try:
            start_s, duration_s = float(start), float(dur)
        except ValueError:
            raise ValueError(f"--fault: START and DURATION must be numbers (s), got {text!r}") from None
        return cls(kind.strip(), start_s, duration_s)


PAPER = Tracker()
"""Section III of the paper: lambda = 0.99998, P(0) = 100 I, re-initialised every 30 s, read every 15 s."""


@dataclass(frozen=True)
class SimConfig:
    """One simulated run.

    profile : the chamber's temperature profile (°C against s).
    mode : 'fixed' (reference at the nominal 72788.728864 rad/s, no RBS),
        'oracle' (reference at the true omega_r(t), no RBS) or 'adaptive' (Fig. 5).
    duration_s : simulated time, s (default: the profile's duration).
    u_limit : actuator saturation, V. Default 10 V, a typical drive-electrode rail.
    amplitude : A_x, V (0.5). ramp_s : its ramp from 0, s (4). ramp : 'raised-cosine' or 'linear'.
    rbs_amplitude : the excitation r(t), V (0.02).
    block_s : simulated time per core call, s (at most 0.01).
    peaks_from_s : u_peak and eps_peak count from here, s (4).
    omega_err_from_s : the frequency error counts from here, s (30).
    """

    profile: Profile = field(default_factory=lambda: constant(30.0, 70.0))
    mode: str = "adaptive"
    tracker: Tracker = PAPER
    noise: NoiseModel = NoiseModel()
    seed: int = 0
    duration_s: float | None = None
    u_limit: float = 10.0
    amplitude: float = 0.5
    ramp_s: float = 4.0
    ramp: str = "raised-cosine"
    rbs_amplitude: float = 0.02
    block_s: float = 0.01
    peaks_from_s: float = 4.0
    omega_err_from_s: float = 30.0
    plant: DriveMass = NOMINAL
    faults: tuple = ()

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode: must be one of {', '.join(MODES)}, got {self.mode!r}")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**64):
            raise ValueError(f"seed: must be an integer in [0, 2**64), got {self.seed!r}")
        d = self.duration
        if not (math.isfinite(d) and d > 0):
            raise ValueError(f"duration_s: must be finite and > 0 s, got {d!r}")
        if not (0 < self.block_s <= 0.01 + 1e-12):
            raise ValueError(f"block_s: must be in (0, 0.01] s, got {self.block_s!r}")
        for name in ("u_limit", "amplitude", "ramp_s", "rbs_amplitude", "peaks_from_s", "omega_err_from_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")
        if self.u_limit <= 0:
            raise ValueError(f"u_limit: must be > 0 V, got {self.u_limit!r}")
        if not all(isinstance(f, Fault) for f in self.faults):
            raise ValueError("faults: must be a tuple of Fault")
        tr = self.tracker
        if tr.reset_period_s is not None and not (tr.reset_period_s > 0):
            raise ValueError(f"reset_period_s: must be > 0 s or None, got {tr.reset_period_s!r}")
        if not (tr.sensor_max_hold_s > 0):
            raise ValueError(f"sensor_max_hold_s: must be > 0 s (or inf), got {tr.sensor_max_hold_s!r}")
        if not (tr.readout_period_s > 0):
            raise ValueError(f"readout_period_s: must be > 0 s, got {tr.readout_period_s!r}")

    @property
    def duration(self) -> float:
        return float(self.duration_s if self.duration_s is not None else self.profile.duration_s)


def _samples(seconds: float, ts: float = TS) -> int:
    return int(round(seconds / ts))


def build_loop(cfg: SimConfig, controller: DiscreteController | None = None) -> "_core.ClosedLoop":
    """The Rust closed loop for ``cfg`` (at rest, nothing run yet)."""
    k = controller or shipped()
    plant0 = cfg.plant.with_omega_r(float(cfg.profile.omega_r(0.0)))
    tr = cfg.tracker
    na = cfg.noise.core_args(TS)
    return _core.ClosedLoop(
        ts=TS, xi=plant0.xi, omega_n=plant0.omega_n, k=plant0.k, kf=plant0.kf,
        ctrl_a=k.A.tolist(), ctrl_b=k.B.tolist(), ctrl_c=k.C.tolist(), ctrl_d=float(k.D),
        estimator=_core.RpeOe(NOMINAL.theta(TS), **tr.estimator_kwargs(TS)),
        amplitude=cfg.amplitude, ramp_samples=_samples(cfg.ramp_s), ramp=cfg.ramp,
        rbs_amplitude=cfg.rbs_amplitude, u_limit=cfg.u_limit, mode=cfg.mode,
        omega_nominal=OMEGA_R_NOMINAL,
        reset_period=0 if tr.reset_period_s is None else _samples(tr.reset_period_s),
        reset_keep_theta=tr.reset_keep_theta, readout_period=_samples(tr.readout_period_s),
        omega_min=tr.omega_min, omega_max=tr.omega_max, omega_rate_limit=tr.omega_rate_limit,
        sensor_fault_threshold=tr.sensor_fault_threshold,
        sensor_max_hold=2**64 - 1 if math.isinf(tr.sensor_max_hold_s) else _samples(tr.sensor_max_hold_s),
        peaks_from=_samples(cfg.peaks_from_s), omega_err_from=_samples(cfg.omega_err_from_s),
        noise_lp_b=na["lp_b"], noise_lp_a=na["lp_a"], noise_lp_gain=na["lp_gain"],
        noise_floor=na["floor_rms"], noise_warmup=na["warmup"], seed=cfg.seed,
    )


class Progress:
    """A progress bar on stderr, shown only for runs that take more than a second."""

    def __init__(self, total: float, label: str, enabled: bool = True, stream=None):
        self.total, self.label, self.enabled = total, label, enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.last = self.t0
        self.shown = False
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.next_pct = 25

    def update(self, done: float):
        if not self.enabled:
            return
        now = time.perf_counter()
        el = now - self.t0
        frac = done / self.total if self.total else 1.0
        if not self.shown:
            # Show once the run is known to last more than a second.
            if el < 0.25 or (frac > 0 and el / frac < 1.0):
                return
            self.shown = True
        if self.tty:
            if now - self.last < 0.1 and frac < 1:
                return
            n = int(30 * frac)
            eta = el / frac - el if frac > 0 else float("nan")
            self.stream.write(f"\r{self.label} [{'#' * n}{'-' * (30 - n)}] {100 * frac:5.1f}% {el:5.1f} s, ~{eta:4.0f} s left")
            self.stream.flush()
        elif 100 * frac >= self.next_pct or frac >= 1:
            self.stream.write(f"{self.label}: {100 * frac:3.0f}% ({el:.1f} s)\n")
            self.next_pct = 25 * (int(100 * frac) // 25 + 1)
        self.last = now

    def close(self):
        if self.enabled and self.shown and self.tty:
            self.stream.write("\n")
            self.stream.flush()


@dataclass
class SimResult:
    """Per-block traces (one row per block of ``block_s``) and the run's figures of merit.

    t : block start times, s. u_min/u_max, eps_min/eps_max : V over each block.
    omega_ref : frequency the reference was generated at, rad/s. omega_hat : the
    estimate of the current theta (rad/s, NaN if none). omega_r : true resonance, rad/s.
    temperature : °C. metrics : u_peak, eps_peak (V, t >= 4 s), omega_err_peak,
    omega_err_rms (rad/s, t >= 30 s), samples, wall_s and counters.
    """

    config: SimConfig
    t: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    eps_min: np.ndarray
    eps_max: np.ndarray
    omega_ref: np.ndarray
    omega_hat: np.ndarray
    omega_r: np.ndarray
    temperature: np.ndarray
    metrics: dict

    TRACES = ("t", "u_min", "u_max", "eps_min", "eps_max", "omega_ref", "omega_hat", "omega_r", "temperature")

    def save_npz(self, path):
        """Writes the traces and the metrics (as JSON text) to an .npz file."""
        np.savez_compressed(path, **{k: getattr(self, k) for k in self.TRACES}, metrics=json.dumps(self.metrics))

    def summary(self) -> dict:
        """The JSON record: metrics plus the configuration that produced them."""
        c = self.config
        return {
            **self.metrics,
            "mode": c.mode,
            "tracker": asdict(c.tracker) if c.mode == "adaptive" else None,
            "profile": c.profile.name,
            "duration_s": c.duration,
            "seed": c.seed,
            "noise": asdict(c.noise),
            "u_limit": c.u_limit,
            "faults_injected": [asdict(f) for f in c.faults],
        }


def _block_edges(cfg: SimConfig, total: int, block: int) -> np.ndarray:
    """Sample indices where blocks start: every ``block`` samples and at every fault edge."""
    edges = set(range(0, total, block))
    for f in cfg.faults:
        for t in (f.start_s, f.end_s):
            k = _samples(t)
            if 0 < k < total:
                edges.add(k)
    return np.array(sorted(edges) + [total], dtype=np.int64)


def recovery_time(res: "SimResult", fault: Fault, window_s: float = 1.0, omega_tol: float = 1.0,
                  u_factor: float = 1.2):
    """Seconds after ``fault`` ends until, over a whole ``window_s`` window, |omega_ref - omega_r|
    <= omega_tol and max |u| <= u_factor times its value in the ``window_s`` before the fault.
    None if that never happens."""
    t, u = res.t, np.maximum(np.abs(res.u_min), np.abs(res.u_max))
    err = np.abs(res.omega_ref - res.omega_r)
    pre = (t >= fault.start_s - window_s) & (t < fault.start_s)
    if not pre.any():
        return None
    u_pre = u[pre].max()
    good = (err <= omega_tol) & (u <= u_factor * u_pre)
    # the first block after the end from which a whole window is good
    bad_after = np.flatnonzero(~good)
    for i in np.flatnonzero(t >= fault.end_s):
        w_end = t[i] + window_s
        if w_end > t[-1]:
            return None
        nxt = bad_after[bad_after >= i]
        if len(nxt) == 0 or t[nxt[0]] >= w_end:
            return float(t[i] - fault.end_s)
    return None


def simulate(cfg: SimConfig, progress: bool = True, controller: DiscreteController | None = None) -> SimResult:
    """Runs ``cfg`` and returns its traces and metrics. Deterministic for a given seed."""
    loop = build_loop(cfg, controller)
    total = _samples(cfg.duration)
    block = max(1, _samples(cfg.block_s))
    edges = _block_edges(cfg, total, block)
    lengths = np.diff(edges)
    t = edges[:-1] * TS
    mid = t + 0.5 * lengths * TS
    temperature = cfg.profile.temperature(mid)
    omega_r = cfg.profile.omega_r(mid)
    bits = np.zeros(len(t), dtype=np.int64)
    for f in cfg.faults:
        on = np.array([f.active(x) for x in t])
        if f.kind == "freq-step":
            omega_r = omega_r + FREQ_STEP * on
        else:
            bits |= FAULT_BITS[f.kind] * on
    stats = np.empty((len(t), 6))
    label = cfg.tracker.name if cfg.mode == "adaptive" else cfg.mode
    bar = Progress(cfg.duration, f"simulate {label}", enabled=progress)
    t0 = time.perf_counter()
    for i in range(len(t)):
        stats[i] = loop.run_block(int(lengths[i]), float(omega_r[i]), faults=int(bits[i]))
        if i % 200 == 0 or i == len(t) - 1:
            bar.update(edges[i + 1] * TS)
    bar.close()
    wall = time.perf_counter() - t0
    m = dict(loop.metrics())
    m["wall_s"] = wall
    for k in ("u_peak", "eps_peak", "omega_err_peak", "omega_err_rms"):
        m[k] = float(m[k])
    res = SimResult(cfg, t, stats[:, 0], stats[:, 1], stats[:, 2], stats[:, 3], stats[:, 4], stats[:, 5],
                    omega_r, temperature, m)
    if cfg.faults:
        m["faults"] = [{"kind": f.kind, "start_s": f.start_s, "duration_s": f.duration_s,
                        "recovered_s": recovery_time(res, f)} for f in cfg.faults]
        w = res.omega_ref[t >= min(f.start_s for f in cfg.faults)]
        m["omega_ref_range_after_faults"] = [float(w.min()), float(w.max())] if len(w) else None
    return res
