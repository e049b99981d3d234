"""Inverse kinematics: every link-length constraint holds, in the stated conventions."""

from __future__ import annotations

import tomllib

import numpy as np
from helpers import DEFAULT_GEOMETRY, workspace_poses


def _geometry(machine=None) -> dict:
    path = DEFAULT_GEOMETRY if machine is None else DEFAULT_GEOMETRY.parent / f"{machine.folder.name}.toml"
    return tomllib.loads(path.read_text())


def _rotation(axis: str, a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    zero, one = np.zeros_like(a), np.ones_like(a)
    rows = {
        "x": [[one, zero, zero], [zero, c, -s], [zero, s, c]],
        "y": [[c, zero, s], [zero, one, zero], [-s, zero, c]],
        "z": [[c, -s, zero], [s, c, zero], [zero, zero, one]],
    }[axis]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def platform_rotation(x: np.ndarray, ry: np.ndarray) -> np.ndarray:
    """R = Rx(rX)·Rz(rZ)·Ry(rY) (rX = rZ = 0 for the 3-DOF machine)."""
    rx = x[:, 3] if x.shape[1] == 5 else np.zeros(len(x))
    rz = x[:, 4] if x.shape[1] == 5 else np.zeros(len(x))
    return _rotation("x", rx) @ _rotation("z", rz) @ _rotation("y", ry)


def link_points(geometry: dict, x: np.ndarray, sol) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(carriage joint, platform joint) of each link from the IK solution, world frame."""
    rotation = platform_rotation(x, np.asarray(sol.rY))
    points = {}
    for name, link in geometry["links"].items():
        p = x[:, :3] + np.einsum("nij,j->ni", rotation, np.array(link["platform"]))
        carriage = [np.full(len(x), v) for v in link["carriage"]]
        points[name] = (np.column_stack([sol.q[:, link["track"] - 1], *carriage]), p)
    return points


def link_lengths(geometry: dict, machine, q: np.ndarray) -> dict[str, np.ndarray]:
    """The length each link must have: its file length, or q4 = |B|, q5 = |D| on the 5-DOF machine."""
    lengths = {name: np.full(len(q), link["length"]) for name, link in geometry["links"].items()}
    if machine.dof == 5:
        lengths["B"], lengths["D"] = q[:, 3], q[:, 4]
    return lengths


def test_all_six_link_lengths_hold(machine):
    geometry = _geometry(machine)
    x = workspace_poses(machine, 2000, seed=1)
    sol = machine.inverse_kinematics(x, full=True)
    lengths = link_lengths(geometry, machine, sol.q)
    for name, (a, p) in link_points(geometry, x, sol).items():
        error = np.abs(np.linalg.norm(p - a, axis=1) - lengths[name])
        assert error.max() < 1e-12, f"link {name}: length error {error.max():.2e} m"
        assert (a[:, 0] > p[:, 0]).all(), f"link {name}: carriage not ahead of the platform joint"


def test_reduction_to_the_3dof_lengths(machine):
    """At rX = rZ = 0 the telescopic links of the default geometry come out at L2 and L3."""
    if machine.dof != 5 or machine.folder.name != "gantry_tau":
        return
    geometry = _geometry(machine)
    x = workspace_poses(machine, 500, seed=4)
    x[:, 3:] = 0.0
    q = machine.inverse_kinematics(x)
    np.testing.assert_allclose(q[:, 3], geometry["links"]["B"]["length"], atol=1e-12)
    np.testing.assert_allclose(q[:, 4], geometry["links"]["D"]["length"], atol=1e-12)


def test_rotation_range_and_passive_angles(machine):
    geometry = _geometry(machine)
    x = workspace_poses(machine, 1000, seed=2)
    sol = machine.inverse_kinematics(x, full=True)
    assert ((sol.rY >= -np.pi / 2) & (sol.rY <= 0)).all()
    for k, (name, (a, p)) in enumerate(link_points(geometry, x, sol).items()):
        u = (p - a) / np.linalg.norm(p - a, axis=1)[:, None]
        phi, theta = sol.phi[:, k], sol.theta[:, k]
        expected = np.column_stack([np.sin(phi), -np.sin(theta) * np.cos(phi), np.cos(theta) * np.cos(phi)])
        np.testing.assert_allclose(expected, u, atol=1e-12, err_msg=f"link {name}: u != Rx(theta)·Ry(phi)·e_z")


def test_single_sample_matches_batch(machine):
    x = workspace_poses(machine, 5, seed=3)
    batch = machine.inverse_kinematics(x, full=True)
    for i in range(len(x)):
        one = machine.inverse_kinematics(x[i], full=True)
        assert one.q.shape == (machine.dof,) and isinstance(one.rY, float)
        np.testing.assert_array_equal(one.q, batch.q[i])
        assert one.rY == batch.rY[i]
    assert machine.inverse_kinematics(x[0]).shape == (machine.dof,)
