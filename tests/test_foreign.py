"""Recordings at any rate and of drives resotrack did not make (issue 21, parts 4-5):
`track` runs at the recording's own rate with the device's model at that rate,
knows whether it replays its own loop or observes a foreign drive (sensor guard
off, phase locks refused), and every bad input (rate missing or contradicted, no
device at another rate, a .mat without u/x, a matrix that is not a vector) is one
line, exit 2, nothing written. The foreign recordings come from tests/foreign.py
(scipy.signal, not resotrack's simulation): 15 kHz, Q 20000, 250 kHz sampling."""

import dataclasses
import json

import numpy as np
import pytest
import scipy.io

from foreign import ForeignDevice, foreign_recording
from resotrack.cli import main
from resotrack.plant import TS
from resotrack.recording import write_npz
from resotrack.simulation import simulate
from resotrack.tracking import FOREIGN_DEFAULT, Tracking, track, track_file
from resotrack import scenarios

DEV = ForeignDevice()
# the user's nominal model: 5 rad/s (two half-widths) above the truth, damping 20 % high
NOMINAL = dataclasses.replace(DEV.resotrack_device(), resonance=DEV.resonance + 5.0, damping=3e-5,
                              window=(DEV.resonance - 20.0, DEV.resonance + 20.0),
                              drift_rate=2.0 * DEV.half_width)  # the recordings drift two half-widths a second
DEVICE_ARGS = ["--resonance", repr(NOMINAL.resonance), "--damping", repr(NOMINAL.damping),
               "--gain", repr(NOMINAL.gain), "--extra-pole", repr(NOMINAL.extra_pole)]


@pytest.fixture(scope="module")
def drifting():
    """1 s, the resonance drifting by two half-widths, the drive at a fixed frequency."""
    return foreign_recording(DEV, 1.0, seed=3, follow=False, detune_half_widths=1.0, drift_half_widths=2.0)


@pytest.fixture(scope="module")
def files(drifting, tmp_path_factory):
    u, x, _ = drifting
    d = tmp_path_factory.mktemp("foreign")
    np.save(d / "r.npy", np.column_stack([u, x]))
    write_npz(d / "r.npz", u, x, ts=DEV.ts)
    scipy.io.savemat(d / "r.mat", {"u": u[None, :], "x": x[None, :], "fs": DEV.rate})
    return d


def _late_error(res, omega_true, after_s=0.5):
    used = (res.status == 0) & (res.t > after_s)
    return np.abs(res.omega_hat[used] - omega_true[res.sample[used]])


def test_observing_a_foreign_drive_at_250_khz_identifies_the_resonance(drifting):
    u, x, omega = drifting
    res = track(u, x, FOREIGN_DEFAULT, ts=DEV.ts, device=NOMINAL)
    s = res.summary()
    assert s["drive"] == "observed" and s["rate_hz"] == DEV.rate and "lock_s" not in s
    n = len(u) // round(Tracking(FOREIGN_DEFAULT, ts=DEV.ts, device=NOMINAL).settings.readout_period_s / DEV.ts)
    assert s["readouts_used"] == s["readouts"] == n and s["readouts_held"] == 0  # the device's read-out period
    err = _late_error(res, omega)
    assert len(err) >= n // 2 - 1 and err.max() < 0.04 * DEV.half_width  # 0.07 rad/s of a 2.36 rad/s half-width
    assert abs(res.damping[-1] / DEV.damping - 1) < 0.03  # from the 20 %-high nominal


def test_the_guard_would_hold_a_foreign_recording_so_observing_turns_it_off(drifting):
    # the guard compares x with the tracker's own reference, which did not drive this recording
    # (here the paper's bench's, ramped over 4 s; with the device's 0.61 s ramp its phase happens to
    # stay within the threshold of x's for this 1 s recording, with 0.3 s and 2 s it does not)
    u, x, _ = drifting
    forced = track(u, x, FOREIGN_DEFAULT, ts=DEV.ts, device=NOMINAL, replay=True, amplitude=0.5, ramp_s=4.0)
    assert forced.counts["readouts_held"] > 50 and forced.counts["estimator_held"] > 100_000
    observed = Tracking(FOREIGN_DEFAULT, ts=DEV.ts, device=NOMINAL)
    assert observed.settings.sensor_guard_threshold is None
    assert scenarios.TRACKERS[FOREIGN_DEFAULT].sensor_guard_threshold is not None  # the loop's own keeps it


@pytest.mark.parametrize("name", [n for n, t in scenarios.TRACKERS.items() if t.lock != "pole"])
def test_phase_locks_are_refused_on_a_foreign_drive_in_one_line(drifting, name):
    u, x, _ = drifting
    with pytest.raises(ValueError, match=rf"^tracker: '{name}' .* foreign drive"):
        track(u, x, name, ts=DEV.ts, device=NOMINAL)


def test_every_file_at_its_rate_gives_the_same_readouts(drifting, files):
    u, x, _ = drifting
    want = track(u, x, FOREIGN_DEFAULT, ts=DEV.ts, device=NOMINAL)
    for name, kw in (("r.npy", {"rate": DEV.rate}), ("r.npz", {}), ("r.mat", {}), ("r.mat", {"ts": DEV.ts})):
        got = track_file(files / name, device=NOMINAL, progress=False, chunk=77_777, **kw)
        assert got.tracker == FOREIGN_DEFAULT and got.drive == "observed" and got.ts == DEV.ts
        for k in ("sample", "omega_hat", "omega_ref", "status", "theta"):
            assert np.array_equal(getattr(got, k), getattr(want, k)), (name, k)


