"""Shared fixtures: the runtime machines and the codegen derivation (for the SymPy reference);
the helpers they use are in ``helpers.py``. First, the environment of every test process, set
before numpy and numba are first imported (by helpers, below) and inherited by subprocesses."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

# OpenBLAS on one thread: the suite's matrices are small (regressions of a few dozen columns),
# and OpenBLAS's spinning helper threads fight Numba's thread pool, a parallel pytest worker and
# each other for two cores, making an SVD up to ten times slower (tests/test_identification.py:
# 64 s -> 20 s on a busy machine). No result depends on it (nothing compares BLAS results across
# processes run with other settings).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _numba_cache_of_this_worker(worker: str) -> Path:
    """Parallel pytest workers (pytest-xdist, ``-n`` in pyproject.toml) never write one Numba
    cache: two processes saving different signatures of one function into one cache folder can
    leave an index entry naming the other's data file (numba/core/caching.py, save: read the
    index, pick a free data file name, write both). So each worker (and the subprocesses it
    starts) caches in its own folder, kept between runs like the C libraries in build/; a run
    without workers caches next to the kernels as usual. A function another worker compiled in
    an earlier run and this one has not is copied in first (its data files, then its index), so
    that a module handed to the other worker this time is not compiled again."""
    build = Path(os.environ.get("GTAU_BUILD") or Path(__file__).resolve().parents[1] / "build")
    base = Path(os.environ["NUMBA_CACHE_DIR"]) if os.environ.get("NUMBA_CACHE_DIR") else build / "numba-cache"
    own = base / worker
    for sibling in sorted(base.glob("gw*")):
        if sibling == own:
            continue
        for index in sibling.glob("*/*.nbi"):
            target = own / index.relative_to(sibling)
            if target.exists():
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                for data in index.parent.glob(index.stem + ".*.nbc"):
                    shutil.copyfile(data, target.parent / data.name)
                shutil.copyfile(index, target)
            except OSError:  # being replaced by its worker: a cache miss, compiled when needed
                continue
    return own


if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ["NUMBA_CACHE_DIR"] = str(_numba_cache_of_this_worker(os.environ["PYTEST_XDIST_WORKER"]))

import pytest  # noqa: E402
from helpers import CLASSES, DEFAULT_GEOMETRY, VARIANTS, geometry_file  # noqa: E402

import gtau_runtime as gt  # noqa: E402

_DERIVED: dict = {}

NUMBA_MODULES = ("tests/test_native.py", "tests/test_latency.py", "tests/test_batch_kernels.py")
"""The modules whose tests compile the Numba kernels (each kernel's serial and parallel loops,
its single-sample and blocked functions): minutes per machine and geometry, from an empty cache."""
_VARIANT = re.compile(r"\[.*?(gantry[35])(?:-(gantry_tau|distinct_ce))?")


def compile_scope(nodeid: str) -> str | None:
    """The work unit of a test of ``NUMBA_MODULES``: the machine and geometry of its kernels
    (``numba:gantry5-distinct_ce``; the default geometry's 3-DOF machine where the test names
    none), so that each machine's Numba kernels compile in one pytest worker, once per run,
    whichever module asks for them first (``pytest_xdist_make_scheduler``); None elsewhere."""
    module = nodeid.split("::", 1)[0]
    if module not in NUMBA_MODULES:
        return None
    found = _VARIANT.search(nodeid)
    machine, geometry = (found.group(1), found.group(2) or "gantry_tau") if found else ("gantry3", "gantry_tau")
    return f"numba:{machine}-{geometry}"


def pytest_xdist_make_scheduler(config, log):
    """pyproject.toml's ``--dist loadscope`` (a module at a time), except that the tests of
    ``NUMBA_MODULES`` go by ``compile_scope``: one worker compiles each machine's Numba kernels and
    runs every test that uses them (a fresh clone compiles them once per run, not once per worker)."""
    from xdist.scheduler import LoadScopeScheduling

    class CompileOnce(LoadScopeScheduling):
        def _split_scope(self, nodeid: str) -> str:
            return compile_scope(nodeid) or super()._split_scope(nodeid)

    return CompileOnce(config, log)


@pytest.hookimpl(trylast=True)  # after pytest's own reordering (by the session-scoped parameters)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The modules that hold a ``slow`` test first, in their order (the rest keep theirs): the
    parallel workers (``-n``) take a module at a time, and a minute-long test handed out last
    would run alone at the end of the session."""
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow)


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
    """Each machine on each committed geometry (the default backend: native)."""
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
