"""Geometry files: load, validate and hold a Gantry-Tau geometry exactly.

A geometry file (TOML, SI units) describes the six links A–F, the nominal workspace and the
nominal inertial parameters; see ``geometry/gantry_tau.toml``. Every number is read as an
exact decimal and held as a SymPy ``Rational``, so that geometric relations the derivation
relies on (a pair of links translated along Y, say) hold exactly and the generated code folds
them into the same constants.

Frames: the world frame has X along the tracks, Z up (gravity along -Z). A link's carriage
joint is ``(q[track], Y, Z)``; its platform joint is given in the TCP frame of the unrotated
platform.

As-built fields (optional, written by ``gtau calibrate``; all zero on a drawing):

* ``links.<L>.carriage_offset``: the X of the link's carriage joint ahead of the carriage
  position, m (the joint is at ``(s + carriage_offset, Y, Z)``, s the true carriage position);
* ``[encoders] offset``: the encoder zeros of q1..q3 (or q1..q5), m: true carriage position (or
  telescopic length) = reading + offset; the kernels take and return readings;
* ``[tracks] yaw``, ``pitch``: the tracks' directions, rad (tracks 1..3). Only the calibration
  model tilts a track; the generated kernels take every track along X and refuse others.
"""

from __future__ import annotations

import hashlib
import math
import re
import sys
import tomllib
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

import sympy as sp

from gtau_runtime import _files
from gtau_runtime._files import short

LINK_TRACKS = {"A": 2, "B": 2, "C": 3, "D": 3, "E": 3, "F": 1}
"""Link name -> the track (1, 2, 3) its carriage runs on."""

BODY_PARAMETERS = {
    "long": ("ml", "Ilxx", "Ilyy", "Ilzz"),
    "short": ("ms", "Isxx", "Isyy", "Iszz"),
    "telescopic": ("mt", "Itxx", "Ityy", "Itzz"),
}
"""Body type -> (mass, Ixx, Iyy, Izz) parameter names; inertia about the centre of mass in
the link frame (z along the link)."""

PLATFORM_PARAMETERS = ("mp", "mpcx", "mpcy", "mpcz", "Ipxx", "Ipyy", "Ipzz")

INERTIAL_PARAMETERS = (
    PLATFORM_PARAMETERS + BODY_PARAMETERS["short"] + BODY_PARAMETERS["long"] + (BODY_PARAMETERS["telescopic"])
)
"""The 19 inertial parameters of the Tau structure, in the order of ``[inertial]`` and of the
regressor columns."""

ACTUATOR_PARAMETERS = ("ma1", "ma2", "ma3", "ma4", "ma5")
"""Optional ``[inertial]`` fields: the reflected mass of actuator i's moving parts and drive (kg),
kinetic energy ½·ma_i·q̇_i², so that actuator i adds ma_i·q̈_i to its force. ma1..ma3 move the
carriages along X; ma4, ma5 (5-DOF machine) act along the telescopic links B and D. Absent: 0."""


def actuator_parameters(dof: int) -> tuple[str, ...]:
    """The actuator masses of a machine with ``dof`` actuators: ``ma1`` .. ``ma{dof}``."""
    return ACTUATOR_PARAMETERS[:dof]


def machine_parameters(dof: int) -> tuple[str, ...]:
    """Every named parameter of a machine, in kernel order: the 19 inertial ones, then ma1..ma{dof}."""
    return INERTIAL_PARAMETERS + actuator_parameters(dof)


