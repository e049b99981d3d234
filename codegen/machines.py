"""The machines: ``derive_model`` runs the stages top-down, ``declare_kernels`` declares the
kernels to emit from what it derived (``derive`` does both).

    geometry -> [ry_solve] -> inverse_kinematics -> passive_joint_angles -> jacobians -> rates ->
    accelerations -> link_dynamics -> leg_forces -> platform_wrench -> assembly -> actuator_inertia
    -> regressor

The 3-DOF machine (x = (X, Y, Z), telescopic links locked) and the 5-DOF machine (x = (X, Y,
Z, rX, rZ), q4 = |B| and q5 = |D| actuated) share every stage; they differ, as their
``codegen.variants.MachineVariant`` says, in the platform angles, in how rY is found (closed
form when the geometry allows it, else the polynomial solver) and in whether B and D are
telescopic legs.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen import assembly, jacobians, kinematics
from codegen.calibration import calibration_kernel
from codegen.forward_kinematics import ForwardKinematicsSolver, constraint_kernel
from codegen.geometry import (
    LINK_TRACKS,
    Geometry,
    GeometryError,
    closed_form_violations,
    pair_violations,
    track_direction_violations,
)
from codegen.joint_space import joint_motion
from codegen.kernel import Argument, KernelSpec
from codegen.leg import leg_kinematics
from codegen.link_dynamics import barycentric_link_dynamics, link_dynamics
from codegen.model import MachineModel
from codegen.platform import (
    PlatformAngles,
    barycentric_platform,
    platform_angular_acceleration,
    platform_angular_velocity,
    platform_wrench,
)
from codegen.rates import LegMotion, leg_accelerations, leg_rates
from codegen.standard_form import StandardForm, actuator_form, forward_dynamics, standard_form
from codegen.variants import GANTRY3, GANTRY5, MachineVariant

LINKS = tuple(LINK_TRACKS)
PAIR_FALLBACK = (
    ". Its kernels hold the platform at rX = rZ = 0, which only such pairs allow; an as-built 3-DOF machine"
    " whose pairs are not exact has six pose coordinates: `gtau generate` gives it the 5-DOF kernels with"
    " links B and D locked at their lengths instead (codegen/six_coordinate.py)"
)
"""What the 3-DOF derivation's refusal of inexact pairs says generation does instead."""
DEFINING_LINK = {1: "F", 2: "A", 3: "C"}
"""The stiff link whose leg positions each carriage (track 3: C, with E on the same carriage)."""


@dataclass
class Machine:
    """A derived machine: its model graph and the kernels to emit from it."""

    name: str
    title: str
    variant: MachineVariant
    model: MachineModel
    actuators: tuple[str, ...]
    kernels: tuple[KernelSpec, ...]
    ry_method: str
    forward_kinematics: ForwardKinematicsSolver


def _state_inputs(model: MachineModel, with_rates: bool) -> list[Argument]:
    n = model.dof
    names = ", ".join(model.coordinate_names)
    args = [Argument.of("x", model.x, (n,), f"task coordinates ({names}); m, rad")]
    if with_rates:
        args.append(Argument.of("xd", model.xd, (n,), "their rates; m/s, rad/s"))
        args.append(Argument.of("xdd", model.xdd, (n,), "their accelerations; m/s^2, rad/s^2"))
    return args


def _platform_angles_xz(model: MachineModel, variant: MachineVariant) -> PlatformAngles:
    """rX, rZ (inputs of the 5-DOF machine, zero on the 3-DOF one) with their cosines and sines
    as nodes; rY not yet known (zero)."""
    if not variant.platform_angles:
        return PlatformAngles(values=(0, 0, 0), cosines=(1, 1, 1), sines=(0, 0, 0))
    g = model.graph
    rx, rz = model.x[3], model.x[4]
    with g.stage("inverse_kinematics"):
        cosines = (g.define("c_rX", sp.cos(rx)), g.define("c_rZ", sp.cos(rz)))
        sines = (g.define("s_rX", sp.sin(rx)), g.define("s_rZ", sp.sin(rz)))
    return PlatformAngles(values=(rx, rz, 0), cosines=(*cosines, 1), sines=(*sines, 0))


