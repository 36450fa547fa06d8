"""Every estimator variant against the NumPy oracle, and P's invariants over millions of samples."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import signal

import resotrack
from resotrack.oracle import OracleRpeOe
from resotrack.plant import NOMINAL, OMEGA_R_NOMINAL, TS
from resotrack.scenarios import ROBUST
from resotrack.device import Device

from conftest import random_stable_system

BAND_SOS = ROBUST.prefilter_sections()

VARIANTS = {
    "kalman": dict(method="kalman", noise_variance=0.0025, drift_b=1e-9, drift_f=1e-8, initial_covariance=1.0),
    "trace": dict(forgetting_factor=0.99, max_trace=5.0),
    "project": dict(stability_guard="project", stability_radius=0.99, initial_covariance=1e3),
    "aposteriori": dict(a_posteriori=True),
    "equation_error": dict(equation_error=True),
    "equation_error_kalman_clip": dict(equation_error=True, method="kalman", drift_f=1e-8, outlier_gate=2.0, sigma0=0.01,
                                       scale_time=50.0),
    "prefilter": dict(prefilter=[[0.2, 0.1, 0.05, -0.5, 0.2], [1.0, -0.3, 0.0, 0.1, 0.0]]),
    "gate": dict(outlier_gate=2.0, sigma0=0.01, scale_time=50.0),
    "max_step": dict(max_step=1e-3, initial_covariance=10.0),
    "all": dict(method="kalman", noise_variance=0.0025, drift_f=1e-8, max_trace=50.0, stability_guard="project", a_posteriori=True,
                prefilter=[[0.3, 0.0, -0.3, -0.2, 0.4]]),
}


@pytest.mark.parametrize("name", sorted(VARIANTS))
@settings(max_examples=8)
@given(seed=st.integers(0, 2**32 - 1))
def test_variant_matches_oracle(name, seed):
    rng = np.random.default_rng(seed)
    b, f = random_stable_system(rng)
    n = 3000
    u = np.sign(rng.standard_normal(n)) + 0.4 * np.sin(0.7 * np.arange(n))
    x = signal.lfilter(np.r_[0, b], np.r_[1, f], u) + 0.05 * rng.standard_normal(n)
    theta0 = np.r_[b * 0.8, f]
    kw = VARIANTS[name]
    rust = resotrack.RpeOe(theta0, **kw)
    orc = OracleRpeOe(theta0, **kw)
    th_r, th_o = rust.run(u, x), orc.run(u, x)
    np.testing.assert_allclose(th_r, th_o, rtol=1e-9, atol=1e-9 * np.abs(th_o).max())
    np.testing.assert_allclose(rust.covariance, orc.P, rtol=1e-9, atol=1e-9 * np.abs(orc.P).max())
    assert rust.rejected == orc.rejected


def test_projection_keeps_updates_that_rejection_drops():
    rng = np.random.default_rng(4)
    theta0 = np.r_[1.0, 0.0, 0.0, np.real(np.poly([0.995 * np.exp(1j), 0.995 * np.exp(-1j), 0.5]))[1:]]
    u = rng.standard_normal(3000)
    x = 40 * rng.standard_normal(3000)
    rej = resotrack.RpeOe(theta0, forgetting_factor=1.0, initial_covariance=1e6)
    proj = resotrack.RpeOe(theta0, forgetting_factor=1.0, initial_covariance=1e6, stability_guard="project", stability_radius=0.999)
    rej.run(u, x)
    th = proj.run(u, x)
    assert rej.rejected > 0
    assert all(resotrack.is_stable(t) for t in th[::50])
    assert np.abs(np.roots(np.r_[1, proj.theta[3:]])).max() <= 0.999 + 1e-9


def test_bad_variant_settings_are_refused(theta_nominal):
    for kw, field in [
        (dict(method="newton"), "method"),
        (dict(method="kalman", noise_variance=0.0), "noise_variance"),
        (dict(method="kalman", drift_f=-1.0), "drift_f"),
        (dict(method="kalman", drift_b=float("nan")), "drift_b"),
        (dict(max_trace=0.0), "max_trace"),
        (dict(stability_guard="clip"), "stability_guard"),
        (dict(stability_guard="project", stability_radius=1.0), "stability_radius"),
        (dict(prefilter=[[1.0, 2.0]]), "prefilter"),
        (dict(prefilter=[[1.0, 0, 0, 0, 0]] * 3), "prefilter"),
        (dict(prefilter=[[np.nan, 0, 0, 0, 0]]), "prefilter"),
    ]:
        with pytest.raises(ValueError, match=field):
            resotrack.RpeOe(theta_nominal, **kw)


def drive_signals(n, seed, omega=OMEGA_R_NOMINAL - 3.0):
    """u and x of the drive loop at steady state: sinusoid at omega, RBS, noise (no controller needed)."""
    rng = np.random.default_rng(seed)
    b, f = NOMINAL.with_omega_r(omega).transfer_function()
    t = np.arange(n)
    u = 0.19 * np.sin(omega * TS * t) + 0.02 * np.sign(rng.standard_normal(n))
    x = signal.lfilter(np.r_[0, b], np.r_[1, f], u) + 1e-4 * rng.standard_normal(n)
    x += 0.0027 * signal.lfilter(*signal.butter(2, 100 / (2 * np.pi), fs=1 / TS), rng.standard_normal(n)) * 50
    return u, x


@pytest.mark.parametrize("tracker", ["robust", "paper"])
def test_covariance_stays_spd_and_bounded_over_millions_of_samples(tracker, theta_nominal):
    from resotrack.scenarios import TRACKERS

    kw = TRACKERS[tracker].estimator_kwargs()
    est = resotrack.RpeOe(theta_nominal, **kw)
    traces = []
    for chunk in range(4):                       # 4 x 600k = 2.4 million samples (38 s of data)
        u, x = drive_signals(600_000, chunk)
        est.run(u, x)
        P = est.covariance
        np.testing.assert_array_equal(P, P.T)
        assert np.linalg.eigvalsh(P).min() > 0, tracker
        traces.append(np.trace(P))
        assert np.all(np.isfinite(est.theta))
    if tracker == "robust":
        # The random walk adds q to the diagonal; the data keep it from growing without bound.
        assert traces[-1] < 10 * max(traces[0], kw["initial_covariance"] * 6)


@pytest.mark.parametrize("keep_states", [False, True])
def test_reset_kinds_match_oracle(keep_states):
    """A reset mid-run (the paper's full one, and P alone with the filter states kept)
    leaves the core and the NumPy oracle on the same trajectory."""
    rng = np.random.default_rng(12)
    b, f = random_stable_system(rng)
    n = 3000
    u = np.sign(rng.standard_normal(n)) + 0.4 * np.sin(0.7 * np.arange(n))
    x = signal.lfilter(np.r_[0, b], np.r_[1, f], u) + 0.05 * rng.standard_normal(n)
    theta0 = np.r_[b * 0.8, f]
    rust, orc = resotrack.RpeOe(theta0), OracleRpeOe(theta0)
    a_r, a_o = rust.run(u[:1500], x[:1500]), orc.run(u[:1500], x[:1500])
    rust.reset(keep_states=keep_states)
    orc.reset(keep_states=keep_states)
    np.testing.assert_array_equal(rust.covariance, orc.P)
    # the step after the reset: the full reset predicts from zeroed states, P alone
    # goes on predicting the signal
    xr, xo = rust.step(u[1499], x[1500]), orc.step(u[1499], x[1500])
    assert xr == pytest.approx(xo, rel=1e-9, abs=1e-12)
    if keep_states:
        assert abs(xo - x[1500]) < 0.5 * np.abs(x).max()
    else:
        assert xo == pytest.approx(a_o[-1, 0] * u[1499], rel=1e-12)   # x_hat = b1 u(t-1), states zero
    th_r, th_o = [], []
    for t in range(1501, n):
        rust.step(u[t - 1], x[t])
        orc.step(u[t - 1], x[t])
        th_r.append(np.array(rust.theta))
        th_o.append(orc.theta.copy())
    th_r, th_o = np.array(th_r), np.array(th_o)
    np.testing.assert_allclose(th_r, th_o, rtol=1e-8, atol=1e-8 * np.abs(th_o).max())
    np.testing.assert_allclose(a_r, a_o, rtol=1e-9, atol=1e-9 * np.abs(a_o).max())


def test_reset_kind_is_a_tracker_setting():
    from resotrack.simulation import TrackerSettings

    assert TrackerSettings.preset("paper").reset_kind == "all"
    assert TrackerSettings(reset_kind="covariance").build(Device.paper()) is not None
    with pytest.raises(ValueError, match="reset_keep_theta"):
        TrackerSettings(reset_kind="covariance", reset_keep_theta=False)
    with pytest.raises(ValueError, match="reset_kind"):
        TrackerSettings(reset_kind="p")
    with pytest.raises(ValueError, match="reset_keep_theta"):
        resotrack.RpeOe(NOMINAL.theta()).reset(keep_theta=False, keep_states=True)
