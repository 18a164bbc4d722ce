"""Controller protocol and registry (spec §10).

Every controller follows one streaming protocol:

``reset()``
    Back to the initial weights and an empty history.
``step(x, e_prev) -> u``
    One sample: first adapt with the error ``e_prev`` (m/s^2) that the *previous* command
    produced, then take the new reference sample ``x`` (m/s^2) and return the command
    ``u`` (V).  This is exactly the textbook order ``u(n) = w(n) x(n)``, measure ``e(n)``,
    ``w(n+1) = w(n) - mu r(n) e(n)``, written so that a real-time loop needs one call per
    sample.
``freeze()`` / ``unfreeze()``
    Stop / resume adaptation (used by the frozen-weight measurement).
``state`` / ``restore(state)``
    Copyable :class:`ControllerState`.

The compiled whole-run loops in :mod:`piezoavc.control._kernels` call the same compiled
per-sample functions, so ``run`` (compiled) equals a Python loop of ``step`` (tested to
1e-12; in practice bit for bit).

:data:`CONTROLLERS` maps the names used by the config and the CLI (``"A1"``, ``"A2"``,
``"H"``) to factories.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from piezoavc.errors import ParameterError

__all__ = ["CONTROLLERS", "Controller", "ControllerState", "get_controller", "register"]


@dataclass(frozen=True, eq=False)
class ControllerState:
    """A frozen snapshot of a controller's runtime arrays (copies)."""

    name: str
    arrays: dict[str, np.ndarray]

    def copy_arrays(self) -> dict[str, np.ndarray]:
        """Fresh writable copies of the arrays."""
        return {k: v.copy() for k, v in self.arrays.items()}


@runtime_checkable
class Controller(Protocol):
    """Streaming controller protocol (see the module docstring)."""

    name: str

    def reset(self) -> None:
        """Initial weights, empty history."""

    def step(self, x: float, e_prev: float) -> float:
        """Adapt with ``e_prev``, take reference ``x``, return the command (V)."""

    def freeze(self) -> None:
        """Stop adaptation."""

    def unfreeze(self) -> None:
        """Resume adaptation."""


class ArrayStateMixin:
    """State handling for controllers whose runtime state is a dict of numpy arrays."""

    _state_names: tuple[str, ...] = ()
    name: str = "?"

    @property
    def state(self) -> ControllerState:
        """Snapshot of the runtime arrays."""
        return ControllerState(self.name, {k: getattr(self, k).copy()
                                           for k in self._state_names})

    def restore(self, state: ControllerState) -> None:
        """Continue from a snapshot taken by :attr:`state`."""
        if not isinstance(state, ControllerState) or state.name != self.name:
            raise ParameterError(f"state={state!r} is invalid: allowed a ControllerState of "
                                 f"{self.name}")
        for k, v in state.copy_arrays().items():
            getattr(self, k)[...] = v

    def copy(self):
        """Independent deep copy."""
        return copy.deepcopy(self)


CONTROLLERS: dict[str, Callable[..., Any]] = {}
"""Registry: controller name -> factory ``(plant, **options) -> Controller``."""


def register(name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Class/function decorator adding a factory to :data:`CONTROLLERS`."""

    def deco(factory: Callable[..., Any]) -> Callable[..., Any]:
        CONTROLLERS[name] = factory
        return factory

    return deco


def get_controller(name: str) -> Callable[..., Any]:
    """The factory registered under ``name`` (ParameterError naming the allowed names)."""
    _load_builtin()
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise ParameterError(f"controller={name!r} is invalid: allowed "
                             f"{', '.join(sorted(CONTROLLERS))}") from None


def _load_builtin() -> None:
    import piezoavc.control.fxlms  # noqa: F401
    import piezoavc.control.harmonic  # noqa: F401
