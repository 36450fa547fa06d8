"""Your own plant in Python, resotrack's estimator sample by sample.

The closed loop of Fig. 5 written by hand: a drive mass whose resonance you
move yourself, the shipped controller, the RBS and the eq. (9) reference, with
the per-sample API ``RpeOe.step`` and ``resonance_frequency``. Slow (Python per
sample, about 10 us measured); ``resotrack.simulation`` runs the same loop in Rust.

    python python/examples/own_plant.py
"""

import numpy as np

import resotrack
from resotrack.controller import shipped
from resotrack.plant import NOMINAL, OMEGA_R_NOMINAL, TS

rng = np.random.default_rng(0)
omega_true = OMEGA_R_NOMINAL - 2.0  # the device is 2 °C warmer than the nominal model
Ad, Bd = NOMINAL.with_omega_r(omega_true).zoh(TS)
K = shipped().core()
rbs = resotrack.Rbs(0.02, seed=1)
# The paper's estimator, but with P(0) = 1e-4 I (P(0) = 100 I needs many seconds to settle).
est = resotrack.RpeOe(NOMINAL.theta(), forgetting_factor=0.99998, initial_covariance=1e-4)

s = np.zeros(3)
u_prev, phase, omega = 0.0, 0.0, OMEGA_R_NOMINAL
n = int(3.0 / TS)
for t in range(n):
    phase = (phase + omega * TS + np.pi) % (2 * np.pi) - np.pi       # eq. (9)
    x_ref = 0.5 * min(1.0, t / (0.5 / TS)) * np.sin(phase)
    x = s[2] + 1e-4 * rng.standard_normal()
    u = K.step(x_ref - x) + rbs.take(1)[0]
    est.step(u_prev, x)                                              # eqs. (4)-(7)
    s = Ad @ s + Bd * u
    u_prev = u
    if (t + 1) % int(0.5 / TS) == 0:                                 # eq. (8), every 0.5 s
        omega = resotrack.resonance_frequency(est.theta, TS)
        print(f"t = {(t + 1) * TS:4.1f} s   omega_hat = {omega:.3f} rad/s   (true {omega_true:.3f})")
