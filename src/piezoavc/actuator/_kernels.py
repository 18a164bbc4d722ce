"""Numba kernels of the stack actuator (private): the per-sample stack and free-stack plant.

Everything here works sample by sample on plain arrays, so the streaming plant
(:class:`piezoavc.actuator.plant.Plant`, one ``step`` per sample), its whole-run loop
(:func:`plant_run`) and the closed loops of the control layer
(:mod:`piezoavc.control._kernels`) call *the same* compiled functions in the same order and
therefore give identical results.

Per-sample plant (docs §9)
--------------------------
The Preisach operator is the hysteresis package's own per-sample kernel
(:func:`piezoavc.hysteresis._kernels.preisach_step`, tested bit-identical to
:meth:`PreisachModel.run`), called on the model's ``kernel_args`` / ``kernel_state``.

Float parameter vector of a plant (``pf``), see ``PF_*``.  State: ``X, S`` (cap,) the
Preisach memory (extrema, prefix sums), ``M`` its state vector (``hysteresis._kernels.M_*``),
``N`` (3, k) the neutral cells of the demagnetised state (alpha, beta, mass; constant),
``Z`` (2,) = ``[z(n-1), z(n-2)]``.
"""

from __future__ import annotations

from numba import njit

from piezoavc._numba import NO_REFCOUNT
from piezoavc.hysteresis import _kernels as HK

_NORC = NO_REFCOUNT  # see piezoavc._numba: no NRT reference counting (non-allocating kernels)

# plant float parameters -------------------------------------------------------------------
PF_MODE = 0
PF_EMIN = 1
PF_INVD = 2
PF_N = 3
PF_FTOT = 4
PF_FIELD = 5  # E3 = PF_FIELD * u  (field_sign / h), V/m per V
PF_BETA = 6
PF_HEIGHT = 7
PF_ASE = 8
PF_BSE = 9
PF_CSE = 10
PF_AS = 11
PF_BS = 12
PF_ASG = 13
PF_BSG = 14
PF_CSG = 15
PF_INVT2 = 16
PF_LINEAR = 17
PF_EMAX = 18
PF_CENTER = 19  # weight of the (0, 0) relay (neutral in the demagnetised state)
PF_A = 20  # A, B of the modulus denominator A P + B (eq. 8): the loaded stack of the rig
PF_B = 21
PF_SIZE = 22


# ----------------------------------------------------------------------- plant
@njit(cache=True, inline="always")
def plant_room(X, M):
    """True if the Preisach memory has room for one more push."""
    return int(M[HK.M_L]) + 3 < X.shape[0]


@njit(cache=True, inline="always", **_NORC)
def stack_sample(pf, nodes, table, X, S, M, N, E):
    """The stack at the field ``E`` (V/m): one Preisach step and the stack law, docs §4.5.

    The one per-sample stack law of the package: the plant and A2's generator
    (:func:`plant_step`), the inverse (:func:`piezoavc.control.inverse.inverse_step`) and the
    virtual rig (:mod:`piezoavc.simulation._rig_kernels`) all evaluate the stack here, on a
    parameter vector ``pf`` of this layout (built by :func:`piezoavc.actuator.plant.
    stack_params`).

    Returns ``(delta_free, n_g, P_tilde)``:

    * ``delta_free = n h gamma3_free`` (m), the extension of the free stack (``sigma3 = 0``),
      ``gamma3_free = -(n_E E + n_0) / n_g``;
    * ``n_g = A_sg P^2 + B_sg P + C_sg``, the numerator of the axial modulus
      ``Y(P) = n_g / (A P + B)`` (eq. 8; docs §13.2);
    * ``P_tilde = P_pres - beta E`` (eq. 13), C/m^2.

    A loaded stack strains ``gamma3 = gamma3_free + sigma3 / Y(P)`` (eq. 8 solved for
    ``gamma3``, :func:`piezoavc.actuator.stack.strain_nonlinear`): a strain source
    ``delta_free`` in series with the stiffness ``S Y(P) / H``, which is how the rig uses it.
    Hysteresis off (``PF_LINEAR``): ``P_tilde = 0`` (eq. 11).  Otherwise the field is clipped
    to ``[e_min, e_max]`` and the caller guarantees :func:`plant_room`.
    """
    if pf[PF_LINEAR] != 0.0:
        p = pf[PF_BETA] * E
    else:
        if E < pf[PF_EMIN]:
            E = pf[PF_EMIN]
        elif E > pf[PF_EMAX]:
            E = pf[PF_EMAX]
        p = HK.preisach_step(int(pf[PF_MODE]), pf[PF_EMIN], pf[PF_INVD], int(pf[PF_N]), nodes,
                             table, pf[PF_FTOT], N[0], N[1], N[2], pf[PF_CENTER], X, S, M, E)
    P = p - pf[PF_BETA] * E  # eq. (13)
    n_g = (pf[PF_ASG] * P + pf[PF_BSG]) * P + pf[PF_CSG]
    n_E = (pf[PF_ASE] * P + pf[PF_BSE]) * P + pf[PF_CSE]
    n_0 = (pf[PF_AS] * P + pf[PF_BS]) * P
    return pf[PF_HEIGHT] * (-(n_E * E + n_0) / n_g), n_g, P


@njit(cache=True, **_NORC)
def stroke_at(pf, nodes, table, X, S, M, N, Xt, St, Mt, u):
    """Free stroke (m) at the stack voltage ``u`` (V) from the memory ``X, S, M``, untouched:
    the step runs on the scratch copies ``Xt, St, Mt`` (a trial step of the inverses,
    ``control.inverse``, ``control.multichannel``)."""
    m = min(int(M[HK.M_L]) + 3, X.shape[0])
    for i in range(m):
        Xt[i] = X[i]
        St[i] = S[i]
    for i in range(M.shape[0]):
        Mt[i] = M[i]
    return stack_sample(pf, nodes, table, Xt, St, Mt, N, pf[PF_FIELD] * u)[0]


@njit(cache=True, **_NORC)
def plant_step(pf, nodes, table, X, S, M, N, Z, u, xb):
    """One plant sample: voltage ``u`` (V), base displacement ``xb`` (m) -> acceleration.

    ``z = xb + delta(u)`` (:func:`stack_sample`); ``a = (z - 2 z(n-1) + z(n-2)) / T^2``
    (docs §9.1-9.2), m/s^2.  The caller guarantees :func:`plant_room` and a voltage within
    the field range (the field is clipped to ``[e_min, e_max]`` as a last guard).
    """
    delta, _, _ = stack_sample(pf, nodes, table, X, S, M, N, pf[PF_FIELD] * u)
    z = xb + delta
    a = (z - 2.0 * Z[0] + Z[1]) * pf[PF_INVT2]
    Z[1] = Z[0]
    Z[0] = z
    return a


@njit(cache=True, **_NORC)
def plant_run(pf, nodes, table, X, S, M, N, Z, u, xb, out, start):
    """Open-loop run from sample ``start``; returns the number of samples done."""
    for k in range(start, u.shape[0]):
        if not plant_room(X, M):
            return k
        out[k] = plant_step(pf, nodes, table, X, S, M, N, Z, u[k], xb[k])
    return u.shape[0]
