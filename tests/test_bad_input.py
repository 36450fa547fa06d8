"""Bad input across the Python API: wrong shapes and dtypes, NaN and Inf, out-of-range
settings. Each is refused with an error that names the field and leaves the object
as it was; array-likes NumPy can cast to float64 (lists, integer arrays, strided
views) are accepted and give the same result as float64 arrays."""

import dataclasses

import numpy as np
import pytest

import resotrack
from resotrack import _core, scenarios
from resotrack.plant import NOMINAL
from resotrack.noise import NoiseModel
from resotrack.simulation import Fault, SimConfig, simulate
from resotrack.thermal import constant

AT_PAPER = dict(ts=_core.TS, omega_start=_core.OMEGA_R_NOMINAL)
"""The paper's rate and resonance: _core.Tracker asks for both."""


def estimator_state(e):
    return (e.theta.tobytes(), e.covariance.tobytes(), e.last_error, e.rejected, e.gated, e.clipped)


@pytest.fixture
def warm(theta_nominal):
    rng = np.random.default_rng(1)
    e = resotrack.RpeOe(theta_nominal)
    e.run(rng.standard_normal(300), 0.01 * rng.standard_normal(300))
    return e


@pytest.mark.parametrize(
    "u, x, field",
    [
        (np.zeros((10, 2)), np.zeros(20), "u"),                   # 2-D
        (np.zeros(20), np.zeros((4, 5)), "x"),                    # 2-D
        (np.array(["a"] * 20), np.zeros(20), "u"),                # strings
        (np.zeros(20), np.zeros(19), "x"),                        # length
        (np.zeros(20), np.r_[np.zeros(19), np.inf], "x"),         # Inf
        (np.r_[np.nan, np.zeros(19)], np.zeros(20), "u"),         # NaN
        (np.zeros(0, dtype=object), np.zeros(3), "x"),            # empty u, 3 x
        ("abc", np.zeros(3), "u"),
        (None, np.zeros(3), "u"),
    ],
)
def test_run_refuses_bad_arrays_naming_the_argument(warm, u, x, field):
    before = estimator_state(warm)
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        warm.run(u, x)
    assert estimator_state(warm) == before


def test_run_accepts_array_likes_as_float64(theta_nominal):
    rng = np.random.default_rng(2)
    ui = rng.integers(-3, 4, 400)
    xi = rng.integers(-2, 3, 400)
    ref = resotrack.RpeOe(theta_nominal).run(ui.astype(float), xi.astype(float))
    assert np.array_equal(resotrack.RpeOe(theta_nominal).run(ui, xi), ref)                  # int64 arrays
    assert np.array_equal(resotrack.RpeOe(theta_nominal).run(ui.tolist(), xi.tolist()), ref)  # lists
    assert np.array_equal(resotrack.RpeOe(theta_nominal).run(ui.astype(np.float32), xi.astype(np.float32)), ref)
    wide_u = np.repeat(ui.astype(float), 2)[::2]                                               # strided views
    wide_x = np.repeat(xi.astype(float), 2)[::2]
    assert not wide_u.flags.c_contiguous
    assert np.array_equal(resotrack.RpeOe(theta_nominal).run(wide_u, wide_x), ref)


@pytest.mark.parametrize("u, x, field", [(np.nan, 0.0, "u_prev"), (0.0, np.inf, "x"), ("a", 0.0, "u_prev"),
                                         (0.0, [1.0], "x"), (None, 0.0, "u_prev")])
def test_step_and_step_hold_refuse_bad_samples(warm, u, x, field):
    before = estimator_state(warm)
    for call in (warm.step, warm.step_hold):
        with pytest.raises((ValueError, TypeError), match=field):
            call(u, x)
        assert estimator_state(warm) == before


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(method="bayes"), "method"),
        (dict(method="kalman", noise_variance=0.0), "noise_variance"),
        (dict(method="kalman", drift_f=-1e-9), "drift_f"),
        (dict(method="kalman", drift_b=float("nan")), "drift_b"),
        (dict(max_trace=0.0), "max_trace"),
        (dict(stability_guard="clip"), "stability_guard"),
        (dict(stability_guard="project", stability_radius=1.0), "stability_radius"),
        (dict(prefilter=[[1.0, 0.0, 0.0, 0.0]]), "prefilter"),
        (dict(prefilter=[[1.0, 0.0, 0.0, float("nan"), 0.0]]), "prefilter"),
        (dict(outlier_gate=-1.0), "outlier_gate"),
        (dict(outlier_gate=2.0, scale_time=0.5), "scale_time"),
        (dict(outlier_gate=2.0, sigma0=0.0), "sigma0"),
        (dict(max_step=0.0), "max_step"),
    ],
)
def test_estimator_settings_are_refused_naming_the_field(theta_nominal, kwargs, field):
    with pytest.raises(ValueError, match=field):
        resotrack.RpeOe(theta_nominal, **kwargs)


def test_theta0_of_the_wrong_type_names_theta0():
    with pytest.raises((ValueError, TypeError), match="theta0"):
        resotrack.RpeOe("abcdef")
    with pytest.raises((ValueError, TypeError), match="theta0"):
        resotrack.RpeOe([[1.0] * 6])


