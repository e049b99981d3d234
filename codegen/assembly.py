"""Link dynamics in the machine, and the assembly of the inverse dynamics by eq. 6.1.

    Gamma = Jr^T·[Fp + sum_k (dp_k/dx)^T·J'_k^-T·H_k]                        (eq. 6.1)

``H_k`` is link k's generalized force in its own joint variables (``codegen.link_dynamics``),
``f_k = J'_k^-T·H_k`` the force the link needs at its platform joint (stage ``leg_forces``),
``Fp`` the platform wrench mapped to the task coordinates, and ``Jr = dx/dq``. Each actuator
then adds the force on its own moving mass, ``ma_i·qdd_i`` (stage ``actuator_inertia``; the thesis
leaves carriages out).

The sum is formed in the extended coordinates ``xi = (x, rY)`` with rY held independent (the
thesis's 5-DOF formulation, eq. 5.14), then projected exactly through rY's dependence:
``F_x = F_xi[x] + drY/dx · F_xi[rY]``. Links whose leg kinematics are identical node for node
(a pair translated along Y, in the 3-DOF machine) form one group: ``H`` is linear in the body
parameters, so the group's ``H`` is that of one link with the members' parameters summed.

The same assembly runs once per parameterization of the bodies (``LinkParameters``): the named
parameters of ``[inertial]`` and the barycentric ones, whose nodes carry the prefix ``bary_``.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen import barycentric
from codegen import leg as leg_model
from codegen import link_dynamics as ld
from codegen.jacobians import PlatformTwists, leg_substitution
from codegen.kinematics import LegState
from codegen.linear_solve import LUFactors, lu_solve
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
            leg.telescopic,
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


@dataclass(frozen=True)
class LinkParameters:
    """A parameterization of the links: its leg-local dynamics, and the graph leaves a link's
    leg-local body parameters stand for. ``tag`` prefixes its node names."""

    tag: str
    barycentric: bool

    def dynamics(self, telescopic: bool) -> ld.LinkDynamics:
        return ld.barycentric_link_dynamics(telescopic) if self.barycentric else ld.link_dynamics(telescopic)

    def leaves(self, model: MachineModel, leg: LegState) -> list[sp.Expr]:
        """Leaves of ``leg``'s body parameters, in the order of ``dynamics(...).parameters``."""
        if not self.barycentric:
            return [model.theta[name] for name in leg.link.body_parameters]
        return [
            model.barycentric[f"{barycentric.link_body(leg.link.name, role)}_{field}"]
            for role in ld.link_bodies(leg.telescopic)
            for field in ld.BARYCENTRIC_FIELDS
        ]


NAMED = LinkParameters("", barycentric=False)
BARYCENTRIC = LinkParameters("bary_", barycentric=True)


def link_generalized_force(model: MachineModel, group: LegGroup, parameters: LinkParameters = NAMED) -> sp.Matrix:
    """``H`` (N for the carriage and length coordinates, N·m for the angles) of the group's links."""
    g = model.graph
    leg = group.legs[0]
    kin = leg_model.leg_kinematics(leg.telescopic)
    dynamics = parameters.dynamics(leg.telescopic)
    members = [parameters.leaves(model, member) for member in group.legs]
    body = [sum(values[i] for values in members) for i in range(len(dynamics.parameters))]
    subs = leg_substitution(leg) | dict(zip(kin.coordinates.qd, group.motion.rates))
    subs |= dict(zip(kin.coordinates.qdd, group.motion.accelerations))
    subs |= {ld.gravity: model.geometry.gravity}
    body_subs = dict(zip(dynamics.parameters, body)) | {leg_model.ell: leg.length}
    tag = parameters.tag
    with g.stage("link_dynamics"):
        for symbol, combination in dynamics.combinations.items():
            subs[symbol] = g.define(f"{tag}{symbol.name}_{group.name}", combination.xreplace(body_subs))
        h = dynamics.h.xreplace(subs)
        return sp.Matrix([g.define(f"{tag}H_{group.name}_{v.name}", h[i]) for i, v in enumerate(kin.coordinates.q)])


