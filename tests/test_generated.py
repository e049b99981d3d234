"""generated/ is a product: it matches the generator byte for byte, whatever the hash seed, and
the stale check fails (with a diff) when it does not."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest
from helpers import ROOT


def _python_env(seed: str) -> dict[str, str]:
    return {**os.environ, "PYTHONHASHSEED": seed}


@pytest.mark.parametrize("seed, geometry", [("4242", "distinct_ce")])
def test_committed_kernels_match_the_generator_for_any_hash_seed(seed, geometry):
    """A committed geometry under a fixed hash seed (both geometries under CI's random seed in
    `make check-generated`; the default one under seed 1 in tests/test_cli.py's `gtau generate`)."""
    command = [sys.executable, "-m", "codegen", "check", "--geometry", f"geometry/{geometry}.toml"]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, env=_python_env(seed))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "matches the generator" in done.stdout


def test_check_generated_fails_on_a_stale_file(tmp_path):
    """Edit a temporary copy of the geometry: `make check-generated` must exit non-zero with a diff."""
    copy = tmp_path / "repo"
    for part in ("codegen", "templates", "geometry", "generated"):
        shutil.copytree(ROOT / part, copy / part, ignore=shutil.ignore_patterns("__pycache__"))
    for part in ("Makefile", "pyproject.toml"):
        shutil.copy2(ROOT / part, copy / part)
    os.remove(copy / "geometry" / "distinct_ce.toml")  # one geometry is enough to be stale
    shutil.rmtree(copy / "generated" / "distinct_ce")
    geometry = copy / "geometry" / "gantry_tau.toml"
    geometry.write_text(geometry.read_text().replace("length = 1.09", "length = 1.10"))
    venv = ROOT / ".venv"
    make = [
        "make",
        "--no-print-directory",
        "-C",
        str(copy),
        f"VENV={venv}",
        "-o",
        f"{venv}/.installed",
        "check-generated",
    ]
    done = subprocess.run(make, capture_output=True, text=True, env=_python_env("0"))
    assert done.returncode != 0
    assert "stale file(s)" in done.stdout
    assert "--- generated/gantry_tau/gantry3.c (committed)" in done.stdout
    assert "+++ generated/gantry_tau/gantry3.c (regenerated)" in done.stdout
    assert "-    const double reach_arg_F = " in done.stdout  # the link F constraint changed
