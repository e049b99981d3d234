"""The staged expression graph every derivation stage writes into.

A derivation never builds one monolithic expression. Each intermediate quantity (a platform
point, a link's unit vector, a rate, a link force, ...) becomes a *node*: a named symbol with a
small defining expression in terms of earlier nodes and of *leaves* (kernel inputs: the pose,
its rates, the inertial parameters). Nodes carry the name of the derivation *stage* that made
them, so the emitted code reads stage by stage.

Derivatives are taken on the graph, not on expanded expressions: the directional derivative
of a node along a ``Tangent`` is the chain rule over its defining expression (forward mode),
memoised as a new node. The time derivative is the tangent ``x -> xd -> xdd``; a partial
derivative is a unit tangent; a regressor column is the tangent of one inertial parameter.
A node may carry its own derivative rule where algebra beats differentiating its value
expression (an angle whose rate follows from its unit vector, a closed-form cosine whose rate
goes through the angle).

Identical expressions are defined once (hash-consing), and a new expression that contains the
defining expression of an existing node refers to that node instead: the derivative of
``sqrt(a)`` reuses the node holding ``sqrt(a)``.

Everything is ordered by creation, never by hashing, so the graph and the code emitted from
it do not depend on ``PYTHONHASHSEED``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import sympy as sp

StageListener = Callable[[str, str, float | None], None]
"""Called with ("start", stage, None) and ("end", stage, seconds) around every derivation stage."""
_STAGE_LISTENERS: list[StageListener] = []


@contextmanager
def stage_listener(listener: StageListener) -> Iterator[None]:
    """Within the ``with`` block, ``listener`` hears every graph's stages start and end (for a
    live progress display; it never changes what is derived)."""
    _STAGE_LISTENERS.append(listener)
    try:
        yield
    finally:
        _STAGE_LISTENERS.remove(listener)


DerivativeRule = Callable[[Callable[[sp.Expr], sp.Expr], "Tangent"], sp.Expr]
"""A custom derivative: called with the tangent's derivative operator and the tangent itself,
returns the node's derivative along it."""

GUARD_CONDITIONS: dict[str, tuple[str, str]] = {
    "nonnegative": (">=", "zero"),
    "positive": (">", "zero"),
    "negative": ("<", "zero"),
    "nonpositive": ("<=", "zero"),
    "nonzero": ("<>", "zero"),
    "found": ("==", "itself"),
    "at_most": ("<=", "bound"),
}
"""Condition -> the comparison that must hold, as data: (operator, what the node is compared
with: ``zero``, ``itself`` (false only for NaN: ``found``) or the guard's ``bound``). ``<>``
is "less or greater", the ordered not-equal: false for NaN, as every other condition (``!=``
would let a NaN through). A printer renders it in its language (``codegen.emit.printers``)."""
SAFE_VALUES: dict[str, float | None] = {
    "nonnegative": 1.0,
    "positive": 1.0,
    "negative": -1.0,
    "nonpositive": -1.0,
    "nonzero": 1.0,
    "found": 0.0,
    "at_most": None,
}
"""Condition -> a value that passes it (None: the guard's bound): where a branch-free batch kernel
finds a check failed, it records the status and goes on with this value instead of the node, so
the rest of the sample's arithmetic stays finite (its outputs are discarded)."""
CONSTANT_CHECKS: dict[str, Callable[..., bool]] = {
    "nonnegative": lambda v: v >= 0.0,
    "positive": lambda v: v > 0.0,
    "negative": lambda v: v < 0.0,
    "nonpositive": lambda v: v <= 0.0,
    "nonzero": lambda v: v != 0.0,
    "found": lambda v: v == v,
    "at_most": lambda v, bound: v <= bound,
}
"""The same conditions, checked at derivation time on a node that is a constant."""


@dataclass(frozen=True)
class Guard:
    """A domain check on a node: the kernel stops with ``code`` when ``node <condition>`` fails
    (a NaN fails every condition)."""

    code: int
    node: sp.Symbol
    condition: str
    message: str
    bound: float | None = None
    """The threshold of a bounded condition (``at_most``), a finite double."""

    @property
    def comparison(self) -> tuple[str, str]:
        """(operator, ``zero`` | ``itself`` | ``bound``): see ``GUARD_CONDITIONS``."""
        return GUARD_CONDITIONS[self.condition]

    @property
    def safe_value(self) -> float:
        """A value that passes the check (``SAFE_VALUES``)."""
        value = SAFE_VALUES[self.condition]
        return float(self.bound) if value is None else value  # type: ignore[arg-type]


@dataclass
class Node:
    symbol: sp.Symbol
    expr: sp.Expr
    stage: str
    index: int
    leaves: frozenset
    rule: DerivativeRule | None = None
    guard: Guard | None = None


