"""LTI adapters at the edge: a linear system given any usual way, as FIR taps, once.

A secondary-path model or a linear plant may be given as

* a FIR array (the taps, used as they are);
* a :mod:`scipy.signal` LTI object: ``dlti``/``TransferFunction``/``StateSpace``/
  ``ZerosPolesGain`` with a sampling interval, or a continuous ``lti`` (discretised at ``fs``);
* a `python-control <https://python-control.readthedocs.io>`_ ``TransferFunction`` or
  ``StateSpace`` (the optional extra ``piezoavc[control]``), discrete or continuous;
* a ``(num, den)`` pair of discrete transfer-function coefficients (descending powers of z).

:func:`to_fir` turns any of them into the ``n_taps`` impulse-response taps
``h[k] = y(kT)`` for a unit-sample input ``u = [1, 0, 0, ...]`` (so that
``y = lfilter(h, 1, u)``), in the system's own units (e.g. (m/s²)/V).  The conversion happens
once, where the object enters the package; the numerical core only ever sees taps.

Impulse scaling.  The taps are the response to a unit *sample*, not to a Dirac impulse:
``scipy.signal.dimpulse`` returns exactly these; python-control's discrete
``impulse_response`` returns them divided by ``dt`` (it approximates a Dirac impulse of unit
area with one sample of height ``1/dt``: python-control issues #974 and #813), so the taps of
a python-control system are *not* its ``impulse_response`` output.  This module computes the
taps itself from the system's coefficients (a transfer function is filtered with
``lfilter``, a state space gives its Markov parameters ``D, CB, CAB, ...``), so neither
library's convention enters, and the tests compare the result with both libraries' own
responses (scipy's taps, python-control's times ``dt``).

Continuous systems are discretised at ``fs`` first (``method="zoh"`` by default, the DAC's
zero-order hold; any method of :func:`scipy.signal.cont2discrete` or
``control.sample_system``).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from piezoavc.errors import ParameterError, require

__all__ = ["discrete_ss", "discrete_tf", "is_lti", "is_state_space", "sampling_rate", "to_fir"]

log = logging.getLogger(__name__)

_TAIL_WARN = 1e-6  # relative energy beyond n_taps that earns a warning


def _is_scipy_lti(obj: Any) -> bool:
    mod = type(obj).__module__ or ""
    return mod.startswith("scipy.signal") and hasattr(obj, "dt")


def _is_control(obj: Any) -> bool:
    mod = type(obj).__module__ or ""
    return mod.split(".")[0] == "control" and hasattr(obj, "dt")


def is_lti(obj: Any) -> bool:
    """True if ``obj`` is a scipy.signal or python-control LTI object (not an array)."""
    return _is_scipy_lti(obj) or _is_control(obj)


def _check_fs(fs: float | None, dt: float | None, what: str) -> float:
    """The sampling interval: the system's ``dt`` (checked against ``fs``) or ``1/fs``."""
    if fs is not None:
        fs = float(fs)
        require(math.isfinite(fs) and fs > 0, "fs", fs, "a finite number > 0 (Hz)")
    if dt is None:
        if fs is None:
            raise ParameterError(f"fs=None is invalid for {what}: allowed the sampling rate "
                                 "in Hz (the system has no sampling interval of its own)")
        return 1.0 / fs
    if fs is not None and not math.isclose(dt * fs, 1.0, rel_tol=1e-9):
        raise ParameterError(f"fs={fs:g} is invalid for {what} with dt={dt:g} s: allowed "
                             f"{1.0 / dt:g} Hz (1/dt) or None")
    return float(dt)


def _tf_taps(num: np.ndarray, den: np.ndarray, n: int) -> np.ndarray:
    """Unit-sample response of ``num(z)/den(z)`` (descending powers of z), ``n`` samples."""
    from scipy.signal import lfilter

    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if den.size == 0 or den[0] == 0:
        raise ParameterError("den is invalid: allowed a nonzero leading coefficient")
    num = np.trim_zeros(num, "f") if np.any(num) else np.zeros(1)
    if num.size > den.size:
        raise ParameterError(f"num has degree {num.size - 1} > den degree {den.size - 1}: "
                             "allowed a causal (proper) transfer function")
    b = np.concatenate([np.zeros(den.size - num.size), num])  # z^-1 form
    delta = np.zeros(n)
    delta[0] = 1.0
    return lfilter(b, den, delta)


