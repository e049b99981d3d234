"""Identification on synthetic data with a known truth (fixed seeds): issue 5's acceptance
criteria 1, 2, 4 and 5, and the experiment files. Forces come from the task-space inverse
dynamics (``simulate``), the estimate from the joint-space regressor: two routes."""

from __future__ import annotations

import re

import numpy as np
import pytest

import gtau_runtime as gt
from gtau_runtime import identification as gid

FRICTION = "coulomb+viscous"
NO_CARRIAGES = {"ma1": 0.0, "ma2": 0.0, "ma3": 0.0}
"""The machine of these tests has no carriage inertia, and says so (the carriages' own tests are
in test_identification_realistic.py)."""


def _truth(machine, seed: int = 0) -> dict[str, float]:
    """Nominal parameters, each off by up to ±20 %, plus platform first moments."""
    rng = np.random.default_rng(seed)
    truth = {k: v * rng.uniform(0.8, 1.2) for k, v in machine.params.items()}
    truth.update(mpcx=0.05, mpcz=-0.1)
    return truth


def _friction(dof: int) -> dict[str, float]:
    return {**{f"Fv{i + 1}": 20.0 + 5 * i for i in range(dof)}, **{f"Fc{i + 1}": 5.0 + i for i in range(dof)}}


@pytest.fixture(scope="module")
def setup():
    """A 20 s multisine experiment of the 3-DOF machine (large amplitudes), its regression and
    the structural base parameters."""
    m = gt.Gantry3()
    t = np.arange(0.0, 20.0, 2e-3)
    centre = [0.5 * sum(m.workspace[a]) for a in "xyz"]
    path = gt.multisine(t, centre, (0.5, 0.2, 0.12))
    truth, friction = _truth(m), _friction(3)
    clean = gid.simulate(m, path.x, path.xd, path.xdd, truth, friction, t=t)
    regression = gid.regression(m, clean, FRICTION)
    base = gid.structural_base(m, FRICTION, known=tuple(NO_CARRIAGES))
    true_base = base.values([{**truth, **friction}[n] for n in base.names])
    return m, path, truth, friction, clean, regression, base, true_base


def _noisy(setup, seed: int, noise: float = 0.01) -> np.ndarray:
    m, path, truth, friction, clean, *_ = setup
    rms = np.sqrt(np.mean(clean.tau**2, axis=0))
    return clean.tau + noise * rms * np.random.default_rng(seed).standard_normal(clean.tau.shape)


def test_noise_free_data_recovers_the_base_parameters(setup):
    m, *_, regression, base, true_base = setup
    result = gid.identify(m, regression, friction=FRICTION, base=base, known=NO_CARRIAGES)
    assert np.abs(result.base_values - true_base).max() / np.abs(true_base).min() < 1e-8
    assert min(result.fit.values()) > 99.999999


def test_one_percent_noise(setup):
    """Confident parameters are right, the held-out fit is high, σ is what Monte Carlo says."""
    m, path, truth, friction, clean, regression, base, true_base = setup
    noisy = regression.with_forces(_noisy(setup, 1))
    half = len(clean.q) * 7 // 10
    train = gid.Regression(noisy.Y[:half], noisy.tau[:half], noisy.names, noisy.friction)
    test = gid.Regression(noisy.Y[half:], noisy.tau[half:], noisy.names, noisy.friction)
    result = gid.identify(m, train, friction=FRICTION, base=base, known=NO_CARRIAGES)
    confident = result.relative_std < 10
    assert confident.sum() >= 10
    error = np.abs(result.base_values - true_base) / np.abs(true_base)
    assert (error[confident] < 0.05).all(), dict(zip(np.array(base.expressions())[confident], error[confident]))
    assert min(result.validate(test).values()) >= 95.0
    estimates = np.array(
        [
            gid.identify(
                m, regression.with_forces(_noisy(setup, 100 + k)), friction=FRICTION, base=base, known=NO_CARRIAGES
            ).base_values
            for k in range(50)
        ]
    )
    predicted = gid.identify(
        m, regression.with_forces(_noisy(setup, 99)), friction=FRICTION, base=base, known=NO_CARRIAGES
    ).base_std
    ratio = estimates.std(axis=0, ddof=1) / predicted
    assert ((ratio > 0.75) & (ratio < 1.25)).all(), dict(zip(base.expressions(), ratio.round(3)))


