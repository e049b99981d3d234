"""Issue 13, the generator's side: no code runs from a geometry file, stale kernels never load,
numbers that are not normal doubles are refused, and an unreachable workspace is reported."""

from __future__ import annotations

import ast
import dataclasses
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import gtau_runtime as gt
from codegen.emit.printers import float_literal
from codegen.emit.quoting import c_comment, c_string, py_comment, py_docstring
from codegen.geometry import GeometryError, load_geometry, parse_geometry
from codegen.workspace_check import check_workspace

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "geometry" / "gantry_tau.toml"
TEXT = DEFAULT.read_text()
HOSTILE = 'x"""; __import__("os").system("touch {sentinel}"); """y'


# -- 1. code injection ------------------------------------------------------------------------------
def test_a_hostile_name_is_refused_and_nothing_runs(tmp_path):
    """``gtau``'s generator given a geometry whose name would close the generated docstring: it
    refuses the name in one line (exit 2), writes nothing, and the payload never runs."""
    sentinel = tmp_path / "pwned"
    hostile = tmp_path / "hostile.toml"
    hostile.write_text(TEXT.replace('name = "gantry-tau-triangular"', f"name = '{HOSTILE.format(sentinel=sentinel)}'"))
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "codegen", "generate", "--geometry", str(hostile), "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert (
        len(lines) == 1
        and lines[0].startswith(f"error: geometry: {hostile}: name: ")
        and "Traceback" not in done.stderr
    )
    assert not sentinel.exists() and not out.exists()


@pytest.mark.parametrize(
    "name",
    ['a"b', "a\\b", "a\nb", "a */ b", "x'''y", "é", "", "a" * 81, " leading space", "a{b}", "a;b"],
)
def test_names_outside_the_safe_set_are_refused(name):
    text = TEXT.replace('name = "gantry-tau-triangular"', f"name = {name!r}".replace("'", '"', 0))
    if '"' in name or "\\" in name or "\n" in name:
        text = TEXT.replace('name = "gantry-tau-triangular"', f"name = '''{name}'''" if "'''" not in name else "")
    with pytest.raises(GeometryError, match=r"^name: "):
        parse_geometry(text, Path("g.toml"))


def test_a_file_name_outside_the_safe_set_is_refused(tmp_path):
    for bad in ("my machine.toml", 'x"y.toml', "-rf.toml"):
        with pytest.raises(GeometryError, match=r"a geometry file's name may hold only"):
            parse_geometry(TEXT, tmp_path / bad)
    assert parse_geometry(TEXT, tmp_path / "My_machine-2.v1.toml").name == "gantry-tau-triangular"


@pytest.mark.parametrize("text", ['ok"; system("x"); "', "back\\slash", "two\nlines", "*/ closed", "tri??/graph", "µ"])
def test_c_strings_and_comments_hold_exactly_the_text(tmp_path, text):
    """Each filter's output, compiled: the C string literal prints the text back byte for byte;
    a comment cannot be closed early (the program still compiles and prints)."""
    source = tmp_path / "q.c"
    source.write_text(
        "#include <stdio.h>\n"
        f"/* {c_comment(text)} */\n"
        f"int main(void) {{ fputs({c_string(text)}, stdout); return 0; }}\n"
    )
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    subprocess.run(
        [cc, "-std=c99", "-Wall", "-Werror", "-Wno-trigraphs", str(source), "-o", str(tmp_path / "q")], check=True
    )
    printed = subprocess.run([str(tmp_path / "q")], capture_output=True, check=True).stdout
    assert printed == text.encode("utf-8")


@pytest.mark.parametrize("text", ['ends with a quote"', 'three """ quotes', "back\\slash", "two\nlines"])
def test_python_docstrings_and_comments_cannot_be_escaped(text):
    module = f"# {py_comment(text)}\n" + f'"""{py_docstring(text)}"""\n'
    tree = ast.parse(module)
    assert len(tree.body) == 1 and isinstance(tree.body[0], ast.Expr)  # the docstring and nothing else
    assert ast.literal_eval(tree.body[0].value) == text.replace("\n", " ")


def test_the_committed_kernels_quote_their_geometry_name():
    """The templates pass every geometry string through the quoting filters (a safe name prints
    as itself: the committed files did not change)."""
    templates = "".join(p.read_text() for p in (ROOT / "templates").rglob("*.jinja"))
    for raw in (
        "{{ geometry.name }}",
        "{{ geometry.file }}",
        "{{ header.line1 }}",
        "{{ status.message }}",
        '"{{ status',
    ):
        assert raw not in templates, raw


