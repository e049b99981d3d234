"""Branch-free blocked batch kernels (issue 18): ``<kernel>_batch`` runs blocks of samples through
one loop without branches; it must give exactly what the single-sample kernel (with its early
returns) gives per sample: the same status (the first failed check), the same results (bitwise
where LLVM keeps the operation order, else to 1e-14 of the output's largest entry) and NaN where
a sample failed, on batches that mix valid samples with unreachable, non-finite and out-of-range
ones; the Numba blocks also flag a sample that passed every check with a non-finite input or
result (``NOT_FINITE_INPUT``, ``NOT_FINITE_RESULT``)."""

from __future__ import annotations

import ctypes
import inspect
import math
import re
import subprocess
import types

import numba
import numpy as np
import pytest

import gtau_runtime as gt

BLOCKED = ("ik", "inverse_dynamics", "regressor", "mass_matrix", "coriolis_matrix", "forward_dynamics")
"""Kernels that must be blocked on both machines (every one whose work has no per-sample loop
but the 5-DOF rY root, which runs per sample ahead of the vectorized rest)."""
RELATIVE = 1e-14
FAR_ANGLE = next(a for a in 2.0**57 + 32.0 * np.arange(1000) if abs(math.atan2(math.sin(a), math.cos(a))) < 0.1)
"""An angle of about 1.4e17 rad (where doubles are 32 apart) that is a reachable platform rotation:
within 0.1 rad of a whole number of turns."""


def _inputs(machine: gt.GantryMachine, n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(*machine.workspace[a], n) for a in machine.axes])
    x[::37, 2] = 5.0  # above the reach of the links
    x[::101, 0] = np.nan
    x[::59, 0] = 40.0  # carriages far beyond the platform
    if x.shape[1] == 5:  # rX far beyond the bound of the blocks' own cos and sin (their reduction fails)
        x[::61, 3] = FAR_ANGLE
    xd, xdd = rng.normal(0.0, 0.3, x.shape), rng.normal(0.0, 2.0, x.shape)
    xdd[::83, 1] = np.inf
    xd[::97, 1] = 1e200  # finite, but its square overflows
    tau = rng.normal(0.0, 50.0, x.shape)
    return {"x": x, "xd": xd, "xdd": xdd, "theta": machine.parameter_vector(), "tau": tau, "qd": xd, "qdd": xdd}


@pytest.mark.parametrize("cls", [gt.Gantry3, gt.Gantry5], ids=["gantry3", "gantry5"])
def test_blocked_batches_equal_the_single_sample_kernel(cls) -> None:
    machine = cls()
    module = machine.numba_kernels
    n = 1500  # not a multiple of any block size: a partial last block
    values = _inputs(machine, n, seed=1)
    flagged: set[int] = set()
    for kernel in BLOCKED:
        assert hasattr(module, f"{kernel}_block"), f"{machine.machine}.{kernel} is not blocked"
        spec = machine.model["kernels"][kernel]
        inputs = [values[a["name"]] for a in spec["inputs"]]
        shared = [a["name"] in spec.get("batch_shared", ["theta"]) for a in spec["inputs"]]
        blocked = [np.full((n, *a["shape"]), -7.0) for a in spec["outputs"]]
        status = np.full(n, -1, dtype=np.int32)
        getattr(module, f"{kernel}_batch")(*inputs, *blocked, status)
        single = getattr(module, kernel)
        expected_status = np.empty(n, dtype=np.int32)
        expected = [np.full((n, *a["shape"]), np.nan) for a in spec["outputs"]]
        for i in range(n):
            args = [v if s else v[i] for v, s in zip(inputs, shared)]
            expected_status[i] = single(*args, *(e[i] for e in expected))
        probed = _probed(module, expected_status, [v for v, s in zip(inputs, shared) if not s], expected)
        np.testing.assert_array_equal(status, probed, err_msg=f"{machine.machine}.{kernel}: statuses")
        flagged |= set(status.tolist())
        status[np.isin(status, (module.NOT_FINITE_INPUT, module.NOT_FINITE_RESULT))] = 0  # results kept
        _assert_equal(f"{machine.machine}.{kernel}", spec, status, blocked, expected_status, expected)
    assert {module.NOT_FINITE_INPUT, module.NOT_FINITE_RESULT} <= flagged  # the data has both


