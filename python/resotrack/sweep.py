"""Sweeps: many simulated runs on Dask distributed, results in Parquet.

    resotrack sweep SPEC.toml --out DIR [--workers N] [--scheduler ADDRESS [--security FILE.toml]]

The spec (TOML) has a ``[base]`` table of settings, a ``[grid]`` table of lists
(their cross product is run) and optionally a ``[random]`` table of seeded
distributions with a sample count (device populations); every random sample is
run at every grid point::

    [base]
    scenario = "thermal"
    tracker = "robust"

    [grid]
    seed = [0, 1]

    [random]
    count = 64
    random_seed = 1
    resonance = { dist = "uniform", low = 72790.0, high = 72828.0 }
    damping = { dist = "lognormal", median = 5.9e-6, sigma = 0.2 }

Keys are ``resotrack simulate``'s input options with ``_`` for ``-`` (``SIM_KEYS``;
``mode`` for ``--no-adapt``/``--oracle`` and ``faults`` for ``--fault``: ``CLI_OPTIONS``;
``tests/test_sweep_keys.py`` checks that they match) and the tracker presets' field
names (``resotrack trackers``), which override the named tracker's preset for the
run's device (``inf`` switches an optional field off).
Distributions: ``normal`` (mean, std), ``uniform`` (low, high), ``lognormal``
(median, sigma of the logarithm).

Every run is keyed by a stable hash of its inputs after defaults (the tracker's
settings included; an input added after 2026-12-16 only when not at its default,
so older sweeps keep their keys: ``key_of``). Each finished run is written at once to ``DIR/parts/KEY.parquet``
by the client, and ``DIR/results.parquet`` holds this spec's rows sorted by key:
a re-run skips the rows present, a killed worker or sweep loses no finished row,
and the rows are the same whatever the number of workers and the order they
finish in (except ``wall_s``). Dask and pyarrow are the ``sweep`` extra, imported
only here.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import itertools
import json
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from . import _core

FORMAT = "resotrack-sweep-1"
"""Goes into every key: a change of what a row means changes it."""

YIELD = {"u_peak": 0.25, "eps_peak": 0.02, "omega_err_peak": 0.05}
"""The specification on the paper's device (V, V, rad/s); another sweep device's is ``yield_limits``."""

YIELD_UNITS = {"u_peak": "V at the paper's 1/|G(e^{j omega_r Ts})| (verification.limits' u_max)",
               "eps_peak": "V (kept: verification.limits' eps_max)",
               "omega_err_peak": "rad/s at the paper's half-width (0.1164 half-widths)"}
"""How each limit of ``YIELD`` is carried to the sweep's device (``yield_limits``; summary.json)."""

METRICS = ("u_peak", "eps_peak", "omega_err_peak", "omega_err_rms")
"""The metrics the summary and the figures show."""

RANDOM_RESERVED = ("count", "random_seed")
DISTRIBUTIONS = {"normal": ("mean", "std"), "uniform": ("low", "high"), "lognormal": ("median", "sigma")}


class SpecError(ValueError):
    """A spec that cannot be run; the message (one line) names the file, the table and the key."""


class RunsFailed(ValueError):
    """Some runs did not finish (the finished ones are kept; a re-run retries the rest)."""


def _need_extra(what):
    return SpecError(f"{what} is not installed: the sweep needs the 'sweep' extra (pip install 'resotrack[sweep]')")


# ---------------------------------------------------------------- inputs

def _defaults() -> dict:
    """Every simulate input and its default, read from where each lives (make_config,
    SimConfig, Device): no number is written here."""
    from .device import NOMINAL_DEVICE
    from .scenarios import make_config
    from .simulation import SimConfig

    p = inspect.signature(make_config).parameters
    sim = {f.name: f.default for f in fields(SimConfig)}
    d = {
        "scenario": p["scenario"].default,
        "profile": p["profile_path"].default,
        "duration": p["duration_s"].default,
        "mode": p["mode"].default,
        "tracker": p["tracker"].default,
        "noise_floor": p["noise_floor"].default,
        "u_limit": None,  # the device's rail (its file's u_limit), keyed as its value
        "rbs_amplitude": sim["rbs_amplitude"],
        "seed": p["seed"].default,
        "faults": [],
        "precision": sim["precision"],
    }
    d["device"] = None  # a device file (docs/device-file.md); None: the paper's
    d["controller"] = None  # a controller record (resotrack design --out); None: the shipped K_x
    d.update({k: getattr(NOMINAL_DEVICE, k) for k in NOMINAL_DEVICE.FIELDS})
    return d


SIM_KEYS = tuple(_defaults())
"""The simulate inputs a spec may set, in the order of a row's columns."""
TRACKER_KEYS = tuple(_core.TRACKER_FIELDS)
"""The tracker settings a spec may set (the presets' field names)."""
CLI_OPTIONS = {"mode": ("no_adapt", "oracle"), "faults": ("fault",)}
"""The sweep keys that are not ``simulate``'s option of the same name: the options
(argparse dests) they stand for. Every other key is the option with ``_`` for ``-``."""

_STR = ("scenario", "mode", "tracker", "precision")
_OPT_STR = ("profile", "device", "controller")
_OPT_NUM = ("duration",)
_INT = ("seed",)


def _profiles(device=None) -> dict:
    """{name: profile factory} of the scenarios and the evaluation's profiles for ``device``
    (default the paper's), from its thermal law (``scenarios.scenario_profile``)."""
    from . import scenarios
    from .device import NOMINAL_DEVICE

    dev = NOMINAL_DEVICE if device is None else device
    if dev.temperature_range is None:  # no thermal law: named profiles are refused by make_config
        return dict(scenarios.SCENARIOS)
    return {**{k: (lambda k=k: scenarios.scenario_profile(k, dev)) for k in scenarios.SCENARIOS},
            **{k: (lambda p=p: p) for k, p in scenarios.standard_profiles(dev).items()}}