# -- 2. stale kernels ---------------------------------------------------------------------------------
def test_every_path_form_resolves_to_a_checked_file(tmp_path):
    for form in (DEFAULT, str(DEFAULT), ROOT / "geometry" / "gantry_tau", "gantry_tau"):
        assert gt.Gantry3(geometry=form).geometry_file == DEFAULT.resolve()
    edited = tmp_path / "gantry_tau.toml"
    edited.write_text(TEXT.replace("length = 1.09", "length = 1.10"))
    for form in (edited, tmp_path / "gantry_tau", str(tmp_path / "gantry_tau")):
        with pytest.raises(ValueError, match=r"^geometry: .*gantry_tau.toml has changed since the kernels"):
            gt.Gantry3(geometry=form)
    for missing, message in (
        (tmp_path / "nothing.toml", r"^geometry: no such file .*nothing.toml"),
        (tmp_path / "nothing", r"^geometry: no geometry file .*nothing \(looked for .*nothing.toml\)"),
        ("no_such_geometry", r"^geometry: no geometry file no_such_geometry"),
        (tmp_path, r"^geometry: .* is a folder"),
        ("", r"^geometry: expected a (geometry file path|path to a geometry file)"),
        (3, r"^geometry: expected a (geometry file path|path to a geometry file)"),
    ):
        with pytest.raises(ValueError, match=missing and message or message):
            gt.Gantry3(geometry=missing)


# -- 3. numbers out of range --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "old, new, field",
    [
        ("gravity = 9.81", "gravity = 1e400", "gravity"),
        ("length = 1.09", "length = 1e400", "links.F.length"),
        ("length = 1.09", "length = 1e-400", "links.F.length"),
        ("mp = 11.790", "mp = 1e400", "inertial.mp"),
        ("mp = 11.790", "mp = 1e-320", "inertial.mp"),  # subnormal: not a normal double
        ("carriage = [0.95, 1.60]", "carriage = [0.95, -1e309]", r"links.F.carriage\[1\]"),
    ],
)
def test_numbers_that_are_not_normal_doubles_are_refused(old, new, field):
    assert old in TEXT
    with pytest.raises(GeometryError, match=rf"^{field}: .* is not a finite, normal double"):
        parse_geometry(TEXT.replace(old, new, 1), Path("g.toml"))


def test_generated_code_never_holds_an_inf_or_nan_literal():
    import sympy as sp

    assert float_literal(sp.Rational(1, 3)) == repr(1 / 3)
    for bad in (sp.Integer(10) ** 400, -(sp.Integer(10) ** 400), sp.Rational(1, 10**400)):
        with pytest.raises(ValueError, match="not a finite, normal double"):
            float_literal(bad)
    # a printed inf or nan would be a bare name (Python) or identifier (C); the templates' NaN
    # markers are ``math.nan`` and NAN, never a printed constant
    import io
    import re
    import tokenize

    for folder in ("gantry_tau", "distinct_ce"):
        for path in (ROOT / "generated" / folder).glob("*_numba.py"):
            tokens = list(tokenize.generate_tokens(io.StringIO(path.read_text()).readline))
            bare = [
                t.string
                for k, t in enumerate(tokens)
                if t.type == tokenize.NAME and t.string in ("inf", "nan") and tokens[k - 1].string != "."
            ]
            assert not bare, (path, bare)
        for path in (ROOT / "generated" / folder).glob("*.c"):
            code = re.sub(r"/\*.*?\*/", "", path.read_text(), flags=re.S)
            assert not re.search(r"(?<![A-Za-z_.])(inf|nan)(?![A-Za-z_0-9(])", code), path


# -- 4. an unreachable workspace ------------------------------------------------------------------------
def test_an_unreachable_workspace_is_reported_with_the_kernels_reason():
    geometry = load_geometry(DEFAULT)
    source = (ROOT / "generated" / "gantry_tau" / "gantry3_numpy.py").read_text()
    assert check_workspace("gantry3", source, geometry, 3).refused == []
    part = dataclasses.replace(geometry, workspace=geometry.workspace | {"z": (0.85, 1.9)})
    partly = check_workspace("gantry3", source, part, 3)
    assert 0 < len(partly.refused) < partly.checked
    messages = gt.Gantry3().manifest["machines"]["gantry3"]["status"].values()
    assert "unreachable, e.g. (" in partly.summary() and any(m in partly.summary() for m in messages)
    far = dataclasses.replace(geometry, workspace=geometry.workspace | {"z": (5.0, 6.0)})
    wholly = check_workspace("gantry3", source, far, 3)
    assert wholly.reachable == 0
    assert all(np.isfinite(pose).all() for pose, _ in wholly.refused)


