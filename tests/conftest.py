"""Shared fixtures: the runtime machines, random workspace samples, and the codegen derivation
(for the SymPy reference)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # codegen/ at the top level, also where it is not installed (editable)
    sys.path.insert(0, str(ROOT))

import gtau_runtime as gt  # noqa: E402

DEFAULT_GEOMETRY = ROOT / "geometry" / "gantry_tau.toml"
CLASSES = {"gantry3": gt.Gantry3, "gantry5": gt.Gantry5}
VARIANTS = [
    ("gantry3", "gantry_tau"),
    ("gantry5", "gantry_tau"),
    ("gantry3", "distinct_ce"),
    ("gantry5", "distinct_ce"),
]
"""Every machine on every committed geometry: the checks that hold for all of them run on each."""
_DERIVED: dict = {}


def workspace_poses(machine: gt.GantryMachine, n: int, seed: int, margin: float = 0.0) -> np.ndarray:
    """``n`` uniform random task poses in the nominal workspace box (m, rad)."""
    rng = np.random.default_rng(seed)
    axes = ["x", "y", "z", "rx", "rz"][: machine.dof]
    columns = []
    for axis in axes:
        lo, hi = machine.workspace[axis]
        columns.append(rng.uniform(lo + margin, hi - margin, n))
    return np.column_stack(columns)


def random_motion(machine: gt.GantryMachine, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses in the workspace with random rates (~0.5 m/s) and accelerations (~5 m/s^2)."""
    rng = np.random.default_rng(seed + 1000)
    x = workspace_poses(machine, n, seed)
    return x, 0.5 * rng.standard_normal(x.shape), 5.0 * rng.standard_normal(x.shape)


def random_parameters(machine: gt.GantryMachine, seed: int) -> np.ndarray:
    """A random parameter vector: positive masses and inertias, first moments of either sign,
    actuator masses of 2-8 kg."""
    rng = np.random.default_rng(seed)
    theta = machine.parameter_vector() * rng.uniform(0.5, 1.5, len(machine.params))
    names = list(machine.params)
    for name in ("mpcx", "mpcy", "mpcz"):
        theta[names.index(name)] = rng.uniform(-0.5, 0.5)
    for name in names:
        if name.startswith("ma"):  # actuator masses (nominal 0): 2-8 kg
            theta[names.index(name)] = rng.uniform(2.0, 8.0)
    return theta


@pytest.fixture(scope="session")
def gantry3() -> gt.Gantry3:
    return gt.Gantry3()


@pytest.fixture(scope="session")
def gantry3_c() -> gt.Gantry3:
    return gt.Gantry3(backend="c")


@pytest.fixture(scope="session")
def derived_gantry3():
    """The codegen derivation of the default geometry (for the SymPy reference)."""
    from codegen.geometry import load_geometry
    from codegen.machines import derive_gantry3

    return derive_gantry3(load_geometry(DEFAULT_GEOMETRY))


def geometry_file(stem: str) -> Path:
    return ROOT / "geometry" / f"{stem}.toml"


@pytest.fixture(scope="session", params=VARIANTS, ids=[f"{m}-{g}" for m, g in VARIANTS])
def machine(request) -> gt.GantryMachine:
    """Each machine on each committed geometry (Numba backend)."""
    name, stem = request.param
    return CLASSES[name](geometry=geometry_file(stem))


@pytest.fixture(scope="session")
def machine_c(machine) -> gt.GantryMachine:
    """The same machine and geometry from the C library."""
    return type(machine)(geometry=geometry_file(machine.folder.name), backend="c")


@pytest.fixture(scope="session")
def derived(machine):
    """The codegen derivation behind ``machine`` (for the SymPy reference)."""
    from codegen.geometry import load_geometry
    from codegen.machines import MACHINES

    key = (machine.machine, machine.folder.name)
    if key not in _DERIVED:
        _DERIVED[key] = MACHINES[machine.machine](load_geometry(geometry_file(machine.folder.name)))
    return _DERIVED[key]
