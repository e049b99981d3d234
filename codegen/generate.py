"""Regenerate ``generated/<geometry>/`` from a geometry file, and check it is up to date.

    python -m codegen generate [--geometry FILE] [--out DIR]
    python -m codegen check [--geometry FILE ...] [--out DIR]

``generate`` derives every machine the geometry supports, lowers and renders its kernels and
writes the folder ``<out>/<geometry stem>/`` all at once (files are staged in a temporary
folder and moved into place, so a failure leaves the previous output untouched). ``check``
regenerates into a temporary folder and diffs it against the committed one.
"""

from __future__ import annotations

import difflib
import glob
import hashlib
import importlib.metadata
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import sympy as sp

from codegen import __version__, barycentric, calibration, six_coordinate
from codegen.emit.backends import (
    BACKENDS,
    BLOCK_STATUS,
    NOT_FINITE_INPUT,
    NOT_FINITE_RESULT,
    TEMPLATES,
    argument_context,
    render_manifest,
    shape_text,
)
from codegen.emit.lower import LoweredKernel, Step, lower_file
from codegen.emit.printers import float_literal
from codegen.forward_kinematics import (
    CHUNK,
    COMPOSITES,
    RESIDUAL_TOLERANCE,
    ROUND_TRIP_TOLERANCE,
    SOLVER_OUTPUTS,
    SOLVER_STATUS,
)
from codegen.geometry import Geometry, GeometryError, load_geometry
from codegen.graph import stage_listener
from codegen.link_dynamics import BARYCENTRIC_FIELDS
from codegen.machines import LINKS, MACHINES, Machine
from codegen.ry_solver import RootInInterval
from codegen.workspace_check import check_workspace
from gtau_runtime import _files, _generated, _seal

ROOT = Path(__file__).resolve().parents[1]
CHECKOUT = (ROOT / "pyproject.toml").is_file() and (ROOT / "geometry").is_dir()
"""True when running from a gtau checkout (whose ``generated/`` holds the committed kernels);
an installed codegen has no defaults for ``--geometry`` and ``--out``."""
DEFAULT_GEOMETRY = ROOT / "geometry" / "gantry_tau.toml" if CHECKOUT else None
DEFAULT_OUT = ROOT / "generated" if CHECKOUT else None


@dataclass
class Report:
    """Timings (s) and operation counts of one generation, for the closing table."""

    rows: list[tuple[str, str, int, int]] = field(default_factory=list)
    """(machine, kernel, operations, the steps it calls)."""
    stages: list[tuple[str, float]] = field(default_factory=list)
    workspace: list[str] = field(default_factory=list)
    """Per machine, what the generated IK makes of the ``[workspace]`` box (``workspace_check``)."""
    progress: Callable[[str, str, float | None], None] | None = None
    """Live display: called with (machine, step, None) when a step starts and (machine, step,
    seconds) when it ends; steps are the derivation stages, the lowering, emission."""

    def notify(self, machine: str, step: str, seconds: float | None = None) -> None:
        if self.progress is not None:
            self.progress(machine, step, seconds)

    def print(self, stream=sys.stdout) -> None:
        for line in self.workspace:
            print(f"  {line}", file=sys.stderr if "unreachable" in line else stream)
        for stage, seconds in self.stages:
            print(f"  {stage:<72s} {seconds:7.2f} s", file=stream)
        print(f"  {'machine':<10s} {'kernel':<26s} {'operations':>10s} {'steps':>6s}", file=stream)
        for machine, kernel, ops, steps in self.rows:
            print(f"  {machine:<10s} {kernel:<26s} {ops:>10d} {steps:>6d}", file=stream)


def generator_versions() -> dict[str, str]:
    return {
        "gtau_codegen": __version__,
        "sympy": importlib.metadata.version("sympy"),
        "jinja2": importlib.metadata.version("jinja2"),
    }


SOURCE_RUNTIME_MODULES = ("_files.py", "_seal.py")
"""The runtime's modules the generator's output depends on (bounded reading, the seals)."""


