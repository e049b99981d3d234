"""Jacobians (thesis ch. 5): platform points, legs and the robot.

All derivatives with respect to the task coordinates ``x`` are total: they include the
dependence of the platform rotation on ``x`` (through rY). Stage ``jacobians``.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen import leg as leg_model
from codegen.graph import Tangent
from codegen.kinematics import LegState, PlatformPose
from codegen.linear_solve import LUFactors, lu_factor, lu_solve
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
    tangents = [
        Tangent(f"xi_{n}", {**pose.hold_ry, xi: sp.S.One}, f"_p{n}") for n, xi in zip(model.coordinate_names, model.x)
    ]
    turn = {**pose.turn_ry, **{xi: sp.S.Zero for xi in model.x}}
    tangents.append(Tangent("xi_rY", turn, "_prY"))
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
    """``J'_k = dp_k/dQ_k`` (eq. 5.7; 3 x 4 with the length column for a telescopic leg)."""
    g = model.graph
    jac = leg_model.leg_kinematics(leg.telescopic).jacobian.xreplace(leg_substitution(leg))
    with g.stage("jacobians"):
        return g.define_matrix(f"leg_jac_{leg.link.name}", jac)


def inverse_leg_jacobian(model: MachineModel, leg: LegState) -> sp.Matrix:
    """The exact inverse leg Jacobian (3 x 3): platform joint velocity -> (s_dot, phi_dot,
    theta_dot) for a fixed-length leg; for a telescopic leg, the velocity relative to its
    carriage, ``pd - s_dot·e_x`` -> (phi_dot, theta_dot, ell_dot) (its carriage rate is set by
    the stiff leg on the same carriage)."""
    g = model.graph
    inverse = leg_model.leg_kinematics(leg.telescopic).inverse.xreplace(leg_substitution(leg))
    with g.stage("jacobians"):
        return g.define_matrix(f"inv_leg_jac_{leg.link.name}", inverse)


@dataclass(frozen=True)
class PlatformTwists:
    """Per extended coordinate ``xi_j``: the TCP velocity ``v_j`` and platform angular velocity
    ``w_j`` it causes (world frame). A platform point's partial is ``v_j + w_j × r_k``, so a
    covector ``c`` applied to it is ``c·v_j + (r_k × c)·w_j``: no point Jacobian is formed."""

    linear: list[sp.Matrix]
    angular: list[sp.Matrix]

    def apply(self, covector: sp.Matrix, offset: sp.Matrix) -> sp.Matrix:
        """``c·dp/dxi`` (1 x (dof + 1)) for the platform point at ``offset`` from the TCP."""
        c = sp.Matrix(covector).reshape(3, 1)
        moment = offset.cross(c)
        return sp.Matrix([[c.dot(v) + moment.dot(w) for v, w in zip(self.linear, self.angular)]])


def platform_twists(model: MachineModel, partials: list[Tangent], angles) -> PlatformTwists:
    """The twists of the extended coordinates (``partials`` of ``extended_partials``)."""
    g = model.graph
    with g.stage("jacobians"):
        linear = [g.derivative_matrix(model.tcp, t) for t in partials]
        angular = [
            g.define_xyz(f"axis_{name}", angles.angular_velocity(model, t))
            for name, t in zip([*model.coordinate_names, "rY"], partials)
        ]
    return PlatformTwists(linear, angular)


def carriage_rate_row(inverse_leg_jacobian: sp.Matrix, twists: PlatformTwists, leg: LegState) -> sp.Matrix:
    """``ds/dxi`` (1 x (dof + 1)) of the carriage positioned by a fixed-length leg: a carriage
    rate is the leg's first variable's rate, ``s_dot = (J'^-1·pd)_0`` (ch. 5.2.1 gets the same by
    differentiating eq. 4.11–4.13)."""
    return twists.apply(inverse_leg_jacobian[0, :], leg.offset)


def length_rate_row(
    inverse_leg_jacobian: sp.Matrix, twists: PlatformTwists, leg: LegState, carriage_row: sp.Matrix
) -> sp.Matrix:
    """``d ell/dxi`` of a telescopic leg: ``ell_dot = (J'_red^-1·(pd - s_dot·e_x))_2``."""
    row = inverse_leg_jacobian[2, :]
    return twists.apply(row, leg.offset) - row[0] * carriage_row


def inverse_robot_jacobian(model: MachineModel, rows_along_xi: list[sp.Matrix], ry_gradient: list) -> sp.Matrix:
    """``dq/dx`` (dof x dof) from each actuator's derivative along ``xi = (x, rY)``, rY's
    dependence entering through its gradient."""
    g = model.graph
    with g.stage("jacobians"):
        rows = []
        for i, along_xi in enumerate(rows_along_xi):
            rows.append(
                [
                    g.define(f"dq{i + 1}_d{coordinate}", along_xi[j] + along_xi[-1] * ry_gradient[j])
                    for j, coordinate in enumerate(model.coordinate_names)
                ]
            )
    return sp.Matrix(rows)


def robot_factors(model: MachineModel, inverse_robot: sp.Matrix) -> LUFactors:
    """LU factors of ``(dq/dx)^T``: what ``Gamma = Jr^T·F`` and ``Jr = dx/dq`` are solved with.
    Wherever they are computed, the robot's conditioning is checked (``robot_condition``)."""
    g = model.graph
    with g.stage("jacobians"):
        factors = lu_factor(g, "robot_lu", inverse_robot.T, "singular pose (the robot Jacobian does not exist)")
    check = robot_condition(model, inverse_robot, factors)
    g.check_with(factors.upper[-1][-1], check)
    return factors


def robot_condition(model: MachineModel, inverse_robot: sp.Matrix, factors: LUFactors) -> sp.Symbol:
    """The node ``|dq/dx|_F^2·|dx/dq|_F^2``, the square of the Frobenius condition number (at least
    the square of the 2-norm one), guarded by the geometry's ``robot_condition`` limit: near a
    type-2 singularity the forces and the solves' rounding grow with it."""
    g = model.graph
    limit = model.geometry.robot_condition
    with g.stage("robot_condition"):
        inverse = robot_jacobian(model, factors)
        norm = g.define("robot_norm_squared", sum((e**2 for e in inverse_robot), sp.S.Zero))
        inverse_norm = g.define("robot_inverse_norm_squared", sum((e**2 for e in inverse), sp.S.Zero))
        return g.define(
            "robot_condition_squared",
            norm * inverse_norm,
            guard=(
                "at_most",
                f"ill-conditioned pose: the robot Jacobian's condition number exceeds {limit:g} (near a singularity, "
                "its forces would be unbounded)",
                limit**2,
            ),
        )


def robot_jacobian(model: MachineModel, factors: LUFactors) -> sp.Matrix:
    """``Jr = dx/dq``, row ``j`` (``dx_j/dq``) solved from ``(dq/dx)^T·r = e_j``."""
    n = factors.n
    with model.graph.stage("jacobians"):
        columns = [
            lu_solve(model.graph, factors, sp.eye(n)[:, j], f"d{coordinate}_dq")
            for j, coordinate in enumerate(model.coordinate_names)
        ]
    return sp.Matrix.hstack(*columns).T
