"""Recorded drive-loop data in: reading u and x from a file in bounded memory, and writing .npz.

This module owns the recording formats and their checks: ``open_recording``
(one reader for .npz, .npy, .csv, .wav, .h5/.hdf5 and MATLAB's .mat), the
``Recording`` it returns (length, sampling time, chunk iterator, the loop that
made it), ``RecordingError`` (every problem with a file, as one line naming the
file), ``sampling_time`` (the rate stored or given, never assumed), and
``write_npz``/``RecordingWriter`` (the format ``resotrack simulate --record``
writes).

Convention
----------
A recording holds two signals sampled every ts seconds (any rate: the file's
own, or the one given for a format that stores none), both in V:

* ``u[t]``: the actuation computed at sample t (the value applied after
  saturation), held on the actuator from t until t+1;
* ``x[t]``: the motion measured at sample t.

Row t holds ``u[t]`` and ``x[t]``. A tracker's step t uses ``u[t-1]`` and
``x[t]``: fed chunk by chunk, pass the last u of the previous chunk as
``u_before`` (``Tracker.run(u, x, u_before=...)``; 0.0 for the first chunk).

Formats
-------
``.npz``
    Keys ``u`` and ``x`` (1-D, same length, real numbers), optional ``ts``
    (s, one positive number) and ``loop`` (the JSON description of the
    resotrack loop that made the recording, written by ``simulate --record``:
    its reference was the drive; ``Recording.loop``). Compressed and uncompressed members are both
    streamed from the zip member (the .npy header is read first, then the
    data in chunks), so memory does not grow with the length; the member's
    CRC is checked at its end.
``.npy``
    An (N, 2) array of real numbers, columns u, x, or a 1-D structured array
    with fields ``u`` and ``x`` (other fields ignored); memory-mapped
    (``mmap_mode="r"``). No ts.
``.csv``
    A header line naming the columns, ``u`` and ``x`` among them (any order,
    other columns allowed, no quoting), then one row per sample of
    comma-separated numbers; blank lines are skipped. Meant for short files:
    the file is scanned once when opened (field counts) and parsed chunk by
    chunk when read. No ts.
``.wav``
    Two channels (0 = u, 1 = x) at the file's own sample rate; 16-, 24- or 32-bit
    integer PCM or 32/64-bit IEEE float (also as WAVE_FORMAT_EXTENSIBLE, and
    RF64 for files over 4 GiB). Integer samples become
    ``sample / 2**(bits-1) * scale`` V, and ``scale`` (V per full scale) is
    required; float samples are multiplied by ``scale`` (default 1.0).
    ts = 1 / the header's rate.
``.h5`` / ``.hdf5``
    Root datasets ``u`` and ``x`` (real numbers, same length; vectors of
    shape (N,), (1, N) or (N, 1)), read slice by slice; the sampling time
    from a root attribute or root dataset ``ts``/``Ts`` (s) or ``fs`` (Hz) if
    present (several must agree). Needs h5py (``pip install
    "resotrack[hdf5]"``), imported only when such a file is opened.
``.mat``
    MATLAB's files: variables ``u`` and ``x`` (real vectors, row or column,
    same length) and optionally ``fs`` (Hz) or ``ts``/``Ts`` (s). Version 7.3
    (``save -v7.3``) is HDF5 and is read as above, slice by slice (h5py; MATLAB
    stores a row vector as (N, 1) and a column as (1, N), both accepted).
    Versions 4 to 7 are read through ``scipy.io.loadmat``, which reads a
    variable whole: memory is about 16 bytes per sample (u and x as double)
    plus one chunk, 0.6 GB for 10 minutes at 62.5 kHz; such files cannot hold
    a variable over 2 GB (268 million double samples) anyway. Save longer
    recordings with ``-v7.3``.

What is checked when
--------------------
``open_recording`` checks everything it can without reading the samples:
extension, container structure, keys/columns/datasets, shapes, dtypes,
lengths, sizes against headers (truncation), the stored rate, ``ts`` and
``scale``. Values are checked while streaming: a NaN or Inf, an unparsable
CSV field, or a file that ends early raises ``RecordingError`` from
``Recording.chunks()`` at the chunk that holds it, naming the global sample
index (or CSV line); the caller may already have processed the chunks before
it. ``ts`` from a file is reported as it is (``Recording.ts``, None where the
file stores none); ``sampling_time(rec, ts)`` is the one rule for the rate a
caller uses: the stored one, or the one given when there is none, a given one
that contradicts the stored one refused, and none at all refused (never a
default rate).
"""

from __future__ import annotations

import json
import math
import os
import struct
import zipfile
import zlib
from pathlib import Path
from typing import Callable, Iterator, Optional, Tuple

import numpy as np

from .plant import TS

__all__ = ["RecordingError", "Recording", "open_recording", "sampling_time", "write_npz", "RecordingWriter",
           "FORMATS"]

FORMATS = {".npz": "npz", ".npy": "npy", ".csv": "csv", ".wav": "wav", ".h5": "hdf5", ".hdf5": "hdf5",
           ".mat": "mat"}
"""File extension (lower case) -> ``Recording.format`` (a .mat file is ``"mat"``, v7.3 or not)."""

_EXPECTED = ".npz, .npy, .csv, .wav, .h5/.hdf5, .mat"

RATE_NAMES = {"ts": 1.0, "Ts": 1.0, "fs": -1.0}
"""Names of a stored sampling time in HDF5 and .mat files: ts/Ts in s (power 1), fs in Hz (power -1)."""

Block = Tuple[np.ndarray, np.ndarray]


class RecordingError(ValueError):
    """A recording that cannot be read; the message is one line, ``"<file>: <problem>"``."""


def _one_line(e: BaseException, limit: int = 160) -> str:
    """A foreign exception as one short line: ``"Type: message"``."""
    text = " ".join(str(e).split())
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