@cache
def sources_sha256() -> str:
    """The sha256 of everything the generator reads besides the geometry and its pinned
    libraries: its own modules, the templates and ``SOURCE_RUNTIME_MODULES``, by name relative to
    their folder (the same in a checkout and an installed wheel). A kernel folder whose manifest
    names it and the geometry's sha256 is up to date (``up_to_date``)."""
    package = Path(__file__).resolve().parent
    named = [(f"codegen/{p.relative_to(package)}", p) for p in package.rglob("*.py")]
    named = [(name, p) for name, p in named if not name.startswith("codegen/templates/")]
    named += [(f"templates/{p.relative_to(TEMPLATES)}", p) for p in TEMPLATES.rglob("*") if p.is_file()]
    runtime = Path(_seal.__file__).resolve().parent
    named += [(f"gtau_runtime/{name}", runtime / name) for name in SOURCE_RUNTIME_MODULES]
    digest = hashlib.sha256()
    for name, path in sorted(named):
        if "__pycache__" in Path(name).parts:
            continue
        digest.update(f"{name}\0{hashlib.sha256(path.read_bytes()).hexdigest()}\n".encode())
    return digest.hexdigest()


def _header(geometry: Geometry) -> dict[str, str]:
    v = generator_versions()
    versions = f"gtau codegen {v['gtau_codegen']} (sympy {v['sympy']}, jinja2 {v['jinja2']})"
    return {
        "line1": f"Generated by {versions}. Do not edit.",
        "line2": f"Geometry {geometry.path.name}, sha256 {geometry.sha256}. "
        f"Regenerate with `gtau generate --geometry {geometry.path.name}` (in the gtau checkout: `make generate`).",
    }


def _machine_context(geometry: Geometry, machine: Machine) -> dict:
    return {
        "name": machine.name,
        "title": machine.title,
        "guards": machine.model.graph.guards,
        "statuses": statuses(machine),
        "parameters": list(machine.model.parameter_names),
        "nominal": [float_literal(geometry.inertial[name]) for name in machine.model.parameter_names],
    }


def statuses(machine: Machine) -> list[dict]:
    """Every status a machine's kernels return: domain checks, the solver's, then the blocks'."""
    guards = [{"code": g.code, "message": g.message} for g in machine.model.graph.guards]
    others = SOLVER_STATUS | BLOCK_STATUS
    if any(g["code"] in others for g in guards):
        raise ValueError(f"{machine.name}: domain-check codes collide with the solver's and blocks' {sorted(others)}")
    return guards + [{"code": code, "message": message} for code, message in others.items()]


def _manifest_entry(geometry: Geometry, machine: Machine, lowered: list[LoweredKernel], files: list[str]) -> dict:
    kernels = {}
    specs = {spec.name: spec for spec in machine.kernels}
    for k in lowered:
        kernels[k.spec.name] = {
            "doc": k.spec.doc,
            "inputs": [
                {"name": a.name, "shape": list(a.shape), "doc": a.doc, "entries": [str(e) for e in a.entries]}
                for a in k.spec.inputs
            ],
            "outputs": [{"name": a.name, "shape": list(a.shape), "doc": a.doc} for a in k.spec.outputs],
            "batch_shared": list(k.spec.batch_shared),
            "operations": k.operations,
            "stage_operations": k.stage_operations,
            "guards": [g.code for g in k.guards],
            "geometry_sha256": geometry.sha256,
        }
    return {
        "title": machine.title,
        "ry_method": machine.ry_method,
        "coordinates": list(machine.model.coordinate_names),
        "actuators": list(machine.actuators),
        "links": list(LINKS),
        "variant": {
            "platform_angles": list(machine.variant.platform_angles),
            "telescopic": list(machine.variant.telescopic),
            "newton_links": list(machine.variant.newton_links),
        },
        "parameters": [
            {"name": name, "nominal": float(geometry.inertial[name])} for name in machine.model.parameter_names
        ],
        "barycentric": _barycentric_entry(geometry, machine),
        "status": {str(s["code"]): s["message"] for s in statuses(machine)},
        "not_finite": {"input": NOT_FINITE_INPUT, "result": NOT_FINITE_RESULT},
        "limits": {"leg_condition": geometry.leg_condition, "robot_condition": geometry.robot_condition},
        "forward_kinematics": {
            "pose": list(machine.forward_kinematics.pose_names),
            "newton_rows": [LINKS[i] for i in machine.forward_kinematics.newton_rows],
            "search_bounds": [list(b) for b in zip(machine.forward_kinematics.lower, machine.forward_kinematics.upper)],
            "seeds": [list(s) for s in machine.forward_kinematics.seeds],
            "residual_tolerance": RESIDUAL_TOLERANCE,
            "round_trip_tolerance": ROUND_TRIP_TOLERANCE,
            "chunk": CHUNK,
            "outputs": [{"name": name, "shape": list(shape)} for name, shape in SOLVER_OUTPUTS],
            "composites": {
                c.name: {"kernel": c.kernel, "extra": [a.name for a in c.extra_inputs(specs[c.kernel])]}
                for c in COMPOSITES
            },
        },
        "calibration": calibration.manifest_entry(geometry, machine.variant),
        "kernels": kernels,
        "files": files,
    }


