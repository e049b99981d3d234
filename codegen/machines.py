"""The machines: each derivation runs the stages top-down and declares its kernels.

geometry -> inverse_kinematics -> passive_joint_angles -> jacobians -> rates ->
accelerations -> link_dynamics -> leg_forces -> platform_wrench -> assembly -> regressor
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen import assembly, jacobians, kinematics
from codegen.geometry import INERTIAL_PARAMETERS, LINK_TRACKS, Geometry, require_closed_form
from codegen.kernel import Argument, KernelSpec
from codegen.model import MachineModel
from codegen.platform import PlatformAngles, platform_wrench
from codegen.rates import leg_motion

LINKS = tuple(LINK_TRACKS)
DEFINING_LINK = {1: "F", 2: "A"}
"""The stiff link whose constraint gives each base actuator's position (track 3: C and E)."""


@dataclass
class Machine:
    """A derived machine: its model graph and the kernels to emit from it."""

    name: str
    title: str
    model: MachineModel
    actuators: tuple[str, ...]
    kernels: tuple[KernelSpec, ...]


def _state_inputs(model: MachineModel, with_rates: bool) -> list[Argument]:
    n = model.dof
    names = ", ".join(model.coordinate_names)
    args = [Argument.of("x", model.x, (n,), f"task coordinates ({names}); m, rad")]
    if with_rates:
        args.append(Argument.of("xd", model.xd, (n,), "their rates; m/s, rad/s"))
        args.append(Argument.of("xdd", model.xdd, (n,), "their accelerations; m/s^2, rad/s^2"))
    return args


def derive_gantry3(geometry: Geometry) -> Machine:
    """The 3-DOF Gantry-Tau: x = (X, Y, Z), q = (q1, q2, q3), B and D locked at their lengths."""
    require_closed_form(geometry)
    model = MachineModel(geometry, ("X", "Y", "Z"))
    g = model.graph
    links = geometry.links

    pose, q3 = kinematics.closed_form_rotation(model)
    q = [kinematics.track_position(model, pose, links[DEFINING_LINK[t]]) for t in (1, 2)] + [q3]
    legs = {k: kinematics.leg_state(model, pose, links[k], q[links[k].track - 1]) for k in LINKS}
    angles = {k: kinematics.passive_joint_angles(model, legs[k]) for k in LINKS}

    xi = jacobians.extended_partials(model, pose)
    extended_point_jac = {k: jacobians.platform_point_jacobian(model, legs[k], xi) for k in LINKS}
    leg_jac = {k: jacobians.leg_jacobian(model, legs[k]) for k in LINKS}
    inv_leg_jac = {k: jacobians.inverse_leg_jacobian(model, legs[k]) for k in LINKS}
    with g.stage("jacobians"):
        ry_gradient = [
            g.define(f"drY_d{n}", g.derivative(pose.ry, t)) for n, t in zip(model.coordinate_names, model.partials)
        ]
    carriage_legs = [DEFINING_LINK[1], DEFINING_LINK[2], "C"]
    inverse_robot = jacobians.inverse_robot_jacobian(
        model, [(inv_leg_jac[k][0, :], extended_point_jac[k]) for k in carriage_legs], ry_gradient
    )
    robot = jacobians.robot_jacobian(model, inverse_robot)

    motion = {k: leg_motion(model, legs[k], inv_leg_jac[k]) for k in LINKS}
    groups = assembly.leg_groups([legs[k] for k in LINKS], motion, inv_leg_jac, extended_point_jac)
    leg_terms = []
    for group in groups:
        h = assembly.link_generalized_force(model, group)
        leg_terms.append((group.point_jacobian, assembly.leg_force(model, group, h)))

    platform_angles = PlatformAngles(values=(0, 0, pose.ry), cosines=(1, 1, pose.cos_ry), sines=(0, 0, pose.sin_ry))
    omega = platform_angles.angular_velocity(model, model.time)
    omega_jacobian = sp.Matrix.hstack(*[platform_angles.angular_velocity(model, t) for t in xi])
    force, moment = platform_wrench(model, platform_angles, omega)

    generalized = assembly.generalized_force(model, xi, leg_terms, force, moment, omega_jacobian, ry_gradient)
    gamma = assembly.actuator_forces(model, robot, generalized)
    point_jac = {k: jacobians.total_point_jacobian(model, legs[k], extended_point_jac[k], ry_gradient) for k in LINKS}
    regressor = _regressor(model, gamma)

    theta = Argument.of(
        "theta",
        [model.theta[n] for n in INERTIAL_PARAMETERS],
        (len(INERTIAL_PARAMETERS),),
        "inertial parameters, order of [inertial]",
    )
    kernels = (
        KernelSpec(
            "ik",
            "Inverse kinematics: actuator positions, platform rotation rY and passive joint angles.",
            tuple(_state_inputs(model, False)),
            (
                Argument.of("q", q, (3,), "carriage positions q1..q3 along X; m"),
                Argument.of("ry", [pose.ry], (1,), "platform rotation rY; rad"),
                Argument.of("phi", [angles[k][0] for k in LINKS], (6,), "passive angle phi of links A..F; rad"),
                Argument.of("theta", [angles[k][1] for k in LINKS], (6,), "passive angle theta of links A..F; rad"),
            ),
        ),
        KernelSpec(
            "jacobians",
            "Robot, platform-point and leg Jacobians, and the gradient of rY.",
            tuple(_state_inputs(model, False)),
            (
                Argument.of("robot", robot, (3, 3), "robot Jacobian dx/dq"),
                Argument.of("inverse_robot", inverse_robot, (3, 3), "inverse robot Jacobian dq/dx"),
                Argument.of("platform_point", [list(point_jac[k]) for k in LINKS], (6, 3, 3), "dp_k/dx of links A..F"),
                Argument.of("leg", [list(leg_jac[k]) for k in LINKS], (6, 3, 3), "leg Jacobians dp_k/d(s, phi, theta)"),
                Argument.of("inverse_leg", [list(inv_leg_jac[k]) for k in LINKS], (6, 3, 3), "inverse leg Jacobians"),
                Argument.of("ry_gradient", ry_gradient, (3,), "drY/dx; rad/m"),
            ),
        ),
        KernelSpec(
            "inverse_dynamics",
            "Actuator forces Gamma (N, along +X) for the motion (x, xd, xdd) and parameters theta.",
            (*_state_inputs(model, True), theta),
            (Argument.of("tau", gamma, (3,), "actuator forces Gamma_1..Gamma_3; N"),),
            batch_shared=("theta",),
        ),
        KernelSpec(
            "regressor",
            "Regressor Phi with Gamma = Phi·theta.",
            tuple(_state_inputs(model, True)),
            (Argument.of("phi", regressor, (3, len(INERTIAL_PARAMETERS)), "dGamma/dtheta"),),
        ),
    )
    return Machine("gantry3", "3-DOF Gantry-Tau", model, ("q1", "q2", "q3"), kernels)


def _regressor(model: MachineModel, gamma: sp.Matrix) -> sp.Matrix:
    """``Phi[i, p] = dGamma_i/dtheta_p`` (Gamma is linear in theta). Stage ``regressor``."""
    g = model.graph
    with g.stage("regressor"):
        columns = [g.derivative_matrix(gamma, model.parameter_tangents[n]) for n in INERTIAL_PARAMETERS]
    return sp.Matrix.hstack(*columns)


MACHINES = {"gantry3": derive_gantry3}
