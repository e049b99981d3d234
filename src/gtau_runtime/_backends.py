"""Run a generated kernel over a batch: the Numba module, the C library (via ctypes) or the
numpy module.

All backends take the kernel's arguments in manifest order as C-contiguous float64 arrays
(batched arguments with a leading sample axis, shared ones without) and an int32 status array.
"""

from __future__ import annotations

import ctypes
import threading
from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np

from gtau_runtime import _generated

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)
_INT_P = ctypes.POINTER(ctypes.c_int)


PARALLEL_MIN_SAMPLES = 64
"""Batches of fewer samples run a kernel's ``<kernel>_serial`` loop in the calling thread, larger
ones its ``<kernel>_batch`` over Numba's thread pool (the same kernel per sample: the same
bits). Measured with ``bench/bench.py``'s ``bench_threshold`` (alone: ``python bench/bench.py
latency``): both loops, interleaved, 21 calls each, for the inverse kinematics and dynamics,
Jacobians, mass matrix and forward dynamics of both machines at N = 1, 4, 16, ..., 65536,
default (2) threads, on the shared 2-core machine. From N = 64 on the pool was faster for every
kernel (3-DOF inverse dynamics: 8.5 against 14.8 µs serial); from N = 16 for most of them but
by at most 1.5x (3-DOF inverse dynamics 4.4 against 4.8 µs), and the 3-DOF mass matrix was
still faster serial there (4.0 against 5.3 µs). 64 is where the pool wins for all kernels; below
it the serial loop costs at most a few µs, and it never waits for the pool, which on a loaded
machine may take ~8 ms to wake for a call of any size."""


THREAD_SAFE_LAYERS = ("omp", "tbb")
"""Numba's threading layers that take parallel calls from several threads at once. Its fallback,
``workqueue`` (where neither an OpenMP nor a TBB runtime loads), does not: two threads entering
a parallel region together abort the process (SIGABRT)."""
_PARALLEL_LOCK = threading.Lock()
_layer_thread_safe: bool | None = None
"""Whether the threading layer Numba picked is in ``THREAD_SAFE_LAYERS``; None until the first
parallel call, which picks it."""


def run_parallel(function, *arguments) -> None:
    """Call a parallel (``prange``) Numba kernel: directly under a thread-safe threading layer,
    else one call at a time across threads (a lock around the parallel region), so that
    concurrent batch calls from several threads never abort the process. Each call still uses
    every thread of the pool."""
    global _layer_thread_safe
    if _layer_thread_safe:
        function(*arguments)
        return
    with _PARALLEL_LOCK:
        function(*arguments)
        if _layer_thread_safe is None:
            import numba

            _layer_thread_safe = numba.threading_layer() in THREAD_SAFE_LAYERS


class Backend(ABC):
    """What the machines call: a backend loads the kernels of ``machine`` in ``folder`` (its
    ``manifest`` entry describes them) and runs them over batches."""

    name: str
    checks_finite: frozenset[str] = frozenset()
    """Kernels whose batches flag a sample's non-finite inputs and results in its status (every
    kernel, in every backend): where every status is 0, the batch's inputs and results need no scan."""
    not_finite_result: int | None = None
    """The status of such a sample whose inputs are finite and a result is not."""

    def __init__(self, folder: Path, machine: str, manifest: dict) -> None:
        self.checks_finite = frozenset(manifest["kernels"])
        self.not_finite_result = int(manifest["not_finite"]["result"])

    @abstractmethod
    def run(self, kernel: str, arrays: list[np.ndarray], status: np.ndarray) -> None:
        """Batch kernel ``kernel`` over ``arrays`` (inputs, then outputs, in manifest order)."""

    @abstractmethod
    def run_solver(self, function: str, arrays: list[np.ndarray], status: np.ndarray, warm: bool) -> None:
        """Forward-kinematics function ``function`` (``forward_kinematics`` or a joint-space
        composite) over ``arrays`` (inputs, the pose, outputs), warm-started when ``warm``."""


class NumbaBackend(Backend):
    """Batch calls into ``<machine>_numba.py``: ``prange`` over samples from
    ``PARALLEL_MIN_SAMPLES`` on, a plain loop in the calling thread below (one sample included)."""

    name = "numba"

    def __init__(self, folder: Path, machine: str, manifest: dict) -> None:
        super().__init__(folder, machine, manifest)
        self.module = _generated.load_numba_module(folder, machine)
        self.fk_chunk = int(manifest["forward_kinematics"]["chunk"])

    def batch_function(self, kernel: str, n: int):
        """The loop that runs ``kernel`` over ``n`` samples: ``<kernel>_serial`` (the calling
        thread) below ``PARALLEL_MIN_SAMPLES``, else ``<kernel>_batch`` (the thread pool)."""
        return getattr(self.module, f"{kernel}_serial" if n < PARALLEL_MIN_SAMPLES else f"{kernel}_batch")

    def run(self, kernel: str, arrays: list[np.ndarray], status: np.ndarray) -> None:
        function = self.batch_function(kernel, status.shape[0])
        if status.shape[0] < PARALLEL_MIN_SAMPLES:
            function(*arrays, status)
        else:
            run_parallel(function, *arrays, status)

    def run_solver(self, function: str, arrays: list[np.ndarray], status: np.ndarray, warm: bool) -> None:
        """A forward-kinematics function (``forward_kinematics`` or a joint-space composite):
        up to one chunk (``FK_CHUNK`` samples, the unit the batch parallelizes) in the calling
        thread, more over the thread pool."""
        if status.shape[0] <= self.fk_chunk:
            getattr(self.module, f"{function}_serial")(*arrays, status, warm)
        else:
            run_parallel(getattr(self.module, f"{function}_batch"), *arrays, status, warm)


