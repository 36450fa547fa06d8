"""The output-error model of eq. (6) as a transfer function, and back.

The estimator identifies

    G(z) = (b1 z^-1 + b2 z^-2 + b3 z^-3) / (1 + f1 z^-1 + f2 z^-2 + f3 z^-3),

with theta = (b1, b2, b3, f1, f2, f3), or (b1, b2, f1, f2, f3) for nb = 2. In
descending powers of z (the convention of ``scipy.signal.dlti`` and
``scipy.signal.lfilter``) that is num = (0, b1, b2, b3), den = (1, f1, f2, f3).
The model is sampled every Ts = 1.6e-5 s (62.5 kHz) unless told otherwise.

This module converts between theta and (num, den), builds a
``scipy.signal.dlti``, and reads theta from a ``scipy.signal.dlti`` or a
python-control ``TransferFunction``/``StateSpace``. python-control is never
imported: its systems are recognised by their module name and read through
their attributes. scipy is imported only when a function needs it, so that
``import resotrack`` stays light.

Every refusal is a ``ValueError`` whose message starts with the field at
fault ("theta0: ...", "num: ...", "dt: ...").
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from . import _core

TS = _core.TS
"""Sampling time of the drive loop, s."""

DT_RTOL = 1e-9
"""Relative tolerance with which a system's own sampling time must equal the expected one."""

ZERO_RTOL = 1e-12
"""A coefficient the model has no room for (b0; b3 when nb = 2) counts as zero when
it is at most this fraction of the largest numerator coefficient."""

__all__ = ["RpeEstimator", "RpeOe", "theta_to_tf", "tf_to_theta", "to_dlti", "theta_from"]


# ---------------------------------------------------------------- validation


VECTOR_MESSAGES = dict(
    type="{name}: expected a 1-D sequence of real numbers, got {kind} ({exc})",
    shape="{name}: expected a 1-D sequence of real numbers, got shape {shape}",
    finite="{name}: must be finite (NaN or Inf at index {index})",
)
"""The refusals of a vector of coefficients (theta, num, den)."""
SIGNAL_MESSAGES = dict(
    type="{name}: must be real numbers ({exc})",
    shape="{name}: must be 1-D, got shape {shape}",
    finite="{name}: NaN or Inf at sample {index}",
)
"""The refusals of a recorded signal (u, x: ``resotrack.identify``), in samples."""


def _vector(name: str, value, messages: dict = VECTOR_MESSAGES) -> np.ndarray:
    """``value`` as a finite 1-D float64 array, or a ValueError naming ``name`` (one line,
    worded by ``messages``: ``VECTOR_MESSAGES`` for coefficients, ``SIGNAL_MESSAGES`` for
    signals)."""
    try:
        if np.iscomplexobj(value):
            raise TypeError("complex values")
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(messages["type"].format(name=name, kind=type(value).__name__, exc=exc)) from None
    if a.ndim != 1:
        raise ValueError(messages["shape"].format(name=name, shape=a.shape))
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise ValueError(messages["finite"].format(name=name, index=bad[0]))
    return a


def _check_nb(nb) -> int:
    if isinstance(nb, bool) or not isinstance(nb, numbers.Integral) or nb not in (2, 3):
        raise ValueError(f"nb: must be 2 or 3, got {nb!r}")
    return int(nb)


def _check_dt(dt) -> float:
    """The expected sampling time ``dt`` (s): a positive finite real number."""
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: must be a positive finite sampling time in s, got {dt!r}")
    return float(dt)


