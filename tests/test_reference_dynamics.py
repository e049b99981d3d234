"""The reference inverse dynamics and the synthetic recordings made from it.

``mechanics.inverse_dynamics`` (Kane's equations with finite-difference partial velocities of
the reference's own Newton inverse kinematics) is checked against the generated kernels, against
the reference's own energies (a second, independent route through the same mechanics), and on
known answers. ``recording`` is checked for what a real machine's recording looks like:
quantized encoders, the true Coulomb sign, motion at rest at both ends, the disconnected-actuator
run, cuts and files.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import gtau_runtime as gt

try:  # tests/ is on sys.path under pytest's default (prepend) import mode
    from reference import mechanics as mech
    from reference import recording as rec
except ImportError:  # run from the repository root, or tests/ is a package
    from tests.reference import mechanics as mech
    from tests.reference import recording as rec

KERNEL_TOLERANCE = 1e-8  # max |Γ_ref - Γ_kernel| / max |Γ_kernel|
POWER_TOLERANCE = 1e-7  # max |Γ_ref·q̇ - dE/dt| / max |dE/dt|
H = 2e-3  # s, finite-difference step in time
TIMES = np.linspace(0.0, 2.0, 120)
SEEDS = (0, 1)
AXES = ("x", "y", "z", "rx", "rz")
ACTUATOR_MASSES = {"ma1": 5.8, "ma2": 6.3, "ma3": 4.9, "ma4": 2.1, "ma5": 1.7}  # kg, reflected


@pytest.fixture(scope="module")
def geom():
    return mech.Geometry.load()


@pytest.fixture(scope="module")
def gantry5() -> gt.Gantry5:
    return gt.Gantry5()


@pytest.fixture(scope="module", params=[3, 5], ids=["3dof", "5dof"])
def machine_dof(request, gantry3, gantry5):
    """(kernels, dof) of both machines on geometry/gantry_tau.toml."""
    return (gantry3 if request.param == 3 else gantry5), request.param


def box(geom, dof: int) -> list[tuple[float, float]]:
    return [geom.workspace[a] for a in AXES[:dof]]


def random_params(seed: int, dof: int | None = None) -> dict[str, float]:
    """Non-nominal inertial parameters (``mech.random_parameters``); with ``dof`` also the
    actuator masses ma1..ma{dof}."""
    p = mech.random_parameters(np.random.default_rng(2000 + seed))
    if dof is not None:
        p.update({name: ACTUATOR_MASSES[name] for name in mech.actuator_parameters(dof)})
    return p


def relative(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


def kernel_tau(machine, traj, t, params):
    return machine.inverse_dynamics(traj.position(t), traj.velocity(t), traj.acceleration(t), params=params)


# -- the reference against the generated kernels -----------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
def test_reference_inverse_dynamics_matches_kernels(geom, machine_dof, seed):
    """Random non-nominal parameters with nonzero actuator masses, the trajectory's exact x, ẋ, ẍ
    into the kernel; the reference only ever sees the trajectory's positions."""
    machine, dof = machine_dof
    params = random_params(seed, dof)
    traj = mech.SineTrajectory.random(np.random.default_rng(seed), box(geom, dof))
    ref = mech.inverse_dynamics(geom, params, traj, TIMES, H, telescopic=dof == 5)
    tau = kernel_tau(machine, traj, TIMES, params)
    assert ref.tau.shape == tau.shape == (TIMES.size, dof)
    err = relative(ref.tau, tau)
    print(f"{dof}-DOF seed {seed}: max|Γ_ref - Γ_kernel| / max|Γ| = {err:.2e} (max|Γ| = {np.abs(tau).max():.3g} N)")
    assert err < KERNEL_TOLERANCE, f"{dof}-DOF, seed {seed}: reference and kernels differ by {err:.2e} (relative)"
    np.testing.assert_allclose(ref.q, machine.inverse_kinematics(traj.position(TIMES)), rtol=0, atol=1e-11)


