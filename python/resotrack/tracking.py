"""Running a tracker on recorded u and x: what a tracker would have made of a run.

The core's ``Tracker`` (prefilter, estimator, read-out, sensor guard, reference; the same
object the simulated loop runs) is fed the recording sample by sample: step t
uses u[t-1], the actuation applied (V, after saturation), and x[t], the
measurement (V). Long recordings stream through it in chunks (``Tracking``), so
memory does not grow with their length.

- ``track(u, x, tracker="robust", ts=..., device=...)``: a whole recording in memory;
- ``Tracking(tracker, ts=..., device=...).feed(u, x)`` chunk after chunk, then ``.result()``;
- ``track_file(path, ...)``: a file of any format ``resotrack.recording`` reads.

The sampling time is never assumed: it is the file's, or ``ts``/``rate`` given.
The starting model is the device's at that rate (``Device.theta(ts)``); without
a device, the paper's device is used only at the paper's rate (1 / TS =
62.5 kHz, ``TrackResult.device_source`` says so), and any other rate is refused.

Replay or observation (``TrackResult.drive``): a recording made by resotrack's
own loop (``simulate --record`` stores the loop's description, ``Recording.loop``)
fed to the tracker that drove it is a *replay*: its reference was the drive, and
the tracker runs as it did in the loop, sensor guard included. Anything else
(another tracker, another device, or a recording of someone else's drive) is
*observed*: the tracker's reference did not drive it, so the sensor guard, which
compares x with that reference, is off, and the phase locks (``lock`` 'phase'
and 'hybrid', e.g. ``pll``), which measure x's phase against that reference, are
refused; the RPE trackers identify the model from u and x without driving.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from . import _core
from .plant import TS
from .device import Device
from .simulation import TrackerSettings

FOREIGN_DEFAULT = "robust"
"""The default tracker for a recording resotrack's loop did not drive (measured in
docs/recordings.md: the RPE tracker closest to the truth on foreign drives)."""

OBSERVING_LOCKS = ("pole",)
"""The ``lock`` kinds that can observe a foreign drive: the pole lock reads the
resonance from the identified model; the phase locks need their own reference to be the drive."""

EXCITATION_KEYS = ("excitation", "excitation_amplitude", "excitation_hold_s")
"""Settings of the loop's excitation (added to u by the loop, not used by the tracker)."""

STATUS = ("used", "refused", "held")
"""Meaning of TrackResult.status: 0 used, 1 refused (no complex pole, or outside the
interval), 2 held (too much of its data was held by the sensor guard)."""


def _settings(tracker, device=None) -> TrackerSettings:
    if isinstance(tracker, TrackerSettings):
        return tracker
    if isinstance(tracker, str):
        return TrackerSettings.preset(tracker, device)
    raise ValueError(f"tracker: a preset name or a TrackerSettings, got {type(tracker).__name__}")


def _ts_of(ts=None, rate=None) -> float | None:
    """The sampling time (s) from ``ts`` (s) or ``rate`` (Hz); both given must agree."""
    for name, v in (("ts", ts), ("rate", rate)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating))
                              or not math.isfinite(v) or v <= 0):
            unit = "s" if name == "ts" else "Hz"
            raise ValueError(f"{name}: must be a finite number > 0 ({unit}), got {v!r}")
    if rate is None:
        return None if ts is None else float(ts)
    if ts is not None and not math.isclose(float(ts), 1.0 / rate, rel_tol=1e-9):
        raise ValueError(f"rate and ts: {rate!r} Hz and {ts!r} s disagree; give one")
    return 1.0 / float(rate)


def _device_ts(device):
    """The sampling time a device states (a device file's ``sample_rate``, Hz), s, or None."""
    rate = getattr(device, "sample_rate", None)
    return None if rate is None else 1.0 / float(rate)


def _at_rate(device, ts: float):
    """``device`` with its ``sample_rate`` set to 1 / ts (its ``model_theta``, at the old rate, dropped
    with its standard deviations: the model is then the ZOH at ts, a nominal one); the device itself if
    it states no rate or that one."""
    dts = _device_ts(device)
    if dts is None or math.isclose(dts, ts, rel_tol=1e-9):
        return device
    changes = {"sample_rate": 1.0 / ts}
    if getattr(device, "model_theta", None) is not None:
        changes["model_theta"] = None
        if getattr(device, "model_theta_sd", None) is not None:
            changes["model_theta_sd"] = None
    return replace(device, **changes)


