"""Export the machine to MuJoCo: an MJCF model with gtau's dynamics, and its state at a pose.

    from gtau_runtime import export
    export.mjcf(m, "machine.xml", params={"ma1": 3.0})     # the MJCF file (written atomically)
    qpos, qvel = export.mjcf_state(m, x, xd)               # MuJoCo's state at a task-space state
    x, xd = export.task_state(m, qpos, qvel)               # and back
    xdd = export.task_acceleration(m, qpos, qvel, qacc)    # MuJoCo's acceleration as task ẍ
    export.picture(m, "machine.png")                       # offscreen rendering (MUJOCO_GL=egl)

Needs the extra ``gtau[mujoco]`` (``pip install 'gtau[mujoco]'``); without it importing this
module raises the one-line ``MissingExtra``. Command line: ``gtau export mjcf -o machine.xml``,
``gtau export picture -o machine.png`` (``--machine gantry5``, ``--geometry FILE``, ``--params``).

The model (SI units, world frame of gtau: X along the tracks, Z up, gravity along -Z):

* a body ``carriage{i}`` per track with a slide joint ``q{i}`` along X (qpos = q_i, m), mass
  ``ma{i}`` (the actuator's reflected mass moves with q_i; no rotational inertia);
* a body per link ``A``..``F`` on its carriage at the carriage joint ``(q_i, Y_k, Z_k)`` with two
  hinges ``{k}_theta`` (about x) then ``{k}_phi`` (about the turned y): the link frame is
  ``R_k = Rx(theta)·Ry(phi)``, z along the link from the carriage joint to the platform joint.
  Its mass and inertia ``diag(Ixx, Iyy, Izz)`` (link frame) sit at half its length;
* on the 5-DOF machine a telescopic link (``B``, ``D``) is three bodies on the turning one: the
  tube (the turning body itself), a rod on a slide ``q4``/``q5`` along z whose value is the link
  length |B|, |D| (m; the platform joint at the rod's origin), and a centre body on a slide
  ``{k}_half`` on the rod, held at ``-q/2`` by a joint equality (so at half the current length).
  gtau's named model (``codegen.link_dynamics``) and the independent reference
  (``tests/reference/mechanics.py``) make the telescopic link one rigid body of mass m whose centre
  of mass is at half its *current* length L, inertia diag(Itxx, Ityy, Itzz) about it: MuJoCo has
  no such body. Exact would be all of m on the centre body and a massless rod; but a (nearly)
  massless rod makes MuJoCo's soft loop constraint at its end useless (its unconstrained
  acceleration is force / mass). So ``TELESCOPIC_CENTRE`` (0.6) of m and of the inertia is on the
  centre body, a fraction α = 0.2 each on the tube (centre of mass at L0/2 from the carriage
  joint) and on the rod (at L0/2 before its end), L0 the geometry's length; and the joint ``q``
  has the armature ``ma - α·m/2``, which may be negative (the rod's own ½·α·m·q̇² is in excess
  of the rigid link's share; the slide's inertia stays positive). Mass, first moment, potential
  energy and every velocity coupling are then exactly the named model's; what is left is an
  extra inertia α·m·(L - L0)²/2 about the link's transverse axes (≤ 3e-3 kg·m², |L - L0| < 0.05 m
  in the workspace) and the Coriolis terms of its change with L. Its consequence, measured at
  100 random states: angular accelerations of the 5-DOF platform within 1.1 %, the TCP's within
  0.05 % (the 3-DOF machine has no telescopic link: its telescopic-type links B, D are rigid, of
  their geometry length);
* the platform a free body ``platform`` whose frame is the TCP frame (origin at the TCP,
  rotation ``R = Rx(rX)·Rz(rZ)·Ry(rY)``): mass ``mp``, centre of mass ``c = (mpcx, mpcy,
  mpcz)/mp`` and the inertia about it ``diag(Ipxx, Ipyy, Ipzz) - mp·(|c|²·1 - c·cᵀ)`` (parallel
  axes, platform frame); a site ``tcp`` at its origin and a site ``{k}_joint`` at each joint b_k;
* six ``connect`` equalities ``loop_{k}{copy}`` (site ``{k}_end`` of the link = site
  ``{k}_joint`` of the platform) closing the loops, and on the 5-DOF machine the joint
  equalities ``half_{k}{copy}``, each written ``LOOP_COPIES`` times (below); motors
  ``q1 .. qn`` (gear 1, N, ``ctrllimited="false"``);
* visual geoms only (``contype = conaffinity = 0``, group 1): tracks, carriages, link capsules,
  the platform (the convex hull of its joints), a floor; a camera ``overview``;
* a keyframe ``home``: the machine assembled at rest at the workspace centre (MuJoCo's qpos0,
  all joints at zero, is not assembled: start from ``home`` or from ``mjcf_state``).

Solver settings (measured in ``tests/test_export_mujoco.py``): ``timestep 0.0005`` s,
``integrator implicitfast``, ``solver Newton`` with ``tolerance 1e-12`` and up to 100
iterations, dense Jacobian; every equality with ``solref="0.001 1"`` (time constant two
timesteps, the stiffest MuJoCo accepts without its refsafe clamp, critically damped) and
``solimp="0.9999 0.9999 0.001 0.5 2"`` (the impedance at MuJoCo's maximum, 0.9999). MuJoCo's
constraints are soft: even at that impedance a loop gives way by 1e-4 of the constraint's
unconstrained acceleration, 3e-3 m/s² of TCP acceleration under gravity. So every equality is
written ``LOOP_COPIES`` (8) times: k identical rows are k times stiffer (measured for k = 1, 2,
3, 4, 8: the gravity-hold error falls as 1/k). ``diagexact`` made it worse (3x), ``noslip`` acts
on friction only (there are no contacts). Measured: at ``mjcf_state`` the loops close to
round-off (1e-15 m); ``mj_forward`` under gtau's inverse-dynamics forces gives the commanded TCP
acceleration within 0.05 % (angles of the 5-DOF platform 1.1 %, see above); gtau's gravity forces
hold the TCP to 4e-4 m/s²; in a 2 s computed-torque run the loops stay closed to 1e-6 m and the
rms tracking error is gtau's simulator's within 6 % (3-DOF; 0.3 % on the 5-DOF machine).

Bodies that have no mass in gtau's model (a carriage without ``ma_i``) get ``MINIMUM_MASS``
(1e-12 kg) and ``MINIMUM_INERTIA`` (1e-12 kg·m²): MuJoCo refuses moving bodies without them.
Parameters MuJoCo refuses (zero link inertias, principal moments violating the triangle
inequality, a platform whose inertia about its centre of mass is not positive definite) are a
one-line ValueError naming ``params`` (``load``, ``render``), or the file (``mjcf``); nothing is
written then. ``mjcf`` reads its file back before it is renamed into place: MuJoCo must load the
text read from the temporary file (``MjModel.from_xml_string``).

The states (``mjcf_state``, ``task_state``, ``task_acceleration``) are checked: one state of the
right length each (``qpos`` has ``nq`` entries, ``qvel`` and ``qacc`` ``nv``, in the order of
``joint_names``), real and finite, a platform quaternion that is not zero; a result that would
not be finite (rates beyond the float range) is a ValueError naming the argument.

The picture needs an offscreen OpenGL context: set ``MUJOCO_GL=egl`` (or ``osmesa``) before
mujoco is first imported (``picture`` and ``gtau export picture`` default it to ``egl``).
"""