WORKSPACE_AXES = ("x", "y", "z", "rx", "rz")
SEARCH_AXES = ("x", "y", "z", "rx", "rz", "ry")
DEFAULT_SEARCH_BOUNDS = {
    "x": (-1.0, 2.0),
    "y": (-1.0, 1.0),
    "z": (0.0, 1.5),
    "rx": (-math.pi / 6, math.pi / 6),
    "rz": (-math.pi / 6, math.pi / 6),
    "ry": (-math.pi / 2, 0.0),
}
"""Bounds of the forward-kinematics search: the TCP box of eq. 4.3 and the rotations of eq. 4.2
(m, rad). A geometry file may replace any of them in an optional ``[search_bounds]`` table."""
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9 ._+()-]{0,79}")
"""What a geometry may call itself: the name is written into generated comments and docstrings."""
SAFE_STEM = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
"""What a geometry file's name (without ``.toml``) may be: it names the generated folder."""
TOP_LEVEL_KEYS = {
    "name",
    "gravity",
    "workspace",
    "search_bounds",
    "limits",
    "links",
    "inertial",
    "metadata",
    "description",
    "encoders",
    "tracks",
}
LEG_CONDITION = 1e4
"""Default ``[limits] leg_condition``: the largest condition number of a leg, 1/|u_x| with u_x the
X component of the link's unit vector. Where a link turns perpendicular to its track (its reach
limit, the "carriage ahead" boundary) the leg Jacobian becomes singular; the square root that
places the carriage loses relative accuracy eps/(2·u_x²), so beyond 1e4 (u_x above -1e-4, within
a few nanometres of the reach) rates and forces are rounding noise and the kernels refuse the pose."""
ROBOT_CONDITION = 1e8
"""Default ``[limits] robot_condition``: the largest Frobenius condition number
|dq/dx|_F·|dx/dq|_F of the robot Jacobian (at least its 2-norm condition). It grows without bound
at a type-2 singularity, where the forces that hold the platform grow with it and the solves
lose log10(condition) digits; the nominal workspace stays below about 1e3 and the whole search
box below 1e6 (mixed m and rad on the 5-DOF machine), so 1e8 (8 digits lost) only refuses poses
at a singularity."""
LIMITS = {"leg_condition": LEG_CONDITION, "robot_condition": ROBOT_CONDITION}
"""The optional ``[limits]`` fields and their defaults (each at least 10)."""
LINK_KEYS = {"track", "carriage", "platform", "length", "body"}
OPTIONAL_LINK_KEYS = {"carriage_offset"}
MAX_CARRIAGE_OFFSET = 0.1
"""Largest |carriage_offset| (m): an as-built joint sits near its drawing position."""
MAX_ENCODER_OFFSET = 1.0
"""Largest |[encoders] offset| (m)."""
MAX_TRACK_ANGLE = 0.1
"""Largest |[tracks] yaw|, |pitch| (rad): a track's direction a small angle off X."""
ENCODERS = 5
"""q1..q5: ``[encoders] offset`` lists 3 (carriages) or 5 (and the telescopic lengths) zeros."""


MAX_GEOMETRY_BYTES = _files.MAX_GEOMETRY_BYTES
"""Largest geometry file read (1 MiB; gtau's own are about 2 kB)."""

# The magnitudes a geometry may hold (each bound inclusive). Each is far beyond any real machine
# (a Gantry-Tau is a few metres across, its bodies weigh kilograms), and together they keep the
# derivation finite: its constants are products of a few of these (m·g·l at most 1e12, an inertia
# times a squared coordinate 1e18), far from the 1.8e308 at which a double overflows. Without them
# a 1.7e308 kg·m² inertia generated kernels whose manifest held Infinity, and a 1e308 m link
# failed 40 s into the derivation naming no field.
MAX_COORDINATE = 1e3
"""Largest |coordinate| (m): carriage and platform joints, workspace and search-bounds X, Y, Z."""
MAX_ANGLE = 2 * math.pi
"""Largest |angle| (rad) of a workspace or search bound: a full turn (beyond it a bound names
the same orientations again)."""
MAX_LENGTH = 1e3
"""Longest link (m)."""
MAX_MASS = 1e6
"""Largest mass (kg): the platform, a link body, an actuator's reflected mass (ma1..ma5)."""
MAX_FIRST_MOMENT = MAX_MASS * MAX_COORDINATE
"""Largest |mpcx|, |mpcy|, |mpcz| (kg·m): the largest mass at the largest coordinate (1e9)."""
MAX_INERTIA = MAX_MASS * MAX_LENGTH**2
"""Largest moment of inertia (kg·m²): the largest mass all at the longest length from its centre
of mass (1e12), so that every mass and size the bounds above allow has an inertia allowed too."""
MAX_GRAVITY = 1e3
"""Largest gravity (m/s², about 100 g)."""
MAX_LIMIT = 1e15
"""Largest ``[limits]`` condition number. A condition number c costs log10(c) digits of the 16 a
double holds, so beyond 1/eps (about 4.5e15) every digit is lost and a larger limit refuses no
more poses; the kernels compare squared condition numbers (at most 1e30 here; 1e155 squared
overflowed to an OverflowError in the derivation)."""


