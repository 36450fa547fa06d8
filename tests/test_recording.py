"""Recorded data in (resotrack.recording): every format reads back the same u and x
(float formats bit for bit, integer WAV within half a quantisation step), chunking does
not change the data, an npz of ~40 MB streams in bounded memory, and every bad file is
refused with one RecordingError line naming the file and the problem."""

import io
import struct
import sys
import tracemalloc
import zipfile

import numpy as np
import pytest
import scipy.io.wavfile

from resotrack.plant import TS
from resotrack.recording import RecordingError, open_recording, write_npz

N = 2000
SCALE = 2.0  # V per full scale of the integer WAVs


@pytest.fixture(scope="module")
def ux():
    """u, x exactly representable in float32 (so float32 files are lossless), |u| < 1.5 V."""
    rng = np.random.default_rng(11)
    t = np.arange(N)
    u = (1.2 * np.sin(2 * np.pi * 11585.0 * TS * t) + 0.1 * rng.standard_normal(N)).astype(np.float32)
    x = (0.03 * np.cos(2 * np.pi * 11585.0 * TS * t) + 1e-4 * rng.standard_normal(N)).astype(np.float32)
    return u.astype(np.float64), x.astype(np.float64)


# --------------------------------------------------------------------------------------
# Writers (tests only)
# --------------------------------------------------------------------------------------

_GUID_TAIL = b"\x00\x00\x00\x00\x10\x00\x80\x00\x00\xaa\x00\x38\x9b\x71"


