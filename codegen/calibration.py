"""Kinematic calibration: the loop-closure constraints of the as-built machine, its geometry an
input (issue 16).

The dynamics kernels are specialized to one geometry file; calibration needs the geometry as
an unknown, so this kernel takes it as a runtime vector (the *calibration parameters*) and is
the same for every geometry file:

* per link L (A..F): ``L.dx`` the carriage joint's offset along X from the carriage position,
  ``L.cy``, ``L.cz`` its Y and Z, ``L.px``, ``L.py``, ``L.pz`` the platform joint in the TCP
  frame, and ``L.length``, except for the links whose length is an actuator (the 5-DOF
  machine's B and D); m;
* per actuator i: ``q{i}.offset``, the encoder zero: true carriage X (or leg length) = reading
  + offset; m;
* per track t: ``track{t}.yaw``, ``track{t}.pitch``, its direction
  ``d_t = (cos(pitch)·cos(yaw), cos(pitch)·sin(yaw), -sin(pitch))``; rad.

An as-built platform is not held to the nominal rotation (the pairs A/B and C/D are no exact
translated copies), so the pose has all six coordinates ``(X, Y, Z, rX, rY, rZ)`` (m, rad),
R = Rx(rX)·Rz(rZ)·Ry(rY) as everywhere in the model. For encoder readings q, link L on track t:

    a_L = (L.dx, L.cy, L.cz) + (q_t + q{t}.offset)·d_t,      p_L = (X, Y, Z) + R·(L.px, L.py, L.pz),
    r_L = |p_L - a_L|^2 - length_L^2                                          (m^2, eq. 4.1)

Stage ``calibration_residuals`` holds r, ``calibration_pose_jacobian`` dr/dpose and
``calibration_geometry_jacobian`` dr/dparameters, exact, on the graph.
"""

from __future__ import annotations

import sympy as sp

from codegen.geometry import LINK_TRACKS, Geometry
from codegen.graph import Graph, Tangent
from codegen.kernel import Argument, KernelSpec
from codegen.rotations import rot_x, rot_y, rot_z
from codegen.variants import MachineVariant

POSE = ("X", "Y", "Z", "rX", "rY", "rZ")
"""The as-built platform pose: TCP position (m) and the angles of R = Rx(rX)·Rz(rZ)·Ry(rY) (rad)."""
JOINT_FIELDS = ("dx", "cy", "cz", "px", "py", "pz")
"""A link's joint parameters: carriage joint (offset along X, Y, Z), platform joint (x, y, z); m."""
TRACKS = (1, 2, 3)


def parameter_names(variant: MachineVariant) -> tuple[str, ...]:
    """The calibration parameters in kernel order: links A..F (joints, then the length of a
    link of fixed length), the encoder offsets q1..qn, the track angles (yaw, pitch) of 1..3."""
    names = []
    for link in LINK_TRACKS:
        names += [f"{link}.{f}" for f in JOINT_FIELDS]
        if variant.length_actuator(link) is None:
            names.append(f"{link}.length")
    names += [f"{q}.offset" for q in variant.actuators]
    names += [f"track{t}.{angle}" for t in TRACKS for angle in ("yaw", "pitch")]
    return tuple(names)


def nominal_parameters(geometry: Geometry, variant: MachineVariant) -> tuple[float, ...]:
    """The calibration parameters of ``geometry``: its drawing, or its as-built values where the
    file carries them (carriage offsets, encoder offsets, track angles; zero on a drawing)."""
    values = []
    for name in LINK_TRACKS:
        link = geometry.links[name]
        values += [float(link.carriage_offset), *map(float, link.carriage), *map(float, link.platform)]
        if variant.length_actuator(name) is None:
            values.append(float(link.length))
    values += [float(geometry.encoder_offset(i)) for i in range(variant.dof)]
    values += [float(a) for t in TRACKS for a in geometry.track_angles[t - 1]]
    return tuple(values)


def _symbol_name(parameter: str) -> str:
    """The graph leaf of a parameter: ``A.dx`` -> ``A_dx``."""
    return parameter.replace(".", "_")


