"""Jacobians (thesis ch. 5): platform points, legs and the robot.

All derivatives with respect to the task coordinates ``x`` are total: they include the
dependence of the platform rotation on ``x`` (through rY). Stage ``jacobians``.
"""

from __future__ import annotations

import sympy as sp

from codegen import leg as leg_model
from codegen.graph import Tangent
from codegen.kinematics import LegState, PlatformPose
from codegen.model import MachineModel


def leg_substitution(leg: LegState) -> dict:
    """Leg-local symbols of ``codegen.leg`` -> this leg's graph nodes (position level)."""
    return {
        leg_model.ux: leg.unit[0],
        leg_model.uy: leg.unit[1],
        leg_model.uz: leg.unit[2],
        leg_model.cphi: leg.cphi,
        leg_model.ell: leg.length,
    }


def extended_partials(model: MachineModel, pose: PlatformPose) -> list[Tangent]:
    """Partial derivatives in the extended coordinates ``xi = (x, rY)``, rY held independent
    (the thesis's eq. 5.14 with its extra rY column): ``d/dx_i`` at fixed rY, then ``d/drY``."""
    hold = {pose.ry: sp.S.Zero, pose.cos_ry: sp.S.Zero, pose.sin_ry: sp.S.Zero}
    tangents = [Tangent(f"xi_{n}", {**hold, xi: sp.S.One}, f"_p{n}") for n, xi in zip(model.coordinate_names, model.x)]
    turn = {pose.ry: sp.S.One, pose.cos_ry: -pose.sin_ry, pose.sin_ry: pose.cos_ry}
    tangents.append(Tangent("xi_rY", {**turn, **{s: sp.S.Zero for s in model.x}}, "_prY"))
    return tangents


def platform_point_jacobian(model: MachineModel, leg: LegState, partials: list[Tangent]) -> sp.Matrix:
    """``dp_k/dxi`` (3 x (dof + 1)): platform point k in the extended coordinates (eq. 5.14)."""
    g = model.graph
    name = leg.link.name
    names = [*model.coordinate_names, "rY"]
    with g.stage("jacobians"):
        columns = []
        for tangent, coordinate in zip(partials, names):
            column = [
                g.define(f"dp_{name}_{axis}_d{coordinate}", g.derivative(leg.platform_joint[i], tangent))
                for i, axis in enumerate("xyz")
            ]
            columns.append(sp.Matrix(column))
    return sp.Matrix.hstack(*columns)


def total_point_jacobian(model: MachineModel, leg: LegState, extended: sp.Matrix, ry_gradient: list) -> sp.Matrix:
    """``dp_k/dx`` (3 x dof) with rY dependent: ``dp/dx|_rY + dp/drY · drY/dx``."""
    g = model.graph
    total = extended[:, :-1] + extended[:, -1] * sp.Matrix([ry_gradient])
    with g.stage("jacobians"):
        return g.define_matrix(f"total_dp_{leg.link.name}", total)


def leg_jacobian(model: MachineModel, leg: LegState) -> sp.Matrix:
    """``J'_k = dp_k/dQ_k`` (eq. 5.7) at the leg's current state."""
    g = model.graph
    jac = leg_model.leg_kinematics(False).jacobian.xreplace(leg_substitution(leg))
    with g.stage("jacobians"):
        return g.define_matrix(f"leg_jac_{leg.link.name}", jac)


def inverse_leg_jacobian(model: MachineModel, leg: LegState) -> sp.Matrix:
    """``J'_k^-1`` (3 x 3): platform joint velocity -> (s_dot, phi_dot, theta_dot), exact."""
    g = model.graph
    inverse = leg_model.leg_kinematics(False).inverse.xreplace(leg_substitution(leg))
    with g.stage("jacobians"):
        return g.define_matrix(f"inv_leg_jac_{leg.link.name}", inverse)


def inverse_robot_jacobian(
    model: MachineModel, carriage_rows: list[tuple[sp.Matrix, sp.Matrix]], ry_gradient: list
) -> sp.Matrix:
    """``dq/dx`` (dof x dof), one row per actuator from the leg that positions it.

    A carriage's rate is the first leg variable's rate: ``q_dot = (J'^-1·pd)_0`` (ch. 5.2.1 does
    the same by differentiating eq. 4.11–4.13). ``carriage_rows`` holds, per actuator, that row
    of the inverse leg Jacobian and the leg's ``dp/dxi``; rY's dependence enters through its
    gradient.
    """
    g = model.graph
    with g.stage("jacobians"):
        rows = []
        for i, (row, extended) in enumerate(carriage_rows):
            along_xi = row * extended
            rows.append(
                [
                    g.define(f"dq{i + 1}_d{coordinate}", along_xi[j] + along_xi[-1] * ry_gradient[j])
                    for j, coordinate in enumerate(model.coordinate_names)
                ]
            )
    return sp.Matrix(rows)


def robot_jacobian(model: MachineModel, inverse_robot: sp.Matrix) -> sp.Matrix:
    """``dx/dq``, the inverse of ``dq/dx`` by its adjugate; a singular pose stops the kernel."""
    g = model.graph
    n = inverse_robot.shape[0]
    with g.stage("jacobians"):
        det = g.define(
            "det_inverse_robot_jacobian",
            inverse_robot.det(method="berkowitz") if n > 3 else inverse_robot.det(),
            guard=("nonzero", "singular pose (the robot Jacobian does not exist)"),
        )
        inv_det = g.define("inv_det_inverse_robot_jacobian", 1 / det)
        adjugate = inverse_robot.adjugate()
        entries = []
        for i in range(n):
            for j in range(n):
                entries.append(g.define(f"d{model.coordinate_names[i]}_dq{j + 1}", adjugate[i, j] * inv_det))
    return sp.Matrix(n, n, entries)