def wav_bytes(data: bytes, *, tag=1, bits=16, channels=2, rate=62500, extensible=False,
              rf64=False, extra_chunks=b"", data_size=None):
    """A WAVE file around ``data`` (interleaved frames), optionally extensible or RF64."""
    align = channels * bits // 8
    if extensible:
        fmt = struct.pack("<HHIIHH", 0xFFFE, channels, rate, rate * align, align, bits)
        fmt += struct.pack("<HHI", 22, bits, 3) + struct.pack("<H", tag) + _GUID_TAIL
    else:
        fmt = struct.pack("<HHIIHH", tag, channels, rate, rate * align, align, bits)
    size = len(data) if data_size is None else data_size
    body = b"fmt " + struct.pack("<I", len(fmt)) + fmt + extra_chunks
    if rf64:
        ds64 = struct.pack("<QQQI", 0, size, size // align, 0)
        body = b"ds64" + struct.pack("<I", len(ds64)) + ds64 + body
        body += b"data" + struct.pack("<I", 0xFFFFFFFF) + data
    else:
        body += b"data" + struct.pack("<I", size) + data
    if len(data) % 2:
        body += b"\x00"
    return (b"RF64" if rf64 else b"RIFF") + struct.pack("<I", 4 + len(body)) + b"WAVE" + body


def int_samples(a, bits, scale=SCALE):
    fs = 2 ** (bits - 1)
    return np.clip(np.round(a / scale * fs), -fs, fs - 1).astype(np.int64)


def wav_frames(u, x, kind):
    """Interleaved little-endian frames of u, x: kind in int16, int24, int32, float32, float64."""
    if kind.startswith("float"):
        return np.column_stack([u, x]).astype("<f4" if kind == "float32" else "<f8").tobytes()
    bits = int(kind[3:])
    s = np.column_stack([int_samples(u, bits), int_samples(x, bits)])
    if bits == 24:
        return s.astype("<i4").view(np.uint8).reshape(len(u), 2, 4)[:, :, :3].tobytes()
    return s.astype("<i2" if bits == 16 else "<i4").tobytes()


def write_wav(path, u, x, kind, **kw):
    tag = 3 if kind.startswith("float") else 1
    bits = {"int16": 16, "int24": 24, "int32": 32, "float32": 32, "float64": 64}[kind]
    path.write_bytes(wav_bytes(wav_frames(u, x, kind), tag=tag, bits=bits, **kw))
    return path


def write_csv(path, u, x, header="u,x", extra=False):
    lines = [header]
    for a, b in zip(u.tolist(), x.tolist()):
        lines.append(f"{b!r},7,{a!r}" if extra else f"{a!r},{b!r}")
    path.write_text("\n".join(lines) + "\n")
    return path


def write_npy(path, u, x, structured=False):
    if structured:
        a = np.zeros(len(u), dtype=[("t", "<i8"), ("x", "<f8"), ("u", ">f8")])
        a["t"], a["u"], a["x"] = np.arange(len(u)), u, x
    else:
        a = np.column_stack([u, x])
    np.save(path, a)
    return path


def write_h5(path, u, x, ts=None, ts_as="attr", dtype="f8", chunks=(256,)):
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as f:
        f.create_dataset("u", data=np.asarray(u, dtype=dtype), chunks=chunks)
        f.create_dataset("x", data=np.asarray(x, dtype=dtype), chunks=chunks)
        if ts is not None:
            if ts_as == "attr":
                f.attrs["ts"] = ts
            else:
                f["ts"] = ts
    return path


def write_npz_deflated(path, arrays, level=1):
    """Like np.savez_compressed, at a faster deflate level (same format)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for key, a in arrays.items():
            with zf.open(key + ".npy", "w", force_zip64=True) as fp:
                np.lib.format.write_array(fp, np.asanyarray(a), allow_pickle=False)
    return path


# --------------------------------------------------------------------------------------
# Round trips
# --------------------------------------------------------------------------------------

FLOAT_FORMATS = ["npz", "npz-compressed", "npz-written", "npy", "npy-fortran", "npy-structured", "csv",
                 "csv-extra", "wav-float32", "wav-float64", "wav-float32-ext", "wav-float64-rf64",
                 "h5", "hdf5-float32"]
INT_WAVS = ["int16", "int24", "int32"]


def write_any(tmp_path, kind, u, x):
    """Write u, x as ``kind``; returns (path, expected ts, expected format)."""
    if kind == "npz":
        p = tmp_path / "rec.npz"
        np.savez(p, u=u, x=x)
        return p, None, "npz"
    if kind == "npz-compressed":
        p = tmp_path / "rec.npz"
        np.savez_compressed(p, x=x, u=u, ts=TS)
        return p, TS, "npz"
    if kind == "npz-written":
        return write_npz(tmp_path / "rec.npz", u, x), TS, "npz"
    if kind == "npy":
        return write_npy(tmp_path / "rec.npy", u, x), None, "npy"
    if kind == "npy-fortran":
        p = tmp_path / "rec.NPY"  # extension case does not matter
        with open(p, "wb") as f:
            np.save(f, np.asfortranarray(np.column_stack([u, x])))
        return p, None, "npy"
    if kind == "npy-structured":
        return write_npy(tmp_path / "rec.npy", u, x, structured=True), None, "npy"
    if kind == "csv":
        return write_csv(tmp_path / "rec.csv", u, x), None, "csv"
    if kind == "csv-extra":
        return write_csv(tmp_path / "rec.csv", u, x, header="x , t,u", extra=True), None, "csv"
    if kind.startswith("wav-"):
        parts = kind.split("-")
        kw = {"extensible": "ext" in parts, "rf64": "rf64" in parts}
        return write_wav(tmp_path / "rec.wav", u, x, parts[1], **kw), 1 / 62500, "wav"
    if kind == "h5":
        return write_h5(tmp_path / "rec.h5", u, x, ts=TS), TS, "hdf5"
    if kind == "hdf5-float32":
        return write_h5(tmp_path / "rec.hdf5", u, x, ts=TS, ts_as="dataset", dtype="f4"), TS, "hdf5"
    raise AssertionError(kind)


def assert_bits(a, b):
    assert a.dtype == np.float64 and a.ndim == 1 and a.flags.c_contiguous and a.flags.writeable
    assert a.tobytes() == np.asarray(b, dtype=np.float64).tobytes()


@pytest.mark.parametrize("kind", FLOAT_FORMATS)
def test_float_formats_read_back_bit_for_bit(tmp_path, ux, kind):
    u, x = ux
    path, ts, fmt = write_any(tmp_path, kind, u, x)
    rec = open_recording(path)
    assert (rec.format, rec.n, rec.ts, rec.path) == (fmt, N, ts, path)
    ru, rx = rec.read()
    assert_bits(ru, u)
    assert_bits(rx, x)


def test_wav_ts_is_the_cards_ts(tmp_path, ux):
    rec = open_recording(write_wav(tmp_path / "rec.wav", *ux, "float32"))
    assert rec.ts == TS == 1.6e-5


@pytest.mark.parametrize("kind", INT_WAVS)
@pytest.mark.parametrize("extensible", [False, True])
def test_integer_wav_within_half_a_step(tmp_path, ux, kind, extensible):
    u, x = ux
    bits = int(kind[3:])
    rec = open_recording(write_wav(tmp_path / "rec.wav", u, x, kind, extensible=extensible), scale=SCALE)
    assert (rec.format, rec.n, rec.ts, rec.scale) == ("wav", N, 1 / 62500, SCALE)
    ru, rx = rec.read()
    half_step = 0.5 * SCALE / 2 ** (bits - 1)
    for got, want in ((ru, u), (rx, x)):
        assert got.dtype == np.float64
        assert np.max(np.abs(got - want)) <= half_step * (1 + 1e-9)
        # exactly sample / full_scale * scale
        assert_bits(got, int_samples(want, bits) / 2.0 ** (bits - 1) * SCALE)


def test_integer_wav_full_scale_extremes(tmp_path):
    for bits in (16, 24, 32):
        fs = 2 ** (bits - 1)
        s = np.array([[-fs, fs - 1], [0, -1], [1, 0]])
        if bits == 24:
            data = s.astype("<i4").view(np.uint8).reshape(3, 2, 4)[:, :, :3].tobytes()
        else:
            data = s.astype("<i2" if bits == 16 else "<i4").tobytes()
        p = tmp_path / f"e{bits}.wav"
        p.write_bytes(wav_bytes(data, bits=bits))
        u, x = open_recording(p, scale=3.0).read()
        np.testing.assert_array_equal(u, np.array([-fs, 0, 1]) / fs * 3.0)
        np.testing.assert_array_equal(x, np.array([fs - 1, -1, 0]) / fs * 3.0)


@pytest.mark.parametrize("kind", ["int16", "int32", "float32", "float64"])
def test_wav_written_by_scipy(tmp_path, ux, kind):
    u, x = ux
    if kind.startswith("int"):
        bits = int(kind[3:])
        data = np.column_stack([int_samples(u, bits), int_samples(x, bits)]).astype(kind)
        scale = SCALE
    else:
        data = np.column_stack([u, x]).astype(kind)
        scale = None
    p = tmp_path / "rec.wav"
    scipy.io.wavfile.write(p, 62500, data)
    ru, rx = open_recording(p, scale=scale).read()
    want = data.astype(np.float64) / (2.0 ** (bits - 1) / SCALE if kind.startswith("int") else 1.0)
    assert_bits(ru, want[:, 0])
    assert_bits(rx, want[:, 1])


def test_our_24_bit_writer_agrees_with_scipy(tmp_path, ux):
    p = write_wav(tmp_path / "rec.wav", *ux, "int24")
    rate, s = scipy.io.wavfile.read(p)
    assert rate == 62500
    ru, _ = open_recording(p, scale=SCALE).read()
    assert_bits(ru, (s[:, 0] >> 8) / 2.0**23 * SCALE)


def test_float_wav_scale_multiplies(tmp_path, ux):
    u, x = ux
    ru, rx = open_recording(write_wav(tmp_path / "rec.wav", u, x, "float64"), scale=0.5).read()
    assert_bits(ru, u * 0.5)
    assert_bits(rx, x * 0.5)


def test_wav_with_other_chunks_and_odd_padding(tmp_path, ux):
    u, x = ux
    junk = b"LIST" + struct.pack("<I", 5) + b"abcde" + b"\x00"  # odd size, padded
    p = write_wav(tmp_path / "rec.wav", u, x, "float32", extra_chunks=junk)
    assert_bits(open_recording(p).read()[1], x)


def test_npz_h5_ts_from_file(tmp_path, ux):
    u, x = ux
    p = tmp_path / "slow.npz"
    np.savez(p, u=u, x=x, ts=np.array([2e-5]))
    assert open_recording(p).ts == 2e-5  # reported as stored; not compared with TS
    pytest.importorskip("h5py")
    assert open_recording(write_h5(tmp_path / "a.h5", u, x)).ts is None
    assert open_recording(write_h5(tmp_path / "b.h5", u, x, ts=2e-5, ts_as="dataset")).ts == 2e-5


def test_write_npz_is_uncompressed_float64_with_ts(tmp_path, ux):
    u, x = ux
    p = write_npz(tmp_path / "sim", u.astype(np.float32), list(x))  # no extension added
    assert p == tmp_path / "sim" and p.exists()
    with zipfile.ZipFile(p) as zf:
        assert sorted(zf.namelist()) == ["ts.npy", "u.npy", "x.npy"]
        assert all(i.compress_type == zipfile.ZIP_STORED for i in zf.infolist())
    with np.load(p) as d:
        assert d["u"].dtype == np.float64 and d["ts"] == TS
        assert_bits(d["u"], u)
        assert_bits(d["x"], x)


@pytest.mark.parametrize(
    "u, x, ts, field",
    [
        (np.zeros(3), np.zeros(4), TS, "differ in length"),
        (np.zeros((3, 2)), np.zeros(3), TS, "u: must be 1-D"),
        (np.zeros(3), np.array([0, np.nan, 0]), TS, "x: NaN or Inf at sample 1"),
        (np.zeros(0), np.zeros(0), TS, "no samples"),
        (np.zeros(3), ["a", "b", "c"], TS, "x: must be numbers"),
        (np.zeros(3), np.zeros(3), -1.0, "ts: must be finite and > 0"),
    ],
)
def test_write_npz_refuses(tmp_path, u, x, ts, field):
    with pytest.raises(ValueError, match=field):
        write_npz(tmp_path / "r.npz", u, x, ts=ts)
    assert not (tmp_path / "r.npz").exists()


# --------------------------------------------------------------------------------------
# Chunking
# --------------------------------------------------------------------------------------

CHUNKED = ["npz", "npz-compressed", "npy-structured", "csv-extra", "wav-float32", "h5"]


@pytest.mark.parametrize("kind", CHUNKED + ["wav-int24"])
def test_chunking_gives_the_same_data(tmp_path, ux, kind):
    u, x = ux
    if kind == "wav-int24":
        path, scale = write_wav(tmp_path / "rec.wav", u, x, "int24"), SCALE
    else:
        path, scale = write_any(tmp_path, kind, u, x)[0], None
    whole_u, whole_x = open_recording(path, scale=scale).read()
    for chunk in (1, 7, 1000, N, N + 5):
        rec = open_recording(path, scale=scale, chunk=chunk)
        pieces = list(rec.chunks())
        sizes = [len(a) for a, _ in pieces]
        assert all(s == chunk for s in sizes[:-1]) and 0 < sizes[-1] <= chunk and sum(sizes) == N
        assert all(len(a) == len(b) for a, b in pieces)
        assert_bits(np.concatenate([a for a, _ in pieces]), whole_u)
        assert_bits(np.concatenate([b for _, b in pieces]), whole_x)
    # chunks() restarts from the beginning each time, and takes its own chunk size
    rec = open_recording(path, scale=scale, chunk=7)
    first = next(iter(rec.chunks()))[0]
    assert len(first) == 7 and len(next(iter(rec.chunks(chunk=3)))[0]) == 3
    assert_bits(first, whole_u[:7])


@pytest.mark.parametrize("chunk", [0, -1, 2.5, True, "10"])
def test_bad_chunk_size(tmp_path, ux, chunk):
    p = write_npz(tmp_path / "rec.npz", *ux)
    with pytest.raises(ValueError, match="chunk: must be a positive integer"):
        open_recording(p, chunk=chunk)
    with pytest.raises(ValueError, match="chunk: must be a positive integer"):
        next(open_recording(p).chunks(chunk))


# --------------------------------------------------------------------------------------
# Memory: a ~40 MB npz streams in a few chunks
# --------------------------------------------------------------------------------------

BIG_N = 2_500_000  # u and x float64: 40 MB
BIG_CHUNK = 100_000


@pytest.fixture(scope="module")
def big_npz(tmp_path_factory):
    d = tmp_path_factory.mktemp("big")
    rng = np.random.default_rng(3)
    u, x = rng.standard_normal(BIG_N), rng.standard_normal(BIG_N)
    sums = (float(np.sum(u[::1000])), float(np.sum(x[-1000:])))
    files = {"stored": write_npz(d / "big.npz", u, x),
             "deflated": write_npz_deflated(d / "bigz.npz", {"u": u, "x": x, "ts": np.float64(TS)})}
    del u, x
    return files, sums


@pytest.mark.parametrize("which", ["stored", "deflated"])
def test_big_npz_streams_in_bounded_memory(big_npz, which):
    files, (su, sx) = big_npz
    path = files[which]
    data_bytes = BIG_N * 2 * 8
    chunk_bytes = BIG_CHUNK * 2 * 8  # u and x of one chunk
    tracemalloc.start()
    try:
        rec = open_recording(path, chunk=BIG_CHUNK)
        n = 0
        tail = []
        acc = 0.0
        for u, x in rec.chunks():
            acc += float(np.sum(u[(-n) % 1000::1000]))
            n += len(u)
            tail = x[-1000:].copy()
            del u, x
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert n == BIG_N and rec.ts == TS
    assert acc == pytest.approx(su, rel=1e-12) and float(np.sum(tail)) == pytest.approx(sx, rel=1e-12)
    assert peak < 4 * chunk_bytes, f"peak {peak / 1e6:.1f} MB for chunks of {chunk_bytes / 1e6:.1f} MB"
    assert peak < data_bytes / 10


# --------------------------------------------------------------------------------------
# Bad files: one RecordingError line naming the file and the problem
# --------------------------------------------------------------------------------------


def refused(path, problem, *, when="open", **kw):
    """Assert open_recording (or reading, if when="read") raises RecordingError with ``problem``."""
    with pytest.raises(RecordingError) as e:
        rec = open_recording(path, **kw)
        assert when == "read", f"opened: {rec!r}"
        rec.read()
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: "), msg
    assert path.name in msg
    assert problem in msg, msg
    return msg


def test_unknown_or_missing_extension(tmp_path):
    p = tmp_path / "rec.bin"
    p.write_bytes(b"\x00" * 10)
    msg = refused(p, "not a recording (unknown extension .bin; expected .npz, .npy, .csv, .wav, .h5/.hdf5, .mat)")
    assert msg == f"{p}: not a recording (unknown extension .bin; expected .npz, .npy, .csv, .wav, .h5/.hdf5, .mat)"
    refused(tmp_path / "rec", "not a recording (no extension")


def test_missing_file_directory_and_misplaced_scale(tmp_path, ux):
    refused(tmp_path / "none.npz", "cannot open (No such file or directory)")
    (tmp_path / "dir.csv").mkdir()
    refused(tmp_path / "dir.csv", "is a directory")
    p = write_npz(tmp_path / "rec.npz", *ux)
    refused(p, "--scale applies to WAV recordings only", scale=1.0)
    w = write_wav(tmp_path / "rec.wav", *ux, "int16")
    for bad in (0.0, -1.0, float("nan"), float("inf"), "abc"):
        refused(w, "scale must be", scale=bad)


def test_npz_bad(tmp_path, ux):
    u, x = ux
    p = tmp_path / "rec.npz"
    np.savez(p, u=u)
    assert refused(p, "key 'x' missing") == f"{p}: key 'x' missing (npz needs keys u and x; has u)"
    np.savez(p, u=u, x=x[:-1])
    assert refused(p, "u and x differ in length") == f"{p}: u and x differ in length ({N} and {N - 1})"
    np.savez(p, u=np.column_stack([u, x]), x=x)
    refused(p, f"u must be 1-D, got shape ({N}, 2)")
    np.savez(p, u=u + 1j, x=x)
    refused(p, "u has dtype complex128, expected real numbers")
    np.savez(p, u=u, x=np.array(["a"] * N))
    refused(p, "x has dtype <U1, expected real numbers")
    np.savez(p, u=np.array([{"a": 1}] * N, dtype=object), x=x)
    refused(p, "u has dtype object, expected real numbers")
    np.savez(p, u=u, x=x, ts=-TS)
    refused(p, "ts must be finite and > 0 (s), got -1.6e-05")
    np.savez(p, u=u, x=x, ts=[TS, TS])
    refused(p, "ts must be one positive number (s)")
    np.savez(p, u=u[:0], x=x[:0])
    refused(p, "no samples (empty recording)")
    p.write_text("u,x\n1,2\n")
    refused(p, "not an npz archive (not a zip file, or truncated)")


def test_npz_nonfinite_reported_with_global_index_while_streaming(tmp_path, ux):
    u, x = ux[0].copy(), ux[1].copy()
    x[1234] = np.nan
    u[1500] = np.inf
    p = tmp_path / "rec.npz"
    np.savez_compressed(p, u=u, x=x)
    rec = open_recording(p, chunk=1000)  # values are not checked when opening
    it = rec.chunks()
    first_u, _ = next(it)  # the first chunk is clean and delivered
    assert_bits(first_u, u[:1000])
    with pytest.raises(RecordingError) as e:
        next(it)
    assert str(e.value) == f"{p}: x is NaN or Inf at sample 1234"
    x[1234] = 0.0
    np.savez(p, u=u, x=x)
    refused(p, "u is NaN or Inf at sample 1500", when="read")


def test_npz_truncated_and_corrupt(tmp_path, ux):
    u, x = ux
    p = tmp_path / "rec.npz"
    for saver in (np.savez, np.savez_compressed):
        saver(p, u=u, x=x)
        good = p.read_bytes()
        p.write_bytes(good[: len(good) // 2])
        refused(p, "not an npz archive (not a zip file, or truncated)")
        p.write_bytes(good[:-10])
        refused(p, "not an npz archive")
    # flipped bytes in the middle of a compressed member: zlib or the CRC catches it
    np.savez_compressed(p, u=u, x=x)
    b = bytearray(p.read_bytes())
    b[3000:3010] = bytes(10)
    p.write_bytes(bytes(b))
    refused(p, "corrupt npz", when="read")


def test_npz_member_size_disagrees_with_header(tmp_path, ux):
    u, x = ux
    p = tmp_path / "rec.npz"
    bio = io.BytesIO()
    np.lib.format.write_array(bio, u)
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("u.npy", bio.getvalue()[:-8])
        zf.writestr("x.npy", bio.getvalue())
    refused(p, f"member u.npy holds {len(bio.getvalue()) - 8} bytes, its header declares "
               f"{len(bio.getvalue())} (truncated)")
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("u.npy", b"not an npy")
        zf.writestr("x.npy", bio.getvalue())
    refused(p, "u is not a .npy array")


def test_npy_bad(tmp_path, ux):
    u, x = ux
    p = tmp_path / "rec.npy"
    np.save(p, np.column_stack([u, x, x]))
    refused(p, f"expected an (N, 2) array with columns u, x or a 1-D structured array with fields u and x, "
               f"got shape ({N}, 3)")
    np.save(p, u)
    refused(p, f"got shape ({N},)")
    np.save(p, np.zeros(4, dtype=[("u", "f8"), ("y", "f8")]))
    refused(p, "field 'x' missing (structured .npy needs fields u and x; has u, y)")
    np.save(p, np.zeros((4, 2), dtype=complex))
    refused(p, "array has dtype complex128")
    np.save(p, np.zeros((0, 2)))
    refused(p, "no samples (empty recording)")
    np.save(p, np.column_stack([u, x]))
    good = p.read_bytes()
    p.write_bytes(good[:-5])
    refused(p, "(truncated)")
    p.write_bytes(good[:40])
    refused(p, "bad .npy header")
    p.write_bytes(b"hello")
    refused(p, "file is not a .npy array")
    xb = x.copy()
    xb[77] = -np.inf
    np.save(p, np.column_stack([u, xb]))
    refused(p, "x is NaN or Inf at sample 77", when="read")


def test_csv_bad(tmp_path, ux):
    u, x = ux
    p = tmp_path / "rec.csv"
    p.write_text("u,y\n1,2\n")
    assert refused(p, "column 'x' missing") == f"{p}: column 'x' missing (header must be u,x)"
    p.write_text("")
    refused(p, "empty file (header must be u,x)")
    p.write_text("u,x\n\n")
    refused(p, "no samples (empty recording)")
    p.write_text("0.1,0.2\n0.3,0.4\n")
    refused(p, "no header line (header must be u,x; first line is '0.1,0.2')")
    p.write_text("u,x,u\n1,2,3\n")
    refused(p, "column 'u' appears twice")
    p.write_text("u,x\n1,2\n3\n")
    refused(p, "line 3 has 1 fields, the header has 2")
    p.write_bytes(b"u,x\n\xff\xfe,1\n")
    refused(p, "not a text file (not UTF-8)")
    lines = ["x,u"] + [f"{b!r},{a!r}" for a, b in zip(u.tolist(), x.tolist())]
    lines[1500] = "0.5,abc"
    p.write_text("\n".join(lines))
    refused(p, "line 1501: column 'u' is 'abc', not a number", when="read")
    lines[1500] = ",0.5"
    p.write_text("\n".join(lines))
    refused(p, "line 1501: column 'x' is empty", when="read")
    lines[1500] = "nan,0.5"
    p.write_text("\n".join(lines))
    refused(p, "x is NaN or Inf at sample 1499", when="read")


def test_csv_details(tmp_path):
    p = tmp_path / "rec.csv"
    p.write_bytes(b'\xef\xbb\xbf"u", "x"\r\n 1.5 , -2e-3\r\n\r\n3,4\r\n')  # BOM, quotes, CRLF, blank line
    rec = open_recording(p, chunk=1)
    assert rec.n == 2 and rec.ts is None
    u, x = rec.read()
    np.testing.assert_array_equal(u, [1.5, 3.0])
    np.testing.assert_array_equal(x, [-2e-3, 4.0])


def test_wav_bad(tmp_path, ux):
    u, x = ux
    p = tmp_path / "rec.wav"
    frames = wav_frames(u, x, "int16")
    p.write_bytes(wav_bytes(frames, rate=0))
    assert refused(p, "sample rate", scale=1.0) == f"{p}: sample rate 0 Hz in the fmt chunk"
    p.write_bytes(wav_bytes(frames, channels=1))
    assert refused(p, "1 channel", scale=1.0) == f"{p}: 1 channel, expected 2 (channel 0 = u, channel 1 = x)"
    p.write_bytes(wav_bytes(frames[: len(frames) // 4 * 3 // 6 * 6], channels=3))
    refused(p, "3 channels, expected 2", scale=1.0)
    p.write_bytes(wav_bytes(frames))
    assert refused(p, "integer WAV needs --scale") == f"{p}: integer WAV needs --scale (V per full scale)"
    good = wav_bytes(frames)
    p.write_bytes(good[:-101])
    refused(p, f"truncated: the data chunk declares {len(frames)} bytes, the file holds {len(frames) - 101}",
            scale=1.0)
    p.write_bytes(good[:30])
    refused(p, "truncated in the fmt chunk", scale=1.0)
    p.write_bytes(good[:36])
    refused(p, "no data chunk", scale=1.0)
    p.write_bytes(good[:8])
    refused(p, "not a WAV file (shorter than a RIFF header)", scale=1.0)
    p.write_bytes(b"RIFX" + good[4:])
    refused(p, "big-endian WAV (RIFX) not supported", scale=1.0)
    p.write_bytes(b"OggS" + b"\x00" * 100)
    refused(p, "not a WAV file (no RIFF/WAVE header)")
    p.write_bytes(wav_bytes(frames[:-1]))
    refused(p, "not a whole number of 4-byte frames", scale=1.0)
    p.write_bytes(wav_bytes(frames[: len(frames) // 2], bits=8))
    refused(p, "8-bit integer PCM not supported", scale=1.0)
    p.write_bytes(wav_bytes(frames, tag=3, bits=16))
    refused(p, "16-bit float not supported")
    p.write_bytes(wav_bytes(frames, tag=2, bits=16))
    refused(p, "WAV format tag 0x0002 not supported")
    p.write_bytes(wav_bytes(b""))
    refused(p, "no samples (empty recording)", scale=1.0)
    p.write_bytes(wav_bytes(frames, data_size=0xFFFFFFFF))  # an unfinished recorder's placeholder
    refused(p, "truncated: the data chunk declares 4294967295 bytes", scale=1.0)
    xb = x.copy()
    xb[999] = np.inf
    write_wav(p, u, xb, "float32")
    refused(p, "x is NaN or Inf at sample 999", when="read")


def test_hdf5_bad(tmp_path, ux):
    h5py = pytest.importorskip("h5py")
    u, x = ux
    p = tmp_path / "rec.h5"
    with h5py.File(p, "w") as f:
        f["x"] = x
    assert refused(p, "dataset 'u' missing").startswith(f"{p}: dataset 'u' missing")
    with h5py.File(p, "w") as f:
        f["u"], f["x"] = u, x[:-1]
    assert refused(p, "u and x differ") == f"{p}: u and x differ in length ({N} and {N - 1})"
    with h5py.File(p, "w") as f:
        f["u"], f["x"] = np.column_stack([u, x]), x
    refused(p, f"u must be a vector, of shape (N,), (1, N) or (N, 1), got shape ({N}, 2)")
    with h5py.File(p, "w") as f:
        f.create_group("u")
        f["x"] = x
    refused(p, "'u' is a group, expected a dataset")
    with h5py.File(p, "w") as f:
        f["u"], f["x"] = u, x.astype(complex)
    refused(p, "x has dtype complex128")
    write_h5(p, u[:0], x[:0], chunks=None)
    refused(p, "no samples (empty recording)")
    with h5py.File(p, "w") as f:
        f["u"], f["x"] = u, x
        f.attrs["ts"] = TS
        f["ts"] = 2 * TS
    refused(p, "ts attribute (1.6e-05 s) and ts dataset (3.2e-05 s) disagree")
    write_h5(p, u, x, ts=0.0)
    refused(p, "ts must be finite and > 0")
    good = write_h5(p, u, x).read_bytes()
    p.write_bytes(good[: len(good) // 2])
    refused(p, "", when="read")
    p.write_text("u,x\n")
    refused(p, "not an HDF5 file, or truncated")
    xb = x.copy()
    xb[5] = np.nan
    write_h5(p, u, xb)
    refused(p, "x is NaN or Inf at sample 5", when="read")


def test_hdf5_without_h5py(tmp_path, monkeypatch):
    p = tmp_path / "rec.hdf5"
    p.write_bytes(b"\x89HDF\r\n\x1a\n")
    monkeypatch.setitem(sys.modules, "h5py", None)  # import h5py -> ImportError
    assert refused(p, "needs h5py") == f'{p}: reading HDF5 needs h5py: pip install "resotrack[hdf5]"'


@pytest.mark.parametrize("kind", ["npz", "npz-compressed", "npy", "npy-structured", "csv", "wav-float32",
                                  "wav-int24", "h5"])
def test_damaged_files_never_escape_as_other_errors(tmp_path, ux, kind):
    """Truncated at many points and with bytes overwritten: a clean read or a RecordingError, nothing else."""
    u, x = ux[0][:300], ux[1][:300]
    if kind == "wav-int24":
        path, scale = write_wav(tmp_path / "rec.wav", u, x, "int24"), SCALE
    else:
        if kind == "h5":
            pytest.importorskip("h5py")
        path, scale = write_any(tmp_path, kind, u, x)[0], None
    good = path.read_bytes()
    rng = np.random.default_rng(5)
    damaged = [good[:k] for k in np.unique(np.linspace(0, len(good) - 1, 40).astype(int))]
    if kind != "h5":  # overwriting bytes of an HDF5 file is left to the HDF5 library's own checks
        for _ in range(40):
            b = bytearray(good)
            at = rng.integers(0, len(b), size=rng.integers(1, 4))
            for i in at:
                b[i] = int(rng.integers(0, 256))
            damaged.append(bytes(b))
    for data in damaged:
        path.write_bytes(data)
        try:
            rec = open_recording(path, scale=scale, chunk=64)
            for a, b in rec.chunks():
                assert a.dtype == b.dtype == np.float64 and len(a) == len(b)
        except RecordingError as e:
            assert "\n" not in str(e) and str(e).startswith(f"{path}: ")


# --------------------------------------------------------------------------------------
# Any rate; MATLAB's files; vectors in either orientation; the loop that made a recording
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("rate", [48_000, 250_000, 500_000])
def test_wav_at_its_own_rate(tmp_path, ux, rate):
    u, x = ux
    p = tmp_path / "r.wav"
    scipy.io.wavfile.write(p, rate, np.column_stack([u, x]))
    rec = open_recording(p)
    assert rec.ts == 1.0 / rate
    assert_bits(rec.read()[1], x)


def write_mat73(path, variables):
    """A MATLAB v7.3 file as MATLAB writes it: HDF5 after a 512-byte header, each
    MATLAB m-by-n array stored transposed, as an HDF5 (n, m) dataset."""
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w", userblock_size=512) as f:
        for name, a in variables.items():
            a = np.atleast_2d(np.asarray(a, dtype=float))
            f.create_dataset(name, data=a.T, chunks=True if a.size > 1 else None)
            f[name].attrs["MATLAB_class"] = np.bytes_(b"double")
    text = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Wed Dec 16 12:00:00 2026 HDF5 schema 1.00 ."
    with open(path, "r+b") as fp:
        fp.write(text.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02" + b"IM")
    return path


MAT_CASES = ["v5-row", "v5-column", "v5-single-fs", "v4-ts", "v73-row", "v73-column-Ts"]


def write_mat(tmp_path, kind, u, x):
    """``kind``: version, orientation, dtype and rate variable; returns (path, expected ts)."""
    p = tmp_path / "rec.mat"
    if kind == "v5-row":
        scipy.io.savemat(p, {"u": u[None, :], "x": x[None, :], "fs": 250e3, "note": "lab"})
        return p, 1 / 250e3
    if kind == "v5-column":
        scipy.io.savemat(p, {"u": u[:, None], "x": x[:, None], "ts": 4e-6}, oned_as="column")
        return p, 4e-6
    if kind == "v5-single-fs":
        scipy.io.savemat(p, {"u": u.astype(np.float32), "x": x.astype(np.float32), "fs": 62500.0}, do_compression=True)
        return p, 1 / 62500
    if kind == "v4-ts":
        scipy.io.savemat(p, {"u": u[:, None], "x": x[:, None], "Ts": 2e-6}, format="4")
        return p, 2e-6
    if kind == "v73-row":
        return write_mat73(p, {"u": u[None, :], "x": x[None, :], "fs": 125e3}), 1 / 125e3
    if kind == "v73-column-Ts":
        return write_mat73(p, {"u": u[:, None], "x": x[:, None], "Ts": 1e-5}), 1e-5
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", MAT_CASES)
def test_matlab_files_read_back_with_their_rate(tmp_path, ux, kind):
    u, x = ux
    p, ts = write_mat(tmp_path, kind, u, x)
    rec = open_recording(p, chunk=777)
    assert (rec.format, rec.n) == ("mat", N)
    assert rec.ts == pytest.approx(ts, rel=1e-12)
    ru, rx = rec.read()
    assert_bits(ru, u)  # ux are exact in float32, so the single-precision file is lossless too
    assert_bits(rx, x)


def test_matlab_file_without_a_rate_and_hdf5_orientation(tmp_path, ux):
    u, x = ux
    p = tmp_path / "norate.mat"
    scipy.io.savemat(p, {"u": u, "x": x})
    assert open_recording(p).ts is None
    h5py = pytest.importorskip("h5py")
    for shape in ((1, N), (N, 1)):
        q = tmp_path / f"r{shape[0]}.h5"
        with h5py.File(q, "w") as f:
            f["u"], f["x"] = u.reshape(shape), x.reshape(shape)
            f.attrs["fs"] = 50e3
        rec = open_recording(q, chunk=300)
        assert rec.ts == 1 / 50e3
        assert_bits(rec.read()[0], u)


@pytest.mark.parametrize("variables, problem", [
    ({"x": np.zeros(5)}, "variable 'u' missing (a .mat recording needs variables u and x; has x)"),
    ({"u": np.zeros(5), "y": np.zeros(5)}, "variable 'x' missing"),
    ({"u": np.zeros((3, 4)), "x": np.zeros(12)}, "u must be a vector, of shape (N,), (1, N) or (N, 1), got shape (3, 4)"),
    ({"u": np.zeros(5), "x": np.zeros(6)}, "u and x differ in length (5 and 6)"),
    ({"u": np.zeros(5), "x": np.zeros(5, complex)}, "x has dtype complex128"),
    ({"u": np.zeros(5), "x": np.array(["abcde"])}, "x is a MATLAB char"),
    ({"u": np.zeros(5), "x": np.zeros(5), "fs": -1.0}, "fs must be finite and > 0 (Hz), got -1.0"),
    ({"u": np.zeros(5), "x": np.zeros(5), "fs": 1e5, "ts": 2e-5}, "ts (2e-05 s) and fs (100000.0 Hz) disagree"),
    ({"u": np.zeros(5), "x": np.zeros(5), "ts": np.zeros(3)}, "ts must be one positive number (s)"),
])
@pytest.mark.parametrize("version", ["v5", "v7.3"])
def test_bad_matlab_files(tmp_path, variables, problem, version):
    p = tmp_path / "bad.mat"
    if version == "v5":
        scipy.io.savemat(p, variables)
    else:
        if any(np.asarray(v).dtype.kind not in "fiu" for v in variables.values()):
            pytest.skip("MATLAB's complex and char HDF5 layouts are not written here")
        write_mat73(p, variables)
    refused(p, problem)


def test_not_a_matlab_file(tmp_path):
    p = tmp_path / "r.mat"
    p.write_bytes(b"\x00" * 200)
    refused(p, "")
    p.write_text("u,x\n1,2\n")
    refused(p, "")


def test_sampling_time_is_stored_or_given_never_assumed(tmp_path, ux):
    from resotrack.recording import sampling_time

    u, x = ux
    stored = open_recording(write_npz(tmp_path / "r.npz", u, x, ts=4e-6))
    assert sampling_time(stored) == 4e-6 and sampling_time(stored, 4e-6) == 4e-6
    with pytest.raises(RecordingError, match=r"--rate 62500 Hz contradicts the rate stored in the file, 250000 Hz"):
        sampling_time(stored, 1.6e-5)
    bare = open_recording(write_npy(tmp_path / "r.npy", u, x))
    with pytest.raises(RecordingError, match=r"r\.npy: this npy recording stores no sample rate: give it \(--rate HZ"):
        sampling_time(bare)
    assert sampling_time(bare, 4e-6) == 4e-6
    with pytest.raises(ValueError, match="^ts: must be a finite number > 0"):
        sampling_time(bare, -1.0)


def test_the_loop_description_round_trips_and_a_bad_one_is_refused(tmp_path, ux):
    from resotrack.recording import LOOP_KEYS, RecordingWriter

    u, x = ux
    loop = {k: None for k in LOOP_KEYS} | {"mode": "fixed", "device": {"resonance": 1.0}}
    a = open_recording(write_npz(tmp_path / "a.npz", u, x, loop=loop))
    w = RecordingWriter(tmp_path / "b.npz", N, TS, loop=loop)
    w.write(u, x)
    b = open_recording(w.close())
    assert a.loop == b.loop == loop
    assert open_recording(write_npz(tmp_path / "c.npz", u, x)).loop is None
    with pytest.raises(ValueError, match="^loop: missing"):
        write_npz(tmp_path / "d.npz", u, x, loop={"mode": "fixed"})
    np.savez(tmp_path / "e.npz", u=u, x=x, loop=np.array("{not json"))
    refused(tmp_path / "e.npz", "loop: not resotrack's loop description")
