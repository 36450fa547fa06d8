"""resotrack design: the H-infinity synthesis for any device, its scaled weights, named checks and refusals."""

import json
from dataclasses import replace

import numpy as np
import pytest

from resotrack import design, synthesis
from resotrack import verification as v
from resotrack.cli import main
from resotrack.controller import check_for, load, shipped
from resotrack.device import NOMINAL_DEVICE, Device
from resotrack.plant import TS

OTHER = Device.paper(damping=1.6667e-5, resonance=94247.78)  # Q = 30000, not the paper's
OTHER_RATE = 250e3


def other_target(half_widths=60.0, device=OTHER, rate=OTHER_RATE):
    hw = device.damping * device.resonance * half_widths
    return v.DesignTarget(device, 1.0 / rate, (device.resonance - hw, device.resonance + hw))


def test_the_paper_target_gives_back_the_paper_weights_and_limits_exactly():
    assert synthesis.design_weights(v.PAPER_TARGET) == synthesis.DEFAULT_DESIGN
    assert v.limits(v.PAPER_TARGET) == v.PAPER_LIMITS
    # built from the numbers a user types: 62.5 kHz, [72748, 72828] rad/s
    assert v.DesignTarget(NOMINAL_DEVICE, 1.0 / 62500.0, (72748.0, 72828.0)) == v.PAPER_TARGET
    # the window from the thermal law (-10..70 °C: 72748.73..72828.73 rad/s) has the same span: the same weights
    from resotrack.device import CONTROLLER_BAND

    assert synthesis.design_weights(v.DesignTarget(NOMINAL_DEVICE, TS, CONTROLLER_BAND)) == synthesis.DEFAULT_DESIGN


def test_weights_and_limits_follow_the_device_scales():
    base, wide = other_target(60.0), other_target(120.0)
    wb, ww = synthesis.design_weights(base), synthesis.design_weights(wide)
    assert ww["w1_damping"] == pytest.approx(2.0 * wb["w1_damping"], rel=1e-6)  # W1 spans the window
    assert ww["shift"] == wb["shift"]  # the shift follows the half-width, not the window
    strong = other_target(60.0, replace(OTHER, gain=2.0 * OTHER.gain))
    ws = synthesis.design_weights(strong)
    assert ws["w2_gain"] == pytest.approx(2.0 * wb["w2_gain"], rel=1e-9)  # a plant 2x stronger, a K 2x weaker
    assert v.limits(strong)["u_max"] == pytest.approx(v.limits(base)["u_max"] / 2.0, rel=1e-9)
    assert v.limits(strong)["abs_k_min"] == pytest.approx(v.limits(base)["abs_k_min"] / 2.0, rel=1e-9)
    # in the device's own units the weights are the paper's
    paper = synthesis.relative_weights(synthesis.DEFAULT_DESIGN)
    rel = synthesis.relative_weights(wb, base)
    for key in ("w1_damping_window", "shift_half_widths", "w2_gain_over_abs_G"):
        assert rel[key] == pytest.approx(paper[key], rel=1e-12), key
    assert v.limits(base)["high_frequency_from"] == pytest.approx(80000.0 * OTHER.resonance / NOMINAL_DEVICE.resonance)


@pytest.mark.parametrize("kwargs, field", [
    (dict(ts=0.0), "ts"), (dict(ts=float("nan")), "ts"), (dict(ts=True), "ts"), (dict(ts="1e-5"), "ts"),
    (dict(window=(72748.0,)), "window"), (dict(window=(72828.0, 72748.0)), "window"),
    (dict(window=(72748.0, float("inf"))), "window"), (dict(window=(72800.0, 72900.0)), "window"),
    (dict(ts=1.0 / 20000.0), "window"),  # Nyquist 62832 rad/s below the window
    (dict(device="paper"), "device"),
])
def test_a_bad_target_is_refused_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field}: "):
        v.DesignTarget(**kwargs)


def test_verify_names_the_first_failed_check():
    k = shipped()
    cases = [
        (replace(k, C=-k.C, D=-k.D), "closed-loop stability"),  # the sign flipped: unstable in the window
        (replace(k, C=0.1 * k.C, D=0.1 * k.D), "loop gain"),  # |K| 7 < 20 V/V
        (k, "structure"),  # checked for 250 kHz
    ]
    for ctrl, name in cases:
        tgt = other_target(60.0, NOMINAL_DEVICE, 250e3) if name == "structure" else v.PAPER_TARGET
        ver = v.verify(ctrl, tgt, n_grid=11, duration=5.0)
        assert not ver["ok"] and ver["failed"].startswith(f"check {name!r} failed"), ver["failed"]
        assert [c["name"] for c in ver["checks"] if not c["ok"]][0] == name