def _probed(module, status: np.ndarray, batched: list[np.ndarray], outputs: list[np.ndarray]) -> np.ndarray:
    """The statuses a block gives where the single-sample kernel passed every check: NOT_FINITE_INPUT
    for a sample with a non-finite batched input entry, else NOT_FINITE_RESULT for a non-finite result."""

    def nonfinite(arrays: list[np.ndarray]) -> np.ndarray:
        return np.any([~np.isfinite(a.reshape(status.size, -1)).all(axis=1) for a in arrays], axis=0)

    probed, passed = status.copy(), status == 0
    probed[passed & nonfinite(batched)] = module.NOT_FINITE_INPUT
    probed[passed & ~nonfinite(batched) & nonfinite(outputs)] = module.NOT_FINITE_RESULT
    return probed


def _assert_equal(what: str, spec: dict, status, blocked, expected_status, expected) -> None:
    """A blocked batch's statuses and outputs against the single-sample kernel's."""
    np.testing.assert_array_equal(status, expected_status, err_msg=f"{what}: statuses")
    ok = expected_status == 0
    n = status.size
    assert 0.5 * n < ok.sum() < n and len(set(expected_status[~ok])) >= 2  # valid and several failures
    for got, want, arg in zip(blocked, expected, spec["outputs"]):
        assert np.isnan(got[~ok]).all(), f"{what}.{arg['name']}: failed samples not NaN"
        axes = tuple(range(1, want.ndim))
        finite = np.isfinite(want[ok]).all(axis=axes)  # an infinite input's or an overflow's results:
        assert np.array_equal(np.isfinite(got[ok]).all(axis=axes), finite)  # not finite in the same samples
        scale = np.abs(want[ok][finite]).max()  # the output's size: an entry that cancels to 0 is rounding
        error = np.abs(got[ok][finite] - want[ok][finite]) / scale
        assert error.max() <= RELATIVE, f"{what}.{arg['name']}: {error.max():.1e}"


C_BLOCKED = ("inverse_dynamics", "regressor", "mass_matrix", "coriolis_matrix", "forward_dynamics")
"""Kernels blocked in C (the inverse kinematics is not: its passive angles call atan2, which GCC
does not vectorize, see ``codegen/emit/backends/c.py``)."""


@pytest.mark.parametrize("cls", [gt.Gantry3, gt.Gantry5], ids=["gantry3", "gantry5"])
def test_c_blocked_batches_equal_the_single_sample_c_kernel(cls) -> None:
    """The same in C: ``<kernel>_batch`` (blocked, GTAU_SIMD) against ``<kernel>`` per sample."""
    machine = cls(backend="c")
    library = machine._backend.library
    source = (machine.folder / f"{machine.machine}.c").read_text(encoding="utf-8")
    n = 1500
    values = _inputs(machine, n, seed=4)
    pointer = ctypes.POINTER(ctypes.c_double)
    for kernel in C_BLOCKED:
        assert f"{machine.machine}_{kernel}_block(" in source, f"{machine.machine}.{kernel} is not blocked in C"
        spec = machine.model["kernels"][kernel]
        inputs = [np.ascontiguousarray(values[a["name"]]) for a in spec["inputs"]]
        blocked = [np.full((n, *a["shape"]), -7.0) for a in spec["outputs"]]
        status = np.full(n, -1, dtype=np.int32)
        machine._backend.run(kernel, [*inputs, *blocked], status)
        single = getattr(library, f"{machine.machine}_{kernel}")
        single.restype = ctypes.c_int
        expected_status = np.empty(n, dtype=np.int32)
        expected = [np.full((n, *a["shape"]), np.nan) for a in spec["outputs"]]
        for i in range(n):
            args = [v if a["name"] in spec["batch_shared"] else v[i] for v, a in zip(inputs, spec["inputs"])]
            expected_status[i] = single(
                *(np.ascontiguousarray(v).ctypes.data_as(pointer) for v in args),
                *(e[i].ctypes.data_as(pointer) for e in expected),
            )
        # a failed check leaves the single-sample kernel's outputs unwritten (gantry3.h)
        for e, a in zip(expected, spec["outputs"]):
            assert np.isnan(e[expected_status != 0]).all(), f"C {machine.machine}.{kernel}.{a['name']}: written"
        flags = machine.model["not_finite"]
        codes = types.SimpleNamespace(NOT_FINITE_INPUT=flags["input"], NOT_FINITE_RESULT=flags["result"])
        batched = [v for v, a in zip(inputs, spec["inputs"]) if a["name"] not in spec["batch_shared"]]
        probed = _probed(codes, expected_status, batched, expected)
        np.testing.assert_array_equal(status, probed, err_msg=f"C {machine.machine}.{kernel}: statuses")
        status[np.isin(status, (codes.NOT_FINITE_INPUT, codes.NOT_FINITE_RESULT))] = 0  # results kept
        _assert_equal(f"C {machine.machine}.{kernel}", spec, status, blocked, expected_status, expected)


