"""Issue 16: every place where the CLI or the API broke its promise (one-line error
naming the field, exit 2, state unchanged, strict JSON), one table row per case,
in the style of test_bad_input.py."""

import copy
import dataclasses
import json
import pickle
import subprocess
import sys
from importlib.metadata import version

import numpy as np
import pytest

import resotrack
from resotrack import _core, scenarios
from resotrack.cli import main
from resotrack.controller import shipped
from resotrack.jsonout import dumps, strict
from resotrack.plant import NOMINAL
from resotrack.recording import write_npz
from resotrack.simulation import Fault, SimConfig, simulate
from resotrack.thermal import ProfileWarning, constant
from resotrack.device import Device


def cli(capsys, *args):
    """(exit status, stdout, stderr) of the resotrack command run in-process."""
    try:
        code = main([str(a) for a in args])
    except SystemExit as e:  # argparse's own errors
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def strict_loads(text):
    """json.loads that refuses NaN and Infinity, as JSON.parse does."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def one_line_error(code, err, needle):
    # (argparse's own refusals print the usage before their one error line)
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert code == 2, err
    assert len(lines) == 1, err
    assert needle in lines[0], err
    assert "Traceback" not in err


# ------------------------------------------------------------------ CLI: refused


@pytest.mark.parametrize(
    "args, needle",
    [
        (["simulate", "--fault", "dropout:100:2", "--duration", "5"], "dropout starts at 100 s"),
        (["simulate", "--no-adapt", "--tracker", "paper"], "--tracker paper: has no effect with --no-adapt"),
        (["simulate", "--oracle", "--tracker", "robust"], "--tracker robust: has no effect with --oracle"),
        (["simulate", "--noise-floor", "100"], "--noise-floor: must be finite and in [0, 1] V rms"),
        (["run", "--noise-floor", "2"], "--noise-floor: must be finite and in [0, 1] V rms"),
        (["evaluate", "--floors", "0,5"], "--floors: each must be finite and in [0, 1] V rms"),
        (["simulate", "--u-limit", "-3"], "--u-limit: must be finite and > 0, got '-3'"),
        (["simulate", "--u-limit", "0"], "--u-limit: must be finite and > 0, got '0'"),
        (["simulate", "--duration", "0"], "--duration: must be finite and > 0, got '0'"),
        (["evaluate", "--profiles", "hot-cycle"], "unknown profile 'hot-cycle' (known: full-cycle, slow-cycle, range-ends"),
        (["evaluate", "--duration", "20"], "--duration: must be more than 30 s"),
    ],
)
def test_conflicting_or_absurd_options_are_refused_in_one_line(capsys, tmp_path, monkeypatch, args, needle):
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(capsys, *args)
    one_line_error(code, err, needle)
    assert list(tmp_path.iterdir()) == []  # nothing ran, nothing written


def test_the_u_limit_messages_state_one_bound(capsys):
    msgs = []
    for v in ("-3", "0", "nan"):
        code, _, err = cli(capsys, "simulate", "--u-limit", v)
        assert code == 2
        msgs.append(err.split("--u-limit: ")[1].split(", got")[0])
    assert set(msgs) == {"must be finite and > 0"}


# ------------------------------------------------------------- CLI: output paths


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A working directory, and a folder outside it."""
    (tmp_path / "work").mkdir()
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "rec.npz").write_bytes(b"")
    write_npz(tmp_path / "rec.npz", np.zeros(100), np.zeros(100))
    monkeypatch.chdir(tmp_path / "work")
    return tmp_path


OUTSIDE = "{tmp}/elsewhere/missing/deeper"


