"""resotrack.Controller and resotrack.RpeOe take scipy.signal and python-control systems.

Known answers (round trips, the same u sequence as from coefficients) and every
refusal, each a ValueError naming the field.
"""

import warnings

import numpy as np
import pytest
from scipy import signal

import resotrack
from resotrack import _core, tf_to_theta, theta_from, theta_to_tf, to_dlti
from resotrack.controller import shipped
from resotrack.plant import NOMINAL

from conftest import random_stable_system

TS = resotrack.TS


def random_controller(seed, order=4):
    """A random stable (num, den) of the given order, den[0] != 1."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.3, 0.95, size=order // 2)
    ang = rng.uniform(0.2, 2.8, size=order // 2)
    den = np.real(np.poly(np.r_[r * np.exp(1j * ang), r * np.exp(-1j * ang)])) * rng.uniform(0.5, 2.0)
    return rng.normal(size=order + 1), den


def random_e(seed, n=2000):
    return np.random.default_rng(seed).standard_normal(n)


# ------------------------------------------------------------ theta <-> tf


@pytest.mark.parametrize("seed", range(20))
@pytest.mark.parametrize("nb", [3, 2])
def test_theta_tf_round_trip_is_exact(seed, nb):
    b, f = random_stable_system(np.random.default_rng(seed), nb=nb)
    theta = np.r_[b[:nb], f]
    num, den = theta_to_tf(theta)
    assert num.shape == den.shape == (4,)
    assert num[0] == 0.0 and den[0] == 1.0
    back = tf_to_theta(num, den, nb=nb)
    np.testing.assert_allclose(back, theta, rtol=1e-15, atol=0)
    # a non-monic den and a numerator without its leading zero give the same theta
    np.testing.assert_allclose(tf_to_theta(3.0 * num[1:], 3.0 * den, nb=nb), theta, rtol=1e-15, atol=0)
    # and through a dlti
    np.testing.assert_allclose(theta_from(to_dlti(theta), nb=nb), theta, rtol=1e-15, atol=0)


def test_theta_to_tf_is_lfilters_model(theta_nominal):
    # lfilter(num, den, u) is the model's output: x(t) = b1 u(t-1) + ... - f1 x(t-1) - ...
    u = random_e(3, 200)
    num, den = theta_to_tf(theta_nominal)
    b, f = theta_nominal[:3], theta_nominal[3:]
    x = np.zeros_like(u)
    for t in range(len(u)):
        for i in range(3):
            if t - 1 - i >= 0:
                x[t] += b[i] * u[t - 1 - i] - f[i] * x[t - 1 - i]
    np.testing.assert_allclose(signal.lfilter(num, den, u), x, rtol=1e-12, atol=1e-12 * np.abs(x).max())


def test_nominal_theta_as_a_dlti_round_trips(theta_nominal):
    sys = to_dlti(theta_nominal)
    assert isinstance(sys, signal.dlti) and sys.dt == TS
    np.testing.assert_array_equal(theta_from(sys), theta_nominal)
    # through the other scipy representations, to conversion rounding
    for other in (sys.to_zpk(), sys.to_ss()):
        np.testing.assert_allclose(theta_from(other), theta_nominal, rtol=1e-9, atol=1e-14)
    th2 = NOMINAL.theta(nb=2)
    np.testing.assert_array_equal(theta_from(to_dlti(th2), nb=2), th2)
    # a dlti of another rate round-trips at that rate
    th20 = NOMINAL.theta(2e-5)
    np.testing.assert_array_equal(theta_from(to_dlti(th20, dt=2e-5), dt=2e-5), th20)


def test_to_dlti_keeps_a_tiny_b1():
    theta = np.r_[1e-16, 2e-5, 3e-6, NOMINAL.theta()[3:]]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sys = to_dlti(theta)
    np.testing.assert_array_equal(theta_from(sys), theta)


def test_theta_from_a_sequence_is_the_sequence(theta_nominal):
    assert theta_from(list(theta_nominal)).dtype == np.float64
    np.testing.assert_array_equal(theta_from(list(theta_nominal)), theta_nominal)
    np.testing.assert_array_equal(theta_from(tuple(theta_nominal[[0, 1, 3, 4, 5]]), nb=2), theta_nominal[[0, 1, 3, 4, 5]])


def test_dt_true_is_accepted_as_unspecified(theta_nominal):
    num, den = theta_to_tf(theta_nominal)
    sys = signal.dlti(num[1:], den)  # scipy's default dt=True
    assert sys.dt is True
    np.testing.assert_array_equal(theta_from(sys), theta_nominal)


# ------------------------------------------------------------------ RpeOe


def test_rpeoe_from_a_dlti_equals_rpeoe_from_theta(theta_nominal):
    rng = np.random.default_rng(7)
    u = rng.standard_normal(3000)
    x = signal.lfilter(*theta_to_tf(theta_nominal), u) + 1e-3 * rng.standard_normal(3000)
    ref = _core.RpeOe(theta_nominal)
    est = resotrack.RpeOe(to_dlti(theta_nominal))
    assert isinstance(est, _core.RpeOe)
    np.testing.assert_array_equal(est.theta0, theta_nominal)
    np.testing.assert_array_equal(est.run(u, x), ref.run(u, x))
    np.testing.assert_array_equal(est.theta, ref.theta)


def test_rpeoe_keeps_its_positional_and_keyword_contract(theta_nominal):
    rng = np.random.default_rng(8)
    u, x = rng.standard_normal(500), 0.01 * rng.standard_normal(500)
    th2 = theta_nominal[[0, 1, 3, 4, 5]]
    for args, kwargs in [
        ((theta_nominal,), {}),
        ((theta_nominal, 0.999, 10.0), {}),
        ((th2, 0.999, 10.0, 2), {}),
        ((th2,), dict(forgetting_factor=0.999, initial_covariance=10.0, nb=2)),
        ((theta_nominal,), dict(method="kalman", noise_variance=2.0, stability_guard="reject")),
    ]:
        a, b = resotrack.RpeOe(*args, **kwargs), _core.RpeOe(*args, **kwargs)
        assert repr(a) == repr(b)
        np.testing.assert_array_equal(a.run(u, x), b.run(u, x))
    with pytest.raises(TypeError):
        resotrack.RpeOe(theta_nominal, 0.999, 10.0, 3, "kalman")  # method is keyword-only, as in the core


def test_rpeoe_from_python_control(theta_nominal):
    control = pytest.importorskip("control")
    g = control.tf(*theta_to_tf(theta_nominal), TS)
    np.testing.assert_array_equal(resotrack.RpeOe(g).theta0, theta_nominal)
    np.testing.assert_allclose(resotrack.RpeOe(control.ss(g)).theta0, theta_nominal, rtol=1e-9, atol=1e-14)
    np.testing.assert_array_equal(theta_from(g), theta_nominal)


# -------------------------------------------------------------- Controller


@pytest.mark.parametrize("seed", range(5))
def test_controller_from_a_dlti_runs_as_from_coefficients(seed):
    num, den = random_controller(seed)
    e = random_e(100 + seed)
    want = resotrack.Controller(num, den).run(e)
    got = resotrack.Controller(signal.dlti(num, den, dt=TS)).run(e)
    np.testing.assert_array_equal(got, want)  # scipy divides by den[0] as the core does
    for other in (signal.dlti(num, den, dt=TS).to_zpk(), signal.dlti(num, den, dt=TS).to_ss()):
        np.testing.assert_allclose(resotrack.Controller(other).run(e), want, rtol=1e-9, atol=1e-9 * np.abs(want).max())


@pytest.mark.parametrize("seed", range(5))
def test_controller_from_python_control_runs_as_from_coefficients(seed):
    control = pytest.importorskip("control")
    num, den = random_controller(seed)
    e = random_e(200 + seed)
    want = resotrack.Controller(num, den).run(e)
    got = resotrack.Controller(control.tf(num, den, TS)).run(e)
    np.testing.assert_array_equal(got, want)
    got_ss = resotrack.Controller(control.ss(control.tf(num, den, TS))).run(e)
    np.testing.assert_allclose(got_ss, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())


def test_controller_knows_its_dt():
    k = resotrack.Controller([0.5, 0.5], [1.0, 0.0])
    assert isinstance(k, _core.Controller)
    assert k.dt == TS and k.order == 1
    assert resotrack.Controller([0.5, 0.5], [1.0, 0.0], dt=2e-5).dt == 2e-5
    assert resotrack.Controller(signal.dlti([0.5, 0.5], [1.0, 0.0], dt=2e-5), dt=2e-5).dt == 2e-5
    assert resotrack.Controller.from_ss([[0.5]], [1.0], [1.0], 0.0, dt=2e-5).dt == 2e-5
    # the keyword names of the core are kept
    np.testing.assert_array_equal(resotrack.Controller(num=[0.1, 0.2], den=[1.0, -0.5]).run(np.ones(5)),
                                  _core.Controller([0.1, 0.2], [1.0, -0.5]).run(np.ones(5)))


@pytest.mark.parametrize("n", [1, 2, 4])
def test_from_ss_takes_the_usual_shapes(n):
    rng = np.random.default_rng(n)
    A = np.diag(rng.uniform(-0.9, 0.9, n)) + 0.05 * rng.standard_normal((n, n))
    B, C, D = rng.standard_normal(n), rng.standard_normal(n), 0.3
    e = random_e(300 + n)
    want = resotrack.Controller.from_ss(A, B, C, D).run(e)
    for b in (B, B.reshape(n, 1), B.tolist()):
        for c in (C, C.reshape(1, n), C.tolist()):
            for d in (D, np.array([[D]]), np.array([D]), [[D]]):
                k = resotrack.Controller.from_ss(A, b, c, d)
                assert type(k) is resotrack.Controller and k.order == n and k.dt == TS
                np.testing.assert_array_equal(k.run(e), want)
    # the core's own state-space realisation, to rounding
    core = _core.Controller.from_ss(A.tolist(), B.tolist(), C.tolist(), D).run(e)
    np.testing.assert_allclose(want, core, rtol=1e-10, atol=1e-10 * np.abs(core).max())
    # the same as scipy's state-space simulation
    _, y, _ = signal.dlsim(signal.dlti(A, B.reshape(n, 1), C.reshape(1, n), [[D]], dt=TS), e)
    np.testing.assert_allclose(want, np.ravel(y), rtol=1e-10, atol=1e-10 * np.abs(y).max())


def test_shipped_controller_as_a_dlti():
    K = shipped()
    sys = K.to_dlti()
    assert sys.dt == K.dt
    e = random_e(9, 5000)
    want = K.core().run(e)
    for k in (resotrack.Controller(sys), resotrack.Controller.from_ss(K.A, K.B.reshape(-1, 1), K.C.reshape(1, -1), [[K.D]])):
        np.testing.assert_allclose(k.run(e), want, rtol=1e-9, atol=1e-9 * np.abs(want).max())


# ------------------------------------------------------------------ refusals


def nominal_dlti(dt=TS):
    return to_dlti(NOMINAL.theta(), dt=dt)


def model_refusals():
    """(make the object, expected message regex) for theta_from and RpeOe."""
    th = NOMINAL.theta()
    num, den = theta_to_tf(th)
    cases = [
        (lambda: nominal_dlti(2e-5), r"^dt: .*2e-05"),
        (lambda: nominal_dlti(TS * (1 + 1e-8)), r"^dt:"),
        (lambda: signal.lti(num, den), r"^theta0: a continuous-time"),
        (lambda: signal.lti(num, den).to_ss(), r"^theta0: a continuous-time"),
        (lambda: signal.dlti(np.ones((2, 4)), den, dt=TS), r"^theta0: a MIMO"),
        (lambda: signal.dlti(np.eye(3) * 0.5, np.ones((3, 2)), np.ones((1, 3)), np.zeros((1, 2)), dt=TS),
         r"^theta0: a MIMO"),
        (lambda: signal.dlti([1.0], [1.0, 0.5, 0.1], dt=TS), r"^theta0: den: expected degree 3"),
        (lambda: signal.dlti([1.0], [1.0, 0.5, 0.1, 0.1, 0.1], dt=TS), r"^theta0: den: expected degree 3"),
        (lambda: signal.dlti([1.0, 0.0, 0.0, 0.0], den, dt=TS), r"^theta0: num: a direct feedthrough"),
        (lambda: th[:5], r"^theta0: expected length"),
        (lambda: "abcdef", r"^theta0: expected a 1-D sequence"),
        (lambda: [[1.0] * 6], r"^theta0: expected a 1-D sequence"),
        (lambda: np.r_[th[:5], np.nan], r"^theta0: must be finite"),
        (lambda: {"b": 1}, r"^theta0"),
    ]
    return cases


@pytest.mark.parametrize("i", range(len(model_refusals())))
def test_theta_from_and_rpeoe_refuse_naming_the_field(i):
    make, message = model_refusals()[i]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", signal.BadCoefficients)
        obj = make()
    with pytest.raises(ValueError, match=message):
        theta_from(obj)
    with pytest.raises(ValueError, match=message):
        resotrack.RpeOe(obj)


def test_nb2_refuses_a_b3():
    with pytest.raises(ValueError, match=r"^theta0: num: nb = 2 has no b3"):
        theta_from(nominal_dlti(), nb=2)
    with pytest.raises(ValueError, match=r"^theta0: num: nb = 2 has no b3"):
        resotrack.RpeOe(nominal_dlti(), nb=2)
    with pytest.raises(ValueError, match=r"^nb:"):
        theta_from(nominal_dlti(), nb=4)


def test_tf_to_theta_and_theta_to_tf_refuse_naming_the_field():
    num, den = theta_to_tf(NOMINAL.theta())
    for call, message in [
        (lambda: tf_to_theta(num, np.zeros(4)), r"^den: all coefficients are zero"),
        (lambda: tf_to_theta(num, den[:3]), r"^den: expected degree 3"),
        (lambda: tf_to_theta(num, np.r_[1e-320, den[1:]]), r"^den: .*monic"),
        (lambda: tf_to_theta(np.r_[1.0, num], den), r"^num: degree 4"),
        (lambda: tf_to_theta(num, np.r_[den[:3], np.inf]), r"^den: must be finite"),
        (lambda: tf_to_theta([[1.0]], den), r"^num: expected a 1-D"),
        (lambda: tf_to_theta(num, den, nb=1), r"^nb:"),
        (lambda: theta_to_tf(np.ones(4)), r"^theta: expected length 6"),
        (lambda: theta_to_tf([1j] * 6), r"^theta: expected a 1-D sequence of real"),
        (lambda: to_dlti(NOMINAL.theta(), dt=0.0), r"^dt: must be a positive"),
        (lambda: to_dlti(NOMINAL.theta(), dt=float("nan")), r"^dt: must be a positive"),
        (lambda: theta_from(NOMINAL.theta(), dt=-1.0), r"^dt: must be a positive"),
    ]:
        with pytest.raises(ValueError, match=message):
            call()


def test_python_control_refusals():
    control = pytest.importorskip("control")
    num, den = theta_to_tf(NOMINAL.theta())
    for obj, message in [
        (control.tf(num, den), r"^theta0: a continuous-time"),
        (control.tf(num, den, 2e-5), r"^dt: .*2e-05"),
        (control.tf(num, den, None), r"^dt: .*unspecified"),
        (control.ss(np.eye(3) * 0.5, np.ones((3, 2)), np.ones((1, 3)), np.zeros((1, 2)), TS), r"^theta0: a MIMO"),
        (control.tf([[num[1:]], [num[1:]]], [[den], [den]], TS), r"^theta0: a MIMO"),
        (control.tf([1.0], [1.0, 0.5], TS), r"^theta0: den: expected degree 3"),
        (control.frd([1.0, 2.0], [1.0, 10.0]), r"^theta0"),
    ]:
        with pytest.raises(ValueError, match=message):
            theta_from(obj)
        with pytest.raises(ValueError, match=message):
            resotrack.RpeOe(obj)
    # True (discrete, period unspecified) is accepted
    np.testing.assert_array_equal(theta_from(control.tf(num, den, True)), NOMINAL.theta())


def test_controller_refusals_name_the_field():
    A = np.eye(2) * 0.5
    for call, message in [
        (lambda: resotrack.Controller(signal.dlti([1.0], [1.0, 0.5], dt=2e-5)), r"^dt: .*2e-05"),
        (lambda: resotrack.Controller(signal.dlti([1.0], [1.0, 0.5], dt=TS), dt=2e-5), r"^dt: .*expected 2e-05"),
        (lambda: resotrack.Controller(signal.lti([1.0], [1.0, 0.5])), r"^num: a continuous-time"),
        (lambda: resotrack.Controller(signal.dlti(np.ones((2, 2)), [1.0, 0.5], dt=TS)), r"^num: a MIMO"),
        (lambda: resotrack.Controller(signal.dlti([1.0], [1.0, 0.5], dt=TS), [1.0, 0.5]), r"^den: must be omitted"),
        (lambda: resotrack.Controller([1.0, 0.5]), r"^den: missing"),
        (lambda: resotrack.Controller([1.0], [1.0, 0.5], dt=0.0), r"^dt: must be a positive"),
        (lambda: resotrack.Controller([1.0], [1.0, 0.5], dt=True), r"^dt: must be a positive"),
        (lambda: resotrack.Controller(signal.dlti([1.0], np.r_[1.0, np.zeros(9)], dt=TS)), r"^den"),
        (lambda: resotrack.Controller.from_ss([[1.0, 0.0]], [1.0], [1.0], 0.0), r"^A: must be square"),
        (lambda: resotrack.Controller.from_ss(np.ones((2, 2, 2)), [1.0], [1.0], 0.0), r"^A: must be square"),
        (lambda: resotrack.Controller.from_ss(A, np.ones((1, 2)), np.ones(2), 0.0), r"^B: expected shape \(2, 1\)"),
        (lambda: resotrack.Controller.from_ss(A, np.ones((2, 2)), np.ones(2), 0.0), r"^B: expected shape"),
        (lambda: resotrack.Controller.from_ss(A, np.ones(3), np.ones(2), 0.0), r"^B: expected shape"),
        (lambda: resotrack.Controller.from_ss(A, np.ones(2), np.ones((2, 1)), 0.0), r"^C: expected shape \(1, 2\)"),
        (lambda: resotrack.Controller.from_ss(A, np.ones(2), np.ones((2, 2)), 0.0), r"^C: expected shape"),
        (lambda: resotrack.Controller.from_ss(A, np.ones(2), np.ones(2), np.zeros((1, 2))), r"^D: expected a scalar"),
        (lambda: resotrack.Controller.from_ss(A, np.ones(2), np.ones(2), [0.0, 0.0]), r"^D: expected a scalar"),
        (lambda: resotrack.Controller.from_ss(A, np.ones(2), np.ones(2), "x"), r"^D: expected an array of real"),
        (lambda: resotrack.Controller.from_ss(A, [1.0, np.nan], np.ones(2), 0.0), r"^B: must be finite"),
        (lambda: resotrack.Controller.from_ss(np.eye(9) * 0.5, np.ones(9), np.ones(9), 0.0), r"^A: order 9"),
        (lambda: resotrack.Controller.from_ss(A, np.ones(2), np.ones(2), 0.0, dt=-1.0), r"^dt: must be a positive"),
    ]:
        with pytest.raises(ValueError, match=message):
            call()


def test_controller_python_control_refusals():
    control = pytest.importorskip("control")
    for obj, message in [
        (control.tf([1.0], [1.0, 0.5]), r"^num: a continuous-time"),
        (control.tf([1.0], [1.0, 0.5], 2e-5), r"^dt: .*2e-05"),
        (control.ss(np.eye(2) * 0.5, np.ones((2, 2)), np.ones((1, 2)), np.zeros((1, 2)), TS), r"^num: a MIMO"),
    ]:
        with pytest.raises(ValueError, match=message):
            resotrack.Controller(obj)
