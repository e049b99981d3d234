"""The barycentric parameterization: ten standard parameters per rigid body, no symmetry assumed.

Every rigid body of the machine has its own parameters (``BARYCENTRIC_FIELDS``): mass ``m``
(kg), first moments ``m·c = (mx, my, mz)`` (kg·m) and the inertia tensor about its frame's
origin ``(Ixx, Ixy, Ixz, Iyy, Iyz, Izz)`` (kg·m^2), both in the body frame. The bodies:

* ``platform``: the TCP frame (origin at the TCP, platform rotation ``Rx(rX)·Rz(rZ)·Ry(rY)``);
* a stiff link ``A``..``F`` (all six in the 3-DOF machine, whose telescopic links are locked):
  origin at the carriage joint, link frame ``Rx(theta)·Ry(phi)`` with z along the link;
* a telescopic link of the 5-DOF machine is two bodies, ``B_tube`` (origin at the carriage
  joint) and ``B_rod`` (origin at the platform joint, sliding in the tube), both in the link
  frame. The named model's telescopic link, whose centre of mass stays at half its current
  length, is not a rigid body; ``from_named`` gives it to the tube, rigid at its geometry
  length, and nothing to the rod.

Parameter names are ``{body}_{field}``: ``platform_mx``, ``A_Ixy``, ``D_rod_m``.
"""

from __future__ import annotations

import sympy as sp

from codegen.geometry import LINK_TRACKS, Geometry, actuator_parameters, machine_parameters
from codegen.link_dynamics import BARYCENTRIC_FIELDS
from codegen.variants import MachineVariant

PLATFORM = "platform"


def link_body(link: str, role: str) -> str:
    """The machine body of leg-local body ``role`` (``link``, ``tube``, ``rod``) of ``link``."""
    return link if role == "link" else f"{link}_{role}"


def bodies(telescopic: tuple[str, ...]) -> tuple[str, ...]:
    """The machine's rigid bodies: the platform, then the links A..F (a telescopic link, one of
    ``telescopic``: its tube and its rod)."""
    out = [PLATFORM]
    for link in LINK_TRACKS:
        if link in telescopic:
            out += [link_body(link, "tube"), link_body(link, "rod")]
        else:
            out.append(link)
    return tuple(out)


def parameter_names(telescopic: tuple[str, ...]) -> tuple[str, ...]:
    """The bodies' barycentric parameters, body by body in ``bodies`` order, ``BARYCENTRIC_FIELDS`` within."""
    return tuple(f"{body}_{field}" for body in bodies(telescopic) for field in BARYCENTRIC_FIELDS)


def regression_names(variant: MachineVariant) -> tuple[str, ...]:
    """The barycentric regressor's columns: the bodies' parameters, then the actuator masses
    ``ma1`` .. ``ma_n`` (shared with the named parameterization: an actuator is a point mass on its axis)."""
    return parameter_names(variant.telescopic) + actuator_parameters(variant.dof)


def body_frames(variant: MachineVariant) -> dict[str, str]:
    """Body -> where its frame is (for the manifest and the docs)."""
    frames = {}
    for body in bodies(variant.telescopic):
        if body == PLATFORM:
            frames[body] = "TCP frame: origin at the TCP, axes turned by Rx(rX)·Rz(rZ)·Ry(rY)"
        elif body.endswith("_rod"):
            frames[body] = "link frame at the platform joint: z along the link, axes Rx(theta)·Ry(phi)"
        else:
            frames[body] = "link frame at the carriage joint: z along the link, axes Rx(theta)·Ry(phi)"
    return frames


def from_named(geometry: Geometry, variant: MachineVariant) -> sp.Matrix:
    """The linear map (``regression_names`` x named) of the named parameters (``[inertial]``'s 19,
    then the actuator masses, which map to themselves) to the barycentric ones: a link of mass m
    and length L with its centre of mass at L/2 has first moment m·L/2 along z and, about its
    carriage joint, ``Ixx + m·L²/4``, ``Iyy + m·L²/4``, ``Izz``."""
    names = regression_names(variant)
    named = machine_parameters(variant.dof)
    column = {name: k for k, name in enumerate(named)}
    row = {name: k for k, name in enumerate(names)}
    matrix = sp.zeros(len(names), len(named))
    for name in actuator_parameters(variant.dof):
        matrix[row[name], column[name]] = 1
    for field, parameter in (("m", "mp"), ("mx", "mpcx"), ("my", "mpcy"), ("mz", "mpcz")):
        matrix[row[f"{PLATFORM}_{field}"], column[parameter]] = 1
    for field, parameter in (("Ixx", "Ipxx"), ("Iyy", "Ipyy"), ("Izz", "Ipzz")):
        matrix[row[f"{PLATFORM}_{field}"], column[parameter]] = 1
    for link in LINK_TRACKS:
        body = link_body(link, "tube") if link in variant.telescopic else link
        mass, ixx, iyy, izz = geometry.links[link].body_parameters
        length = geometry.links[link].length
        matrix[row[f"{body}_m"], column[mass]] = 1
        matrix[row[f"{body}_mz"], column[mass]] = length / 2
        matrix[row[f"{body}_Ixx"], column[ixx]] = 1
        matrix[row[f"{body}_Ixx"], column[mass]] = length**2 / 4
        matrix[row[f"{body}_Iyy"], column[iyy]] = 1
        matrix[row[f"{body}_Iyy"], column[mass]] = length**2 / 4
        matrix[row[f"{body}_Izz"], column[izz]] = 1
    return matrix
