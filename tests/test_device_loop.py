"""Your own device in the loop (issue 22, part 2): every simulation runs at the device's
sample rate with its controller, noise floor, thermal law and presets; the bench's
frequency rules are in its half-widths; what cannot run is refused in one line.

The device is ``benches/devices/lab12k.toml`` (12 kHz, Q 20000, 160 kHz sampling, a
thermal law of its own) with the controller ``resotrack design --device`` made for it
(``benches/devices/lab12k-controller.json``). Runs are a few seconds long."""

import ctypes
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from resotrack import _core, cli, scenarios, thermal
from resotrack.controller import load, shipped
from resotrack.device import NOMINAL_DEVICE, Device
from resotrack.noise import NoiseModel
from resotrack.simulation import (FREQ_STEP, LOCK_TOLERANCE, PAPER_HALF_WIDTH, Fault, SimConfig, TrackerSettings,
                                  build_loop, device_rad_s, simulate)

from test_ffi import track_exe  # noqa: F401 (the fixture: builds the C library)

ROOT = Path(__file__).resolve().parents[1]
DEVICE_FILE = ROOT / "benches" / "devices" / "lab12k.toml"
CONTROLLER_FILE = ROOT / "benches" / "devices" / "lab12k-controller.json"
DEV = Device.load(DEVICE_FILE)
K = load(CONTROLLER_FILE)


def _cfg(tracker="robust", seconds=4.0, temperature=None, **kw):
    c = scenarios.make_config(tracker=tracker, device=DEV, controller=K, duration_s=seconds,
                              omega_err_from_s=2.0, **kw)
    t = DEV.reference_temperature if temperature is None else temperature
    return dataclasses.replace(c, profile=thermal.constant(t, seconds))


def test_the_device_runs_at_its_own_rate_noise_and_presets():
    c = _cfg()
    assert c.ts == 1 / 160e3 and c.noise == NoiseModel.for_device(DEV) and c.noise.floor == DEV.noise_floor
    assert c.noise.sigma_lf == 0.0027 and c.noise.band == pytest.approx(100 * DEV.resonance / NOMINAL_DEVICE.resonance)
    assert c.tracker == TrackerSettings.preset("robust", DEV)
    r = simulate(c, progress=False)
    m = r.metrics
    assert m["samples"] == 4 * 160_000 and np.allclose(np.diff(r.t), 0.01)
    # locked on the device's resonance: to a hundredth of its half-width, the unit the JSON states
    assert m["half_width_rad_s"] == DEV.half_width
    assert m["omega_err_peak_half_widths"] == m["omega_err_peak"] / DEV.half_width < 0.01
    assert m["lock_s"] is not None and m["lock_s"] < 1.0 and m["saturated_s"] == 0.0
    assert m["lock_tolerance_rad_s"] == pytest.approx(m["lock_tolerance_half_widths"] * DEV.half_width, rel=1e-12)
    assert m["warnings"] == []
    s = r.summary()
    assert s["rate_hz"] == 160e3 and s["controller"]["ts"] == 1 / 160e3
    assert s["controller"]["window_rad_s"] == list(DEV.omega_window)
    again = simulate(c, progress=False)  # deterministic per seed
    assert np.array_equal(again.omega_ref, r.omega_ref) and np.array_equal(again.u_max, r.u_max)


@pytest.mark.parametrize("tracker", ["pll", "robust"])
def test_float32_runs_at_the_devices_rate(tracker):
    r = simulate(_cfg(tracker, 3.0, precision="f32"), progress=False)
    assert r.metrics["omega_err_peak_half_widths"] < 0.02 and r.metrics["lock_s"] is not None


@pytest.mark.parametrize("end", [0, 1])
def test_pll_started_cold_at_either_end_locks_through_the_designed_loop(end):
    # The tracker starts at the 25 °C resonance, 19.8 half-widths below the truth at 0 °C and
    # 27.9 above it at 60 °C; the designed loop's phase lags ~3 read-outs, so a fixed-step
    # sweep circles the resonance (±1.3 half-widths, u held at the acquisition's tenth), the
    # derived bisection locks (docs/device-loop.md, "pll at high Q").
    c = _cfg("pll", 3.0, temperature=DEV.temperature_range[end])
    assert c.tracker.acquisition_crossing == 0.5
    r = simulate(c, progress=False)
    m = r.metrics
    assert m["lock_s"] < 1.0 and m["omega_err_peak_half_widths"] < 0.01, m
    assert r.u_max[-1] > 0.3  # the full drive (0.323 V at resonance), not the acquisition's tenth
    if end == 1:
        fixed = dataclasses.replace(c, tracker=dataclasses.replace(c.tracker, acquisition_crossing=1.0))
        f = simulate(fixed, progress=False)
        err = np.abs(f.omega_ref - f.omega_r)[f.t >= 2.0].max() / DEV.half_width
        assert err > 0.5 and f.u_max[-1] < 0.1, (err, f.u_max[-1])


