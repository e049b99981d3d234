"""The C library from a plain C program: compile examples/c/example.c, run it, compare."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest
from helpers import ROOT

from gtau_runtime._generated import SUPPORT_DIR

GENERATED = ROOT / "generated" / "gantry_tau"


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler on this machine: the C library cannot be checked")
    exe = tmp_path_factory.mktemp("c") / "example"
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-ffp-contract=off"]
    sources = [str(ROOT / "examples" / "c" / "example.c"), str(GENERATED / "gantry3.c")]
    include = ["-I", str(GENERATED), "-I", str(SUPPORT_DIR)]
    subprocess.run([cc, *flags, *include, *sources, "-o", str(exe), "-lm"], check=True)
    return exe


def _run(exe, *args) -> dict[str, np.ndarray]:
    done = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True)
    if done.returncode:
        return {"error": done.stderr.strip()}
    return {line.split()[0]: np.array([float(v) for v in line.split()[1:]]) for line in done.stdout.splitlines()}


def test_example_matches_the_runtime(example, gantry3):
    for pose in ([1.0, 0.3, 1.0], [0.4, 0.05, 0.9], [1.7, 0.55, 1.15]):
        out = _run(example, *pose)
        sol = gantry3.inverse_kinematics(np.array(pose), full=True)
        np.testing.assert_allclose(out["q"], sol.q, rtol=1e-15)
        np.testing.assert_allclose(out["rY"], [sol.rY], rtol=1e-15)
        np.testing.assert_allclose(out["x_fk"], pose, rtol=0, atol=1e-12)
        tau = gantry3.inverse_dynamics(np.array(pose), np.zeros(3), np.zeros(3))
        np.testing.assert_allclose(out["tau"], tau, rtol=1e-12, atol=1e-12)


def test_example_reports_unreachable_pose(example):
    out = _run(example, 1.0, 0.3, 3.0)
    assert out["error"].startswith("inverse kinematics failed: platform rotation out of range")


@pytest.mark.parametrize("stem", ["gantry_tau", "distinct_ce"])
@pytest.mark.parametrize("machine", ["gantry3", "gantry5"])
def test_every_generated_library_compiles_warning_free(tmp_path, stem, machine):
    """Strict C99: every generated library compiles with -Wall -Wextra -pedantic -Werror, with
    the solvers' folder on the include path (and not without it: the sources include
    gtau_solvers.h from there, not a copy of their own)."""
    cc = shutil.which("cc") or shutil.which("gcc")
    folder = ROOT / "generated" / stem
    flags = ["-std=c99", "-O1", "-Wall", "-Wextra", "-pedantic", "-Werror", "-c"]
    command = [cc, *flags, str(folder / f"{machine}.c"), "-o", str(tmp_path / "k.o")]
    subprocess.run([*command, "-I", str(SUPPORT_DIR)], check=True)
    alone = subprocess.run(command, capture_output=True, text=True)
    assert alone.returncode != 0 and "gtau_solvers.h" in alone.stderr
