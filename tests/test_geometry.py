"""The geometry loader validates before any derivation and names the field or link."""

from __future__ import annotations

import re

import pytest
from helpers import DEFAULT_GEOMETRY

from codegen import six_coordinate
from codegen.geometry import GeometryError, closed_form_violations, load_geometry, pair_violations, parse_geometry
from codegen.machines import derive_gantry3, derive_gantry5

TEXT = DEFAULT_GEOMETRY.read_text()


def edited(old: str, new: str, count: int = 1) -> str:
    assert TEXT.count(old) >= count, old
    return TEXT.replace(old, new, count)


def link_block(name: str) -> tuple[int, int]:
    start = TEXT.index(f"[links.{name}]")
    end = TEXT.index("\n[", start + 1)
    return start, end


def edited_link(name: str, old: str, new: str) -> str:
    start, end = link_block(name)
    block = TEXT[start:end]
    assert old in block, (name, old)
    return TEXT[:start] + block.replace(old, new, 1) + TEXT[end:]


def test_default_geometry_loads_exactly():
    geometry = load_geometry(DEFAULT_GEOMETRY)
    assert geometry.links["A"].carriage[0] == pytest.approx(-0.45) and str(geometry.links["A"].carriage[0]) == "-9/20"
    assert list(geometry.inertial)[:2] == ["mp", "mpcx"] and len(geometry.inertial) == 19 + 5
    assert [geometry.inertial[f"ma{i}"] for i in range(1, 6)] == [0] * 5  # actuator masses: absent, 0
    assert closed_form_violations(geometry) == []


@pytest.mark.parametrize(
    "text, message",
    [
        (edited("gravity = 9.81", "gravity = nan"), r"gravity: must be finite"),
        (edited("mp = 11.790", "mp = inf"), r"inertial.mp: must be finite"),
        (edited("mp = 11.790", "mp = -1.0"), r"inertial.mp: must be positive"),
        (edited("Ipxx = 0.0614", "Ipxx = -0.1"), r"inertial.Ipxx: must not be negative"),
        (edited("mp = 11.790\n", ""), r"inertial: missing field 'mp'"),
        (edited("mp = 11.790", "mp = 11.790\nmass = 1.0"), r"inertial: unknown field\(s\) mass"),
        (edited("gravity = 9.81", "gravty = 9.81"), r"unknown field\(s\) gravty"),
        (edited_link("F", "length = 1.09", "length = 0.0"), r"links.F.length: must be positive"),
        (edited_link("F", "length = 1.09", "length = -1.09"), r"links.F.length: must be positive"),
        (edited_link("F", "length = 1.09", 'length = "long"'), r"links.F.length: expected a number"),
        (edited_link("C", "track = 3", "track = 2"), r"links.C.track: link C runs on track 3"),
        (edited_link("D", 'body = "telescopic"', 'body = "rubber"'), r"links.D.body: unknown body type 'rubber'"),
        (
            edited_link("A", "carriage = [-0.45, 1.60]", "carriage = [-0.45]"),
            r"links.A.carriage: expected a list of 2 numbers",
        ),
        (
            edited_link("A", "platform = [0.00, -0.10, 0.08]", "platform = [0.00, nan, 0.08]"),
            r"links.A.platform\[1\]: must be finite",
        ),
        (edited_link("E", "length = 1.25\n", ""), r"links.E: missing field 'length'"),
        (edited("[links.F]", "[links.G]"), r"links: unknown field\(s\) G"),
        (edited("x = [0.20, 1.80]", "x = [1.80, 0.20]"), r"workspace.x: lower bound"),
        (edited("rz = [-0.15, 0.15]\n", ""), r"workspace: missing field 'rz'"),
        ("name = [", r"not valid TOML"),
        (
            edited_link("C", "length = 1.25", "length = 1.25\ncarriage_offset = 0.5"),
            r"links.C.carriage_offset: 0.5 is too",
        ),
        (
            edited_link("C", "length = 1.25", "length = 1.25\ncarriage_offset = nan"),
            r"links.C.carriage_offset: must be",
        ),
        (TEXT + "\n[encoders]\noffset = [0.001, 0.002]\n", r"encoders.offset: expected a list of 3 or 5 numbers"),
        (TEXT + "\n[encoders]\noffset = [0.001, 0.002, 2.0]\n", r"encoders.offset\[2\]: 2.0 is too large"),
        (TEXT + "\n[encoders]\nzero = [0, 0, 0]\n", r"encoders: unknown field\(s\) zero"),
        (TEXT + "\n[tracks]\nyaw = [0, 0, 0.5]\n", r"tracks.yaw\[2\]: 0.5 is too large .* rad"),
        (TEXT + "\n[tracks]\npitch = [0, 0]\n", r"tracks.pitch: expected a list of 3 numbers"),
        ("tracks = 1\n" + TEXT, r"tracks: expected a table"),
    ],
)
def test_bad_fields_are_named(text, message):
    with pytest.raises(GeometryError, match=message):
        parse_geometry(text, DEFAULT_GEOMETRY)


