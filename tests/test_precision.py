"""The loop's tracker in float32 (issue 14): SimConfig(precision='f32'), the core's
ClosedLoop(precision=...) and `resotrack simulate --precision f32`.

The plant, the noise, the controller and the metrics stay float64; the float32
tracker (the drive card's phase lock) against the float64 one on the same run: the
issue's aim per run is omega_err_peak within 0.01 rad/s and u_peak within 2 %.
Deterministic (fixed seeds), no timing.
"""

import dataclasses
import json
import re
import subprocess
import sys

import pytest

import numpy as np

from resotrack import _core, scenarios
from resotrack.cli import main
from resotrack.plant import TS
from resotrack.simulation import SimConfig, build_loop, float32_trackers, simulate
from resotrack.thermal import through
from resotrack.device import Device

OMEGA_TOL = 0.01
"""rad/s: |omega_err_peak f32 - f64| (the issue's aim)."""
U_TOL = 0.02
"""relative: |u_peak f32 / f64 - 1| (the issue's aim)."""


def _ramp_40s(precision, seed=1, floor=1e-4):
    # 40 s: 5 s at 30 °C, then 0.05 °C/s (the thermal scenario's rate) to 31.75 °C.
    prof = through([30.0, 31.75], start_hold_s=5.0)
    cfg = scenarios.make_config(tracker="pll", duration_s=40.0, noise_floor=floor, seed=seed, precision=precision)
    return simulate(dataclasses.replace(cfg, profile=prof), progress=False)


@pytest.fixture(scope="module")
def ramp_runs():
    return {p: _ramp_40s(p) for p in ("f64", "f32")}


def test_float32_pll_keeps_to_float64_on_a_ramp(ramp_runs):
    a, b = ramp_runs["f64"].metrics, ramp_runs["f32"].metrics
    assert abs(b["omega_err_peak"] - a["omega_err_peak"]) < OMEGA_TOL
    assert abs(b["u_peak"] / a["u_peak"] - 1.0) < U_TOL
    # Both lock: no saturation, the reference on the resonance, the same read-out decisions' count.
    for m in (a, b):
        assert m["saturated_samples"] == 0 and m["omega_err_peak"] < 0.05
    assert b["readouts_used"] + b["readouts_refused"] + b["readouts_held"] == 4000
    assert abs(b["omega_ref_final"] - a["omega_ref_final"]) < OMEGA_TOL
    # The runs are not the same run: float32 is not float64 rounded at the end.
    assert b["omega_err_peak"] != a["omega_err_peak"]


def test_precision_is_recorded_and_float32_is_deterministic(ramp_runs):
    assert ramp_runs["f32"].summary()["precision"] == "f32"
    assert ramp_runs["f64"].summary()["precision"] == "f64"
    again = _ramp_40s("f32").metrics
    first = dict(ramp_runs["f32"].metrics)
    again.pop("wall_s"), first.pop("wall_s")
    assert json.dumps(again, sort_keys=True) == json.dumps(first, sort_keys=True)


def test_the_default_is_float64_and_unchanged():
    cfg = scenarios.make_config(tracker="pll", duration_s=1.0)
    assert cfg.precision == "f64" == _core.PRECISIONS[0]
    loop = build_loop(cfg)
    assert loop.precision == "f64"
    f32 = build_loop(dataclasses.replace(cfg, precision="f32"))
    assert f32.precision == "f32"
    # A float32 phase lock has no estimator: theta is the initial model, as float64 pll's.
    assert list(f32.theta) == list(loop.theta)


def test_float32_pole_lock_in_the_loop_reports_its_estimator():
    # robust in float32 inside ClosedLoop: theta is the float32 estimator's (it moves
    # off theta0, as float64's), and metrics() carries its counts (the sensor guard
    # holds 2,500 samples of the spike burst in both precisions).
    runs = {}
    for prec in ("f64", "f32"):
        loop = build_loop(scenarios.make_config(tracker="robust", duration_s=1.0, precision=prec, seed=1))
        theta0 = np.array(loop.theta)
        for b in range(12):
            loop.run_block(625, 72788.0, faults=_core.FAULT_KINDS["spike"] if b >= 8 else 0)
        runs[prec] = (np.array(loop.theta) - theta0, loop.metrics())
    (d64, m64), (d32, m32) = runs["f64"], runs["f32"]
    assert np.all(d32 != 0.0)
    assert np.allclose(d32, d64, rtol=1e-3, atol=1e-10)
    assert m32["estimator_held"] == m64["estimator_held"] == 2500


