"""The phase-locked tracker (lock='phase') against its NumPy oracle, and what it
must do in the loop: lock without excitation, follow a ramp, hold through a
dropout, refuse bad gains."""

import dataclasses

import numpy as np
import pytest

from resotrack import _core, oracle, scenarios
from resotrack.plant import NOMINAL, OMEGA_R_NOMINAL, TS
from resotrack.simulation import Fault, SimConfig, TrackerSettings, simulate
from resotrack.thermal import constant, through
from resotrack.device import Device

from test_tracker import _loop_run


def _oracle_run(tr: TrackerSettings, u, x, amplitude, ramp_s, ramp):
    n = lambda s: int(round(s / TS))
    acq = _core.PRESET_CONSTANTS["acquisition"]
    acquisition = None if tr.acquisition_rate is None else {**acq, "rate": tr.acquisition_rate,
                                                            "amplitude": tr.acquisition_amplitude,
                                                            "crossing": tr.acquisition_crossing}
    return oracle.phase_lock_track(
        u, x, NOMINAL.theta(TS), acquisition=acquisition, ts=TS, omega_start=OMEGA_R_NOMINAL, amplitude=amplitude,
        ramp_samples=n(ramp_s), ramp=ramp, readout_period=n(tr.readout_period_s), kp=tr.phase_kp, ki=tr.phase_ki,
        omega_min=tr.omega_min, omega_max=tr.omega_max, rate_limit=tr.omega_rate_limit,
        threshold=tr.sensor_guard_threshold, holdoff=n(0.02), max_hold=n(tr.sensor_guard_max_hold_s))


@pytest.mark.parametrize("kp, ki, acquisition", [(0.1, 0.002, 20.0), (0.1, 0.002, None), (0.3, 0.0, None),
                                                 (2.0, 0.5, 50.0)])
def test_core_matches_the_numpy_oracle(kp, ki, acquisition):
    # A loop run through a ramp with a dropout (the guard holds), replayed by both.
    tr = TrackerSettings(**{**TrackerSettings.preset("pll").__dict__, "phase_kp": kp, "phase_ki": ki,
                            "acquisition_rate": acquisition})
    profile = through([30.0, 33.0], start_hold_s=0.3)
    faults = (Fault("dropout", 1.2, 0.05),)
    cfg = SimConfig(profile=profile, tracker=tr, seed=2, faults=faults, ramp_s=0.2)
    _, rec = _loop_run(cfg, 2.0, faults)
    core = tr.build(Device.paper(), ramp_s=0.2).run(rec["u"], rec["x"], traces=True)
    ref = _oracle_run(tr, rec["u"], rec["x"], cfg.amplitude, 0.2, cfg.ramp)
    assert np.abs(core["omega"] - OMEGA_R_NOMINAL).max() > 1e-3  # it moved
    # The same loop to rounding (numpy's roots and exp against the core's Newton
    # solve and polynomial sine: 1e-14 relative, accumulated over 200 read-outs).
    np.testing.assert_allclose(core["omega"], ref["omega"], rtol=0, atol=1e-7)
    np.testing.assert_allclose(core["x_ref"], ref["x_ref"], rtol=0, atol=1e-7)
    assert np.array_equal(core["omega"], rec["omega_ref"])  # and the loop's, bit for bit


def test_a_bisecting_sweep_matches_the_numpy_oracle():
    # Started 10 rad/s (23 half-widths) above the resonance (20 °C): the sweep crosses it,
    # and with a crossing share of 0.5 its step shrinks there (the oracle with the fixed
    # step on the same record goes elsewhere), the core and the oracle alike.
    tr = dataclasses.replace(TrackerSettings.preset("pll"), acquisition_crossing=0.5)
    cfg = SimConfig(profile=constant(20.0, 2.0), tracker=tr, seed=2, ramp_s=0.2)
    _, rec = _loop_run(cfg, 1.5)
    core = tr.build(Device.paper(), ramp_s=0.2).run(rec["u"], rec["x"], traces=True)
    ref = _oracle_run(tr, rec["u"], rec["x"], cfg.amplitude, 0.2, cfg.ramp)
    fixed = _oracle_run(dataclasses.replace(tr, acquisition_crossing=1.0), rec["u"], rec["x"], cfg.amplitude, 0.2,
                        cfg.ramp)
    assert np.abs(ref["omega"] - fixed["omega"]).max() > 1e-3
    np.testing.assert_allclose(core["omega"], ref["omega"], rtol=0, atol=1e-7)
    assert np.array_equal(core["omega"], rec["omega_ref"])


def test_locks_without_excitation_and_follows_a_ramp():
    cfg = scenarios.make_config(tracker="pll", noise_floor=3e-4, seed=1)
    cfg = SimConfig(**{**cfg.__dict__, "profile": through([30.0, 27.0], start_hold_s=30.0)})
    assert cfg.effective_tracker().excitation is None
    oracle_cfg = SimConfig(**{**cfg.__dict__, "mode": "oracle"})
    m, o = simulate(cfg, progress=False).metrics, simulate(oracle_cfg, progress=False).metrics
    assert m["omega_err_peak"] < 0.01, m["omega_err_peak"]
    assert m["u_peak"] <= 1.01 * o["u_peak"], (m["u_peak"], o["u_peak"])
    assert m["saturated_samples"] == 0


def test_recovers_from_a_frequency_step():
    cfg = scenarios.make_config(tracker="pll", noise_floor=1e-4, seed=0, duration_s=60.0,
                                faults=(Fault("freq-step", 40, 0),))
    r = simulate(cfg, progress=False)
    assert r.summary()["faults"][0]["recovered_s"] <= 7.0


@pytest.mark.parametrize("field, value", [
    ("phase_kp", -0.1), ("phase_ki", float("nan")), ("lock", "pll"), ("acquisition_rate", -5.0),
    ("acquisition_rate", 0.0), ("acquisition_amplitude", 0.0), ("acquisition_amplitude", 1.5),
    ("acquisition_crossing", 0.0), ("acquisition_crossing", 1.5),
    ("excitation", "white"), ("excitation_amplitude", -0.01), ("excitation_amplitude", float("inf")),
])
def test_bad_settings_refused_naming_the_field(field, value):
    base = TrackerSettings.preset("pll")
    with pytest.raises(ValueError, match=field):
        TrackerSettings(**{**base.__dict__, field: value})
    with pytest.raises(ValueError, match="phase_kp"):
        TrackerSettings(**{**base.__dict__, "phase_kp": 0.0, "phase_ki": 0.0})


@pytest.mark.parametrize("changes, field", [
    (dict(lock="pole"), "acquisition_rate"),                       # the acquisition is the phase loop's
    (dict(excitation="narrowband", excitation_amplitude=0.01, excitation_hold_s=0.0), "excitation_hold_s"),
])
def test_conflicting_settings_are_refused_naming_the_field(changes, field):
    base = TrackerSettings.preset("pll")
    with pytest.raises(ValueError, match=field):
        TrackerSettings(**{**base.__dict__, **changes})


def test_a_refused_sample_changes_nothing():
    tr = TrackerSettings.preset("pll").build(Device.paper())
    for _ in range(700):
        tr.step(0.01, 0.02)
    before = (tr.omega_ref, tr.samples, tr.counts())
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="x"):
            tr.step(0.01, bad)
    assert (tr.omega_ref, tr.samples, tr.counts()) == before
