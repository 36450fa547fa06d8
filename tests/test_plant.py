"""The drive-mass plant: the core's zero-order hold against scipy, and the paper's numbers."""

import numpy as np
import pytest
from hypothesis import given, strategies as st
from scipy import signal

import resotrack
from resotrack.plant import NOMINAL, TS, DriveMass


def scipy_zoh(plant, ts):
    A, B, C, D = plant.continuous()
    Ad, Bd, *_ = signal.cont2discrete((A, B, C, D), ts, method="zoh")
    return Ad, Bd.ravel()


def test_nominal_zoh_matches_scipy_to_1e12():
    Ad, Bd = NOMINAL.zoh(TS)
    Ad_s, Bd_s = scipy_zoh(NOMINAL, TS)
    np.testing.assert_allclose(Ad, Ad_s, rtol=1e-12, atol=1e-12 * np.abs(Ad_s).max())
    np.testing.assert_allclose(Bd, Bd_s, rtol=1e-12, atol=1e-12 * np.abs(Bd_s).max())


@given(st.floats(72700.0, 72900.0))
def test_zoh_matches_scipy_over_the_range(omega_r):
    p = NOMINAL.with_omega_r(omega_r)
    Ad, Bd = p.zoh(TS)
    Ad_s, Bd_s = scipy_zoh(p, TS)
    np.testing.assert_allclose(Ad, Ad_s, rtol=1e-12, atol=1e-12 * np.abs(Ad_s).max())
    np.testing.assert_allclose(Bd, Bd_s, rtol=1e-12, atol=1e-12 * np.abs(Bd_s).max())


def test_paper_numbers():
    # Resonance of eq. (1): omega_n sqrt(1 - 2 xi^2) = 72788.728864 rad/s.
    assert NOMINAL.omega_r == pytest.approx(72788.728864, abs=1e-6)
    b, f = NOMINAL.transfer_function()
    np.testing.assert_allclose(b, [-8.456e-6, -2.564e-5, -5.425e-6], rtol=1e-3)
    np.testing.assert_allclose(f, [-1.191914, 1.317423, -0.401714], atol=1e-6)
    p = resotrack.complex_pole(NOMINAL.theta())
    assert abs(p) == pytest.approx(0.99999313, abs=1e-8)
    assert resotrack.resonance_frequency(NOMINAL.theta(), TS) == pytest.approx(72788.7289, abs=1e-3)
    # Discrete peak gain about 8.6 dB (Fig. 2 shows about 9 dB).
    w = np.linspace(72780, 72800, 20001)
    _, h = signal.freqz(np.r_[0, b], np.r_[1, f], worN=w * TS)
    assert 20 * np.log10(np.abs(h).max()) == pytest.approx(8.6, abs=0.1)


def test_bad_plant_parameters_are_refused():
    with pytest.raises(ValueError, match="xi"):
        DriveMass(xi=-1.0).zoh()
    with pytest.raises(ValueError, match="omega_n"):
        DriveMass(omega_n=float("nan")).zoh()
    with pytest.raises(ValueError, match="ts"):
        NOMINAL.zoh(0.0)


def test_the_plant_is_read_from_the_core():
    """DriveMass's defaults are the core's PlantParams::PAPER (_core.PAPER_PLANT), the
    paper's numbers, and plant.py writes none of them as a number."""
    import re
    from pathlib import Path

    from resotrack import _core

    assert _core.PAPER_PLANT == {"xi": 5.9e-6, "omega_n": 72788.728866, "k": -5.46e-5, "kf": 5.7e4}  # eq. (1)
    d = DriveMass()
    assert {k: getattr(d, k) for k in _core.PAPER_PLANT} == _core.PAPER_PLANT
    src = (Path(__file__).resolve().parents[1] / "python" / "resotrack" / "plant.py").read_text()
    copied = re.findall(r"^\s+\w+: float = [-+.\d]", src, re.M)
    assert not copied, f"plant.py writes a default as a number: {copied}; read it from _core.PAPER_PLANT"


@pytest.mark.parametrize("ts", [TS, 4e-6, 1e-5])
def test_transfer_function_is_scipys_ss2tf_to_the_bit(ts):
    """DriveMass.transfer_function writes ss2tf's formula with numpy (no scipy at `track`)."""
    for p in (NOMINAL, NOMINAL.with_omega_r(94247.78)):
        Ad, Bd = p.zoh(ts)
        num, den = signal.ss2tf(Ad, Bd.reshape(3, 1), np.array([[0.0, 0.0, 1.0]]), np.zeros((1, 1)))
        b, f = p.transfer_function(ts)
        assert np.array_equal(b, np.ravel(num)[1:] / den[0]) and np.array_equal(f, den[1:] / den[0])