class _Fail:
    """Builds ``RecordingError``s that name one file."""

    def __init__(self, path: Path):
        self.name = os.fspath(path)

    def __call__(self, problem: str) -> RecordingError:
        return RecordingError(f"{self.name}: {problem}")


# --------------------------------------------------------------------------------------
# The recording object
# --------------------------------------------------------------------------------------


class Recording:
    """An opened, validated recording; samples are read only by ``chunks()``/``read()``.

    Attributes
    ----------
    path : pathlib.Path
        The file.
    format : str
        ``"npz"``, ``"npy"``, ``"csv"``, ``"wav"``, ``"hdf5"`` or ``"mat"``.
    n : int
        Number of samples (rows), >= 1.
    ts : float or None
        Sampling time stored in the file, s (npz key ``ts``, HDF5/.mat
        ``ts``/``Ts`` or 1 / ``fs``, 1 / WAV sample rate); None when the file
        has none (csv, npy, or an npz/HDF5/.mat file without one). Use
        ``sampling_time`` for the rate to run at.
    loop : dict or None
        The resotrack loop that made the recording (npz key ``loop``, written
        by ``resotrack simulate --record``): ``mode``, ``tracker``,
        ``settings``, ``precision``, ``device``, ``omega_start``, ``amplitude``,
        ``ramp_s``, ``ramp``, ``theta0``. None for any other recording (a
        foreign drive).
    chunk : int
        Default maximum number of samples per chunk.
    scale : float or None
        WAV only: V per full scale (integer PCM) or factor (float), as used.
    """

    def __init__(self, path: Path, format: str, n: int, ts: Optional[float], chunk: int,
                 scale: Optional[float], blocks: Callable[[int], Iterator[Block]], loop: Optional[dict] = None):
        self.path = path
        self.loop = loop
        self.format = format
        self.n = n
        self.ts = ts
        self.chunk = chunk
        self.scale = scale
        self._blocks = blocks
        self._fail = _Fail(path)

    def __repr__(self) -> str:
        return (f"Recording({os.fspath(self.path)!r}, format={self.format!r}, n={self.n}, "
                f"ts={self.ts!r}, chunk={self.chunk})")

    def __len__(self) -> int:
        return self.n

    def chunks(self, chunk: Optional[int] = None) -> Iterator[Block]:
        """Iterate over the recording in order, ``chunk`` samples at a time.

        Parameters
        ----------
        chunk : int, optional
            Maximum samples per chunk (default: the ``chunk`` given to
            ``open_recording``). Every chunk but the last has exactly this many.

        Yields
        ------
        u, x : numpy.ndarray
            Contiguous, writable float64 1-D arrays of equal length, V; fresh
            arrays each time (not views of the file).

        Raises
        ------
        RecordingError
            At the chunk holding a NaN or Inf (``"<file>: x is NaN or Inf at
            sample 1234"``, the index counted from the start of the file), an
            unparsable CSV field, or data ending before ``n`` samples. Chunks
            already yielded stay valid.

        Notes
        -----
        The file is reopened on every call and closed when the iteration ends
        or the iterator is closed. Memory does not depend on ``n``: besides the
        chunk the caller holds, reading the next one peaks at about 1.5 chunks
        of u and x (stored npz, npy, WAV, HDF5) to 2 (deflated npz): 2.5 and
        3.4 MB at chunk=100_000 (tests/test_recording.py checks a 40 MB npz).
        """
        chunk = self.chunk if chunk is None else _check_chunk(chunk)
        return self._iterate(chunk)

    def _iterate(self, chunk: int) -> Iterator[Block]:
        fail = self._fail
        start = 0
        it = self._blocks(chunk)
        try:
            while True:
                try:
                    u, x = next(it)
                except StopIteration:
                    break
                except RecordingError:
                    raise
                except MemoryError:
                    raise
                except Exception as e:  # a bad file must not end in a traceback
                    raise fail(f"read failed after sample {start} ({_one_line(e)})") from e
                k = len(u)
                if start + k > self.n:
                    raise fail(f"holds more than the {self.n} samples found when opened (changed since?)")
                bad = _first_nonfinite(u, x)
                if bad is not None:
                    which, i = bad
                    raise fail(f"{which} is NaN or Inf at sample {start + i}")
                start += k
                yield u, x
                u = x = None  # not held while the next chunk is read
        finally:
            it.close()
        if start != self.n:
            raise fail(f"ended after {start} of {self.n} samples (truncated, or changed since it was opened)")

    def read(self) -> Block:
        """The whole recording, ``(u, x)`` as float64 1-D arrays in V (for short files).

        Raises
        ------
        RecordingError
            As ``chunks()``.
        """
        u = np.empty(self.n)
        x = np.empty(self.n)
        i = 0
        for cu, cx in self.chunks():
            u[i:i + len(cu)] = cu
            x[i:i + len(cx)] = cx
            i += len(cu)
        return u, x


def _first_nonfinite(u: np.ndarray, x: np.ndarray):
    """``("u"|"x", index)`` of the first non-finite value in sample order (u first), or None."""
    iu = ix = None
    if not np.isfinite(u).all():
        iu = int(np.flatnonzero(~np.isfinite(u))[0])
    if not np.isfinite(x).all():
        ix = int(np.flatnonzero(~np.isfinite(x))[0])
    if iu is None and ix is None:
        return None
    if ix is None or (iu is not None and iu <= ix):
        return "u", iu
    return "x", ix


def _check_chunk(chunk) -> int:
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk: must be a positive integer (samples), got {chunk!r}")
    return int(chunk)


def _f64(a: np.ndarray) -> np.ndarray:
    """A fresh, contiguous, native float64 copy of ``a``."""
    return np.array(a, dtype=np.float64, order="C", copy=True)


# --------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------