PAIR_CASES = [
    (
        edited_link("B", "carriage = [-0.25, 1.60]", "carriage = [-0.25, 1.50]"),
        "links A/B: carriage joints must be at one Z",
    ),
    (
        edited_link("B", "platform = [0.00, 0.10, 0.08]", "platform = [0.00, 0.12, 0.08]"),
        "links A/B: platform joints must be translated along Y by the carriage offset",
    ),
    (edited_link("D", "length = 1.25", "length = 1.30"), "links C/D: lengths must be equal"),
    (
        edited_link("B", "length = 1.25", "length = 1.25\ncarriage_offset = 0.001"),
        "links A/B: carriage joints must have one carriage_offset",
    ),
]
CLOSED_FORM_CASES = [
    (
        edited_link("E", "carriage = [0.25, 0.00]", "carriage = [0.20, 0.00]"),
        "links C/E: must share one carriage joint",
    ),
    (
        edited_link("E", "length = 1.25", "length = 1.25\ncarriage_offset = 0.001"),
        "links C/E: must share one carriage joint",
    ),
    (
        edited_link("E", "platform = [-0.12, 0.00, -0.10]", "platform = [-0.10, 0.00, -0.10]"),
        "links C/E: platform joints must be symmetric",
    ),
    (
        edited_link("E", "platform = [-0.12, 0.00, -0.10]", "platform = [-0.12, 0.00, -0.12]"),
        "links C/E: platform joints must be at one y and one height",
    ),
]


@pytest.mark.parametrize("text, message", PAIR_CASES)
def test_locked_link_pairs_are_named(text, message):
    """The 3-DOF machine's locked links B and D must stay parallel to A and C."""
    geometry = parse_geometry(text, DEFAULT_GEOMETRY)
    assert any(message in problem for problem in pair_violations(geometry))
    assert closed_form_violations(geometry) == []


def test_the_3dof_machine_refuses_broken_pairs_before_deriving():
    """... and says what to do instead (the six-coordinate fallback)."""
    geometry = parse_geometry(PAIR_CASES[0][0], DEFAULT_GEOMETRY)
    expected = "3-DOF machine needs its locked links to stay parallel: .*" + re.escape(PAIR_CASES[0][1])
    expected += r".*six pose coordinates: `gtau generate` gives it the 5-DOF kernels"
    with pytest.raises(GeometryError, match=expected):
        derive_gantry3(geometry)
    assert six_coordinate.needed(geometry) and not six_coordinate.needed(load_geometry(DEFAULT_GEOMETRY))
    tilted = parse_geometry(PAIR_CASES[0][0] + "\n[tracks]\nyaw = [0, 0.001, 0]\n", DEFAULT_GEOMETRY)
    assert not six_coordinate.needed(tilted)  # refused for every machine instead
    rigid = parse_geometry(PAIR_CASES[0][0].replace('body = "telescopic"', 'body = "long"'), DEFAULT_GEOMETRY)
    with pytest.raises(GeometryError, match=r"B and D locked .*needs links B and D of body \"telescopic\" \(links.B"):
        six_coordinate.check(rigid)


def test_as_built_fields_load_and_tilted_tracks_are_refused_before_deriving():
    text = edited_link("F", "length = 1.09", "length = 1.09\ncarriage_offset = -0.0015")
    text += "\n[encoders]\noffset = [0.002, -0.001, 0.0005]\n\n[tracks]\nyaw = [0, 0.001, 0]\n"
    geometry = parse_geometry(text, DEFAULT_GEOMETRY)
    assert geometry.as_built and not load_geometry(DEFAULT_GEOMETRY).as_built
    assert str(geometry.links["F"].carriage_offset) == "-3/2000" and geometry.links["A"].carriage_offset == 0
    assert [str(v) for v in geometry.encoder_offsets] == ["1/500", "-1/1000", "1/2000", "0", "0"]
    assert [tuple(map(str, t)) for t in geometry.track_angles] == [("0", "0"), ("1/1000", "0"), ("0", "0")]
    with pytest.raises(GeometryError, match=r"move every carriage along X: tracks: track 2 is not along X"):
        derive_gantry5(geometry)


@pytest.mark.parametrize("text, message", CLOSED_FORM_CASES)
def test_closed_form_conditions_are_named(text, message):
    """Where the closed form does not hold, rY comes from the polynomial solver instead."""
    geometry = parse_geometry(text, DEFAULT_GEOMETRY)
    assert any(message in problem for problem in closed_form_violations(geometry))
    assert pair_violations(geometry) == []


def test_the_5dof_machine_needs_telescopic_links():
    geometry = parse_geometry(edited_link("D", 'body = "telescopic"', 'body = "long"'), DEFAULT_GEOMETRY)
    with pytest.raises(GeometryError, match=r"5-DOF machine needs telescopic links B and D \(links.D.body\)"):
        derive_gantry5(geometry)


def test_search_bounds_default_to_the_thesis_and_can_be_replaced():
    geometry = load_geometry(DEFAULT_GEOMETRY)
    assert geometry.search_bounds["x"] == (-1.0, 2.0) and geometry.search_bounds["z"] == (0.0, 1.5)
    assert geometry.search_bounds["ry"] == pytest.approx((-3.141592653589793 / 2, 0.0))
    text = edited("[workspace]", "[search_bounds]\nx = [-0.5, 2.5]\n\n[workspace]")
    assert parse_geometry(text, DEFAULT_GEOMETRY).search_bounds["x"] == (-0.5, 2.5)


@pytest.mark.parametrize(
    "table, message",
    [
        ("x = [0.5, 2.5]", "search_bounds.x: [0.5, 2.5] must contain the workspace's [0.2, 1.8]"),
        ("w = [0, 1]", "search_bounds: unknown field(s) w"),
        ("ry = [0.1, -0.1]", "search_bounds.ry: lower bound 1/10 must be below upper bound -1/10"),
    ],
)
def test_bad_search_bounds_are_named(table, message):
    text = edited("[workspace]", f"[search_bounds]\n{table}\n\n[workspace]")
    with pytest.raises(GeometryError, match=re.escape(message)):
        parse_geometry(text, DEFAULT_GEOMETRY)
