"""The Rust RPE-OE estimator against the NumPy oracle, known answers and bad input."""

import numpy as np
import pytest
from hypothesis import given, strategies as st
from scipy import signal

import resotrack
from resotrack.oracle import OracleRpeOe, resonance_frequency_roots

from conftest import random_stable_system


def simulate_oe(b, f, u, noise):
    x0 = signal.lfilter(np.r_[0.0, b], np.r_[1.0, f], u)
    return x0 + noise


def excitation(rng, n):
    t = np.arange(n)
    rbs = np.sign(rng.standard_normal(n))
    return rbs + 0.5 * np.sin(0.3 * t + rng.uniform(0, 6)) + 0.3 * np.sin(1.7 * t)


@given(
    seed=st.integers(0, 2**32 - 1),
    lam=st.floats(0.98, 1.0),
    p0=st.floats(0.1, 1000.0),
    noise=st.floats(0.0, 0.1),
    nb=st.sampled_from([2, 3]),
)
def test_rust_matches_numpy_oracle(seed, lam, p0, noise, nb):
    rng = np.random.default_rng(seed)
    b, f = random_stable_system(rng, nb)
    n = 5000
    u = excitation(rng, n)
    x = simulate_oe(b, f, u, noise * rng.standard_normal(n))
    theta0 = np.r_[b[:nb], f] + 0.05 * rng.standard_normal(nb + 3)
    if not resotrack.is_stable(theta0):
        theta0 = np.r_[b[:nb] * 0.9, f]
    rust = resotrack.RpeOe(theta0, forgetting_factor=lam, initial_covariance=p0, nb=nb)
    oracle = OracleRpeOe(theta0, forgetting_factor=lam, initial_covariance=p0, nb=nb)
    th_r = rust.run(u, x)
    th_o = oracle.run(u, x)
    scale = np.abs(th_o).max(axis=0)
    np.testing.assert_allclose(th_r, th_o, rtol=1e-9, atol=1e-9 * scale.max())
    np.testing.assert_allclose(rust.covariance, oracle.P, rtol=1e-9, atol=1e-9 * np.abs(oracle.P).max())


def test_step_equals_run_and_returns_prediction(theta_nominal):
    rng = np.random.default_rng(1)
    u = rng.standard_normal(300)
    x = rng.standard_normal(300) * 0.01
    a = resotrack.RpeOe(theta_nominal)
    b = resotrack.RpeOe(theta_nominal)
    o = OracleRpeOe(theta_nominal)
    th = a.run(u, x)
    for t in range(300):
        up = u[t - 1] if t else 0.0
        assert b.step(up, x[t]) == pytest.approx(o.step(up, x[t]), rel=1e-9, abs=1e-15)
    np.testing.assert_array_equal(th[-1], b.theta)


@pytest.mark.parametrize("nb", [2, 3])
def test_noise_free_system_is_identified_from_a_perturbed_start(nb):
    rng = np.random.default_rng(7)
    b, f = random_stable_system(rng, nb)
    n = 20000
    u = excitation(rng, n)
    x = simulate_oe(b, f, u, np.zeros(n))
    truth = np.r_[b[:nb], f]
    theta0 = truth + np.r_[0.1 * b[:nb], 0.02, -0.02, 0.01]
    assert resotrack.is_stable(theta0)
    est = resotrack.RpeOe(theta0, forgetting_factor=0.999, initial_covariance=100.0, nb=nb)
    est.run(u, x)
    np.testing.assert_allclose(est.theta, truth, rtol=1e-6, atol=1e-8)


def test_covariance_symmetric_positive_definite_paper_defaults(theta_nominal):
    from resotrack.plant import NOMINAL

    rng = np.random.default_rng(3)
    n = 200_000
    b, f = NOMINAL.transfer_function()
    u = 0.02 * np.sign(rng.standard_normal(n)) + 0.2 * np.sin(72788.73 * 1.6e-5 * np.arange(n))
    x = simulate_oe(b, f, u, 1e-4 * rng.standard_normal(n))
    est = resotrack.RpeOe(theta_nominal)
    est.run(u, x)
    P = est.covariance
    np.testing.assert_array_equal(P, P.T)
    assert np.linalg.eigvalsh(P).min() > 0


@given(seed=st.integers(0, 2**32 - 1))
def test_pole_solver_agrees_with_numpy_roots(seed):
    rng = np.random.default_rng(seed)
    _, f = random_stable_system(rng)
    theta = np.r_[0.1, 0.2, 0.3, f]
    ts = 1.6e-5
    w_np = resonance_frequency_roots(theta, ts)
    assert resotrack.resonance_frequency(theta, ts) == pytest.approx(w_np, rel=1e-10)
    # Any warm start in the upper half plane gives the same pole.
    z0 = complex(rng.uniform(-1, 1), rng.uniform(0.01, 1))
    assert resotrack.resonance_frequency(theta, ts, z0) == pytest.approx(w_np, rel=1e-10)


