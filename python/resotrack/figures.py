"""Figures of runs, drawn with matplotlib's Agg backend (no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import _core

DEFAULT_TRACKER = _core.DEFAULT_TRACKER


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path, title):
    """Titles, lays out and writes ``fig`` to ``path`` (PNG), creating the folder."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


OMEGA_NOMINAL = _core.OMEGA_R_NOMINAL
"""The paper's nominal resonance (rad/s): the frame of a figure drawn without a device at hand."""
BAND = tuple(float(v) - OMEGA_NOMINAL for v in _core.PRESET_CONSTANTS["physical_interval"])
"""The paper's physical band of the resonance, relative to its nominal (rad/s)."""


class Frame:
    """Where an omega panel is drawn: frequencies as omega - ``nominal`` (rad/s, readable
    ticks, no offset text), clipped to ``band`` (relative to ``nominal``, rad/s) with a
    margin; a read-out outside it is marked at the edge.

    Read from the run's device (its resonance at 30 °C) and its tracker's window
    (omega_min, omega_max), see ``Frame.of``; the paper's when neither is at hand.
    """

    def __init__(self, nominal: float = OMEGA_NOMINAL, band: tuple = BAND):
        self.nominal = float(nominal)
        self.band = (float(band[0]), float(band[1]))
        self.margin = 0.08 * (self.band[1] - self.band[0])

    @classmethod
    def of(cls, config=None, device=None, tracker=None) -> "Frame":
        """The frame of a SimConfig (its device and tracker), or of a device and a
        TrackerSettings; the paper's device and band for what is not given."""
        if config is not None:
            device, tracker = config.device, config.tracker
        nominal = OMEGA_NOMINAL if device is None else float(device.resonance)
        if tracker is None or tracker.omega_min is None or tracker.omega_max is None:
            from .simulation import TrackerSettings

            tracker = TrackerSettings.preset(DEFAULT_TRACKER, device)
        return cls(nominal, (tracker.omega_min - nominal, tracker.omega_max - nominal))

    @property
    def label(self) -> str:
        """The y label of an omega panel: the offset from the nominal resonance, in rad/s."""
        return f"omega - {self.nominal:.2f} (rad/s)"

    def clip(self, ax):
        """Clips the omega panel ``ax`` to the band (plus a margin), its edges dotted."""
        lo, hi = self.band
        ax.set_ylim(lo - self.margin, hi + self.margin)
        ax.axhline(lo, color="0.6", lw=0.6, ls=":")
        ax.axhline(hi, color="0.6", lw=0.6, ls=":")

    def inside(self, dev):
        """``dev`` with the values outside the band (and their lines to the edge) left out."""
        lo, hi = self.band
        with np.errstate(invalid="ignore"):
            return np.where((dev >= lo) & (dev <= hi), dev, np.nan)

    def mark_outside(self, ax, t, dev, color, what):
        """Marks the values of ``dev`` (omega - nominal, rad/s) outside the band as
        triangles in the margin, their count in the legend."""
        lo, hi = self.band
        _mark_beyond(ax, t, dev, lo, hi, 0.5 * self.margin, color, f"{what}", "the band")


DEVIATION = Frame().label
"""The y label of an omega panel of the paper's device."""

STEPS = dict(drawstyle="steps-post")
"""A per-block value (omega_ref: held over its block) is drawn as steps from the block's start."""


def _mark_beyond(ax, t, v, lo, hi, pad, color, what, where):
    """Marks the values of ``v`` outside [lo, hi] as triangles ``pad`` beyond the edge, their count in the legend."""
    with np.errstate(invalid="ignore"):
        sides = ((v > hi, hi + pad, "^", "above"), (v < lo, lo - pad, "v", "below"))
    for mask, edge, marker, side in sides:
        n = int(np.count_nonzero(mask))
        if n:
            ax.plot(np.asarray(t)[mask], np.full(n, edge), marker, ms=4, color=color, ls="none",
                    label=f"{what} {side} {where}: {n} blocks (clipped)")


def _plain(ax):
    """Plain tick labels: no '+7.27887e4' offset text, no scientific notation."""
    ax.ticklabel_format(axis="y", style="plain", useOffset=False)


