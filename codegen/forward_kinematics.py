"""Forward kinematics: the six loop-closure constraints (thesis eq. 4.1) and the Newton solver.

The unknown is the platform *pose* ``z = (X, Y, Z, [rX, rZ,] rY)``: the task coordinates and rY
(m, rad), R = Rx(rX)·Rz(rZ)·Ry(rY). Given the actuator positions q, link k closes when

    r_k(z, q) = |TCP + R·b_k - a_k(q)|^2 - L_k^2 = 0,        a_k = (q[track_k], Y_k, Z_k),

with L_B = q4 and L_D = q5 on the 5-DOF machine (eq. 4.1b, d); 4.1c's ``Y3c`` in the Z term is
read as ``Z3c``. Stage ``constraint_residuals`` holds r (m^2), stage ``constraint_jacobian``
dr/dz (m and m^2/rad), both exact and polynomial in the pose's cosines and sines.

The solver itself (damped Newton in the kernel, bounds of eq. 4.2–4.3, seeds, verification) is
template code; this module derives the constraint kernel and the solver's constants
(``ForwardKinematicsSolver``). It is square: the 5-DOF machine has six unknowns and six
constraints; on the 3-DOF machine B and D are translated copies of A and C (locked lengths), so
Newton runs on the four independent rows F, A, C, E and all six are verified.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen.geometry import LINK_TRACKS, Geometry
from codegen.graph import Graph, Tangent
from codegen.kernel import Argument, KernelSpec
from codegen.rotations import rot_x, rot_y, rot_z

LINK_ORDER = tuple(LINK_TRACKS)
TELESCOPIC_ACTUATOR = {"B": 3, "D": 4}
"""5-DOF machine: the index into q of the length of each telescopic link (q4 = |B|, q5 = |D|)."""

CONVERGED = 1e-14
"""Newton stops when every solved residual is below this (m^2): a few roundings of |d|^2."""
RESIDUAL_TOLERANCE = 1e-12
"""A solution is accepted only when all six residuals are below this (m^2)."""
ROUND_TRIP_TOLERANCE = 1e-8
"""... and the inverse kinematics of the solution reproduces q and rY to this (m, rad): the
machine's assembly mode (every carriage ahead of its platform joints, rY the solver's root)."""
STATUS_NOT_CONVERGED = 101
STATUS_OTHER_ASSEMBLY = 102
SOLVER_STATUS = {
    STATUS_NOT_CONVERGED: "forward kinematics: no pose within the search bounds (eq. 4.2-4.3) reproduces q",
    STATUS_OTHER_ASSEMBLY: "forward kinematics: q is only reached in another assembly mode than the machine's",
}
"""Status codes of the solver (the generated kernels' domain checks count from 1)."""
MAX_ITERATIONS = 40
MAX_HALVINGS = 30
CHUNK = 1024
"""Batch calls warm-start within chunks of this many samples (each chunk starts cold)."""


@dataclass(frozen=True)
class Composite:
    """A joint-space kernel: forward kinematics, then ``joint_motion``, then ``kernel``."""

    name: str
    kernel: str
    doc: str

    def extra_inputs(self, spec: KernelSpec) -> list[Argument]:
        """The inputs of ``kernel`` besides the motion (x, xd, xdd): passed through as they are."""
        return [a for a in spec.inputs if a.name not in ("x", "xd", "xdd")]


COMPOSITES = (
    Composite(
        "inverse_dynamics_joint", "inverse_dynamics", "Actuator forces Gamma for the actuator motion (q, qd, qdd)."
    ),
    Composite(
        "regressor_joint", "regressor", "Regressor Phi (Gamma = Phi·theta) for the actuator motion (q, qd, qdd)."
    ),
    Composite(
        "regressor_barycentric_joint",
        "regressor_barycentric",
        "Barycentric regressor Phi_b (Gamma = Phi_b·theta_b) for the actuator motion (q, qd, qdd).",
    ),
)


@dataclass(frozen=True)
class ForwardKinematicsSolver:
    """Constants of the forward-kinematics kernel of one machine."""

    pose_names: tuple[str, ...]
    newton_rows: tuple[int, ...]
    """Indices (into links A..F) of the constraints Newton solves; all six are verified."""
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    """Search bounds of each pose coordinate (eq. 4.2–4.3, or the geometry's [search_bounds])."""
    seeds: tuple[tuple[float, ...], ...]
    """Cold-start task coordinates, tried in order (rY from the inverse kinematics of each): the
    workspace centre, then the corners of the nominal workspace box (rX = rZ = 0)."""

    @property
    def size(self) -> int:
        return len(self.pose_names)

    def context(self) -> dict:
        """What the solver templates read."""
        return {
            "pose_names": list(self.pose_names),
            "rows": list(self.newton_rows),
            "row_links": [LINK_ORDER[i] for i in self.newton_rows],
            "lower": list(self.lower),
            "upper": list(self.upper),
            "seeds": [list(s) for s in self.seeds],
            "m": self.size,
            "n": len(self.seeds[0]),
            "converged": CONVERGED,
            "residual_tolerance": RESIDUAL_TOLERANCE,
            "round_trip_tolerance": ROUND_TRIP_TOLERANCE,
            "max_iterations": MAX_ITERATIONS,
            "max_halvings": MAX_HALVINGS,
            "chunk": CHUNK,
            "not_converged": STATUS_NOT_CONVERGED,
            "other_assembly": STATUS_OTHER_ASSEMBLY,
        }


def constraint_kernel(geometry: Geometry, five_dof: bool) -> tuple[KernelSpec, ForwardKinematicsSolver]:
    """The kernel ``constraint_residuals(q, pose) -> (residual, jacobian)`` and the solver's
    constants. The constraints live in their own small graph: their leaves (q, pose) are not the
    machine model's (x, xd, xdd, theta)."""
    coordinates = ("X", "Y", "Z", "rX", "rZ") if five_dof else ("X", "Y", "Z")
    pose_names = (*coordinates, "rY")
    n = len(coordinates)
    g = Graph()
    q = g.leaf_vector([f"q{i + 1}" for i in range(n)])
    pose = g.leaf_vector(pose_names)
    angles = dict(zip(pose_names[3:], pose[3:]))
    with g.stage("constraint_residuals"):
        trig = {
            name: (g.define(f"c_{name}", sp.cos(a)), g.define(f"s_{name}", sp.sin(a))) for name, a in angles.items()
        }
        rotation = rot_y(None, *trig["rY"])
        if five_dof:
            rotation = rot_x(None, *trig["rX"]) * rot_z(None, *trig["rZ"]) * rotation
            rotation = g.define_matrix("R", rotation)
        residuals = []
        for name in LINK_ORDER:
            link = geometry.links[name]
            d = g.define_xyz(
                f"d_{name}",
                sp.Matrix(pose[:3])
                + rotation * sp.Matrix(link.platform)
                - sp.Matrix([q[link.track - 1], *link.carriage]),
            )
            length = q[TELESCOPIC_ACTUATOR[name]] if five_dof and name in TELESCOPIC_ACTUATOR else link.length
            residuals.append(g.define(f"residual_{name}", d.dot(d) - length**2))
    with g.stage("constraint_jacobian"):
        tangents = [Tangent(f"d{p}", {leaf: sp.S.One}, f"_d{p}") for p, leaf in zip(pose_names, pose)]
        jacobian = [[g.derivative(r, t) for t in tangents] for r in residuals]
    m = len(pose_names)
    spec = KernelSpec(
        "constraint_residuals",
        "Loop-closure residuals |p_k - a_k|^2 - L_k^2 of links A..F (eq. 4.1) and their Jacobian in the pose.",
        (
            Argument.of("q", q, (n,), "actuator positions (as the inverse kinematics returns them); m"),
            Argument.of("pose", pose, (m,), f"platform pose ({', '.join(pose_names)}); m, rad"),
        ),
        (
            Argument.of("residual", residuals, (6,), "constraint residuals of links A..F; m^2"),
            Argument.of("jacobian", jacobian, (6, m), "d residual / d pose; m, m^2/rad"),
        ),
        graph=g,
    )
    axes = [c.lower() for c in pose_names]
    workspace = geometry.workspace
    centre = [0.5 * (workspace[a][0] + workspace[a][1]) for a in axes[:n]]
    corners = [tuple(workspace[a][(k >> i) & 1] if i < 3 else 0.0 for i, a in enumerate(axes[:n])) for k in range(8)]
    solver = ForwardKinematicsSolver(
        pose_names=pose_names,
        newton_rows=tuple(range(6)) if five_dof else tuple(sorted(LINK_ORDER.index(k) for k in "ACEF")),
        lower=tuple(geometry.search_bounds[a][0] for a in axes),
        upper=tuple(geometry.search_bounds[a][1] for a in axes),
        seeds=(tuple(centre), *corners),
    )
    return spec, solver