def _siso(A: Any, B: Any, C: Any, D: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(A, B, C, D)`` of a SISO state space as C-contiguous arrays: (n, n), (n,), (n,), float.

    Raises
    ------
    ParameterError
        More than one input or output.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    C = np.asarray(C, dtype=float).reshape(-1, A.shape[0])
    D = np.atleast_2d(np.asarray(D, dtype=float))
    if B.shape[1] != 1 or C.shape[0] != 1:
        raise ParameterError(f"system is invalid: {C.shape[0]} outputs x {B.shape[1]} inputs; "
                             "allowed a single-input single-output system")
    return (np.ascontiguousarray(A), np.ascontiguousarray(B[:, 0]),
            np.ascontiguousarray(C[0]), float(D[0, 0]))


def _ss_taps(A: Any, B: Any, C: Any, D: Any, n: int) -> np.ndarray:
    """Markov parameters ``D, CB, CAB, CA²B, ...`` of a SISO discrete state space."""
    A, b, c, d = _siso(A, B, C, D)
    h = np.empty(n)
    h[0] = d
    x = b.copy()
    for k in range(1, n):
        h[k] = c @ x
        x = A @ x
    return h


def _scipy_taps(sys: Any, fs: float | None, n: int, method: str) -> np.ndarray:
    from scipy import signal

    if sys.dt is None:  # continuous: discretise at fs
        T = _check_fs(fs, None, "a continuous scipy.signal system")
        sys = sys.to_discrete(T, method=method)
    else:
        _check_fs(fs, sys.dt, "a scipy.signal dlti")
    if isinstance(sys, signal.StateSpace):
        return _ss_taps(sys.A, sys.B, sys.C, sys.D, n)
    tf = sys.to_tf() if not isinstance(sys, signal.TransferFunction) else sys
    num = np.asarray(tf.num, dtype=float)
    if num.ndim > 1:
        if num.shape[0] != 1:
            raise ParameterError(f"system is invalid: {num.shape[0]} outputs; allowed a "
                                 "single-input single-output system")
        num = num[0]
    return _tf_taps(num, tf.den, n)


def _control_discrete(sys: Any, fs: float | None, method: str) -> Any:
    """A python-control system in discrete time at ``fs`` (sampled if continuous)."""
    import control

    dt = sys.dt
    if dt is None or dt is False or (not isinstance(dt, bool) and dt == 0):
        return control.sample_system(sys, _check_fs(fs, None, "a continuous python-control "
                                                    "system"), method=method)
    if dt is True:  # discrete with an unspecified sampling interval: take fs
        _check_fs(fs, None, "a python-control system with dt=True")
    else:
        _check_fs(fs, float(dt), "a python-control discrete system")
    return sys


def _control_taps(sys: Any, fs: float | None, n: int, method: str) -> np.ndarray:
    import control

    if sys.ninputs != 1 or sys.noutputs != 1:
        raise ParameterError(f"system is invalid: {sys.noutputs} outputs x {sys.ninputs} "
                             "inputs; allowed a single-input single-output system")
    sys = _control_discrete(sys, fs, method)
    if isinstance(sys, control.StateSpace):
        A, B, C, D = control.ssdata(sys)
        return _ss_taps(A, B, C, D, n)
    num, den = control.tfdata(sys)
    return _tf_taps(num[0][0], den[0][0], n)


def to_fir(system: Any, *, n_taps: int | None = None, fs: float | None = None,
           method: str = "zoh", tail_warning: bool = True) -> np.ndarray:
    """FIR taps of a linear system given as taps, a scipy.signal or a python-control system.

    Parameters
    ----------
    system
        A 1-D array of taps; a :mod:`scipy.signal` ``dlti`` / ``TransferFunction`` /
        ``StateSpace`` / ``ZerosPolesGain`` (discrete, or continuous ``lti`` discretised at
        ``fs``); a python-control ``TransferFunction`` / ``StateSpace`` (discrete or
        continuous); or a ``(num, den)`` tuple of discrete coefficients in descending powers
        of z (sampling interval ``1/fs``).  Single input, single output.
    n_taps
        Number of taps returned.  Required for a system; for an array, the array is
        zero-padded or truncated to it (default: its own length).
    fs
        Sampling rate, Hz.  Required for continuous systems, ``(num, den)`` pairs and
        python-control systems with ``dt=True``; for a discrete system it must equal
        ``1/dt`` if given.
    method
        Discretisation of a continuous system (``"zoh"``, ``"foh"``, ``"bilinear"``, ...).
    tail_warning
        Log a warning when the impulse response still holds more than 1e-6 of its energy
        beyond ``n_taps`` (the truncation is then not negligible).

    Returns
    -------
    numpy.ndarray
        ``n_taps`` float taps ``h[k]``, the response at ``t = kT`` to a unit sample at
        ``t = 0``, in the system's units (output unit per input unit).

    Raises
    ------
    ParameterError
        A MIMO or improper system, a missing or inconsistent ``fs``, a bad ``n_taps``, an
        object of another type (the message names it).

    Notes
    -----
    python-control's discrete ``impulse_response`` is these taps divided by ``dt``; scipy's
    ``dimpulse`` is these taps (see the module docstring).

    Examples
    --------
    The FIR of a system equals the FIR it was made from:

    >>> import numpy as np
    >>> from scipy import signal
    >>> h = np.array([0.0, 0.01, 0.005])
    >>> sys = signal.dlti(h, [1.0, 0.0, 0.0], dt=1 / 2500)
    >>> bool(np.allclose(to_fir(sys, n_taps=3), h, rtol=0, atol=1e-15))
    True
    """
    if n_taps is not None:
        require(isinstance(n_taps, int | np.integer) and not isinstance(n_taps, bool)
                and n_taps >= 1, "n_taps", n_taps, "an integer >= 1")
        n_taps = int(n_taps)
    if _is_scipy_lti(system) or _is_control(system):
        if n_taps is None:
            raise ParameterError("n_taps=None is invalid for an LTI system: allowed an "
                                 "integer >= 1 (the FIR length)")
        fn = _scipy_taps if _is_scipy_lti(system) else _control_taps
        taps = fn(system, fs, n_taps + (64 if tail_warning else 0), method)
        if tail_warning:
            total = float(np.sum(taps**2))
            tail = float(np.sum(taps[n_taps:]**2))
            if total > 0 and tail > _TAIL_WARN * total:
                log.warning("to_fir: %.2g of the impulse response's energy lies beyond "
                            "n_taps=%d (truncated)", tail / total, n_taps)
            taps = taps[:n_taps]
        log.debug("to_fir: %s -> %d taps", type(system).__name__, n_taps)
        return np.ascontiguousarray(taps, dtype=float)
    if isinstance(system, tuple) and len(system) == 2:
        _check_fs(fs, None, "a (num, den) pair")
        if n_taps is None:
            raise ParameterError("n_taps=None is invalid for a (num, den) pair: allowed an "
                                 "integer >= 1")
        return _tf_taps(system[0], system[1], n_taps)
    try:
        h = np.asarray(system, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"system={type(system).__name__} is invalid: allowed FIR taps, "
                             "a scipy.signal LTI object, a python-control system or a "
                             "(num, den) pair") from None
    require(h.ndim == 1 and h.size >= 1, "system", f"an array of shape {h.shape}",
            "a 1-D array of FIR taps")
    require(bool(np.all(np.isfinite(h))), "system", "non-finite taps", "finite taps")
    if n_taps is None:
        return h.copy()
    out = np.zeros(n_taps)
    m = min(n_taps, h.size)
    out[:m] = h[:m]
    return out


def sampling_rate(system: Any) -> float | None:
    """The sampling rate ``1/dt`` of a discrete LTI object, Hz; None if it has none.

    None for a continuous system, a python-control system with ``dt=True`` (discrete with
    an unspecified interval), an array or a ``(num, den)`` pair: the caller's ``fs`` rules.
    """
    if not is_lti(system):
        return None
    dt = system.dt
    if dt is None or isinstance(dt, bool) or dt == 0:
        return None
    return 1.0 / float(dt)


def discrete_tf(system: Any, *, fs: float | None = None,
                method: str = "zoh") -> tuple[np.ndarray, np.ndarray]:
    """Discrete transfer-function coefficients ``(b, a)`` of a system, in powers of z^-1.

    The exact (not truncated) system, for filtering with ``scipy.signal.lfilter(b, a, u)``:
    FIR taps give ``(h, [1])``; a ``(num, den)`` pair (descending powers of z) is padded
    to the same length (``num`` delayed by the degree difference); a scipy.signal or
    python-control system is discretised at ``fs`` if continuous (``method``, as
    :func:`to_fir`) and turned into a transfer function (a state space through
    ``scipy.signal.ss2tf``).  ``a[0] = 1``.

    Parameters
    ----------
    system
        As for :func:`to_fir` (single input, single output).
    fs
        Sampling rate, Hz (required where :func:`to_fir` requires it; checked against the
        system's ``1/dt``).
    method
        Discretisation of a continuous system.

    Returns
    -------
    b, a : numpy.ndarray
        Numerator and denominator in powers of ``z^-1``, ``a[0] == 1``; output unit per
        input unit.
    """
    from scipy import signal

    def z_inv(num: Any, den: Any) -> tuple[np.ndarray, np.ndarray]:
        num = np.atleast_1d(np.asarray(num, dtype=float)).ravel()
        den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)).ravel(), "f")
        if den.size == 0:
            raise ParameterError("den is invalid: allowed a nonzero leading coefficient")
        num = np.trim_zeros(num, "f") if np.any(num) else np.zeros(1)
        if num.size > den.size:
            raise ParameterError(f"num has degree {num.size - 1} > den degree "
                                 f"{den.size - 1}: allowed a causal (proper) system")
        b = np.concatenate([np.zeros(den.size - num.size), num])
        return b / den[0], den / den[0]

    if _is_scipy_lti(system):
        sys = system
        if sys.dt is None:  # through the state space: no BadCoefficients warning from
            # a numerator whose leading coefficient the discretisation leaves at ~1e-17
            sys = sys.to_ss().to_discrete(_check_fs(fs, None, "a continuous scipy.signal "
                                                    "system"), method=method)
        else:
            _check_fs(fs, sys.dt, "a scipy.signal dlti")
        if isinstance(sys, signal.StateSpace):
            if sys.B.shape[1] != 1 or sys.C.shape[0] != 1:
                raise ParameterError("system is invalid: allowed a single-input "
                                     "single-output system")
            num, den = signal.ss2tf(sys.A, sys.B, sys.C, sys.D)
            return z_inv(num[0], den)
        tf = sys if isinstance(sys, signal.TransferFunction) else sys.to_tf()
        num = np.asarray(tf.num, dtype=float)
        if num.ndim > 1:
            if num.shape[0] != 1:
                raise ParameterError("system is invalid: allowed a single-input "
                                     "single-output system")
            num = num[0]
        return z_inv(num, tf.den)
    if _is_control(system):
        import control

        sys = system
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise ParameterError(f"system is invalid: {sys.noutputs} outputs x "
                                 f"{sys.ninputs} inputs; allowed a single-input "
                                 "single-output system")
        sys = _control_discrete(sys, fs, method)
        if isinstance(sys, control.StateSpace):
            A, B, C, D = control.ssdata(sys)
            num, den = signal.ss2tf(A, B, C, D)
            return z_inv(num[0], den)
        num, den = control.tfdata(sys)
        return z_inv(num[0][0], den[0][0])
    if isinstance(system, tuple) and len(system) == 2:
        _check_fs(fs, None, "a (num, den) pair")
        return z_inv(*system)
    h = to_fir(system)
    return h, np.ones(1)