@pytest.mark.parametrize("cls", [gt.Gantry3, gt.Gantry5], ids=["gantry3", "gantry5"])
def test_a_sample_gives_the_same_bits_wherever_it_sits_in_a_batch(cls) -> None:
    """Blocks are padded to whole vectors, so no sample runs in a scalar remainder loop: batches
    split anywhere (Dask chunks, a shifted start) give every sample the same bits."""
    machine = cls()
    module = machine.numba_kernels
    values = _inputs(machine, 700, seed=3)
    x, xd, xdd, theta = values["x"], values["xd"], values["xdd"], values["theta"]
    results = []
    for first in (0, 1, 5):
        tau, status = np.empty((700 - first, machine.dof)), np.empty(700 - first, dtype=np.int32)
        module.inverse_dynamics_batch(x[first:], xd[first:], xdd[first:], theta, tau, status)
        results.append(tau[5 - first :])
    for other in results[1:]:
        assert np.array_equal(results[0], other, equal_nan=True)


def _host_has_fma() -> bool:
    import llvmlite.binding as llvm

    features = llvm.get_host_cpu_features()
    return bool(features.get("avx2") and features.get("fma"))


@pytest.mark.skipif(not _host_has_fma(), reason="packed FMA needs a host with AVX2 and FMA")
def test_the_block_loop_is_vectorized() -> None:
    """LLVM vectorized the block loop: the compiled inverse dynamics holds packed FMAs (4-wide on
    ymm registers or, where LLVM takes the host's AVX-512, 8-wide on zmm). The statements it
    shares with the single-sample kernel are inlined in both (``forceinline``): neither calls them."""
    machine = gt.Gantry3()
    module = machine.numba_kernels
    values = _inputs(machine, 64, seed=2)
    outputs, status = np.empty((64, 3)), np.empty(64, dtype=np.int32)
    cached = module.inverse_dynamics_block  # cached machine code cannot be inspected: compile it anew
    block = numba.njit(nogil=True, error_model="numpy", fastmath={"contract"})(cached.py_func)
    block(values["x"], values["xd"], values["xdd"], values["theta"], outputs, status, 0, 64, False)
    assembly = block.inspect_asm(block.signatures[0])
    packed = re.findall(r"vfmadd\w*pd\s[^\n]*%[yz]mm", assembly)
    assert len(packed) >= 50, f"{len(packed)} packed FMAs in inverse_dynamics_block"
    single = numba.njit(nogil=True, error_model="numpy", fastmath={"contract"})(module.inverse_dynamics.py_func)
    single(values["x"][0], values["xd"][0], values["xdd"][0], values["theta"], outputs[0])
    for compiled in (assembly, single.inspect_asm(single.signatures[0])):  # a call loads its address
        assert not re.search(r"\$_ZN(?!08NumbaEnv)\w*inverse_dynamics_statements", compiled)


def _numba_source(module, function: str) -> str:
    """The source of a generated Numba function with those of the steps it calls (the functions of
    ``codegen.emit.lower``'s steps, named ``<stage>_<n>``), which hold its statements."""
    text = inspect.getsource(getattr(module, function).py_func)
    steps = sorted(set(re.findall(r"= (\w+_\d+)\(early", text)))
    return "\n".join([text, *(inspect.getsource(getattr(module, step).py_func) for step in steps)])


def _c_bodies(text: str, prefix: str) -> dict[str, str]:
    """The bodies of a generated C source's ``GTAU_BODY`` functions by name (after ``prefix_``), each
    with those of the steps it calls (``prefix_<stage>_<n>``)."""
    bodies = dict(re.findall(rf"\nGTAU_BODY double {prefix}_(\w+)\(.*?\n\{{\n(.*?)\n\}}\n", text, flags=re.S))
    return {
        name: "\n".join([body, *(bodies[s] for s in sorted(set(re.findall(rf"= {prefix}_(\w+_\d+)\(", body))))])
        for name, body in bodies.items()
    }


