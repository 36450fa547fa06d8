"""The device file (resotrack.device, docs/device-file.md) and the tracker settings the
core derives from it (presets::for_device): a round trip, every bad file refused in
one line naming the key with nothing written, omega_start outside the window
refused, and a device that is not the paper's (94247.78 rad/s, Q 30000, 250 kHz)
tracked with its derived settings."""

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from resotrack import _core, cli
from resotrack.device import NOMINAL_DEVICE, PAPER_DEVICE_FILE, Device
from resotrack.simulation import TrackerSettings
from resotrack.tracking import Tracking, track

OTHER = dict(name="other", sample_rate=250e3, resonance=94247.78, damping=1 / 60000, gain=-5.46e-5,
             extra_pole=57000.0, window=(94200.0, 94300.0), drift_rate=0.2, drive_amplitude=0.5, u_limit=10.0)
"""A device that is not the paper's: another resonance, Q 30000, 250 kHz, its window and drift given directly."""

PAPER_TEXT = PAPER_DEVICE_FILE.read_text()


@pytest.mark.parametrize("dev", [NOMINAL_DEVICE, Device(**OTHER),
                                 Device(**OTHER, noise_floor=3e-4, model_theta=tuple(Device(**OTHER).theta())),
                                 Device(**OTHER, noise_floor=3e-4, model_theta=tuple(Device(**OTHER).theta()),
                                        model_theta_sd=(1e-10, 2e-10, 1e-10, 3e-6, 5e-6, 3e-6))])
def test_a_device_file_reads_back_equal(dev, tmp_path):
    back = Device.load(dev.to_toml(tmp_path / "d.toml"))
    assert back == dev and back.name == dev.name
    assert np.array_equal(back.theta(), dev.theta())


def test_the_papers_file_is_the_default_and_its_model_the_zoh():
    assert Device.load(PAPER_DEVICE_FILE) == NOMINAL_DEVICE == Device.paper()
    assert NOMINAL_DEVICE.omega_window == pytest.approx((72748.728864, 72828.728864), abs=0)
    assert NOMINAL_DEVICE.max_drift_rate == 0.05
    other = Device(**OTHER, model_theta=(1e-5, 1e-5, 0.0, -2.0, 1.0, 0.0))
    assert list(other.theta()) == [1e-5, 1e-5, 0.0, -2.0, 1.0, 0.0]     # the file's theta at its own rate
    assert not np.array_equal(other.theta(1e-5), other.theta())          # elsewhere the ZOH


def _edit(key, value):
    """The paper's file with ``key = value`` (None: the key removed)."""
    lines = [ln for ln in PAPER_TEXT.splitlines() if not ln.startswith(f"{key} ")]
    return "\n".join(lines + ([] if value is None else [f"{key} = {value}"])) + "\n"


_THETA = "[" + ", ".join(repr(float(v)) for v in NOMINAL_DEVICE.theta()) + "]"
"""The paper's model as a device file's model_theta."""

BAD_FILES = [
    (_edit("resonanse", "72800.0"), r"^resonanse: unknown device key"),                  # a typo
    (_edit("resonance", "2e5"), r"^resonance: 200000 rad/s is at or above Nyquist"),
    (_edit("damping", "0.8"), r"^damping: must be in \(0, 0.7071\)"),
    (_edit("damping", "0.0"), r"^damping: "),
    (_edit("window", "[72000.0, 2e5]"), r"^window: .* crosses zero or Nyquist"),
    (_edit("window", "[-1.0, 72800.0]"), r"^window: .* crosses zero or Nyquist"),
    (_edit("window", "[72800.0, 72900.0]"), r"^resonance: .* outside the window"),
    (_edit("temperature_range", "[-10.0, 1e5]"), r"^temperature_range: .* crosses zero or Nyquist"),
    (_edit("sample_rate", None), r"^sample_rate: missing"),
    (_edit("max_temp_rate", None), r"^max_temp_rate: missing; the thermal law needs"),
    (_edit("drift_rate", "0.0"), r"^drift_rate: must be > 0"),
    (_edit("noise_floor", "'1e-4'"), r"^noise_floor: must be a finite number"),
    (_edit("model_theta", "[1.0, 2.0]"), r"^model_theta: must be 6 numbers"),
    (_edit("model_theta_sd", "[1e-9, 1e-9, 1e-9, 1e-6, 1e-6, 1e-6]"), r"^model_theta_sd: given without model_theta"),
    (_edit("model_theta", _THETA) + "model_theta_sd = [1e-9, 1e-9]\n", r"^model_theta_sd: must be 6 numbers"),
    (_edit("model_theta", _THETA) + "model_theta_sd = [-1e-9, 1e-9, 1e-9, 1e-6, 1e-6, 1e-6]\n",
     r"^model_theta_sd: must be standard deviations >= 0, not all 0"),
    (_edit("model_theta", _THETA) + "model_theta_sd = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
     r"^model_theta_sd: must be standard deviations >= 0, not all 0"),
    (_edit("model_theta", _THETA) + "model_theta_sd = [1e-9, 1e-9, 1e-9, 1e-6, 1e-6, 'x']\n",
     r"^model_theta_sd: must be finite numbers"),
    (PAPER_TEXT + "resonance = = 1\n", r"not a device file \(TOML"),
]


