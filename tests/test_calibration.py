"""Kinematic calibration (issue 16) on measurements of an independent as-built machine.

The as-built machines and their measurements come from ``tests/reference/as_built.py`` (numpy
and scipy-free Newton on the six distance constraints written out by hand; nothing from the
generator or the kernels): joints perturbed by N(0, 1 mm), lengths by N(0, 0.5 mm), encoder zeros
by N(0, 2 mm); encoder readings quantized to 1 µm; the tracker's TCP with N(0, 10 µm) per axis.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass

import numpy as np
import pytest

import gtau_runtime as gt
from gtau_runtime import calibration

try:
    from reference.as_built import AsBuiltMachine, Measurements, measure
except ImportError:  # run from the repository root
    from tests.reference.as_built import AsBuiltMachine, Measurements, measure

MACHINES = {"gantry3": (gt.Gantry3, 3), "gantry5": (gt.Gantry5, 5)}
NOISE = 10e-6
TARGET = 20e-6
"""The issue's figure: validation TCP and commanded TCP within 20 µm RMS (3-D)."""


def rms(errors: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(errors**2, axis=1))))


@dataclass
class Case:
    model: gt.GantryMachine
    truth: AsBuiltMachine
    data: Measurements
    validation: Measurements
    result: calibration.CalibrationResult


def as_built(model: gt.GantryMachine, seed: int = 1) -> AsBuiltMachine:
    return AsBuiltMachine.nominal(model.geometry_file, model.dof).perturbed(np.random.default_rng(seed))


@pytest.fixture(scope="module", params=list(MACHINES))
def case(request) -> Case:
    cls, _ = MACHINES[request.param]
    model = cls()
    truth = as_built(model)
    data = measure(truth, 60, np.random.default_rng(2), noise=NOISE)
    validation = measure(truth, 40, np.random.default_rng(3), noise=NOISE)
    return Case(model, truth, data, validation, calibration.calibrate(model, data.readings, data.measured))


def test_the_calibrated_machine_predicts_new_poses_to_the_tracker_noise(case: Case) -> None:
    nominal = calibration.solve_poses(case.model, case.validation.readings, calibration.parameter_vector(case.model))[
        0
    ][:, :3]
    before = rms(nominal - case.validation.tcp)
    after = rms(case.result.predict(case.validation.readings) - case.validation.tcp)
    print(f"{case.model.machine}: validation TCP error {before * 1e3:.3f} mm nominal -> {after * 1e6:.2f} µm")
    assert before > 0.5e-3  # the as-built machine is not the drawing
    assert case.result.rms_before > 0.5e-3
    assert after <= TARGET
    assert case.result.rms_after <= 2.5 * NOISE  # the fit: the 3-D noise is sqrt(3)·10 µm
    assert 0.5 < case.result.variance_factor < 2.0


def test_commands_of_the_calibrated_model_put_the_true_tcp_on_target(case: Case) -> None:
    targets = case.truth.random_targets(20, np.random.default_rng(4))
    commands = case.result.inverse_kinematics(targets)
    reached = case.truth.tcp(commands)
    error = rms(reached - targets[:, :3])
    print(f"{case.model.machine}: commanded TCP error {error * 1e6:.2f} µm")
    assert error <= TARGET
    nominal = rms(case.truth.tcp(case.model.inverse_kinematics(targets)) - targets[:, :3])
    assert nominal > 10 * error


def null_directions(model: gt.GantryMachine, truth_params: dict[str, float], names: tuple[str, ...]) -> np.ndarray:
    """The exact symmetries of TCP-only measurements, known independently of the fit: per track,
    the encoder offset against the carriage-joint offsets of its links (their sum is what acts);
    and the platform frame's orientation (every platform joint turned about the TCP by the same
    small rotation, the pose's rotation turned back)."""
    index = {n: k for k, n in enumerate(names)}
    links = {"A": 2, "B": 2, "C": 3, "D": 3, "E": 3, "F": 1}
    directions = []
    for track in (1, 2, 3):
        v = np.zeros(len(names))
        v[index[f"q{track}.offset"]] = 1.0
        for link, t in links.items():
            if t == track:
                v[index[f"{link}.dx"]] = -1.0
        directions.append(v)
    for axis in np.eye(3):
        v = np.zeros(len(names))
        for link in links:
            p = np.array([truth_params[f"{link}.{c}"] for c in ("px", "py", "pz")])
            for c, value in zip(("px", "py", "pz"), np.cross(axis, p)):
                v[index[f"{link}.{c}"]] = value
        directions.append(v)
    return np.array(directions)