def open_recording(path, *, scale: Optional[float] = None, chunk: int = 1_000_000) -> Recording:
    """Open and validate a recording of u and x (see the module docstring for the formats).

    Parameters
    ----------
    path : str or os.PathLike
        The file; its extension selects the format (.npz, .npy, .csv, .wav,
        .h5/.hdf5, case-insensitive).
    scale : float, optional
        WAV only, > 0: V per full scale for integer PCM (required there),
        factor for float samples (default 1.0). Refused for other formats,
        whose values are in V already.
    chunk : int, optional
        Default maximum samples per chunk of ``Recording.chunks()``
        (default 1_000_000, i.e. 16 s; 16 MB of float64 for u and x).

    Returns
    -------
    Recording
        Length ``n``, sampling time ``ts`` (s, or None), ``chunks()``, ``read()``.

    Raises
    ------
    RecordingError
        Anything wrong with the file that can be seen without reading every
        sample (one line naming the file and the problem).
    ValueError
        ``chunk`` not a positive integer.
    """
    chunk = _check_chunk(chunk)
    path = Path(path)
    fail = _Fail(path)
    ext = path.suffix.lower()
    if ext not in FORMATS:
        what = f"unknown extension {path.suffix}" if path.suffix else "no extension"
        raise fail(f"not a recording ({what}; expected {_EXPECTED})")
    fmt = FORMATS[ext]
    if scale is not None:
        if fmt != "wav":
            raise fail(f"--scale applies to WAV recordings only ({fmt} values are in V already)")
        try:
            scale = float(scale)
        except (TypeError, ValueError):
            raise fail(f"scale must be a number (V per full scale), got {scale!r}") from None
        if not np.isfinite(scale) or scale <= 0:
            raise fail(f"scale must be finite and > 0 (V per full scale), got {scale!r}")
    if path.is_dir():
        raise fail("is a directory, not a recording")
    try:
        with open(path, "rb"):
            pass
    except OSError as e:
        raise fail(f"cannot open ({e.strerror or _one_line(e)})") from None
    opener = {"npz": _open_npz, "npy": _open_npy, "csv": _open_csv, "wav": _open_wav, "hdf5": _open_hdf5,
              "mat": _open_mat}[fmt]
    try:
        n, ts, used_scale, blocks, *loop = opener(path, fail, scale)
    except RecordingError:
        raise
    except MemoryError:
        raise
    except Exception as e:  # a bad file must not end in a traceback
        raise fail(f"cannot read as {fmt} ({_one_line(e)})") from e
    if n == 0:
        raise fail("no samples (empty recording)")
    return Recording(path, fmt, n, ts, chunk, used_scale, blocks, loop[0] if loop else None)


def sampling_time(rec: Recording, ts: Optional[float] = None, given_by: str = "--rate") -> float:
    """The sampling time to run a recording at, s: the one rule for every caller.

    Parameters
    ----------
    rec : Recording
        The opened recording.
    ts : float, optional
        The sampling time given by the user (``--rate HZ`` is ``ts = 1 / HZ``), s.
    given_by : str
        Who gave ``ts``, as the refusal names it (``"--rate"``, or e.g. ``"the
        device's sample_rate"``).

    Returns
    -------
    float
        The stored ``rec.ts`` (a ``ts`` given must agree with it to 1e-9
        relative), or ``ts`` where the file stores none.

    Raises
    ------
    RecordingError
        The file stores no rate and none is given (never a default rate), or
        the rate given contradicts the stored one.
    ValueError
        ``ts`` not finite and > 0.
    """
    if ts is not None:
        ts = _given_ts(ts)
    if rec.ts is None:
        if ts is None:
            raise rec._fail(f"this {rec.format} recording stores no sample rate: give it (--rate HZ; "
                            "in Python rate=HZ or ts=S)")
        return ts
    if ts is not None and not math.isclose(ts, rec.ts, rel_tol=1e-9):
        raise rec._fail(f"{given_by} {1.0 / ts:.9g} Hz contradicts the rate stored in the file, "
                        f"{1.0 / rec.ts:.9g} Hz (ts {rec.ts:.9g} s): drop {given_by} or correct it")
    return rec.ts


def _given_ts(ts) -> float:
    if isinstance(ts, bool) or not isinstance(ts, (int, float, np.integer, np.floating)) \
            or not math.isfinite(ts) or ts <= 0:
        raise ValueError(f"ts: must be a finite number > 0 (s), got {ts!r}")
    return float(ts)


# --------------------------------------------------------------------------------------
# Shared checks
# --------------------------------------------------------------------------------------


def _check_real_dtype(fail: _Fail, name: str, dtype: np.dtype) -> None:
    if dtype.kind not in "fiu" or dtype.fields is not None or dtype.subdtype is not None:
        raise fail(f"{name} has dtype {dtype}, expected real numbers (float or integer)")


def _check_ts(fail: _Fail, value) -> float:
    a = np.asarray(value)
    if a.size != 1 or a.dtype.kind not in "fiu":
        raise fail(f"ts must be one positive number (s), got {a.dtype} of shape {a.shape}")
    ts = float(a.reshape(()))
    if not np.isfinite(ts) or ts <= 0:
        raise fail(f"ts must be finite and > 0 (s), got {ts!r}")
    return ts


def _read_exact(fp, nbytes: int) -> bytes:
    parts = []
    left = nbytes
    while left > 0:
        b = fp.read(left)
        if not b:
            break
        parts.append(b)
        left -= len(b)
    return parts[0] if len(parts) == 1 else b"".join(parts)


_NPY_HEADER = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}


def _npy_header(fail: _Fail, fp, what: str):
    """(shape, fortran_order, dtype) of the .npy stream ``fp``, positioned at its data."""
    try:
        version = np.lib.format.read_magic(fp)
    except ValueError:
        raise fail(f"{what} is not a .npy array (bad magic, or truncated)") from None
    if version not in _NPY_HEADER:
        raise fail(f"{what}: .npy format version {version[0]}.{version[1]} not supported (1.0, 2.0)")
    try:
        return _NPY_HEADER[version](fp)
    except ValueError as e:
        raise fail(f"{what}: bad .npy header ({_one_line(e)})") from None