def _faults_of(r) -> list:
    cfg = getattr(r, "config", None)
    return [] if cfg is None else sorted(cfg.faults, key=lambda f: f.start_s)


def _shade_faults(axes, faults):
    """Fault windows as grey spans (a permanent freq-step: a line at its start), once in the legend."""
    for ax in axes:
        for i, f in enumerate(faults):
            label = "fault window" if i == 0 and ax is axes[0] else None
            if f.duration_s > 0:
                ax.axvspan(f.start_s, f.end_s, color="0.85", zorder=0, label=label)
            else:
                ax.axvline(f.start_s, color="0.6", lw=1.0, ls=":", zorder=0, label=label)


def _startup_s(r) -> float:
    """Where the frequency error starts to count (s): the run's omega_err_from_s."""
    cfg = getattr(r, "config", None)
    return float(_core.BENCH_DEFAULTS["omega_err_from_s"] if cfg is None else cfg.omega_err_from_s)


def _shade_startup(ax, t_end, from_s, label=True):
    """The start-up window [0, from_s) hatched: the frequency error does not count there."""
    ax.axvspan(0.0, min(from_s, t_end), facecolor="none", edgecolor="0.82", hatch="//", lw=0, zorder=0,
               label=f"start-up (t < {from_s:g} s, not counted)" if label else None)


def _omega_hat_label(r):
    """What the run's omega_hat is, for its legend, or None when it carries nothing:
    the oracle and the fixed loop identify nothing (their omega_hat stays at the
    nominal); a phase lock reads the resonance its phase reading points at; a pole
    lock the resonance of the current model theta(t)."""
    cfg = getattr(r, "config", None)
    if cfg is None:  # traces without their settings: a read-out that never moved carries nothing
        hat = np.asarray(r.omega_hat)
        hat = hat[np.isfinite(hat)]
        return "omega_hat (read-out)" if len(hat) and hat.min() != hat.max() else None
    if cfg.mode != "adaptive":
        return None
    if cfg.tracker.lock == "phase":
        return "omega_hat: where the phase reading points"
    return "omega_hat of theta(t)"


def _tracking_limit(t, err, from_s) -> float:
    """The half-height (rad/s) of a linear error panel scaled to the tracking phase t >= from_s:
    1.3 times its largest |error|, 1e-3 rad/s if it is exactly 0."""
    e = np.abs(np.asarray(err)[np.asarray(t) >= from_s])
    e = e[np.isfinite(e)]
    peak = float(e.max()) if len(e) else 0.0
    return 1.3 * peak if peak > 0 else 1e-3


def _envelope(t, v, n):
    """(t, max |v|) over groups of ``n`` blocks: a readable envelope of a long run."""
    v = np.abs(np.asarray(v))
    k = len(v) // n
    if n <= 1 or k < 2:
        return np.asarray(t), v
    return np.asarray(t)[: k * n : n], v[: k * n].reshape(k, n).max(axis=1)


def _envelope_blocks(t, points: int = 2000) -> int:
    """How many blocks an envelope point spans so that a run is drawn with at most about
    ``points`` points: 1, or the blocks of a round window (0.1, 0.2, 0.5, 1, 2, 5, ... s)."""
    if len(t) < 2 or len(t) <= points:
        return 1
    block_s = float(t[1] - t[0])
    need = (float(t[-1]) - float(t[0])) / points
    for decade in (0.1, 1.0, 10.0, 100.0):
        for m in (1.0, 2.0, 5.0):
            if m * decade >= need:
                return max(1, int(round(m * decade / block_s)))
    return max(1, int(round(need / block_s)))


def _order(results: dict):
    """Drawing order: the yardsticks (oracle, fixed) first, the default tracker last."""
    rank = lambda k: (0 if k == "oracle" else 1 if k == "fixed" else 3 if k == DEFAULT_TRACKER else 2)  # noqa: E731
    return sorted(results, key=rank)


