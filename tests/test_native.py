"""The native backend (issue 38): the C kernels compiled once per geometry into a CPython extension
module, the runtime's default path. It agrees with the Numba kernels on every kernel of both
machines and both committed geometries, statuses included; its single-sample calls check their
inputs and outputs; a regenerated folder gets a new module, and a module is only ever loaded
with the folder it was compiled from; its RK4 step is simulate's."""

from __future__ import annotations

import ctypes
import shutil
import threading

import numpy as np
import pytest
from helpers import CLASSES, DEFAULT_GEOMETRY, ROOT, VARIANTS, geometry_file, random_motion
from test_numpy_backend import SENTINEL, _call, _inputs

from gtau_runtime import _native

TOLERANCE = 1e-12


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)) if a.size else 0.0


@pytest.fixture(scope="module", params=VARIANTS, ids=[f"{m}-{g}" for m, g in VARIANTS])
def pair(request):
    """(native machine, the Numba module of the same kernels) of every machine and geometry."""
    name, stem = request.param
    machine = CLASSES[name](geometry=geometry_file(stem), backend="native")
    return machine, machine.numba_kernels


def _call_native(machine, kernel: str, spec: dict, inputs: dict, n: int):
    outputs = [np.full((n, *o["shape"]), SENTINEL) for o in spec["outputs"]]
    status = np.full(n, -7, dtype=np.int32)
    arrays = [np.ascontiguousarray(inputs.get(f"{kernel}.{a['name']}", inputs.get(a["name"]))) for a in spec["inputs"]]
    machine._backend.run(kernel, arrays + outputs, status)
    return outputs, status


def test_every_kernel_equals_numba(pair):
    """Every kernel over 64 samples (some failing a check, one with a non-finite input, one
    overflowing): the same statuses as the Numba batch, results to 1e-12 of their scale."""
    machine, numba_module = pair
    n = 64
    inputs = _inputs(machine, n, seed=43)
    for kernel, spec in machine.model["kernels"].items():
        expected, expected_status = _call(numba_module, kernel, spec, inputs, n, serial=True)
        outputs, status = _call_native(machine, kernel, spec, inputs, n)
        np.testing.assert_array_equal(status, expected_status, err_msg=kernel)
        passed = status == 0
        assert passed.sum() >= n - 5, kernel
        for o, a, b in zip(spec["outputs"], outputs, expected):
            assert _relative(a[passed], b[passed]) < TOLERANCE, f"{kernel}.{o['name']}"


def test_single_sample_calls_check_their_inputs_and_outputs(pair):
    machine, _ = pair
    module = machine._backend.module
    k = module.kernels().index("inverse_dynamics")
    x, xd, xdd = (a[0] for a in random_motion(machine, 1, seed=44))
    theta = machine.parameter_vector()
    tau = np.empty(machine.dof)
    assert module.call(k, x, xd, xdd, theta, tau) == 0
    batch = machine.inverse_dynamics(x[None], xd[None], xdd[None])[0]  # the block: fused elsewhere, to rounding
    assert _relative(tau, batch) < 1e-15
    bad = xd.copy()
    bad[0] = np.nan
    assert module.call(k, x, bad, xdd, theta, tau) == machine.model["not_finite"]["input"]
    huge = np.full(machine.dof, 1.5e308)
    assert module.call(k, x, xd, huge, theta, tau) == machine.model["not_finite"]["result"]
    spelled = [(ctypes.c_double * machine.dof).from_buffer(np.array(v)) for v in (x, xd, xdd)]
    assert memoryview(spelled[0]).format == "<d"  # the byte order spelled out (as distributed's blocks)
    assert module.call(k, *spelled, theta, tau) == 0 and _relative(tau, batch) < 1e-15
    with pytest.raises(TypeError, match=r"inverse_dynamics: argument 4 must hold float64"):
        module.call(k, x, xd, xdd, theta, np.empty(machine.dof, dtype=np.int64))
    with pytest.raises(ValueError, match=r"inverse_dynamics: argument 3 must hold \d+ entries, not 3"):
        module.call(k, x, xd, xdd, theta[:3], tau)
    with pytest.raises(TypeError, match=r"argument 4 must be a C-contiguous writable array"):
        module.call(k, x, xd, xdd, theta, np.empty((machine.dof, 2))[:, 0])


def test_the_rk4_step_is_simulates(gantry3):
    """The native RK4 step against the Numba stepper it replaces, over a few steps."""
    from gtau_runtime import simulate

    native = CLASSES["gantry3"](backend="native")
    advance = simulate._rk4_stepper(gantry3.numba_kernels.forward_dynamics, gantry3.numba_kernels.actuator_positions)
    lower, upper = simulate._bounds(gantry3)
    theta = gantry3.parameter_vector()
    runs = []
    for step in (advance, native._backend.module.rk4_step):
        x, xd, tau = np.zeros((6, 3)), np.zeros((6, 3)), np.full((6, 3), 40.0)
        x[0], xd[0] = [1.0, 0.3, 1.0], [0.1, -0.2, 0.05]
        statuses = [step(x, xd, tau, k, theta, 1e-3, lower, upper) for k in range(5)]
        runs.append((statuses, x, xd))
    assert runs[0][0] == runs[1][0] == [0] * 5
    assert _relative(runs[1][1], runs[0][1]) < 1e-14 and _relative(runs[1][2], runs[0][2]) < 1e-12


def test_concurrent_batches_from_threads(gantry3):
    native = CLASSES["gantry3"](backend="native")
    x, xd, xdd = random_motion(native, 2000, seed=45)
    expected = gantry3.inverse_dynamics(x, xd, xdd)
    results = {}

    def work(k):
        for _ in range(20):
            results[k] = native.inverse_dynamics(x, xd, xdd)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 4 and all(_relative(r, expected) < TOLERANCE for r in results.values())


def test_a_regenerated_folder_gets_its_own_module_and_an_old_one_is_refused(tmp_path):
    """The module's key holds its sources: a folder of another geometry builds another module;
    and a module compiled from other kernels is refused by its identity."""
    geometry = tmp_path / "g.toml"
    shutil.copy(DEFAULT_GEOMETRY, geometry)
    folder = tmp_path / "g"
    shutil.copytree(ROOT / "generated" / "gantry_tau", folder, ignore=shutil.ignore_patterns("__pycache__"))
    first = _native.cached_path(folder, "gantry3")[0]
    assert first == _native.cached_path(ROOT / "generated" / "gantry_tau", "gantry3")[0]  # same sources, same key
    geometry.write_bytes(geometry_file("distinct_ce").read_bytes())
    shutil.rmtree(folder)
    shutil.copytree(ROOT / "generated" / "distinct_ce", folder, ignore=shutil.ignore_patterns("__pycache__"))
    second = _native.cached_path(folder, "gantry3")[0]
    assert second != first
    machine = CLASSES["gantry3"](geometry=geometry, backend="native")
    assert machine._backend.module.identity().split()[0] == machine.manifest["geometry"]["sha256"]
    # the other geometry's kernels, compiled under the name this folder's prebuilt module has
    impostor = _native.prebuilt_path(folder, "gantry3")
    cc = _native.native_compiler()
    source = ROOT / "generated" / "gantry_tau" / "gantry3_native.c"
    include = [source.parent, _native._generated.SUPPORT_DIR, _native.python_include()]
    name = impostor.name.split(".")[0]
    _native.compile_module(source, include, impostor, name, cc, _native.native_flags(cc))
    with pytest.raises(ValueError, match=r"was not compiled from .* \(its identity names other kernels\)"):
        _native.load(folder, "gantry3")