@dataclass
class DerivedModel:
    """What ``derive_model`` computes for ``declare_kernels``: the model graph and the nodes
    (sympy expressions) of every quantity a kernel returns, by name."""

    variant: MachineVariant
    model: MachineModel
    pose: kinematics.PlatformPose
    q: list
    """Actuator positions: carriages q1..q3, then the telescopic lengths."""
    angles: dict
    """Link -> its passive joint angles (phi, theta)."""
    legs: dict
    robot: sp.Matrix
    inverse_robot: sp.Matrix
    point_jac: dict
    leg_jac: dict
    inv_leg_jac: dict
    ry_gradient: list
    gamma: sp.Matrix
    regressor: sp.Matrix
    bary_regressor: sp.Matrix
    form: StandardForm
    actuator: StandardForm
    tau_in: sp.Matrix
    accelerations: sp.Matrix
    qd: sp.Matrix
    qdd: sp.Matrix
    joint_xd: sp.Matrix
    joint_xdd: sp.Matrix
    constraints: KernelSpec
    fk_solver: ForwardKinematicsSolver


def derive_model(geometry: Geometry, variant: MachineVariant) -> DerivedModel:
    """Run the derivation stages of the machine ``variant`` on ``geometry``, top-down (the
    module docstring): the model graph and the quantities the kernels return."""
    machine = f"{variant.dof}-DOF machine"
    if track_direction_violations(geometry):
        raise GeometryError(
            f"{geometry.path.name}: the kernels of the {machine} move every carriage along X: "
            + "; ".join(track_direction_violations(geometry))
            + " (calibrate without track directions, or command the machine through the calibration result)"
        )
    if not variant.platform_angles and pair_violations(geometry):
        raise GeometryError(
            f"{geometry.path.name}: the {machine} needs its locked links to stay parallel: "
            + "; ".join(pair_violations(geometry))
            + PAIR_FALLBACK
        )
    wrong = [k for k in variant.telescopic if geometry.links[k].body != "telescopic"]
    if wrong:
        raise GeometryError(
            f"{geometry.path.name}: the {machine} needs telescopic links {' and '.join(variant.telescopic)} "
            f"(links.{wrong[0]}.body)"
        )
    model = MachineModel(geometry, variant.coordinates, variant.telescopic)
    g = model.graph
    links = geometry.links
    with g.stage("leg_models"):  # symbolic, leg-local (cached): Jacobians and link dynamics
        for telescopic_leg in (False, True) if variant.telescopic else (False,):
            leg_kinematics(telescopic_leg)
            link_dynamics(telescopic_leg)
            barycentric_link_dynamics(telescopic_leg)

    if not variant.platform_angles and not closed_form_violations(geometry):
        pose, q3 = kinematics.closed_form_rotation(model)
    else:
        pose, q3 = kinematics.solved_rotation(model, _platform_angles_xz(model, variant))
    q_base = [kinematics.track_position(model, pose, links[DEFINING_LINK[t]]) for t in (1, 2)] + [q3]
    telescopic = variant.telescopic
    legs = {
        k: kinematics.leg_state(model, pose, links[k], q_base[links[k].track - 1], telescopic=k in telescopic)
        for k in LINKS
    }
    # the kernels take and return encoder readings: reading = true position - offset
    q = [v - geometry.encoder_offset(i) for i, v in enumerate(q_base + [legs[k].length for k in telescopic])]
    angles = {k: kinematics.passive_joint_angles(model, legs[k]) for k in LINKS}

    xi = jacobians.extended_partials(model, pose)
    twists = jacobians.platform_twists(model, xi, pose.angles)
    extended_point_jac = {k: jacobians.platform_point_jacobian(model, legs[k], xi) for k in LINKS}
    leg_jac = {k: jacobians.leg_jacobian(model, legs[k]) for k in LINKS}
    inv_leg_jac = {k: jacobians.inverse_leg_jacobian(model, legs[k]) for k in LINKS}
    with g.stage("jacobians"):
        ry_gradient = [
            g.define(f"drY_d{n}", g.derivative(pose.ry, t)) for n, t in zip(model.coordinate_names, model.partials)
        ]
        carriage_rows = {
            t: jacobians.carriage_rate_row(inv_leg_jac[DEFINING_LINK[t]], twists, legs[DEFINING_LINK[t]])
            for t in (1, 2, 3)
        }
        rows = [carriage_rows[t] for t in (1, 2, 3)] + [
            jacobians.length_rate_row(inv_leg_jac[k], twists, legs[k], carriage_rows[links[k].track])
            for k in telescopic
        ]
    inverse_robot = jacobians.inverse_robot_jacobian(model, rows, ry_gradient)
    factors = jacobians.robot_factors(model, inverse_robot)

    omega = platform_angular_velocity(model, pose.angles)
    order = sorted(LINKS, key=lambda k: k in telescopic)  # stiff legs first: they carry the carriages
    rates: dict[str, sp.Matrix] = {}
    turning: dict[str, sp.Matrix] = {}
    for k in order:
        carriage = rates[DEFINING_LINK[links[k].track]] if k in telescopic else None
        rates[k], turning[k] = leg_rates(model, legs[k], inv_leg_jac[k], omega, carriage)
    alpha = platform_angular_acceleration(model, omega)
    motion: dict[str, LegMotion] = {}
    for k in order:
        carriage = motion[DEFINING_LINK[links[k].track]] if k in telescopic else None
        motion[k] = leg_accelerations(model, legs[k], inv_leg_jac[k], rates[k], turning[k], omega, alpha, carriage)
    groups = assembly.leg_groups([legs[k] for k in LINKS], motion, inv_leg_jac, extended_point_jac)
    terms = assembly.leg_terms(model, groups, DEFINING_LINK)

    force, moment = platform_wrench(model, pose.rotation, omega, alpha)

    structure = assembly.generalized_force(model, twists, terms, force, moment, ry_gradient)
    # actuator i's moving mass: ma_i·qdd_i (qdd: the carriages' accelerations, then the telescopic lengths')
    qdd_actuated = [motion[DEFINING_LINK[t]].accelerations[0] for t in (1, 2, 3)]
    qdd_actuated += [motion[k].accelerations[3] for k in telescopic]
    loads = assembly.actuator_loads(model, qdd_actuated)
    generalized = assembly.with_actuator_inertia(model, structure, inverse_robot, loads)
    gamma = assembly.actuator_forces(model, factors, structure, loads)
    regressor = _regressor(model, gamma)
    robot = jacobians.robot_jacobian(model, factors)
    point_jac = {k: jacobians.total_point_jacobian(model, legs[k], extended_point_jac[k], ry_gradient) for k in LINKS}
    qd, qdd, joint_xd, joint_xdd = joint_motion(model, robot, inverse_robot)
    constraints, fk_solver = constraint_kernel(geometry, variant)

    # the same dynamics in the barycentric parameters (last, so the named kernels stay as they are)
    tag = assembly.BARYCENTRIC.tag
    bary_terms = assembly.leg_terms(model, groups, DEFINING_LINK, assembly.BARYCENTRIC)
    bary_force, bary_moment = platform_wrench(model, pose.rotation, omega, alpha, barycentric_platform(model), tag)
    bary_generalized = assembly.generalized_force(model, twists, bary_terms, bary_force, bary_moment, ry_gradient, tag)
    bary_gamma = assembly.actuator_forces(model, factors, bary_generalized, loads, tag)
    bary_regressor = _regressor(model, bary_gamma, model.barycentric_tangents)

    # the standard form M(x), C(x, xd), g(x) of the generalized force, and forward dynamics
    form = standard_form(model, generalized)
    actuator = actuator_form(model, form, robot, inverse_robot)
    tau_in = g.leaf_vector([f"tau{i + 1}" for i in range(model.dof)])
    accelerations = forward_dynamics(model, form, inverse_robot, tau_in)

    return DerivedModel(
        variant,
        model,
        pose,
        q,
        angles,
        legs,
        robot,
        inverse_robot,
        point_jac,
        leg_jac,
        inv_leg_jac,
        ry_gradient,
        gamma,
        regressor,
        bary_regressor,
        form,
        actuator,
        tau_in,
        accelerations,
        qd,
        qdd,
        joint_xd,
        joint_xdd,
        constraints,
        fk_solver,
    )


