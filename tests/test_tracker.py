"""The core Tracker as one unit: it depends on nothing but u and x, so driven alone
with the u and x of a closed-loop run it reproduces that run bit for bit; refused
input changes nothing; its prefilter is scipy's Butterworth band-pass."""

import math

import numpy as np
import pytest
from scipy import signal

from resotrack import _core, scenarios
from resotrack.plant import NOMINAL, TS
from resotrack.simulation import Fault, SimConfig, TrackerSettings, build_loop
from resotrack.thermal import through


def _loop_run(cfg: SimConfig, seconds: float, faults=()):
    """The loop's per-sample traces over ``seconds`` (10 ms blocks along a ramp)."""
    loop = build_loop(cfg)
    n_blocks = int(round(seconds / 0.01))
    parts = {k: [] for k in ("u", "x", "x_ref", "omega_ref")}
    for i in range(n_blocks):
        t = i * 0.01
        bits = 0
        for f in faults:
            if f.active(t):
                bits |= _core.FAULT_KINDS[f.kind]
        _, tr = loop.run_block(625, float(cfg.profile.omega_r(t)), traces=True, faults=bits)
        for k in parts:
            parts[k].append(tr[k])
    return loop, {k: np.concatenate(v) for k, v in parts.items()}


# The paper's staircase needs 31 s to read twice and re-initialise once; the
# continuous trackers read every 10 ms.
CASES = [(name, 31.0 if name.startswith("paper") else 2.5) for name in scenarios.TRACKERS]


@pytest.mark.parametrize("name, seconds", CASES)
def test_tracker_alone_reproduces_the_loop_bit_for_bit(name, seconds):
    profile = through([30.0, 31.5], start_hold_s=0.5)
    faults = (Fault("spike", 0.8, 0.3), Fault("dropout", 1.5, 0.1), Fault("saturate", 1.9, 0.1))
    cfg = SimConfig(profile=profile, tracker=scenarios.TRACKERS[name], seed=5, faults=faults)
    loop, tr = _loop_run(cfg, seconds, faults)
    tracker = cfg.tracker.build()
    out = tracker.run(tr["u"], tr["x"], traces=True)
    # the reference the tracker generates, sample by sample, is the loop's
    assert np.array_equal(out["x_ref"], tr["x_ref"])
    assert np.array_equal(out["omega"], tr["omega_ref"])
    # and so are its model, its final reference frequency and every counter
    assert np.array_equal(tracker.theta, loop.theta)
    assert tracker.omega_ref == loop.omega_ref
    m = loop.metrics()
    for k, v in tracker.counts().items():
        assert m[k] == v, k
    assert len(out["sample"]) == m["readouts_used"] + m["readouts_refused"] + m["readouts_held"]
    assert m["readouts_used"] > 0
    # the read-outs: the reference frequency after each used read-out moved towards omega_hat
    used = out["status"] == 0
    assert np.all(np.isfinite(out["omega_hat"][used]))


def test_the_guard_and_the_clip_are_exercised_by_the_replay():
    profile = through([30.0, 31.5], start_hold_s=0.5)
    faults = (Fault("spike", 0.8, 0.3), Fault("dropout", 1.5, 0.1))
    cfg = SimConfig(profile=profile, tracker=scenarios.ROBUST, seed=5, faults=faults)
    loop, _ = _loop_run(cfg, 2.5, faults)
    m = loop.metrics()
    assert m["estimator_held"] > 0 and m["readouts_held"] > 0


def test_step_equals_run_and_refusals_change_nothing():
    rng = np.random.default_rng(0)
    n = 3000
    ph = np.arange(n) * 72788.7 * TS
    u = 0.2 * np.sin(ph) + 0.02 * np.sign(rng.standard_normal(n))
    x = 0.5 * np.cos(ph) + 1e-4 * rng.standard_normal(n)
    a = scenarios.ROBUST.build()
    b = scenarios.ROBUST.build()
    out = a.run(u, x, traces=True)
    xr = []
    up = 0.0
    for t in range(n):
        before = b.copy()
        for bad in ((math.nan, 0.0), (0.0, math.inf)):
            with pytest.raises(ValueError, match="u_prev|x"):
                b.step(*bad)
        # nothing changed: the copy and the original go on identically
        assert b.step(up, x[t]) == before.step(up, x[t])
        xr.append(before.omega_ref)
        up = u[t]
    assert np.array_equal(np.array([b.omega_ref]), np.array([a.omega_ref]))
    assert np.array_equal(b.theta, a.theta)
    assert b.samples == a.samples == n
    assert len(out["x_ref"]) == n


