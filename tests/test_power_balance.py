"""Power balance of the generated 3-DOF inverse dynamics against an independent reference.

For a frictionless machine (carriages and drives of reflected mass ma_i, kinetic energy
½·ma_i·q̇_i²), along any smooth trajectory

    Γ(t)·q̇(t) = d/dt (T + V)(t).

Γ comes from ``Gantry3.inverse_dynamics`` (the model under test, fed the trajectory's exact
x, ẋ, ẍ); q̇, T and V come from ``tests/reference/mechanics.py``: own Newton inverse
kinematics, finite-difference body velocities, textbook energies. Nothing from ``codegen/`` or
the generated expressions is evaluated on the reference side.
"""

from __future__ import annotations

import numpy as np
import pytest

try:  # tests/ is on sys.path under pytest's default (prepend) import mode
    from reference import mechanics as mech
except ImportError:  # run from the repository root, or tests/ is a package
    from tests.reference import mechanics as mech

TOLERANCE = 1e-7  # on max_t |Γ·q̇ - dE/dt| / max_t |dE/dt|
H = 2e-3  # finite-difference step in s (8th-order stencils; see test_step_size_is_converged)
SEEDS = (0, 1, 2)
TIMES = np.linspace(0.0, 2.0, 50)
# In the 3-DOF machine the platform only turns about Y (ω = ṙY e_y): these parameters carry no
# energy and must not enter Γ at all.
INVISIBLE_3DOF = ("Ipxx", "Ipzz", "mpcy")


@pytest.fixture(scope="module")
def geom():
    return mech.Geometry.load()


@pytest.fixture(scope="module")
def nominal(gantry3, geom):
    params = gantry3.params
    assert set(params) == {*mech.PARAMETERS, *mech.actuator_parameters(3)}
    assert list(params)[-3:] == list(mech.actuator_parameters(3))  # after the 19 names
    assert params == geom.inertial | dict.fromkeys(mech.actuator_parameters(3), 0.0)  # absent: 0
    return params


def random_params(seed: int, dof: int = 3) -> dict[str, float]:
    """Positive masses, distinct positive principal inertias, nonzero first moments
    (``mech.random_parameters``), actuator masses ma1..ma_dof of 2-8 kg."""
    rng = np.random.default_rng(1000 + seed)
    return mech.random_parameters(rng) | {name: rng.uniform(2.0, 8.0) for name in mech.actuator_parameters(dof)}


def trajectory(geom, seed: int) -> mech.SineTrajectory:
    ws = geom.workspace
    return mech.SineTrajectory.random(np.random.default_rng(seed), [ws["x"], ws["y"], ws["z"]])


def model_gamma(gantry3, traj, params=None, t=TIMES):
    return gantry3.inverse_dynamics(traj.position(t), traj.velocity(t), traj.acceleration(t), params=params)


def as_vector(gantry3, params: dict[str, float]) -> np.ndarray:
    return np.array([params[name] for name in gantry3.params])


# -- the reference itself --------------------------------------------------------------------
def test_reference_pose_matches_constraints_and_model_ik(geom, gantry3):
    """Own IK: all six lengths hold (asserted inside solve_pose) and agree with the model's IK."""
    ws = geom.workspace
    rng = np.random.default_rng(7)
    x = np.column_stack([rng.uniform(*ws[k], 500) for k in ("x", "y", "z")])
    pose = mech.solve_pose(geom, *x.T, check=1e-12)
    for k in mech.LINKS:
        np.testing.assert_allclose(pose.length[k], geom.links[k].length, rtol=0, atol=1e-12)
    assert np.all((pose.rY >= -np.pi / 2) & (pose.rY <= 0))
    ik = gantry3.inverse_kinematics(x, full=True)  # cross-check only; never used in the reference
    np.testing.assert_allclose(pose.q, ik.q, rtol=0, atol=1e-11)
    np.testing.assert_allclose(pose.rY, ik.rY, rtol=0, atol=1e-11)


def test_reference_general_rotation_and_telescopic(geom):
    """5-DOF use: rX, rZ given, B and D lengths as outputs; at rX = rZ = 0 they are the file's."""
    ws = geom.workspace
    rng = np.random.default_rng(8)
    x = np.column_stack([rng.uniform(*ws[k], 300) for k in ("x", "y", "z", "rx", "rz")])
    pose = mech.solve_pose(geom, *x.T, telescopic=True)
    assert pose.q.shape == (300, 5)
    np.testing.assert_allclose(pose.q[:, 3], pose.length["B"], rtol=0, atol=0)
    R = pose.R
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    flat = mech.solve_pose(geom, *x[:, :3].T, telescopic=True)
    np.testing.assert_allclose(flat.q[:, 3:], 1.25, rtol=0, atol=1e-12)