def _barycentric_entry(geometry: Geometry, machine: Machine) -> dict:
    """The barycentric parameters: bodies with their frames, names, and the map from the named ones."""
    mapping = barycentric.from_named(geometry, machine.variant)
    nominal = mapping * sp.Matrix([geometry.inertial[name] for name in machine.model.parameter_names])
    return {
        "bodies": [
            {"name": body, "frame": frame, "parameters": [f"{body}_{f}" for f in BARYCENTRIC_FIELDS]}
            for body, frame in barycentric.body_frames(machine.variant).items()
        ],
        "parameters": [
            {"name": name, "nominal": float(value)}
            for name, value in zip(barycentric.regression_names(machine.variant), nominal)
        ],
        "from_named": [[float(v) for v in mapping.row(i)] for i in range(mapping.rows)],
    }


def _geometry_entry(geometry: Geometry) -> dict:
    return {
        "file": geometry.path.name,
        "name": geometry.name,
        "sha256": geometry.sha256,
        "gravity": float(geometry.gravity),
        "workspace": {k: list(v) for k, v in geometry.workspace.items()},
        "links": {
            name: {
                "track": link.track,
                "carriage": [float(v) for v in link.carriage],
                "platform": [float(v) for v in link.platform],
                "length": float(link.length),
                "body": link.body,
            }
            | ({"carriage_offset": float(link.carriage_offset)} if link.carriage_offset else {})
            for name, link in sorted(geometry.links.items())
        },
    } | ({"encoder_offsets": [float(v) for v in geometry.encoder_offsets]} if any(geometry.encoder_offsets) else {})


@dataclass
class DerivedMachine:
    """A machine derived and lowered, ready to emit: its kernels, the template context and its
    manifest entry (which lists the files ``emit`` writes)."""

    name: str
    lowered: list[LoweredKernel]
    steps: list[Step]
    context: dict
    entry: dict


def derive_machine(geometry: Geometry, name: str, report: Report) -> DerivedMachine:
    """Derive and lower machine ``name`` of ``geometry``, with its manifest entry."""
    t0 = time.perf_counter()
    with stage_listener(lambda event, stage, seconds: report.notify(name, stage, seconds)):
        machine = MACHINES[name](geometry)
    method = machine.ry_method.split(" (")[0]
    report.stages.append((f"{name}: derivation, rY by {method}", time.perf_counter() - t0))
    for stage, seconds in machine.model.graph.stage_seconds.items():
        report.stages.append((f"    {stage}", seconds))
    t1 = time.perf_counter()
    report.notify(name, "lowering")
    lowered, steps = lower_file([(spec.graph or machine.model.graph, spec) for spec in machine.kernels])
    report.stages.append((f"{name}: lowering ({len(steps)} steps)", time.perf_counter() - t1))
    report.notify(name, "lowering", report.stages[-1][1])
    for kernel in lowered:
        report.rows.append((name, kernel.spec.name, kernel.operations, len(kernel.steps)))
    fk = machine.forward_kinematics.context()
    context: dict[str, object] = {
        "header": _header(geometry),
        "geometry": _geometry_entry(geometry),
        "machine": _machine_context(geometry, machine),
        "fk": fk,
        "not_finite_input": NOT_FINITE_INPUT,
        "not_finite_result": NOT_FINITE_RESULT,
    }
    composites = _composite_context(lowered)
    context["composites"] = composites
    context["solvers"] = _solver_context(composites, lowered, fk)
    context["uses_root"] = any(
        st.expr is not None and st.expr.has(RootInInterval) for k in lowered for st in k.statements
    )
    files = sorted(file for backend in BACKENDS.values() for file in backend.file_names(name))
    return DerivedMachine(name, lowered, steps, context, _manifest_entry(geometry, machine, lowered, files))