@pytest.mark.parametrize("text, msg", BAD_FILES)
def test_a_bad_device_file_is_refused_naming_the_key(text, msg, tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match=msg):
        Device.load(p)


@pytest.mark.parametrize("text, msg", BAD_FILES[:3] + BAD_FILES[-1:])
@pytest.mark.parametrize("command", [["simulate", "--duration", "1", "--quiet"], ["trackers", "robust"]])
def test_the_cli_refuses_a_bad_device_file_in_one_line_writing_nothing(command, text, msg, tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    out = tmp_path / "out.json"
    extra = ["--json", str(out)] if command[0] == "simulate" else []
    assert cli.main([*command, "--device", str(p), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("resotrack: error: ") and "Traceback" not in err[0]
    assert __import__("re").search(msg.lstrip("^"), err[0]), err[0]
    assert not out.exists()


@pytest.mark.parametrize("argv, msg", [
    (["--resonance", "2e5"], "resonance: 200000 rad/s is at or above Nyquist"),
    (["--damping", "0.75"], "damping: must be in (0, 0.7071)"),
])
def test_an_override_that_makes_the_device_impossible_exits_2(argv, msg, tmp_path, capsys):
    out = tmp_path / "s.json"
    assert cli.main(["simulate", "--duration", "1", "--quiet", "--json", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0] and not out.exists()


@pytest.mark.parametrize("gain, poles", [("1e3", 2), ("-1e-3", 4)])
def test_a_gain_the_shipped_controller_cannot_hold_is_refused_naming_the_limit(gain, poles, tmp_path, capsys):
    """--gain 1e3 (the issue's: eps_peak 6.3e8 V with exit 0) and ten times the paper's: the drive
    loop with the shipped K_x is unstable (its closed-loop poles counted), refused before the run in
    one line naming the gain and the interval K_x holds (the paper's -5.46e-5 V/V inside it)."""
    out = tmp_path / "s.json"
    assert cli.main(["simulate", "--duration", "1", "--quiet", "--gain", gain, "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and not out.exists(), err
    m = __import__("re").search(r"gain: (\S+) V/V makes the drive loop with the shipped K_x unstable \((\d) "
                                r"closed-loop poles .* holds gains between (\S+) and (\S+) V/V", err[0])
    assert m and float(m[1]) == float(gain) and int(m[2]) == poles, err[0]
    lo, hi = float(m[3]), float(m[4])
    assert lo < NOMINAL_DEVICE.gain < hi <= 0.0 and not lo <= float(gain) <= hi


@pytest.mark.parametrize("omega_start, field", [(1e9, "omega_start"), (72900.5, "omega_start"),
                                                (float("nan"), "omega_start")])
def test_omega_start_outside_the_window_is_refused(omega_start, field):
    with pytest.raises(ValueError, match=f"^{field}: "):
        Tracking("robust", device=NOMINAL_DEVICE, omega_start=omega_start)
    with pytest.raises(ValueError, match=f"^{field}: "):  # the core: outside the read-out interval
        TrackerSettings.preset("robust").build(NOMINAL_DEVICE, omega_start=omega_start)
    with pytest.raises(ValueError, match="^omega_start: must be > 0 and below Nyquist"):  # no interval: Nyquist
        TrackerSettings.preset("paper").build(NOMINAL_DEVICE, omega_start=2e5)


def test_another_device_gets_its_own_settings_and_simulate_refuses_its_rate(tmp_path, capsys):
    dev = Device(**OTHER)
    p = dev.to_toml(tmp_path / "other.toml")
    assert cli.main(["trackers", "robust", "--json", "--device", str(p)]) == 0
    got = json.loads(capsys.readouterr().out)["robust"]
    paper = TrackerSettings.preset("robust")
    width = dev.half_width / NOMINAL_DEVICE.half_width
    assert got["readout_period_s"] == pytest.approx(paper.readout_period_s / width, rel=1e-12)
    assert got["omega_rate_limit"] == pytest.approx(paper.omega_rate_limit * 0.2 / 0.05, rel=1e-12)
    assert got["scale_time"] == pytest.approx(paper.scale_time * 4, rel=1e-12)       # 0.5 s at 250 kHz
    lo, hi = got["prefilter_band"]
    assert lo < 94200.0 and hi > 94300.0 and hi < np.pi * 250e3
    assert TrackerSettings.preset("paper", dev) == TrackerSettings.preset("paper")   # the paper's scheme as written
    assert cli.main(["simulate", "--device", str(p), "--duration", "1", "--quiet"]) == 2
    assert "shipped K_x" in (err := capsys.readouterr().err) and "at 250000 Hz: design one" in err


def test_another_device_is_tracked_with_its_derived_settings():
    """A 3 s recording of the other device at 250 kHz, its resonance 0.8 half-widths from
    the device file's, driven at the truth with the RBS: robust-unguarded finds it to a
    few hundredths of a half-width and its damping to 2 %, reading out every 2.7 ms (the
    same share of its time constant as the paper's 10 ms), 3.7 times as often."""
    dev = Device(**OTHER)
    ts, w = dev.sample_period, dev.resonance + 0.8 * dev.half_width
    b, f = dev.plant_at(w).transfer_function(ts)
    rng = np.random.default_rng(0)
    n = int(3.0 / ts)
    u = 0.3 * np.cos(w * ts * np.arange(n)) + 0.02 * rng.choice([-1.0, 1.0], n)
    x = signal.lfilter(np.r_[0.0, b], np.r_[1.0, f], u) + 1e-4 * rng.standard_normal(n)
    r = track(u, x, "robust-unguarded", device=dev)
    late = r.t > 2.0
    assert (r.status == 0).all() and r.ts == ts
    assert abs(np.median(r.omega_hat[late]) - w) < 0.05 * dev.half_width
    assert np.median(r.damping[late]) == pytest.approx(dev.damping, rel=0.02)
    paper = TrackerSettings.preset("robust-unguarded")
    assert len(r.sample) > 3 * n * ts / paper.readout_period_s


def test_core_device_refusals_name_the_field():
    args = NOMINAL_DEVICE.core_args()
    with pytest.raises(ValueError, match="^resonance: "):
        _core.tracker_presets({**args, "omega_r": 2e5, "window": (1.9e5, 2.1e5)})
    with pytest.raises(ValueError, match="^sample: unknown device setting"):
        _core.tracker_presets({**args, "sample": 1.0})
    with pytest.raises(ValueError, match="^window: "):
        _core.tracker_presets({**args, "window": (0.0, 72800.0)})
    assert replace(NOMINAL_DEVICE, name="x") == NOMINAL_DEVICE  # the name is a label


@pytest.mark.parametrize("device", [None, "paper", OTHER])
def test_a_tracker_is_built_for_a_device_never_for_a_default_one(device):
    """TrackerSettings.build takes the device (its rate, model, resonance, drive): no paper's value
    filled in silently for another device; anything but a Device is refused naming the field."""
    with pytest.raises(ValueError, match="^device: must be a resotrack.device.Device"):
        TrackerSettings.preset("robust").build(device)


def test_a_built_tracker_starts_from_its_devices_model_rate_and_resonance():
    dev = Device(**OTHER)
    tr = TrackerSettings.preset("robust", dev).build(dev)
    assert tr.omega_ref == dev.resonance and tr.samples == 0
    assert np.array_equal(tr.theta, dev.theta())
    ref = TrackerSettings.preset("robust", dev).build(dev, dev.theta(), ts=dev.sample_period,
                                                      omega_start=dev.resonance)
    u = np.random.default_rng(1).standard_normal(2000) * 1e-2
    x = signal.lfilter(np.r_[0.0, dev.theta()[:3]], np.r_[1.0, dev.theta()[3:]], u)
    a, b = tr.run(u, x), ref.run(u, x)
    assert np.array_equal(a["omega_hat"], b["omega_hat"]) and len(a["omega_hat"]) > 0
    paper = TrackerSettings.preset("robust").build(Device.paper())
    assert paper.omega_ref == NOMINAL_DEVICE.resonance
    # the reference of eq. (9): the bench for the device (its drive, the ramp in its time constant)
    bench = _core.bench_for_device(dev.core_args())
    assert tr.__getstate__()[2:6] == (dev.sample_period, dev.resonance, bench["amplitude"], bench["ramp_s"])
    assert bench["ramp_s"] < _core.BENCH_DEFAULTS["ramp_s"]  # a faster resonator than the paper's
    assert paper.__getstate__()[4:6] == (_core.BENCH_DEFAULTS["amplitude"], _core.BENCH_DEFAULTS["ramp_s"])


@pytest.mark.parametrize("sd, msg", [
    ([-1e-9, 0.0, 0.0, 1e-6, 0.0, 0.0], "must be >= 0"),
    ([0.0] * 6, "not all 0"),
    ([float("nan")] + [1e-6] * 5, "must be finite"),
    ([1e-9, 1e-9], "must be 6 numbers"),
])
def test_the_cores_device_refuses_bad_standard_deviations_by_name(sd, msg):
    """The core's own check (a caller of _core.tracker_presets without a Device)."""
    with pytest.raises(ValueError, match=f"^model_theta_sd: .*{msg}"):
        _core.tracker_presets({**NOMINAL_DEVICE.core_args(), "model_theta_sd": sd})