class GeometryError(ValueError):
    """A geometry file is malformed or describes a machine the pipeline cannot model."""


@dataclass(frozen=True)
class Link:
    """One link: carriage joint (Y, Z) in m, platform joint (x, y, z) in m (TCP frame)."""

    name: str
    track: int
    carriage: tuple[sp.Rational, sp.Rational]
    platform: tuple[sp.Rational, sp.Rational, sp.Rational]
    length: sp.Rational
    body: str
    carriage_offset: sp.Rational = sp.S.Zero
    """X of the carriage joint ahead of the true carriage position (as-built; m)."""

    @property
    def body_parameters(self) -> tuple[str, str, str, str]:
        """Names of (mass, Ixx, Iyy, Izz) of this link's body type."""
        return BODY_PARAMETERS[self.body]


@dataclass(frozen=True)
class Geometry:
    """A validated geometry, every number an exact ``Rational``."""

    name: str
    path: Path
    sha256: str
    gravity: sp.Rational
    workspace: dict[str, tuple[float, float]]
    links: dict[str, Link]
    inertial: dict[str, sp.Rational]
    """Nominal parameters: the 19 of ``INERTIAL_PARAMETERS``, then ``ACTUATOR_PARAMETERS`` (0 where absent)."""
    search_bounds: dict[str, tuple[float, float]]
    """Forward-kinematics search box (eq. 4.2–4.3 unless the file says otherwise), m and rad."""
    leg_condition: float = LEG_CONDITION
    """``[limits] leg_condition``: the largest leg condition number a kernel accepts (see ``LEG_CONDITION``)."""
    robot_condition: float = ROBOT_CONDITION
    """``[limits] robot_condition``: the largest robot-Jacobian condition number a kernel accepts
    (see ``ROBOT_CONDITION``)."""
    encoder_offsets: tuple = (sp.S.Zero,) * ENCODERS
    """``[encoders] offset`` of q1..q5 (m; zero where absent): true position = reading + offset."""
    track_angles: tuple = ((sp.S.Zero, sp.S.Zero),) * 3
    """``[tracks]`` (yaw, pitch) of tracks 1..3 (rad)."""

    @property
    def as_built(self) -> bool:
        """Whether any as-built field is non-zero."""
        return bool(
            any(self.encoder_offsets)
            or any(a for pair in self.track_angles for a in pair)
            or any(link.carriage_offset for link in self.links.values())
        )

    def encoder_offset(self, actuator: int) -> sp.Rational:
        """The encoder zero of actuator ``actuator`` (0-based): true position = reading + offset (m)."""
        return self.encoder_offsets[actuator]

    @property
    def stem(self) -> str:
        """File name without suffix: names the folder of generated code for this geometry."""
        return self.path.stem

    def link(self, name: str) -> Link:
        return self.links[name]


def _number(value: object, where: str, *, positive: bool = False, nonnegative: bool = False):
    """An exact ``Rational`` of a TOML number that round-trips to a finite, normal double (0 or
    at least ``sys.float_info.min`` in magnitude: neither overflows nor silently becomes 0)."""
    if isinstance(value, bool) or not isinstance(value, (int, Decimal)):
        raise GeometryError(f"{where}: expected a number, got {short(value)}")
    if isinstance(value, Decimal) and not value.is_finite():
        raise GeometryError(f"{where}: must be finite, got {value}")
    try:
        double = float(value)
    except OverflowError:
        double = math.inf
    if not math.isfinite(double) or (value != 0 and abs(double) < sys.float_info.min):
        raise GeometryError(f"{where}: {value} is not a finite, normal double (magnitude 2.2e-308 .. 1.8e308)")
    if positive and not value > 0:
        raise GeometryError(f"{where}: must be positive, got {value}")
    if nonnegative and not value >= 0:
        raise GeometryError(f"{where}: must not be negative, got {value}")
    return sp.Rational(str(value))