def test_pole_solver_nominal_and_errors(theta_nominal):
    w = resotrack.resonance_frequency(theta_nominal, 1.6e-5)
    assert w == pytest.approx(resonance_frequency_roots(theta_nominal, 1.6e-5), rel=1e-12)
    three_real = np.r_[0, 0, 0, -np.poly([0.1, 0.2, 0.3])[1:] * -1]
    with pytest.raises(ValueError, match="no complex pole"):
        resotrack.resonance_frequency(three_real, 1.6e-5)
    with pytest.raises(ValueError, match="ts"):
        resotrack.resonance_frequency(theta_nominal, 0.0)
    with pytest.raises(ValueError, match="theta"):
        resotrack.resonance_frequency([1.0, float("nan"), 0.0], 1.6e-5)
    with pytest.raises(ValueError, match="theta"):
        resotrack.resonance_frequency([1.0, 2.0], 1.6e-5)


# ---- bad input: refused with a ValueError naming the field, state unchanged ----

def snapshot(e):
    return e.theta.copy(), e.covariance.copy(), e.last_error, e.rejected


def assert_same(a, b):
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2:] == b[2:]


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"forgetting_factor": 0.0}, "forgetting_factor"),
        ({"forgetting_factor": 1.0001}, "forgetting_factor"),
        ({"forgetting_factor": float("nan")}, "forgetting_factor"),
        ({"initial_covariance": 0.0}, "initial_covariance"),
        ({"initial_covariance": -1.0}, "initial_covariance"),
        ({"initial_covariance": float("inf")}, "initial_covariance"),
        ({"nb": 4}, "nb"),
    ],
)
def test_bad_settings_are_refused(theta_nominal, kwargs, field):
    with pytest.raises(ValueError, match=field):
        resotrack.RpeOe(theta_nominal, **kwargs)


def test_bad_theta0_is_refused(theta_nominal):
    with pytest.raises(ValueError, match="theta0"):
        resotrack.RpeOe(theta_nominal[:5])
    with pytest.raises(ValueError, match="theta0"):
        resotrack.RpeOe(theta_nominal, nb=2)
    with pytest.raises(ValueError, match="theta0"):
        resotrack.RpeOe(np.r_[theta_nominal[:5], np.nan])
    unstable = np.r_[theta_nominal[:3], 0.0, 0.0, 1.5]
    with pytest.raises(ValueError, match="theta0.*stable"):
        resotrack.RpeOe(unstable)


def test_bad_samples_are_refused_with_state_unchanged(theta_nominal):
    rng = np.random.default_rng(0)
    e = resotrack.RpeOe(theta_nominal)
    e.run(rng.standard_normal(500), 0.01 * rng.standard_normal(500))
    before = snapshot(e)
    for up, x, field in [(np.nan, 0.0, "u_prev"), (np.inf, 0.0, "u_prev"), (0.0, np.nan, "x"), (0.0, -np.inf, "x")]:
        with pytest.raises(ValueError, match=field):
            e.step(up, x)
        assert_same(before, snapshot(e))
    good = rng.standard_normal(100)
    bad = good.copy()
    bad[50] = np.nan
    with pytest.raises(ValueError, match="u"):
        e.run(bad, good)
    with pytest.raises(ValueError, match="x"):
        e.run(good, bad)
    with pytest.raises(ValueError, match="x"):
        e.run(good, good[:99])
    with pytest.raises((ValueError, TypeError)):
        e.run(good.reshape(10, 10), good.reshape(10, 10))
    assert_same(before, snapshot(e))


def test_reset_keeps_or_restores_theta(theta_nominal):
    rng = np.random.default_rng(2)
    e = resotrack.RpeOe(theta_nominal)
    e.run(rng.standard_normal(2000), 0.01 * rng.standard_normal(2000))
    th = e.theta.copy()
    e.reset()
    np.testing.assert_array_equal(e.theta, th)
    np.testing.assert_array_equal(e.covariance, 100.0 * np.eye(6))
    e.reset(keep_theta=False)
    np.testing.assert_array_equal(e.theta, theta_nominal)
    # After a reset the filters start from zero again: x_hat(0) = 0.
    assert e.step(0.0, 1.0) == 0.0


def test_stability_guard_keeps_previous_theta():
    # A system at the stability edge: updates that would make F unstable are rejected.
    theta0 = np.r_[1.0, 0.0, 0.0, np.real(np.poly([0.999 * np.exp(1j), 0.999 * np.exp(-1j), 0.5]))[1:]]
    e = resotrack.RpeOe(theta0, forgetting_factor=1.0, initial_covariance=1e6)
    rng = np.random.default_rng(5)
    for _ in range(2000):
        e.step(rng.standard_normal(), 50 * rng.standard_normal())
        assert resotrack.is_stable(e.theta)
    assert e.rejected > 0