def _comparable(settings: dict) -> dict:
    """Tracker settings as stored in JSON, without the loop's excitation (for replay checks);
    a recording written before a setting was renamed names it by its former name: read as the new."""
    from .simulation import renamed_settings

    stored = renamed_settings(json.loads(json.dumps(settings)), warn=False)
    return {k: v for k, v in stored.items() if k not in EXCITATION_KEYS}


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
    static_gain : its static gain B(1)/F(1), V/V (``gain`` is its former name, kept one
        release: in the core and the C ABI "gain" is |G| at resonance).
    error_rms : rms of the estimator's prediction error since the previous read-out, V.
    acquiring : the phase loop was acquiring after the read-out (False for the
        pole-locked trackers).
    identifies : False for a phase lock with a fixed target (``lock='phase'``):
        it runs no estimator, so theta stays the initial model and damping,
        static_gain and error_rms are NaN (nothing was identified).
    omega_ref_final : the frequency the tracker hands to the reference at the end, rad/s.
    drive : 'replayed' (the recording of this tracker's own loop: its reference
        was the drive) or 'observed' (a foreign drive: the sensor guard off).
    device_source : where the device (starting model, band, window) came from:
        'given', 'recording' (the loop that made it) or 'paper (none given)'.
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
    drive: str = "observed"
    device_source: str = "given"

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
    def static_gain(self) -> np.ndarray:
        """The model's static gain B(1)/F(1) per read-out, V/V (NaN: nothing identified)."""
        if not self.identifies:
            return np.full(len(self.theta), np.nan)
        return static_gain(self.theta)

    @property
    def gain(self) -> np.ndarray:
        """The former name of ``static_gain`` (B(1)/F(1)), kept for one release; "gain"
        means |G| at resonance in the core and the C ABI."""
        warnings.warn("TrackResult.gain is static_gain (B(1)/F(1)); the name 'gain' is the core's |G| at "
                      "resonance and goes in the next release", DeprecationWarning, stacklevel=2)
        return self.static_gain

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
            "drive": self.drive,
            "device": self.device_source,
            "rate_hz": 1.0 / self.ts,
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
                "status": self.status, "damping": self.damping, "static_gain": self.static_gain,
                "error_rms": self.error_rms}

    def save_csv(self, path):
        """The read-outs as CSV (t_s, sample, omega_hat, omega_ref, status, damping, static_gain, error_rms)."""
        cols = self.columns()
        header = "t_s,sample,omega_hat,omega_ref,status,damping,static_gain,error_rms"
        data = np.column_stack([cols[k] for k in ("t", "sample", "omega_hat", "omega_ref", "status", "damping",
                                                   "static_gain", "error_rms")])
        np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.17g")

    def save_json(self, path):
        with open(path, "w") as f:
            json.dump(self.summary(), f, indent=2)
            f.write("\n")


