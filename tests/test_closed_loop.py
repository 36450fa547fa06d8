"""The Rust closed loop against a plain NumPy loop, and determinism per seed."""

import numpy as np
import pytest

from resotrack import oracle
from resotrack.controller import DiscreteController
from resotrack.noise import NoiseModel
from resotrack.plant import NOMINAL, OMEGA_R_NOMINAL, TS
from resotrack.simulation import SimConfig, TrackerSettings, build_loop, simulate
from resotrack.thermal import constant

# A small stabilising controller (loop gain < 1 everywhere), enough to test the plumbing.
TEST_K = DiscreteController(A=np.array([[0.3]]), B=np.array([1.0]), C=np.array([-0.04]), D=0.2, dt=TS, info={})


def run_both(mode, tracker, n, seed, controller=TEST_K, ramp="raised-cosine"):
    cfg = SimConfig(profile=constant(30.0, 1.0), mode=mode, tracker=tracker, seed=seed, ramp_s=0.01, ramp=ramp,
                    noise=NoiseModel(floor=1e-3))
    loop = build_loop(cfg, controller)
    _, rust = loop.run_block(n, float(cfg.profile.omega_r(0.0)), traces=True)
    noise = cfg.noise.sample(n, seed)
    rbs = oracle.prbs31(cfg.effective_tracker().excitation_amplitude, seed ^ 0x5EED0F2B5, n) if mode == "adaptive" else np.zeros(n)
    Ad, Bd = NOMINAL.with_omega_r(float(cfg.profile.omega_r(0.0))).zoh(TS)
    est = None
    if mode == "adaptive":
        est = oracle.OracleRpeOe(NOMINAL.theta(), tracker.forgetting_factor, tracker.initial_covariance)
    ref = oracle.closed_loop(
        Ad, Bd, (controller.A, controller.B, controller.C, controller.D), noise, rbs, ts=TS,
        amplitude=cfg.amplitude, ramp_samples=round(cfg.ramp_s / TS), ramp=cfg.ramp, u_limit=cfg.u_limit,
        omega_nominal=OMEGA_R_NOMINAL, estimator=est,
        readout_period=round(tracker.readout_period_s / TS),
        reset_period=round(tracker.reset_period_s / TS) if tracker.reset_period_s else 0,
        reset_keep_theta=tracker.reset_keep_theta, omega_min=tracker.omega_min, omega_max=tracker.omega_max)
    return loop, rust, ref


@pytest.mark.parametrize("ramp", ["raised-cosine", "linear"])
def test_fixed_loop_matches_numpy(ramp):
    _, rust, ref = run_both("fixed", TrackerSettings(), 4000, seed=3, ramp=ramp)
    for k in ("u", "x", "x_ref", "omega_ref"):
        np.testing.assert_allclose(rust[k], ref[k], rtol=1e-9, atol=1e-9 * np.abs(ref[k]).max(), err_msg=k)


@pytest.mark.parametrize("keep", [True, False])
def test_adaptive_loop_with_schedule_matches_numpy(keep):
    # Read every 500 samples, re-initialise every 1500: the staircase, compressed.
    tr = TrackerSettings(readout_period_s=500 * TS, reset_period_s=1500 * TS, reset_keep_theta=keep, omega_min=72000.0,
                 omega_max=73600.0)
    loop, rust, ref = run_both("adaptive", tr, 4500, seed=11)
    for k in ("u", "x", "x_ref", "omega_ref"):
        np.testing.assert_allclose(rust[k], ref[k], rtol=1e-9, atol=1e-9 * np.abs(ref[k]).max(), err_msg=k)
    assert loop.metrics()["readouts_used"] + loop.metrics()["readouts_refused"] == 9


def test_same_seed_same_bytes_different_seed_different_noise():
    cfg = SimConfig(profile=constant(35.0, 2.0), mode="adaptive", seed=5, omega_err_from_s=0.5, peaks_from_s=0.5,
                    tracker=TrackerSettings(readout_period_s=0.25, reset_period_s=1.0))
    a = simulate(cfg, progress=False, controller=TEST_K)
    b = simulate(cfg, progress=False, controller=TEST_K)
    for k in a.TRACES:
        assert getattr(a, k).tobytes() == getattr(b, k).tobytes(), k
    ma = {k: v for k, v in a.metrics.items() if k != "wall_s"}
    mb = {k: v for k, v in b.metrics.items() if k != "wall_s"}
    assert ma == mb
    c = simulate(SimConfig(**{**cfg.__dict__, "seed": 6}), progress=False, controller=TEST_K)
    assert a.u_max.tobytes() != c.u_max.tobytes()


def test_block_size_does_not_change_the_run():
    base = dict(profile=constant(30.0, 0.5), mode="fixed", seed=1, peaks_from_s=0.1)
    a = simulate(SimConfig(**base, block_s=0.01), progress=False, controller=TEST_K)
    b = simulate(SimConfig(**base, block_s=0.002), progress=False, controller=TEST_K)
    assert a.metrics["u_peak"] == b.metrics["u_peak"]
    assert a.metrics["eps_peak"] == b.metrics["eps_peak"]


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="mode"):
        SimConfig(mode="magic")
    with pytest.raises(ValueError, match="seed"):
        SimConfig(seed=-1)
    with pytest.raises(ValueError, match="block_s"):
        SimConfig(block_s=0.1)
    with pytest.raises(ValueError, match="u_limit"):
        SimConfig(u_limit=0.0)
    with pytest.raises(ValueError, match="duration_s"):
        SimConfig(duration_s=float("nan"))
    with pytest.raises(ValueError, match="readout_period_s"):
        SimConfig(tracker=TrackerSettings(readout_period_s=0.0))


def test_lock_and_saturation_times_are_reported():
    from resotrack.simulation import lock_time

    t = np.arange(5) * 0.01
    assert lock_time(t, [0, 0, 0, 0, 0], [0, 0, 0, 0, 0]) == 0.0
    assert lock_time(t, [5, 5, 0, 0, 0], [0, 0, 0, 0, 0]) == 0.02
    assert lock_time(t, [0, 0, 0, 0, 5], [0, 0, 0, 0, 0]) is None
    from resotrack import scenarios

    m = simulate(scenarios.make_config(duration_s=0.5), progress=False).metrics
    assert m["lock_s"] == 0.0 and m["saturated_s"] == 0.0


def test_a_controller_sampled_at_another_rate_is_refused():
    import dataclasses

    from resotrack.controller import shipped

    k = dataclasses.replace(shipped(), dt=2 * TS)
    with pytest.raises(ValueError, match="controller: sampled every"):
        build_loop(SimConfig(), controller=k)
