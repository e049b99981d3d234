"""The barycentric parameterization (issue 5, item 1): ten standard parameters per rigid body.

Checked by other routes than the one that computed it: the power balance against the independent
reference mechanics (rigid-body energies with full inertia tensors, finite-difference
velocities), the exact map from the named parameters (a second, separately derived kernel), the
joint-space composite against the task-space kernel, and identification of a machine whose
bodies the named model cannot describe (off-axis centres of mass, products of inertia).
"""

from __future__ import annotations

import numpy as np
import pytest

import gtau_runtime as gt
from gtau_runtime import identification as gid

try:  # tests/ is on sys.path under pytest's default (prepend) import mode
    from reference import mechanics as mech
except ImportError:  # run from the repository root, or tests/ is a package
    from tests.reference import mechanics as mech

from helpers import random_motion

TOLERANCE = 1e-7  # power balance, as in test_power_balance
H = 2e-3
TIMES = np.linspace(0.0, 2.0, 50)
TELESCOPIC_NAMED = ("mt", "Itxx", "Ityy", "Itzz")


def random_bodies(machine: gt.GantryMachine, seed: int) -> dict[str, float]:
    """Physically consistent random bodies with no symmetry: mass 1..8 kg, centre of mass up to
    0.3 m off the frame origin in any direction, principal axes turned at random."""
    rng = np.random.default_rng(seed)
    params = {}
    for body in machine.barycentric_bodies:
        m = rng.uniform(1.0, 8.0)
        c = rng.uniform(-0.3, 0.3, 3)
        second = np.diag(rng.uniform(0.001, 0.05, 3) * m)  # Σ = ∫ r rᵀ dm about the centre of mass
        rotation, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        sigma = rotation @ second @ rotation.T
        inertia = np.trace(sigma) * np.eye(3) - sigma + m * (c @ c * np.eye(3) - np.outer(c, c))
        values = [m, *(m * c), inertia[0, 0], inertia[0, 1], inertia[0, 2], inertia[1, 1], inertia[1, 2], inertia[2, 2]]
        params.update({f"{body}_{f}": v for f, v in zip(mech.BARYCENTRIC_FIELDS, values)})
    params.update({name: rng.uniform(3.0, 8.0) for name in mech.actuator_parameters(machine.dof)})
    return params


def _geometry(machine: gt.GantryMachine) -> mech.Geometry:
    return mech.Geometry.load(machine.folder.parent.parent / "geometry" / f"{machine.folder.name}.toml")


def test_parameter_names_and_bodies(gantry3):
    five = gt.Gantry5()
    assert list(gantry3.barycentric_bodies) == list(mech.barycentric_bodies(False))
    assert list(five.barycentric_bodies) == list(mech.barycentric_bodies(True))
    assert len(gantry3.barycentric_params) == 73 and len(five.barycentric_params) == 95
    assert list(gantry3.barycentric_params)[:10] == [f"platform_{f}" for f in mech.BARYCENTRIC_FIELDS]


def test_named_parameters_map_exactly(machine_c):
    """Φ_b·(map of θ) = Φ·θ: the barycentric kernel, derived separately, gives the named model's
    forces for every rigid body (the 5-DOF named telescopic link is not rigid: left at zero).
    C backend (test_backends shows Numba = C)."""
    machine = machine_c
    x, xd, xdd = random_motion(machine, 200, 4)
    rng = np.random.default_rng(5)
    theta = machine.parameter_vector() * rng.uniform(0.5, 1.5, len(machine.params))
    theta[list(machine.params).index("mpcx")] = 0.07
    if machine.dof == 5:
        theta[[list(machine.params).index(n) for n in TELESCOPIC_NAMED]] = 0.0
    named = machine.regressor(x, xd, xdd) @ theta
    mapped = machine.barycentric_from_named(theta)
    bary = machine.inverse_dynamics(x, xd, xdd, params=mapped, parameterization="barycentric")
    assert np.abs(bary - named).max() < 1e-11 * np.abs(named).max()
    # the nominal barycentric parameters are the map of the nominal named ones
    assert machine.barycentric_params == pytest.approx(machine.barycentric_from_named(), rel=1e-15, abs=0)


@pytest.mark.parametrize("seed", (0, 1))
def test_power_balance_with_general_bodies(machine_c, seed):
    """Γ·q̇ = d(T + V)/dt along a random path, with random bodies (off-axis centres of mass,
    products of inertia) and the reference's own rigid-body energies (C backend)."""
    machine = machine_c
    geometry = _geometry(machine)
    ws = geometry.workspace
    traj = mech.SineTrajectory.random(
        np.random.default_rng(seed), [ws[a] for a in ("x", "y", "z", "rx", "rz")[: machine.dof]]
    )
    params = random_bodies(machine, 10 + seed)
    x, xd, xdd = traj.position(TIMES), traj.velocity(TIMES), traj.acceleration(TIMES)
    gamma = machine.inverse_dynamics(x, xd, xdd, params=params, parameterization="barycentric")
    pb = mech.power_balance(geometry, params, traj, TIMES, gamma, h=H, telescopic=machine.dof == 5)
    assert pb.rel_error < TOLERANCE, f"{machine!r}: relative error {pb.rel_error:.2e}"
    # teeth: a product of inertia of one link changed in the model only breaks the balance
    body = "D_rod" if machine.dof == 5 else "F"
    wrong = dict(params, **{f"{body}_Ixz": params[f"{body}_Ixz"] + 0.05})
    gamma = machine.inverse_dynamics(x, xd, xdd, params=wrong, parameterization="barycentric")
    pb = mech.power_balance(geometry, params, traj, TIMES, gamma, h=H, telescopic=machine.dof == 5)
    assert pb.rel_error > 100 * TOLERANCE, f"{body}_Ixz + 0.05 in the model only: relative error {pb.rel_error:.2e}"