def test_reference_matches_kernels_through_the_ramps(geom, machine_dof):
    """A recording's trajectory: faded in and out (its exact derivatives into the kernel, finite
    differences of its positions in the reference), at rest before, during and after."""
    machine, dof = machine_dof
    params = random_params(2, dof)
    traj = rec.RampedTrajectory.random(np.random.default_rng(3), box(geom, dof), duration=3.0, ramp=1.0)
    t = np.linspace(-0.1, 3.1, 160)
    ref = mech.inverse_dynamics(geom, params, traj, t, H, telescopic=dof == 5)
    err = relative(ref.tau, kernel_tau(machine, traj, t, params))
    print(f"{dof}-DOF ramped: relative difference {err:.2e}")
    assert err < KERNEL_TOLERANCE


def test_teeth_reference_against_kernels(geom, machine_dof):
    """The comparison has teeth: 1 % more ma1 in the reference only, or the long links' Ixx and
    Iyy swapped in the reference only, is seen far above the tolerance."""
    machine, dof = machine_dof
    params = random_params(0, dof)
    traj = mech.SineTrajectory.random(np.random.default_rng(0), box(geom, dof))
    tau = kernel_tau(machine, traj, TIMES, params)
    heavier = params | {"ma1": 1.01 * params["ma1"]}
    swapped = params | {"Ilxx": params["Ilyy"], "Ilyy": params["Ilxx"]}
    for name, wrong in (("ma1 + 1 %", heavier), ("Ilxx <-> Ilyy", swapped)):
        err = relative(mech.inverse_dynamics(geom, wrong, traj, TIMES, H, telescopic=dof == 5).tau, tau)
        print(f"teeth {dof}-DOF: {name} in the reference only -> {err:.2e} = {err / KERNEL_TOLERANCE:.0f} x tol")
        assert err > 100 * KERNEL_TOLERANCE, f"{name} in the reference only: relative difference just {err:.2e}"


# -- the reference alone -------------------------------------------------------------------------
@pytest.mark.parametrize("dof", [3, 5])
@pytest.mark.parametrize("seed", SEEDS)
def test_power_balance_of_the_reference(geom, dof, seed):
    """Γ_ref·q̇ = d/dt (T + V): Kane's forces against the textbook energies (with ½ Σ ma q̇²)."""
    params = random_params(seed, dof)
    traj = mech.SineTrajectory.random(np.random.default_rng(10 + seed), box(geom, dof))
    ref = mech.inverse_dynamics(geom, params, traj, TIMES, H, telescopic=dof == 5)
    qd, dEdt = mech.reference_power(geom, params, traj, TIMES, H, telescopic=dof == 5)
    np.testing.assert_allclose(ref.qd, qd, rtol=0, atol=1e-12)
    err = float(np.max(np.abs(np.sum(ref.tau * qd, -1) - dEdt)) / np.max(np.abs(dEdt)))
    print(f"{dof}-DOF seed {seed}: reference power balance {err:.2e}")
    assert err < POWER_TOLERANCE
    # teeth: the energies without the actuators' kinetic energy no longer balance Γ_ref
    bodies_only = {k: v for k, v in params.items() if k not in mech.actuator_parameters(dof)}
    _, dEdt_bodies = mech.reference_power(geom, bodies_only, traj, TIMES, H, telescopic=dof == 5)
    bad = float(np.max(np.abs(np.sum(ref.tau * qd, -1) - dEdt_bodies)) / np.max(np.abs(dEdt_bodies)))
    assert bad > 100 * POWER_TOLERANCE, f"the actuator masses change the power by just {bad:.2e}"


