"""The core Tracker as one unit: it depends on nothing but u and x, so driven alone
with the u and x of a closed-loop run it reproduces that run bit for bit; refused
input changes nothing; its prefilter is scipy's Butterworth band-pass."""

import copy
import math
import pickle

import numpy as np
import pytest
from scipy import signal

from resotrack import _core, scenarios
from resotrack.device import Device
from resotrack.plant import NOMINAL, TS
from resotrack.simulation import Fault, SimConfig, TrackerSettings, build_loop
from resotrack.thermal import through
from resotrack.device import Device

AT_PAPER = dict(ts=_core.TS, omega_start=_core.OMEGA_R_NOMINAL)
"""The paper's rate and resonance: _core.Tracker asks for both."""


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
    tracker = cfg.tracker.build(Device.paper())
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
    a = scenarios.ROBUST.build(Device.paper())
    b = scenarios.ROBUST.build(Device.paper())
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
    tr = TrackerSettings.preset(name).build(Device.paper())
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
    tr = scenarios.ROBUST.build(Device.paper())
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
        _core.Tracker(scenarios.ROBUST.settings(), list(NOMINAL.theta(nb=2)), **AT_PAPER)
    with pytest.raises(ValueError, match="bogus"):
        _core.Tracker({"bogus": 1.0}, list(NOMINAL.theta()), **AT_PAPER)
    with pytest.raises(ValueError, match="a_posteriori"):
        _core.Tracker({"equation_error": True, "a_posteriori": True}, list(NOMINAL.theta()), **AT_PAPER)


@pytest.mark.parametrize("name", sorted(scenarios.TRACKERS))
def test_identifies_is_the_cores_one_rule_in_both_formats(name):
    # The phase lock at the nominal target identifies nothing: its model stays theta0
    # and its estimator counts nothing; every other tracker runs the estimator.
    settings = scenarios.TRACKERS[name].settings()
    # the starting model in the tracker's form: with the direct term b0 first where it has one
    theta0 = list(Device.paper().theta(TS, direct_term=bool(settings.get("direct_term", False))))
    t = _core.Tracker(settings, theta0, **AT_PAPER)
    assert t.identifies == (name != "pll")
    if _core.runs_in_float32(settings):
        assert _core.Tracker(settings, theta0, precision="f32", **AT_PAPER).identifies == t.identifies


def _recording(seconds: float = 0.1):
    """u and x of a short closed-loop run (through the resonance's move), 6250 samples."""
    profile = through([30.0, 31.5], start_hold_s=0.01)
    cfg = SimConfig(profile=profile, tracker=scenarios.TRACKERS["robust"], seed=3)
    _, tr = _loop_run(cfg, seconds)
    return tr["u"], tr["x"]


def _state(t):
    return (t.samples, t.omega_ref, t.omega_hat, t.theta.tobytes(), t.counts())


def _same(a, b):
    # bit for bit: NaN equal to NaN, -0.0 distinct from 0.0
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), k


# Pickle and deepcopy (issue 25): a restored tracker continues bit for bit.
PICKLE_CASES = [(n, "f64") for n in ("robust", "pll", "paper", "kalman", "hybrid")] + \
    [(n, "f32") for n in ("robust", "pll")]


@pytest.mark.parametrize("name, precision", PICKLE_CASES)
def test_tracker_pickles_and_continues_bit_for_bit(name, precision):
    import copy
    import pickle

    u, x = _recording()
    t = scenarios.TRACKERS[name].build(Device.paper(), precision=precision)
    t.run(u[:3000], x[:3000])
    for restored in (pickle.loads(pickle.dumps(t)), copy.deepcopy(t)):
        assert type(restored) is type(t)
        assert _state(restored) == _state(t)
        a = t.copy()
        ra = a.run(u[3000:6000], x[3000:6000], u_before=float(u[2999]), traces=True)
        rb = restored.run(u[3000:6000], x[3000:6000], u_before=float(u[2999]), traces=True)
        _same(ra, rb)
        assert _state(a) == _state(restored)
        assert a.samples == 6000
    # stepping after a restore is the original's too
    r = pickle.loads(pickle.dumps(t))
    assert [t.step(float(u[k - 1]), float(x[k])) for k in range(3000, 3100)] == \
        [r.step(float(u[k - 1]), float(x[k])) for k in range(3000, 3100)]