MANIFEST_PLACEHOLDER = hashlib.sha256(b"gtau: the manifest's sha256, once it is known").hexdigest()
"""What the files of a machine name as their manifest's sha256 until every machine's manifest
entry is known (the machines are derived side by side, ``render``): ``seal_files`` puts the real
one in. Of the same length and alphabet, so no text is laid out differently."""


def emit(derived: DerivedMachine, report: Report) -> dict[str, str]:
    """The files of a derived machine in every backend (file name -> text, not sealed yet), their
    headers naming ``MANIFEST_PLACEHOLDER`` as their manifest's sha256 (``seal_files``)."""
    t2 = time.perf_counter()
    report.notify(derived.name, "emission")
    context = dict(derived.context)
    context["header"] = dict(derived.context["header"]) | {
        "line3": _seal.header_line(MANIFEST_PLACEHOLDER),
        "manifest_sha256": MANIFEST_PLACEHOLDER,
    }
    files: dict[str, str] = {}
    for backend in BACKENDS.values():
        files.update(backend.render(context, derived.lowered, derived.steps))
    if sorted(files) != derived.entry["files"]:
        raise ValueError(f"{derived.name}: the backends wrote {sorted(files)}, not the files the manifest lists")
    report.stages.append((f"{derived.name}: emission", time.perf_counter() - t2))
    report.notify(derived.name, "emission", report.stages[-1][1])
    return files


def seal_files(files: dict[str, str], manifest_sha256: str) -> dict[str, str]:
    """``emit``'s files naming their manifest (``manifest_sha256``), each sealed
    (``gtau_runtime._seal``)."""
    return {
        file: _seal.seal(text.replace(MANIFEST_PLACEHOLDER, manifest_sha256), _seal.style(file))
        for file, text in files.items()
    }


@dataclass
class EmittedMachine:
    """A machine's manifest entry and its files (``emit``), and what its derivation measured."""

    name: str
    entry: dict
    files: dict[str, str]
    report: Report


def derive_and_emit(geometry_path: Path, name: str, report: Report | None = None) -> EmittedMachine:
    """Derive, lower and emit machine ``name`` of the geometry at ``geometry_path`` (one process's
    share of ``render``)."""
    report = report if report is not None else Report()
    derived = derive_machine(load_geometry(geometry_path), name, report)
    return EmittedMachine(name, derived.entry, emit(derived, report), Report(report.rows, report.stages))


def _emit_machines(geometry_path: Path, names: list[str], report: Report) -> list[EmittedMachine]:
    """``derive_and_emit`` of each machine, side by side on the available cores: the last (the
    largest) in this process, the others each in a fresh interpreter (``python -m
    codegen.generate_worker``: nothing of this process's state is shared, and no user script is
    imported again as ``multiprocessing`` would), whose steps reach ``report``'s live display
    through its standard error."""
    if len(names) == 1 or (os.cpu_count() or 1) == 1:
        return [derive_and_emit(geometry_path, name, report) for name in names]
    package_root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([package_root, *filter(None, [os.environ.get("PYTHONPATH")])]))
    lock = threading.Lock()

    def notify(machine: str, step: str, seconds: float | None = None) -> None:
        with lock:
            report.notify(machine, step, seconds)

    workers = {
        name: subprocess.Popen(
            [sys.executable, "-m", "codegen.generate_worker", str(geometry_path), name],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
        )
        for name in names[:-1]
    }
    listeners = {name: _StepListener(process, notify) for name, process in workers.items()}
    try:
        last = derive_and_emit(geometry_path, names[-1], Report(progress=notify))
        emitted = {name: _worker_result(name, process, listeners[name]) for name, process in workers.items()}
        emitted[names[-1]] = last
    finally:
        for process in workers.values():
            if process.poll() is None:
                process.kill()
                process.wait()
    for name in names:
        report.rows.extend(emitted[name].report.rows)
        report.stages.extend(emitted[name].report.stages)
    return [emitted[name] for name in names]