from __future__ import annotations

import math
import os
import secrets
import struct
import xml.etree.ElementTree as ET
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gtau_runtime._extras import require
from gtau_runtime.friction import Friction
from gtau_runtime.tables import _name_max, atomic_write, check_output

require("mujoco", "gtau_runtime.export", ("mujoco",))

if TYPE_CHECKING:
    from gtau_runtime.machine import GantryMachine

LOOP_COPIES = 8
"""Identical copies of every equality constraint: MuJoCo caps a constraint's impedance at 0.9999
(a softness of 1e-4 of its force); k copies are k times stiffer (measured: 8 copies bring the
gravity hold from 2.8e-3 to ~2e-4 m/s²)."""
TELESCOPIC_CENTRE = 0.6
"""Fraction of a telescopic link's mass (and inertia) on its centre body, held at half the
length; the rest is split equally between the tube and the rod (module docstring)."""
TIMESTEP = 0.0005
"""Simulation step of the exported model (s)."""
EQUALITY_SOLREF = (0.001, 1.0)
"""(time constant s, damping ratio) of every equality constraint."""
EQUALITY_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
"""MuJoCo's impedance (dmin, dmax, width, midpoint, power) of every equality constraint."""
FRICTION_SOLREF = (0.001, 1.0)
"""(time constant s, damping ratio) of the actuated joints' dry friction (``frictionloss``): as
stiff as the loops (MuJoCo's default, 0.02 s, let a carriage under half its Coulomb force creep
0.7 mm in 0.25 s)."""
BODY_PARAMETERS = {
    "long": ("ml", "Ilxx", "Ilyy", "Ilzz"),
    "short": ("ms", "Isxx", "Isyy", "Iszz"),
    "telescopic": ("mt", "Itxx", "Ityy", "Itzz"),
}
"""Link body type -> its named parameters (mass kg, inertia about the centre of mass kg·m²)."""
MINIMUM_MASS = 1e-12
"""kg: the mass of a body that has none in gtau's model (a carriage without ``ma_i``): MuJoCo
refuses moving bodies without mass."""
MINIMUM_INERTIA = 1e-12
"""kg·m²: the rotational inertia of a carriage (it only slides; MuJoCo refuses zero)."""


# -- numbers and rotations ------------------------------------------------------------------------
def _num(*values: float) -> str:
    """Numbers as MJCF text: ``repr`` of each float (round-trips exactly)."""
    return " ".join(repr(float(v)) for v in values)


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def platform_rotation(rx: float, rz: float, ry: float) -> np.ndarray:
    """R = Rx(rX)·Rz(rZ)·Ry(rY) (the platform's rotation, platform frame -> world)."""
    return _rot_x(rx) @ _rot_z(rz) @ _rot_y(ry)


def _quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    r = rotation
    trace = np.trace(r)
    candidates = [trace, r[0, 0], r[1, 1], r[2, 2]]
    k = int(np.argmax(candidates))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    quat = np.array(q)
    quat /= np.linalg.norm(quat)
    return -quat if quat[0] < 0 else quat


