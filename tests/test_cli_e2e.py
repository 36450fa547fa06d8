"""End to end: every subcommand of ``resotrack --help`` run as a process on a short case, the
files it promises (PNG non-empty, JSON strict), a refusal of each (exit 2, one line, no
traceback); the light start-up (``--version``/``--help`` import neither numpy, scipy,
matplotlib nor the core); ``resotrack.track`` stays the function whatever was imported.

A new subcommand fails ``test_every_subcommand_is_run_here`` until it has a case below.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import resotrack
from resotrack import cli

HEAVY = ("numpy", "scipy", "matplotlib", "resotrack._core", "dask", "pyarrow")


def run(*args, cwd):
    """(exit status, stdout, stderr) of ``python -m resotrack ARGS`` in ``cwd``."""
    p = subprocess.run([sys.executable, "-m", "resotrack", *map(str, args)], cwd=cwd, capture_output=True,
                       text=True, timeout=600)
    assert "Traceback" not in p.stderr, p.stderr
    return p.returncode, p.stdout, p.stderr


def strict_json(path: Path):
    """The JSON in ``path``; NaN, Infinity or a syntax error fails."""
    def refuse(token):
        raise AssertionError(f"{path}: {token} is not JSON")

    return json.loads(Path(path).read_text(), parse_constant=refuse)


def png(path: Path):
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5_000, path


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 3 s closed-loop recording (u, x, ts) in .npz, written by ``simulate --record``."""
    d = tmp_path_factory.mktemp("rec")
    code, _, err = run("simulate", "--duration", "3", "--record", "rec.npz", "--quiet", cwd=d)
    assert code == 0, err
    return d / "rec.npz"


SPEC = """[base]
scenario = "nominal"
duration = 2
tracker = "pll"

[grid]
seed = [0, 1]
"""

# subcommand -> (arguments of a short run, files it must write, arguments it must refuse, words of the refusal)
CASES = {
    "simulate": (["--duration", "35", "--json", "s.json", "--npz", "s.npz", "--record", "r.npz", "--figures", "fig",
                  "--quiet"],
                 ["s.json", "s.npz", "r.npz", "fig/adaptive.png", "fig/adaptive-omega.png"],
                 ["--no-adapt", "--tracker", "pll"], "--tracker pll"),
    "run": (["--duration", "35", "--out", "out", "--quiet"],
            ["out/run.json", "out/thermal.png", "out/thermal-omega-paper.png", "out/thermal-omega-pll.png",
             "out/thermal-omega-oracle.png"],
            ["--out", "spec.toml"], "--out"),
    "evaluate": (["--profiles", "full-cycle", "--duration", "35", "--seeds", "1", "--floors", "0", "--trackers", "pll",
                  "--jobs", "1", "--out", "ev"],
                 ["ev/summary.json", "ev/runs.jsonl", "ev/results.parquet", "ev/omega-full-cycle-0-pll.png",
                  "ev/omega-full-cycle-0-oracle.png"],
                 ["--profiles", "moon", "--duration", "35"], "--profiles"),
    "sweep": (["spec.toml", "--out", "sw", "--workers", "1", "--quiet"],
              ["sw/results.parquet", "sw/summary.json"],
              ["bad.toml", "--out", "sw-bad"], "colour"),
    "track": (["{rec}", "--tracker", "pll", "--json", "t.json", "--out", "tr", "--figures", "tr", "--quiet"],
              ["t.json", "tr/summary.json", "tr/readouts.csv", "tr/track-pll.png"],
              ["missing.npz"], "missing.npz"),
    "trackers": (["pll", "--json"], [], ["moon"], "moon"),
    "fig2": (["--out", "fig2.png"], ["fig2.png"], ["--out", "."], "--out"),
    "identify": (["{sweep}", "--out", "lab.toml", "--window", "59900,60100", "--drift-rate", "1",
                  "--drive-amplitude", "0.5", "--u-limit", "10", "--json", "id.json", "--figures", "idf"],
                 ["lab.toml", "id.json", "idf/identify-bode.png"],
                 ["{sweep}", "--out", "lab2.toml"], "--window"),
    "design": (["--out", "k.json", "--rate", "62500", "--window", "72748", "72828", "--duration", "5",
                "--fig", "k.png"], ["k.json", "k.png"],
               ["--out", "k2.json", "--rate", "62500", "--window", "72800", "72900"], "--window"),
}


def test_every_subcommand_is_run_here():
    assert set(CASES) == set(cli.COMMANDS)


