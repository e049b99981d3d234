"""Inverse kinematics: platform rotation, actuator positions, link vectors, passive angles.

Stages ``inverse_kinematics`` and ``passive_joint_angles`` (thesis ch. 4.3 and Appendix A,
re-derived). Link k runs from its carriage joint ``a_k = (q[track], Y_k, Z_k)`` to its platform
joint ``p_k = TCP + R·b_k``; each carriage sits ahead of its platform joints in +X, so an
actuator position is ``q = p_x + sqrt(L^2 - (p_y - Y)^2 - (p_z - Z)^2)`` (the + root).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen.geometry import Link
from codegen.model import MachineModel
from codegen.rotations import rot_y


@dataclass
class PlatformPose:
    """Platform pose: TCP position (m), rotation platform -> world, the dependent angle rY (rad)
    and the nodes holding its cosine and sine."""

    position: sp.Matrix
    rotation: sp.Matrix
    ry: sp.Expr
    cos_ry: sp.Expr
    sin_ry: sp.Expr


@dataclass
class LegState:
    """Position-level state of one leg (all world frame, m): platform joint ``p``, the
    carriage position ``q`` of its track, the link vector ``d = p - a`` and unit vector ``u``,
    and ``cphi = cos(phi) = sqrt(u_y^2 + u_z^2)``."""

    link: Link
    platform_joint: sp.Matrix
    carriage: sp.Expr
    vector: sp.Matrix
    unit: sp.Matrix
    cphi: sp.Expr
    length: sp.Expr


def platform_point(pose: PlatformPose, link: Link) -> sp.Matrix:
    """``p_k = TCP + R·b_k`` as an expression (eq. 5.3)."""
    return pose.position + pose.rotation * sp.Matrix(link.platform)


def closed_form_rotation(model: MachineModel) -> tuple[PlatformPose, sp.Expr]:
    """rY and q3 of the 3-DOF machine in closed form (ch. 4.3.1, re-derived).

    C and E share the carriage joint ``a = (q3, Y3, Z3)`` and sit at ``(±e, yM, hM)`` on the
    platform, so ``a`` lies in the plane bisecting C–E, at distance ``sqrt(L3^2 - e^2)`` from
    their midpoint M. With ``R = Ry(rY)`` that plane's condition reads ``(a - TCP)_xz =
    mu·(sin rY, cos rY)``, and the distance gives ``mu = hM - sqrt(L3^2 - e^2 - (Y3 - Y - yM)^2)``
    (the root with rY in [-pi/2, 0] and the carriage ahead in +X). Hence
    ``cos rY = (Z3 - Z)/mu``, ``sin rY = -sqrt(1 - cos^2 rY)`` and ``q3 = X + mu·sin rY``.

    Returns the pose and q3. The nodes ``c_rY``, ``s_rY`` carry the derivative rules of a
    cosine and sine of rY, and rY's rate is that of the closed form: ``rY_dot = -d(cos rY)/dt / sin rY``.
    """
    g = model.graph
    c_link = model.geometry.links["C"]
    half_width, y_mid, h_mid = c_link.platform
    track_y, track_z = c_link.carriage
    X, Y, Z = model.x[:3]
    with g.stage("inverse_kinematics"):
        reach = g.define(
            "ry_reach_arg",
            c_link.length**2 - half_width**2 - (track_y - Y - y_mid) ** 2,
            guard=("nonnegative", "links C/E cannot reach track 3 (negative square-root argument)"),
        )
        root = g.define("ry_reach", sp.sqrt(reach))
        mu = g.define(
            "ry_mu",
            h_mid - root,
            guard=("negative", "links C/E: no solution with rY in [-pi/2, 0] and the carriage ahead in +X"),
        )
        cos_value = (track_z - Z) / mu
        c_ry = g.define(
            "c_rY",
            cos_value,
            rule=lambda d: -s_ry * d(ry),
            guard=("nonnegative", "platform rotation rY below -pi/2 (cos rY < 0)"),
        )
        sin_arg = g.define(
            "s_rY_arg", 1 - c_ry**2, guard=("positive", "platform rotation out of range (|cos rY| >= 1)")
        )
        s_ry = g.define("s_rY", -sp.sqrt(sin_arg), rule=lambda d: c_ry * d(ry))
        ry = g.define("rY", sp.atan2(s_ry, c_ry), rule=lambda d: -d(cos_value) / s_ry)
        q3 = g.define("q3", X + mu * s_ry)
    pose = PlatformPose(position=model.tcp, rotation=rot_y(None, c_ry, s_ry), ry=ry, cos_ry=c_ry, sin_ry=s_ry)
    return pose, q3


def track_position(model: MachineModel, pose: PlatformPose, link: Link) -> sp.Expr:
    """``q[track]`` from one stiff link of the track (eq. 4.11–4.13, the + root)."""
    g = model.graph
    p = platform_point(pose, link)
    with g.stage("inverse_kinematics"):
        reach = g.define(
            f"reach_arg_{link.name}",
            link.length**2 - (p[1] - link.carriage[0]) ** 2 - (p[2] - link.carriage[1]) ** 2,
            guard=("nonnegative", f"link {link.name} cannot reach track {link.track} (negative square-root argument)"),
        )
        root = g.define(f"reach_{link.name}", sp.sqrt(reach))
        return g.define(f"q{link.track}", p[0] + root)


def leg_state(model: MachineModel, pose: PlatformPose, link: Link, carriage: sp.Expr) -> LegState:
    """Link vector, unit vector and ``cos phi`` of ``link`` with its carriage at ``carriage``."""
    g = model.graph
    p = platform_point(pose, link)
    a = sp.Matrix([carriage, link.carriage[0], link.carriage[1]])
    name = link.name
    with g.stage("inverse_kinematics"):
        d = p - a
        d_x = g.define(
            f"d_{name}_x",
            d[0],
            guard=("negative", f"link {name}: its carriage must be ahead of its platform joint in +X"),
        )
        vector = sp.Matrix([d_x, g.define(f"d_{name}_y", d[1]), g.define(f"d_{name}_z", d[2])])
        unit = g.define_xyz(f"u_{name}", vector / link.length)
        cphi = g.define(
            f"cphi_{name}",
            sp.sqrt(unit[1] ** 2 + unit[2] ** 2),
            guard=("positive", f"link {name} is parallel to its track (singular leg)"),
        )
    return LegState(
        link=link, platform_joint=p, carriage=carriage, vector=vector, unit=unit, cphi=cphi, length=link.length
    )


def passive_joint_angles(model: MachineModel, leg: LegState) -> tuple[sp.Expr, sp.Expr]:
    """(phi, theta) of ``R_k = Rx(theta)·Ry(phi)`` (Appendix A, re-derived): ``phi = asin(u_x)``
    in (-pi/2, pi/2), computed as ``atan2(u_x, cphi)``; ``theta = atan2(-u_y, u_z)``."""
    g = model.graph
    u = leg.unit
    with g.stage("passive_joint_angles"):
        phi = g.define(f"phi_{leg.link.name}", sp.atan2(u[0], leg.cphi))
        theta = g.define(f"theta_{leg.link.name}", sp.atan2(-u[1], u[2]))
    return phi, theta
