"""The resotrack command: JSON contract, errors without tracebacks, figures and traces."""

import json
import subprocess
import sys

import numpy as np
import pytest

from resotrack.cli import main


def run_cli(*args):
    p = subprocess.run([sys.executable, "-m", "resotrack.cli", *args], capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


def test_simulate_json_contract(tmp_path):
    out = tmp_path / "r.json"
    assert main(["simulate", "--duration", "35", "--seed", "3", "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    for key in ("u_peak", "eps_peak", "omega_err_peak", "omega_err_rms", "samples", "wall_s"):
        assert key in d, key
    assert d["samples"] == 35 * 62500
    assert d["u_peak"] < 0.3 and d["omega_err_peak"] < 1.0


def test_fixed_reference_has_zero_frequency_error_at_nominal(tmp_path):
    out = tmp_path / "f.json"
    assert main(["simulate", "--no-adapt", "--duration", "31", "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["omega_err_peak"] < 1e-5 and d["mode"] == "fixed"


def test_same_seed_same_json(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for p in (a, b):
        assert main(["simulate", "--duration", "5", "--seed", "9", "--json", str(p), "--quiet"]) == 0
    da, db = json.loads(a.read_text()), json.loads(b.read_text())
    da.pop("wall_s"), db.pop("wall_s")
    assert da == db


def test_figures_and_traces(tmp_path):
    assert main(["simulate", "--oracle", "--duration", "2", "--figures", str(tmp_path / "fig"),
                 "--npz", str(tmp_path / "t.npz"), "--quiet"]) == 0
    assert (tmp_path / "fig" / "oracle.png").stat().st_size > 10_000
    z = np.load(tmp_path / "t.npz")
    assert len(z["u_max"]) == 200 and json.loads(str(z["metrics"]))["samples"] == 125000


@pytest.mark.parametrize(
    "args, needle",
    [
        (["simulate", "--profile", "MISSING.csv"], "cannot read"),
        (["simulate", "--duration", "-3"], "--duration"),
        (["simulate", "--seed", "abc"], "--seed"),
        (["simulate", "--noise-floor", "nan"], "--noise-floor"),
        (["simulate", "--no-adapt", "--oracle"], "not allowed"),
        (["simulate", "--scenario", "moon"], "--scenario"),
    ],
)
def test_bad_input_is_one_line_no_traceback(args, needle):
    code, out, err = run_cli(*args)
    assert code == 2
    assert needle in err
    assert "Traceback" not in err


def test_malformed_profile_names_the_line(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("time_s,temperature_c\n0,30\n5,hot\n")
    code, _, err = run_cli("simulate", "--profile", str(p))
    assert code == 2 and "line 3" in err and "Traceback" not in err


def test_out_of_spec_profile_warns(tmp_path):
    p = tmp_path / "fast.csv"
    p.write_text("time_s,temperature_c\n0,30\n1,31\n2,31\n")
    code, _, err = run_cli("simulate", "--profile", str(p), "--quiet")
    assert code == 0 and "warning" in err and "rate" in err