def _check_type(where: str, key: str, v):
    """Refuses a value of the wrong type for ``key``, naming it."""
    def num(x):
        return isinstance(x, (int, float)) and not isinstance(x, bool)

    if key in _STR or key in _OPT_STR:
        if not isinstance(v, str):
            raise SpecError(f"{where} {key}: must be a string, got {v!r}")
    elif key in _INT:
        if not isinstance(v, int) or isinstance(v, bool):
            raise SpecError(f"{where} {key}: must be an integer, got {v!r}")
    elif key == "faults":
        if not (isinstance(v, list) and all(isinstance(f, str) for f in v)):
            raise SpecError(f"{where} {key}: must be a list of 'KIND:START:DURATION' strings, got {v!r}")
    elif key in SIM_KEYS:
        if not num(v):
            raise SpecError(f"{where} {key}: must be a number, got {v!r}")
    elif key in TRACKER_KEYS:
        paper = _core.tracker_presets()["paper"]
        ref = paper[key]
        if key == "prefilter_band":
            if not (isinstance(v, list) and len(v) == 2 and all(num(x) for x in v)):
                raise SpecError(f"{where} {key}: must be [low, high] in rad/s, got {v!r}")
        elif isinstance(ref, bool):
            if not isinstance(v, bool):
                raise SpecError(f"{where} {key}: must be true or false, got {v!r}")
        elif isinstance(ref, str):
            if not isinstance(v, str):
                raise SpecError(f"{where} {key}: must be a string, got {v!r}")
        elif not num(v):
            raise SpecError(f"{where} {key}: must be a number (inf: off), got {v!r}")
    else:
        known = ", ".join(SIM_KEYS + TRACKER_KEYS)
        raise SpecError(f"{where} {key}: unknown key (known: {known})")


@dataclass
class Spec:
    """A parsed spec: base settings, grid lists, random distributions."""

    base: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    random: dict = field(default_factory=dict)
    count: int = 0
    random_seed: int = 0
    path: str = "spec"

    @property
    def swept(self) -> list:
        """The keys that vary from run to run."""
        return [k for k, v in self.grid.items() if len(v) > 1] + list(self.random)


def _new_names(where: str, table: dict) -> dict:
    """A spec table with the former name of a renamed setting (``RENAMED_SETTINGS``)
    replaced by its name, with a DeprecationWarning; both given: SpecError."""
    from .simulation import RENAMED_SETTINGS

    out = dict(table)
    for old, new in RENAMED_SETTINGS.items():
        if old in out:
            if new in out:
                raise SpecError(f"{where} {old}: the former name of {new}: give {new} alone")
            warnings.warn(f"{where} {old}: renamed to {new} (the former name is accepted for one release)",
                          DeprecationWarning, stacklevel=4)
            out[new] = out.pop(old)
    return out


def parse_spec(data: dict, path: str = "spec") -> Spec:
    """A Spec from a TOML document's dict; SpecError names the table and the key."""
    unknown = [k for k in data if k not in ("base", "grid", "random")]
    if unknown:
        raise SpecError(f"{path}: [{unknown[0]}]: unknown table (known: base, grid, random)")
    for t in ("base", "grid", "random"):
        if t in data and not isinstance(data[t], dict):
            raise SpecError(f"{path}: {t}: must be a table ([{t}])")
    spec = Spec(path=path)
    data = {t: (_new_names(f"{path}: [{t}]", v) if isinstance(v, dict) else v) for t, v in data.items()}
    for k, v in data.get("base", {}).items():
        _check_type(f"{path}: [base]", k, v)
        spec.base[k] = v
    if "grid" in data:
        if not data["grid"]:
            raise SpecError(f"{path}: [grid]: empty table (give each swept key a list of values)")
        for k, v in data["grid"].items():
            if not isinstance(v, list):
                raise SpecError(f"{path}: [grid] {k}: must be a list of values, got {v!r}")
            if not v:
                raise SpecError(f"{path}: [grid] {k}: empty list (nothing to run)")
            for x in v:
                _check_type(f"{path}: [grid]", k, x)
            spec.grid[k] = list(v)
    if "random" in data:
        r = dict(data["random"])
        count = r.pop("count", None)
        if not (isinstance(count, int) and not isinstance(count, bool) and count >= 1):
            raise SpecError(f"{path}: [random] count: must be an integer >= 1, got {count!r}")
        rs = r.pop("random_seed", 0)
        if not (isinstance(rs, int) and not isinstance(rs, bool) and rs >= 0):
            raise SpecError(f"{path}: [random] random_seed: must be an integer >= 0, got {rs!r}")
        if not r:
            raise SpecError(f"{path}: [random]: no distribution (give a key = {{ dist = ..., ... }})")
        for k, d in r.items():
            _check_type(f"{path}: [random]", k, 0.0 if k not in _INT else 0)
            if k in _STR or k in _OPT_STR or k in ("faults", "prefilter_band") or k in _INT:
                raise SpecError(f"{path}: [random] {k}: only numeric settings can be drawn")
            if not isinstance(d, dict) or "dist" not in d:
                raise SpecError(f"{path}: [random] {k}: must be a table {{ dist = \"normal\"|\"uniform\"|\"lognormal\", ... }}")
            dist = d["dist"]
            if dist not in DISTRIBUTIONS:
                raise SpecError(f"{path}: [random] {k}.dist: must be one of {', '.join(DISTRIBUTIONS)}, got {dist!r}")
            want = DISTRIBUTIONS[dist]
            for p in d:
                if p != "dist" and p not in want:
                    raise SpecError(f"{path}: [random] {k}.{p}: unknown parameter of {dist} (known: {', '.join(want)})")
            for p in want:
                v = d.get(p)
                if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                    raise SpecError(f"{path}: [random] {k}.{p}: must be a finite number, got {v!r}")
            if (dist == "normal" and d["std"] < 0) or (dist == "lognormal" and (d["sigma"] < 0 or d["median"] <= 0)) \
                    or (dist == "uniform" and d["high"] < d["low"]):
                raise SpecError(f"{path}: [random] {k}: bad parameters for {dist}: {d!r}")
            spec.random[k] = d
        spec.count, spec.random_seed = count, rs
    for table, values in (("base", {k: [v] for k, v in spec.base.items()}), ("grid", spec.grid)):
        for k in ("device", "controller"):
            for v in values.get(k, ()):
                if v is not None and not Path(v).is_file():
                    raise SpecError(f"{path}: [{table}] {k}: no such file {v!r} (a path from the working "
                                    f"directory, {Path.cwd()})")
    both = set(spec.grid) & set(spec.random)
    if both:
        raise SpecError(f"{path}: {sorted(both)[0]}: in both [grid] and [random]")
    if not spec.grid and not spec.random:
        raise SpecError(f"{path}: needs a [grid] or a [random] table (nothing is swept)")
    return spec


