"""A plain SymPy reference of a kernel: ``sympy.lambdify`` of the same derivation over numpy
arrays, node by node, without CSE, printers or templates.

Used by the tests (the generated kernels must agree with it) and by the benchmark (it is what
a user would otherwise write). No domain checks: feed it reachable poses only.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import sympy as sp

from codegen.machines import Machine


def root_in_interval(lo, hi, guess, candidate, step, n, *args) -> np.ndarray:
    """Reference for ``RootInInterval``: all roots by companion-matrix eigenvalues
    (``numpy.roots``), the largest real one in [lo, hi]; NaN where there is none (the guess and
    the Newton candidate are ignored)."""
    n = int(n)
    coefficients = np.broadcast_arrays(*[np.asarray(a, dtype=np.float64) for a in args[: n + 1]], np.asarray(lo))[:-1]
    result = np.full(coefficients[0].shape, np.nan)
    for index in np.ndindex(result.shape):
        roots = np.roots([c[index] for c in reversed(coefficients)])
        real = roots.real[np.abs(roots.imag) <= 1e-9 * (1 + np.abs(roots))]
        inside = real[(real >= lo - 1e-12) & (real <= hi + 1e-12)]
        if inside.size:
            result[index] = inside.max()
    return result


def lambdify_kernel(machine: Machine, kernel: str) -> Callable[..., dict[str, np.ndarray]]:
    """``f(**inputs) -> outputs`` for kernel ``kernel`` of ``machine``; inputs batched (N, ...)
    like the runtime's (shared inputs without the sample axis), outputs (N, ...)."""
    spec = next(k for k in machine.kernels if k.name == kernel)
    graph = spec.graph or machine.model.graph
    outputs = [e for arg in spec.outputs for e in arg.entries]
    nodes = graph.dependencies(outputs)
    leaves = [s for arg in spec.inputs for s in arg.entries]
    assignments = [(n.symbol, n.expr) for n in nodes]

    def sequential(exprs):
        return assignments, list(exprs)

    function = sp.lambdify(leaves, outputs, modules=[{"RootInInterval": root_in_interval}, "numpy"], cse=sequential)

    def evaluate(**inputs: np.ndarray) -> dict[str, np.ndarray]:
        n = next(np.shape(inputs[a.name])[0] for a in spec.inputs if a.name not in spec.batch_shared)
        columns: list[np.ndarray] = []
        for arg in spec.inputs:
            value = np.asarray(inputs[arg.name], dtype=np.float64)
            if arg.name in spec.batch_shared:
                columns.extend(np.full(n, v) for v in value.reshape(-1))
            else:
                columns.extend(value.reshape(n, -1).T)
        with np.errstate(all="ignore"):
            values = function(*columns)
        result, k = {}, 0
        for arg in spec.outputs:
            block = [np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)) for v in values[k : k + arg.size]]
            result[arg.name] = np.stack(block, axis=1).reshape((n, *arg.shape))
            k += arg.size
        return result

    return evaluate
