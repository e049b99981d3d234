"""The 5-DOF machine and the rY solver: reduction to the 3-DOF machine, continuity of the chosen
root, and the root isolation itself."""

from __future__ import annotations

import inspect

import numpy as np
import numpy.polynomial.polynomial as npoly
import pytest
from helpers import descartes_coefficients, geometry_file, random_motion, random_parameters, workspace_poses

import gtau_runtime as gt

try:
    from reference import mechanics as mech
except ImportError:  # pragma: no cover
    from tests.reference import mechanics as mech


def test_reduction_to_the_3dof_machine():
    """At rX = rZ = 0 with zero rX/rZ rates, the 5-DOF machine moves like the 3-DOF one: q4 = L2,
    q5 = L3, and its carriage forces are the 3-DOF machine's (virtual work on the sub-manifold)."""
    m3, m5 = gt.Gantry3(), gt.Gantry5()
    x, xd, xdd = random_motion(m3, 500, seed=51)
    pad = np.zeros((len(x), 2))
    x5, xd5, xdd5 = (np.hstack([a, pad]) for a in (x, xd, xdd))
    q5 = m5.inverse_kinematics(x5)
    np.testing.assert_allclose(q5[:, :3], m3.inverse_kinematics(x), atol=1e-12)
    np.testing.assert_allclose(q5[:, 3:], np.broadcast_to([1.25, 1.25], (len(x), 2)), atol=1e-12)
    for params in (None, dict(zip(m3.params, random_parameters(m3, 5)))):
        tau3 = m3.inverse_dynamics(x, xd, xdd, params=params)
        # the telescopic actuators' masses do nothing while B and D keep their lengths
        tau5 = m5.inverse_dynamics(x5, xd5, xdd5, params=params and params | {"ma4": 4.0, "ma5": 5.0})
        error = np.abs(tau5[:, :3] - tau3).max() / np.abs(tau3).max()
        assert error < 1e-10, f"relative difference {error:.2e}"


def _sweep(machine, n: int, seed: int) -> np.ndarray:
    """A trajectory through the workspace: straight segments between random poses, n samples."""
    corners = workspace_poses(machine, 8, seed=seed)
    s = np.linspace(0.0, len(corners) - 1, n)
    k = np.minimum(s.astype(int), len(corners) - 2)
    f = (s - k)[:, None]
    return (1 - f) * corners[k] + f * corners[k + 1]


@pytest.mark.parametrize("stem", ["gantry_tau", "distinct_ce"])
@pytest.mark.parametrize("cls", [gt.Gantry3, gt.Gantry5])
def test_the_chosen_root_is_continuous_along_sweeps(cls, stem):
    """No branch jumps: each step of rY along a dense sweep is what its gradient predicts, and rY
    follows the independent reference solver (Newton continued from the previous sample)."""
    machine = cls(geometry=geometry_file(stem))
    x = _sweep(machine, 20_000, seed=52)
    ry = machine.inverse_kinematics(x, full=True).rY
    gradient = machine.jacobians(x).ry_gradient
    predicted = 0.5 * np.einsum("ni,ni->n", gradient[1:] + gradient[:-1], np.diff(x, axis=0))
    assert np.abs(np.diff(ry) - predicted).max() < 1e-8
    geometry = mech.Geometry.load(geometry_file(stem))
    rx, rz = (x[:, 3], x[:, 4]) if machine.dof == 5 else (0.0, 0.0)
    reference = mech.solve_pose(geometry, x[:, 0], x[:, 1], x[:, 2], rx, rz, telescopic=machine.dof == 5)
    np.testing.assert_allclose(ry, reference.rY, atol=1e-12)


# -- the root isolation (generated helper) -----------------------------------------------------
def _root(kernels, roots, scale=1.0, lo=-1.0, hi=0.0, guess=np.nan, candidate=np.nan, step=np.nan):
    c = scale * np.real(npoly.polyfromroots(roots))
    return kernels.root_in_interval(tuple(c), tuple(descartes_coefficients(c, lo, hi)), lo, hi, guess, candidate, step)


@pytest.fixture(scope="module")
def kernels():
    return gt.Gantry5().numba_kernels