def calibration_kernel(variant: MachineVariant) -> KernelSpec:
    """``calibration_residuals(q, pose, geometry) -> (residual, pose_jacobian, geometry_jacobian)``
    in a graph of its own (its leaves are not the machine model's)."""
    names = parameter_names(variant)
    n = variant.dof
    g = Graph()
    q = g.leaf_vector(list(variant.actuators))
    pose = g.leaf_vector(list(POSE))
    params = dict(zip(names, g.leaf_vector([_symbol_name(p) for p in names])))
    with g.stage("calibration_residuals"):
        trig = {a: (g.define(f"c_{a}", sp.cos(v)), g.define(f"s_{a}", sp.sin(v))) for a, v in zip(POSE[3:], pose[3:])}
        rotation = g.define_matrix("R", rot_x(None, *trig["rX"]) * rot_z(None, *trig["rZ"]) * rot_y(None, *trig["rY"]))
        directions = {}
        for t in TRACKS:
            yaw, pitch = params[f"track{t}.yaw"], params[f"track{t}.pitch"]
            cos_pitch = g.define(f"c_pitch{t}", sp.cos(pitch))
            direction = sp.Matrix([cos_pitch * sp.cos(yaw), cos_pitch * sp.sin(yaw), -sp.sin(pitch)])
            directions[t] = g.define_xyz(f"track{t}", direction)
        residuals = []
        for link, track in LINK_TRACKS.items():
            joint = [params[f"{link}.{f}"] for f in JOINT_FIELDS]
            carriage_x = g.define(f"s_{link}", q[track - 1] + params[f"q{track}.offset"])
            carriage = sp.Matrix(joint[:3]) + carriage_x * directions[track]
            d = g.define_xyz(f"d_{link}", sp.Matrix(pose[:3]) + rotation * sp.Matrix(joint[3:]) - carriage)
            actuator = variant.length_actuator(link)
            if actuator is None:
                length = params[f"{link}.length"]
            else:
                length = q[actuator] + params[f"q{actuator + 1}.offset"]
            residuals.append(g.define(f"residual_{link}", d.dot(d) - length**2))
    with g.stage("calibration_pose_jacobian"):
        pose_tangents = [Tangent(f"d{p}", {leaf: sp.S.One}, f"_d{p}") for p, leaf in zip(POSE, pose)]
        pose_jacobian = [[g.derivative(r, t) for t in pose_tangents] for r in residuals]
    with g.stage("calibration_geometry_jacobian"):
        geometry_tangents = [
            Tangent(f"d{_symbol_name(p)}", {leaf: sp.S.One}, f"_d{_symbol_name(p)}") for p, leaf in params.items()
        ]
        geometry_jacobian = [[g.derivative(r, t) for t in geometry_tangents] for r in residuals]
    p = len(names)
    return KernelSpec(
        "calibration_residuals",
        "As-built loop-closure residuals of links A..F, the geometry an input, with their Jacobians "
        "in the six-coordinate pose and in the calibration parameters (kinematic calibration).",
        (
            Argument.of("q", q, (n,), "encoder readings (true = reading + the parameter q{i}.offset); m"),
            Argument.of("pose", pose, (6,), f"as-built platform pose ({', '.join(POSE)}); m, rad"),
            Argument.of("geometry", list(params.values()), (p,), "calibration parameters (manifest order); m, rad"),
        ),
        (
            Argument.of("residual", residuals, (6,), "constraint residuals of links A..F; m^2"),
            Argument.of("pose_jacobian", pose_jacobian, (6, 6), "d residual / d pose; m, m^2/rad"),
            Argument.of("geometry_jacobian", geometry_jacobian, (6, p), "d residual / d geometry; m, m^2/rad"),
        ),
        batch_shared=("geometry",),
        graph=g,
    )


def manifest_entry(geometry: Geometry, variant: MachineVariant) -> dict:
    """What the runtime reads: the pose coordinates and the parameters with their nominal values."""
    return {
        "pose": list(POSE),
        "parameters": [
            {"name": name, "nominal": value}
            for name, value in zip(parameter_names(variant), nominal_parameters(geometry, variant))
        ],
    }
