import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("ci", max_examples=25, deadline=None, derandomize=True)
settings.load_profile("ci")


@pytest.fixture
def theta_nominal():
    from resotrack.plant import NOMINAL

    return NOMINAL.theta()


def random_stable_system(rng, nb=3):
    """A random stable third-order (b, f) with a complex pole pair and a real pole."""
    r = rng.uniform(0.5, 0.97)
    ang = rng.uniform(0.3, 2.6)
    p = rng.uniform(-0.8, 0.8)
    f = np.real(np.poly([r * np.exp(1j * ang), r * np.exp(-1j * ang), p]))[1:]
    b = rng.normal(size=3)
    if nb == 2:
        b[2] = 0.0
    return b, f