def _within(number: sp.Rational, bound: float, where: str, unit: str, why: str = "far beyond any real machine"):
    """``number`` when its magnitude is at most ``bound`` (one of the ``MAX_...`` above), else a
    GeometryError naming ``where``."""
    if abs(float(number)) > bound:
        unit = f" {unit}" if unit else ""
        raise GeometryError(
            f"{where}: {float(number):.6g}{unit} is out of range (at most {bound:.6g}{unit} in magnitude, {why})"
        )
    return number


def _vector(value: object, n: int, where: str, bound: float = MAX_COORDINATE, unit: str = "m") -> tuple:
    """A list of ``n`` numbers, each of magnitude at most ``bound`` (``unit``)."""
    if not isinstance(value, list) or len(value) != n:
        raise GeometryError(f"{where}: expected a list of {n} numbers, got {short(value)}")
    return tuple(_within(_number(v, f"{where}[{i}]"), bound, f"{where}[{i}]", unit) for i, v in enumerate(value))


def _bound_vector(value: object, axis: str, where: str) -> tuple:
    """A ``[lower, upper]`` pair of workspace or search-bounds axis ``axis``: m, or rad for rx, ry, rz."""
    if axis.startswith("r"):
        return _vector(value, 2, where, MAX_ANGLE, "rad")
    return _vector(value, 2, where)


def _table(data: dict, key: str) -> dict:
    """The top-level table ``key``."""
    if key not in data:
        raise GeometryError(f"{key}: missing table [{key}]")
    value = data[key]
    if not isinstance(value, dict):
        raise GeometryError(f"{key}: expected a table")
    return value


_PLAIN_KEY = re.compile(r"[A-Za-z0-9_.+-]{1,40}")
MAX_NAMED = 10
"""Most unknown fields an error message lists (it counts the rest)."""


def _reject_unknown(table: dict, known: set, where: str) -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        names = [k if _PLAIN_KEY.fullmatch(k) else short(k) for k in unknown[:MAX_NAMED]]
        more = f" and {len(unknown) - MAX_NAMED} more" if len(unknown) > MAX_NAMED else ""
        raise GeometryError(f"{where}: unknown field(s) {', '.join(names)}{more}")


def _parse_link(name: str, data: dict) -> Link:
    where = f"links.{name}"
    _reject_unknown(data, LINK_KEYS | OPTIONAL_LINK_KEYS, where)
    for key in sorted(LINK_KEYS):
        if key not in data:
            raise GeometryError(f"{where}: missing field '{key}'")
    track = data["track"]
    if isinstance(track, bool) or not isinstance(track, int) or track != LINK_TRACKS[name]:
        raise GeometryError(f"{where}.track: link {name} runs on track {LINK_TRACKS[name]}, got {short(track)}")
    body = data["body"]
    if body not in BODY_PARAMETERS:
        known = ", ".join(sorted(BODY_PARAMETERS))
        raise GeometryError(f"{where}.body: unknown body type {short(body)} (known: {known})")
    return Link(
        name=name,
        track=track,
        carriage=_vector(data["carriage"], 2, f"{where}.carriage"),
        platform=_vector(data["platform"], 3, f"{where}.platform"),
        length=_within(_number(data["length"], f"{where}.length", positive=True), MAX_LENGTH, f"{where}.length", "m"),
        body=body,
        carriage_offset=_bounded(data.get("carriage_offset", 0), MAX_CARRIAGE_OFFSET, f"{where}.carriage_offset", "m"),
    )


def _bounded(value: object, bound: float, where: str, unit: str) -> sp.Rational:
    """A number of magnitude at most ``bound`` (an as-built correction, not a new machine)."""
    number = _number(value, where)
    if abs(number) > sp.Rational(str(bound)):
        raise GeometryError(f"{where}: {value} is too large for an as-built correction (at most {bound:g} {unit})")
    return number