@pytest.mark.parametrize(
    "args, flag",
    [
        (["simulate", "--duration", "1", "--json", OUTSIDE + "/x.json"], "--json"),
        (["simulate", "--duration", "1", "--npz", OUTSIDE + "/x.npz"], "--npz"),
        (["simulate", "--duration", "1", "--record", OUTSIDE + "/x.npz"], "--record"),
        (["simulate", "--duration", "1", "--figures", OUTSIDE], "--figures"),
        (["run", "--duration", "1", "--out", OUTSIDE], "--out"),
        (["evaluate", "--duration", "31", "--out", OUTSIDE], "--out"),
        (["track", "{tmp}/rec.npz", "--json", OUTSIDE + "/x.json"], "--json"),
        (["track", "{tmp}/rec.npz", "--out", OUTSIDE], "--out"),
        (["track", "{tmp}/rec.npz", "--figures", OUTSIDE], "--figures"),
        (["fig2", "--out", OUTSIDE + "/fig.png"], "--out"),
    ],
)
def test_no_folder_is_created_outside_the_working_directory(capsys, work, args, flag):
    code, _, err = cli(capsys, *(a.format(tmp=work) for a in args))
    one_line_error(code, err, f"{flag}: the folder")
    assert "does not exist" in err and "working directory" in err
    assert list((work / "elsewhere").iterdir()) == []
    assert list((work / "work").iterdir()) == []


@pytest.mark.parametrize(
    "args, needle",
    [
        (["simulate", "--duration", "1", "--npz", "."], "--npz: . is a folder"),
        (["simulate", "--duration", "1", "--npz", "traces"], "--npz: the file name must end in .npz"),
        (["simulate", "--duration", "1", "--record", "rec.txt"], "--record: the file name must end in .npz"),
        (["simulate", "--duration", "1", "--json", "."], "--json: . is a folder"),
    ],
)
def test_file_outputs_refuse_folders_and_renamed_files(capsys, work, args, needle):
    code, _, err = cli(capsys, *args)
    one_line_error(code, err, needle)
    assert list((work / "work").iterdir()) == []


def test_folders_are_created_inside_the_working_directory_and_as_the_named_out_folder(capsys, work):
    assert cli(capsys, "simulate", "--duration", "1", "--quiet", "--json", "a/b/r.json", "--npz", "c/t.npz")[0] == 0
    assert strict_loads((work / "work" / "a" / "b" / "r.json").read_text())["samples"] == 62500
    assert (work / "work" / "c" / "t.npz").is_file()
    # outside the working directory, the folder --figures names is made when its parent exists
    assert cli(capsys, "simulate", "--oracle", "--duration", "1", "--quiet", "--figures", work / "elsewhere" / "figs")[0] == 0
    assert (work / "elsewhere" / "figs" / "oracle.png").is_file()
    assert cli(capsys, "fig2", "--out", "missing/dir/fig.png")[0] == 0
    assert (work / "work" / "missing" / "dir" / "fig.png").stat().st_size > 10_000


# ------------------------------------------------------------ CLI: warnings, JSON


