"""resotrack.identify and `resotrack identify`: the nominal model from recordings of
devices resotrack has never seen (benches/gen_device.py, which imports nothing of
resotrack), the paper's device at 62.5 kHz, refusals of data that cannot tell, and
bad input. Short recordings (2-6 s), fixed seeds."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from resotrack import identify as ident
from resotrack.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benches"))
import gen_device as gen  # noqa: E402

OTHER = gen.LabDevice(resonance=60000.0, q=10000.0, rate=100000.0, gain=2e-4, extra_pole=3e5)
"""Not the paper's device: another resonance, Q, rate, gain sign and instrumentation pole."""
PAPER = gen.LabDevice(resonance=72788.728864, q=1 / (2 * 5.9e-6), gain=-5.46e-5, extra_pole=5.7e4, rate=62500.0)


@pytest.fixture(scope="module")
def sweep_other():
    return gen.generate("sweep", 3.0, OTHER, seed=3)


def test_generator_is_the_exact_zoh_of_eq1():
    """The generator's modal recursion (cumulative sums) against scipy's ZOH of G(s) and lfilter."""
    d = OTHER
    wn = d.resonance / math.sqrt(1 - 2 * d.xi ** 2)
    num = [d.gain * wn ** 2 * d.extra_pole]
    den = np.polymul([1, 2 * d.xi * wn, wn ** 2], [1, d.extra_pole])
    bd, ad, _ = signal.cont2discrete((num, den), d.ts, "zoh")
    u = np.random.default_rng(0).standard_normal(100_000)
    x, _ = gen.zoh_response(u, wn, d.xi, d.gain, d.extra_pole, d.ts)
    ref = signal.lfilter(bd.ravel(), ad, u)
    assert np.max(np.abs(x - ref)) <= 1e-7 * np.max(np.abs(ref))


def test_generator_starts_settled_and_is_seeded():
    d = gen.LabDevice(resonance=60000.0, q=10000.0, rate=100000.0, rbs=0.0, noise=0.0)
    r = gen.generate("still", 0.5, d, settle=0.0)
    n = len(r.x) // 10
    assert np.max(np.abs(r.x[:n])) == pytest.approx(np.max(np.abs(r.x[-n:])), rel=1e-6)
    a, b = gen.generate("fixed", 0.2, OTHER, seed=5), gen.generate("fixed", 0.2, OTHER, seed=5)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
    assert not np.array_equal(a.x, gen.generate("fixed", 0.2, OTHER, seed=6).x)


def test_sweep_identifies_another_device(sweep_other):
    r = sweep_other
    m = ident.identify(r.u, r.x, r.ts)
    w0, xi = r.truth["truth_omega_r"][0], OTHER.xi
    hw = xi * w0
    assert abs(m.resonance - w0) < 0.1 * hw  # the aim
    assert abs(m.damping / xi - 1) < 0.03  # the aim
    assert abs(m.gain / OTHER.gain - 1) < 0.01 and abs(m.extra_pole / OTHER.extra_pole - 1) < 0.05
    assert m.sd_resonance < 0.01 * hw and m.sd_damping < 0.01 * m.damping
    assert 0.5 < m.misfit < 1.5  # the residual is the noise floor
    assert m.ts == r.ts and m.samples == len(r.u) and m.sample_rate == pytest.approx(OTHER.rate)
    assert m.variance_explained > 0.999
    assert m.noise_rms == pytest.approx(OTHER.noise, rel=0.05)
    # theta is the ZOH of the identified continuous model at the recording's rate
    assert np.allclose(m.theta, m.plant().theta(r.ts), rtol=1e-12, atol=0)
    assert ident.identify(r.u, r.x, r.ts) == m  # deterministic


