"""The C backend: ``<machine>.h`` and ``<machine>.c`` (C99), over the support header
``gtau_runtime/support/gtau_solvers.h``."""

from __future__ import annotations

from typing import Any

from codegen.emit.backends import Backend, FunctionsPart, block_layout, called_functions
from codegen.emit.printers import CPrinter


def _arguments(kernel: dict[str, Any]) -> dict[str, Any]:
    """Parameters as restrict-qualified pointers (inputs const), the batch loop's call (the
    pointer to sample i of batched arguments), the arguments' sizes, whether a block writes its
    outputs in place (``direct_outputs``) and the block loop's layout."""
    sizes = {a["name"]: a["size"] for a in kernel["args"]}
    return {
        "c_parameters": [
            f"{'const ' if a['direction'] == 'in' else ''}double *GTAU_RESTRICT {a['name']}" for a in kernel["args"]
        ],
        "c_batch_call": [n if n in kernel["shared"] else f"{n} + {sizes[n]} * i" for n in kernel["arguments"]],
        "sizes": sizes,
        "direct_outputs": len(kernel["stores"]) >= DIRECT_OUTPUT_ENTRIES,
    } | block_layout(kernel, vectorizable=_vectorizable(kernel), separate_call=True, functions_part=FUNCTIONS_PART)


DIRECT_OUTPUT_ENTRIES = 16
"""A C block whose outputs have at least this many entries per sample writes them in place from its
vectorized loop (strided stores), not to rows copied out after it. Measured (4096 samples, one
thread, GCC 12, against the copy out of rows, same program interleaved): the regressor 1.1x
faster on either machine (66 and 120 entries), the 5-DOF mass matrix (25) 1.04x; the 3-DOF
inverse and forward dynamics (3 entries) 1.05x slower, its mass matrix (9) the same."""


VECTOR_FUNCTIONS = frozenset({"sqrt", "fabs"})
"""The <math.h> functions GCC and Clang vectorize at -O2 without a vector math library: the block
loop runs the calls of any other (the 5-DOF head's cos and sin of the input angles) per sample,
in a part of their own, and vectorizes the statements around them."""

FUNCTIONS_PART = FunctionsPart(VECTOR_FUNCTIONS, vectorized=False)
"""A block's part of its own for the head's calls outside ``VECTOR_FUNCTIONS`` on the inputs (the
5-DOF cos and sin of rX and rZ): per sample."""


def _vectorizable(kernel: dict[str, Any]) -> bool:
    """Whether the statements a block loop vectorizes (those after a per-sample helper) call only
    ``VECTOR_FUNCTIONS``: a call to any other (sin, atan2, ...) keeps the loop scalar, and the
    block's copies would then only add (the inverse kinematics' passive angles)."""
    start = kernel["split"] or 0
    codes = [st.get("code", "") for st in kernel["statements"][start:]] + [st["code"] for st in kernel["stores"]]
    return all(called_functions(str(code)) <= VECTOR_FUNCTIONS for code in codes)


def _machine_context(machine: str) -> dict[str, Any]:
    return {"header_file": f"{machine}.h", "guard_macro": f"GTAU_{machine.upper()}_H"}


BACKEND = Backend(
    name="c",
    printer=CPrinter,
    files={"{machine}.h": "c/header.h.jinja", "{machine}.c": "c/source.c.jinja"},
    support=("gtau_solvers.h",),
    arguments=_arguments,
    machine_context=_machine_context,
)
