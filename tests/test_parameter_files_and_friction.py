"""Issue 40, items 1 and 2 (in part): parameter files an identification writes and every call
takes, and the identified friction in the inverse and forward dynamics."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

import gtau_runtime as gt
from gtau_runtime import cli
from gtau_runtime import identification as gid
from gtau_runtime.identification.regression import friction_columns, friction_terms

FRICTION = "coulomb+viscous+offset"
TRUE_FRICTION = {"Fv1": 22.0, "Fv2": 28.0, "Fv3": 33.0, "Fc1": 7.0, "Fc2": 8.5, "Fc3": 6.2, "Fo1": 4.0}


@pytest.fixture(scope="module")
def identified():
    """(machine, experiment, WLS result) of a 12 s multisine of the 3-DOF machine with friction
    and 1 % force noise, the carriage masses known."""
    m = gt.Gantry3()
    t = np.arange(0.0, 12.0, 2e-3)
    centre = [0.5 * sum(m.workspace[a]) for a in "xyz"]
    path = gt.multisine(t, centre, (0.5, 0.2, 0.12))
    truth = {k: v * 1.1 for k, v in m.params.items()}
    data = gid.simulate(m, path.x, path.xd, path.xdd, truth, TRUE_FRICTION, noise=0.01, seed=3, t=t)
    known = {"ma1": 0.0, "ma2": 0.0, "ma3": 0.0}
    return m, data, gid.identify(m, data, method="wls", friction=FRICTION, known=known)


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_a_parameter_file_gives_the_estimates_forces(identified, tmp_path, suffix):
    """``result.write(params.toml | .json)``: the file's inertial values and friction, given to
    ``inverse_dynamics_joint`` (offsets included), give the estimate's own prediction to 1e-10
    of the forces; its status and σ are the report's."""
    m, data, result = identified
    path = result.write(tmp_path / f"params{suffix}")
    tables = tomllib.loads(path.read_text()) if suffix == ".toml" else json.loads(path.read_text())
    assert tables["gtau"]["format"] == "gtau parameters" and tables["gtau"]["method"] == "wls"
    assert set(tables["params"]) == set(m.params) and set(tables["friction"]) == set(
        gid.regression(m, data, FRICTION).names[len(m.params) :]
    )
    assert tables["status"]["Fv1"] == "identified" and tables["status"]["ma1"] == "known"
    assert tables["status"]["mpcy"] == "no effect"
    assert tables["std"]["Fv2"] == pytest.approx(result.std["Fv2"], rel=1e-12)
    assert gt.read_params(path) == tables["params"]
    friction = gt.Friction.of(path, 3, offsets=True)
    tau = m.inverse_dynamics_joint(data.q, data.qd, data.qdd, params=path, friction=friction)
    predicted = result.predict(data)
    scale = np.sqrt(np.mean(predicted**2))
    assert np.abs(tau - predicted).max() < 1e-10 * scale
    without_offsets = m.inverse_dynamics_joint(data.q, data.qd, data.qdd, params=path, friction=path)
    np.testing.assert_allclose(tau - without_offsets, np.broadcast_to(friction.offset, tau.shape), atol=1e-9)


def test_an_unknown_suffix_is_refused(identified, tmp_path):
    m, data, result = identified
    with pytest.raises(ValueError, match=r"^path: .*params.yaml: unknown suffix '.yaml': a parameter file is .toml"):
        result.write(tmp_path / "params.yaml")
    assert not list(tmp_path.iterdir())


