"""Lower a kernel to straight-line statements: the nodes it needs, stage by stage, each stage
reduced by one common-subexpression elimination (``sympy.cse``), guards right after the node
they check. The result is language-neutral; a backend prints it."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen.graph import Graph, Guard, Node
from codegen.kernel import KernelSpec


@dataclass(frozen=True)
class Statement:
    """``kind`` is ``"stage"`` (a stage begins), ``"assign"`` (``target = expr``) or ``"guard"``."""

    kind: str
    target: str = ""
    expr: sp.Expr | None = None
    guard: Guard | None = None


@dataclass(frozen=True)
class LoweredKernel:
    spec: KernelSpec
    loads: tuple[tuple[str, str, int], ...]
    """(leaf name, input argument, flat index) for every leaf the kernel reads."""
    statements: tuple[Statement, ...]
    stores: tuple[tuple[str, int, sp.Expr], ...]
    """(output argument, flat index, expression) for every output entry."""
    operations: int
    stage_operations: dict[str, int]
    guards: tuple[Guard, ...]


def _blocks(nodes: list[Node]) -> list[tuple[str, list[Node]]]:
    blocks: list[tuple[str, list[Node]]] = []
    for node in nodes:
        if blocks and blocks[-1][0] == node.stage:
            blocks[-1][1].append(node)
        else:
            blocks.append((node.stage, [node]))
    return blocks


def _ordered_block(nodes: list[Node], temporaries) -> list[tuple[sp.Symbol, sp.Expr, Node | None]]:
    """CSE of one block, emitted in dependency order (a temporary may use an earlier node of
    the same block, so temporaries are placed where first needed)."""
    replacements, reduced = sp.cse([n.expr for n in nodes], symbols=temporaries)
    items: dict[sp.Symbol, tuple[sp.Expr, Node | None, tuple]] = {}
    for k, (symbol, expr) in enumerate(replacements):
        items[symbol] = (expr, None, (0, k))
    for k, (node, expr) in enumerate(zip(nodes, reduced)):
        items[node.symbol] = (expr, node, (1, k))
    emitted: set[sp.Symbol] = set()
    order: list[tuple[sp.Symbol, sp.Expr, Node | None]] = []
    for node in nodes:
        stack = [(node.symbol, False)]
        while stack:
            symbol, expanded = stack.pop()
            if symbol in emitted:
                continue
            expr, owner, _ = items[symbol]
            if expanded:
                emitted.add(symbol)
                order.append((symbol, expr, owner))
                continue
            stack.append((symbol, True))
            deps = sorted((s for s in expr.free_symbols if s in items and s not in emitted), key=lambda s: items[s][2])
            stack.extend((s, False) for s in reversed(deps))
    return order


def lower(graph: Graph, spec: KernelSpec) -> LoweredKernel:
    """Statements computing ``spec``'s outputs from its inputs."""
    outputs = [e for arg in spec.outputs for e in arg.entries]
    nodes = graph.dependencies(outputs)
    inputs = {symbol: (arg.name, i) for arg in spec.inputs for i, symbol in enumerate(arg.entries)}
    used = set()
    for expr in [n.expr for n in nodes] + outputs:
        used |= {s for s in expr.free_symbols if s in graph.leaves}
    missing = sorted(s.name for s in used if s not in inputs)
    if missing:
        raise ValueError(f"kernel {spec.name} needs {', '.join(missing)}, which are not among its inputs")
    loads = tuple((s.name, *inputs[s]) for s in sorted(used, key=lambda s: graph.leaves[s]))

    temporaries = sp.numbered_symbols("t", real=True)
    statements: list[Statement] = []
    stage_operations: dict[str, int] = {}
    guards: list[Guard] = []
    for stage, block in _blocks(nodes):
        statements.append(Statement("stage", target=stage))
        for symbol, expr, owner in _ordered_block(block, temporaries):
            statements.append(Statement("assign", target=symbol.name, expr=expr))
            stage_operations[stage] = stage_operations.get(stage, 0) + int(sp.count_ops(expr))
            if owner is not None and owner.guard is not None:
                statements.append(Statement("guard", target=symbol.name, guard=owner.guard))
                guards.append(owner.guard)
    stores = tuple((arg.name, i, e) for arg in spec.outputs for i, e in enumerate(arg.entries))
    store_ops = sum(int(sp.count_ops(e)) for _, _, e in stores)
    if store_ops:
        stage_operations["outputs"] = store_ops
    return LoweredKernel(
        spec=spec,
        loads=loads,
        statements=tuple(statements),
        stores=stores,
        operations=sum(stage_operations.values()),
        stage_operations=stage_operations,
        guards=tuple(guards),
    )