@pytest.mark.parametrize("device, controller, period", [(DEV, K, 1600), (NOMINAL_DEVICE, None, 625)])
def test_the_spike_fault_is_every_10_ms_at_ten_times_the_drive(device, controller, period):
    # 10 ms and 10 A_x: the paper's 625 samples and 5 V to the bit, lab12k's 1600 samples.
    c = scenarios.make_config(tracker="pll", mode="fixed", device=device, controller=controller, duration_s=1.0)
    loop = build_loop(c)
    loop.run_block(int(round(0.05 / c.ts)), float(device.resonance))  # |x| within A_x = 0.5 V
    _, tr = loop.run_block(4 * period, float(device.resonance), traces=True, faults=_core.FAULT_KINDS["spike"])
    at = np.flatnonzero(np.abs(tr["x"]) > 3.0)
    assert len(at) == 4 and np.all(np.diff(at) == period), at
    assert np.allclose(np.abs(tr["x"][at]), 10 * device.drive_amplitude, atol=0.6)
    assert np.all(np.sign(tr["x"][at][1:]) == -np.sign(tr["x"][at][:-1]))  # alternating


def test_peaks_count_from_the_devices_ramp_end():
    # The paper's 4 s ramp and peaks_from_s in the resonator's time constant: lab12k's 0.911 s.
    c = _cfg("pll", 2.0)
    ratio = PAPER_HALF_WIDTH / DEV.half_width
    assert c.peaks_from_s == c.ramp_s == pytest.approx(4.0 * ratio, rel=1e-12) and c.omega_err_from_s == 2.0
    paper = scenarios.make_config(tracker="pll")
    assert paper.peaks_from_s == 4.0 and paper.ramp_s == 4.0
    m = simulate(c, progress=False).metrics
    assert m["peaks_from_s"] == c.peaks_from_s and math.isfinite(m["u_peak"])


def test_a_sweeps_yield_is_in_its_devices_units():
    from resotrack import sweep
    from resotrack.verification import DesignTarget, limits

    paper_file = str(ROOT / "python" / "resotrack" / "data" / "paper.toml")
    assert sweep.yield_limits(None) == sweep.yield_limits(paper_file) == sweep.YIELD  # to the bit
    lim = sweep.yield_limits(str(DEVICE_FILE))
    assert lim["u_peak"] == pytest.approx(limits(DesignTarget(DEV, DEV.sample_period, DEV.omega_window))["u_max"])
    assert lim["u_peak"] == pytest.approx(0.4381, abs=1e-4) and lim["eps_peak"] == 0.02
    assert lim["omega_err_peak"] / DEV.half_width == pytest.approx(0.05 / PAPER_HALF_WIDTH, rel=1e-12)
    # lab12k's locked drive, 0.325 V, fails the paper's 0.25 V and meets its own 0.438 V
    row = {"tracker": "pll", "mode": "adaptive", "key": "k", "u_peak": 0.325, "eps_peak": 0.015,
           "omega_err_peak": 0.01}
    assert not sweep.meets(row) and sweep.meets({**row, "device": str(DEVICE_FILE)})
    s = sweep.summarise([{**row, "device": str(DEVICE_FILE)}])["pll"]
    assert s["yield"] == 1.0 and s["yield_limits"] == {str(DEVICE_FILE): lim} and "u_peak" in s["yield_units"]


def test_the_fixed_and_oracle_loops_use_the_device():
    cold = DEV.temperature_range[0]  # the resonance 25 °C x 1.5 rad/s above the nominal
    for mode in ("fixed", "oracle"):
        r = simulate(_cfg("paper", 2.0, temperature=cold, mode=mode), progress=False)
        want = DEV.resonance if mode == "fixed" else float(DEV.omega_r_at(cold))
        assert np.all(r.omega_ref == want), mode
        assert np.all(r.omega_r == DEV.omega_r_at(cold))