class Tracking:
    """A tracker fed a recording chunk by chunk, in bounded memory.

    Parameters
    ----------
    tracker : str or TrackerSettings, optional
        A preset name (``resotrack trackers``; its band and window for
        ``device``) or settings. Default: the core's ``DEFAULT_TRACKER`` for a
        replay, ``FOREIGN_DEFAULT`` for an observation.
    ts : float
        Sampling time, s (required unless ``rate`` or a device that states its
        rate is given: there is no default rate).
    rate : float, optional
        The sample rate instead, Hz (``ts = 1 / rate``).
    device : resotrack.device.Device, optional
        The drive mode: the starting model (``device.theta(ts)``), where the
        reference starts (its resonance) and a preset's band and window.
        Without one, the paper's device, at the paper's rate only
        (``ts = resotrack.plant.TS``); at any other rate refused.
    theta0 : array_like, optional
        The initial model at ``ts`` instead of the device's.
    omega_start : float, optional
        Where the reference starts, rad/s (default: the device's resonance).
    precision : {'f64', 'f32'}
        The tracker's float type: 'f32' replays the drive card's float32 tracker
        (inputs rounded to float32; ``resotrack.simulation.float32_trackers()``).
    replay : bool
        True: this tracker's reference drove the recording (resotrack's own
        loop replayed; ``track_file`` decides from the recording). False (the
        default): a foreign drive observed: the sensor guard is off and the
        phase locks are refused (see the module docstring).
    amplitude, ramp_s, ramp : optional
        The reference of eq. (9) (default: the bench for the device, as in
        ``TrackerSettings.build``); a replay uses the loop's.

    Raises
    ------
    ValueError
        No sampling time; another rate than the paper's without a device; a
        phase lock asked to observe a foreign drive; a bad setting.
    """

    def __init__(self, tracker=None, *, ts: float | None = None, rate: float | None = None,
                 device=None, theta0=None, omega_start: float | None = None, precision: str = "f64",
                 replay: bool = False, amplitude: float | None = None, ramp_s: float | None = None,
                 ramp: str | None = None, device_source: str | None = None):
        ts = _ts_of(ts, rate)
        dts = None if device is None else _device_ts(device)
        if ts is None:
            ts = dts
        elif dts is not None and not math.isclose(ts, dts, rel_tol=1e-9):
            raise ValueError(f"ts: {ts!r} s contradicts the device's sample_rate, {1.0 / dts:.9g} Hz")
        if ts is None:
            raise ValueError("ts: the sampling time is required (ts= in s, rate= in Hz, or a device with its "
                             "rate): there is no default rate")
        source = device_source or "given"
        if device is None and theta0 is None:
            if not math.isclose(ts, TS, rel_tol=1e-9):
                raise ValueError(f"device: the data are sampled at {1.0 / ts:.6g} Hz and no device is given; the "
                                 f"paper's device is only the default at its own {1.0 / TS:.6g} Hz: give yours "
                                 "(device=Device(sample_rate=..., resonance=..., damping=..., gain=..., "
                                 "extra_pole=...), "
                                 "or --resonance/--damping/--gain/--extra-pole)")
            source = device_source or "paper (none given)"
        if tracker is None:
            tracker = _core.DEFAULT_TRACKER if replay else FOREIGN_DEFAULT
        self.settings = _settings(tracker, device)
        if not replay:
            if self.settings.lock not in OBSERVING_LOCKS:
                raise ValueError(
                    f"tracker: {self.settings.name!r} (lock={self.settings.lock!r}) measures x's phase against its "
                    "own reference, and this recording was driven by something else (a foreign drive): it would "
                    "report a lock it does not have; use a pole-locked RPE tracker, which identifies without "
                    f"driving (e.g. {FOREIGN_DEFAULT})")
            if self.settings.sensor_guard_threshold is not None:
                self.settings = replace(self.settings, sensor_guard_threshold=None)
        self.ts = ts
        self.precision = precision
        self.drive = "replayed" if replay else "observed"
        self.device_source = source
        if omega_start is not None and device is not None:
            lo, hi = device.omega_window
            if not lo <= omega_start <= hi:
                raise ValueError(f"omega_start: {omega_start:g} rad/s is outside the device's window "
                                 f"{lo:g}..{hi:g} rad/s")
        # no device: the paper's (at the paper's rate, or with the caller's theta0 at theirs)
        self._tr = self.settings.build(Device.paper() if device is None else device, theta0, ts=ts,
                                       omega_start=omega_start, precision=precision,
                                       amplitude=amplitude, ramp_s=ramp_s, ramp=ramp)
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
            counts=dict(self._tr.counts()), precision=self.precision, drive=self.drive,
            device_source=self.device_source,
        )


def track(u, x, tracker=None, **kwargs) -> TrackResult:
    """Runs ``tracker`` (a preset name or TrackerSettings) on a recording held in
    memory: u[t], the actuation applied, and x[t], the measurement, in V, sampled
    every ``ts`` s (required: ``ts=``, ``rate=`` or a device with its rate). See
    Tracking for the keyword arguments (``device``, ``replay``, ...)."""
    tr = Tracking(tracker, **kwargs)
    tr.feed(u, x)
    return tr.result()


