"""Brute-force relay-grid Preisach model: the test oracle of the fast engine.

Every hysteron of the grid is stored and updated explicitly, O(n^2) per sample.
Semantics (docs §8.1, §8.3): hysteron (i, j), ``i >= j``, switches up when the
input *rises* to ``E >= alpha_i`` and down when it *falls* to ``E <= beta_j``; an
input equal to the previous one changes nothing.  Nothing here is fast, and
nothing here shares code with the Everett/memory engine.
"""

from __future__ import annotations

import numpy as np


class RelayGridReference:
    """Explicit relay grid with weights ``w[i, j]`` (C/m^2) on nodes ``nodes`` (V/m).

    Parameters
    ----------
    nodes
        Threshold nodes, V/m, increasing.
    weights
        ``w[i, j]`` for ``alpha_i = nodes[i]``, ``beta_j = nodes[j]``; ``i < j`` ignored.
    state
        ``"negative"``, ``"positive"`` or ``"demagnetized"`` (docs §8.3: +1 where
        ``alpha + beta < 0``, -1 where ``> 0``, 0 on the anti-diagonal).
    """

    def __init__(self, nodes: np.ndarray, weights: np.ndarray, state: str = "demagnetized"):
        self.nodes = np.asarray(nodes, dtype=float)
        n = self.nodes.size
        self.valid = np.tril(np.ones((n, n), dtype=bool))
        self.w = np.where(self.valid, np.asarray(weights, dtype=float), 0.0)
        self.alpha = np.broadcast_to(self.nodes[:, None], (n, n))
        self.beta = np.broadcast_to(self.nodes[None, :], (n, n))
        self.reset(state)

    def reset(self, state: str = "demagnetized") -> None:
        """Set one of the named initial states."""
        n = self.nodes.size
        if state == "negative":
            self.s = -np.ones((n, n))
            self.e_prev = self.nodes[0]
        elif state == "positive":
            self.s = np.ones((n, n))
            self.e_prev = self.nodes[-1]
        elif state == "demagnetized":
            total = self.alpha + self.beta
            self.s = np.where(total < 0, 1.0, np.where(total > 0, -1.0, 0.0))
            self.e_prev = 0.0
        else:
            raise ValueError(f"state={state!r}")
        self.s = np.where(self.valid, self.s, 0.0)

    def step(self, e: float) -> float:
        """Apply one input sample (V/m) and return the polarization (C/m^2)."""
        if e > self.e_prev:
            self.s[self.valid & (self.alpha <= e)] = 1.0
        elif e < self.e_prev:
            self.s[self.valid & (self.beta >= e)] = -1.0
        self.e_prev = e
        return float(np.sum(self.w * self.s))

    def run(self, e: np.ndarray) -> np.ndarray:
        """Apply a sequence of samples; returns the polarization after each."""
        return np.array([self.step(float(v)) for v in np.asarray(e, dtype=float)])
