"""issue 37: hardening of geometry files, read and written (items 5, 6 and the geometry-file part
of 12). ``write_geometry`` (and so ``gtau calibrate -o``) writes files that read back as what it
meant to write (quoted keys, control characters, dotted keys, long names), and reads each back
before the rename, refusing one the geometry loader would refuse; ``load_geometry`` (and so
``gtau generate``) refuses an over-long number, deep nesting, out-of-range magnitudes, a file
that is not UTF-8, a FIFO or a huge file in one line naming the file and the field, before any
derivation, quoting values shortened; so does ``--params`` / ``--known``."""

from __future__ import annotations

import datetime
import math
import os
import sys
import threading
import time
import tomllib
import types
from pathlib import Path

import numpy as np
import pytest
from helpers import DEFAULT_GEOMETRY
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from codegen import geometry as geometry_module
from codegen.geometry import GeometryError, load_geometry, parse_geometry
from gtau_runtime import _files, _toml, calibration, cli

TEXT = DEFAULT_GEOMETRY.read_text(encoding="utf-8")
MAX_MESSAGE = 400
"""No error message of these is longer (a 1 MB value is quoted shortened)."""


def edited(old: str, new: str, text: str = TEXT) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def one_line(err: BaseException, *fragments: str) -> str:
    """The message of ``err``: one line, short, holding every fragment."""
    message = str(err)
    assert "\n" not in message and len(message) <= MAX_MESSAGE, message[:1000]
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


# -- item 5: write_geometry writes what reads back, and reads it back first -------------------------
def as_built(tmp_path: Path, text: str = TEXT, **changes: float) -> types.SimpleNamespace:
    """What ``CalibrationResult.write_geometry`` reads of a result: a model made from the geometry
    file ``text`` (written to ``tmp_path/source.toml``) and the drawing's calibration parameters
    (no kernels needed), with ``changes`` by parameter name (``A.length``)."""
    source = tmp_path / "source.toml"
    source.write_text(text, encoding="utf-8")
    data = tomllib.loads(text)
    params: dict[str, float] = {}
    for link, table in data["links"].items():
        params[f"{link}.cy"], params[f"{link}.cz"] = table["carriage"]
        params[f"{link}.px"], params[f"{link}.py"], params[f"{link}.pz"] = table["platform"]
        params[f"{link}.length"], params[f"{link}.dx"] = table["length"], 0.0
    params |= {f"q{i}.offset": 0.0 for i in (1, 2, 3)}
    params |= {f"track{t}.{a}": 0.0 for t in (1, 2, 3) for a in ("yaw", "pitch")}
    params |= changes
    model = types.SimpleNamespace(geometry_file=source, machine="gantry3", actuators=("q1", "q2", "q3"))
    return types.SimpleNamespace(model=model, params=params, poses=np.zeros((5, 6)), rms_before=1e-3, rms_after=1e-5)


def write_geometry(result: types.SimpleNamespace, path: Path) -> Path:
    return calibration.CalibrationResult.write_geometry(result, path)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "metadata, expected",
    [
        ('"serial no." = "x"', {"serial no.": "x"}),  # written bare: not TOML
        ('note = "a\\u007Fb\\u0000c\\u001Bd"', {"note": "a\x7fb\x00c\x1bd"}),  # written raw: TOML forbids it
        ('"a.b" = 1', {"a.b": 1}),  # became the table a = {b = 1}
        ('"" = {"x y" = ["\\"", "\\\\"]}', {"": {"x y": ['"', "\\"]}}),
    ],
    ids=["quoted-key", "control-characters", "dotted-key", "empty-key-and-quotes"],
)
def test_written_metadata_reads_back_as_it_was(tmp_path, metadata, expected):
    result = as_built(tmp_path, TEXT + f"\n[metadata]\n{metadata}\n")
    path = write_geometry(result, tmp_path / "out.toml")
    assert tomllib.loads(path.read_text(encoding="utf-8"))["metadata"] == expected
    assert load_geometry(path).name == "gantry-tau-triangular-as-built"


def test_a_long_name_is_shortened_so_the_as_built_name_fits(tmp_path):
    """A 75-character name + ``-as-built`` was 84 characters, and the loader refused the file."""
    name = "n" * 75
    path = write_geometry(as_built(tmp_path, edited("gantry-tau-triangular", name)), tmp_path / "out.toml")
    assert load_geometry(path).name == "n" * 71 + "-as-built"  # 80 characters, SAFE_NAME's most
    again = write_geometry(as_built(tmp_path, edited("gantry-tau-triangular", "m-as-built")), tmp_path / "again.toml")
    assert load_geometry(again).name == "m-as-built"  # calibrated again: one suffix, not two