def plot_runs(results: dict, path, title: str = ""):
    """u, eps, omega, the frequency error and temperature against time for one or more runs.

    results : {label: SimResult}, runs of one device and profile. Panels: the envelopes
    (max |.|, log scale) of u and eps (V), per 10 ms block or, for a long run, per
    second; the frequency each reference used and the true omega_r as omega - the
    device's resonance (rad/s), clipped to the tracker's window; |omega_ref - omega_r|
    (rad/s, log scale: every run's error on one axis); omega_ref - omega_r on a
    linear axis over the tracking phase, scaled to the run with the smallest nonzero
    error (the others leave it, marked at the edge); the chamber (°C). The oracle is
    drawn dashed black on top, so that it shows beside a tracker with the same trace;
    the start-up window (before omega_err_from_s) is hatched, fault windows shaded.
    """
    plt = _plt()
    fig, ax = plt.subplots(6, 1, figsize=(12.5, 15.5), sharex=True,
                           gridspec_kw=dict(height_ratios=[1, 1, 1, 1, 1, 0.6]))
    first = next(iter(results.values()))
    frame = Frame.of(getattr(first, "config", None))
    from_s = _startup_s(first)
    t_end = float(first.t[-1]) if len(first.t) else 0.0
    n = _envelope_blocks(first.t)
    block_s = float(first.t[1] - first.t[0]) if len(first.t) > 1 else 0.01
    env = f"per {1e3 * block_s:g} ms block" if n == 1 else f"per {n * block_s:g} s"
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    color = {k: colors[i % len(colors)] for i, k in enumerate(results)}
    err = {k: r.omega_ref - r.omega_r for k, r in results.items()}
    finite_peaks = {k: float(np.nanmax(np.abs(e[first.t >= from_s]), initial=0.0)) for k, e in err.items()}
    scaled_to = min((k for k, p in finite_peaks.items() if p > 0), key=lambda k: finite_peaks[k], default=None)
    lim = 1.3 * finite_peaks[scaled_to] if scaled_to is not None else 1e-3
    for label in _order(results):
        r = results[label]
        if label == "oracle":
            style = dict(color="k", lw=1.0, ls=(0, (5, 4)), zorder=6)
        else:
            style = dict(color=color[label], lw=1.3 if label == DEFAULT_TRACKER else 1.1,
                         zorder=4 if label == DEFAULT_TRACKER else 3)
        ax[0].semilogy(*_envelope(r.t, np.maximum(np.abs(r.u_min), np.abs(r.u_max)), n), label=label, **style)
        ax[1].semilogy(*_envelope(r.t, np.maximum(np.abs(r.eps_min), np.abs(r.eps_max)), n), label=label, **style)
        ax[2].plot(r.t, r.omega_ref - frame.nominal, label=f"{label}: omega_ref", **style, **STEPS)
        e = np.abs(err[label])
        if np.any(e > 0):
            ax[3].semilogy(r.t, np.where(e > 0, e, np.nan), label=label, **style, **STEPS)
        else:
            ax[3].plot([], [], label=f"{label}: exactly 0 (not on a log axis)", **style)
        if finite_peaks[label] <= lim:
            ax[4].plot(r.t, np.clip(err[label], -lim, lim), label=label, **style, **STEPS)
        else:
            ax[4].plot([], [], label=f"{label}: off this scale (peak {finite_peaks[label]:.3g} rad/s, log panel)",
                       **style)
    ax[2].plot(first.t, first.omega_r - frame.nominal, color="0.45", ls=":", lw=1.4, zorder=5, label="true omega_r")
    frame.clip(ax[2])
    for label, r in results.items():
        frame.mark_outside(ax[2], r.t, r.omega_ref - frame.nominal, "0.3" if label == "oracle" else color[label],
                           f"{label}: omega_ref")
    ax[4].set_ylim(-1.05 * lim, 1.05 * lim)
    ax[4].axhline(0.0, color="0.4", lw=0.6)
    ax[5].plot(first.t, first.temperature, "k", lw=1.2)
    ax[0].set_ylabel(f"max |u| {env} (V)")
    ax[1].set_ylabel(f"max |eps| {env} (V)")
    ax[2].set_ylabel(frame.label)
    ax[2].set_title(f"reference frequency, as its offset from the nominal {frame.nominal:.2f} rad/s "
                    "(dotted grey: the tracker's window)", fontsize=9, loc="left")
    _plain(ax[2])
    ax[3].set_ylabel("|omega_ref - omega_r| (rad/s)")
    ax[3].set_title("frequency error, log scale (every run on one axis)", fontsize=9, loc="left")
    ax[4].set_ylabel("omega_ref - omega_r (rad/s)")
    ax[4].set_title("frequency error, linear" + (f", scaled to {scaled_to}'s tracking phase (t >= {from_s:g} s: "
                                                  f"peak {finite_peaks[scaled_to]:.3g} rad/s)" if scaled_to else ""),
                    fontsize=9, loc="left")
    _plain(ax[4])
    ax[5].set_ylabel("temperature (°C)")
    ax[5].set_xlabel("time (s)")
    for a in ax[3:5]:
        _shade_startup(a, t_end, from_s, label=a is ax[3])
    faults = sorted({f for r in results.values() for f in _faults_of(r)}, key=lambda f: f.start_s)
    _shade_faults(list(ax), faults)
    for a in ax[:5]:
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7.5)
    for a in ax:
        a.grid(alpha=0.3)
    return _save(plt, fig, path, title)


