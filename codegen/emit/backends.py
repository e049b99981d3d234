"""Backends: a printer, a set of templates and the context the templates read.

As in SymForce's backends, templates hold the structure of each file, the printer the math.
Every emitted file of a machine comes from one ``LoweredKernel`` per kernel, so the Numba
module and the C library evaluate the same statements.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import jinja2
import numpy as np

from codegen.emit.lower import LoweredKernel
from codegen.emit.printers import CPrinter, NumbaPrinter
from codegen.emit.quoting import c_comment, c_string, py_comment, py_docstring
from codegen.forward_kinematics import COMPOSITES
from codegen.kernel import Argument
from codegen.ry_solver import RootInInterval

_INSTALLED_TEMPLATES = Path(__file__).resolve().parents[1] / "templates"  # package data of a wheel
TEMPLATES = _INSTALLED_TEMPLATES if _INSTALLED_TEMPLATES.is_dir() else Path(__file__).resolve().parents[2] / "templates"
"""The Jinja2 templates: ``codegen/templates/`` of an installed gtau, ``templates/`` of a checkout."""


def environment() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATES)),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        autoescape=False,
    )
    env.filters["pyrepr"] = repr
    env.filters["pycomment"] = py_comment
    env.filters["pydoc"] = py_docstring
    env.filters["cstring"] = c_string
    env.filters["ccomment"] = c_comment
    env.filters["pytuple"] = lambda values: repr(tuple(values))
    return env


def _shape_text(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join(str(n) for n in shape) + ("," if len(shape) == 1 else "") + ")"


def _index(shape: tuple[int, ...], flat: int) -> str:
    return ", ".join(str(int(i)) for i in np.unravel_index(flat, shape))


@dataclass(frozen=True)
class KernelContext:
    """Everything a template needs of one kernel, printed for one language."""

    name: str
    doc: str
    args: list[dict]
    arguments: list[str]
    batched: list[str]
    shared: list[str]
    batch_call: list[str]
    c_parameters: list[str]
    c_batch_call: list[str]
    loads: list[dict]
    statements: list[dict]
    stores: list[dict]


def _argument_context(a: Argument, direction: str) -> dict:
    return {
        "name": a.name,
        "shape_text": _shape_text(a.shape),
        "batch_shape_text": "(" + ", ".join(["N", *(str(n) for n in a.shape)]) + ")",
        "doc": a.doc,
        "direction": direction,
        "size": a.size,
    }


def kernel_context(kernel: LoweredKernel, printer) -> KernelContext:
    spec = kernel.spec
    shapes = {a.name: a.shape for a in spec.inputs + spec.outputs}
    args = [
        _argument_context(a, direction)
        for direction, group in (("in", spec.inputs), ("out", spec.outputs))
        for a in group
    ]
    names = [a["name"] for a in args]
    shared = [n for n in names if n in spec.batch_shared]
    batched = [n for n in names if n not in spec.batch_shared]
    sizes = {a["name"]: a["size"] for a in args}
    c_parameters = [f"{'const ' if a['direction'] == 'in' else ''}double *GTAU_RESTRICT {a['name']}" for a in args]
    statements: list[dict[str, object]] = []
    for st in kernel.statements:
        if st.kind == "stage":
            statements.append({"kind": "stage", "target": st.target})
        elif st.kind == "assign":
            statements.append({"kind": "assign", "target": st.target, "code": printer.doprint(st.expr)})
        else:
            if st.guard is None:
                raise ValueError(f"guard statement {st.target!r} of {spec.name} carries no guard")
            statements.append(
                {"kind": "guard", "target": st.target, "test": printer.guard_test(st.guard), "code": st.guard.code}
            )
    return KernelContext(
        name=spec.name,
        doc=spec.doc,
        args=args,
        arguments=names,
        batched=batched,
        shared=shared,
        batch_call=[n if n in shared else f"{n}[i]" for n in names],
        c_parameters=c_parameters,
        c_batch_call=[n if n in shared else f"{n} + {sizes[n]} * i" for n in names],
        loads=[
            {"name": leaf, "source": arg, "index": _index(shapes[arg], i), "flat_index": i}
            for leaf, arg, i in kernel.loads
        ],
        statements=statements,
        stores=[
            {"target": arg, "index": _index(shapes[arg], i), "flat_index": i, "code": printer.doprint(e)}
            for arg, i, e in kernel.stores
        ],
    )


def composite_context(kernels: list[LoweredKernel]) -> list[dict]:
    """The joint-space composites (forward kinematics -> joint_motion -> kernel) of a machine."""
    specs = {k.spec.name: k.spec for k in kernels}
    result = []
    for composite in COMPOSITES:
        spec = specs[composite.kernel]
        extra = composite.extra_inputs(spec)
        result.append(
            {
                "name": composite.name,
                "kernel": composite.kernel,
                "doc": composite.doc,
                "extra": [a.name for a in extra],
                "extra_docs": [f"{a.name}: {_shape_text(a.shape)} {a.doc}" for a in extra],
                "outputs": [_argument_context(a, "out") for a in spec.outputs],
            }
        )
    return result


@dataclass(frozen=True)
class Backend:
    """A language: its printer and the templates of the files it emits (name -> template)."""

    name: str
    printer: type
    files: dict[str, str]


NUMBA = Backend("numba", NumbaPrinter, {"{machine}_numba.py": "numba/kernels.py.jinja"})
C = Backend("c", CPrinter, {"{machine}.h": "c/header.h.jinja", "{machine}.c": "c/source.c.jinja"})
BACKENDS = (NUMBA, C)


def render_backend(backend: Backend, context: dict, kernels: list[LoweredKernel]) -> dict[str, str]:
    """The files of ``backend`` for one machine: file name -> text."""
    env = environment()
    printer = backend.printer()
    machine = context["machine"]["name"]
    ctx = dict(context)
    ctx["kernels"] = [kernel_context(k, printer) for k in kernels]
    ctx["composites"] = composite_context(kernels)
    ctx["uses_root"] = any(st.expr is not None and st.expr.has(RootInInterval) for k in kernels for st in k.statements)
    ctx["prefix"] = machine
    ctx["header_file"] = f"{machine}.h"
    ctx["guard_macro"] = f"GTAU_{machine.upper()}_H"
    return {
        pattern.format(machine=machine): env.get_template(template).render(**ctx)
        for pattern, template in backend.files.items()
    }


def render_manifest(manifest: dict) -> str:
    text = json.dumps(manifest, indent=2, sort_keys=True)
    return environment().get_template("manifest.json.jinja").render(manifest_json=text)
