"""Symbolic re-derivation of eqs. (8)-(10) from the 3-D law, eq. (4) (docs §4.1-4.3).

The oracle is built here from scratch: full Voigt tensors with the symmetry of docs §3.5, the
stack assumptions of docs §4.1, ``sigma1 = 0`` solved for ``gamma1``.  The code's closed form
(:func:`eq10_constants`, called on sympy symbols) must agree identically; the numerical
functions must agree with the lambdified derivation to ~1e-12.
"""

from __future__ import annotations

import numpy as np
import pytest

sp = pytest.importorskip("sympy")

from piezoavc.actuator import (  # noqa: E402
    PAPER_COEFFICIENTS,
    FerroCoefficients,
    StackConstants,
    eq10_constants,
    polarization_nonlinear,
    strain_nonlinear,
)
from piezoavc.materials import PZT5H  # noqa: E402

NAMES = ("c11 c12 c13 c33 c44 e31 e33 e15 eps11 eps33 "
         "d311 d312 d313 d333 d344 g331 g333 g315 a311 a333 alpha31 alpha33")
SYM = dict(zip(NAMES.split(), sp.symbols(NAMES, real=True), strict=True))
Pt, E3, g1, g3, s3 = sp.symbols("Ptilde E3 gamma1 gamma3 sigma3", real=True)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1433)


def _derive():
    """Return (gamma1 solution, sigma3(P~, gamma3, E3), P3(P~, gamma3, E3), sigma, P)."""
    S = SYM
    Z = sp.Integer(0)
    # stiffness c^E, transversely isotropic (c66 = (c11 - c12)/2)
    C = sp.Matrix([
        [S["c11"], S["c12"], S["c13"], Z, Z, Z],
        [S["c12"], S["c11"], S["c13"], Z, Z, Z],
        [S["c13"], S["c13"], S["c33"], Z, Z, Z],
        [Z, Z, Z, S["c44"], Z, Z],
        [Z, Z, Z, Z, S["c44"], Z],
        [Z, Z, Z, Z, Z, (S["c11"] - S["c12"]) / 2],
    ])
    e = sp.Matrix([
        [Z, Z, Z, Z, S["e15"], Z],
        [Z, Z, Z, S["e15"], Z, Z],
        [S["e31"], S["e31"], S["e33"], Z, Z, Z],
    ])
    eps = sp.diag(S["eps11"], S["eps11"], S["eps33"])
    # k = 3 components of the new tensors (docs §3.5)
    d3 = sp.Matrix([
        [S["d311"], S["d312"], S["d313"], Z, Z, Z],
        [S["d312"], S["d311"], S["d313"], Z, Z, Z],
        [S["d313"], S["d313"], S["d333"], Z, Z, Z],
        [Z, Z, Z, S["d344"], Z, Z],
        [Z, Z, Z, Z, S["d344"], Z],
        [Z, Z, Z, Z, Z, (S["d311"] - S["d312"]) / 2],
    ])
    g3t = sp.Matrix([  # g_3ia, rows i, columns a
        [Z, Z, Z, Z, S["g315"], Z],
        [Z, Z, Z, S["g315"], Z, Z],
        [S["g331"], S["g331"], S["g333"], Z, Z, Z],
    ])
    a3 = sp.diag(S["a311"], S["a311"], S["a333"])
    alpha3 = sp.Matrix([S["alpha31"], S["alpha31"], S["alpha33"], Z, Z, Z])
    # stack assumptions (docs §4.1, eq. 6)
    gamma = sp.Matrix([g1, g1, g3, Z, Z, Z])
    E = sp.Matrix([Z, Z, E3])
    Ptv = sp.Matrix([Z, Z, Pt])
    # eq. (4); only k = 3 survives in the sums over k
    sigma = C * gamma - e.T * E + Pt * d3 * gamma - Pt * g3t.T * E - alpha3 * Pt
    P = e * gamma + eps * E + Pt * g3t * gamma + Pt * a3 * E + Ptv
    sol = sp.solve(sp.Eq(sigma[0], 0), g1, dict=True)
    assert len(sol) == 1
    g1_sol = sp.together(sol[0][g1])
    sigma3 = sp.together(sigma[2].subs(g1, g1_sol))
    P3 = sp.together(P[2].subs(g1, g1_sol))
    return g1_sol, sigma3, P3, sigma, P