def test_a_profile_outside_the_model_range_is_warned_about(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    p = tmp_path / "hot.csv"
    p.write_text("time_s,temperature_c\n0,200\n10,200\n")
    code, _, err = cli(capsys, "simulate", "--profile", p, "--duration", "0.5", "--quiet")
    assert code == 0
    assert "warning" in err and "200..200 °C leaves the range -10..70 °C" in err
    with pytest.warns(ProfileWarning, match="leaves the range"):  # and so does the API
        simulate(SimConfig(profile=constant(200.0, 0.05)), progress=False)


def test_a_fault_that_outlasts_the_run_is_warned_about(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli(capsys, "simulate", "--duration", "2", "--fault", "dropout:1.5:2", "--quiet")
    assert code == 0 and "ends at 3.5 s, after the run (2 s)" in err


@pytest.mark.parametrize(
    "duration, nulls, window",
    [("30", ("omega_err_peak", "omega_err_rms"), "omega_err_from_s = 30 s"),
     ("3", ("u_peak", "eps_peak", "omega_err_peak", "omega_err_rms"), "peaks_from_s = 4 s")],
)
def test_metrics_over_an_empty_window_are_null_with_a_note(capsys, tmp_path, monkeypatch, duration, nulls, window):
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(capsys, "simulate", "--duration", duration, "--json", "r.json", "--npz", "t.npz", "--quiet")
    assert code == 0 and window in err
    d = strict_loads((tmp_path / "r.json").read_text())
    for k in nulls:
        assert d[k] is None, k
    assert any(window in n for n in d["notes"])
    assert strict_loads(str(np.load(tmp_path / "t.npz")["metrics"]))["omega_err_rms"] is None


def test_strict_json_turns_every_non_finite_number_into_null_with_a_note():
    obj = {"a": float("nan"), "b": [1.0, np.float32("inf"), {"c": -np.inf, "d": np.int64(3)}],
           "e": np.array([0.5, np.nan]), "f": None, "g": np.bool_(True), "notes": ["kept"]}
    d = strict_loads(dumps(obj))
    assert d["a"] is None and d["b"][1] is None and d["b"][2]["c"] is None and d["b"][2]["d"] == 3
    assert d["e"] == [0.5, None] and d["f"] is None and d["g"] is True
    assert d["notes"][0] == "kept" and "a is NaN" in d["notes"][1]
    assert "c is -Inf" in d["b"][2]["notes"][0]
    assert strict({"x": 1.5}) == {"x": 1.5}


# ------------------------------------------------------ version, default tracker


def test_version_and_python_dash_m():
    for cmd in ([sys.executable, "-m", "resotrack", "--version"], [sys.executable, "-m", "resotrack.cli", "--version"]):
        p = subprocess.run(cmd, capture_output=True, text=True)
        assert p.returncode == 0 and p.stdout.strip() == f"resotrack {version('resotrack')}", p
    assert resotrack.__version__ == version("resotrack")
    p = subprocess.run([sys.executable, "-m", "resotrack", "simulate", "--duration", "-1"], capture_output=True, text=True)
    assert p.returncode == 2 and "--duration" in p.stderr


def test_one_default_tracker_everywhere():
    from resotrack.cli import _parser

    default = _core.DEFAULT_TRACKER
    assert SimConfig().tracker == scenarios.TRACKERS[default]
    assert scenarios.make_config().tracker == scenarios.TRACKERS[default]
    # track's default is the recording's own loop's tracker (a replay), else tracking.FOREIGN_DEFAULT:
    # resolved in tracking.prepare_file (tests/test_foreign.py)
    assert _parser().parse_args(["track", "f.npz"]).tracker is None
    assert _parser().parse_args(["simulate"]).tracker is None  # resolved to the default in _simulate


# ------------------------------------------------------------------------ API


def est_state(e):
    return (e.theta.tobytes(), e.covariance.tobytes(), e.last_error, e.rejected, e.held, e.clipped)


THETA = np.asarray(NOMINAL.theta())


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: resotrack.RpeOe(THETA.reshape(2, 3)), "theta0"),
        (lambda: _core.RpeOe(THETA.reshape(2, 3)), "theta0"),
        (lambda: _core.RpeOe("abcdef"), "theta0"),
        (lambda: _core.RpeOe(THETA + 0j), "theta0"),
        (lambda: _core.RpeOe(None), "theta0"),
        (lambda: resotrack.RpeOe(THETA, prefilter=[(1, 0, 0, -3, 3)]), "prefilter"),
        (lambda: resotrack.RpeOe(THETA, prefilter=[(1, 0, 0, 0, 1.0)]), "prefilter"),   # on the circle
        (lambda: resotrack.RpeOe(THETA, drift_f=-1), "drift_f"),                         # with forgetting
        (lambda: resotrack.RpeOe(THETA, noise_variance=0.0), "noise_variance"),
        (lambda: resotrack.RpeOe(THETA, method="kalman", forgetting_factor=2.0), "forgetting_factor"),
        (lambda: resotrack.RpeOe(THETA, stability_radius=1.5), "stability_radius"),      # stability_guard='reject'
        (lambda: resotrack.RpeOe(THETA, scale_time=0.5), "scale_time"),                  # no outlier gate
        (lambda: resotrack.Rbs(seed=-1), "seed"),
        (lambda: resotrack.Rbs(seed=2**64), "seed"),
        (lambda: resotrack.Rbs(seed="a"), "seed"),
        (lambda: resotrack.Rbs(seed=1.5), "seed"),
        (lambda: _core.Controller([1.0], [1.0] + [0.0] * 9), "maximum controller order 8"),
        (lambda: resotrack.Controller([1.0], [1.0] + [0.0] * 9), "maximum controller order 8"),
        (lambda: _core.Controller.from_ss(np.eye(9).tolist(), [0.0] * 9, [0.0] * 9, 0.0), "maximum controller order 8"),
        (lambda: resotrack.Controller.from_ss(np.eye(9) * 0.5, np.ones(9), np.ones(9), 0.0), "maximum controller order 8"),
        (lambda: _core.Controller([0.1 + 1j], [1.0]), "num"),
        (lambda: _core.Controller(np.array([0.1]), np.array([1.0, 0.5j])), "den"),
        (lambda: resotrack.resonance_frequency(np.r_[THETA[:3], -3.0, 3.0, -0.9], _core.TS), "theta"),
    ],
)
def test_constructors_and_functions_refuse_naming_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