def test_the_identifiable_set_is_the_rank_the_singular_values_show(case: Case) -> None:
    """At the calibrated machine: the SVD of the TCP sensitivity to the free parameters has exactly
    as many (relatively) zero singular values as the known symmetries, which it maps to zero;
    every other direction is identified (estimated, or held as not resolved at this noise)."""
    names = calibration.parameter_names(case.model)
    theta = case.result.parameter_vector()
    sensitivity = calibration.pose_sensitivity(case.model, case.data.readings, case.result.poses, theta)
    rows = sensitivity[:, :3].reshape(-1, len(names))
    free = [k for k, n in enumerate(names) if n not in case.result.held]
    scaled = rows[:, free] / np.linalg.norm(rows[:, free], axis=0)
    singular = np.linalg.svd(scaled, compute_uv=False)
    nullity = int(np.sum(singular <= 1e-12 * singular[0]))
    symmetries = null_directions(case.model, case.result.params, names)
    assert nullity == len(symmetries) == 6
    for v in symmetries:
        assert np.linalg.norm(rows @ v) <= 1e-9 * np.linalg.norm(rows) * np.linalg.norm(v)
    assert len(case.result.identifiable) + len(case.result.unresolved) == len(free) - nullity
    assert set(case.result.identifiable).isdisjoint(case.result.unresolved)


def test_noise_free_measurements_recover_the_geometry() -> None:
    """Exact TCPs (declared so: sigma 1e-13 m): every parameter identified alone comes back to
    1e-9 m, every gauge-free combination too (joint-offset sums per track, the platform joints'
    distances to each other and to the TCP), and the calibrated machine predicts to 1e-9 m."""
    model = gt.Gantry5()
    truth = as_built(model)
    data = measure(truth, 60, np.random.default_rng(2), noise=0.0)
    result = calibration.calibrate(model, data.readings, data.tcp, sigma=1e-13)
    assert result.unresolved == ()
    alone = [n for n in result.base.identifiable_alone if n in result.identifiable]
    assert len(alone) >= 15
    for name in alone:
        assert abs(result.params[name] - truth.params[name]) <= 1e-9, name
    links = {"A": 2, "B": 2, "C": 3, "D": 3, "E": 3, "F": 1}
    for link, track in links.items():
        combined = [r.params[f"{link}.dx"] + r.params[f"q{track}.offset"] for r in (result,)]
        assert abs(combined[0] - truth.params[f"{link}.dx"] - truth.params[f"q{track}.offset"]) <= 1e-9

    def joints(params):
        return np.array([[params[f"{link}.{c}"] for c in ("px", "py", "pz")] for link in links])

    estimated, true = joints(result.params), joints(truth.params)
    for a in range(6):
        assert abs(np.linalg.norm(estimated[a]) - np.linalg.norm(true[a])) <= 1e-9
        for b in range(a):
            assert abs(np.linalg.norm(estimated[a] - estimated[b]) - np.linalg.norm(true[a] - true[b])) <= 1e-9
    validation = measure(truth, 40, np.random.default_rng(3), noise=0.0)
    assert np.abs(result.predict(validation.readings) - validation.tcp).max() <= 1e-9


def test_noise_free_measurements_of_the_3dof_machine_give_its_tcp_exactly() -> None:
    """The 3-DOF machine's platform turns only a little about X and Z, so some combinations are
    seen only faintly; its TCP prediction is still exact to 1e-9 m."""
    model = gt.Gantry3()
    truth = as_built(model)
    data = measure(truth, 60, np.random.default_rng(2), noise=0.0)
    result = calibration.calibrate(model, data.readings, data.tcp, sigma=1e-13)
    validation = measure(truth, 40, np.random.default_rng(3), noise=0.0)
    assert np.abs(result.predict(validation.readings) - validation.tcp).max() <= 1e-9


def test_estimates_lie_within_their_standard_deviations_over_repeated_noise() -> None:
    """Monte Carlo: the same poses measured again with new tracker noise; each estimated base
    parameter's error (against the true machine's value of the same combination) over its
    reported σ behaves like a standard normal (|z| <= 3 but for a rare few, spread near 1)."""
    model = gt.Gantry5()
    truth = as_built(model, seed=5)
    data = measure(truth, 60, np.random.default_rng(6), noise=0.0)
    names = calibration.parameter_names(model)
    true = truth.vector(names)
    rng = np.random.default_rng(7)
    z = []
    for _ in range(20):
        measured = data.tcp + rng.normal(0.0, NOISE, data.tcp.shape)
        result = calibration.calibrate(model, data.readings, measured)
        free = [k for k, n in enumerate(names) if n not in result.held]
        estimated = result.base.values(result.parameter_vector()[free])
        reference = result.base.values(true[free])
        rows = [i for i, j in enumerate(result.base.base) if result.base.names[j] in result.identifiable]
        std = np.array([result.std[result.base.names[result.base.base[i]]] for i in rows])
        z.append((estimated[rows] - reference[rows]) / std)
    z = np.concatenate(z)
    print(f"Monte Carlo: {z.size} z-scores, |z| > 3: {np.mean(np.abs(z) > 3):.2%}, spread {np.std(z):.2f}")
    assert np.mean(np.abs(z) > 3) <= 0.02
    assert 0.7 <= np.std(z) <= 1.4