def test_a_design_for_another_device_end_to_end(tmp_path, capsys):
    out = tmp_path / "k.json"
    args = ["design", "--out", str(out), "--rate", "250000", "--window-half-widths", "60",
            "--resonance", "94247.78", "--damping", "1.6667e-5", "--duration", "6"]
    assert main(args) == 0
    rec = json.loads(out.read_text())
    tgt = other_target()
    # the device's label (``name``) is not part of its identity (Device compares without it)
    same = {k: v for k, v in json.loads(json.dumps(tgt.asdict())).items() if k != "name"}
    assert {k: v for k, v in rec["device"].items() if k != "name"} == same
    assert rec["device"]["sample_rate_hz"] == 250000.0
    assert rec["ts"] == 4e-6 and rec["verified"] and rec["failed"] is None
    assert [c["name"] for c in rec["checks"]] == ["structure", "closed-loop stability", "loop gain", "sensitivity",
                                                  "nominal actuation", "nominal tracking error"]
    assert all(c["ok"] for c in rec["checks"])
    assert rec["design"]["weights"] == synthesis.design_weights(tgt)
    k = load(out)
    assert k.dt == 4e-6 and v.target_of(k) == tgt
    # the record's numbers are the loaded controller's
    assert v.verify(k, tgt, duration=6.0)["checks"] == rec["checks"]
    # for this device at this rate it is accepted; anywhere else refused, naming both
    check_for(k, OTHER, 4e-6)
    with pytest.raises(ValueError, match=r"^controller: designed for resonance 94247.8 rad/s.* at 250000 Hz.*"
                                         r"the run's device has resonance 72788.7 rad/s.* at 62500 Hz"):
        check_for(k, NOMINAL_DEVICE, TS)
    with pytest.raises(ValueError, match=r"^controller: designed for .* at 250000 Hz .*at 62500 Hz"):
        check_for(k, OTHER, TS)
    # the shipped K_x names no device: any device at 62.5 kHz, no other rate
    check_for(shipped(), OTHER, TS)
    with pytest.raises(ValueError, match=r"^controller: sampled every 1.6e-05 s \(62500 Hz\).*\(250000 Hz\)"):
        check_for(shipped(), OTHER, 4e-6)


@pytest.mark.parametrize("fake, message", [
    ("unstable", "check 'closed-loop stability' failed"),
    ("weak", "check 'loop gain' failed"),
    ("raises", "synthesis: sb10ad: the X-Riccati equation was not solved"),
])
def test_a_failed_design_is_refused_in_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch, fake, message):
    k = shipped()

    def synthesize(target):
        if fake == "raises":
            raise ArithmeticError("sb10ad: the X-Riccati equation was not solved\nsecond line")
        g = -1.0 if fake == "unstable" else 0.1
        return {"A": k.A, "B": k.B, "C": g * k.C, "D": g * k.D, "design": {}, "target": target}

    monkeypatch.setattr(design, "synthesize_controller", synthesize)
    out = tmp_path / "k.json"
    rc = main(["design", "--out", str(out), "--rate", "62500", "--window", "72748", "72828", "--duration", "5"])
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists()
    assert err.startswith(f"resotrack: error: {message}") and err.count("\n") == 1, err


@pytest.mark.parametrize("args, message", [
    (["--rate", "20000", "--window-half-widths", "60"], "--window-half-widths: omega_hi"),  # above Nyquist
    (["--rate", "62500", "--window", "72800", "72900"], "--window: (72800, 72900) rad/s does not contain"),
    (["--rate", "62500", "--window", "72828", "72748"], "--window: must be finite with 0 < omega_lo"),
    (["--rate", "62500", "--window-half-widths", "1e6"], "--window-half-widths: must be finite with 0 <"),
    (["--rate", "62500", "--window", "72748", "72828", "--damping", "0.9"], "damping: must be in (0, 0.7071)"),
    (["--rate", "-5", "--window", "72748", "72828"], "argument --rate: must be finite and > 0"),
    (["--window", "72748", "72828"], "--rate: needed (the controller's sample rate, Hz), or --device FILE"),
    (["--rate", "62500"], "--window: needed (LO HI rad/s, or --window-half-widths N), or --device FILE"),
])
def test_bad_design_input_is_one_line_exit_2(tmp_path, capsys, args, message):
    out = tmp_path / "k.json"
    with pytest.raises(SystemExit) if "argument" in message or "required" in message else _no_raise():
        rc = main(["design", "--out", str(out), *args])
        assert rc == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and not out.exists(), err


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