def barycentric_3dof(geom, params: dict[str, float]) -> dict[str, float]:
    """The ten standard parameters of every rigid body of the 3-DOF machine, by hand: platform
    about the TCP; each link about its carriage joint (com at L/2 on the link-frame z axis)."""
    out = {"platform_m": params["mp"], "platform_mx": params["mpcx"], "platform_my": params["mpcy"]}
    out |= {"platform_mz": params["mpcz"], "platform_Ixx": params["Ipxx"], "platform_Iyy": params["Ipyy"]}
    out |= {"platform_Izz": params["Ipzz"], "platform_Ixy": 0.0, "platform_Ixz": 0.0, "platform_Iyz": 0.0}
    for k in mech.LINKS:
        m_name, ixx, iyy, izz = mech.BODY_PARAMETERS[geom.links[k].body]
        m, c = params[m_name], 0.5 * geom.links[k].length
        out |= {f"{k}_m": m, f"{k}_mx": 0.0, f"{k}_my": 0.0, f"{k}_mz": m * c}
        out |= {f"{k}_Ixx": params[ixx] + m * c**2, f"{k}_Iyy": params[iyy] + m * c**2, f"{k}_Izz": params[izz]}
        out |= {f"{k}_Ixy": 0.0, f"{k}_Ixz": 0.0, f"{k}_Iyz": 0.0}
    return out | {k: v for k, v in params.items() if k.startswith("ma")}


def test_power_balance_of_the_reference_barycentric(geom):
    """The barycentric energies (with the actuator masses) balance Γ_ref as well."""
    params = random_params(1, 3)
    traj = mech.SineTrajectory.random(np.random.default_rng(5), box(geom, 3))
    ref = mech.inverse_dynamics(geom, params, traj, TIMES, H)
    qd, dEdt = mech.reference_power(geom, barycentric_3dof(geom, params), traj, TIMES, H)
    err = float(np.max(np.abs(np.sum(ref.tau * qd, -1) - dEdt)) / np.max(np.abs(dEdt)))
    assert err < POWER_TOLERANCE, f"barycentric power balance {err:.2e}"


