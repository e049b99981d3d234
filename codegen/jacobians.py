"""Jacobians (thesis ch. 5): platform points, legs and the robot.

All derivatives with respect to the task coordinates ``x`` are total: they include the
dependence of the platform rotation on ``x`` (through rY). Stage ``jacobians``.
"""

from __future__ import annotations

import sympy as sp

from codegen import leg as leg_model
from codegen.kinematics import LegState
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


def platform_point_jacobian(model: MachineModel, leg: LegState) -> sp.Matrix:
    """``dp_k/dx`` (3 x dof, eq. 5.3): columns are the partial derivatives of ``p_k``."""
    g = model.graph
    name = leg.link.name
    with g.stage("jacobians"):
        columns = []
        for tangent, coordinate in zip(model.partials, model.coordinate_names):
            column = [
                g.define(f"dp_{name}_{axis}_d{coordinate}", g.derivative(leg.platform_joint[i], tangent))
                for i, axis in enumerate("xyz")
            ]
            columns.append(sp.Matrix(column))
    return sp.Matrix.hstack(*columns)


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


def inverse_robot_jacobian(model: MachineModel, q: sp.Matrix) -> sp.Matrix:
    """``dq/dx`` (dof x dof): the derivatives of the inverse kinematics (ch. 5.2.1)."""
    g = model.graph
    with g.stage("jacobians"):
        rows = []
        for i, qi in enumerate(q):
            rows.append(
                [
                    g.define(f"dq{i + 1}_d{coordinate}", g.derivative(qi, tangent))
                    for tangent, coordinate in zip(model.partials, model.coordinate_names)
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
