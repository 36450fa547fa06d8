"""The controller's difference equation against scipy.signal.lfilter."""

import numpy as np
import pytest
from hypothesis import given, strategies as st
from scipy import signal

import resotrack


def random_stable_den(rng, order):
    r = rng.uniform(0.2, 0.995, size=(order + 1) // 2)
    ang = rng.uniform(0.1, 3.0, size=len(r))
    roots = np.r_[r * np.exp(1j * ang), r * np.exp(-1j * ang)][:order] if order % 2 == 0 else None
    if order % 2:
        roots = np.r_[r[:-1] * np.exp(1j * ang[:-1]), r[:-1] * np.exp(-1j * ang[:-1]), rng.uniform(-0.9, 0.9)]
    return np.real(np.poly(roots))


@given(seed=st.integers(0, 2**32 - 1), order=st.integers(1, 8))
def test_step_response_equals_lfilter(seed, order):
    rng = np.random.default_rng(seed)
    den = random_stable_den(rng, order) * rng.uniform(0.5, 2.0)
    num = rng.normal(size=order + 1)
    k = resotrack.Controller(num, den)
    e = np.ones(3000)
    want = signal.lfilter(num, den, e)
    got = k.run(e)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    # step() per sample is the same arithmetic as run()
    k2 = resotrack.Controller(num, den)
    assert [k2.step(1.0) for _ in range(50)] == list(got[:50])


def test_from_ss_and_reset():
    A = [[0.5, 0.1], [-0.1, 0.5]]
    k = resotrack.Controller.from_ss(A, [1.0, 0.0], [0.0, 1.0], 0.5)
    assert k.order == 2
    u1 = k.run(np.ones(20))
    k.reset()
    np.testing.assert_array_equal(k.run(np.ones(20)), u1)
    num, den = signal.ss2tf(np.array(A), np.array([[1.0], [0.0]]), np.array([[0.0, 1.0]]), np.array([[0.5]]))
    np.testing.assert_allclose(u1, signal.lfilter(num[0], den, np.ones(20)), rtol=1e-12)


def test_bad_controllers_are_refused():
    with pytest.raises(ValueError, match="num"):
        resotrack.Controller([1.0, 2.0, 3.0], [1.0, 0.5])
    with pytest.raises(ValueError, match="den"):
        resotrack.Controller([1.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="den"):
        resotrack.Controller([1.0], np.r_[1.0, np.zeros(9)])
    with pytest.raises(ValueError, match="num"):
        resotrack.Controller([np.nan], [1.0])
    with pytest.raises(ValueError, match="A"):
        resotrack.Controller.from_ss([[1.0, 0.0]], [1.0], [1.0], 0.0)
    k = resotrack.Controller([0.5, 0.5], [1.0, 0.0])
    k.step(1.0)
    with pytest.raises(ValueError, match="e"):
        k.step(float("inf"))
    with pytest.raises(ValueError, match="e"):
        k.run(np.array([1.0, np.nan]))
    assert k.step(0.0) == 0.5  # the state was not touched by the refused calls