def _rotation_of(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z) (normalized first)."""
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def platform_angles(rotation: np.ndarray) -> tuple[float, float, float]:
    """(rX, rZ, rY) (rad) with ``rotation = Rx(rX)·Rz(rZ)·Ry(rY)`` (|rZ| < pi/2)."""
    r = rotation
    rz = math.atan2(-r[0, 1], math.hypot(r[1, 1], r[2, 1]))
    rx = math.atan2(r[2, 1], r[1, 1])
    ry = math.atan2(r[0, 2], r[0, 0])
    return rx, rz, ry


def _angle_rate_matrix(rx: float, rz: float) -> np.ndarray:
    """E with ω (world) = E·(ṙX, ṙZ, ṙY) for R = Rx(rX)·Rz(rZ)·Ry(rY)."""
    rot_x = _rot_x(rx)
    return np.column_stack([[1.0, 0.0, 0.0], rot_x[:, 2], (rot_x @ _rot_z(rz))[:, 1]])


# -- the model ------------------------------------------------------------------------------------
def _parameters(model: GantryMachine, params) -> dict[str, float]:
    """Every named parameter of ``model`` (nominal, overridden by ``params`` as everywhere in gtau)."""
    return dict(zip(model.params, model.parameter_vector(params).tolist()))


def _platform_inertial(p: dict[str, float]) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass kg, centre of mass (3,) m, inertia about it (3, 3) kg·m²) of the platform, platform
    frame, from mp, the first moments mp·c and the inertia diag(Ipxx, Ipyy, Ipzz) about the TCP."""
    mass = p["mp"]
    moments = np.array([p["mpcx"], p["mpcy"], p["mpcz"]])
    if not mass > 0:
        raise ValueError(f"params: mp = {mass!r}: the platform's mass must be positive")
    c = moments / mass
    inertia = np.diag([p["Ipxx"], p["Ipyy"], p["Ipzz"]]) - mass * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    eigenvalues = np.linalg.eigvalsh(inertia)
    if not eigenvalues.min() > 0:
        raise ValueError(
            "params: the platform's inertia about its centre of mass (Ip about the TCP minus the parallel-axis "
            f"term of mpc/mp) is not positive definite: eigenvalues {eigenvalues.tolist()} kg·m^2"
        )
    return mass, c, inertia


def _link_parameters(p: dict[str, float], name: str, body: str) -> tuple[float, tuple[float, float, float]]:
    mass_name, *inertia_names = BODY_PARAMETERS[body]
    mass, inertia = p[mass_name], tuple(p[n] for n in inertia_names)
    if not mass > 0 or min(inertia) < 0:
        raise ValueError(
            f"params: link {name}: mass {mass_name} = {mass!r} must be positive and its inertia "
            f"{dict(zip(inertia_names, inertia))} non-negative"
        )
    return mass, (inertia[0], inertia[1], inertia[2])


def _sub(parent: ET.Element, tag: str, **attributes: str) -> ET.Element:
    return ET.SubElement(parent, tag, {k.rstrip("_"): v for k, v in attributes.items()})


_TINY = _num(MINIMUM_INERTIA, MINIMUM_INERTIA, MINIMUM_INERTIA)
VISUAL = {"contype": "0", "conaffinity": "0", "group": "1"}


def _visual(parent: ET.Element, geom_type: str, rgba: str, **attributes: str) -> ET.Element:
    return _sub(parent, "geom", type=geom_type, rgba=rgba, mass="0", **VISUAL, **attributes)


def _actuator_mass(p: dict[str, float], i: int) -> float:
    mass = p.get(f"ma{i}", 0.0)
    if mass < 0:
        raise ValueError(f"params: ma{i} = {mass!r}: an actuator mass must not be negative")
    return mass