def test_friction_is_the_regressions_friction(identified):
    """The runtime's friction forces are the identification's friction columns times the
    coefficients, the Coulomb width included, offsets only when asked for."""
    m, data, result = identified
    width = np.array([2e-5, 5e-4, 1e-3])
    coefficients = TRUE_FRICTION | {"coulomb_width": width}
    terms = friction_terms(FRICTION)
    columns = friction_columns(data.qd, terms, width)
    names = [f"{p}{i}" for p in ("Fv", "Fc", "Fo") for i in (1, 2, 3)]
    expected = columns @ np.array([TRUE_FRICTION.get(n, 0.0) for n in names])
    model = gt.Friction.of(coefficients, 3, offsets=True)
    np.testing.assert_allclose(model.force(data.qd), expected, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(
        gt.Friction.of(coefficients, 3).force(data.qd), expected - np.array([4.0, 0.0, 0.0]), rtol=1e-14, atol=1e-12
    )


def test_forward_dynamics_with_friction_undoes_the_feed_forward():
    """Γ = ID(x, ẋ, ẍ) + F(q̇) fed to FD(x, ẋ, Γ, friction=F) gives back ẍ; without the friction
    in FD the machine accelerates by M⁻¹·Jᵀ·F more (checked against the mass matrix, another
    kernel)."""
    m = gt.Gantry3()
    rng = np.random.default_rng(5)
    x = np.column_stack([rng.uniform(*m.workspace[a], 50) for a in m.axes])
    xd, xdd = 0.4 * rng.standard_normal(x.shape), 3.0 * rng.standard_normal(x.shape)
    friction = {"Fv1": 30.0, "Fv2": 20.0, "Fv3": 25.0, "Fc1": 6.0, "Fc2": 9.0, "Fc3": 5.0}
    tau = m.inverse_dynamics(x, xd, xdd, friction=friction)
    np.testing.assert_allclose(m.forward_dynamics(x, xd, tau, friction=friction), xdd, rtol=1e-9, atol=1e-9)
    qd = np.einsum("nij,nj->ni", m.jacobians(x).inverse_robot, xd)
    drag = gt.Friction.of(friction, 3).force(qd)
    np.testing.assert_allclose(tau - m.inverse_dynamics(x, xd, xdd), drag, rtol=1e-12, atol=1e-9)
    jacobian_t = np.swapaxes(m.jacobians(x).inverse_robot, 1, 2)  # Jᵀ with J = ∂q/∂x
    extra = np.linalg.solve(m.mass_matrix(x), np.einsum("nij,nj->ni", jacobian_t, drag)[..., None])[..., 0]
    np.testing.assert_allclose(m.forward_dynamics(x, xd, tau) - xdd, extra, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize(
    "friction, message",
    [
        ({"Fv9": 1.0}, r"^friction: unknown coefficient 'Fv9'"),
        ({"Fv1": -1.0}, r"^friction: viscous and Coulomb coefficients must be >= 0"),
        ({"Fc1": float("nan")}, r"^friction: Fc1: nan is not finite"),
        ({"coulomb_width": [1e-3, 1e-3]}, r"^friction: coulomb_width: expected one or 3 widths"),
        ("friction.yaml", r"^friction: friction.yaml: unknown suffix"),
        (3.0, r"^friction: expected a mapping of Fv1"),
    ],
)
def test_bad_friction_is_named(friction, message):
    m = gt.Gantry3()
    with pytest.raises(ValueError, match=message):
        m.inverse_dynamics([1.0, 0.3, 1.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0], friction=friction)


def test_the_command_line_writes_and_reads_parameter_files(identified, tmp_path, capsys):
    """``gtau identify run.csv -o params.toml`` then ``gtau id --params params.toml --friction
    params.toml``: the forces of the API with the same file; ``-o params.csv`` is refused."""
    m, data, result = identified
    run = tmp_path / "run.csv"
    header = "t,q1,q2,q3,qd1,qd2,qd3,qdd1,qdd2,qdd3,tau1,tau2,tau3"
    table = np.column_stack([data.t, data.q, data.qd, data.qdd, data.tau])
    np.savetxt(run, table, delimiter=",", header=header, comments="", fmt="%.17g")
    params = tmp_path / "params.toml"
    argv = ["identify", str(run), "--friction", FRICTION, "--method", "wls", "--known"]
    known = tmp_path / "known.toml"
    known.write_text("ma1 = 0.0\nma2 = 0.0\nma3 = 0.0\n")
    assert cli.main([*argv, str(known), "-o", str(params)]) == 0
    assert f"wrote {params}" in capsys.readouterr().out
    forces = tmp_path / "forces.csv"
    assert cli.main(["id", str(run), "-o", str(forces), "--params", str(params), "--friction", str(params)]) == 0
    written = np.loadtxt(forces, delimiter=",", skiprows=1)
    expected = m.inverse_dynamics_joint(data.q, data.qd, data.qdd, params=params, friction=params)
    np.testing.assert_allclose(written[:, -3:], expected, rtol=1e-9, atol=1e-9)
    assert cli.main([*argv, str(known), "-o", str(tmp_path / "params.csv")]) == 2
    assert "unknown suffix '.csv'" in capsys.readouterr().err


def test_simulated_friction_dissipates_what_the_power_balance_says():
    """Gravity compensation from a moving start with friction in the plant: the kinetic energy
    (the independent reference mechanics' own) falls by exactly the friction's work, ∫ F(q̇)·q̇ dt
    (trapezoid over 0.5 ms samples of the adaptive run), to 1e-5 of it."""
    from test_simulate import reference_energy, with_carriages

    from gtau_runtime.simulate import simulate

    m = gt.Gantry3()
    params = with_carriages(m)
    friction = {"Fv1": 30.0, "Fv2": 20.0, "Fv3": 25.0, "Fc1": 6.0, "Fc2": 9.0, "Fc3": 5.0, "coulomb_width": 0.05}
    x0 = np.array([0.5 * sum(m.workspace[a]) for a in m.axes])

    def controller(t, x, xd):
        return m.gravity(x, space="actuator", params=params)

    run = simulate(
        m,
        controller,
        x0,
        [0.25, -0.15, 0.1],
        0.1,
        5e-4,
        method="adaptive",
        rtol=1e-12,
        atol=1e-13,
        params=params,
        friction=friction,
    )
    np.testing.assert_allclose(run.tau, [controller(t, x, v) for t, x, v in zip(run.t, run.x, run.xd)], atol=1e-9)
    kinetic, _ = reference_energy(m, run.x, run.xd, params)
    power = np.sum(gt.Friction.of(friction, 3).force(run.qd) * run.qd, axis=1)
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(run.t))])
    assert work[-1] > 0.05 * kinetic[0]  # friction took a good share of the energy
    assert np.abs((kinetic[0] - kinetic) - work).max() < 1e-5 * work[-1], np.abs((kinetic[0] - kinetic) - work).max()


