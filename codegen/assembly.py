"""Link dynamics in the machine, and the assembly of the inverse dynamics by eq. 6.1.

    Gamma = Jr^T·[Fp + sum_k (dp_k/dx)^T·J'_k^-T·H_k]                        (eq. 6.1)

``H_k`` is link k's generalized force in its own joint variables (``codegen.link_dynamics``),
``J'_k^-T·H_k`` the force the link needs at its platform joint (stage ``leg_forces``), ``Fp``
the platform wrench mapped to the task coordinates, and ``Jr = dx/dq``. Links whose leg
kinematics are identical node for node (a pair translated along Y, on the 3-DOF machine) share
one leg force: their ``H`` are summed first.
"""

from __future__ import annotations

import sympy as sp

from codegen import leg as leg_model
from codegen import link_dynamics as ld
from codegen.jacobians import leg_substitution
from codegen.kinematics import LegState
from codegen.model import MachineModel
from codegen.rates import LegMotion


def link_generalized_force(model: MachineModel, leg: LegState, motion: LegMotion) -> sp.Matrix:
    """``H_k`` (N for the carriage coordinate, N·m for the angles) of ``leg``'s link."""
    g = model.graph
    kin = leg_model.leg_kinematics(False)
    link = leg.link
    mass, ixx, iyy, izz = (model.theta[n] for n in link.body_parameters)
    subs = leg_substitution(leg) | dict(zip(kin.coordinates.qd, motion.rates))
    subs |= dict(zip(kin.coordinates.qdd, motion.accelerations))
    subs |= {ld.mass: mass, ld.Ixx: ixx, ld.Iyy: iyy, ld.Izz: izz, ld.gravity: model.geometry.gravity}
    h = ld.link_dynamics(False).xreplace(subs)
    with g.stage("link_dynamics"):
        return sp.Matrix([g.define(f"H_{link.name}_{v.name}", h[i]) for i, v in enumerate(kin.coordinates.q)])


def leg_forces(
    model: MachineModel,
    legs: list[LegState],
    link_forces: dict[str, sp.Matrix],
    inverse_leg_jacobians: dict[str, sp.Matrix],
    point_jacobians: dict[str, sp.Matrix],
) -> list[tuple[sp.Matrix, sp.Matrix]]:
    """``(dp_k/dx, J'_k^-T·H_k)`` per group of links with identical leg kinematics."""
    g = model.graph
    groups: dict[tuple, list[LegState]] = {}
    for leg in legs:
        key = (tuple(inverse_leg_jacobians[leg.link.name]), tuple(point_jacobians[leg.link.name]))
        groups.setdefault(key, []).append(leg)
    result = []
    with g.stage("leg_forces"):
        for members in groups.values():
            first = members[0].link.name
            h = sum((link_forces[leg.link.name] for leg in members), sp.zeros(3, 1))
            force = g.define_xyz(
                f"f_leg_{''.join(leg.link.name for leg in members)}", inverse_leg_jacobians[first].T * h
            )
            result.append((point_jacobians[first], force))
    return result


def generalized_force(
    model: MachineModel,
    leg_terms: list[tuple[sp.Matrix, sp.Matrix]],
    platform_force: sp.Matrix,
    platform_moment: sp.Matrix,
    angular_velocity_jacobian: sp.Matrix,
) -> sp.Matrix:
    """``F = Fp + sum_k (dp_k/dx)^T·f_k`` in the task coordinates (N, N·m)."""
    g = model.graph
    tcp_jacobian = sp.Matrix.hstack(*[model.graph.derivative_matrix(model.tcp, t) for t in model.partials])
    total = tcp_jacobian.T * platform_force + angular_velocity_jacobian.T * platform_moment
    for point_jacobian, force in leg_terms:
        total += point_jacobian.T * force
    with g.stage("assembly"):
        return sp.Matrix([g.define(f"F_{n}", total[i]) for i, n in enumerate(model.coordinate_names)])


def actuator_forces(model: MachineModel, robot_jacobian: sp.Matrix, force: sp.Matrix) -> sp.Matrix:
    """``Gamma = Jr^T·F`` (N along +X for the carriages)."""
    g = model.graph
    gamma = robot_jacobian.T * force
    with g.stage("assembly"):
        return sp.Matrix([g.define(f"Gamma_{i + 1}", gamma[i]) for i in range(gamma.shape[0])])
