"""Numba, C and a SymPy-lambdified reference of the same derivation agree."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from helpers import random_motion, random_parameters, workspace_poses

import gtau_runtime as gt
from codegen.reference import lambdify_kernel

TOLERANCE = 1e-12


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@pytest.fixture(scope="module")
def motion(machine):
    return random_motion(machine, 400, seed=31)


def test_ik_and_jacobians(machine, machine_c, derived, motion):
    x = motion[0]
    for kernel, method in (
        ("ik", lambda m: m.inverse_kinematics(x, full=True)._asdict()),
        ("jacobians", lambda m: vars(m.jacobians(x))),
    ):
        native_out, c_out = method(machine), method(machine_c)
        reference = lambdify_kernel(derived, kernel)(x=x)
        rename = {"ry": "rY"}
        for name, value in reference.items():
            key = rename.get(name, name)
            value = value[:, 0] if name == "ry" else value
            assert _relative(native_out[key], value) < TOLERANCE, f"{kernel}.{name}: native vs sympy"
            assert _relative(c_out[key], native_out[key]) < TOLERANCE, f"{kernel}.{name}: c vs native"


def test_inverse_dynamics_and_regressor(machine, machine_c, derived, motion):
    x, xd, xdd = motion
    theta = random_parameters(machine, 3)
    tau = machine.inverse_dynamics(x, xd, xdd, params=theta)
    reference = lambdify_kernel(derived, "inverse_dynamics")(x=x, xd=xd, xdd=xdd, theta=theta)["tau"]
    assert _relative(tau, reference) < TOLERANCE
    assert _relative(machine_c.inverse_dynamics(x, xd, xdd, params=theta), tau) < TOLERANCE
    phi = machine.regressor(x, xd, xdd)
    reference = lambdify_kernel(derived, "regressor")(x=x, xd=xd, xdd=xdd)["phi"]
    assert _relative(phi, reference) < TOLERANCE
    assert _relative(machine_c.regressor(x, xd, xdd), phi) < TOLERANCE


def test_barycentric_regressor(machine, machine_c, derived, motion):
    """C against SymPy, and the default (native) path against C, on every geometry."""
    x, xd, xdd = motion
    reference = lambdify_kernel(derived, "regressor_barycentric")(x=x, xd=xd, xdd=xdd)["phi"]
    phi = machine_c.regressor(x, xd, xdd, parameterization="barycentric")
    assert _relative(phi, reference) < TOLERANCE
    assert _relative(machine.regressor(x, xd, xdd, parameterization="barycentric"), phi) < TOLERANCE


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
    assert _relative(tau, gantry3.inverse_dynamics(x, xd, xdd)) < TOLERANCE  # the default, native path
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


@pytest.mark.parametrize("cls", [gt.Gantry3, gt.Gantry5], ids=["gantry3", "gantry5"])
def test_raw_numba_kernels_refuse_wrongly_shaped_arrays(cls):
    """The unchecked fast path still never reads or writes out of bounds (the checks are the
    templates', the same on every geometry: the default one's kernels)."""
    machine = cls()
    kernels, n = machine.numba_kernels, machine.dof
    theta = machine.parameter_vector()
    with pytest.raises(ValueError, match=rf"inverse_dynamics: x must have shape \({n},\)"):
        kernels.inverse_dynamics(np.zeros(n + 1), np.zeros(n), np.zeros(n), theta, np.zeros(n))
    with pytest.raises(ValueError, match=rf"inverse_dynamics_batch: tau must have shape \(N, {n}\)"):
        kernels.inverse_dynamics_batch(
            *(np.zeros((4, n)),) * 3, theta, np.zeros((4, 3 if n == 5 else 5)), np.zeros(4, np.int32)
        )
    with pytest.raises(ValueError, match=r"inverse_dynamics_batch: x must have shape"):
        kernels.inverse_dynamics_batch(
            np.zeros((3, n)), *(np.zeros((4, n)),) * 2, theta, np.zeros((4, n)), np.zeros(4, np.int32)
        )