def plot_omega(result, path, title: str = ""):
    """One run's frequencies: the estimate omega_hat (of the current theta, or where a
    phase lock's reading points; left out, and said so, for the oracle and the fixed
    loop, which identify nothing), the frequency used and the true omega_r, as omega -
    the device's resonance (rad/s), clipped to the tracker's window (what lies outside
    is marked at the edge); and the error omega_ref - omega_r (rad/s) on a linear axis
    scaled to the tracking phase (t >= omega_err_from_s), the start-up window hatched
    and what leaves the panel marked at its edge; fault windows shaded."""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True)
    r = result
    frame = Frame.of(getattr(r, "config", None))
    from_s = _startup_s(r)
    t_end = float(r.t[-1]) if len(r.t) else 0.0
    what = _omega_hat_label(r)
    if what is not None:
        hat = r.omega_hat - frame.nominal
        ax[0].plot(r.t, frame.inside(hat), lw=0.7, alpha=0.6, color="C0", label=what)
        frame.mark_outside(ax[0], r.t, hat, "C0", "omega_hat")
    else:
        cfg = getattr(r, "config", None)
        ax[0].plot([], [], " ", label="no omega_hat: it never moved (nothing identified)" if cfg is None
                   else f"no omega_hat: the {cfg.mode} loop identifies nothing")
    ax[0].plot(r.t, r.omega_ref - frame.nominal, lw=1.2, color="C1", label="omega_ref (used by the reference)",
               **STEPS)
    ax[0].plot(r.t, r.omega_r - frame.nominal, "k--", lw=0.9, label="true omega_r")
    frame.clip(ax[0])
    ax[0].set_ylabel(frame.label)
    ax[0].set_title(f"offset from the nominal {frame.nominal:.2f} rad/s, clipped to the tracker's window (dotted)",
                    fontsize=9, loc="left")
    _plain(ax[0])
    e = r.omega_ref - r.omega_r
    lim = _tracking_limit(r.t, e, from_s)
    exact = not np.any(e)
    ax[1].plot(r.t, np.clip(e, -lim, lim), lw=1.0, color="C1",
               label="omega_ref - omega_r" + (": exactly 0" if exact else ""), **STEPS)
    _mark_beyond(ax[1], r.t, e, -lim, lim, 0.0, "C3", "error", "the panel")
    ax[1].set_ylim(-1.05 * lim, 1.05 * lim)
    ax[1].axhline(0.0, color="k", lw=0.6)
    ax[1].set_ylabel("omega_ref - omega_r (rad/s)")
    ax[1].set_title(f"frequency error, scaled to the tracking phase (t >= {from_s:g} s)", fontsize=9, loc="left")
    _plain(ax[1])
    _shade_startup(ax[1], t_end, from_s)
    ax[1].set_xlabel("time (s)")
    _shade_faults(list(ax), _faults_of(r))
    ax[0].legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax[1].legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    for a in ax:
        a.grid(alpha=0.3)
    return _save(plt, fig, path, title)