# --------------------------------------------------------------------------------------
# .npz
# --------------------------------------------------------------------------------------


def _zip_member(zf: zipfile.ZipFile, key: str) -> Optional[zipfile.ZipInfo]:
    for name in (key + ".npy", key):
        try:
            return zf.getinfo(name)
        except KeyError:
            pass
    return None


def _open_npz(path: Path, fail: _Fail, scale):
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, EOFError):
        raise fail("not an npz archive (not a zip file, or truncated)") from None
    try:
        with zf:
            return _npz_layout(path, fail, zf)
    except (zipfile.BadZipFile, zlib.error, EOFError) as e:
        raise fail(f"corrupt npz archive ({_one_line(e)})") from None


def _npz_layout(path: Path, fail: _Fail, zf: zipfile.ZipFile):
    infos = {}
    for key in ("u", "x"):
        info = _zip_member(zf, key)
        if info is None:
            have = ", ".join(sorted(n[:-4] if n.endswith(".npy") else n for n in zf.namelist())) or "none"
            raise fail(f"key '{key}' missing (npz needs keys u and x; has {have})")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise fail(f"member {info.filename} uses zip compression {info.compress_type} "
                       "(only stored or deflated)")
        infos[key] = info
    layout = {}
    for key, info in infos.items():
        with zf.open(info) as fp:
            shape, _, dtype = _npy_header(fail, fp, key)
            header = fp.tell()
        _check_real_dtype(fail, key, dtype)
        if len(shape) != 1:
            raise fail(f"{key} must be 1-D, got shape {shape}")
        expect = header + shape[0] * dtype.itemsize
        if info.file_size != expect:
            why = "truncated" if info.file_size < expect else "trailing bytes"
            raise fail(f"member {info.filename} holds {info.file_size} bytes, its header declares "
                       f"{expect} ({why})")
        layout[key] = (info, header, dtype, shape[0])
    nu, nx = layout["u"][3], layout["x"][3]
    if nu != nx:
        raise fail(f"u and x differ in length ({nu} and {nx})")
    ts = None
    tsinfo = _zip_member(zf, "ts")
    if tsinfo is not None:
        if tsinfo.file_size > 4096:
            raise fail(f"ts must be one positive number (s); member {tsinfo.filename} is "
                       f"{tsinfo.file_size} bytes")
        with zf.open(tsinfo) as fp:
            try:
                value = np.lib.format.read_array(fp, allow_pickle=False)
            except ValueError as e:
                raise fail(f"ts: cannot read ({_one_line(e)})") from None
        ts = _check_ts(fail, value)
    loop = None
    loopinfo = _zip_member(zf, "loop")
    if loopinfo is not None:
        loop = _read_loop(fail, zf, loopinfo)

    def blocks(chunk: int) -> Iterator[Block]:
        try:
            zf = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, EOFError):
            raise fail("not an npz archive any more (changed since it was opened)") from None
        with zf:
            fps = {}
            try:
                for key in ("u", "x"):
                    info, header, dtype, _ = layout[key]
                    fp = zf.open(info.filename)
                    fps[key] = fp
                    if len(_read_exact(fp, header)) != header:
                        raise fail(f"member {info.filename} ended in its header (changed since opened?)")
                left = nu
                while left > 0:
                    k = min(chunk, left)
                    out = []
                    for key in ("u", "x"):
                        info, _, dtype, _ = layout[key]
                        raw = _read_exact(fps[key], k * dtype.itemsize)
                        if len(raw) != k * dtype.itemsize:
                            raise fail(f"member {info.filename} ended at sample "
                                       f"{nu - left + len(raw) // dtype.itemsize} of {nu} (truncated)")
                        out.append(_f64(np.frombuffer(raw, dtype=dtype)))
                        del raw
                    left -= k
                    if left == 0:
                        for key in ("u", "x"):  # reach the member's end: the CRC is checked there
                            if fps[key].read(1):
                                raise fail(f"member {layout[key][0].filename} has trailing bytes")
                    yield out[0], out[1]
                    out = None
            except (zipfile.BadZipFile, zlib.error, EOFError) as e:
                raise fail(f"corrupt npz member ({_one_line(e)})") from None
            finally:
                for fp in fps.values():
                    fp.close()

    return nu, ts, None, blocks, loop


LOOP_KEYS = ("mode", "tracker", "settings", "precision", "device", "omega_start", "amplitude", "ramp_s", "ramp",
             "theta0")
"""The keys of a recording's ``loop`` description (``Recording.loop``)."""