class _StepListener(threading.Thread):
    """Reads a worker's standard error: its steps (``codegen.generate_worker``: one JSON line
    each) go to ``notify``, anything else is kept for the error message."""

    def __init__(self, process: subprocess.Popen, notify: Callable[[str, str, float | None], None]) -> None:
        super().__init__(daemon=True)
        self.process, self.notify = process, notify
        self.other: list[str] = []
        self.start()

    def run(self) -> None:
        assert self.process.stderr is not None
        for raw in self.process.stderr:
            line = raw.decode("utf-8", "replace")
            try:
                machine, step, seconds = json.loads(line)[STEP_KEY]
            except (ValueError, TypeError, KeyError, IndexError):
                self.other.append(line)
                continue
            self.notify(str(machine), str(step), None if seconds is None else float(seconds))


STEP_KEY = "gtau generate step"
"""The key of a worker's step lines on its standard error (``[machine, step, seconds or null]``)."""


def _worker_result(name: str, process: subprocess.Popen, listener: _StepListener) -> EmittedMachine:
    """What ``codegen.generate_worker`` printed for machine ``name``: its ``EmittedMachine``, or
    the one-line error it met (raised here as a ValueError: GeometryError and friends)."""
    assert process.stdout is not None
    out = process.stdout.read()
    process.wait()
    listener.join()
    try:
        result = json.loads(out)
    except ValueError:
        err = "".join(listener.other)
        raise RuntimeError(f"{name}: the worker process failed (exit {process.returncode}):\n{err}") from None
    if "error" in result:
        raise ValueError(result["error"])
    rows = [tuple(row) for row in result["rows"]]
    stages = [tuple(stage) for stage in result["stages"]]
    return EmittedMachine(name, result["entry"], result["files"], Report(rows, stages))


def _composite_context(kernels: list[LoweredKernel]) -> list[dict]:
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
                "extra_docs": [f"{a.name}: {shape_text(a.shape)} {a.doc}" for a in extra],
                "outputs": [argument_context(a, "out") for a in spec.outputs],
            }
        )
    return result


def _solver_context(composites: list[dict], kernels: list[LoweredKernel], fk: dict) -> list[dict]:
    """The batched forward-kinematics functions: ``forward_kinematics`` and the composites, each
    with its inputs (those shared by all samples apart) and outputs after the pose, and ``sizes``,
    the entries of one sample of each argument in call order (inputs, pose, outputs)."""
    outputs = [
        {
            "name": name,
            "shape_text": shape_text(shape),
            "batch_shape_text": shape_text(("N", *shape)),
            "size": math.prod(shape),
        }
        for name, shape in SOLVER_OUTPUTS
    ]
    entries = {a.name: a.size for k in kernels for a in k.spec.inputs} | {name: fk["n"] for name in ("q", "qd", "qdd")}

    def solver(name: str, inputs: list[str], shared: list[str], outputs: list[dict]) -> dict:
        sizes = [{"size": entries[i], "shared": i in shared} for i in inputs] + [{"size": fk["m"], "shared": False}]
        sizes += [{"size": o["size"], "shared": False} for o in outputs]
        return {"name": name, "inputs": inputs, "shared": shared, "outputs": outputs, "sizes": sizes}

    solvers = [solver("forward_kinematics", ["q"], [], outputs)]
    for c in composites:
        solvers.append(solver(c["name"], ["q", "qd", "qdd", *c["extra"]], c["extra"], c["outputs"]))
    return solvers


def machine_names(machines: Sequence[str] | None) -> list[str]:
    """The machines to generate, in ``MACHINES`` order: all when None; a ValueError naming an
    unknown one."""
    if machines is None:
        return list(MACHINES)
    unknown = [m for m in machines if m not in MACHINES]
    if unknown or not machines:
        raise ValueError(f"machine: expected {' or '.join(MACHINES)}, got {', '.join(map(repr, unknown)) or 'none'}")
    return [m for m in MACHINES if m in machines]