def declare_kernels(d: DerivedModel) -> tuple[KernelSpec, ...]:
    """The kernels to emit from a derived model: their arguments (names, shapes, units) and
    what each returns; nothing is derived here."""
    model, pose, q, angles, legs = d.model, d.pose, d.q, d.angles, d.legs
    robot, inverse_robot, point_jac = d.robot, d.inverse_robot, d.point_jac
    leg_jac, inv_leg_jac = d.leg_jac, d.inv_leg_jac
    ry_gradient, gamma, regressor, bary_regressor = d.ry_gradient, d.gamma, d.regressor, d.bary_regressor
    form, actuator, tau_in, accelerations = d.form, d.actuator, d.tau_in, d.accelerations
    qd, qdd, joint_xd, joint_xdd, constraints = d.qd, d.qdd, d.joint_xd, d.joint_xdd, d.constraints
    telescopic = d.variant.telescopic
    n = model.dof
    theta = Argument.of(
        "theta",
        list(model.theta.values()),
        (len(model.theta),),
        f"named parameters: the 19 of [inertial] in its order, then the actuator masses ma1..ma{n} (kg)",
    )
    lengths = [(f"q{4 + i}", f"Gamma_{4 + i}", link) for i, link in enumerate(telescopic)]
    q_doc = "carriage positions q1..q3 along X"
    tau_doc = "carriage forces Gamma_1..Gamma_3 along +X"
    if lengths:
        q_doc += "; lengths " + ", ".join(f"{q_name} = |{link}|" for q_name, _, link in lengths)
        tau_doc += "; " + ", ".join(force for _, force, _ in lengths) + " along " + ", ".join(telescopic)
    q_doc, tau_doc = q_doc + "; m", tau_doc + "; N"
    return (
        KernelSpec(
            "ik",
            "Inverse kinematics: actuator positions, platform rotation rY and passive joint angles.",
            tuple(_state_inputs(model, False)),
            (
                Argument.of("q", q, (n,), q_doc),
                Argument.of("ry", [pose.ry], (1,), "platform rotation rY; rad"),
                Argument.of("phi", [angles[k][0] for k in LINKS], (6,), "passive angle phi of links A..F; rad"),
                Argument.of("theta", [angles[k][1] for k in LINKS], (6,), "passive angle theta of links A..F; rad"),
            ),
        ),
        KernelSpec(
            "actuator_positions",
            "Inverse kinematics without the passive angles: actuator positions, rY and the links' X extents.",
            tuple(_state_inputs(model, False)),
            (
                Argument.of("q", q, (n,), q_doc),
                Argument.of("ry", [pose.ry], (1,), "platform rotation rY; rad"),
                Argument.of(
                    "link_x",
                    [legs[k].unit[0] * legs[k].length for k in LINKS],  # through u_x: its conditioning guard
                    (6,),
                    "X component of p_k - a_k, links A..F (negative: the carriage is ahead, as it must be); m",
                ),
            ),
        ),
        constraints,
        KernelSpec(
            "jacobians",
            "Robot, platform-point and leg Jacobians, and the gradient of rY.",
            tuple(_state_inputs(model, False)),
            (
                Argument.of("robot", robot, (n, n), "robot Jacobian dx/dq"),
                Argument.of("inverse_robot", inverse_robot, (n, n), "inverse robot Jacobian dq/dx"),
                Argument.of("platform_point", [list(point_jac[k]) for k in LINKS], (6, 3, n), "dp_k/dx of links A..F"),
                Argument.of(
                    "leg", [list(leg_jac[k][:, :3]) for k in LINKS], (6, 3, 3), "leg Jacobians dp_k/d(s, phi, theta)"
                ),
                Argument.of(
                    "inverse_leg",
                    [list(inv_leg_jac[k]) for k in LINKS],
                    (6, 3, 3),
                    "inverse leg Jacobians (telescopic: of pd - s_dot e_x, to phi, theta, ell rates)",
                ),
                Argument.of("ry_gradient", ry_gradient, (n,), "drY/dx; rad/m, rad/rad"),
            ),
        ),
        KernelSpec(
            "inverse_dynamics",
            "Actuator forces Gamma for the motion (x, xd, xdd) and parameters theta.",
            (*_state_inputs(model, True), theta),
            (Argument.of("tau", gamma, (n,), tau_doc),),
            batch_shared=("theta",),
        ),
        KernelSpec(
            "regressor",
            "Regressor Phi with Gamma = Phi·theta.",
            tuple(_state_inputs(model, True)),
            (Argument.of("phi", regressor, (n, len(model.theta)), "dGamma/dtheta"),),
        ),
        KernelSpec(
            "regressor_barycentric",
            "Regressor Phi_b with Gamma = Phi_b·theta_b in the barycentric parameters (ten per rigid body).",
            tuple(_state_inputs(model, True)),
            (
                Argument.of(
                    "phi",
                    bary_regressor,
                    (n, len(model.barycentric_tangents)),
                    "dGamma/dtheta_b, columns in the order of the manifest's barycentric parameters",
                ),
            ),
        ),
        KernelSpec(
            "mass_matrix",
            "Task-space inertia matrix M(x): J^T·Gamma = M·xdd + C·xd + g (J = dq/dx).",
            (*_state_inputs(model, False), theta),
            (Argument.of("mass", form.mass, (n, n), "M = dF/dxdd, symmetric positive definite; kg, kg·m, kg·m^2"),),
            batch_shared=("theta",),
        ),
        KernelSpec(
            "coriolis_matrix",
            "Coriolis matrix C(x, xd) from the Christoffel symbols of M (Mdot - 2C skew-symmetric).",
            (*_state_inputs(model, True)[:2], theta),
            (Argument.of("coriolis", form.coriolis, (n, n), "C; C·xd in N, N·m"),),
            batch_shared=("theta",),
        ),
        KernelSpec(
            "gravity",
            "Gravity vector g(x): the generalized force at rest.",
            (*_state_inputs(model, False), theta),
            (Argument.of("g", form.gravity, (n,), "g; N, N·m"),),
            batch_shared=("theta",),
        ),
        KernelSpec(
            "dynamics_terms",
            "M(x), the velocity force c = C(x, xd)·xd and g(x) in one call.",
            (*_state_inputs(model, True)[:2], theta),
            (
                Argument.of("mass", form.mass, (n, n), "M; kg, kg·m, kg·m^2"),
                Argument.of("velocity_force", form.velocity_force, (n,), "c = C·xd; N, N·m"),
                Argument.of("gravity", form.gravity, (n,), "g; N, N·m"),
            ),
            batch_shared=("theta",),
        ),
        KernelSpec(
            "actuator_dynamics",
            "Actuator-space M_q = R^T·M·R, c_q = C_q·qd and g_q = R^T·g (R = dx/dq, qd = R^-1·xd).",
            (*_state_inputs(model, True)[:2], theta),
            (
                Argument.of("mass", actuator.mass, (n, n), "M_q; kg"),
                Argument.of("velocity_force", actuator.velocity_force, (n,), "c_q = C_q·qd; N"),
                Argument.of("gravity", actuator.gravity, (n,), "g_q; N"),
            ),
            batch_shared=("theta",),
        ),
        KernelSpec(
            "actuator_coriolis_matrix",
            "Actuator-space Coriolis matrix C_q = R^T·(M·Rdot + C·R) (Mdot_q - 2C_q skew-symmetric).",
            (*_state_inputs(model, True)[:2], theta),
            (Argument.of("coriolis", actuator.coriolis, (n, n), "C_q; C_q·qd in N"),),
            batch_shared=("theta",),
        ),
        KernelSpec(
            "forward_dynamics",
            "Forward dynamics: xdd with M·xdd = J^T·tau - C·xd - g.",
            (
                *_state_inputs(model, True)[:2],
                Argument.of("tau", tau_in, (n,), tau_doc),
                theta,
            ),
            (Argument.of("xdd", accelerations, (n,), "task accelerations; m/s^2, rad/s^2"),),
            batch_shared=("theta",),
        ),
        KernelSpec(
            "joint_motion",
            "Task rates and accelerations from actuator rates: xd = J·qd, xdd = J·(qdd - d/dt(J^-1)·xd).",
            (
                *_state_inputs(model, False),
                Argument.of("qd", qd, (n,), "actuator rates; m/s"),
                Argument.of("qdd", qdd, (n,), "actuator accelerations; m/s^2"),
            ),
            (
                Argument.of("xd", joint_xd, (n,), "task rates; m/s, rad/s"),
                Argument.of("xdd", joint_xdd, (n,), "task accelerations; m/s^2, rad/s^2"),
            ),
        ),
        calibration_kernel(d.variant),
    )


