"""Backends: one config per target language (``numba.py``, ``c.py``, ``native.py``, ``numpy.py``).

As in SymForce's ``backends/<language>/``, a backend owns its printer (the math), its templates
(the structure of each file), the support files its emitted code calls
(``gtau_runtime/support/``) and the formatting of kernel arguments in its language. The
machine-level context (kernels lowered once, composites, statuses) is the same for every
backend, so all of them evaluate the same statements.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import jinja2
import numpy as np
import sympy as sp

from codegen.emit.lower import LoweredKernel, Statement, Step
from codegen.emit.quoting import c_comment, c_string, py_comment, py_docstring
from codegen.kernel import Argument

_INSTALLED_TEMPLATES = Path(__file__).resolve().parents[2] / "templates"  # package data of a wheel
TEMPLATES = _INSTALLED_TEMPLATES if _INSTALLED_TEMPLATES.is_dir() else Path(__file__).resolve().parents[3] / "templates"
"""The Jinja2 templates: ``codegen/templates/`` of an installed gtau, ``templates/`` of a checkout."""


def environment() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATES)),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        autoescape=False,
        extensions=["jinja2.ext.do"],
    )
    env.filters["pyrepr"] = repr
    env.filters["pycomment"] = py_comment
    env.filters["pydoc"] = py_docstring
    env.filters["cstring"] = c_string
    env.filters["ccomment"] = c_comment
    env.filters["pytuple"] = lambda values: repr(tuple(values))
    return env


def shape_text(shape: tuple[int | str, ...]) -> str:
    """A shape as Python writes it: ``(3,)``, ``(6, 4)``, ``(N, 6)``."""
    return "(" + ", ".join(str(n) for n in shape) + ("," if len(shape) == 1 else "") + ")"


def _index(shape: tuple[int, ...], flat: int) -> str:
    return ", ".join(str(int(i)) for i in np.unravel_index(flat, shape))


def support_sha256(name: str) -> str:
    """The sha256 of support file ``name`` of ``gtau_runtime/support/``: generated code records
    the version of the support it calls."""
    return hashlib.sha256(resources.files("gtau_runtime.support").joinpath(name).read_bytes()).hexdigest()


def argument_context(a: Argument, direction: str) -> dict:
    return {
        "name": a.name,
        "entries": [_index(a.shape, i) for i in range(a.size)],
        "shape": list(a.shape),
        "shape_text": shape_text(a.shape),
        "batch_shape_text": "(" + ", ".join(["N", *(str(n) for n in a.shape)]) + ")",
        "doc": a.doc,
        "direction": direction,
        "size": a.size,
    }


def signature_context(kernel: LoweredKernel) -> dict[str, Any]:
    """A kernel's name, documentation and arguments, without its math (what a backend that only
    calls the kernels of another needs)."""
    spec = kernel.spec
    args = [
        argument_context(a, direction)
        for direction, group in (("in", spec.inputs), ("out", spec.outputs))
        for a in group
    ]
    names = [a["name"] for a in args]
    return {
        "name": spec.name,
        "doc": spec.doc,
        "args": args,
        "arguments": names,
        "input_names": [a.name for a in spec.inputs],
        "output_names": [a.name for a in spec.outputs],
        "shared": [n for n in names if n in spec.batch_shared],
        "batched": [n for n in names if n not in spec.batch_shared],
    }


def _statement_context(st: Statement, printer: Any, block_printer: Any | None) -> dict[str, Any]:
    """One statement printed (``kernel_context``)."""
    if st.kind == "stage":
        return {"kind": "stage", "target": st.target, "step": st.step}
    if st.kind == "assign":
        if st.expr is None:
            raise ValueError(f"assign statement {st.target!r} of step {st.step} carries no expression")
        code = block_code = printer.doprint(st.expr)
        if block_printer is not None and any(
            f.func.__name__ in block_printer.vector_functions for f in st.expr.atoms(sp.Function)
        ):
            block_code = block_printer.doprint(st.expr)
        return {
            "kind": "assign",
            "target": st.target,
            "code": code,
            "block_code": block_code,
            "uses": sorted(s.name for s in st.expr.free_symbols),
            "step": st.step,
        }
    if st.guard is None:
        raise ValueError(f"guard statement {st.target!r} of step {st.step} carries no guard")
    return {
        "kind": "guard",
        "target": st.target,
        "test": printer.guard_test(st.guard),
        "mask": printer.guard_test(st.guard, branch_free=True),
        "code": st.guard.code,
        "safe": printer.doprint(sp.Rational(repr(st.guard.safe_value))),
        "uses": [st.target],
        "step": st.step,
    }


def step_context(step: Step, printer: Any, block_printer: Any | None = None) -> dict[str, Any]:
    """A step (``codegen.emit.lower.Step``) printed: its statements, what it takes and returns,
    whether it ``checks`` (has a guard), and ``vector``, whether a statement has a ``block_code``
    of its own (then its function takes a flag choosing it)."""
    statements = [_statement_context(st, printer, block_printer) for st in step.statements]
    return {
        "name": step.name,
        "stages": list(step.stages),
        "kernels": list(step.kernels),
        "statements": statements,
        "inputs": list(step.inputs),
        "returns": list(step.returns),
        "checks": step.checks,
        "vector": any(st["kind"] == "assign" and st["block_code"] != st["code"] for st in statements),
        "size": sum(st["kind"] != "stage" for st in statements),
    }


def step_calls(statements: list[dict[str, Any]], steps: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """``statements`` (a kernel's, or a part's of them) as the steps they run: each run of one
    step's statements that is the whole step is a ``call`` of its function, a run that is part of
    one (where a kernel's parts cut a step) ``inline``; each with its ``step`` (context), its
    ``statements`` and where they are in ``statements`` (``first``, ``stop``)."""
    runs: list[tuple[int, list[dict[str, Any]]]] = []
    for k, st in enumerate(statements):
        if runs and runs[-1][1][0]["step"] == st["step"]:
            runs[-1][1].append(st)
        else:
            runs.append((k, [st]))
    calls = []
    for first, run in runs:
        step = steps[run[0]["step"]]
        whole = sum(st["kind"] != "stage" for st in run) == step["size"]
        calls.append(
            {
                "kind": "call" if whole else "inline",
                "step": step,
                "statements": run,
                "first": first,
                "stop": first + len(run),
            }
        )
    return calls


def kernel_context(
    kernel: LoweredKernel, printer: Any, steps: dict[str, dict[str, Any]] | None = None, block_printer: Any = None
) -> dict[str, Any]:
    """Everything a template needs of one kernel (``signature_context``), its math printed by
    ``printer`` (and each assign statement's as a block loop evaluates it vectorized,
    ``block_code``: by ``block_printer`` where it calls one of its ``vector_functions``, else the
    same), taken from the printed ``steps`` (``step_context`` by name) where given, and the steps it
    calls (``step_calls``); a backend's ``arguments`` adds the argument formatting of its language."""
    spec = kernel.spec
    shapes = {a.name: a.shape for a in spec.inputs + spec.outputs}
    if steps is None:
        steps = {}
        for st in kernel.statements:
            steps.setdefault(st.step, {"statements": [], "size": 0})
            steps[st.step]["statements"].append(_statement_context(st, printer, block_printer))
            steps[st.step]["size"] += st.kind != "stage"
    statements = [st for name in kernel.steps for st in steps[name]["statements"]]
    return {
        **signature_context(kernel),
        "loads": [
            {"name": leaf, "source": arg, "index": _index(shapes[arg], i), "flat_index": i}
            for leaf, arg, i in kernel.loads
        ],
        "statements": statements,
        "steps": step_calls(statements, steps),
        "step_contexts": steps,
        "operations": kernel.operations,
        **_iterative_split(kernel),
        "stores": [
            {
                "target": arg,
                "index": _index(shapes[arg], i),
                "flat_index": i,
                "code": printer.doprint(e),
                "constant": not e.free_symbols,
            }
            for arg, i, e in kernel.stores
        ],
    }


def _iterative_split(kernel: LoweredKernel) -> dict[str, Any]:
    """Where a kernel calls a helper that loops per sample (``iterative``, the rY root): ``split``,
    the index of the statement after the last such call (None without one), and ``live``, the
    values computed before it that the statements after it use; ``head_inputs`` and ``tail_inputs``,
    the names each part uses. A branch-free batch loop runs the statements before ``split`` per
    sample and the rest vectorized; where there is one call, ``call`` describes it, for a backend
    that also vectorizes the statements before it (the call alone per sample): its index, the
    values the statements before it give the call or the statements after it
    (``head_returns``), the names the call uses (``inputs``), of which
    ``live`` come from before it, and its value (``returns``)."""
    calls = [
        k
        for k, st in enumerate(kernel.statements)
        if st.expr is not None and any(getattr(f, "iterative", False) for f in st.expr.atoms(sp.Function))
    ]
    if not calls:
        return {"split": None, "live": [], "head_inputs": [], "tail_inputs": _used(kernel, 0), "call": None}
    split = calls[-1] + 1
    before = [st.target for st in kernel.statements[:split] if st.kind == "assign"]
    used = _used(kernel, split)
    call = None
    if len(calls) == 1:
        index = calls[0]
        defined = [st.target for st in kernel.statements[:index] if st.kind == "assign"]
        call_used = _used(kernel, index, index + 1)
        call = {
            "index": index,
            "head_returns": [name for name in defined if name in call_used or name in used],
            "inputs": call_used,
            "live": [name for name in defined if name in call_used],
            "returns": [kernel.statements[index].target],
        }
    return {
        "split": split,
        "live": [name for name in before if name in used],
        "head_inputs": _used(kernel, 0, split),
        "tail_inputs": used,
        "call": call,
    }


def _used(kernel: LoweredKernel, start: int, stop: int | None = None) -> list[str]:
    """The names the statements ``start:stop`` use (with the stores when ``stop`` is None)."""
    used: set[str] = set()
    for st in kernel.statements[start:stop]:
        if st.expr is not None:
            used |= {s.name for s in st.expr.free_symbols}
        if st.guard is not None:
            used.add(st.target)
    if stop is None:
        for _, _, expr in kernel.stores:
            used |= {s.name for s in expr.free_symbols}
    return sorted(used)


BLOCK_DOUBLES = 4096
"""A branch-free block's rows of inputs, outputs and statuses hold about this many doubles (32
KiB: the L1 data cache of most x86 cores). Measured (3-DOF Numba kernels, one thread, on a
32-KiB-L1 host): the inverse and forward dynamics run 1.3-1.5x faster in blocks of 256 samples
(32 KiB) than of 512 (64 KiB, this constant's value before), the mass matrix and regressor and
the 5-DOF kernels the same within 3 %."""
MIN_BLOCK, MAX_BLOCK = 32, 512
"""Samples per block: at least four 8-wide vectors (the 5-DOF regressor ran 10 % slower in blocks
of 16 than of 32, though its rows take more than 32 KiB then), at most where the gain ends."""
MAX_BLOCK_DOUBLES = 8192
"""A block's rows never take more than this many doubles (64 KiB, on the C kernels' stack) unless
16 samples' do: a kernel with more rows than fit MIN_BLOCK samples in it runs blocks of 16."""
OPERATIONS_PER_OUTPUT = 8
"""A kernel is blocked when it has at least this many operations per output: one with fewer (the
Jacobians, the residual kernels) mostly moves memory, and a block's copies only add to that."""


NOT_FINITE_INPUT, NOT_FINITE_RESULT = 301, 302
BLOCK_STATUS = {
    NOT_FINITE_INPUT: "an input entry is not finite (NaN or infinite)",
    NOT_FINITE_RESULT: "a result is not finite (a numerically singular pose or overflow)",
}
"""Statuses a branch-free block gives a sample that passed every domain check (those keep their
codes): a non-finite entry of a batched input (any, used or not), else of a result. A batch whose
statuses are all 0 therefore needs no scan of its inputs or outputs (the runtime's fast path)."""


def called_functions(code: str) -> set[str]:
    """The names of the functions a statement's printed ``code`` calls."""
    return set(re.findall(r"\b([A-Za-z_]\w*)\(", code))


@dataclass(frozen=True)
class FunctionsPart:
    """Which of a head's calls on the inputs a block runs ahead of the rest of its head, in a
    part of its own (``functions``): with ``vectorized``, the calls of ``functions`` (Numba: cos
    and sin, which the block evaluates by routines of its own that vectorize; the part is
    vectorized and names the inputs the block checks against those routines' bound), else the
    calls of any function outside them (C: the functions the compiler vectorizes, sqrt and
    fabs, and not cos or sin without a vector math library; the part runs per sample)."""

    functions: frozenset[str]
    vectorized: bool

    def takes(self, called: set[str]) -> bool:
        """Whether a statement that calls ``called`` belongs to the part."""
        return bool(called & self.functions) if self.vectorized else not called <= self.functions

    @property
    def calls(self) -> str:
        """The calls the part holds, for its function's docstring."""
        if self.vectorized:
            return " and ".join(sorted(self.functions))
        return "functions the compiler does not vectorize,"


def block_layout(
    kernel: dict[str, Any],
    vectorizable: bool = True,
    probes: bool = False,
    separate_call: bool = False,
    distinct_results: bool = False,
    functions_part: FunctionsPart | None = None,
) -> dict[str, Any]:
    """The branch-free block loop of a kernel context (the same in every backend that has one):
    whether it is blocked (enough work per output, and ``vectorizable`` in the backend's
    language), the loads of its batched and shared inputs, its parts (``_parts``: with
    ``separate_call``, a helper call that loops per sample is a part of its own, so that the
    statements before it vectorize too; with ``functions_part``, the head's calls it takes on
    the inputs are a part of their own too), the values the parts pass on (``live``), its samples
    per block (with one more row where the block ``probes`` its inputs for non-finite entries;
    the results' probe is a sum over their rows in the loop that sets the statuses) and the KiB
    its rows take; the rows of its results (``_result_rows``: one per store, or with
    ``distinct_results`` one per distinct value that is not a constant)."""
    parts, live = _parts(kernel, kernel["call"] if separate_call else None, functions_part)
    block_loads = [load for load in kernel["loads"] if load["source"] not in kernel["shared"]]
    result_rows, store_rows = _result_rows(kernel["stores"], distinct_results)
    # inputs, outputs, status codes, live values (and the probe of the inputs)
    rows = len(block_loads) + len(result_rows) + 1 + len(live) + probes
    block = min(MAX_BLOCK, 2 ** int(math.log2(BLOCK_DOUBLES / rows)))
    if block < MIN_BLOCK:
        block = MIN_BLOCK if rows * MIN_BLOCK <= MAX_BLOCK_DOUBLES else MIN_BLOCK // 2
    return {
        "blocked": vectorizable and len(kernel["stores"]) * OPERATIONS_PER_OUTPUT <= kernel["operations"],
        "block_loads": block_loads,
        "shared_loads": [load for load in kernel["loads"] if load["source"] in kernel["shared"]],
        "block": block,
        "block_kib": math.ceil(rows * block * 8 / 1024),
        "block_name": f"{kernel['name'].upper()}_BLOCK",
        "parts": parts,
        "live": live,
        "outputs": _outputs(kernel),
        "result_rows": result_rows,
        "store_rows": store_rows,
    }


def _result_rows(stores: list[dict[str, Any]], distinct: bool) -> tuple[list[int], list[int | None]]:
    """The block's rows of results: ``result_rows``, for each row the number of the store whose
    value it holds, and ``store_rows``, for each store its row (None for a constant, which the
    block writes as such). One row per store; with ``distinct``, one per distinct value that is not
    a constant (the symmetric mass matrix's repeated entries, the regressor's zeros): fewer rows
    to write, probe and copy out."""
    if not distinct:
        return list(range(len(stores))), list(range(len(stores)))
    row_of_code: dict[str, int] = {}
    result_rows: list[int] = []
    store_rows: list[int | None] = []
    for number, store in enumerate(stores):
        if store["constant"]:
            store_rows.append(None)
            continue
        if store["code"] not in row_of_code:
            row_of_code[store["code"]] = len(result_rows)
            result_rows.append(number)
        store_rows.append(row_of_code[store["code"]])
    return result_rows, store_rows


def _parts(
    kernel: dict[str, Any],
    call: dict[str, Any] | None,
    functions_part: FunctionsPart | None = None,
) -> tuple[list[dict[str, Any]], list[str]]:
    """The statements of a blocked kernel as the functions that hold them, shared by its
    single-sample kernel (which returns at the first failed check) and its block loop (which
    records it and goes on with a safe value), and the values they pass on (``live``, in order).
    One part, ``statements``; or where a helper loops per sample, ``head`` (through the helper's
    call, per sample) and ``tail`` (the rest, vectorized); or with the lone ``call`` of
    ``_iterative_split`` separate, ``head`` (the statements before it, vectorized), ``root`` (the
    call, per sample) and ``tail``; with ``functions_part`` too, ``functions`` first: the head's
    calls it takes, on the inputs (``_separate_calls``; per sample, or where it is ``vectorized``,
    in the block's ``block_code``, with ``exact_beyond``, its inputs, which the block checks
    against the routines' bound, to compute a sample beyond it as the single-sample kernel does),
    unless a head statement makes such a call on a computed value (then the head runs per sample
    through the call, as without ``call``). Each part has a ``doc``, its ``inputs`` (the loads its
    statements use), ``live`` (the values it takes from earlier parts), whether it ``checks`` (has
    a guard: else its status is the one it was given), ``parameters`` (the names of its function's
    arguments after the status flags: the inputs, then the live values), ``results`` (``stores``:
    the outputs; ``live``: the values it ``returns``) and whether it runs ``per_sample`` in the
    block (else vectorized); a ``stores`` part also where its stores go (``_store_placement``)."""

    def part(name: str, doc: str, statements: list, used: list[str], live: list[str], **rest: Any) -> dict[str, Any]:
        inputs = [load for load in kernel["loads"] if load["name"] in set(used)]
        parameters = [load["name"] for load in inputs] + live
        if rest.get("results") == "stores":
            rest["stores_after"], rest["stores_at_end"] = _store_placement(statements, kernel["stores"])
        return {
            "name": name,
            "doc": doc,
            "statements": statements,
            "steps": step_calls(statements, kernel["step_contexts"]),
            "inputs": inputs,
            "live": live,
            "parameters": parameters,
            "results": "live",
            "returns": [],
            "per_sample": False,
            "exact_beyond": [],
            "checks": any(st["kind"] == "guard" for st in statements),
            "stores_after": {},
            "stores_at_end": [],
        } | rest

    split, statements = kernel["split"], kernel["statements"]
    tail = "The statements after the helper that loops per sample"
    if split is None:
        return [part("statements", "The statements", statements, kernel["tail_inputs"], [], results="stores")], []
    pulled: list[int] = []
    if call is not None and functions_part is not None:
        found = _separate_calls(kernel, statements[: call["index"]], functions_part)
        call, pulled = (None, []) if found is None else (call, found)
    if call is None:
        live = kernel["live"]
        return [
            part(
                "head",
                "The statements through the helper that loops per sample",
                statements[:split],
                kernel["head_inputs"],
                [],
                returns=live,
                per_sample=True,
            ),
            part("tail", tail, statements[split:], kernel["tail_inputs"], live, results="stores"),
        ], live
    index = call["index"]
    functions = [statements[k]["target"] for k in pulled]
    head = _without_empty_stages([st for k, st in enumerate(statements[:index]) if k not in pulled])
    head_returns = [name for name in call["head_returns"] if name not in functions]
    live = functions + head_returns + call["returns"]
    tail_live = [name for name in live if name in kernel["tail_inputs"]]
    parts = []
    if pulled:
        stage = next(st for st in reversed(statements[: pulled[0]]) if st["kind"] == "stage")
        uses = sorted({name for k in pulled for name in statements[k]["uses"]})
        assert functions_part is not None
        vectorized = functions_part.vectorized
        parts.append(
            part(
                "functions",
                f"The calls of {functions_part.calls} on the inputs",
                [stage] + [statements[k] for k in pulled],
                uses,
                [],
                returns=functions,
                per_sample=not vectorized,
                exact_beyond=uses if vectorized else [],
            )
        )
    head_uses = {name for st in head if st["kind"] != "stage" for name in st["uses"]}
    return [
        *parts,
        part(
            "head",
            "The statements before the helper that loops per sample",
            head,
            sorted(head_uses),
            [name for name in functions if name in head_uses],
            returns=head_returns,
        ),
        part(
            "root",
            "The call of the helper that loops per sample",
            statements[index : index + 1],
            call["inputs"],
            call["live"],
            returns=call["returns"],
            per_sample=True,
        ),
        part(
            "tail",
            tail,
            statements[index + 1 :],
            kernel["tail_inputs"],
            tail_live,
            results="stores",
        ),
    ], live


def _store_placement(
    statements: list[dict[str, Any]], stores: list[dict[str, Any]]
) -> tuple[dict[int, list[dict[str, Any]]], list[dict[str, Any]]]:
    """Where the part holding ``statements`` writes its outputs: ``stores_after`` (by the index of
    a statement, the stores of the values it sets last, when no check follows it: a failed check
    leaves the outputs unwritten) and ``stores_at_end``, the rest (constants, inputs, and values
    a later check could still fail). Stored as soon as computed, a value need not be held, in a
    register or spilled, to the end of the statements (in the 3-DOF C regressor's block loop, 51
    values: its batch took 1.05x as long with all its stores at the end)."""
    checks = [k for k, st in enumerate(statements) if st["kind"] == "guard"]
    last_check = checks[-1] if checks else -1
    last = {st["target"]: k for k, st in enumerate(statements) if st["kind"] != "stage"}
    after: dict[int, list[dict[str, Any]]] = {}
    at_end = []
    for store in stores:
        k = last.get(store["code"], -1)
        if k > last_check:
            after.setdefault(k, []).append(store)
        else:
            at_end.append(store)
    return after, at_end


def _separate_calls(
    kernel: dict[str, Any], head: list[dict[str, Any]], functions_part: FunctionsPart
) -> list[int] | None:
    """The indices of the ``head`` statements whose calls ``functions_part`` takes, each on inputs
    alone (loads no check replaces), so that they can run ahead of the rest of the head; None
    where one uses a computed value."""
    inputs = {load["name"] for load in kernel["loads"]} - {st["target"] for st in head if st["kind"] == "guard"}
    found = []
    for k, st in enumerate(head):
        if st["kind"] != "assign" or not functions_part.takes(called_functions(st["code"])):
            continue
        if not set(st["uses"]) <= inputs:
            return None
        found.append(k)
    return found


def _without_empty_stages(statements: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``statements`` without the stage markers whose stage has no statement left."""
    kept = []
    for k, st in enumerate(statements):
        following = statements[k + 1] if k + 1 < len(statements) else None
        if st["kind"] == "stage" and (following is None or following["kind"] == "stage"):
            continue
        kept.append(st)
    return kept


def _outputs(kernel: dict[str, Any]) -> list[dict[str, Any]]:
    """The output arguments in store order, each with ``first``, the number of its first store:
    a kernel stores every entry of each output, in order (checked), so entry i of output ``name``
    is store ``first + i``."""
    outputs: list[dict[str, Any]] = []
    for number, store in enumerate(kernel["stores"]):
        if not outputs or outputs[-1]["name"] != store["target"]:
            outputs.append({"name": store["target"], "first": number})
        if store["flat_index"] != number - outputs[-1]["first"]:
            raise ValueError(f"{kernel['name']}: store {number} of {store['target']} is out of order")
    if len({o["name"] for o in outputs}) != len(outputs):
        raise ValueError(f"{kernel['name']}: an output's stores are not together")
    return outputs


def _no_arguments(_: Any) -> dict[str, Any]:
    return {}


@dataclass(frozen=True)
class Backend:
    """A target language: its printer, the templates of the files it emits (file name pattern
    -> template), the support files of ``gtau_runtime/support/`` its code calls,
    ``arguments(kernel context) -> extra fields`` (argument lists in its syntax)."""

    name: str
    printer: type
    files: dict[str, str]
    support: tuple[str, ...] = ()
    arguments: Callable[[dict[str, Any]], dict[str, Any]] = field(default=_no_arguments)
    block_printer: type | None = None
    """The printer of the statements a block loop evaluates vectorized, where they differ
    (``kernel_context``'s ``block_code``)."""
    machine_context: Callable[[str], dict[str, Any]] = field(default=_no_arguments)
    """Fields of the file context in this language for a machine name (e.g. C's include guard)."""
    prints_math: bool = True
    """False for a backend whose files only call another backend's kernels (the native module):
    its kernel contexts hold their signatures only (``signature_context``), nothing is printed."""

    def file_names(self, machine: str) -> list[str]:
        """The names of the files this backend writes for ``machine``."""
        return [pattern.format(machine=machine) for pattern in self.files]

    def render(self, context: dict, kernels: list[LoweredKernel], steps: list[Step]) -> dict[str, str]:
        """The files of this backend for one machine: file name -> text. ``steps`` are the
        kernels' steps (``codegen.emit.lower.lower_file``): a function each, in file order, where a
        kernel or a part of one calls it whole."""
        env = environment()
        printer = self.printer()
        block_printer = self.block_printer() if self.block_printer else None
        machine = context["machine"]["name"]
        ctx = dict(context)
        ctx["kernels"] = []
        printed = {s.name: step_context(s, printer, block_printer) for s in steps} if self.prints_math else {}
        called: set[str] = set()
        for k in kernels:
            if not self.prints_math:
                ctx["kernels"].append(signature_context(k))
                continue
            kernel = kernel_context(k, printer, printed, block_printer)
            kernel.update(self.arguments(kernel))
            runs = [c for part in kernel["parts"] for c in part["steps"]] if kernel.get("blocked") else kernel["steps"]
            called |= {c["step"]["name"] for c in runs if c["kind"] == "call"}
            ctx["kernels"].append(kernel)
        ctx["steps"] = [printed[s.name] for s in steps if s.name in called]
        ctx["support"] = {name: support_sha256(name) for name in self.support}
        ctx["prefix"] = machine
        ctx.update(self.machine_context(machine))
        return {
            pattern.format(machine=machine): env.get_template(template).render(**ctx)
            for pattern, template in self.files.items()
        }


def render_manifest(manifest: dict) -> str:
    text = json.dumps(manifest, indent=2, sort_keys=True)
    return environment().get_template("manifest.json.jinja").render(manifest_json=text)


def _backends() -> dict[str, Backend]:
    from codegen.emit.backends import c, native, numba, numpy

    return {b.name: b for b in (numba.BACKEND, c.BACKEND, native.BACKEND, numpy.BACKEND)}


BACKENDS: dict[str, Backend] = _backends()
"""The backends by name, in emission order."""