def _as_built_tables(data: dict) -> tuple[tuple, tuple]:
    """The optional ``[encoders]`` and ``[tracks]`` tables (see the module docstring): the
    encoder offsets of q1..q5 and the (yaw, pitch) of tracks 1..3."""
    encoder_offsets: tuple = (sp.S.Zero,) * ENCODERS
    encoders = data.get("encoders", {})
    if not isinstance(encoders, dict):
        raise GeometryError("encoders: expected a table")
    _reject_unknown(encoders, {"offset"}, "encoders")
    if "offset" in encoders:
        offsets = encoders["offset"]
        if not isinstance(offsets, list) or len(offsets) not in (3, ENCODERS):
            raise GeometryError(
                f"encoders.offset: expected a list of 3 or {ENCODERS} numbers (q1..), got {short(offsets)}"
            )
        values = [_bounded(v, MAX_ENCODER_OFFSET, f"encoders.offset[{i}]", "m") for i, v in enumerate(offsets)]
        encoder_offsets = tuple(values + [sp.S.Zero] * (ENCODERS - len(values)))
    tracks = data.get("tracks", {})
    if not isinstance(tracks, dict):
        raise GeometryError("tracks: expected a table")
    _reject_unknown(tracks, {"yaw", "pitch"}, "tracks")
    angles = {}
    for key in ("yaw", "pitch"):
        values = tracks.get(key, [0, 0, 0])
        if not isinstance(values, list) or len(values) != 3:
            raise GeometryError(f"tracks.{key}: expected a list of 3 numbers (tracks 1..3), got {short(values)}")
        angles[key] = [_bounded(v, MAX_TRACK_ANGLE, f"tracks.{key}[{i}]", "rad") for i, v in enumerate(values)]
    return encoder_offsets, tuple(zip(angles["yaw"], angles["pitch"]))


def _toml(text: str, path: Path) -> dict:
    """The TOML table of ``text`` (read from ``path``), its numbers as exact ``Decimal``s. The text
    is scanned first (``_files.check_text``: nesting and number lengths bounded, so neither the
    parser's recursion nor Python's 4300-digit int limit nor SymPy fails on it), the parsed table's
    depth after (dotted keys nest without brackets); each failure a GeometryError naming the file."""
    try:
        _files.check_text(text, path, "geometry", "toml")
    except ValueError as err:
        raise GeometryError(str(err)) from None
    try:
        data = tomllib.loads(text, parse_float=Decimal)
    except tomllib.TOMLDecodeError as err:
        raise GeometryError(f"geometry: {path}: not valid TOML: {err}") from None
    except (RecursionError, ValueError, MemoryError) as err:  # what the scan above should already have refused
        raise GeometryError(f"geometry: {path}: cannot be read ({type(err).__name__}: {short(str(err))})") from None
    if _files.nesting_depth(data) > _files.MAX_DEPTH:
        raise GeometryError(
            f"geometry: {path}: tables nested more than {_files.MAX_DEPTH} deep (dotted keys and [a.b] headers count)"
        )
    return data


