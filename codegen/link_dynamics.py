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

The barycentric model (``barycentric_link_dynamics``) makes no symmetry assumption: each rigid
body of the link has the ten standard parameters (mass ``m``, first moments ``m·c`` and the
inertia tensor ``I_O`` about its frame's origin, both in the link frame) and

    M = m·Jo^T·Jo - Jo^T·hat(R·h)·Jw + Jw^T·hat(R·h)·Jo + Jw^T·R·I_O·R^T·Jw,
    V = g·(m·z_O + (R·h)_z)

with ``Jo`` the Jacobian of the frame origin ``O``. A stiff link is one body with its origin at
the carriage joint; a telescopic link is two, the tube (origin at the carriage joint) and the
rod sliding in it (origin at the platform joint), both turning with the link frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import sympy as sp

from codegen.leg import Y0, Z0, LegCoordinates, algebraic, cphi, ell, link_rotation, s, ux, uy, uz
from codegen.rotations import hat, vee

mass, Ixx, Iyy, Izz, gravity = sp.symbols("m I_xx I_yy I_zz g", real=True)
BODY_SYMBOLS = (mass, Ixx, Iyy, Izz)
BARYCENTRIC_FIELDS = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")
"""The ten standard parameters of a rigid body: mass (kg), first moments m·c (kg·m) and the
inertia tensor about the body frame's origin (kg·m^2), in the body frame."""


def centre_of_mass() -> sp.Matrix:
    """Centre of mass of the link in the world frame: half its length along its axis."""
    return sp.Matrix([s, Y0, Z0]) + (ell / 2) * link_rotation() * sp.Matrix([0, 0, 1])


def angular_velocity_jacobian(coords: LegCoordinates) -> sp.Matrix:
    """``Jw`` with ``w = Jw·Qd`` (world frame), from ``hat(w) = Rd·R^T``."""
    rotation = link_rotation()
    return sp.Matrix.hstack(*[vee(sp.simplify(rotation.diff(v) * rotation.T)) for v in coords.q])


def inertia_matrix(coords: LegCoordinates) -> sp.Matrix:
    """``M(Q)`` of eq. 6.7 (trigonometric form)."""
    rotation = link_rotation()
    jv = centre_of_mass().jacobian(coords.q)
    jw = angular_velocity_jacobian(coords)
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
    parameters: tuple[sp.Symbol, ...] = BODY_SYMBOLS
    """The body parameters ``h`` is linear in."""


NORMALIZE_ORDER = (Ixx, Iyy, Izz, mass)
"""A combination is scaled so that its first parameter in this order has coefficient 1."""


def _split_combination(coefficient: sp.Expr, order: tuple[sp.Symbol, ...]) -> tuple[sp.Expr, sp.Expr]:
    """``coefficient = scale · combination`` with the combination normalized."""
    linear = sp.expand(coefficient)
    lead = next(p for p in order if linear.coeff(p) != 0)
    scale = linear.coeff(lead)
    return scale, sp.expand(linear / scale)


def by_kinematic_monomials(
    h: sp.Matrix,
    coords: LegCoordinates,
    parameters: tuple[sp.Symbol, ...] = BODY_SYMBOLS,
    order: tuple[sp.Symbol, ...] = NORMALIZE_ORDER,
    prefix: str = "K",
) -> LinkDynamics:
    """Rewrite each component of ``h`` (linear in ``parameters``) by kinematic monomials with
    shared parameter combinations (symbols ``prefix0``, ``prefix1``, ..., each normalized on
    its first parameter in ``order``)."""
    inverse_cphi = sp.Symbol("inverse_cphi", positive=True)
    variables = [ux, uy, uz, cphi, inverse_cphi, *coords.qd, *coords.qdd]
    if coords.telescopic:
        variables.append(ell)
    combinations: dict[sp.Expr, sp.Symbol] = {}
    rows = []
    for component in h:
        expanded = sp.expand(component).replace(
            lambda e: e.is_Pow and e.base == cphi and e.exp.is_negative, lambda e: inverse_cphi ** (-e.exp)
        )
        expanded = sp.expand(expanded)
        terms = []
        for monomial, coefficient in sp.Poly(expanded, *variables).terms():
            scale, combination = _split_combination(coefficient, order)
            if combination not in combinations:
                combinations[combination] = sp.Symbol(f"{prefix}{len(combinations)}", real=True)
            product = sp.Mul(*[v**k for v, k in zip(variables, monomial)])
            terms.append(scale * combinations[combination] * product)
        rows.append(sp.Add(*terms).xreplace({inverse_cphi: 1 / cphi}))
    return LinkDynamics(sp.Matrix(rows), {k: c for c, k in combinations.items()}, tuple(parameters))


@cache
def link_dynamics(telescopic: bool) -> LinkDynamics:
    """``H(Q, Qd, Qdd)`` of eq. 6.6 in algebraic form, linear in ``(m, I_xx, I_yy, I_zz)``."""
    coords = LegCoordinates(telescopic)
    inertia = inertia_matrix(coords)
    coriolis = christoffel_coriolis(inertia, coords)
    grav = gravity_vector(coords)
    h = inertia * sp.Matrix(coords.qdd) + coriolis + grav
    return by_kinematic_monomials(h.applyfunc(lambda e: algebraic(sp.expand(e))), coords)


def barycentric_symbols(body: str) -> tuple[sp.Symbol, ...]:
    """The ten standard parameters of leg-local body ``body`` (``BARYCENTRIC_FIELDS`` order)."""
    return tuple(sp.Symbol(f"{body}_{name}", real=True) for name in BARYCENTRIC_FIELDS)


def link_bodies(telescopic: bool) -> tuple[str, ...]:
    """The rigid bodies of a link: ``link`` (stiff), or ``tube`` and ``rod`` (telescopic)."""
    return ("tube", "rod") if telescopic else ("link",)


def rigid_body_terms(origin: sp.Matrix, coords: LegCoordinates, body: str) -> tuple[sp.Matrix, sp.Expr]:
    """(``M(Q)``, ``V(Q)``) of a body with frame origin ``origin(Q)`` turning with the link frame."""
    m, *rest = barycentric_symbols(body)
    h = sp.Matrix(rest[:3])
    xx, xy, xz, yy, yz, zz = rest[3:]
    inertia = sp.Matrix([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    rotation = link_rotation()
    jo = origin.jacobian(coords.q)
    jw = angular_velocity_jacobian(coords)
    moment = hat(rotation * h)
    matrix = m * jo.T * jo - jo.T * moment * jw + jw.T * moment * jo + jw.T * rotation * inertia * rotation.T * jw
    potential = gravity * (m * origin[2] + (rotation * h)[2])
    return matrix.applyfunc(sp.expand), potential


@cache
def barycentric_link_dynamics(telescopic: bool) -> LinkDynamics:
    """``H(Q, Qd, Qdd)`` of eq. 6.6 for the link's rigid bodies in the barycentric parameters
    (``link_bodies``), in algebraic form: linear in ``barycentric_symbols`` of each body."""
    coords = LegCoordinates(telescopic)
    carriage_joint = sp.Matrix([s, Y0, Z0])
    origins = {"link": carriage_joint, "tube": carriage_joint}
    origins["rod"] = carriage_joint + ell * link_rotation() * sp.Matrix([0, 0, 1])
    inertia = sp.zeros(len(coords.q))
    potential = sp.S.Zero
    for body in link_bodies(telescopic):
        matrix, v = rigid_body_terms(origins[body], coords, body)
        inertia += matrix
        potential += v
    coriolis = christoffel_coriolis(inertia, coords)
    grav = sp.Matrix([potential.diff(v) for v in coords.q])
    h = inertia * sp.Matrix(coords.qdd) + coriolis + grav
    order = tuple(p for body in link_bodies(telescopic) for p in barycentric_symbols(body))
    h = h.applyfunc(lambda e: algebraic(sp.expand(e)))
    return by_kinematic_monomials(h, coords, parameters=order, order=order, prefix="Kb")
