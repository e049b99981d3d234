"""The as-built 3-DOF machine whose pairs are not exact (issue 16, item 2): six pose coordinates.

Generation gives it the 5-DOF kernels with links B and D locked (``codegen/six_coordinate.py``),
and ``gt.Gantry3`` of it is a ``SixCoordinateGantry3``. Checked by other routes than the one that
computes it: the kinematics against the independent as-built model (``reference/as_built.py``,
Newton on the six distance constraints), the forces against the reference mechanics' 5-DOF machine
(Kane's equations by finite differences) along a trajectory whose rX, rZ that as-built model
solves, so that |B| and |D| stay at their lengths; the standard form by its own identities.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from helpers import DEFAULT_GEOMETRY

import gtau_runtime as gt
from gtau_runtime.six_coordinate import NOT_LOCKED, SixCoordinateGantry3

try:  # tests/ is on sys.path under pytest's default (prepend) import mode
    from reference import mechanics as mech
    from reference.as_built import AsBuiltMachine
except ImportError:  # run from the repository root
    from tests.reference import mechanics as mech
    from tests.reference.as_built import AsBuiltMachine

AS_BUILT = {  # link -> (carriage (Y, Z), platform (x, y, z), length): B and D about a millimetre off
    "B": ([-0.2492, 1.6011], [0.0013, 0.1007, 0.0791], 1.2504),
    "D": ([0.0509, -0.0012], [0.1189, -0.2008, -0.0994], 1.2497),
}
H = 2e-3  # s, the reference mechanics' time step


@pytest.fixture(scope="module")
def machine(tmp_path_factory) -> SixCoordinateGantry3:
    from codegen.generate import generate

    folder = tmp_path_factory.mktemp("six_coordinate")
    text = DEFAULT_GEOMETRY.read_text(encoding="utf-8").replace('name = "gantry-tau-triangular"', 'name = "as-built"')
    drawing = {"B": ("[-0.25, 1.60]", "[0.00, 0.10, 0.08]"), "D": ("[0.05, 0.00]", "[0.12, -0.20, -0.10]")}
    for link, (carriage, platform, length) in AS_BUILT.items():
        start = text.index(f"[links.{link}]")
        end = text.index("[links.", start + 1)
        block = text[start:end].replace(f"carriage = {drawing[link][0]}", f"carriage = {carriage}")
        block = block.replace(f"platform = {drawing[link][1]}", f"platform = {platform}")
        text = text[:start] + block.replace("length = 1.25", f"length = {length}") + text[end:]
    path = folder / "as_built.toml"
    path.write_text(text, encoding="utf-8")
    return gt.Gantry3(
        path, backend="numpy", kernels=generate(path, folder / "kernels", verbose=False, machines=["gantry3"])
    )


@pytest.fixture(scope="module")
def truth(machine) -> AsBuiltMachine:
    """The independent model of the same machine (its seeds from the drawing)."""
    model = AsBuiltMachine.nominal(DEFAULT_GEOMETRY, 3)
    for link, (carriage, platform, length) in AS_BUILT.items():
        model.params.update(dict(zip((f"{link}.cy", f"{link}.cz"), carriage)))
        model.params.update(dict(zip((f"{link}.px", f"{link}.py", f"{link}.pz"), platform)))
        model.params[f"{link}.length"] = length
    return model


def test_generation_takes_the_5dof_kernels_and_says_why(machine) -> None:
    entry = machine.manifest["machines"]["gantry3"]
    assert isinstance(machine, SixCoordinateGantry3) and entry["model"] == "six_coordinate"
    assert "links A/B: carriage joints must be at one Z" in entry["reason"]
    assert "links C/D" in entry["reason"] and "B and D locked" in entry["reason"]
    assert not list(machine.folder.glob("gantry3*")) and (machine.folder / "gantry5_numba.py").is_file()
    np.testing.assert_array_equal(machine.locked_readings, [AS_BUILT["B"][2], AS_BUILT["D"][2]])
    assert list(machine.params) == list(gt.Gantry3(backend="numpy").params)
    with pytest.raises(ValueError, match=r"no single-sample kernels of its own .*m.five.numba_kernels"):
        _ = machine.numba_kernels
    from gtau_runtime.c_package import build_c_package

    with pytest.raises(ValueError, match=r"machine gantry3 has no C kernels of its own .*build gantry5"):
        build_c_package(machine.folder, machine.folder.parent / "c", machines=["gantry3"])
    again = pickle.loads(pickle.dumps(machine))  # Dask workers load the same machine
    assert isinstance(again, SixCoordinateGantry3) and again.folder == machine.folder


def test_kinematics_match_the_independent_as_built_model(machine, truth) -> None:
    x = truth.random_targets(20, np.random.default_rng(3))
    commands, poses = truth.inverse_many(x)
    assert np.abs(poses[:, [3, 5]]).max() > 5e-3  # rX, rZ are not zero: not the 3-DOF kernels' platform
    assert np.abs(machine.inverse_kinematics(x) - commands).max() <= 1e-12
    assert np.abs(machine.six_coordinate_pose(x) - poses).max() <= 1e-12
    assert np.abs(machine.forward_kinematics(commands) - x).max() <= 1e-12
    single = machine.forward_kinematics(commands[0], full=True)
    masked, ok = machine.forward_kinematics(np.vstack([commands[:2], [[9.0, 9.0, 9.0]]]), errors="mask")
    assert ok.tolist() == [True, True, False] and np.isnan(masked[2]).all()
    assert single.x.shape == (3,) and abs(single.rY - poses[0, 4]) <= 1e-12 and single.ok
    far = np.vstack([x[:2], [[1.0, 0.3, 3.0]]])
    q, ok = machine.inverse_kinematics(far, errors="mask")
    assert ok.tolist() == [True, True, False] and np.isnan(q[2]).all() and np.isfinite(q[:2]).all()
    with pytest.raises(ValueError, match=r"x: sample 2 = \[1.0, 0.3, 3.0\] cannot be handled: "):
        machine.inverse_kinematics(far)
    assert machine.status_message(NOT_LOCKED).startswith("no platform orientation (rX, rZ) holds links B and D")
    from gtau_runtime import plots

    carriage, platform, _ = plots._joints(machine, x[0])  # the drawn machine: every link at its length
    for name, link in machine.link_geometry.items():
        assert abs(np.linalg.norm(platform[name] - carriage[name]) - link.length) <= 1e-12
    rng = np.random.default_rng(4)
    jac = machine.jacobians(x[:4])
    dx = rng.normal(0, 1e-6, (4, 3))  # dq/dx by central differences of the independent model
    dq = (truth.commands(x[:4] + dx) - truth.commands(x[:4] - dx)) / 2
    assert np.abs(np.einsum("nij,nj->ni", jac.inverse_robot, dx) - dq).max() <= 1e-14
    np.testing.assert_allclose(jac.robot @ jac.inverse_robot, np.broadcast_to(np.eye(3), (4, 3, 3)), atol=1e-12)


@pytest.fixture(scope="module")
def motion(machine, truth):
    """The reference mechanics' 5-DOF machine along a locked trajectory, random parameters."""
    centre = np.array([1.0, 0.3, 1.0])

    def tcp(t):
        t = np.asarray(t, dtype=float)[..., None]
        return centre + np.array([0.25, 0.12, 0.06]) * np.sin(np.array([2.1, 3.3, 1.7]) * t + [0.0, 0.4, 1.1])

    def locked(t):  # (X, Y, Z, rX, rZ): the tilt that holds B and D at their lengths
        x = tcp(t).reshape(-1, 3)
        pose = truth.inverse_many(x)[1]
        return np.column_stack([x, pose[:, 3], pose[:, 5]]).reshape(*np.shape(t), 5)

    params = mech.random_parameters(np.random.default_rng(11)) | {"ma1": 3.1, "ma2": 2.4, "ma3": 1.7}
    ref = mech.inverse_dynamics(
        mech.Geometry.load(machine.geometry_file), params, locked, np.linspace(0, 3, 9), H, True
    )
    assert np.abs(ref.qd[:, 3:]).max() <= 1e-9 and np.abs(ref.qdd[:, 3:]).max() <= 1e-7  # B and D locked
    return ref, params


