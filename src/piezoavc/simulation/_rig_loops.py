"""Compiled whole-run closed loops on the virtual rig (private; docs §13, §10.5).

The rig counterpart of :func:`piezoavc.control._kernels.fx_loop` / ``h_loop``: one kernel
call runs a controller's compiled per-sample step and the rig's per-sample integration for
a block of samples, with the loop's divergence monitor (:func:`~piezoavc.control._kernels.
monitor`), instead of two Python calls into numba per sample
(:meth:`piezoavc.simulation.runner.ClosedLoop._streaming`).

Per sample ``k`` exactly what the streaming loop does, through the same compiled functions:

1. the controller's step (``fx_step`` for A1/A2, ``h_step`` for H; INV: ``fx_step`` of its
   linear FxLMS, then :func:`piezoavc.control.inverse.inverse_step`) with the reference
   ``x[k]`` and the previous error;
2. a command that is non-finite or beyond the loop's range is refused before it reaches the
   rig (``(monitor status, k)``: sample ``k`` not done);
3. the rig advances one control sample: :func:`~piezoavc.simulation._rig_kernels._rig_core`
   itself on a one-sample window (the body ``Rig.step`` runs through ``rig_run``, so the
   signals are the same bit for bit), with the sample's ``OS`` accelerometer noise values;
4. ``u[k]``, ``e[k]`` are logged and monitored.

Returns ``(status, k)`` as ``fx_loop``: ``ST_ROOM`` (= both kernel modules' code 1) with the
first sample not done when a Preisach memory (the rig's stack, A2's generator, INV's
inverse model) needs room; the caller grows it and calls again from ``k``.

``work`` is a scratch array of ``5 len(y) + len(z) + 3`` floats owned by the caller (the RK4
stages, the drive-chain update and the one-sample command/ADC/voltage cells); the kernels
allocate nothing themselves (H's Gauss-Newton step allocates and frees its own
temporaries, as in ``h_loop``).
"""

from __future__ import annotations

import math

from numba import njit

from piezoavc._numba import NO_REFCOUNT
from piezoavc.actuator import _kernels as AK
from piezoavc.control import _kernels as CK
from piezoavc.control.inverse import inverse_step
from piezoavc.hysteresis._kernels import M_L
from piezoavc.simulation import _rig_kernels as RK

ST_DONE = CK.ST_DONE
ST_ROOM = CK.ST_ROOM
assert RK.ST_ROOM == CK.ST_ROOM and RK.ST_DONE == CK.ST_DONE  # one protocol

# INV's constants, float64[IV_SIZE]
IV_SLOPE = 0  # d delta / dU of the inverse's linear law, m/V
IV_GAIN = 1  # stack volts per command volt
IV_SGN = 2  # sign of the slope
IV_ULIM = 3  # largest stack voltage of the search, V
IV_TOL = 4  # bisection tolerance, V
IV_SIZE = 5
# INV's counters, float64[IC_SIZE]
IC_NSAT = 0  # samples whose command the range constrained (InversePreisachFxLMS.n_sat)
IC_LASTV = 1  # the last linearised command v (InversePreisachFxLMS.last_v)
IC_SIZE = 2

BLOCK = 8192
"""Control samples per kernel call of the runner: the block's noise (``OS`` values per sample,
4 MB at OS = 64) is drawn ahead, not the whole run's (0.6 GB for 60 s at 20 kHz)."""


def work_size(rig) -> int:
    """Length of the scratch array ``work`` for ``rig``."""
    return 5 * rig.y.size + rig.z.size + 3


@njit(cache=True, **NO_REFCOUNT)
def rig_room(rip, px, pmeta):
    """True if the rig's Preisach memory has room for one more control sample."""
    return int(pmeta[M_L]) + 2 * rip[RK.I_OS] + 8 < px.shape[0]


@njit(cache=True, inline="always", **NO_REFCOUNT)
def _rig_sample(rp, rip, dr, aa, spf, snodes, stable, sN, px, pS, pmeta, y, z, s, u, noise,
                k, work):
    """The rig's answer (ADC volts) to the DAC command ``u`` at control sample ``k``."""
    ny = y.shape[0]
    nd = z.shape[0]
    os_ = rip[RK.I_OS]
    b = 5 * ny + nd
    work[b] = u
    k0 = k - k  # 0 as an int64, not a literal: the specialisation Rig.run/step compile
    RK._rig_core(rp, rip, dr, aa, spf, snodes, stable, sN, px, pS, pmeta, y, z, s,
                 work[b:b + 1], work[b + 1:b + 2], work[b + 2:b + 3],
                 noise[k * os_:(k + 1) * os_], k0, work[:ny], work[ny:2 * ny],
                 work[2 * ny:3 * ny], work[3 * ny:4 * ny], work[4 * ny:5 * ny],
                 work[5 * ny:b])
    return work[b + 1]


_fx_sample = njit(cache=True, **NO_REFCOUNT)(CK.fx_step.py_func)
""":func:`piezoavc.control._kernels.fx_step` as a function of its own, not inlined.

The dispatcher of ``fx_step``'s own body with its own options: numba keys the on-disk cache
by the function's source file and name, so this is the very compiled code that
:meth:`FxLMS.step <piezoavc.control.fxlms.FxLMS.step>` runs (loaded from that cache, not
compiled a second time: inlining it cost 7.5 s of cold compile)."""