def test_reference_kinematics_known_answers(geom):
    """FD velocities against exact ones: TCP velocity, and each link's COM velocity against the
    midpoint of its joint velocities v_a = (q̇, 0, 0), v_p = ẋ + ω × R·b."""
    traj = trajectory(geom, 0)
    s = mech.body_states(geom, traj, TIMES, H)
    _, R, v, w, wb = s["platform"]
    np.testing.assert_allclose(v, traj.velocity(TIMES), rtol=0, atol=1e-10)
    np.testing.assert_allclose(w[:, [0, 2]], 0, atol=1e-10)  # 3-DOF: rotation about Y only
    for k in mech.LINKS:
        link = geom.links[k]
        va = np.zeros_like(v)
        va[:, 0] = s["qd"][:, link.track - 1]
        vp = v + np.cross(w, R @ np.array(link.platform))
        np.testing.assert_allclose(s[k][2], 0.5 * (va + vp), rtol=0, atol=1e-9, err_msg=f"link {k}")
        # the link's ω is consistent with its end velocities: ω × (p - a) = v_p - v_a
        RK = s[k][1]
        d = 2 * (RK @ np.array([0.0, 0.0, link.length / 2]))
        np.testing.assert_allclose(np.cross(s[k][3], d), vp - va, rtol=0, atol=1e-9, err_msg=f"link {k}")


def test_reference_energy_known_answer(geom, nominal):
    """Point mass on the platform only: dE/dt = mp ẋ·(ẍ + g e_z) exactly."""
    params = {name: 0.0 for name in mech.PARAMETERS} | {"mp": 2.5}
    for seed in SEEDS:
        traj = trajectory(geom, seed)
        _, dEdt = mech.reference_power(geom, params, traj, TIMES, H)
        exact = 2.5 * np.sum(traj.velocity(TIMES) * (traj.acceleration(TIMES) + [0, 0, geom.gravity]), -1)
        err = np.max(np.abs(dEdt - exact)) / np.max(np.abs(exact))
        assert err < 1e-9, f"seed {seed}: reference dE/dt off the exact value by {err:.2e} (relative)"


def test_step_size_is_converged(geom):
    """Halving h changes the reference's q̇ and dE/dt far below the tolerance."""
    params = random_params(0)
    traj = trajectory(geom, 0)
    qd1, e1 = mech.reference_power(geom, params, traj, TIMES, H)
    qd2, e2 = mech.reference_power(geom, params, traj, TIMES, H / 2)
    change = np.max(np.abs(e1 - e2)) / np.max(np.abs(e1))
    assert change < 1e-3 * TOLERANCE, f"dE/dt changes by {change:.2e} (relative) when halving h"
    assert np.max(np.abs(qd1 - qd2)) < 1e-10


# -- the model under test ----------------------------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("which", ["nominal", "random"])
def test_power_balance(geom, gantry3, nominal, seed, which):
    traj = trajectory(geom, seed)
    if which == "nominal":
        params, model_params = nominal, None
    else:
        params = random_params(seed)
        model_params = as_vector(gantry3, params)  # the full-vector form of ``params``
    pb = mech.power_balance(geom, params, traj, TIMES, model_gamma(gantry3, traj, model_params), H)
    print(f"{which} seed {seed}: rel error {pb.rel_error:.3e}, max|dE/dt| = {np.max(np.abs(pb.dEdt)):.3g} W")
    assert pb.rel_error < TOLERANCE, (
        f"{which} params, seed {seed}: max|Γ·q̇ - dE/dt| / max|dE/dt| = {pb.rel_error:.3e} "
        f"(max|dE/dt| = {np.max(np.abs(pb.dEdt)):.3g} W, worst at t = {TIMES[np.argmax(np.abs(pb.residual))]:.3f} s)"
    )


@pytest.mark.parametrize("name", [p for p in mech.PARAMETERS if p not in INVISIBLE_3DOF] + ["ma1", "ma2", "ma3"])
def test_power_balance_per_parameter(geom, gantry3, name):
    """Each parameter alone (all others zero): isolates the platform and each body type's terms."""
    params = {p: 0.0 for p in mech.PARAMETERS} | {name: 1.0}
    worst = 0.0
    for seed in SEEDS:
        traj = trajectory(geom, seed)
        pb = mech.power_balance(geom, params, traj, TIMES, model_gamma(gantry3, traj, params), H)
        worst = max(worst, pb.rel_error)
    print(f"only {name} = 1: rel error {worst:.3e}")
    assert worst < TOLERANCE, f"only {name} = 1: relative power error {worst:.3e}"


@pytest.mark.parametrize("name", INVISIBLE_3DOF)
def test_invisible_parameters_do_not_enter(geom, gantry3, name):
    """Ipxx, Ipzz, mpcy carry no energy in the 3-DOF gantry3, so Γ must not depend on them."""
    params = {p: 0.0 for p in mech.PARAMETERS} | {name: 1.0}
    traj = trajectory(geom, 0)
    _, dEdt = mech.reference_power(geom, params, traj, TIMES, H)
    assert np.max(np.abs(dEdt)) < 1e-12
    gamma = model_gamma(gantry3, traj, params)
    assert np.max(np.abs(gamma)) < 1e-9, f"only {name} = 1 gives max|Γ| = {np.max(np.abs(gamma)):.3e} N"


