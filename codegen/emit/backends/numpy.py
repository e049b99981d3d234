"""The numpy backend: ``<machine>_numpy.py``, the kernels as numpy array expressions over the
samples of a batch (nothing to compile, no Numba), the forward kinematics as the plain-Python
support module ``gtau_runtime/support/solvers.py``."""

from __future__ import annotations

from typing import Any

from sympy.printing.numpy import NumPyPrinter as _SympyNumPyPrinter

from codegen.emit.backends import Backend
from codegen.emit.printers import _ExactMathMixin, _root_arguments


class NumPyPrinter(_ExactMathMixin, _SympyNumPyPrinter):
    """Python over arrays: ``np`` ufuncs (``np.sqrt``, ``np.sin``, ``np.arctan2``), double
    literals, and guards as elementwise tests (``|``, each comparison parenthesized)."""

    _sqrt = "np.sqrt"

    def __init__(self) -> None:
        super().__init__({"fully_qualified_modules": True})

    def _module_format(self, fqn: str, register: bool = True) -> str:
        if fqn.startswith("numpy."):
            fqn = "np." + fqn[len("numpy.") :]
        return super()._module_format(fqn, register)

    def _either(self, left: str, right: str) -> str:
        """Elementwise or of two comparisons (a guard's test is an array of booleans)."""
        return f"({left}) | ({right})"

    def _print_RootInInterval(self, expr) -> str:
        """The rY root of every sample still ok (``status`` of the batch 0), NaN for the others:
        ``solvers.root_in_interval`` per sample (``_roots`` of the generated module)."""
        _, coefficients, descartes, scalars = _root_arguments(self, expr)
        return f"_roots(status, ({coefficients},), ({descartes},), {scalars})"


def _arguments(kernel: dict[str, Any]) -> dict[str, Any]:
    """The single-sample kernel's call of the batch: batched arguments as a batch of one
    (``a[None]``, a view), shared ones as they are."""
    return {"single_call": [n if n in kernel["shared"] else f"{n}[None]" for n in kernel["arguments"]]}


BACKEND = Backend(
    name="numpy",
    printer=NumPyPrinter,
    files={"{machine}_numpy.py": "numpy/kernels.py.jinja"},
    support=("solvers.py",),
    arguments=_arguments,
)
