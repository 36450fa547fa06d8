"""Recorded data in: a tracker run on a recording of u and x reproduces the loop that
made it, in every format; the CLI's simulate --record and track; the helpers for
theta arrays (resonance_frequency, damping) and the decimated RpeOe.run."""

import json
import math

import numpy as np
import pytest
from scipy.io import wavfile

import resotrack
from resotrack import _core, scenarios
from resotrack.cli import main
from resotrack.plant import NOMINAL, OMEGA_R_NOMINAL, TS
from resotrack.recording import RecordingError, write_npz
from resotrack.simulation import Fault, SimConfig, simulate
from resotrack.thermal import through
from resotrack.tracking import Tracking, static_gain, track, track_file

PROFILE = through([30.0, 31.0], start_hold_s=0.5)


def _frequency_at_block_ends(res, edges_last):
    """The reference frequency a TrackResult implies at each sample of ``edges_last``:
    the omega_ref after the last read-out before it (omega_start before any)."""
    idx = np.searchsorted(res.sample, edges_last, side="left") - 1
    out = np.where(idx >= 0, res.omega_ref[np.maximum(idx, 0)], OMEGA_R_NOMINAL)
    return out


CASES = [(name, 31.0 if name.startswith("paper") else 3.0) for name in scenarios.TRACKERS]


@pytest.mark.parametrize("name, seconds", CASES)
def test_replaying_a_recording_gives_the_loops_readouts(tmp_path, name, seconds):
    faults = (Fault("spike", 1.0, 0.3), Fault("dropout", 2.0, 0.1))
    cfg = SimConfig(profile=PROFILE, tracker=scenarios.TRACKERS[name], seed=11, duration_s=seconds, faults=faults)
    path = tmp_path / "rec.npz"
    sim = simulate(cfg, progress=False, record=path)
    res = track_file(path, name, progress=False, chunk=100_003)  # chunks across blocks and read-outs
    assert (res.drive, res.device_source) == ("replayed", "recording")  # the loop's own tracker, from the file
    assert res.samples == sim.metrics["samples"]
    assert res.omega_ref_final == sim.metrics["omega_ref_final"]
    for k in ("readouts_used", "readouts_refused", "readouts_held", "estimator_held", "estimator_clipped",
              "estimator_unstable"):
        assert res.counts[k] == sim.metrics[k], k
    # the frequency the reference used at the last sample of every block, bit for bit
    last = np.round((sim.t + 0.01) / TS).astype(np.int64) - 1
    last[-1] = sim.metrics["samples"] - 1
    assert np.array_equal(_frequency_at_block_ends(res, last), sim.omega_ref)


def _recording(seconds=1.5, seed=4):
    cfg = SimConfig(profile=PROFILE, tracker=scenarios.ROBUST, seed=seed, duration_s=seconds)
    loop = resotrack.simulation.build_loop(cfg)
    us, xs = [], []
    for i in range(int(round(seconds / 0.01))):
        _, tr = loop.run_block(625, float(PROFILE.omega_r(i * 0.01)), traces=True)
        us.append(tr["u"])
        xs.append(tr["x"])
    return np.concatenate(us), np.concatenate(xs)


def test_every_format_gives_the_same_readouts(tmp_path):
    u, x = _recording()
    want = track(u, x, "robust", ts=TS)
    files = {}
    files["npz"] = write_npz(tmp_path / "r.npz", u, x)
    np.save(tmp_path / "r.npy", np.column_stack([u, x]))
    files["npy"] = tmp_path / "r.npy"
    np.savetxt(tmp_path / "r.csv", np.column_stack([u, x]), delimiter=",", header="u,x", comments="", fmt="%.17g")
    files["csv"] = tmp_path / "r.csv"
    wavfile.write(tmp_path / "r.wav", 62500, np.column_stack([u, x]).astype(np.float64))
    files["wav"] = tmp_path / "r.wav"
    h5py = pytest.importorskip("h5py")
    with h5py.File(tmp_path / "r.h5", "w") as f:
        f.create_dataset("u", data=u, chunks=(4096,))
        f.create_dataset("x", data=x, chunks=(4096,))
    files["hdf5"] = tmp_path / "r.h5"
    for fmt, p in files.items():
        got = track_file(p, "robust", progress=False, chunk=65_536, rate=None if fmt in ("npz", "wav") else 62500)
        for k in ("sample", "omega_hat", "omega_ref", "status", "theta", "error_rms"):
            assert np.array_equal(getattr(got, k), getattr(want, k), equal_nan=True), (fmt, k)
        assert got.omega_ref_final == want.omega_ref_final, fmt


