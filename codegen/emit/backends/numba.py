"""The Numba backend: ``<machine>_numba.py``, njit kernels over the support module
``gtau_runtime/support/solvers.py``."""

from __future__ import annotations

from typing import Any

from codegen.emit.backends import Backend, block_layout
from codegen.emit.printers import NumbaPrinter


def _arguments(kernel: dict[str, Any]) -> dict[str, Any]:
    """The batch loop's call of the single-sample kernel (sample i of batched arguments) and the
    layout of the branch-free block loop (``*_block``)."""
    return {"batch_call": [n if n in kernel["shared"] else f"{n}[i]" for n in kernel["arguments"]]} | block_layout(
        kernel
    )


BACKEND = Backend(
    name="numba",
    printer=NumbaPrinter,
    files={"{machine}_numba.py": "numba/kernels.py.jinja"},
    support=("solvers.py",),
    arguments=_arguments,
)