DERIVED = _derive()


def _code_constants():
    S = SYM
    return eq10_constants(
        c11=S["c11"], c12=S["c12"], c13=S["c13"], c33=S["c33"], e31=S["e31"], e33=S["e33"],
        eps33=S["eps33"], d311=S["d311"], d312=S["d312"], d313=S["d313"], d333=S["d333"],
        g331=S["g331"], g333=S["g333"], a333=S["a333"], alpha31=S["alpha31"],
        alpha33=S["alpha33"],
    )


def _is_zero(expr) -> bool:
    return sp.expand(sp.cancel(sp.together(expr))) == 0


def test_assumptions_are_consistent():
    """sigma1 = sigma2, sigma4..6 = 0 and P1 = P2 = 0 follow from docs §4.1 (eq. 8, last line)."""
    _, _, _, sigma, P = DERIVED
    assert _is_zero(sigma[0] - sigma[1])
    assert all(sigma[i] == 0 for i in (3, 4, 5))
    assert P[0] == 0 and P[1] == 0


def test_lateral_strain_is_eq9():
    g1_sol = DERIVED[0]
    k = _code_constants()
    S = SYM
    eq9 = ((-(S["c13"] + S["d313"] * Pt) * g3 + (S["e31"] + S["g331"] * Pt) * E3
            + S["alpha31"] * Pt) / (k["A"] * Pt + k["B"]))
    assert _is_zero(g1_sol - eq9)


def test_every_eq10_constant_from_the_derivation():
    """Multiply eq. (8) by A P~ + B and read each constant off as a polynomial coefficient."""
    _, sigma3, P3, _, _ = DERIVED
    k = _code_constants()
    den = k["A"] * Pt + k["B"]
    for expr, prefix in ((sigma3, "s"), (P3, "P")):
        num = sp.expand(sp.cancel(expr * den))
        poly = sp.Poly(num, Pt, g3, E3)
        assert poly.total_degree() <= 3  # polynomial: the only denominator was A P~ + B
        gam = "sg" if prefix == "s" else "Pg"
        el = "sE" if prefix == "s" else "PE"
        expected = {
            (2, 1, 0): k[f"A_{gam}"], (1, 1, 0): k[f"B_{gam}"], (0, 1, 0): k[f"C_{gam}"],
            (2, 0, 1): k[f"A_{el}"], (1, 0, 1): k[f"B_{el}"], (0, 0, 1): k[f"C_{el}"],
            (2, 0, 0): k[f"A_{prefix}"], (1, 0, 0): k[f"B_{prefix}"], (0, 0, 0): 0,
        }
        got = dict(poly.terms())
        assert set(got) <= set(expected), f"unexpected monomials {set(got) - set(expected)}"
        for monom, want in expected.items():
            assert sp.expand(got.get(monom, 0) - want) == 0, (prefix, monom)


def test_eq8_rational_form_identical():
    _, sigma3, P3, _, _ = DERIVED
    k = _code_constants()
    den = k["A"] * Pt + k["B"]
    sigma8 = ((k["A_sg"] * Pt**2 + k["B_sg"] * Pt + k["C_sg"]) * g3
              + (k["A_sE"] * Pt**2 + k["B_sE"] * Pt + k["C_sE"]) * E3
              + k["A_s"] * Pt**2 + k["B_s"] * Pt) / den
    P8 = ((k["A_Pg"] * Pt**2 + k["B_Pg"] * Pt + k["C_Pg"]) * g3
          + (k["A_PE"] * Pt**2 + k["B_PE"] * Pt + k["C_PE"]) * E3
          + k["A_P"] * Pt**2 + k["B_P"] * Pt) / den
    assert _is_zero(sigma3 - sigma8)
    assert _is_zero(P3 - P8)