@dataclass(frozen=True)
class Tangent:
    """A direction of differentiation, given by the derivative of each leaf it moves.

    ``seeds`` maps a leaf, or a node with a derivative rule (a *pivot*), to its derivative
    along the tangent: seeding pivots gives partial derivatives in other coordinates (rY held,
    or rY alone moved). Leaves not in ``seeds`` are constant along the tangent, except those
    in ``undefined``, whose derivative is not available (asking for it is a derivation bug).
    ``suffix`` names derivative nodes: ``p_x`` -> ``p_x_dot``.
    """

    key: str
    seeds: Mapping[sp.Symbol, sp.Expr]
    suffix: str
    undefined: frozenset = field(default_factory=frozenset)

    def node_name(self, name: str) -> str:
        if self.suffix == "_dot" and name.endswith("_dot"):
            return name[: -len("_dot")] + "_ddot"
        return name + self.suffix


class Graph:
    """Nodes in creation order, leaves, guards and memoised derivatives of one machine model."""

    def __init__(self) -> None:
        self.nodes: dict[sp.Symbol, Node] = {}
        self.leaves: dict[sp.Symbol, int] = {}
        self.guards: list[Guard] = []
        self.checks: dict[sp.Symbol, list[sp.Symbol]] = {}
        """node -> guarded nodes computed (and checked) wherever that node is (``check_with``)."""
        self._by_expr: dict[sp.Expr, sp.Symbol] = {}
        self._roots: dict[sp.Expr, sp.Symbol] = {}
        self._reciprocals: dict[sp.Symbol, sp.Symbol] = {}
        self._names: set[str] = set()
        self._derivatives: dict[tuple[str, sp.Symbol], sp.Expr] = {}
        self._specialized: dict[tuple[str, sp.Symbol], sp.Expr] = {}
        self._stage = "inputs"
        self._nested: list[float] = []
        self.stage_seconds: dict[str, float] = {}
        """Derivation time per stage (s), for the generation report; never in generated text."""

    # -- building -------------------------------------------------------------------------
    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Nodes defined inside the ``with`` block belong to derivation stage ``name``; the time
        spent in it (nested stages excluded) adds to ``stage_seconds[name]``."""
        previous, self._stage = self._stage, name
        for listener in _STAGE_LISTENERS:
            listener("start", name, None)
        start = time.perf_counter()
        self._nested.append(0.0)
        try:
            yield
        finally:
            self._stage = previous
            elapsed = time.perf_counter() - start
            nested = self._nested.pop()
            self.stage_seconds[name] = self.stage_seconds.get(name, 0.0) + elapsed - nested
            if self._nested:
                self._nested[-1] += elapsed
            for listener in _STAGE_LISTENERS:
                listener("end", name, elapsed - nested)

    def leaf(self, name: str) -> sp.Symbol:
        """A kernel input (or an input-like quantity such as an inertial parameter)."""
        self._claim(name)
        symbol = sp.Symbol(name, real=True)
        self.leaves[symbol] = len(self.leaves)
        return symbol

    def leaf_vector(self, names: Sequence[str]) -> sp.Matrix:
        return sp.Matrix([self.leaf(n) for n in names])

    def define(
        self,
        name: str,
        expr: sp.Expr,
        *,
        rule: DerivativeRule | None = None,
        guard: tuple | None = None,
    ) -> sp.Expr:
        """Define node ``name`` = ``expr`` in the current stage and return its symbol.

        A number or a bare symbol is returned as it is (unless guarded), and an expression
        already held by a node returns that node (which takes over a ``guard`` if it has none:
        the check is the same). A node with a custom derivative ``rule`` is always new. A
        ``guard`` is ``(condition, message)`` or, for a bounded condition, ``(condition, message,
        bound)``; see ``GUARD_CONDITIONS``.
        """
        expr = self._reuse_roots(sp.sympify(expr).xreplace(self._by_expr))
        if rule is None and guard is not None and expr.is_Number:
            if not CONSTANT_CHECKS[guard[0]](float(expr), *guard[2:]):  # degenerate everywhere: a derivation error
                raise ValueError(f"{name} = {expr} always fails its check: {guard[1]}")
            return expr
        if rule is None:
            if expr.is_Atom and (guard is None or expr in self.nodes):
                if guard is not None and self.nodes[expr].guard is None:
                    self._attach_guard(self.nodes[expr], guard)
                return expr
            existing = self._by_expr.get(expr)
            if existing is not None:
                if guard is not None and self.nodes[existing].guard is None:
                    self._attach_guard(self.nodes[existing], guard)
                return existing
        self._claim(name)
        symbol = sp.Symbol(name, real=True)
        node = Node(
            symbol=symbol,
            expr=expr,
            stage=self._stage,
            index=len(self.nodes),
            leaves=self._leaves_of(expr),
            rule=rule,
        )
        self.nodes[symbol] = node
        if rule is None:
            self._by_expr.setdefault(expr, symbol)
            if expr.is_Pow and expr.exp == sp.S.Half:
                self._roots.setdefault(expr.base, symbol)
            if expr.is_Pow and expr.exp == -1 and expr.base in self.nodes:
                self._reciprocals.setdefault(expr.base, symbol)
        if guard is not None:
            self._attach_guard(node, guard)
        return symbol

    def _attach_guard(self, node: Node, guard: tuple) -> None:
        condition, message, *bound = guard
        if condition not in GUARD_CONDITIONS:
            raise ValueError(f"unknown guard condition {condition!r}")
        if (GUARD_CONDITIONS[condition][1] == "bound") != bool(bound) or not all(math.isfinite(b) for b in bound):
            raise ValueError(f"guard {condition!r} of {node.symbol}: a finite bound exactly where it compares with one")
        node.guard = Guard(len(self.guards) + 1, node.symbol, condition, message, float(bound[0]) if bound else None)
        self.guards.append(node.guard)

    def _reuse_roots(self, expr: sp.Expr) -> sp.Expr:
        """Write ``b**(k/2)`` as ``r**k`` where node ``r`` holds ``sqrt(b)``, and divide by a node
        through its reciprocal node: ``n**-k`` -> ``inv_n**k`` (one division per node)."""
        if self._roots:
            expr = expr.replace(
                lambda e: e.is_Pow and e.exp.is_Rational and e.exp.q == 2 and e.base in self._roots,
                lambda e: self._roots[e.base] ** e.exp.p,
            )
        powers = [
            e for e in expr.atoms(sp.Pow) if e.exp.is_Integer and e.exp < 0 and e.base in self.nodes and e != expr
        ]
        if not powers and not (expr.is_Pow and expr.exp.is_Integer and expr.exp < -1 and expr.base in self.nodes):
            return expr
        if expr.is_Pow and expr.exp.is_Integer and expr.exp < -1:
            powers.append(expr)
        replacements = {}
        for power in sorted(powers, key=lambda e: (self.nodes[e.base].index, -int(e.exp))):
            base = power.base
            if base not in self._reciprocals:
                self.define(f"inv_{base.name}", 1 / base)
            replacements[power] = self._reciprocals[base] ** (-int(power.exp))
        return expr.xreplace(replacements)

    def define_matrix(self, name: str, matrix: sp.Matrix) -> sp.Matrix:
        """Define each entry of ``matrix`` as node ``name_i`` (vectors) or ``name_i_j``."""
        rows, cols = matrix.shape
        if cols == 1:
            return sp.Matrix([self.define(f"{name}_{i}", matrix[i]) for i in range(rows)])
        return sp.Matrix(
            rows, cols, [self.define(f"{name}_{i}_{j}", matrix[i, j]) for i in range(rows) for j in range(cols)]
        )

    def define_xyz(self, name: str, vector: sp.Matrix, suffix: str = "") -> sp.Matrix:
        """Define a 3-vector as nodes ``name_x``, ``name_y``, ``name_z`` (each + ``suffix``)."""
        return sp.Matrix([self.define(f"{name}_{axis}{suffix}", vector[i]) for i, axis in enumerate("xyz")])

    # -- derivatives ----------------------------------------------------------------------
    def derivative(self, expr: sp.Expr, tangent: Tangent) -> sp.Expr:
        """Directional derivative of ``expr`` along ``tangent`` (chain rule over the graph)."""
        expr = sp.sympify(expr)
        total = sp.S.Zero
        for symbol in sorted(expr.free_symbols, key=self._order):
            d_symbol = self._symbol_derivative(symbol, tangent)
            if d_symbol != 0:
                total += sp.diff(expr, symbol) * d_symbol
        return total

    def derivative_matrix(self, matrix: sp.Matrix, tangent: Tangent) -> sp.Matrix:
        return matrix.applyfunc(lambda e: self.derivative(e, tangent))

    def _symbol_derivative(self, symbol: sp.Symbol, tangent: Tangent) -> sp.Expr:
        if symbol in tangent.seeds:
            return tangent.seeds[symbol]
        if symbol in self.leaves:
            if symbol in tangent.undefined:
                raise ValueError(f"derivative of {symbol} along {tangent.key} is not available")
            return tangent.seeds.get(symbol, sp.S.Zero)
        node = self.nodes[symbol]
        key = (tangent.key, symbol)
        if key in self._derivatives:
            return self._derivatives[key]
        if not any(leaf in tangent.seeds or leaf in tangent.undefined for leaf in node.leaves):
            result = sp.S.Zero
        else:
            if node.rule is not None:
                d_expr = node.rule(lambda e: self.derivative(e, tangent), tangent)
            else:
                d_expr = self.derivative(node.expr, tangent)
            result = self.define(tangent.node_name(symbol.name), d_expr)
        self._derivatives[key] = result
        return result

    # -- specialization -------------------------------------------------------------------
    def specialize(self, exprs: Sequence[sp.Expr], zeros: Sequence[sp.Symbol], suffix: str) -> list[sp.Expr]:
        """``exprs`` with the leaves ``zeros`` set to zero: every node that depends on them is
        defined again (named ``name + suffix``, in its own stage) with its inputs specialized;
        the others are shared. (The gravity vector is the generalized force at rest: zero rates
        and accelerations.) Specialized nodes carry no derivative rule: they are values only."""
        zero_set = frozenset(zeros)
        memo: dict[sp.Symbol, sp.Expr] = {z: sp.S.Zero for z in zero_set}
        previous = self._stage
        for node in self.dependencies(exprs):
            if not node.leaves & zero_set:
                continue
            key = (suffix, node.symbol)
            if key not in self._specialized:
                expr = node.expr.xreplace({s: memo[s] for s in node.expr.free_symbols if s in memo})
                self._stage = node.stage
                guard = (node.guard.condition, node.guard.message) if node.guard else None
                self._specialized[key] = self.define(node.symbol.name + suffix, expr, guard=guard)
            memo[node.symbol] = self._specialized[key]
        self._stage = previous
        return [sp.sympify(e).xreplace({s: memo[s] for s in sp.sympify(e).free_symbols if s in memo}) for e in exprs]

    # -- queries --------------------------------------------------------------------------
    def check_with(self, trigger: sp.Symbol, check: sp.Symbol) -> None:
        """Compute the guarded node ``check`` in every kernel that computes ``trigger``: a guard on
        a quantity no output needs (a condition number beside the factorization it measures)."""
        if self.nodes[check].guard is None:
            raise ValueError(f"{check} has no guard to check")
        self.checks.setdefault(trigger, []).append(check)

    def dependencies(self, exprs: Sequence[sp.Expr]) -> list[Node]:
        """The nodes ``exprs`` need, with the checks of those nodes (``check_with``) and what
        they need, in creation order."""
        needed: set[sp.Symbol] = set()
        stack = [s for e in exprs for s in sp.sympify(e).free_symbols if s in self.nodes]
        while stack:
            symbol = stack.pop()
            if symbol in needed:
                continue
            needed.add(symbol)
            stack.extend(s for s in self.nodes[symbol].expr.free_symbols if s in self.nodes)
            stack.extend(self.checks.get(symbol, ()))
        return sorted((self.nodes[s] for s in needed), key=lambda n: n.index)

    def inline(self, expr: sp.Expr) -> sp.Expr:
        """``expr`` with every node replaced by its definition, recursively (for checks only)."""
        cache: dict[sp.Symbol, sp.Expr] = {}

        def value(symbol: sp.Symbol) -> sp.Expr:
            if symbol not in cache:
                node = self.nodes[symbol]
                cache[symbol] = node.expr.xreplace({s: value(s) for s in node.expr.free_symbols if s in self.nodes})
            return cache[symbol]

        expr = sp.sympify(expr)
        return expr.xreplace({s: value(s) for s in expr.free_symbols if s in self.nodes})

    def _order(self, symbol: sp.Symbol) -> tuple[int, int]:
        if symbol in self.leaves:
            return (0, self.leaves[symbol])
        return (1, self.nodes[symbol].index)

    def _leaves_of(self, expr: sp.Expr) -> frozenset:
        """Leaves and pivot nodes (nodes with a derivative rule) ``expr`` depends on."""
        leaves: set[sp.Symbol] = set()
        for symbol in expr.free_symbols:
            if symbol in self.leaves:
                leaves.add(symbol)
            elif symbol in self.nodes:
                leaves |= self.nodes[symbol].leaves
                if self.nodes[symbol].rule is not None:
                    leaves.add(symbol)
            else:
                raise ValueError(f"expression refers to {symbol}, which is neither a leaf nor a node")
        return frozenset(leaves)

    def _claim(self, name: str) -> None:
        if not name.isidentifier():
            raise ValueError(f"node name {name!r} is not an identifier")
        if name in self._names:
            raise ValueError(f"node name {name!r} is defined twice")
        self._names.add(name)