def is_state_space(system: Any) -> bool:
    """True for a scipy.signal or python-control ``StateSpace`` (continuous or discrete)."""
    if _is_scipy_lti(system):
        from scipy import signal

        return isinstance(system, signal.StateSpace)
    if _is_control(system):
        import control

        return isinstance(system, control.StateSpace)
    return False


def discrete_ss(system: Any, *, fs: float | None = None, method: str = "zoh"
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Discrete state-space matrices ``(A, B, C, D)`` of a SISO state-space system.

    A state space is kept as one: turning a high-order one into a transfer function
    (``ss2tf``) computes the characteristic polynomial from eigenvalues, which loses digits
    (a 59-tap FIR as a shift-register state space came back with errors of 1e-4).  A
    continuous system is discretised at ``fs`` (``method``, as :func:`to_fir`).

    Returns
    -------
    A : numpy.ndarray
        State matrix, shape (n, n), of ``x(k+1) = A x(k) + B u(k)``.
    B : numpy.ndarray
        Input vector, shape (n,).
    C : numpy.ndarray
        Output vector, shape (n,), of ``y(k) = C x(k) + D u(k)``.
    D : float
        Direct feedthrough, output unit per input unit.
    """
    if not is_state_space(system):
        raise ParameterError(f"system={type(system).__name__} is invalid: allowed a "
                             "scipy.signal or python-control StateSpace")
    if _is_scipy_lti(system):
        sys = system
        if sys.dt is None:
            sys = sys.to_discrete(_check_fs(fs, None, "a continuous scipy.signal system"),
                                  method=method)
        else:
            _check_fs(fs, sys.dt, "a scipy.signal dlti")
        A, B, C, D = sys.A, sys.B, sys.C, sys.D
    else:
        import control

        sys = system
        sys = _control_discrete(sys, fs, method)
        A, B, C, D = control.ssdata(sys)
    return _siso(A, B, C, D)