def test_controller_run_refuses_bad_arrays_and_keeps_its_state():
    k = resotrack.Controller([0.1, 0.2], [1.0, -0.5])
    k.run(np.ones(10))
    for bad, field in [(np.zeros((2, 2)), "e"), (np.r_[0.0, np.nan], "e"), ("x", "e")]:
        with pytest.raises(ValueError, match=rf"^{field}\b"):
            k.run(bad)
    after = k.run(np.ones(5))
    ref = resotrack.Controller([0.1, 0.2], [1.0, -0.5])
    ref.run(np.ones(10))
    assert np.array_equal(after, ref.run(np.ones(5)))  # the refused calls changed nothing
    assert np.array_equal(resotrack.Controller([0.1, 0.2], [1.0, -0.5]).run([1, 2, 3]),
                          resotrack.Controller([0.1, 0.2], [1.0, -0.5]).run(np.array([1.0, 2.0, 3.0])))


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: NoiseModel(floor=-1e-4), "floor"),
        (lambda: NoiseModel(sigma_lf=float("nan")), "sigma_lf"),
        (lambda: NoiseModel(band=0.0), "band"),
        (lambda: SimConfig(profile=constant(30.0, 1.0), noise=NoiseModel(band=1e9)), "band"),  # above Nyquist
        (lambda: Fault("dropout", float("inf"), 1.0), "start_s"),
        (lambda: SimConfig(profile=constant(30.0, 1.0), seed=-1), "seed"),
        (lambda: SimConfig(profile=constant(30.0, 1.0), amplitude=float("nan")), "amplitude"),
        (lambda: SimConfig(profile=constant(30.0, 1.0), rbs_amplitude=-0.1), "rbs_amplitude"),
    ],
)
def test_python_settings_are_refused_naming_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


@pytest.mark.parametrize(
    "override, field",
    [
        (dict(drift_f=-1.0), "drift_f"),
        (dict(outlier_gate=0.0), "outlier_gate"),
        (dict(prefilter_band=(73000.0, 72000.0)), "prefilter_band"),
        (dict(omega_rate_limit=0.0), "omega_rate_limit"),
        (dict(omega_min=72900.0, omega_max=72700.0), "omega_max"),
        (dict(sensor_guard_threshold=float("nan")), "sensor_guard_threshold"),
        (dict(sensor_guard_max_hold_s=0.0), "sensor_guard_max_hold_s"),
    ],
)
def test_bad_tracker_settings_are_refused_before_running(override, field):
    # Refused when the settings are made (the core checks them), so never run.
    with pytest.raises(ValueError, match=field):
        tr = dataclasses.replace(scenarios.ROBUST, **override)
        simulate(SimConfig(profile=constant(30.0, 0.05), tracker=tr), progress=False)
    # and the core's own entry points refuse the same settings
    settings = {**scenarios.ROBUST.settings(), **override}
    with pytest.raises(ValueError, match=field):
        _core.normalize_tracker(settings)
    with pytest.raises(ValueError, match=field):
        _core.Tracker(settings, list(NOMINAL.theta()), **AT_PAPER)


@pytest.mark.parametrize("every", [-1, 0, 1.5, "2", True, [2], 2**64, np.float64(2.0)])
def test_run_refuses_an_every_that_is_not_a_count_naming_every(warm, every):
    before = estimator_state(warm)
    with pytest.raises(ValueError, match=r"^every: must be an integer in \[1, 2\*\*64\)"):
        warm.run(np.zeros(10), np.zeros(10), every=every)
    assert estimator_state(warm) == before
    assert warm.run(np.zeros(10), np.zeros(10), every=np.int64(5)).shape == (2, 6)  # NumPy integers count


UNSTABLE_F = np.real(np.poly([1.01 * np.exp(0.1j), 1.01 * np.exp(-0.1j), 0.5]))[1:]  # roots outside |z| = 1
NO_POLE_F = np.real(np.poly([0.9, 0.5, 0.2]))[1:]                                     # real roots only


@pytest.mark.parametrize("f, match", [(UNSTABLE_F, "^theta: F"), (NO_POLE_F, "^theta"),
                                      (np.array([np.nan, 0.0, 0.0]), "^theta: must be finite")])
def test_damping_of_one_model_without_a_damped_pole_names_theta_as_resonance_frequency(theta_nominal, f, match):
    theta = np.r_[theta_nominal[:3], f]
    for fn in (resotrack.damping, resotrack.resonance_frequency):
        with pytest.raises(ValueError, match=match):
            fn(theta, _core.TS)


def test_damping_of_a_batch_is_nan_where_resonance_frequency_is(theta_nominal):
    rows = np.vstack([theta_nominal, np.r_[theta_nominal[:3], UNSTABLE_F], theta_nominal,
                      np.r_[theta_nominal[:3], NO_POLE_F]])
    xi, w = resotrack.damping(rows, _core.TS), resotrack.resonance_frequency(rows, _core.TS)
    assert np.array_equal(np.isnan(xi), np.isnan(w)) and np.isnan(xi).tolist() == [False, True, False, True]
    assert xi[0] == xi[2] == resotrack.damping(theta_nominal, _core.TS) == pytest.approx(NOMINAL.xi, rel=1e-6)
