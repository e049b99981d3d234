"""Independent reference mechanics of the Gantry-Tau, for numerical checks of generated models.

Nothing here uses the code generator or the generated kernels: the pose is solved by Newton's
method from the link-length constraints of the geometry file, body velocities come from
high-order central finite differences *in time* of the solved positions and rotations, and the
energies are the textbook rigid-body formulas. The intended use is the power balance

    Γ(t)·q̇(t) = d/dt (T + V)(t)

of a frictionless machine, with Γ from the model under test and everything on the right-hand
side (and q̇) from this module. :func:`inverse_dynamics` gives Γ itself, independently of the
model under test (Kane's equations: Newton–Euler wrenches of every body, partial velocities by
finite differences *in the task coordinates* of the solved pose), e.g. for synthetic recordings
(``tests/reference/recording.py``).

Conventions (SI units throughout):

* World frame: X along the tracks, Z up, gravity ``g`` along -Z.
* Platform rotation ``R = Rx(rX)·Rz(rZ)·Ry(rY)``; the 3-DOF machine has rX = rZ = 0. ``rY`` is
  never an input: it follows from the constraints of links C and E (which share one carriage
  joint on track 3); the root with rY in [-pi/2, 0] is taken.
* Link K runs from its carriage joint ``a_K = (q[track], Y_K, Z_K)`` to its platform joint
  ``p_K = x_tcp + R·b_K``; its carriage is ahead in +X:
  ``q = p_x + sqrt(L² - (p_y - Y_K)² - (p_z - Z_K)²)``.
* Link frame: z along a→p, ``R_K = Rx(θ)·Ry(φ)``, ``u = R_K e_z = (sin φ, -sin θ cos φ, cos θ cos φ)``;
  centre of mass at the midpoint of a and p; inertia about it diagonal in the link frame.
* Platform: mass ``mp``, first moments ``(mpcx, mpcy, mpcz)`` about the TCP in the platform frame,
  inertia ``diag(Ipxx, Ipyy, Ipzz)`` about the TCP in the platform frame.
* Actuators (optional parameters ``ma1 .. man``, kg; absent means 0): the reflected mass of
  actuator i (carriage and drive), kinetic energy ½·ma_i·q̇_i², force ma_i·q̈_i. For i = 1..3 it
  moves along X with carriage i; on the 5-DOF machine ma4, ma5 act along the telescopic links
  B, D (q4 = |B|, q5 = |D|).

A task-space trajectory here is any callable ``t -> (N, 3)`` (X, Y, Z) or ``(N, 5)``
(X, Y, Z, rX, rZ) array; :class:`SineTrajectory` is a ready-made one with exact derivatives.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

DEFAULT_GEOMETRY = Path(__file__).resolve().parents[2] / "geometry" / "gantry_tau.toml"

LINKS = ("A", "B", "C", "D", "E", "F")
TELESCOPIC_LINKS = ("B", "D")
BODY_PARAMETERS = {
    "long": ("ml", "Ilxx", "Ilyy", "Ilzz"),
    "short": ("ms", "Isxx", "Isyy", "Iszz"),
    "telescopic": ("mt", "Itxx", "Ityy", "Itzz"),
}
PLATFORM_PARAMETERS = ("mp", "mpcx", "mpcy", "mpcz", "Ipxx", "Ipyy", "Ipzz")
PARAMETERS = PLATFORM_PARAMETERS + tuple(p for names in BODY_PARAMETERS.values() for p in names)

# 8th-order central first-derivative stencil on offsets -4..4 (in units of the step h)
STENCIL_OFFSETS = np.arange(-4, 5)
STENCIL_WEIGHTS = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0.0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])
# 8th-order central second-derivative stencil on the same offsets (in units of h²)
STENCIL2_WEIGHTS = np.array([-1 / 560, 8 / 315, -1 / 5, 8 / 5, -205 / 72, 8 / 5, -1 / 5, 8 / 315, -1 / 560])
ACTUATOR_MASS = re.compile(r"ma(\d+)")


def actuator_parameters(dof: int) -> tuple[str, ...]:
    """Names of the actuators' reflected masses (kg): ``("ma1", ..., f"ma{dof}")``."""
    return tuple(f"ma{i}" for i in range(1, dof + 1))


def actuator_masses(params: dict[str, float], dof: int) -> np.ndarray:
    """(dof,) reflected actuator masses ma_i in kg from ``params`` (absent: 0). A name ``ma{i}``
    with i > dof (or i = 0) is an error: it belongs to another machine."""
    names = actuator_parameters(dof)
    extra = sorted(k for k in params if ACTUATOR_MASS.fullmatch(k) and k not in names)
    if extra:
        raise ValueError(f"actuator mass(es) {extra} given for a machine with {dof} actuators")
    return np.array([float(params.get(name, 0.0)) for name in names])


