"""Code printers: the math of the emitted code (templates hold its structure).

Both printers print every number as a correctly rounded double literal (a geometry constant
``7/20`` becomes ``0.35``), small integer powers as products, and square roots directly, so
the Numba and C kernels evaluate the same operations in the same order.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.pycode import PythonCodePrinter

from codegen.graph import Guard

if TYPE_CHECKING:
    # to the checker the mixin is a code printer (it calls ``_print`` and the printer's
    # ``parenthesize``); at run time it is a plain mixin placed before the printer class
    from sympy.printing.codeprinter import CodePrinter as _PrinterBase
else:
    _PrinterBase = object


def float_literal(value: sp.Expr) -> str:
    """The shortest literal that rounds to the double nearest ``value``; a value that is not a
    finite double, or a nonzero one that would round to 0, is refused (generated code never holds
    an ``inf`` or ``nan`` literal, nor a constant silently lost)."""
    number = float(value)
    if not math.isfinite(number) or (number == 0.0 and value != 0):
        raise ValueError(f"a constant of the derivation is not a finite, normal double: {sp.sstr(value)[:60]}")
    text = repr(number)
    if "e" not in text and "." not in text:
        text += ".0"
    return text


class _ExactMathMixin(_PrinterBase):
    """Shared printing rules; ``_sqrt`` names the square root of the target language."""

    _sqrt = "sqrt"

    def parenthesize(self, item, level, strict=False) -> str:
        if isinstance(item, sp.Rational) and item >= 0:
            return self._print(item)  # printed as a double literal, an atom
        return super().parenthesize(item, level, strict)

    def _print_Rational(self, expr: sp.Rational) -> str:
        return float_literal(expr)

    def _print_Integer(self, expr: sp.Integer) -> str:
        return float_literal(expr)

    def _print_Float(self, expr: sp.Float) -> str:
        return float_literal(expr)

    _or = "or"

    def guard_test(self, guard: Guard, branch_free: bool = False) -> str:
        """The test a guard's node must pass, in the target language; false for NaN. (The
        templates parenthesize it: ``if not (test)``, ``if (!(test))``.) ``branch_free``: without
        a short-circuit operator, for the branch-free block loops."""
        operator, against = guard.comparison
        name = guard.node.name
        other = {"zero": "0.0", "itself": name, "bound": repr(guard.bound)}[against]
        if operator == "<>":  # ordered not-equal
            if branch_free:
                return f"({name} > {other}) | ({name} < {other})"
            return self._either(f"{name} > {other}", f"{name} < {other}")
        return f"{name} {operator} {other}"

    def _either(self, left: str, right: str) -> str:
        """``left or right`` in the target language."""
        return f"{left} {self._or} {right}"

    def _print_Half(self, expr) -> str:
        return "0.5"

    def _print_One(self, expr) -> str:
        return "1.0"

    def _print_NegativeOne(self, expr) -> str:
        return "-1.0"

    def _print_Zero(self, expr) -> str:
        return "0.0"

    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:
        base, exp = expr.as_base_exp()
        b = self.parenthesize(base, sp.printing.precedence.PRECEDENCE["Mul"] + 1)
        if exp == sp.S.Half:
            return f"{self._sqrt}({self._print(base)})"
        if exp == -sp.S.Half:
            return f"(1.0/{self._sqrt}({self._print(base)}))"
        if exp.is_Integer and 1 <= abs(int(exp)) <= 4:
            product = "*".join([b] * abs(int(exp)))
            return f"({product})" if exp > 0 else f"(1.0/({product}))"
        raise ValueError(f"power {expr} has no exact printing rule")


def _root_arguments(printer, expr) -> tuple[int, str, str, str]:
    """(degree, coefficients, Descartes coefficients, the scalar arguments) of a RootInInterval."""
    lo, hi, guess, candidate, step, n = expr.args[:6]
    n = int(n)
    coefficients = ", ".join(printer._print(a) for a in expr.args[6 : 7 + n])
    descartes = ", ".join(printer._print(a) for a in expr.args[7 + n :])
    scalars = ", ".join(printer._print(a) for a in (lo, hi, guess, candidate, step))
    return n, coefficients, descartes, scalars


class NumbaPrinter(_ExactMathMixin, PythonCodePrinter):
    """Python for ``numba.njit``: ``math`` functions, double literals."""

    _sqrt = "math.sqrt"

    def _print_RootInInterval(self, expr) -> str:
        n, coefficients, descartes, scalars = _root_arguments(self, expr)
        return f"root_in_interval(({coefficients}), ({descartes}), {scalars})"

    def __init__(self) -> None:
        super().__init__({"fully_qualified_modules": True, "standard": "python3"})


class NumbaBlockPrinter(NumbaPrinter):
    """As ``NumbaPrinter``, for the statements a Numba block loop evaluates vectorized where
    ``math`` would keep it scalar: cos and sin of a symbol as ``vector_cos`` and ``vector_sin``
    (``gtau_runtime/support/solvers.py``, bound into the module: polynomials without branches,
    to 1 ulp of ``math``'s for arguments up to ``solvers.VECTOR_TRIG_BOUND``, beyond which the
    block computes them with ``math``). Of any other argument, as ``NumbaPrinter``."""

    vector_functions = {"cos": "vector_cos", "sin": "vector_sin"}
    """The functions printed as a vectorizable routine, by name."""

    def _print_cos(self, expr) -> str:
        return self._vector_call(expr, super()._print_cos)

    def _print_sin(self, expr) -> str:
        return self._vector_call(expr, super()._print_sin)

    def _vector_call(self, expr, scalar) -> str:
        if not expr.args[0].is_Symbol:
            return scalar(expr)
        return f"{self.vector_functions[expr.func.__name__]}({self._print(expr.args[0])})"


class CPrinter(_ExactMathMixin, C99CodePrinter):
    """C99: ``<math.h>`` functions, double literals."""

    _or = "||"

    def guard_test(self, guard: Guard, branch_free: bool = False) -> str:
        """As the base printer's; branch-free, the ordered not-equal is ``fabs(a - b) > 0.0``
        (false for NaN and for a == b, exact in IEEE arithmetic): one double comparison, whose
        mask GCC's vectorizer selects with, where ``(a > b) | (a < b)`` would be an int."""
        operator, against = guard.comparison
        if branch_free and operator == "<>":
            name = guard.node.name
            difference = name if against == "zero" else f"{name} - {guard.bound!r}"
            return f"fabs({difference}) > 0.0"
        return super().guard_test(guard, branch_free)

    def _print_RootInInterval(self, expr) -> str:
        n, coefficients, descartes, scalars = _root_arguments(self, expr)
        arrays = f"(const double[]){{{coefficients}}}, (const double[]){{{descartes}}}"
        return f"gtau_root_in_interval({n}, {arrays}, {scalars})"  # in gtau_solvers.h

    def __init__(self) -> None:
        super().__init__({"math_macros": {}})