def _read_loop(fail: _Fail, zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> dict:
    """The ``loop`` member: one JSON string describing the resotrack loop that drove the recording."""
    if info.file_size > 1 << 16:
        raise fail(f"loop: expected resotrack's loop description (a short JSON text), member "
                   f"{info.filename} is {info.file_size} bytes")
    with zf.open(info) as fp:
        try:
            value = np.lib.format.read_array(fp, allow_pickle=False)
        except ValueError as e:
            raise fail(f"loop: cannot read ({_one_line(e)})") from None
    try:
        loop = json.loads(str(value.reshape(()))) if value.dtype.kind == "U" and value.size == 1 else None
    except ValueError:
        loop = None
    if not isinstance(loop, dict) or any(k not in loop for k in LOOP_KEYS):
        raise fail(f"loop: not resotrack's loop description (a JSON object with {', '.join(LOOP_KEYS)})")
    return loop


def _loop_array(loop: Optional[dict]):
    """``loop`` as the 0-d unicode array stored in the npz, or None."""
    if loop is None:
        return None
    missing = [k for k in LOOP_KEYS if k not in loop]
    if missing:
        raise ValueError(f"loop: missing {', '.join(missing)}")
    return np.array(json.dumps(loop, sort_keys=True, allow_nan=False))


def write_npz(path, u, x, ts: float = TS, loop: Optional[dict] = None) -> Path:
    """Write a recording as an uncompressed .npz: u and x as float64, plus ts.

    Parameters
    ----------
    path : str or os.PathLike
        Destination, written as given (no extension is added).
    u : array_like
        Actuation applied, V, 1-D; ``u[t]`` computed at sample t.
    x : array_like
        Measured motion, V, 1-D, same length; ``x[t]`` measured at sample t.
    ts : float, optional
        Sampling time, s (default ``resotrack.plant.TS`` = 1.6e-5).
    loop : dict, optional
        The resotrack loop that drove the recording (``Recording.loop``; keys
        ``LOOP_KEYS``); omitted for a recording of any other drive.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        u or x not 1-D, not numeric, of different or zero length, or holding
        NaN/Inf (which ``open_recording`` would refuse); ts not finite and > 0.
    """
    path = Path(path)
    arrays = {}
    for name, a in (("u", u), ("x", x)):
        try:
            a = np.asarray(a, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: must be numbers (V)") from None
        if a.ndim != 1:
            raise ValueError(f"{name}: must be 1-D, got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"{name}: NaN or Inf at sample {int(np.flatnonzero(~np.isfinite(a))[0])}")
        arrays[name] = np.ascontiguousarray(a)
    if len(arrays["u"]) != len(arrays["x"]):
        raise ValueError(f"u and x differ in length ({len(arrays['u'])} and {len(arrays['x'])})")
    if len(arrays["u"]) == 0:
        raise ValueError("u, x: no samples")
    ts = float(ts)
    if not np.isfinite(ts) or ts <= 0:
        raise ValueError(f"ts: must be finite and > 0 (s), got {ts!r}")
    extra = {} if loop is None else {"loop": _loop_array(loop)}
    with open(path, "wb") as f:
        np.savez(f, u=arrays["u"], x=arrays["x"], ts=np.float64(ts), **extra)
    return path


# --------------------------------------------------------------------------------------
# .npy
# --------------------------------------------------------------------------------------


def _open_npy(path: Path, fail: _Fail, scale):
    with open(path, "rb") as fp:
        shape, fortran, dtype = _npy_header(fail, fp, "file")
        offset = fp.tell()
        size = os.fstat(fp.fileno()).st_size
    form = "an (N, 2) array with columns u, x or a 1-D structured array with fields u and x"
    if dtype.fields is not None:
        if len(shape) != 1:
            raise fail(f"expected {form}, got a structured array of shape {shape}")
        for key in ("u", "x"):
            if key not in dtype.fields:
                raise fail(f"field '{key}' missing (structured .npy needs fields u and x; "
                           f"has {', '.join(dtype.names)})")
            _check_real_dtype(fail, key, dtype.fields[key][0])
        columns = ("u", "x")
    else:
        _check_real_dtype(fail, "array", dtype)
        if len(shape) != 2 or shape[1] != 2:
            raise fail(f"expected {form}, got shape {shape}")
        columns = (0, 1)
    n = shape[0]
    expect = offset + int(np.prod(shape)) * dtype.itemsize
    if size != expect:
        why = "truncated" if size < expect else "trailing bytes"
        raise fail(f"file holds {size} bytes, its header declares {expect} ({why})")
    if n == 0:
        return 0, None, None, None

    def blocks(chunk: int) -> Iterator[Block]:
        a = np.load(path, mmap_mode="r", allow_pickle=False)
        if a.shape != tuple(shape) or a.dtype != dtype:
            raise fail("changed since it was opened")
        try:
            for s in range(0, n, chunk):
                e = min(s + chunk, n)
                if columns == (0, 1):
                    yield _f64(a[s:e, 0]), _f64(a[s:e, 1])
                else:
                    yield _f64(a["u"][s:e]), _f64(a["x"][s:e])
        finally:
            mm = getattr(a, "_mmap", None)
            del a
            if mm is not None:
                try:
                    mm.close()
                except BufferError:  # a view still alive elsewhere; the GC closes it
                    pass

    return n, None, None, blocks


# --------------------------------------------------------------------------------------
# .csv
# --------------------------------------------------------------------------------------


def _csv_header(fail: _Fail, line: Optional[str]):
    if line is None or not line.strip():
        raise fail("empty file (header must be u,x)")
    names = [c.strip().strip('"').strip("'").strip() for c in line.split(",")]
    for key in ("u", "x"):
        if names.count(key) > 1:
            raise fail(f"column '{key}' appears twice in the header")
    for key in ("u", "x"):
        if key not in names:
            try:
                [float(c) for c in names]
                numeric = True
            except ValueError:
                numeric = False
            if numeric:
                raise fail(f"no header line (header must be u,x; first line is {line.strip()[:60]!r})")
            raise fail(f"column '{key}' missing (header must be u,x)")
    return names.index("u"), names.index("x"), len(names)


def _open_csv(path: Path, fail: _Fail, scale):
    def lines(f):
        try:
            yield from f
        except UnicodeDecodeError:
            raise fail("not a text file (not UTF-8)") from None

    def text():
        return open(path, "r", encoding="utf-8-sig", newline=None)

    with text() as f:
        it = lines(f)
        iu, ix, ncols = _csv_header(fail, next(it, None))
        n = 0
        for lineno, line in enumerate(it, 2):
            if not line.strip():
                continue
            if line.count(",") + 1 != ncols:
                raise fail(f"line {lineno} has {line.count(',') + 1} fields, the header has {ncols}")
            n += 1

    def parse(rows, linenos):
        try:
            a = np.loadtxt(rows, delimiter=",", usecols=(iu, ix), dtype=np.float64,
                           comments=None, ndmin=2)
        except ValueError:
            bad = _first_bad_row(rows, iu, ix)
            line = rows[bad].rstrip("\r\n").split(",")
            for key, col in (("u", iu), ("x", ix)):
                field = line[col].strip()
                try:
                    float(field)
                    np.loadtxt([field], dtype=np.float64, comments=None)
                except ValueError:
                    what = "empty" if not field else f"{field[:40]!r}, not a number"
                    raise fail(f"line {linenos[bad]}: column '{key}' is {what}") from None
            raise fail(f"line {linenos[bad]}: cannot read the numbers") from None
        return _f64(a[:, 0]), _f64(a[:, 1])

    def blocks(chunk: int) -> Iterator[Block]:
        with text() as f:
            it = lines(f)
            _csv_header(fail, next(it, None))
            rows, linenos = [], []
            for lineno, line in enumerate(it, 2):
                if not line.strip():
                    continue
                if line.count(",") + 1 != ncols:
                    raise fail(f"line {lineno} has {line.count(',') + 1} fields, the header has {ncols}")
                rows.append(line)
                linenos.append(lineno)
                if len(rows) == chunk:
                    yield parse(rows, linenos)
                    rows, linenos = [], []
            if rows:
                yield parse(rows, linenos)

    return n, None, None, blocks


def _first_bad_row(rows, iu, ix) -> int:
    """Index of the first row np.loadtxt refuses (bisection; ``rows`` has one)."""
    lo, hi = 0, len(rows)  # the first bad row is in [lo, hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        try:
            np.loadtxt(rows[lo:mid], delimiter=",", usecols=(iu, ix), comments=None, ndmin=2)
            lo = mid
        except ValueError:
            hi = mid
    return lo


# --------------------------------------------------------------------------------------
# .wav
# --------------------------------------------------------------------------------------

_PCM, _FLOAT, _EXTENSIBLE = 0x0001, 0x0003, 0xFFFE


def _wav_layout(path: Path, fail: _Fail, f):
    """(format tag, channels, rate, bits, block align, data offset, data bytes) of a RIFF/RF64 WAVE."""
    size = os.fstat(f.fileno()).st_size
    head = f.read(12)
    if len(head) < 12:
        raise fail("not a WAV file (shorter than a RIFF header)")
    riff, _, wave = struct.unpack("<4sI4s", head)
    if riff == b"RIFX":
        raise fail("big-endian WAV (RIFX) not supported")
    if riff not in (b"RIFF", b"RF64") or wave != b"WAVE":
        raise fail("not a WAV file (no RIFF/WAVE header)")
    pos = 12
    fmt = data = None
    ds64_data = None
    while pos + 8 <= size:
        f.seek(pos)
        cid, csize = struct.unpack("<4sI", f.read(8))
        body = pos + 8
        if cid == b"ds64":
            raw = f.read(min(csize, 28))
            if len(raw) < 24:
                raise fail("truncated ds64 chunk")
            _, ds64_data, _ = struct.unpack("<QQQ", raw[:24])
        elif cid == b"fmt ":
            if csize < 16:
                raise fail(f"fmt chunk of {csize} bytes (at least 16)")
            raw = f.read(min(csize, 40))
            if len(raw) < 16:
                raise fail("truncated in the fmt chunk")
            fmt = raw
        elif cid == b"data":
            if riff == b"RF64" and csize == 0xFFFFFFFF:
                if ds64_data is None:
                    raise fail("RF64 file without a ds64 chunk before its data")
                csize = ds64_data
            if body + csize > size:
                raise fail(f"truncated: the data chunk declares {csize} bytes, the file holds "
                           f"{size - body}")
            data = (body, csize)
        elif body + csize > size:
            raise fail(f"truncated in the {cid.decode('latin-1')!r} chunk")
        pos = body + csize + (csize & 1)
    if fmt is None:
        raise fail("no fmt chunk (not a complete WAV file)")
    if data is None:
        raise fail("no data chunk (not a complete WAV file, or truncated)")
    tag, channels, rate, _, align, bits = struct.unpack("<HHIIHH", fmt[:16])
    if tag == _EXTENSIBLE:
        if len(fmt) < 26:
            raise fail("WAVE_FORMAT_EXTENSIBLE fmt chunk too short")
        tag = struct.unpack("<H", fmt[24:26])[0]
    return tag, channels, rate, bits, align, data[0], data[1]


def _open_wav(path: Path, fail: _Fail, scale):
    with open(path, "rb") as f:
        layout = _wav_layout(path, fail, f)
    tag, channels, rate, bits, align, offset, nbytes = layout
    if tag == _PCM:
        if bits not in (16, 24, 32):
            raise fail(f"{bits}-bit integer PCM not supported (16, 24 or 32-bit integer, "
                       "32 or 64-bit float)")
        dtype = {16: np.dtype("<i2"), 24: None, 32: np.dtype("<i4")}[bits]
    elif tag == _FLOAT:
        if bits not in (32, 64):
            raise fail(f"{bits}-bit float not supported (32 or 64-bit)")
        dtype = np.dtype("<f4" if bits == 32 else "<f8")
    else:
        raise fail(f"WAV format tag 0x{tag:04x} not supported (integer PCM or IEEE float)")
    if channels != 2:
        raise fail(f"{channels} channel{'s' if channels != 1 else ''}, expected 2 "
                   "(channel 0 = u, channel 1 = x)")
    if rate == 0:
        raise fail("sample rate 0 Hz in the fmt chunk")
    if align != channels * bits // 8:
        raise fail(f"block align {align} bytes, expected {channels * bits // 8} for {channels} x {bits} bits")
    if nbytes % align:
        raise fail(f"data chunk of {nbytes} bytes is not a whole number of {align}-byte frames (truncated?)")
    if tag == _PCM:
        if scale is None:
            raise fail("integer WAV needs --scale (V per full scale)")
        full_scale = float(2 ** (bits - 1))
    else:
        scale = 1.0 if scale is None else scale
        full_scale = None
    n = nbytes // align

    def decode(raw: bytes, k: int):
        if bits == 24:
            b = np.frombuffer(raw, dtype=np.uint8).reshape(k, 2, 3)
            w = np.zeros((k, 2, 4), dtype=np.uint8)
            w[:, :, 1:] = b  # little-endian: the 24 bits at the top of an int32, then shift back
            s = w.view("<i4").reshape(k, 2) >> 8
        else:
            s = np.frombuffer(raw, dtype=dtype).reshape(k, 2)
        u, x = _f64(s[:, 0]), _f64(s[:, 1])
        if full_scale is not None:
            u /= full_scale
            x /= full_scale
        u *= scale
        x *= scale
        return u, x

    def blocks(chunk: int) -> Iterator[Block]:
        with open(path, "rb") as f:
            if _wav_layout(path, fail, f) != layout:
                raise fail("changed since it was opened")
            f.seek(offset)
            for s in range(0, n, chunk):
                k = min(chunk, n - s)
                raw = _read_exact(f, k * align)
                if len(raw) != k * align:
                    raise fail(f"ended at sample {s + len(raw) // align} of {n} (truncated)")
                yield decode(raw, k)
                del raw

    return n, 1.0 / rate, scale, blocks


# --------------------------------------------------------------------------------------
# HDF5
# --------------------------------------------------------------------------------------


def _h5py(fail: _Fail, what: str = "reading HDF5"):
    try:
        import h5py
    except ImportError:
        raise fail(f'{what} needs h5py: pip install "resotrack[hdf5]"') from None
    return h5py


def _vector_length(fail: _Fail, key: str, shape, shown=None) -> Tuple[int, int]:
    """(N, axis) of a vector stored as (N,), (1, N) or (N, 1): ``axis`` is the one along the samples.
    ``shown``: the shape to name in the refusal (MATLAB's, for a v7.3 file's transposed dataset)."""
    shape = tuple(int(d) for d in shape)
    if len(shape) == 1:
        return shape[0], 0
    if len(shape) == 2 and 1 in shape:
        axis = 1 if shape[0] == 1 and shape[1] != 1 else 0
        return shape[axis], axis
    shown = shape if shown is None else tuple(int(d) for d in shown)
    raise fail(f"{key} must be a vector, of shape (N,), (1, N) or (N, 1), got shape {shown}")


def _stored_ts(fail: _Fail, found) -> Optional[float]:
    """The sampling time (s) from ``[(where, name, value), ...]`` of RATE_NAMES; they must agree."""
    ts = None
    first = None
    for where, name, value in found:
        a = np.asarray(value)
        unit = "s" if RATE_NAMES[name] > 0 else "Hz"
        if a.size != 1 or a.dtype.kind not in "fiu":
            raise fail(f"{name} must be one positive number ({unit}), got {a.dtype} of shape {a.shape}")
        v = float(a.reshape(()))
        if not math.isfinite(v) or v <= 0:
            raise fail(f"{name} must be finite and > 0 ({unit}), got {v!r}")
        t = v if RATE_NAMES[name] > 0 else 1.0 / v
        if ts is None:
            ts, first = t, f"{name} {where}({v!r} {unit})"
        elif not math.isclose(t, ts, rel_tol=1e-9):
            raise fail(f"{first} and {name} {where}({v!r} {unit}) disagree")
    return ts


def _open_hdf5(path: Path, fail: _Fail, scale, what: str = "hdf5"):
    """An HDF5 file, or a MATLAB v7.3 file (``what="mat"``): root u, x and the rate (RATE_NAMES)."""
    h5py = _h5py(fail, "reading HDF5" if what == "hdf5" else "reading a MATLAB v7.3 file")
    item = "dataset" if what == "hdf5" else "variable"
    need = "HDF5 needs root datasets u and x" if what == "hdf5" else "a .mat recording needs variables u and x"

    def h5open():
        try:
            return h5py.File(path, "r")
        except OSError as e:
            raise fail(f"not an HDF5 file, or truncated ({_one_line(e)})") from None

    with h5open() as f:
        layout = {}
        for key in ("u", "x"):
            if key not in f:
                have = ", ".join(sorted(k for k in f if not k.startswith("#"))) or "none"
                raise fail(f"{item} '{key}' missing ({need}; has {have})")
            ds = f[key]
            if not isinstance(ds, h5py.Dataset):
                raise fail(f"'{key}' is a group, expected a {item}")
            _check_real_dtype(fail, key, ds.dtype)
            shown = ds.shape[::-1] if what == "mat" else ds.shape  # MATLAB's m-by-n is HDF5's (n, m)
            layout[key] = (_vector_length(fail, key, ds.shape, shown), ds.shape)
        (nu, _), (nx, _) = layout["u"][0], layout["x"][0]
        if nu != nx:
            raise fail(f"u and x differ in length ({nu} and {nx})")
        found = []
        for name in RATE_NAMES:
            if name in f.attrs:
                found.append(("attribute ", name, f.attrs[name]))
            if name in f:
                ds = f[name]
                if not isinstance(ds, h5py.Dataset) or ds.size != 1:
                    unit = "s" if RATE_NAMES[name] > 0 else "Hz"
                    raise fail(f"{name} must be one positive number ({unit})")
                found.append(("dataset " if what == "hdf5" else "", name, ds[()]))
        ts = _stored_ts(fail, found)
    n = nu

    def blocks(chunk: int) -> Iterator[Block]:
        with h5open() as f:
            ds = {k: f[k] for k in ("u", "x")}
            if any(ds[k].shape != layout[k][1] for k in ds):
                raise fail("changed since it was opened")
            for s in range(0, n, chunk):
                e = min(s + chunk, n)
                out = []
                for k in ("u", "x"):
                    shape = layout[k][1]
                    axis = layout[k][0][1]
                    part = ds[k][s:e] if len(shape) == 1 else (ds[k][s:e, 0] if axis == 0 else ds[k][0, s:e])
                    out.append(_f64(part))
                yield out[0], out[1]

    return n, ts, None, blocks


# --------------------------------------------------------------------------------------
# .mat
# --------------------------------------------------------------------------------------

_MAT_NUMERIC = {"double", "single", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64"}


def _open_mat(path: Path, fail: _Fail, scale):
    """MATLAB: v7.3 is HDF5 (streamed); v4 to v7 through scipy.io.loadmat (read whole)."""
    from scipy.io import loadmat, whosmat
    from scipy.io.matlab import matfile_version

    try:
        with open(path, "rb") as f:
            major, _ = matfile_version(f)
    except Exception as e:  # scipy raises ValueError/TypeError/MatReadError for what is not a .mat file
        raise fail(f"not a MATLAB file ({_one_line(e)})") from None
    if major == 2:
        return _open_hdf5(path, fail, scale, what="mat")
    try:
        table = {name: (shape, cls) for name, shape, cls in whosmat(path)}
    except Exception as e:
        raise fail(f"cannot read as a MATLAB file ({_one_line(e)})") from None
    layout = {}
    for key in ("u", "x"):
        if key not in table:
            have = ", ".join(sorted(table)) or "none"
            raise fail(f"variable '{key}' missing (a .mat recording needs variables u and x; has {have})")
        shape, cls = table[key]
        if cls not in _MAT_NUMERIC:
            raise fail(f"{key} is a MATLAB {cls}, expected real numbers (double, single or integer)")
        layout[key] = _vector_length(fail, key, shape)
    (nu, _), (nx, _) = layout["u"], layout["x"]
    if nu != nx:
        raise fail(f"u and x differ in length ({nu} and {nx})")
    rates = [name for name in RATE_NAMES if name in table]
    # scipy.io.loadmat reads a variable whole (these versions have no partial read): done once, here,
    # so every check is made when the file is opened; the chunks are copies of the arrays held.
    data = loadmat(path, variable_names=["u", "x", *rates], squeeze_me=False)
    ts = _stored_ts(fail, [("", name, data[name]) for name in rates]) if rates else None
    arrays = []
    for key in ("u", "x"):
        a = data.pop(key)
        _check_real_dtype(fail, key, a.dtype)
        arrays.append(a.reshape(-1))
    data = None

    def blocks(chunk: int) -> Iterator[Block]:
        u, x = arrays
        for s in range(0, nu, chunk):
            e = min(s + chunk, nu)
            yield _f64(u[s:e]), _f64(x[s:e])
    return nu, ts, None, blocks


class RecordingWriter:
    """Writes a recording of known length as an uncompressed .npz (u, x, ts), chunk
    by chunk, in bounded memory: u streams into the archive, x into a temporary
    .npy beside it that is copied in at ``close()``. Readable by ``open_recording``
    and by ``np.load``; the same file as ``write_npz`` of the whole arrays.

    Parameters
    ----------
    path : str or os.PathLike
        Destination (.npz), written as given.
    n : int
        Number of samples that will be written, > 0.
    ts : float
        Sampling time, s.
    loop : dict, optional
        The resotrack loop that drives the recording (``Recording.loop``).
    """

    def __init__(self, path, n: int, ts: float = TS, loop: Optional[dict] = None):
        import tempfile

        self._loop = _loop_array(loop)
        if not (isinstance(n, (int, np.integer)) and n > 0):
            raise ValueError(f"n: must be a positive number of samples, got {n!r}")
        if not (np.isfinite(ts) and ts > 0):
            raise ValueError(f"ts: must be finite and > 0 s, got {ts!r}")
        self.path, self.n, self.ts, self.written = Path(path), int(n), float(ts), 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._zip = zipfile.ZipFile(self.path, "w", compression=zipfile.ZIP_STORED, allowZip64=True)
        self._u = self._zip.open("u.npy", "w", force_zip64=True)
        np.lib.format.write_array_header_1_0(self._u, {"descr": "<f8", "fortran_order": False, "shape": (self.n,)})
        fd, tmp = tempfile.mkstemp(suffix=".x.npy", dir=self.path.parent)
        self._xtmp = Path(tmp)
        self._x = os.fdopen(fd, "wb")

    def write(self, u, x):
        """The next samples of u and x (V, same length); refused past ``n`` samples."""
        u = np.ascontiguousarray(u, dtype="<f8")
        x = np.ascontiguousarray(x, dtype="<f8")
        if u.shape != x.shape or u.ndim != 1:
            raise ValueError(f"u, x: must be 1-D of equal length, got {u.shape} and {x.shape}")
        if self.written + len(u) > self.n:
            raise ValueError(f"u, x: {self.written + len(u)} samples, more than the {self.n} announced")
        self._u.write(u.tobytes())
        self._x.write(x.tobytes())
        self.written += len(u)

    def close(self) -> Path:
        """Completes the file (all ``n`` samples must have been written)."""
        try:
            if self.written != self.n:
                raise ValueError(f"u, x: {self.written} samples written, {self.n} announced")
            self._u.close()
            self._x.close()
            with self._zip.open("x.npy", "w", force_zip64=True) as out:
                np.lib.format.write_array_header_1_0(out, {"descr": "<f8", "fortran_order": False,
                                                          "shape": (self.n,)})
                with open(self._xtmp, "rb") as src:
                    while True:
                        b = src.read(1 << 22)
                        if not b:
                            break
                        out.write(b)
            with self._zip.open("ts.npy", "w") as out:
                np.lib.format.write_array(out, np.array(self.ts))
            if self._loop is not None:
                with self._zip.open("loop.npy", "w") as out:
                    np.lib.format.write_array(out, self._loop, allow_pickle=False)
        finally:
            self._zip.close()
            if not self._x.closed:
                self._x.close()
            self._xtmp.unlink(missing_ok=True)
        return self.path