def actuator_energy(params: dict[str, float], qd: np.ndarray) -> np.ndarray:
    """½·Σ_i ma_i·q̇_i² (J) of actuator rates qd (..., n)."""
    ma = actuator_masses(params, qd.shape[-1])
    return 0.5 * np.sum(ma * qd * qd, -1)


# -- geometry ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Link:
    name: str
    track: int  # 1, 2 or 3
    carriage: tuple[float, float]  # (Y, Z) of the carriage joint
    platform: tuple[float, float, float]  # joint in the TCP frame, platform unrotated
    length: float
    body: str  # "long" | "short" | "telescopic"


@dataclass(frozen=True)
class Geometry:
    """The parts of the geometry file the reference needs."""

    name: str
    gravity: float
    links: dict[str, Link]
    workspace: dict[str, tuple[float, float]]
    inertial: dict[str, float] = field(default_factory=dict)  # nominal parameters

    @classmethod
    def load(cls, path: str | Path | None = None) -> Geometry:
        with open(path or DEFAULT_GEOMETRY, "rb") as f:
            data = tomllib.load(f)
        links = {}
        for name in LINKS:
            d = data["links"][name]
            links[name] = Link(
                name=name,
                track=int(d["track"]),
                carriage=tuple(float(v) for v in d["carriage"]),
                platform=tuple(float(v) for v in d["platform"]),
                length=float(d["length"]),
                body=str(d["body"]),
            )
        return cls(
            name=data.get("name", ""),
            gravity=float(data["gravity"]),
            links=links,
            workspace={k: tuple(float(x) for x in v) for k, v in data["workspace"].items()},
            inertial={k: float(v) for k, v in data.get("inertial", {}).items()},
        )


