"""Fault injection: parsing, recovery of the default tracker at 30 °C and in a ramp (5 seeds), determinism."""

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import resotrack
from resotrack.cli import main
from resotrack.scenarios import FAULT_CASES, ROBUST, fault_conditions
from resotrack.simulation import FREQ_STEP, Fault, SimConfig, simulate
from resotrack.thermal import constant


@pytest.mark.parametrize(
    "text, needle",
    [
        ("dropout", "KIND:START:DURATION"),
        ("dropout:1", "KIND:START:DURATION"),
        ("boom:1:1", "kind"),
        ("dropout:a:1", "numbers"),
        ("dropout:-1:2", "start_s"),
        ("dropout:1:0", "duration_s"),
        ("spike:1:nan", "duration_s"),
    ],
)
def test_bad_fault_strings_are_refused(text, needle):
    with pytest.raises(ValueError, match=needle):
        Fault.parse(text)


def test_bad_fault_on_the_command_line_is_one_line(capsys):
    assert main(["simulate", "--fault", "dropout:x:1", "--duration", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--fault" in err and "Traceback" not in err


def _fault_run(job):
    (cname, prof), (fault, duration), seed = job
    r = simulate(SimConfig(profile=prof, tracker=ROBUST, faults=(fault,), duration_s=duration, seed=seed),
                 progress=False)
    return cname, fault, seed, r


@pytest.fixture(scope="module")
def fault_runs():
    """Every fault kind, at 30 °C and inside a 0.05 °C/s ramp, seeds 0..4 (60 runs)."""
    jobs = [(c, case, seed) for c in fault_conditions().items() for case in FAULT_CASES for seed in range(5)]
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(_fault_run, jobs))


@pytest.mark.parametrize("kind", [f.kind for f, _ in FAULT_CASES])
def test_default_tracker_recovers_from_every_fault_at_30C_and_in_a_ramp(kind, fault_runs):
    runs = [(c, s, r) for c, f, s, r in fault_runs if f.kind == kind]
    assert len(runs) == 10
    for cname, seed, r in runs:
        m = r.metrics
        where = f"{kind}, {cname}, seed {seed}: {m['faults']}"
        rec = m["faults"][0]["recovered_s"]
        assert rec is not None and rec <= 15.0, where
        lo, hi = m["omega_ref_range_after_faults"]
        assert 72700.0 <= lo and hi <= 72900.0, where
        hat = r.omega_hat[np.isfinite(r.omega_hat)]
        assert len(hat) == len(r.omega_hat), where              # a complex pole at every block end
        assert 72700.0 <= hat.min() and hat.max() <= 72900.0, where   # the raw estimate too, not only omega_ref
        assert np.all(np.isfinite(r.omega_ref)), where
        assert abs(r.omega_ref[-1] - r.omega_r[-1]) < 0.5, where
        if kind == "no-excitation":
            # 60 s without excitation: the estimate does not drift by more than 1 rad/s
            window = (r.t >= 40) & (r.t < 100)
            assert np.abs(r.omega_ref[window] - r.omega_r[window]).max() < 1.0, where


def test_freq_step_moves_the_plant():
    r = simulate(SimConfig(profile=constant(30.0, 3.0), mode="oracle", faults=(Fault("freq-step", 1.0, 1.0),)),
                 progress=False)
    before, during, after = r.omega_r[r.t < 1.0], r.omega_r[(r.t >= 1.0) & (r.t < 2.0)], r.omega_r[r.t >= 2.0]
    assert np.allclose(during - before[0], FREQ_STEP) and np.allclose(after, before[0])


def test_faults_are_deterministic():
    cfg = SimConfig(profile=constant(30.0, 6.0), tracker=ROBUST, seed=4, faults=(Fault("spike", 2, 1), Fault("dropout", 4, 0.5)))
    a, b = simulate(cfg, progress=False), simulate(cfg, progress=False)
    for k in a.TRACES:
        assert getattr(a, k).tobytes() == getattr(b, k).tobytes(), k


def test_step_hold_runs_filters_without_learning(theta_nominal):
    e = resotrack.RpeOe(theta_nominal)
    e.step(0.1, 0.0)
    th, P = e.theta.copy(), e.covariance.copy()
    xh = e.step_hold(0.2, 5.0)
    np.testing.assert_array_equal(e.theta, th)
    np.testing.assert_array_equal(e.covariance, P)
    assert e.gated == 1 and np.isfinite(xh)
    with pytest.raises(ValueError, match="x"):
        e.step_hold(0.0, float("nan"))


def test_a_start_far_off_is_not_taken_for_a_failed_sensor():
    # Started at 70 °C (40 rad/s from the 30 °C model) the actuator saturates and the
    # tracking error stays above the sensor guard's 0.25 V: after 15 s of holding, the
    # guard lets the estimator learn, and the reference locks (rate limit 1 rad/s/s).
    r = simulate(SimConfig(profile=constant(70.0, 90.0), tracker=ROBUST), progress=False)
    err = np.abs(r.omega_ref - r.omega_r)
    held = (r.t > 6) & (r.t < 15)
    assert err[held].min() > 35.0 and np.ptp(r.omega_ref[held]) < 1e-3    # the estimator held
    assert err[r.t >= 70].max() < 0.2            # then found the resonance
    unlimited = dataclasses.replace(ROBUST, sensor_guard_max_hold_s=math.inf)
    r = simulate(SimConfig(profile=constant(70.0, 40.0), tracker=unlimited), progress=False)
    assert np.abs(r.omega_ref - r.omega_r)[-1] > 35.0   # without the limit it never learns


# The phase-locked default (issues 12 and 15): every fault recovered within 5 s;
# sensor faults longer than the guard's window neither teach it nor walk the
# reference, and do not hold the actuator at its rail; power-on anywhere locks.

PLL = resotrack.scenarios.TRACKERS["pll"]


def _pll_run(job):
    (cname, prof), (fault, duration), seed = job
    cfg = SimConfig(profile=prof, tracker=PLL, faults=(fault,), duration_s=duration, seed=seed,
                    noise=resotrack.scenarios.NoiseModel(floor=3e-4))
    return cname, fault, seed, simulate(cfg, progress=False)


@pytest.fixture(scope="module")
def pll_fault_runs():
    """Every fault kind at 30 °C and in a 0.05 °C/s ramp, 3 seeds (36 runs)."""
    jobs = [(c, case, seed) for c in fault_conditions().items() for case in FAULT_CASES for seed in range(3)]
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(_pll_run, jobs))


