"""Issue 25's figures, read as a reader would: the oracle beside the tracker, the
error scaled to the tracking phase with the start-up marked, no omega_hat line for a
loop that identifies nothing, frames read from the run's device, and the sweep's
figures with units, readable ticks and seeds as categories. Short runs (1-3 s)."""

import dataclasses

import numpy as np
import pytest

from resotrack import scenarios, sweep
from resotrack.device import Device
from resotrack.figures import STEPS, Frame, plot_omega, plot_runs, plot_track
from resotrack.simulation import Fault, TrackerSettings, simulate
from test_promises import drawn  # noqa: F401  (the figures as they are saved)

FROM_S = 1.0  # the error counts from here in these short runs


@pytest.fixture(scope="module")
def runs():
    cfg = scenarios.make_config("nominal", duration_s=3.0, tracker="pll", omega_err_from_s=FROM_S)
    return {"oracle": simulate(dataclasses.replace(cfg, mode="oracle"), progress=False),
            # the fixed loop off its resonance by a 5 rad/s step at 1.5 s: an error off pll's scale
            "fixed": simulate(dataclasses.replace(cfg, mode="fixed", faults=(Fault("freq-step", 1.5, 0),)),
                              progress=False),
            "pll": simulate(cfg, progress=False)}


def _labels(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_the_error_panel_is_scaled_to_the_tracking_phase_and_marks_the_start_up(drawn, runs, tmp_path):
    r = runs["pll"]
    plot_omega(r, tmp_path / "o.png")
    (fig,) = drawn
    ax = fig.axes[1]
    e = r.omega_ref - r.omega_r
    tracking = np.abs(e[r.t >= FROM_S]).max()
    lo, hi = ax.get_ylim()
    assert hi == pytest.approx(1.05 * 1.3 * tracking) and lo == pytest.approx(-hi)
    assert np.abs(e[r.t < FROM_S]).max() > hi  # the start-up spike does not set the scale ...
    assert any("below the panel" in s or "above the panel" in s for s in _labels(ax))  # ... it is marked
    assert any(s.startswith(f"start-up (t < {FROM_S:g} s") for s in _labels(ax))
    assert [p for p in ax.patches if p.get_hatch() == "//"]


def test_no_omega_hat_line_for_a_loop_that_identifies_nothing_and_pll_s_named(drawn, runs, tmp_path):
    plot_omega(runs["oracle"], tmp_path / "oracle.png")
    plot_omega(runs["pll"], tmp_path / "pll.png")
    cfg = scenarios.make_config("nominal", duration_s=1.0, tracker="paper")
    plot_omega(simulate(cfg, progress=False), tmp_path / "paper.png")
    oracle, pll, paper = (f.axes[0] for f in drawn)
    assert not any(s.startswith("omega_hat") for s in _labels(oracle))
    assert "no omega_hat: the oracle loop identifies nothing" in _labels(oracle)
    assert "omega_hat: where the phase reading points" in _labels(pll)
    assert "omega_hat of theta(t)" in _labels(paper)
    assert any(s.endswith(": exactly 0") for s in _labels(drawn[0].axes[1]))  # the oracle's error


def test_thermal_figure_shows_the_oracle_on_top_and_the_best_trackers_error_linear(drawn, runs, tmp_path):
    plot_runs(runs, tmp_path / "r.png")
    (fig,) = drawn
    u, _, omega, log_err, lin_err, _ = fig.axes
    z = {ln.get_label(): ln.get_zorder() for ln in u.get_lines()}
    assert z["oracle"] > z["pll"]  # dashed on top: pll shows through the gaps
    assert u.get_lines()[0].get_linestyle() == "--"
    peak = {k: np.abs((r.omega_ref - r.omega_r)[r.t >= FROM_S]).max() for k, r in runs.items()}
    assert peak["oracle"] == 0 and 0 < peak["pll"] < peak["fixed"]
    assert lin_err.get_ylim()[1] == pytest.approx(1.05 * 1.3 * peak["pll"])
    assert "scaled to pll's tracking phase" in lin_err.get_title(loc="left")
    assert any(s.startswith("fixed: off this scale") for s in _labels(lin_err))
    assert any(s.startswith("oracle: exactly 0") for s in _labels(log_err))
    refs = [ln for ln in omega.get_lines() if ln.get_label().endswith(": omega_ref")]
    assert refs and all(ln.get_drawstyle() == STEPS["drawstyle"] for ln in refs)


def test_the_frame_is_read_from_the_device(drawn, tmp_path):
    dev = Device.paper(resonance=72810.0)
    cfg = scenarios.make_config("nominal", duration_s=0.5, mode="oracle", device=dev)
    plot_omega(simulate(cfg, progress=False), tmp_path / "o.png")
    (fig,) = drawn
    ax = fig.axes[0]
    window = TrackerSettings.preset(scenarios.DEFAULT_TRACKER, dev)
    f = Frame.of(cfg)
    assert f.nominal == 72810.0 and f.band == (window.omega_min - 72810.0, window.omega_max - 72810.0)
    assert ax.get_ylabel() == "omega - 72810.00 (rad/s)"
    assert ax.get_ylim() == pytest.approx((f.band[0] - f.margin, f.band[1] + f.margin))


def test_a_phase_lock_on_a_recording_is_named_not_drawn_empty(drawn, tmp_path):
    import resotrack

    cfg = scenarios.make_config("nominal", duration_s=1.0, tracker="pll")
    rec = tmp_path / "rec.npz"
    simulate(cfg, progress=False, record=rec)
    with np.load(rec) as z:
        res = resotrack.track(z["u"], z["x"], tracker="pll", ts=float(z["ts"]), replay=True)
    plot_track(res, tmp_path / "t.png", device=Device.paper(resonance=72810.0))
    (fig,) = drawn
    assert fig.axes[0].get_ylabel() == "omega - 72810.00 (rad/s)"
    for ax in fig.axes[1:]:
        assert _labels(ax) == ["pll: identifies no model (phase lock)"]


def _rows():
    """Sweep rows as results.parquet holds them (no simulation): 2 trackers, 3 seeds, 4 resonances."""
    rows = []
    rng = np.random.default_rng(0)
    for tracker in ("robust", "pll"):
        for seed in (0, 1, 2):
            for w in 72788.728864 + np.array([1.3, 9.7, 22.1, 31.4]):
                rows.append(dict(key=f"{tracker}{seed}{w}", mode="adaptive", tracker=tracker, seed=seed,
                                 resonance=float(w), u_peak=0.2 + 0.01 * rng.random(), eps_peak=0.01,
                                 omega_err_peak=None, omega_err_rms=None))
    return rows


def _overlap(a, b):
    return not (a.x1 <= b.x0 or b.x1 <= a.x0)


def test_sweep_figures_carry_units_readable_ticks_and_seed_categories(drawn, tmp_path):
    sweep.plot_sweep(_rows(), ["seed", "resonance"], tmp_path)
    hist, by_seed, by_res = drawn
    for fig in drawn:
        for ax in fig.axes:
            assert ax.get_ylabel()
            assert ax.get_xlabel().endswith(")") and ax.get_ylabel() != ""
    for ax in hist.axes:
        assert any(u in ax.get_xlabel() for u in ("(V)", "(rad/s)"))
    widths = {round(b.get_width(), 12) for b in hist.axes[0].patches}
    assert len(widths) == 1  # one set of bins for both trackers: their bars compare
    for ax in by_seed.axes + by_res.axes:
        assert any(u in ax.get_ylabel() for u in ("(V)", "(rad/s)"))
    ax = by_seed.axes[2]
    assert list(ax.get_xticks()) == [0, 1, 2] and [t.get_text() for t in ax.get_xticklabels()] == ["0", "1", "2"]
    assert "category" in ax.get_xlabel()
    ax = by_res.axes[2]
    assert ax.get_xlabel() == "resonance - 72788.73 (rad/s)"
    fig = by_res
    r = fig.canvas.get_renderer()
    boxes = [t.get_window_extent(r) for t in ax.get_xticklabels() if t.get_text() and t.get_visible()]
    assert len(boxes) >= 3 and not any(_overlap(a, b) for a, b in zip(boxes, boxes[1:]))
    assert any("no value in any run" in t.get_text() for t in by_res.axes[2].texts)


def test_traces_without_their_settings_are_drawn(drawn, runs, tmp_path):
    """evaluate keeps traces without their SimConfig: the paper's frame, the stuck
    omega_hat of the oracle left out, the error still scaled to the bench's window."""
    from types import SimpleNamespace

    for name in ("oracle", "pll"):
        r = runs[name]
        plot_omega(SimpleNamespace(**{k: getattr(r, k) for k in r.TRACES}), tmp_path / f"{name}.png")
    oracle, pll = drawn
    assert "no omega_hat: it never moved (nothing identified)" in _labels(oracle.axes[0])
    assert "omega_hat (read-out)" in _labels(pll.axes[0])
    assert oracle.axes[0].get_ylabel() == Frame().label