def load_spec(path) -> Spec:
    """Reads a TOML spec; SpecError (one line) names the file and what is wrong."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python < 3.11
        try:
            import tomli as tomllib
        except ModuleNotFoundError:
            raise _need_extra("tomli") from None
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as e:
        raise SpecError(f"{p}: cannot read the spec: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{p}: not valid TOML: {e}") from None
    return parse_spec(data, str(p))


def expand(spec: Spec) -> list:
    """The runs' raw settings (base, then a grid point, then a random sample), in a fixed order."""
    samples = [{}]
    if spec.random:
        rng = np.random.default_rng(spec.random_seed)
        drawn = {}
        for k in sorted(spec.random):  # draw order fixed by name
            d = spec.random[k]
            if d["dist"] == "normal":
                drawn[k] = rng.normal(d["mean"], d["std"], spec.count)
            elif d["dist"] == "uniform":
                drawn[k] = rng.uniform(d["low"], d["high"], spec.count)
            else:
                drawn[k] = d["median"] * np.exp(rng.normal(0.0, d["sigma"], spec.count))
        samples = [{k: float(v[i]) for k, v in drawn.items()} for i in range(spec.count)]
    keys = list(spec.grid)
    runs = []
    for point in itertools.product(*(spec.grid[k] for k in keys)):
        for s in samples:
            runs.append({**spec.base, **dict(zip(keys, point)), **s})
    return runs


def _jsonable(v):
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, list):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


def resolve(raw: dict):
    """(inputs, SimConfig) of one run's raw settings: every input after defaults, the
    tracker's settings resolved for the run's device. ValueError names the key."""
    from .device import NOMINAL_DEVICE, Device
    from .scenarios import make_config
    from .simulation import Fault, TrackerSettings, renamed_settings
    from . import thermal

    raw = renamed_settings(raw)
    d = {**_defaults(), **{k: v for k, v in raw.items() if k in SIM_KEYS}}
    over = {k: v for k, v in raw.items() if k in TRACKER_KEYS}
    for k in raw:
        if k not in SIM_KEYS and k not in TRACKER_KEYS:
            raise ValueError(f"{k}: unknown key")
    if d["mode"] not in ("adaptive", "fixed", "oracle"):
        raise ValueError(f"mode: must be one of adaptive, fixed, oracle, got {d['mode']!r}")
    base = NOMINAL_DEVICE if d["device"] is None else Device.load(d["device"])
    dev = base.with_overrides(**{k: raw[k] for k in Device.FIELDS if k in raw})
    d.update({k: getattr(dev, k) for k in Device.FIELDS})
    from . import scenarios

    if d["tracker"] not in scenarios.TRACKERS:
        raise ValueError(f"tracker: must be one of {', '.join(scenarios.TRACKERS)}, got {d['tracker']!r}")
    base = TrackerSettings.preset(d["tracker"], dev)
    ts = base.settings()
    for k, v in over.items():
        ts[k] = tuple(v) if k == "prefilter_band" else (None if v == math.inf else v)
    tracker = TrackerSettings(name=d["tracker"], **ts)
    for k in over:
        why = unused_settings(tracker.settings()).get(k)
        if why is not None:
            raise ValueError(f"{k}: the tracker {d['tracker']!r} does not use it ({why}); "
                             f"drop the key or choose a tracker that uses it")
    profiles = _profiles(dev)
    if d["profile"] is not None:
        prof = thermal.read_csv(d["profile"])
    elif d["scenario"] in profiles:
        prof = profiles[d["scenario"]]()
    else:
        raise ValueError(f"scenario: must be one of {', '.join(profiles)}, got {d['scenario']!r}")
    faults = tuple(Fault.parse(f) for f in d["faults"])
    controller = None
    if d["controller"] is not None:
        from .controller import load

        try:
            controller = load(d["controller"])
        except OSError as exc:
            raise ValueError(f"controller: cannot read {d['controller']}: {exc.strerror or exc}") from None
    if d["noise_floor"] is None:  # the device file's floor (keyed as its value, so a paper run's key is as before)
        d["noise_floor"] = dev.noise_floor
    cfg = make_config(d["scenario"] if d["scenario"] in scenarios.SCENARIOS else "nominal", None, d["duration"],
                      d["mode"], d["noise_floor"], d["seed"], tracker, device=dev, u_limit=d["u_limit"],
                      rbs_amplitude=d["rbs_amplitude"], faults=faults, precision=d["precision"],
                      controller=controller)
    cfg = type(cfg)(**{**cfg.__dict__, "profile": prof})
    d["duration"] = cfg.duration
    d["u_limit"] = cfg.u_limit
    inputs = {k: _jsonable(d[k]) for k in SIM_KEYS}
    inputs.update({k: _jsonable(v) for k, v in tracker.settings().items()})
    return inputs, cfg


