"""The shipped H-infinity controller: robust stability over the interval, gain, nominal performance."""

import subprocess
import sys

import numpy as np
import pytest

from resotrack import verification
from resotrack.controller import shipped
from resotrack.plant import NOMINAL, TS
from resotrack.simulation import SimConfig, simulate
from resotrack.thermal import constant


def closed_loop_radius(k, omega_r):
    """Largest closed-loop pole radius of the shipped K with the ZOH plant at omega_r."""
    Ad, Bd = NOMINAL.with_omega_r(omega_r).zoh(TS)
    Cp = np.array([0.0, 0.0, 1.0])
    # plant s+ = Ad s + Bd u, x = Cp s; controller xc+ = A xc + B e, u = C xc + D e, e = -x
    n = k.order
    Acl = np.block([[Ad - k.D * np.outer(Bd, Cp), np.outer(Bd, k.C)], [-np.outer(k.B, Cp), k.A]])
    assert Acl.shape == (3 + n, 3 + n)
    return np.abs(np.linalg.eigvals(Acl)).max()


def test_fourth_order_at_the_card_rate():
    k = shipped()
    assert k.order == 4 and k.dt == TS
    num, den = k.tf()
    assert den[0] == pytest.approx(1.0)


@pytest.mark.parametrize("omega_r", np.linspace(72748.0, 72828.0, 81))
def test_stabilises_every_plant_in_the_interval(omega_r):
    assert closed_loop_radius(shipped(), omega_r) < 1.0 - 1e-4


def test_gain_stays_high_across_the_interval_and_rolls_off():
    k = shipped()
    g = np.abs(k.frequency_response(np.linspace(72748.0, 72828.0, 161)))
    assert g.min() > 50.0
    assert abs(k.frequency_response(np.array([1.0]))[0]) < 0.1       # low frequency: noise does not reach u
    assert np.abs(k.frequency_response(np.linspace(8e4, np.pi / TS, 200))).max() < 1.0


def test_verification_checks_agree():
    k = shipped()
    ok, rep = verification.check_robust_stability(k.A, k.B.reshape(-1, 1), k.C.reshape(1, -1), np.array([[k.D]]))
    assert ok, rep
    assert verification.check_robust_stability(k)[1]["worst_closed_loop_pole_radius"] == rep["worst_closed_loop_pole_radius"]
    ok, info = verification.check_structure(k)
    assert ok, info


def test_linear_nominal_run_draws_the_bench_noise():
    # verification's linear run uses noise.py's samples, so its peaks are the bench's (fixed mode, no RBS)
    ok, lin = verification.check_nominal_performance(shipped())
    assert ok, lin
    r = simulate(SimConfig(profile=constant(30.0, 70.0), mode="fixed"), progress=False)
    assert lin["eps_peak"] == pytest.approx(r.metrics["eps_peak"], rel=1e-2)
    assert lin["u_peak"] == pytest.approx(r.metrics["u_peak"], rel=1e-2)


def test_synthesis_imports_without_the_design_extra():
    code = "import sys, resotrack.synthesis, resotrack.design; assert not {'control', 'slycot'} & set(sys.modules)"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_synthesis_reproduces_the_shipped_controller():
    # runs in CI: slycot and python-control are in the test extra (no skip)
    import control  # noqa: F401
    import slycot  # noqa: F401

    from resotrack import synthesis

    res = synthesis.synthesize_controller()  # the paper's target, weights design_weights(PAPER_TARGET)
    k = shipped()
    assert res["weights"] == synthesis.DEFAULT_DESIGN
    assert res["gamma_opt"] == pytest.approx(k.info["design"]["gamma_opt"], rel=1e-3)
    new = verification.as_controller(res["A"], res["B"], res["C"], res["D"])
    w = np.r_[0.0, 1.0, 100.0, np.linspace(72748.0, 72828.0, 41), 8e4, np.pi / TS]
    np.testing.assert_allclose(np.abs(new.frequency_response(w)), np.abs(k.frequency_response(w)), rtol=1e-3)
    # the shipped controller's checks (a 10 s nominal run for both): same margin, u/eps within 5 %
    mine, ref = (verification.verify(c, n_grid=41, duration=10.0) for c in (new, k))
    assert mine["ok"] and ref["ok"]
    assert mine["report"]["stability_margin"] == pytest.approx(ref["report"]["stability_margin"], rel=1e-3)
    for key in ("u_peak", "eps_peak"):
        assert mine["nominal_run"][key] == pytest.approx(ref["nominal_run"][key], rel=0.05), key


def test_nominal_run_meets_the_paper_figures():
    # Figs. 3 and 4: u_peak about 0.2 V and eps_peak about 0.015 V, noise included.
    r = simulate(SimConfig(profile=constant(30.0, 70.0), mode="fixed"), progress=False)
    assert r.metrics["u_peak"] <= 0.25
    assert r.metrics["eps_peak"] <= 0.02
    assert r.metrics["u_peak"] == pytest.approx(0.2, rel=0.15)
    assert r.metrics["saturated_samples"] == 0