@njit(cache=True, **NO_REFCOUNT)
def _respond(rp, rip, dr, aa, spf, snodes, stable, sN, px, pS, pmeta, y, z, s, mon, mp, u,
             noise, k, u_out, e_out, lstate, work):
    """As :func:`piezoavc.control._kernels._respond`, with the rig as the plant.

    Not inlined (nor :func:`rig_room`, :func:`_fx_sample`): compiled once for the three
    loops, which then compile in a fraction of the time (inlining copies the IR of every
    helper into every caller); a call per sample is nothing beside the rig's ``OS``
    substeps.
    """
    if not math.isfinite(u) or abs(u) > mp[0]:  # refused before it reaches the rig
        return CK.monitor(mon, mp, u, 0.0), 0
    e = _rig_sample(rp, rip, dr, aa, spf, snodes, stable, sN, px, pS, pmeta, y, z, s, u,
                    noise, k, work)
    u_out[k] = u
    e_out[k] = e
    lstate[0] = e
    return CK.monitor(mon, mp, u, e), 1


@njit(cache=True, **NO_REFCOUNT)
def rig_fx_loop(rp, rip, dr, aa, spf, snodes, stable, sN, px, pS, pmeta, y, z, s,
                fp, ip, w, h, xbuf, rbuf, st, gpf, gnodes, gtable, gX, gS, gM, gN, gZ,
                mon, mp, xref, noise, u_out, e_out, lstate, start, work):
    """FxLMS (A1, A2) on the rig from sample ``start``; returns ``(status, k)``.

    ``xref`` the reference (the shaker drive), ``noise`` the rig's accelerometer noise of
    the block (``OS`` values per sample, aligned with ``xref``).
    """
    for k in range(start, xref.shape[0]):
        if not rig_room(rip, px, pmeta) or (ip[2] != 0 and not AK.plant_room(gX, gM)):
            return ST_ROOM, k
        u = _fx_sample(fp, ip, w, h, xbuf, rbuf, st, gpf, gnodes, gtable, gX, gS, gM, gN, gZ,
                       xref[k], lstate[0])
        code, advance = _respond(rp, rip, dr, aa, spf, snodes, stable, sN, px, pS, pmeta, y,
                                 z, s, mon, mp, u, noise, k, u_out, e_out, lstate, work)
        if code != ST_DONE:
            return code, k + advance
    return ST_DONE, xref.shape[0]


@njit(cache=True, **NO_REFCOUNT)
def rig_h_loop(rp, rip, dr, aa, spf, snodes, stable, sN, px, pS, pmeta, y, z, s,
               hp, ip, theta, theta_app, delta, cosb, sinb, ucos, usin, acc, eps_p, eps_m,
               jac, werr, last_eps, fz, eb, ub, mon, mp, noise, u_out, e_out, lstate, start,
               work):
    """The harmonic controller H on the rig from sample ``start``; returns ``(status, k)``."""
    for k in range(start, u_out.shape[0]):
        if not rig_room(rip, px, pmeta):
            return ST_ROOM, k
        eb[0] = lstate[0]
        CK.h_step(hp, ip, theta, theta_app, delta, cosb, sinb, ucos, usin, acc, eps_p,
                  eps_m, jac, werr, last_eps, fz, eb, ub)
        u = ub[0]
        code, advance = _respond(rp, rip, dr, aa, spf, snodes, stable, sN, px, pS, pmeta, y,
                                 z, s, mon, mp, u, noise, k, u_out, e_out, lstate, work)
        if code != ST_DONE:
            return code, k + advance
    return ST_DONE, u_out.shape[0]


@njit(cache=True, **NO_REFCOUNT)
def rig_inv_loop(rp, rip, dr, aa, spf, snodes, stable, sN, px, pS, pmeta, y, z, s,
                 fp, ip, w, h, xbuf, rbuf, st, gpf, gnodes, gtable, gX, gS, gM, gN, gZ,
                 mpf, mnodes, mtable, mX, mS, mM, mN, mXt, mSt, mMt, iv, n_iter, ic,
                 mon, mp, xref, noise, u_out, e_out, lstate, start, work):
    """INV (linear FxLMS + inverse Preisach model) on the rig; returns ``(status, k)``.

    Per sample as :meth:`piezoavc.control.inverse.InversePreisachFxLMS.step`: ``v`` from
    the linear FxLMS, ``U = inverse(slope amp_gain v)`` on the model memory ``mX, mS, mM``
    (scratch ``mXt, mSt, mMt``), ``u = U / amp_gain``; ``ic`` counts the constrained samples
    and keeps the last ``v``.
    """
    for k in range(start, xref.shape[0]):
        if not rig_room(rip, px, pmeta) or not AK.plant_room(mX, mM):
            return ST_ROOM, k
        n0 = st[CK.ST_NSAT]
        v = _fx_sample(fp, ip, w, h, xbuf, rbuf, st, gpf, gnodes, gtable, gX, gS, gM, gN, gZ,
                       xref[k], lstate[0])
        ic[IC_LASTV] = v
        gain = iv[IV_GAIN]
        U = inverse_step(mpf, mnodes, mtable, mX, mS, mM, mN, mXt, mSt, mMt,
                         iv[IV_SLOPE] * gain * v, iv[IV_SGN], iv[IV_ULIM], iv[IV_TOL], n_iter)
        u = U / gain
        if st[CK.ST_NSAT] != n0 or abs(u) * gain >= iv[IV_ULIM]:
            ic[IC_NSAT] += 1.0
        code, advance = _respond(rp, rip, dr, aa, spf, snodes, stable, sN, px, pS, pmeta, y,
                                 z, s, mon, mp, u, noise, k, u_out, e_out, lstate, work)
        if code != ST_DONE:
            return code, k + advance
    return ST_DONE, xref.shape[0]