# -- 8. identification on too little data -----------------------------------------------------------
def test_identify_on_three_samples_names_what_is_missing():
    """Not numpy's "Singular matrix": a ValueError saying the recording is too short, and no
    RuntimeWarning on the way."""
    import warnings

    from gtau_runtime import identification as gid

    m = gt.Gantry3()
    x = np.array([[1.0, 0.3, 1.0], [1.1, 0.3, 1.0], [1.2, 0.3, 1.0]])
    data = gid.simulate(m, x, np.full_like(x, 0.1), np.arange(1.0, 4.0)[:, None] * np.ones_like(x))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"^data: 9 equations \(samples × actuators\) for \d+ base parameters"):
            gid.identify(m, data)


# -- 5. near-singular legs -----------------------------------------------------------------------------
def _reach_boundary(machine, start, direction) -> float:
    """The largest s with ``start + s·direction`` accepted by the IK (bisection on the raw kernel)."""
    kernels = machine.numba_kernels
    out = (np.empty(machine.dof), np.empty(1), np.empty(6), np.empty(6))

    def ok(s: float) -> bool:
        return kernels.ik(np.asarray(start + s * direction, dtype=np.float64), *out) == 0

    lo, hi = 0.0, 1.0
    assert ok(lo) and not ok(hi)
    for _ in range(80):
        lo, hi = (0.5 * (lo + hi), hi) if ok(0.5 * (lo + hi)) else (lo, 0.5 * (lo + hi))
    return lo


def test_ill_conditioned_legs_are_refused_in_every_backend():
    """Towards link F's reach the carriage runs perpendicular to its track: the kernels stop at a
    leg condition number of 1e4 (|u_x| = 1e-4) with their own status, in Numba and C alike,
    where the forces with nonzero rates had been rounding noise; just inside they agree."""
    numba, c = gt.Gantry3(), gt.Gantry3(backend="c")
    start, down = np.array([1.0, 0.3, 1.0]), np.array([0.0, 0.0, -1.0])
    edge = _reach_boundary(numba, start, down)
    rates = (np.array([0.3, -0.2, 0.1]), np.array([1.0, 2.0, -1.0]))
    beyond = start + (edge + 1e-12) * down
    for machine in (numba, c):
        with pytest.raises(ValueError, match=r"^x: sample 0 cannot be handled: link F: ill-conditioned leg"):
            machine.inverse_dynamics(beyond, *rates)
        with pytest.raises(ValueError, match=r"ill-conditioned leg"):
            machine.inverse_kinematics(beyond)
    phi = numba.inverse_kinematics(start + edge * down, full=True).phi
    assert np.abs(np.sin(phi)).min() == pytest.approx(1e-4, rel=1e-3)  # the bound, u_x = sin(phi)
    inside = start + (edge - 1e-6) * down
    a, b = numba.inverse_dynamics(inside, *rates), c.inverse_dynamics(inside, *rates)
    assert np.isfinite(a).all() and np.abs(a - b).max() < 1e-12 * np.abs(a).max()


def test_the_condition_limits_are_configurable_and_checked():
    limits = TEXT.replace("[workspace]", "[limits]\nleg_condition = 1e6\nrobot_condition = 1e5\n\n[workspace]", 1)
    parsed = parse_geometry(limits, Path("g.toml"))
    assert (parsed.leg_condition, parsed.robot_condition) == (1e6, 1e5)
    default = parse_geometry(TEXT, Path("g.toml"))
    assert (default.leg_condition, default.robot_condition) == (1e4, 1e8)
    for bad, message in (
        ("leg_condition = 2", r"^limits.leg_condition: must be at least 10"),
        ("leg_condition = -1e5", r"^limits.leg_condition: must be positive"),
        ("robot_condition = 9.5", r"^limits.robot_condition: must be at least 10"),
        ("robot_condition = 1e400", r"^limits.robot_condition: "),
        ("leg = 1e5", r"^limits: unknown field\(s\) leg"),
    ):
        with pytest.raises(GeometryError, match=message):
            parse_geometry(TEXT.replace("[workspace]", f"[limits]\n{bad}\n\n[workspace]", 1), Path("g.toml"))


def test_a_bounded_guard_prints_its_bound_and_needs_one():
    from codegen.graph import Graph

    g = Graph()
    x = g.leaf("x")
    node = g.define("u", x / 2, guard=("at_most", "too close", -1e-4))
    from codegen.emit.printers import CPrinter, NumbaPrinter

    guard = g.nodes[node].guard
    assert guard.comparison == ("<=", "bound")
    assert NumbaPrinter().guard_test(guard) == CPrinter().guard_test(guard) == "u <= -0.0001"
    with pytest.raises(ValueError, match="a finite bound exactly where it compares with one"):
        g.define("v", x / 3, guard=("at_most", "no bound"))
    with pytest.raises(ValueError, match="a finite bound exactly where it compares with one"):
        g.define("w", x / 5, guard=("negative", "bound not used", 1.0))