def test_a_file_the_loader_would_refuse_is_never_written(tmp_path):
    """A calibrated length of 5 km (beyond ``MAX_LENGTH``) and a NaN joint: a ValueError naming
    the file and the field, and no file (nor a temporary one) left behind."""
    out = tmp_path / "out.toml"
    with pytest.raises(ValueError) as info:
        write_geometry(as_built(tmp_path, **{"A.length": 5000.0}), out)
    one_line(info.value, f"write_geometry: {out}: the geometry loader would refuse", "links.A.length: 5000 m")
    with pytest.raises(ValueError) as info:
        write_geometry(as_built(tmp_path, **{"C.cy": math.nan}), out)
    one_line(info.value, f"write_geometry: {out}: ", "links.C.carriage[0]: nan cannot be written")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["source.toml"]


def test_the_text_is_read_back_before_it_is_written(tmp_path, monkeypatch):
    """A writer that loses a key is caught by the read-back, with or without ``codegen``."""
    out = tmp_path / "out.toml"
    real = _toml.toml_text
    monkeypatch.setattr(_toml, "toml_text", lambda data: real({k: v for k, v in data.items() if k != "tracks"}))
    with pytest.raises(ValueError) as info:
        write_geometry(as_built(tmp_path), out)
    one_line(info.value, f"write_geometry: {out}: the text to write reads back changed (in ['tracks'])")
    monkeypatch.setattr(_toml, "toml_text", real)
    monkeypatch.setitem(sys.modules, "codegen.geometry", None)  # codegen not installed
    assert tomllib.loads(write_geometry(as_built(tmp_path), out).read_text(encoding="utf-8"))["tracks"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.toml", "source.toml"]


SPECIAL_TEXT = st.sampled_from(
    ["", " ", "a.b", "serial no.", '"', "'", "\\", '\\"', "\x7f", "\x00", "\t", "\n", "\r\n", "#", "[x]", "=", "1" * 45]
)
TEXT_ANY = st.one_of(st.text(max_size=12), SPECIAL_TEXT)  # every code point but surrogates (not text)
OFFSETS = st.integers(-(23 * 60 + 59), 23 * 60 + 59).map(lambda m: datetime.timezone(datetime.timedelta(minutes=m)))
SCALARS = st.one_of(
    TEXT_ANY,
    st.booleans(),
    st.integers(*_toml.INT64),
    st.floats(allow_nan=False, allow_infinity=False),
    st.dates(),
    st.datetimes(),
    st.datetimes(timezones=OFFSETS),
    st.times(),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(TEXT_ANY, inner, max_size=4),
    max_leaves=16,
)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.dictionaries(TEXT_ANY, VALUES, max_size=6))
def test_any_metadata_table_reads_back_equal(metadata):
    data = {"name": "g", "metadata": metadata}
    assume(_files.nesting_depth(data) <= _files.MAX_DEPTH)
    text = _toml.toml_text(data)
    assert _toml.same(tomllib.loads(text), data), text
    _files.check_text(text, "g.toml", "test", "toml")  # and gtau's bounded reader takes it


@pytest.mark.parametrize(
    "value, message",
    [
        ({"a": {"b c": [1, math.inf]}}, 'a."b c"[1]: inf cannot be written'),
        ({"a": 2**63}, "a: the integer 9223372036854775808 is beyond the 64 bits"),
        ({"a": ["\ud800"]}, "a[0]: '\\ud800' holds a lone surrogate"),
        ({"a": {1: 2}}, "a: a key must be a string, got int 1"),
        ({"a": {"x": object()}}, "a.x: cannot write a object"),
        ({"a": datetime.time(1, tzinfo=datetime.UTC)}, "a: a time of day with a time zone"),
    ],
)
def test_what_toml_cannot_hold_is_refused_naming_the_key_path(value, message):
    with pytest.raises(ValueError) as info:
        _toml.toml_text(value)
    one_line(info.value, message)


# -- item 6 and 12: load_geometry refuses in one line naming the file and the field ------------------
def nested_inline(depth: int) -> str:
    return "a = " + "{b = " * depth + "1" + "}" * depth