def test_only_the_rY_root_call_runs_per_sample() -> None:
    """In the 5-DOF Numba kernels the call of the rY root (the helper that loops per sample) is a
    part of its own, ``<kernel>_root``, which the block runs one sample at a time; the statements
    before it (``_head``, which LLVM vectorizes with the tail) and after it do not call it; nor do
    they call cos or sin, which ``_functions`` calls on the input angles, vectorized in the block
    (``solvers.vector_cos``, ``vector_sin``)."""
    module = gt.Gantry5().numba_kernels
    split = [name for name in module.CHECKS_FINITE if hasattr(module, f"{name}_head")]  # those that find rY
    assert {"inverse_dynamics", "regressor", "mass_matrix", "forward_dynamics"} <= set(split)
    for name in split:
        parts = {part: _numba_source(module, f"{name}_{part}") for part in ("head", "root", "tail")}
        calls = {part: text.count("root_in_interval(") for part, text in parts.items()}
        assert calls == {"head": 0, "root": 1, "tail": 0}, f"{name}: {calls}"
        assert not any(re.search(r"\b(cos|sin)\(", text) for text in parts.values()), name
        functions = _numba_source(module, f"{name}_functions")
        assert "vector_cos(" in functions and "vector_sin(" in functions, name
        block = inspect.getsource(getattr(module, f"{name}_block").py_func)
        per_sample = [line for line in block.splitlines() if "one sample at a time" in line]
        assert len(per_sample) == 1 and block.count(f"{name}_root(") == 1, name


