"""Figures of runs, drawn with matplotlib's Agg backend (no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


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


def plot_runs(results: dict, path, title: str = ""):
    """u, eps, omega and temperature against time for one or more runs.

    results : {label: SimResult}. Envelopes (max |.| per block, log scale) of u and eps (V);
    the frequency the reference used and the true omega_r (rad/s); the chamber (°C).
    """
    plt = _plt()
    fig, ax = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    first = next(iter(results.values()))
    for label, r in results.items():
        ax[0].semilogy(r.t, np.maximum(np.abs(r.u_min), np.abs(r.u_max)), lw=1.0, label=label)
        ax[1].semilogy(r.t, np.maximum(np.abs(r.eps_min), np.abs(r.eps_max)), lw=1.0, label=label)
        ax[2].plot(r.t, r.omega_ref, lw=1.2, label=f"{label}: omega_ref")
    ax[2].plot(first.t, first.omega_r, "k--", lw=1.0, label="true omega_r")
    ax[3].plot(first.t, first.temperature, "k", lw=1.2)
    ax[0].set_ylabel("max |u| per 10 ms (V)")
    ax[1].set_ylabel("max |eps| per 10 ms (V)")
    ax[2].set_ylabel("frequency (rad/s)")
    ax[3].set_ylabel("temperature (°C)")
    ax[3].set_xlabel("time (s)")
    for a in ax[:3]:
        a.legend(loc="upper left", fontsize=8)
        a.grid(alpha=0.3)
    ax[3].grid(alpha=0.3)
    return _save(plt, fig, path, title)


def plot_omega(result, path, title: str = ""):
    """The estimate omega_hat of the current theta, the frequency used and the true omega_r (rad/s)."""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    r = result
    ax[0].plot(r.t, r.omega_hat, lw=0.8, alpha=0.7, label="omega_hat of theta(t)")
    ax[0].plot(r.t, r.omega_ref, lw=1.5, label="omega_ref (used by the reference)")
    ax[0].plot(r.t, r.omega_r, "k--", lw=1.0, label="true omega_r")
    ax[0].set_ylabel("rad/s")
    ax[0].legend(fontsize=8)
    ax[0].grid(alpha=0.3)
    ax[1].plot(r.t, r.omega_ref - r.omega_r, lw=1.0)
    ax[1].set_ylabel("omega_ref - omega_r (rad/s)")
    ax[1].set_xlabel("time (s)")
    ax[1].grid(alpha=0.3)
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
    """Read-outs of one or more trackers on a recording: omega_hat and omega_ref
    (rad/s), the model's damping ratio and its prediction error (V rms per read-out)
    against time (s). ``results``: a TrackResult or {label: TrackResult}."""
    plt = _plt()
    if not isinstance(results, dict):
        results = {results.tracker: results}
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for label, r in results.items():
        used = r.status == 0
        line, = ax[0].plot(r.t, r.omega_ref, lw=1.4, label=f"{label}: omega_ref")
        ax[0].plot(r.t[used], r.omega_hat[used], ".", ms=1.5, alpha=0.4, color=line.get_color(),
                   label=f"{label}: omega_hat (used)")
        ax[1].semilogy(r.t, r.damping, lw=0.8, color=line.get_color(), label=label)
        ax[2].semilogy(r.t, np.maximum(r.error_rms, 1e-12), lw=0.8, color=line.get_color(), label=label)
    ax[0].set_ylabel("rad/s")
    ax[0].legend(fontsize=7, markerscale=6)
    ax[1].set_ylabel("damping xi of the model")
    ax[1].legend(fontsize=7)
    ax[2].set_ylabel("prediction error (V rms)")
    ax[2].set_xlabel("time (s)")
    for a in ax:
        a.grid(alpha=0.3)
    return _save(plt, fig, path, title)
