"""The Numba backend: ``<machine>_numba.py``, njit kernels over the support module
``gtau_runtime/support/solvers.py``."""

from __future__ import annotations

import math
from typing import Any

from codegen.emit.backends import Backend
from codegen.emit.printers import NumbaPrinter

BLOCK_DOUBLES = 8192
"""A branch-free block's rows of inputs, outputs and statuses hold about this many doubles (64
KiB: in the L2 cache; a larger block only adds misses, and beyond 128 KiB each block's buffers
come from mmap)."""
MIN_BLOCK, MAX_BLOCK = 16, 512
OPERATIONS_PER_OUTPUT = 8
"""A kernel is blocked when it has at least this many operations per output: one with fewer (the
Jacobians, the residual kernels) mostly moves memory, and a block's copies only add to that."""
"""Samples per block: at least a few vectors, at most where the gain ends."""


def _arguments(kernel: dict[str, Any]) -> dict[str, Any]:
    """The batch loop's call of the single-sample kernel (sample i of batched arguments) and, for a
    kernel without a per-sample loop, the loads of its branch-free block loop (``*_block``)."""
    block_loads = [load for load in kernel["loads"] if load["source"] not in kernel["shared"]]
    rows = len(block_loads) + len(kernel["stores"]) + 1 + len(kernel["live"])  # + status codes, live values
    return {
        "batch_call": [n if n in kernel["shared"] else f"{n}[i]" for n in kernel["arguments"]],
        "blocked": len(kernel["stores"]) * OPERATIONS_PER_OUTPUT <= kernel["operations"],
        "block_loads": block_loads,
        "shared_loads": [load for load in kernel["loads"] if load["source"] in kernel["shared"]],
        "block": max(MIN_BLOCK, min(MAX_BLOCK, 2 ** int(math.log2(BLOCK_DOUBLES / rows)))),
        "block_name": f"{kernel['name'].upper()}_BLOCK",
    }


BACKEND = Backend(
    name="numba",
    printer=NumbaPrinter,
    files={"{machine}_numba.py": "numba/kernels.py.jinja"},
    support=("solvers.py",),
    arguments=_arguments,
)
