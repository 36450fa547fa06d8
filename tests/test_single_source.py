"""One source of truth: every setting, default and derived coefficient lives in one
place (mostly the core's presets.rs and BENCH); the few copies that must exist (the
NumPy oracle is independent by design, the Rust benches need numbers at compile
time) are checked here against their source."""

import dataclasses
import inspect
import re
from pathlib import Path

import numpy as np
import pytest

from resotrack import _core, oracle, scenarios
from resotrack.noise import NoiseModel
from resotrack.simulation import PAPER, SimConfig, TrackerSettings

ROOT = Path(__file__).resolve().parents[1]


def test_python_trackers_are_the_core_presets():
    presets = _core.tracker_presets()
    assert list(scenarios.TRACKERS) == list(presets)
    for name, tr in scenarios.TRACKERS.items():
        assert tr.name == name
        assert tr.settings() == presets[name]
    assert scenarios.DEFAULT_TRACKER == _core.DEFAULT_TRACKER == "pll"


def test_every_preset_round_trips_through_the_core():
    for name, d in _core.tracker_presets().items():
        assert _core.normalize_tracker(d) == d, name


def test_tracker_fields_are_the_cores():
    fields = [f.name for f in dataclasses.fields(TrackerSettings)]
    assert fields == ["name", *_core.TRACKER_FIELDS]
    # the dataclass's defaults are the paper's preset
    assert PAPER.settings() == _core.tracker_presets()["paper"]


def test_bench_defaults_are_the_cores():
    cfg = SimConfig()
    for k, v in _core.BENCH_DEFAULTS.items():
        assert getattr(cfg, k) == v, k


def test_oracle_and_rpeoe_defaults_are_the_papers():
    """The oracle is written independently of the core; its defaults must still agree."""
    paper = _core.tracker_presets()["paper"]
    o = inspect.signature(oracle.OracleRpeOe.__init__).parameters
    r = inspect.signature(_core.RpeOe).parameters
    for k in ("forgetting_factor", "initial_covariance", "noise_variance", "stability_radius", "scale_time", "sigma0",
              "drift_b", "drift_f", "max_trace", "max_step", "outlier_gate", "a_posteriori", "equation_error",
              "method", "stability_guard"):
        assert o[k].default == paper[k], k
        assert r[k].default == paper[k], k


def test_tracker_defaults_are_the_benchs():
    t = inspect.signature(_core.Tracker).parameters
    for k in ("ts", "omega_start"):  # no rate or resonance assumed (TrackerSettings.build names the paper's)
        assert t[k].default is inspect.Parameter.empty and t[k].kind is inspect.Parameter.KEYWORD_ONLY, k
    for k in ("amplitude", "ramp_s", "ramp"):
        assert t[k].default == _core.BENCH_DEFAULTS[k], k


def _rust_const(text: str, name: str) -> str:
    m = re.search(rf"pub const {name}: \w+ = (\w+ )?\{{(.*?)\n\}};", text, re.S)
    assert m, name
    return m.group(2)


def test_bench_fixture_noise_is_the_noise_model():
    """benches/fixture.rs needs the noise filter at compile time; it must be NoiseModel's."""
    body = _rust_const((ROOT / "benches" / "fixture.rs").read_text(), "NOISE")
    nums = {k: [float(v) for v in re.findall(r"-?\d[\d.e+-]*", re.search(rf"{k}: (\[[^\]]*\]|[^,]*),", body).group(1))]
            for k in ("lp_b", "lp_a", "lp_gain", "floor_rms", "warmup")}
    want = NoiseModel().core_args()
    assert nums["lp_b"] == want["lp_b"]
    assert nums["lp_a"] == want["lp_a"]
    assert nums["lp_gain"] == [want["lp_gain"]]
    assert nums["floor_rms"] == [want["floor_rms"]]
    assert nums["warmup"] == [want["warmup"]]