def test_root_isolation_known_cases(kernels):
    assert _root(kernels, [-0.3, 0.8, 2.5, -3.0]) == pytest.approx(-0.3, abs=1e-9)
    assert _root(kernels, [-0.3, -0.7, 2.5, -3.0]) == pytest.approx(-0.3, abs=1e-9)  # the largest of two
    assert _root(kernels, [-0.7, -0.3, -0.31, 5.0]) == pytest.approx(-0.3, abs=1e-9)  # close roots
    assert np.isnan(_root(kernels, [0.3, 0.8, 2.5, -3.0]))  # none in [-1, 0]
    assert _root(kernels, [0.0, 0.8, 2.5, -3.0]) == 0.0  # at the upper end
    assert np.isnan(_root(kernels, [-1.0, 0.8, 2.5, -3.0]))  # exactly at the lower end: none (half-open)
    assert _root(kernels, [-0.5, -0.5, 2.0, 3.0]) == pytest.approx(-0.5, abs=1e-6)  # a double root
    assert _root(kernels, [-0.3, 0.8, 2.5, -3.0], guess=-0.9) == pytest.approx(-0.3, abs=1e-9)  # bad guess
    assert _root(kernels, [-0.3, 0.2 + 1j, 0.2 - 1j, 4.0, -2.0, 6.0]) == pytest.approx(-0.3, abs=1e-9)  # sextic
    # a converged Newton candidate is taken only where it is the interval's one root
    assert _root(kernels, [-0.3, 0.8, 2.5, -3.0], candidate=-0.3 + 1e-13, step=1e-9) == -0.3 + 1e-13
    assert _root(kernels, [-0.3, 0.8, 2.5, -3.0], candidate=-0.25, step=1e-2) == pytest.approx(-0.3, abs=1e-9)
    assert _root(kernels, [-0.3, -0.7, 2.5, -3.0], candidate=-0.7, step=1e-12) == pytest.approx(-0.3, abs=1e-9)
    assert np.isnan(_root(kernels, [0.3, 0.8, 2.5, -3.0], candidate=0.3, step=0.0))


def test_root_isolation_against_companion_eigenvalues(kernels):
    rng = np.random.default_rng(53)
    checked = 0
    for _ in range(2000):
        roots = rng.uniform(-1.5, 1.0, rng.integers(2, 7))
        if np.min(np.abs(roots[:, None] - roots[None, :]) + 10 * np.eye(len(roots))) < 1e-3:
            continue  # nearly multiple roots: conditioning, not isolation, limits the accuracy
        if np.any(np.abs(roots) < 1e-6) or np.any(np.abs(roots + 1) < 1e-6):
            continue
        inside = roots[(roots >= -1.0) & (roots <= 0.0)]
        found = _root(kernels, roots, scale=rng.uniform(0.1, 10.0))
        if inside.size == 0:
            assert np.isnan(found), roots
        else:
            assert found == pytest.approx(inside.max(), abs=1e-7), roots
        checked += 1
    assert checked > 1500


def _returned(part) -> list[str]:
    """The names of the live values a generated block part returns, in order."""
    returned = inspect.getsource(part).rsplit("return code, (", 1)[1].split(")", 1)[0]
    return [name.strip() for name in returned.split(",") if name.strip()]


def _parameters(part) -> list[str]:
    """A generated block part's parameters after ``early`` and ``code``."""
    return list(inspect.signature(part).parameters)[2:]


@pytest.mark.parametrize("stem", ["gantry_tau", "distinct_ce"])
def test_the_inline_newton_steps_settle_the_root_for_nearly_every_workspace_pose(stem):
    """The common case runs without the helper's search: the kernel's inline Newton steps from
    its guess (``codegen.ry_solver.GUESS_NEWTON_STEPS``) end close enough that the helper takes
    their result as it is for at least 95 % of the workspace's poses (two steps: 16 % on the
    bench's motion). The guess (a constant where it is one) only speeds the helper's search."""
    machine = gt.Gantry5(geometry=geometry_file(stem))
    kernels = machine.numba_kernels
    functions = kernels.ik_functions.py_func  # plain Python: the input angles' cos and sin
    head = kernels.ik_head.py_func  # the values the block loop passes to the helper
    names = _returned(head)
    steps = sorted(name for name in names if name.startswith("ry_guess_step"))
    assert steps, names
    last = steps[-1][len("ry_guess_step") :]
    x = workspace_poses(machine, 400, seed=54)
    taken = 0
    for pose in x:
        inputs = dict(zip(("X", "Y", "Z", "rX", "rZ"), pose))
        code, trig = functions(False, 0, *(inputs[n] for n in _parameters(functions)))
        inputs |= dict(zip(_returned(functions), trig))
        code, live = head(False, code, *(inputs[n] for n in _parameters(head)))
        value = dict(zip(names, live))
        c = tuple(value[f"ry_poly{k}"] for k in range(len([n for n in names if n.startswith("ry_poly")])))
        q = tuple(value[f"ry_descartes{k}"] for k in range(len(c) - 1)) + (c[0],)
        candidate, step = value[f"ry_guess_newton{last}"], value[f"ry_guess_step{last}"]
        root = kernels.root_in_interval(c, q, -1.0, 0.0, value.get("ry_guess", np.nan), candidate, step)
        assert code == 0 and np.isfinite(root)
        taken += root == candidate
    assert taken >= 0.95 * len(x), f"the Newton candidate taken for {taken} of {len(x)} poses"
