"""Why the paper's scheme fails on this bench: the evidence of issue #12, section 4.

    python benches/paper_failure.py [--quick] [--out out/paper_failure] [--json benches/results/paper_failure.json]
                                    [--seeds 3] [--parts 1,2,3,4]

1. The output-error criterion is not biased: an offline output-error
   prediction-error fit (scipy.optimize.least_squares, analytic Jacobian, from the
   nominal theta and from a start 0.3 rad/s off) over the first 15 s and 30 s of
   closed-loop data at 30 °C (the `paper` tracker in the loop), floors 0, 1e-5, 1e-4 V.
2. The recursion does not reach it: the paper's recursion (no staircase, no
   re-initialisation) on the same data, omega_hat read every 10 ms, for lambda =
   0.99998 (the paper), 0.999998 and 1; stability-guard rejections in 30 s.
3. The re-initialisation is what breaks it: the paper's loop at 30 °C replayed with
   omega_hat read every 10 ms (the same estimator, bit for bit): the pole, the b
   coefficients, the damping and the poles of F around the re-initialisation at 30 s,
   the full reset against a reset of P alone (`reset_kind='covariance'`); the
   staircase against the reference's own frequency over 300 s; the 860 s thermal
   scenario (0.05 °C/s) and its frozen read-out.
4. Readings of the paper tried (300 s: 30 s at 30 °C, then a ramp at 0, 0.01 or
   0.05 °C/s; floors 0 and 1e-4 V): seed 0 as a table, and the envelope over
   --seeds seeds (pass = omega_err_peak <= 1 rad/s and no saturation).

Every run is seeded (seeds 0, 1, 2, ...); the figures go to --out, the raw numbers
to --json. --quick (< 1 min) runs a reduced version of every part (shorter data,
one floor, one seed) and writes nothing unless --json/--out are given explicitly.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import optimize, signal

import resotrack
from resotrack import scenarios, thermal
from resotrack.plant import NOMINAL, TS
from resotrack.simulation import TrackerSettings, simulate
from resotrack.device import Device

ROOT = Path(__file__).resolve().parent.parent
THETA0 = np.array(NOMINAL.theta(TS))
T_NOM = 30.0
OMEGA_TRUE = float(resotrack.resonance_frequency(THETA0, TS))
"""The resonance of the nominal (30 °C) model, eq. (8): the truth at 30 °C (rad/s)."""
PAPER = scenarios.TRACKERS["paper"]
BLOCK = int(round(0.01 / TS))  # 625 samples, 10 ms


def n_of(seconds: float) -> int:
    return int(round(seconds / TS))


def record_run(tracker, profile, floor: float, seed: int, duration_s: float):
    """A closed-loop run and its per-sample u, x (the recording `simulate` streams)."""
    cfg = scenarios.make_config(tracker=tracker, noise_floor=floor, seed=seed, duration_s=duration_s)
    cfg = replace(cfg, profile=profile)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "run.npz"
        res = simulate(cfg, progress=False, record=path)
        with np.load(path) as z:
            u, x = np.array(z["u"]), np.array(z["x"])
    return res, u, x


# ---------------------------------------------------------------- 1. offline OE fit
def shift_pole(theta, dw: float):
    """theta with its complex pole pair moved by dw rad/s (radius and the real pole kept)."""
    r = np.roots(np.r_[1.0, theta[3:]])
    cplx = np.abs(r.imag) > 0
    r = np.where(cplx, np.abs(r) * np.exp(1j * np.sign(r.imag) * (np.abs(np.angle(r)) + dw * TS)), r)
    return np.r_[theta[:3], np.real(np.poly(r))[1:]]


def oe_fit(u, x, theta_start):
    """Output-error prediction-error fit: min sum (x - B/F u)^2 over theta (zero initial
    conditions, as the loop starts from rest), Levenberg-Marquardt with the analytic
    gradient of eq. (5) (q^-i u / F, -q^-i x_hat / F)."""
    n = len(x)

    def model(th):
        a = np.r_[1.0, th[3:]]
        return signal.lfilter(np.r_[0.0, th[:3]], a, u), a

    def resid(th):
        return x - model(th)[0]

    def jac(th):
        xh, a = model(th)
        uf = signal.lfilter([1.0], a, u)
        xf = signal.lfilter([1.0], a, xh)
        J = np.zeros((n, 6))
        for i in range(3):
            J[i + 1:, i] = -uf[:n - i - 1]
            J[i + 1:, 3 + i] = xf[:n - i - 1]
        return J

    sol = optimize.least_squares(resid, theta_start, jac=jac, x_scale="jac", method="lm",
                                 xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return sol


def part1(floors, lengths, seed=0, log=print):
    rows, data = [], {}
    for floor in floors:
        res, u, x = record_run(PAPER, thermal.constant(T_NOM, max(lengths)), floor, seed, max(lengths))
        data[floor] = (u, x)
        for L in lengths:
            n = n_of(L)
            for dw in (0.0, 0.3):
                t0 = time.perf_counter()
                sol = oe_fit(u[:n], x[:n], shift_pole(THETA0, dw))
                w = float(resotrack.resonance_frequency(sol.x, TS))
                row = dict(floor=floor, length_s=L, start_offset=dw, omega_err=w - OMEGA_TRUE,
                           damping=float(resotrack.damping(sol.x, TS)), rms_residual=float(np.sqrt(np.mean(sol.fun ** 2))),
                           nfev=int(sol.nfev), status=int(sol.status), wall_s=time.perf_counter() - t0)
                rows.append(row)
                log(f"  OE fit floor {floor:g} V, {L:g} s, start {dw:+.1f} rad/s: omega - truth = {row['omega_err']:+.2e} rad/s"
                    f" (xi {row['damping']:.3e}, {row['nfev']} evaluations)")
    return rows, data


# ---------------------------------------------------------------- 2. the recursion alone
def replay(u, x, **settings):
    """The paper's tracker (or a variant) on recorded u, x with omega_hat read every 10 ms.
    Returns (sample, omega_hat, theta (K, 6), counts)."""
    tr = replace(PAPER, readout_period_s=0.01, **settings).build(Device.paper())
    o = tr.run(u, x, traces=True)
    theta = np.asarray(o["theta"])
    return np.asarray(o["sample"]), np.asarray(resotrack.resonance_frequency(theta, TS)), theta, tr.counts()


def wander(t, w, lo, hi=np.inf):
    m = (t >= lo) & (t <= hi)
    e = w[m] - OMEGA_TRUE
    return dict(mean=float(np.mean(e)), std=float(np.std(e)), max_abs=float(np.max(np.abs(e))),
                half_range=float(0.5 * (e.max() - e.min())))


def part2(data, lambdas, end_s, log=print):
    rows, traces = [], {}
    for floor, (u, x) in data.items():
        n = n_of(end_s)
        for lam in lambdas:
            s, w, _, counts = replay(u[:n], x[:n], forgetting_factor=lam, reset_period_s=None)
            t = s * TS
            row = dict(floor=floor, forgetting_factor=lam, memory_s=(np.inf if lam == 1 else TS / (1 - lam)),
                       from_5s=wander(t, w, 5.0), from_10s=wander(t, w, 10.0),
                       unstable=int(counts["estimator_unstable"]), degenerate=int(counts["estimator_degenerate"]),
                       duration_s=end_s)
            rows.append(row)
            traces[(floor, lam)] = (t, w)
            f5, f10 = row["from_5s"], row["from_10s"]
            log(f"  lambda {lam:g}, floor {floor:g} V: 5-{end_s:g} s mean {f5['mean']:+.3f} std {f5['std']:.3f} max |err|"
                f" {f5['max_abs']:.3f} rad/s; after 10 s max |err| {f10['max_abs']:.4f}; guard rejections {row['unstable']}")
    return rows, traces


# ---------------------------------------------------------------- 3. the re-initialisation
def poles(theta):
    return np.roots(np.r_[1.0, theta[3:]])


def reinit_epoch(s, w, theta, reset_s, span_s):
    """What the estimate does after the re-initialisation at reset_s."""
    t = s * TS
    i0 = int(np.argmin(np.abs(t - reset_s)))          # the read just before the reset (same sample)
    i1 = i0 + 1                                        # 10 ms after
    seg = slice(i1, int(np.searchsorted(t, reset_s + span_s)))
    xi = np.asarray(resotrack.damping(theta, TS))
    b_ratio = np.max(np.abs(theta[:, :3]) / np.abs(THETA0[:3]), axis=1)
    ts_seg = t[seg]
    zero_damp = np.nonzero(xi[seg] < 1e-8)[0]
    # the poles of F after the reset: real pole and complex pairs
    n_real = np.array([int(np.sum(np.abs(p.imag) < 1e-12)) for p in map(poles, theta[seg])])
    two_pairs = np.nonzero(n_real < 1)[0]
    real_pole = np.array([np.real(p[np.argmin(np.abs(p.imag))]) for p in map(poles, theta[seg])])
    # "third pole": with one real root the cubic has one complex pair; report the smallest |imag| root
    third_imag = np.array([np.min(np.abs(p.imag)) for p in map(poles, theta[seg])])
    third_complex = np.nonzero(third_imag > 1e-9)[0]
    return dict(
        reset_s=reset_s,
        omega_before=float(w[i0]), omega_10ms=float(w[i1]), jump_10ms=float(w[i1] - w[i0]),
        jump_max_100ms=float(np.nanmax(np.abs(w[i1:i1 + 10] - w[i0]))),
        b_ratio_10ms=float(b_ratio[i1]), b_ratio_max=float(np.max(b_ratio[seg])),
        b_ratio_end=float(b_ratio[seg][-1]),
        damping_before=float(xi[i0]), damping_10ms=float(xi[i1]),
        damping_zero_from_s=(float(ts_seg[zero_damp[0]] - reset_s) if len(zero_damp) else None),
        damping_end=float(xi[seg][-1]),
        third_pole_complex_from_s=(float(ts_seg[third_complex[0]] - reset_s) if len(third_complex) else None),
        real_pole_10ms=float(real_pole[0]), real_pole_end=float(real_pole[-1]),
        omega_end=float(w[seg][-1]),
    ), dict(t=t, w=w, xi=xi, b_ratio=b_ratio, third_imag=np.r_[np.full(seg.start, np.nan), third_imag,
                                                                 np.full(len(t) - seg.stop, np.nan)])


def jump_survey(u, x, reset_times):
    """The pole's jump within 10 ms (and its largest change within 50 ms) of a
    re-initialisation at each of reset_times (s), full reset against P alone."""
    out = {"all": [], "covariance": []}
    for T in reset_times:
        n = n_of(T + 0.06)
        for kind in out:
            s, w, _, _ = replay(u[:n], x[:n], reset_period_s=float(T), reset_kind=kind)
            i = int(np.nonzero(s == n_of(T) - 1)[0][0])
            out[kind].append(dict(reset_s=float(T), jump_10ms=float(w[i + 1] - w[i]),
                                  max_abs_50ms=float(np.max(np.abs(w[i + 1:i + 6] - w[i])))))
    return out


def staircase(res):
    """The paper's read-outs in the loop: each used reading against the frequency the
    reference was at just before it, and against the truth."""
    t, wr, wt = res.t, res.omega_ref, res.omega_r
    k = np.nonzero(np.diff(wr) != 0)[0] + 1
    reads = []
    for j in k:
        reads.append(dict(t_s=float(t[j]), omega_read=float(wr[j]), omega_ref_before=float(wr[j - 1]),
                          read_minus_ref_before=float(wr[j] - wr[j - 1]), read_minus_truth=float(wr[j] - wt[j])))
    return reads


def part3(duration_s, floor=1e-4, seed=0, ramp=True, survey_times=tuple(range(5, 30, 3)), log=print):
    out, figs = {}, {}
    res, u, x = record_run(PAPER, thermal.constant(T_NOM, duration_s), floor, seed, duration_s)
    out["loop_30C"] = {k: res.metrics[k] for k in ("u_peak", "eps_peak", "omega_err_peak", "omega_err_rms",
                                                    "omega_ref_final", "saturated_s", "estimator_unstable")}
    out["staircase_30C"] = staircase(res)
    span = min(30.0, duration_s - 30.0) - 0.02
    for kind in ("all", "covariance"):
        s, w, theta, counts = replay(u, x, reset_kind=kind)
        ep, tr = reinit_epoch(s, w, theta, 30.0, span)
        # the replay is the loop's estimator: its 15 s reads equal the loop's staircase
        out[f"reinit_{kind}"] = ep
        figs[kind] = tr
        log(f"  reset '{kind}' at 30 s: pole {ep['omega_before'] - OMEGA_TRUE:+.3f} -> {ep['omega_10ms'] - OMEGA_TRUE:+.1f} rad/s"
            f" off the truth within 10 ms (jump {ep['jump_10ms']:+.1f}); max |b|/|b0| {ep['b_ratio_max']:.3g};"
            f" damping 0 from +{ep['damping_zero_from_s']} s; third pole complex from +{ep['third_pole_complex_from_s']} s;"
            f" at +{span:.0f} s omega - truth {ep['omega_end'] - OMEGA_TRUE:+.2f} rad/s")
    sv = jump_survey(u, x, survey_times)
    out["jump_survey"] = sv
    for kind, rows in sv.items():
        j = np.abs([r["jump_10ms"] for r in rows])
        log(f"  reset '{kind}' at {len(j)} instants: |pole jump in 10 ms| median {np.median(j):.3g}, range {j.min():.3g}"
            f"-{j.max():.3g} rad/s")
    for r in out["staircase_30C"]:
        log(f"  staircase read at {r['t_s']:6.2f} s: read - reference before {r['read_minus_ref_before']:+8.3f},"
            f" read - truth {r['read_minus_truth']:+8.3f} rad/s")
    out["staircase_replay_reads"] = None
    if ramp:
        prof = thermal.thermal_default()
        cfg = replace(scenarios.make_config(tracker="paper", noise_floor=floor, seed=seed), profile=prof)
        r = simulate(cfg, progress=False)
        at_lim = int(np.sum(np.maximum(np.abs(r.u_min), np.abs(r.u_max)) >= cfg.u_limit * (1 - 1e-12)))
        reads = staircase(r)
        out["ramp"] = dict(profile=prof.name, metrics={k: r.metrics[k] for k in (
            "u_peak", "eps_peak", "omega_err_peak", "omega_err_rms", "saturated_s", "lock_s", "estimator_unstable")},
            blocks_at_limit=at_lim, reads=reads)
        sat = np.nonzero(np.maximum(np.abs(r.u_min), np.abs(r.u_max)) >= cfg.u_limit * (1 - 1e-12))[0]
        out["ramp"]["first_saturated_s"] = float(r.t[sat[0]]) if len(sat) else None
        figs["ramp"] = dict(t=r.t, omega_ref=r.omega_ref, omega_r=r.omega_r, omega_hat=r.omega_hat,
                            u=np.maximum(np.abs(r.u_min), np.abs(r.u_max)))
        for rd in reads:
            log(f"  ramp read at {rd['t_s']:6.1f} s: read - reference before {rd['read_minus_ref_before']:+8.3f},"
                f" read - truth {rd['read_minus_truth']:+8.3f} rad/s")
        log(f"  ramp: saturated_s {r.metrics['saturated_s']:.2f} s (first at {out['ramp']['first_saturated_s']} s),"
            f" omega_err_peak {r.metrics['omega_err_peak']:.2f} rad/s")
    return out, figs


# ---------------------------------------------------------------- 4. readings and envelope
def readings():
    band = scenarios.BAND
    rw = dict(method="kalman", noise_variance=1.0, drift_b=0.0, drift_f=1e-12, initial_covariance=1e-4,
              prefilter_band=band)
    return {
        "paper": PAPER,
        "paper-restore": scenarios.TRACKERS["paper-restore"],
        "P(0)=0.01I": replace(PAPER, name="p0-0.01", initial_covariance=0.01),
        "no reinit, read 15 s": replace(PAPER, name="no-reinit", reset_period_s=None),
        "P-only reset": replace(PAPER, name="p-only", reset_kind="covariance"),
        "band-pass+RW, resets": replace(PAPER, name="bp-rw-reset", **rw),
        "band-pass+RW, no resets": replace(PAPER, name="bp-rw", reset_period_s=None, **rw),
    }


def ramp_profile(rate: float, duration_s: float):
    if rate == 0:
        return thermal.constant(T_NOM, duration_s)
    return thermal.through([T_NOM, T_NOM + rate * (duration_s - 30.0)], rate=rate, start_hold_s=30.0)


def part4(rates, floors, seeds, duration_s, log=print):
    rows = []
    for name, tr in readings().items():
        for rate in rates:
            prof = ramp_profile(rate, duration_s)
            for floor in floors:
                for seed in seeds:
                    cfg = replace(scenarios.make_config(tracker=tr, noise_floor=floor, seed=seed,
                                                        duration_s=duration_s), profile=prof)
                    r = simulate(cfg, progress=False)
                    m = r.metrics
                    row = dict(reading=name, rate=rate, floor=floor, seed=seed,
                               **{k: float(m[k]) for k in ("u_peak", "eps_peak", "omega_err_peak", "omega_err_rms",
                                                           "saturated_s")},
                               omega_ref_final_err=float(m["omega_ref_final"] - r.omega_r[-1]),
                               unstable=int(m["estimator_unstable"]))
                    row["pass"] = bool(row["omega_err_peak"] <= 1.0 and row["saturated_s"] == 0.0)
                    rows.append(row)
        done = [r for r in rows if r["reading"] == name]
        log(f"  {name}: {sum(r['pass'] for r in done)}/{len(done)} runs pass")
    return rows


# ---------------------------------------------------------------- output
def fmt(v, d=3):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{d}g}"
    return str(v)


def table(head, rows):
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def tables(res):
    out = []
    if "oe_fit" in res:
        out.append("1. Offline output-error fit (least squares from theta; omega - truth, rad/s)\n")
        out.append(table(["floor (V)", "data (s)", "start (rad/s)", "omega - truth (rad/s)", "damping", "rms residual (V)"],
                         [[r["floor"], r["length_s"], r["start_offset"], f"{r['omega_err']:+.2e}", r["damping"],
                           r["rms_residual"]] for r in res["oe_fit"]]))
    if "recursion" in res:
        out.append("\n2. The recursion alone (no staircase, no reset), omega_hat every 10 ms, rad/s off the truth\n")
        out.append(table(["floor (V)", "lambda", "memory (s)", "mean 5-30 s", "std 5-30 s", "max |err| 5-30 s",
                          "max |err| 10-30 s", "guard rejections"],
                         [[r["floor"], f"{r['forgetting_factor']:.7g}", r["memory_s"], f"{r['from_5s']['mean']:+.3f}",
                           f"{r['from_5s']['std']:.3f}", f"{r['from_5s']['max_abs']:.3f}", f"{r['from_10s']['max_abs']:.4f}",
                           r["unstable"]] for r in res["recursion"]]))
    if "reinit" in res:
        z = res["reinit"]
        out.append("\n3. The re-initialisation at 30 s (paper's loop at 30 °C, replayed with a 10 ms read-out)\n")
        rows = []
        for kind in ("all", "covariance"):
            e = z[f"reinit_{kind}"]
            rows.append([kind, f"{e['omega_before'] - OMEGA_TRUE:+.3f}", f"{e['jump_10ms']:+.4g}", f"{e['jump_max_100ms']:.4g}",
                         f"{e['b_ratio_10ms']:.3g}", f"{e['b_ratio_max']:.3g}", e["damping_zero_from_s"],
                         e["third_pole_complex_from_s"], f"{e['omega_end'] - OMEGA_TRUE:+.3f}"])
        out.append(table(["reset", "pole before - truth", "pole jump in 10 ms", "max |jump| in 100 ms", "max |b|/|b0| at 10 ms",
                          "max |b|/|b0|", "damping < 1e-8 from (s after)", "no real pole from (s after)",
                          "pole - truth at end"], rows))
        rows = []
        for kind, sv in z["jump_survey"].items():
            j = np.abs([r["jump_10ms"] for r in sv])
            rows.append([kind, len(j), f"{np.median(j):.3g}", f"{j.min():.3g}", f"{j.max():.3g}"])
        out.append("\nPole jump within 10 ms of a re-initialisation at t = " +
                   ", ".join(f"{r['reset_s']:g}" for r in z["jump_survey"]["all"]) + " s (same data)\n")
        out.append(table(["reset", "instants", "median |jump| (rad/s)", "min", "max"], rows))
        out.append("\nThe staircase at 30 °C (read-outs that moved the reference)\n")
        out.append(table(["t (s)", "read - reference before (rad/s)", "read - truth (rad/s)"],
                         [[r["t_s"], f"{r['read_minus_ref_before']:+.3f}", f"{r['read_minus_truth']:+.3f}"]
                          for r in z["staircase_30C"]]))
        if "ramp" in z:
            rp = z["ramp"]
            out.append(f"\nThermal scenario ({rp['profile']}): saturated_s {rp['metrics']['saturated_s']:.2f} s "
                       f"({rp['blocks_at_limit']} blocks at the limit, the first at {rp['first_saturated_s']} s), "
                       f"omega_err_peak {rp['metrics']['omega_err_peak']:.2f} rad/s\n")
            out.append(table(["t (s)", "read - reference before (rad/s)", "read - truth (rad/s)"],
                             [[r["t_s"], f"{r['read_minus_ref_before']:+.3f}", f"{r['read_minus_truth']:+.3f}"]
                              for r in rp["reads"]]))
    if "readings" in res:
        rows = res["readings"]
        seed0 = min(r["seed"] for r in rows)
        out.append(f"\n4. Readings tried (seed {seed0}; omega_err_peak rad/s / saturated_s s)\n")
        names = list(dict.fromkeys(r["reading"] for r in rows))
        conds = list(dict.fromkeys((r["rate"], r["floor"]) for r in rows))
        body = []
        for n in names:
            line = [n]
            for c in conds:
                rr = [r for r in rows if r["reading"] == n and (r["rate"], r["floor"]) == c and r["seed"] == seed0][0]
                line.append(f"{rr['omega_err_peak']:.3g} / {rr['saturated_s']:.3g}" + (" ✓" if rr["pass"] else ""))
            body.append(line)
        out.append(table(["reading"] + [f"{c[0]:g} °C/s, {c[1]:g} V" for c in conds], body))
        nseeds = len(set(r["seed"] for r in rows))
        out.append(f"\nEnvelope ({nseeds} seeds): runs passing / worst omega_err_peak (rad/s)\n")
        body = []
        for n in names:
            line = [n]
            for c in conds:
                rr = [r for r in rows if r["reading"] == n and (r["rate"], r["floor"]) == c]
                line.append(f"{sum(r['pass'] for r in rr)}/{len(rr)} / {max(r['omega_err_peak'] for r in rr):.3g}")
            body.append(line)
        out.append(table(["reading"] + [f"{c[0]:g} °C/s, {c[1]:g} V" for c in conds], body))
    return "\n".join(out)


def figures(res, figs, outdir: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    if "recursion" in figs:
        fig, ax = plt.subplots(figsize=(8, 3.6))
        for (floor, lam), (t, w) in sorted(figs["recursion"].items()):
            if floor != max(k[0] for k in figs["recursion"]):
                continue
            ax.plot(t, w - OMEGA_TRUE, lw=0.8, label=f"lambda = {lam:g}")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylim(-1.5, 1.5)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("omega_hat - omega_r (rad/s)")
        ax.set_title(f"The paper's recursion alone at 30 °C (floor {max(k[0] for k in figs['recursion']):g} V, "
                     "no staircase, no reset)", fontsize=9)
        ax.legend(fontsize=8)
        fig.tight_layout()
        p = outdir / "recursion.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    if "reinit" in figs:
        f3 = figs["reinit"]
        nrow = 4 if "ramp" in f3 else 3
        fig, axs = plt.subplots(nrow, 1, figsize=(8, 2.2 * nrow))
        for kind, col in (("all", "C3"), ("covariance", "C0")):
            tr = f3[kind]
            lab = "full reset (the paper's reading)" if kind == "all" else "reset of P alone"
            axs[0].semilogy(tr["t"], np.abs(tr["w"] - OMEGA_TRUE) + 1e-4, color=col, lw=0.8, label=lab)
            axs[1].semilogy(tr["t"], tr["b_ratio"], color=col, lw=0.8, label=lab)
            axs[2].semilogy(tr["t"], np.maximum(tr["xi"], 1e-10), color=col, lw=0.8, label=lab)
        axs[0].set_ylabel("|omega_hat - omega_r|\n(rad/s)")
        axs[1].set_ylabel("max |b_i| / |b_i,0|")
        axs[2].set_ylabel("damping\n(floored at 1e-10)")
        axs[2].axhline(5.9e-6, color="k", lw=0.5, ls="--")
        for a in axs[:3]:
            a.axvline(30.0, color="k", lw=0.5, ls=":")
            a.set_xlim(0, 60)
            a.set_xlabel("t (s)")
        axs[0].legend(fontsize=7)
        axs[0].set_title("The paper's loop at 30 °C, estimator read every 10 ms; re-initialisation at 30 s", fontsize=9)
        if "ramp" in f3:
            r = f3["ramp"]
            a = axs[3]
            a.plot(r["t"], r["omega_ref"] - r["omega_r"], lw=0.8, color="C3", label="omega_ref - omega_r (rad/s)")
            a.set_ylabel("rad/s")
            a.set_xlabel("t (s)")
            b = a.twinx()
            b.plot(r["t"], r["u"], lw=0.6, color="C7", label="max |u| per 10 ms (V)")
            b.set_ylabel("max |u| (V)")
            a.legend(loc="upper left", fontsize=7)
            b.legend(loc="lower right", fontsize=7)
            a.set_title("Thermal scenario, 30 -> 70 °C at 0.05 °C/s, paper tracker", fontsize=9)
        fig.tight_layout()
        p = outdir / "reinit.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    if "readings" in res:
        rows = res["readings"]
        names = list(dict.fromkeys(r["reading"] for r in rows))
        conds = list(dict.fromkeys((r["rate"], r["floor"]) for r in rows))
        worst = np.array([[max(r["omega_err_peak"] for r in rows if r["reading"] == n and (r["rate"], r["floor"]) == c)
                           for c in conds] for n in names])
        npass = [[sum(r["pass"] for r in rows if r["reading"] == n and (r["rate"], r["floor"]) == c) for c in conds]
                 for n in names]
        ntot = len(set(r["seed"] for r in rows))
        fig, ax = plt.subplots(figsize=(8, 0.45 * len(names) + 1.6))
        im = ax.imshow(np.log10(np.maximum(worst, 1e-3)), cmap="RdYlGn_r", vmin=-2, vmax=2, aspect="auto")
        for i in range(len(names)):
            for j in range(len(conds)):
                ax.text(j, i, f"{worst[i, j]:.2g}\n{npass[i][j]}/{ntot}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(conds)), [f"{c[0]:g} °C/s\n{c[1]:g} V" for c in conds], fontsize=7)
        ax.set_yticks(range(len(names)), names, fontsize=8)
        cb = fig.colorbar(im, ax=ax)
        cb.set_label("log10 worst omega_err_peak (rad/s)", fontsize=8)
        ax.set_title(f"Readings of the paper's scheme, 300 s: worst omega_err_peak over {ntot} seeds, runs passing"
                     " (<= 1 rad/s, no saturation)", fontsize=8)
        fig.tight_layout()
        p = outdir / "envelope.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written


def jsonable(o):
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return None if not np.isfinite(o) else float(o)
    if isinstance(o, np.integer):
        return int(o)
    return o


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="a reduced run of every part (< 1 min)")
    ap.add_argument("--out", default=None, help="figures folder (default out/paper_failure/)")
    ap.add_argument("--json", default=None, help="raw numbers (default benches/results/paper_failure.json)")
    ap.add_argument("--seeds", type=int, default=3, help="seeds of the envelope (part 4)")
    ap.add_argument("--parts", default="1,2,3,4")
    a = ap.parse_args(argv)
    parts = {int(p) for p in a.parts.split(",")}
    if a.quick:
        floors1, lengths, lambdas, end2 = [0.0], [15.0], [0.99998, 0.999998], 15.0
        dur3, ramp3 = 40.0, False
        rates, floors4, seeds, dur4 = [0.0, 0.05], [1e-4], [0], 60.0
    else:
        floors1, lengths, lambdas, end2 = [0.0, 1e-5, 1e-4], [15.0, 30.0], [0.99998, 0.999998, 1.0], 30.0
        dur3, ramp3 = 300.0, True
        rates, floors4, seeds, dur4 = [0.0, 0.01, 0.05], [0.0, 1e-4], list(range(a.seeds)), 300.0
    out_dir = Path(a.out) if a.out else (None if a.quick else ROOT / "out" / "paper_failure")
    json_path = Path(a.json) if a.json else (None if a.quick else ROOT / "benches" / "results" / "paper_failure.json")
    t0 = time.perf_counter()
    res, figs = dict(truth_rad_s=OMEGA_TRUE, theta0=THETA0.tolist(), quick=a.quick), {}
    data = None
    if 1 in parts or 2 in parts:
        print(f"1. offline output-error fit (truth {OMEGA_TRUE:.6f} rad/s)", flush=True)
        res["oe_fit"], data = part1(floors1, lengths)
    if 2 in parts:
        print("2. the recursion alone", flush=True)
        res["recursion"], figs["recursion"] = part2(data, lambdas, end2)
    if 3 in parts:
        print("3. the re-initialisation", flush=True)
        res["reinit"], figs["reinit"] = part3(dur3, ramp=ramp3)
    if 4 in parts:
        print("4. readings and envelope", flush=True)
        res["readings"] = part4(rates, floors4, seeds, dur4)
    res["wall_s"] = time.perf_counter() - t0
    print()
    print(tables(res))
    if out_dir is not None:
        for p in figures(res, figs, out_dir):
            print(f"wrote {p}")
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(jsonable(res), indent=1))
        print(f"wrote {json_path}")
    print(f"{res['wall_s']:.1f} s")
    return res


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