def render(geometry_path: Path, report: Report | None = None, machines: Sequence[str] | None = None) -> dict[str, str]:
    """Derive, lower and render the machines of a geometry (all by default): file name -> text.
    The manifest is rendered first: every other file names its sha256 and is sealed."""
    report = report if report is not None else Report()
    names = machine_names(machines)
    start = time.perf_counter()
    geometry = load_geometry(geometry_path)
    report.stages.append(("load and validate geometry", time.perf_counter() - start))
    manifest: dict[str, Any] = {
        "schema": {"name": _seal.SCHEMA, "version": _seal.SCHEMA_VERSION},
        "generator": generator_versions() | {"sources_sha256": sources_sha256()},
        "geometry": _geometry_entry(geometry),
        "machines": {},
    }
    fallback = "gantry3" in names and six_coordinate.needed(geometry)
    if fallback:
        six_coordinate.check(geometry)
        report.workspace.append(f"gantry3: {six_coordinate.reason(geometry)}")
        names = [name for name in MACHINES if name in {*names, six_coordinate.KERNELS_OF} and name != "gantry3"]
    emitted = _emit_machines(geometry.path, names, report)
    for machine in emitted:
        manifest["machines"][machine.name] = machine.entry
    if fallback:
        five = manifest["machines"][six_coordinate.KERNELS_OF]
        manifest["machines"] = {"gantry3": six_coordinate.manifest_entry(geometry, five), **manifest["machines"]}
    manifest_text = render_manifest(manifest)
    manifest_sha256 = hashlib.sha256(manifest_text.encode("utf-8")).hexdigest()
    files: dict[str, str] = {}
    for machine in emitted:
        files.update(seal_files(machine.files, manifest_sha256))
    files["manifest.json"] = manifest_text
    start = time.perf_counter()
    for name in names:
        dof = len(manifest["machines"][name]["coordinates"])
        found = check_workspace(name, files[f"{name}_numpy.py"], geometry, dof)
        report.workspace.append(found.summary())
        if not found.reachable:
            raise GeometryError(f"{geometry.path.name}: {found.summary()}; nothing to generate kernels for")
    report.stages.append(("workspace check (generated IK at corners and a grid)", time.perf_counter() - start))
    return files


CACHE_FOLDER = "__pycache__"
"""The one folder a kernel folder may hold besides its files: Python's bytecode and Numba's
cache of its modules (``*.pyc``, ``*.nbi``, ``*.nbc``), which a replacement drops."""
CACHE_SUFFIXES = (".pyc", ".nbi", ".nbc")
STAGING_MARK = ".gtau-staging"
"""The file that marks a folder ``write_folder`` stages or backs up (it holds the writer's
process id): one whose writer is gone (a crash) is removed by the next write beside it."""


def refuse_foreign_folder(folder: Path) -> None:
    """A ValueError unless ``folder`` is absent, empty or provably a kernel folder gtau wrote: a
    readable manifest of a gtau kernel folder (this version's or an earlier one's) whose listed
    files are exactly what the folder holds (besides its ``__pycache__`` of bytecode and Numba's
    cache). Generation replaces the whole folder, so it must never be pointed at anything else."""
    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        raise ValueError(f"out: {folder} is not a folder (a file or a link); give a new, empty or kernel folder")
    if not folder.is_dir() or not any(folder.iterdir()):
        return
    listed = _listed_files(folder)
    held, foreign = set(), []
    for entry in sorted(folder.iterdir()):
        if entry.name == CACHE_FOLDER and entry.is_dir() and not entry.is_symlink():
            foreign += [f"{CACHE_FOLDER}/{e.name}" for e in entry.iterdir() if not _cache_file(e)]
        elif entry.is_file() and not entry.is_symlink() and entry.name in listed:
            held.add(entry.name)
        else:
            foreign.append(entry.name)
    missing = sorted(listed - held)
    if foreign or missing:
        what = f"holds {', '.join(foreign[:5])}{' ...' if len(foreign) > 5 else ''}, which its manifest does not list"
        raise ValueError(
            f"out: {folder} {what if foreign else 'lacks files its manifest lists: ' + ', '.join(missing[:5])}; "
            "generation replaces the whole folder: give a new, empty or kernel folder"
        )


def _cache_file(entry: Path) -> bool:
    return entry.is_file() and not entry.is_symlink() and entry.name.endswith(CACHE_SUFFIXES)


