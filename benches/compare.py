"""Per-sample cost of the closed loop three ways, in one process:

1. the plain NumPy per-sample loop (resotrack.oracle, the test oracle),
2. a numba-compiled loop of the same equations (``pip install .[bench]``),
3. resotrack (the loop in the Rust core, driven block by block from Python),

plus the cost of one Python ``RpeOe.step`` call and of ``RpeOe.run`` per sample.
All on the 60 s nominal adaptive scenario (the NumPy loop on its first 0.2 s,
numba and resotrack on all of it). Prints ns per sample, medians of repeats,
and the ratios.

    python benches/compare.py [--repeats 3] [--seconds 60]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import resotrack
from resotrack import oracle
from resotrack.controller import shipped
from resotrack.noise import NoiseModel
from resotrack.plant import NOMINAL, OMEGA_R_NOMINAL, TS
from resotrack.simulation import PAPER, SimConfig, simulate
from resotrack.thermal import constant


def numba_loop_factory():
    import numba

    @numba.njit(cache=False, fastmath=False)
    def run(n, Ad, Bd, KA, KB, KC, KD, theta0, lam, p0, amp, ramp_n, rbs_amp, u_lim, omega0,
            readout, reset, lp_b, lp_a, lp_gain, floor, seed):
        np.random.seed(seed)
        s = np.zeros(3)
        xc = np.zeros(KA.shape[0])
        theta = theta0.copy()
        P = p0 * np.eye(6)
        uh = np.zeros(3); xh = np.zeros(3); ufh = np.zeros(3); xfh = np.zeros(3)
        z1 = 0.0; z2 = 0.0
        lfsr = 0x2545F491
        phase = 0.0
        omega = omega0
        u_prev = 0.0
        u_peak = 0.0
        pole = np.exp(1j * omega0 * 1.6e-5)
        for t in range(n):
            phase += omega * 1.6e-5
            if phase >= np.pi:
                phase -= 2 * np.pi
            a = amp if t + 1 >= ramp_n else amp * 0.5 * (1 - np.cos(np.pi * (t + 1) / ramp_n))
            xref = a * np.sin(phase)
            w1 = np.random.standard_normal()
            w2 = np.random.standard_normal()
            y = lp_b[0] * w1 + z1
            z1 = lp_b[1] * w1 - lp_a[0] * y + z2
            z2 = lp_b[2] * w1 - lp_a[1] * y
            x = s[2] + lp_gain * y + floor * w2
            e = xref - x
            uc = KC @ xc + KD * e
            xc = KA @ xc + KB * e
            bit = ((lfsr >> 30) ^ (lfsr >> 27)) & 1
            lfsr = ((lfsr << 1) | bit) & 0x7FFFFFFF
            u = uc + (rbs_amp if bit else -rbs_amp)
            u = min(max(u, -u_lim), u_lim)
            # RPE-OE step, eqs. (4)-(7)
            f1, f2, f3 = theta[3], theta[4], theta[5]
            uh[2] = uh[1]; uh[1] = uh[0]; uh[0] = u_prev
            xhat = theta[0] * uh[0] + theta[1] * uh[1] + theta[2] * uh[2] - f1 * xh[0] - f2 * xh[1] - f3 * xh[2]
            uf0 = u_prev - f1 * ufh[0] - f2 * ufh[1] - f3 * ufh[2]
            xf0 = xh[0] - f1 * xfh[0] - f2 * xfh[1] - f3 * xfh[2]
            ufh[2] = ufh[1]; ufh[1] = ufh[0]; ufh[0] = uf0
            xfh[2] = xfh[1]; xfh[1] = xfh[0]; xfh[0] = xf0
            psi = np.array([ufh[0], ufh[1], ufh[2], -xfh[0], -xfh[1], -xfh[2]])
            eps = x - xhat
            Pp = P @ psi
            den = lam + psi @ Pp
            K = Pp / den
            P = (P - np.outer(K, Pp)) / lam
            th = theta + K * eps
            g1, g2, g3 = th[3], th[4], th[5]
            if (1 + g1 + g2 + g3 > 0 and 1 - g1 + g2 - g3 > 0 and abs(g3) < 1
                    and 1 - g3 * g3 > abs(g2 - g1 * g3)):
                theta = th
            xh[2] = xh[1]; xh[1] = xh[0]; xh[0] = xhat
            s = Ad @ s + Bd * u
            u_prev = u
            if t >= 4 * 62500:
                u_peak = max(u_peak, abs(u))
            if (t + 1) % readout == 0:
                z = pole
                for _ in range(12):
                    fz = ((z + theta[3]) * z + theta[4]) * z + theta[5]
                    dz = (3 * z + 2 * theta[3]) * z + theta[4]
                    z = z - fz / dz
                if z.imag > 0:
                    pole = z
                    omega = np.angle(z) / 1.6e-5
            if (t + 1) % reset == 0:
                P = p0 * np.eye(6)
                uh[:] = 0; xh[:] = 0; ufh[:] = 0; xfh[:] = 0
        return u_peak

    return run


def median_time(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--numpy-seconds", type=float, default=0.2)
    args = ap.parse_args(argv)

    n = int(round(args.seconds / TS))
    k = shipped()
    noise = NoiseModel()
    na = noise.core_args()
    Ad, Bd = NOMINAL.zoh(TS)
    theta0 = NOMINAL.theta()
    rows = {}

    # 3. resotrack
    cfg = SimConfig(profile=constant(30.0, args.seconds), mode="adaptive", tracker=PAPER)  # the numba loop's scheme
    t_rs = median_time(lambda: simulate(cfg, progress=False), args.repeats)
    rows["resotrack (Rust loop, 10 ms blocks)"] = t_rs / n * 1e9

    # 2. numba
    try:
        run = numba_loop_factory()
        argsn = (n, Ad, Bd, k.A, k.B, k.C, k.D, theta0, 0.99998, 100.0, 0.5, int(4 / TS), 0.02, 10.0,
                 OMEGA_R_NOMINAL, int(15 / TS), int(30 / TS), np.array(na["lp_b"]), np.array(na["lp_a"]),
                 na["lp_gain"], na["floor_rms"], 1)
        t0 = time.perf_counter()
        run(1000, *argsn[1:])
        compile_s = time.perf_counter() - t0
        t_nb = median_time(lambda: run(*argsn), args.repeats)
        rows["numba loop"] = t_nb / n * 1e9
        print(f"(numba compile {compile_s:.1f} s, excluded)")
    except ImportError:
        t_nb = None
        print("numba not installed (pip install .[bench]): numba row skipped")

    # 1. NumPy oracle loop, on a short slice
    m = int(round(args.numpy_seconds / TS))
    nz = noise.sample(m, 0)
    rbs = oracle.prbs31(0.02, 0 ^ 0x5EED0F2B5, m)

    def numpy_run():
        est = oracle.OracleRpeOe(theta0)
        oracle.closed_loop(Ad, Bd, (k.A, k.B, k.C, k.D), nz, rbs, ts=TS, amplitude=0.5, ramp_samples=int(4 / TS),
                           ramp="raised-cosine", u_limit=10.0, omega_nominal=OMEGA_R_NOMINAL, estimator=est,
                           readout_period=int(15 / TS), reset_period=int(30 / TS))

    t_np = median_time(numpy_run, 1)
    rows["NumPy per-sample loop"] = t_np / m * 1e9

    # Python API calls
    est = resotrack.RpeOe(theta0)
    u = 0.2 * np.sin(OMEGA_R_NOMINAL * TS * np.arange(200_000))
    x = 0.5 * np.cos(OMEGA_R_NOMINAL * TS * np.arange(200_000))
    t_run = median_time(lambda: est.run(u, x), args.repeats)
    step = est.step
    uu, xx = u[:100_000].tolist(), x[:100_000].tolist()

    def steps():
        for a, b in zip(uu, xx):
            step(a, b)

    t_step = median_time(steps, args.repeats)
    print(f"\nclosed loop, 60 s nominal adaptive scenario ({n} samples), median of {args.repeats}:")
    w = max(len(r) for r in rows)
    base = rows["resotrack (Rust loop, 10 ms blocks)"]
    for r, v in rows.items():
        print(f"  {r:<{w}}  {v:12.1f} ns/sample  {v / base:10.1f} x resotrack")
    print(f"  RpeOe.run                       {t_run / len(u) * 1e9:8.1f} ns/sample")
    print(f"  RpeOe.step (one Python call)    {t_step / len(uu) * 1e9:8.1f} ns/call")
    print(f"  card budget at 62.5 kHz         {1e9 * TS:8.0f} ns/sample")


if __name__ == "__main__":
    main()