@pytest.fixture
def warm():
    rng = np.random.default_rng(1)
    e = resotrack.RpeOe(THETA)
    e.run(rng.standard_normal(300), 0.01 * rng.standard_normal(300))
    return e


@pytest.mark.parametrize(
    "u, x, field",
    [
        (np.array([0.1]), 0.2, "u_prev"),
        (0.1, np.array([0.2]), "x"),
        (np.zeros(()), 0.2, "u_prev"),           # a 0-d array is an array too
        (1j, 0.0, "u_prev"),
        (0.0, np.complex64(1.0), "x"),
        (np.complex128(1.0), 0.0, "u_prev"),
        ("0.1", 0.0, "u_prev"),
        (0.0, None, "x"),
    ],
)
def test_step_refuses_what_is_not_one_real_number_and_changes_nothing(warm, u, x, field):
    before = est_state(warm)
    for call in (warm.step, warm.step_hold):
        with pytest.raises(ValueError, match=rf"^{field}\b"):
            call(u, x)
        assert est_state(warm) == before
    t = scenarios.ROBUST.build(Device.paper())
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        t.step(u, x)
    assert t.samples == 0


def test_step_still_takes_numpy_and_python_real_scalars(warm):
    a, b = warm.copy(), warm.copy()
    assert a.step(np.float32(0.25), np.int64(0)) == b.step(0.25, 0.0)
    assert a.step(True, np.float64(0.5)) == b.step(1.0, 0.5)


def test_complex_arrays_are_refused_not_cast(warm):
    before = est_state(warm)
    for u, x, field in [(np.zeros(3) + 0j, np.zeros(3), "u"), (np.zeros(3), np.zeros(3, np.complex64), "x"),
                        ([1j, 0, 0], np.zeros(3), "u")]:
        with pytest.raises(ValueError, match=rf"^{field}\b"):
            warm.run(u, x)
    assert est_state(warm) == before
    k = resotrack.Controller([0.1, 0.2], [1.0, -0.5])
    with pytest.raises(ValueError, match=r"^e\b"):
        k.run(np.ones(3) * 1j)
    with pytest.raises(ValueError, match=r"^e\b"):
        k.step(np.array([1.0]))


def test_rbs_refuses_a_negative_count_and_keeps_its_sequence():
    r, ref = resotrack.Rbs(0.02, 4), resotrack.Rbs(0.02, 4)
    r.take(7), ref.take(7)
    for bad in (-1, 1.5, "3", None):
        with pytest.raises(ValueError, match=r"^n\b"):
            r.take(bad)
    assert np.array_equal(r.take(100), ref.take(100))
    assert np.array_equal(resotrack.Rbs(seed=np.uint64(2**63)).take(5), resotrack.Rbs(seed=2**63).take(5))