@pytest.fixture(scope="module")
def sweep_recording(tmp_path_factory):
    """A 3 s slow sweep across a device that is not the paper's (60000 rad/s, Q 10000, 100 kHz), in .npz,
    from the independent generator ``benches/gen_device.py``: what ``identify`` is given in a lab."""
    d = tmp_path_factory.mktemp("sweep")
    p = subprocess.run([sys.executable, str(Path(__file__).resolve().parent.parent / "benches" / "gen_device.py"),
                        "sweep", str(d / "sweep.npz"), "--seconds", "3", "--seed", "3", "--resonance", "60000",
                        "--q", "10000", "--rate", "100000"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return d / "sweep.npz"


@pytest.mark.parametrize("command", list(CASES))
def test_subcommand_end_to_end(command, tmp_path, recording, sweep_recording):
    args, files, bad, needle = CASES[command]
    (tmp_path / "spec.toml").write_text(SPEC)
    (tmp_path / "bad.toml").write_text(SPEC.replace("[grid]", 'colour = "red"\n\n[grid]'))
    code, out, err = run(command, *(a.format(rec=recording, sweep=sweep_recording) for a in args), cwd=tmp_path)
    assert code == 0, err
    for f in files:
        p = tmp_path / f
        assert p.is_file() and p.stat().st_size > 0, f
        if p.suffix == ".png":
            png(p)
        elif p.suffix == ".json":
            strict_json(p)
    if command == "sweep":
        figures = list((tmp_path / "sw" / "figures").glob("*.png"))
        assert figures, "sweep wrote no figure"
        for p in figures:
            png(p)
    if command == "evaluate":
        lines = (tmp_path / "ev" / "runs.jsonl").read_text().splitlines()
        assert len(lines) == 2 and all(json.loads(ln)["key"] for ln in lines)  # pll and the oracle
    if command == "trackers":
        assert "pll" in json.loads(out)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    code, _, err = run(command, *(a.format(rec=recording, sweep=sweep_recording) for a in bad), cwd=tmp_path)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("resotrack: error:") and needle in err, err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before  # a refusal writes nothing


@pytest.mark.parametrize("flag", ["--version", "--help"])
def test_version_and_help_import_nothing_heavy(flag):
    code = ("import sys\nfrom resotrack.cli import main\ntry:\n    main([%r])\nexcept SystemExit as e:\n"
            "    assert e.code == 0, e.code\nprint(' '.join(sorted(sys.modules)))" % flag)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    loaded = p.stdout.split()
    assert not [m for m in loaded if m.split(".")[0] in HEAVY or m in HEAVY], loaded
    assert "resotrack.cli" in loaded


def test_track_imports_no_scipy(tmp_path):
    """`resotrack track` of a recording runs on numpy and the core alone (docs/cli-timings.md)."""
    rec = tmp_path / "r.npz"
    np.savez(rec, u=np.zeros(2000), x=np.zeros(2000), ts=1.6e-5)
    code = ("import sys\nfrom resotrack.cli import main\nassert main(['track', %r, '--quiet']) == 0\n"
            "print(' '.join(sorted(sys.modules)))" % str(rec))
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    loaded = p.stdout.split()
    assert "resotrack._core" in loaded and not [m for m in loaded if m.split(".")[0] == "scipy"]


def test_the_light_parser_lists_what_the_full_one_runs():
    def commands(parser):
        action = next(a for a in parser._actions if a.dest == "command")
        return {c.dest: c.help for c in action._choices_actions}

    assert commands(cli._parser(light=True)) == commands(cli._parser()) == cli.COMMANDS


def test_track_stays_the_function(recording):
    for info in pkgutil.walk_packages(resotrack.__path__, "resotrack."):
        if info.name != "resotrack.__main__":  # (it runs the command)
            importlib.import_module(info.name)
    with np.load(recording) as z:
        u, x = z["u"], z["x"]
    # the recording of the default loop (pll) replayed by pll, at its rate (no default rate)
    a = resotrack.track(u, x, tracker="pll", ts=resotrack.TS, replay=True)
    b = resotrack.track(u, x, tracker="pll", ts=resotrack.TS, replay=True)
    from resotrack import track

    assert callable(resotrack.track) and track is resotrack.track
    assert a.omega_ref_final == b.omega_ref_final and np.array_equal(a.omega_ref, b.omega_ref)
    assert resotrack.Tracking.__module__ == resotrack.TrackResult.__module__ == "resotrack.tracking"
