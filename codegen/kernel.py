"""Kernel specifications: what a generated function takes and returns, as graph expressions."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import sympy as sp

if TYPE_CHECKING:
    from codegen.graph import Graph


@dataclass(frozen=True)
class Argument:
    """One array argument of a kernel (single-sample shape; a batch adds a leading axis).

    ``entries`` are the leaf symbols (inputs) or expressions (outputs), row-major.
    """

    name: str
    shape: tuple[int, ...]
    entries: tuple[sp.Expr, ...]
    doc: str

    @property
    def size(self) -> int:
        return int(np.prod(self.shape)) if self.shape else 1

    @staticmethod
    def of(name: str, values, shape: tuple[int, ...], doc: str) -> Argument:
        """An argument from a matrix or (nested) sequence of expressions, flattened row-major."""
        flat = list(values) if isinstance(values, sp.MatrixBase) else list(np.ravel(np.array(values, dtype=object)))
        if len(flat) != (int(np.prod(shape)) if shape else 1):
            raise ValueError(f"argument {name}: {len(flat)} entries do not fill shape {shape}")
        return Argument(name, tuple(shape), tuple(sp.sympify(e) for e in flat), doc)


@dataclass(frozen=True)
class KernelSpec:
    """A generated function: ``outputs = f(inputs)``, one sample at a time or in batches."""

    name: str
    doc: str
    inputs: tuple[Argument, ...]
    outputs: tuple[Argument, ...]
    batch_shared: tuple[str, ...] = ()
    """Inputs shared by all samples of a batch call (the inertial parameters)."""
    graph: Graph | None = field(default=None, compare=False)
    """The graph the outputs live in, when not the machine model's."""