_ESTIMATOR_KEYS = ("forgetting_factor", "initial_covariance", "reset_period_s", "reset_keep_theta", "reset_kind",
                   "method", "noise_variance", "drift_b", "drift_f", "max_trace", "stability_guard",
                   "stability_radius", "a_posteriori",
                   "outlier_gate", "scale_time", "sigma0", "max_step", "equation_error")
"""The estimator's settings (and its re-initialisation): unused by a phase lock with a fixed target."""


def unused_settings(settings: dict) -> dict:
    """{key: why} of the tracker settings (``TrackerSettings.settings()``) that the
    tracker they describe does not use, by the settings' documented meaning
    (``resotrack.simulation.TrackerSettings``): a spec that sets one is refused."""
    s = settings
    out = {}

    def unused(keys, why):
        for k in keys:
            out.setdefault(k, why)

    if s["lock"] == "pole":
        unused(("phase_kp", "phase_ki", "acquisition_rate", "acquisition_amplitude", "acquisition_quiet_s",
                "acquisition_probe", "acquisition_crossing"),
               "lock='pole': it follows the model's pole, it runs no phase loop")
    if s["lock"] == "phase":
        unused(_ESTIMATOR_KEYS, "lock='phase': a phase lock with a fixed target runs no estimator")
    if s["acquisition_rate"] is None:
        unused(("acquisition_amplitude", "acquisition_quiet_s", "acquisition_probe", "acquisition_crossing"),
               "acquisition_rate is off: no acquisition")
    if s["reset_period_s"] is None:
        unused(("reset_keep_theta", "reset_kind"), "reset_period_s is off: no re-initialisation")
    if s["method"] != "kalman":
        unused(("noise_variance", "drift_b", "drift_f"), f"method={s['method']!r}: only the 'kalman' form has them")
    if s["stability_guard"] != "project":
        unused(("stability_radius",),
               f"stability_guard={s['stability_guard']!r}: only the 'project' stability guard has a radius")
    if s["outlier_gate"] is None:
        unused(("scale_time", "sigma0"), "outlier_gate is off: no clip scale")
    if s["excitation"] is None:
        unused(("excitation_amplitude", "excitation_hold_s"), "excitation is off")
    elif s["excitation"] != "narrowband":
        unused(("excitation_hold_s",), f"excitation={s['excitation']!r}: only the narrow band holds its level")
    return out


_KEYED_ALWAYS = frozenset((
    "scenario", "profile", "duration", "mode", "tracker", "noise_floor", "u_limit", "rbs_amplitude", "seed",
    "faults", "damping", "resonance", "temp_coeff", "gain", "extra_pole", "forgetting_factor",
    "initial_covariance", "reset_period_s", "reset_keep_theta", "reset_kind", "readout_period_s", "omega_min",
    "omega_max", "omega_rate_limit", "method", "noise_variance", "drift_b", "drift_f", "max_trace", "guard", "rho",
    "a_posteriori", "prefilter_band", "outlier_gate", "scale_time", "sigma0", "max_step", "equation_error",
    "sensor_fault_threshold", "sensor_max_hold_s", "lock", "phase_kp", "phase_ki", "excitation",
    "excitation_amplitude", "excitation_hold_s", "acquisition_rate", "acquisition_amplitude",
))
"""Frozen (never edited): the inputs that are in every key of this FORMAT whatever their
value, as they stood on 2026-12-16. Any other input (``precision``, and every input added
since) is in the key only when it is not at its default (:func:`input_defaults`), so an
input added later leaves the keys of earlier sweeps, and their resumption, as they were."""

_FORMER_NAME = {
    "stability_guard": "guard", "stability_radius": "rho",
    "sensor_guard_threshold": "sensor_fault_threshold", "sensor_guard_max_hold_s": "sensor_max_hold_s",
}
"""Frozen (only ever added to): {name: the name it has in a key} of every input renamed
since this FORMAT (2026-12-16, issue 27), so a rename leaves every key as it was. It
outlives the former names' aliases (``RENAMED_SETTINGS``, one release);
tests/test_sweep_keys.py checks that it holds every renamed setting."""
_NEW_NAME = {old: new for new, old in _FORMER_NAME.items()}
"""{former name: name}: a stored row's column read back under its name (:func:`read_rows`)."""


def input_defaults(inputs: dict) -> dict:
    """Every input's default for the run ``inputs`` describes: simulate's (``_defaults``)
    and the named tracker's preset for the run's device (the tracker settings)."""
    from .device import Device
    from .simulation import TrackerSettings

    d = _defaults()
    dev = Device.paper(**{k: inputs.get(k, d[k]) for k in Device.FIELDS})
    preset = TrackerSettings.preset(inputs.get("tracker", d["tracker"]), dev).settings()
    return {**{k: _jsonable(v) for k, v in d.items()}, **{k: _jsonable(v) for k, v in preset.items()}}


