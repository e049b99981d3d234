"""Inverse kinematics: platform rotation, actuator positions, link vectors, passive angles.

Stages ``inverse_kinematics`` and ``passive_joint_angles`` (thesis ch. 4.3 and Appendix A,
re-derived). Link k runs from its carriage joint ``a_k = (q[track], Y_k, Z_k)`` to its platform
joint ``p_k = TCP + R·b_k``; each carriage sits ahead of its platform joints in +X, so an
actuator position is ``q = p_x + sqrt(L^2 - (p_y - Y)^2 - (p_z - Z)^2)`` (the + root).

On an as-built geometry the carriage joint is ``(q + o_k, Y_k, Z_k)`` with the link's
``carriage_offset`` o_k; ``q`` here is always the true carriage position (the encoder offsets
apply where the kernels return actuator positions, ``codegen.machines``).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen.geometry import Link
from codegen.model import MachineModel
from codegen.platform import PlatformAngles, angular_velocity_map
from codegen.rotations import hat, rot_y
from codegen.ry_solver import solve_ry


@dataclass
class PlatformPose:
    """Platform pose: TCP position (m), rotation platform -> world, the dependent angle rY (rad)
    and the nodes holding its cosine and sine."""

    position: sp.Matrix
    rotation: sp.Matrix
    ry: sp.Expr
    cos_ry: sp.Expr
    sin_ry: sp.Expr
    hold_ry: dict
    """Tangent seeds that hold rY fixed (partials in the extended coordinates (x, rY))."""
    turn_ry: dict
    """Tangent seeds that move rY alone at unit rate."""
    angles: PlatformAngles
    """The rotation angles (rX, rZ, rY): values, cosines, sines."""
    ry_method: str
    """How rY is found (for the manifest)."""


@dataclass
class LegState:
    """Position-level state of one leg (all world frame, m): platform joint ``p``, the
    carriage position ``q`` of its track, the link vector ``d = p - a`` and unit vector ``u``,
    ``cphi = cos(phi) = sqrt(u_y^2 + u_z^2)`` and the length (a node for a telescopic link)."""

    link: Link
    platform_joint: sp.Matrix
    offset: sp.Matrix
    carriage: sp.Expr
    vector: sp.Matrix
    unit: sp.Matrix
    cphi: sp.Expr
    length: sp.Expr
    telescopic: bool = False


def platform_point(pose: PlatformPose, link: Link) -> sp.Matrix:
    """``p_k = TCP + R·b_k`` as an expression (eq. 5.3)."""
    return pose.position + platform_offset(pose, link)


def platform_offset(pose: PlatformPose, link: Link) -> sp.Matrix:
    """``r_k = R·b_k``: platform joint k relative to the TCP, world frame (m)."""
    return pose.rotation * sp.Matrix(link.platform)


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
    offset = c_link.carriage_offset  # C and E share it (closed_form_violations)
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
            rule=lambda d, t: -s_ry * d(ry),
            guard=("nonnegative", "platform rotation rY below -pi/2 (cos rY < 0)"),
        )
        sin_arg = g.define(
            "s_rY_arg", 1 - c_ry**2, guard=("positive", "platform rotation out of range (|cos rY| >= 1)")
        )
        s_ry = g.define("s_rY", -sp.sqrt(sin_arg), rule=lambda d, t: c_ry * d(ry))
        ry = g.define("rY", sp.atan2(s_ry, c_ry), rule=lambda d, t: -d(cos_value) / s_ry)
        q3 = g.define("q3", X + mu * s_ry - offset)
    pose = PlatformPose(
        position=model.tcp,
        rotation=rot_y(None, c_ry, s_ry),
        ry=ry,
        cos_ry=c_ry,
        sin_ry=s_ry,
        hold_ry={ry: sp.S.Zero, c_ry: sp.S.Zero, s_ry: sp.S.Zero},
        turn_ry={ry: sp.S.One, c_ry: -s_ry, s_ry: c_ry},
        angles=PlatformAngles(values=(0, 0, ry), cosines=(1, 1, c_ry), sines=(0, 0, s_ry)),
        ry_method="closed form (thesis ch. 4.3.1)",
    )
    return pose, q3


def solved_rotation(model: MachineModel, angles_xz: PlatformAngles) -> tuple[PlatformPose, sp.Expr]:
    """rY and q3 from the C/E constraint pair by the polynomial solver (``codegen.ry_solver``);
    the platform rotation ``R = Rx(rX)·Rz(rZ)·Ry(rY)`` (``angles_xz``: rX, rZ, zero on the 3-DOF
    machine).

    Rates are exact, by implicit differentiation of both constraints: with the link vectors
    ``d_k`` and ``pd_k = (pd_k at fixed rY) + rY_dot·(e'_y × r_k)`` (``e'_y = Rx·Rz·e_y`` the rY
    axis), ``d_k·(pd_k - q3_dot·e_x) = 0`` for k = C, E is a 2 x 2 linear system in
    ``(rY_dot, q3_dot)``. When the platform also turns about rX, rZ, the entries of R are nodes
    whose rate is the rigid-body one, ``dR/dt = hat(w)·R``.
    """
    g = model.graph
    geometry = model.geometry
    rotation_xz = angles_xz.rotation()
    solution = solve_ry(g, geometry, model.tcp, rotation_xz)
    w = solution.w
    with g.stage("inverse_kinematics"):
        inverse = g.define("inv_one_plus_W2", 1 / (1 + w**2))
        c_ry = g.define("c_rY", (1 - w**2) * inverse, rule=lambda d, t: -s_ry * d(ry))
        s_ry = g.define("s_rY", 2 * w * inverse, rule=lambda d, t: c_ry * d(ry))
        pieces = solution.pieces(c_ry, s_ry)
        h = g.define("ry_h", pieces["h"], guard=("nonzero", "links C/E are degenerate at this pose (q3 undetermined)"))
        q3 = g.define("q3", model.x[0] - pieces["k"] / h, rule=lambda d, t: velocity_system(d, t)[1])
        ry = g.define("rY", 2 * sp.atan(w), rule=lambda d, t: velocity_system(d, t)[0])
        angles = PlatformAngles(
            values=(*angles_xz.values[:2], ry),
            cosines=(*angles_xz.cosines[:2], c_ry),
            sines=(*angles_xz.sines[:2], s_ry),
        )
        rotation = angles.rotation()
        if rotation_xz != sp.eye(3):
            rotation = rigid_rotation_nodes(model, angles, rotation)
    pose = PlatformPose(
        position=model.tcp,
        rotation=rotation,
        ry=ry,
        cos_ry=c_ry,
        sin_ry=s_ry,
        hold_ry={ry: sp.S.Zero, c_ry: sp.S.Zero, s_ry: sp.S.Zero},
        turn_ry={ry: sp.S.One, c_ry: -s_ry, s_ry: c_ry},
        angles=angles,
        ry_method=f"root of a degree-{solution.degree} polynomial in tan(rY/2) (thesis ch. 4.3.2)",
    )
    legs = {name: leg_state(model, pose, geometry.links[name], q3) for name in ("C", "E")}
    axis = sp.Matrix(angular_velocity_map()[:, 2]).xreplace(angles.trig())  # e'_y, world frame
    with g.stage("inverse_kinematics"):
        along_ry = {
            name: g.define(f"ry_d{name}_dot_axis_x_r", leg.vector.dot(axis.cross(leg.offset)))
            for name, leg in legs.items()
        }
        det = g.define(
            "ry_rate_det",
            legs["E"].vector[0] * along_ry["C"] - legs["C"].vector[0] * along_ry["E"],
            guard=("nonzero", "singular C/E configuration (rY not locally determined)"),
        )
    cache: dict[str, tuple[sp.Expr, sp.Expr]] = {}

    def solve_pair(rhs: dict[str, sp.Expr]) -> tuple[sp.Expr, sp.Expr]:
        """(rY', q3') with ``d_k·(e'_y × r_k)·rY' - d_kx·q3' = rhs_k``, k = C, E (Cramer)."""
        d_cx, d_ex = legs["C"].vector[0], legs["E"].vector[0]
        return (
            (rhs["C"] * d_ex - rhs["E"] * d_cx) / det,
            (along_ry["E"] * rhs["C"] - along_ry["C"] * rhs["E"]) / det,
        )

    def velocity_system(d, tangent) -> tuple[sp.Expr, sp.Expr]:
        """(rY, q3) rates along ``tangent``: ``rhs_k = -d_k·pd_k`` with rY held. Along the motion
        they are nodes whose own rates solve the acceleration-level system."""
        if tangent.key not in cache:
            held = angles_xz.angular_velocity(model, tangent)  # rX, rZ rates only
            rhs = {
                name: -leg.vector.dot(sp.Matrix([d(v) for v in model.tcp]) + held.cross(leg.offset))
                for name, leg in legs.items()
            }
            rates = solve_pair(rhs)
            if tangent is model.time:
                values = rates

                def rule(k: int):
                    # along the motion: the acceleration-level system; along a direction of the
                    # rates alone (xd moves, x held): the rate is linear in xd, differentiate it
                    return lambda d2, t2: acceleration_system(t2)[k] if t2 is model.time else d2(values[k])

                with g.stage("rates"):
                    ry_dot = g.define("rY_dot", rates[0], rule=rule(0))
                    q3_dot = g.define("q3_dot", rates[1], rule=rule(1))
                rates = (ry_dot, q3_dot)
            cache[tangent.key] = rates
        return cache[tangent.key]

    def acceleration_system(tangent) -> tuple[sp.Expr, sp.Expr]:
        """(rY, q3) accelerations: d/dt of the velocity constraints, the same 2 x 2 matrix,
        ``rhs_k = -d_k·pdd_k|rY - |dd_k|^2`` with ``pdd|rY = a + alpha_0 × r + w × (w × r)``
        (alpha_0: the angular acceleration without rY's)."""
        if tangent is not model.time:
            raise ValueError("rY_dot and q3_dot have an acceleration system along the motion only")
        if "acceleration" not in cache:
            ry_dot, q3_dot = velocity_system(None, model.time)
            rates = [g.derivative(v, model.time) for v in angles.values]
            w_map = angular_velocity_map().xreplace(angles.trig())
            with g.stage("rates"):  # the nodes of codegen.platform and codegen.rates (shared)
                omega = g.define_xyz("omega", angles.angular_velocity(model, model.time))
                turning = {name: g.define_xyz(f"w_x_r_{name}", omega.cross(leg.offset)) for name, leg in legs.items()}
            w_map_dot = g.derivative_matrix(w_map, model.time)
            accelerations_xz = [g.derivative(r, model.time) for r in rates[:2]]
            alpha_0 = w_map_dot * sp.Matrix(rates) + w_map[:, :2] * sp.Matrix(accelerations_xz)
            rhs = {}
            for name, leg in legs.items():
                held = sp.Matrix(model.xdd[:3]) + alpha_0.cross(leg.offset) + omega.cross(turning[name])
                vector_rate = sp.Matrix(model.xd[:3]) + turning[name] - sp.Matrix([q3_dot, 0, 0])
                rhs[name] = -leg.vector.dot(held) - vector_rate.dot(vector_rate)
            cache["acceleration"] = solve_pair(rhs)
        return cache["acceleration"]

    return pose, q3


def rigid_rotation_nodes(model: MachineModel, angles: PlatformAngles, rotation: sp.Matrix) -> sp.Matrix:
    """The entries of ``rotation`` as nodes ``R_i_j`` with the rigid-body rate ``dR = hat(w)·R``."""
    g = model.graph
    entries: dict[tuple[int, int], sp.Expr] = {}

    def rule_for(i: int, j: int):
        def rule(d, tangent):
            w = angles.angular_velocity(model, tangent)
            return sum(hat(w)[i, k] * matrix[k, j] for k in range(3))

        return rule

    for i in range(3):
        for j in range(3):
            value = rotation[i, j]
            entries[(i, j)] = value if value.is_Number else g.define(f"R_{i}_{j}", value, rule=rule_for(i, j))
    matrix = sp.Matrix(3, 3, [entries[(i, j)] for i in range(3) for j in range(3)])
    return matrix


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
        return g.define(f"q{link.track}", p[0] + root - link.carriage_offset)


def leg_state(
    model: MachineModel, pose: PlatformPose, link: Link, carriage: sp.Expr, telescopic: bool = False
) -> LegState:
    """Link vector, unit vector and ``cos phi`` of ``link`` with its carriage at ``carriage``;
    a telescopic link's length is the distance of its joints (eq. 4.26–4.27)."""
    g = model.graph
    name = link.name
    with g.stage("inverse_kinematics"):
        offset = g.define_xyz(f"r_{name}", platform_offset(pose, link))
    p = pose.position + offset
    a = sp.Matrix([carriage + link.carriage_offset, link.carriage[0], link.carriage[1]])
    with g.stage("inverse_kinematics"):
        d = p - a
        d_x = g.define(
            f"d_{name}_x",
            d[0],
            guard=("negative", f"link {name}: its carriage must be ahead of its platform joint in +X"),
        )
        vector = sp.Matrix([d_x, g.define(f"d_{name}_y", d[1]), g.define(f"d_{name}_z", d[2])])
        length = link.length
        if telescopic:
            length = g.define(f"length_{name}", sp.sqrt(vector.dot(vector)))
        unit_x = g.define(
            f"u_{name}_x",
            vector[0] / length,
            guard=(
                "at_most",
                f"link {name}: ill-conditioned leg, within 1/{model.geometry.leg_condition:g} of perpendicular to its "
                "track (its rates and forces would be rounding noise)",
                -1.0 / model.geometry.leg_condition,
            ),
        )
        unit = sp.Matrix(
            [unit_x, g.define(f"u_{name}_y", vector[1] / length), g.define(f"u_{name}_z", vector[2] / length)]
        )
        cphi = g.define(
            f"cphi_{name}",
            sp.sqrt(unit[1] ** 2 + unit[2] ** 2),
            guard=("positive", f"link {name} is parallel to its track (singular leg)"),
        )
    return LegState(
        link=link,
        platform_joint=p,
        offset=offset,
        carriage=carriage,
        vector=vector,
        unit=unit,
        cphi=cphi,
        length=length,
        telescopic=telescopic,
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
