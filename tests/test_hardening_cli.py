"""Hardening of the command line, the data files and the simulator (issue 13): every failure is
one clear line naming the file or option (exit status 2, no traceback), checked before long work
where it can be; duplicate columns, pickled NPZ arrays and booleans as parameters are refused;
the simulator names a state it reached, refuses complex forces and checks its start up front;
no numpy RuntimeWarning reaches standard error on degenerate data."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from helpers import ROOT, workspace_poses

import gtau_runtime as gt
from gtau_runtime import cli, tables
from gtau_runtime import identification as gid
from gtau_runtime.simulate import LeftWorkspace, simulate


def run(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line(code: int, err: str, *fragments: str) -> None:
    """Exit status 2 and exactly one non-empty line on standard error, holding every fragment."""
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


def task_columns(n: int = 20) -> dict[str, np.ndarray]:
    x = workspace_poses(gt.Gantry3(), n, seed=5)
    return {a: x[:, i] for i, a in enumerate("XYZ")}


@pytest.fixture
def poses_csv(tmp_path):
    """A small valid input of ``gtau ik``: X, Y, Z of 20 workspace poses."""
    return tables.write_table(tmp_path / "x.csv", task_columns(), cli.TASK_UNITS)


@pytest.fixture
def no_work(monkeypatch):
    """A machine, an optimization or an input read fails the test: the refusal must come first."""

    def forbidden(*args, **kwargs):
        raise AssertionError("the work started before the refusal")

    monkeypatch.setattr(cli, "_machine", forbidden)
    monkeypatch.setattr(cli, "read_columns", forbidden)
    monkeypatch.setattr(gid.excitation, "optimize", forbidden)


# -- 1. files and options: one line, exit 2, before the work --------------------------------------
@pytest.mark.parametrize(
    "damage, reason",
    [
        (lambda whole: whole[: len(whole) // 2], "cannot be read as npz (truncated or damaged?)"),
        (lambda whole: bytes(range(256)) * 2, "not an NPZ (zip) archive"),
        (lambda whole: b"", "not an NPZ (zip) archive"),
        (lambda whole: whole[:200] + bytes(b ^ 0xFF for b in whole[200:300]) + whole[300:], "Bad CRC-32"),
    ],
    ids=["truncated", "foreign-bytes", "empty", "damaged"],
)
def test_an_unreadable_npz_input_is_one_line_naming_the_file(tmp_path, capsys, damage, reason):
    whole = tables.write_table(tmp_path / "whole.npz", task_columns(), cli.TASK_UNITS).read_bytes()
    bad = tmp_path / "bad.npz"
    bad.write_bytes(damage(whole))
    code, out, err = run(capsys, "ik", bad, "-o", tmp_path / "q.csv")
    assert_one_line(code, err, f"gtau ik: error: {bad}: ", reason)
    assert out == "" and not (tmp_path / "q.csv").exists()


@pytest.mark.parametrize(
    "output, reason",
    [
        ("folder.csv", "is a directory"),
        ("a" * 300 + ".csv", "file name too long (304 bytes, at most"),
        ("somefile.txt/out.csv", "somefile.txt is not a directory"),
        ("absent/out.csv", "does not exist"),
        ("out.txt", "unknown file type '.txt'"),
    ],
    ids=["a-directory", "name-too-long", "under-a-file", "no-such-directory", "unknown-suffix"],
)
def test_an_unwritable_output_is_refused_before_the_work(tmp_path, capsys, poses_csv, no_work, output, reason):
    (tmp_path / "folder.csv").mkdir()
    (tmp_path / "somefile.txt").write_text("a regular file\n")
    code, out, err = run(capsys, "ik", poses_csv, "-o", tmp_path / output)
    assert_one_line(code, err, "gtau ik: error: ", reason)
    assert out == "" and str(tmp_path / output.split("/")[0])[:60] in err


def test_a_long_but_valid_name_is_written(tmp_path, capsys, poses_csv):
    """A name the file system takes, too long for the usual temporary name next to it."""
    output = tmp_path / ("b" * 245 + ".csv")
    code, out, err = run(capsys, "ik", poses_csv, "-o", output)
    assert code == 0 and err == "" and output.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([output.name, poses_csv.name])


@pytest.mark.parametrize("failure", ["no-space", "file-size-limit"])
def test_a_failed_write_is_one_line_and_leaves_nothing(tmp_path, capsys, monkeypatch, poses_csv, failure):
    output = tmp_path / "q.csv"
    if failure == "no-space":

        def full(stream, *args):
            stream.write(b"half a file")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        monkeypatch.setattr(tables, "_write", full)
        code, _, err = run(capsys, "ik", poses_csv, "-o", output)
    else:  # RLIMIT_FSIZE in a fresh interpreter (Python ignores SIGXFSZ: the write fails with EFBIG)
        big = tables.write_table(tmp_path / "x.csv", task_columns(3000), cli.TASK_UNITS)
        warm = tmp_path / "warm" / "q.csv"  # the kernels compiled and cached first: only the output is limited
        warm.parent.mkdir()
        script = (
            "import resource, sys\n"
            "from gtau_runtime import cli\n"
            f"assert cli.main(['ik', {str(big)!r}, '-o', {str(warm)!r}]) == 0\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))\n"
            f"sys.exit(cli.main(['ik', {str(big)!r}, '-o', {str(output)!r}]))\n"
        )
        done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=300)
        code, err = done.returncode, done.stderr
    reason = "No space left on device" if failure == "no-space" else "File too large"
    assert_one_line(code, err, f"gtau ik: error: {output}: cannot be written: {reason}")
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "warm") == ["x.csv"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["excite", "-o", "e.csv", "--rate", "0"], "--rate must be a positive number of Hz, got 0.0"),
        (["excite", "-o", "e.csv", "--rate", "1e9"], "makes 5e+09 samples; at most 2000000"),
        (["excite", "-o", "e.csv", "--rate", "1e5", "--periods", "100"], "makes 5e+07 samples; at most 2000000"),
        (["workspace", "--resolution", "2000"], "--resolution 2000 makes 8000000000 grid poses; at most 2000000"),
        (["workspace", "--resolution", "2000", "--workers", "4"], "at most 1000000000 with 4 workers"),
        (["workspace", "--workers", "-1"], "--workers must be 0 (in memory) or a number of workers, got -1"),
        (["workspace", "--rx", "nan", "--machine", "gantry5"], "--rx must be a finite angle in rad, got nan"),
        (["plot", "workspace", "--resolution", "100000", "-o", "w.png"], "at most 2000000: --resolution 1414"),
    ],
)
def test_an_infeasible_option_is_refused_before_the_work(capsys, no_work, argv, message):
    code, out, err = run(capsys, *argv)
    assert_one_line(code, err, f"gtau {argv[0]}", message)
    assert out == ""


@pytest.mark.parametrize(
    "error, message",
    [
        (PermissionError(errno.EACCES, "Permission denied", "/root/secret.csv"), "/root/secret.csv: Permission denied"),
        (MemoryError(), "out of memory"),
    ],
    ids=["os-error", "memory"],
)
def test_the_safety_net_turns_system_errors_into_one_line(capsys, monkeypatch, error, message):
    def failing(args):
        raise error

    monkeypatch.setattr(cli, "run_fk", failing)
    code, _, err = run(capsys, "fk", "q.csv", "-o", "x.csv")
    assert_one_line(code, err, f"gtau fk: error: {message}")


# -- 2. tables: duplicate columns, every file error names the file, no booleans as numbers -----------
def test_duplicate_columns_are_an_error_naming_column_and_file(tmp_path, capsys):
    for header in ("X,Y,Z,X", "X [m],Y,Z,X"):
        path = tmp_path / "dup.csv"
        path.write_text(f"{header}\n1.0,0.3,1.0,2.0\n")
        with pytest.raises(ValueError, match=r"dup.csv: column X appears more than once \(columns 1 and 4\)"):
            tables.read_table(path)
    code, _, err = run(capsys, "ik", path, "-o", tmp_path / "q.csv")
    assert_one_line(code, err, f"gtau ik: error: {path}: column X appears more than once")
    np.savez(tmp_path / "dup.npz", q=np.ones((5, 2)), q1=np.zeros(5))  # q's first column is q1
    with pytest.raises(ValueError, match=r"dup.npz: column q1 appears more than once"):
        tables.read_table(tmp_path / "dup.npz")


def test_every_file_error_names_the_file(tmp_path, capsys):
    objects = tmp_path / "objects.npz"
    np.savez(objects, X=np.array([1.0, "a", None], dtype=object), Y=np.ones(3), Z=np.ones(3))
    single = tmp_path / "single.npz"
    with open(single, "wb") as stream:
        np.save(stream, np.ones((3, 3)))  # a .npy array, not an archive
    binary = tmp_path / "binary.csv"
    binary.write_bytes(bytes(range(128, 256)) * 4)
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    for path, reason in (
        (objects, "array X holds Python objects (pickled data, never loaded)"),
        (single, "a single .npy array, not an NPZ archive"),
        (binary, "cannot be read as csv: not UTF-8 text"),
        (folder, "is a directory, not a data file"),
    ):
        code, _, err = run(capsys, "ik", path, "-o", tmp_path / "q.csv")
        assert_one_line(code, err, f"gtau ik: error: {path}: ", reason)
        assert "allow_pickle" not in err


@pytest.mark.parametrize(
    "name, text",
    [
        ("params.toml", "mp = true\n"),
        ("params.json", json.dumps({"mp": True})),
        ("known.toml", "[known]\nmp = false\n"),
    ],
)
def test_boolean_parameters_are_refused(tmp_path, capsys, poses_csv, name, text):
    """``--params`` through ``gtau id``; ``--known`` (read after the recordings) through the reader."""
    path = tmp_path / name
    path.write_text(text)
    if name.startswith("known"):
        with pytest.raises(ValueError, match=rf"^--known: {path} must map parameter names to numbers$"):
            cli._read_parameters(str(path), "--known")
        return
    code, _, err = run(capsys, "id", poses_csv, "-o", tmp_path / "tau.csv", "--params", path)
    assert_one_line(code, err, f"gtau id: error: --params: {path} must map parameter names to numbers")


# -- 3. the simulator: a reached state named, real forces only, the start checked up front ------------
def _hold(machine):
    return lambda t, x, xd: machine.gravity(x, space="actuator")


@pytest.mark.parametrize("method", ("rk4", "adaptive"))
def test_leaving_the_workspace_names_an_accepted_state(gantry3, method):
    lower, upper = np.array(gantry3.model["forward_kinematics"]["search_bounds"][:3]).T
    # coasting at 5 m/s through X = 2 m, the end of the search bounds (still reachable beyond)
    with pytest.raises(LeftWorkspace, match=r"X = 2\.\d+ is outside the search bounds \[-1.0, 2.0\]") as info:
        simulate(gantry3, _hold(gantry3), [1.9, 0.3, 1.0], [5.0, 0.0, 0.0], 1.0, 0.01, method=method)
    assert ((info.value.x >= lower) & (info.value.x <= upper)).all(), info.value
    assert 0.0 <= info.value.t <= 0.03

    def kick(t, x, xd):  # 1e9 N after 0.1 s: the integrator's trial states fly far away
        return gantry3.gravity(x, space="actuator") + (1e9 if t > 0.1 else 0.0)

    with pytest.raises(LeftWorkspace) as info:
        simulate(gantry3, kick, [1.0, 0.3, 1.0], np.zeros(3), 1.0, 0.01, method=method)
    assert ((info.value.x >= lower) & (info.value.x <= upper)).all(), info.value
    assert info.value.t <= 0.11 and np.abs(info.value.x - [1.0, 0.3, 1.0]).max() < 0.05


@pytest.mark.parametrize("method", ("rk4", "adaptive"))
def test_complex_forces_are_refused_naming_the_controller(gantry3, method):
    centre = np.array([1.0, 0.3, 1.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning: refused, not cut to the real part
        with pytest.raises(ValueError, match=r"controller: at t = 0 s returned complex forces"):
            simulate(gantry3, lambda t, x, xd: np.zeros(3) + 1e-3j, centre, np.zeros(3), 0.1, 0.01, method=method)
        with pytest.raises(ValueError, match=r"controller: at t = 0 s returned \['a', 'b', 'c'\], expected 3 finite"):
            simulate(gantry3, lambda t, x, xd: ["a", "b", "c"], centre, np.zeros(3), 0.1, 0.01, method=method)


def test_the_start_is_checked_up_front(gantry3):
    def never(t, x, xd):
        raise AssertionError("the controller ran before the start was checked")

    outside = [2.4, 0.55, 1.12]  # reachable, beyond X = 2 m of the search bounds
    assert gantry3.inverse_kinematics(np.array(outside), errors="mask")[1]
    with pytest.raises(ValueError, match=r"^x0: X = 2.4 is outside the search bounds \[-1.0, 2.0\]"):
        simulate(gantry3, never, outside, np.zeros(3), 0.1, 0.01)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"^xd0: expected 3 finite numbers"):
            simulate(gantry3, never, [1.0, 0.3, 1.0], np.array([0.1j, 0, 0]), 0.1, 0.01)
        with pytest.raises(ValueError, match=r"^x0: expected 3 finite numbers"):
            simulate(gantry3, never, ["a", "b", "c"], np.zeros(3), 0.1, 0.01)
    with pytest.raises(ValueError, match=r"^integrator: expected one of RK23, .*got 'Euler'"):
        simulate(gantry3, never, [1.0, 0.3, 1.0], np.zeros(3), 0.1, 0.01, method="adaptive", integrator="Euler")


# -- 4. no RuntimeWarning on degenerate data ----------------------------------------------------------
def test_degenerate_data_raise_no_runtime_warning(tmp_path, capsys):
    """Forces without spread, for validation or estimation: no numpy warning, and (issue 37) no
    fit of -inf or nan % either: refused in one line naming the file, the forces carry no information."""
    m = gt.Gantry3()
    t = np.arange(0.0, 6.0, 2e-3)
    centre = [0.5 * sum(m.workspace[a]) for a in "xyz"]
    path = gt.multisine(t, centre, (0.5, 0.2, 0.12))
    experiment = gid.simulate(m, path.x, path.xd, path.xdd, noise=0.01, seed=4, t=t)
    columns = {"t": t, **{f"q{i + 1}": experiment.q[:, i] for i in range(3)}}
    units = {"t": "s", **{f"q{i + 1}": "m" for i in range(3)}, **{f"tau{i + 1}": "N" for i in range(3)}}
    run_file = tables.write_table(
        tmp_path / "run.csv", columns | {f"tau{i + 1}": experiment.tau[:, i] for i in range(3)}, units
    )
    still = tables.write_table(
        tmp_path / "still.csv", columns | {f"tau{i + 1}": np.zeros_like(t) for i in range(3)}, units
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        code, out, err = run(capsys, "identify", run_file, "--validate", still, "--method", "ols")
        assert_one_line(
            code, err, f"--validate {still}: data: the measured forces of q1 are constant", "no information"
        )
        code, out, err = run(capsys, "identify", still, "--method", "ols")
        assert_one_line(code, err, "data: still.csv: the measured forces of q1 are constant (0 N", "no information")