def test_rules_in_half_widths_are_the_papers_rad_s_on_the_papers_device():
    assert device_rad_s(LOCK_TOLERANCE, NOMINAL_DEVICE) == 1.0 and device_rad_s(FREQ_STEP, NOMINAL_DEVICE) == 5.0
    assert device_rad_s(FREQ_STEP, DEV) == pytest.approx(FREQ_STEP / PAPER_HALF_WIDTH * DEV.half_width, rel=1e-12)
    # a freq-step on the device is its half-widths: 11.64 of them
    c = dataclasses.replace(_cfg("pll", 3.0), faults=(Fault("freq-step", 1.0, 0),))
    r = simulate(c, progress=False)
    jump = r.omega_r[r.t >= 1.0][0] - r.omega_r[r.t < 1.0][-1]
    assert jump == pytest.approx(device_rad_s(FREQ_STEP, DEV), rel=1e-9)
    assert r.metrics["recovery_window_s"] == 1.0 and "faults" in r.metrics


def test_a_profile_beyond_the_controllers_window_warns_in_the_json(tmp_path):
    hot = DEV.temperature_range[1] + 10.0  # 15 rad/s below the window the controller was checked for
    with pytest.warns(UserWarning):
        r = simulate(_cfg("pll", 1.0, temperature=hot), progress=False)
    w = r.metrics["warnings"]
    assert len(w) == 1 and "leaves the band the controller was checked for" in w[0]
    assert f"{DEV.omega_window[0]:.2f}..{DEV.omega_window[1]:.2f}" in w[0]


def _other(**kw):
    return dataclasses.replace(DEV, **kw)


REFUSED = [
    # (what, device, controller, the words of the one line)
    ("no controller at another rate", DEV, None, ["controller: none given", "160000 Hz", "resotrack design"]),
    ("the shipped K_x at another rate", DEV, shipped(), ["controller: sampled every", "62500 Hz", "160000 Hz"]),
    ("designed for another rate", _other(sample_rate=200e3), K,
     ["controller: designed for", "160000 Hz", "200000 Hz", "resotrack design"]),
    ("designed for another device", _other(damping=3e-5), K,
     ["controller: designed for", "damping 2.5e-05", "damping 3e-05"]),
    ("designed for another device, the paper's", NOMINAL_DEVICE, K,
     ["controller: designed for", "resonance 75398.2", "resonance 72788.7", "62500 Hz"]),
    ("a device without a noise floor", _other(noise_floor=None), K, ["noise_floor: the device 'lab12k' states none"]),
]


@pytest.mark.parametrize("what,device,controller,words", REFUSED, ids=[r[0] for r in REFUSED])
def test_what_cannot_run_is_refused_naming_both(what, device, controller, words):
    with pytest.raises(ValueError) as e:
        SimConfig(profile=thermal.constant(25.0, 1.0), device=device, controller=controller)
    text = str(e.value)
    assert "\n" not in text and all(w in text for w in words), text


CLI_REFUSED = [
    (["simulate", "--device", str(DEVICE_FILE), "--duration", "1"], ["controller: none given", "resotrack design"]),
    (["simulate", "--controller", str(CONTROLLER_FILE), "--duration", "1"], ["controller: designed for", "62500 Hz"]),
    (["run", "--device", str(DEVICE_FILE), "--duration", "1"], ["controller: none given"]),
    (["evaluate", "--device", str(DEVICE_FILE), "--duration", "31"], ["controller: none given"]),
    (["design", "--device", str(DEVICE_FILE), "--rate", "62500", "--out", "k.json"],
     ["--rate: 62500 Hz contradicts", "160000 Hz"]),
    (["design", "--out", "k.json"], ["--rate: needed"]),
]


