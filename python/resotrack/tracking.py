"""Running a tracker on recorded u and x: what a tracker would have made of a run.

The core's ``Tracker`` (prefilter, estimator, read-out, guard, reference; the same
object the simulated loop runs) is fed the recording sample by sample: step t
uses u[t-1], the actuation applied (V, after saturation), and x[t], the
measurement (V). Long recordings stream through it in chunks (``Tracking``), so
memory does not grow with their length.

- ``track(u, x, tracker="robust")``: a whole recording in memory;
- ``Tracking(tracker).feed(u, x)`` chunk after chunk, then ``.result()``;
- ``track_file(path, ...)``: a file of any format ``resotrack.recording`` reads.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np

from . import _core
from .plant import NOMINAL, OMEGA_R_NOMINAL, TS
from .simulation import TrackerSettings

STATUS = ("used", "refused", "held")
"""Meaning of TrackResult.status: 0 used, 1 refused (no complex pole, or outside the
interval), 2 held (too much of its data was held by the sensor guard)."""


def _settings(tracker, device=None) -> TrackerSettings:
    if isinstance(tracker, TrackerSettings):
        return tracker
    if isinstance(tracker, str):
        return TrackerSettings.preset(tracker, device)
    raise ValueError(f"tracker: a preset name or a TrackerSettings, got {type(tracker).__name__}")


def static_gain(theta) -> np.ndarray:
    """The model's static gain B(1)/F(1) = (b1 + b2 + b3) / (1 + f1 + f2 + f3) (V/V),
    the paper's k (-5.46e-5 for the nominal device); theta of shape (n,) or (N, n)."""
    th = np.asarray(theta, dtype=float)
    b, f = th[..., :-3], th[..., -3:]
    return b.sum(axis=-1) / (1.0 + f.sum(axis=-1))


@dataclass
class TrackResult:
    """The read-outs of a tracker over a recording, one row per read-out.

    sample : index of the sample after which the read-out happened (from the
        recording's first sample). t : sample * ts, s.
    omega_hat : the resonance read from the model, rad/s (NaN if none).
    omega_ref : the reference frequency after the read-out, rad/s.
    status : 0 used, 1 refused, 2 held (see STATUS).
    theta : the model (b1, b2, b3, f1, f2, f3) at the read-out, (K, 6).
    damping : its damping ratio xi (NaN without a complex pole).
    gain : its static gain B(1)/F(1).
    error_rms : rms of the estimator's prediction error since the previous read-out, V.
    acquiring : the phase loop was acquiring after the read-out (False for the
        pole-locked trackers).
    identifies : False for a phase lock with a fixed target (``lock='phase'``):
        it runs no estimator, so theta stays the initial model and damping,
        gain and error_rms are NaN (nothing was identified).
    omega_ref_final : the frequency the tracker hands to the reference at the end, rad/s.
    """

    tracker: str
    ts: float
    sample: np.ndarray
    omega_hat: np.ndarray
    omega_ref: np.ndarray
    status: np.ndarray
    theta: np.ndarray
    error_rms: np.ndarray
    omega_ref_final: float
    samples: int
    wall_s: float
    counts: dict = field(default_factory=dict)
    acquiring: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    has_acquisition: bool = False
    identifies: bool = True
    precision: str = "f64"

    @property
    def t(self) -> np.ndarray:
        return self.sample * self.ts

    @property
    def damping(self) -> np.ndarray:
        if len(self.theta) == 0:
            return np.empty(0)
        if not self.identifies:
            return np.full(len(self.theta), np.nan)
        return _core.damping(self.theta, self.ts)

    @property
    def gain(self) -> np.ndarray:
        if not self.identifies:
            return np.full(len(self.theta), np.nan)
        return static_gain(self.theta)

    def summary(self) -> dict:
        """The JSON record: the final frequency, counts and the run's size and time."""
        used = self.status == 0
        acq = {}
        if self.has_acquisition:
            period = float(np.diff(self.t[:2])[0]) if len(self.t) > 1 else 0.0
            locked = np.flatnonzero(self.acquiring)
            # locked for good after the last read-out that found it acquiring
            lock = 0.0 if len(locked) == 0 else (float(self.t[locked[-1] + 1]) if locked[-1] + 1 < len(self.t) else None)
            acq = {"acquisition_s": float(self.acquiring.sum()) * period, "lock_s": lock}
        return {
            "tracker": self.tracker,
            "precision": self.precision,
            "omega_ref_final": float(self.omega_ref_final),
            "omega_hat_final": float(self.omega_hat[used][-1]) if used.any() else None,
            "readouts": int(len(self.sample)),
            "samples": int(self.samples),
            "duration_s": self.samples * self.ts,
            "wall_s": self.wall_s,
            "ns_per_sample": 1e9 * self.wall_s / self.samples if self.samples else None,
            **acq,
            **{k: int(v) for k, v in self.counts.items()},
        }

    def columns(self) -> dict:
        """The read-outs as named columns (SI units)."""
        return {"t": self.t, "sample": self.sample, "omega_hat": self.omega_hat, "omega_ref": self.omega_ref,
                "status": self.status, "damping": self.damping, "gain": self.gain, "error_rms": self.error_rms}

    def save_csv(self, path):
        """The read-outs as CSV (t_s, sample, omega_hat, omega_ref, status, damping, gain, error_rms)."""
        cols = self.columns()
        header = "t_s,sample,omega_hat,omega_ref,status,damping,gain,error_rms"
        data = np.column_stack([cols[k] for k in ("t", "sample", "omega_hat", "omega_ref", "status", "damping",
                                                   "gain", "error_rms")])
        np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.17g")

    def save_json(self, path):
        with open(path, "w") as f:
            json.dump(self.summary(), f, indent=2)
            f.write("\n")