def _check_system_dt(name: str, sys_dt, dt: float) -> None:
    """Refuses a system whose own sampling time ``sys_dt`` is not ``dt`` (s).

    ``sys_dt = True`` (a discrete system with unspecified sampling time, the default
    of ``scipy.signal.dlti``) is accepted, as python-control combines it with any
    discrete timebase. 0 (continuous time) and None (timebase unspecified, possibly
    continuous) are refused.
    """
    if sys_dt is True:
        return
    if sys_dt is None:
        raise ValueError(
            f"dt: {name} has an unspecified timebase (dt=None), so it may be continuous; "
            f"give it dt={dt!r} s"
        )
    if isinstance(sys_dt, bool) or not isinstance(sys_dt, numbers.Real) or not math.isfinite(sys_dt) or sys_dt < 0:
        raise ValueError(f"dt: {name} has an invalid sampling time {sys_dt!r}")
    if sys_dt == 0:
        raise ValueError(
            f"{name}: a continuous-time system (dt = 0); discretise it at {dt!r} s first "
            "(scipy.signal.cont2discrete, control.sample_system)"
        )
    if abs(sys_dt - dt) > DT_RTOL * dt:
        raise ValueError(
            f"dt: {name} is sampled every {float(sys_dt)!r} s, expected {dt!r} s "
            f"(relative tolerance {DT_RTOL:g})"
        )


# ------------------------------------------------------- systems to (num, den)


def _ss_arrays(A, B, C, D):
    """The usual SISO state-space shapes as (A (n, n), B (n,), C (n,), D float).

    A: (n, n). B: (n, 1) or (n,). C: (1, n) or (n,). D: scalar, (1,) or (1, 1).
    A ValueError names the field at fault.
    """

    def real_array(name, value):
        try:
            if np.iscomplexobj(value):
                raise TypeError("complex values")
            a = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}: expected an array of real numbers ({exc})") from None
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{name}: must be finite (NaN or Inf at index {tuple(int(i) for i in bad[0])})")
        return a

    A = real_array("A", A)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A: must be square, shape (n, n), got shape {A.shape}")
    n = A.shape[0]
    B = real_array("B", B)
    if B.shape not in ((n, 1), (n,)):
        raise ValueError(f"B: expected shape ({n}, 1) or ({n},) for A of order {n} (one input), got shape {B.shape}")
    C = real_array("C", C)
    if C.shape not in ((1, n), (n,)):
        raise ValueError(f"C: expected shape (1, {n}) or ({n},) for A of order {n} (one output), got shape {C.shape}")
    D = real_array("D", D)
    if D.size != 1 or D.ndim > 2:
        raise ValueError(f"D: expected a scalar or shape (1, 1), got shape {D.shape}")
    return A, B.reshape(n), C.reshape(n), float(D.reshape(()))


def _ss_to_tf(A, B, C, D):
    """(num, den) in descending powers of z of a SISO state space (arrays from ``_ss_arrays``)."""
    n = A.shape[0]
    if n == 0:
        return np.array([D]), np.array([1.0])
    from scipy import signal

    num, den = signal.ss2tf(A, B.reshape(n, 1), C.reshape(1, n), np.array([[D]]))
    return np.ravel(num), np.asarray(den, dtype=float)


def _is_python_control(obj) -> bool:
    module = type(obj).__module__ or ""
    return module == "control" or module.startswith("control.")


def _is_scipy_lti(obj) -> bool:
    module = type(obj).__module__ or ""
    if not module.startswith("scipy.signal"):
        return False
    from scipy import signal

    return isinstance(obj, (signal.lti, signal.dlti))


def is_system(obj) -> bool:
    """True if ``obj`` is a scipy.signal LTI system or a python-control system."""
    return _is_scipy_lti(obj) or _is_python_control(obj)


