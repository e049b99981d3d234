"""Whole-machine dynamics in standard form (issue 7): M(x), C(x, ẋ), g(x), their actuator-space
forms and the forward dynamics, each checked by another route than the one that made it: the
inverse-dynamics kernel (M column by column, the whole equation), finite differences of M along
the motion (Ṁ − 2C skew), and the actuator motion of ``gid.actuator_motion``.

Numba on the default geometry, C on the other one (test_backends-style agreement is checked
here too), to keep the compilation of the large kernels to one backend per geometry."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import random_motion, random_parameters

from gtau_runtime import identification as gid


@pytest.fixture
def dyn(machine, machine_c):
    """Numba for the 3-DOF machine on the default geometry, C elsewhere (the 5-DOF Numba kernels:
    ``test_numba_and_c_agree``)."""
    return machine if (machine.machine, machine.folder.name) == ("gantry3", "gantry_tau") else machine_c


def _relative(a, b) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def test_mass_matrix_is_symmetric_positive_definite_and_the_inverse_dynamics_slope(dyn):
    x, _, _ = random_motion(dyn, 1000, 21)
    theta = random_parameters(dyn, 4)
    mass = dyn.mass_matrix(x, params=theta)
    assert np.array_equal(mass, np.swapaxes(mass, 1, 2))
    assert np.linalg.eigvalsh(mass).min() > 0
    actuator = dyn.mass_matrix(x, params=theta, space="actuator")
    assert np.array_equal(actuator, np.swapaxes(actuator, 1, 2)) and np.linalg.eigvalsh(actuator).min() > 0
    # another route: J^T·Γ is affine in ẍ, so its slope along e_j is M's column j
    sample = slice(0, 100)
    jt = np.swapaxes(dyn.jacobians(x[sample]).inverse_robot, 1, 2)  # (dq/dx)^T
    zeros = np.zeros_like(x[sample])
    rest = dyn.inverse_dynamics(x[sample], zeros, zeros, params=theta)
    for j in range(dyn.dof):
        unit = zeros.copy()
        unit[:, j] = 1.0
        column = np.einsum("nij,nj->ni", jt, dyn.inverse_dynamics(x[sample], zeros, unit, params=theta) - rest)
        assert _relative(mass[sample][:, :, j], column) < 1e-10, j
    gravity = np.einsum("nij,nj->ni", jt, rest)
    assert _relative(dyn.gravity(x[sample], params=theta), gravity) < 1e-12


def _mass_rate(dyn, x, xd, space: str, theta) -> np.ndarray:
    """dM/dt along ẋ by a 4th-order central difference, steps h·|ẋ| = 2e-4 m (its truncation error
    falls 16× per halving from 2e-9 at 1e-3 m to the rounding floor, ~1e-12, here)."""
    h = 2e-4 / np.linalg.norm(xd, axis=1, keepdims=True)
    weights = {-2: 1 / 12, -1: -8 / 12, 1: 8 / 12, 2: -1 / 12}
    total = 0.0
    for k, w in weights.items():
        total = total + w * dyn.mass_matrix(x + k * h * xd, params=theta, space=space)
    return total / h[:, :, None]


@pytest.mark.parametrize("space", ("task", "actuator"))
def test_mdot_minus_2c_is_skew_symmetric(dyn, space):
    x, xd, _ = random_motion(dyn, 200, 22)
    theta = random_parameters(dyn, 5)
    rng = np.random.default_rng(7)
    y = rng.standard_normal(x.shape)
    mass_rate = _mass_rate(dyn, x, xd, space, theta)
    coriolis = dyn.coriolis_matrix(x, xd, params=theta, space=space)
    scale = np.einsum("ni,nij,nj->n", np.abs(y), np.abs(mass_rate), np.abs(y)).max()
    skew = np.einsum("ni,nij,nj->n", y, mass_rate - 2 * coriolis, y)
    assert np.abs(skew).max() < 1e-10 * scale, np.abs(skew).max() / scale
    # teeth: with C in place of 2C the form is far from zero
    assert np.abs(np.einsum("ni,nij,nj->n", y, mass_rate - coriolis, y)).max() > 1e-3 * scale
    # and C·ẋ is the velocity force of the one-call kernel
    rates = xd if space == "task" else np.einsum("nij,nj->ni", dyn.jacobians(x).inverse_robot, xd)
    _, velocity_force, _ = dyn.dynamics_terms(x, xd, params=theta, space=space)
    assert _relative(np.einsum("nij,nj->ni", coriolis, rates), velocity_force) < 1e-12


def test_standard_form_reproduces_the_inverse_dynamics(dyn):
    x, xd, xdd = random_motion(dyn, 300, 23)
    theta = random_parameters(dyn, 6)
    tau = dyn.inverse_dynamics(x, xd, xdd, params=theta)
    mass, velocity_force, gravity = dyn.dynamics_terms(x, xd, params=theta)
    robot = dyn.jacobians(x).robot  # dx/dq: Γ = R^T·F
    generalized = np.einsum("nij,nj->ni", mass, xdd) + velocity_force + gravity
    assert _relative(np.einsum("nji,nj->ni", robot, generalized), tau) < 1e-12
    coriolis = dyn.coriolis_matrix(x, xd, params=theta)
    generalized = np.einsum("nij,nj->ni", mass, xdd) + np.einsum("nij,nj->ni", coriolis, xd) + gravity
    assert _relative(np.einsum("nji,nj->ni", robot, generalized), tau) < 1e-12
    # actuator space, with the actuator motion from another route (joint_motion, FK)
    q, qd, qdd = gid.actuator_motion(dyn, x, xd, xdd)
    mass_q, velocity_q, gravity_q = dyn.dynamics_terms(x, xd, params=theta, space="actuator")
    coriolis_q = dyn.coriolis_matrix(x, xd, params=theta, space="actuator")
    actuator = np.einsum("nij,nj->ni", mass_q, qdd) + np.einsum("nij,nj->ni", coriolis_q, qd) + gravity_q
    assert _relative(actuator, tau) < 1e-10
    assert _relative(np.einsum("nij,nj->ni", mass_q, qdd) + velocity_q + gravity_q, tau) < 1e-10


def test_forward_dynamics_inverts_the_inverse_dynamics(dyn):
    x, xd, xdd = random_motion(dyn, 300, 24)
    theta = random_parameters(dyn, 7)
    tau = dyn.inverse_dynamics(x, xd, xdd, params=theta)
    assert np.abs(dyn.forward_dynamics(x, xd, tau, params=theta) - xdd).max() < 1e-10 * np.abs(xdd).max()
    rng = np.random.default_rng(8)
    forces = 200.0 * rng.standard_normal(x.shape)
    accelerations = dyn.forward_dynamics(x, xd, forces, params=theta)
    assert _relative(dyn.inverse_dynamics(x, xd, accelerations, params=theta), forces) < 1e-10


def test_numba_and_c_agree(machine, machine_c):
    if machine.folder.name != "gantry_tau":
        pytest.skip("Numba's compilation of these kernels is tested on the default geometry")
    x, xd, xdd = random_motion(machine, 50, 25)
    tau = machine.inverse_dynamics(x, xd, xdd)
    calls = (
        lambda m: m.mass_matrix(x),
        lambda m: m.coriolis_matrix(x, xd),
        lambda m: m.gravity(x),
        lambda m: np.concatenate([a.reshape(len(x), -1) for a in m.dynamics_terms(x, xd)], axis=1),
        lambda m: np.concatenate([a.reshape(len(x), -1) for a in m.dynamics_terms(x, xd, space="actuator")], axis=1),
        lambda m: m.coriolis_matrix(x, xd, space="actuator"),
        lambda m: m.forward_dynamics(x, xd, tau),
    )
    # the 5-DOF machine: the kernels the simulator uses (the others come from the same template;
    # each Numba compilation of the large 5-DOF kernels costs about ten seconds)
    for call in calls if machine.dof == 3 else calls[3:4] + calls[-1:]:
        assert _relative(call(machine_c), call(machine)) < 1e-12


def test_single_samples_and_bad_input(gantry3):
    x, xd, _ = random_motion(gantry3, 3, 26)
    assert gantry3.mass_matrix(x[0]).shape == (3, 3) and gantry3.gravity(x[0]).shape == (3,)
    assert np.array_equal(gantry3.coriolis_matrix(x[1], xd[1]), gantry3.coriolis_matrix(x, xd)[1])
    with pytest.raises(ValueError, match=r"space: expected 'task' or 'actuator', got 'joint'"):
        gantry3.mass_matrix(x, space="joint")
    with pytest.raises(ValueError, match=r"xd: shape \(2, 3\) must match x's \(3, 3\)"):
        gantry3.coriolis_matrix(x, xd[:2])
    tau = np.zeros_like(x)
    tau[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"tau"):
        gantry3.forward_dynamics(x, xd, tau)
    far = x.copy()
    far[2, 1] = 5.0  # Y = 5 m: out of the links' reach
    with pytest.raises(ValueError, match=r"x: sample 2 cannot be handled"):
        gantry3.gravity(far)
