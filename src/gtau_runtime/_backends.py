"""Run a generated kernel over a batch: the Numba module or the C library (via ctypes).

Both backends take the kernel's arguments in manifest order as C-contiguous float64 arrays
(batched arguments with a leading sample axis, shared ones without) and an int32 status array.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from gtau_runtime import _generated

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)
_INT_P = ctypes.POINTER(ctypes.c_int)


class NumbaBackend:
    """Batch calls into ``<machine>_numba.py`` (``prange`` over samples)."""

    name = "numba"

    def __init__(self, folder: Path, machine: str, manifest: dict) -> None:
        self.module = _generated.load_numba_module(folder, machine)

    def run(self, kernel: str, arrays: list[np.ndarray], status: np.ndarray) -> None:
        getattr(self.module, f"{kernel}_batch")(*arrays, status)

    def run_solver(self, function: str, arrays: list[np.ndarray], status: np.ndarray, warm: bool) -> None:
        """A forward-kinematics function (``forward_kinematics`` or a joint-space composite)."""
        getattr(self.module, f"{function}_batch")(*arrays, status, warm)


class CBackend:
    """Batch calls into the C library, compiled on first use (``make generate`` prebuilds it)."""

    name = "c"

    def __init__(self, folder: Path, machine: str, manifest: dict) -> None:
        self.library_path = _generated.build_c_library(folder, machine)
        self.library = ctypes.CDLL(str(self.library_path))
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
        pointers = [a.ctypes.data_as(_DOUBLE_P) for a in arrays]
        self._solvers[function](status.shape[0], *pointers, int(bool(warm)), status.ctypes.data_as(_INT_P))

    def run(self, kernel: str, arrays: list[np.ndarray], status: np.ndarray) -> None:
        pointers = [a.ctypes.data_as(_DOUBLE_P) for a in arrays]
        self._batch[kernel](status.shape[0], *pointers, status.ctypes.data_as(_INT_P))


BACKENDS = {"numba": NumbaBackend, "c": CBackend}