def key_of(inputs: dict) -> str:
    """A stable hash of a run's inputs after defaults: those of ``_KEYED_ALWAYS`` always,
    any other only when not at its default (:func:`input_defaults`). A renamed setting
    enters under its former name (``_FORMER_NAME``), so the keys of sweeps written
    before the rename stay (and the sweeps resume); the rows carry the new name."""
    extra = [k for k in inputs if k not in _KEYED_ALWAYS and k not in _FORMER_NAME]
    if extra:
        dflt = input_defaults(inputs)
        inputs = {k: v for k, v in inputs.items()
                  if k in _KEYED_ALWAYS or k in _FORMER_NAME or k not in dflt or dflt[k] != v}
    inputs = {_FORMER_NAME.get(k, k): v for k, v in inputs.items()}
    text = json.dumps({"format": FORMAT, **inputs}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


# ---------------------------------------------------------------- one run (on a worker)

def _metric_value(v):
    """A metric as a Parquet cell: a number with no value (NaN) is null, as in simulate's JSON."""
    if isinstance(v, float) and math.isnan(v):
        return None
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, list) and all(isinstance(x, str) for x in v):
        return list(v)
    return json.dumps(v)


def run_one(raw: dict, keep_traces: bool = False):
    """Runs one raw setting; returns (row, traces or None). The row: key, every input
    after defaults, every metric of simulate's JSON (wall_s: the run's wall time)."""
    from .simulation import simulate

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        inputs, cfg = resolve(raw)
        profile_msgs = cfg.profile.check(cfg.device)
        res = simulate(cfg, progress=False)
    del caught  # the messages are in the row
    m = dict(res.metrics)
    m["warnings"] = list(profile_msgs) + list(m.get("warnings", []))
    m["wall_s"] = time.perf_counter() - t0
    # a metric named like an input (faults: the recovery of each) gets the suffix _result
    row = {"key": key_of(inputs), **inputs,
           **{(f"{k}_result" if k in inputs else k): _metric_value(v) for k, v in m.items()}}
    traces = None
    if keep_traces:
        traces = {k: np.asarray(getattr(res, k)) for k in res.TRACES}
    return row, traces


# ---------------------------------------------------------------- storage

def _pa():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ModuleNotFoundError:
        raise _need_extra("pyarrow") from None
    return pa, pq


def _table(rows: list):
    pa, _ = _pa()
    cols = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    return pa.table({c: [r.get(c) for r in rows] for c in cols})


def write_part(out: Path, row: dict):
    """One finished run, atomically: DIR/parts/KEY.parquet."""
    _, pq = _pa()
    parts = out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    tmp = parts / f".{row['key']}.{os.getpid()}.tmp"
    pq.write_table(_table([row]), tmp)
    os.replace(tmp, parts / f"{row['key']}.parquet")


def read_rows(out: Path) -> dict:
    """{key: row} of every finished run in DIR (its parts, and results.parquet)."""
    _, pq = _pa()
    rows = {}
    res = out / "results.parquet"
    if res.exists():
        for r in pq.read_table(res).to_pylist():
            rows[r["key"]] = r
    parts = out / "parts"
    if parts.is_dir():
        for p in sorted(parts.glob("*.parquet")):
            if p.stem not in rows:
                rows[p.stem] = pq.read_table(p).to_pylist()[0]
    for key, r in list(rows.items()):
        # A row written before a setting was renamed carries its former name: read as the new.
        r = rows[key] = {_NEW_NAME.get(k, k): v for k, v in r.items()}
        # A metric with no value written as NaN (before nulls) reads as null, as written now.
        for k, v in r.items():
            if isinstance(v, float) and math.isnan(v):
                r[k] = None
        # A row written before an input existed ran at its default (simulate's: a tracker
        # setting's depends on the row's tracker and device, and None may be its value).
        missing = [k for k in SIM_KEYS if k not in _KEYED_ALWAYS and r.get(k) is None]
        for k in missing:
            r[k] = _jsonable(_defaults()[k])
    return rows


def write_results(out: Path, rows: list):
    """DIR/results.parquet: the rows sorted by key (atomically)."""
    _, pq = _pa()
    rows = sorted(rows, key=lambda r: r["key"])
    tmp = out / f".results.{os.getpid()}.tmp"
    pq.write_table(_table(rows), tmp)
    os.replace(tmp, out / "results.parquet")


# ---------------------------------------------------------------- the engine

@dataclass
class SweepResult:
    rows: list
    """This spec's finished rows, sorted by key."""
    ran: int
    """Runs made now (the others were present)."""
    failed: dict
    """{key: error text} of the runs that did not finish."""
    wall_s: float
    traces: dict = field(default_factory=dict)
    """{key: {trace: array}} of the runs asked for by ``keep``."""


def _security(path):
    """Dask Security from a TOML file: ca_file, cert, key (paths relative to the file)."""
    from distributed.security import Security

    try:
        import tomllib
    except ModuleNotFoundError:
        import tomli as tomllib
    p = Path(path)
    try:
        d = tomllib.loads(p.read_text())
    except OSError as e:
        raise SpecError(f"{p}: cannot read the security settings: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{p}: not valid TOML: {e}") from None
    for k in d:
        if k not in ("ca_file", "cert", "key"):
            raise SpecError(f"{p}: {k}: unknown key (known: ca_file, cert, key)")
    for k in ("ca_file", "cert", "key"):
        if not isinstance(d.get(k), str):
            raise SpecError(f"{p}: {k}: missing (a path to a PEM file)")
    f = {k: str((p.parent / d[k]).resolve()) for k in d}
    for k, v in f.items():
        if not Path(v).is_file():
            raise SpecError(f"{p}: {k}: no such file {v}")
    return Security(tls_ca_file=f["ca_file"], tls_client_cert=f["cert"], tls_client_key=f["key"],
                    require_encryption=True)


def _warm():
    """Imports and loads, once per worker, what every run needs (before the first run's clock)."""
    from resotrack import controller, sweep

    controller.shipped()
    sweep.resolve({})
    return os.getpid()