@pytest.mark.parametrize("cls", (gt.Gantry3, gt.Gantry5))
def test_joint_space_barycentric_regressor(cls):
    """The composite (FK, joint_motion, regressor) equals the task-space kernel at the same motion."""
    machine = cls()
    x, xd, xdd = random_motion(machine, 100, 6)
    q = machine.inverse_kinematics(x)
    inverse_robot = machine.jacobians(x).inverse_robot
    qd = np.einsum("nij,nj->ni", inverse_robot, xd)
    x1, xd1, xdd1 = machine.task_motion(q, qd, np.zeros_like(qd))
    qdd = np.einsum("nij,nj->ni", inverse_robot, xdd - xdd1)
    joint = machine.regressor_joint(q, qd, qdd, parameterization="barycentric")
    task = machine.regressor(x, xd, xdd, parameterization="barycentric")
    assert np.abs(joint - task).max() < 1e-8 * np.abs(task).max()


def test_pseudo_inertias_of_general_bodies(gantry3):
    params = random_bodies(gantry3, 3)
    margins = gid.physical_margin(params)
    assert set(margins) == set(gantry3.barycentric_bodies) and min(margins.values()) > 0
    assert min(gid.physical_margin(gantry3.barycentric_params).values()) >= -1e-12
    bad = dict(params, A_Ixx=-params["A_Ixx"])
    assert gid.physical_margin(bad)["A"] < 0


def test_unknown_parameterization_is_refused(gantry3):
    x, xd, xdd = random_motion(gantry3, 2, 0)
    with pytest.raises(ValueError, match="parameterization: expected 'named' or 'barycentric'"):
        gantry3.regressor(x, xd, xdd, parameterization="standard")
    with pytest.raises(ValueError, match="params: unknown barycentric parameter 'mp'"):
        gantry3.inverse_dynamics(x, xd, xdd, params={"mp": 1.0}, parameterization="barycentric")


@pytest.fixture(scope="module")
def general_machine():
    """A 3-DOF machine with general bodies (the named model cannot describe them) along a 20 s
    multisine, its barycentric and named regressions."""
    m = gt.Gantry3()
    t = np.arange(0.0, 20.0, 4e-3)
    centre = [0.5 * sum(m.workspace[a]) for a in "xyz"]
    path = gt.multisine(t, centre, (0.5, 0.2, 0.12))
    truth = random_bodies(m, 21)
    clean = gid.simulate(m, path.x, path.xd, path.xdd, truth, t=t, parameterization="barycentric")
    base = gid.structural_base(m, parameterization="barycentric")
    return m, truth, clean, base


def test_barycentric_identification_noise_free(general_machine):
    """Noise-free data: the barycentric base parameters to 1e-8; the named model, which assumes
    centred, symmetric links, fits the same forces measurably worse."""
    m, truth, clean, base = general_machine
    assert base.rank == 39 and len(base.no_effect) == 6
    result = gid.identify(m, clean, parameterization="barycentric", base=base)
    true_base = base.values([truth[n] for n in base.names])
    assert np.abs(result.base_values - true_base).max() / np.abs(true_base).max() < 1e-8
    assert min(result.fit.values()) > 99.999999
    named = gid.identify(m, clean)
    assert min(named.fit.values()) < 99.0, named.fit


def test_barycentric_physical_estimate(general_machine):
    """1 % noise: every body's pseudo-inertia PSD and mass positive, fit within a point of OLS."""
    m, truth, clean, base = general_machine
    rms = np.sqrt(np.mean(clean.tau**2, axis=0))
    noisy = gid.Experiment(
        clean.q, clean.qd, clean.qdd, clean.tau + 0.01 * rms * np.random.default_rng(2).standard_normal(clean.tau.shape)
    )
    reg = gid.regression(m, noisy, parameterization="barycentric")
    ols = gid.identify(m, reg, parameterization="barycentric", base=base)
    physical = gid.identify(m, reg, method="physical", parameterization="barycentric", base=base)
    assert set(physical.margins) == set(m.barycentric_bodies)
    assert min(physical.margins.values()) >= -1e-9
    assert all(physical.params[f"{b}_m"] > 0 for b in m.barycentric_bodies)
    for actuator in ols.fit:
        assert physical.fit[actuator] > ols.fit[actuator] - 1.0
    assert "platform_m" in physical.report()