def test_computed_torque_tracks_better_with_the_identified_friction():
    """A plant with friction under computed torque (RK4 at 1 kHz): the feed-forward with the same
    friction (``inverse_dynamics(..., friction=)``) tracks a multisine more than 5 times closer
    than the rigid-body model alone."""
    from gtau_runtime.simulate import simulate

    m = gt.Gantry3()
    friction = {"Fv1": 30.0, "Fv2": 20.0, "Fv3": 25.0, "Fc1": 6.0, "Fc2": 9.0, "Fc3": 5.0}
    t = np.arange(0.0, 1.0 + 1e-9, 1e-3)
    centre = [0.5 * sum(m.workspace[a]) for a in m.axes]
    path = gt.multisine(t, centre, (0.1, 0.05, 0.03))
    errors = {}
    for label, model_friction in (("with", friction), ("without", None)):

        def controller(time, x, xd, model_friction=model_friction):
            k = min(int(round(time * 1000)), len(t) - 1)
            command = path.xdd[k] + 400.0 * (path.x[k] - x) + 40.0 * (path.xd[k] - xd)
            return m.inverse_dynamics(x, xd, command, friction=model_friction)

        run = simulate(m, controller, path.x[0], path.xd[0], 1.0, 1e-3, friction=friction)
        errors[label] = np.sqrt(np.mean((run.x - path.x) ** 2))
    assert errors["with"] < errors["without"] / 5, errors
