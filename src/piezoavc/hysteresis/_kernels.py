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
BLOCK = 1024
"""Samples per block; a memory must have room for BLOCK pushes before a block starts."""


@njit(cache=True, inline="always")
def _locate(mode, v, upper, e_min, inv_delta, n, nodes):
    """Grid position of an Everett-function argument.

    Relay mode: ``(I, 0.0)`` with ``I`` the last node <= v when ``v`` is the
    upper argument (alpha) or the first node >= v when it is the lower one
    (beta), found by exact comparisons against ``nodes``.  Linear mode: the cell
    index in ``[0, n-2]`` and the fractional position in it.
    """
    t = (v - e_min) * inv_delta
    i = int(t)
    if mode == RELAY:
        if i > n - 1:
            i = n - 1
        if i < 0:
            i = 0
        if upper:
            while i + 1 < n and nodes[i + 1] <= v:
                i += 1
            while i > 0 and nodes[i] > v:
                i -= 1
        else:
            while i < n - 1 and nodes[i] < v:
                i += 1
            while i > 0 and nodes[i - 1] >= v:
                i -= 1
        return i, 0.0
    if i > n - 2:
        i = n - 2
    if i < 0:
        i = 0
    return i, t - i


@njit(cache=True, inline="always")
def _everett_at(mode, ia, fa, ib, fb, table):
    """Everett function from located arguments (see :func:`_locate`), C/m^2.

    Relay: ``table[I(a), J(b)]`` (the table is zero above the diagonal).  Linear:
    bilinear interpolation of ``table`` (zero diagonal) in square cells and
    ``T[i+1, i] * (a - b) / delta`` in the triangular cells cut by the diagonal,
    so that ``F(a, a) = 0`` and ``F`` is continuous.
    """
    if mode == RELAY:
        return table[ia, ib]
    if ia > ib:
        return ((1.0 - fa) * ((1.0 - fb) * table[ia, ib] + fb * table[ia, ib + 1])
                + fa * ((1.0 - fb) * table[ia + 1, ib] + fb * table[ia + 1, ib + 1]))
    if ia == ib and fa > fb:
        return table[ia + 1, ia] * (fa - fb)
    return 0.0


@njit(cache=True, inline="always")
def _everett(mode, a, b, e_min, inv_delta, n, nodes, table):
    """Everett function ``F(a, b)`` for ``a >= b`` (0 otherwise), C/m^2."""
    if a < b:
        return 0.0
    ia, fa = _locate(mode, a, True, e_min, inv_delta, n, nodes)
    ib, fb = _locate(mode, b, False, e_min, inv_delta, n, nodes)
    return _everett_at(mode, ia, fa, ib, fb, table)


@njit(cache=True)
def _advance(mode, e_min, inv_delta, n, nodes, table, E, out_plus, accumulate, x, S, state):
    """Advance one memory through ``E``; write (or add) ``P_plus`` per sample to ``out_plus``.

    ``state`` is ``[L, u]`` (top index as a float, exact below 2**53, and the
    current input); both live in locals inside the loop.  The grid position of
    the fixed end ``x[L]`` of the current segment is cached, so a sample that
    only moves the segment locates one argument.  The caller guarantees room
    for ``len(E)`` pushes.
    """
    Lm = int(state[0])
    um = state[1]
    rising = (Lm & 1) == 0
    fi, ff = _locate(mode, x[Lm], not rising, e_min, inv_delta, n, nodes)
    for k in range(E.shape[0]):
        v = E[k]
        moved = False
        if rising:  # rising from the minimum x[Lm]
            if v >= um:
                um = v
                while Lm >= 2 and v >= x[Lm - 1]:
                    Lm -= 2
                    moved = True
            else:  # reversal: um becomes a maximum
                Lm += 1
                x[Lm] = um
                S[Lm] = S[Lm - 1] + _everett(mode, um, x[Lm - 1], e_min, inv_delta, n, nodes,
                                             table)
                um = v
                while Lm >= 3 and v <= x[Lm - 1]:
                    Lm -= 2
                rising = False
                moved = True
        else:  # falling from the maximum x[Lm]
            if v <= um:
                um = v
                while Lm >= 3 and v <= x[Lm - 1]:
                    Lm -= 2
                    moved = True
            else:  # reversal: um becomes a minimum
                Lm += 1
                x[Lm] = um
                S[Lm] = S[Lm - 1] - _everett(mode, x[Lm - 1], um, e_min, inv_delta, n, nodes,
                                             table)
                um = v
                while Lm >= 2 and v >= x[Lm - 1]:
                    Lm -= 2
                rising = True
                moved = True
        if moved:
            fi, ff = _locate(mode, x[Lm], not rising, e_min, inv_delta, n, nodes)
        vi, vf = _locate(mode, um, rising, e_min, inv_delta, n, nodes)
        if rising:
            p = S[Lm] + _everett_at(mode, vi, vf, fi, ff, table)
        else:
            p = S[Lm] - _everett_at(mode, fi, ff, vi, vf, table)
        if accumulate:
            out_plus[k] += p
        else:
            out_plus[k] = p
    state[0] = Lm
    state[1] = um


@njit(cache=True)
def run_kernel(mode, e_min, inv_delta, n, nodes, table, f_tot, E, out, x, S, L, u, n_mem):
    """Advance the state through ``E`` writing the polarization (C/m^2) into ``out``.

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

    Each memory is advanced over the whole block in turn.  Two memories that
    have become identical give ``P_plus_A + P_plus_B = 2 P_plus_A`` exactly, so
    merging them (checked at the end of a block) never changes an output bit:
    chunked runs equal one-shot runs.

    Returns
    -------
    int
        Number of samples processed; less than ``len(E)`` when a memory has no room
        for the next block (the caller grows ``x``/``S`` and calls again from there).
    """
    state = np.empty(2)
    cap = x.shape[1]
    total = E.shape[0]
    start = 0
    while start < total:
        stop = min(start + BLOCK, total)
        nm = n_mem[0]
        for m in range(nm):
            if L[m] + 2 + (stop - start) >= cap:
                return start
        blk = E[start:stop]
        res = out[start:stop]
        for m in range(nm):
            state[0] = L[m]
            state[1] = u[m]
            _advance(mode, e_min, inv_delta, n, nodes, table, blk, res, m > 0, x[m], S[m], state)
            L[m] = int(state[0])
            u[m] = state[1]
        scale = 2.0 if nm == 1 else 1.0
        for k in range(stop - start):
            res[k] = scale * res[k] - f_tot
        if nm == 2 and L[0] == L[1] and u[0] == u[1]:
            same = True
            for i in range(L[0] + 1):
                if x[0, i] != x[1, i]:
                    same = False
                    break
            if same:
                n_mem[0] = 1
        start = stop
    return total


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