def system_tf(obj, dt: float = TS, name: str = "system"):
    """(num, den) in descending powers of z of a discrete SISO system.

    Parameters
    ----------
    obj : scipy.signal.dlti or control.TransferFunction or control.StateSpace
        A discrete single-input single-output system (transfer function,
        zeros-poles-gain or state space).
    dt : float, optional
        The sampling time in s the system must have (relative tolerance 1e-9);
        default Ts = 1.6e-5 s. A system with ``dt=True`` (discrete, sampling
        time unspecified) is accepted.
    name : str, optional
        The field named by a refusal.

    Returns
    -------
    num, den : numpy.ndarray
        The coefficients as the system stores them (not normalised).

    Raises
    ------
    ValueError
        A continuous-time or MIMO system, another sampling time, or an object
        that is not a system; the message names ``name`` or ``dt``.
    """
    dt = _check_dt(dt)
    if _is_scipy_lti(obj):
        from scipy import signal

        if isinstance(obj, signal.lti):
            raise ValueError(
                f"{name}: a continuous-time system ({type(obj).__name__}); discretise it at {dt!r} s "
                "first (scipy.signal.cont2discrete, or .to_discrete(dt))"
            )
        _check_system_dt(name, obj.dt, dt)
        if isinstance(obj, signal.StateSpace):
            if obj.B.shape[1] != 1 or obj.C.shape[0] != 1:
                raise ValueError(
                    f"{name}: a MIMO system ({obj.B.shape[1]} inputs, {obj.C.shape[0]} outputs); expected SISO"
                )
            return _ss_to_tf(*_ss_arrays(obj.A, obj.B, obj.C, obj.D))
        tf = obj if isinstance(obj, signal.TransferFunction) else obj.to_tf()
        num = np.asarray(tf.num, dtype=float)
        if num.ndim == 2 and num.shape[0] != 1:
            raise ValueError(f"{name}: a MIMO system (1 input, {num.shape[0]} outputs); expected SISO")
        return np.ravel(num), np.asarray(tf.den, dtype=float)
    if _is_python_control(obj):
        kind = type(obj).__name__
        if not all(hasattr(obj, a) for a in ("ninputs", "noutputs", "dt")):
            raise ValueError(f"{name}: unsupported python-control object {kind}; expected a TransferFunction or StateSpace")
        if obj.ninputs != 1 or obj.noutputs != 1:
            raise ValueError(f"{name}: a MIMO system ({obj.ninputs} inputs, {obj.noutputs} outputs); expected SISO")
        _check_system_dt(name, obj.dt, dt)
        if all(hasattr(obj, a) for a in ("A", "B", "C", "D")):
            return _ss_to_tf(*_ss_arrays(obj.A, obj.B, obj.C, obj.D))
        if hasattr(obj, "num") and hasattr(obj, "den"):
            return (np.ravel(np.asarray(obj.num[0][0], dtype=float)),
                    np.ravel(np.asarray(obj.den[0][0], dtype=float)))
        raise ValueError(f"{name}: unsupported python-control object {kind}; expected a TransferFunction or StateSpace")
    raise ValueError(f"{name}: expected a scipy.signal.dlti or python-control system, got {type(obj).__name__}")


# -------------------------------------------------------------- theta <-> tf


def theta_to_tf(theta):
    """The model of eq. (6) as (num, den) in descending powers of z.

    Parameters
    ----------
    theta : array_like, shape (6,) or (5,)
        (b1, b2, b3, f1, f2, f3), or (b1, b2, f1, f2, f3) for nb = 2. The b are
        in V/V (plant output per actuation), the f dimensionless.

    Returns
    -------
    num : numpy.ndarray, shape (4,)
        (0, b1, b2, b3); b3 = 0 for nb = 2.
    den : numpy.ndarray, shape (4,)
        (1, f1, f2, f3).

    Notes
    -----
    These are ``scipy.signal.lfilter``'s (b, a): ``lfilter(num, den, u)`` is the
    model's noise-free output for the actuation u. The conversion copies the
    coefficients, so ``tf_to_theta(*theta_to_tf(theta))`` is exact.
    """
    theta = _vector("theta", theta)
    if theta.size not in (5, 6):
        raise ValueError(f"theta: expected length 6 (nb = 3) or 5 (nb = 2), got {theta.size}")
    nb = theta.size - 3
    num = np.zeros(4)
    num[1 : 1 + nb] = theta[:nb]
    den = np.r_[1.0, theta[nb:]]
    return num, den