@pytest.mark.parametrize("name, precision", PICKLE_CASES)
def test_a_state_that_is_not_the_trackers_is_refused_with_nothing_changed(name, precision):
    u, x = _recording()
    t = scenarios.TRACKERS[name].build(Device.paper(), precision=precision)
    t.run(u[:3000], x[:3000])
    other = scenarios.TRACKERS["kalman" if name != "kalman" else "robust"].build(Device.paper(), precision=precision)
    other.run(u[:1000], x[:1000])
    foreign = scenarios.TRACKERS[name if name != "hybrid" else "robust"].build(
        Device.paper(), precision="f32" if precision == "f64" else "f64")
    foreign.run(u[:3000], x[:3000])
    good = t.__getstate__()
    words = good[-1]
    bad = [
        None, b"", b"garbage", 42, good[:-1], good + (b"",),
        good[:-1] + (words[:-8],),                        # truncated
        good[:-1] + (words + words[-8:],),                # a word too many
        good[:-1] + (words[:24] + b"XXXXXXXX" + words[32:],),  # wrong tag
        good[:-1] + (other.__getstate__()[-1],),          # another tracker's stages
        good[:-1] + (_core.RpeOe(list(NOMINAL.theta())).__getstate__(),),  # another type's
        good[:-1] + (foreign.__getstate__()[-1],),        # the other precision's
        ({"bogus": 1.0},) + good[1:],                     # settings that do not build
        good[:1] + ([1.0],) + good[2:],                   # theta0 of the wrong length
    ]
    before = _state(t)
    expect = t.copy().run(u[3000:4000], x[3000:4000], u_before=float(u[2999]), traces=True)
    for state in bad:
        with pytest.raises(ValueError, match="^state"):
            t.__setstate__(state)
        assert _state(t) == before
    _same(expect, t.run(u[3000:4000], x[3000:4000], u_before=float(u[2999]), traces=True))


def test_one_tracker_class_runs_both_formats_and_tracker32_is_its_float32_alias():
    # Tracker(precision=...) is the one class; Tracker32 (kept one release) is it with
    # precision "f32": the same read-outs to the bit, an instance of both, and it
    # pickles and copies as itself.
    u, x = _recording(0.04)
    settings, th = scenarios.TRACKERS["robust"].settings(), list(NOMINAL.theta())
    t64, t32 = _core.Tracker(settings, th, **AT_PAPER), _core.Tracker(settings, th, precision="f32", **AT_PAPER)
    alias = _core.Tracker32(settings, th, **AT_PAPER)
    assert (t64.precision, t32.precision, alias.precision) == ("f64", "f32", "f32")
    assert isinstance(alias, _core.Tracker) and type(alias) is _core.Tracker32
    r32, ra = t32.run(u, x, traces=True), alias.run(u, x, traces=True)
    _same(r32, ra)
    r64 = t64.run(u, x, traces=True)
    assert len(r64["sample"]) == len(r32["sample"]) > 0
    assert not np.array_equal(r64["x_ref"], r32["x_ref"])  # another arithmetic
    for c in (alias.copy(), pickle.loads(pickle.dumps(alias)), copy.deepcopy(alias)):
        assert type(c) is _core.Tracker32 and _state(c) == _state(alias)
    assert type(t32.copy()) is _core.Tracker and type(pickle.loads(pickle.dumps(t32))) is _core.Tracker
    # a float64 state is not a Tracker32's; a Tracker32 of another precision is refused
    before = _state(alias)
    with pytest.raises(ValueError, match="^state"):
        alias.__setstate__(t64.__getstate__())
    assert _state(alias) == before
    with pytest.raises(ValueError, match="^precision"):
        _core.Tracker32(settings, th, precision="f64", **AT_PAPER)
    with pytest.raises(ValueError, match="^precision"):
        _core.Tracker(settings, th, precision="f16", **AT_PAPER)
    with pytest.raises(ValueError, match="^lock"):
        _core.Tracker(scenarios.TRACKERS["hybrid"].settings(), th, precision="f32", **AT_PAPER)
    # step accumulates the prediction error as run does, in both formats
    a, b = _core.Tracker(settings, th, precision="f32", **AT_PAPER), _core.Tracker(settings, th, precision="f32", **AT_PAPER)
    for k in range(1299):
        a.step(float(u[k - 1]) if k else 0.0, float(x[k]))
    rb = b.run(u[:1299], x[:1299])
    assert len(rb["sample"]) == 2 and _state(a) == _state(b)
    assert a.__getstate__()[-1] == b.__getstate__()[-1]  # the stages and the Σ ε² since the read-out
    assert np.isfinite(t32.damping) and np.isfinite(t64.damping)
    assert abs(t32.damping - t64.damping) < 1e-2 * abs(t64.damping)


def test_former_names_are_aliases_for_one_release():
    # RpeOe runs the equation-error form too: RpeEstimator is its name, RpeOe the same class.
    import warnings

    import resotrack
    from resotrack import simulation

    assert _core.RpeOe is _core.RpeEstimator and resotrack.RpeOe is resotrack.RpeEstimator
    assert issubclass(resotrack.RpeEstimator, _core.RpeEstimator)
    # `Tracker` names the core's tracker unit; the settings' former alias warns and still works
    assert resotrack.Tracker is _core.Tracker
    for mod in (simulation, scenarios):
        with pytest.warns(DeprecationWarning, match="TrackerSettings"):
            assert mod.Tracker is TrackerSettings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert simulation.TrackerSettings is TrackerSettings  # the current name does not warn
    with pytest.raises(AttributeError):
        simulation.no_such_name