# -- the check has teeth -----------------------------------------------------------------------
@pytest.mark.parametrize("name", [p for p in mech.PARAMETERS if p not in INVISIBLE_3DOF])
def test_teeth_reference_perturbed(geom, gantry3, nominal, name):
    """Changing one parameter in the reference only, by 1% of its body's scale (mass: 1% of it;
    first moment: 1 mm·mp; inertia: 1% of the body's largest principal inertia), breaks the
    balance by far more than the tolerance."""
    traj = trajectory(geom, 0)
    gamma = model_gamma(gantry3, traj)
    if name.startswith("mpc"):
        delta = 1e-3 * nominal["mp"]
    elif name.startswith("I"):
        delta = 0.01 * max(nominal[name[:2] + axis] for axis in ("xx", "yy", "zz"))
    else:
        delta = 0.01 * nominal[name]
    perturbed = dict(nominal) | {name: nominal[name] + delta}
    rel = mech.power_balance(geom, perturbed, traj, TIMES, gamma, H).rel_error
    print(f"teeth: {name} + {delta:.3g} in the reference only -> rel error {rel:.3e} = {rel / TOLERANCE:.0f} x tol")
    assert rel > 30 * TOLERANCE, f"{name} + {delta:.3g} in the reference only: relative error just {rel:.3e}"


def test_teeth_swapped_inertias_in_model(geom, gantry3):
    """Random parameters; the model gets each link type's Ixx and Iyy swapped: the balance must
    break by orders of magnitude (the full link angular velocity matters, not just its axis)."""
    params = random_params(1)
    swapped = dict(params)
    for a, b in (("Ilxx", "Ilyy"), ("Isxx", "Isyy"), ("Itxx", "Ityy")):
        swapped[a], swapped[b] = params[b], params[a]
    traj = trajectory(geom, 1)
    good = mech.power_balance(geom, params, traj, TIMES, model_gamma(gantry3, traj, params), H).rel_error
    bad = mech.power_balance(geom, params, traj, TIMES, model_gamma(gantry3, traj, swapped), H).rel_error
    assert good < TOLERANCE
    print(f"teeth: Ixx/Iyy swapped in the model only -> rel error {bad:.3e} (correct model: {good:.3e})")
    assert bad > 1e3 * TOLERANCE, f"swapping Ixx/Iyy in the model only gives a relative error of just {bad:.3e}"


def test_teeth_mass_in_model(geom, gantry3, nominal):
    """0.1% more platform mass in the model only: error far above the tolerance."""
    traj = trajectory(geom, 2)
    gamma = model_gamma(gantry3, traj, {"mp": nominal["mp"] * 1.001})
    rel = mech.power_balance(geom, nominal, traj, TIMES, gamma, H).rel_error
    print(f"teeth: mp * 1.001 in the model only -> rel error {rel:.3e}")
    assert rel > 1e3 * TOLERANCE, f"mp * 1.001 in the model only gives a relative error of just {rel:.3e}"


# -- every machine on every committed geometry ---------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS[:2])
def test_power_balance_all_machines(machine, seed):
    """The same independent check for the 5-DOF machine (q4 = |B|, q5 = |D| actuated, rX and rZ
    moving) and for both machines on the distinct-carriage geometry (rY from the solver)."""
    geometry = mech.Geometry.load(machine.folder.parent.parent / "geometry" / f"{machine.folder.name}.toml")
    ws = geometry.workspace
    box = [ws[a] for a in ("x", "y", "z", "rx", "rz")[: machine.dof]]
    traj = mech.SineTrajectory.random(np.random.default_rng(seed), box)
    for params in (machine.params, random_params(seed, machine.dof)):
        gamma = model_gamma(machine, traj, params=as_vector(machine, params))
        pb = mech.power_balance(geometry, params, traj, TIMES, gamma, h=H, telescopic=machine.dof == 5)
        assert pb.rel_error < TOLERANCE, f"{machine!r}: relative error {pb.rel_error:.2e}"


def test_power_balance_all_machines_has_teeth(machine):
    """A 1 % error in the platform mass, in the model only, breaks the balance by far."""
    geometry = mech.Geometry.load(machine.folder.parent.parent / "geometry" / f"{machine.folder.name}.toml")
    ws = geometry.workspace
    traj = mech.SineTrajectory.random(
        np.random.default_rng(9), [ws[a] for a in ("x", "y", "z", "rx", "rz")[: machine.dof]]
    )
    wrong = dict(machine.params, mp=machine.params["mp"] * 1.01)
    gamma = model_gamma(machine, traj, params=as_vector(machine, wrong))
    pb = mech.power_balance(geometry, machine.params, traj, TIMES, gamma, h=H, telescopic=machine.dof == 5)
    assert pb.rel_error > 100 * TOLERANCE, f"relative error only {pb.rel_error:.2e}"
