"""Numba kernels of the control layer (private): controllers and closed loops.

Everything here works sample by sample on plain arrays so that

* the streaming classes (one ``step`` per sample, from Python) and
* the compiled whole-run loops (:func:`fx_loop`, :func:`h_loop`)

call *the same* compiled functions in the same order and therefore give identical results.

The per-sample stack and plant kernels (:func:`~piezoavc.actuator._kernels.plant_step`,
the ``PF_*`` parameter layout) are the actuator's, in :mod:`piezoavc.actuator._kernels`;
the loops here call them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from piezoavc._numba import NO_REFCOUNT
from piezoavc.actuator import _kernels as AK

_NORC = NO_REFCOUNT  # see piezoavc._numba: no NRT reference counting (non-allocating kernels)

RELAY = 0
LINEAR = 1

# status codes of the loops ----------------------------------------------------------------
ST_DONE = 0
ST_ROOM = 1  # a Preisach memory needs more room: grow and call again
ST_VOLTAGE = 2  # |u| beyond the actuator's voltage range
ST_ENERGY = 3  # error energy grew beyond the threshold
ST_NONFINITE = 4  # non-finite command or error

# divergence monitor state: [acc, count, ref, have_ref, last_ratio, commanded]
MON_SIZE = 6


# ----------------------------------------------------------------------- helpers
@njit(cache=True, fastmath={"reassoc"}, **_NORC)
def _dot(a, ia, b, ib, n):
    """``sum(a[ia:ia+n] * b[ib:ib+n])``, vectorised.

    The two dot products per FxLMS sample (228 multiply-adds) were, once the call overheads
    were gone, most of the controller's time as scalar code.  ``reassoc`` (only that: no
    contraction into FMAs, IEEE inf/NaN semantics kept) lets LLVM vectorise the reduction
    with several partial sums.  The order is fixed by the compiled code: deterministic, and
    the same machine code serves the streaming ``step`` and the compiled loop (this function
    is deliberately *not* inlined: an inlined body would be compiled with the caller's
    flags), so both give identical results; another CPU with other vector widths may
    differ in the last bits.  The views give unit-stride loops without negative-index
    handling.
    """
    x = a[ia:ia + n]
    y = b[ib:ib + n]
    s = 0.0
    for k in range(n):
        s += x[k] * y[k]
    return s


@njit(cache=True, fastmath={"reassoc"}, **_NORC)
def _update_dot(w, c, g, r, ir, x, ix, n):
    """``w <- c w - g r[ir:ir+n]``, then ``w . x[ix:ix+n]``, in one pass (see :func:`_dot`)."""
    rv = r[ir:ir + n]
    xv = x[ix:ix + n]
    s = 0.0
    if c != 1.0:
        for k in range(n):
            wk = c * w[k] - g * rv[k]
            w[k] = wk
            s += wk * xv[k]
    else:
        for k in range(n):
            wk = w[k] - g * rv[k]
            w[k] = wk
            s += wk * xv[k]
    return s


@njit(cache=True, **_NORC)
def hold_range(w, x, ix, n, u, u_max, adapt):
    """The output-constrained FxLMS step of a command ``|u| > u_max`` (docs §10.9).

    Returns ``sign(u) u_max``; while adapting (``adapt``) it first projects the weights
    ``w`` onto the half-space ``|w . x_vec| <= u_max``, ``w <- w - (u - sign(u) u_max) x_vec /
    |x_vec|^2`` with ``x_vec = x[ix:ix+n]`` (> 0: ``w . x_vec != 0``).  The single-axis
    (:func:`fx_step`) and the multichannel (``multichannel.mfx_step``, per actuator) FxLMS
    share it; the caller counts the sample.
    """
    u_sat = math.copysign(u_max, u)
    if adapt:
        gc = (u - u_sat) / _dot(x, ix, x, ix, n)
        for k in range(n):
            w[k] -= gc * x[ix + k]
    return u_sat


@njit(cache=True, inline="always", **_NORC)
def monitor(mon, mp, u, e):
    """Divergence monitor, the last line of defence (docs §10.9); returns ``ST_*``.

    ``mp`` = ``[u_max, window, growth]``: ``|u| > u_max`` -> ``ST_VOLTAGE`` (a controller
    holds its range by design, so this names a controller that does not); the error energy
    of a window of ``window`` samples exceeding ``growth`` times the reference ->
    ``ST_ENERGY``; non-finite values -> ``ST_NONFINITE``.  ``mon`` = ``[acc, count, ref,
    have_ref, last_ratio, commanded]``.

    The reference is the control-off energy per window: the samples before the first
    non-zero command when there are at least half a window of them (control starts from
    zero: A1/A2/INV wait for their filtered-reference window), else the first window.  A
    command held at the range bounds the error by the disturbance plus the path's response
    to ``u_max``; the growth of an unstable adaptation that bangs between the limits is
    then caught here, against the control-off level it could not otherwise be told from.
    """
    if not (np.isfinite(u) and np.isfinite(e)):
        return ST_NONFINITE
    if abs(u) > mp[0]:
        return ST_VOLTAGE
    if mon[5] == 0.0 and u != 0.0:
        mon[5] = 1.0
        if mon[3] == 0.0 and mon[1] >= 0.5 * mp[1]:
            mon[2] = max(mon[0] * mp[1] / mon[1], 1e-300)  # the control-off samples so far
            mon[3] = 1.0
            mon[0] = 0.0
            mon[1] = 0.0
    mon[0] += e * e
    mon[1] += 1.0
    if mon[1] >= mp[1]:
        if mon[3] == 0.0:
            mon[2] = max(mon[0], 1e-300)
            mon[3] = 1.0
        else:
            mon[4] = mon[0] / mon[2]
            if mon[4] > mp[2]:
                return ST_ENERGY
        mon[0] = 0.0
        mon[1] = 0.0
    return ST_DONE


# ----------------------------------------------------------------------- FxLMS (A1, A2)
# fp = [mu_bar, leak, normalised, eps, g_scale, g_u, adapt]
# ip = [n_w, n_h, use_generator]
# st = [pos, pr, n_in, rpos]  (pos: write index of the double-length buffers; n_in: reference
#   samples taken in so far -- adaptation waits until the filtered-reference window is full)
# buffers: xbuf (2*n_x), rbuf (2*n_w), with n_x = max(n_w, n_h)
FP_MU = 0
FP_LEAK = 1
FP_NORM = 2
FP_EPS = 3
FP_GSCALE = 4
FP_GU = 5
FP_ADAPT = 6
FP_NSEC = 7  # biquad sections of the generator-output low-pass (0: none)
FP_SOS = 8  # their coefficients b0, b1, b2, a1, a2 (a0 = 1), FP_MAXSEC sections
FP_MAXSEC = 8
FP_UMAX = FP_SOS + 5 * FP_MAXSEC  # command range u_max, V (inf: unconstrained), docs §10.9
FP_SIZE = FP_UMAX + 1
ST_NSAT = 4 + 2 * FP_MAXSEC  # samples whose command the range constrained
ST_SIZE = ST_NSAT + 1  # FxLMS scalar state: pos, |r|^2, count, rpos, biquad states, n_sat


@njit(cache=True, inline="always", **_NORC)
def fx_step(fp, ip, w, h, xbuf, rbuf, st, gpf, gnodes, gtable, gX, gS, gM, gN, gZ, x, e_prev):
    """One FxLMS sample (docs §10.2-10.4, eqs. 35-39); returns the command ``u`` (V).

    First the update with the error ``e_prev`` of the previous command,
    ``w <- (1 - mu leak) w - mu r e`` with the filtered-reference vector of the previous sample
    (normalised: ``mu = mu_bar / (|r|^2 + eps)``); then the new reference sample (A1: ``x``;
    A2: the harmonic generator's output for ``x``) enters, is filtered by ``h`` and
    ``u = w . x_vec`` (eq. 35).

    The update starts only once the filtered-reference window holds ``n_w`` samples, each
    filtered over a full window of ``n_h`` reference samples.  Updating from a half-empty
    window (with a normalised step, whose ``|r|^2`` is then tiny) writes start-up transients
    into ``w`` that no later update removes: they lie outside the span of the stationary
    reference, so A1's weights would not be the pure ``f0`` sinusoid of the paper's Fig. 15.

    Command range (output-constrained FxLMS, docs §10.9): when ``|u| > u_max``
    (``fp[FP_UMAX]``) the command is clipped to ``sign(u) u_max`` and, while adapting, the
    weights are projected onto the half-space ``|w . x_vec(n)| <= u_max``,
    ``w <- w - (u - sign(u) u_max) x_vec / |x_vec|^2`` (the unit normalised-LMS step on the
    penalty ``(|u| - u_max)_+^2 / 2``), so they do not grow into the clip;
    ``st[ST_NSAT]`` counts these samples.  Within the range nothing changes (bit for bit).
    """
    n_w = ip[0]
    n_h = ip[1]
    n_x = xbuf.shape[0] // 2
    pos = int(st[0])
    rpos = int(st[3])
    adapt = st[2] >= n_h + n_w - 1 and fp[FP_ADAPT] != 0.0
    if adapt:
        mu = fp[FP_MU]
        if fp[FP_NORM] != 0.0:
            mu = mu / (st[1] + fp[FP_EPS])
        g = mu * e_prev
        c = 1.0 - mu * fp[FP_LEAK]
    # new reference sample
    if ip[2] != 0:
        if ip[2] == 1:
            xr = fp[FP_GSCALE] * AK.plant_step(gpf, gnodes, gtable, gX, gS, gM, gN, gZ,
                                            fp[FP_GU] * x, 0.0)
        else:  # a streamed generator (FxLMS.step ran it): x is its acceleration
            xr = fp[FP_GSCALE] * x
        # optional low-pass of the generator output (transposed direct form II biquads)
        for sec in range(int(fp[FP_NSEC])):
            c0 = FP_SOS + 5 * sec
            z0 = 4 + 2 * sec
            y = fp[c0] * xr + st[z0]
            st[z0] = fp[c0 + 1] * xr - fp[c0 + 3] * y + st[z0 + 1]
            st[z0 + 1] = fp[c0 + 2] * xr - fp[c0 + 4] * y
            xr = y
    else:
        xr = x
    pos -= 1
    if pos < 0:
        pos = n_x - 1
    xbuf[pos] = xr
    xbuf[pos + n_x] = xr
    r = _dot(h, 0, xbuf, pos, n_h)
    if adapt:  # the update with the window before r(n) enters, then u with the new weights
        u = _update_dot(w, c, g, rbuf, rpos, xbuf, pos, n_w)
    else:
        u = _dot(w, 0, xbuf, pos, n_w)
    if abs(u) > fp[FP_UMAX]:  # False for NaN: the monitor names it
        u = hold_range(w, xbuf, pos, n_w, u, fp[FP_UMAX], adapt)
        st[ST_NSAT] += 1.0
    rpos -= 1
    if rpos < 0:
        rpos = n_w - 1
    old = rbuf[rpos + n_w]  # the sample leaving the window (r(n - n_w))
    rbuf[rpos] = r
    rbuf[rpos + n_w] = r
    pr = st[1] + r * r - old * old
    if pr < 0.0:
        pr = 0.0
    st[1] = pr
    st[0] = pos
    st[3] = rpos
    st[2] += 1.0
    return u


@njit(cache=True, inline="always", **_NORC)
def _respond(pf, nodes, table, X, S, M, N, Z, mon, mp, u, xb, k, u_out, e_out, lstate):
    """The plant's answer to the command ``u`` (V) at sample ``k``, logged and monitored.

    Returns ``(status, advance)``: a command that is non-finite or beyond the voltage range
    is refused before it reaches the plant (``advance = 0``: sample ``k`` not done);
    otherwise the error is stored and ``advance = 1``.
    """
    if not np.isfinite(u) or abs(u) > mp[0]:
        return monitor(mon, mp, u, 0.0), 0
    e = AK.plant_step(pf, nodes, table, X, S, M, N, Z, u, xb)
    u_out[k] = u
    e_out[k] = e
    lstate[0] = e
    return monitor(mon, mp, u, e), 1


@njit(cache=True, **_NORC)
def fx_loop(pf, nodes, table, X, S, M, N, Z,
            fp, ip, w, h, xbuf, rbuf, st, gpf, gnodes, gtable, gX, gS, gM, gN, gZ,
            mon, mp, xb, xref, u_out, e_out, lstate, start):
    """Closed loop of FxLMS and the plant from sample ``start``.

    ``lstate`` = ``[e_prev]``.  Returns ``(status, k)``: ``k`` the first sample not done.
    """
    for k in range(start, xb.shape[0]):
        if not AK.plant_room(X, M) or (ip[2] != 0 and not AK.plant_room(gX, gM)):
            return ST_ROOM, k
        u = fx_step(fp, ip, w, h, xbuf, rbuf, st, gpf, gnodes, gtable, gX, gS, gM, gN, gZ,
                    xref[k], lstate[0])
        code, advance = _respond(pf, nodes, table, X, S, M, N, Z, mon, mp, u, xb[k], k, u_out,
                                 e_out, lstate)
        if code != ST_DONE:
            return code, k + advance
    return ST_DONE, xb.shape[0]


# ----------------------------------------------------------------------- H controller
# hp = [alpha, rel_step, min_step, reg, adapt]
# ip = [K, N, B, M, counter, phase, sub, iter, n_params, n_err]
#   phase 0: identification (sub = perturbation index * 2 + sign, 2 blocks each)
#   phase 1: iterations (2 blocks each: settle, measure)
# arrays: theta (2K), theta_app (2K), delta (2K), cosb/sinb (N+1, B) error basis,
#   ucos/usin (K, B) command basis, acc (2N+1), eps_p (2K, 2N+1), eps_m (2K, 2N+1),
#   jac (2N+1, 2K), werr (2N+1), last_eps (2N+1)
HP_ALPHA = 0
HP_REL = 1
HP_MIN = 2
HP_REG = 3
HP_ADAPT = 4
HP_W0T = 5  # w0 T, rad per sample (continuous-phase oscillator)
HP_CONT = 6  # 1: continuous-phase oscillator, 0: block tables
HP_PH0 = 7  # oscillator phase at sample HP_N0, rad: phase(n) = PH0 + W0T (n - N0)
HP_N0 = 8  # (a frequency tracker moves W0T and keeps the phase continuous; 0, 0 by default)
# frequency-error estimator (docs §10.10, :func:`_h_freq`)
HP_FE = 9  # 1: on
HP_FE_W0 = 10  # nominal w0 T, rad per sample
HP_FE_DW = 11  # the correction: W0T = FE_W0 + FE_DW, rad per sample
HP_FE_QR = 12  # acquisition: the averaged lag product Q (real, imaginary part)
HP_FE_QI = 13
# (the previous block's phasors, per sensor during acquisition and the gains Gamma_1 per
# actuator after it, are the kernel array ``fz``: re, im of channel c at 2 c, 2 c + 1)
HP_FE_X = 14  # the oscillator's phase beyond nominal at that block's centre, rad
HP_FE_PREV = 15  # -1: no previous block; else the identification count it belongs to
HP_FE_STAGE = 16  # 0: acquisition (until the first accepted identification), 1: tracking
HP_FE_NRST = 17  # identifications restarted by the acquisition
HP_FE_ENG = 18  # 1: the correction is engaged (the tracking loop runs)
HP_FE_GAIN = 19  # tracking gain g (-)
HP_FE_RATE = 20  # largest change of the correction per update, rad per sample
HP_FE_SPAN = 21  # largest |correction|, rad per sample
HP_FE_LAM = 22  # forgetting factor of Q (-)
HP_FE_RHO = 23  # largest accepted rotation-to-perturbation ratio of an identification (-)
HP_FE_MAXRST = 24  # largest number of restarts
HP_UMAX = 25  # command range u_max, V (inf: unconstrained), docs §10.9
HP_SIZE = 26
HI_K = 0
HI_N = 1
HI_B = 2
HI_M = 3
HI_COUNT = 4
HI_PHASE = 5
HI_SUB = 6
HI_ITER = 7
HI_NJAC = 8
HI_NUPD = 9
HI_LIM = 10  # 1 while the gains are a range-limited (scaled) Gauss-Newton iterate
HI_NSAT = 11  # samples with range-limited gains or a clipped command
HI_DISCARD = 12  # 1: the block pair in progress began under other gains (see h_step)
HI_NA = 13  # actuators (commands) N: theta[2 K i + 2 k + (0, 1)] = (a, b) of actuator i
HI_MS = 14  # sensors (errors) M: eps[(2 N_e + 1) j + r] = line r of sensor j
HI_SIZE = 15  # then per actuator i: ip[HI_SIZE + i] its HI_LIM, ip[HI_SIZE + N + i] its HI_NSAT
H_GRID = 64  # phases per harmonic of the grid the command's peak is taken on


@njit(cache=True, _nrt=True)
def _solve(A, b):
    """Solve ``A x = b`` (small, symmetric positive definite) by Gaussian elimination."""
    n = b.shape[0]
    M = A.copy()
    y = b.copy()
    for i in range(n):
        piv = i
        for r in range(i + 1, n):
            if abs(M[r, i]) > abs(M[piv, i]):
                piv = r
        if piv != i:
            for c in range(n):
                t = M[i, c]
                M[i, c] = M[piv, c]
                M[piv, c] = t
            t = y[i]
            y[i] = y[piv]
            y[piv] = t
        d = M[i, i]
        if d == 0.0:
            d = 1e-300
        for r in range(i + 1, n):
            f = M[r, i] / d
            if f != 0.0:
                for c in range(i, n):
                    M[r, c] -= f * M[i, c]
                y[r] -= f * y[i]
    x = np.zeros(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for c in range(i + 1, n):
            s -= M[i, c] * x[c]
        d = M[i, i]
        if d == 0.0:
            d = 1e-300
        x[i] = s / d
    return x


@njit(cache=True)
def _h_set_deltas(hp, ip, theta, delta):
    """Perturbations ``max(rel_step |Gamma_k|, min_step)`` of every actuator's gains."""
    K = ip[HI_K]
    for i in range(ip[HI_NA]):
        o = 2 * K * i
        for k in range(K):
            mag = np.sqrt(theta[o + 2 * k] ** 2 + theta[o + 2 * k + 1] ** 2)
            d = hp[HP_REL] * mag
            if d < hp[HP_MIN]:
                d = hp[HP_MIN]
            delta[o + 2 * k] = d
            delta[o + 2 * k + 1] = d


@njit(cache=True)
def _h_apply(ip, theta, theta_app, delta):
    """Set the applied parameters for the current phase/sub-step."""
    for i in range(theta.shape[0]):
        theta_app[i] = theta[i]
    if ip[HI_PHASE] == 0:
        j = ip[HI_SUB] // 2
        sgn = 1.0 if (ip[HI_SUB] % 2) == 0 else -1.0
        theta_app[j] += sgn * delta[j]


@njit(cache=True, _nrt=True)
def _h_gn_update(hp, ip, theta, jac, werr, eps):
    """Gauss-Newton step ``theta -= alpha (J^T W J + reg I)^-1 J^T W eps``, projected.

    With a command range (``hp[HP_UMAX]`` finite) the new gains are scaled by
    ``lim / peak`` when the peak of their command (:func:`h_peak`) exceeds
    ``lim`` (:func:`h_gain_limit`); ``ip[HI_LIM]`` records whether they were (docs §10.9).
    """
    n_p = theta.shape[0]
    n_e = eps.shape[0]
    A = np.zeros((n_p, n_p))
    g = np.zeros(n_p)
    for i in range(n_p):
        for j in range(n_p):
            s = 0.0
            for r in range(n_e):
                s += jac[r, i] * werr[r] * jac[r, j]
            A[i, j] = s
        s = 0.0
        for r in range(n_e):
            s += jac[r, i] * werr[r] * eps[r]
        g[i] = s
    tr = 0.0
    for i in range(n_p):
        tr += A[i, i]
    for i in range(n_p):
        A[i, i] += hp[HP_REG] * tr / n_p + 1e-300
    dx = _solve(A, g)
    for i in range(n_p):
        theta[i] -= hp[HP_ALPHA] * dx[i]
    if math.isfinite(hp[HP_UMAX]):
        # projected step (docs §10.9): scale the gains so the command's peak fits the range
        # less the identification's perturbation, so theta +- delta stays within it too;
        # each actuator's own gains (a weak stack at its range leaves the others theirs)
        lim = h_gain_limit(hp)
        K = ip[HI_K]
        n_a = ip[HI_NA]
        ip[HI_LIM] = 0
        for i in range(n_a):
            o = 2 * K * i
            peak = h_peak(theta, o, K)
            if peak > lim:
                s = lim / peak
                for q in range(o, o + 2 * K):
                    theta[q] *= s
                ip[HI_LIM] = 1
                ip[HI_SIZE + i] = 1
            else:
                ip[HI_SIZE + i] = 0


@njit(cache=True, inline="always")
def h_gain_limit(hp):
    """Largest command peak of the gains ``theta``, V: ``u_max - max(rel_step 4/pi u_max,
    min_step)`` (docs §10.9).

    A perturbation ``delta_i = max(rel_step |Gamma_k|, min_step)`` of one cosine or sine gain
    adds at most ``delta_i`` to the peak, and ``|Gamma_k| <= 4/pi`` times the peak of a command
    whose peak is at most ``u_max``, so ``theta +- delta_i`` stays within ``u_max``.
    """
    u_max = hp[HP_UMAX]
    return u_max - max(hp[HP_REL] * (4.0 / math.pi) * u_max, hp[HP_MIN])


@njit(cache=True)
def h_peak(theta, o, K):
    """``max_phi |sum_k a_k cos(k phi) + b_k sin(k phi)|`` on ``H_GRID K`` phases, V.

    The gains ``a_k, b_k = theta[o + 2 k], theta[o + 2 k + 1]`` (one actuator's, from offset
    ``o``).  The grid misses the continuous peak by at most ``1 - cos(pi / H_GRID)`` = 0.12 %
    relative (the worst line, harmonic ``K``, half a grid step off its crest).
    """
    n = H_GRID * K
    peak = 0.0
    for j in range(n):
        ph = 2.0 * math.pi * j / n
        v = 0.0
        for k in range(K):
            v += (theta[o + 2 * k] * math.cos((k + 1) * ph)
                  + theta[o + 2 * k + 1] * math.sin((k + 1) * ph))
        if abs(v) > peak:
            peak = abs(v)
    return peak


@njit(cache=True, _nrt=True)
def _h_ls_lines(hp, ip, acc, c):
    """Least-squares lines of a measurement block that does not hold whole periods (§10.10).

    ``acc`` holds, per sensor, the correlations ``s_r sum_j b_r(j) e_j`` of the block ending
    at sample ``c - 1`` with the basis ``b = [1, cos(m phi_j), sin(m phi_j)]`` (``s_0 = 1/B``,
    ``s_r = 2/B``); returns in place the least-squares coefficients ``G^-1 B^T e`` with the
    Gram matrix ``G_rs = sum_j b_r(j) b_s(j)`` from the power sums
    ``E_p = sum_j exp(i p phi_j)``, ``p = 0 .. 2N``.  For whole periods ``G = diag(B, B/2 ..)``
    and the correlations already are the coefficients.
    """
    N = ip[HI_N]
    B = ip[HI_B]
    n_e = 2 * N + 1
    ph_s = hp[HP_PH0] + hp[HP_W0T] * ((c - B) - hp[HP_N0])  # phase of the block's first sample
    er = np.zeros(2 * N + 1)
    ei = np.zeros(2 * N + 1)
    for j in range(B):
        ph = ph_s + hp[HP_W0T] * j
        for p in range(2 * N + 1):
            er[p] += math.cos(p * ph)
            ei[p] += math.sin(p * ph)
    G = np.zeros((n_e, n_e))
    G[0, 0] = B
    for m in range(1, N + 1):
        G[0, 2 * m - 1] = G[2 * m - 1, 0] = er[m]
        G[0, 2 * m] = G[2 * m, 0] = ei[m]
        for q in range(1, N + 1):
            d = abs(m - q)
            sg = 1.0 if m >= q else -1.0
            G[2 * m - 1, 2 * q - 1] = 0.5 * (er[d] + er[m + q])  # cos cos
            G[2 * m, 2 * q] = 0.5 * (er[d] - er[m + q])  # sin sin
            G[2 * m - 1, 2 * q] = 0.5 * (ei[m + q] - sg * ei[d])  # cos(m) sin(q)
            G[2 * q, 2 * m - 1] = G[2 * m - 1, 2 * q]
    y = np.zeros(n_e)
    for s in range(ip[HI_MS]):  # every sensor's lines, one Gram matrix
        o = n_e * s
        y[0] = acc[o] * B
        for m in range(1, N + 1):
            y[2 * m - 1] = acc[o + 2 * m - 1] * B / 2.0
            y[2 * m] = acc[o + 2 * m] * B / 2.0
        x = _solve(G, y)
        for r in range(n_e):
            acc[o + r] = x[r]


@njit(cache=True)
def _h_set_frequency(hp, c, dw):
    """Oscillator at ``FE_W0 + dw`` (rad per sample) from sample ``c``, phase continuous."""
    if hp[HP_CONT] != 0.0:
        ph = hp[HP_PH0] + hp[HP_W0T] * (c - hp[HP_N0])
    else:
        ph = hp[HP_W0T] * c  # the tables' phase (whole periods per block)
    hp[HP_PH0] = ph - 2.0 * math.pi * math.floor(ph / (2.0 * math.pi))
    hp[HP_N0] = c
    hp[HP_CONT] = 1.0
    hp[HP_FE_DW] = dw
    hp[HP_W0T] = hp[HP_FE_W0] + dw


@njit(cache=True)
def _h_freq(hp, ip, theta_app, delta, jac, last_eps, fz, c, njac_before, was_iter):
    """Frequency-error estimator of H at the end of a measurement block (docs §10.10).

    Acquisition (until the first accepted identification, the gains still zero): the lag
    product of consecutive blocks' error phasors ``Z = a_1 - j b_1``, with the oscillator's
    own advance beyond nominal put back, ``q = Z_n conj(Z_{n-1}) exp(j (X_n - X_{n-1}))``, is
    averaged, ``Q <- lam Q + q``; ``arg Q / (2 pi T_m)`` estimates the disturbance's offset
    from the nominal frequency (Kay's weighted phase-difference estimator).  At the end of the
    identification the rotation it suffered, ``rho = |Z| |dw_est - dw| 2 B / (2 delta |J_1|)``
    (the disturbance's change between the two blocks of a central difference over the
    response to the perturbation), decides: above ``FE_RHO`` the correction is set to the
    estimate and the identification starts again (returns 1).  Tracking (after it, once
    engaged): the gains rotate with the disturbance at ``dpsi`` per iteration, and
    ``dw <- dw + clip(g dpsi / (2 B), rate)``, held within ``+-span``.  Returns 1 when the
    identification must start again.

    With ``M`` sensors and ``N`` actuators (docs/platform.md, "Multichannel H") every
    sensor's phasor rotates by the same angle, so ``q`` is the sum of the sensors' lag
    products (each weighted by its own amplitude, as Kay's estimator weights its lags) and
    the tracking's the sum of the actuators'; ``|Z|`` is the norm over the sensors,
    ``|J_1|`` the RMS over the actuators of each one's response norm at f0, ``delta`` the
    smallest actuator's perturbation.  At ``N = M = 1`` these are the single-axis terms.
    """
    B = ip[HI_B]
    K = ip[HI_K]
    n_e = 2 * ip[HI_N] + 1
    n_a = ip[HI_NA]
    n_s = ip[HI_MS]
    Tm = 2.0 * B  # samples between consecutive measurement blocks
    cm = (c - 1) - 0.5 * (B - 1)
    if hp[HP_CONT] != 0.0:
        x = hp[HP_PH0] + hp[HP_W0T] * (cm - hp[HP_N0]) - hp[HP_FE_W0] * cm
    else:
        x = 0.0
    span = hp[HP_FE_SPAN]
    if hp[HP_FE_STAGE] == 0.0:
        # q = sum_j Z_j conj(Z_j,prev) (times exp(j (x - x_prev)) below); |Z|^2 = sum |Z_j|^2
        pr = 0.0
        pi_ = 0.0
        zz = 0.0
        for j in range(n_s):
            zr = last_eps[n_e * j + 1]
            zi = -last_eps[n_e * j + 2]
            tr = zr * fz[2 * j] + zi * fz[2 * j + 1]
            ti = zi * fz[2 * j] - zr * fz[2 * j + 1]
            tz = zr * zr + zi * zi
            if j == 0:
                pr, pi_, zz = tr, ti, tz
            else:
                pr += tr
                pi_ += ti
                zz += tz
            fz[2 * j] = zr
            fz[2 * j + 1] = zi
        if hp[HP_FE_PREV] >= 0.0:
            dx = x - hp[HP_FE_X]
            cx = math.cos(dx)
            sx = math.sin(dx)
            lam = hp[HP_FE_LAM]
            hp[HP_FE_QR] = lam * hp[HP_FE_QR] + pr * cx - pi_ * sx
            hp[HP_FE_QI] = lam * hp[HP_FE_QI] + pr * sx + pi_ * cx
        hp[HP_FE_X] = x
        hp[HP_FE_PREV] = 0.0
        if ip[HI_NJAC] > njac_before:  # the identification is complete
            est = 0.0
            if hp[HP_FE_QR] != 0.0 or hp[HP_FE_QI] != 0.0:
                est = math.atan2(hp[HP_FE_QI], hp[HP_FE_QR]) / Tm
            est = min(max(est, -span), span)
            j1 = 0.0  # sum over the pairs of |J_1|^2 of each (the 2 x 2 block at f0, x 2)
            d1 = delta[0]
            for i in range(n_a):
                q = 2 * K * i
                if delta[q] < d1:
                    d1 = delta[q]
                for j in range(n_s):
                    r = n_e * j
                    t = (jac[r + 1, q] ** 2 + jac[r + 1, q + 1] ** 2 + jac[r + 2, q] ** 2
                         + jac[r + 2, q + 1] ** 2)
                    if i == 0 and j == 0:
                        j1 = t
                    else:
                        j1 += t
            p1 = math.sqrt(0.5 * (j1 / n_a))
            rho = math.sqrt(zz) * abs(est - hp[HP_FE_DW]) * Tm / (2.0 * d1 * p1 + 1e-300)
            if rho > hp[HP_FE_RHO] and hp[HP_FE_NRST] < hp[HP_FE_MAXRST]:
                _h_set_frequency(hp, c, est)
                hp[HP_FE_ENG] = 1.0
                hp[HP_FE_NRST] += 1.0
                return 1
            hp[HP_FE_STAGE] = 1.0
            hp[HP_FE_PREV] = -1.0
        return 0
    if was_iter:  # the gains of an iteration block (no perturbation)
        pr = 0.0
        pi_ = 0.0
        for i in range(n_a):
            gr = theta_app[2 * K * i]
            gi = -theta_app[2 * K * i + 1]
            tr = gr * fz[2 * i] + gi * fz[2 * i + 1]
            ti = gi * fz[2 * i] - gr * fz[2 * i + 1]
            if i == 0:
                pr, pi_ = tr, ti
            else:
                pr += tr
                pi_ += ti
            fz[2 * i] = gr
            fz[2 * i + 1] = gi
        if hp[HP_FE_PREV] == float(njac_before) and hp[HP_FE_ENG] != 0.0:  # same J
            if pr != 0.0 or pi_ != 0.0:
                d = hp[HP_FE_GAIN] * math.atan2(pi_, pr) / Tm
                rate = hp[HP_FE_RATE]
                d = min(max(d, -rate), rate)
                _h_set_frequency(hp, c, min(max(hp[HP_FE_DW] + d, -span), span))
        hp[HP_FE_PREV] = float(njac_before)
    return 0


@njit(cache=True, **_NORC)
def h_step(hp, ip, theta, theta_app, delta, cosb, sinb, ucos, usin, acc, eps_p, eps_m, jac,
           werr, last_eps, fz, e_prev, u_out):
    """One sample of the harmonic controller H: the commands ``u_out`` (N,) V.

    Consumes the errors ``e_prev`` (M,) of the previous commands (demodulated during
    measurement blocks), advances the schedule at block ends, then writes
    ``u_i(n) = sum_k a_ik cos(k w0 n T) + b_ik sin(k w0 n T)`` with the applied parameters.
    The single-axis H is ``N = M = 1``; for ``N`` actuators and ``M`` sensors the parameters
    are every actuator's gains and the errors every sensor's lines (``ip[HI_NA]``,
    ``ip[HI_MS]``; docs/platform.md, "Multichannel H"): the identification perturbs each of
    the ``2 K N`` gains in turn and measures the ``(2 N_e + 1) M`` lines, the Gauss-Newton
    step is the same on the block Jacobian.

    The schedule runs in pairs of a settling and a measurement block (commands ``2 B m ..
    2 B m + 2 B - 1``; the pair's last error is consumed by the call of count ``2 B (m + 1)``).
    A restart from outside (``HarmonicController.unfreeze``: a supervisor's restore or a
    changed plant) sets ``ip[HI_DISCARD]``: the next measurement to complete belongs to the
    pair in progress (on a pair boundary: the pair just ended) and is dropped, so the first
    central difference of the new identification is not taken over a block that holds the
    error of the gains before (measured: with the runaway's error in its first block, H did
    not follow a -60 deg path step after its supervisor's restore; docs §10.8).
    """
    K = ip[HI_K]
    N = ip[HI_N]
    B = ip[HI_B]
    n_a = ip[HI_NA]
    n_s = ip[HI_MS]
    n_e = 2 * N + 1  # lines per sensor
    n_et = last_eps.shape[0]  # n_e M
    c = ip[HI_COUNT]
    if c > 0:
        j = (c - 1) % B
        blk = ((c - 1) // B) % 2  # 0 settle, 1 measure
        if blk == 1:
            if hp[HP_CONT] != 0.0:
                # continuous phase of the sample the error belongs to; the block need not
                # hold whole periods (the bins are then approximate, and J is identified
                # through the same demodulation)
                ph = hp[HP_PH0] + hp[HP_W0T] * ((c - 1) - hp[HP_N0])
                g = 2.0 / B
                for s in range(n_s):
                    acc[n_e * s] += e_prev[s] / B
                for m in range(1, N + 1):
                    cm = math.cos(m * ph)
                    sm = math.sin(m * ph)
                    for s in range(n_s):
                        acc[n_e * s + 2 * m - 1] += e_prev[s] * g * cm
                        acc[n_e * s + 2 * m] += e_prev[s] * g * sm
            else:
                for s in range(n_s):
                    o = n_e * s
                    ev = e_prev[s]
                    acc[o] += ev * cosb[0, j]
                    for m in range(1, N + 1):
                        acc[o + 2 * m - 1] += ev * cosb[m, j]
                        acc[o + 2 * m] += ev * sinb[m, j]
        if j == B - 1 and blk == 1 and ip[HI_DISCARD] != 0:
            # the schedule was restarted from outside in the middle of this block pair (an
            # unfreeze: a restore or a changed plant), so part of this block's error, or of
            # its settling, belongs to the gains before: discard it, start at the next pair
            for r in range(n_et):
                acc[r] = 0.0
            ip[HI_DISCARD] = 0
            hp[HP_FE_PREV] = -1.0  # the estimator's next block has no predecessor 2 B before
        elif j == B - 1 and blk == 1:
            # a measurement block is complete: eps = real harmonic error vector (least-squares
            # lines when the block does not hold whole periods of the oscillator)
            if hp[HP_CONT] != 0.0:
                per = hp[HP_W0T] * B / (2.0 * math.pi)
                if abs(per - round(per)) > 1e-9:
                    _h_ls_lines(hp, ip, acc, c)
            for r in range(n_et):
                last_eps[r] = acc[r]
                acc[r] = 0.0
            njac_before = ip[HI_NJAC]
            was_iter = ip[HI_PHASE] == 1
            if hp[HP_ADAPT] != 0.0:
                if ip[HI_PHASE] == 0:
                    sub = ip[HI_SUB]
                    col = sub // 2
                    if sub % 2 == 0:
                        for r in range(n_et):
                            eps_p[col, r] = last_eps[r]
                    else:
                        for r in range(n_et):
                            eps_m[col, r] = last_eps[r]
                            jac[r, col] = (eps_p[col, r] - last_eps[r]) / (2.0 * delta[col])
                    sub += 1
                    if sub >= 2 * theta.shape[0]:  # 4 K N: every gain perturbed both ways
                        ip[HI_PHASE] = 1
                        ip[HI_SUB] = 0
                        ip[HI_ITER] = 0
                        ip[HI_NJAC] += 1
                    else:
                        ip[HI_SUB] = sub
                else:
                    _h_gn_update(hp, ip, theta, jac, werr, last_eps)
                    ip[HI_NUPD] += 1
                    ip[HI_ITER] += 1
                    if ip[HI_M] > 0 and ip[HI_ITER] >= ip[HI_M]:
                        ip[HI_PHASE] = 0
                        ip[HI_SUB] = 0
                        _h_set_deltas(hp, ip, theta, delta)
                if hp[HP_FE] != 0.0 and _h_freq(hp, ip, theta_app, delta, jac, last_eps, fz, c,
                                                 njac_before, was_iter) != 0:
                    ip[HI_PHASE] = 0  # identify again at the corrected frequency
                    ip[HI_SUB] = 0
                    _h_set_deltas(hp, ip, theta, delta)
            _h_apply(ip, theta, theta_app, delta)
    # command range (docs §10.9): the projected step keeps the gains within it; the clip
    # guards gains set from outside (a restored or averaged state)
    held = False
    for i in range(n_a):
        o = 2 * K * i
        u = 0.0
        if hp[HP_CONT] != 0.0:
            ph = hp[HP_PH0] + hp[HP_W0T] * (c - hp[HP_N0])
            for k in range(K):
                u += (theta_app[o + 2 * k] * math.cos((k + 1) * ph)
                      + theta_app[o + 2 * k + 1] * math.sin((k + 1) * ph))
        else:
            jb = c % B
            for k in range(K):
                u += theta_app[o + 2 * k] * ucos[k, jb] + theta_app[o + 2 * k + 1] * usin[k, jb]
        clip = abs(u) > hp[HP_UMAX]
        if clip:
            u = math.copysign(hp[HP_UMAX], u)
        if clip or ip[HI_SIZE + i] != 0:
            ip[HI_SIZE + n_a + i] += 1
            held = True
        u_out[i] = u
    if held:
        ip[HI_NSAT] += 1
    ip[HI_COUNT] = c + 1


@njit(cache=True, **_NORC)
def h_loop(pf, nodes, table, X, S, M, N, Z,
           hp, ip, theta, theta_app, delta, cosb, sinb, ucos, usin, acc, eps_p, eps_m, jac,
           werr, last_eps, fz, eb, ub, mon, mp, xb, u_out, e_out, lstate, start):
    """Closed loop of H and the plant from sample ``start``; returns ``(status, k)``.

    ``eb``, ``ub``: H's one-sensor error and one-actuator command buffers (its 1 x 1 case).
    """
    for k in range(start, xb.shape[0]):
        if not AK.plant_room(X, M):
            return ST_ROOM, k
        eb[0] = lstate[0]
        h_step(hp, ip, theta, theta_app, delta, cosb, sinb, ucos, usin, acc, eps_p, eps_m,
               jac, werr, last_eps, fz, eb, ub)
        u = ub[0]
        code, advance = _respond(pf, nodes, table, X, S, M, N, Z, mon, mp, u, xb[k], k, u_out,
                                 e_out, lstate)
        if code != ST_DONE:
            return code, k + advance
    return ST_DONE, xb.shape[0]