def test_integer_wav_tracks_within_its_quantisation(tmp_path):
    u, x = _recording()
    want = track(u, x, "robust", ts=TS)
    scale = 12.0  # V per full scale: |u| < 10 V (the rail), |x| < 1 V
    pcm = np.round(np.column_stack([u, x]) / scale * 2**31).clip(-2**31, 2**31 - 1).astype(np.int32)
    wavfile.write(tmp_path / "r32.wav", 62500, pcm)
    got = track_file(tmp_path / "r32.wav", "robust", scale=scale, progress=False)
    # 32-bit steps of 12 V / 2^31 = 5.6e-9 V: far below the 1e-4 V noise floor
    assert len(got.sample) == len(want.sample)
    assert abs(got.omega_ref_final - want.omega_ref_final) < 1e-4
    with pytest.raises(RecordingError, match="scale"):
        track_file(tmp_path / "r32.wav", "robust", progress=False)


def test_track_in_chunks_equals_track_whole():
    u, x = _recording(1.0)
    whole = track(u, x, "paper", ts=TS)
    tr = Tracking("paper", ts=TS)
    for a in range(0, len(u), 9_999):
        tr.feed(u[a:a + 9_999], x[a:a + 9_999])
    part = tr.result()
    for k in ("sample", "omega_ref", "theta"):
        assert np.array_equal(getattr(part, k), getattr(whole, k))
    assert part.omega_ref_final == whole.omega_ref_final
    s = part.summary()
    for k in ("omega_ref_final", "readouts", "samples", "wall_s"):
        assert k in s


def test_a_refused_chunk_changes_nothing():
    u, x = _recording(0.3)
    tr = Tracking("robust", ts=TS)
    tr.feed(u[:1000], x[:1000])
    bad = x[1000:2000].copy()
    bad[500] = np.nan
    with pytest.raises(ValueError, match="x"):
        tr.feed(u[1000:2000], bad)
    tr.feed(u[1000:], x[1000:])
    whole = track(u, x, "robust", ts=TS)
    assert tr.result().omega_ref_final == whole.omega_ref_final
    assert np.array_equal(tr.result().theta, whole.theta)


def test_cli_simulate_record_then_track(tmp_path, capsys):
    rec, j1, j2 = tmp_path / "run.npz", tmp_path / "sim.json", tmp_path / "track.json"
    assert main(["simulate", "--duration", "1.2", "--record", str(rec), "--json", str(j1), "--quiet"]) == 0
    assert main(["track", str(rec), "--json", str(j2), "--out", str(tmp_path / "o"), "--figures",
                 str(tmp_path / "f"), "--quiet"]) == 0
    sim, tr = json.loads(j1.read_text()), json.loads(j2.read_text())
    assert tr["omega_ref_final"] == sim["omega_ref_final"]
    assert tr["samples"] == sim["samples"] == 75_000
    assert tr["readouts"] == 120 and tr["wall_s"] > 0
    assert (tmp_path / "o" / "readouts.csv").read_text().startswith("t_s,sample,omega_hat")
    assert (tmp_path / "f" / f"track-{scenarios.DEFAULT_TRACKER}.png").stat().st_size > 10_000