def _listed_files(folder: Path) -> set[str]:
    """The files a kernel folder's manifest lists (``manifest.json`` included), of this version's
    schema or an earlier one's (whose manifests name the generator ``gtau_codegen``); a ValueError
    when ``folder`` holds no such manifest."""
    refuse = ValueError(
        f"out: {folder} is not empty and holds no gtau kernel folder's manifest.json; "
        "generation replaces the whole folder: give a new, empty or kernel folder"
    )
    try:
        text = _files.read_text(folder / "manifest.json", "out", _generated.MAX_MANIFEST_BYTES)
        _files.check_text(text, folder / "manifest.json", "out", "json")
        data = json.loads(text)
    except (ValueError, RecursionError):
        raise refuse from None
    ours = isinstance(data, dict) and (
        data.get("schema") == {"name": _seal.SCHEMA, "version": _seal.SCHEMA_VERSION}
        or (isinstance(data.get("generator"), dict) and "gtau_codegen" in data["generator"])
    )
    machines = data.get("machines") if ours else None
    if not isinstance(machines, dict) or not machines:
        raise refuse
    listed = {"manifest.json"}
    for entry in machines.values():
        files = entry.get("files") if isinstance(entry, dict) else None
        names = [f for f in files if isinstance(f, str)] if isinstance(files, list) else []
        safe = all(map(_generated.SAFE_FILE.fullmatch, names))
        if not isinstance(files, list) or len(names) != len(files) or not safe:
            raise refuse
        listed |= set(names)
    return listed


def _remove_abandoned(folder: Path) -> None:
    """Remove the staging and backup folders of ``write_folder`` beside ``folder`` whose writer is
    gone (a crash, a kill): marked by ``STAGING_MARK``, holding a process id no longer running."""
    for candidate in folder.parent.glob(f".{glob.escape(folder.name)}-*"):
        mark = candidate / STAGING_MARK
        if candidate.is_symlink() or not candidate.is_dir() or not mark.is_file():
            continue
        try:
            pid = int(mark.read_text(encoding="ascii").strip())
            os.kill(pid, 0)  # signal 0: only whether the process exists
            alive = True
        except ProcessLookupError:
            alive = False
        except (OSError, ValueError):
            continue  # not readable as ours, or a process of another user: left alone
        if not alive:
            shutil.rmtree(candidate, ignore_errors=True)