def test_weighted_least_squares_weights_each_actuator(setup):
    m, *_, regression, base, true_base = setup
    tau = _noisy(setup, 2)
    tau[:, 2] += 0.05 * np.sqrt(np.mean(tau[:, 2] ** 2)) * np.random.default_rng(3).standard_normal(len(tau))
    ols = gid.identify(m, regression.with_forces(tau), friction=FRICTION, base=base, known=NO_CARRIAGES)
    wls = gid.identify(m, regression.with_forces(tau), method="wls", friction=FRICTION, base=base, known=NO_CARRIAGES)
    # the noisy third actuator weighs less: the estimate's spread (trace of the covariance,
    # scaled per parameter) shrinks
    assert np.sum(wls.base_std / np.abs(true_base)) < np.sum(ols.base_std / np.abs(true_base))


def test_physically_consistent_estimate(setup):
    m, *_, regression, base, _ = setup
    noisy = regression.with_forces(_noisy(setup, 4))
    ols = gid.identify(m, noisy, friction=FRICTION, base=base, known=NO_CARRIAGES)
    physical = gid.identify(m, noisy, method="physical", friction=FRICTION, base=base, known=NO_CARRIAGES)
    assert set(physical.params) == set(regression.names)
    assert min(physical.margins.values()) >= -1e-9
    assert all(physical.params[k] > 0 for k in ("mp", "ms", "ml", "mt"))
    for actuator in ols.fit:
        assert physical.fit[actuator] > ols.fit[actuator] - 1.0
    for body, j in gid.pseudo_inertias(physical.params).items():
        assert np.linalg.eigvalsh(j).min() >= -1e-9, body


def test_regularization_pulls_unseen_parameters_to_nominal(setup):
    m, *_, regression, base, _ = setup
    physical = gid.identify(
        m,
        regression.with_forces(_noisy(setup, 5)),
        method="physical",
        friction=FRICTION,
        base=base,
        known=NO_CARRIAGES,
        regularization=1e-3,
    )
    # invisible to the data, the regularization sets them: at their nominal values unless the
    # body's consistency constraint holds them off (then it is active: a zero eigenvalue)
    body_of = {
        k: body
        for body, (mass, moments, inertia) in gid.estimate.BODIES.items()
        for k in (mass, *(moments or ()), *inertia)
    }
    for name in base.no_effect:
        at_nominal = physical.params[name] == pytest.approx(m.params[name], rel=1e-3, abs=1e-6)
        assert at_nominal or abs(physical.margins[body_of[name]]) < 1e-5, name  # kg m^2, solver accuracy


def test_friction_is_recovered_and_leaving_it_out_shows(setup):
    m, *_, regression, base, true_base = setup
    tau = _noisy(setup, 6)
    result = gid.identify(m, regression.with_forces(tau), friction=FRICTION, base=base, known=NO_CARRIAGES)
    friction = _friction(3)
    for name, value in friction.items():
        k = base.names.index(name)
        assert k in base.base
        estimate = result.base_values[base.base.index(k)]
        assert abs(estimate - value) < 0.05 * value, name
    clean = setup[4]
    without = gid.identify(m, gid.regression(m, clean.with_forces(tau)), known=NO_CARRIAGES)
    assert max(without.fit.values()) < min(result.fit.values()) - 1.0