def test_reference_known_answers(geom):
    """Exact answers: a point mass on the platform gives F = mp (ẍ + g e_z); actuator masses
    alone give Γ = ma·q̈ and no task force; x, ẋ, ẍ and q̇ = (∂q/∂x)·ẋ from the two finite-
    difference routes (in time, in the task coordinates) agree with the exact values."""
    zero = dict.fromkeys(mech.PARAMETERS, 0.0)
    traj = mech.SineTrajectory.random(np.random.default_rng(4), box(geom, 3))
    xd, xdd = traj.velocity(TIMES), traj.acceleration(TIMES)
    ref = mech.inverse_dynamics(geom, zero | {"mp": 2.5}, traj, TIMES, H)
    np.testing.assert_allclose(ref.x, traj.position(TIMES), rtol=0, atol=1e-15)
    np.testing.assert_allclose(ref.xd, xd, rtol=0, atol=1e-11)
    np.testing.assert_allclose(ref.xdd, xdd, rtol=0, atol=1e-8)
    exact = 2.5 * (xdd + [0.0, 0.0, geom.gravity])
    assert relative(ref.force, exact) < 1e-10
    np.testing.assert_allclose(np.einsum("nji,nj->ni", ref.dq_dx, ref.tau), ref.force, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", ref.dq_dx, xd), ref.qd, rtol=0, atol=1e-10)
    ma = {"ma1": 3.0, "ma2": 0.5, "ma3": 7.0}
    only_ma = mech.inverse_dynamics(geom, zero | ma, traj, TIMES, H)
    np.testing.assert_array_equal(only_ma.force, 0.0)
    np.testing.assert_allclose(only_ma.tau, [3.0, 0.5, 7.0] * only_ma.qdd, rtol=1e-15, atol=0)
    assert np.abs(only_ma.qdd).max() > 1.0


def test_reference_steps_are_converged(geom):
    """Halving both finite-difference steps (time h, task δ) changes Γ far below the kernel tolerance."""
    params = random_params(0, 5)
    traj = mech.SineTrajectory.random(np.random.default_rng(6), box(geom, 5))
    a = mech.inverse_dynamics(geom, params, traj, TIMES, H, telescopic=True)
    b = mech.inverse_dynamics(geom, params, traj, TIMES, H / 2, telescopic=True, delta=mech.DELTA_X / 2)
    change = relative(a.tau, b.tau)
    print(f"halving h and delta changes Γ by {change:.2e} (relative)")
    assert change < 0.1 * KERNEL_TOLERANCE


def test_reference_chunks_do_not_matter(geom):
    """Chunks are put back in order. (Not bit-identical: Newton's method iterates until the
    whole batch has converged, and the last bits, divided by h², show at ~1e-11.)"""
    params = random_params(1, 3)
    traj = mech.SineTrajectory.random(np.random.default_rng(7), box(geom, 3))
    a = mech.inverse_dynamics(geom, params, traj, TIMES, H)
    b = mech.inverse_dynamics(geom, params, traj, TIMES, H, chunk=7)
    assert relative(a.tau, b.tau) < 1e-10
    np.testing.assert_array_equal(a.t, b.t)


def test_reference_rejects_bad_input(geom):
    params = random_params(0, 3)
    traj = mech.SineTrajectory.random(np.random.default_rng(0), box(geom, 3))
    with pytest.raises(ValueError, match="missing parameters"):
        mech.inverse_dynamics(geom, {k: v for k, v in params.items() if k != "mt"}, traj, TIMES)
    with pytest.raises(ValueError, match="ma4"):
        mech.inverse_dynamics(geom, params | {"ma4": 1.0}, traj, TIMES)
    with pytest.raises(ValueError, match="ma4"):
        mech.energies(geom, params | {"ma4": 1.0}, traj, TIMES)
    with pytest.raises(ValueError, match="5 task coordinates"):
        mech.inverse_dynamics(geom, params, traj, TIMES, telescopic=True)
    assert mech.actuator_parameters(5) == ("ma1", "ma2", "ma3", "ma4", "ma5")


# -- trajectories of the recordings --------------------------------------------------------------
def test_ramped_trajectory_starts_and_ends_at_rest(geom):
    duration = 4.0
    traj = rec.RampedTrajectory.random(np.random.default_rng(11), box(geom, 5), duration=duration, ramp=1.0)
    for t in (np.linspace(-0.5, 0.0, 11), np.linspace(duration, duration + 0.5, 11)):
        np.testing.assert_array_equal(traj.position(t), np.broadcast_to(traj.x0, (t.size, 5)))
        np.testing.assert_array_equal(traj.velocity(t), 0.0)
        np.testing.assert_array_equal(traj.acceleration(t), 0.0)
    t = np.linspace(-0.2, duration + 0.2, 801)
    assert np.abs(traj.velocity(t)).max() > 0.05  # it does move in between
    # the exact derivatives are those of the positions, also across the ramps
    stencil = traj(t[None, :] + H * mech.STENCIL_OFFSETS[:, None])
    np.testing.assert_allclose(mech.time_derivative(stencil, H), traj.velocity(t), rtol=0, atol=1e-11)
    np.testing.assert_allclose(mech.second_time_derivative(stencil, H), traj.acceleration(t), rtol=0, atol=1e-8)
    steady = (t > 1.0) & (t < duration - 1.0)
    sines = rec.RampedTrajectory(traj.x0, traj.amplitude, traj.frequency, traj.phase, 0.0, duration)
    np.testing.assert_allclose(traj(t[steady]), sines(t[steady]), rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="ramp"):
        rec.ramped_trajectory(traj.x0, traj.amplitude, traj.frequency, traj.phase, ramp=2.5, duration=duration)


def test_smooth_step():
    tau = np.linspace(-0.5, 1.5, 2001)
    s, ds, dds = rec.smooth_step(tau)
    assert np.all(s[tau <= 0] == 0) and np.all(s[tau >= 1] == 1)
    assert np.all(np.diff(s) >= 0) and np.all(ds >= 0)
    np.testing.assert_allclose(s + rec.smooth_step(1 - tau)[0], 1.0, rtol=0, atol=1e-15)  # point symmetric
    np.testing.assert_allclose(np.gradient(s, tau), ds, rtol=0, atol=2e-3)
    np.testing.assert_allclose(np.gradient(ds, tau), dds, rtol=0, atol=2e-2)


def test_periodic_trajectory_is_periodic(geom):
    traj = rec.periodic_trajectory([1.0, 0.3, 1.0], [[0.02, 0.01]] * 3, [[1, 3], [2, 5], [1, 4]], np.zeros((3, 2)), 0.5)
    t = np.linspace(0.0, 2.0, 101)
    np.testing.assert_allclose(traj(t + 2.0), traj(t), rtol=0, atol=1e-14)
    assert np.abs(traj.velocity(np.array([0.0]))).max() > 0.01  # in motion at t = 0
    with pytest.raises(ValueError, match="integers"):
        rec.periodic_trajectory([1.0], [[0.01]], [[1.5]], [[0.0]], 0.5)


# -- recordings ------------------------------------------------------------------------------------
FRICTION = {"Fv1": 40.0, "Fv2": 55.0, "Fv3": 35.0, "Fc1": 7.0, "Fc2": 5.5, "Fc3": 9.0, "Fo1": -2.0, "Fo3": 3.5}
QUANTUM = 1e-6  # m
NOISE = 0.02


@pytest.fixture(scope="module")
def recording(geom):
    """3 s at 1 kHz, faded in and out over 1 s, with friction and 2 % noise."""
    traj = rec.RampedTrajectory.random(np.random.default_rng(12), box(geom, 3), duration=3.0, ramp=1.0)
    return rec.record(geom, random_params(3, 3), traj, 3.0, 1000.0, FRICTION, QUANTUM, NOISE, seed=5)


def test_recording_samples_and_rest(recording):
    r = recording
    assert r.samples == 3001 and r.dof == 3
    np.testing.assert_allclose(np.diff(r.t), 1e-3, rtol=1e-12)
    assert r.t[0] == 0.0 and r.t[-1] == 3.0
    for part in (slice(0, 20), slice(-20, None)):  # at rest at both ends, exactly enough
        assert np.abs(r.qd[part]).max() < 1e-12 and np.abs(r.qdd[part]).max() < 1e-9
    assert np.abs(r.qd).max() > 0.05


def test_recording_quantization(recording):
    r = recording
    counts = r.q / QUANTUM
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)  # whole encoder counts
    error = r.q - r.q_exact
    assert np.abs(error).max() <= 0.5 * QUANTUM * (1 + 1e-6)
    assert np.abs(error).max() > 0.45 * QUANTUM  # the step is visible
    exact_counts = r.q_exact / QUANTUM
    assert np.mean(np.abs(exact_counts - np.round(exact_counts)) > 0.01) > 0.9  # the exact q is not quantized
    moving = np.abs(r.qd[:, 0]) > 1e-3
    steps = np.round(np.diff(r.q[:, 0]) / QUANTUM)
    assert np.any(steps[moving[1:]] != 0) and np.all(np.abs(steps) < 1e3)