def leg_terms(
    model: MachineModel, groups: list[LegGroup], defining: dict[int, str], parameters: LinkParameters = NAMED
) -> list[tuple[LegState, sp.Matrix]]:
    """``(first leg, f)`` per group, ``f = J'^-T·H`` the force the links need at their platform joint
    (stage ``leg_forces``).

    A telescopic link's carriage coordinate is not its own: with ``f = J'_red^-T·H_(phi,theta,ell)``
    its virtual work is ``f·dp + (H_s - f_x)·ds``, and ``ds`` is the carriage's, positioned by
    the stiff leg ``defining[track]``: the load ``H_s - f_x`` joins that leg's ``H_s``.
    """
    g = model.graph
    forces = {id(group): link_generalized_force(model, group, parameters) for group in groups}
    tag = parameters.tag
    loads: dict[int, sp.Expr] = {}
    terms = []
    with g.stage("leg_forces"):
        for group in groups:
            if group.legs[0].telescopic:
                h = forces[id(group)]
                force = g.define_xyz(f"{tag}f_leg_{group.name}", group.inverse_leg_jacobian.T * h[1:, 0])
                track = group.legs[0].link.track
                loads[track] = loads.get(track, sp.S.Zero) + h[0] - force[0]
                terms.append((group.legs[0], force))
        for group in groups:
            if not group.legs[0].telescopic:
                h = sp.Matrix(forces[id(group)])
                for track, load in loads.items():
                    if any(leg.link.name == defining[track] for leg in group.legs):
                        h[0] += load
                force = g.define_xyz(f"{tag}f_leg_{group.name}", group.inverse_leg_jacobian.T * h)
                terms.append((group.legs[0], force))
    return terms


def generalized_force(
    model: MachineModel,
    twists: PlatformTwists,
    leg_terms: list[tuple[LegState, sp.Matrix]],
    platform_force: sp.Matrix,
    platform_moment: sp.Matrix,
    ry_gradient: list,
    tag: str = "",
) -> sp.Matrix:
    """``F_x`` (N, N·m): eq. 6.1's ``Fp + sum_k (dp_k/dxi)^T·f_k`` in wrench form.

    Each leg force acts at its platform joint ``r_k`` from the TCP, so ``sum_k (dp_k/dxi_j)^T·f_k
    = v_j·sum_k f_k + w_j·sum_k r_k × f_k`` with ``(v_j, w_j)`` the twist of ``xi_j``. (A group's
    force is applied at its first member's joint: the members' point Jacobians are identical,
    so the projections are exact.) Then ``F_x = F_xi[x] + drY/dx·F_xi[rY]``.
    """
    g = model.graph
    with g.stage("assembly"):
        force = platform_force + sum((f for _, f in leg_terms), sp.zeros(3, 1))
        moment = platform_moment + sum((leg.offset.cross(f) for leg, f in leg_terms), sp.zeros(3, 1))
        force = g.define_xyz(f"{tag}total_force", force)
        moment = g.define_xyz(f"{tag}total_moment", moment)
        names = [*model.coordinate_names, "rY"]
        extended = [
            g.define(f"{tag}F_xi_{n}", force.dot(v) + moment.dot(w))
            for n, v, w in zip(names, twists.linear, twists.angular)
        ]
        return sp.Matrix(
            [
                g.define(f"{tag}F_{n}", extended[i] + ry_gradient[i] * extended[-1])
                for i, n in enumerate(model.coordinate_names)
            ]
        )


def actuator_loads(model: MachineModel, accelerations: list) -> list[sp.Expr]:
    """``ma_i·qdd_i`` (N): the force actuator i spends on its own moving mass (carriage, drive;
    kinetic energy ½·ma_i·qd_i²), ``accelerations`` the actuators' ``qdd`` as graph nodes."""
    g = model.graph
    with g.stage("actuator_inertia"):
        return [
            g.define(f"actuator_inertia_{i + 1}", mass * qdd)
            for i, (mass, qdd) in enumerate(zip(model.actuator_masses, accelerations))
        ]


def with_actuator_inertia(
    model: MachineModel, force: sp.Matrix, inverse_robot: sp.Matrix, loads: list[sp.Expr]
) -> sp.Matrix:
    """The whole machine's generalized force ``F_x + (dq/dx)^T·(ma ⊙ qdd)`` (N, N·m): the
    structure's ``F_x`` plus the actuators' loads mapped to the task coordinates (the force the
    standard form M, C, g is taken from)."""
    g = model.graph
    with g.stage("actuator_inertia"):
        return sp.Matrix(
            [
                g.define(
                    f"F_total_{n}",
                    force[j] + sum((inverse_robot[i, j] * loads[i] for i in range(len(loads))), sp.S.Zero),
                )
                for j, n in enumerate(model.coordinate_names)
            ]
        )


def actuator_forces(
    model: MachineModel, factors: LUFactors, force: sp.Matrix, loads: list[sp.Expr], tag: str = ""
) -> sp.Matrix:
    """``Gamma = Jr^T·F + ma ⊙ qdd``: the structure's ``F`` solved as ``(dq/dx)^T·Gamma_s = F``,
    plus each actuator's load on its own mass (N along +X for the carriages, N along the
    extension of a telescopic link)."""
    g = model.graph
    with g.stage("assembly"):
        structure = lu_solve(g, factors, force, f"{tag}Gamma")
    with g.stage("actuator_inertia"):
        return sp.Matrix([g.define(f"{tag}Gamma_total_{i}", structure[i] + load) for i, load in enumerate(loads)])
