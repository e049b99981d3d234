"""Shared fixtures: the runtime machines and the codegen derivation (for the SymPy reference);
the helpers they use are in ``helpers.py``."""

from __future__ import annotations

import pytest
from helpers import CLASSES, DEFAULT_GEOMETRY, VARIANTS, geometry_file

import gtau_runtime as gt

_DERIVED: dict = {}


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