def test_forces_match_the_reference_5dof_mechanics_with_locked_links(machine, motion) -> None:
    ref, params = motion
    x, xd, xdd = ref.x[:, :3], ref.xd[:, :3], ref.xdd[:, :3]
    tau = machine.inverse_dynamics(x, xd, xdd, params)
    scale = np.abs(ref.tau[:, :3]).max()
    assert np.abs(tau - ref.tau[:, :3]).max() <= 1e-8 * scale
    theta = machine.parameter_vector(params)
    assert np.abs(machine.regressor(x, xd, xdd) @ theta - tau).max() <= 1e-10 * scale
    bary = machine.barycentric_from_named(params)
    phi = machine.regressor(x, xd, xdd, parameterization="barycentric")
    assert np.abs(phi @ machine.parameter_vector(bary, "barycentric") - tau).max() <= 1e-10 * scale
    q, qd, qdd = ref.q[:, :3], ref.qd[:, :3], ref.qdd[:, :3]
    assert np.abs(machine.inverse_dynamics_joint(q, qd, qdd, params) - tau).max() <= 1e-8 * scale
    assert np.abs(machine.regressor_joint(q, qd, qdd) @ theta - tau).max() <= 1e-8 * scale
    moved = machine.task_motion(q, qd, qdd)
    for got, expected in zip(moved, (x, xd, xdd)):
        assert np.abs(got - expected).max() <= 1e-8 * max(1.0, np.abs(expected).max())
    assert np.abs(machine.inverse_dynamics(x[0], xd[0], xdd[0], params) - tau[0]).max() == 0.0  # one sample


