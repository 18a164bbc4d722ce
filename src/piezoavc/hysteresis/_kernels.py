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

which is the Mayergoyz memory-curve sum (docs §8.3b).  The demagnetised state
with neutral cells on the anti-diagonal (docs §8.3) is the memory of a
decaying-AC history plus a correction that depends only on the largest and
smallest input since the reset (:func:`demag_correction`).

All kernels take ``mode`` 0 (relay grid, interpolation="none") or 1
(interpolation="linear").  Cost per sample is O(1) amortised: pops are paid for
by the pushes that created them.
"""

from __future__ import annotations

from numba import njit, prange

from piezoavc._numba import NO_REFCOUNT

RELAY = 0
LINEAR = 1
BLOCK = 1024
"""Samples per block; a memory must have room for BLOCK pushes before a block starts."""


@njit(cache=True, **NO_REFCOUNT)
def _locate_relay(v, upper, i, n, nodes):
    """Relay-grid node index of ``v`` from the first guess ``i`` (see :func:`_locate`)."""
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
    return i


@njit(cache=True, inline="always", **NO_REFCOUNT)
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
        return _locate_relay(v, upper, i, n, nodes), 0.0
    if i > n - 2:
        i = n - 2
    if i < 0:
        i = 0
    return i, t - i


@njit(cache=True, inline="always", **NO_REFCOUNT)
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


@njit(cache=True, inline="always", **NO_REFCOUNT)
def _everett(mode, a, b, e_min, inv_delta, n, nodes, table):
    """Everett function ``F(a, b)`` for ``a >= b`` (0 otherwise), C/m^2."""
    if a < b:
        return 0.0
    ia, fa = _locate(mode, a, True, e_min, inv_delta, n, nodes)
    ib, fb = _locate(mode, b, False, e_min, inv_delta, n, nodes)
    return _everett_at(mode, ia, fa, ib, fb, table)


# Layout of the per-model state vector ``meta`` (float64[META_SIZE]).
M_L = 0  # index of the top extremum (exact as a float below 2**53)
M_U = 1  # current input, V/m
M_HI = 2  # largest input since the demagnetised reset, V/m
M_LO = 3  # smallest input since the demagnetised reset, V/m
M_CORR = 4  # neutral-cell correction of the output, C/m^2
M_ACTIVE = 5  # 1.0 while some neutral cell is unswitched
M_FI = 6  # cached grid position (index, fraction) of the fixed segment end x[L]
M_FF = 7
META_SIZE = 8


@njit(cache=True)
def everett_many(mode, e_min, inv_delta, n, nodes, table, a, b, out):
    """``out[k] = F(a[k], b[k])`` for flat arrays (C/m^2)."""
    for k in range(a.shape[0]):
        out[k] = _everett(mode, a[k], b[k], e_min, inv_delta, n, nodes, table)


@njit(cache=True, **NO_REFCOUNT)
def demag_correction(mode, hi, lo, npos, nneg, nmass, center_mass, inv_delta):
    """Output correction of the unswitched neutral cells, and whether any remain.

    The memory holds history B (anti-diagonal cells at -1); the demagnetised
    state is the mean of B and its mirror A (cells at +1).  A neutral cell
    (alpha = npos[c], beta = nneg[c]) is switched once the input rose to
    ``>= alpha`` or fell to ``<= beta``; until then the mean adds ``nmass[c]``
    (relay), or ``nmass[c]`` times the unswitched fraction of its square cell
    (linear mode, uniform density).  The relay at (0, 0) (B: +1, A: -1) counts
    ``-center_mass`` until the input moves at all.
    """
    corr = 0.0
    active = False
    for c in range(npos.shape[0]):
        if mode == RELAY:
            if hi < npos[c] and lo > nneg[c]:
                corr += nmass[c]
                active = True
        else:
            fa = (npos[c] - hi) * inv_delta
            fb = (lo - nneg[c]) * inv_delta
            if fa > 0.0 and fb > 0.0:
                corr += nmass[c] * min(fa, 1.0) * min(fb, 1.0)
                active = True
    if center_mass != 0.0 and hi == 0.0 and lo == 0.0:
        corr -= center_mass
        active = True
    return corr, active


@njit(cache=True)
def locate_fixed_end(mode, e_min, inv_delta, n, nodes, x, meta):
    """Refresh the cached grid position of ``x[L]`` in ``meta`` (after a restore)."""
    Lm = int(meta[M_L])
    fi, ff = _locate(mode, x[Lm], (Lm & 1) == 1, e_min, inv_delta, n, nodes)
    meta[M_FI] = fi
    meta[M_FF] = ff


@njit(cache=True, **NO_REFCOUNT)
def _reverse(mode, e_min, inv_delta, n, nodes, table, x, S, Lm, um, rising, v):
    """A reversal: ``um`` becomes a new extremum ``x[Lm + 1]``, then wiping-out by ``v``.

    Returns ``(Lm, fi, ff)``: the new top index and the grid position of ``x[Lm]``, the fixed
    end of the new segment (whose direction is ``not rising``).  Called by :func:`_advance`
    on the few samples where the input turns; kept out of line (see there).
    """
    Lm += 1
    x[Lm] = um
    if rising:  # um is a maximum
        S[Lm] = S[Lm - 1] + _everett(mode, um, x[Lm - 1], e_min, inv_delta, n, nodes, table)
        while Lm >= 3 and v <= x[Lm - 1]:
            Lm -= 2
    else:  # um is a minimum
        S[Lm] = S[Lm - 1] - _everett(mode, x[Lm - 1], um, e_min, inv_delta, n, nodes, table)
        while Lm >= 2 and v >= x[Lm - 1]:
            Lm -= 2
    fi, ff = _locate(mode, x[Lm], rising, e_min, inv_delta, n, nodes)
    return Lm, fi, ff


@njit(cache=True, **NO_REFCOUNT)
def _wipe_out(mode, e_min, inv_delta, n, nodes, x, Lm, rising, v):
    """Wiping-out along the current segment: drop the extremum pairs ``v`` passed.

    Returns ``(Lm, fi, ff)`` as :func:`_reverse` does (the direction is unchanged).  The
    caller has checked that at least one pair goes.
    """
    if rising:
        while Lm >= 2 and v >= x[Lm - 1]:
            Lm -= 2
    else:
        while Lm >= 3 and v <= x[Lm - 1]:
            Lm -= 2
    fi, ff = _locate(mode, x[Lm], not rising, e_min, inv_delta, n, nodes)
    return Lm, fi, ff


@njit(cache=True, inline="always", **NO_REFCOUNT)
def _advance(mode, e_min, inv_delta, n, nodes, table, x, S, Lm, um, rising, fi, ff, v):
    """Memory update for one input ``v``: wiping-out, a new extremum, the new ``P_plus``.

    Scalars in, scalars out: ``(Lm, um, rising, fi, ff, p_plus)`` with ``Lm`` the top index,
    ``um`` the current input, ``rising`` the direction of the current segment and
    ``(fi, ff)`` the cached grid position of its fixed end ``x[Lm]``.  Shared by the bulk
    loop (:func:`run_kernel`) and the per-sample entry (:func:`preisach_step`); both are
    compiled without reference counting (:data:`piezoavc._numba.NO_REFCOUNT`), which is what
    lets the inlined helper run at full speed.

    Only the common case (the input moves on along its segment) is inlined into the callers;
    a reversal (:func:`_reverse`) and a wipe-out (:func:`_wipe_out`) are out-of-line calls.
    The inlined body stays small, which keeps the compile time of every loop that inlines it
    low (each inlined copy is typed and compiled again); the rare calls cost next to nothing.
    """
    if rising:  # rising from the minimum x[Lm]
        if v >= um:
            um = v
            if Lm >= 2 and v >= x[Lm - 1]:
                Lm, fi, ff = _wipe_out(mode, e_min, inv_delta, n, nodes, x, Lm, rising, v)
        else:  # reversal: um becomes a maximum
            Lm, fi, ff = _reverse(mode, e_min, inv_delta, n, nodes, table, x, S, Lm, um,
                                  rising, v)
            um = v
            rising = False
    else:  # falling from the maximum x[Lm]
        if v <= um:
            um = v
            if Lm >= 3 and v <= x[Lm - 1]:
                Lm, fi, ff = _wipe_out(mode, e_min, inv_delta, n, nodes, x, Lm, rising, v)
        else:  # reversal: um becomes a minimum
            Lm, fi, ff = _reverse(mode, e_min, inv_delta, n, nodes, table, x, S, Lm, um,
                                  rising, v)
            um = v
            rising = True
    vi, vf = _locate(mode, um, rising, e_min, inv_delta, n, nodes)
    if rising:
        p = S[Lm] + _everett_at(mode, vi, vf, fi, ff, table)
    else:
        p = S[Lm] - _everett_at(mode, fi, ff, vi, vf, table)
    return Lm, um, rising, fi, ff, p


@njit(cache=True, **NO_REFCOUNT)
def run_kernel(mode, e_min, inv_delta, n, nodes, table, f_tot, npos, nneg, nmass, center_mass,
               E, out, x, S, meta):
    """Advance the state ``(x, S, meta)`` through ``E``, writing the polarization into ``out``.

    Parameters
    ----------
    mode, e_min, inv_delta, n, nodes, table, f_tot, npos, nneg, nmass, center_mass
        The model's constants, from :meth:`PreisachModel.kernel_args`.
    E : float64[n_samples]
        Field samples, V/m, inside ``[e_min, e_max]``.
    out : float64[n_samples]
        Receives the polarization, C/m^2.
    x, S : float64[cap]
        Extrema (V/m) and prefix sums (C/m^2) of the memory, updated in place.
    meta : float64[META_SIZE]
        The rest of the state (see the ``M_*`` indices), updated in place.

    Returns
    -------
    int
        Samples processed: less than ``len(E)`` when the memory has no room for
        the next block of :data:`BLOCK` pushes (the caller grows ``x``/``S`` and
        calls again from there).

    Notes
    -----
    The state lives in locals inside the loop; the grid position of the fixed
    end ``x[L]`` of the current segment is cached, so a sample that only moves
    the segment locates one Everett argument.
    """
    cap = x.shape[0]
    total = E.shape[0]
    Lm = int(meta[M_L])
    um = meta[M_U]
    fi = int(meta[M_FI])
    ff = meta[M_FF]
    hi = meta[M_HI]
    lo = meta[M_LO]
    corr = meta[M_CORR]
    active = meta[M_ACTIVE] != 0.0
    rising = (Lm & 1) == 0
    start = 0
    while start < total:
        stop = min(start + BLOCK, total)
        if Lm + 2 + (stop - start) >= cap:
            break
        for k in range(start, stop):
            v = E[k]
            Lm, um, rising, fi, ff, p = _advance(mode, e_min, inv_delta, n, nodes, table, x, S,
                                                 Lm, um, rising, fi, ff, v)
            if active and (v > hi or v < lo):
                hi = max(v, hi)
                lo = min(v, lo)
                corr, active = demag_correction(mode, hi, lo, npos, nneg, nmass, center_mass,
                                                inv_delta)
            out[k] = 2.0 * p - f_tot + corr
        start = stop
    meta[M_L] = Lm
    meta[M_U] = um
    meta[M_FI] = fi
    meta[M_FF] = ff
    meta[M_HI] = hi
    meta[M_LO] = lo
    meta[M_CORR] = corr
    meta[M_ACTIVE] = 1.0 if active else 0.0
    return start


@njit(cache=True, inline="always", **NO_REFCOUNT)
def preisach_step(mode, e_min, inv_delta, n, nodes, table, f_tot, npos, nneg, nmass, center_mass,
                  x, S, meta, v):
    """One sample of the Preisach operator: field ``v`` (V/m) -> polarization (C/m^2).

    The per-sample entry for other numba loops (plants, controllers): constants from
    :meth:`PreisachModel.kernel_args` (pass them by name: numba cannot inline a call with
    ``*args``), state ``(x, S, meta)`` from :meth:`PreisachModel.kernel_state`, updated in
    place.  The caller keeps ``v`` inside ``[e_min, e_max]`` and guarantees room for one
    push (``meta[M_L] + 2 < len(x)``).
    """
    L0 = int(meta[M_L])
    Lm, um, rising, fi, ff, p = _advance(mode, e_min, inv_delta, n, nodes, table, x, S, L0,
                                         meta[M_U], (L0 & 1) == 0, int(meta[M_FI]), meta[M_FF],
                                         v)
    meta[M_L] = Lm
    meta[M_U] = um
    meta[M_FI] = fi
    meta[M_FF] = ff
    if meta[M_ACTIVE] != 0.0 and (v > meta[M_HI] or v < meta[M_LO]):
        _track_range(mode, npos, nneg, nmass, center_mass, inv_delta, meta, v)
    return 2.0 * p - f_tot + meta[M_CORR]


@njit(cache=True, **NO_REFCOUNT)
def _track_range(mode, npos, nneg, nmass, center_mass, inv_delta, meta, v):
    """Widen the input range since the demagnetised reset and refresh the correction."""
    meta[M_HI] = max(v, meta[M_HI])
    meta[M_LO] = min(v, meta[M_LO])
    corr, active = demag_correction(mode, meta[M_HI], meta[M_LO], npos, nneg, nmass,
                                    center_mass, inv_delta)
    meta[M_CORR] = corr
    meta[M_ACTIVE] = 1.0 if active else 0.0


@njit(cache=True, parallel=True)
def run_batch_kernel(mode, e_min, inv_delta, n, nodes, table, f_tot, npos, nneg, nmass,
                     center_mass, E, out, x, S, meta, done):
    """Run independent rows of ``E`` (n_rows, n_samples), each with its own state.

    ``x``/``S`` are (n_rows, cap) and ``meta`` (n_rows, META_SIZE); ``done[r]``
    receives the number of samples row ``r`` processed.
    """
    for r in prange(E.shape[0]):
        done[r] = run_kernel(mode, e_min, inv_delta, n, nodes, table, f_tot, npos, nneg, nmass,
                             center_mass, E[r], out[r], x[r], S[r], meta[r])
