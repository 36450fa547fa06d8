"""The C ABI (crates/resotrack-ffi): the static library built by cargo, linked into
the C example examples/track.c by the system C compiler, replays a recording made by
``simulate(..., record=...)`` and gives the Python/Rust tracker's read-outs and
per-sample reference exactly in float64; the float32 phase lock within a stated
tolerance of the float64 one.

The build is the one line of the example's comment (and of crates/resotrack-ffi/README.md), run as it is
from the repository root; skipped only when gcc is missing. The cargo build is cached in
target/ (the first build of the release profile takes a minute or two)."""

import fcntl
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from resotrack import _core
from resotrack.plant import NOMINAL, OMEGA_R_NOMINAL, TS
from resotrack.simulation import Fault, SimConfig, TrackerSettings, simulate
from resotrack.thermal import through
from resotrack.device import Device

ROOT = Path(__file__).resolve().parents[1]
FFI = ROOT / "crates" / "resotrack-ffi"
# A 3 s recording through a small ramp, with a spike and a dropout (the sensor guard
# and held read-outs are exercised), started off resonance for the phase lock's acquisition.
PROFILE = through([32.0, 33.0], start_hold_s=0.5)
SECONDS = 3.0
AMPLITUDE, RAMP_S = _core.BENCH_DEFAULTS["amplitude"], _core.BENCH_DEFAULTS["ramp_s"]
# The float32 phase lock against the float64 one on the same recording (open loop:
# the recording does not answer the reference, so differences do not feed back).
F32_OMEGA_TOL = 1e-4  # rad/s, every read-out's omega_ref and the final one (measured: 2.6e-6)
F32_XREF_TOL = 1e-4  # V, every sample's x_ref, A_x = 0.5 V (measured: 6.3e-6)


def build_command() -> str:
    """The one build line of examples/track.c's comment (from the repository root)."""
    lines = [ln.strip(" *") for ln in (FFI / "examples" / "track.c").read_text().splitlines()]
    found = [ln for ln in lines if ln.startswith("cargo build") and "gcc" in ln]
    assert len(found) == 1, "examples/track.c: expected one build line 'cargo build ... && gcc ...'"
    return found[0]


def test_the_build_line_is_the_readmes():
    """The example's comment and the drive card's README (crates/resotrack-ffi/README.md) give the same command."""
    readme = (FFI / "README.md").read_text().splitlines()
    assert build_command() in (ln.strip() for ln in readme)