def test_the_standard_form_holds_and_inverts_the_forces(machine, motion) -> None:
    """J^T·Γ = M·ẍ + C·ẋ + g with C from the Christoffel symbols (Ṁ − 2C skew, Ṁ by central
    differences); the forward dynamics inverts the forces; the actuator-space form likewise."""
    ref, params = motion
    x, xd, xdd = ref.x[:, :3], ref.xd[:, :3], ref.xdd[:, :3]
    tau = ref.tau[:, :3]
    mass, velocity_force, gravity = machine.dynamics_terms(x, xd, params)
    jacobian = machine.jacobians(x).inverse_robot
    force = np.einsum("nji,nj->ni", jacobian, tau)
    assert (
        np.abs(np.einsum("nij,nj->ni", mass, xdd) + velocity_force + gravity - force).max()
        <= 1e-8 * np.abs(force).max()
    )
    assert np.all(np.linalg.eigvalsh(mass) > 0) and np.abs(mass - np.swapaxes(mass, 1, 2)).max() <= 1e-12
    coriolis = machine.coriolis_matrix(x, xd, params)
    assert np.abs(np.einsum("nij,nj->ni", coriolis, xd) - velocity_force).max() <= 1e-10 * np.abs(velocity_force).max()
    step = 1e-5
    rate = (machine.mass_matrix(x + step * xd, params) - machine.mass_matrix(x - step * xd, params)) / (2 * step)
    skew = rate - 2 * coriolis
    assert np.abs(skew + np.swapaxes(skew, 1, 2)).max() <= 1e-7 * np.abs(rate).max()
    assert np.abs(machine.gravity(x, params) - gravity).max() == 0.0
    assert np.abs(machine.forward_dynamics(x, xd, tau, params) - xdd).max() <= 1e-7 * np.abs(xdd).max()
    mass_q, velocity_q, gravity_q = machine.dynamics_terms(x, xd, params, space="actuator")
    assert (
        np.abs(np.einsum("nij,nj->ni", mass_q, ref.qdd[:, :3]) + velocity_q + gravity_q - tau).max()
        <= 1e-8 * np.abs(tau).max()
    )
    coriolis_q = machine.coriolis_matrix(x, xd, params, space="actuator")
    assert np.abs(np.einsum("nij,nj->ni", coriolis_q, ref.qd[:, :3]) - velocity_q).max() <= 1e-10 * np.abs(tau).max()


def test_its_mujoco_model_closes_the_loops(machine) -> None:
    mujoco = pytest.importorskip("mujoco")
    from gtau_runtime import export

    model = export.load(machine)
    rng = np.random.default_rng(5)
    for x in machine.forward_kinematics(machine.inverse_kinematics(np.array([[0.6, 0.2, 0.95], [1.4, 0.45, 1.1]]))):
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:] = export.mjcf_state(machine, x, rng.normal(0, 0.2, 3))
        mujoco.mj_forward(model, data)
        assert np.abs(data.efc_pos[: data.ne]).max() <= 1e-9
        assert np.abs(data.efc_vel[: data.ne]).max() <= 1e-9
