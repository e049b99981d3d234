"""Inverse dynamics of one link disconnected from the platform (thesis ch. 6.1.2).

The link of a leg with joint variables ``Q`` (see ``codegen.leg``) is a rigid body with mass
``m`` whose centre of mass lies on its axis at half its current length from the carriage
joint, and whose inertia about the centre of mass is ``diag(Ixx, Iyy, Izz)`` in the link frame
``R = Rx(theta)·Ry(phi)``. Its generalized force in its own joint variables is

    H = M(Q)·Qdd + C(Q, Qd)·Qd + g(Q)                                        (eq. 6.6)

with the inertia matrix from the velocity Jacobians (eq. 6.7), ``M = m·Jv^T·Jv + Jw^T·R·I·R^T·Jw``,
the angular-velocity Jacobian taken from ``R`` itself (``hat(w) = Rd·R^T``; the thesis's eq. 6.11
belongs to the other rotation order), the Coriolis term from the Christoffel symbols of ``M``
(eq. 6.12, with the sign of its last term corrected: ``c_ijk = ½(dM_kj/dQ_i + dM_ki/dQ_j -
dM_ij/dQ_k)``) and gravity from the potential ``V = m·g·z_com`` (eq. 6.13). ``H`` is linear in
``(m, Ixx, Iyy, Izz)`` and is returned in algebraic form (unit vector, no angles).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import sympy as sp

from codegen.leg import Y0, Z0, LegCoordinates, algebraic, cphi, ell, link_rotation, s, ux, uy, uz
from codegen.rotations import vee

mass, Ixx, Iyy, Izz, gravity = sp.symbols("m I_xx I_yy I_zz g", real=True)
BODY_SYMBOLS = (mass, Ixx, Iyy, Izz)


def centre_of_mass() -> sp.Matrix:
    """Centre of mass of the link in the world frame: half its length along its axis."""
    return sp.Matrix([s, Y0, Z0]) + (ell / 2) * link_rotation() * sp.Matrix([0, 0, 1])


def inertia_matrix(coords: LegCoordinates) -> sp.Matrix:
    """``M(Q)`` of eq. 6.7 (trigonometric form)."""
    rotation = link_rotation()
    jv = centre_of_mass().jacobian(coords.q)
    jw = sp.Matrix.hstack(*[vee(sp.simplify(rotation.diff(v) * rotation.T)) for v in coords.q])
    inertia = sp.diag(Ixx, Iyy, Izz)
    return sp.simplify(mass * jv.T * jv + jw.T * rotation * inertia * rotation.T * jw)


def christoffel_coriolis(inertia: sp.Matrix, coords: LegCoordinates) -> sp.Matrix:
    """``C(Q, Qd)·Qd`` from the Christoffel symbols of ``inertia`` (eq. 6.12, sign corrected)."""
    q, qd = coords.q, coords.qd
    n = len(q)
    terms = []
    for k in range(n):
        total = sp.S.Zero
        for i in range(n):
            for j in range(n):
                c_ijk = (inertia[k, j].diff(q[i]) + inertia[k, i].diff(q[j]) - inertia[i, j].diff(q[k])) / 2
                total += c_ijk * qd[i] * qd[j]
        terms.append(sp.simplify(total))
    return sp.Matrix(terms)


def gravity_vector(coords: LegCoordinates) -> sp.Matrix:
    """``g(Q) = dV/dQ`` with ``V = m·g·z_com`` (eq. 6.13–6.14)."""
    potential = mass * gravity * centre_of_mass()[2]
    return sp.Matrix([sp.simplify(potential.diff(v)) for v in coords.q])


@dataclass(frozen=True)
class LinkDynamics:
    """``H`` as sums of (parameter combination) × (kinematic monomial).

    ``h`` is written in the combination symbols ``K_j``; ``combinations`` maps each to its
    linear form in ``(m, I_xx, I_yy, I_zz)`` (and ``ell``). A combination such as
    ``I_xx - I_zz + m·ell^2/4`` is evaluated once and shared by every term it multiplies.
    """

    h: sp.Matrix
    combinations: dict[sp.Symbol, sp.Expr]


NORMALIZE_ORDER = (Ixx, Iyy, Izz, mass)
"""A combination is scaled so that its first parameter in this order has coefficient 1."""


def _split_combination(coefficient: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
    """``coefficient = scale · combination`` with the combination normalized."""
    linear = sp.expand(coefficient)
    lead = next(p for p in NORMALIZE_ORDER if linear.coeff(p) != 0)
    scale = linear.coeff(lead)
    return scale, sp.expand(linear / scale)


def by_kinematic_monomials(h: sp.Matrix, coords: LegCoordinates) -> LinkDynamics:
    """Rewrite each component of ``h`` by kinematic monomials with shared parameter combinations."""
    inverse_cphi = sp.Symbol("inverse_cphi", positive=True)
    variables = [ux, uy, uz, cphi, inverse_cphi, *coords.qd, *coords.qdd]
    if coords.telescopic:
        variables.append(ell)
    combinations: dict[sp.Expr, sp.Symbol] = {}
    rows = []
    for component in h:
        expanded = sp.expand(sp.expand(component).xreplace({cphi**-1: inverse_cphi}))
        terms = []
        for monomial, coefficient in sp.Poly(expanded, *variables).terms():
            scale, combination = _split_combination(coefficient)
            if combination not in combinations:
                combinations[combination] = sp.Symbol(f"K{len(combinations)}", real=True)
            product = sp.Mul(*[v**k for v, k in zip(variables, monomial)])
            terms.append(scale * combinations[combination] * product)
        rows.append(sp.Add(*terms).xreplace({inverse_cphi: 1 / cphi}))
    return LinkDynamics(sp.Matrix(rows), {k: c for c, k in combinations.items()})


@cache
def link_dynamics(telescopic: bool) -> LinkDynamics:
    """``H(Q, Qd, Qdd)`` of eq. 6.6 in algebraic form, linear in ``(m, I_xx, I_yy, I_zz)``."""
    coords = LegCoordinates(telescopic)
    inertia = inertia_matrix(coords)
    coriolis = christoffel_coriolis(inertia, coords)
    grav = gravity_vector(coords)
    h = inertia * sp.Matrix(coords.qdd) + coriolis + grav
    return by_kinematic_monomials(h.applyfunc(lambda e: algebraic(sp.expand(e))), coords)