@pytest.mark.parametrize("argv,words", CLI_REFUSED, ids=[" ".join(a[:2]) + f" {i}" for i, (a, _) in enumerate(CLI_REFUSED)])
def test_the_cli_refuses_in_one_line_exit_2(argv, words, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main([*argv, *(["--quiet"] if argv[0] == "simulate" else [])]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("resotrack: error:"), err
    assert all(w in err for w in words), err
    assert not list(tmp_path.iterdir())  # nothing written


SWEEP_REFUSED = [
    ('[base]\ndevice = "missing.toml"\n[grid]\nseed = [0, 1]\n', "[base] device: no such file 'missing.toml'"),
    ('[grid]\ndevice = ["missing.toml"]\nseed = [0]\n', "[grid] device: no such file 'missing.toml'"),
    (f'[base]\ndevice = "{DEVICE_FILE}"\n[grid]\ncontroller = ["nope.json"]\n', "[grid] controller: no such file"),
]


@pytest.mark.parametrize("spec,words", SWEEP_REFUSED)
def test_a_sweep_naming_a_missing_file_is_one_line_exit_2(spec, words, tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(spec)
    assert cli.main(["sweep", "s.toml", "--out", "out", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert not (tmp_path / "out").exists()


def test_a_sweep_row_on_the_device_is_simulates_run():
    pytest.importorskip("distributed")
    from resotrack import sweep

    raw = {"device": str(DEVICE_FILE), "controller": str(CONTROLLER_FILE), "tracker": "pll", "duration": 5.0}
    inputs, cfg = sweep.resolve(raw)
    assert cfg.ts == DEV.sample_period and cfg.noise.floor == DEV.noise_floor and cfg.u_limit == DEV.u_limit
    assert inputs["controller"] == str(CONTROLLER_FILE) and inputs["noise_floor"] == DEV.noise_floor
    assert cfg.profile == scenarios.scenario_profile("nominal", DEV)
    assert sweep.key_of(inputs) != sweep.key_of({**inputs, "controller": None})
    row, _ = sweep.run_one(raw)
    direct = simulate(cfg, progress=False).metrics
    assert row["omega_ref_final"] == direct["omega_ref_final"] and row["u_peak"] == direct["u_peak"]


def test_the_cli_runs_the_device_with_its_controller(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["simulate", "--device", str(DEVICE_FILE), "--controller", str(CONTROLLER_FILE),
                     "--tracker", "pll", "--duration", "2", "--json", "r.json", "--quiet"]) == 0
    s = json.loads((tmp_path / "r.json").read_text())
    assert s["rate_hz"] == 160e3 and s["samples"] == 320_000 and s["noise"]["floor"] == DEV.noise_floor
    assert s["u_limit"] == DEV.u_limit and s["controller_file"] == str(CONTROLLER_FILE)
    assert s["profile"] == scenarios.scenario_profile("nominal", DEV).name


def test_the_papers_scenarios_and_profiles_come_from_its_thermal_law():
    for name, make in scenarios.SCENARIOS.items():
        assert scenarios.scenario_profile(name, NOMINAL_DEVICE) == make()
    hot = scenarios.scenario_profile("thermal", DEV)
    assert hot.temps_c[0] == DEV.reference_temperature and hot.temps_c[-1] == DEV.temperature_range[1]
    assert hot.max_rate() == pytest.approx(DEV.max_temp_rate)
    for p in scenarios.standard_profiles(DEV).values():
        assert p.check(DEV) == [] and min(p.temps_c) >= 0.0 and max(p.temps_c) <= 60.0


# ------------------------------------------------------------------ the C ABI at another rate

class _Device(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("sample_rate", "resonance", "damping", "gain", "window_low",
                                                "window_high", "drift_rate", "drive_amplitude", "u_limit",
                                                "noise_floor")] + [("model_theta_sd", ctypes.c_double * 6)]


@pytest.mark.parametrize("name", ["robust", "pll"])
def test_the_c_abi_tracker_of_the_device_is_pythons_at_160_khz(track_exe, tmp_path, name):
    """resotrack_tracker_init_device at the device's rate replays a closed-loop recording
    of the device bit for bit as Python's preset for it does."""
    lib = ctypes.CDLL(str(track_exe.parent / "libresotrack.so"))
    rec = tmp_path / "rec.npz"
    simulate(_cfg(name, 1.0), progress=False, record=rec)
    with np.load(rec) as z:
        u, x = np.asarray(z["u"], float), np.asarray(z["x"], float)
    d = DEV.core_args()
    dev = _Device(DEV.sample_rate, DEV.resonance, DEV.damping, DEV.gain, *d["window"], d["drift_rate"],
                  DEV.drive_amplitude, DEV.u_limit, DEV.noise_floor)
    state = (ctypes.c_uint64 * 8192)()
    theta = (ctypes.c_double * 6)(*DEV.theta())
    lib.resotrack_tracker_init_device.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.POINTER(_Device),
                                                  ctypes.c_double, ctypes.c_void_p]
    lib.resotrack_tracker_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                                           ctypes.POINTER(ctypes.c_double)]
    lib.resotrack_tracker_omega_ref.argtypes = [ctypes.c_void_p]
    lib.resotrack_tracker_omega_ref.restype = ctypes.c_double
    assert lib.resotrack_tracker_init_device(state, name.encode(), ctypes.byref(dev), DEV.resonance, theta) == 0
    py = TrackerSettings.preset(name, DEV).build(DEV)  # the device's model, rate, resonance and bench
    want = py.run(u, x, traces=True)["x_ref"]
    xr = ctypes.c_double()
    got = np.empty(len(u))
    u_prev = 0.0
    for i in range(len(u)):
        assert lib.resotrack_tracker_step(state, u_prev, x[i], ctypes.byref(xr)) >= 0
        got[i], u_prev = xr.value, u[i]
    assert np.array_equal(got, want)
    assert math.isclose(lib.resotrack_tracker_omega_ref(state), py.omega_ref, rel_tol=0, abs_tol=0)