# -- rotations (vectorized: angles (N,) -> matrices (N, 3, 3)) ----------------------------------
def rot_x(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def d_rot_y(a) -> np.ndarray:
    """d Ry(a) / da."""
    a = np.asarray(a, dtype=float)
    c, s, z = np.cos(a), np.sin(a), np.zeros_like(a)
    return np.stack([np.stack([-s, z, c], -1), np.stack([z, z, z], -1), np.stack([-c, z, -s], -1)], -2)


def platform_rotation(rX, rY, rZ) -> np.ndarray:
    """R = Rx(rX)·Rz(rZ)·Ry(rY)."""
    return rot_x(rX) @ rot_z(rZ) @ rot_y(rY)


def link_angles(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(φ, θ) of unit vectors u (..., 3) with u = Rx(θ)·Ry(φ)·e_z."""
    phi = np.arcsin(np.clip(u[..., 0], -1.0, 1.0))
    theta = np.arctan2(-u[..., 1], u[..., 2])
    return phi, theta


def vee(skew: np.ndarray) -> np.ndarray:
    """Axial vector of the skew-symmetric part of (..., 3, 3) matrices."""
    a = 0.5 * (skew - np.swapaxes(skew, -1, -2))
    return np.stack([a[..., 2, 1], a[..., 0, 2], a[..., 1, 0]], -1)


# -- pose --------------------------------------------------------------------------------------
@dataclass
class Pose:
    """Solved pose of N samples.

    rY (N,); R (N, 3, 3) platform rotation; tcp (N, 3); q (N, 3) carriage positions q1..q3, or
    (N, 5) with the telescopic lengths q4 = |p_B - a_B|, q5 = |p_D - a_D| appended;
    carriage / platform: link name -> (N, 3) joint points a_K / p_K; length: link -> (N,) |p_K - a_K|.
    """

    rY: np.ndarray
    R: np.ndarray
    tcp: np.ndarray
    q: np.ndarray
    carriage: dict[str, np.ndarray]
    platform: dict[str, np.ndarray]
    length: dict[str, np.ndarray]


def _carriage_x(p: np.ndarray, link: Link, length) -> np.ndarray:
    """Carriage position putting link's carriage joint at distance ``length`` ahead (+X) of p."""
    Y, Z = link.carriage
    arg = length**2 - (p[..., 1] - Y) ** 2 - (p[..., 2] - Z) ** 2
    if np.any(arg < 0):
        raise ValueError(f"link {link.name} cannot reach its track (negative square-root argument)")
    return p[..., 0] + np.sqrt(arg)


def solve_pose(
    geom: Geometry,
    X,
    Y,
    Z,
    rX=0.0,
    rZ=0.0,
    lengths: dict[str, float] | None = None,
    telescopic: bool = False,
    rY0: float = -0.7,
    check: float | None = 1e-12,
) -> Pose:
    """Solve rY and the carriage positions for TCP positions (X, Y, Z) and rotations rX, rZ.

    (rY, q3) come from Newton's method on the squared-length residuals of links C and E (on one
    carriage of track 3, at their own carriage joints), started at rY = ``rY0`` and iterated until the step stops
    shrinking (machine precision); then q1 from link F and q2 from link A. ``lengths`` overrides
    the file's link lengths by name. With ``telescopic`` the lengths of B and D are not
    constraints but outputs, appended to q as q4, q5. Unless ``check`` is None, every length
    constraint (all six links, or A, C, E, F with ``telescopic``) is asserted to hold to
    ``check`` (absolute, in m), rY to lie in [-pi/2, 0] and the carriages of C, E to be ahead.
    """
    X, Y, Z, rX, rZ = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float)) for v in (X, Y, Z, rX, rZ)))
    tcp = np.stack([X, Y, Z], -1)
    L = {k: geom.links[k].length for k in LINKS}
    if lengths:
        L.update({k: float(v) for k, v in lengths.items()})
    RxRz = rot_x(rX) @ rot_z(rZ)
    C, E = geom.links["C"], geom.links["E"]
    if E.track != C.track:
        raise ValueError("links C and E must share one carriage")
    bC, bE = np.array(C.platform), np.array(E.platform)

    def points(rY):
        R = RxRz @ rot_y(rY)
        return tcp + R @ bC, tcp + R @ bE

    # Newton on r_K(rY, q3) = |p_K(rY) - a(q3)|² - L_K², K = C, E
    rY = np.full(X.shape, rY0)
    q3 = _carriage_x(points(rY)[0], C, L["C"])
    last = np.inf
    for _ in range(100):
        pC, pE = points(rY)
        dR = RxRz @ d_rot_y(rY)
        aC = np.stack([q3, np.full_like(q3, C.carriage[0]), np.full_like(q3, C.carriage[1])], -1)
        aE = np.stack([q3, np.full_like(q3, E.carriage[0]), np.full_like(q3, E.carriage[1])], -1)
        dC, dE = pC - aC, pE - aE
        r = np.stack([np.sum(dC * dC, -1) - L["C"] ** 2, np.sum(dE * dE, -1) - L["E"] ** 2], -1)
        J = np.empty(X.shape + (2, 2))
        J[..., 0, 0] = 2 * np.sum(dC * (dR @ bC), -1)
        J[..., 1, 0] = 2 * np.sum(dE * (dR @ bE), -1)
        J[..., 0, 1] = -2 * dC[..., 0]
        J[..., 1, 1] = -2 * dE[..., 0]
        step = np.linalg.solve(J, -r[..., None])[..., 0]
        rY, q3 = rY + step[..., 0], q3 + step[..., 1]
        size = np.max(np.abs(step))
        if size < 1e-13 and size >= last:  # converged: the step no longer shrinks
            break
        last = size
    else:
        raise RuntimeError("solve_pose: Newton's method did not converge")

    R = RxRz @ rot_y(rY)
    p = {k: tcp + R @ np.array(geom.links[k].platform) for k in LINKS}
    q1 = _carriage_x(p["F"], geom.links["F"], L["F"])
    q2 = _carriage_x(p["A"], geom.links["A"], L["A"])
    qs = {1: q1, 2: q2, 3: q3}
    a = {}
    for k in LINKS:
        link = geom.links[k]
        qk = qs[link.track]
        a[k] = np.stack([qk, np.full_like(qk, link.carriage[0]), np.full_like(qk, link.carriage[1])], -1)
    length = {k: np.linalg.norm(p[k] - a[k], axis=-1) for k in LINKS}
    q = np.stack([q1, q2, q3], -1)
    if telescopic:
        q = np.concatenate([q, np.stack([length["B"], length["D"]], -1)], -1)
    if check is not None:
        constrained = [k for k in LINKS if not (telescopic and k in TELESCOPIC_LINKS)]
        for k in constrained:
            err = np.max(np.abs(length[k] - L[k]))
            if not err <= check:
                raise AssertionError(f"solve_pose: link {k} length off by {err:.3e} m")
        if not (np.all(rY >= -np.pi / 2) and np.all(rY <= 0)):
            raise AssertionError(f"solve_pose: rY outside [-pi/2, 0]: {rY.min()}..{rY.max()}")
        for k in ("C", "E"):
            if not np.all(a[k][..., 0] > p[k][..., 0]):
                raise AssertionError(f"solve_pose: carriage of link {k} is not ahead of its platform joint")
    return Pose(rY=rY, R=R, tcp=tcp, q=q, carriage=a, platform=p, length=length)


