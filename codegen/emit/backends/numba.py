"""The Numba backend: ``<machine>_numba.py``, njit kernels over the support module
``gtau_runtime/support/solvers.py``."""

from __future__ import annotations

from typing import Any

from codegen.emit.backends import Backend, FunctionsPart, block_layout
from codegen.emit.printers import NumbaBlockPrinter, NumbaPrinter

FUNCTIONS_PART = FunctionsPart(frozenset(NumbaBlockPrinter.vector_functions), vectorized=True)
"""The functions a block loop evaluates by routines of its own that LLVM vectorizes
(``NumbaBlockPrinter``: ``solvers.vector_cos`` and ``solvers.vector_sin``), where Numba would call
libm's once per sample: of the 5-DOF inputs rX and rZ, about a tenth of the inverse dynamics block
(measured: ``bench/bench.py simd``)."""


def _arguments(kernel: dict[str, Any]) -> dict[str, Any]:
    """The batch loop's call of the single-sample kernel (sample i of batched arguments) and the
    layout of the branch-free block loop (``*_block``, which probes its inputs and results for
    non-finite entries: ``checked``, the entries of every batched input; LLVM vectorizes the
    statements before a helper call that loops, so the call is a part of its own, and the calls of
    ``FUNCTIONS_PART`` on the inputs are one more, vectorized by the block's own routines; its
    rows hold each distinct result once, a constant none)."""
    checked = [
        {"source": a["name"], "entries": a["entries"]}
        for a in kernel["args"]
        if a["direction"] == "in" and a["name"] not in kernel["shared"]
    ]
    return {
        "batch_call": [n if n in kernel["shared"] else f"{n}[i]" for n in kernel["arguments"]],
        "checked": checked,
    } | block_layout(kernel, probes=True, separate_call=True, distinct_results=True, functions_part=FUNCTIONS_PART)


BACKEND = Backend(
    name="numba",
    printer=NumbaPrinter,
    block_printer=NumbaBlockPrinter,
    files={"{machine}_numba.py": "numba/kernels.py.jinja"},
    support=("solvers.py",),
    arguments=_arguments,
)