def test_C_PE_has_plus_two_e31_squared():
    k = _code_constants()
    S = SYM
    assert sp.expand(k["C_PE"] - ((S["c11"] + S["c12"]) * S["eps33"] + 2 * S["e31"] ** 2)) == 0


def test_spec_4_5_identity_B_sigma_equals_C_sigmaE_over_beta():
    beta = sp.Symbol("beta", positive=True)
    k = _code_constants()
    S = SYM
    subs = {S["alpha31"]: S["e31"] / beta, S["alpha33"]: S["e33"] / beta}
    assert _is_zero(k["B_s"].subs(subs) - k["C_sE"] / beta)


def test_numeric_functions_match_lambdified_derivation(rng):
    """strain_nonlinear / polarization_nonlinear vs the sympy solution, random points, 1e-12."""
    g1_sol, sigma3, P3, _, _ = DERIVED
    g3_sol = sp.solve(sp.Eq(sigma3, s3), g3, dict=True)
    assert len(g3_sol) == 1
    g3_expr = g3_sol[0][g3]
    S = SYM
    m = PZT5H
    for trial in range(4):
        # paper coefficients, perturbed, with explicit alphas and a non-zero a333
        base = PAPER_COEFFICIENTS.resolved(m)
        f = rng.uniform(0.5, 1.5, 9)
        coef = FerroCoefficients(
            base.d311 * f[0], base.d312 * f[1], base.d313 * f[2], base.d333 * f[3],
            base.g331 * f[4] * 10**trial, base.g333 * f[5] * 10**trial, base.beta,
            a333=2e-7 * f[6], alpha31=base.alpha31 * f[7], alpha33=base.alpha33 * f[8],
        )
        values = {
            S["c11"]: m.c11, S["c12"]: m.c12, S["c13"]: m.c13, S["c33"]: m.c33,
            S["e31"]: m.e31, S["e33"]: m.e33, S["eps33"]: m.eps33_S,
            S["d311"]: coef.d311, S["d312"]: coef.d312, S["d313"]: coef.d313,
            S["d333"]: coef.d333, S["g331"]: coef.g331, S["g333"]: coef.g333,
            S["a333"]: coef.a333, S["alpha31"]: coef.alpha31, S["alpha33"]: coef.alpha33,
        }
        args = (Pt, E3, s3)
        f_g3 = sp.lambdify(args, g3_expr.subs(values), "numpy")
        f_g1 = sp.lambdify(args, g1_sol.subs(values).subs(g3, g3_expr.subs(values)), "numpy")
        f_P3 = sp.lambdify(args, P3.subs(values).subs(g3, g3_expr.subs(values)), "numpy")
        n = 64
        P_t = rng.uniform(-8e-3, 8e-3, n)
        E = rng.uniform(-2.5e5, 2.5e5, n)
        sig = rng.uniform(-3e7, 3e7, n)
        k = StackConstants.from_model(m, coef)
        gamma3, gamma1 = strain_nonlinear(E, P_t, sig, k)
        P3_code = polarization_nonlinear(E, P_t, gamma3, k)
        scale_g = m.d33 * 2.5e5  # strain scale ~1.5e-4
        np.testing.assert_allclose(gamma3, f_g3(P_t, E, sig), rtol=1e-12, atol=1e-12 * scale_g)
        np.testing.assert_allclose(gamma1, f_g1(P_t, E, sig), rtol=1e-12, atol=1e-12 * scale_g)
        scale_p = m.eps33_T * 2.5e5  # polarisation scale ~7.5e-3
        np.testing.assert_allclose(P3_code, f_P3(P_t, E, sig), rtol=1e-12, atol=1e-12 * scale_p)