def test_report_lists_base_parameters_and_the_unseen_ones(setup):
    m, *_, regression, base, _ = setup
    result = gid.identify(m, regression.with_forces(_noisy(setup, 7)), friction=FRICTION, base=base, known=NO_CARRIAGES)
    report = result.report()
    assert result.base == base.expressions() and all(isinstance(e, str) for e in result.base)
    assert report.startswith("# Identification (ols, friction viscous+coulomb)")
    table = report.split("| base parameter |")[1].split("\n\n")[0]
    assert table.count("\n| ") == base.rank  # one row per base parameter
    assert "| mp | kg | 11.79 |" in table  # name, unit, nominal
    for name in ("Fv1", "Fv2", "Fc3"):  # friction's nominal is 0, not the QR's round-off (issue 40)
        assert re.search(rf"\| {name} \| {gid.parameter_unit(name)} \| 0 \| [-+.\de]+ \| — \|", table), name
    assert "| run 1 | connected | 10000 |" in report
    assert "not identifiable at all): mpcy, Ipxx, Ipzz" in report


# -- experiments from data ----------------------------------------------------------------------
def test_filtered_rates_match_the_exact_ones(setup):
    m, path, truth, friction, clean, *_ = setup
    measured = gid.Experiment.from_measurements(clean.t, clean.q, clean.tau, cutoff=20.0)
    kept = np.searchsorted(clean.t, measured.t)  # the filter's settling samples are dropped at both ends
    settle = gid.data.settling_samples(500.0, 20.0)
    np.testing.assert_array_equal(kept, np.arange(settle, len(clean.t) - settle))
    assert np.abs(measured.qd - clean.qd[kept]).max() < 1e-3 * np.abs(clean.qd).max()
    assert np.abs(measured.qdd - clean.qdd[kept]).max() < 1e-2 * np.abs(clean.qdd).max()


def test_csv_and_npz_round_trip(tmp_path, setup):
    clean = setup[4]
    header = ["t", *[f"q{i}" for i in (1, 2, 3)], *[f"tau{i}" for i in (1, 2, 3)]]
    path = tmp_path / "run.csv"
    np.savetxt(
        path, np.column_stack([clean.t, clean.q, clean.tau]), delimiter=",", header=",".join(header), comments=""
    )
    from_csv = gid.load_experiment(path, 3)
    np.savez(tmp_path / "run.npz", t=clean.t, q=clean.q, tau=clean.tau)
    from_npz = gid.load_experiment(tmp_path / "run.npz", 3)
    np.testing.assert_allclose(from_csv.qd, from_npz.qd, rtol=0, atol=1e-9)
    direct = gid.Experiment.from_measurements(clean.t, clean.q, clean.tau)
    np.testing.assert_allclose(from_npz.qdd, direct.qdd)


def test_bad_experiment_files_are_named(tmp_path, setup):
    clean = setup[4]
    path = tmp_path / "bad.csv"
    np.savetxt(
        path,
        np.column_stack([clean.t, clean.q[:, :2], clean.tau]),
        delimiter=",",
        header="t,q1,q2,tau1,tau2,tau3",
        comments="",
    )
    with pytest.raises(ValueError, match=r"missing column\(s\) q3"):
        gid.load_experiment(path, 3)
    t = clean.t.copy()
    t[10] = t[9]
    with pytest.raises(ValueError, match=r"^t: not increasing at sample 10"):
        gid.Experiment.from_measurements(t, clean.q, clean.tau)
    with pytest.raises(ValueError, match=r"^cutoff: 400.0 Hz must lie below the Nyquist frequency 250 Hz"):
        gid.Experiment.from_measurements(clean.t, clean.q, clean.tau, cutoff=400.0)
    with pytest.raises(ValueError, match=r"^friction: unknown term\(s\) stiction"):
        gid.identify(gt.Gantry3(), clean, friction="stiction")
    with pytest.raises(ValueError, match=r"^method: expected one of ols, wls, physical"):
        gid.identify(gt.Gantry3(), clean, method="ml")


# -- excitation design -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def excitation():
    """The excitation designed for this file's machine: no carriage inertia (its base parameters)."""
    m = gt.Gantry3()
    base = gid.structural_base(m, known=tuple(NO_CARRIAGES))
    return m, gid.excitation.optimize(m, velocity=1.0, acceleration=10.0, seed=0, base=base)