BAD_FILES = {
    "fraction-of-5000-digits": (edited("mp = 11.790", "mp = 0." + "1" * 5000), "line 54 (mp): a number with more"),
    "integer-of-5000-digits": (edited("mp = 11.790", "mp = " + "1" * 5000), "line 54 (mp): a number with more"),
    "inline-tables-5000-deep": (TEXT + f"\n[metadata]\n{nested_inline(5000)}\n", "nested more than 32 deep"),
    "arrays-5000-deep": (TEXT + "\n[metadata]\na = " + "[" * 5000 + "]" * 5000 + "\n", "nested more than 32 deep"),
    "dotted-keys-5000-deep": (TEXT + "\n[metadata]\n" + ".".join("k" * 5000) + " = 1\n", "nested more than 32 deep"),
    "robot-condition-1e155": (
        edited("[workspace]", "[limits]\nrobot_condition = 1e155\n\n[workspace]"),
        "limits.robot_condition: 1e+155 is out of range (at most 1e+15",
    ),
    "inertia-1.7e308": (edited("Ilxx = 0.5495", "Ilxx = 1.7e308"), "inertial.Ilxx: 1.7e+308 kg·m² is out of range"),
    "mass-1.7e308": (edited("ml = 4.220", "ml = 1.7e308"), "inertial.ml: 1.7e+308 kg is out of range"),
    "length-1e308": (edited("length = 1.25", "length = 1e308"), "links.A.length: 1e+308 m is out of range"),
    "name-of-1MB": (edited("gantry-tau-triangular", "a" * 1_000_000), "name: 'aaaa"),
    "body-of-1MB": (edited('body = "long"', 'body = "' + "a" * 1_000_000 + '"'), "links.A.body: unknown body type"),
    "unknown-keys-of-1MB": (edited("mp = 11.790", "mp = 11.790\n" + "x" * 1_000_000 + " = 1"), "inertial: unknown"),
}


@pytest.mark.parametrize("text", list(BAD_FILES.values()), ids=list(BAD_FILES))
def test_a_bad_geometry_file_is_one_line_naming_the_file_and_the_field(tmp_path, text):
    text, fragment = text
    path = tmp_path / "g.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(GeometryError) as info:
        load_geometry(path)
    assert one_line(info.value, fragment).startswith(f"geometry: {path}: ")


def test_a_latin1_comment_names_the_file_and_the_line(tmp_path):
    path = tmp_path / "g.toml"
    path.write_bytes(edited("# Default geometry", "# D\xe9fault geometry").encode("latin-1"))
    with pytest.raises(GeometryError) as info:
        load_geometry(path)
    one_line(info.value, f"geometry: {path}: line 1 is not UTF-8 text (byte 0xe9)")


