"""Every Jacobian against central finite differences of the inverse kinematics."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import workspace_poses
from test_kinematics import _geometry, link_points

STEP = 1e-6


def central_difference(f, x: np.ndarray, h: float = STEP) -> np.ndarray:
    """d f / d x (..., m, n) by 4th-order central differences, f: (N, n) -> (N, m)."""
    columns = []
    for j in range(x.shape[1]):
        e = np.zeros(x.shape[1])
        e[j] = h
        columns.append((-f(x + 2 * e) + 8 * f(x + e) - 8 * f(x - e) + f(x - 2 * e)) / (12 * h))
    return np.stack(columns, axis=-1)


@pytest.fixture(scope="module")
def poses(gantry3):
    return workspace_poses(gantry3, 200, seed=11, margin=0.01)


def test_inverse_robot_jacobian(gantry3, poses):
    jac = gantry3.jacobians(poses)
    fd = central_difference(gantry3.inverse_kinematics, poses)
    np.testing.assert_allclose(jac.inverse_robot, fd, rtol=0, atol=1e-8)


def test_robot_jacobian_inverts_it(gantry3, poses):
    jac = gantry3.jacobians(poses)
    identity = np.broadcast_to(np.eye(3), jac.robot.shape)
    np.testing.assert_allclose(jac.robot @ jac.inverse_robot, identity, atol=1e-11)
    # and against the inverse of the finite-difference dq/dx
    fd = central_difference(gantry3.inverse_kinematics, poses)
    np.testing.assert_allclose(jac.robot, np.linalg.inv(fd), rtol=1e-6, atol=1e-7)


def test_ry_gradient(gantry3, poses):
    jac = gantry3.jacobians(poses)
    fd = central_difference(lambda x: gantry3.inverse_kinematics(x, full=True).rY[:, None], poses)[:, 0, :]
    np.testing.assert_allclose(jac.ry_gradient, fd, atol=1e-8)


def test_platform_point_jacobians(gantry3, poses):
    geometry = _geometry()
    jac = gantry3.jacobians(poses)
    for k, name in enumerate(gantry3.links):

        def point(x, name=name):
            return link_points(geometry, x, gantry3.inverse_kinematics(x, full=True))[name][1]

        np.testing.assert_allclose(jac.platform_point[:, k], central_difference(point, poses), atol=1e-8, err_msg=name)


def _leg_point(link: dict, q: np.ndarray) -> np.ndarray:
    """Platform joint of a disconnected leg at joint variables q = (s, phi, theta) (eq. 5.6)."""
    s, phi, theta = q.T
    u = np.column_stack([np.sin(phi), -np.sin(theta) * np.cos(phi), np.cos(theta) * np.cos(phi)])
    a = np.column_stack([s, np.full(len(s), link["carriage"][0]), np.full(len(s), link["carriage"][1])])
    return a + link["length"] * u


def test_leg_jacobians_and_inverses(gantry3, poses):
    geometry = _geometry()
    sol = gantry3.inverse_kinematics(poses, full=True)
    jac = gantry3.jacobians(poses)
    for k, name in enumerate(gantry3.links):
        link = geometry["links"][name]
        leg_q = np.column_stack([sol.q[:, link["track"] - 1], sol.phi[:, k], sol.theta[:, k]])
        np.testing.assert_allclose(_leg_point(link, leg_q), link_points(geometry, poses, sol)[name][1], atol=1e-12)
        fd = central_difference(lambda q, link=link: _leg_point(link, q), leg_q)
        np.testing.assert_allclose(jac.leg[:, k], fd, atol=1e-8, err_msg=name)
        identity = np.broadcast_to(np.eye(3), jac.leg[:, k].shape)
        np.testing.assert_allclose(jac.inverse_leg[:, k] @ jac.leg[:, k], identity, atol=1e-10, err_msg=name)


def test_leg_variable_rates_through_the_inverse_leg_jacobians(gantry3, poses):
    """J'^-1 · dp/dx is the derivative of the leg variables (q_track, phi, theta) along x."""
    geometry = _geometry()
    jac = gantry3.jacobians(poses)
    for k, name in enumerate(gantry3.links):
        track = geometry["links"][name]["track"]

        def leg_variables(x, k=k, track=track):
            sol = gantry3.inverse_kinematics(x, full=True)
            return np.column_stack([sol.q[:, track - 1], sol.phi[:, k], sol.theta[:, k]])

        chained = jac.inverse_leg[:, k] @ jac.platform_point[:, k]
        np.testing.assert_allclose(chained, central_difference(leg_variables, poses), atol=1e-7, err_msg=name)
