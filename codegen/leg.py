"""Kinematics of one leg disconnected from the platform (thesis ch. 5.2.3 and 5.3.3).

A leg is a carriage on its track plus a link hanging from it by a 2-DOF joint. Its joint
variables are ``Q = (s, phi, theta)`` for a link of fixed length and ``Q = (s, phi, theta,
ell)`` for a telescopic link: ``s`` the carriage position along X (m), ``phi`` and
``theta`` the passive joint angles (rad) and ``ell`` the link length (m). The link frame has
z along the link, carriage joint -> platform joint, and orientation ``R = Rx(theta)·Ry(phi)``
(eq. 5.6), so the link's unit vector is

    u = R e_z = (sin phi, -sin theta cos phi, cos theta cos phi)

and the platform joint is ``p = (s, Y0, Z0) + ell·u``.

Everything here is derived in leg-local symbols with trigonometry, then turned into algebra:
a link's angles enter only through ``u`` and ``cphi = cos phi = sqrt(u_y^2 + u_z^2) > 0``
(``sin theta = -u_y/cphi``, ``cos theta = u_z/cphi``), which is what the generated kernels
compute. The results are the leg Jacobian ``J' = dp/dQ``, its exact inverse (for a
telescopic leg: the inverse of its columns phi, theta, ell, the carriage rate being fixed by
the stiff leg on the same carriage, so no pseudo-inverse), and the leg's velocity product
``dJ'/dt · Qd`` that turns rates into accelerations.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import sympy as sp

from codegen.rotations import rot_x, rot_y

s, phi, theta, ell = sp.symbols("s phi theta ell", real=True)
Y0, Z0 = sp.symbols("Y0 Z0", real=True)
ux, uy, uz = sp.symbols("u_x u_y u_z", real=True)
cphi = sp.Symbol("cphi", positive=True)

ALGEBRAIC = {
    sp.sin(phi): ux,
    sp.cos(phi): cphi,
    sp.sin(theta): -uy / cphi,
    sp.cos(theta): uz / cphi,
}
"""Trigonometric functions of the joint angles in terms of the unit vector (phi in (-pi/2, pi/2))."""


def algebraic(expr: sp.Expr) -> sp.Expr:
    """``expr`` (in sin/cos of phi, theta) rewritten in ``u_x, u_y, u_z, cphi``."""
    expr = sp.expand_trig(sp.sympify(expr).replace(sp.tan, lambda a: sp.sin(a) / sp.cos(a)))
    expr = expr.xreplace(ALGEBRAIC)
    if expr.has(phi) or expr.has(theta):
        raise ValueError(f"joint angles left after the algebraic substitution: {expr}")
    return sp.together(expr) if expr.is_Add else expr


def link_rotation() -> sp.Matrix:
    """Orientation of the link frame in the world frame, ``Rx(theta)·Ry(phi)``."""
    return rot_x(theta) * rot_y(phi)


@dataclass(frozen=True)
class LegCoordinates:
    """Leg-local joint variables and their rates for a fixed-length or a telescopic leg."""

    telescopic: bool

    @property
    def q(self) -> tuple[sp.Symbol, ...]:
        return (s, phi, theta, ell) if self.telescopic else (s, phi, theta)

    @property
    def qd(self) -> tuple[sp.Symbol, ...]:
        return tuple(sp.Symbol(f"{v.name}_dot", real=True) for v in self.q)

    @property
    def qdd(self) -> tuple[sp.Symbol, ...]:
        return tuple(sp.Symbol(f"{v.name}_ddot", real=True) for v in self.q)


@dataclass(frozen=True)
class LegKinematics:
    """A leg's Jacobians in algebraic form (leg-local symbols, ``ell`` the current length).

    ``inverse`` maps the platform joint velocity ``pd`` (minus ``s_dot·e_x`` for a telescopic
    leg) to the rates of the leg variables it determines: ``(s, phi, theta)`` for a
    fixed-length leg, ``(phi, theta, ell)`` for a telescopic one. ``velocity_product`` is
    ``dJ'/dt · Qd`` in the leg-local rates.
    """

    coordinates: LegCoordinates
    jacobian: sp.Matrix
    inverse: sp.Matrix
    velocity_product: sp.Matrix


@cache
def leg_kinematics(telescopic: bool) -> LegKinematics:
    """Derive the leg Jacobian ``J' = dp/dQ`` (eq. 5.7), its exact inverse and ``dJ'/dt·Qd``."""
    coords = LegCoordinates(telescopic)
    u = link_rotation() * sp.Matrix([0, 0, 1])
    p = sp.Matrix([s, Y0, Z0]) + ell * u
    jacobian = p.jacobian(coords.q)
    solved = jacobian[:, 1:] if telescopic else jacobian
    inverse = sp.simplify(solved.inv())
    qd = sp.Matrix(coords.qd)
    velocity = jacobian * qd
    velocity_product = sp.Matrix(
        [sum(velocity[i].diff(v) * vd for v, vd in zip(coords.q, coords.qd)) for i in range(3)]
    )
    return LegKinematics(
        coordinates=coords,
        jacobian=jacobian.applyfunc(algebraic),
        inverse=inverse.applyfunc(algebraic),
        velocity_product=velocity_product.applyfunc(
            lambda e: sp.collect(sp.expand(algebraic(sp.expand(e))), [uy, uz, ux], sp.factor_terms)
        ),
    )
