"""Branch-free blocked batch kernels (issue 18): ``<kernel>_batch`` runs blocks of samples through
one loop without branches; it must give exactly what the single-sample kernel (with its early
returns) gives per sample: the same status (the first failed check), the same results (bitwise
where LLVM keeps the operation order, else to 1e-14 of the output's largest entry) and NaN where
a sample failed, on batches that mix valid samples with unreachable, non-finite and out-of-range
ones."""

from __future__ import annotations

import re

import numba
import numpy as np
import pytest

import gtau_runtime as gt

BLOCKED = ("ik", "inverse_dynamics", "regressor", "mass_matrix", "coriolis_matrix", "forward_dynamics")
"""Kernels that must be blocked on both machines (every one whose work has no per-sample loop
but the 5-DOF rY root, which runs per sample ahead of the vectorized rest)."""
RELATIVE = 1e-14


def _inputs(machine: gt.GantryMachine, n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(*machine.workspace[a], n) for a in machine.axes])
    x[::37, 2] = 5.0  # above the reach of the links
    x[::101, 0] = np.nan
    x[::59, 0] = 40.0  # carriages far beyond the platform
    xd, xdd = rng.normal(0.0, 0.3, x.shape), rng.normal(0.0, 2.0, x.shape)
    xdd[::83, 1] = np.inf
    tau = rng.normal(0.0, 50.0, x.shape)
    return {"x": x, "xd": xd, "xdd": xdd, "theta": machine.parameter_vector(), "tau": tau, "qd": xd, "qdd": xdd}


@pytest.mark.parametrize("cls", [gt.Gantry3, gt.Gantry5], ids=["gantry3", "gantry5"])
def test_blocked_batches_equal_the_single_sample_kernel(cls) -> None:
    machine = cls()
    module = machine.numba_kernels
    n = 1500  # not a multiple of any block size: a partial last block
    values = _inputs(machine, n, seed=1)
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
        np.testing.assert_array_equal(status, expected_status, err_msg=f"{machine.machine}.{kernel}: statuses")
        ok = expected_status == 0
        assert 0.5 * n < ok.sum() < n and len(set(expected_status[~ok])) >= 2  # valid and several failures
        for got, want, arg in zip(blocked, expected, spec["outputs"]):
            assert np.isnan(got[~ok]).all(), f"{machine.machine}.{kernel}.{arg['name']}: failed samples not NaN"
            finite = np.isfinite(want[ok]).all(axis=tuple(range(1, want.ndim)))  # an infinite input's
            assert np.array_equal(got[ok][~finite], want[ok][~finite], equal_nan=True)  # inf passes through alike
            scale = np.abs(want[ok][finite]).max()  # the output's size: an entry that cancels to 0 is rounding
            error = np.abs(got[ok][finite] - want[ok][finite]) / scale
            assert error.max() <= RELATIVE, f"{machine.machine}.{kernel}.{arg['name']}: {error.max():.1e}"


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
    """LLVM vectorized the block loop: the compiled inverse dynamics holds packed (ymm) FMAs."""
    machine = gt.Gantry3()
    module = machine.numba_kernels
    values = _inputs(machine, 64, seed=2)
    outputs, status = np.empty((64, 3)), np.empty(64, dtype=np.int32)
    cached = module.inverse_dynamics_block  # cached machine code cannot be inspected: compile it anew
    block = numba.njit(nogil=True, error_model="numpy", fastmath={"contract"})(cached.py_func)
    block(values["x"], values["xd"], values["xdd"], values["theta"], outputs, status, 0, 64)
    assembly = block.inspect_asm(block.signatures[0])
    packed = re.findall(r"vfmadd\w*pd\s[^\n]*%ymm", assembly)
    assert len(packed) >= 50, f"{len(packed)} packed FMAs in inverse_dynamics_block"
