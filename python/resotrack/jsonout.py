"""Strict JSON for every file resotrack writes.

JSON has no NaN or Infinity (``JSON.parse`` and most parsers refuse Python's bare
``NaN``), so a number that is not finite is written as ``null`` and the dict
that holds it gets a line in its ``"notes"`` list saying which key and why.
Dumping uses ``allow_nan=False``, so nothing non-finite can slip through.
"""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["dumps", "strict"]


def _number(v):
    """v as a plain int/float if it is a (NumPy) number, else None."""
    if isinstance(v, bool) or isinstance(v, np.bool_):
        return None
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    return None


def _describe(x: float) -> str:
    return "NaN" if math.isnan(x) else ("+Inf" if x > 0 else "-Inf")


def strict(obj):
    """A copy of ``obj`` (dicts, lists, tuples, numbers, strings, None, NumPy
    scalars and arrays) in which every non-finite number is None; a dict that
    held one gets a ``"notes"`` entry naming the key."""
    if isinstance(obj, dict):
        out, bad = {}, []
        for k, v in obj.items():
            x = _number(v)
            if x is not None and isinstance(x, float) and not math.isfinite(x):
                out[k] = None
                bad.append(f"{k} is {_describe(x)}")
            else:
                out[k] = strict(v)
        if bad:
            notes = list(out.get("notes") or [])
            notes.append(f"{', '.join(bad)}: not a finite number, written as null")
            out["notes"] = notes
        return out
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist())
    x = _number(obj)
    if x is not None:
        return None if isinstance(x, float) and not math.isfinite(x) else x
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def dumps(obj, **kwargs) -> str:
    """``json.dumps`` of :func:`strict` ``(obj)`` with ``allow_nan=False``: always valid JSON."""
    return json.dumps(strict(obj), allow_nan=False, **kwargs)
