"""The ``resotrack`` command: simulate the drive loop, run the paper's comparison.

    resotrack simulate [--scenario nominal|thermal] [--profile FILE.csv] [--duration S]
                       [--no-adapt | --oracle] [--noise-floor V] [--seed N] [--json FILE]
                       [--precision f64|f32] [--device FILE.toml --controller FILE.json]
    resotrack run [--out DIR] [--device FILE.toml --controller FILE.json]
    resotrack track FILE [--rate HZ] [--tracker NAME] [--json OUT] [--out DIR] [--figures DIR] [--scale V]
                    [--resonance RAD_S --damping XI --gain K --extra-pole RAD_S]
    resotrack trackers [NAME] [--json]
    resotrack sweep SPEC.toml --out DIR [--workers N] [--scheduler ADDRESS [--security FILE.toml]]
    resotrack identify RECORDING [--rate HZ] --out DEVICE.toml [--json FILE] [--figures DIR]
    resotrack design --out CONTROLLER.json (--device FILE | --rate HZ (--window LO HI | --window-half-widths N)) [device]

Errors are reported in one line on stderr (exit status 2), never as a traceback.
Every JSON file is strict JSON (a number that is not finite is ``null``, with a
note). Output paths follow one rule (``_output``): a missing folder is created
inside the working directory, or as the folder named by --out/--figures when its
parent exists; anywhere else it is an error, before anything runs.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
import warnings
from pathlib import Path

# Nothing heavy at import: ``resotrack --version`` and ``--help`` parse with argparse alone
# (``_parser(light=True)``); numpy, the core and the scenarios are imported by the subcommand
# that needs them (``tests/test_cli_e2e.py`` checks it, docs/cli-timings.md measures it).

NOISE_FLOOR_MAX = 1.0
"""Largest --noise-floor accepted, V rms: twice the 0.5 V reference, beyond any read-out that still tracks."""


COMMANDS = {
    "simulate": "simulate one run of the drive loop",
    "run": "the thermal scenario with and without adaptation, side by side",
    "evaluate": "every tracker against the oracle loop over profiles, floors and seeds",
    "sweep": "many runs from a TOML spec on Dask; results in DIR/results.parquet",
    "track": "run a tracker on a recording of u and x",
    "trackers": "the named trackers' settings (the core's presets)",
    "fig2": "draw Fig. 2 (|G| and |K|) of the shipped controller",
    "identify": "the nominal model (a device file) from a recording of u and x",
    "design": "synthesise and check the H-infinity drive controller for a device (design extra)",
}
"""Every subcommand and its line in ``resotrack --help``, in that order: the one list both
the light parser and the full one read."""


def _dumps(obj, **kw):
    """Strict JSON text of ``obj`` (``resotrack.jsonout.dumps``, imported on first use)."""
    from .jsonout import dumps

    return dumps(obj, **kw)


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def _seed(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not 0 <= v < 2**64:
        raise argparse.ArgumentTypeError(f"must be in [0, 2**64), got {v}")
    return v


def _number(text, ok, bound):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (math.isfinite(v) and ok(v)):
        raise argparse.ArgumentTypeError(f"must be finite and {bound}, got {text!r}")
    return v


def _nonneg(text):
    return _number(text, lambda v: v >= 0, ">= 0")


def _positive(text):
    return _number(text, lambda v: v > 0, "> 0")


def _noise_floor(text):
    return _number(text, lambda v: 0 <= v <= NOISE_FLOOR_MAX, f"in [0, {NOISE_FLOOR_MAX:g}] V rms")


def _output(flag, path, folder=False):
    """The output path ``path`` of option ``flag`` as a Path, its folder ready.

    The one rule for every output: a missing folder is created when it lies inside
    the working directory; outside it, only the folder an option names itself
    (``folder=True``: --out DIR, --figures DIR), and only when its parent exists.
    Anything else is a CliError, raised before any work starts. A file option
    refuses an existing directory, and an .npz option a name numpy would change.
    """
    p = Path(path)
    if folder:
        target = p
        if p.exists() and not p.is_dir():
            raise CliError(f"{flag}: {p} exists and is not a folder")
    else:
        if p.is_dir():
            raise CliError(f"{flag}: {p} is a folder; give a file name inside it")
        if flag in ("--npz", "--record") and p.suffix.lower() != ".npz":
            raise CliError(f"{flag}: the file name must end in .npz, got {p}")
        target = p.parent
    if target.is_dir():
        return p
    if target.exists():
        raise CliError(f"{flag}: {target} exists and is not a folder")
    cwd = Path.cwd().resolve()
    absolute = target.resolve()
    if absolute == cwd or cwd in absolute.parents or (folder and absolute.parent.is_dir()):
        target.mkdir(parents=True, exist_ok=True)
        return p
    raise CliError(f"{flag}: the folder {target} does not exist; resotrack creates folders only inside the "
                   f"working directory ({cwd}), so create it first")


def _finite(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def _add_device_options(s, fields=True):
    """--device FILE and the options that override its fields (--damping, --resonance,
    --temp-coeff, --gain, --extra-pole); the default device is the paper's
    (resotrack/data/paper.toml, resotrack.device.NOMINAL_DEVICE)."""
    from .device import NOMINAL_DEVICE as d

    g = s.add_argument_group("device (default: the paper's drive mode, resotrack/data/paper.toml)")
    g.add_argument("--device", metavar="FILE.toml", default=None,
                   help="the device file (docs/device-file.md): sample rate, resonance, damping, ...")
    if not fields:
        return
    # The default gain is negative and written in e-notation: let "--gain -5.46e-5" be a value
    # (argparse's own pattern for negative numbers has no exponent).
    s._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
    g.add_argument("--damping", type=_positive, default=None, metavar="XI",
                   help=f"damping ratio xi (the device file's; the paper's {d.damping:g})")
    g.add_argument("--resonance", type=_positive, default=None, metavar="RAD_S",
                   help=f"resonance omega_r at the reference temperature, rad/s ({d.resonance:.6f})")
    g.add_argument("--temp-coeff", type=_finite, default=None, metavar="RAD_S_PER_C",
                   help=f"d omega_r / dT, rad/s per °C ({d.temp_coeff:g})")
    g.add_argument("--gain", type=_finite, default=None, metavar="K", help=f"static gain k, V/V ({d.gain:g})")
    g.add_argument("--extra-pole", type=_positive, default=None, metavar="RAD_S",
                   help=f"instrumentation pole k_f, rad/s ({d.extra_pole:g})")
    # The drifts of a real drive loop (docs/drifts.md): each the device file's key of the same name, 0 if absent.
    g.add_argument("--delay", type=_nonneg, default=None, metavar="S",
                   help="front-end delay at the reference temperature, s, any fraction of a sample (0)")
    g.add_argument("--delay-temp-coeff", type=_finite, default=None, metavar="S_PER_C",
                   help="d delay / dT, s per °C (0)")
    g.add_argument("--feedthrough", type=_finite, default=None, metavar="R",
                   help="direct coupling u -> x, a signed ratio of the motional |G| at resonance at the "
                        "reference temperature, |R| < 0.5 (0)")
    for name, what in (("feedthrough", "the feedthrough"), ("damping", "the damping xi"), ("gain", "the gain k"),
                       ("extra-pole", "the instrumentation pole k_f")):
        g.add_argument(f"--{name}-temp-coeff", type=_finite, default=None, metavar="PER_C",
                       help=f"relative change of {what} per °C from the reference temperature (0)")


def _device(args):
    """The device of --device (default the paper's) with the field options applied."""
    from .device import NOMINAL_DEVICE, Device

    base = NOMINAL_DEVICE if getattr(args, "device", None) is None else Device.load(args.device)
    return base.with_overrides(**{k: getattr(args, k, None) for k in Device.FIELDS})


def _controller(args):
    """The drive controller of --controller FILE (``resotrack.controller.load``), or None
    (the shipped K_x, refused at another rate than the paper's)."""
    if getattr(args, "controller", None) is None:
        return None
    from .controller import load

    return load(args.controller)


def _add_controller_option(s):
    s.add_argument("--controller", metavar="FILE.json",
                   help="the drive controller's record (resotrack design --out; default the shipped K_x, the "
                        "paper's device's at 62.5 kHz), refused if designed for another device or rate")


def _parser(light=False):
    """The command line's parser. ``light``: the subcommands without their options, for
    ``resotrack --version``, ``--help`` and a missing or unknown command (imports nothing)."""
    from . import __version__

    p = argparse.ArgumentParser(prog="resotrack", description="Resonance tracking for MEMS gyroscope drive loops.")
    p.add_argument("--version", action="version", version=f"resotrack {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    if light:
        for name, text in COMMANDS.items():
            sub.add_parser(name, help=text)
        return p
    for add in (_simulate_parser, _run_parser, _evaluate_parser, _sweep_parser, _track_parser, _trackers_parser,
                _design_parser, _fig2_parser, _identify_parser):
        add(sub)
    return p


def _simulate_parser(sub):
    """The options of ``resotrack simulate``."""
    from . import _core, scenarios

    s = sub.add_parser("simulate", help=COMMANDS["simulate"])
    s.add_argument("--scenario", choices=sorted(scenarios.SCENARIOS), default="nominal",
                   help="nominal: 70 s at 30 °C; thermal: 30 -> 70 °C at 0.05 °C/s")
    s.add_argument("--profile", metavar="FILE.csv", help="temperature profile (header time_s,temperature_c) instead of the scenario's")
    s.add_argument("--duration", type=_positive, metavar="S", help="simulated time, s (default: the profile's)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--no-adapt", action="store_true", help="keep the reference at the nominal frequency")
    g.add_argument("--oracle", action="store_true", help="generate the reference at the true omega_r(t) (no RBS)")
    s.add_argument("--tracker", choices=sorted(scenarios.TRACKERS), default=None,
                   help=f"estimation scheme of the adaptive loop ({scenarios.DEFAULT_TRACKER}); "
                        "refused with --no-adapt and --oracle, which use none")
    s.add_argument("--precision", choices=_core.PRECISIONS, default=_core.PRECISIONS[0],
                   help="the float type the tracker runs in (f64): f32 is the drive card's float32 tracker "
                        "(pll, robust and the other pole locks but the hybrid; see resotrack.simulation.float32_trackers); "
                        "the plant, noise, controller and metrics stay float64")
    s.add_argument("--noise-floor", type=_noise_floor, default=None, metavar="V",
                   help=f"white read-out floor, V rms (the device file's: the paper's 1e-4; at most {NOISE_FLOOR_MAX:g})")
    s.add_argument("--u-limit", type=_positive, default=None, metavar="V",
                   help="actuator saturation, V (the device file's u_limit: the paper's 10)")
    s.add_argument("--seed", type=_seed, default=0, metavar="N")
    _add_controller_option(s)
    s.add_argument("--rbs-amplitude", type=_nonneg, default=None, metavar="V",
                   help="the excitation's amplitude, V (default: the tracker's, 0.02 for the RPE trackers, "
                        "none for pll and hybrid; 0 turns it off)")
    s.add_argument("--excitation", choices=("rbs", "narrowband", "none"), default=None,
                   help="the excitation added to u: the paper's white RBS, a narrow band around the reference "
                        "(an RBS level held 0.125 s modulating the reference's cosine), or none (default: the tracker's)")
    s.add_argument("--fault", action="append", default=[], metavar="KIND:START:DURATION",
                   help="inject a fault (repeatable): dropout, freeze, spike, saturate, freq-step, no-excitation")
    s.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    s.add_argument("--npz", metavar="FILE", help="write the per-block traces as .npz")
    s.add_argument("--record", metavar="FILE.npz",
                   help="write the per-sample u (applied, after saturation) and x (measured), V, with ts, "
                        "for `resotrack track`")
    s.add_argument("--figures", metavar="DIR", help="write PNG figures into DIR")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_device_options(s)


def _run_parser(sub):
    """The options of ``resotrack run``."""
    r = sub.add_parser("run", help=COMMANDS["run"])
    r.add_argument("--out", default="out", metavar="DIR", help="folder for figures and JSON (out)")
    r.add_argument("--duration", type=_positive, metavar="S", help="simulated time, s (default: the profile's)")
    r.add_argument("--noise-floor", type=_noise_floor, default=None, metavar="V",
                   help=f"white read-out floor, V rms (the device file's: the paper's 1e-4; at most {NOISE_FLOOR_MAX:g})")
    r.add_argument("--seed", type=_seed, default=0, metavar="N")
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_controller_option(r)
    _add_device_options(r, fields=False)


def _evaluate_parser(sub):
    """The options of ``resotrack evaluate``."""
    from . import scenarios

    e = sub.add_parser("evaluate", help=COMMANDS["evaluate"])
    e.add_argument("--profiles", default="full-cycle,slow-cycle,range-ends",
                   help="comma-separated: full-cycle, slow-cycle, range-ends, or CSV files")
    e.add_argument("--floors", default="0,1e-4,1e-3",
                   help=f"comma-separated noise floors, V rms (each at most {NOISE_FLOOR_MAX:g})")
    e.add_argument("--seeds", type=int, default=5, metavar="N", help="seeds 0..N-1 (5)")
    e.add_argument("--trackers", default=f"fixed,paper,robust,{scenarios.DEFAULT_TRACKER}", help="comma-separated tracker names, 'fixed', 'oracle'")
    e.add_argument("--duration", type=_positive, metavar="S",
                   help="cut every profile to S seconds (more than the 30 s before the frequency error counts)")
    e.add_argument("--jobs", type=int, default=2, metavar="N", help="runs in parallel (2)")
    e.add_argument("--out", default="out/evaluate", metavar="DIR")
    _add_controller_option(e)
    _add_device_options(e, fields=False)


def _sweep_parser(sub):
    """The options of ``resotrack sweep``."""
    w = sub.add_parser("sweep", help=COMMANDS["sweep"],
                       description="Runs the cross product of the spec's [grid] (times its [random] samples) on "
                                   "Dask distributed: a LocalCluster on 127.0.0.1 with one worker process per core, "
                                   "or --scheduler. Re-running resumes (rows present are not run again).")
    w.add_argument("spec", metavar="SPEC.toml", help="[base] settings, [grid] lists, [random] distributions")
    w.add_argument("--out", required=True, metavar="DIR", help="results.parquet, parts/, figures/, summary.json")
    w.add_argument("--workers", type=int, default=None, metavar="N", help="local worker processes (one per core)")
    w.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler, tcp://HOST:PORT or tls://HOST:PORT (instead of a local cluster)")
    w.add_argument("--security", metavar="FILE.toml",
                   help="TLS for a tls:// scheduler: ca_file, cert, key (PEM paths, relative to the file)")
    w.add_argument("--no-figures", action="store_true", help="no figures")
    w.add_argument("--quiet", action="store_true", help="no progress bar")


def _track_parser(sub):
    """The options of ``resotrack track``."""
    from . import _core, scenarios

    k = sub.add_parser("track", help=COMMANDS["track"])
    k.add_argument("file", help="recording: .npz/.npy (u, x), .csv (header u,x), .wav (2 channels), .h5 (u, x), "
                                ".mat (u, x, fs or ts)")
    k.add_argument("--rate", type=_positive, default=None, metavar="HZ",
                   help="the sample rate, Hz: required for .npy and .csv (which store none); must agree with a "
                        "rate the file stores")
    k.add_argument("--tracker", default=None, choices=list(scenarios.TRACKERS),
                   help="default: the recording's own loop's tracker (a replay), else "
                        "the best at observing a foreign drive (robust)")
    k.add_argument("--scale", type=_positive, default=None, metavar="V", help="V per full scale of an integer WAV")
    k.add_argument("--precision", choices=_core.PRECISIONS, default=None,
                   help="the tracker's float type (default: the recording's loop's, else f64): f32 replays the "
                        "drive card's float32 tracker")
    k.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    k.add_argument("--out", metavar="DIR", help="write the read-outs (readouts.csv) and the summary here")
    k.add_argument("--figures", metavar="DIR", help="draw omega, damping and prediction error here")
    k.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_device_options(k)
    # No device given is not the paper's device in silence: track_file decides (the recording's own, or
    # the paper's at the paper's rate only), so every device option starts unset here.
    k.set_defaults(**{name: None for name in ("damping", "resonance", "temp_coeff", "gain", "extra_pole")})


def _trackers_parser(sub):
    """The options of ``resotrack trackers``."""
    t = sub.add_parser("trackers", help=COMMANDS["trackers"])
    t.add_argument("name", nargs="?", help="one tracker (default: all)")
    t.add_argument("--json", action="store_true", help="as JSON")
    _add_device_options(t)


def _design_parser(sub):
    """The options of ``resotrack design``."""
    d = sub.add_parser("design", help=COMMANDS["design"],
                       description="The synthesis of the shipped K_x (resotrack.synthesis) for the device, its "
                                   "weights scaled from the device's half-width, window and sample rate; checked "
                                   "over the window (resotrack.verification) and refused, naming the failed check, "
                                   "if one fails. Needs the design extra (python-control, slycot).")
    d.add_argument("--out", required=True, metavar="CONTROLLER.json", help="write the controller record here")
    d.add_argument("--rate", type=_positive, default=None, metavar="HZ",
                   help="the controller's sample rate, Hz (needed without --device; with it, the device file's)")
    wg = d.add_mutually_exclusive_group()
    wg.add_argument("--window", type=_positive, nargs=2, metavar=("LO", "HI"),
                    help="operating window of the resonance, rad/s: every plant in it must be stabilised "
                         "(needed without --device; with it, the device file's window)")
    wg.add_argument("--window-half-widths", type=_positive, metavar="N",
                    help="operating window: the resonance +- N half-widths (xi omega_r)")
    d.add_argument("--duration", type=_positive, metavar="S",
                   help="length of the nominal check runs, s (default: the paper's 70 s)")
    d.add_argument("--seed", type=_seed, default=0, metavar="N", help="noise seed of the nominal runs (0)")
    d.add_argument("--fig", metavar="FILE.png", help="also draw Fig. 2 (|G| and |K|) for the device here")
    _add_device_options(d)


def _fig2_parser(sub):
    """The options of ``resotrack fig2``."""
    f = sub.add_parser("fig2", help=COMMANDS["fig2"])
    f.add_argument("--out", default="out/fig2.png", metavar="FILE.png")


def _identify_parser(sub):
    """The options of ``resotrack identify``."""
    i = sub.add_parser("identify", help=COMMANDS["identify"],
                       description="A prediction-error fit of eq. (6)'s third-order model to recorded u and x "
                                   "(resotrack.identify); refused, with the numbers, when the data cannot tell "
                                   "the resonance (record a slow sweep across it).")
    i.add_argument("file", metavar="RECORDING", help="recording of u and x (.npz, .npy, .csv, .wav, .h5)")
    i.add_argument("--rate", type=_positive, default=None, metavar="HZ",
                   help="sample rate, Hz: needed when the file stores none (.npy, .csv)")
    i.add_argument("--scale", type=_positive, default=None, metavar="V", help="V per full scale of an integer WAV")
    i.add_argument("--out", required=True, metavar="DEVICE.toml", help="the device file to write")
    i.add_argument("--json", metavar="FILE", help="write the fit (and a refusal's numbers) as JSON")
    i.add_argument("--figures", metavar="DIR", help="the measured frequency response with the model's (Bode)")
    g = i.add_argument_group("what a recording cannot tell (written into the device file)")
    g.add_argument("--window", type=_pair, metavar="LO,HI", help="where the resonance can be, rad/s")
    g.add_argument("--drift-rate", type=_positive, metavar="RAD_S_PER_S", help="its fastest drift, rad/s per s")
    g.add_argument("--drive-amplitude", type=_positive, metavar="V", help="the reference's amplitude A_x, V")
    g.add_argument("--u-limit", type=_positive, metavar="V", help="the actuator's rail, V")
    g.add_argument("--name", default=None, help="the device's label (default: the file's stem)")


def _pair(text):
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be two numbers LO,HI, got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise argparse.ArgumentTypeError(f"must be finite with 0 < LO < HI, got {text!r}")
    return (lo, hi)


def _print_table(rows: dict, file=None):
    file = file or sys.stdout  # the stream of the time of the call (not of the import)
    keys = [("u_peak", "V", "{:.4g}"), ("eps_peak", "V", "{:.4g}"), ("omega_err_peak", "rad/s", "{:.4g}"),
            ("omega_err_rms", "rad/s", "{:.4g}"), ("saturated_samples", "", "{:d}"), ("wall_s", "s", "{:.2f}")]
    w = max(12, *(len(k) for k in rows))
    print(f"{'metric':<22}" + "".join(f"{k:>{w + 2}}" for k in rows), file=file)
    for key, unit, fmt in keys:
        label = f"{key} ({unit})" if unit else key
        cells = []
        for m in rows.values():
            v = m.get(key)
            cells.append(f"{'-' if v is None else fmt.format(v):>{w + 2}}")
        print(f"{label:<22}" + "".join(cells), file=file)


def _simulate(args):
    from . import _core, scenarios
    from .figures import plot_omega, plot_runs
    from .simulation import simulate

    from .simulation import Fault

    mode = "fixed" if args.no_adapt else "oracle" if args.oracle else "adaptive"
    if args.tracker is not None and mode != "adaptive":
        raise CliError(f"--tracker {args.tracker}: has no effect with --{'no-adapt' if args.no_adapt else 'oracle'} "
                       "(no tracker sets the reference); drop one of the two")
    if args.precision != _core.PRECISIONS[0] and mode != "adaptive":
        raise CliError(f"--precision {args.precision}: has no effect with --{'no-adapt' if args.no_adapt else 'oracle'} "
                       "(no tracker runs); drop one of the two")
    faults = tuple(Fault.parse(f) for f in args.fault)
    cfg = scenarios.make_config(args.scenario, args.profile, args.duration, mode, args.noise_floor, args.seed,
                                args.tracker or scenarios.DEFAULT_TRACKER, u_limit=args.u_limit, faults=faults,
                                rbs_amplitude=args.rbs_amplitude, excitation=args.excitation, device=_device(args),
                                precision=args.precision, controller=_controller(args))
    for f in faults:
        if f.end_s > cfg.duration:
            warnings.warn(f"--fault {f.kind}:{f.start_s:g}:{f.duration_s:g}: ends at {f.end_s:g} s, after the run "
                          f"({cfg.duration:g} s), so its recovery cannot be seen")
    paths = {flag: _output(flag, v) for flag, v in (("--json", args.json), ("--npz", args.npz),
                                                     ("--record", args.record)) if v}
    if args.figures:
        _output("--figures", args.figures, folder=True)
    res = simulate(cfg, progress=not args.quiet, record=paths.get("--record"))
    summary = res.summary()
    if args.controller:
        summary["controller_file"] = str(args.controller)
    for note in summary.get("notes", []):
        warnings.warn(note)
    label = cfg.tracker.name if mode == "adaptive" else mode
    if cfg.precision != _core.PRECISIONS[0]:
        label = f"{label} ({cfg.precision})"
    _print_table({label: summary})
    for f in summary.get("faults", []):
        rec = "never" if f["recovered_s"] is None else f"{f['recovered_s']:.2f} s"
        print(f"fault {f['kind']} at {f['start_s']:g} s for {f['duration_s']:g} s: recovered after {rec}")
    if args.json:
        _write(paths["--json"], _dumps(summary, indent=2) + "\n")
    if args.npz:
        res.save_npz(paths["--npz"])
    if args.figures:
        d = Path(args.figures)
        plot_runs({label: res}, d / f"{mode}.png", title=f"{cfg.profile.name}, {label}")
        plot_omega(res, d / f"{mode}-omega.png", title=f"{cfg.profile.name}, {label}")
    return 0


def _write(path, text):
    """Writes ``text`` to ``path``, whose folder ``_output`` has made ready."""
    Path(path).write_text(text)


def _run(args):
    from concurrent.futures import ThreadPoolExecutor

    from . import scenarios
    from .figures import plot_omega, plot_runs
    from .simulation import simulate

    runs = {
        "fixed": dict(mode="fixed"),
        "paper": dict(mode="adaptive", tracker="paper"),
        scenarios.DEFAULT_TRACKER: dict(mode="adaptive", tracker=scenarios.DEFAULT_TRACKER),
        "oracle": dict(mode="oracle"),
    }
    device = _device(args)
    controller = _controller(args)
    cfgs = {k: scenarios.make_config("thermal", None, args.duration, noise_floor=args.noise_floor, seed=args.seed,
                                     device=device, controller=controller, **v)
            for k, v in runs.items()}
    out = _output("--out", args.out, folder=True)  # after the configurations: a refused one writes nothing
    t0 = time.perf_counter()
    print(f"thermal scenario: {next(iter(cfgs.values())).profile.name}, "
          f"{next(iter(cfgs.values())).duration:g} s simulated, seed {args.seed}", file=sys.stderr)
    # The core releases the GIL inside each block, so the runs share both cores.
    with ThreadPoolExecutor(max_workers=2) as pool:
        futs = {k: pool.submit(simulate, c, not args.quiet) for k, c in cfgs.items()}
        results = {k: f.result() for k, f in futs.items()}
    summaries = {k: r.summary() for k, r in results.items()}
    _print_table(summaries)
    print(f"(paper's nominal performance: u_peak 0.2 V, eps_peak 0.015 V; wall time {time.perf_counter() - t0:.1f} s)")
    _write(out / "run.json", _dumps(summaries, indent=2) + "\n")
    plot_runs(results, out / "thermal.png", title="thermal scenario: " + ", ".join(results))
    for k in results:
        if k != "fixed":
            plot_omega(results[k], out / f"thermal-omega-{k}.png", title=f"thermal scenario, {k}")
    print(f"figures and run.json in {out}/")
    return 0


def _evaluate(args):
    from . import _core, evaluation, scenarios, thermal
    from .figures import plot_omega

    std = evaluation.standard_profiles()
    profiles = {}
    for name in filter(None, (p.strip() for p in args.profiles.split(","))):
        if name not in std and not Path(name).is_file():
            raise CliError(f"--profiles: unknown profile {name!r} (known: {', '.join(std)}; "
                           "or the path of a CSV file time_s,temperature_c)")
        if name not in std:
            thermal.read_csv(name)  # a malformed file is one line here; simulate() warns if out of spec
        profiles[name if name in std else Path(name).stem] = name
    try:
        floors = [float(f) for f in args.floors.split(",") if f.strip()]
    except ValueError:
        raise CliError(f"--floors: must be comma-separated numbers, got {args.floors!r}") from None
    if any(not (math.isfinite(f) and 0 <= f <= NOISE_FLOOR_MAX) for f in floors):
        raise CliError(f"--floors: each must be finite and in [0, {NOISE_FLOOR_MAX:g}] V rms, got {args.floors!r}")
    err_from = _core.BENCH_DEFAULTS["omega_err_from_s"]
    if args.duration is not None and args.duration <= err_from:
        raise CliError(f"--duration: must be more than {err_from:g} s, when the frequency error starts to count "
                       f"(omega_err_from_s), got {args.duration:g}")
    trackers = [t.strip() for t in args.trackers.split(",") if t.strip()]
    for t in trackers:
        if t not in scenarios.TRACKERS and t not in ("fixed", "oracle"):
            raise CliError(f"--trackers: unknown tracker {t!r} (known: fixed, oracle, {', '.join(scenarios.TRACKERS)})")
    if args.seeds < 1 or args.jobs < 1:
        raise CliError("--seeds and --jobs: must be >= 1")
    from .simulation import check_loop_controller

    check_loop_controller(_controller(args), _device(args))  # a bad device or controller: one line, before any run
    out = _output("--out", args.out, folder=True)
    plot_key = lambda k: k.split("|")[2] == "0" and k.split("|")[3] != "fixed"
    runs, kept = evaluation.evaluate(profiles, floors, range(args.seeds), trackers, jobs=args.jobs, out=out,
                                     keep_traces=plot_key, duration_s=args.duration, device=args.device,
                                     controller=args.controller)
    rows = evaluation.summarise(runs)
    evaluation.print_table(rows)
    _write(out / "summary.json", _dumps(rows, indent=2) + "\n")
    for key, res in kept.items():
        p, floor, seed, t = key.split("|")
        plot_omega(res, out / f"omega-{p}-{floor}-{t}.png", title=f"{p}, floor {floor} V, {t}")
    print(f"summary.json, runs.jsonl and figures in {out}/")
    return 0


def _sweep(args):
    from . import sweep

    if args.workers is not None and args.workers < 1:
        raise CliError("--workers: must be >= 1")
    if args.scheduler is not None and args.workers is not None:
        raise CliError("--workers: only for the local cluster (not with --scheduler)")
    if args.security is not None and args.scheduler is None:
        raise CliError("--security: only with --scheduler tls://...")
    spec = sweep.load_spec(args.spec)
    runs = sweep.expand(spec)
    out = Path(args.out)
    if args.scheduler is not None and args.scheduler.startswith("tcp://") \
            and not args.scheduler.startswith(("tcp://127.", "tcp://localhost", "tcp://[::1]")):
        print("resotrack: warning: a tcp:// scheduler runs what any client that reaches it sends: "
              "keep it off untrusted networks (use tls://)", file=sys.stderr)
    cluster = None
    if args.scheduler is not None:
        cluster = sweep.Cluster(scheduler=args.scheduler, security=args.security)
    try:
        res = sweep.run_sweep(runs, out, cluster=cluster, workers=args.workers, progress=not args.quiet)
    finally:
        if cluster is not None:
            cluster.close()
    summary = sweep.summarise(res.rows)
    print(f"{spec.path}: {len(res.rows)} of {len(runs)} runs in {out}/results.parquet "
          f"({res.ran} run now, {len(res.rows) - res.ran} present; {res.wall_s:.1f} s)")
    sweep.print_summary(summary)
    _write(out / "summary.json", _dumps(summary, indent=2) + "\n")
    if not args.no_figures and res.rows:
        for p in sweep.plot_sweep(res.rows, spec.swept, out / "figures"):
            print(p)
    if res.failed:
        k, e = next(iter(res.failed.items()))
        print(f"resotrack: error: {len(res.failed)} run(s) did not finish (first: {k}: {e}); "
              f"the finished rows are kept: re-run the same command to run the rest", file=sys.stderr)
        return 1
    return 0


def _track(args):
    from .tracking import prepare_file, run_file

    # the recording and the tracker are checked first (headers only), so a refusal writes nothing
    rec, tracking = prepare_file(args.file, args.tracker, rate=args.rate, device=_track_device(args),
                                 device_rate=getattr(args, "device", None) is not None, scale=args.scale,
                                 precision=args.precision)
    paths = {flag: _output(flag, v, folder=flag != "--json")
             for flag, v in (("--json", args.json), ("--out", args.out), ("--figures", args.figures)) if v}
    res = run_file(rec, tracking, progress=not args.quiet)
    summary = res.summary()
    summary["file"] = str(args.file)
    used = res.status == 0
    print(f"{args.file}: {res.samples} samples ({res.samples * res.ts:g} s at {1 / res.ts:g} Hz), "
          f"{len(res.sample)} read-outs ({int(used.sum())} used), omega_ref_final {res.omega_ref_final:.4f} rad/s, "
          f"{summary['ns_per_sample'] or 0:.0f} ns per sample")
    print(f"{res.tracker}: " + ("replays the loop that made the recording (its reference was the drive)"
                                if res.drive == "replayed" else
                                "observes a foreign drive (its reference did not drive the recording: "
                                "sensor guard off)") + f"; device: {res.device_source}")
    if "acquisition_s" in summary:
        lock = summary["lock_s"]
        print(f"acquiring for {summary['acquisition_s']:.2f} s in all; "
              + ("still acquiring at the end" if lock is None else f"locked for good from {lock:.2f} s"))
    if args.json:
        _write(paths["--json"], _dumps(summary, indent=2) + "\n")
    if args.out:
        d = paths["--out"]
        res.save_csv(d / "readouts.csv")
        _write(d / "summary.json", _dumps(summary, indent=2) + "\n")
        print(f"readouts.csv and summary.json in {d}/")
    if args.figures:
        from .figures import plot_track

        p = plot_track(res, Path(args.figures) / f"track-{res.tracker}.png", title=f"{Path(args.file).name}, {res.tracker}")
        print(p)
    return 0


def _track_device(args):
    """The device given to ``track``: --device FILE (default the paper's) with its field options
    applied, or None if neither is given."""
    from .device import Device

    if args.device is None and not any(getattr(args, name) is not None for name in Device.FIELDS):
        return None
    return _device(args)


def _trackers(args):
    from . import scenarios

    names = list(scenarios.TRACKERS) if args.name is None else [args.name]
    for n in names:
        if n not in scenarios.TRACKERS:
            raise CliError(f"tracker: unknown {n!r} (known: {', '.join(scenarios.TRACKERS)})")
    from .simulation import TrackerSettings

    dev = _device(args)
    table = {n: TrackerSettings.preset(n, dev).settings() for n in names}
    if args.json:
        print(_dumps(table, indent=2))
        return 0
    default = scenarios.DEFAULT_TRACKER
    for n, d in table.items():
        print(f"{n}{' (default)' if n == default else ''}:")
        for k, v in d.items():
            print(f"  {k:<24} {'off' if v is None else v}")
    return 0


def _design(args):
    from .verification import RUN_DURATION, DesignTarget

    dev = _device(args)
    from_file = args.device is not None
    if args.rate is None and not from_file:
        raise CliError("--rate: needed (the controller's sample rate, Hz), or --device FILE whose sample_rate is used")
    if args.rate is not None and from_file and args.rate != dev.sample_rate:
        raise CliError(f"--rate: {args.rate:g} Hz contradicts the device file {args.device}'s sample_rate "
                       f"{dev.sample_rate:g} Hz; drop one")
    rate = dev.sample_rate if args.rate is None else args.rate
    if args.window is not None:
        window = tuple(args.window)
    elif args.window_half_widths is not None:
        hw = dev.damping * dev.resonance * args.window_half_widths
        window = (dev.resonance - hw, dev.resonance + hw)
    elif from_file:
        window = dev.omega_window
    else:
        raise CliError("--window: needed (LO HI rad/s, or --window-half-widths N), or --device FILE whose window "
                       "(or thermal law over its range) is used")
    try:
        target = DesignTarget(dev, 1.0 / rate, window)
    except ValueError as exc:
        field, _, text = str(exc).partition(": ")
        flag = {"ts": "--rate", "window": "--window" if args.window is not None else "--window-half-widths"}[field]
        raise CliError(f"{flag}: {text}") from None
    path = _output("--out", args.out)
    fig = _output("--fig", args.fig) if args.fig else None
    from .design import design_for
    from .synthesis import write_record

    try:
        rec = design_for(target, seed=args.seed, duration=args.duration or RUN_DURATION)
    except ImportError as exc:
        raise CliError(f"design: {exc}") from None
    for c in rec["checks"]:
        value = f"{c['value']:.6g}" if isinstance(c["value"], float) else c["value"]
        limit = f"{c['limit']:.6g}" if isinstance(c["limit"], float) else c["limit"]
        print(f"{c['name']:<24} {value:>14}  (limit {limit})  ok")
    write_record(rec, path)
    print(path)
    if fig is not None:
        from .controller import load
        from .verification import plot_fig2

        plot_fig2(fig, load(path), target)
        print(fig)
    return 0


def _fig2(args):
    from .design import plot_fig2

    plot_fig2(_output("--out", args.out))
    print(args.out)
    return 0


def _identify(args):
    from . import identify

    needed = {"--window": args.window, "--drift-rate": args.drift_rate, "--drive-amplitude": args.drive_amplitude,
              "--u-limit": args.u_limit}
    missing = [k for k, v in needed.items() if v is None]
    if missing:
        raise CliError(f"{missing[0]}: needed; a recording cannot tell how far and how fast the resonance moves, "
                       f"the drive's amplitude or the actuator's rail (give {' '.join(k + ' ...' for k in missing)})")
    out = _output("--out", args.out)
    paths = {flag: _output(flag, v, folder=flag == "--figures")
             for flag, v in (("--json", args.json), ("--figures", args.figures)) if v}
    rec, ts = identify.open_for_identify(args.file, rate=args.rate, scale=args.scale)
    u, x = rec.read()
    refused, model = None, None
    try:
        model = identify.identify(u, x, ts)
    except identify.IdentificationError as e:
        refused, model = e, e.model
    if model is not None:
        summary = dict(model.summary(), file=str(args.file), refused=None if refused is None else str(refused))
        if args.json:
            _write(paths["--json"], _dumps(summary, indent=2) + "\n")
        if args.figures:
            print(identify.plot_bode(model, u, x, Path(args.figures) / "identify-bode.png"))
    if refused is not None:
        raise refused
    device = model.to_device(window=args.window, drift_rate=args.drift_rate, drive_amplitude=args.drive_amplitude,
                             u_limit=args.u_limit, noise_floor=model.noise_rms,
                             name=args.name if args.name is not None else Path(args.out).stem)
    device.to_toml(out)
    hw = model.half_width
    print(f"{args.file}: {model.samples} samples at {model.sample_rate:g} Hz ({model.duration:g} s): "
          f"resonance {model.resonance:.4f} +- {model.sd_resonance:.2g} rad/s ({model.sd_resonance / hw:.2g} "
          f"half-widths), damping {model.damping:.5g} +- {100 * model.sd_damping / model.damping:.2g} %, "
          f"gain {model.gain:.5g}, extra pole {model.extra_pole:.5g} rad/s, "
          f"variance explained {100 * model.variance_explained:.4f} %")
    print(out)
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    args = _parser(light=command not in COMMANDS).parse_args(argv)
    from .thermal import ProfileError

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"resotrack: warning: {message}", file=sys.stderr)

    warnings.showwarning = show
    try:
        commands = {"simulate": _simulate, "run": _run, "evaluate": _evaluate, "track": _track,
                    "trackers": _trackers, "fig2": _fig2, "design": _design,
                    "sweep": _sweep, "identify": _identify}
        return commands[args.command](args)
    except BrokenPipeError:  # e.g. piped into head: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (ValueError, ProfileError, OSError, CliError) as e:  # RecordingError is a ValueError
        print(f"resotrack: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("resotrack: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