def parse_geometry(text: str, path: Path) -> Geometry:
    """Parse and validate geometry TOML ``text`` (read from ``path``). A GeometryError names the
    field (``inertial.ml: ...``), or the file for a file that is not TOML within gtau's bounds
    (``geometry: <path>: line 3 (mp): ...``); ``load_geometry`` names the file in both."""
    path = Path(path)
    data = _toml(text, path)
    _reject_unknown(data, TOP_LEVEL_KEYS, "top level")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise GeometryError("name: missing or not a string")
    if not SAFE_NAME.fullmatch(name):
        raise GeometryError(
            f"name: {short(name)} may hold only letters, digits, spaces and . _ + - ( ), at most 80 characters "
            "(it is written into the generated code)"
        )
    if not SAFE_STEM.fullmatch(path.stem):
        raise GeometryError(
            f"file name {short(path.name)}: a geometry file's name may hold only letters, digits and _ . - (it names "
            "the folder and modules of the generated code)"
        )
    if "gravity" not in data:
        raise GeometryError("gravity: missing field")
    gravity = _within(_number(data["gravity"], "gravity", nonnegative=True), MAX_GRAVITY, "gravity", "m/s²")

    workspace_table = _table(data, "workspace")
    _reject_unknown(workspace_table, set(WORKSPACE_AXES), "workspace")
    workspace = {}
    for axis in WORKSPACE_AXES:
        if axis not in workspace_table:
            raise GeometryError(f"workspace: missing field '{axis}'")
        lo, hi = _bound_vector(workspace_table[axis], axis, f"workspace.{axis}")
        if not lo < hi:
            raise GeometryError(f"workspace.{axis}: lower bound {lo} must be below upper bound {hi}")
        workspace[axis] = (float(lo), float(hi))

    search_bounds = _search_bounds(data.get("search_bounds", {}), workspace)
    limits = _limits(data.get("limits", {}))

    links_table = _table(data, "links")
    _reject_unknown(links_table, set(LINK_TRACKS), "links")
    links = {}
    for link_name in LINK_TRACKS:
        if link_name not in links_table:
            raise GeometryError(f"links: missing link '{link_name}'")
        if not isinstance(links_table[link_name], dict):
            raise GeometryError(f"links.{link_name}: expected a table")
        links[link_name] = _parse_link(link_name, links_table[link_name])

    inertial_table = _table(data, "inertial")
    _reject_unknown(inertial_table, set(INERTIAL_PARAMETERS) | set(ACTUATOR_PARAMETERS), "inertial")
    masses = {"mp", "ms", "ml", "mt"}
    first_moments = {"mpcx", "mpcy", "mpcz"}
    inertial = {}
    for key in INERTIAL_PARAMETERS:
        if key not in inertial_table:
            raise GeometryError(f"inertial: missing field '{key}'")
        number = _number(
            inertial_table[key],
            f"inertial.{key}",
            positive=key in masses,
            nonnegative=key not in masses | first_moments,
        )
        bound, unit = (
            (MAX_MASS, "kg")
            if key in masses
            else (MAX_FIRST_MOMENT, "kg·m")
            if key in first_moments
            else (MAX_INERTIA, "kg·m²")
        )
        inertial[key] = _within(number, bound, f"inertial.{key}", unit)
    for key in ACTUATOR_PARAMETERS:
        number = _number(inertial_table.get(key, 0), f"inertial.{key}", nonnegative=True)
        inertial[key] = _within(number, MAX_MASS, f"inertial.{key}", "kg")

    encoder_offsets, track_angles = _as_built_tables(data)
    return Geometry(
        name=name,
        path=path,
        sha256=hashlib.sha256(text.encode("utf-8")).hexdigest(),
        gravity=gravity,
        workspace=workspace,
        links=links,
        inertial=inertial,
        search_bounds=search_bounds,
        encoder_offsets=encoder_offsets,
        track_angles=track_angles,
        **limits,
    )


def _limits(table: object) -> dict[str, float]:
    """The optional ``[limits]`` table: the fields of ``LIMITS`` (each at least 10 and at most
    ``MAX_LIMIT``; defaults there)."""
    if not isinstance(table, dict):
        raise GeometryError("limits: expected a table")
    _reject_unknown(table, set(LIMITS), "limits")
    limits = dict(LIMITS)
    for field in sorted(table):
        value = _number(table[field], f"limits.{field}", positive=True)
        if value < 10:
            raise GeometryError(f"limits.{field}: must be at least 10, got {short(table[field])}")
        limits[field] = float(
            _within(value, MAX_LIMIT, f"limits.{field}", "", "beyond it every digit of a double is lost")
        )
    return limits