def test_cli_tracks_a_foreign_recording_and_says_it_observes(files, tmp_path, capsys):
    out = tmp_path / "t.json"
    assert main(["track", str(files / "r.npy"), "--rate", "250000", *DEVICE_ARGS, "--quiet", "--json", str(out)]) == 0
    s = json.loads(out.read_text())
    assert (s["drive"], s["device"], s["tracker"], s["rate_hz"]) == ("observed", "given", FOREIGN_DEFAULT, 250000.0)
    assert abs(s["omega_hat_final"] - DEV.resonance - 2 * DEV.half_width) < 0.1
    assert "observes a foreign drive" in capsys.readouterr().out


def test_replay_is_recognised_and_another_tracker_observes(tmp_path):
    rec = tmp_path / "own.npz"
    cfg = scenarios.make_config(tracker="pll", duration_s=1.0, noise_floor=1e-4, seed=1)
    sim = simulate(cfg, progress=False, record=rec)
    own = track_file(rec, progress=False)  # the default: the loop's own tracker
    assert (own.tracker, own.drive, own.device_source) == ("pll", "replayed", "recording")
    assert own.omega_ref_final == sim.metrics["omega_ref_final"]
    other = track_file(rec, "robust", progress=False)
    assert other.drive == "observed"
    with pytest.raises(ValueError, match="foreign drive"):
        track_file(rec, "hybrid", progress=False)  # pll drove it, not the hybrid's reference
    shifted = dataclasses.replace(cfg.device, resonance=cfg.device.resonance + 1.0)
    assert track_file(rec, "robust-oe", device=shifted, progress=False).drive == "observed"


def test_arrays_and_no_device_need_a_rate_and_a_device_at_another_rate():
    u = x = np.zeros(100)
    with pytest.raises(ValueError, match="^ts: the sampling time is required"):
        track(u, x)
    assert track(u, x, ts=TS).device_source == "paper (none given)"
    with pytest.raises(ValueError, match=r"^device: the data are sampled at 250000 Hz and no device is given"):
        track(u, x, rate=250e3)
    with pytest.raises(ValueError, match="^rate and ts"):
        track(u, x, rate=250e3, ts=TS, device=NOMINAL)
    with pytest.raises(ValueError, match="^rate: must be a finite number > 0"):
        track(u, x, rate=float("nan"), device=NOMINAL)


def _h5_matrix(path):
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as f:
        f["u"], f["x"] = np.zeros((4, 25)), np.zeros((4, 25))
        f.attrs["fs"] = 250e3


BAD = [
    # (file writer, extra args, the one line's words)
    ("r.npy", lambda p: np.save(p, np.zeros((50, 2))), [], "stores no sample rate: give it (--rate HZ"),
    ("r.csv", lambda p: p.write_text("u,x\n" + "0,0\n" * 50), [], "stores no sample rate: give it (--rate HZ"),
    ("r.npz", lambda p: write_npz(p, np.zeros(50), np.zeros(50), ts=4e-6), ["--rate", "62500"],
     "--rate 62500 Hz contradicts the rate stored in the file, 250000 Hz"),
    ("r.wav", lambda p: scipy.io.wavfile.write(p, 250_000, np.zeros((50, 2))), ["--rate", "200000"],
     "contradicts the rate stored in the file, 250000 Hz"),
    ("r.mat", lambda p: scipy.io.savemat(p, {"u": np.zeros(50), "y": np.zeros(50), "fs": 250e3}), [],
     "variable 'x' missing (a .mat recording needs variables u and x"),
    ("r.mat", lambda p: scipy.io.savemat(p, {"u": np.zeros((5, 10)), "x": np.zeros((5, 10))}), ["--rate", "1e5"],
     "u must be a vector, of shape (N,), (1, N) or (N, 1), got shape (5, 10)"),
    ("r.h5", _h5_matrix, [], "u must be a vector, of shape (N,), (1, N) or (N, 1), got shape (4, 25)"),
    ("r.npy", lambda p: np.save(p, np.zeros((50, 2))), ["--rate", "250000"],
     "device: the data are sampled at 250000 Hz and no device is given"),
    ("r.npy", lambda p: np.save(p, np.zeros((50, 2))), ["--rate", "0"], "--rate: must be finite and > 0"),
    ("r.npy", lambda p: np.save(p, np.zeros((50, 2))), ["--rate", "250000", *DEVICE_ARGS, "--tracker", "pll"],
     "tracker: 'pll' (lock='phase') measures x's phase against its own reference"),
]


@pytest.mark.parametrize("name, write, extra, words", BAD, ids=[f"{b[0]}-{b[3][:30]}" for b in BAD])
def test_cli_bad_recording_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, name, write, extra, words):
    p = tmp_path / name
    write(p)
    before = sorted(tmp_path.iterdir())
    try:
        code = main(["track", str(p), *extra, "--quiet", "--json", str(tmp_path / "o" / "s.json"),
                     "--out", str(tmp_path / "out"), "--figures", str(tmp_path / "fig")])
    except SystemExit as e:  # argparse's own refusal of a value: its usage line, then the one error line
        code = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert words in err[-1] and "Traceback" not in "".join(err), err
    assert len(err) == 1 or err[0].startswith("usage:"), err
    assert sorted(tmp_path.iterdir()) == before  # no folder, no file