def write_folder(files: dict[str, str], folder: Path) -> None:
    """Replace ``folder`` by exactly ``files``, staged next to it and moved into place (the old
    folder is renamed aside first, then removed). Staging and backup folders are marked
    (``STAGING_MARK``) so that those a crash leaves are removed by a later write."""
    refuse_foreign_folder(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    _remove_abandoned(folder)
    staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(staging, 0o777 & ~umask)  # as a plain mkdir would (mkdtemp's is private)
    backup = None
    try:
        (staging / STAGING_MARK).write_text(str(os.getpid()), encoding="ascii")
        for name, text in sorted(files.items()):
            (staging / name).write_text(text, encoding="utf-8")
        (staging / STAGING_MARK).unlink()
        if folder.exists():
            backup = folder.with_name(f".{folder.name}-old-{os.getpid()}-{staging.name[-8:]}")
            folder.rename(backup)
            (backup / STAGING_MARK).write_text(str(os.getpid()), encoding="ascii")
        staging.rename(folder)
        if backup is not None:
            shutil.rmtree(backup)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        if backup is not None and backup.exists() and not folder.exists():
            (backup / STAGING_MARK).unlink(missing_ok=True)
            backup.rename(folder)  # the old folder back in place
        raise


def up_to_date(geometry_path: Path, folder: Path, machines: Sequence[str] | None = None) -> bool:
    """True when kernel folder ``folder`` is what ``generate`` would write: its manifest (checked,
    with every file's seal: ``gtau_runtime._generated.read_manifest``) names this geometry's
    sha256, these generator versions and sources (``sources_sha256``) and exactly ``machines``."""
    try:
        manifest = _generated.read_manifest(folder).data
    except ValueError:  # missing, damaged or of another schema: regenerated (or refused) by generate
        return False
    geometry = load_geometry(geometry_path)
    return (
        manifest["geometry"].get("sha256") == geometry.sha256
        and manifest.get("generator") == generator_versions() | {"sources_sha256": sources_sha256()}
        and set(manifest["machines"]) == set(machine_names(machines))
    )


def generate(
    geometry_path: Path,
    out: Path,
    verbose: bool = True,
    report: Report | None = None,
    machines: Sequence[str] | None = None,
    folder: Path | None = None,
    force: bool = False,
) -> Path:
    """Regenerate ``out/<geometry stem>/`` (or exactly ``folder`` when given: a self-contained
    kernel folder) for ``machines`` (all by default); returns the folder. A folder already up to
    date (``up_to_date``: same geometry, generator and sources) is left as it is unless ``force``.
    ``report`` collects timings (and may carry a live ``progress`` display)."""
    report = report if report is not None else Report()
    start = time.perf_counter()
    folder = folder if folder is not None else out / Path(geometry_path).stem
    refuse_foreign_folder(folder)  # before the minute of work (and before calling it up to date)
    if not force and up_to_date(Path(geometry_path), folder, machines):
        if verbose:
            print(f"{folder} is up to date with {geometry_path} and the generator (--force regenerates it)")
        return folder
    files = render(geometry_path, report, machines)
    write_folder(files, folder)
    if verbose:
        print(f"generated {folder} from {geometry_path} in {time.perf_counter() - start:.1f} s")
        report.print()
    return folder


def _read_folder(folder: Path) -> dict[str, str]:
    if not folder.is_dir():
        return {}
    return {p.name: p.read_text(encoding="utf-8") for p in sorted(folder.iterdir()) if p.is_file()}


def check(geometry_paths: list[Path], out: Path) -> int:
    """Regenerate into a temporary folder and diff with ``out``; 0 when identical, 1 otherwise."""
    stale = 0
    with tempfile.TemporaryDirectory() as tmp:
        for geometry_path in geometry_paths:
            stem = Path(geometry_path).stem
            write_folder(render(Path(geometry_path)), Path(tmp) / stem)
            fresh, committed = _read_folder(Path(tmp) / stem), _read_folder(out / stem)
            for name in sorted(set(fresh) | set(committed)):
                old, new = committed.get(name), fresh.get(name)
                if old == new:
                    continue
                stale += 1
                diff = difflib.unified_diff(
                    (old or "").splitlines(keepends=True),
                    (new or "").splitlines(keepends=True),
                    fromfile=f"{out.name}/{stem}/{name} (committed{'' if old is not None else ': missing'})",
                    tofile=f"{out.name}/{stem}/{name} (regenerated{'' if new is not None else ': not generated'})",
                    n=2,
                )
                sys.stdout.writelines(list(diff)[:400])
                sys.stdout.write("\n")
    if stale:
        print(f"check-generated: {stale} stale file(s) in {out}; run `make generate` and commit the result.")
        return 1
    names = ", ".join(Path(p).name for p in geometry_paths)
    print(f"check-generated: {out} matches the generator for {names}.")
    return 0


def committed_geometries(out: Path, geometry_dir: Path) -> list[Path]:
    """Every geometry file with a folder in ``out`` or in ``geometry_dir``: what CI checks."""
    paths = sorted(geometry_dir.glob("*.toml"))
    missing = (
        [d.name for d in sorted(out.iterdir()) if d.is_dir() and not (geometry_dir / f"{d.name}.toml").exists()]
        if out.is_dir()
        else []
    )
    if missing:
        raise SystemExit(f"check-generated: {out} has folders without a geometry file: {', '.join(missing)}")
    return paths


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m codegen", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="regenerate generated/<geometry>/")
    gen.add_argument("--geometry", type=Path, default=DEFAULT_GEOMETRY, required=not CHECKOUT)
    gen.add_argument("--out", type=Path, default=DEFAULT_OUT, required=not CHECKOUT, help="parent of <geometry stem>/")
    gen.add_argument("--machine", choices=(*MACHINES, "all"), default="all")
    gen.add_argument("--force", action="store_true", help="regenerate even when the folder is up to date")
    chk = sub.add_parser("check", help="fail with a diff when generated/ is stale")
    chk.add_argument("--geometry", type=Path, action="append", help="geometry file(s); default: geometry/*.toml")
    chk.add_argument("--out", type=Path, default=DEFAULT_OUT, required=not CHECKOUT)
    args = parser.parse_args(argv)
    try:
        if args.command == "generate":
            machines = None if args.machine == "all" else [args.machine]
            generate(args.geometry, args.out, machines=machines, force=args.force)
            return 0
        paths = args.geometry or committed_geometries(args.out, ROOT / "geometry")
        return check(paths, args.out)
    except ValueError as err:  # GeometryError and friends: one clear line
        print(f"error: {err}", file=sys.stderr)
        return 2
