"""Every Jacobian against central finite differences of the inverse kinematics."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import workspace_poses
from test_kinematics import _geometry, link_points

STEP = 1e-6
TELESCOPIC = ("B", "D")


def central_difference(f, x: np.ndarray, h: float = STEP) -> np.ndarray:
    """d f / d x (..., m, n) by 4th-order central differences, f: (N, n) -> (N, m)."""
    columns = []
    for j in range(x.shape[1]):
        e = np.zeros(x.shape[1])
        e[j] = h
        columns.append((-f(x + 2 * e) + 8 * f(x + e) - 8 * f(x - e) + f(x - 2 * e)) / (12 * h))
    return np.stack(columns, axis=-1)


@pytest.fixture(scope="module")
def poses(machine):
    return workspace_poses(machine, 200, seed=11, margin=0.01)


def test_inverse_robot_jacobian(machine, poses):
    jac = machine.jacobians(poses)
    fd = central_difference(machine.inverse_kinematics, poses)
    np.testing.assert_allclose(jac.inverse_robot, fd, rtol=0, atol=1e-8)


def test_robot_jacobian_inverts_it(machine, poses):
    jac = machine.jacobians(poses)
    identity = np.broadcast_to(np.eye(machine.dof), jac.robot.shape)
    np.testing.assert_allclose(jac.robot @ jac.inverse_robot, identity, atol=1e-11)
    fd = central_difference(machine.inverse_kinematics, poses)
    np.testing.assert_allclose(jac.robot, np.linalg.inv(fd), rtol=1e-6, atol=1e-7)


def test_ry_gradient(machine, poses):
    jac = machine.jacobians(poses)
    fd = central_difference(lambda x: machine.inverse_kinematics(x, full=True).rY[:, None], poses)[:, 0, :]
    np.testing.assert_allclose(jac.ry_gradient, fd, atol=1e-8)


def test_platform_point_jacobians(machine, poses):
    geometry = _geometry(machine)
    jac = machine.jacobians(poses)
    for k, name in enumerate(machine.links):

        def point(x, name=name):
            return link_points(geometry, x, machine.inverse_kinematics(x, full=True))[name][1]

        np.testing.assert_allclose(jac.platform_point[:, k], central_difference(point, poses), atol=1e-8, err_msg=name)


def _leg_point(link: dict, q: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Platform joint of a disconnected leg at joint variables q = (s, phi, theta) (eq. 5.6)."""
    s, phi, theta = q.T
    u = np.column_stack([np.sin(phi), -np.sin(theta) * np.cos(phi), np.cos(theta) * np.cos(phi)])
    a = np.column_stack([s, np.full(len(s), link["carriage"][0]), np.full(len(s), link["carriage"][1])])
    return a + length[:, None] * u


def _leg_state(machine, geometry, sol, x, k, name):
    """(link, leg variables (s, phi, theta), current length, unit vector) of link ``name``."""
    link = geometry["links"][name]
    a, p = link_points(geometry, x, sol)[name]
    length = np.linalg.norm(p - a, axis=1)
    leg_q = np.column_stack([sol.q[:, link["track"] - 1], sol.phi[:, k], sol.theta[:, k]])
    return link, leg_q, length, (p - a) / length[:, None]


def test_leg_jacobians_and_inverses(machine, poses):
    geometry = _geometry(machine)
    sol = machine.inverse_kinematics(poses, full=True)
    jac = machine.jacobians(poses)
    identity = np.broadcast_to(np.eye(3), (len(poses), 3, 3))
    for k, name in enumerate(machine.links):
        link, leg_q, length, unit = _leg_state(machine, geometry, sol, poses, k, name)
        np.testing.assert_allclose(
            _leg_point(link, leg_q, length), link_points(geometry, poses, sol)[name][1], atol=1e-12
        )
        fd = central_difference(lambda q, link=link, length=length: _leg_point(link, q, length), leg_q)
        np.testing.assert_allclose(jac.leg[:, k], fd, atol=1e-8, err_msg=name)
        if machine.dof == 5 and name in TELESCOPIC:  # (pd - s_dot e_x) -> (phi, theta, ell) rates
            solved = np.concatenate([jac.leg[:, k, :, 1:], unit[:, :, None]], axis=2)
        else:
            solved = jac.leg[:, k]
        np.testing.assert_allclose(jac.inverse_leg[:, k] @ solved, identity, atol=1e-10, err_msg=name)


def test_leg_variable_rates_through_the_inverse_leg_jacobians(machine, poses):
    """J'^-1 · dp/dx is the derivative of the leg variables along x: (q_track, phi, theta), or
    for a telescopic link (phi, theta, length) from dp/dx - e_x·dq_track/dx."""
    geometry = _geometry(machine)
    jac = machine.jacobians(poses)
    for k, name in enumerate(machine.links):
        track = geometry["links"][name]["track"]
        telescopic = machine.dof == 5 and name in TELESCOPIC

        def leg_variables(x, k=k, track=track, name=name, telescopic=telescopic):
            sol = machine.inverse_kinematics(x, full=True)
            last = sol.q[:, 3 if name == "B" else 4] if telescopic else None
            first = [sol.q[:, track - 1]] if not telescopic else []
            return np.column_stack([*first, sol.phi[:, k], sol.theta[:, k], *([last] if telescopic else [])])

        moved = jac.platform_point[:, k].copy()
        if telescopic:
            moved[:, 0, :] -= jac.inverse_robot[:, track - 1, :]
        chained = jac.inverse_leg[:, k] @ moved
        np.testing.assert_allclose(chained, central_difference(leg_variables, poses), atol=1e-7, err_msg=name)