def test_bad_measurements_are_refused_with_the_sample_named() -> None:
    model = gt.Gantry3()
    truth = as_built(model)
    data = measure(truth, 30, np.random.default_rng(2), noise=NOISE)
    with pytest.raises(ValueError, match="too few poses"):
        calibration.calibrate(model, data.readings[:8], data.measured[:8])
    far = data.measured.copy()
    far[4, 1] += 0.2
    with pytest.raises(ValueError, match="x: sample 4 .* mm from the nominal"):
        calibration.calibrate(model, data.readings, far)
    nan = data.readings.copy()
    nan[3, 0] = np.nan
    with pytest.raises(ValueError, match="q: sample 3 is not finite"):
        calibration.calibrate(model, nan, data.measured)
    unreachable = data.readings.copy()
    unreachable[5, 0] += 2.0  # carriage 1 two metres away: no pose closes the loops
    with pytest.raises(ValueError, match="q: sample 5 .* reaches no pose"):
        calibration.calibrate(model, unreachable, data.measured)
    with pytest.raises(ValueError, match="x: 29 measured positions for 30 readings"):
        calibration.calibrate(model, data.readings, data.measured[:-1])
    with pytest.raises(ValueError, match="known: unknown calibration parameter 'G.dx'"):
        calibration.calibrate(model, data.readings, data.measured, known={"G.dx": 0.0})
    with pytest.raises(ValueError, match="sigma: expected a positive number"):
        calibration.calibrate(model, data.readings, data.measured, sigma=-1.0)


def test_the_as_built_geometry_file_holds_the_calibrated_values(case: Case, tmp_path) -> None:
    path = case.result.write_geometry(tmp_path / "as_built.toml")
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    p = case.result.params
    for link, table in data["links"].items():
        assert table["carriage"] == [p[f"{link}.cy"], p[f"{link}.cz"]]
        assert table["platform"] == [p[f"{link}.px"], p[f"{link}.py"], p[f"{link}.pz"]]
        assert table["carriage_offset"] == p[f"{link}.dx"]
        if f"{link}.length" in p:
            assert table["length"] == p[f"{link}.length"]
    assert data["encoders"]["offset"] == [p[f"q{i + 1}.offset"] for i in range(case.model.dof)]
    original = tomllib.loads(case.model.geometry_file.read_text(encoding="utf-8"))
    assert data["inertial"] == original["inertial"] and data["workspace"] == original["workspace"]
    assert sorted(f.name for f in tmp_path.iterdir()) == ["as_built.toml"]  # no temporary left
    with pytest.raises(ValueError, match="does not exist"):
        case.result.write_geometry(tmp_path / "missing" / "as_built.toml")