@pytest.fixture(scope="module")
def track_exe():
    """Builds the static library and the example with exactly the documented line, in a shell
    at the repository root (the line's paths are the workspace's target/: CARGO_TARGET_DIR is
    unset for it); a warning from gcc fails the test. Serialised by a lock (pytest-xdist)."""
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    env = {k: v for k, v in os.environ.items() if k != "CARGO_TARGET_DIR"}
    (ROOT / "target").mkdir(exist_ok=True)
    with open(ROOT / "target" / ".track-c.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        p = subprocess.run(build_command(), shell=True, cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=1200)
    assert p.returncode == 0, p.stderr
    assert "warning" not in p.stderr, p.stderr
    return ROOT / "target" / "release" / "track"


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """u.bin, x.bin, theta.bin per preset: a closed-loop run of that preset, recorded."""
    out = {}
    for name in ("robust", "pll"):
        d = tmp_path_factory.mktemp(f"rec-{name}")
        cfg = SimConfig(profile=PROFILE, tracker=TrackerSettings.preset(name), seed=3, duration_s=SECONDS,
                        faults=(Fault("spike", 1.5, 0.05), Fault("dropout", 2.2, 0.1)))
        simulate(cfg, progress=False, record=d / "rec.npz")
        with np.load(d / "rec.npz") as z:
            u, x = np.asarray(z["u"], "<f8"), np.asarray(z["x"], "<f8")
        u.tofile(d / "u.bin")
        x.tofile(d / "x.bin")
        np.asarray(NOMINAL.theta(), "<f8").tofile(d / "theta.bin")
        out[name] = (d, u, x)
    return out


def _run_c(exe, d, name, *extra):
    args = [str(exe), name, str(d / "u.bin"), str(d / "x.bin"), str(d / "theta.bin"),
            repr(TS), repr(OMEGA_R_NOMINAL), repr(AMPLITUDE), repr(RAMP_S), str(d / "xref.bin"), *extra]
    p = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    readouts, final = [], None
    for line in p.stdout.splitlines():
        f = line.split()
        if f[0] == "readout":
            readouts.append((int(f[1]), int(f[2]), float(f[3]), float(f[4])))
        elif f[0] == "final":
            final = [float(v) for v in f[1:5]] + [int(f[5])]
    r = np.array(readouts, dtype=float).reshape(-1, 4)
    return r, final, np.fromfile(d / "xref.bin", "<f8")


@pytest.mark.parametrize("name", ["robust", "pll"])
def test_c_example_equals_the_python_tracker_exactly(track_exe, recordings, name):
    d, u, x = recordings[name]
    tr = TrackerSettings.preset(name).build(Device.paper())
    py = tr.run(u, x, traces=True)
    r, final, xref = _run_c(track_exe, d, name)
    # per sample, bit for bit
    assert xref.shape == py["x_ref"].shape
    assert np.array_equal(xref, py["x_ref"])
    # every read-out: sample, status, reading, omega_ref after it
    assert len(r) == len(py["sample"]) > 100
    assert np.array_equal(r[:, 0].astype(np.int64), py["sample"])
    assert np.array_equal(r[:, 1].astype(np.int64), py["status"])
    assert np.array_equal(r[:, 2], py["omega_hat"], equal_nan=True)
    assert np.array_equal(r[:, 3], py["omega_ref"])
    assert set(py["status"]) >= {0}
    omega_ref, omega_hat, damping, gain, samples = final
    assert omega_ref == tr.omega_ref and omega_hat == tr.omega_hat
    assert samples == len(u)
    if name == "pll":
        assert math.isnan(damping) and gain > 0  # a pure phase lock has no model
        assert omega_ref != OMEGA_R_NOMINAL  # it moved: acquired and followed
    else:
        z = _core.damping(tr.theta, TS)
        assert damping == pytest.approx(float(z), rel=1e-9)
        assert gain > 0


# The float32 pole lock (robust: theta as a compensated deviation from theta0, P as UD
# factors; crates/resotrack-core/src/rpe32.rs) against float64 on the same recording.
F32_POLE_OMEGA_TOL = 2e-3  # rad/s (the aim for the loop: 0.01)
# V, every sample's x_ref: the float32 pole lock's read-out is spread over the 11 samples
# before it (its reading is of theta 11 samples older than float64's), so its reference
# phase wanders from float64's by more than the phase lock's (measured: 1.2e-4 V here).
F32_POLE_XREF_TOL = 5e-4


@pytest.mark.parametrize("name", ["pll", "robust"])
def test_float32_tracker_within_tolerance_of_float64(track_exe, recordings, name):
    d, u, x = recordings[name]
    tol = F32_OMEGA_TOL if name == "pll" else F32_POLE_OMEGA_TOL
    r64, f64, x64 = _run_c(track_exe, d, name)
    r32, f32, x32 = _run_c(track_exe, d, name, "--f32")
    assert len(r32) == len(r64)
    assert np.array_equal(r32[:, 0], r64[:, 0])
    assert np.array_equal(r32[:, 1], r64[:, 1])  # the same decisions: used / refused / held
    assert np.max(np.abs(r32[:, 3] - r64[:, 3])) < tol
    assert abs(f32[0] - f64[0]) < tol
    assert np.max(np.abs(x32 - x64)) < (F32_XREF_TOL if name == "pll" else F32_POLE_XREF_TOL)
    assert f32[4] == f64[4] == len(u)
    if name == "robust":
        # damping and gain of the float32 model near the float64 one's
        assert f32[2] == pytest.approx(f64[2], rel=1e-2)
        assert f32[3] == pytest.approx(f64[3], rel=1e-3)
