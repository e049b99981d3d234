"""The C backend: ``<machine>.h`` and ``<machine>.c`` (C99), over the support header
``gtau_runtime/support/gtau_solvers.h``."""

from __future__ import annotations

from typing import Any

from codegen.emit.backends import Backend
from codegen.emit.printers import CPrinter


def _arguments(kernel: dict[str, Any]) -> dict[str, Any]:
    """Parameters as restrict-qualified pointers (inputs const), and the batch loop's call: the
    pointer to sample i of batched arguments."""
    sizes = {a["name"]: a["size"] for a in kernel["args"]}
    return {
        "c_parameters": [
            f"{'const ' if a['direction'] == 'in' else ''}double *GTAU_RESTRICT {a['name']}" for a in kernel["args"]
        ],
        "c_batch_call": [n if n in kernel["shared"] else f"{n} + {sizes[n]} * i" for n in kernel["arguments"]],
    }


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