def test_optimized_excitation_is_well_conditioned_and_feasible(excitation):
    """Acceptance 3: scaled condition number ≤ 100 and ≥ 5x below the thesis's 10 mm multisine,
    both recomputed here on a 1 kHz grid; limits hold and the IK is feasible on that grid."""
    m, trajectory = excitation
    base = gid.structural_base(m, known=tuple(NO_CARRIAGES))
    t = np.arange(0.0, trajectory.period, 1e-3)
    x, xd, xdd = trajectory.task(t)
    optimized = gid.excitation.scaled_condition(base.reduce(m.regressor(x, xd, xdd)))
    centre = [0.5 * sum(m.workspace[a]) for a in "xyz"]
    thesis = gt.multisine(np.arange(0.0, 20.0, 1e-3), centre, (0.01, 0.01, 0.01))
    reference = gid.excitation.scaled_condition(base.reduce(m.regressor(thesis.x, thesis.xd, thesis.xdd)))
    assert optimized <= 100.0
    assert optimized * 5 <= reference
    assert abs(optimized / trajectory.condition - 1) < 0.2  # the optimiser's grid saw the same
    assert np.abs(xd).max() <= 1.0 and np.abs(xdd).max() <= 10.0
    box = np.array([m.workspace[a] for a in "xyz"])
    assert (x >= box[:, 0]).all() and (x <= box[:, 1]).all()
    q, qd, qdd = trajectory.sample(t)
    np.testing.assert_allclose(m.forward_kinematics(q), x, atol=1e-10)
    # periodic: the end joins the start
    x_end, xd_end, _ = trajectory.task(np.array([trajectory.period]))
    np.testing.assert_allclose(x_end[0], x[0], atol=1e-12)
    np.testing.assert_allclose(xd_end[0], xd[0], atol=1e-12)


def test_optimized_excitation_identifies_far_more_than_the_thesis_multisine(excitation):
    """With 1 % noise, the optimized trajectory identifies far more base parameters confidently
    (%σ < 10, each within 5 % of the truth or 3σ) than the thesis's 10 mm multisine, which leaves
    most above 100 %σ; the inertias about the link axes stay weak (tiny forces)."""
    m, trajectory = excitation
    t = np.arange(0.0, 4 * trajectory.period, 2e-3)
    truth = _truth(m, 1)
    experiment = gid.simulate(m, *trajectory.task(t), truth, noise=0.01, seed=3, t=t)
    result = gid.identify(m, experiment, known=NO_CARRIAGES)
    true_base = result.structure.values([truth[n] for n in result.structure.names])
    confident = result.relative_std < 10
    # within 5 %, or within 3σ where σ itself is near the 10 % threshold (a 1σ miss is no fault)
    allowed = np.maximum(0.05 * np.abs(true_base), 3 * result.base_std)
    assert (np.abs(result.base_values - true_base) < allowed)[confident].all()
    assert (np.abs(result.base_values - true_base) < 0.05 * np.abs(true_base))[result.relative_std < 1.5].all()
    centre = [0.5 * sum(m.workspace[a]) for a in "xyz"]
    thesis = gt.multisine(t, centre, (0.01, 0.01, 0.01))
    weak = gid.identify(
        m, gid.simulate(m, thesis.x, thesis.xd, thesis.xdd, truth, noise=0.01, seed=3, t=t), known=NO_CARRIAGES
    )
    assert (weak.relative_std > 100).sum() >= 8
    assert confident.sum() >= 3 * max(1, (weak.relative_std < 10).sum())
    assert np.median(weak.relative_std) > 20 * np.median(result.relative_std)
    report = weak.report()
    assert "Not identifiable (alone) from these data" in report and "Ipyy (%σ" in report


def test_bad_excitation_limits_are_named(excitation):
    m, _ = excitation
    with pytest.raises(ValueError, match=r"^velocity: expected positive limits"):
        gid.excitation.optimize(m, velocity=-1.0)
    with pytest.raises(ValueError, match=r"^margin: 1.0 leaves no room"):
        gid.excitation.optimize(m, margin=1.0)