WORKER_CONFIG = {
    # Two runs per worker thread (one running, one waiting), so that no worker idles for the
    # scheduler's round trip between runs; a worker that dies sends both back to be retried.
    "distributed.scheduler.worker-saturation": 2.0,
    # What a worker process does beside its run, each needing the GIL that the run's block
    # loop releases and takes back at every block (10 ms simulated, tens of us): the statistical profiler (every thread's stack
    # every 10 ms), the event loop's watchdog tick (every 20 ms), the memory monitor (every
    # 100 ms), the system monitor (every 500 ms; the dashboard's plots) and, when gilknocker
    # is installed, its GIL probe (every 1 ms). Off or at most once a second: an idle
    # worker used 20.6 ms of CPU per second with Dask's intervals, 3.9 with these
    # (docs/benchmarks.md, "The sweep worker's overhead").
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.system-monitor.gil.enabled": False,
}
"""The Dask settings a :class:`Cluster` starts its scheduler, nannies and workers with."""

WORKER_ENVIRON = {"MALLOC_TRIM_THRESHOLD_": None}
"""Changes to the environment Dask's nannies give a worker process (``None``: not set), over
Dask's own (``distributed.nanny.pre-spawn-environ``: one thread for OpenMP, MKL and OpenBLAS,
kept). Dask's 64 KiB malloc trim threshold hands a run's freed arrays back to the system, and
the next run faults them in again: about 1,000 page faults per run more than a direct call."""