def test_recording_friction_has_the_true_coulomb_sign(recording):
    r = recording
    coefficient = {p: np.array([FRICTION.get(f"{p}{i}", 0.0) for i in (1, 2, 3)]) for p in ("Fv", "Fc", "Fo")}
    coulomb = r.tau_clean - r.tau_rigid - coefficient["Fv"] * r.qd - coefficient["Fo"]
    moving = r.qd != 0
    np.testing.assert_allclose(
        np.abs(coulomb)[moving], np.broadcast_to(coefficient["Fc"], r.qd.shape)[moving], atol=1e-9
    )
    np.testing.assert_allclose(coulomb[~moving], 0.0, atol=1e-9)
    # the sign is that of the velocity (here from the exact positions), not a smooth one
    v = np.gradient(r.q_exact, r.t, axis=0)
    clear = np.abs(r.qd) > 1e-4
    assert np.all(np.sign(coulomb[clear]) == np.sign(v[clear]))
    slow = (np.abs(r.qd) > 0) & (np.abs(r.qd) < 1e-4)  # far inside the regression's smooth-sign band
    assert slow.sum() > 0
    np.testing.assert_allclose(np.abs(coulomb[slow]), np.broadcast_to(coefficient["Fc"], r.qd.shape)[slow], atol=1e-9)


