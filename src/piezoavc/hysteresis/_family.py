"""Shared machinery of the compiled hysteresis families (private; docs §16.1)."""

from __future__ import annotations

import math
from typing import Any, ClassVar, NamedTuple

import numpy as np

from piezoavc.errors import ParameterError, require

MODEL_FORMAT = 1
"""Version of the model-file dict written by ``to_dict``."""


def _frozen(state: NamedTuple) -> Any:
    """A copy of a state NamedTuple whose arrays are read-only."""
    out = []
    for a in state:
        c = np.array(a, dtype=float)
        c.setflags(write=False)
        out.append(c)
    return type(state)(*out)


def check_record(u: Any, name: str = "u", unit: str = "V") -> np.ndarray:
    """``u`` as a finite 1-D float64 C-contiguous array (no copy when it is one already).

    Raises a :class:`ParameterError` naming the first bad sample otherwise.  The kernels
    only read the record.
    """
    try:
        arr = np.ascontiguousarray(u, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} is invalid: allowed a 1-D array of numbers in "
                             f"{unit}") from None
    require(arr.ndim == 1, name, f"an array of shape {arr.shape}",
            f"a 1-D array of samples in {unit}")
    require(arr.size > 0, name, "an empty array", "at least one sample")
    # one pass: a finite sum means finite samples (an overflowing sum falls to the full check)
    if not math.isfinite(float(np.sum(arr))) and not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ParameterError(f"{name}[{bad}]={arr[bad]} is invalid: allowed finite samples "
                             f"in {unit}")
    return arr


def check_vector(v: Any, name: str, *, size: int | None = None, min_size: int = 1
                 ) -> np.ndarray:
    """A finite 1-D float64 array (a parameter), else a :class:`ParameterError`."""
    try:
        arr = np.array(v, dtype=float, ndmin=1)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} is invalid: allowed a 1-D array of numbers") from None
    require(arr.ndim == 1, name, f"shape {arr.shape}", "a 1-D array")
    if size is not None:
        require(arr.size == size, name, f"{arr.size} values", f"{size} values")
    require(arr.size >= min_size, name, f"{arr.size} values", f">= {min_size} values")
    require(bool(np.all(np.isfinite(arr))), name, "non-finite values", "finite numbers")
    return np.ascontiguousarray(arr)


class KernelModel:
    """Shared machinery of the compiled families: a params/state pair and two kernels.

    Subclasses set ``family`` and define ``_run_kernel(params, state, u, out)``,
    ``_step_flat(*params, *state, u)`` (the step on the unpacked params and state),
    define ``_params`` (a NamedTuple of arrays / floats), ``_zero_state()``,
    ``to_dict()`` and ``from_dict()``.
    """

    family: ClassVar[str] = ""
    input_unit: ClassVar[str] = "V"
    output_unit: ClassVar[str] = "m"
    _params: Any
    _state: Any

    def _zero_state(self) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def params(self) -> Any:
        """The kernel's constant parameters (a NamedTuple; do not modify its arrays)."""
        return self._params

    @property
    def state(self) -> Any:
        """A frozen copy of the current state (a NamedTuple of read-only arrays)."""
        return _frozen(self._state)

    def kernel_state(self) -> Any:
        """A writable copy of the state for the compiled kernels (``step``/``run``)."""
        return type(self._state)(*(np.array(a, dtype=float) for a in self._state))

    def restore(self, state: Any, /) -> None:
        """Continue from ``state`` (a state of this family with this model's shapes)."""
        if not isinstance(state, type(self._state)):
            raise ParameterError(f"state={type(state).__name__} is invalid: allowed a "
                                 f"{type(self._state).__name__}")
        for name, mine, new in zip(state._fields, self._state, state, strict=True):
            arr = np.asarray(new, dtype=float)
            require(arr.shape == mine.shape, f"state.{name}", f"shape {arr.shape}",
                    f"shape {mine.shape} (this model's)")
            require(bool(np.all(np.isfinite(arr))), f"state.{name}", "non-finite values",
                    "finite numbers")
            mine[...] = arr

    def reset(self, state: Any = None) -> None:
        """Back to the relaxed state (input 0, no hysteretic memory), or restore ``state``."""
        if state is None:
            for mine, zero in zip(self._state, self._zero_state(), strict=True):
                mine[...] = zero
        else:
            self.restore(state)

    def copy(self) -> Any:
        """An independent copy (same parameters, same current state)."""
        new = type(self).__new__(type(self))
        new.__dict__.update(self.__dict__)
        new._state = self.kernel_state()
        return new

    def run(self, u: np.ndarray, /) -> np.ndarray:
        """Outputs (``output_unit``) for the input record ``u`` (``input_unit``, 1-D).

        Continues from the current state; a chunked run equals the one-shot run bit for bit.
        """
        arr = check_record(u, "u", self.input_unit)
        out = np.empty(arr.size)
        type(self)._run_kernel(self._params, self._state, arr, out)
        return out

    def step(self, u: float, /) -> float:
        """Output (``output_unit``) after one input sample ``u`` (``input_unit``)."""
        try:
            v = float(u)
        except (TypeError, ValueError):
            raise ParameterError(f"u={u!r} is invalid: allowed one finite sample in "
                                 f"{self.input_unit}") from None
        if not math.isfinite(v):
            raise ParameterError(f"u={v} is invalid: allowed one finite sample in "
                                 f"{self.input_unit}")
        # the same compiled body as the public ``*_step`` kernel, called on the unpacked
        # params and state: numba types plain arrays and floats in C, NamedTuples in Python
        return float(type(self)._step_flat(*self._params, *self._state, v))

    def _header(self) -> dict:
        return {"family": self.family, "format": MODEL_FORMAT,
                "units": {"input": self.input_unit, "output": self.output_unit}}

    def _with_units(self, d: dict) -> Any:
        """``self`` with the input/output units of a model dict (an inverse swaps them)."""
        units = d.get("units", {})
        require(isinstance(units, dict), "model.units", units, "a dict with input/output")
        for key in ("input", "output"):
            if key in units:
                require(isinstance(units[key], str), f"model.units.{key}", units[key],
                        "a unit string")
                setattr(self, f"{key}_unit", units[key])
        return self

    @classmethod
    def _check_header(cls, d: dict) -> None:
        require(isinstance(d, dict), "model", type(d).__name__, "a dict")
        require(d.get("family") == cls.family, "model.family", d.get("family"),
                f"{cls.family!r}")
        require(d.get("format") == MODEL_FORMAT, "model.format", d.get("format"),
                f"{MODEL_FORMAT}")
