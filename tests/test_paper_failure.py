"""The cheapest part of benches/paper_failure.py (issue #12, section 4): the output-error
criterion's minimum is at the truth, and a reset of P alone does not throw the pole
away the way the paper's full re-initialisation does."""

import importlib.util
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import resotrack
from resotrack import thermal
from resotrack.plant import TS

_spec = importlib.util.spec_from_file_location(
    "paper_failure", Path(__file__).resolve().parent.parent / "benches" / "paper_failure.py")
pf = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pf)


@pytest.fixture(scope="module")
def loop_30c():
    """8 s of the paper's loop at 30 °C, floor 0 (x at 0.5 V from 4 s on)."""
    _, u, x = pf.record_run(pf.PAPER, thermal.constant(30.0, 8.0), 0.0, 0, 8.0)
    return u, x


def test_offline_oe_fit_comes_back_from_0_3_rad_s(loop_30c):
    u, x = loop_30c
    start = pf.shift_pole(pf.THETA0, 0.3)
    assert resotrack.resonance_frequency(start, TS) - pf.OMEGA_TRUE == pytest.approx(0.3, abs=1e-5)
    sol = pf.oe_fit(u, x, start)
    assert abs(resotrack.resonance_frequency(sol.x, TS) - pf.OMEGA_TRUE) < 1e-3


def test_reset_of_p_alone_moves_the_pole_less(loop_30c):
    """Re-initialised while x oscillates at 0.5 V: the paper's full reset (P = 100 I,
    predictor and gradient zeroed) moves the pole by hundreds to thousands of rad/s
    within 10 ms; a reset of P alone, with the filter states kept, by far less (but
    not by nothing: P = 100 I alone is still a huge gain)."""
    u, x = loop_30c
    sv = pf.jump_survey(u, x, (5.0, 6.5, 7.5))
    full = np.abs([r["jump_10ms"] for r in sv["all"]])
    p_only = np.abs([r["jump_10ms"] for r in sv["covariance"]])
    assert np.all(full > 100.0)
    assert np.median(full) > 5 * np.median(p_only)