def test_recording_noise(recording):
    r = recording
    rms = np.sqrt(np.mean(r.tau_clean**2, axis=0))
    noise = (r.tau - r.tau_clean) / rms
    np.testing.assert_allclose(noise.std(axis=0), NOISE, rtol=0.1)
    assert np.abs(noise.mean(axis=0)).max() < 4 * NOISE / math.sqrt(r.samples)
    assert np.abs(np.corrcoef(noise[:-1, 0], noise[1:, 0])[0, 1]) < 0.1  # white


def test_record_is_reproducible_and_validated(geom):
    traj = rec.RampedTrajectory.random(np.random.default_rng(13), box(geom, 3), duration=0.3, ramp=0.1)
    params = random_params(0, 3)
    a = rec.record(geom, params, traj, 0.3, seed=1)
    b = rec.record(geom, params, traj, 0.3, seed=1)
    c = rec.record(geom, params, traj, 0.3, seed=2)
    np.testing.assert_array_equal(a.tau, b.tau)
    assert np.abs(a.tau - c.tau).max() > 0
    np.testing.assert_array_equal(a.tau_clean, c.tau_clean)
    exact = rec.record(geom, params, traj, 0.3, quantum=0.0, noise=0.0)
    np.testing.assert_array_equal(exact.q, exact.q_exact)
    np.testing.assert_array_equal(exact.tau, exact.tau_rigid)
    for bad in ({"Fc4": 1.0}, {"Fs1": 1.0}):
        with pytest.raises(ValueError, match="unknown coefficient"):
            rec.record(geom, params, traj, 0.3, friction=bad)


def test_record_5dof(geom):
    """The 5-DOF machine: five actuators, the telescopic lengths q4, q5 quantized too."""
    traj = rec.RampedTrajectory.random(np.random.default_rng(14), box(geom, 5), duration=1.0, ramp=0.5)
    r = rec.record(geom, random_params(1, 5), traj, 1.0, 500.0, {"Fc5": 4.0}, telescopic=True)
    assert r.q.shape == r.tau.shape == r.x.shape == (501, 5)
    counts = r.q[:, 3:] / QUANTUM
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)
    assert np.abs(r.q[:, 3:] - r.q_exact[:, 3:]).max() <= 0.5 * QUANTUM * (1 + 1e-6)
    np.testing.assert_allclose(r.tau_clean[:, 4] - r.tau_rigid[:, 4], 4.0 * np.sign(r.qd[:, 4]), atol=1e-9)


def _sin4(c, a, duration):
    """q = c + a·sin⁴(πt/T): at rest (q̇ = q̈ = 0) at t = 0 and T; a plain function, no derivatives."""
    k = math.pi / duration

    def q(t):
        return np.asarray(c) + np.asarray(a) * np.sin(k * np.asarray(t)[..., None]) ** 4

    def qdd(t):
        s, co = np.sin(k * t)[:, None], np.cos(k * t)[:, None]
        return np.asarray(a) * 4 * k**2 * (3 * s**2 * co**2 - s**4)

    return q, qdd