def test_thetas_standard_deviations_are_the_scatter_over_seeds():
    """The fit's Cov(theta) against six independent 3 s sweeps of the same device: each
    coefficient's predicted standard deviation (mean over the seeds) within a factor 2 of the
    seeds' scatter (measured 0.71-0.96 with eight seeds; F's scatter is kf's, 1e-4 of it)."""
    th, sd = [], []
    for seed in range(6):
        r = gen.generate("sweep", 3.0, OTHER, seed=seed)
        m = ident.identify(r.u, r.x, r.ts)
        th.append(m.theta)
        sd.append(m.sd_theta)
    ratio = np.std(th, axis=0, ddof=1) / np.mean(sd, axis=0)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
    assert all(len(s) == 6 and min(s) > 0 for s in sd)


def test_to_device_carries_the_floor_and_asks_for_what_a_recording_cannot_tell(sweep_other):
    """The device of an identified model: its fit's noise floor (not the paper's 0.1 mV),
    and the window, drift rate, drive amplitude and rail refused when missing, by name."""
    r = sweep_other
    m = ident.identify(r.u, r.x, r.ts)
    hw = m.half_width
    told = dict(window=(m.resonance - 5 * hw, m.resonance + 5 * hw), drift_rate=0.1, drive_amplitude=0.5, u_limit=1.0)
    d = m.to_device(**told)
    assert d.noise_floor == m.noise_rms and d.noise_floor == pytest.approx(OTHER.noise, rel=0.05)
    assert d.omega_window == told["window"] and d.max_drift_rate == 0.1 and d.temp_coeff is None
    assert d.sample_rate == pytest.approx(OTHER.rate) and d.model_theta == tuple(m.theta)
    assert d.model_theta_sd == tuple(m.sd_theta)  # how well it is known: the trackers' P(0) follows
    assert m.to_device(**told, noise_floor=2e-3).noise_floor == 2e-3
    for k in told:
        with pytest.raises(ValueError, match=f"^{k}: required"):
            m.to_device(**{j: v for j, v in told.items() if j != k})
    law = dict(reference_temperature=30.0, temp_coeff=-1.0, temperature_range=(20.0, 40.0), max_temp_rate=0.01)
    d = m.to_device(**law, drive_amplitude=0.5, u_limit=1.0)
    assert d.max_drift_rate == pytest.approx(0.01) and d.window is None
    with pytest.raises(ValueError, match="^max_temp_rate: required"):
        m.to_device(**{**law, "max_temp_rate": None}, drive_amplitude=0.5, u_limit=1.0)
    with pytest.raises(ValueError, match="^colour: not a device key"):
        m.to_device(**told, colour=1)


def test_paper_device_at_its_own_rate():
    r = gen.generate("sweep", 5.0, PAPER, seed=1)
    m = ident.identify(r.u, r.x, r.ts)
    hw = PAPER.xi * PAPER.resonance
    assert abs(m.resonance - PAPER.resonance) < 0.1 * hw
    assert abs(m.damping / PAPER.xi - 1) < 0.03
    assert m.gain < 0 and abs(m.gain / PAPER.gain - 1) < 0.01


@pytest.mark.parametrize("kind, seconds", [("fixed", 3.0), ("still", 3.0)])
def test_one_drive_frequency_is_not_informative(kind, seconds):
    """The notes: a recording at one drive frequency does not tell the resonance: refused, with the numbers."""
    r = gen.generate(kind, seconds, OTHER, seed=2)
    with pytest.raises(ident.IdentificationError, match="not informative enough") as e:
        ident.identify(r.u, r.x, r.ts)
    msg = str(e.value)
    assert "\n" not in msg and "half-widths" in msg and "relative" in msg
    assert e.value.model is not None  # the fit it refused, for the user to look at
    m = e.value.model
    assert m.sd_damping > ident.MAX_SD_DAMPING * m.damping or m.misfit > ident.MAX_MISFIT \
        or m.sd_resonance > ident.MAX_SD_RESONANCE * m.half_width


