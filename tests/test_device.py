"""The device drives the simulation: plant, thermal law, starting model, where the
reference starts, the fixed and oracle loops, and each preset's band and window;
a device outside the shipped controller's band is warned about, not silent."""

import json
import math

import numpy as np
import pytest

from resotrack import cli, scenarios
from resotrack.device import CONTROLLER_BAND, NOMINAL_DEVICE, Device, DeviceWarning
from resotrack.plant import NOMINAL, DriveMass
from resotrack.simulation import simulate


def test_another_plant_is_simulated_at_its_own_resonance():
    plant = DriveMass(xi=1e-5, omega_n=2 * math.pi * 12000)
    cfg = scenarios.make_config(plant=plant, duration_s=1.0)
    assert cfg.device.resonance == pytest.approx(plant.omega_r, rel=1e-9)
    assert cfg.plant.omega_n == pytest.approx(plant.omega_n, rel=1e-9)
    lo, hi = cfg.tracker.prefilter_band
    width = cfg.device.half_width / NOMINAL_DEVICE.half_width  # margins beyond the window scale with xi omega_r
    assert (lo + hi) / 2 - plant.omega_r == pytest.approx((sum(scenarios.BAND) / 2 - NOMINAL_DEVICE.resonance) * width)
    with pytest.warns(DeviceWarning, match="leaves the band"):
        res = simulate(cfg, progress=False)
    assert np.allclose(res.omega_r, plant.omega_r)
    # the reference starts at the device's: within the first block (10 ms) it moves at most at the acquisition's rate
    assert abs(res.omega_ref[0] - plant.omega_r) <= cfg.tracker.acquisition_rate * 0.01
    assert res.metrics["warnings"] and "leaves the band" in res.metrics["warnings"][0]


@pytest.mark.parametrize("mode", ["fixed", "oracle"])
def test_the_fixed_and_oracle_loops_follow_the_device(mode):
    dev = Device.paper(resonance=72800.0, temp_coeff=-2.0)
    cfg = scenarios.make_config("thermal", duration_s=1.0, mode=mode, device=dev)
    res = simulate(cfg, progress=False)
    np.testing.assert_array_equal(res.omega_r, dev.omega_r_at(res.temperature))
    want = np.full_like(res.omega_ref, 72800.0) if mode == "fixed" else res.omega_r
    np.testing.assert_allclose(res.omega_ref, want, atol=1e-9)
    assert res.metrics["warnings"] == []


def test_the_starting_model_is_the_devices():
    dev = Device.paper(damping=8e-6, resonance=72810.0)
    m = dev.model()
    assert m.omega_r == pytest.approx(72810.0, abs=1e-4) and m.xi == 8e-6
    assert not np.array_equal(dev.theta(), NOMINAL.theta())
    assert Device.from_plant(m).resonance == pytest.approx(72810.0, rel=1e-12)


def test_the_controller_band_is_the_nominal_device_over_the_operating_range():
    assert CONTROLLER_BAND == pytest.approx((72748.728864, 72828.728864))
    assert NOMINAL_DEVICE.warnings(*CONTROLLER_BAND) == []
    assert NOMINAL_DEVICE.warnings(CONTROLLER_BAND[0] - 0.5, CONTROLLER_BAND[1])


@pytest.mark.parametrize("kw, msg", [
    (dict(damping=0.0), "^damping: "), (dict(damping=float("nan")), "^damping: "),
    (dict(resonance=-1.0), "^resonance: "), (dict(gain=0.0), "^gain: "),
    (dict(extra_pole=0.0), "^extra_pole: "), (dict(temp_coeff=float("inf")), "^temp_coeff: "),
])
def test_a_bad_device_is_refused_naming_the_field(kw, msg):
    with pytest.raises(ValueError, match=msg):
        Device.paper(**kw)


def test_a_device_without_its_sample_rate_is_refused_unless_it_is_the_papers():
    """No rate is assumed: Device() names sample_rate; Device.paper() is the paper's at 62.5 kHz."""
    for kw in ({}, dict(resonance=94247.78, damping=1.6667e-5)):
        with pytest.raises(ValueError, match="^sample_rate: required"):
            Device(**kw)
    assert Device.paper() == NOMINAL_DEVICE and NOMINAL_DEVICE.sample_rate == 62500.0
    moved = Device.paper(resonance=72810.0)
    assert moved.resonance == 72810.0 and moved.sample_rate == 62500.0 and moved.damping == NOMINAL_DEVICE.damping
    assert Device(sample_rate=250e3, resonance=94247.78, damping=1.6667e-5).sample_rate == 250e3


def test_simulate_takes_the_device_and_warns_in_the_json(tmp_path, capsys):
    out = tmp_path / "s.json"
    rc = cli.main(["simulate", "--duration", "1", "--quiet", "--resonance", "72900", "--damping", "7e-6",
                   "--temp-coeff", "-1.5", "--gain", "-5e-5", "--extra-pole", "60000", "--json", str(out)])
    assert rc == 0
    js = json.loads(out.read_text())
    from resotrack.device import DRIFTS

    assert {k: js["device"][k] for k in Device.FIELDS} == {"damping": 7e-6, "resonance": 72900.0, "temp_coeff": -1.5,
                                                          "gain": -5e-5, "extra_pole": 60000.0,
                                                          **{k: 0.0 for k in DRIFTS}}
    assert js["device"]["sample_rate"] == 62500.0 and js["device"]["name"] == "paper"
    assert len(js["warnings"]) == 1 and "72900.00" in js["warnings"][0]
    assert "leaves the band" in capsys.readouterr().err
    rc = cli.main(["simulate", "--duration", "1", "--quiet", "--json", str(out)])
    assert rc == 0 and json.loads(out.read_text())["warnings"] == []