def solve_trajectory(geom: Geometry, trajectory, t, **kwargs) -> Pose:
    """solve_pose at the times t (any shape) of a trajectory returning (..., 3) or (..., 5)."""
    x = np.asarray(trajectory(np.asarray(t, dtype=float)))
    rX = x[..., 3] if x.shape[-1] > 3 else 0.0
    rZ = x[..., 4] if x.shape[-1] > 4 else 0.0
    return solve_pose(geom, x[..., 0], x[..., 1], x[..., 2], rX, rZ, **kwargs)


# -- bodies ------------------------------------------------------------------------------------
def link_frames(pose: Pose, origin: str = "com") -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Link name -> (frame origin (N, 3), R_K = Rx(θ)·Ry(φ) (N, 3, 3)); the origin is the centre
    of mass (``"com"``, the midpoint of a and p), the carriage joint a or the platform joint p."""
    out = {}
    for k in LINKS:
        d = pose.platform[k] - pose.carriage[k]
        u = d / np.linalg.norm(d, axis=-1, keepdims=True)
        phi, theta = link_angles(u)
        point = {
            "com": 0.5 * (pose.carriage[k] + pose.platform[k]),
            "carriage": pose.carriage[k],
            "platform": pose.platform[k],
        }[origin]
        out[k] = (point, rot_x(theta) @ rot_y(phi))
    return out


def time_derivative(samples: np.ndarray, h: float) -> np.ndarray:
    """8th-order central difference: ``samples`` has the 9 stencil offsets -4..4 on axis 0."""
    return np.tensordot(STENCIL_WEIGHTS, samples, axes=(0, 0)) / h


def second_time_derivative(samples: np.ndarray, h: float) -> np.ndarray:
    """8th-order central second difference: ``samples`` has the 9 stencil offsets -4..4 on axis 0."""
    return np.tensordot(STENCIL2_WEIGHTS, samples, axes=(0, 0)) / h**2


def body_states(
    geom: Geometry, trajectory, t, h: float, telescopic: bool = False, lengths=None, link_origin: str = "com"
) -> dict:
    """Positions, rotations and finite-difference velocities of all bodies at the times t (N,).

    Returns a dict: "q", "qd" (N, n); "platform": (tcp, R, v, ω world, ω body); link name ->
    (origin, R_K, v_origin, ω world, ω body) with the link frame's origin at ``link_origin``
    (see ``link_frames``). Velocities are 8th-order central differences in time with step h of
    the solved positions; ω_b from the vee of Rᵀ·Ṙ, ω = R·ω_b.
    """
    t = np.asarray(t, dtype=float)
    times = t[None, :] + h * STENCIL_OFFSETS[:, None]  # (9, N)
    pose = solve_trajectory(geom, trajectory, times, telescopic=telescopic, lengths=lengths)
    mid = 4  # index of offset 0

    def state(x, R):
        v = time_derivative(x, h)
        Rd = time_derivative(R, h)
        Rm = R[mid]
        w_body = vee(np.swapaxes(Rm, -1, -2) @ Rd)
        w = (Rm @ w_body[..., None])[..., 0]
        return x[mid], Rm, v, w, w_body

    out = {"q": pose.q[mid], "qd": time_derivative(pose.q, h), "platform": state(pose.tcp, pose.R)}
    for k, (origin, RK) in link_frames(pose, link_origin).items():
        out[k] = state(origin, RK)
    return out


def energies(geom: Geometry, params: dict[str, float], trajectory, t, h: float = 1e-3, **kwargs):
    """Kinetic and potential energy (T, V), each (N,), of the platform and the six links at times t.

    params: all inertial parameters by name (see PARAMETERS), optionally the actuator masses
    ``ma1 ..`` (see ``actuator_parameters``; absent: 0). Velocities by finite differences
    (see body_states). Platform, about the TCP with first moments MS = (mpcx, mpcy, mpcz):
    T = ½ mp |v|² + v·(ω × R·MS) + ½ ω_bᵀ Ip ω_b, V = g (mp Z + (R·MS)_z).
    Link: T = ½ m |v_com|² + ½ ω_bᵀ diag(Ixx, Iyy, Izz) ω_b, V = m g z_com.
    Actuators: T = ½ Σ ma_i q̇_i².
    """
    missing = [p for p in PARAMETERS if p not in params]
    if missing:
        raise ValueError(f"energies: missing parameters {missing}")
    g = geom.gravity
    s = body_states(geom, trajectory, t, h, **kwargs)
    x, R, v, w, wb = s["platform"]
    mp = params["mp"]
    MS = np.array([params["mpcx"], params["mpcy"], params["mpcz"]])
    Ip = np.array([params["Ipxx"], params["Ipyy"], params["Ipzz"]])
    RMS = R @ MS
    T = 0.5 * mp * np.sum(v * v, -1) + np.sum(v * np.cross(w, RMS), -1) + 0.5 * np.sum(Ip * wb * wb, -1)
    V = g * (mp * x[..., 2] + RMS[..., 2])
    for k in LINKS:
        m_name, *i_names = BODY_PARAMETERS[geom.links[k].body]
        m = params[m_name]
        inertia = np.array([params[n] for n in i_names])
        com, RK, vc, w, wb = s[k]
        T = T + 0.5 * m * np.sum(vc * vc, -1) + 0.5 * np.sum(inertia * wb * wb, -1)
        V = V + m * g * com[..., 2]
    T = T + actuator_energy(params, s["qd"])
    return T, V


BARYCENTRIC_FIELDS = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")


def barycentric_bodies(telescopic: bool) -> dict[str, tuple[str, str]]:
    """Rigid body -> (its link, or "platform"; where its frame origin is). A telescopic link is a
    tube (frame at the carriage joint) and a rod (frame at the platform joint)."""
    out = {"platform": ("platform", "tcp")}
    for k in LINKS:
        if telescopic and k in TELESCOPIC_LINKS:
            out[f"{k}_tube"] = (k, "carriage")
            out[f"{k}_rod"] = (k, "platform")
        else:
            out[k] = (k, "carriage")
    return out


def rigid_body_energy(params: dict[str, float], body: str, state, g: float):
    """(T, V) of a rigid body with the ten standard parameters ``{body}_{field}`` (first moments
    and inertia about its frame origin, body frame) in the state (origin, R, v, ω, ω_b):
    T = ½ m |v|² + v·(ω × R·h) + ½ ω_bᵀ I_O ω_b, V = g (m z + (R·h)_z)."""
    p = {f: params[f"{body}_{f}"] for f in BARYCENTRIC_FIELDS}
    origin, R, v, w, wb = state
    h = np.array([p["mx"], p["my"], p["mz"]])
    inertia = np.array([[p["Ixx"], p["Ixy"], p["Ixz"]], [p["Ixy"], p["Iyy"], p["Iyz"]], [p["Ixz"], p["Iyz"], p["Izz"]]])
    Rh = R @ h
    T = 0.5 * p["m"] * np.sum(v * v, -1) + np.sum(v * np.cross(w, Rh), -1)
    T = T + 0.5 * np.einsum("...i,ij,...j->...", wb, inertia, wb)
    V = g * (p["m"] * origin[..., 2] + Rh[..., 2])
    return T, V


def barycentric_energies(geom: Geometry, params: dict[str, float], trajectory, t, h: float = 1e-3, **kwargs):
    """(T, V), each (N,), of every rigid body with its ten standard parameters (see
    ``barycentric_bodies``, ``rigid_body_energy``), plus ½ Σ ma_i q̇_i² of the actuator masses
    ``ma1 ..`` if given; velocities by finite differences."""
    telescopic = kwargs.get("telescopic", False)
    states = {
        origin: body_states(geom, trajectory, t, h, link_origin=origin, **kwargs) for origin in ("carriage", "platform")
    }
    T = V = 0.0
    for body, (part, origin) in barycentric_bodies(telescopic).items():
        state = states["carriage"]["platform"] if part == "platform" else states[origin][part]
        Tb, Vb = rigid_body_energy(params, body, state, geom.gravity)
        T, V = T + Tb, V + Vb
    T = T + actuator_energy(params, states["carriage"]["qd"])
    return T, V


@dataclass
class PowerBalance:
    """Γ·q̇ against dE/dt at the times t (N,); rel_error = max|residual| / max|dE/dt|."""

    t: np.ndarray
    power_in: np.ndarray  # Γ·q̇ (q̇ from the reference)
    dEdt: np.ndarray  # d(T + V)/dt (reference)
    qd: np.ndarray
    residual: np.ndarray
    rel_error: float


def reference_power(geom: Geometry, params: dict[str, float], trajectory, t, h: float = 1e-3, **kwargs):
    """(q̇ (N, n), dE/dt (N,)) at times t, everything by finite differences with step h. Parameters
    named as ``PARAMETERS`` or barycentric (``{body}_m``, ... of ``barycentric_bodies``)."""
    t = np.asarray(t, dtype=float)
    times = t[None, :] + h * STENCIL_OFFSETS[:, None]  # (9, N)
    energy = barycentric_energies if "platform_m" in params else energies
    T, V = energy(geom, params, trajectory, times.ravel(), h, **kwargs)
    E = (T + V).reshape(times.shape)
    dEdt = time_derivative(E, h)
    qd = body_states(geom, trajectory, t, h, **kwargs)["qd"]
    return qd, dEdt


def power_balance(geom: Geometry, params: dict[str, float], trajectory, t, gamma, h: float = 1e-3, **kwargs):
    """Compare actuator power Γ·q̇ (Γ (N, n) from the model under test) with the reference dE/dt."""
    qd, dEdt = reference_power(geom, params, trajectory, t, h, **kwargs)
    power_in = np.sum(np.asarray(gamma) * qd, -1)
    residual = power_in - dEdt
    worst, scale = float(np.max(np.abs(residual))), float(np.max(np.abs(dEdt)))
    rel = worst / scale if scale > 0 else (0.0 if worst == 0 else math.inf)
    return PowerBalance(np.asarray(t, dtype=float), power_in, dEdt, qd, residual, rel)


# -- inverse dynamics --------------------------------------------------------------------------
DELTA_X = 2e-3
"""Default step (m, rad) of the 8th-order central differences in the task coordinates that give
the partial velocities in ``inverse_dynamics``: halving it changes Γ by ~1e-12..2e-11 relative
(round-off; the truncation error is far below)."""


@dataclass
class ReferenceMotion:
    """Reference motion and frictionless actuator forces at the times t (N,), SI units.

    x (N, n) task pose (X, Y, Z[, rX, rZ]) in m, rad; xd, xdd its rates (finite differences);
    q, qd, qdd (N, n) actuator positions (m), rates (m/s), accelerations (m/s²); tau (N, n)
    actuator forces (N) including ma_i·q̈_i; force (N, n) generalized task force F of the
    bodies (N, N·m; without the actuator masses), with (∂q/∂x)ᵀ·(tau - ma·q̈) = F;
    dq_dx (N, n, n) the inverse Jacobian, dq_dx[:, i, j] = ∂q_i/∂x_j.
    """

    t: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    force: np.ndarray
    dq_dx: np.ndarray


def _body_kinematics(pos, R, h, delta, weights_x):
    """Time derivatives (central sample's pose, velocity, acceleration, ω_b, α_b) and partials
    (∂pos/∂x_j (n, M, 3), body-frame angular partial vee(Rᵀ·∂R/∂x_j) (n, M, 3)) of one body;
    pos: ((9, M, 3) time stencil, (8, n, M, 3) task stencil), R likewise with (3, 3)."""
    (pt, ps), (Rt, Rs) = pos, R
    R0 = Rt[4]
    R0T = np.swapaxes(R0, -1, -2)
    v = time_derivative(pt, h)
    a = second_time_derivative(pt, h)
    wb = vee(R0T @ time_derivative(Rt, h))
    # Rᵀ·R̈ = α̂_b + ω̂_b², and ω̂_b² is symmetric: the skew part of Rᵀ·R̈ is α̂_b
    ab = vee(R0T @ second_time_derivative(Rt, h))
    dpos = np.tensordot(weights_x, ps, axes=(0, 0)) / delta
    dtheta = vee(R0T @ (np.tensordot(weights_x, Rs, axes=(0, 0)) / delta))
    return pt[4], R0, v, a, wb, ab, dpos, dtheta


def _inverse_dynamics_chunk(geom, params, trajectory, t, h, telescopic, lengths, delta, ma) -> ReferenceMotion:
    n = len(ma)
    m_samples = t.shape[0]
    times = t[None, :] + h * STENCIL_OFFSETS[:, None]  # (9, M)
    xt = np.asarray(trajectory(times), dtype=float)
    if xt.shape != (9, m_samples, n):
        raise ValueError(f"trajectory: expected {n} task coordinates per sample, got shape {xt.shape[2:]}")
    nonzero = STENCIL_OFFSETS != 0
    offsets, weights_x = STENCIL_OFFSETS[nonzero], STENCIL_WEIGHTS[nonzero]
    # task stencil: x(t) + k·δ·e_j, (8, n, M, n)
    xs = xt[4][None, None] + delta * offsets[:, None, None, None] * np.eye(n)[None, :, None, :]
    allx = np.concatenate([xt.reshape(-1, n), xs.reshape(-1, n)])

    def solve(x, **kwargs):
        rX = x[:, 3] if n > 3 else 0.0
        rZ = x[:, 4] if n > 4 else 0.0
        return solve_pose(geom, x[:, 0], x[:, 1], x[:, 2], rX, rZ, lengths=lengths, telescopic=telescopic, **kwargs)

    # Newton warm start: every stencil pose from the rY of its sample's central pose (solved cold)
    rY = solve(xt[4], check=None).rY
    pose = solve(allx, rY0=np.tile(rY, 9 + 8 * n))
    nt = 9 * m_samples

    def split(a):
        return a[:nt].reshape((9, m_samples) + a.shape[1:]), a[nt:].reshape((8, n, m_samples) + a.shape[1:])

    g = np.array([0.0, 0.0, geom.gravity])
    force = np.zeros((m_samples, n))

    def add_wrench(f, n_body, dpos, dtheta):
        nonlocal force
        force = force + np.einsum("jmk,mk->mj", dpos, f) + np.einsum("jmk,mk->mj", dtheta, n_body)

    # platform: Newton–Euler about the TCP with the first moment MS (platform frame)
    _, R0, _, a, wb, ab, dpos, dtheta = _body_kinematics(split(pose.tcp), split(pose.R), h, delta, weights_x)
    mp = params["mp"]
    MS = np.array([params["mpcx"], params["mpcy"], params["mpcz"]])
    Ip = np.array([params["Ipxx"], params["Ipyy"], params["Ipzz"]])
    ag_body = (np.swapaxes(R0, -1, -2) @ (a + g)[..., None])[..., 0]  # (a_O + g e_z) in the platform frame
    f_body_moment = np.cross(ab, MS) + np.cross(wb, np.cross(wb, MS))
    f = mp * (a + g) + (R0 @ f_body_moment[..., None])[..., 0]
    n_body = Ip * ab + np.cross(wb, Ip * wb) + np.cross(MS, ag_body)
    add_wrench(f, n_body, dpos, dtheta)
    # links: a particle at the centre of mass and a rotor with the link-frame inertia about it
    for k, (com, RK) in link_frames(pose, "com").items():
        m_name, *i_names = BODY_PARAMETERS[geom.links[k].body]
        m = params[m_name]
        inertia = np.array([params[name] for name in i_names])
        _, _, _, a, wb, ab, dpos, dtheta = _body_kinematics(split(com), split(RK), h, delta, weights_x)
        add_wrench(m * (a + g), inertia * ab + np.cross(wb, inertia * wb), dpos, dtheta)

    qt, qs = split(pose.q)
    if qt.shape[-1] != n:
        raise ValueError(f"trajectory: {n} task coordinates for a machine with {qt.shape[-1]} actuators")
    qdd = second_time_derivative(qt, h)
    dq_dx = np.moveaxis(np.tensordot(weights_x, qs, axes=(0, 0)) / delta, 0, -1)  # (M, n, n): ∂q_i/∂x_j
    tau = np.linalg.solve(np.swapaxes(dq_dx, -1, -2), force[..., None])[..., 0] + ma * qdd
    return ReferenceMotion(
        t=t,
        x=xt[4],
        xd=time_derivative(xt, h),
        xdd=second_time_derivative(xt, h),
        q=qt[4],
        qd=time_derivative(qt, h),
        qdd=qdd,
        tau=tau,
        force=force,
        dq_dx=dq_dx,
    )


def inverse_dynamics(
    geom: Geometry,
    params: dict[str, float],
    trajectory,
    t,
    h: float = 2e-3,
    telescopic: bool = False,
    lengths: dict[str, float] | None = None,
    delta: float = DELTA_X,
    chunk: int = 2048,
) -> ReferenceMotion:
    """Actuator forces of the frictionless machine along ``trajectory`` at the times t (N,).

    params: the 19 ``PARAMETERS`` by name, optionally the actuator masses ``ma1 ..`` (absent: 0).
    trajectory: callable t -> (..., 3) (X, Y, Z), or (..., 5) (X, Y, Z, rX, rZ) with
    ``telescopic`` (the 5-DOF machine: q4 = |B|, q5 = |D| actuated). Kane's equations:

    * every body's pose from ``solve_pose``; its velocity, acceleration, ω and α (from Rᵀ·Ṙ and
      the skew part of Rᵀ·R̈) by 8th-order central differences in time with step h (s), as are
      q, q̇, q̈;
    * partial velocities ∂o_b/∂x_j, vee(R_bᵀ·∂R_b/∂x_j) and ∂q/∂x by 8th-order central
      differences in the task coordinates with step ``delta`` (m, rad);
    * the Newton–Euler wrench (inertia plus gravity) of the platform about the TCP with its
      first moments, and of each link (a particle at its centre of mass, the midpoint of its
      joints, plus a rotor with its link-frame inertia; a telescopic link likewise at its
      current length);
    * F_j = Σ_b f_b·∂o_b/∂x_j + n_b·∂θ_b/∂x_j, then Γ from (∂q/∂x)ᵀ·Γ = F, plus ma_i·q̈_i.

    Vectorized over samples, ``chunk`` samples at a time (memory). Accuracy: ~2e-11 relative
    (round-off of the second differences at h = 2 ms) for smooth trajectories of a few Hz; the
    trajectory must be smooth (C^10) over ±4h around every sample.
    """
    missing = [p for p in PARAMETERS if p not in params]
    if missing:
        raise ValueError(f"inverse_dynamics: missing parameters {missing}")
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.ndim != 1:
        raise ValueError(f"t: expected a 1-D array of times, got shape {t.shape}")
    ma = actuator_masses(params, 5 if telescopic else 3)
    parts = [
        _inverse_dynamics_chunk(geom, params, trajectory, t[i : i + chunk], h, telescopic, lengths, delta, ma)
        for i in range(0, t.shape[0], chunk)
    ]
    if len(parts) == 1:
        return parts[0]
    return ReferenceMotion(
        **{name: np.concatenate([getattr(p, name) for p in parts]) for name in ReferenceMotion.__dataclass_fields__}
    )


# -- test parameters ---------------------------------------------------------------------------
def random_parameters(rng: np.random.Generator) -> dict[str, float]:
    """Non-nominal named parameters (the 19 of ``PARAMETERS``): masses of 1-15 kg, first moments
    of either sign (0.05-0.5 kg·m), and per body three distinct principal inertias (0.005-2 kg·m²)
    in random order, so that Ixx != Iyy != Izz."""
    p = {name: rng.uniform(1.0, 15.0) for name in ("mp", "ml", "ms", "mt")}
    for name in ("mpcx", "mpcy", "mpcz"):
        p[name] = rng.choice([-1, 1]) * rng.uniform(0.05, 0.5)
    for group in (
        ("Ipxx", "Ipyy", "Ipzz"),
        ("Ilxx", "Ilyy", "Ilzz"),
        ("Isxx", "Isyy", "Iszz"),
        ("Itxx", "Ityy", "Itzz"),
    ):
        values = np.sort(rng.uniform(0.005, 2.0, 3))
        rng.shuffle(values)
        p.update(zip(group, values.tolist(), strict=True))
    return p


# -- trajectories ------------------------------------------------------------------------------
@dataclass(frozen=True)
class SineTrajectory:
    """x_i(t) = x0_i + Σ_k a_ik sin(ω_ik t + φ_ik), with exact derivatives. Arrays (n,) and (n, K)."""

    x0: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    def _terms(self, t):
        t = np.asarray(t, dtype=float)[..., None, None]
        return self.omega * t + self.phase  # (..., n, K)

    def __call__(self, t) -> np.ndarray:
        return self.position(t)

    def position(self, t) -> np.ndarray:
        return self.x0 + np.sum(self.amplitude * np.sin(self._terms(t)), -1)

    def velocity(self, t) -> np.ndarray:
        return np.sum(self.amplitude * self.omega * np.cos(self._terms(t)), -1)

    def acceleration(self, t) -> np.ndarray:
        return -np.sum(self.amplitude * self.omega**2 * np.sin(self._terms(t)), -1)

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        box: list[tuple[float, float]],
        terms: int = 3,
        amplitude: tuple[float, float] = (0.01, 0.03),
        frequency: tuple[float, float] = (0.5, 3.0),
        margin: float = 0.02,
    ) -> SineTrajectory:
        """Random sines (amplitudes in m or rad, frequencies in Hz) staying inside ``box`` (one
        (lo, hi) per coordinate) with ``margin`` to spare."""
        n = len(box)
        amp = rng.uniform(*amplitude, size=(n, terms))
        omega = 2 * math.pi * rng.uniform(*frequency, size=(n, terms))
        phase = rng.uniform(0, 2 * math.pi, size=(n, terms))
        reach = amp.sum(-1) + margin
        lo = np.array([b[0] for b in box]) + reach
        hi = np.array([b[1] for b in box]) - reach
        if np.any(lo > hi):
            raise ValueError("SineTrajectory.random: amplitudes too large for the box")
        return cls(rng.uniform(lo, hi), amp, omega, phase)