def test_float32_trackers_are_the_pole_and_phase_locks_but_the_hybrid():
    names = float32_trackers()
    assert "pll" in names and "robust" in names and "paper" in names and "robust-oe" in names
    # the hybrid, and the estimator forms float32 does not write
    # every tracker but the hybrid (every estimator form runs in float32)
    assert set(names) == set(scenarios.TRACKERS) - {"hybrid"}
    assert _core.runs_in_float32(scenarios.TRACKERS["robust"].settings())
    assert not _core.runs_in_float32(scenarios.TRACKERS["hybrid"].settings())


@pytest.mark.parametrize("bad", ["f16", "F32", "float32", "", None, 32])
def test_bad_precision_is_refused_naming_the_field(bad):
    cfg = scenarios.make_config(tracker="pll", duration_s=1.0)
    before = dataclasses.asdict(cfg)
    with pytest.raises(ValueError, match="precision"):
        dataclasses.replace(cfg, precision=bad)
    assert dataclasses.asdict(cfg) == before  # the config it came from is unchanged


def test_the_core_refuses_a_bad_precision_and_what_float32_cannot_run():
    cfg = scenarios.make_config(tracker="pll", duration_s=1.0)
    loop = build_loop(cfg)
    loop.run_block(625, 72788.0)
    before = (loop.samples, loop.omega_ref, loop.metrics()["u_peak"])
    kwargs = _loop_kwargs(cfg)
    with pytest.raises(ValueError, match=r"^precision: must be 'f64' or 'f32', got \"f16\""):
        _core.ClosedLoop(**kwargs, precision="f16")
    with pytest.raises(ValueError, match="^lock: must be 'pole' or 'phase'"):
        _core.ClosedLoop(**{**kwargs, "tracker": scenarios.TRACKERS["hybrid"].settings()}, precision="f32")
    _core.ClosedLoop(**{**kwargs, "tracker": scenarios.TRACKERS["robust-project"].settings()}, precision="f32")
    with pytest.raises(ValueError, match="^precision: must be 'f64' in the fixed and oracle modes"):
        _core.ClosedLoop(**{**kwargs, "bench": {**kwargs["bench"], "mode": "fixed"}}, precision="f32")
    # Nothing else changed.
    assert (loop.samples, loop.omega_ref, loop.metrics()["u_peak"]) == before


def _loop_kwargs(cfg):
    from resotrack.controller import shipped
    from resotrack.simulation import TS

    dev = cfg.device
    p0 = dev.plant_at(dev.resonance)
    return dict(
        bench=dict(ts=TS, u_limit=cfg.u_limit, mode=cfg.mode, omega_nominal=dev.resonance, amplitude=cfg.amplitude,
                   ramp_s=cfg.ramp_s, ramp=cfg.ramp, peaks_from_s=cfg.peaks_from_s,
                   omega_err_from_s=cfg.omega_err_from_s),
        plant=dict(xi=p0.xi, omega_n=p0.omega_n, k=p0.k, kf=p0.kf), controller=shipped().core(),
        noise=cfg.noise.core_args(TS), tracker=cfg.tracker.settings(), theta0=list(dev.theta(TS)),
        omega_start=dev.resonance, seed=0)


def test_simconfig_refuses_float32_where_no_float32_tracker_runs():
    # the message lists the trackers that can, by the core's rule (not a list restated here)
    from resotrack.simulation import float32_trackers

    can = re.escape(", ".join(float32_trackers()))
    with pytest.raises(ValueError, match=rf"precision: the tracker 'hybrid' .*cannot run in float32; .*: {can}$"):
        scenarios.make_config(tracker="hybrid", duration_s=1.0, precision="f32")
    with pytest.raises(ValueError, match="precision: 'f32' runs the adaptive loop's tracker; mode 'oracle'"):
        SimConfig(mode="oracle", duration_s=1.0, precision="f32")


