"""Inverse kinematics: every link-length constraint holds, in the stated conventions."""

from __future__ import annotations

import tomllib

import numpy as np
from conftest import DEFAULT_GEOMETRY, workspace_poses


def _geometry():
    return tomllib.loads(DEFAULT_GEOMETRY.read_text())


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    zero, one = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, zero, s], -1), np.stack([zero, one, zero], -1), np.stack([-s, zero, c], -1)], -2)


def link_points(geometry: dict, x: np.ndarray, sol) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(carriage joint, platform joint) of each link from the IK solution, world frame."""
    rotation = rot_y(sol.rY)
    points = {}
    for name, link in geometry["links"].items():
        p = x + np.einsum("nij,j->ni", rotation, np.array(link["platform"]))
        a = np.column_stack(
            [sol.q[:, link["track"] - 1], np.full(len(x), link["carriage"][0]), np.full(len(x), link["carriage"][1])]
        )
        points[name] = (a, p)
    return points


def test_all_six_link_lengths_hold(gantry3):
    geometry = _geometry()
    x = workspace_poses(gantry3, 2000, seed=1)
    sol = gantry3.inverse_kinematics(x, full=True)
    for name, (a, p) in link_points(geometry, x, sol).items():
        error = np.abs(np.linalg.norm(p - a, axis=1) - geometry["links"][name]["length"])
        assert error.max() < 1e-12, f"link {name}: length error {error.max():.2e} m"
        assert (a[:, 0] > p[:, 0]).all(), f"link {name}: carriage not ahead of the platform joint"


def test_rotation_range_and_passive_angles(gantry3):
    geometry = _geometry()
    x = workspace_poses(gantry3, 1000, seed=2)
    sol = gantry3.inverse_kinematics(x, full=True)
    assert ((sol.rY >= -np.pi / 2) & (sol.rY <= 0)).all()
    for k, (name, (a, p)) in enumerate(link_points(geometry, x, sol).items()):
        u = (p - a) / geometry["links"][name]["length"]
        phi, theta = sol.phi[:, k], sol.theta[:, k]
        expected = np.column_stack([np.sin(phi), -np.sin(theta) * np.cos(phi), np.cos(theta) * np.cos(phi)])
        np.testing.assert_allclose(expected, u, atol=1e-12, err_msg=f"link {name}: u != Rx(theta)·Ry(phi)·e_z")


def test_single_sample_matches_batch(gantry3):
    x = workspace_poses(gantry3, 5, seed=3)
    batch = gantry3.inverse_kinematics(x, full=True)
    for i in range(len(x)):
        one = gantry3.inverse_kinematics(x[i], full=True)
        assert one.q.shape == (3,) and isinstance(one.rY, float)
        np.testing.assert_array_equal(one.q, batch.q[i])
        assert one.rY == batch.rY[i]
    assert gantry3.inverse_kinematics(x[0]).shape == (3,)