@pytest.mark.parametrize("kind", [f.kind for f, _ in FAULT_CASES])
def test_phase_lock_recovers_from_every_fault_within_5_s(kind, pll_fault_runs):
    runs = [(c, s, r) for c, f, s, r in pll_fault_runs if f.kind == kind]
    assert len(runs) == 6
    for cname, seed, r in runs:
        m = r.metrics
        where = f"{kind}, {cname}, seed {seed}: {m['faults']}"
        rec = m["faults"][0]["recovered_s"]
        assert rec is not None and rec <= 5.0, where
        assert abs(r.omega_ref[-1] - r.omega_r[-1]) < 0.1, where


@pytest.fixture(scope="module")
def long_fault_runs():
    """Dead and frozen sensor for 60 s and 10 min, at 30 °C and in a 0.005 °C/s ramp (8 runs)."""
    from resotrack.scenarios import LONG_FAULT_CASES, long_fault_conditions

    jobs = [(c, case, 0) for c in long_fault_conditions().items() for case in LONG_FAULT_CASES]
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(_pll_run, jobs))


def test_long_sensor_faults_hold_the_last_good_frequency(long_fault_runs):
    assert len(long_fault_runs) == 8
    for cname, f, _, r in long_fault_runs:
        m = r.metrics
        where = f"{f.kind} {f.duration_s:g} s, {cname}: {m['faults']}, saturated {m['saturated_s']:.2f} s"
        during = (r.t >= f.start_s) & (r.t < f.end_s)
        # nothing learnt: the reference holds the frequency it had when the sensor failed
        assert np.ptp(r.omega_ref[during]) == 0.0, where
        rec = m["faults"][0]["recovered_s"]
        assert rec is not None and rec <= 5.0, where
        after = r.t >= f.end_s + rec
        assert np.abs(r.omega_ref[after] - r.omega_r[after]).max() <= 1.0, where
        # the reference is held down without a measurement: seconds at the rail, not the fault's length
        assert m["saturated_s"] <= 5.0, where


@pytest.mark.parametrize("start", [-10.0, 0.0, 10.0, 50.0, 60.0, 70.0, "ramp from -10", "ramp from 70"])
def test_power_on_anywhere_in_the_range_locks_within_10_s(start):
    from resotrack.thermal import MAX_RATE, Profile

    if isinstance(start, str):
        end = float(start.split()[-1])
        prof = Profile((0.0, 20.0), (end, end + (1 if end < 30 else -1) * MAX_RATE * 20.0), start)
    else:
        prof = constant(start, 20.0)
    cfg = SimConfig(profile=prof, tracker=PLL, seed=1, noise=resotrack.scenarios.NoiseModel(floor=3e-4))
    m = simulate(cfg, progress=False).metrics
    assert m["lock_s"] is not None and m["lock_s"] <= 10.0, m["lock_s"]
    assert m["saturated_s"] <= 1.0, m["saturated_s"]