class Tracking:
    """A tracker fed a recording chunk by chunk, in bounded memory.

    Parameters
    ----------
    tracker : str or TrackerSettings
        A preset name (``resotrack trackers``) or settings.
    theta0 : array_like, optional
        The initial model (default: the nominal device at ``ts``).
    omega_start : float
        Where the reference starts, rad/s.
    ts : float
        Sampling time, s.
    precision : {'f64', 'f32'}
        The tracker's float type: 'f32' replays the drive card's float32 tracker
        (inputs rounded to float32; ``resotrack.simulation.float32_trackers()``).
    device : resotrack.device.Device, optional
        The drive mode: a preset named is derived for it, and ``theta0``,
        ``omega_start`` (inside its window) and ``ts`` default to its model, its
        resonance and its sample period.
    """

    def __init__(self, tracker=_core.DEFAULT_TRACKER, *, theta0=None, omega_start: float | None = None,
                 ts: float | None = None, precision: str = "f64", device=None):
        self.settings = _settings(tracker, device)
        if device is not None:
            ts = device.sample_period if ts is None else ts
            theta0 = device.theta(ts) if theta0 is None else theta0
            omega_start = device.resonance if omega_start is None else omega_start
            lo, hi = device.omega_window
            if not lo <= omega_start <= hi:
                raise ValueError(f"omega_start: {omega_start:g} rad/s is outside the device's window "
                                 f"{lo:g}..{hi:g} rad/s")
        ts = TS if ts is None else ts
        omega_start = OMEGA_R_NOMINAL if omega_start is None else omega_start
        self.ts = ts
        self.precision = precision
        self._tr = self.settings.build(NOMINAL.theta(ts) if theta0 is None else theta0, ts=ts,
                                       omega_start=omega_start, precision=precision)
        self._parts = []
        self._u_last = 0.0
        self._wall = 0.0

    @property
    def samples(self) -> int:
        return self._tr.samples

    def feed(self, u, x):
        """The next chunk: u[t] and x[t] of the same samples (V). A refused chunk
        (NaN, lengths) changes nothing."""
        t0 = time.perf_counter()
        out = self._tr.run(u, x, u_before=self._u_last)
        u = np.asarray(u)
        if len(u):
            self._u_last = float(u[-1])
        self._parts.append(out)
        self._wall += time.perf_counter() - t0

    def result(self) -> TrackResult:
        """The read-outs so far."""
        cat = lambda k, empty: np.concatenate([p[k] for p in self._parts]) if self._parts else empty
        return TrackResult(
            tracker=self.settings.name, ts=self.ts,
            sample=cat("sample", np.empty(0, np.uint64)).astype(np.int64),
            omega_hat=cat("omega_hat", np.empty(0)), omega_ref=cat("omega_ref", np.empty(0)),
            status=cat("status", np.empty(0, np.uint8)),
            theta=cat("theta", np.empty((0, 6))),
            error_rms=cat("error_rms", np.empty(0)) * (1.0 if self.settings.lock != "phase" else np.nan),
            acquiring=cat("acquiring", np.zeros(0, bool)), has_acquisition=self.settings.acquisition_rate is not None,
            identifies=self.settings.lock != "phase",
            omega_ref_final=float(self._tr.omega_ref), samples=int(self._tr.samples), wall_s=self._wall,
            counts=dict(self._tr.counts()), precision=self.precision,
        )


def track(u, x, tracker=_core.DEFAULT_TRACKER, **kwargs) -> TrackResult:
    """Runs ``tracker`` (a preset name or TrackerSettings) on a recording held in
    memory: u[t], the actuation applied, and x[t], the measurement, in V, sampled
    at ``ts`` (default 1.6e-5 s). See Tracking for the keyword arguments."""
    tr = Tracking(tracker, **kwargs)
    tr.feed(u, x)
    return tr.result()


def track_file(path, tracker=_core.DEFAULT_TRACKER, *, scale=None, chunk: int = 1_000_000, progress: bool = True,
               **kwargs) -> TrackResult:
    """Runs ``tracker`` on a recording file (.npz, .npy, .csv, .wav, .h5), streamed in
    chunks of ``chunk`` samples with a progress bar on stderr. ``scale``: V per full
    scale of an integer WAV. Its sample rate, where the file has one, must be 1/ts."""
    from .recording import RecordingError, open_recording
    from .simulation import Progress

    device = kwargs.get("device")
    ts = kwargs.get("ts") or (device.sample_period if device is not None else TS)
    rec = open_recording(path, scale=scale, chunk=chunk)
    if rec.ts is not None and abs(rec.ts - ts) > 1e-9 * ts:
        raise RecordingError(f"{path}: sampled every {rec.ts:g} s, expected {ts:g} s")
    tr = Tracking(tracker, **kwargs)
    bar = Progress(rec.n * ts, f"track {tr.settings.name}", enabled=progress)
    for u, x in rec.chunks():
        tr.feed(u, x)
        bar.update(tr.samples * ts)
    bar.close()
    return tr.result()
