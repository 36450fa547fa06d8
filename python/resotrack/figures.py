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
"""Frequencies are drawn as omega - OMEGA_NOMINAL (rad/s): readable ticks, no offset text."""
BAND = tuple(float(v) - OMEGA_NOMINAL for v in _core.PRESET_CONSTANTS["physical_interval"])
"""The physical band of the resonance, relative to the nominal (rad/s): omega panels are clipped to it
(with a margin), a read-out outside it is marked at the edge."""
DEVIATION = f"omega - {OMEGA_NOMINAL:.2f} (rad/s)"
"""The y label of an omega panel: the offset from the nominal resonance, in rad/s."""


def _plain(ax):
    """Plain tick labels: no '+7.27887e4' offset text, no scientific notation."""
    ax.ticklabel_format(axis="y", style="plain", useOffset=False)


def _shade_faults(axes, faults):
    """Fault windows as grey spans (a permanent freq-step: a line at its start), once in the legend."""
    for ax in axes:
        for i, f in enumerate(faults):
            label = "fault window" if i == 0 and ax is axes[0] else None
            if f.duration_s > 0:
                ax.axvspan(f.start_s, f.end_s, color="0.85", zorder=0, label=label)
            else:
                ax.axvline(f.start_s, color="0.6", lw=1.0, ls=":", zorder=0, label=label)


_MARGIN = 0.08 * (BAND[1] - BAND[0])


def _band(ax):
    """Clips the omega panel ``ax`` to the physical band (plus a margin), its edges dotted."""
    lo, hi = BAND
    ax.set_ylim(lo - _MARGIN, hi + _MARGIN)
    ax.axhline(lo, color="0.6", lw=0.6, ls=":")
    ax.axhline(hi, color="0.6", lw=0.6, ls=":")


def _inside(dev):
    """``dev`` with the values outside the band (and their lines to the edge) left out."""
    lo, hi = BAND
    with np.errstate(invalid="ignore"):
        return np.where((dev >= lo) & (dev <= hi), dev, np.nan)


def _mark_outside(ax, t, dev, color, what):
    """Marks the values of ``dev`` (omega - nominal, rad/s) outside the band as triangles
    in the margin, their count in the legend (what the clipped panel does not show)."""
    lo, hi = BAND
    with np.errstate(invalid="ignore"):
        sides = ((dev > hi, hi + 0.5 * _MARGIN, "^", "above"), (dev < lo, lo - 0.5 * _MARGIN, "v", "below"))
    for v, edge, marker, where in sides:
        n = int(np.count_nonzero(v))
        if n:
            ax.plot(t[v], np.full(n, edge), marker, ms=4, color=color, ls="none",
                    label=f"{what} {where} the band: {n} blocks (clipped)")


def _order(results: dict):
    """Drawing order: the yardsticks (oracle, fixed) first, the default tracker last (on top)."""
    rank = lambda k: (0 if k == "oracle" else 1 if k == "fixed" else 3 if k == DEFAULT_TRACKER else 2)  # noqa: E731
    return sorted(results, key=rank)


def plot_runs(results: dict, path, title: str = ""):
    """u, eps, omega, the frequency error and temperature against time for one or more runs.

    results : {label: SimResult}. Envelopes (max |.| per block, log scale) of u and eps (V);
    the frequency the reference used and the true omega_r, as omega - nominal (rad/s),
    clipped to the physical band; omega_ref - omega_r (rad/s, symmetric-log scale); the
    chamber (°C). The oracle is drawn as a wide grey line underneath and the default
    tracker last, on top, so that neither hides the other; fault windows are shaded.
    """
    plt = _plt()
    fig, ax = plt.subplots(5, 1, figsize=(10, 13.5), sharex=True,
                           gridspec_kw=dict(height_ratios=[1, 1, 1, 1, 0.6]))
    first = next(iter(results.values()))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    color = {k: colors[i % len(colors)] for i, k in enumerate(results)}
    for label in _order(results):
        r = results[label]
        if label == "oracle":
            style = dict(color="0.6", lw=2.6, alpha=0.8, zorder=2)
        else:
            style = dict(color=color[label], lw=0.9 if label == DEFAULT_TRACKER else 1.1,
                         zorder=4 if label == DEFAULT_TRACKER else 3)
        ax[0].semilogy(r.t, np.maximum(np.abs(r.u_min), np.abs(r.u_max)), label=label, **style)
        ax[1].semilogy(r.t, np.maximum(np.abs(r.eps_min), np.abs(r.eps_max)), label=label, **style)
        ax[2].plot(r.t, r.omega_ref - OMEGA_NOMINAL, label=f"{label}: omega_ref", **style)
        ax[3].plot(r.t, r.omega_ref - r.omega_r, label=label, **style)
    ax[2].plot(first.t, first.omega_r - OMEGA_NOMINAL, "k--", lw=0.9, zorder=5, label="true omega_r")
    _band(ax[2])
    for label, r in results.items():
        _mark_outside(ax[2], r.t, r.omega_ref - OMEGA_NOMINAL, "0.5" if label == "oracle" else color[label],
                      f"{label}: omega_ref")
    ax[3].set_yscale("symlog", linthresh=0.01, linscale=0.5)
    ax[3].axhline(0.0, color="k", lw=0.6)
    ax[4].plot(first.t, first.temperature, "k", lw=1.2)
    ax[0].set_ylabel("max |u| per 10 ms (V)")
    ax[1].set_ylabel("max |eps| per 10 ms (V)")
    ax[2].set_ylabel(DEVIATION)
    ax[2].set_title(f"reference frequency, as its offset from the nominal {OMEGA_NOMINAL:.2f} rad/s "
                    "(dotted: the physical band)", fontsize=9, loc="left")
    _plain(ax[2])
    ax[3].set_ylabel("omega_ref - omega_r (rad/s)")
    ax[3].set_title("frequency error (symmetric log scale, linear within ±0.01 rad/s)", fontsize=9, loc="left")
    ax[4].set_ylabel("temperature (°C)")
    ax[4].set_xlabel("time (s)")
    faults = sorted({f for r in results.values() for f in r.config.faults}, key=lambda f: f.start_s)
    _shade_faults(list(ax), faults)
    for a in ax[:4]:
        a.legend(loc="upper left", fontsize=7.5, ncol=2)
        a.grid(alpha=0.3)
    ax[4].grid(alpha=0.3)
    return _save(plt, fig, path, title)


