"""The platform: angular velocity from its rotation, and its Newton–Euler wrench (eq. 6.2).

The platform rotation is ``R = Rx(rX)·Rz(rZ)·Ry(rY)``. Its angular velocity (world frame)
follows from ``hat(w) = Rd·R^T``, simplified once symbolically into ``w = W(rX, rZ)·(rX_dot,
rZ_dot, rY_dot)``. The wrench is the full Newton–Euler one about the TCP (the thesis's eq. 6.17
drops the rotational part for the 3-DOF machine; we don't):

    f = mp·a + alpha × MS + w × (w × MS) - mp·gvec
    n = I·alpha + w × (I·w) + MS × a - MS × gvec

with ``a`` the TCP acceleration, ``MS = R·(mpcx, mpcy, mpcz)`` the first moments and
``I = R·diag(Ipxx, Ipyy, Ipzz)·R^T`` the inertia about the TCP, ``gvec = (0, 0, -g)`` (in the
barycentric parameterization the inertia about the TCP is a full symmetric tensor).
Stage ``platform_wrench``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import sympy as sp

from codegen.model import MachineModel
from codegen.rotations import rot_x, rot_y, rot_z, vee

ANGLES = sp.symbols("r_X r_Z r_Y", real=True)
RATES = sp.symbols("r_X_dot r_Z_dot r_Y_dot", real=True)


@cache
def angular_velocity_map() -> sp.Matrix:
    """``W`` with ``w = W·(rX_dot, rZ_dot, rY_dot)`` for ``R = Rx(rX)·Rz(rZ)·Ry(rY)``."""
    rx, rz, ry = ANGLES
    t = sp.Symbol("t")
    angles_t = [sp.Function(f"a{i}")(t) for i in range(3)]
    rotation = rot_x(angles_t[0]) * rot_z(angles_t[1]) * rot_y(angles_t[2])
    omega = vee(sp.simplify(rotation.diff(t) * rotation.T))
    omega = omega.xreplace({a.diff(t): r for a, r in zip(angles_t, RATES)}).xreplace(dict(zip(angles_t, ANGLES)))
    return sp.Matrix([[sp.simplify(w.diff(r)) for r in RATES] for w in omega])


@dataclass
class PlatformAngles:
    """The platform angles as graph expressions: their cosines, sines and derivative operator."""

    values: tuple[sp.Expr, sp.Expr, sp.Expr]
    cosines: tuple[sp.Expr, sp.Expr, sp.Expr]
    sines: tuple[sp.Expr, sp.Expr, sp.Expr]

    def trig(self) -> dict:
        """cos/sin of the symbolic angles of ``angular_velocity_map`` -> these expressions."""
        trig = {}
        for angle, c, s in zip(ANGLES, self.cosines, self.sines):
            trig[sp.cos(angle)] = c
            trig[sp.sin(angle)] = s
        return trig

    def rotation(self) -> sp.Matrix:
        c, s = self.cosines, self.sines
        return rot_x(None, c[0], s[0]) * rot_z(None, c[1], s[1]) * rot_y(None, c[2], s[2])

    def angular_velocity(self, model: MachineModel, tangent) -> sp.Matrix:
        """``w`` along ``tangent`` (the angular velocity for the time tangent, a column of the
        angular-velocity Jacobian for a partial derivative)."""
        rates = [model.graph.derivative(a, tangent) for a in self.values]
        w = angular_velocity_map().xreplace(self.trig()) * sp.Matrix(rates)
        return w.applyfunc(sp.expand)


def platform_angular_velocity(model: MachineModel, angles: PlatformAngles) -> sp.Matrix:
    """Angular velocity of the platform (rad/s, world frame; stage ``rates``)."""
    with model.graph.stage("rates"):
        return model.graph.define_xyz("omega", angles.angular_velocity(model, model.time))


def platform_angular_acceleration(model: MachineModel, omega: sp.Matrix) -> sp.Matrix:
    """Angular acceleration of the platform (rad/s^2, world frame; stage ``accelerations``)."""
    with model.graph.stage("accelerations"):
        return model.graph.define_xyz("alpha", model.graph.derivative_matrix(omega, model.time))


@dataclass(frozen=True)
class PlatformBody:
    """The platform's inertial parameters as graph expressions: mass (kg), first moments
    ``mp·c`` (kg·m) and inertia about the TCP (kg·m^2), both in the platform frame."""

    mass: sp.Expr
    first_moments: sp.Matrix
    inertia: sp.Matrix


def named_platform(model: MachineModel) -> PlatformBody:
    """The platform of ``[inertial]``: ``mp``, ``(mpcx, mpcy, mpcz)``, ``diag(Ipxx, Ipyy, Ipzz)``."""
    th = model.theta
    moments = sp.Matrix([th["mpcx"], th["mpcy"], th["mpcz"]])
    return PlatformBody(th["mp"], moments, sp.diag(th["Ipxx"], th["Ipyy"], th["Ipzz"]))


def barycentric_platform(model: MachineModel) -> PlatformBody:
    """The platform's ten barycentric parameters (full inertia tensor about the TCP)."""
    p = {name.removeprefix("platform_"): v for name, v in model.barycentric.items() if name.startswith("platform_")}
    inertia = sp.Matrix(
        [[p["Ixx"], p["Ixy"], p["Ixz"]], [p["Ixy"], p["Iyy"], p["Iyz"]], [p["Ixz"], p["Iyz"], p["Izz"]]]
    )
    return PlatformBody(p["m"], sp.Matrix([p["mx"], p["my"], p["mz"]]), inertia)


def platform_wrench(
    model: MachineModel,
    rotation: sp.Matrix,
    omega: sp.Matrix,
    alpha: sp.Matrix,
    body: PlatformBody | None = None,
    tag: str = "",
) -> tuple[sp.Matrix, sp.Matrix]:
    """Newton–Euler force (N) and moment about the TCP (N·m), world frame, for the motion of
    the platform with rotation ``rotation`` (platform -> world); ``body`` defaults to the named
    parameters, ``tag`` prefixes the node names."""
    g = model.graph
    body = body if body is not None else named_platform(model)
    with g.stage("platform_wrench"):
        accel = sp.Matrix(model.xdd[:3]) - sp.Matrix([0, 0, -model.geometry.gravity])  # a - gvec
        first_moment = g.define_xyz(f"{tag}MS", rotation * body.first_moments)
        # inertia about the TCP, applied in the platform frame: I·v = R·Ip·R^T·v
        inertia_body = body.inertia
        omega_body = g.define_xyz("omega_body", rotation.T * omega)
        alpha_body = g.define_xyz("alpha_body", rotation.T * alpha)
        momentum_rate = g.define_xyz(
            f"{tag}momentum_rate_body", inertia_body * alpha_body + omega_body.cross(inertia_body * omega_body)
        )
        force = body.mass * accel + alpha.cross(first_moment) + omega.cross(omega.cross(first_moment))
        moment = rotation * momentum_rate + first_moment.cross(accel)
        force = g.define_xyz(f"{tag}f_platform", force)
        moment = g.define_xyz(f"{tag}n_platform", moment)
    return force, moment