def test_a_huge_file_is_refused_unread(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text(TEXT + "#" * (1 << 20), encoding="utf-8")  # a valid file, of 1 MiB + 2 kB
    with pytest.raises(GeometryError) as info:
        load_geometry(path)
    one_line(info.value, f"geometry: {path} is {path.stat().st_size} bytes, more than the 1048576")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_refused_not_waited_on(tmp_path):
    fifo = tmp_path / "g.toml"
    os.mkfifo(fifo)
    outcome: list[BaseException | object] = []

    def load() -> None:
        try:
            outcome.append(load_geometry(fifo))
        except BaseException as err:
            outcome.append(err)

    reader = threading.Thread(target=load, daemon=True)
    reader.start()
    reader.join(5.0)
    if reader.is_alive():  # blocked in open(): a writer end lets it go
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        reader.join(5.0)
        pytest.fail("load_geometry waited on a FIFO")
    assert isinstance(outcome[0], GeometryError), outcome
    one_line(outcome[0], f"geometry: {fifo} is not a regular file")


@pytest.mark.parametrize(
    "old, new, field",
    [
        ("gravity = 9.81", "gravity = 1001", "gravity: 1001 m/s² is out of range"),
        ("carriage = [-0.45, 1.60]", "carriage = [-0.45, 1000.5]", "links.A.carriage[1]: 1000.5 m"),
        ("platform = [0.00, -0.10, 0.08]", "platform = [-2e3, -0.10, 0.08]", "links.A.platform[0]: -2000 m"),
        ("mp = 11.790", "mp = 1.1e6", "inertial.mp: 1.1e+06 kg"),
        ("mpcx = 0.0", "mpcx = -2e9", "inertial.mpcx: -2e+09 kg·m"),
        ("Ipzz = 0.0590", "Ipzz = 2e12", "inertial.Ipzz: 2e+12 kg·m²"),
        ("Itzz = 0.0187", "Itzz = 0.0187\nma2 = 2e6", "inertial.ma2: 2e+06 kg"),
        ("[workspace]", "[search_bounds]\nz = [-1e4, 1.5]\n[workspace]", "search_bounds.z[0]: -10000 m"),
        ("[workspace]", "[search_bounds]\nry = [-1e6, 0]\n[workspace]", "search_bounds.ry[0]: -1e+06 rad"),
        ("[workspace]", "[limits]\nleg_condition = 1.1e15\n[workspace]", "limits.leg_condition: 1.1e+15"),
    ],
)
def test_magnitudes_beyond_any_machine_are_refused_naming_the_field(old, new, field):
    with pytest.raises(GeometryError) as info:
        parse_geometry(edited(old, new), Path("g.toml"))
    assert one_line(info.value, "is out of range").startswith(field)


def test_the_bounds_themselves_load():
    """Each bound is inclusive: a geometry at every bound is still a geometry."""
    text = edited("gravity = 9.81", f"gravity = {geometry_module.MAX_GRAVITY}")
    text = edited("mp = 11.790", f"mp = {geometry_module.MAX_MASS}", text)
    text = edited("Ipzz = 0.0590", f"Ipzz = {geometry_module.MAX_INERTIA}", text)
    text = edited("mpcx = 0.0", f"mpcx = {-geometry_module.MAX_FIRST_MOMENT}", text)
    limits = f"[limits]\nrobot_condition = {geometry_module.MAX_LIMIT}\n"
    bounds = f"[search_bounds]\nx = [-1.0, {geometry_module.MAX_COORDINATE}]\nry = [{-geometry_module.MAX_ANGLE}, 0]\n"
    text = edited("[workspace]", f"{limits}{bounds}[workspace]", text)
    geometry = parse_geometry(text, Path("g.toml"))
    assert float(geometry.inertial["Ipzz"]) == 1e12 and geometry.robot_condition == 1e15
    assert geometry.search_bounds["x"] == (-1.0, 1e3) and geometry.search_bounds["ry"][0] == -2 * math.pi


@pytest.mark.parametrize("case", ["length-1e308", "inertia-1.7e308", "dotted-keys-5000-deep"])
def test_gtau_generate_refuses_before_any_derivation(tmp_path, capsys, monkeypatch, case):
    """``gtau generate`` on a bad file: exit 2, one line naming the file and the field, at once;
    the derivation (``codegen.machines.MACHINES[name](geometry)``, a minute per machine) never
    starts."""
    from codegen.machines import MACHINES

    def forbidden(*args, **kwargs):
        raise AssertionError("the work started before the refusal")

    for name in MACHINES:
        monkeypatch.setitem(MACHINES, name, forbidden)
    text, fragment = BAD_FILES[case]
    path = tmp_path / "g.toml"
    path.write_text(text, encoding="utf-8")
    start = time.perf_counter()
    code = cli.main(["generate", "--geometry", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"gtau generate: error: geometry: {path}: ") and fragment in lines[0], lines[0]
    assert time.perf_counter() - start < 5.0
    assert not (tmp_path / "out").exists()


# -- item 12: --params / --known read through the bounded reader ------------------------------------
PARAMETER_FILES = {
    "arrays-5000-deep.json": ('{"mp": ' + "[" * 5000 + "]" * 5000 + "}", "line 1: arrays and tables nested more"),
    "integer-of-5000-digits.toml": ("mp = " + "1" * 5000 + "\n", "line 1 (mp): a number with more than 40 digits"),
    "not-a-number.toml": ("mp = nan\n", "'mp' = nan is not a finite number"),
    "beyond-a-double.json": ('{"mp": 1e400}', "'mp' = inf is not a finite number"),
    "key-of-1MB.json": ('{"' + "k" * 1_000_000 + '": NaN}', "'kkkk"),
    "not-toml.toml": ("mp = [\n", "is not valid TOML: "),
}


@pytest.mark.parametrize("name", list(PARAMETER_FILES))
def test_a_bad_parameter_file_is_one_line_naming_the_file(tmp_path, name):
    text, fragment = PARAMETER_FILES[name]
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError) as info:
        cli._read_parameters(str(path), "--known")
    assert one_line(info.value, fragment).startswith(f"--known: {path}")


def test_a_parameter_file_that_is_not_utf8_huge_or_a_fifo_is_refused_unread(tmp_path):
    latin = tmp_path / "latin.toml"
    latin.write_bytes("# caf\xe9\nmp = 1.0\n".encode("latin-1"))
    huge = tmp_path / "huge.toml"
    huge.write_text("mp = 1.0\n" + "#" * (1 << 20), encoding="utf-8")
    cases = [(latin, "line 1 is not UTF-8 text (byte 0xe9)"), (huge, "bytes, more than the 1048576")]
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp_path / "fifo.toml")
        cases.append((tmp_path / "fifo.toml", "is not a regular file"))
    for path, fragment in cases:
        with pytest.raises(ValueError) as info:
            cli._read_parameters(str(path))
        assert one_line(info.value, fragment).startswith(f"--params: {path}")
    good = tmp_path / "good.json"
    good.write_text('{"mp": 11.79, "ml": 4}', encoding="utf-8")
    assert cli._read_parameters(str(good)) == {"mp": 11.79, "ml": 4.0}