def track_file(path, tracker=None, *, progress: bool = True, **kwargs) -> TrackResult:
    """Runs a tracker on a recording file (.npz, .npy, .csv, .wav, .h5, .mat),
    streamed in chunks with a progress bar on stderr.

    Parameters
    ----------
    path : str or os.PathLike
        The recording (``resotrack.recording.open_recording``).
    tracker : str or TrackerSettings, optional
        Default: the tracker of the loop that made the recording (a replay), or
        ``FOREIGN_DEFAULT`` for any other recording.
    progress : bool
        A progress bar on stderr.
    **kwargs
        As ``prepare_file``: rate, ts, device, scale, chunk, precision, and
        Tracking's theta0, omega_start.

    Returns
    -------
    TrackResult
        With ``drive`` 'replayed' when the tracker, its settings, the device and
        the precision are those of the loop that made the recording, else 'observed'.
    """
    rec, tr = prepare_file(path, tracker, **kwargs)
    return run_file(rec, tr, progress=progress)


def prepare_file(path, tracker=None, *, rate: float | None = None, ts: float | None = None, device=None,
                 device_rate: bool = True, scale=None, chunk: int = 1_000_000, precision: str | None = None,
                 **kwargs):
    """Opens a recording and builds the tracker for it, reading no sample yet
    (every refusal happens here, before anything is written or run).

    Parameters
    ----------
    rate, ts : float, optional
        The sample rate (Hz) or sampling time (s): required where the file
        stores none (.npy, .csv, and .npz/.h5/.mat without one); refused when
        it contradicts the stored one.
    device : resotrack.device.Device, optional
        The drive mode (default: the recording's own loop's, else the paper's
        at the paper's rate only; see Tracking).
    device_rate : bool
        The device's ``sample_rate`` (a device file's) counts as a rate given
        where the file stores none, and must agree with a stored one (False:
        the device's fields only, e.g. command-line overrides of the paper's).
    scale : float, optional
        V per full scale of an integer WAV.
    chunk : int
        Samples per chunk.
    precision : {'f64', 'f32'}, optional
        Default: the recording's loop's, else 'f64'.
    **kwargs
        Passed to Tracking (theta0, omega_start, ...).

    Returns
    -------
    (Recording, Tracking)
    """
    from .recording import open_recording, sampling_time

    if "replay" in kwargs:
        raise ValueError("replay: decided from the recording by track_file (use Tracking to force it)")
    given, given_by = _ts_of(ts, rate), "--rate"
    rec = open_recording(path, scale=scale, chunk=chunk)
    if given is None and device is not None and device_rate and _device_ts(device) is not None:
        given, given_by = _device_ts(device), "the device's sample_rate"
    ts = sampling_time(rec, given, given_by)
    if device is not None and not device_rate:
        device = _at_rate(device, ts)  # its fields only: at the recording's rate
    loop = rec.loop if rec.loop is not None and rec.loop.get("mode") == "adaptive" else None
    source = None
    if device is None and rec.loop is not None:
        from .device import Device

        device, source = Device(**rec.loop["device"]), "recording"
    if tracker is None:
        tracker = loop["tracker"] if loop is not None else FOREIGN_DEFAULT
    if precision is None:
        precision = loop["precision"] if loop is not None else _core.PRECISIONS[0]
    settings = _settings(tracker, device)
    replay = (loop is not None and precision == loop["precision"] and math.isclose(ts, rec.ts or 0.0, rel_tol=1e-12)
              and _comparable(settings.settings()) == _comparable(loop["settings"])
              and device is not None and json.loads(json.dumps(device.asdict())) == rec.loop["device"]
              and not {"theta0", "omega_start"} & set(kwargs))
    if replay:
        kwargs = dict(kwargs, theta0=loop["theta0"], omega_start=loop["omega_start"], amplitude=loop["amplitude"],
                      ramp_s=loop["ramp_s"], ramp=loop["ramp"])
    tr = Tracking(settings, ts=ts, device=device, precision=precision, replay=replay,
                  device_source=source, **kwargs)
    return rec, tr


def run_file(rec, tr: Tracking, *, progress: bool = True) -> TrackResult:
    """Feeds the recording ``rec`` through ``tr`` (from ``prepare_file``), chunk by chunk."""
    from .simulation import Progress

    bar = Progress(rec.n * tr.ts, f"track {tr.settings.name}", enabled=progress)
    for u, x in rec.chunks():
        tr.feed(u, x)
        bar.update(tr.samples * tr.ts)
    bar.close()
    return tr.result()