class Cluster:
    """A Dask client: a LocalCluster on the loopback interface (one single-threaded worker
    process per core by default), or an existing scheduler (tcp:// or tls://)."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None, security=None):
        try:
            import dask
            from distributed import Client, LocalCluster
        except ModuleNotFoundError:
            raise _need_extra("dask distributed") from None
        import logging

        self.cluster = None
        environ = {**dask.config.get("distributed.nanny.pre-spawn-environ"), **WORKER_ENVIRON}
        with dask.config.set({**WORKER_CONFIG, "distributed.nanny.pre-spawn-environ": environ}):
            if scheduler is None:
                n = workers or os.cpu_count() or 1
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                            dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
                self.client = Client(self.cluster)
            else:
                if scheduler.startswith("tls://"):
                    if security is None:
                        raise SpecError("--scheduler: a tls:// address needs --security FILE.toml (ca_file, cert, key)")
                    self.client = Client(scheduler, security=_security(security))
                elif scheduler.startswith("tcp://"):
                    if security is not None:
                        raise SpecError("--security: only for a tls:// scheduler")
                    self.client = Client(scheduler)
                else:
                    raise SpecError(f"--scheduler: must be a tcp:// or tls:// address, got {scheduler!r}")
        try:
            self.client.run(_warm)
        except Exception as e:  # e.g. a remote worker without resotrack
            self.close()
            raise SpecError(f"the cluster's workers cannot run resotrack's sweep: {type(e).__name__}: {e}") from None

    @property
    def slots(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run_sweep(runs: list, out, cluster: Cluster | None = None, workers: int | None = None, progress: bool = True,
              task=run_one, keep=lambda inputs: False, log=None) -> SweepResult:
    """Runs every raw setting of ``runs`` not yet in ``out`` on the cluster.

    Each input is resolved (and refused, naming the key) before anything starts.
    Rows are written to ``out``/parts as they finish and consolidated into
    ``out``/results.parquet (this sweep's rows, sorted by key), also when a run
    fails or the sweep is interrupted. ``keep(inputs)``: return that run's
    traces too (saved in ``out``/traces/KEY.npz).
    """
    from .simulation import Progress

    out = Path(out)
    resolved = {}
    for i, raw in enumerate(runs):
        try:
            inputs, _ = resolve(raw)
        except (ValueError, OSError) as e:
            raise SpecError(f"run {i + 1} ({_label(raw)}): {e}") from None
        resolved.setdefault(key_of(inputs), (raw, inputs))
    out.mkdir(parents=True, exist_ok=True)
    have = read_rows(out)
    traces = {}
    tdir = out / "traces"
    for k, (raw, inputs) in resolved.items():
        if k in have and keep(inputs) and (tdir / f"{k}.npz").exists():
            with np.load(tdir / f"{k}.npz") as z:
                traces[k] = {n: z[n] for n in z.files}
    todo = [(k, raw, inputs) for k, (raw, inputs) in sorted(resolved.items())
            if k not in have or (keep(inputs) and k not in traces)]
    failed = {}
    t0 = time.perf_counter()
    if todo:
        own = cluster is None
        cl = Cluster(workers) if own else cluster
        try:
            _drive(cl, todo, out, have, traces, failed, task, keep, progress, log)
        finally:
            if own:
                cl.close()
            rows = [have[k] for k in sorted(resolved) if k in have]
            write_results(out, rows)
    else:
        write_results(out, [have[k] for k in sorted(resolved)])
    rows = [have[k] for k in sorted(resolved) if k in have]
    return SweepResult(rows=rows, ran=len(todo) - len(failed), failed=failed, wall_s=time.perf_counter() - t0,
                       traces=traces)


def _label(raw):
    return ", ".join(f"{k}={v}" for k, v in raw.items())


def _drive(cl, todo, out, have, traces, failed, task, keep, progress, log):
    from distributed import as_completed

    from .simulation import Progress

    bar = Progress(len(todo), f"sweep {len(todo)} runs", enabled=progress, stream=log or sys.stderr)
    # All at once, in key order: the scheduler queues them and hands each worker thread
    # one to run and one to wait (worker-saturation 2.0).
    futs = {cl.client.submit(task, raw, keep(inputs), key=f"run-{k}", pure=False): k for k, raw, inputs in todo}
    done = 0
    try:
        for f in as_completed(futs):
            k = futs[f]
            try:
                row, tr = f.result()
            except Exception as e:  # a failed or killed run: the others go on, the re-run retries it
                failed[k] = f"{type(e).__name__}: {e}"
            else:
                write_part(out, row)
                have[k] = row
                if tr is not None:
                    (out / "traces").mkdir(parents=True, exist_ok=True)
                    tmp = out / "traces" / f".{k}.tmp.npz"
                    np.savez_compressed(tmp, **tr)
                    os.replace(tmp, out / "traces" / f"{k}.npz")
                    traces[k] = tr
            f.release()
            done += 1
            bar.update(done)
    finally:
        for f in futs:
            if not f.done():
                f.cancel()
    bar.close()


# ---------------------------------------------------------------- summary and figures

def label_of(row) -> str:
    return row["tracker"] if row["mode"] == "adaptive" else row["mode"]


@functools.lru_cache(maxsize=64)
def yield_limits(device_path: str | None = None) -> dict:
    """``YIELD`` for the sweep's ``device`` (a file; None: the paper's, ``YIELD`` to the bit): u_peak
    and eps_peak as ``verification.limits`` carries the nominal run's limits (u_max by the
    device's 1/|G(e^{j omega_r Ts})|, eps_max kept), omega_err_peak by the half-width
    (``YIELD_UNITS``). A row's overrides of the device (a population's damping, gain, ...) are
    samples of that design, held to its specification."""
    if device_path is None:
        return dict(YIELD)
    from .device import Device
    from .verification import PAPER_LIMITS, DesignTarget, limits
    from .simulation import PAPER_HALF_WIDTH

    dev = Device.load(device_path)
    lim = limits(DesignTarget(dev, dev.sample_period, dev.omega_window))
    return {"u_peak": YIELD["u_peak"] * (lim["u_max"] / PAPER_LIMITS["u_max"]),
            "eps_peak": YIELD["eps_peak"] * (lim["eps_max"] / PAPER_LIMITS["eps_max"]),
            "omega_err_peak": YIELD["omega_err_peak"] * (dev.half_width / PAPER_HALF_WIDTH)}


def _limits_of(row) -> dict:
    return yield_limits(row.get("device"))


def meets(row) -> bool:
    """The run meets the specification (``yield_limits`` of its device)."""
    for k, lim in _limits_of(row).items():
        v = row.get(k)
        if v is None or not (v <= lim):
            return False
    return True


def summarise(rows: list) -> dict:
    """Per tracker: runs, yield, and the worst case and median of each metric."""
    groups = {}
    for r in rows:
        groups.setdefault(label_of(r), []).append(r)
    out = {}
    for name, rs in groups.items():
        s = {"runs": len(rs), "yield": sum(meets(r) for r in rs) / len(rs),
             "warnings": sum(1 for r in rs if r.get("warnings")),
             "yield_limits": {str(d or "paper"): yield_limits(d) for d in sorted({r.get("device") for r in rs},
                                                                                   key=str)},
             "yield_units": YIELD_UNITS}
        for m in METRICS:
            v = np.array([np.nan if r.get(m) is None else r[m] for r in rs], dtype=float)
            s[f"{m}_worst"] = float(np.nanmax(v)) if np.isfinite(v).any() else float("nan")
            s[f"{m}_median"] = float(np.nanmedian(v)) if np.isfinite(v).any() else float("nan")
        worst = max(rs, key=lambda r: max((r.get(k) or 0) / lim for k, lim in _limits_of(r).items()))
        s["worst_key"] = worst["key"]
        out[name] = s
    return out


def print_summary(summary: dict, file=None):
    file = sys.stdout if file is None else file
    devices = {d: lim for s in summary.values() for d, lim in s.get("yield_limits", {"paper": YIELD}).items()}
    for d, lim in devices.items():
        crit = ", ".join(f"{k} <= {v:.4g}" for k, v in lim.items())
        print(f"yield: the fraction of runs with {crit} (V, V, rad/s{'' if d == 'paper' else f'; the device {d}'})",
              file=file)
    hdr = ["tracker", "runs", "yield"] + [f"{m} worst/median" for m in METRICS] + ["warned"]
    print("| " + " | ".join(hdr) + " |", file=file)
    print("|" + "---|" * len(hdr), file=file)
    for name, s in summary.items():
        cells = [name, str(s["runs"]), f"{100 * s['yield']:.1f} %"]
        cells += [f"{s[m + '_worst']:.4g} / {s[m + '_median']:.4g}" for m in METRICS]
        cells.append(str(s["warnings"]))
        print("| " + " | ".join(cells) + " |", file=file)


METRIC_UNITS = {"u_peak": "V", "eps_peak": "V", "omega_err_peak": "rad/s", "omega_err_rms": "rad/s"}
"""The unit of each of METRICS, for the figures' axes."""

PARAM_UNITS = {
    "duration": "s", "noise_floor": "V rms", "u_limit": "V", "rbs_amplitude": "V", "seed": "",
    "damping": "1", "resonance": "rad/s", "temp_coeff": "rad/s per °C", "gain": "V/V", "extra_pole": "rad/s",
    "delay": "s", "delay_temp_coeff": "s per °C", "feedthrough": "of abs(G) at resonance",
    "feedthrough_temp_coeff": "per °C", "damping_temp_coeff": "per °C", "gain_temp_coeff": "per °C",
    "extra_pole_temp_coeff": "per °C",
    "forgetting_factor": "1", "initial_covariance": "1", "reset_period_s": "s", "readout_period_s": "s",
    "omega_min": "rad/s", "omega_max": "rad/s", "omega_rate_limit": "rad/s per s", "noise_variance": "V²",
    "drift_b": "per sample", "drift_f": "per sample", "max_trace": "1", "stability_radius": "1", "outlier_gate": "scales",
    "scale_time": "samples", "sigma0": "V", "max_step": "per update", "sensor_guard_threshold": "V",
    "sensor_guard_max_hold_s": "s", "phase_kp": "half-widths per rad", "phase_ki": "half-widths per rad",
    "excitation_amplitude": "V", "excitation_hold_s": "s", "acquisition_rate": "rad/s per s",
    "acquisition_amplitude": "of A_x", "acquisition_quiet_s": "s", "acquisition_probe": "of A_x",
    "acquisition_crossing": "of the step",
}
"""The unit of each numeric setting a sweep may vary (the docs of SimConfig, Device and
TrackerSettings), for the figures' axes."""