def _half_width(results) -> float:
    """The half-width xi omega_r (rad/s) of the runs' device (the paper's without a config)."""
    from .simulation import PAPER_HALF_WIDTH

    cfg = getattr(results, "config", None)
    return PAPER_HALF_WIDTH if cfg is None else cfg.device.half_width


def plot_faults(results: dict, path, title: str = ""):
    """One panel per fault kind: omega_ref - omega_r in the device's half-widths (xi omega_r)
    against time (s) for each {label: SimResult} in ``results[kind]``, the fault window
    shaded, the recovery tolerance (``simulation.LOCK_TOLERANCE``) dotted; the axis holds
    1.2 freq-steps (``simulation.FREQ_STEP``), the same in half-widths on every device."""
    from .simulation import FREQ_STEP, LOCK_TOLERANCE, half_widths

    plt = _plt()
    kinds = list(results)
    fig, axes = plt.subplots(len(kinds), 1, figsize=(8, 1.9 * len(kinds)), sharex=True, squeeze=False)
    lim, tol = 1.2 * half_widths(FREQ_STEP), half_widths(LOCK_TOLERANCE)
    for ax, kind in zip(axes[:, 0], kinds):
        hw = _half_width(next(iter(results[kind].values())))
        for label, res in results[kind].items():
            ax.plot(res.t, (res.omega_ref - res.omega_r) / hw, lw=0.9, label=label)
        f = next(iter(results[kind].values())).config.faults[0]
        ax.axvspan(f.start_s, f.end_s if f.duration_s > 0 else f.start_s + 0.2, color="0.85", zorder=0)
        for y in (-tol, tol):
            ax.axhline(y, color="0.5", lw=0.6, ls=":")
        ax.set_ylim(-lim, lim)
        ax.set_ylabel("half-widths")
        ax.set_title(f"{kind}: (omega_ref - omega_r) / (xi omega_r), xi omega_r = {hw:.4g} rad/s; "
                     f"dotted: recovered within ±{tol:.3g}", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    return _save(plt, fig, path, title)


def plot_track(results, path, title: str = "", device=None):
    """Read-outs of one or more trackers on a recording: omega_hat and omega_ref as
    omega - the device's resonance (rad/s, clipped to the tracker's window, what lies
    outside marked at the edge), the model's damping ratio and its prediction error
    (V rms per read-out) against time (s). ``results``: a TrackResult or {label:
    TrackResult}; ``device``: the recording's device (``resotrack.device.Device``; the
    paper's if None). A tracker that identifies no model (a phase lock) is named in
    the damping and error panels instead of drawn as an empty line."""
    plt = _plt()
    if not isinstance(results, dict):
        results = {results.tracker: results}
    frame = Frame.of(device=device)
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for label, r in results.items():
        used = r.status == 0
        line, = ax[0].plot(r.t, r.omega_ref - frame.nominal, lw=1.4, label=f"{label}: omega_ref", zorder=3, **STEPS)
        c = line.get_color()
        identifies = getattr(r, "identifies", True)
        what = "omega_hat" if identifies else "omega_hat (where the phase reading points)"
        ax[0].plot(r.t[used], r.omega_hat[used] - frame.nominal, ".", ms=1.5, alpha=0.4, color=c,
                   label=f"{label}: {what}, used")
        frame.mark_outside(ax[0], r.t, r.omega_hat - frame.nominal, c, f"{label}: omega_hat")
        if identifies:
            ax[1].semilogy(r.t, r.damping, lw=0.8, color=c, label=label)
            ax[2].semilogy(r.t, np.maximum(r.error_rms, 1e-12), lw=0.8, color=c, label=label)
        else:
            for a in ax[1:]:
                a.plot([], [], " ", label=f"{label}: identifies no model (phase lock)")
                if len(results) == 1:
                    a.text(0.5, 0.5, f"{label} is a phase lock: it identifies no model", transform=a.transAxes,
                           ha="center", va="center", fontsize=9, color="0.3")
                    a.set_yticks([])
    frame.clip(ax[0])
    _plain(ax[0])
    ax[0].set_ylabel(frame.label)
    ax[0].set_title(f"offset from the nominal {frame.nominal:.2f} rad/s, clipped to the tracker's window (dotted)",
                    fontsize=9, loc="left")
    ax[0].legend(fontsize=7, markerscale=3)
    xi = np.concatenate([np.asarray(r.damping, float) for r in results.values()] + [np.empty(0)])
    xi = xi[np.isfinite(xi) & (xi > 0)]
    if len(xi) and xi.max() < 10 * xi.min():  # less than a decade: linear, readable ticks
        from matplotlib.ticker import FormatStrFormatter

        ax[1].set_yscale("linear")
        ax[1].yaxis.set_major_formatter(FormatStrFormatter("%.4g"))
    ax[1].set_ylabel("damping xi of the model (1)")
    ax[1].legend(fontsize=7)
    ax[2].set_ylabel("prediction error (V rms)")
    ax[2].legend(fontsize=7)
    ax[2].set_xlabel("time (s)")
    for a in ax:
        a.grid(alpha=0.3)
    return _save(plt, fig, path, title)


def plot_cold_start(results: dict, path, title: str = ""):
    """Power-on off the resonance: max |u| and max |x_ref - x| per block (V, log) and
    omega_ref - omega_r in the device's half-widths (xi omega_r) against the time since
    power-on (s), for {label: SimResult} of one device and profile. The omega axis runs
    from the start's offset (the device's resonance at the profile's first temperature
    against the nominal its trackers start from, a margin beyond) to a few half-widths
    past 0; the lock tolerance (``simulation.LOCK_TOLERANCE``) shaded, each run's
    ``lock_s`` a dotted line, the device's rail dashed."""
    from .simulation import LOCK_TOLERANCE, half_widths

    plt = _plt()
    first = next(iter(results.values()))
    dev = first.config.device
    hw = dev.half_width
    start = float(first.omega_r[0] - dev.resonance) / hw  # where the resonance is, seen from the start
    lo, hi = sorted((-start, 0.0))
    pad = max(5.0, 0.12 * abs(start))
    lim = (lo - pad, hi + pad)
    tol = half_widths(LOCK_TOLERANCE)
    fig, ax = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for i, (label, r) in enumerate(results.items()):
        c = f"C{i}"
        ax[0].semilogy(r.t, np.maximum(np.abs(r.u_min), np.abs(r.u_max)), color=c, lw=1.2, label=label)
        ax[1].semilogy(r.t, np.maximum(np.abs(r.eps_min), np.abs(r.eps_max)), color=c, lw=1.2, label=label)
        d = (r.omega_ref - r.omega_r) / hw
        ax[2].plot(r.t, np.clip(d, *lim), color=c, lw=1.2, label=f"{label}: omega_ref - omega_r", **STEPS)
        _mark_beyond(ax[2], r.t, d, lim[0], lim[1], 0.0, c, label, "the panel")
        lock = r.metrics.get("lock_s")
        if lock is not None:
            ax[2].axvline(lock, color=c, ls=":", lw=1)
            ax[2].annotate(f"{label} locked at {lock:.2f} s", (lock, lim[0] + 0.1 * (lim[1] - lim[0])), color=c,
                           fontsize=8, rotation=90, va="bottom")
    u_limit = first.config.u_limit
    ax[0].axhline(u_limit, color="r", ls="--", lw=0.8, label=f"actuator limit {u_limit:g} V")
    ax[2].axhline(0.0, color="k", lw=0.8)
    ax[2].axhspan(-tol, tol, color="k", alpha=0.08, label=f"±{tol:.3g} half-widths (locked)")
    block_s = float(first.t[1] - first.t[0]) if len(first.t) > 1 else 0.01
    ax[0].set_ylabel(f"max |u| per {1e3 * block_s:g} ms (V)")
    ax[1].set_ylabel(f"max |x_ref - x|\nper {1e3 * block_s:g} ms (V)")
    ax[2].set_ylabel(f"(omega_ref - omega_r) / (xi omega_r)\n(half-widths of {hw:.4g} rad/s)")
    ax[2].set_ylim(*lim)
    ax[2].set_xlabel("time since power-on (s)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="lower right", fontsize=8)
    return _save(plt, fig, path, title)