def test_kernels_generated_for_the_as_built_geometry_are_the_calibrated_machine(case: Case, tmp_path) -> None:
    """Acceptance 4: write_geometry -> generate -> the generated forward kinematics equals
    ``result.predict`` (and the generated inverse kinematics ``result.inverse_kinematics``) to
    1e-9 m. The 3-DOF machine's as-built pairs are not exact translated copies: it is generated
    with six pose coordinates (the 5-DOF kernels, B and D locked; ``tests/test_six_coordinate.py``)."""
    from codegen.generate import generate

    path = case.result.write_geometry(tmp_path / "as_built.toml")
    folder = generate(path, tmp_path, verbose=False, machines=[case.model.machine])
    built = type(case.model)(path, backend="numpy", kernels=folder)
    assert built.model.get("model") == ("six_coordinate" if case.model.dof == 3 else None)
    readings = case.validation.readings
    error = np.abs(built.forward_kinematics(readings)[:, :3] - case.result.predict(readings))
    targets = case.truth.random_targets(10, np.random.default_rng(7))
    commands = np.abs(built.inverse_kinematics(targets) - case.result.inverse_kinematics(targets))
    print(f"{case.model.machine}: generated as-built FK - predict {error.max():.1e} m, IK {commands.max():.1e} m")
    assert error.max() <= 1e-9 and commands.max() <= 1e-9
    nominal = np.abs(case.model.forward_kinematics(readings)[:, :3] - case.result.predict(readings))
    assert nominal.max() > 5e-4  # the drawing's kernels are not the calibrated machine (by about 1 mm)
    # the as-built model starts a new calibration from its own geometry: the same minimum
    np.testing.assert_allclose(calibration.parameter_vector(built), case.result.parameter_vector(), atol=1e-15)
    again = calibration.calibrate(built, case.data.readings, case.data.measured)
    moved = np.abs(again.predict(readings) - case.result.predict(readings)).max()
    if case.model.dof == 5:  # the same base set: the same minimum
        assert set(again.identifiable) == set(case.result.identifiable) and moved <= 1e-8
    else:  # the 3-DOF machine holds many combinations (max_std): from the as-built start its QR
        # picks another, equally good base set (6 of 51 parameters swap), so the same fit, not bits:
        # the same residual, and the same error against the true TCP at the validation poses. (Where
        # the two base sets extrapolate, their predictions differ by a few µm, with rounding: 2-4 µm
        # between builds of the same kernels; the noise is 10 µm.)
        assert abs(again.rms_after - case.result.rms_after) <= 0.01 * case.result.rms_after
        after = rms(case.result.predict(readings) - case.validation.tcp)
        again_after = rms(again.predict(readings) - case.validation.tcp)
        print(f"validation TCP error {after * 1e6:.2f} µm, from the as-built start {again_after * 1e6:.2f} µm")
        assert again_after <= TARGET and abs(again_after - after) <= 0.05 * after
        assert moved <= NOISE
    mujoco = pytest.importorskip("mujoco")
    from gtau_runtime import export

    mj_model = export.load(built)  # the MuJoCo model of the as-built machine closes its loops too
    for pose in built.forward_kinematics(readings[:5]):
        data = mujoco.MjData(mj_model)
        data.qpos[:], data.qvel[:] = export.mjcf_state(built, pose, np.zeros(built.dof))
        mujoco.mj_forward(mj_model, data)
        assert np.abs(data.efc_pos[: data.ne]).max() <= 1e-9


def test_a_3dof_geometry_with_offsets_generates_kernels_that_match_the_as_built_reference(tmp_path) -> None:
    """Exact pairs, as-built carriage-joint offsets (C and E on one joint: the closed form) and
    encoder zeros: the generated IK and FK against the independent as-built machine, and the
    dynamics against the drawing's kernels (offsets move coordinates, not the mechanism: at one
    pose every joint is where it was, so the forces are the same)."""
    from codegen.generate import generate

    drawing = gt.Gantry3(backend="numpy")
    dx = {"A": 0.0012, "B": 0.0012, "C": -0.0007, "D": -0.0007, "E": -0.0007, "F": 0.0021}
    encoders = [0.0015, -0.0022, 0.0009]
    text = drawing.geometry_file.read_text(encoding="utf-8")
    for link, value in dx.items():
        text = text.replace(f"[links.{link}]\n", f"[links.{link}]\ncarriage_offset = {value}\n")
    path = tmp_path / "offsets.toml"
    path.write_text(text + f"\n[encoders]\noffset = {encoders}\n", encoding="utf-8")
    built = gt.Gantry3(path, backend="numpy", kernels=generate(path, tmp_path, verbose=False, machines=["gantry3"]))
    truth = AsBuiltMachine.nominal(drawing.geometry_file, 3)
    truth.params.update({f"{link}.dx": value for link, value in dx.items()})
    truth.params.update({f"q{i + 1}.offset": value for i, value in enumerate(encoders)})
    x = truth.random_targets(20, np.random.default_rng(8))[:, :3]
    q = built.inverse_kinematics(x)
    assert np.abs(q - truth.commands(x)).max() <= 1e-12
    assert np.abs(built.forward_kinematics(q) - x).max() <= 1e-12
    shift = np.array([encoders[t - 1] + dx[{1: "F", 2: "A", 3: "C"}[t]] for t in (1, 2, 3)])
    assert np.abs(q - (drawing.inverse_kinematics(x) - shift)).max() <= 1e-12
    rng = np.random.default_rng(9)
    xd, xdd = rng.normal(0, 0.3, x.shape), rng.normal(0, 2.0, x.shape)
    forces = built.inverse_dynamics(x, xd, xdd)
    assert np.abs(forces - drawing.inverse_dynamics(x, xd, xdd)).max() <= 1e-9 * np.abs(forces).max()