def tf_to_theta(num, den, nb: int = 3) -> np.ndarray:
    """theta of eq. (6) from a transfer function in descending powers of z.

    Parameters
    ----------
    num : array_like
        Numerator coefficients, descending powers of z, at most 4 of them
        (shorter ones are padded on the left: (b1, b2, b3) is (0, b1, b2, b3)).
    den : array_like
        Denominator coefficients, descending powers of z, of degree exactly 3
        after leading zeros are dropped; it is normalised by den[0] (monic).
    nb : {3, 2}, optional
        Number of b coefficients.

    Returns
    -------
    numpy.ndarray, shape (nb + 3,)
        (b1, b2, [b3,] f1, f2, f3).

    Raises
    ------
    ValueError
        Naming ``num``, ``den`` or ``nb``: a denominator not of degree 3, a
        numerator longer than the denominator, a direct feedthrough b0 (the
        model is strictly proper), b3 != 0 when nb = 2 (a coefficient counts as
        zero when at most 1e-12 of the largest numerator coefficient), or
        coefficients that are not finite after normalisation.
    """
    nb = _check_nb(nb)
    num = _vector("num", num)
    den = _vector("den", den)
    nz = np.flatnonzero(den)
    if nz.size == 0:
        raise ValueError("den: all coefficients are zero")
    den = den[nz[0] :]
    if den.size != 4:
        raise ValueError(
            f"den: expected degree 3 (z^3 + f1 z^2 + f2 z + f3, 4 coefficients), got degree {den.size - 1}"
        )
    if num.size > 4:
        nzn = np.flatnonzero(num)
        num = num[nzn[0] :] if nzn.size else num[-4:]
        if num.size > 4:
            raise ValueError(f"num: degree {num.size - 1} exceeds den's degree 3 (the model is strictly proper)")
    num = np.r_[np.zeros(4 - num.size), num]
    a0 = den[0]
    with np.errstate(over="ignore", invalid="ignore"):
        num, den = num / a0, den / a0
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise ValueError(f"den: den[0] = {float(a0)!r} does not normalise to a monic denominator (coefficients overflow)")
    scale = np.max(np.abs(num))
    if abs(num[0]) > ZERO_RTOL * scale:
        raise ValueError(
            f"num: a direct feedthrough b0 = {float(num[0])!r} (the z^3 coefficient); the model "
            "b1 z^-1 + b2 z^-2 + b3 z^-3 has none"
        )
    if nb == 2 and abs(num[3]) > ZERO_RTOL * scale:
        raise ValueError(f"num: nb = 2 has no b3 z^-3 term, got b3 = {float(num[3])!r}")
    return np.r_[num[1 : 1 + nb], den[1:]]


def to_dlti(theta, dt: float = TS):
    """The model of eq. (6) as a ``scipy.signal.dlti`` transfer function.

    Parameters
    ----------
    theta : array_like, shape (6,) or (5,)
        (b1, b2, [b3,] f1, f2, f3).
    dt : float, optional
        Sampling time in s; default Ts = 1.6e-5 s.

    Returns
    -------
    scipy.signal.TransferFunction
        Discrete, num = (b1, b2, b3) (scipy drops the leading zero of
        ``theta_to_tf``), den = (1, f1, f2, f3), sampled every ``dt`` s.
        ``theta_from(to_dlti(theta, dt), dt=dt)`` returns theta exactly.
    """
    from scipy import signal

    dt = _check_dt(dt)
    num, den = theta_to_tf(theta)
    sys = signal.dlti([1.0], den, dt=dt)
    # Set num after construction: scipy's normalisation would drop a leading
    # coefficient below 1e-14 in absolute value (a tiny b1) with a warning.
    nz = np.flatnonzero(num)
    sys.num = num[nz[0] :] if nz.size else num[-1:]
    return sys