@pytest.mark.parametrize("content, suffix, needle", [
    (b"u,y\n1,2\n", ".csv", "column 'x' missing"),
    (b"not a wav at all", ".wav", "r.wav"),
    (b"\x00\x01", ".bin", "unknown extension"),
    (b"PK\x03\x04 truncated zip", ".npz", "r.npz"),
])
def test_cli_bad_recordings_get_one_line(tmp_path, capsys, content, suffix, needle):
    p = tmp_path / f"r{suffix}"
    p.write_bytes(content)
    assert main(["track", str(p), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("resotrack: error:") and needle in err and "\n" not in err


def test_resonance_frequency_and_damping_of_theta_arrays():
    th = NOMINAL.theta()
    w = resotrack.resonance_frequency(th, TS)
    assert abs(w - OMEGA_R_NOMINAL) < 1e-3
    xi = _core.damping(th, TS)
    assert abs(xi - NOMINAL.xi) < 1e-6 * NOMINAL.xi  # the ZOH keeps the continuous pole
    rows = np.array([th, th * [1, 1, 1, 1, 1, 1], NOMINAL.with_omega_r(72800.0).theta()])
    ws = resotrack.resonance_frequency(rows, TS)
    assert ws.shape == (3,) and ws[0] == w and abs(ws[2] - 72800.0) < 1e-3
    assert np.allclose(_core.damping(rows, TS), NOMINAL.xi, rtol=1e-6)
    no_pole = np.array([[0, 0, 0, -0.5, 0.06, 0.0]])  # three real roots
    assert math.isnan(resotrack.resonance_frequency(no_pole, TS)[0])
    with pytest.raises(ValueError, match="theta"):
        resotrack.resonance_frequency(np.array([[1.0, 2.0]]), TS)
    assert abs(static_gain(th) - NOMINAL.k) < 1e-3 * abs(NOMINAL.k)


def test_rpeoe_run_every_n_is_every_nth_row():
    rng = np.random.default_rng(2)
    u, x = rng.standard_normal(1000), rng.standard_normal(1000)
    a = resotrack.RpeOe(NOMINAL.theta())
    b = resotrack.RpeOe(NOMINAL.theta())
    full = a.run(u, x)
    dec = b.run(u, x, every=100)
    assert dec.shape == (10, 6)
    assert np.array_equal(dec, full[99::100])
    with pytest.raises(ValueError, match="every"):
        b.run(u, x, every=0)


def test_track_reports_acquisition_and_lock_of_a_cold_start(tmp_path):
    # A power-on at -10 °C (40 rad/s from the initial model), recorded and replayed.
    from dataclasses import replace

    from resotrack import thermal
    from resotrack.simulation import simulate
    from resotrack.tracking import track_file

    cfg = replace(scenarios.make_config(tracker="pll", noise_floor=3e-4, duration_s=8.0),
                  profile=thermal.constant(-10.0, 8.0))
    sim = simulate(cfg, progress=False, record=tmp_path / "cold.npz").metrics
    s = track_file(tmp_path / "cold.npz", "pll", progress=False).summary()
    assert 0.5 < s["acquisition_s"] < 5.0
    assert s["lock_s"] is not None and abs(s["lock_s"] - sim["lock_s"]) < 0.5, (s["lock_s"], sim["lock_s"])
    assert s["omega_ref_final"] == sim["omega_ref_final"]
    # the pole-locked trackers have no acquisition to report
    assert "lock_s" not in track_file(tmp_path / "cold.npz", "robust", progress=False).summary()


def test_a_phase_lock_reports_no_identified_model():
    # lock='phase' runs no estimator: its damping, static gain and prediction error are NaN, not the initial model's.
    from resotrack.tracking import track

    rng = np.random.default_rng(3)
    u, x = 0.01 * rng.standard_normal(20_000), 0.01 * rng.standard_normal(20_000)
    r = track(u, x, "pll", ts=TS, replay=True)  # a phase lock runs only on its own loop's recording
    assert len(r.sample) == 32 and np.all(np.isnan(r.damping)) and np.all(np.isnan(r.static_gain))
    assert np.all(np.isnan(r.error_rms))
    h = track(u, x, "robust", ts=TS)
    assert np.all(np.isfinite(h.static_gain))
    # B(1)/F(1) of each row's model; 'gain' (the core's |G| at resonance elsewhere) is its
    # former name here, kept one release with a warning
    th = h.theta
    assert np.array_equal(h.static_gain, th[:, :3].sum(axis=1) / (1.0 + th[:, 3:].sum(axis=1)))
    with pytest.warns(DeprecationWarning, match="static_gain"):
        assert np.array_equal(h.gain, h.static_gain)
    assert "static_gain" in h.columns() and "gain" not in h.columns()