def derive(geometry: Geometry, variant: MachineVariant) -> Machine:
    """Derive the machine ``variant`` (``GANTRY3``, ``GANTRY5``) of ``geometry`` and declare its kernels."""
    derived = derive_model(geometry, variant)
    return Machine(
        variant.name,
        variant.title,
        variant,
        derived.model,
        variant.actuators,
        declare_kernels(derived),
        derived.pose.ry_method,
        derived.fk_solver,
    )


def _regressor(model: MachineModel, gamma: sp.Matrix, tangents: dict | None = None) -> sp.Matrix:
    """``Phi[i, p] = dGamma_i/dtheta_p`` (Gamma is linear in theta) for the parameters of
    ``tangents`` (default: the named ones). Stage ``regressor``."""
    g = model.graph
    tangents = tangents if tangents is not None else model.parameter_tangents
    with g.stage("regressor"):
        columns = [g.derivative_matrix(gamma, tangent) for tangent in tangents.values()]
    return sp.Matrix.hstack(*columns)


def derive_gantry3(geometry: Geometry) -> Machine:
    """The 3-DOF Gantry-Tau: x = (X, Y, Z), q = (q1, q2, q3), B and D locked at their lengths."""
    return derive(geometry, GANTRY3)


def derive_gantry5(geometry: Geometry) -> Machine:
    """The 5-DOF Gantry-Tau: x = (X, Y, Z, rX, rZ), q = (q1, q2, q3, q4 = |B|, q5 = |D|)."""
    return derive(geometry, GANTRY5)


MACHINES = {GANTRY3.name: derive_gantry3, GANTRY5.name: derive_gantry5}
"""Every variant's derivation (``codegen.variants.VARIANTS``)."""