def theta_from(obj, nb: int = 3, dt: float = TS, *, name: str = "theta0") -> np.ndarray:
    """theta of eq. (6) from a parameter vector or a discrete model.

    Parameters
    ----------
    obj : array_like or scipy.signal.dlti or control.TransferFunction or control.StateSpace
        A sequence of nb + 3 real numbers (b1, b2, [b3,] f1, f2, f3), or a
        discrete SISO system of third order: a ``scipy.signal.dlti``
        (TransferFunction, ZerosPolesGain or StateSpace) or a python-control
        ``TransferFunction``/``StateSpace``.
    nb : {3, 2}, optional
        Number of b coefficients.
    dt : float, optional
        Sampling time in s a system must have (relative tolerance 1e-9);
        default Ts = 1.6e-5 s. A system with ``dt=True`` (discrete, sampling
        time unspecified, scipy's default) is accepted. Checked but unused for a
        sequence.
    name : str, optional
        The field named by a refusal.

    Returns
    -------
    numpy.ndarray, shape (nb + 3,)
        theta as float64.

    Raises
    ------
    ValueError
        Naming ``name`` (or ``dt``, ``nb``): a sequence of the wrong length, not
        1-D, not numbers or not finite; a continuous-time or MIMO system, one
        sampled at another rate than ``dt``, of another order than 3, with a
        direct feedthrough, with b3 != 0 when nb = 2, or whose denominator does
        not normalise. Stability is not checked here (``RpeOe`` checks it).
    """
    nb = _check_nb(nb)
    dt = _check_dt(dt)
    if is_system(obj):
        num, den = system_tf(obj, dt=dt, name=name)
        try:
            return tf_to_theta(num, den, nb=nb)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
    theta = _vector(name, obj)
    if theta.size != nb + 3:
        raise ValueError(f"{name}: expected length nb + 3 = {nb + 3}, got {theta.size}")
    return theta


# ------------------------------------------------------------------ estimator


class RpeEstimator(_core.RpeEstimator):
    """The recursive prediction-error estimator of eqs. (4)-(7) (the output-error model
    as the paper writes it, or its equation-error form with ``equation_error=True``),
    from a theta or a model. ``RpeOe`` is its former name, kept one release.

    ``RpeEstimator(theta0, forgetting_factor=0.99998, initial_covariance=100.0, nb=3, *, ...)``
    is ``resotrack._core.RpeEstimator`` (every argument and keyword as there), except
    that theta0 may also be a discrete model sampled at Ts = 1.6e-5 s: a
    ``scipy.signal.dlti`` or a python-control ``TransferFunction``/``StateSpace``
    of eq. (6), read by ``theta_from(theta0, nb=nb)``. For a model sampled at
    another rate pass ``theta_from(model, dt=...)`` instead.

    Parameters
    ----------
    theta0 : array_like or scipy.signal.dlti or control.TransferFunction or control.StateSpace
        Initial (b1, b2, [b3,] f1, f2, f3), or a model of eq. (6).
    forgetting_factor, initial_covariance, nb, **kwargs
        As ``resotrack._core.RpeEstimator``.

    Notes
    -----
    ``copy()`` is the core's and returns a ``resotrack._core.RpeEstimator``.
    """

    __slots__ = ()

    def __new__(cls, theta0, *args, **kwargs):
        # Every argument but theta0 goes to the core as given, so its defaults and
        # its checks stay the core's; nb (the 3rd positional or a keyword) only
        # tells theta_from how many b coefficients to read.
        nb = args[2] if len(args) > 2 else kwargs.get("nb", 3)
        return super().__new__(cls, theta_from(theta0, nb=nb), *args, **kwargs)


RpeOe = RpeEstimator
"""The former name of RpeEstimator (kept one release): it runs the equation-error form too."""