@pytest.mark.parametrize("record, field", [
    ({"A": [[0.5]], "B": [1.0], "C": [1.0], "D": 0.0}, "ts: missing"),
    ({"ts": 1.6e-5, "B": [1.0], "C": [1.0], "D": 0.0}, "A: missing"),
    ({"ts": 1.6e-5, "A": [[0.5]], "B": [1.0, 2.0], "C": [1.0], "D": 0.0}, "B: shape"),
    ({"ts": 1.6e-5, "A": [[0.5]], "B": [1.0], "C": [float("nan")], "D": 0.0}, "C: must be finite"),
    ({"ts": -1.0, "A": [[0.5]], "B": [1.0], "C": [1.0], "D": 0.0}, "ts: must be"),
    ({"ts": 1.6e-5, "A": "x", "B": [1.0], "C": [1.0], "D": 0.0}, "must be numbers"),
    ([1, 2], "not a controller record"),
])
def test_a_bad_controller_record_is_refused_naming_the_file_and_field(tmp_path, record, field):
    p = tmp_path / "k.json"
    p.write_text(json.dumps(record))
    with pytest.raises(ValueError, match=rf"^{p}: .*{field}" if "numbers" in field else rf"^{p}: {field}"):
        load(p)
    p.write_text("{not json")
    with pytest.raises(ValueError, match=rf"^{p}: not JSON"):
        load(p)


def test_the_shipped_record_loads_as_shipped():
    k = load(design.Path(synthesis.__file__).parent / "data" / "hinf_controller.json")
    s = shipped()
    assert np.array_equal(k.A, s.A) and np.array_equal(k.C, s.C) and k.D == s.D and k.dt == s.dt
    assert v.target_of(k) == v.PAPER_TARGET


def _paper_record_with_device(tmp_path):
    """The shipped record, plus the "device" entry resotrack design writes (the paper's target)."""
    rec = json.loads((design.Path(synthesis.__file__).parent / "data" / "hinf_controller.json").read_text())
    rec["device"] = v.PAPER_TARGET.asdict()
    p = tmp_path / "paper.json"
    p.write_text(json.dumps(rec))
    return p


def test_simulate_with_a_controller_file_is_the_shipped_run_to_the_bit(tmp_path):
    p = _paper_record_with_device(tmp_path)
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    base = ["simulate", "--duration", "2", "--seed", "4", "--quiet"]
    assert main([*base, "--json", str(a)]) == 0
    assert main([*base, "--json", str(b), "--controller", str(p)]) == 0
    da, db = json.loads(a.read_text()), json.loads(b.read_text())
    assert db.pop("controller_file") == str(p)
    # what drove each: the shipped K_x (no device in its record), the record naming the paper's device
    ka, kb = da.pop("controller"), db.pop("controller")
    assert ka["ts"] == kb["ts"] == TS and kb["window_rad_s"] == list(v.PAPER_TARGET.window)
    assert kb["designed_for"]["resonance"] == v.PAPER_TARGET.asdict()["resonance"]
    da.pop("wall_s"), db.pop("wall_s")
    assert da == db


@pytest.mark.parametrize("device_args, message", [
    (["--resonance", "94247.78"], r"controller: designed for resonance 72788.7 rad/s.*; the run's device has "
                                  r"resonance 94247.8 rad/s"),
    (["--gain", "-1e-4"], r"controller: designed for .*gain -5.46e-05.*the run's device has .*gain -0.0001"),
])
def test_simulate_refuses_a_controller_for_another_device_naming_both(tmp_path, capsys, device_args, message):
    p = _paper_record_with_device(tmp_path)
    rc = main(["simulate", "--duration", "1", "--quiet", "--controller", str(p), *device_args])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert __import__("re").search(message, err), err


def test_simulate_refuses_a_controller_for_another_rate_naming_both(tmp_path, capsys):
    rec = json.loads(_paper_record_with_device(tmp_path).read_text())
    rec["ts"] = rec["device"]["ts"] = 4e-6
    rec["device"]["sample_rate_hz"] = 250e3
    p = tmp_path / "fast.json"
    p.write_text(json.dumps(rec))
    assert main(["simulate", "--duration", "1", "--quiet", "--controller", str(p)]) == 2
    err = capsys.readouterr().err
    assert "at 250000 Hz (ts 4e-06 s); the run's device has" in err and "at 62500 Hz (ts 1.6e-05 s)" in err, err


def test_a_run_outside_a_designed_controllers_window_is_warned_with_that_window(tmp_path):
    from resotrack import scenarios
    from resotrack.simulation import simulate

    k = load(_paper_record_with_device(tmp_path))
    cfg = scenarios.make_config("nominal", None, 1.0, "fixed")  # 72788.73 rad/s throughout
    assert simulate(cfg, progress=False, controller=k).metrics["warnings"] == []  # inside 72748..72828
    narrow = replace(k, info={**k.info, "device": {**k.info["device"], "window_rad_s": [72790.0, 72828.0]}})
    with pytest.warns(UserWarning, match="leaves the band the controller was checked for, 72790.00..72828.00"):
        m = simulate(cfg, progress=False, controller=narrow).metrics
    assert len(m["warnings"]) == 1 and "72788.73..72788.73 rad/s" in m["warnings"][0]