def test_fault_kinds_are_the_cores():
    from resotrack.simulation import FAULT_BITS

    assert FAULT_BITS == dict(_core.FAULT_KINDS)
    assert set(FAULT_BITS) == {"dropout", "freeze", "spike", "saturate", "no-excitation", "freq-step"}


def test_prefilter_of_the_robust_trackers_is_designed_from_the_band():
    lo, hi = scenarios.BAND
    assert scenarios.ROBUST.prefilter_band == (lo, hi)
    np.testing.assert_array_equal(np.array(scenarios.ROBUST.prefilter_sections()),
                                  np.array(_core.butter_bandpass(lo, hi, _core.TS)))


@pytest.mark.parametrize("stub", ["_core.pyi"])
def test_the_stub_names_every_public_name_of_the_module(stub):
    text = (ROOT / "python" / "resotrack" / stub).read_text()
    public = [n for n in dir(_core) if not n.startswith("_")]
    missing = [n for n in public if not re.search(rf"^(class |def )?{n}\b", text, re.M)]
    assert not missing, (f"{missing}: declare each in python/resotrack/{stub} (hand-kept; tests/test_stub.py "
                         "checks its Literals, TypedDicts and signatures; CONTRIBUTING.md)")


def test_readme_states_the_presets_numbers():
    """The description of the trackers (docs/trackers.md, moved from the README) is prose,
    checked against the presets."""
    text = (ROOT / "docs" / "trackers.md").read_text()
    start = text.index("\n## Trackers\n")
    section = text[start:text.index("\n## ", start + 1)]
    p, r = _core.tracker_presets()["paper"], _core.tracker_presets()["robust"]

    def g(v):  # 1e-06 -> 1e-6, as prose writes it
        return re.sub(r"e(-?)\+?0*(\d)", r"e\1\2", f"{v:g}")

    lo, hi = r["prefilter_band"]
    wants = [
        f"lambda = {p['forgetting_factor']:g}, P(0) = {p['initial_covariance']:g} I",
        f"every {p['reset_period_s']:g} s",
        f"{p['readout_period_s']:g} s after each",
        f"q/r = {g(r['drift_f'] / r['noise_variance'])} per sample",
        f"{lo:.0f}-{hi:.0f} rad/s",
        f"every {r['readout_period_s'] * 1000:g} ms",
        f"[{r['omega_min']:.0f}, {r['omega_max']:.0f}] rad/s",
        f"at most {r['omega_rate_limit']:g} rad/s per s",
        f"above {r['sensor_guard_threshold']:g} V",
        f"{r['sensor_guard_max_hold_s']:g} s is taken",
        f"beyond {r['outlier_gate']:g} times",
        f"floor {g(r['sigma0'])} V",
        f"time constant {r['scale_time'] * _core.TS:g} s",
    ]
    flat = " ".join(section.split())
    missing = [w for w in wants if " ".join(w.split()) not in flat]
    assert not missing, (f"docs/trackers.md '## Trackers' no longer says {missing}: the prose states these presets' "
                         "numbers (presets.rs); write each as given here, or change this test's list with the prose "
                         "(CONTRIBUTING.md, 'A tracker preset')")


def test_device_defaults_are_the_plant_and_thermal_constants():
    """The device's defaults (simulate's --damping ... --extra-pole, a sweep's keys) are
    read from plant.NOMINAL, the core's OMEGA_R_NOMINAL and thermal.SENSITIVITY; the
    CLI's defaults are the device's; the nominal device is NOMINAL to the bit."""
    from resotrack import cli, thermal
    from resotrack.device import NOMINAL_DEVICE, Device
    from resotrack.plant import NOMINAL

    d = Device.paper()
    assert (d.damping, d.gain, d.extra_pole) == (NOMINAL.xi, NOMINAL.k, NOMINAL.kf)
    assert d.resonance == _core.OMEGA_R_NOMINAL and d.temp_coeff == thermal.SENSITIVITY
    assert d.model() == NOMINAL
    np.testing.assert_array_equal(d.theta(), NOMINAL.theta())
    args = cli._parser().parse_args(["simulate"])
    assert cli._device(args) == NOMINAL_DEVICE
    assert SimConfig().device == NOMINAL_DEVICE
    src = (ROOT / "python" / "resotrack" / "device.py").read_text()
    copied = re.findall(r"^\s+\w+: float = [-+.\d]", src, re.M)
    assert not copied, (f"device.py writes a default as a number: {copied}; read it from where it lives "
                        "(plant.NOMINAL, _core, thermal) instead (CONTRIBUTING.md, single-source rules)")


