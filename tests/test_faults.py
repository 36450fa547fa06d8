"""Fault injection: parsing, recovery of the default tracker at 30 °C, determinism."""

import numpy as np
import pytest

import resotrack
from resotrack.cli import main
from resotrack.scenarios import ROBUST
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


CASES = [
    (Fault("dropout", 40, 10), 75.0),
    (Fault("freeze", 40, 10), 75.0),
    (Fault("spike", 40, 10), 75.0),
    (Fault("saturate", 40, 10), 75.0),
    (Fault("freq-step", 40, 0), 75.0),
    (Fault("no-excitation", 40, 60), 110.0),
]


@pytest.mark.parametrize("fault, duration", CASES, ids=[f.kind for f, _ in CASES])
def test_default_tracker_recovers_at_30C(fault, duration):
    r = simulate(SimConfig(profile=constant(30.0, duration), tracker=ROBUST, faults=(fault,)), progress=False)
    m = r.metrics
    rec = m["faults"][0]["recovered_s"]
    assert rec is not None and rec <= 15.0, m["faults"]
    lo, hi = m["omega_ref_range_after_faults"]
    assert 72700.0 <= lo and hi <= 72900.0
    assert np.all(np.isfinite(r.omega_ref))
    err_end = r.omega_ref[-1] - r.omega_r[-1]
    assert abs(err_end) < 0.5
    if fault.kind == "no-excitation":
        # 60 s without excitation: the estimate does not drift by more than 1 rad/s
        window = (r.t >= 40) & (r.t < 100)
        assert np.abs(r.omega_ref[window] - r.omega_r[window]).max() < 1.0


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