def mjcf_element(
    model: GantryMachine, params: Mapping[str, float] | Sequence[float] | None = None, friction=None
) -> ET.Element:
    """The MJCF model of ``model`` (``Gantry3``/``Gantry5``) with its parameters (nominal, overridden
    by ``params`` by name or as a full vector, as ``model.parameter_vector``), as an XML element
    (see the module docstring). ``friction`` (``gtau_runtime.friction``: a mapping, a parameter
    file or a ``Friction``) sets the actuated joints' ``damping`` (Fv, N·s/m) and
    ``frictionloss`` (Fc, N: MuJoCo's dry friction, a constraint, not the identification's smooth
    sign); the offsets Fo are a measurement bias and are left out. Bad parameters raise a
    one-line ValueError."""
    p = _parameters(model, params)
    drag = Friction.of(friction if friction is not None else {}, model.dof)

    def sliding(i: int) -> dict[str, str]:
        """The friction attributes of actuated joint q{i}."""
        out = {"damping": _num(float(drag.viscous[i - 1]))}
        if drag.coulomb[i - 1] > 0:
            out["frictionloss"] = _num(float(drag.coulomb[i - 1]))
            out["solreffriction"] = _num(*FRICTION_SOLREF)
            out["solimpfriction"] = _num(*EQUALITY_SOLIMP)
        return out

    geometry = model.link_geometry
    gravity = float(model.manifest["geometry"]["gravity"])
    telescopic = set(model.telescopic_links)
    actuated = {link: 4 + k for k, link in enumerate(model.telescopic_links)}  # link -> actuator index
    bounds = model.model["forward_kinematics"]["search_bounds"]
    x_lo, x_hi = float(bounds[0][0]), float(bounds[0][1])

    root = ET.Element("mujoco", model=f"{model.machine} {model.geometry_name}")
    _sub(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    _sub(
        root,
        "option",
        timestep=_num(TIMESTEP),
        integrator="implicitfast",
        solver="Newton",
        iterations="100",
        tolerance="1e-12",
        ls_iterations="50",
        jacobian="dense",
        gravity=_num(0.0, 0.0, -gravity),
    )
    visual = _sub(root, "visual")
    _sub(visual, "global", offwidth="1280", offheight="960")
    _sub(visual, "headlight", ambient="0.35 0.35 0.35", diffuse="0.5 0.5 0.5")
    default = _sub(root, "default")
    _sub(default, "equality", solref=_num(*EQUALITY_SOLREF), solimp=_num(*EQUALITY_SOLIMP))

    mass, c, inertia = _platform_inertial(p)
    joints = {name: np.array(link.platform, dtype=float) for name, link in geometry.items()}
    hull = [v + dz for v in joints.values() for dz in (np.array([0, 0, 0.005]), np.array([0, 0, -0.005]))]
    asset = _sub(root, "asset")
    _sub(asset, "mesh", name="platform", vertex=_num(*np.concatenate(hull)))
    _sub(
        asset,
        "texture",
        name="grid",
        type="2d",
        builtin="checker",
        width="512",
        height="512",
        rgb1="0.82 0.84 0.86",
        rgb2="0.7 0.72 0.75",
    )
    _sub(
        asset,
        "texture",
        name="sky",
        type="skybox",
        builtin="gradient",
        width="512",
        height="512",
        rgb1="0.9 0.93 0.97",
        rgb2="0.6 0.65 0.7",
    )
    _sub(asset, "material", name="grid", texture="grid", texrepeat="8 8")

    world = _sub(root, "worldbody")
    _sub(world, "light", name="sun", pos=_num(0.5 * (x_lo + x_hi), 0.3, 4.0), dir="0 0 -1", directional="true")
    floor = min(link.carriage[1] for link in geometry.values()) - 0.1
    _visual(
        world,
        "plane",
        "1 1 1 1",
        name="floor",
        pos=_num(0.5 * (x_lo + x_hi), 0.3, floor),
        size="3 3 0.05",
        material="grid",
    )
    carriages = np.array([link.carriage for link in geometry.values()])  # (Y, Z) of the joints
    centre = np.array([0.5 * (x_lo + x_hi), *carriages.mean(axis=0)])
    size = max(x_hi - x_lo, *np.ptp(carriages, axis=0))
    _sub(
        world,
        "camera",
        name="overview",
        mode="targetbodycom",
        target="platform",
        pos=_num(*(centre + size * np.array([0.73, -1.13, 0.53]))),
    )
    tracks = sorted({link.track for link in geometry.values()})
    for track in tracks:
        names = [n for n, link in geometry.items() if link.track == track]
        y, z = np.mean([geometry[n].carriage for n in names], axis=0)
        _visual(
            world,
            "box",
            "0.35 0.35 0.38 1",
            name=f"track{track}",
            pos=_num(0.5 * (x_lo + x_hi), y, z),
            size=_num(0.5 * (x_hi - x_lo), 0.03, 0.03),
        )
    for track in tracks:
        ma = _actuator_mass(p, track)
        zero = float(model.encoder_offsets[track - 1])  # the slide joint reads the encoder
        carriage = _sub(world, "body", name=f"carriage{track}", pos=_num(zero, 0.0, 0.0))
        _sub(carriage, "inertial", pos="0 0 0", mass=_num(max(ma, MINIMUM_MASS)), diaginertia=_TINY)
        _sub(carriage, "joint", name=f"q{track}", type="slide", axis="1 0 0", **sliding(track))
        names = [n for n, link in geometry.items() if link.track == track]
        ys = [geometry[n].carriage[0] for n in names]
        zs = [geometry[n].carriage[1] for n in names]
        _visual(
            carriage,
            "box",
            "0.15 0.15 0.18 1",
            name=f"carriage{track}",
            pos=_num(0.0, 0.5 * (min(ys) + max(ys)), 0.5 * (min(zs) + max(zs))),
            size=_num(0.07, 0.5 * (max(ys) - min(ys)) + 0.05, 0.5 * (max(zs) - min(zs)) + 0.05),
        )
        for name in names:
            link = geometry[name]
            length = float(link.length)
            m, (ixx, iyy, izz) = _link_parameters(p, name, link.body)
            body = _sub(carriage, "body", name=name, pos=_num(link.carriage_offset, *link.carriage))
            _sub(body, "joint", name=f"{name}_theta", type="hinge", axis="1 0 0")
            _sub(body, "joint", name=f"{name}_phi", type="hinge", axis="0 1 0")
            if name in telescopic:  # tube, rod and centre body (module docstring)
                index = actuated[name]
                alpha, gamma = 0.5 * (1.0 - TELESCOPIC_CENTRE), TELESCOPIC_CENTRE
                part = _num(alpha * ixx, alpha * iyy, alpha * izz)
                _sub(body, "inertial", pos=_num(0, 0, 0.5 * length), mass=_num(alpha * m), diaginertia=part)
                _visual(
                    body,
                    "capsule",
                    "0.2 0.45 0.75 1",
                    name=f"{name}_tube",
                    size="0.025",
                    fromto=_num(0, 0, 0, 0, 0, 0.55 * length),
                )
                rod = _sub(body, "body", name=f"{name}_rod", pos=_num(0, 0, model.encoder_offsets[index - 1]))
                armature = _actuator_mass(p, index) - 0.5 * alpha * m
                _sub(
                    rod,
                    "joint",
                    name=f"q{index}",
                    type="slide",
                    axis="0 0 1",
                    armature=_num(armature),
                    **sliding(index),
                )
                _sub(rod, "inertial", pos=_num(0, 0, -0.5 * length), mass=_num(alpha * m), diaginertia=part)
                _visual(
                    rod,
                    "capsule",
                    "0.55 0.7 0.85 1",
                    name=f"{name}_rod",
                    size="0.014",
                    fromto=_num(0, 0, -0.55 * length, 0, 0, 0),
                )
                _sub(rod, "site", name=f"{name}_end", pos="0 0 0", size="0.015")
                centre_body = _sub(rod, "body", name=f"{name}_centre", pos="0 0 0")
                _sub(centre_body, "joint", name=f"{name}_half", type="slide", axis="0 0 1")
                _sub(
                    centre_body,
                    "inertial",
                    pos="0 0 0",
                    mass=_num(gamma * m),
                    diaginertia=_num(gamma * ixx, gamma * iyy, gamma * izz),
                )
            else:
                _sub(body, "inertial", pos=_num(0, 0, 0.5 * length), mass=_num(m), diaginertia=_num(ixx, iyy, izz))
                _visual(
                    body,
                    "capsule",
                    "0.2 0.45 0.75 1",
                    name=f"{name}_link",
                    size="0.02",
                    fromto=_num(0, 0, 0, 0, 0, length),
                )
                _sub(body, "site", name=f"{name}_end", pos=_num(0, 0, length), size="0.015")

    platform = _sub(world, "body", name="platform", pos=_num(*centre))
    _sub(platform, "freejoint", name="platform")
    values = inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    _sub(platform, "inertial", pos=_num(*c), mass=_num(mass), fullinertia=_num(*values))
    _visual(platform, "mesh", "0.95 0.55 0.15 0.85", name="platform", mesh="platform")
    _sub(platform, "site", name="tcp", pos="0 0 0", size="0.02", rgba="0.85 0.1 0.1 1")
    for name, b in joints.items():
        _sub(platform, "site", name=f"{name}_joint", pos=_num(*b), size="0.012")

    equality = _sub(root, "equality")
    for copy in range(LOOP_COPIES):
        for name in geometry:
            _sub(equality, "connect", name=f"loop_{name}{copy + 1}", site1=f"{name}_end", site2=f"{name}_joint")
    for copy in range(LOOP_COPIES):
        for name in model.telescopic_links:
            _sub(
                equality,
                "joint",
                name=f"half_{name}{copy + 1}",
                joint1=f"{name}_half",
                joint2=f"q{actuated[name]}",
                polycoef=_num(0.0 - 0.5 * model.encoder_offsets[actuated[name] - 1], -0.5, 0, 0, 0),
            )
    actuator = _sub(root, "actuator")
    for i in range(1, model.dof + 1):
        _sub(actuator, "motor", name=f"q{i}", joint=f"q{i}", gear="1", ctrllimited="false")
    home = np.array([0.5 * (lo + hi) for lo, hi in (model.workspace[a] for a in model.axes)])
    qpos, _ = mjcf_state(model, home, np.zeros(model.dof))
    keyframe = _sub(root, "keyframe")
    _sub(keyframe, "key", name="home", qpos=_num(*qpos))
    ET.indent(root)
    return root


def mjcf_string(
    model: GantryMachine, params: Mapping[str, float] | Sequence[float] | None = None, friction=None
) -> str:
    """The MJCF text of ``mjcf_element(model, params, friction)``."""
    return ET.tostring(mjcf_element(model, params, friction), encoding="unicode") + "\n"


def _compile(text: str, where: str = "params") -> Any:
    """``mujoco.MjModel`` of MJCF text; MuJoCo's refusal as a one-line ValueError starting with
    ``where`` (the argument or the file it would be written to)."""
    import mujoco  # type: ignore[import-untyped,import-not-found,unused-ignore]

    try:
        return mujoco.MjModel.from_xml_string(text)
    except (ValueError, mujoco.FatalError) as err:
        reason = " ".join(str(err).split())
        if where == "params":
            raise ValueError(f"params: MuJoCo refuses the exported model: {reason}") from None
        raise ValueError(
            f"{where}: not written: MuJoCo refuses the exported model ({reason}); its parameters (params=) or "
            "geometry make no model MuJoCo accepts"
        ) from None


def load(model: GantryMachine, params: Mapping[str, float] | Sequence[float] | None = None, friction=None) -> Any:
    """The exported model compiled by MuJoCo: a ``mujoco.MjModel`` (``friction``: see
    ``mjcf_element``). A model MuJoCo refuses (e.g. link inertias violating the triangle
    inequality) raises a one-line ValueError."""
    return _compile(mjcf_string(model, params, friction))


def mjcf(
    model: GantryMachine,
    path: str | os.PathLike,
    params: Mapping[str, float] | Sequence[float] | None = None,
    friction=None,
) -> Path:
    """Write the MJCF model of ``model`` (see the module docstring) to ``path``, whole or not at
    all; returns the path. ``params`` overrides the nominal parameters by name (``model.params``:
    mp, ..., ma1..man) or gives all. The file is read back before it is renamed into place:
    MuJoCo must load the text read from it (``MjModel.from_xml_string``), else a ValueError names
    the file and nothing is written (``_write_loaded``)."""
    path = check_output(Path(path), None)  # before the work: a path that cannot be written
    text = mjcf_string(model, params, friction)
    return _write_loaded(path, text.encode("utf-8"))


def _write_loaded(path: Path, data: bytes) -> Path:
    """``tables.atomic_write`` of MJCF ``data`` with a read-back: the temporary file beside
    ``path``, once written and closed, is read again and compiled by MuJoCo (``_compile``) before
    it is renamed over ``path``. On any failure the temporary file is removed and an existing
    ``path`` stays as it was (a ValueError naming ``path`` when MuJoCo refuses the model)."""
    path = check_output(path, None)
    token = secrets.token_hex(6)
    temporary = path.with_name(f".{path.name}.{token}.tmp")
    if len(os.fsencode(temporary.name)) > _name_max(path.parent):  # a long name: a short temporary one
        temporary = path.with_name(f".gtau-{token}.tmp")
    descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(descriptor, "wb") as stream:
            stream.write(data)
        back = temporary.read_bytes()
        if back != data:
            raise ValueError(f"{path}: not written: the file read back differs from what was written")
        _compile(back.decode("utf-8"), str(path))
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path


# -- state ----------------------------------------------------------------------------------------
def _layout(model: GantryMachine) -> list[tuple[str, str]]:
    """(joint name, type) in MuJoCo's order (the bodies' depth-first order of ``mjcf_element``)."""
    out = []
    geometry = model.link_geometry
    for track in sorted({link.track for link in geometry.values()}):
        out.append((f"q{track}", "slide"))
        for name, link in geometry.items():
            if link.track != track:
                continue
            out += [(f"{name}_theta", "hinge"), (f"{name}_phi", "hinge")]
            if name in model.telescopic_links:
                out += [(f"q{4 + model.telescopic_links.index(name)}", "slide"), (f"{name}_half", "slide")]
    out.append(("platform", "free"))
    return out


def joint_names(model: GantryMachine) -> tuple[str, ...]:
    """The exported model's joints in qpos/qvel order (the platform's free joint last: 7 qpos, 6 qvel)."""
    return tuple(name for name, _ in _layout(model))


def _state(model: GantryMachine, x, xd) -> tuple[np.ndarray, np.ndarray]:
    from gtau_runtime.machine import _as_samples

    x, single = _as_samples("x", x, model.dof)
    xd, single_xd = _as_samples("xd", xd, model.dof)
    if not (single and single_xd):
        raise ValueError(f"x, xd: expected one state, each of shape ({model.dof},), got {x.shape} and {xd.shape}")
    return x[0], xd[0]


def mjcf_state(model: GantryMachine, x, xd) -> tuple[np.ndarray, np.ndarray]:
    """(qpos, qvel) of the exported model at the task-space state x (n,) (m, rad), xd (n,)
    (m/s, rad/s): carriages and telescopic lengths q and q̇ = (dq/dx)·ẋ from gtau's inverse
    kinematics and Jacobians, the passive angles (phi, theta) of every link from the inverse
    kinematics and their rates from the links' direction rates, the platform's position (TCP),
    quaternion of R = Rx(rX)·Rz(rZ)·Ry(rY), linear velocity (world) and angular velocity
    (platform frame, as MuJoCo's free joint). Order: ``joint_names(model)``."""
    x, xd = _state(model, x, xd)
    ik = model.inverse_kinematics(x, full=True)
    jac = model.jacobians(x)
    with np.errstate(all="ignore"):  # rates beyond the float range: refused below, by name
        qpos, qvel = _joint_state(model, x, xd, ik, jac)
    if not np.isfinite(qpos).all():
        raise ValueError(f"x: the joint positions at {x.tolist()} are not finite")
    if not np.isfinite(qvel).all():
        raise ValueError(f"xd: {_short_list(xd)} gives joint rates beyond the float range")
    return qpos, qvel


def _short_list(values: np.ndarray) -> str:
    """A vector for a message: its entries to 6 significant digits, on one line."""
    return "[" + ", ".join(f"{float(v):.6g}" for v in np.ravel(values)[:8]) + (", ...]" if np.size(values) > 8 else "]")


def _joint_state(model: GantryMachine, x: np.ndarray, xd: np.ndarray, ik, jac) -> tuple[np.ndarray, np.ndarray]:
    """(qpos, qvel) of ``mjcf_state`` from the pose's inverse kinematics and Jacobians."""
    qd = jac.inverse_robot @ xd
    ryd = float(jac.ry_gradient @ xd)
    (rx, rz), (rxd, rzd) = model._tilt(x, xd)
    rotation = platform_rotation(rx, rz, float(ik.rY))
    omega = _angle_rate_matrix(rx, rz) @ np.array([rxd, rzd, ryd])
    values: dict[str, tuple[list[float], list[float]]] = {}
    for i in range(model.dof):
        values[f"q{i + 1}"] = ([float(ik.q[i])], [float(qd[i])])
    joints = model.carriage_joints(ik.q)
    for k, (name, link) in enumerate(model.link_geometry.items()):
        a = joints[name]
        b = rotation @ np.asarray(link.platform, dtype=float)
        p = x[:3] + b
        ad = np.array([qd[link.track - 1], 0.0, 0.0])
        pd = xd[:3] + np.cross(omega, b)
        length = float(np.linalg.norm(p - a))
        u = (p - a) / length
        ud = (pd - ad - float(np.dot(u, pd - ad)) * u) / length
        phi, theta = float(ik.phi[k]), float(ik.theta[k])
        phid = ud[0] / math.cos(phi)
        thetad = (u[1] * ud[2] - u[2] * ud[1]) / (u[1] ** 2 + u[2] ** 2)
        values[f"{name}_theta"] = ([theta], [thetad])
        values[f"{name}_phi"] = ([phi], [phid])
        if name in model.telescopic_links:
            i = 4 + model.telescopic_links.index(name)
            length = values[f"q{i}"][0][0] + model.encoder_offsets[i - 1]  # the reading's true length
            values[f"{name}_half"] = ([-0.5 * length], [-0.5 * values[f"q{i}"][1][0]])
    values["platform"] = (
        [*x[:3].tolist(), *_quaternion(rotation).tolist()],
        [*xd[:3].tolist(), *(rotation.T @ omega).tolist()],
    )
    names = joint_names(model)
    qpos = np.array([v for name in names for v in values[name][0]])
    qvel = np.array([v for name in names for v in values[name][1]])
    return qpos, qvel


def _platform_slices(model: GantryMachine) -> tuple[int, int]:
    """(qpos index, qvel index) of the platform's free joint."""
    layout = _layout(model)
    sizes = {"slide": (1, 1), "hinge": (1, 1), "free": (7, 6)}
    return sum(sizes[kind][0] for _, kind in layout[:-1]), sum(sizes[kind][1] for _, kind in layout[:-1])


def state_sizes(model: GantryMachine) -> tuple[int, int]:
    """(nq, nv): the lengths of the exported model's ``qpos`` and of ``qvel`` (and ``qacc``)."""
    sizes = {"slide": (1, 1), "hinge": (1, 1), "free": (7, 6)}
    layout = _layout(model)
    return sum(sizes[kind][0] for _, kind in layout), sum(sizes[kind][1] for _, kind in layout)


def _state_vector(name: str, value, size: int) -> np.ndarray:
    """``value`` as a finite float64 vector of ``size`` entries, or a ValueError naming ``name``."""
    from gtau_runtime.machine import _real_array

    expected = f"one state of {size} entries (in the order of export.joint_names)"
    array = _real_array(name, value, expected)
    if array.shape != (size,):
        raise ValueError(f"{name}: expected {expected}, got shape {array.shape}")
    with np.errstate(over="ignore", invalid="ignore"):  # a long double beyond float64: inf, refused below
        array = np.array(array, dtype=np.float64)
    bad = ~np.isfinite(array)
    if bad.any():
        raise ValueError(f"{name}: entry {int(np.argmax(bad))} is not finite: {_short_list(array)}")
    return array


def _platform_rotation(model: GantryMachine, qpos: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(R, rX, rZ) of the platform's quaternion in ``qpos`` (normalized), or a ValueError naming ``qpos``."""
    i, _ = _platform_slices(model)
    quat = qpos[i + 3 : i + 7]
    largest = float(np.abs(quat).max())
    if not largest > 0:
        raise ValueError(f"qpos: the platform's quaternion (entries {i + 3}..{i + 6}) is zero: {_short_list(quat)}")
    rotation = _rotation_of(quat / largest)  # scaled first: its norm does not overflow
    rx, rz, _ = platform_angles(rotation)
    return rotation, rx, rz


def _solve_rates(name: str, e: np.ndarray, b: np.ndarray) -> np.ndarray:
    """E⁻¹·b, finite, or a ValueError naming ``name`` (the argument whose size made it overflow, or
    ``qpos`` where E is singular: rZ = ±90°, where the angles' rates are undefined)."""
    with np.errstate(all="ignore"):
        try:
            out = np.linalg.solve(e, b)
        except np.linalg.LinAlgError:
            out = None
    if out is None or abs(np.linalg.det(e)) < 1e-12:
        raise ValueError("qpos: the platform's rotation has rZ = ±90° (R = Rx·Rz·Ry): the angles' rates are undefined")
    if not np.isfinite(out).all():
        raise ValueError(f"{name}: the platform's {_short_list(b)} gives angle rates beyond the float range")
    return out


def task_state(model: GantryMachine, qpos, qvel) -> tuple[np.ndarray, np.ndarray]:
    """The task-space state (x (n,) m, rad; ẋ (n,) m/s, rad/s) of the exported model's state
    ``qpos`` (nq,), ``qvel`` (nv,) (``state_sizes``; MuJoCo's ``data.qpos``, ``data.qvel``): the
    platform's TCP position and velocity, and on the 5-DOF machine (rX, rZ) of its rotation
    R = Rx(rX)·Rz(rZ)·Ry(rY) and their rates."""
    nq, nv = state_sizes(model)
    qpos, qvel = _state_vector("qpos", qpos, nq), _state_vector("qvel", qvel, nv)
    i, j = _platform_slices(model)
    if model.dof == 3:  # the TCP's position and velocity: the rotation's rates are no task coordinates
        return qpos[i : i + 3].copy(), qvel[j : j + 3].copy()
    rotation, rx, rz = _platform_rotation(model, qpos)
    with np.errstate(all="ignore"):
        omega = rotation @ qvel[j + 3 : j + 6]
    if not np.isfinite(omega).all():
        raise ValueError(f"qvel: the platform's angular velocity {_short_list(qvel[j + 3 : j + 6])} overflows")
    rates = _solve_rates("qvel", _angle_rate_matrix(rx, rz), omega)
    x = np.array([*qpos[i : i + 3], rx, rz])
    xd = np.array([*qvel[j : j + 3], rates[0], rates[1]])
    return x[: model.dof], xd[: model.dof]


def task_acceleration(model: GantryMachine, qpos, qvel, qacc) -> np.ndarray:
    """ẍ (n,) in m/s², rad/s² of the exported model's acceleration ``qacc`` (nv,) (MuJoCo's
    ``data.qacc``) at its state ``qpos`` (nq,), ``qvel`` (nv,): the TCP's acceleration (the free
    joint's linear part, world frame) and on the 5-DOF machine (r̈X, r̈Z) from the angular
    acceleration α = R·ω̇_b: r̈ = E⁻¹·(α − Ė·ṙ) with ω = E·(ṙX, ṙZ, ṙY)."""
    nq, nv = state_sizes(model)
    qpos, qvel = _state_vector("qpos", qpos, nq), _state_vector("qvel", qvel, nv)
    qacc = _state_vector("qacc", qacc, nv)
    i, j = _platform_slices(model)
    if model.dof == 3:
        return qacc[j : j + 3].copy()
    rotation, rx, rz = _platform_rotation(model, qpos)
    e = _angle_rate_matrix(rx, rz)
    with np.errstate(all="ignore"):
        omega = rotation @ qvel[j + 3 : j + 6]
    if not np.isfinite(omega).all():
        raise ValueError(f"qvel: the platform's angular velocity {_short_list(qvel[j + 3 : j + 6])} overflows")
    rxd, rzd, ryd = _solve_rates("qvel", e, omega)
    with np.errstate(all="ignore"):
        alpha = rotation @ qacc[j + 3 : j + 6]
        omega_xz = rxd * e[:, 0] + rzd * e[:, 1]
        e_dot_rate = rzd * np.cross(rxd * e[:, 0], e[:, 1]) + ryd * np.cross(omega_xz, e[:, 2])
        b = alpha - e_dot_rate
    if not np.isfinite(b).all():
        raise ValueError(
            "qvel, qacc: the platform's angular motion overflows (rates or accelerations beyond any machine)"
        )
    angular = _solve_rates("qacc", e, b)
    return np.array([*qacc[j : j + 3], angular[0], angular[1]])


# -- picture --------------------------------------------------------------------------------------
def _png(image: np.ndarray) -> bytes:
    """An (H, W, 3) uint8 RGB image as PNG bytes (zlib, no further dependency)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    height, width, _ = image.shape
    rows = b"".join(b"\x00" + image[r].tobytes() for r in range(height))
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(rows, 6)) + chunk(b"IEND", b"")


def _pixels(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 16 <= value <= 8192:
        raise ValueError(f"{name}: expected a number of pixels from 16 to 8192, got {value!r}")
    return int(value)


def render(model: GantryMachine, x=None, params=None, width: int = 960, height: int = 720) -> np.ndarray:
    """An (height, width, 3) uint8 picture of the exported machine at pose ``x`` (default the
    workspace centre) from the camera ``overview``, by MuJoCo's offscreen renderer. Needs an
    offscreen OpenGL context: ``MUJOCO_GL=egl`` (defaulted here) or ``osmesa``, set before mujoco
    is first imported; without one MuJoCo's error is raised as a one-line RuntimeError."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco  # type: ignore[import-untyped,import-not-found,unused-ignore]

    if x is None:
        x = np.array([0.5 * (lo + hi) for lo, hi in (model.workspace[a] for a in model.axes)])
    width, height = _pixels("width", width), _pixels("height", height)
    mj_model = load(model, params)
    mj_model.vis.global_.offwidth = max(width, mj_model.vis.global_.offwidth)
    mj_model.vis.global_.offheight = max(height, mj_model.vis.global_.offheight)
    data = mujoco.MjData(mj_model)
    data.qpos[:], data.qvel[:] = mjcf_state(model, x, np.zeros(model.dof))
    mujoco.mj_forward(mj_model, data)
    try:
        renderer = mujoco.Renderer(mj_model, height, width)
    except Exception as err:  # no OpenGL context: MuJoCo's reason, on one line
        reason = " ".join(str(err).split())
        raise RuntimeError(
            f"picture: no offscreen OpenGL (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {reason}"
        ) from None
    try:
        renderer.update_scene(data, camera="overview")
        return np.array(renderer.render(), dtype=np.uint8)
    finally:
        renderer.close()


def picture(
    model: GantryMachine, path: str | os.PathLike, x=None, params=None, width: int = 960, height: int = 720
) -> Path:
    """Render the exported machine (``render``) and write it to ``path`` as PNG, atomically."""
    if Path(path).suffix.lower() != ".png":
        raise ValueError(f"{path}: expected a .png file name")
    image = render(model, x, params, width, height)
    return atomic_write(Path(path), lambda stream: stream.write(_png(image)))