def test_disconnected_record_formula():
    """Γ = ma·q̈ + Fv·q̇ + Fc·sign(q̇) + Fo of the actuators alone, q̈ known by hand."""
    duration = 2.0
    q_of_t, qdd_of_t = _sin4([0.5, 1.0, 1.5], [0.2, -0.1, 0.3], duration)
    friction = {"Fv1": 12.0, "Fc1": 3.0, "Fc2": 4.0, "Fo3": 1.5}
    ma = {"ma1": 5.8, "ma2": 6.3, "ma3": 4.9}
    r = rec.disconnected_record(ma, q_of_t, duration, 1000.0, friction, quantum=1e-6, noise=0.0)
    t = r.t
    qdd = qdd_of_t(t)
    np.testing.assert_allclose(r.qdd, qdd, rtol=0, atol=1e-9 * np.abs(qdd).max())
    expected = [5.8, 6.3, 4.9] * qdd + [12.0, 0.0, 0.0] * r.qd + [3.0, 4.0, 0.0] * np.sign(r.qd) + [0, 0, 1.5]
    np.testing.assert_allclose(r.tau, expected, rtol=0, atol=1e-8)
    assert r.x is None and r.q.shape == (t.size, 3)
    np.testing.assert_allclose(r.q / 1e-6, np.round(r.q / 1e-6), rtol=0, atol=1e-6)
    assert np.abs(r.qd[[0, -1]]).max() < 1e-9 and np.abs(r.qdd[[0, -1]]).max() < 1e-6  # at rest at both ends
    # masses as a sequence; a trajectory with exact derivatives; noise of 2 % of the RMS force
    traj = rec.ramped_trajectory(
        [0.5, 1.0, 1.5], [[0.1], [0.05], [0.08]], [[1.0], [2.0], [1.5]], np.zeros((3, 1)), 0.5, 2.0
    )
    noisy = rec.disconnected_record([5.8, 6.3, 4.9], traj, 2.0, 1000.0, friction, noise=0.02, seed=3)
    np.testing.assert_array_equal(noisy.qdd, traj.acceleration(noisy.t))
    np.testing.assert_allclose(noisy.tau_rigid, [5.8, 6.3, 4.9] * traj.acceleration(noisy.t), rtol=1e-15, atol=0)
    rms = np.sqrt(np.mean(noisy.tau_clean**2, axis=0))
    np.testing.assert_allclose(((noisy.tau - noisy.tau_clean) / rms).std(axis=0), 0.02, rtol=0.1)
    with pytest.raises(ValueError, match="3 masses"):
        rec.disconnected_record([1.0, 2.0], traj, 2.0)


def test_cut_of_a_steady_recording(geom):
    """A cut starts and ends in motion; every per-sample array is sliced alike."""
    traj = rec.periodic_trajectory(
        [1.0, 0.3, 1.0], [[0.02, 0.01]] * 3, [[1, 3], [2, 5], [1, 4]], [[0.3, 1.0], [2.0, 0.1], [1.2, 0.4]], 0.5
    )
    r = rec.record(geom, random_params(2, 3), traj, 1.0, 1000.0, {"Fc1": 5.0})
    part = rec.cut(r, 0.25, 0.75)
    assert part.samples == 500 and part.t[0] == 0.25 and part.t[-1] == 0.749
    for name in ("t", "q", "tau", "q_exact", "qd", "qdd", "tau_clean", "tau_rigid", "x"):
        np.testing.assert_array_equal(getattr(part, name), getattr(r, name)[250:750], err_msg=name)
    assert part.rate == r.rate and part.friction == r.friction and part.params == r.params
    assert np.abs(part.qd[0]).max() > 1e-3 and np.abs(part.qd[-1]).max() > 1e-3
    with pytest.raises(ValueError, match="no samples"):
        rec.cut(r, 2.0, 3.0)


def test_files(recording, tmp_path):
    """CSV ``t,q1..qn,tau1..taun`` (%.10g) and NPZ, readable by the project's table reader."""
    from gtau_runtime.tables import read_table

    path = rec.write_csv(recording, tmp_path / "run.csv")
    assert path.read_text().splitlines()[0] == "t,q1,q2,q3,tau1,tau2,tau3"
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 0], recording.t, rtol=1e-10, atol=0)
    np.testing.assert_allclose(data[:, 1:4], recording.q, rtol=1e-10, atol=0)
    np.testing.assert_allclose(data[:, 4:], recording.tau, rtol=1e-9, atol=1e-12)
    table = read_table(path)
    assert list(table) == ["t", "q1", "q2", "q3", "tau1", "tau2", "tau3"]
    np.testing.assert_allclose(table["tau2"][0], recording.tau[:, 1], rtol=1e-9, atol=1e-12)
    npz = read_table(rec.write_npz(recording, tmp_path / "run.npz", exact=True))
    np.testing.assert_array_equal(npz["qd3"][0], recording.qd[:, 2])
    np.testing.assert_array_equal(npz["q1"][0], recording.q[:, 0])
    assert "qd1" not in read_table(rec.write_npz(recording, tmp_path / "measured.npz"))
