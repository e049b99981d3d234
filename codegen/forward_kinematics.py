"""Forward kinematics: the six loop-closure constraints (thesis eq. 4.1) and the Newton solver.

The unknown is the platform *pose* ``z = (X, Y, Z, [rX, rZ,] rY)``: the task coordinates and rY
(m, rad), R = Rx(rX)·Rz(rZ)·Ry(rY). Given the actuator positions q, link k closes when

    r_k(z, q) = |TCP + R·b_k - a_k(q)|^2 - L_k^2 = 0,        a_k = (q[track_k], Y_k, Z_k),

with L_B = q4 and L_D = q5 on the 5-DOF machine (eq. 4.1b, d); 4.1c's ``Y3c`` in the Z term is
read as ``Z3c``. On an as-built geometry q is an encoder reading: a_k's X is ``q[track_k] +
e_track + o_k`` (encoder offset, carriage_offset) and a telescopic length ``q + e``. Stage
``constraint_residuals`` holds r (m^2), stage ``constraint_jacobian`` dr/dz (m and m^2/rad),
both exact and polynomial in the pose's cosines and sines.

The solver itself (damped Newton in the kernel, bounds of eq. 4.2–4.3, seeds, verification,
the branch search and continuation) is template code; this module derives the constraint kernel
and the solver's constants (``ForwardKinematicsSolver``).

Several poses may reproduce one q: the direct kinematics of a parallel machine has several
solutions. They lie in different *aspects*, regions of the pose space bounded by the
singularities where the Newton matrix dr/dz is singular (type-2 singularities); the sign of
det(dr/dz) tells them apart. A cold start therefore, after its first solution, searches the
other side along the least singular direction of dr/dz (``BRANCH_STEPS``) and flags the sample
``ambiguous`` when it finds a second pose, returning the one in the nominal aspect (the sign at
the workspace centre). A warm start stays in the aspect of its guess: Newton from the guess, else
continuation in q from the guess's own actuator positions, else a cold start.

Newton is square: the 5-DOF machine has six unknowns and six constraints; on the 3-DOF machine
B and D are translated copies of A and C (locked lengths), so Newton runs on the four
independent rows F, A, C, E and all six are verified.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import sympy as sp

from codegen.geometry import LINK_TRACKS, Geometry
from codegen.graph import Graph, Tangent
from codegen.kernel import Argument, KernelSpec
from codegen.rotations import rot_x, rot_y, rot_z
from codegen.variants import MachineVariant

LINK_ORDER = tuple(LINK_TRACKS)
"""Links A..F: the order of the constraint residuals."""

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
"""Numba batch calls solve chunks of this many samples in parallel, each chunk warm-started from
its first sample; afterwards each chunk's first sample is re-solved from its predecessor's pose,
and a chunk whose start differs is solved again in order: the result is that of one sequential
warm-started pass (as in C)."""
SOLVER_OUTPUTS = (("residual", (6,)), ("iterations", (1,)), ("ambiguous", (1,)))
"""Outputs of ``forward_kinematics`` after q and pose, in argument order (the manifest lists them
for the runtime): loop-closure residuals (m^2), Newton iterations, 1.0 where ambiguous."""
DISTINCT = 1e-6
"""Two solutions are distinct poses when some coordinate differs by more than this (m, rad)."""
BRANCH_STEPS = (0.1, -0.1, 0.3, -0.3, 0.6, -0.6)
"""Cold start: after the first solution p, Newton from p + s·v for these s (m, rad along the unit
vector v), v the least singular direction of dr/dz at p: where the direct kinematics has a
second solution it lies across the singularity that direction points to."""
BRANCH_ITERATIONS = 15
"""Newton iterations of each branch-search start (quadratic convergence takes a few from a start
that close; a start heading for a bound or a fold stops early)."""
INVERSE_ITERATIONS = 8
"""Inverse iterations for v (each shrinks the other directions by (sigma_min/sigma)^2)."""
CONTINUATION_STEPS = 8
"""Warm start: when Newton from the guess fails or leaves its aspect, q is moved from the guess's
own actuator positions to the target in this many equal steps, Newton after each."""
GRID_LEVELS = 3
"""Cold-start seeds after the workspace centre and corners: a grid of this many levels per axis
(at 1/4, 1/2, 3/4 of the search bounds) over the coordinates besides X."""
TRACKED_ACTUATORS = 3
"""q1..q3 are carriage positions along X: translating the platform by d along X moves each by d
(every track is parallel to X), so each seed is shifted along X by the mean offset of q1..q3."""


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
    """Cold-start task coordinates, tried in order (shifted along X to q, rY from the inverse
    kinematics of each): the workspace centre, the corners of the nominal workspace box
    (rX = rZ = 0), then the ``GRID_LEVELS`` grid over the search bounds."""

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
            "distinct": DISTINCT,
            "branch_steps": list(BRANCH_STEPS),
            "branch_iterations": BRANCH_ITERATIONS,
            "inverse_iterations": INVERSE_ITERATIONS,
            "continuation_steps": CONTINUATION_STEPS,
            "tracked": TRACKED_ACTUATORS,
            "not_converged": STATUS_NOT_CONVERGED,
            "other_assembly": STATUS_OTHER_ASSEMBLY,
            "problem": self.problem_fields(),
        }

    def problem_fields(self) -> list[tuple[str, str]]:
        """The fields of the Python ``solvers.FkProblem`` in order, each with its value as the
        generated module writes it (chunk and status codes: the module's named constants)."""
        seeds = "".join(f"\n            {list(s)!r}," for s in self.seeds)
        scalars: dict[str, float] = {
            "converged": CONVERGED,
            "residual_tolerance": RESIDUAL_TOLERANCE,
            "round_trip_tolerance": ROUND_TRIP_TOLERANCE,
            "distinct": DISTINCT,
            "max_iterations": MAX_ITERATIONS,
            "max_halvings": MAX_HALVINGS,
            "branch_iterations": BRANCH_ITERATIONS,
            "inverse_iterations": INVERSE_ITERATIONS,
            "continuation_steps": CONTINUATION_STEPS,
            "tracked": TRACKED_ACTUATORS,
        }
        return [
            ("rows", f"np.array({list(self.newton_rows)!r})"),
            ("lower", f"np.array({list(self.lower)!r})"),
            ("upper", f"np.array({list(self.upper)!r})"),
            ("seeds", f"np.array(\n        [{seeds}\n        ]\n    )"),
            ("branch_steps", f"np.array({list(BRANCH_STEPS)!r})"),
            *((name, repr(value)) for name, value in scalars.items()),
            ("chunk", "FK_CHUNK"),
            ("not_converged", "STATUS_NOT_CONVERGED"),
            ("other_assembly", "STATUS_OTHER_ASSEMBLY"),
        ]


def constraint_kernel(geometry: Geometry, variant: MachineVariant) -> tuple[KernelSpec, ForwardKinematicsSolver]:
    """The kernel ``constraint_residuals(q, pose) -> (residual, jacobian)`` and the solver's
    constants. The constraints live in their own small graph: their leaves (q, pose) are not the
    machine model's (x, xd, xdd, theta)."""
    coordinates = variant.coordinates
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
        if variant.platform_angles:
            rotation = rot_x(None, *trig["rX"]) * rot_z(None, *trig["rZ"]) * rotation
            rotation = g.define_matrix("R", rotation)
        residuals = []
        for name in LINK_ORDER:
            link = geometry.links[name]
            d = g.define_xyz(
                f"d_{name}",
                sp.Matrix(pose[:3])
                + rotation * sp.Matrix(link.platform)
                - sp.Matrix(
                    [q[link.track - 1] + geometry.encoder_offset(link.track - 1) + link.carriage_offset, *link.carriage]
                ),
            )
            actuator = variant.length_actuator(name)
            length = link.length if actuator is None else q[actuator] + geometry.encoder_offset(actuator)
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
    lower = [geometry.search_bounds[a][0] for a in axes[:n]]
    upper = [geometry.search_bounds[a][1] for a in axes[:n]]
    levels = [
        [lo + (hi - lo) * (k + 1) / (GRID_LEVELS + 1) for k in range(GRID_LEVELS)] for lo, hi in zip(lower, upper)
    ]
    grid = [(centre[0], *rest) for rest in itertools.product(*levels[1:])]
    solver = ForwardKinematicsSolver(
        pose_names=pose_names,
        newton_rows=tuple(sorted(LINK_ORDER.index(k) for k in variant.newton_links)),
        lower=tuple(geometry.search_bounds[a][0] for a in axes),
        upper=tuple(geometry.search_bounds[a][1] for a in axes),
        seeds=(tuple(centre), *corners, *grid),
    )
    return spec, solver
