"""The native backend: ``<machine>_native.c``, the C library's kernels as a CPython extension
module (the runtime's default path), over the support header ``gtau_runtime/support/gtau_python.h``.

The file holds no math of its own: it includes ``<machine>.c`` and describes each kernel and
solver to the glue (its arguments' sizes, which are shared, adapters to its functions), so that
the C kernels are the native module's, statement for statement. The runtime compiles it
(``gtau_runtime._native``)."""

from __future__ import annotations

from codegen.emit.backends import Backend
from codegen.emit.printers import CPrinter

BACKEND = Backend(
    name="native",
    printer=CPrinter,
    files={"{machine}_native.c": "c/native.c.jinja"},
    support=("gtau_python.h",),
    prints_math=False,
)
