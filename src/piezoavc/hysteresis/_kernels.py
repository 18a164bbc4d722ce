"""Numba kernels of the Preisach engine (private).

Memory representation (see :mod:`piezoavc.hysteresis.preisach` for the derivation).
A *memory* is the alternating sequence of dominant input extrema ``x[0..L]`` that
survived the wiping-out rule, plus the current input ``u``.  ``x[0] = E_min`` is a
base minimum; even indices are minima, odd indices maxima, so the parity of ``L``
tells the direction of the current segment (even: rising from ``x[L]``, odd:
falling from ``x[L]``).  ``S[k]`` is the prefix sum of the signed segment
contributions ``+F(hi, lo)`` (rising) and ``-F(hi, lo)`` (falling) of
``x[0..k]``, where ``F`` is the Everett function.  The output is

    P = 2 * P_plus - F_tot,    P_plus = S[L] +/- F(segment x[L] -> u),

which is the Mayergoyz memory-curve sum (spec §8.3b).  A state may hold two
memories whose outputs are averaged: that is how the demagnetised state with
neutral cells on the anti-diagonal (spec §8.3) is represented exactly.

All kernels take ``mode`` 0 (relay grid, interpolation="none") or 1
(interpolation="linear").  Cost per sample is O(1) amortised: pops are paid for
by the pushes that created them.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

RELAY = 0
LINEAR = 1


@njit(cache=True, inline="always")
def _everett(mode, a, b, e_min, inv_delta, n, nodes, table):
    """Everett function F(a, b) for a >= b (0 otherwise), in C/m^2.

    Relay mode: ``table[I(a), J(b)]`` with I(a) the last node <= a and J(b) the
    first node >= b, found with exact comparisons against ``nodes``.
    Linear mode: bilinear interpolation of ``table`` (zero diagonal) in square
    cells, barycentric ``T[i+1, i] * (a - b) / delta`` in the triangular cells
    cut by the diagonal, so that ``F(a, a) = 0`` and F is continuous.
    """
    if a < b:
        return 0.0
    ta = (a - e_min) * inv_delta
    tb = (b - e_min) * inv_delta
    if mode == RELAY:
        i = int(ta)
        if i > n - 1:
            i = n - 1
        if i < 0:
            i = 0
        while i + 1 < n and nodes[i + 1] <= a:
            i += 1
        while i > 0 and nodes[i] > a:
            i -= 1
        j = int(tb)
        if j > n - 1:
            j = n - 1
        if j < 0:
            j = 0
        while j < n - 1 and nodes[j] < b:
            j += 1
        while j > 0 and nodes[j - 1] >= b:
            j -= 1
        if i < j:
            return 0.0
        return table[i, j]
    ia = int(ta)
    if ia > n - 2:
        ia = n - 2
    if ia < 0:
        ia = 0
    ib = int(tb)
    if ib > n - 2:
        ib = n - 2
    if ib < 0:
        ib = 0
    if ia > ib:
        fa = ta - ia
        fb = tb - ib
        return ((1.0 - fa) * ((1.0 - fb) * table[ia, ib] + fb * table[ia, ib + 1])
                + fa * ((1.0 - fb) * table[ia + 1, ib] + fb * table[ia + 1, ib + 1]))
    if ia == ib:
        return table[ia + 1, ia] * (ta - tb)
    return 0.0


@njit(cache=True)
def run_kernel(mode, e_min, inv_delta, n, nodes, table, f_tot, E, out, x, S, L, u, n_mem):
    """Advance the state through ``E`` writing the polarization into ``out``.

    Parameters
    ----------
    x, S : float64[2, cap]
        Extrema and prefix sums of up to two memories (modified in place).
    L : int64[2]
        Index of the top extremum of each memory.
    u : float64[2]
        Current input of each memory, V/m.
    n_mem : int64[1]
        Number of active memories (1 or 2; 2 while the demagnetised state's
        neutral cells are not all switched).

    Returns
    -------
    int
        Number of samples processed; less than ``len(E)`` when a memory is full
        (the caller grows ``x``/``S`` and calls again from there).
    """
    cap = x.shape[1]
    for k in range(E.shape[0]):
        v = E[k]
        nm = n_mem[0]
        for m in range(nm):
            if L[m] + 2 >= cap:
                return k
        acc = 0.0
        popped = False
        for m in range(nm):
            Lm = L[m]
            um = u[m]
            if Lm % 2 == 0:  # rising from the minimum x[Lm]
                if v >= um:
                    um = v
                    while Lm >= 2 and v >= x[m, Lm - 1]:
                        Lm -= 2
                        popped = True
                else:  # reversal: um becomes a maximum
                    Lm += 1
                    x[m, Lm] = um
                    S[m, Lm] = S[m, Lm - 1] + _everett(
                        mode, um, x[m, Lm - 1], e_min, inv_delta, n, nodes, table)
                    um = v
                    while Lm >= 3 and v <= x[m, Lm - 1]:
                        Lm -= 2
                        popped = True
            else:  # falling from the maximum x[Lm]
                if v <= um:
                    um = v
                    while Lm >= 3 and v <= x[m, Lm - 1]:
                        Lm -= 2
                        popped = True
                else:  # reversal: um becomes a minimum
                    Lm += 1
                    x[m, Lm] = um
                    S[m, Lm] = S[m, Lm - 1] - _everett(
                        mode, x[m, Lm - 1], um, e_min, inv_delta, n, nodes, table)
                    um = v
                    while Lm >= 2 and v >= x[m, Lm - 1]:
                        Lm -= 2
                        popped = True
            if Lm % 2 == 0:
                acc += S[m, Lm] + _everett(mode, um, x[m, Lm], e_min, inv_delta, n, nodes, table)
            else:
                acc += S[m, Lm] - _everett(mode, x[m, Lm], um, e_min, inv_delta, n, nodes, table)
            L[m] = Lm
            u[m] = um
        if nm == 2:
            out[k] = acc - f_tot  # 2 * mean(P_plus) - F_tot
            if popped and L[0] == L[1] and u[0] == u[1]:
                same = True
                for i in range(L[0] + 1):
                    if x[0, i] != x[1, i]:
                        same = False
                        break
                if same:
                    n_mem[0] = 1
        else:
            out[k] = 2.0 * acc - f_tot
    return E.shape[0]


@njit(cache=True, parallel=True)
def run_batch_kernel(mode, e_min, inv_delta, n, nodes, table, f_tot, E, out, x, S, L, u, n_mem,
                     done):
    """Run independent rows of ``E`` (n_rows, n_samples), each with its own state.

    ``x``/``S`` are (n_rows, 2, cap), ``L``/``u`` (n_rows, 2), ``n_mem`` (n_rows, 1);
    ``done[r]`` receives the number of samples row ``r`` processed.
    """
    for r in prange(E.shape[0]):
        done[r] = run_kernel(mode, e_min, inv_delta, n, nodes, table, f_tot, E[r], out[r],
                             x[r], S[r], L[r], u[r], n_mem[r])


def empty_memory(cap: int) -> tuple[np.ndarray, np.ndarray]:
    """Allocate the extrema and prefix-sum arrays of a two-memory state."""
    return np.zeros((2, cap)), np.zeros((2, cap))
