"""numba settings shared by the compiled kernels (private)."""

from __future__ import annotations


def _refcount_free() -> dict:
    """``njit`` options that compile a kernel without NRT reference counting.

    Every array a numba function receives or rebinds (including the arguments of an inlined
    helper) costs an atomic ``NRT_incref``/``NRT_decref`` pair per call; in per-sample
    kernels these locked instructions, not the arithmetic, dominate the cost.  Kernels
    compiled with these options must never allocate: the caller (Python or another kernel)
    owns the arrays for the duration of the call.  ``_nrt`` is a numba target option without
    a public spelling; if a numba version lacks it the kernels compile normally (slower,
    same results).
    """
    from numba.core.cpu import CPUTargetOptions

    return {"_nrt": False} if hasattr(CPUTargetOptions, "_nrt") else {}


NO_REFCOUNT: dict = _refcount_free()
"""Options for ``njit(**NO_REFCOUNT)``: no reference counting (non-allocating kernels only)."""