def test_presets_for_the_nominal_device_are_todays():
    from resotrack.device import NOMINAL_DEVICE, Device

    for name, d in _core.tracker_presets(NOMINAL_DEVICE.core_args()).items():
        assert d == _core.tracker_presets()[name] == scenarios.TRACKERS[name].settings(), name
    dev = Device.paper(resonance=_core.OMEGA_R_NOMINAL + 10.0)
    moved = _core.tracker_presets(dev.core_args())["robust"]
    lo, hi = scenarios.BAND
    (wlo, whi), (plo, phi) = dev.omega_window, NOMINAL_DEVICE.omega_window
    width = dev.half_width / NOMINAL_DEVICE.half_width  # the margins beyond the window, in half-widths
    assert moved["prefilter_band"] == pytest.approx((wlo - (plo - lo) * width, whi + (hi - phi) * width), abs=1e-9)
    assert moved["omega_min"] == pytest.approx(wlo - (plo - scenarios.PHYSICAL_INTERVAL[0]) * width, abs=1e-9)


def test_the_papers_device_file_is_the_cores_paper_device():
    """paper.toml, the Python defaults and the core's constants (plant.rs, lib.rs,
    closed_loop.rs's BENCH, presets' DeviceParams::PAPER) are one device."""
    from resotrack.device import NOMINAL_DEVICE, PAPER_DEVICE_FILE, Device
    from resotrack.plant import NOMINAL

    assert NOMINAL_DEVICE == Device.paper() == Device.load(PAPER_DEVICE_FILE)
    assert NOMINAL_DEVICE.core_args() == _core.PAPER_DEVICE
    assert (NOMINAL_DEVICE.damping, NOMINAL_DEVICE.gain, NOMINAL_DEVICE.extra_pole) == (NOMINAL.xi, NOMINAL.k, NOMINAL.kf)
    assert NOMINAL_DEVICE.resonance == _core.OMEGA_R_NOMINAL and NOMINAL_DEVICE.sample_period == _core.TS
    assert NOMINAL_DEVICE.drive_amplitude == _core.BENCH_DEFAULTS["amplitude"]
    assert NOMINAL_DEVICE.u_limit == _core.BENCH_DEFAULTS["u_limit"]
    assert _core.bench_for_device(NOMINAL_DEVICE.core_args()) == _core.BENCH_DEFAULTS
    from resotrack import thermal

    assert (NOMINAL_DEVICE.temp_coeff, NOMINAL_DEVICE.reference_temperature) == (thermal.SENSITIVITY, thermal.T_NOMINAL)
    assert NOMINAL_DEVICE.temperature_range == (thermal.T_MIN, thermal.T_MAX)
    assert NOMINAL_DEVICE.max_temp_rate == thermal.MAX_RATE


def test_sweep_defaults_are_read_not_copied():
    pytest.importorskip("distributed")
    from resotrack import sweep
    from resotrack.device import NOMINAL_DEVICE

    d = sweep._defaults()
    assert {k: d[k] for k in NOMINAL_DEVICE.FIELDS} == {k: getattr(NOMINAL_DEVICE, k) for k in NOMINAL_DEVICE.FIELDS}
    assert d["device"] is None  # the paper's device file
    # u_limit: None, the device's rail (keyed as its value), the bench's for the paper's device
    assert d["u_limit"] is None and d["tracker"] == _core.DEFAULT_TRACKER
    assert sweep.resolve({})[0]["u_limit"] == _core.BENCH_DEFAULTS["u_limit"] == NOMINAL_DEVICE.u_limit