def plot_omega(result, path, title: str = ""):
    """The estimate omega_hat of the current theta, the frequency used and the true omega_r,
    as omega - nominal (rad/s) clipped to the physical band (what lies outside is marked at
    the edge), and the error omega_ref - omega_r (rad/s); fault windows shaded."""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True)
    r = result
    hat = r.omega_hat - OMEGA_NOMINAL
    ax[0].plot(r.t, _inside(hat), lw=0.7, alpha=0.6, color="C0", label="omega_hat of theta(t)")
    ax[0].plot(r.t, r.omega_ref - OMEGA_NOMINAL, lw=1.2, color="C1", label="omega_ref (used by the reference)")
    ax[0].plot(r.t, r.omega_r - OMEGA_NOMINAL, "k--", lw=0.9, label="true omega_r")
    _band(ax[0])
    _mark_outside(ax[0], r.t, hat, "C0", "omega_hat")
    ax[0].set_ylabel(DEVIATION)
    ax[0].set_title(f"offset from the nominal {OMEGA_NOMINAL:.2f} rad/s, clipped to the physical band (dotted)",
                    fontsize=9, loc="left")
    _plain(ax[0])
    ax[1].plot(r.t, r.omega_ref - r.omega_r, lw=1.0, color="C1")
    ax[1].axhline(0.0, color="k", lw=0.6)
    ax[1].set_ylabel("omega_ref - omega_r (rad/s)")
    _plain(ax[1])
    ax[1].set_xlabel("time (s)")
    _shade_faults(list(ax), sorted(r.config.faults, key=lambda f: f.start_s))
    ax[0].legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    for a in ax:
        a.grid(alpha=0.3)
    return _save(plt, fig, path, title)


def plot_faults(results: dict, path, title: str = ""):
    """One panel per fault kind: omega_ref - omega_r (rad/s) against time (s) for each
    {label: SimResult} in ``results[kind]``, the fault window shaded."""
    plt = _plt()
    kinds = list(results)
    fig, axes = plt.subplots(len(kinds), 1, figsize=(8, 1.9 * len(kinds)), sharex=True, squeeze=False)
    for ax, kind in zip(axes[:, 0], kinds):
        for label, res in results[kind].items():
            ax.plot(res.t, res.omega_ref - res.omega_r, lw=0.9, label=label)
        f = next(iter(results[kind].values())).config.faults[0]
        ax.axvspan(f.start_s, f.end_s if f.duration_s > 0 else f.start_s + 0.2, color="0.85", zorder=0)
        ax.set_ylim(-6, 6)
        ax.set_ylabel("rad/s")
        ax.set_title(f"{kind}: omega_ref - omega_r", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    return _save(plt, fig, path, title)


def plot_track(results, path, title: str = ""):
    """Read-outs of one or more trackers on a recording: omega_hat and omega_ref as
    omega - nominal (rad/s, clipped to the physical band, what lies outside marked at
    the edge), the model's damping ratio and its prediction error (V rms per read-out)
    against time (s). ``results``: a TrackResult or {label: TrackResult}."""
    plt = _plt()
    if not isinstance(results, dict):
        results = {results.tracker: results}
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for label, r in results.items():
        used = r.status == 0
        line, = ax[0].plot(r.t, r.omega_ref - OMEGA_NOMINAL, lw=1.4, label=f"{label}: omega_ref", zorder=3)
        ax[0].plot(r.t[used], r.omega_hat[used] - OMEGA_NOMINAL, ".", ms=1.5, alpha=0.4, color=line.get_color(),
                   label=f"{label}: omega_hat (used)")
        _mark_outside(ax[0], r.t, r.omega_hat - OMEGA_NOMINAL, line.get_color(), f"{label}: omega_hat")
        ax[1].semilogy(r.t, r.damping, lw=0.8, color=line.get_color(), label=label)
        ax[2].semilogy(r.t, np.maximum(r.error_rms, 1e-12), lw=0.8, color=line.get_color(), label=label)
    _band(ax[0])
    _plain(ax[0])
    ax[0].set_ylabel(DEVIATION)
    ax[0].set_title(f"offset from the nominal {OMEGA_NOMINAL:.2f} rad/s, clipped to the physical band (dotted)",
                    fontsize=9, loc="left")
    ax[0].legend(fontsize=7, markerscale=3)
    ax[1].set_ylabel("damping xi of the model")
    ax[1].legend(fontsize=7)
    ax[2].set_ylabel("prediction error (V rms)")
    ax[2].set_xlabel("time (s)")
    for a in ax:
        a.grid(alpha=0.3)
    return _save(plt, fig, path, title)
