"""Link dynamics in the machine, and the assembly of the inverse dynamics by eq. 6.1.

    Gamma = Jr^T·[Fp + sum_k (dp_k/dx)^T·J'_k^-T·H_k]                        (eq. 6.1)

``H_k`` is link k's generalized force in its own joint variables (``codegen.link_dynamics``),
``f_k = J'_k^-T·H_k`` the force the link needs at its platform joint (stage ``leg_forces``),
``Fp`` the platform wrench mapped to the task coordinates, and ``Jr = dx/dq``.

The sum is formed in the extended coordinates ``xi = (x, rY)`` with rY held independent (the
thesis's 5-DOF formulation, eq. 5.14), then projected exactly through rY's dependence:
``F_x = F_xi[x] + drY/dx · F_xi[rY]``. Links whose leg kinematics are identical node for node
(a pair translated along Y, in the 3-DOF machine) form one group: ``H`` is linear in the body
parameters, so the group's ``H`` is that of one link with the members' parameters summed.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen import leg as leg_model
from codegen import link_dynamics as ld
from codegen.graph import Tangent
from codegen.jacobians import leg_substitution
from codegen.kinematics import LegState
from codegen.model import MachineModel
from codegen.rates import LegMotion


@dataclass
class LegGroup:
    """Links with identical leg kinematics: one ``H``, one leg force, one projection."""

    name: str
    legs: list[LegState]
    motion: LegMotion
    inverse_leg_jacobian: sp.Matrix
    point_jacobian: sp.Matrix


def leg_groups(
    legs: list[LegState], motions: dict[str, LegMotion], inverse_leg_jacobians: dict, point_jacobians: dict
) -> list[LegGroup]:
    """Group links whose unit vectors, rates, accelerations and Jacobians are the same nodes."""
    groups: dict[tuple, LegGroup] = {}
    for leg in legs:
        name = leg.link.name
        motion = motions[name]
        key = (
            tuple(leg.unit),
            leg.cphi,
            leg.length,
            tuple(motion.rates),
            tuple(motion.accelerations),
            tuple(inverse_leg_jacobians[name]),
            tuple(point_jacobians[name]),
        )
        if key in groups:
            groups[key].legs.append(leg)
            groups[key].name += name
        else:
            groups[key] = LegGroup(name, [leg], motion, inverse_leg_jacobians[name], point_jacobians[name])
    return list(groups.values())


def link_generalized_force(model: MachineModel, group: LegGroup) -> sp.Matrix:
    """``H`` (N for the carriage coordinate, N·m for the angles) of the group's links."""
    g = model.graph
    kin = leg_model.leg_kinematics(False)
    leg = group.legs[0]
    body = [sum(model.theta[leg.link.body_parameters[i]] for leg in group.legs) for i in range(4)]
    subs = leg_substitution(leg) | dict(zip(kin.coordinates.qd, group.motion.rates))
    subs |= dict(zip(kin.coordinates.qdd, group.motion.accelerations))
    subs |= {ld.gravity: model.geometry.gravity}
    dynamics = ld.link_dynamics(False)
    body_subs = dict(zip(ld.BODY_SYMBOLS, body)) | {leg_model.ell: leg.length}
    with g.stage("link_dynamics"):
        for symbol, combination in dynamics.combinations.items():
            subs[symbol] = g.define(f"{symbol.name}_{group.name}", combination.xreplace(body_subs))
        h = dynamics.h.xreplace(subs)
        return sp.Matrix([g.define(f"H_{group.name}_{v.name}", h[i]) for i, v in enumerate(kin.coordinates.q)])


def leg_force(model: MachineModel, group: LegGroup, h: sp.Matrix) -> sp.Matrix:
    """``f = J'^-T·H``: the force (N, world frame) the group's links need at the platform joint."""
    with model.graph.stage("leg_forces"):
        return model.graph.define_xyz(f"f_leg_{group.name}", group.inverse_leg_jacobian.T * h)


def generalized_force(
    model: MachineModel,
    partials: list[Tangent],
    leg_terms: list[tuple[sp.Matrix, sp.Matrix]],
    platform_force: sp.Matrix,
    platform_moment: sp.Matrix,
    angular_velocity_jacobian: sp.Matrix,
    ry_gradient: list,
) -> sp.Matrix:
    """``F_x`` (N, N·m) from the legs' ``(dp/dxi, f)`` and the platform wrench, via ``F_xi``."""
    g = model.graph
    tcp_jacobian = sp.Matrix.hstack(*[g.derivative_matrix(model.tcp, t) for t in partials])
    extended = tcp_jacobian.T * platform_force + angular_velocity_jacobian.T * platform_moment
    for point_jacobian, force in leg_terms:
        extended += point_jacobian.T * force
    with g.stage("assembly"):
        names = [*model.coordinate_names, "rY"]
        extended = sp.Matrix([g.define(f"F_xi_{n}", extended[i]) for i, n in enumerate(names)])
        return sp.Matrix(
            [
                g.define(f"F_{n}", extended[i] + ry_gradient[i] * extended[-1])
                for i, n in enumerate(model.coordinate_names)
            ]
        )


def actuator_forces(model: MachineModel, robot_jacobian: sp.Matrix, force: sp.Matrix) -> sp.Matrix:
    """``Gamma = Jr^T·F`` (N along +X for the carriages)."""
    g = model.graph
    gamma = robot_jacobian.T * force
    with g.stage("assembly"):
        return sp.Matrix([g.define(f"Gamma_{i + 1}", gamma[i]) for i in range(gamma.shape[0])])
