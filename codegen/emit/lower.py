"""Lower kernels to straight-line statements, each statement emitted once per file.

The nodes the kernels of a file need are reduced by one common-subexpression elimination
(``sympy.cse``) per run of a stage, over every kernel at once, then cut into *steps*: runs of
values, in a dependency order, that the same kernels need (``lower_file``; guards right after the
node they check). A backend prints each step once, as a function every kernel that needs it calls:
the inverse kinematics and rates are written once per file, and a composite such as
``forward_dynamics`` calls the steps of the mass matrix, Coriolis and gravity kernels. A kernel's
statements are its steps' statements in order, each tagged with its step; it computes exactly the
nodes it needs. The result is language-neutral; a backend prints it.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import sympy as sp

from codegen.graph import Graph, Guard, Node
from codegen.kernel import KernelSpec


@dataclass(frozen=True)
class Statement:
    """``kind`` is ``"stage"`` (a stage begins), ``"assign"`` (``target = expr``) or ``"guard"``;
    ``step`` names the step (``Step``) it belongs to."""

    kind: str
    target: str = ""
    expr: sp.Expr | None = None
    guard: Guard | None = None
    step: str = ""


@dataclass(frozen=True)
class Step:
    """A run of statements that the same kernels need: printed once per file, as a function of
    ``inputs`` (leaves and values of earlier steps) returning ``returns`` (the values later steps
    or the kernels' outputs use)."""

    name: str
    statements: tuple[Statement, ...]
    inputs: tuple[str, ...]
    returns: tuple[str, ...]
    kernels: tuple[str, ...]
    """The kernels that call it, in file order."""

    @property
    def stages(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(st.target for st in self.statements if st.kind == "stage"))

    @property
    def checks(self) -> bool:
        return any(st.kind == "guard" for st in self.statements)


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
    steps: tuple[str, ...] = ()
    """The names of the steps it calls, in order."""


@dataclass
class _Item:
    """A value to compute: a node, or a temporary of the common-subexpression elimination."""

    symbol: sp.Symbol
    expr: sp.Expr
    stage: str
    priority: tuple
    """Where it comes among the ready items (a node by creation, a temporary just before the first
    node that uses it)."""
    guard: Guard | None = None
    kernels: tuple[int, ...] = ()


def _blocks(nodes: list[Node]) -> list[list[Node]]:
    """Runs of consecutive nodes (in creation order) of one stage."""
    blocks: list[list[Node]] = []
    for node in nodes:
        if blocks and blocks[-1][0].stage == node.stage:
            blocks[-1].append(node)
        else:
            blocks.append([node])
    return blocks


def _items(
    graph: Graph, needed: dict[sp.Symbol, tuple[int, ...]], temporaries: Iterator[sp.Symbol]
) -> dict[sp.Symbol, _Item]:
    """The needed nodes, each stage's run reduced by one common-subexpression elimination
    (``sympy.cse``) over the nodes of every kernel: a temporary is needed by the kernels that need
    a value using it."""
    items: dict[sp.Symbol, _Item] = {}
    for block in _blocks(sorted((graph.nodes[s] for s in needed), key=lambda n: n.index)):
        replacements, reduced = sp.cse([n.expr for n in block], symbols=temporaries)
        first_use: dict[sp.Symbol, int] = {}
        for node, expr in zip(block, reduced):
            for t in expr.free_symbols:
                first_use.setdefault(t, node.index)
        for t, expr in reversed(replacements):  # a temporary is first needed where its first user is
            for u in expr.free_symbols:
                first_use[u] = min(first_use.get(u, first_use[t]), first_use[t])
        temps = [_Item(t, expr, block[0].stage, (first_use[t], 0, k)) for k, (t, expr) in enumerate(replacements)]
        nodes = [
            _Item(n.symbol, expr, n.stage, (n.index, 1, 0), n.guard, needed[n.symbol])
            for n, expr in zip(block, reduced)
        ]
        users: dict[sp.Symbol, set[int]] = {}
        for item in nodes + temps[::-1]:
            kernels = set(item.kernels) | users.get(item.symbol, set())
            item.kernels = tuple(sorted(kernels))
            for u in item.expr.free_symbols:
                users.setdefault(u, set()).update(kernels)
        items.update((item.symbol, item) for item in temps + nodes)
    return items


def _step_kind(item: _Item, leaves: dict[sp.Symbol, int]) -> str:
    """What keeps a value in a step of its own kind: a call of a helper that loops per sample (one
    step each: a block loop runs it per sample, between vectorized steps), a call of cos or sin on
    inputs (a block may evaluate those by routines of its own), else nothing."""
    if any(getattr(f, "iterative", False) for f in item.expr.atoms(sp.Function)):
        return f"iterative {item.symbol.name}"
    if item.expr.has(sp.cos, sp.sin) and all(s in leaves for s in item.expr.free_symbols):
        return "functions of inputs"
    return ""


def _step_order(graph: Graph, items: dict[sp.Symbol, _Item]) -> list[tuple[tuple, list[_Item]]]:
    """The items cut into steps: a topological order that, of the items ready, continues with one
    of the same key (the kernels that need it, its kind) as the last, else takes the first by
    priority; then its maximal runs of one key. Deterministic: every choice goes by priority."""
    key = {s: (item.kernels, _step_kind(item, graph.leaves)) for s, item in items.items()}
    users: dict[sp.Symbol, list[sp.Symbol]] = {s: [] for s in items}
    waiting: dict[sp.Symbol, int] = {}
    for s, item in items.items():
        deps = [d for d in item.expr.free_symbols if d in items]
        waiting[s] = len(deps)
        for d in deps:
            users[d].append(s)
    ready_any: list[tuple[tuple, str]] = []
    ready_by_key: dict[tuple, list[tuple[tuple, str]]] = {}
    by_name = {s.name: item for s, item in items.items()}

    def release(item: _Item) -> None:
        entry = (item.priority, item.symbol.name)
        heapq.heappush(ready_any, entry)
        heapq.heappush(ready_by_key.setdefault(key[item.symbol], []), entry)

    for s, item in items.items():
        if waiting[s] == 0:
            release(item)
    done: set[str] = set()
    steps: list[tuple[tuple, list[_Item]]] = []
    current: tuple | None = None
    while len(done) < len(items):
        same = ready_by_key.get(current, []) if current is not None else []
        while same and same[0][1] in done:
            heapq.heappop(same)
        heap = same if same else ready_any
        while heap[0][1] in done:
            heapq.heappop(heap)
        _, name = heapq.heappop(heap)
        item = by_name[name]
        done.add(name)
        current = key[item.symbol]
        if steps and steps[-1][0] == current and not current[1].startswith("iterative"):
            steps[-1][1].append(item)
        else:
            steps.append((current, [item]))
        for user in users[item.symbol]:
            waiting[user] -= 1
            if waiting[user] == 0:
                release(items[user])
    return steps


def _loads(graph: Graph, spec: KernelSpec, nodes: list[Node], outputs: list[sp.Expr]) -> tuple:
    inputs = {symbol: (arg.name, i) for arg in spec.inputs for i, symbol in enumerate(arg.entries)}
    used = set()
    for expr in [n.expr for n in nodes] + outputs:
        used |= {s for s in expr.free_symbols if s in graph.leaves}
    missing = sorted(s.name for s in used if s not in inputs)
    if missing:
        raise ValueError(f"kernel {spec.name} needs {', '.join(missing)}, which are not among its inputs")
    return tuple((s.name, *inputs[s]) for s in sorted(used, key=lambda s: graph.leaves[s]))


def lower_file(kernels: Sequence[tuple[Graph, KernelSpec]]) -> tuple[list[LoweredKernel], list[Step]]:
    """Statements computing each kernel's outputs from its inputs, and the steps they are cut
    into (``Step``, in file order): every statement belongs to one step, which the kernels that
    need it share."""
    names = [spec.name for _, spec in kernels]
    if len(set(names)) != len(names):
        raise ValueError(f"kernels named twice: {sorted({n for n in names if names.count(n) > 1})}")
    temporaries = sp.numbered_symbols("t", real=True)
    graphs: list[Graph] = []
    for graph, _ in kernels:
        if all(graph is not g for g in graphs):
            graphs.append(graph)
    loads: dict[int, tuple] = {}
    steps: list[Step] = []
    counts: dict[str, int] = {}
    for graph in graphs:
        members = [k for k, (g, _) in enumerate(kernels) if g is graph]
        needed: dict[sp.Symbol, tuple[int, ...]] = {}
        used_later: set[str] = set()
        for k in members:
            spec = kernels[k][1]
            outputs = [e for arg in spec.outputs for e in arg.entries]
            nodes = graph.dependencies(outputs)
            loads[k] = _loads(graph, spec, nodes, outputs)
            for n in nodes:
                needed[n.symbol] = (*needed.get(n.symbol, ()), k)
            used_later |= {s.name for e in outputs for s in e.free_symbols}
        items = _items(graph, needed, temporaries)
        cut = []
        for (users, _), run in _step_order(graph, items):
            stage = run[0].stage
            counts[stage] = counts.get(stage, 0) + 1
            name = f"{stage}_{counts[stage]}"
            if name in names:
                raise ValueError(f"step {name} is named as a kernel")
            statements: list[Statement] = []
            current = None
            for item in run:
                if item.stage != current:
                    current = item.stage
                    statements.append(Statement("stage", target=current, step=name))
                statements.append(Statement("assign", target=item.symbol.name, expr=item.expr, step=name))
                if item.guard is not None:
                    statements.append(Statement("guard", target=item.symbol.name, guard=item.guard, step=name))
            cut.append((name, users, statements))
        # what each step takes and gives: the names its statements use and do not define, and
        # those it defines that later steps or a kernel's outputs use
        order = {s.name: (0, i) for s, i in graph.leaves.items()}
        order |= {s.name: (1, *item.priority) for s, item in items.items()}
        interface: dict[str, tuple[list[str], list[str]]] = {}
        for name, _, statements in reversed(cut):
            defined = [st.target for st in statements if st.kind == "assign"]
            uses = {s.name for st in statements if st.expr is not None for s in st.expr.free_symbols}
            inputs = sorted(uses - set(defined), key=order.__getitem__)
            interface[name] = (inputs, [n for n in defined if n in used_later])
            used_later |= uses
        for name, users, statements in cut:
            inputs, returns = interface[name]
            steps.append(Step(name, tuple(statements), tuple(inputs), tuple(returns), tuple(names[k] for k in users)))
    lowered = []
    for k, (_, spec) in enumerate(kernels):
        own = [s for s in steps if spec.name in s.kernels]
        kernel_statements = tuple(st for s in own for st in s.statements)
        stage_operations: dict[str, int] = {}
        stage = ""
        for st in kernel_statements:
            if st.kind == "stage":
                stage = st.target
            elif st.kind == "assign":
                stage_operations[stage] = stage_operations.get(stage, 0) + int(sp.count_ops(st.expr))
        stores = tuple((arg.name, i, e) for arg in spec.outputs for i, e in enumerate(arg.entries))
        store_ops = sum(int(sp.count_ops(e)) for _, _, e in stores)
        if store_ops:
            stage_operations["outputs"] = store_ops
        lowered.append(
            LoweredKernel(
                spec=spec,
                loads=loads[k],
                statements=kernel_statements,
                stores=stores,
                operations=sum(stage_operations.values()),
                stage_operations=stage_operations,
                guards=tuple(st.guard for st in kernel_statements if st.guard is not None),
                steps=tuple(s.name for s in own),
            )
        )
    return lowered, steps


def lower(graph: Graph, spec: KernelSpec) -> LoweredKernel:
    """Statements computing ``spec``'s outputs from its inputs (a file of one kernel)."""
    return lower_file([(graph, spec)])[0][0]
