"""Figures of runs, drawn with matplotlib's Agg backend (no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_runs(results: dict, path, title: str = ""):
    """u, eps, omega and temperature against time for one or more runs.

    results : {label: SimResult}. Envelopes (min/max per block) of u and eps (V);
    the frequency the reference used and the true omega_r (rad/s); the chamber (°C).
    """
    plt = _plt()
    fig, ax = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    first = next(iter(results.values()))
    for label, r in results.items():
        ax[0].fill_between(r.t, r.u_min, r.u_max, alpha=0.45, label=label, step="post")
        ax[1].fill_between(r.t, r.eps_min, r.eps_max, alpha=0.45, label=label, step="post")
        ax[2].plot(r.t, r.omega_ref, lw=1.2, label=f"{label}: omega_ref")
    ax[2].plot(first.t, first.omega_r, "k--", lw=1.0, label="true omega_r")
    ax[3].plot(first.t, first.temperature, "k", lw=1.2)
    ax[0].set_ylabel("u (V)")
    ax[1].set_ylabel("eps = x_ref - x (V)")
    ax[2].set_ylabel("frequency (rad/s)")
    ax[3].set_ylabel("temperature (°C)")
    ax[3].set_xlabel("time (s)")
    for a in ax[:3]:
        a.legend(loc="upper left", fontsize=8)
        a.grid(alpha=0.3)
    ax[3].grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_fig2(path, controller=None, plant=None):
    """The paper's Fig. 2: |G(e^{jwTs})| and |K(e^{jwTs})| in dB against w (rad/s)."""
    from scipy import signal

    from .controller import shipped
    from .plant import NOMINAL, TS

    plt = _plt()
    k = controller or shipped()
    g = plant or NOMINAL
    b, f = g.transfer_function(TS)
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    for a, w in ((ax[0], np.logspace(2, np.log10(np.pi / TS), 4000)), (ax[1], np.linspace(72700, 72880, 4001))):
        _, hg = signal.freqz(np.r_[0, b], np.r_[1, f], worN=w * TS)
        hk = k.frequency_response(w)
        a.plot(w, 20 * np.log10(np.abs(hg)), "b", label="|G_x| (nominal model)")
        a.plot(w, 20 * np.log10(np.abs(hk)), "r", label="|K_x|")
        a.set_xlabel("frequency (rad/s)")
        a.set_ylabel("magnitude (dB)")
        a.grid(alpha=0.3, which="both")
    ax[0].set_xscale("log")
    ax[1].axvspan(72748, 72828, color="0.9", label="omega_r range (-10..70 °C)")
    ax[0].legend()
    ax[1].legend(fontsize=8)
    ax[0].set_title("Fig. 2: |G_x| and |K_x|")
    ax[1].set_title("around the resonance")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
