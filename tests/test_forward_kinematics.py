"""Forward kinematics and the joint-space dynamics, checked against independent references.

Round trips use the generated inverse kinematics; the independent checks use
``tests/reference/mechanics.py`` (its own Newton IK from the geometry file) and finite
differences in time, never the generated expressions.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from helpers import geometry_file, random_parameters, workspace_poses

import gtau_runtime as gt

try:  # tests/ is on sys.path under pytest's default (prepend) import mode
    from reference import mechanics as mech
except ImportError:
    from tests.reference import mechanics as mech

ROUND_TRIP = 1e-10  # m, rad: the round-trip accuracy
RESIDUAL = 1e-12  # m^2: every loop-closure residual of an accepted pose
SECOND_DERIVATIVE = np.array([-1 / 560, 8 / 315, -1 / 5, 8 / 5, -205 / 72, 8 / 5, -1 / 5, 8 / 315, -1 / 560])
"""8th-order central second-derivative stencil on offsets -4..4."""


def _reference_geometry(machine) -> mech.Geometry:
    return mech.Geometry.load(geometry_file(machine.folder.name))


def _reference_q(machine, x: np.ndarray) -> np.ndarray:
    """Actuator positions from the independent reference IK."""
    rx, rz = (x[:, 3], x[:, 4]) if machine.dof == 5 else (0.0, 0.0)
    pose = mech.solve_pose(_reference_geometry(machine), *x[:, :3].T, rx, rz, telescopic=machine.dof == 5)
    return pose.q


def _trajectory(machine, seconds: float, rate: float = 1000.0, seed: int = 3):
    """A smooth path through the workspace (large sines), sampled at ``rate`` Hz."""
    rng = np.random.default_rng(seed)
    axes = ["x", "y", "z", "rx", "rz"][: machine.dof]
    box = [machine.workspace[a] for a in axes]
    half = np.array([0.5 * (hi - lo) for lo, hi in box])
    centre = np.array([0.5 * (hi + lo) for lo, hi in box])
    amplitude = (0.45 * half)[:, None] * np.array([0.6, 0.4])
    omega = 2 * np.pi * rng.uniform(0.1, 0.5, (machine.dof, 2))
    phase = rng.uniform(0, 2 * np.pi, (machine.dof, 2))
    path = mech.SineTrajectory(centre, amplitude, omega, phase)
    return path(np.arange(0.0, seconds, 1.0 / rate))


@pytest.fixture(scope="module")
def poses(machine):
    return workspace_poses(machine, 10_000, seed=41)


def test_round_trip_from_cold_start(machine, poses):
    """IK -> FK at 10^4 random poses, every sample from the cold-start seeds."""
    ik = machine.inverse_kinematics(poses, full=True)
    fk = machine.forward_kinematics(ik.q, full=True, warm_start=False)
    assert fk.ok.all()
    assert np.abs(fk.x - poses).max() < ROUND_TRIP
    assert np.abs(fk.rY - ik.rY).max() < ROUND_TRIP
    assert np.abs(fk.residual).max() < RESIDUAL


def test_round_trip_along_a_trajectory_warm_starts(machine):
    """A 1 kHz trajectory: warm-started FK is as exact and needs fewer iterations than cold."""
    x = _trajectory(machine, 20.0)
    q = machine.inverse_kinematics(x)
    warm = machine.forward_kinematics(q, full=True)
    cold = machine.forward_kinematics(q, full=True, warm_start=False)
    assert warm.ok.all()
    assert np.abs(warm.x - x).max() < ROUND_TRIP
    assert np.abs(warm.residual).max() < RESIDUAL
    assert warm.iterations.mean() < 0.6 * cold.iterations.mean()


def test_independent_actuator_positions(machine, poses):
    """FK of q from the reference IK (own Newton solver on the geometry file's lengths)."""
    x = poses[:500]
    fk = machine.forward_kinematics(_reference_q(machine, x), warm_start=False)
    assert np.abs(fk - x).max() < 1e-9


def test_c_library_agrees_with_numba(machine, machine_c, poses):
    q = machine.inverse_kinematics(poses[:2000])
    for warm in (True, False):
        a = machine.forward_kinematics(q, full=True, warm_start=warm)
        b = machine_c.forward_kinematics(q, full=True, warm_start=warm)
        assert np.abs(a.x - b.x).max() < 1e-13
        assert np.abs(a.rY - b.rY).max() < 1e-13


def test_single_sample_calls(machine, poses):
    x = poses[:3]
    q = machine.inverse_kinematics(x)
    for i in range(3):
        fk = machine.forward_kinematics(q[i], full=True)
        assert fk.x.shape == (machine.dof,) and isinstance(fk.rY, float) and fk.ok
        assert np.abs(fk.x - x[i]).max() < ROUND_TRIP


def _native_kernel(machine, name: str):
    """The default path's checked single-sample call of kernel ``name``: ``(arrays...) -> status``."""
    return machine._backend.single(name)


def test_constraint_jacobian_matches_finite_differences(machine, poses):
    """The generated dr/dpose against central differences of the generated residuals."""
    constraint_residuals = _native_kernel(machine, "constraint_residuals")
    ik = machine.inverse_kinematics(poses[:20], full=True)
    m = machine.dof + 1
    residual, jacobian = np.empty(6), np.empty((6, m))
    plus, minus, scratch = np.empty(6), np.empty(6), np.empty((6, m))
    h = 1e-6
    for q, x, ry in zip(ik.q, poses, ik.rY):
        pose = np.append(x, ry)
        assert constraint_residuals(q, pose, residual, jacobian) == 0
        assert np.abs(residual).max() < RESIDUAL
        numeric = np.empty((6, m))
        for j in range(m):
            step = np.zeros(m)
            step[j] = h
            constraint_residuals(q, pose + step, plus, scratch)
            constraint_residuals(q, pose - step, minus, scratch)
            numeric[:, j] = (plus - minus) / (2 * h)
        assert np.abs(numeric - jacobian).max() < 1e-8


def test_constraint_residuals_measure_link_lengths(machine, poses):
    """Residuals at a perturbed pose equal |p_k - a_k|^2 - L_k^2 from the reference geometry."""
    geom = _reference_geometry(machine)
    constraint_residuals = _native_kernel(machine, "constraint_residuals")
    rng = np.random.default_rng(5)
    ik = machine.inverse_kinematics(poses[:50], full=True)
    residual, jacobian = np.empty(6), np.empty((6, machine.dof + 1))
    for q, x, ry in zip(ik.q, poses, ik.rY):
        pose = np.append(x, ry) + 0.01 * rng.standard_normal(machine.dof + 1)
        assert constraint_residuals(q, pose, residual, jacobian) == 0
        rx, rz = (pose[3], pose[4]) if machine.dof == 5 else (0.0, 0.0)
        rotation = mech.platform_rotation(np.array([rx]), np.array([pose[-1]]), np.array([rz]))[0]
        for k, name in enumerate(mech.LINKS):
            link = geom.links[name]
            p = pose[:3] + rotation @ np.array(link.platform)
            a = np.array([q[link.track - 1], *link.carriage])
            length = link.length
            if machine.dof == 5 and name in ("B", "D"):
                length = q[3 if name == "B" else 4]
            assert residual[k] == pytest.approx(np.sum((p - a) ** 2) - length**2, abs=1e-13)


# -- what cannot be solved is refused --------------------------------------------------------
def _unreachable(machine, poses) -> tuple[np.ndarray, list[int]]:
    """Valid actuator positions with some samples broken: carriages of tracks 1 and 2 pulled
    far apart, and a carriage beyond the reach of its links."""
    q = machine.inverse_kinematics(poses[:12]).copy()
    q[3, 0] += 3.0  # track 1 far ahead of track 2
    q[7, 2] -= 2.5  # track 3 behind the platform
    q[9, 1] += 1.5
    return q, [3, 7, 9]


def test_unreachable_actuator_values_raise_naming_the_sample(machine, machine_c, poses):
    q, broken = _unreachable(machine, poses)
    for m in (machine, machine_c):
        with pytest.raises(ValueError, match=rf"^q: sample {broken[0]} = .* cannot be handled: forward kinematics"):
            m.forward_kinematics(q)
        with pytest.raises(ValueError, match=rf"^q: sample {broken[0]} "):
            m.inverse_dynamics_joint(q, np.zeros_like(q), np.zeros_like(q))


def test_unreachable_actuator_values_are_masked(machine, machine_c, poses):
    q, broken = _unreachable(machine, poses)
    expected = np.ones(len(q), dtype=bool)
    expected[broken] = False
    for m in (machine, machine_c):
        for warm in (True, False):
            x, ok = m.forward_kinematics(q, errors="mask", warm_start=warm)
            assert (ok == expected).all()
            assert np.isnan(x[~ok]).all()
            assert np.abs(x[ok] - poses[:12][ok]).max() < ROUND_TRIP


def test_no_wrong_pose_is_returned_silently(machine):
    """Random actuator values around the reachable ones: whatever FK accepts is a true pose of
    the machine's assembly mode, checked on the reference geometry: all six link lengths hold,
    every carriage is ahead of its platform joint, rY lies in [-pi/2, 0]."""
    rng = np.random.default_rng(17)
    q = machine.inverse_kinematics(workspace_poses(machine, 3000, seed=8))
    sigma = np.array([0.6, 0.6, 0.6, 0.03, 0.03])[: machine.dof]  # m: tracks, telescopic lengths
    q = q + sigma * rng.standard_normal(q.shape)
    fk = machine.forward_kinematics(q, full=True, errors="mask", warm_start=False)
    ok = fk.ok
    assert 0.1 < ok.mean() < 0.99, "the sample should mix solvable and unsolvable values"
    assert np.isfinite(fk.x[ok]).all() and np.isnan(fk.x[~ok]).all()
    _assert_true_poses(machine, fk.x[ok], fk.rY[ok], q[ok])


def _reference_residuals(machine, pose: np.ndarray, q: np.ndarray) -> np.ndarray:
    """|p_k - a_k|^2 - L_k^2 (N, 6) of links A..F on the reference geometry at poses (N, n + 1)."""
    zeros = np.zeros(len(pose))
    x, ry = pose[:, :-1], pose[:, -1]
    rx, rz = (x[:, 3], x[:, 4]) if machine.dof == 5 else (zeros, zeros)
    rotation = mech.platform_rotation(rx, ry, rz)
    geom = _reference_geometry(machine)
    residuals = []
    for name in mech.LINKS:
        link = geom.links[name]
        p = x[:, :3] + rotation @ np.array(link.platform)
        a = np.column_stack(
            [q[:, link.track - 1], np.full(len(x), link.carriage[0]), np.full(len(x), link.carriage[1])]
        )
        length = q[:, 3 if name == "B" else 4] if machine.dof == 5 and name in ("B", "D") else link.length
        residuals.append(((p - a) ** 2).sum(axis=1) - length**2)
    return np.column_stack(residuals)


def _aspect(machine, pose: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Sign of det(dr/dz) (N,) of the 5-DOF machine's six constraints by central differences on
    the reference residuals: the side of the type-2 singularities a pose is on."""
    step = 1e-6
    columns = []
    for j in range(pose.shape[1]):
        delta = np.zeros(pose.shape[1])
        delta[j] = step
        columns.append(
            (_reference_residuals(machine, pose + delta, q) - _reference_residuals(machine, pose - delta, q))
            / (2 * step)
        )
    return np.sign(np.linalg.det(np.stack(columns, axis=-1)))


def _assert_true_poses(machine, x: np.ndarray, ry: np.ndarray, q: np.ndarray) -> None:
    """On the reference geometry: all six link lengths hold, every carriage is ahead of its
    platform joint, rY lies in [-pi/2, 0]."""
    zeros = np.zeros(len(x))
    rx, rz = (x[:, 3], x[:, 4]) if machine.dof == 5 else (zeros, zeros)
    rotation = mech.platform_rotation(rx, ry, rz)
    geom = _reference_geometry(machine)
    for name in mech.LINKS:
        link = geom.links[name]
        p = x[:, :3] + rotation @ np.array(link.platform)
        a = np.column_stack(
            [q[:, link.track - 1], np.full(len(x), link.carriage[0]), np.full(len(x), link.carriage[1])]
        )
        length = np.full(len(x), link.length)
        if machine.dof == 5 and name in ("B", "D"):
            length = q[:, 3 if name == "B" else 4]
        assert np.abs(np.linalg.norm(p - a, axis=1) - length).max() < 1e-9, name
        assert (a[:, 0] > p[:, 0]).all(), f"carriage of {name} behind its platform joint"
    assert ((ry >= -np.pi / 2) & (ry <= 0)).all()


def test_another_assembly_mode_is_refused(machine, poses):
    """Link F's carriage moved to the other root (behind its platform joint): the constraints
    hold for the same pose, but it is not the machine's assembly mode."""
    ik = machine.inverse_kinematics(poses[:200], full=True)
    q = ik.q.copy()
    geom = _reference_geometry(machine)
    link = geom.links["F"]
    zeros = np.zeros(200)
    rx, rz = (poses[:200, 3], poses[:200, 4]) if machine.dof == 5 else (zeros, zeros)
    rotation = mech.platform_rotation(rx, ik.rY, rz)
    p = poses[:200, :3] + rotation @ np.array(link.platform)
    q[:, 0] = 2 * p[:, 0] - q[:, 0]  # the other root of |p - a| = L
    x, ok = machine.forward_kinematics(q, errors="mask", warm_start=False)
    # no accepted sample may be the mirrored pose; any accepted pose must reproduce q
    if ok.any():
        assert np.abs(machine.inverse_kinematics(x[ok]) - q[ok]).max() < 1e-8
        assert (np.abs(x[ok] - poses[:200][ok]).max(axis=1) > 1e-6).all()
    assert not ok.all()
    with pytest.raises(ValueError, match=r"^q: sample 0 = .* another assembly mode"):
        machine.forward_kinematics(q[:5], warm_start=False)


def test_bad_arguments(gantry3):
    with pytest.raises(ValueError, match=r"^q: expected shape \(3,\) or \(N, 3\)"):
        gantry3.forward_kinematics(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"^q: sample 1 is not finite"):
        gantry3.forward_kinematics(np.array([[1.0, 1.0, 1.0], [np.nan, 1.0, 1.0]]))
    with pytest.raises(ValueError, match=r"^errors: expected 'raise' or 'mask'"):
        gantry3.forward_kinematics(np.zeros(3), errors="ignore")
    with pytest.raises(ValueError, match=r"^qd, qdd: shapes"):
        gantry3.inverse_dynamics_joint(np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((2, 3)))


# -- joint space -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def joint_state(machine):
    """(x, xd, xdd) of a smooth path and (q, qd, qdd) from the reference IK at the 9 stencil
    times, differentiated by 8th-order central differences."""
    rng = np.random.default_rng(23)
    axes = ["x", "y", "z", "rx", "rz"][: machine.dof]
    box = [machine.workspace[a] for a in axes]
    path = mech.SineTrajectory.random(rng, box, terms=2, amplitude=(0.02, 0.06), frequency=(0.3, 1.5))
    t = np.linspace(0.0, 4.0, 300)
    h = 5e-3
    q = np.stack([_reference_q(machine, path(t + k * h)) for k in mech.STENCIL_OFFSETS])
    qd = np.tensordot(mech.STENCIL_WEIGHTS, q, axes=(0, 0)) / h
    qdd = np.tensordot(SECOND_DERIVATIVE, q, axes=(0, 0)) / h**2
    return (path.position(t), path.velocity(t), path.acceleration(t)), (q[4], qd, qdd)


def test_task_motion_from_actuator_motion(machine, joint_state):
    (x, xd, xdd), (q, qd, qdd) = joint_state
    X, XD, XDD = machine.task_motion(q, qd, qdd)
    assert np.abs(X - x).max() < 1e-10
    assert np.abs(XD - xd).max() < 1e-9
    assert np.abs(XDD - xdd).max() < 1e-7


def test_joint_space_inverse_dynamics_equals_task_space(machine, machine_c, joint_state):
    """The issue's check: Γ(q, qd, qdd) = Γ(x, xd, xdd) at the same state, to 1e-9."""
    (x, xd, xdd), (q, qd, qdd) = joint_state
    theta = random_parameters(machine, 9)
    task = machine.inverse_dynamics(x, xd, xdd, params=theta)
    scale = np.abs(task).max()
    for m in (machine, machine_c):
        joint = m.inverse_dynamics_joint(q, qd, qdd, params=theta)
        assert np.abs(joint - task).max() / scale < 1e-9
        phi = m.regressor_joint(q, qd, qdd)
        assert np.abs(phi @ theta - task).max() / scale < 1e-9
    single = machine.inverse_dynamics_joint(q[5], qd[5], qdd[5], params=theta)
    assert single.shape == (machine.dof,)
    assert np.abs(single - task[5]).max() / scale < 1e-9


def test_joint_kernels_callable_from_user_njit_code(gantry3):
    """A control loop in the user's own njit code: one sample per tick, the pose carried over."""
    kernels = gantry3.numba_kernels
    fk, inverse_dynamics_joint = kernels.forward_kinematics, kernels.inverse_dynamics_joint

    @numba.njit
    def loop(q, theta):
        n = q.shape[0]
        pose = np.full(4, np.nan)
        residual, iterations = np.empty(6), np.empty(1)  # ambiguous is optional (not asked for here)
        out = np.empty((n, 4))
        tau = np.empty((n, 3))
        zero = np.zeros(3)
        for i in range(n):
            if fk(q[i], pose, residual, iterations) != 0:
                return out, tau, i
            out[i] = pose
            if inverse_dynamics_joint(q[i], zero, zero, theta, pose, tau[i]) != 0:
                return out, tau, i
        return out, tau, n

    x = _trajectory(gantry3, 0.5)
    q = gantry3.inverse_kinematics(x)
    theta = gantry3.parameter_vector()
    out, tau, done = loop(q, theta)
    assert done == len(q)
    assert np.abs(out[:, :3] - x).max() < ROUND_TRIP
    static = gantry3.inverse_dynamics(x, np.zeros_like(x), np.zeros_like(x))
    assert np.abs(tau - static).max() < 1e-9 * np.abs(static).max()


def test_rates_need_the_pose_geometry_not_a_pseudo_inverse(gantry3):
    """xd = J·qd exactly: mapped back through dq/dx it gives qd (no least-squares residue)."""
    x = workspace_poses(gantry3, 200, seed=4)
    q = gantry3.inverse_kinematics(x)
    qd = np.random.default_rng(0).standard_normal(q.shape)
    _, xd, _ = gantry3.task_motion(q, qd, np.zeros_like(q))
    inverse_robot = gantry3.jacobians(x).inverse_robot
    assert np.abs(np.einsum("nij,nj->ni", inverse_robot, xd) - qd).max() < 1e-12


def test_public_names():
    assert gt.ForwardKinematics._fields == ("x", "rY", "residual", "iterations", "ok", "ambiguous")


# -- several solutions: cold starts over the search bounds, warm starts along a branch ----------
def _search_box_poses(machine, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Poses uniform in the forward-kinematics search bounds that the inverse kinematics reaches,
    and their q (most of the box is out of reach)."""
    bounds = np.array(machine.model["forward_kinematics"]["search_bounds"])[: machine.dof]
    x = np.random.default_rng(seed).uniform(bounds[:, 0], bounds[:, 1], (n, machine.dof))
    q, ok = machine.inverse_kinematics(x, errors="mask")
    return x[ok], q[ok]


def test_cold_starts_find_every_pose_of_the_search_bounds(machine, machine_c):
    """q = IK(x), x anywhere in the search bounds: the cold start finds a pose for every q; where
    it is not x, x is the other solution and the sample is flagged ``ambiguous``; an ambiguous
    pose is on the workspace centre's side of the singularities. None in the nominal box."""
    x, q = _search_box_poses(machine, 3000, seed=5)
    assert len(x) > 300
    fk = machine.forward_kinematics(q, full=True, errors="mask", warm_start=False)
    fk_c = machine_c.forward_kinematics(q, full=True, errors="mask", warm_start=False)
    assert fk.ok.all() and fk_c.ok.all(), f"refused: {np.flatnonzero(~fk.ok)[:5]}"
    assert np.array_equal(fk.ambiguous, fk_c.ambiguous) and np.abs(fk.x - fk_c.x).max() < 1e-9
    _assert_true_poses(machine, fk.x, fk.rY, q)
    other = np.abs(fk.x - x).max(axis=1) > 1e-8
    assert not (other & ~fk.ambiguous).any(), (
        f"another pose returned unflagged at {np.flatnonzero(other & ~fk.ambiguous)[:5]}"
    )
    if machine.dof == 5:
        assert other.sum() >= 5, "the search bounds should hold poses across the singularities"
        centre = machine.model["forward_kinematics"]["seeds"][0]
        centre_pose = np.append(centre, machine.inverse_kinematics(centre, full=True).rY)[None]
        nominal = _aspect(machine, centre_pose, machine.inverse_kinematics(np.array(centre))[None])
        poses = np.column_stack([fk.x, fk.rY])[fk.ambiguous]
        assert (_aspect(machine, poses, q[fk.ambiguous]) == nominal).all()
    nominal_box = machine.forward_kinematics(
        machine.inverse_kinematics(workspace_poses(machine, 500, seed=6)), full=True, warm_start=False
    )
    assert not nominal_box.ambiguous.any()


@pytest.fixture(scope="module")
def other_branch(gantry5_pair):
    """A 2600-sample path (three Numba chunks) of small circles around a pose across the
    singularities from the workspace centre, whose q the cold start maps to the centre's side."""
    machine = gantry5_pair[0]
    x, q = _search_box_poses(machine, 4000, seed=7)
    fk = machine.forward_kinematics(q, full=True, warm_start=False)
    candidates = np.flatnonzero(fk.ambiguous & (np.abs(fk.x - x).max(axis=1) > 1e-3))
    t = np.linspace(0.0, 2 * np.pi, 2600)[:, None]
    circle = np.column_stack([0.004 * np.sin(t), 0.003 * np.cos(t), 0.003 * np.sin(2 * t), 0 * t, 0 * t])
    for i in candidates:
        path = x[i] + circle
        q_path, ok = machine.inverse_kinematics(path, errors="mask")
        if not ok.all():
            continue
        ik = machine.inverse_kinematics(path, full=True)
        aspects = _aspect(machine, np.column_stack([path, ik.rY]), q_path)
        if (aspects == aspects[0]).all():
            return path, q_path
    pytest.fail("no path across the singularities found")


@pytest.fixture(scope="module")
def gantry5_pair():
    return gt.Gantry5(), gt.Gantry5(backend="c")


@pytest.mark.parametrize("backend", [0, 1], ids=["numba", "c"])
def test_warm_starts_stay_on_their_branch(gantry5_pair, other_branch, backend):
    """From a guess on the other branch the warm start follows the path there (across the Numba
    chunks); without one the first sample is ambiguous and the whole path stays on the
    centre's side, continuous."""
    machine = gantry5_pair[backend]
    path, q = other_branch
    followed = machine.forward_kinematics(q, full=True, guess=path[0])
    assert np.abs(followed.x - path).max() < 1e-9 and not followed.ambiguous.any()
    nominal = machine.forward_kinematics(q, full=True)
    assert nominal.ambiguous[0] and not nominal.ambiguous[1:].any()
    assert np.abs(nominal.x - path).max(axis=1).min() > 1e-3
    assert np.abs(np.diff(nominal.x, axis=0)).max() < 1e-3
    _assert_true_poses(machine, nominal.x, nominal.rY, q)
    single = machine.forward_kinematics(q[100], full=True, guess=path[99])
    assert np.abs(single.x - path[100]).max() < 1e-9


def test_a_bad_guess_is_named(gantry3):
    q = gantry3.inverse_kinematics(workspace_poses(gantry3, 3, seed=1))
    for guess, match in (
        ([1.0, 0.3], r"^guess: "),
        ([[1.0, 0.3, 1.0]] * 2, r"^guess: expected one pose"),
        ([1.0, 0.3, 10.0], r"^guess: .*not a reachable pose"),
        ([np.nan, 0.3, 1.0], r"^guess: "),
    ):
        with pytest.raises(ValueError, match=match):
            gantry3.forward_kinematics(q, guess=guess)


def test_poses_at_a_type_2_singularity_are_refused(gantry5_pair, other_branch):
    """Between the two poses of one q the direct kinematics passes a singularity (det(dr/dz)
    changes sign on the reference): bisected to it, every kernel through the robot Jacobian
    refuses the pose with the conditioning status, in both backends; 1e-3 away it is accepted,
    its condition number (independently, numpy's) below the limit, and the backends agree."""
    numba_machine, c_machine = gantry5_pair
    flipped = other_branch[0][0]
    q = numba_machine.inverse_kinematics(flipped)
    nominal = numba_machine.forward_kinematics(q, warm_start=False)
    rY = lambda x: numba_machine.inverse_kinematics(x, full=True).rY  # noqa: E731
    side = lambda x: _aspect(numba_machine, np.append(x, rY(x))[None], numba_machine.inverse_kinematics(x)[None])[0]  # noqa: E731
    lo, hi = 0.0, 1.0  # along nominal -> flipped
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if side(nominal + mid * (flipped - nominal)) == side(nominal) else (lo, mid)
    singular = nominal + lo * (flipped - nominal)
    rates = (np.full(5, 0.1), np.zeros(5))
    limit = numba_machine.model["limits"]["robot_condition"]
    for machine in gantry5_pair:
        with pytest.raises(ValueError, match=r"^x: sample 0 .*ill-conditioned pose: the robot Jacobian's condition"):
            machine.inverse_dynamics(singular, *rates)
        with pytest.raises(ValueError, match=r"ill-conditioned pose"):
            machine.jacobians(singular)
    away = nominal + (lo - 1e-3 / np.abs(flipped - nominal).max()) * (flipped - nominal)
    a, b = numba_machine.inverse_dynamics(away, *rates), c_machine.inverse_dynamics(away, *rates)
    assert np.abs(a - b).max() <= 1e-9 * np.abs(a).max()
    inverse_robot = numba_machine.jacobians(away).inverse_robot
    assert 10 < np.linalg.cond(inverse_robot) < limit