def test_a_numba_block_keeps_each_distinct_result_in_one_row() -> None:
    """The symmetric mass matrix's block writes its d(d+1)/2 distinct entries to rows (each repeat
    copied out of its twin's row), the regressor's block none of its constant entries (they are
    written as such); ``test_blocked_batches_equal_the_single_sample_kernel`` checks the values."""
    machine = gt.Gantry3()
    module = machine.numba_kernels
    values = _inputs(machine, 256, seed=3)
    phi, status = np.empty((256, 3, 22)), np.empty(256, dtype=np.int32)
    module.regressor_batch(values["x"], values["xd"], values["xdd"], phi, status)
    nonzero = int((np.abs(phi[status == 0]).max(axis=0) > 0).sum())  # the entries not identically zero
    for name, rows in (("mass_matrix", 3 * 4 // 2), ("regressor", nonzero)):
        block = inspect.getsource(getattr(module, f"{name}_block").py_func)
        written = re.findall(r"rows\[\d+ \* size \+ j\] = result\[(\d+)\]", block)
        assert len(set(written)) == len(written) == rows, f"{name}: {len(written)} result rows, {rows} distinct"


def test_a_batch_of_large_outputs_streams_them_to_the_same_bits() -> None:
    """A block writes its outputs with non-temporal stores where ``stream`` (the batch's outputs
    take at least ``solvers.STREAM_BYTES``): the same bits and statuses as cached stores, and the
    compiled block holds non-temporal stores (``movnt``, x86) and a store fence."""
    from gtau_runtime.support import solvers

    machine = gt.Gantry3()
    module = machine.numba_kernels
    n = 64
    values = _inputs(machine, n, seed=4)
    block = numba.njit(nogil=True, error_model="numpy", fastmath={"contract"})(module.regressor_block.py_func)
    results = []
    for stream in (True, False):
        phi, status = np.full((n, 3, 22), -7.0), np.full(n, -1, dtype=np.int32)
        block(values["x"], values["xd"], values["xdd"], phi, status, 0, n, stream)
        results.append((phi, status))
    (streamed, streamed_status), (cached, cached_status) = results
    assert np.array_equal(streamed_status, cached_status) and 0 < (cached_status == 0).sum() < n
    assert np.array_equal(streamed.view(np.int64), cached.view(np.int64))  # NaN payloads included
    if solvers.X86:
        assembly = block.inspect_asm(block.signatures[0])
        assert len(re.findall(r"\bv?movnt\w*", assembly)) >= 51 and "sfence" in assembly
    phi = np.empty((solvers.STREAM_BYTES // (3 * 22 * 8) + 1, 3, 22))  # just enough to stream
    x, xd, xdd = (np.resize(values[name], (phi.shape[0], 3)) for name in ("x", "xd", "xdd"))
    status = np.empty(phi.shape[0], dtype=np.int32)
    module.regressor_serial(x, xd, xdd, phi, status)
    np.testing.assert_array_equal(status[:n], cached_status)
    assert np.array_equal(phi[:n].view(np.int64), cached.view(np.int64))


def test_gcc_vectorizes_every_c_block_loop(tmp_path) -> None:
    """With the runtime's flags the compiler vectorizes every loop of the 3-DOF C kernels marked
    ``GTAU_SIMD`` (GCC's report), those of the regressors, which write their outputs in place,
    included; without ``-fopenmp-simd`` it would vectorize none."""
    from gtau_runtime import _generated

    cc = _generated.compiler()
    flags = _generated.c_flags(cc)
    macros = subprocess.run([cc, "-dM", "-E", "-x", "c", "/dev/null"], capture_output=True, text=True).stdout
    if "-DGTAU_OPENMP_SIMD" not in flags or "__GNUC__" not in macros or "__clang__" in macros:
        pytest.skip(f"{cc} is not GCC with -fopenmp-simd (the vectorizer report read here is GCC's)")
    machine = gt.Gantry3(backend="numpy")
    source = machine.folder / "gantry3.c"
    lines = source.read_text(encoding="utf-8").splitlines()
    loops = [k + 2 for k, line in enumerate(lines) if line.strip() == "GTAU_SIMD"]  # 1-based: the for
    blocks = sum(line.startswith("static void gantry3_") and "_block(" in line for line in lines)
    assert len(loops) == blocks >= len(C_BLOCKED)  # one part each (no rY root on this machine)
    command = [cc, *(f for f in flags if f != "-shared"), "-I", str(_generated.SUPPORT_DIR), "-c", str(source)]
    done = subprocess.run(
        [*command, "-o", str(tmp_path / "g.o"), "-fopt-info-vec-optimized"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    vectorized = {int(n) for n in re.findall(r"gantry3\.c:(\d+):\d+: optimized: loop vectorized", done.stderr)}
    missed = [loop for loop in loops if not vectorized & {loop, loop + 1}]  # GCC places a loop at its
    assert not missed, f"GTAU_SIMD loops at gantry3.c:{missed} not vectorized"  # header or first statement


def test_a_c_kernel_writes_no_output_before_its_last_check() -> None:
    """The statements store each output right after the statement that computes it, but never
    ahead of a check: the single-sample kernel, which runs them with early returns, leaves its
    outputs unwritten when a check fails (gantry3.h), whichever check it is. Read off every
    statements function of both machines' C sources."""
    store = re.compile(r"^    \w+\[\d+ \* stride\] = ")
    for cls in (gt.Gantry3, gt.Gantry5):
        machine = cls(backend="numpy")
        text = (machine.folder / f"{machine.machine}.c").read_text(encoding="utf-8")
        bodies = re.findall(r"\nGTAU_BODY double (\w+)\(.*?\n\{\n(.*?)\n\}\n", text, flags=re.S)
        where_computed = 0
        for name, body in bodies:
            lines = body.splitlines()
            checks = [k for k, line in enumerate(lines) if line.strip() == "if (early && code != 0.0) return code;"]
            stores = [k for k, line in enumerate(lines) if store.match(line) and not line.lstrip().startswith("live[")]
            early = [lines[k] for k in stores if checks and k < checks[-1]]
            assert not early, f"{name}: an output stored before a check: {early[0]}"
            end = next((k for k, line in enumerate(lines) if line.strip().startswith("/* -- outputs")), len(lines))
            where_computed += sum(k < end for k in stores)
        assert where_computed > 0, machine.machine  # the stores are placed where computed


def test_the_5dof_c_blocks_call_cos_and_sin_in_a_per_sample_part_of_their_own() -> None:
    """GCC vectorizes no cos or sin without a vector math library, so a 5-DOF C block calls them
    in ``<kernel>_functions`` (on the input angles, one sample at a time), then vectorizes the
    head (the rY polynomial and its Newton start), runs the rY root per sample and vectorizes the
    tail: two loops per sample, and no other blocked statements call cos or sin."""
    machine = gt.Gantry5(backend="numpy")
    text = (machine.folder / "gantry5.c").read_text(encoding="utf-8")
    bodies = _c_bodies(text, "gantry5")
    for kernel in C_BLOCKED:
        assert re.search(r"\b(cos|sin)\(", bodies[f"{kernel}_functions"]), kernel
        for part in ("head", "root", "tail"):
            assert not re.search(r"\b(cos|sin)\(", bodies[f"{kernel}_{part}"]), f"{kernel}_{part}"
        assert "root_in_interval(" in bodies[f"{kernel}_root"], kernel
        block = text[text.index(f"static void gantry5_{kernel}_block(") :]
        block = block[: block.index("\n}\n")]
        per_sample = re.findall(r"/\* the (calls of functions|call of the helper)[^\n]*one sample at a time", block)
        assert len(per_sample) == 2 and block.count("GTAU_SIMD") == 2, kernel  # the head and the tail


@pytest.mark.parametrize("cls", [gt.Gantry3, gt.Gantry5], ids=["gantry3", "gantry5"])
def test_a_c_sample_gives_the_same_bits_wherever_it_sits_in_a_batch(cls) -> None:
    """C blocks are padded to whole vectors (and where a whole block writes its outputs in place, a
    partial one, a batch's last, writes them to its rows in the same loop): batches shifted by 1
    and 5 samples move samples between whole and partial blocks, and every sample keeps its bits
    and status."""
    machine = cls(backend="c")
    n = 700
    values = _inputs(machine, n, seed=6)
    for kernel in C_BLOCKED:
        spec = machine.model["kernels"][kernel]
        results = []
        for first in (0, 1, 5):
            names, shared = [a["name"] for a in spec["inputs"]], spec["batch_shared"]
            inputs = [np.ascontiguousarray(values[a] if a in shared else values[a][first:]) for a in names]
            outputs = [np.full((n - first, *a["shape"]), -7.0) for a in spec["outputs"]]
            status = np.full(n - first, -1, dtype=np.int32)
            machine._backend.run(kernel, [*inputs, *outputs], status)
            results.append([status[5 - first :], *(o[5 - first :].view(np.int64) for o in outputs)])
        assert 0 < (results[0][0] == 0).sum() < n - 5, kernel  # valid and failed samples
        for other in results[1:]:
            for a, b in zip(results[0], other):
                assert np.array_equal(a, b), kernel


def test_the_api_scans_nothing_when_every_status_is_zero(monkeypatch) -> None:
    """The public batch call trusts a blocked kernel's statuses (its probes): a batch whose
    statuses are all 0 is not scanned for non-finite inputs or results; when a sample fails, the
    scans run in their old order, so the error names the same argument, sample and cause."""
    machine = gt.Gantry3()
    values = _inputs(machine, 400, seed=5)
    ok = np.all([np.arange(400) % k != 0 for k in (37, 59, 83, 97, 101)], axis=0)  # the rows _inputs spoils
    x, xd, xdd = (values[k][ok] for k in ("x", "xd", "xdd"))
    expected = machine.inverse_dynamics(x, xd, xdd)
    from gtau_runtime import _checks

    scanned = []
    real = _checks.first_nonfinite_row
    monkeypatch.setattr(_checks, "first_nonfinite_row", lambda a: scanned.append(a.shape) or real(a))
    np.testing.assert_array_equal(machine.inverse_dynamics(x, xd, xdd), expected)
    machine.regressor(x, xd, xdd)
    machine.dynamics_terms(x, xd)
    assert scanned == []
    bad_xd, bad_xdd = xd.copy(), xdd.copy()
    bad_xd[7, 0] = np.nan  # an entry the 3-DOF inverse dynamics does not use
    with pytest.raises(ValueError, match=r"^xd: sample 7 is not finite"):
        machine.inverse_dynamics(x, bad_xd, xdd)
    unreachable = x.copy()
    unreachable[3, 2] = 5.0
    bad_xdd[9, 1] = np.inf
    with pytest.raises(ValueError, match=r"^xdd: sample 9 is not finite"):  # inputs first, as before
        machine.inverse_dynamics(unreachable, xd, bad_xdd)
    with pytest.raises(ValueError, match=r"^x: sample 3 = .* cannot be handled|^x: sample 3 cannot be handled"):
        machine.inverse_dynamics(unreachable, xd, xdd)
    bad_xd[7, 0], bad_xd[11, 1] = 0.0, 1e200
    with pytest.raises(ValueError, match=r"^x: sample 11: non-finite tau"):
        machine.inverse_dynamics(x, bad_xd, xdd)
    assert scanned