_CATEGORICAL = ("seed",)
"""Settings drawn as categories (one slot per value), not on a continuous axis."""


def _axis_label(name: str, units: dict, offset: float | None = None) -> str:
    u = units.get(name, "")
    what = name if offset is None else f"{name} - {offset:.2f}"
    return f"{what} ({u})" if u else what


def _no_value_note(ax, rows, m):
    """Says so in the panel when no run has a value of metric ``m`` (e.g. a run shorter
    than the window it counts over), instead of an empty axis."""
    if any(isinstance(r.get(m), (int, float)) and math.isfinite(r[m]) for r in rows):
        return
    ax.text(0.5, 0.5, f"{m}: no value in any run\n(see the rows' notes: the window it counts over)",
            transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.3")


def plot_sweep(rows: list, swept: list, figdir) -> list:
    """Histograms of each metric, and each metric against each swept setting, per tracker.

    Every axis carries its unit; the yield limits are dashed red. A resonance (or
    another setting whose values are large beside their spread) is drawn as its
    offset from the paper's default, with few ticks; the seed, and any setting that
    is not a number, is drawn as categories (one slot per value, the trackers side
    by side), not on a continuous axis.
    """
    from matplotlib.ticker import MaxNLocator

    from .figures import _plt

    plt = _plt()
    figdir = Path(figdir)
    figdir.mkdir(parents=True, exist_ok=True)
    groups = {}
    for r in rows:
        groups.setdefault(label_of(r), []).append(r)
    value = lambda r, m: np.nan if r.get(m) is None else r[m]  # noqa: E731
    paths = []
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for ax, m in zip(axes.flat, METRICS):
        every = np.array([value(r, m) for r in rows], dtype=float)
        every = every[np.isfinite(every)]
        if len(every):  # one set of bins for every tracker, so that their bars compare
            lo, hi = float(every.min()), float(every.max())
            pad = 0.01 * (abs(lo) or 1.0) if hi == lo else 0.0
            edges = np.linspace(lo - pad, hi + pad, min(30, max(5, len(every) // 2)) + 1)
        for name, rs in groups.items():
            v = np.array([value(r, m) for r in rs], dtype=float)
            v = v[np.isfinite(v)]
            if len(v):
                ax.hist(v, bins=edges, alpha=0.6, label=name)
        for lim in {_limits_of(r)[m] for r in rows} if m in YIELD else ():
            ax.axvline(lim, color="r", ls="--", lw=1, label=f"limit {lim:.4g} {METRIC_UNITS[m]}")
        _no_value_note(ax, rows, m)
        ax.set_xlabel(_axis_label(m, METRIC_UNITS))
        ax.set_ylabel("runs")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle(f"{len(rows)} runs")
    fig.tight_layout()
    p = figdir / "histograms.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    defaults = _defaults()
    for param in swept:
        vals = [r.get(param) for r in rows]
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals if v is not None)
        categorical = param in _CATEGORICAL or not numeric
        if param in ("tracker", "mode"):
            continue  # the trackers are the groups of every panel
        offset = None
        if not categorical:
            x = np.array([np.nan if v is None else v for v in vals], dtype=float)
            d = defaults.get(param)
            span = np.nanmax(x) - np.nanmin(x) if np.isfinite(x).any() else 0.0
            if isinstance(d, float) and abs(d) >= 1e3 and span < 1e-2 * abs(d):
                offset = d
        cats = sorted({v for v in vals if v is not None}, key=lambda v: (str(type(v)), v)) if categorical else []
        slot = {v: i for i, v in enumerate(cats)}
        fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
        for ax, m in zip(axes.flat, METRICS):
            for gi, (name, rs) in enumerate(groups.items()):
                y = [value(r, m) for r in rs]
                if categorical:
                    shift = 0.0 if len(groups) == 1 else 0.3 * (gi / (len(groups) - 1) - 0.5)
                    x = [slot[r.get(param)] + shift if r.get(param) is not None else np.nan for r in rs]
                else:
                    x = [np.nan if r.get(param) is None else r[param] - (offset or 0.0) for r in rs]
                ax.plot(x, y, "o", ms=4, alpha=0.7, label=name)
            for lim in {_limits_of(r)[m] for r in rows} if m in YIELD else ():
                ax.axhline(lim, color="r", ls="--", lw=1, label=f"limit {lim:.4g} {METRIC_UNITS[m]}")
            _no_value_note(ax, rows, m)
            if categorical:
                ax.set_xticks(range(len(cats)))
                ax.set_xticklabels([str(c) for c in cats], rotation=0 if len(cats) <= 8 else 90)
                ax.set_xlim(-0.5, len(cats) - 0.5)
                ax.set_xlabel(f"{param} (each value a category)")
            else:
                ax.xaxis.set_major_locator(MaxNLocator(5))
                ax.ticklabel_format(axis="x", style="plain", useOffset=False)
                ax.set_xlabel(_axis_label(param, PARAM_UNITS, offset))
            ax.set_ylabel(_axis_label(m, METRIC_UNITS))
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8)
        fig.suptitle(f"{len(rows)} runs: metrics against {param}")
        fig.tight_layout()
        p = figdir / f"vs-{param}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
