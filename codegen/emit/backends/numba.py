"""The Numba backend: ``<machine>_numba.py``, njit kernels over the support module
``gtau_runtime/support/solvers.py``."""

from __future__ import annotations

from typing import Any

from codegen.emit.backends import NOT_FINITE_INPUT, NOT_FINITE_RESULT, Backend, block_layout
from codegen.emit.printers import NumbaPrinter


def _arguments(kernel: dict[str, Any]) -> dict[str, Any]:
    """The batch loop's call of the single-sample kernel (sample i of batched arguments) and the
    layout of the branch-free block loop (``*_block``, which probes its inputs and results for
    non-finite entries: ``checked``, the entries of every batched input; LLVM vectorizes the
    statements before a helper call that loops, its calls of cos and sin included, so the call is
    a part of its own; its rows hold each distinct result once, a constant none)."""
    checked = [
        {"source": a["name"], "entries": a["entries"]}
        for a in kernel["args"]
        if a["direction"] == "in" and a["name"] not in kernel["shared"]
    ]
    return {
        "batch_call": [n if n in kernel["shared"] else f"{n}[i]" for n in kernel["arguments"]],
        "checked": checked,
    } | block_layout(kernel, probes=True, separate_call=True, distinct_results=True)


def _statuses(_: str) -> dict[str, Any]:
    return {"not_finite_input": NOT_FINITE_INPUT, "not_finite_result": NOT_FINITE_RESULT}


BACKEND = Backend(
    name="numba",
    printer=NumbaPrinter,
    files={"{machine}_numba.py": "numba/kernels.py.jinja"},
    support=("solvers.py",),
    arguments=_arguments,
    machine_context=_statuses,
)
