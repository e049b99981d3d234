"""The codegen core on small graphs, without a machine derivation: the graph (derivatives
against ``sympy.diff``, hash-consing, reuse of roots, creation order, guards), lowering (loads,
stages, guards after their node, stores, missing inputs) and the printers (golden text).

Each test builds a graph of a few nodes, so it costs milliseconds: the emitter's behaviour is
checked here, the machines' derivations elsewhere."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from codegen.emit.lower import lower, lower_file
from codegen.emit.printers import CPrinter, NumbaPrinter, float_literal
from codegen.graph import Graph, Tangent
from codegen.kernel import Argument, KernelSpec


def small_graph() -> tuple[Graph, sp.Symbol, sp.Symbol, dict[str, sp.Expr]]:
    """Leaves x, y; nodes over two stages, with a square root, a reciprocal and a guard."""
    graph = Graph()
    with graph.stage("inputs"):
        x, y = graph.leaf("x"), graph.leaf("y")
    with graph.stage("first"):
        a = graph.define("a", x * y + 2)
        r = graph.define("r", sp.sqrt(a + x**2), guard=("positive", "r must be positive"))
    with graph.stage("second"):
        c = graph.define("c", sp.sin(r) * a + r / (y**2 + 1))
    return graph, x, y, {"a": a, "r": r, "c": c}


def _values(expr: sp.Expr, x: sp.Symbol, y: sp.Symbol, points: np.ndarray) -> np.ndarray:
    return np.array([float(expr.subs({x: px, y: py})) for px, py in points])


def test_derivatives_on_the_graph_equal_sympy_diff():
    """First and second partial derivatives and a directional one, taken node by node on the
    graph, inlined, equal ``sympy.diff`` of the inlined expression at random points."""
    graph, x, y, nodes = small_graph()
    c_inline = graph.inline(nodes["c"])
    d_x = Tangent("d_x", {x: sp.S.One}, "_dx")
    d_y = Tangent("d_y", {y: sp.S.One}, "_dy")
    along = Tangent("along", {x: sp.Rational(3, 2), y: -sp.S.One}, "_dv")
    points = np.random.default_rng(3).uniform(0.2, 1.5, (6, 2))
    cases = [
        (graph.derivative(nodes["c"], d_x), sp.diff(c_inline, x)),
        (graph.derivative(graph.derivative(nodes["c"], d_x), d_y), sp.diff(c_inline, x, y)),
        (graph.derivative(nodes["c"], along), sp.Rational(3, 2) * sp.diff(c_inline, x) - sp.diff(c_inline, y)),
    ]
    for on_graph, reference in cases:
        np.testing.assert_allclose(
            _values(graph.inline(on_graph), x, y, points), _values(reference, x, y, points), rtol=1e-12, atol=1e-13
        )


def test_derivatives_are_memoised_nodes_that_reuse_their_roots():
    """d r/dx is a node, asked for twice it is the same node, and it goes through the node
    1/r (a reciprocal of the root's node) instead of computing the square root again."""
    graph, x, _, nodes = small_graph()
    d_x = Tangent("d_x", {x: sp.S.One}, "_dx")
    first = graph.derivative(nodes["r"], d_x)
    assert first == graph.derivative(nodes["r"], d_x) and first in graph.nodes
    assert first.name == "r_dx"
    definition = graph.nodes[first].expr
    (reciprocal,) = definition.free_symbols & set(graph.nodes)
    assert graph.nodes[reciprocal].expr == 1 / nodes["r"]
    roots = [e for e in sp.preorder_traversal(definition) if e.is_Pow and abs(e.exp) == sp.S.Half]
    assert not roots, roots
    assert graph.derivative(nodes["a"], Tangent("none", {}, "_0")) == 0


def test_identical_expressions_are_defined_once():
    """Hash-consing: the same expression returns the existing node; a larger expression that
    contains a node's definition refers to the node."""
    graph, x, y, nodes = small_graph()
    with graph.stage("again"):
        assert graph.define("a_again", x * y + 2) == nodes["a"]
        bigger = graph.define("bigger", sp.sin(x * y + 2) + x)
    assert nodes["a"] in graph.nodes[bigger].expr.free_symbols
    assert "a_again" not in {s.name for s in graph.nodes}
    with pytest.raises(ValueError):
        graph.define("a", x - y)  # a name is defined once


def test_dependencies_come_in_creation_order_and_carry_stages():
    graph, _, _, nodes = small_graph()
    needed = graph.dependencies([nodes["c"]])
    assert [n.symbol.name for n in needed] == ["a", "r", "c"]
    assert [n.stage for n in needed] == ["first", "first", "second"]
    assert [n.symbol.name for n in graph.dependencies([nodes["a"]])] == ["a"]


def test_guards_on_constants_are_checked_at_derivation_time():
    graph = Graph()
    with graph.stage("constants"):
        assert graph.define("fine", sp.Integer(4), guard=("positive", "must be positive")) == 4
        with pytest.raises(ValueError, match="always fails its check: must be negative"):
            graph.define("never", sp.Integer(4), guard=("negative", "must be negative"))
        with pytest.raises(ValueError, match="unknown guard condition"):
            graph.define("odd", graph.leaf("z") + 1, guard=("prime", "?"))


def small_kernel(graph: Graph, x: sp.Symbol, y: sp.Symbol, nodes: dict[str, sp.Expr], inputs=None) -> KernelSpec:
    inputs = inputs if inputs is not None else (Argument.of("xy", [x, y], (2,), "inputs"),)
    return KernelSpec(
        name="small",
        doc="a small kernel",
        inputs=inputs,
        outputs=(Argument.of("out", [nodes["c"], nodes["a"] * 2], (2,), "outputs"),),
    )


def test_lowering_orders_stages_puts_guards_after_their_node_and_stores_the_outputs():
    graph, x, y, nodes = small_graph()
    lowered = lower(graph, small_kernel(graph, x, y, nodes))
    assert lowered.loads == (("x", "xy", 0), ("y", "xy", 1))
    kinds = [(s.kind, s.target) for s in lowered.statements]
    assert [t for k, t in kinds if k == "stage"] == ["first", "second"]
    assigned = [t for k, t in kinds if k == "assign"]
    assert assigned.index("a") < assigned.index("r") < assigned.index("c")
    guard_at = kinds.index(("guard", "r"))
    assert kinds[guard_at - 1] == ("assign", "r") and lowered.guards[0].message == "r must be positive"
    assert [(name, index) for name, index, _ in lowered.stores] == [("out", 0), ("out", 1)]
    assert lowered.operations == sum(lowered.stage_operations.values()) > 0


def test_a_file_of_kernels_computes_each_value_once_in_steps_the_kernels_share():
    """``lower_file``: two kernels that both need ``a`` and ``r`` (one of them also ``c``): every
    value is assigned in exactly one step, the steps both need are called by both (the guard with
    them), each kernel's statements are its steps' in order and define exactly the nodes it needs,
    and a step returns what a later step or an output uses."""
    graph, x, y, nodes = small_graph()
    with graph.stage("second"):
        d = graph.define("d", nodes["r"] * x + nodes["a"] ** 2 * y)
    xy = (Argument.of("xy", [x, y], (2,), "inputs"),)
    full = small_kernel(graph, x, y, nodes)
    short = KernelSpec("short", "d only", xy, (Argument.of("out", [d], (1,), "d"),))
    (k_full, k_short), steps = lower_file([(graph, full), (graph, short)])
    assigned = [st.target for step in steps for st in step.statements if st.kind == "assign"]
    assert len(assigned) == len(set(assigned))
    by_name = {step.name: step for step in steps}
    shared = [step for step in steps if step.kernels == ("small", "short")]
    assert shared and {"a", "r"} <= {st.target for step in shared for st in step.statements}
    assert any(st.kind == "guard" and st.target == "r" for step in shared for st in step.statements)
    for kernel, outputs in ((k_full, [nodes["c"], nodes["a"]]), (k_short, [d])):
        assert kernel.statements == tuple(st for name in kernel.steps for st in by_name[name].statements)
        needed = {n.symbol.name for n in graph.dependencies(outputs)}
        assert needed == {st.target for st in kernel.statements if st.kind == "assign"} & set(graph_names(graph))
    step_of = {st.target: step.name for step in steps for st in step.statements if st.kind == "assign"}
    for step in steps:
        for name in step.inputs:
            assert name in ("x", "y") or name in by_name[step_of[name]].returns
    assert by_name[step_of["c"]].returns == ("c",) and by_name[step_of["d"]].returns == ("d",)


def graph_names(graph: Graph) -> list[str]:
    return [s.name for s in graph.nodes]


def test_lowering_refuses_a_kernel_without_the_inputs_it_needs():
    graph, x, y, nodes = small_graph()
    with pytest.raises(ValueError, match="kernel small needs y, which are not among its inputs"):
        lower(graph, small_kernel(graph, x, y, nodes, inputs=(Argument.of("xs", [x], (1,), "only x"),)))


def test_lowered_statements_evaluate_to_the_graph_values():
    """Run the lowered statements (printed by the Numba printer) as plain Python: the outputs
    equal the inlined expressions."""
    graph, x, y, nodes = small_graph()
    lowered = lower(graph, small_kernel(graph, x, y, nodes))
    printer = NumbaPrinter()
    scope = {"math": math, "x": 0.7, "y": 1.3}
    for statement in lowered.statements:
        if statement.kind == "assign":
            exec(f"{statement.target} = {printer.doprint(statement.expr)}", scope)
    outputs = [eval(printer.doprint(expr), scope) for _, _, expr in lowered.stores]
    expected = [float(graph.inline(e).subs({x: 0.7, y: 1.3})) for e in (nodes["c"], 2 * nodes["a"])]
    np.testing.assert_allclose(outputs, expected, rtol=1e-14)


@pytest.mark.parametrize(
    ("expr", "numba", "c"),
    [
        ("x**2 + y/3", "(x*x) + 0.3333333333333333*y", "(x*x) + 0.3333333333333333*y"),
        ("sqrt(x)*y**(-2)", "math.sqrt(x)/(y*y)", "sqrt(x)/(y*y)"),
        ("1/sqrt(x + 1)", "(1.0/math.sqrt(x + 1.0))", "(1.0/sqrt(x + 1.0))"),
        ("sin(x) - cos(y)/2", "math.sin(x) - 0.5*math.cos(y)", "sin(x) - 0.5*cos(y)"),
    ],
)
def test_printers_golden(expr, numba, c):
    """The math of the emitted code, as text: exact double literals, integer powers as
    products, square roots by name."""
    x, y = sp.symbols("x y", real=True)
    parsed = sp.sympify(expr, locals={"x": x, "y": y})
    assert NumbaPrinter().doprint(parsed) == numba
    assert CPrinter().doprint(parsed) == c


def test_printers_refuse_what_they_cannot_print_exactly():
    x = sp.Symbol("x", real=True)
    with pytest.raises(ValueError, match="no exact printing rule"):
        NumbaPrinter().doprint(x**5)
    with pytest.raises(ValueError, match="not a finite, normal double"):
        float_literal(sp.Rational(1, 10**400))
    with pytest.raises(ValueError, match="not a finite, normal double"):
        float_literal(sp.Float("1e400"))
    assert float_literal(sp.Integer(3)) == "3.0" and float_literal(sp.Rational(1, 4)) == "0.25"


def test_variants_are_data_the_runtime_reads_from_the_manifest():
    """The two machines as ``MachineVariant`` data; the manifest carries it to the runtime."""
    import gtau_runtime as gt
    from codegen.variants import GANTRY3, GANTRY5, VARIANTS, MachineVariant

    assert (GANTRY5.length_actuator("B"), GANTRY5.length_actuator("D"), GANTRY5.length_actuator("A")) == (3, 4, None)
    assert GANTRY3.platform_angles == () and GANTRY5.platform_angles == ("rX", "rZ")
    assert (GANTRY3.dof, GANTRY5.dof) == (3, 5) and GANTRY5.actuators == ("q1", "q2", "q3", "q4", "q5")
    with pytest.raises(ValueError, match="one actuator per task coordinate"):
        MachineVariant("odd", "odd", ("X", "Y", "Z", "rX"), (), ("A",))
    with pytest.raises(ValueError, match="must begin with X, Y, Z"):
        MachineVariant("odd", "odd", ("Y", "X", "Z"), (), ("A",))
    for machine in (gt.Gantry3(), gt.Gantry5()):
        variant = VARIANTS[machine.machine]
        assert machine.platform_angles == variant.platform_angles
        assert machine.telescopic_links == variant.telescopic
        assert machine.coordinates == variant.coordinates


def test_guards_are_data_that_each_printer_renders():
    """A guard carries its comparison as data; the printers render the test (NaN fails all)."""
    graph = Graph()
    z = graph.leaf("z")
    tests = {}
    for condition in ("nonnegative", "positive", "negative", "nonpositive", "nonzero", "found"):
        node = graph.define(f"g_{condition}", sp.sin(z) + len(tests), guard=(condition, condition))
        tests[condition] = graph.nodes[node].guard
    expected = {
        "nonnegative": "g_nonnegative >= 0.0",
        "positive": "g_positive > 0.0",
        "negative": "g_negative < 0.0",
        "nonpositive": "g_nonpositive <= 0.0",
        "nonzero": "g_nonzero > 0.0 or g_nonzero < 0.0",
        "found": "g_found == g_found",
    }
    for condition, guard in tests.items():
        assert NumbaPrinter().guard_test(guard) == expected[condition]
        assert CPrinter().guard_test(guard) == expected[condition].replace(" or ", " || ")
        scope = {guard.node.name: math.nan}
        assert eval(NumbaPrinter().guard_test(guard), scope) is False, condition


def _split_kernel(cos_argument: str) -> dict:
    """A kernel context around a helper call that loops per sample (``root``): the head computes
    ``c = cos(<cos_argument>)`` and the call's argument ``p`` (with a square root), the tail ``y``
    and its check, and the output ``z`` is ``y``."""
    statements = [
        {"kind": "stage", "target": "kinematics"},
        {"kind": "assign", "target": "t", "code": "2.0*b", "uses": ["b"]},
        {"kind": "assign", "target": "c", "code": f"cos({cos_argument})", "uses": [cos_argument]},
        {"kind": "assign", "target": "p", "code": "t*c + sqrt(b)", "uses": ["b", "c", "t"]},
        {"kind": "assign", "target": "r", "code": "root(p)", "uses": ["p"]},
        {"kind": "stage", "target": "dynamics"},
        {"kind": "assign", "target": "y", "code": "r*c", "uses": ["c", "r"]},
        {"kind": "guard", "target": "y", "code": 1, "uses": ["y"]},
    ]
    for k, st in enumerate(statements):  # the steps of lowering: before the call, the call, after it
        st["step"] = "kinematics_1" if k < 4 else "kinematics_2" if k == 4 else "dynamics_1"
    sizes = {
        name: sum(st["step"] == name and st["kind"] != "stage" for st in statements)
        for name in ("kinematics_1", "kinematics_2", "dynamics_1")
    }
    call = {"index": 4, "head_returns": ["c", "p"], "inputs": ["p"], "live": ["p"]}
    return {
        "step_contexts": {name: {"name": name, "size": size} for name, size in sizes.items()},
        "loads": [{"name": name, "source": "x", "flat_index": k} for k, name in enumerate("ab")],
        "statements": statements,
        "split": 5,
        "live": ["c", "r"],
        "head_inputs": ["a", "b"],
        "tail_inputs": ["c", "r"],
        "call": call | {"returns": ["r"]},
        "stores": [{"target": "z", "flat_index": 0, "code": "y"}],
    }


def test_a_block_runs_the_calls_a_compiler_cannot_vectorize_per_sample_in_a_part_of_their_own():
    """With a per-sample ``FunctionsPart`` of the backend's vectorizable functions (C: sqrt,
    fabs), a head's call of another (cos) on an input is a per-sample part of its own ahead of the
    vectorized head; on a computed value, the head runs per sample through the helper's call, as
    without the option."""
    from codegen.emit.backends import FunctionsPart, _parts

    compiled = FunctionsPart(frozenset({"sqrt"}), vectorized=False)
    kernel = _split_kernel("a")
    parts, live = _parts(kernel, kernel["call"], compiled)
    assert [(p["name"], p["per_sample"]) for p in parts] == [
        ("functions", True),
        ("head", False),
        ("root", True),
        ("tail", False),
    ]
    functions, head, root, tail = parts
    assert [p["checks"] for p in parts] == [False, False, False, True]  # the status checked after the tail alone
    assert [st["target"] for st in functions["statements"]] == ["kinematics", "c"]
    assert [load["name"] for load in functions["inputs"]] == ["a"] and functions["returns"] == ["c"]
    assert [st["target"] for st in head["statements"]] == ["kinematics", "t", "p"]
    assert head["parameters"] == ["b", "c"] and head["returns"] == ["p"]
    assert root["live"] == ["p"] and tail["live"] == ["c", "r"] and live == ["c", "p", "r"]
    assert tail["stores_at_end"] == kernel["stores"] and not tail["stores_after"]  # y's check is the last statement
    assert [p["name"] for p in _parts(kernel, kernel["call"])[0]] == ["head", "root", "tail"]  # cos vectorized

    computed = _split_kernel("t")
    parts, live = _parts(computed, computed["call"], compiled)
    assert [(p["name"], p["per_sample"]) for p in parts] == [("head", True), ("tail", False)]
    assert live == ["c", "r"]


def test_a_part_stores_each_output_where_it_is_computed_unless_a_check_follows():
    """``_store_placement``: an output whose value a statement after the part's last check sets
    (last) is stored right after that statement; one set before it (a failed check must leave the
    outputs unwritten), by the check itself, or not by a statement at all (a constant, an input)
    at the end."""
    from codegen.emit.backends import _store_placement

    statements = [
        {"kind": "stage", "target": "dynamics"},
        {"kind": "assign", "target": "a", "code": "2.0*x"},
        {"kind": "assign", "target": "b", "code": "a - 1.0"},
        {"kind": "guard", "target": "b", "code": 1},
        {"kind": "assign", "target": "c", "code": "a*b"},
        {"kind": "assign", "target": "d", "code": "c + 1.0"},
        {"kind": "assign", "target": "c", "code": "c*c"},
    ]
    stores = [{"target": "y", "flat_index": k, "code": code} for k, code in enumerate(["a", "c", "0.0", "b", "d", "x"])]
    after, at_end = _store_placement(statements, stores)
    assert {k: [s["code"] for s in group] for k, group in after.items()} == {5: ["d"], 6: ["c"]}
    assert [s["code"] for s in at_end] == ["a", "0.0", "b", "x"]
    assert _store_placement(statements[:3], stores)[0] == {1: [stores[0]], 2: [stores[3]]}  # no check


def test_a_numba_block_evaluates_cos_and_sin_of_inputs_vectorized_in_a_part_of_their_own():
    """With a vectorized ``FunctionsPart`` (Numba: cos and sin, by the block's own routines), a
    head's call of one on an input is a vectorized part of its own that names the inputs the
    block checks against the routines' bound; the block printer prints such a call as the
    routine, of any other argument as ``math``'s."""
    import sympy as sp

    from codegen.emit.backends import FunctionsPart, _parts
    from codegen.emit.printers import NumbaBlockPrinter, NumbaPrinter

    def own(*names: str) -> FunctionsPart:
        return FunctionsPart(frozenset(names), vectorized=True)

    kernel = _split_kernel("a")
    parts, live = _parts(kernel, kernel["call"], own("cos", "sin"))
    assert [(p["name"], p["per_sample"], p["exact_beyond"]) for p in parts] == [
        ("functions", False, ["a"]),
        ("head", False, []),
        ("root", True, []),
        ("tail", False, []),
    ]
    assert parts[0]["returns"] == ["c"] and live == ["c", "p", "r"]
    assert [p["name"] for p in _parts(kernel, kernel["call"], own("tan"))[0]] == [
        "head",
        "root",
        "tail",
    ]
    computed = _split_kernel("t")
    assert [p["name"] for p in _parts(computed, computed["call"], own("cos"))[0]] == [
        "head",
        "tail",
    ]
    a, b = sp.symbols("a b")
    assert NumbaBlockPrinter().doprint(sp.cos(a) * sp.sin(b)) == "vector_sin(b)*vector_cos(a)"
    assert NumbaBlockPrinter().doprint(sp.cos(a + b)) == NumbaPrinter().doprint(sp.cos(a + b)) == "math.cos(a + b)"