def run_cli(*args):
    p = subprocess.run([sys.executable, "-m", "resotrack.cli", *args], capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


def test_cli_simulate_precision_f32(tmp_path):
    out = tmp_path / "r.json"
    assert main(["simulate", "--duration", "35", "--seed", "3", "--precision", "f32", "--json", str(out),
                 "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["precision"] == "f32" and d["tracker"]["name"] == "pll"
    assert d["samples"] == 35 * 62500 and d["u_peak"] < 0.3 and d["omega_err_peak"] < 1.0


def test_cli_simulate_robust_in_float32_keeps_to_float64(tmp_path):
    # The pole lock (RPE, eq. (8)) in float32 on the 70 s nominal scenario: the
    # issue's aim (omega_err_peak within 0.01 rad/s, u_peak within 2 %).
    res = {}
    for p in ("f64", "f32"):
        out = tmp_path / f"{p}.json"
        assert main(["simulate", "--tracker", "robust", "--seed", "4", "--precision", p, "--json", str(out),
                     "--quiet"]) == 0
        res[p] = json.loads(out.read_text())
    a, b = res["f64"], res["f32"]
    assert b["precision"] == "f32" and b["tracker"]["name"] == "robust"
    assert abs(a["omega_err_peak"] - b["omega_err_peak"]) < 0.01
    assert abs(b["u_peak"] / a["u_peak"] - 1) < 0.02
    assert b["omega_err_peak"] < 0.05


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--tracker", "hybrid", "--precision", "f32"], "cannot run in float32; the trackers that can: "),
        (["--no-adapt", "--precision", "f32"], "--precision f32: has no effect with --no-adapt"),
        (["--precision", "f16"], "argument --precision: invalid choice: 'f16'"),
    ],
)
def test_cli_refuses_what_float32_cannot_run_cleanly(tmp_path, args, needle):
    out = tmp_path / "r.json"
    code, stdout, err = run_cli("simulate", "--duration", "5", "--quiet", "--json", str(out), *args)
    assert code == 2
    last = err.strip().splitlines()[-1]  # the error is one line (argparse's comes after its usage)
    assert needle in last and last.startswith("resotrack") and "Traceback" not in err
    assert not out.exists()


# --------------------------------------------------------------- a recording in float32

@pytest.fixture(scope="module")
def thermal_recording(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec32")
    cfg = scenarios.make_config(scenario="thermal", tracker="robust", duration_s=40.0, noise_floor=3e-4, seed=2)
    simulate(cfg, progress=False, record=d / "r.npz")
    with np.load(d / "r.npz") as z:
        return d / "r.npz", np.asarray(z["u"]), np.asarray(z["x"])


# rad/s, every read-out's omega_ref. robust: its float32 read-out is spread over the 11
# samples before it (the reading is of theta 11 samples older than float64's), measured
# 2.1e-3 on this 0.3 mV recording (under 2e-3 when it solved at once; the loop's aim 0.01).
@pytest.mark.parametrize("name, tol", [("robust", 5e-3), ("pll", 1e-4)])
def test_track_in_float32_follows_float64_on_a_recording(thermal_recording, name, tol):
    from resotrack.tracking import track

    _, u, x = thermal_recording
    # replay=True for both: this compares float32 arithmetic with float64 on the same data (for pll the
    # recording's drive was robust's reference, which a foreign-drive observation would refuse)
    a, b = track(u, x, name, ts=TS, replay=True), track(u, x, name, ts=TS, replay=True, precision="f32")
    assert b.precision == "f32" and b.summary()["precision"] == "f32" and a.summary()["precision"] == "f64"
    assert np.array_equal(a.sample, b.sample) and np.array_equal(a.status, b.status)
    assert np.max(np.abs(a.omega_ref - b.omega_ref)) < tol
    if name == "robust":
        assert np.allclose(b.damping, a.damping, rtol=1e-2)
        assert np.all(np.isfinite(b.error_rms))


def test_tracker32_refuses_bad_input_with_nothing_changed():
    tr = scenarios.TRACKERS["robust"].build(Device.paper(), precision="f32")
    assert type(tr) is _core.Tracker and tr.precision == "f32"
    tr.run(np.zeros(100), np.zeros(100))
    before = (tr.samples, tr.omega_ref, list(tr.theta))
    with pytest.raises(ValueError, match="^x"):
        tr.run(np.zeros(3), np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="^x: expected the length"):
        tr.run(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="^u_prev"):
        tr.step(float("inf"), 0.0)
    assert (tr.samples, tr.omega_ref, list(tr.theta)) == before
    with pytest.raises(ValueError, match="^precision: the tracker 'hybrid'"):
        scenarios.TRACKERS["hybrid"].build(Device.paper(), precision="f32")
    with pytest.raises(ValueError, match="^precision: must be one of"):
        scenarios.TRACKERS["pll"].build(Device.paper(), precision="f16")


def test_cli_track_precision_f32(thermal_recording, tmp_path):
    path, _, _ = thermal_recording
    out = tmp_path / "t.json"
    assert main(["track", str(path), "--tracker", "robust", "--precision", "f32", "--quiet", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["precision"] == "f32" and d["tracker"] == "robust" and d["readouts"] == 4000
    code, _, err = run_cli("track", str(path), "--tracker", "hybrid", "--precision", "f32", "--quiet")
    assert code == 2 and "Traceback" not in err and "foreign drive" in err.strip().splitlines()[-1]