def test_no_resonance_is_refused():
    rng = np.random.default_rng(0)
    u, x = rng.standard_normal(50_000), 1e-3 * rng.standard_normal(50_000)
    with pytest.raises(ident.IdentificationError, match="no energy near any resonance"):
        ident.identify(u, x, 1e-5)


@pytest.mark.parametrize("u, x, ts, field", [
    (np.zeros(5000), np.zeros(4999), 1e-5, "u, x"),
    (np.zeros(5000), np.r_[np.zeros(4999), np.nan], 1e-5, "x"),
    (np.zeros((2, 5000)), np.zeros(5000), 1e-5, "u"),
    (np.array(["a"] * 5000), np.zeros(5000), 1e-5, "u"),
    (np.zeros(100), np.zeros(100), 1e-5, "u, x"),
    (np.ones(5000), np.zeros(5000), 0.0, "ts"),
    (np.ones(5000), np.zeros(5000), float("nan"), "ts"),
    (np.ones(5000), np.zeros(5000), 1e-5, "u"),  # constant: no information
])
def test_bad_input_names_the_field(u, x, ts, field):
    with pytest.raises(ValueError) as e:
        ident.identify(u, x, ts)
    assert str(e.value).startswith(field + ":") and "\n" not in str(e.value)


def test_rate_is_never_assumed(tmp_path, sweep_other):
    r = sweep_other
    npy = tmp_path / "r.npy"
    np.save(npy, np.column_stack([r.u[:20000], r.x[:20000]]))
    with pytest.raises(ValueError, match="stores no sample rate: give it"):
        ident.open_for_identify(npy)
    assert ident.open_for_identify(npy, rate=1e5)[1] == pytest.approx(1e-5)
    npz = tmp_path / "r.npz"
    gen.save(r, npz)
    with pytest.raises(ValueError, match="--rate 62500 Hz contradicts the rate stored in the file, 100000 Hz"):
        ident.open_for_identify(npz, rate=62500.0)


