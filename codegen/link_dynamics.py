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

from functools import cache

import sympy as sp

from codegen.leg import Y0, Z0, LegCoordinates, algebraic, ell, link_rotation, s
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


@cache
def link_dynamics(telescopic: bool) -> sp.Matrix:
    """``H(Q, Qd, Qdd)`` of eq. 6.6 in algebraic form, linear in ``(m, I_xx, I_yy, I_zz)``."""
    coords = LegCoordinates(telescopic)
    inertia = inertia_matrix(coords)
    coriolis = christoffel_coriolis(inertia, coords)
    grav = gravity_vector(coords)
    h = inertia * sp.Matrix(coords.qdd) + coriolis + grav
    return h.applyfunc(lambda e: sp.collect(algebraic(sp.expand(e)), BODY_SYMBOLS))
