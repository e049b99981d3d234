"""A small TOML writer (TOML 1.0) for the files gtau writes: as-built geometry files.

``toml_text(data)`` writes nested tables of strings, booleans, integers, floats, dates and
times, and arrays of them (tables in an array as inline tables), so that ``tomllib.loads`` of
the text gives back ``data`` exactly (``same``):

* a key is written bare when it is a bare key (``[A-Za-z0-9_-]+``), else as a quoted key; so
  ``"serial no."`` and ``"a.b"`` stay one key each. A bare key with a run of more than
  ``_files.MAX_DIGITS`` digits is quoted too, so that gtau's bounded reader takes the file;
* a string is a basic string with the escapes of the spec: ``\\" \\\\ \\b \\t \\n \\f \\r``
  and ``\\uXXXX`` for every other control character (U+0000..U+001F, U+007F), which TOML
  forbids raw; a lone surrogate (not a Unicode scalar value) cannot be written;
* a float is written with ``repr`` (the shortest text that reads back as the same double);
  integers within 64 bits (what TOML promises to hold);
* a table is ``[a."b c".d]`` below its parent's keys; a table holding only tables gets no
  header of its own (the headers of its tables define it).

Anything else (a non-finite float, an integer beyond 64 bits, a key that is not a string, a
type TOML has no form for, tables nested deeper than ``_files.MAX_DEPTH``) is a ValueError
naming the key path (``metadata."serial no."[2]``).
"""

from __future__ import annotations

import datetime
import math
import numbers
import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path

from gtau_runtime._files import MAX_DEPTH, MAX_DIGITS, check_text, nesting_depth, short

BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_LONG_NUMBER = re.compile(rf"[0-9][0-9_]{{{MAX_DIGITS},}}")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}
INT64 = (-(2**63), 2**63 - 1)
"""The integers TOML holds (a signed 64-bit integer)."""


def toml_text(data: Mapping) -> str:
    """TOML text of the table ``data`` (see the module docstring); a ValueError naming the key
    path of anything that cannot be written."""
    if not isinstance(data, Mapping):
        raise ValueError(f"expected a table at the top level, got {type(data).__name__}")
    if nesting_depth(data) > MAX_DEPTH:
        raise ValueError(f"tables and arrays nested more than {MAX_DEPTH} deep")
    lines: list[str] = []
    try:
        _table(data, (), lines)
    except RecursionError:  # nested through tuples or other mappings, which nesting_depth does not follow
        raise ValueError(f"tables and arrays nested more than {MAX_DEPTH} deep") from None
    return "\n".join(lines).lstrip("\n") + "\n"


def read_back(text: str, data: Mapping, path: str | Path, what: str) -> None:
    """A ValueError starting with ``what`` and naming ``path`` unless ``text`` (to be written to
    ``path``) passes gtau's bounded reader (``_files.check_text``) and ``tomllib`` reads it back
    as ``data`` (``same``): every file gtau writes is read back before it is written."""
    check_text(text, path, what, "toml")
    try:
        back = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError, ValueError) as err:
        raise ValueError(f"{what}: {path}: the text to write does not read back as TOML: {err}") from None
    if not same(back, data):
        changed = [k for k in {**data, **back} if not same(back.get(k), data.get(k))]
        raise ValueError(f"{what}: {path}: the text to write reads back changed (in {short(changed)})")


def key(name: object, path: str = "") -> str:
    """``name`` as a TOML key: bare when it may be, else a quoted (basic string) key."""
    if not isinstance(name, str):
        raise ValueError(f"{path or 'top level'}: a key must be a string, got {type(name).__name__} {short(name)}")
    if BARE_KEY.fullmatch(name) and not _LONG_NUMBER.search(name):
        return name
    return string(name, _join(path, "(a key)"))


def string(text: str, path: str = "") -> str:
    """``text`` as a TOML basic string (``"..."`` with the spec's escapes)."""
    out = []
    for c in text:
        if c in _ESCAPES:
            out.append(_ESCAPES[c])
        elif c < " " or c == "\x7f":
            out.append(f"\\u{ord(c):04X}")
        elif "\ud800" <= c <= "\udfff":
            raise ValueError(f"{path or 'top level'}: {short(text)} holds a lone surrogate (not Unicode text)")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def value(item: object, path: str) -> str:
    """The TOML text of one value (a table as an inline table) at key path ``path``."""
    if isinstance(item, bool):
        return "true" if item else "false"
    if isinstance(item, numbers.Integral):
        number = int(item)
        if not INT64[0] <= number <= INT64[1]:
            raise ValueError(f"{path}: the integer {short(number)} is beyond the 64 bits TOML holds")
        return str(number)
    if isinstance(item, numbers.Real):
        double = float(item)
        if not math.isfinite(double):
            raise ValueError(f"{path}: {double!r} cannot be written (gtau writes finite numbers only)")
        return repr(double)
    if isinstance(item, str):
        return string(item, path)
    if isinstance(item, datetime.datetime):  # before date: a datetime is a date
        offset = item.utcoffset()
        if offset is not None and offset % datetime.timedelta(minutes=1):
            raise ValueError(f"{path}: the time zone offset of {item} is not whole minutes (TOML's are)")
        return item.isoformat()
    if isinstance(item, datetime.date):
        return item.isoformat()
    if isinstance(item, datetime.time):
        if item.utcoffset() is not None:
            raise ValueError(f"{path}: a time of day with a time zone ({item}) has no TOML form")
        return item.isoformat()
    if isinstance(item, Mapping):
        pairs = [f"{key(k, path)} = {value(v, _join(path, key(k, path)))}" for k, v in item.items()]
        return "{" + ", ".join(pairs) + "}"
    if isinstance(item, Sequence) and not isinstance(item, (bytes, bytearray)):
        return "[" + ", ".join(value(v, f"{path}[{i}]") for i, v in enumerate(item)) + "]"
    raise ValueError(f"{path}: cannot write a {type(item).__name__} ({short(item)}) to TOML")


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def _table(table: Mapping, path: tuple[str, ...], lines: list[str]) -> None:
    """Append table ``table`` at ``path`` (keys as written): its header, keys, then its tables."""
    where = ".".join(path)
    here = [(k, v) for k, v in table.items() if not isinstance(v, Mapping)]
    below = [(k, v) for k, v in table.items() if isinstance(v, Mapping)]
    if path and (here or not below):
        lines += ["", f"[{where}]"]
    for k, v in here:
        name = key(k, where)
        lines.append(f"{name} = {value(v, _join(where, name))}")
    for k, v in below:
        _table(v, (*path, key(k, where)), lines)


def same(a: object, b: object) -> bool:
    """Whether ``a`` and ``b`` are the same TOML data: equal, of one kind each (a boolean is not
    an integer, an integer not a float), tables with the same keys, lists and tuples alike."""
    kind = next((k for k in _KINDS if isinstance(a, k)), None)
    if kind is None or next((k for k in _KINDS if isinstance(b, k)), None) is not kind:
        return False
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if kind is Sequence and isinstance(a, Sequence) and isinstance(b, Sequence):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return bool(a == b)


_KINDS: tuple[type, ...] = (
    bool,
    numbers.Integral,
    numbers.Real,
    str,
    datetime.datetime,
    datetime.date,
    datetime.time,
    Mapping,
    Sequence,
)
"""The kinds of TOML data ``same`` tells apart, the narrower first (a bool is an Integral, a
datetime a date, a str a Sequence)."""