def test_identify_demo_runs_and_writes_its_report(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "report.md"
    done = subprocess.run(
        [sys.executable, str(root / "examples" / "identify_demo.py"), "--starts", "1", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    text = out.read_text()
    assert "## 1. The thesis's way" in text and "## 2. The toolkit's way" in text
    assert "Negative masses or inertias in the OLS estimate:" in text
    assert "Not identifiable (alone) from these data" in text
    assert "Held-out fit (another trajectory)" in text


def test_the_5dof_machine_is_identified_from_noise_free_data():
    """All 24 named parameters (the 19 of [inertial], ma1..ma5) and friction of the 5-DOF machine from a smooth path."""
    m = gt.Gantry5()
    t = np.arange(0.0, 20.0, 5e-3)
    box = np.array([m.workspace[a] for a in ("x", "y", "z", "rx", "rz")])
    centre, half = box.mean(axis=1), 0.5 * (box[:, 1] - box[:, 0])
    w = 2 * np.pi * np.array([[0.11, 0.37], [0.13, 0.41], [0.17, 0.29], [0.19, 0.43], [0.23, 0.31]])
    amplitude = 0.4 * half[:, None] * np.array([0.6, 0.4])
    arg = w[None] * t[:, None, None]
    x = centre + np.sum(amplitude * np.sin(arg), axis=2)
    xd = np.sum(amplitude * w * np.cos(arg), axis=2)
    xdd = -np.sum(amplitude * w**2 * np.sin(arg), axis=2)
    truth, friction = _truth(m, 2), _friction(5)
    truth.update(mpcy=0.03, ma1=5.5, ma2=6.1, ma3=6.7, ma4=2.2, ma5=2.6)
    base = gid.structural_base(m, FRICTION)
    assert base.rank == 19 + 5 + 10 and not base.no_effect  # the actuator masses too: the platform turns
    result = gid.identify(m, gid.simulate(m, x, xd, xdd, truth, friction, t=t), friction=FRICTION, base=base)
    true_base = base.values([{**truth, **friction}[n] for n in base.names])
    # each base parameter to 1e-8 of its own size (mp = 10.7 kg and Itzz = 0.002 kg·m² alike)
    assert (np.abs(result.base_values - true_base) / np.abs(true_base)).max() < 1e-8


def test_identification_from_a_measured_file(tmp_path, excitation):
    """The whole path from a recording: t, encoder q (1 µm quantization) and noisy τ at 1 kHz in
    a CSV file, filtered and differentiated on loading, then identified: the estimate is the one
    the exact rates give, to a fifth of its σ, and the fit is above 95 %."""
    m, trajectory = excitation
    t = np.arange(0.0, 4 * trajectory.period, 1e-3)
    truth, friction = _truth(m, 4), _friction(3)
    exact = gid.simulate(m, *trajectory.task(t), truth, friction, noise=0.01, seed=8, t=t)
    q = np.round(exact.q / 1e-6) * 1e-6
    header = ",".join(["t", "q1", "q2", "q3", "tau1", "tau2", "tau3"])
    path = tmp_path / "recording.csv"
    np.savetxt(path, np.column_stack([t, q, exact.tau]), delimiter=",", header=header, comments="", fmt="%.10g")
    measured = gid.load_experiment(path, 3)  # the filter's settling samples dropped at both ends
    # simulate's Coulomb force is the model's smooth sign of width COULOMB_VELOCITY, not a true sign
    width = gid.COULOMB_VELOCITY
    result = gid.identify(m, measured, friction=FRICTION, known=NO_CARRIAGES, coulomb_width=width)
    same = exact.select(np.searchsorted(t, measured.t))
    reference = gid.identify(m, same, friction=FRICTION, known=NO_CARRIAGES)
    assert (np.abs(result.base_values - reference.base_values) < 0.2 * reference.base_std).all()
    assert min(result.fit.values()) > 95.0
