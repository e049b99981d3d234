"""Small dense linear solves as graph nodes: LU factorization without pivoting, unrolled.

Used for ``Jq^T·Gamma = F`` (``Jq = dq/dx``). The rows are ordered so that the first pivot is
structural (``dq_i/dX = 1`` for every base actuator); every pivot is guarded, so a pose where
one vanishes stops the kernel with a singular-pose status instead of dividing by zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen.graph import Graph


@dataclass
class LUFactors:
    """``A = L·U`` with unit lower ``L``; entries are graph nodes (or numbers)."""

    lower: list[list[sp.Expr]]
    upper: list[list[sp.Expr]]

    @property
    def n(self) -> int:
        return len(self.upper)


def lu_factor(graph: Graph, name: str, matrix: sp.Matrix, message: str) -> LUFactors:
    """Doolittle factorization of ``matrix``; each pivot guarded by ``message``."""
    n = matrix.shape[0]
    lower = [[sp.S.One if i == j else sp.S.Zero for j in range(n)] for i in range(n)]
    upper = [[sp.S.Zero] * n for _ in range(n)]
    for k in range(n):
        for j in range(k, n):
            value = matrix[k, j] - sum((lower[k][p] * upper[p][j] for p in range(k)), sp.S.Zero)
            guard = ("nonzero", message) if j == k else None
            upper[k][j] = graph.define(f"{name}_U_{k}_{j}", value, guard=guard)
        for i in range(k + 1, n):
            value = matrix[i, k] - sum((lower[i][p] * upper[p][k] for p in range(k)), sp.S.Zero)
            lower[i][k] = graph.define(f"{name}_L_{i}_{k}", value / upper[k][k])
    return LUFactors(lower, upper)


def lu_solve(graph: Graph, factors: LUFactors, rhs: sp.Matrix, name: str) -> sp.Matrix:
    """``x`` with ``L·U·x = rhs`` by forward and back substitution (nodes ``name_i``)."""
    n = factors.n
    y: list[sp.Expr] = []
    for i in range(n):
        y.append(
            graph.define(f"{name}_fwd_{i}", rhs[i] - sum((factors.lower[i][p] * y[p] for p in range(i)), sp.S.Zero))
        )
    x = [sp.S.Zero] * n
    for i in reversed(range(n)):
        value = y[i] - sum((factors.upper[i][p] * x[p] for p in range(i + 1, n)), sp.S.Zero)
        x[i] = graph.define(f"{name}_{i}", value / factors.upper[i][i])
    return sp.Matrix(x)