class CBackend(Backend):
    """Batch calls into the C library, compiled on first use (``make generate`` prebuilds it)."""

    name = "c"

    def __init__(self, folder: Path, machine: str, manifest: dict) -> None:
        super().__init__(folder, machine, manifest)
        self.library_path = _generated.build_c_library(folder, machine)
        self.library = _generated.load_c_library(folder, machine, self.library_path)
        self._batch = {}
        for kernel, spec in manifest["kernels"].items():
            n_args = len(spec["inputs"]) + len(spec["outputs"])
            function = getattr(self.library, f"{machine}_{kernel}_batch")
            function.restype = ctypes.c_size_t
            function.argtypes = [ctypes.c_size_t] + [_DOUBLE_P] * n_args + [_INT_P]
            self._batch[kernel] = function
        fk = manifest["forward_kinematics"]
        solvers = {"forward_kinematics": 2 + len(fk["outputs"])}  # q, pose, outputs
        for composite, entry in fk["composites"].items():
            outputs = manifest["kernels"][entry["kernel"]]["outputs"]
            solvers[composite] = 3 + len(entry["extra"]) + 1 + len(outputs)  # q, qd, qdd, extra, pose, outputs
        self._solvers = {}
        for name, n_args in solvers.items():
            function = getattr(self.library, f"{machine}_{name}_batch")
            function.restype = ctypes.c_size_t
            function.argtypes = [ctypes.c_size_t] + [_DOUBLE_P] * n_args + [ctypes.c_int, _INT_P]
            self._solvers[name] = function

    def run_solver(self, function: str, arrays: list[np.ndarray], status: np.ndarray, warm: bool) -> None:
        """A forward-kinematics function in the calling thread: chunks of ``FK_CHUNK`` samples in
        order, joined as the Numba batch joins its parallel ones (``gtau_fk_batch`` in
        ``gtau_solvers.h``), so that both backends give the same results."""
        pointers = [a.ctypes.data_as(_DOUBLE_P) for a in arrays]
        self._solvers[function](status.shape[0], *pointers, int(bool(warm)), status.ctypes.data_as(_INT_P))

    def run(self, kernel: str, arrays: list[np.ndarray], status: np.ndarray) -> None:
        pointers = [a.ctypes.data_as(_DOUBLE_P) for a in arrays]
        self._batch[kernel](status.shape[0], *pointers, status.ctypes.data_as(_INT_P))


class NumpyBackend(Backend):
    """Batch calls into ``<machine>_numpy.py``: numpy array expressions over the samples (no
    Numba, nothing to compile), in the calling thread; the rY root and the forward kinematics
    run as plain Python, sample by sample (slow: for checks and machines without Numba)."""

    name = "numpy"

    def __init__(self, folder: Path, machine: str, manifest: dict) -> None:
        super().__init__(folder, machine, manifest)
        self.module = _generated.load_numpy_module(folder, machine)

    def run(self, kernel: str, arrays: list[np.ndarray], status: np.ndarray) -> None:
        getattr(self.module, f"{kernel}_batch")(*arrays, status)

    def run_solver(self, function: str, arrays: list[np.ndarray], status: np.ndarray, warm: bool) -> None:
        getattr(self.module, f"{function}_batch")(*arrays, status, warm)


class NativeBackend(Backend):
    """Batch calls into the machine's native module (``gtau_runtime._native``: the C kernels
    compiled once per geometry into a CPython extension module), in the calling thread with the
    GIL released, so that several threads run their batches at once; no Numba."""

    name = "native"

    def __init__(self, folder: Path, machine: str, manifest: dict) -> None:
        super().__init__(folder, machine, manifest)
        from gtau_runtime import _native

        self.module = _native.load(folder, machine)
        self._kernels = {name: k for k, name in enumerate(self.module.kernels())}
        self._solvers = {name: k for k, name in enumerate(self.module.solvers())}
        missing = sorted(set(manifest["kernels"]) - set(self._kernels))
        if missing:
            raise ValueError(f"kernels: the native module of {folder} lacks {', '.join(missing)}")

    def run(self, kernel: str, arrays: list[np.ndarray], status: np.ndarray) -> None:
        self.module.batch(self._kernels[kernel], status.shape[0], *arrays, status)

    def run_solver(self, function: str, arrays: list[np.ndarray], status: np.ndarray, warm: bool) -> None:
        """A forward-kinematics function in the calling thread, in chunks joined as the Numba
        batch joins its parallel ones (``gtau_fk_batch`` in ``gtau_solvers.h``): the C library's."""
        self.module.solve(self._solvers[function], status.shape[0], *arrays, bool(warm), status)

    def single(self, kernel: str):
        """``kernel``'s checked single-sample call: ``(arrays...) -> status`` (inputs, outputs)."""
        call, index = self.module.call, self._kernels[kernel]
        return lambda *arrays: call(index, *arrays)


BACKENDS: dict[str, type[Backend]] = {
    "numba": NumbaBackend,
    "c": CBackend,
    "numpy": NumpyBackend,
    "native": NativeBackend,
}