def test_resonance_frequency_of_a_batch_is_nan_where_unstable():
    unstable = np.r_[THETA[:3], np.real(np.poly([1.01 * np.exp(0.1j), 1.01 * np.exp(-0.1j), 0.5]))[1:]]
    w = resotrack.resonance_frequency(np.vstack([THETA, unstable, THETA]), _core.TS)
    assert np.isnan(w[1])
    assert w[0] == w[2] == resotrack.resonance_frequency(THETA, _core.TS)
    with pytest.raises(ValueError, match="^theta: F"):
        resotrack.resonance_frequency(unstable, _core.TS)
    assert not resotrack.is_stable(unstable)


# --------------------------------------------------------------------- pickle


def _estimators():
    rng = np.random.default_rng(3)
    b, f = NOMINAL.theta()[:3], NOMINAL.theta()[3:]
    kw = scenarios.ROBUST.estimator_kwargs()
    return {
        "paper": resotrack.RpeOe(THETA),
        "core": _core.RpeOe(THETA),
        "nb=2": _core.RpeOe(np.r_[b[:2], f], nb=2),
        "robust": resotrack.RpeOe(THETA, **kw),
        "project": resotrack.RpeOe(THETA, stability_guard="project", stability_radius=0.9999, max_trace=1e3,
                                   max_step=0.01, a_posteriori=True),
    }, rng


@pytest.mark.parametrize("name", ["paper", "core", "nb=2", "robust", "project"])
@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_restored_estimator_continues_bit_for_bit(name, how):
    ests, rng = _estimators()
    e = ests[name]
    u, x = rng.standard_normal(2000), 0.02 * rng.standard_normal(2000)
    e.run(u[:1000], x[:1000])
    e.step_hold(0.3, 0.01)
    r = pickle.loads(pickle.dumps(e)) if how == "pickle" else copy.deepcopy(e)
    assert type(r) is type(e)
    assert est_state(r) == est_state(e) and r.theta0.tobytes() == e.theta0.tobytes()
    assert r.n == e.n and r.forgetting_factor == e.forgetting_factor and r.unstable == e.unstable
    assert r.run(u[1000:], x[1000:]).tobytes() == e.run(u[1000:], x[1000:]).tobytes()
    assert r.step(0.1, 0.2) == e.step(0.1, 0.2)
    assert est_state(r) == est_state(e)


def test_controllers_and_rbs_pickle_and_continue_bit_for_bit():
    rng = np.random.default_rng(5)
    e = rng.standard_normal(500)
    for k in (resotrack.Controller([0.1, 0.2], [1.0, -0.5], dt=2e-5), shipped().core(),
              resotrack.Controller.from_ss(*[np.asarray(v) for v in (shipped().A, shipped().B, shipped().C)],
                                           shipped().D)):
        k.run(e[:250])
        for r in (pickle.loads(pickle.dumps(k)), copy.deepcopy(k), k.copy()):
            assert type(r) is type(k) and r.order == k.order
            assert getattr(r, "dt", None) == getattr(k, "dt", None)
            assert r.run(e[250:]).tobytes() == k.copy().run(e[250:]).tobytes()
    s = resotrack.Rbs(0.03, 9)
    s.take(1234)
    for r in (pickle.loads(pickle.dumps(s)), copy.deepcopy(s), s.copy()):
        assert r.take(5000).tobytes() == s.copy().take(5000).tobytes()


@pytest.mark.parametrize("bad", [b"", b"\x00" * 7, b"\x06" + b"\x00" * 15, "text", None])
def test_a_bad_state_is_refused_and_changes_nothing(warm, bad):
    before = est_state(warm)
    with pytest.raises(ValueError, match="^state"):
        warm.__setstate__(bad)
    assert est_state(warm) == before
    k = resotrack.Controller([0.1, 0.2], [1.0, -0.5])
    good = k.__getstate__()
    with pytest.raises(ValueError, match="^state"):
        k.__setstate__(good[:-8])
    with pytest.raises(ValueError, match="^state"):
        resotrack.Rbs().__setstate__(good)  # another type's snapshot
    # a truncated estimator snapshot
    with pytest.raises(ValueError, match="^state"):
        warm.__setstate__(warm.__getstate__()[:-8])
    assert est_state(warm) == before


