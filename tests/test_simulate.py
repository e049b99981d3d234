"""The simulator (issue 7): energy conservation measured with the independent reference mechanics
(its own inverse kinematics and textbook energies; nothing generated), RK4's h⁴ convergence, and
a clear stop when the motion leaves the workspace."""

from __future__ import annotations

import numpy as np
import pytest

import gtau_runtime as gt
from gtau_runtime.simulate import LeftWorkspace, simulate

try:  # tests/ is on sys.path under pytest's default (prepend) import mode
    from reference import mechanics as mech
except ImportError:  # run from the repository root, or tests/ is a package
    from tests.reference import mechanics as mech

TIGHT = {"method": "adaptive", "rtol": 1e-12, "atol": 1e-13}


def with_carriages(machine) -> dict[str, float]:
    """The nominal parameters with actuator masses of 4-8 kg (carriages and drives)."""
    return machine.params | {f"ma{i + 1}": 4.0 + i for i in range(machine.dof)}


def reference_energy(machine, x: np.ndarray, xd: np.ndarray, params) -> tuple[np.ndarray, np.ndarray]:
    """(T, V) of each state from tests/reference/mechanics.py: body velocities by finite
    differences of its own IK along the line x + s·ẋ (the velocity J·ẋ at s = 0)."""
    geometry = mech.Geometry.load(machine.folder.parent.parent / "geometry" / f"{machine.folder.name}.toml")
    kinetic, potential = [], []
    for xi, vi in zip(x, xd):
        T, V = mech.energies(
            geometry,
            params,
            lambda s, xi=xi, vi=vi: xi + np.asarray(s)[..., None] * vi,
            np.array([0.0]),
            h=1e-3,
            telescopic=machine.dof == 5,
        )
        kinetic.append(T[0])
        potential.append(V[0])
    return np.array(kinetic), np.array(potential)


def _centre(machine) -> np.ndarray:
    return np.array([0.5 * sum(machine.workspace[a]) for a in ("x", "y", "z", "rx", "rz")[: machine.dof]])


@pytest.fixture(scope="module", params=[gt.Gantry3, gt.Gantry5], ids=["gantry3", "gantry5"])
def machine(request):
    return request.param()


def test_gravity_compensation_conserves_the_kinetic_energy(machine):
    """Γ = g_q: no net potential force, so T is constant along the coasting motion (the
    controller's g_q from the C library, the simulator's forward dynamics from Numba)."""
    xd0 = np.array([0.25, -0.15, 0.1, 0.2, -0.1][: machine.dof])
    model = type(machine)(backend="c")
    params = with_carriages(machine)

    def controller(t, x, xd):
        return model.gravity(x, space="actuator", params=params)

    run = simulate(machine, controller, _centre(machine), xd0, 0.2, 0.02, params=params, **TIGHT)
    kinetic, _ = reference_energy(machine, run.x, run.xd, params)
    assert np.abs(run.x[-1] - run.x[0]).max() > 0.02  # it moved
    assert np.ptp(kinetic) < 1e-8 * kinetic.mean(), np.ptp(kinetic) / kinetic.mean()


def test_free_fall_conserves_the_total_energy(machine):
    """Γ = 0 for 0.1 s from rest: T + V constant while T grows from 0 (relative to the final T)."""
    params = with_carriages(machine)
    zero = np.zeros(machine.dof)
    run = simulate(machine, lambda t, x, xd: zero, _centre(machine), zero, 0.1, 0.01, params=params, **TIGHT)
    kinetic, potential = reference_energy(machine, run.x, run.xd, params)
    energy = kinetic + potential
    assert kinetic[-1] > 1.0  # J: it fell
    assert np.abs(energy - energy[0]).max() < 1e-8 * kinetic[-1], np.abs(energy - energy[0]).max() / kinetic[-1]
    # the recorded actuator motion is that of the pose
    assert np.array_equal(run.q, machine.inverse_kinematics(run.x))


def test_rk4_energy_drift_shrinks_as_h4(gantry3):
    centre, rest = _centre(gantry3), np.zeros(3)
    drift, final = [], []
    for step in (0.02, 0.01, 0.005):
        run = simulate(gantry3, lambda t, x, xd: np.zeros(3), centre, rest, 0.2, step)
        kinetic, potential = reference_energy(gantry3, run.x[[0, -1]], run.xd[[0, -1]], gantry3.params)
        drift.append(abs((kinetic[1] + potential[1]) - (kinetic[0] + potential[0])))
        final.append(run.x[-1])
    ratios = [drift[0] / drift[1], drift[1] / drift[2]]
    assert all(12.0 < r < 21.0 for r in ratios), ratios
    exact = simulate(gantry3, lambda t, x, xd: np.zeros(3), centre, rest, 0.2, 0.005, **TIGHT).x[-1]
    assert np.abs(final[-1] - exact).max() < 1e-8  # m


@pytest.mark.parametrize("method", ("rk4", "adaptive"))
def test_leaving_the_workspace_stops_with_the_time_and_pose(gantry3, method):
    hold = lambda t, x, xd: gantry3.gravity(x, space="actuator")  # noqa: E731 - coast sideways
    with pytest.raises(LeftWorkspace, match=r"left the reachable workspace at t = [0-9.]+ s, x = \[") as info:
        simulate(gantry3, hold, _centre(gantry3), np.array([0.0, 3.0, 0.0]), 1.0, 1e-3, method=method)
    assert 0.05 < info.value.t < 1.0 and info.value.x[1] > gantry3.workspace["y"][1]


def test_bad_input_is_named(gantry3):
    centre = _centre(gantry3)
    with pytest.raises(ValueError, match=r"controller: at t = 0 s returned"):
        simulate(gantry3, lambda t, x, xd: np.zeros(2), centre, np.zeros(3), 0.1)
    with pytest.raises(ValueError, match=r"x0: expected 3 finite numbers"):
        simulate(gantry3, lambda t, x, xd: np.zeros(3), centre[:2], np.zeros(3), 0.1)
    with pytest.raises(ValueError, match=r"method: expected 'rk4' or 'adaptive'"):
        simulate(gantry3, lambda t, x, xd: np.zeros(3), centre, np.zeros(3), 0.1, method="euler")
    with pytest.raises(ValueError, match=r"step: expected 0 < step <= duration"):
        simulate(gantry3, lambda t, x, xd: np.zeros(3), centre, np.zeros(3), 0.1, step=1.0)
    with pytest.raises(ValueError, match=r"x: sample 0 cannot be handled"):
        simulate(gantry3, lambda t, x, xd: np.zeros(3), centre + [0.0, 5.0, 0.0], np.zeros(3), 0.1)