def _search_bounds(table: object, workspace: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """The ``[search_bounds]`` table over the defaults; each must hold the nominal workspace."""
    if not isinstance(table, dict):
        raise GeometryError("search_bounds: expected a table")
    _reject_unknown(table, set(SEARCH_AXES), "search_bounds")
    bounds = dict(DEFAULT_SEARCH_BOUNDS)
    for axis in SEARCH_AXES:
        if axis in table:
            lo, hi = _bound_vector(table[axis], axis, f"search_bounds.{axis}")
            if not lo < hi:
                raise GeometryError(f"search_bounds.{axis}: lower bound {lo} must be below upper bound {hi}")
            bounds[axis] = (float(lo), float(hi))
        if axis in workspace and not (bounds[axis][0] <= workspace[axis][0] and workspace[axis][1] <= bounds[axis][1]):
            raise GeometryError(
                f"search_bounds.{axis}: {list(bounds[axis])} must contain the workspace's {list(workspace[axis])}"
            )
    return bounds


def load_geometry(path: str | Path) -> Geometry:
    """Read and validate the geometry file at ``path``: a regular file (a FIFO or a device is
    refused, never opened) of at most ``MAX_GEOMETRY_BYTES``, UTF-8 TOML (``parse_geometry``).
    Raises a one-line ``GeometryError`` naming the file and, where there is one, the field
    (``geometry: <path>: inertial.ml: ...``), before any derivation work."""
    path = Path(path)
    try:
        text = _files.read_text(path, "geometry", MAX_GEOMETRY_BYTES)
    except ValueError as err:  # not a regular file, too large, unreadable, not UTF-8: it names the file
        raise GeometryError(str(err)) from None
    try:
        return parse_geometry(text, path)
    except GeometryError as err:
        message, prefix = str(err), f"geometry: {path}: "
        raise GeometryError(message if message.startswith(prefix) else prefix + message) from None


def _translated_pair(geometry: Geometry, first: str, second: str) -> list[str]:
    """Conditions for link ``second`` to be link ``first`` translated along Y."""
    a, b = geometry.links[first], geometry.links[second]
    problems = []
    dy_carriage = b.carriage[0] - a.carriage[0]
    if b.carriage[1] != a.carriage[1]:
        problems.append(f"links {first}/{second}: carriage joints must be at one Z (a pair translated along Y)")
    if b.carriage_offset != a.carriage_offset:
        problems.append(
            f"links {first}/{second}: carriage joints must have one carriage_offset (a pair translated along Y)"
        )
    if (b.platform[0], b.platform[2]) != (a.platform[0], a.platform[2]):
        problems.append(f"links {first}/{second}: platform joints must differ in y only (a pair translated along Y)")
    elif b.platform[1] - a.platform[1] != dy_carriage:
        problems.append(
            f"links {first}/{second}: platform joints must be translated along Y by the carriage offset {dy_carriage}"
        )
    if a.length != b.length:
        problems.append(f"links {first}/{second}: lengths must be equal")
    return problems


def track_direction_violations(geometry: Geometry) -> list[str]:
    """The tracks not along X (``[tracks]`` yaw or pitch non-zero): the generated kernels move
    every carriage along X (its rates, the carriage forces), only the calibration model tilts one."""
    return [
        f"tracks: track {t} is not along X (yaw {yaw}, pitch {pitch} rad)"
        for t, (yaw, pitch) in enumerate(geometry.track_angles, start=1)
        if yaw or pitch
    ]


def pair_violations(geometry: Geometry) -> list[str]:
    """What breaks the 3-DOF machine's locked links: A/B and C/D must be pairs translated along
    Y (carriage and platform joints alike, equal lengths), so that with rX = rZ = 0 each locked
    link stays parallel to its partner and the six constraints leave three degrees of freedom."""
    return _translated_pair(geometry, "A", "B") + _translated_pair(geometry, "C", "D")


def closed_form_violations(geometry: Geometry) -> list[str]:
    """The conditions of the 3-DOF closed-form rY (thesis ch. 4.3.1) that ``geometry`` breaks.

    C and E must share one carriage joint and sit mirror-symmetric about the platform's y-z
    plane (x_E = -x_C, the z axis between them) at one y and one height, with equal lengths:
    then the carriage joint lies in the plane bisecting C–E. Otherwise rY comes from the
    polynomial solver (``codegen.ry_solver``).
    """
    problems = []
    c, e = geometry.links["C"], geometry.links["E"]
    if c.carriage != e.carriage or c.carriage_offset != e.carriage_offset:
        problems.append("links C/E: must share one carriage joint")
    if c.platform[0] == 0 or e.platform[0] != -c.platform[0]:
        problems.append("links C/E: platform joints must be symmetric about the platform's z axis (x_E = -x_C != 0)")
    if e.platform[1] != c.platform[1] or e.platform[2] != c.platform[2]:
        problems.append("links C/E: platform joints must be at one y and one height")
    if c.length != e.length:
        problems.append("links C/E: lengths must be equal")
    return problems