def test_a_fault_after_the_run_is_refused_by_the_api_too():
    with pytest.raises(ValueError, match="faults: dropout starts at 100 s"):
        SimConfig(profile=constant(30.0, 5.0), faults=(Fault("dropout", 100.0, 2.0),))


# -------------------------------------------------------------------- figures


@pytest.fixture
def drawn(monkeypatch):
    """The figures the project draws, kept (not closed) as they are saved."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    figs = []
    real = Figure.savefig

    def keep(self, *a, **k):
        figs.append(self)
        self.canvas.draw()  # resolves tick labels and offset texts
        return real(self, *a, **k)

    monkeypatch.setattr(Figure, "savefig", keep)
    import matplotlib.pyplot as plt

    monkeypatch.setattr(plt, "close", lambda *a, **k: None)
    return figs


def _no_offset_text(ax):
    return ax.yaxis.get_offset_text().get_text() == "" and ax.xaxis.get_offset_text().get_text() == ""


def test_omega_panels_are_clipped_to_the_band_in_rad_s_with_faults_shaded(drawn, tmp_path):
    from resotrack.figures import BAND, plot_omega, plot_runs

    cfg = scenarios.make_config("nominal", duration_s=1.0, tracker="paper", faults=(Fault("dropout", 0.4, 0.2),))
    res = simulate(cfg, progress=False)
    res.omega_hat[10:15] = 2e5  # read-out spikes far outside the band
    plot_omega(res, tmp_path / "o.png", title="paper")
    plot_runs({"oracle": simulate(dataclasses.replace(cfg, mode="oracle"), progress=False), "paper": res},
              tmp_path / "r.png")
    fo, fr = drawn
    top = fo.axes[0]
    lo, hi = top.get_ylim()
    assert BAND[0] - 30 < lo < BAND[0] and BAND[1] < hi < BAND[1] + 30
    assert "rad/s" in top.get_ylabel() and "72788.73" in top.get_ylabel()
    assert any("above the band: 5 blocks (clipped)" in t.get_text() for t in top.get_legend().get_texts())
    assert all(_no_offset_text(a) for a in fo.axes + fr.axes)
    assert any("fault window" in t.get_text() for t in top.get_legend().get_texts())
    spans = [p for p in top.patches if p.get_facecolor()[:3] == pytest.approx((0.85, 0.85, 0.85))]
    assert spans, "the fault window is shaded"
    # the default tracker is never hidden: the oracle is drawn first, underneath
    labels = [ln.get_label() for ln in fr.axes[0].get_lines()]
    assert labels[0] == "oracle"
    assert "omega_ref - omega_r" in fr.axes[3].get_ylabel()


def test_fig2_resolves_the_resonance_peak_and_labels_both_panels(drawn, tmp_path):
    from resotrack.design import plot_fig2
    from resotrack.plant import OMEGA_R_NOMINAL
    from resotrack.verification import plant_response

    plot_fig2(tmp_path / "fig2.png")
    (fig,) = drawn
    left, right = fig.axes
    assert left.get_ylabel() and right.get_ylabel() and fig._suptitle is not None
    assert _no_offset_text(right)
    w = OMEGA_R_NOMINAL + np.linspace(-1, 1, 20001)
    true_peak = float(np.max(20 * np.log10(np.abs(plant_response(OMEGA_R_NOMINAL, w)))))
    assert true_peak > 8.0  # the paper's ~9 dB
    for ax in (left, right):
        g = next(ln for ln in ax.get_lines() if ln.get_label() == r"$\hat G_x$")
        assert max(g.get_ydata()) == pytest.approx(true_peak, abs=0.05)
