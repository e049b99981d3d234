"""The ``gtau`` command line, run in-process on real files: every command's output is checked
against the Python API (a separate route through the runtime), and bad usage exits 2 with one
line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import ROOT, workspace_poses

import gtau_runtime as gt
from gtau_runtime import cli, tables
from gtau_runtime import identification as gid

COMMANDS = ("generate", "check", "ik", "fk", "id", "identify", "excite", "workspace", "plot")


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_help_on_every_command(capsys):
    for argv in ([], *([c] for c in COMMANDS), ["plot", "forces"], ["plot", "machine"]):
        with pytest.raises(SystemExit) as exit_info:
            cli.main([*argv, "--help"])
        assert exit_info.value.code == 0
        assert capsys.readouterr().out.startswith("usage: gtau")


@pytest.mark.parametrize(
    "argv, message",
    [
        ([], "gtau: error: the following arguments are required: command"),
        (["ik"], "gtau ik: error: the following arguments are required: file, -o/--output"),
        (["fk", "q.csv", "-o", "x.csv", "--machine", "gantry7"], "argument --machine: invalid choice: 'gantry7'"),
        (["workspace", "--resolution", "1"], "--resolution must be at least 2"),
        (["plot", "machine", "--pose", "1", "2", "-o", "m.png"], "--pose needs 3 numbers (X, Y, Z)"),
        (["ik", "absent.csv", "-o", "q.csv"], "gtau ik: error: absent.csv: no such file"),
    ],
)
def test_bad_usage_exits_2_with_one_line(capsys, argv, message):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and message in err, err


@pytest.fixture(scope="module")
def poses() -> np.ndarray:
    return workspace_poses(gt.Gantry3(), 200, seed=31)


@pytest.mark.parametrize("suffix", (".csv", ".parquet", ".npz"))
def test_ik_then_fk_through_files(tmp_path, capsys, poses, suffix):
    m = gt.Gantry3()
    t = np.arange(len(poses)) * 1e-3
    source = tables.write_table(
        tmp_path / f"x{suffix}",
        {"t": t, "X": poses[:, 0], "Y": poses[:, 1], "Z": poses[:, 2]},
        cli.TASK_UNITS | {"t": "s"},
    )
    code, out, _ = run(capsys, "ik", str(source), "-o", str(tmp_path / f"q{suffix}"), "--full")
    assert code == 0 and "200 rows" in out
    q_file = tables.read_columns(tmp_path / f"q{suffix}", {"t": "s", "q1": "m", "q2": "m", "q3": "m", "rY": "rad"})
    ik = m.inverse_kinematics(poses, full=True)
    assert np.array_equal(np.column_stack([q_file[f"q{i}"] for i in (1, 2, 3)]), ik.q)
    assert np.array_equal(q_file["rY"], ik.rY) and np.array_equal(q_file["t"], t)
    phi = tables.read_columns(tmp_path / f"q{suffix}", {f"phi_{k}": "rad" for k in "ABCDEF"})
    assert np.array_equal(np.column_stack(list(phi.values())), ik.phi)
    code, _, _ = run(capsys, "fk", str(tmp_path / f"q{suffix}"), "-o", str(tmp_path / f"x2{suffix}"))
    back = tables.read_columns(tmp_path / f"x2{suffix}", {"X": "m", "Y": "m", "Z": "m"})
    assert code == 0
    assert np.abs(np.column_stack(list(back.values())) - poses).max() < 1e-10


def test_unreachable_rows_are_masked_or_named(tmp_path, capsys, poses):
    q = gt.Gantry3().inverse_kinematics(poses[:5])
    q[2, 0] += 5.0  # carriage F far beyond its link's reach
    source = tables.write_table(
        tmp_path / "q.csv", {f"q{i + 1}": q[:, i] for i in range(3)}, {"q1": "m", "q2": "m", "q3": "m"}
    )
    code, _, err = run(capsys, "fk", str(source), "-o", str(tmp_path / "x.csv"))
    assert code == 2 and "sample 2" in err and not (tmp_path / "x.csv").exists()
    code, _, _ = run(capsys, "fk", str(source), "-o", str(tmp_path / "x.csv"), "--errors", "mask")
    result = tables.read_table(tmp_path / "x.csv")  # NaN rows: read_columns would refuse them as input
    assert code == 0 and result["ok"][0].tolist() == [1, 1, 0, 1, 1]
    assert np.isnan(result["X"][0]).tolist() == [False, False, True, False, False]


def test_inverse_dynamics_from_task_or_actuator_motion(tmp_path, capsys, poses):
    m = gt.Gantry3()
    rng = np.random.default_rng(3)
    x, xd, xdd = poses[:50], 0.3 * rng.standard_normal((50, 3)), 3 * rng.standard_normal((50, 3))
    columns, units = {}, {}
    for names, values in ((cli.task_units(3), x), (cli.task_rate_units(3, 1), xd), (cli.task_rate_units(3, 2), xdd)):
        for i, (name, unit) in enumerate(names.items()):
            columns[name], units[name] = values[:, i], unit
    source = tables.write_table(tmp_path / "motion.parquet", columns, units)
    params = tmp_path / "params.json"
    params.write_text(json.dumps({"mp": 15.0}))
    code, _, _ = run(capsys, "id", str(source), "-o", str(tmp_path / "tau.csv"), "--params", str(params))
    tau = tables.read_columns(tmp_path / "tau.csv", {"tau1": "N", "tau2": "N", "tau3": "N"})
    assert code == 0
    assert np.array_equal(np.column_stack(list(tau.values())), m.inverse_dynamics(x, xd, xdd, params={"mp": 15.0}))
    # the same motion as actuator motion: the joint-space route (forward kinematics inside)
    q, qd, qdd = gid.actuator_motion(m, x, xd, xdd)
    joint = {f"{g}{i + 1}": v[:, i] for g, v in (("q", q), ("qd", qd), ("qdd", qdd)) for i in range(3)}
    joint_units = {k: {"q": "m", "qd": "m/s", "qdd": "m/s^2"}[k.rstrip("123")] for k in joint}
    source = tables.write_table(tmp_path / "joint.npz", joint, joint_units)
    code, _, _ = run(capsys, "id", str(source), "-o", str(tmp_path / "tau2.npz"))
    tau2 = tables.read_columns(tmp_path / "tau2.npz", {"tau1": "N", "tau2": "N", "tau3": "N"})
    expected = m.inverse_dynamics(x, xd, xdd)
    assert code == 0 and np.abs(np.column_stack(list(tau2.values())) - expected).max() < 1e-8 * np.abs(expected).max()
    bad = tmp_path / "bad.csv"
    bad.write_text("X [mm],Y,Z\n1,2,3\n")
    code, _, err = run(capsys, "ik", str(bad), "-o", str(tmp_path / "out.csv"))
    assert code == 2 and "column X is in [mm], expected [m]" in err


@pytest.fixture(scope="module")
def experiment_file(tmp_path_factory):
    """A 10 s multisine recording of the 3-DOF machine (t, q, tau; 1 % noise) in a CSV file."""
    m = gt.Gantry3()
    t = np.arange(0.0, 10.0, 2e-3)
    centre = [0.5 * sum(m.workspace[a]) for a in "xyz"]
    path = gt.multisine(t, centre, (0.5, 0.2, 0.12))
    experiment = gid.simulate(m, path.x, path.xd, path.xdd, noise=0.01, seed=4, t=t)
    columns = {"t": t, **{f"q{i + 1}": experiment.q[:, i] for i in range(3)}}
    columns |= {f"tau{i + 1}": experiment.tau[:, i] for i in range(3)}
    units = {k: "s" if k == "t" else ("m" if k.startswith("q") else "N") for k in columns}
    return tables.write_table(tmp_path_factory.mktemp("experiment") / "run.csv", columns, units)


def test_identify_writes_the_report(tmp_path, capsys, experiment_file):
    m = gt.Gantry3()
    data = experiment_file
    report = tmp_path / "report.md"
    code, out, _ = run(capsys, "identify", str(data), "-o", str(report), "--method", "ols", "--holdout", "0.25")
    text = report.read_text()
    assert code == 0 and "wrote" in out
    expected = gid.identify(m, gid.load_experiment(data, 3).split(0.75)[0], method="ols").report()
    assert text.startswith(expected)
    assert "Validation fit (last 25% of the samples): q1 " in text


def test_excite_writes_a_consistent_trajectory(tmp_path, capsys):
    m = gt.Gantry3()
    out_file = tmp_path / "excitation.csv"
    argv = ["excite", "-o", str(out_file), "--period", "2", "--harmonics", "2", "--starts", "1", "--rate", "200"]
    code, out, _ = run(capsys, *argv)
    assert code == 0 and "scaled condition number" in out
    columns = tables.read_columns(out_file, {"t": "s", "X": "m", "Y": "m", "Z": "m", "q1": "m", "q2": "m", "q3": "m"})
    x = np.column_stack([columns[k] for k in "XYZ"])
    q = np.column_stack([columns[f"q{i}"] for i in (1, 2, 3)])
    assert len(columns["t"]) == 400 and np.abs(m.inverse_kinematics(x) - q).max() < 1e-12
    box = np.array([m.workspace[a] for a in "xyz"])
    assert ((x >= box[:, 0]) & (x <= box[:, 1])).all()


def test_workspace_summary_and_table(tmp_path, capsys):
    m = gt.Gantry3()
    code, out, _ = run(capsys, "workspace", "--resolution", "6", "-o", str(tmp_path / "ws.npz"))
    grid = cli.workspace_grid(m, 6)
    condition = m.condition_number(grid)
    reachable = np.isfinite(condition)
    assert code == 0 and f"reachable: {int(reachable.sum())} " in out and 0 < reachable.sum() < len(grid)
    table = tables.read_table(tmp_path / "ws.npz")  # NaN where unreachable
    assert np.array_equal(table["reachable"][0], reachable.astype(float))
    assert np.array_equal(table["condition"][0], condition, equal_nan=True)


@pytest.mark.parametrize(
    "argv",
    [
        ["forces", "{data}", "--friction", "viscous"],
        ["estimates", "{data}", "--method", "ols"],
        ["workspace", "--resolution", "12"],
        ["machine", "--pose", "1.0", "0.3", "1.0"],
        ["machine", "--pose", "1.0", "0.3", "1.0", "0.05", "-0.05", "--machine", "gantry5"],
    ],
)
@pytest.mark.parametrize("suffix", (".png", ".svg"))
def test_plot_commands_write_figures(tmp_path, capsys, experiment_file, argv, suffix):
    figure = tmp_path / f"figure{suffix}"
    argv = [a.format(data=experiment_file) for a in argv]
    code, out, err = run(capsys, "plot", *argv, "-o", str(figure))
    assert code == 0, err
    content = figure.read_bytes()
    assert content.startswith(b"\x89PNG") if suffix == ".png" else b"<svg" in content
    assert len(content) > 5000 and f"wrote {figure}" in out


def test_workspace_names_the_best_pose_in_the_workspace_box(capsys):
    """Issue 40: the best conditioned pose of the grid lay on the search bounds' edge (X = -1),
    outside the workspace box, and was reported as the best pose without a word; now it says so,
    and the best pose inside the box follows."""
    m = gt.Gantry3()
    code, out, _ = run(capsys, "workspace", "--resolution", "9")
    assert code == 0
    lines = {k.split(":")[0]: k for k in out.splitlines()}
    overall = lines["best conditioned pose"]
    pose = [float(v) for v in overall.split(":")[1].split("(")[0].split(",")]
    box = [m.workspace[a] for a in m.axes]
    inside = all(lo <= v <= hi for v, (lo, hi) in zip(pose, box))
    assert overall.endswith("(outside the workspace box)") != inside, overall
    best = [
        float(v) for v in lines["best conditioned pose in the workspace box"].split(":")[1].split("(")[0].split(",")
    ]
    assert all(lo <= v <= hi for v, (lo, hi) in zip(best, box)), best


def test_workspace_on_a_local_cluster_agrees(capsys):
    code, out, _ = run(capsys, "workspace", "--resolution", "6", "--workers", "2")
    _, memory, _ = run(capsys, "workspace", "--resolution", "6")
    assert code == 0
    for line in ("reachable:", "best conditioned pose:"):
        assert next(k for k in out.splitlines() if k.startswith(line)) == next(
            k for k in memory.splitlines() if k.startswith(line)
        )


@pytest.mark.slow
def test_generate_shows_stages_and_a_table_and_matches_the_committed_kernels(tmp_path):
    """`gtau generate` in a fresh interpreter under PYTHONHASHSEED=1: the live stage lines, the
    kernel table, and output identical byte for byte to the committed kernels."""
    import os
    import subprocess
    import sys

    out = tmp_path / "kernels"
    command = [sys.executable, "-m", "gtau_runtime.cli", "generate", "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
    for stage in ("inverse_kinematics", "link_dynamics", "regressor", "lowering", "emission"):
        assert f"gantry3  {stage}" in done.stderr and f"gantry5  {stage}" in done.stderr, stage
    committed = ROOT / "generated" / "gantry_tau"
    manifest = json.loads((committed / "manifest.json").read_text())
    kernels = sum(len(entry["kernels"]) for entry in manifest["machines"].values())
    assert "regressor_barycentric" in done.stdout and f"{kernels} kernels" in done.stdout
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in committed.iterdir() if p.is_file())
    for file in sorted(out.iterdir()):
        assert file.read_text() == (committed / file.name).read_text(), file.name


def test_check_runs_the_stale_check(capsys, monkeypatch):
    """``gtau check`` hands its geometries and folder to ``codegen.generate.check`` and exits with
    its status (the check itself: tests/test_generated.py, through `make check-generated`)."""
    generate = cli._codegen()
    calls = []
    monkeypatch.setattr(generate, "check", lambda paths, out: calls.append((paths, out)) or 1)
    code, _, _ = run(capsys, "check", "--geometry", "geometry/distinct_ce.toml", "--out", "elsewhere")
    assert code == 1 and calls == [([Path("geometry/distinct_ce.toml")], Path("elsewhere"))]
    code, _, _ = run(capsys, "check")
    assert code == 1 and calls[1] == (
        generate.committed_geometries(ROOT / "generated", ROOT / "geometry"),
        ROOT / "generated",
    )