def test_the_report_names_the_figures_and_the_estimates(case: Case) -> None:
    text = case.result.report()
    assert f"nominal {case.result.rms_before * 1e3:.3f} mm" in text
    assert f"calibrated {case.result.rms_after * 1e6:.1f} µm" in text
    for name in case.result.identifiable:
        assert f"| {name} |" in text
    for name in case.result.unresolved:
        assert name in text


def test_designed_poses_are_better_conditioned_and_predict_the_achieved_sigma() -> None:
    """A 40-pose design beats random poses on the scaled condition number, and the σ it predicts
    for a 10 µm tracker is what a calibration from those poses (measured on the as-built
    machine) reports, within a factor of two."""
    model = gt.Gantry5()
    design = calibration.design_poses(model, 40, noise=NOISE, exchanges=1500)
    random_start = calibration.design_poses(model, 40, noise=NOISE, exchanges=0)
    assert design.x.shape == (40, 5) and design.q.shape == (40, 5)
    assert design.condition < random_start.condition
    truth = as_built(model)
    readings = np.round(truth.commands(design.x) / 1e-6) * 1e-6
    tcp = truth.tcp(readings)
    measured = tcp + np.random.default_rng(8).normal(0.0, NOISE, tcp.shape)
    result = calibration.calibrate(model, readings, measured)
    common = [n for n in result.identifiable if n in design.expected_std]
    assert len(common) >= 0.8 * len(result.identifiable)
    ratio = np.array([result.std[n] / design.expected_std[n] for n in common])
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio


def test_gtau_calibrate_writes_the_geometry_and_the_report(case: Case, tmp_path) -> None:
    from gtau_runtime import cli

    columns = {f"q{i + 1}": case.data.readings[:, i] for i in range(case.model.dof)}
    columns |= {axis: case.data.measured[:, k] for k, axis in enumerate("XYZ")}
    header = ",".join(f"{name} [m]" for name in columns)
    rows = np.column_stack(list(columns.values()))
    data = tmp_path / "measurements.csv"
    np.savetxt(data, rows, delimiter=",", header=header, comments="", fmt="%.9f")
    out, report = tmp_path / "as_built.toml", tmp_path / "report.md"
    code = cli.main(["calibrate", str(data), "-o", str(out), "--report", str(report), "--machine", case.model.machine])
    assert code == 0
    written = tomllib.loads(out.read_text(encoding="utf-8"))
    assert sorted(written["links"]) == list("ABCDEF")
    assert all("carriage_offset" in table for table in written["links"].values())
    text = report.read_text(encoding="utf-8")
    assert f"nominal {case.result.rms_before * 1e3:.3f} mm" in text  # the same fit as calibrate's
    assert cli.main(["calibrate", str(tmp_path / "none.csv"), "-o", str(out)]) == 2


def test_the_calibration_figure_shows_both_error_sets(case: Case) -> None:
    pytest.importorskip("matplotlib")
    from gtau_runtime import plots

    figure = plots.calibration(case.result)
    left, right = figure.axes
    assert len(left.lines) == 2
    np.testing.assert_allclose(left.lines[1].get_ydata(), np.linalg.norm(case.result.errors_after, axis=1) * 1e6)
    assert len(right.lines) == 4


def test_measured_orientations_make_the_platform_frame_identifiable() -> None:
    """With the platform's angles measured too (the pose's rX, rY, rZ, 50 µrad noise), its frame
    orientation is no longer a symmetry: three more combinations are identified, and the
    prediction stays at the tracker noise. A parameter given in ``known`` is held at its value."""
    model = gt.Gantry5()
    truth = as_built(model)
    data = measure(truth, 60, np.random.default_rng(2), noise=NOISE)
    rng = np.random.default_rng(9)
    angles = data.pose[:, 3:] + rng.normal(0.0, 50e-6, (data.pose.shape[0], 3))
    held = {"A.length": truth.params["A.length"]}
    positions = calibration.calibrate(model, data.readings, data.measured, known=held)
    both = calibration.calibrate(model, data.readings, data.measured, orientation=angles, known=held)
    base = len(both.identifiable) + len(both.unresolved)
    assert base == len(positions.identifiable) + len(positions.unresolved) + 3
    assert both.params["A.length"] == truth.params["A.length"] and "A.length" in both.held
    validation = measure(truth, 40, np.random.default_rng(3), noise=NOISE)
    assert rms(both.predict(validation.readings) - validation.tcp) <= TARGET
    with pytest.raises(ValueError, match="orientation: 59 orientations for 60 readings"):
        calibration.calibrate(model, data.readings, data.measured, orientation=angles[:-1])