def test_cli_refuses_before_writing(tmp_path, capsys, sweep_other):
    npz = tmp_path / "sweep.npz"
    gen.save(sweep_other, npz)
    out = tmp_path / "dev.toml"
    assert main(["identify", str(npz), "--out", str(out), "--json", str(tmp_path / "fit.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("resotrack: error: ") and "\n" not in err
    assert not out.exists() and not (tmp_path / "fit.json").exists()


def test_cli_refusal_writes_the_numbers_not_the_device(tmp_path, capsys):
    r = gen.generate("still", 3.0, OTHER, seed=2)
    npz = tmp_path / "still.npz"
    gen.save(r, npz)
    out, js = tmp_path / "dev.toml", tmp_path / "fit.json"
    rc = main(["identify", str(npz), "--out", str(out), "--json", str(js), "--window", "59900,60100",
               "--drift-rate", "0.5", "--drive-amplitude", "0.5", "--u-limit", "1"])
    assert rc == 2 and not out.exists()
    import json

    d = json.loads(js.read_text())
    assert d["refused"].startswith("not informative enough") and d["sd_damping_relative"] > 0
    assert "not informative enough" in capsys.readouterr().err


def test_identify_writes_the_device_file_track_reads(tmp_path, sweep_other, capsys):
    """End to end on a device resotrack has never seen: identify from a sweep, the device file loaded
    back (resonance within a tenth of the half-width, damping within 3 %), then ``track --device`` on
    a recording of the same device at its own rate, observing a foreign drive."""
    import json

    from resotrack.device import Device

    sweep, follow = tmp_path / "sweep.npz", tmp_path / "follow.npz"
    gen.save(sweep_other, sweep)
    gen.save(gen.generate("follow", 2.0, OTHER, seed=4), follow)
    dev_file = tmp_path / "lab.toml"
    assert main(["identify", str(sweep), "--out", str(dev_file), "--window", "59900,60100", "--drift-rate", "1",
                 "--drive-amplitude", "0.5", "--u-limit", "10"]) == 0
    dev = Device.load(dev_file)
    assert dev.model_theta_sd is not None and len(dev.model_theta_sd) == 6
    from resotrack.simulation import TrackerSettings

    # P(0) in the estimator's units: the largest coefficient variance over the floor^2 (r = 1)
    assert TrackerSettings.preset("robust", dev).initial_covariance == pytest.approx(
        max(dev.model_theta_sd) ** 2 / dev.noise_floor ** 2, rel=1e-12)
    nominal = Device(**{**dev.asdict(), "model_theta_sd": None})
    assert TrackerSettings.preset("robust", nominal).initial_covariance == TrackerSettings.preset(
        "robust").initial_covariance
    hw = OTHER.xi * OTHER.resonance
    assert abs(dev.resonance - OTHER.resonance) < 0.1 * hw
    assert abs(dev.damping / OTHER.xi - 1) < 0.03
    assert dev.sample_rate == pytest.approx(OTHER.rate, rel=1e-12) and dev.window == (59900.0, 60100.0)
    summary = tmp_path / "t.json"
    assert main(["track", str(follow), "--device", str(dev_file), "--json", str(summary), "--quiet"]) == 0
    t = json.loads(summary.read_text())
    assert t["drive"] == "observed" and t["rate_hz"] == pytest.approx(OTHER.rate, rel=1e-12) and t["device"] == "given"
    assert t["readouts_used"] > 0 and 59900.0 < t["omega_ref_final"] < 60100.0


@pytest.mark.parametrize("check, name, value, message", [
    ("signal", "u", [1.0, 2j], "u: must be real numbers (complex values)"),
    ("signal", "u", [[1.0, 2.0]], "u: must be 1-D, got shape (1, 2)"),
    ("signal", "x", [0.0, np.nan, 0.0], "x: NaN or Inf at sample 1"),
    ("vector", "theta", [1.0, 2j], "theta: expected a 1-D sequence of real numbers, got list (complex values)"),
    ("vector", "theta", [[1.0, 2.0]], "theta: expected a 1-D sequence of real numbers, got shape (1, 2)"),
    ("vector", "den", [1.0, 0.5, np.inf], "den: must be finite (NaN or Inf at index 2)"),
])
def test_one_vector_check_keeps_both_wordings(check, name, value, message):
    """identify's signals and models' coefficients share one check (models._vector), each with its
    own pinned one-line message."""
    from resotrack import models

    with pytest.raises(ValueError) as e:
        ident._signal(name, value) if check == "signal" else models._vector(name, value)
    assert str(e.value) == message


def test_the_information_limit_bench_agrees_with_its_closed_forms():
    """benches/information_limit.py: the RBS's information about omega_r by quadrature equals
    a^2 |G_r|^2 Ts / (2 xi omega_r) / sigma^2; the smoother's optimum gain is (4 delta^2 J)^(1/3)
    for a small gain, and a simulated smoother at it has the closed form's rms error."""
    import information_limit as il

    dev = gen.LabDevice()
    assert il.rbs_information(dev, dev.resonance) == pytest.approx(il.rbs_closed_form(dev), rel=1e-3)
    rms, lag, k, q = il.smoother_optimum(1e-6, 1e-3)
    assert k == pytest.approx((4 * 1e-12 * 1e-3) ** (1 / 3), rel=0.01) and q == pytest.approx(k * k / 1e-3, rel=0.01)
    assert rms > lag > 0
    assert il.check(1e-3, 1.0, n=400_000) == pytest.approx(1.0, abs=0.05)  # a time constant of 60 samples
    m = il.fisher(dev, dev.resonance, dev.resonance)  # the drive at resonance: omega_r and xi orthogonal
    assert abs(m[0, 1]) < 1e-4 * math.sqrt(m[0, 0] * m[1, 1])