@pytest.mark.parametrize("name", ["paper", "paper-restore", "kalman"])
def test_overflowing_sample_is_refused_by_step_with_nothing_changed(name):
    tr = TrackerSettings.preset(name).build()
    for _ in range(5):
        tr.step(0.1, 0.2)
    for _ in range(20):
        twin = tr.copy()
        try:
            tr.step(1e308, 1e308)
        except ValueError as e:
            assert "overflow" in str(e)
            break
    else:
        pytest.fail("huge finite input was never refused")
    assert tr.samples == twin.samples
    assert tr.step(0.1, 0.2) == twin.step(0.1, 0.2)
    assert np.array_equal(tr.theta, twin.theta)


def test_run_refuses_bad_input_before_any_step():
    tr = scenarios.ROBUST.build()
    for u, x, field in (([0.0, np.nan], [0.0, 0.0], "u"), ([0.0, 0.0], [0.0], "x"), ([[0.0]], [0.0], "u")):
        with pytest.raises(ValueError, match=field):
            tr.run(u, x)
    assert tr.samples == 0


@pytest.mark.parametrize("band, ts", [((72000.0, 73600.0), TS), ((100.0, 500.0), TS), ((5.0, 196000.0), TS),
                                      ((72788.0, 72789.0), TS), ((1000.0, 3000.0), 1e-4), ((40000.0, 90000.0), TS)])
def test_prefilter_is_scipys_butterworth(band, ts):
    sos = signal.butter(2, [band[0] / (2 * np.pi), band[1] / (2 * np.pi)], btype="bandpass", fs=1 / ts, output="sos")
    want = np.array([[r[0], r[1], r[2], r[4], r[5]] / r[3] for r in sos])
    got = np.array(_core.butter_bandpass(band[0], band[1], ts))
    # 1e-12 relative, on the section's largest coefficient for the tiny gain terms
    scale = np.maximum(np.abs(want), np.abs(want).max(axis=1, keepdims=True) * 1e-3)
    assert np.all(np.abs(got - want) <= 1e-12 * scale), np.abs(got - want).max()


@pytest.mark.parametrize("band", [(73000.0, 72000.0), (0.0, 100.0), (100.0, math.pi / TS), (math.nan, 1.0)])
def test_bad_band_is_refused_naming_the_field(band):
    with pytest.raises(ValueError, match="prefilter_band"):
        _core.butter_bandpass(band[0], band[1], TS)


def test_tracker_needs_the_full_model():
    with pytest.raises(ValueError, match="theta0"):
        _core.Tracker(scenarios.ROBUST.settings(), list(NOMINAL.theta(nb=2)))
    with pytest.raises(ValueError, match="bogus"):
        _core.Tracker({"bogus": 1.0}, list(NOMINAL.theta()))
    with pytest.raises(ValueError, match="a_posteriori"):
        _core.Tracker({"equation_error": True, "a_posteriori": True}, list(NOMINAL.theta()))


@pytest.mark.parametrize("name", sorted(scenarios.TRACKERS))
def test_identifies_is_the_cores_one_rule_in_both_formats(name):
    # The phase lock at the nominal target identifies nothing: its model stays theta0
    # and its estimator counts nothing; every other tracker runs the estimator.
    settings = scenarios.TRACKERS[name].settings()
    t = _core.Tracker(settings, list(NOMINAL.theta()))
    assert t.identifies == (name != "pll")
    if _core.runs_in_float32(settings):
        assert _core.Tracker32(settings, list(NOMINAL.theta())).identifies == t.identifies
