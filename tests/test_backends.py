"""Numba, C and a SymPy-lambdified reference of the same derivation agree."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from conftest import random_motion, random_parameters, workspace_poses

from codegen.reference import lambdify_kernel

TOLERANCE = 1e-12


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@pytest.fixture(scope="module")
def motion(gantry3):
    return random_motion(gantry3, 400, seed=31)


def test_ik_and_jacobians(gantry3, gantry3_c, derived_gantry3, motion):
    x = motion[0]
    for kernel, method in (
        ("ik", lambda m: m.inverse_kinematics(x, full=True)._asdict()),
        ("jacobians", lambda m: vars(m.jacobians(x))),
    ):
        numba_out, c_out = method(gantry3), method(gantry3_c)
        reference = lambdify_kernel(derived_gantry3, kernel)(x=x)
        rename = {"ry": "rY"}
        for name, value in reference.items():
            key = rename.get(name, name)
            value = value[:, 0] if name == "ry" else value
            assert _relative(numba_out[key], value) < TOLERANCE, f"{kernel}.{name}: numba vs sympy"
            assert _relative(c_out[key], numba_out[key]) < TOLERANCE, f"{kernel}.{name}: c vs numba"


def test_inverse_dynamics_and_regressor(gantry3, gantry3_c, derived_gantry3, motion):
    x, xd, xdd = motion
    theta = random_parameters(gantry3, 3)
    tau = gantry3.inverse_dynamics(x, xd, xdd, params=theta)
    reference = lambdify_kernel(derived_gantry3, "inverse_dynamics")(x=x, xd=xd, xdd=xdd, theta=theta)["tau"]
    assert _relative(tau, reference) < TOLERANCE
    assert _relative(gantry3_c.inverse_dynamics(x, xd, xdd, params=theta), tau) < TOLERANCE
    phi = gantry3.regressor(x, xd, xdd)
    reference = lambdify_kernel(derived_gantry3, "regressor")(x=x, xd=xd, xdd=xdd)["phi"]
    assert _relative(phi, reference) < TOLERANCE
    assert _relative(gantry3_c.regressor(x, xd, xdd), phi) < TOLERANCE


def test_numba_single_sample_kernels_are_callable_from_user_njit_code(gantry3):
    """What a control loop does: call the njit single-sample kernel from its own njit code."""
    kernels = gantry3.numba_kernels
    inverse_dynamics = kernels.inverse_dynamics

    @numba.njit
    def control_loop(x, xd, xdd, theta, tau):
        failures = 0
        for i in range(x.shape[0]):
            failures += inverse_dynamics(x[i], xd[i], xdd[i], theta, tau[i]) != 0
        return failures

    x, xd, xdd = random_motion(gantry3, 100, seed=32)
    theta = gantry3.parameter_vector()
    tau = np.empty_like(x)
    assert control_loop(x, xd, xdd, theta, tau) == 0
    np.testing.assert_array_equal(tau, gantry3.inverse_dynamics(x, xd, xdd))
    far = np.array([[1.0, 0.3, 3.0]])  # far above the workspace: unreachable
    assert control_loop(far, xd[:1], xdd[:1], theta, tau[:1]) == 1


def test_batch_status_marks_only_failed_samples(gantry3):
    kernels = gantry3.numba_kernels
    x = workspace_poses(gantry3, 10, seed=33)
    x[4] = [1.0, 0.3, 3.0]
    q, ry, phi, theta = np.empty((10, 3)), np.empty((10, 1)), np.empty((10, 6)), np.empty((10, 6))
    status = np.zeros(10, dtype=np.int32)
    kernels.ik_batch(x, q, ry, phi, theta, status)
    assert status[4] != 0 and (np.delete(status, 4) == 0).all()
    assert kernels.STATUS[int(status[4])]
