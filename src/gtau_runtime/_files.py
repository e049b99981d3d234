"""Bounded reading of the files gtau reads: geometry and parameter files, manifests, kernel
modules, data files.

Every read goes through ``read_bytes`` (or ``read_text``): only a regular file is opened (a FIFO,
a device or a folder is refused by name before anything blocks on it), and no more than
``max_bytes`` are read. Text formats (TOML, JSON) are then scanned by ``check_text`` before they
are parsed: their nesting depth and the length of every number are bounded, so that neither a
parser's recursion nor Python's int conversion (4300 digits) nor SymPy fails on them with an
error that names nothing. Every error is a ``ValueError`` naming the file, and the line and the
key where the text has them.
"""

from __future__ import annotations

import itertools
import os
import re
import reprlib
import stat
from pathlib import Path

MAX_GEOMETRY_BYTES = 2**20
"""Largest geometry file read (1 MiB; a geometry file is a few KiB)."""
MAX_DEPTH = 32
"""Deepest nesting of arrays and tables (``[``, ``{``, and dotted keys' levels after parsing)
accepted in a TOML or JSON file we read; gtau's own files nest at most 6 deep."""
MAX_DIGITS = 40
"""Most digits (and ``_`` separators) in one number of a TOML or JSON file: a double holds 17
significant digits, so more say nothing a double can keep."""
_short = reprlib.Repr()
_short.maxstring = 60
_short.maxother = 60


def short(value: object) -> str:
    """``repr(value)`` shortened for an error message (strings and containers to about 60 characters)."""
    return _short.repr(value)


def read_bytes(path: str | Path, what: str, max_bytes: int) -> bytes:
    """The contents of the regular file ``path``, at most ``max_bytes`` long; else a ValueError
    that starts with ``what`` (the argument or option that named the file) and names the file:
    missing, not a regular file (never opened, so a FIFO cannot block), too large or unreadable."""
    path = Path(path)
    try:
        info = os.stat(path)
    except OSError as err:
        raise ValueError(f"{what}: cannot read {path}: {err.strerror or err}") from None
    if not stat.S_ISREG(info.st_mode):
        kind = "a folder" if stat.S_ISDIR(info.st_mode) else "not a regular file (a FIFO, socket or device)"
        raise ValueError(f"{what}: {path} is {kind}; give a regular file")
    if info.st_size > max_bytes:
        raise ValueError(
            f"{what}: {path} is {info.st_size} bytes, more than the {max_bytes} a file of this kind may be"
        )
    try:  # O_NONBLOCK: should the path be swapped for a FIFO since the stat, the open does not wait for a writer
        descriptor = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as err:
        raise ValueError(f"{what}: cannot read {path}: {err.strerror or err}") from None
    with os.fdopen(descriptor, "rb") as stream:
        if not stat.S_ISREG(os.fstat(stream.fileno()).st_mode):
            raise ValueError(f"{what}: {path} is not a regular file; give a regular file")
        size = os.fstat(stream.fileno()).st_size
        data = stream.read(min(size, max_bytes) + 1)  # a read of n bytes allocates n first: never the bound
        while len(data) <= max_bytes and len(data) > size:  # it grew since: the rest, a MiB at a time
            more = stream.read(min(2**20, max_bytes + 1 - len(data)))
            if not more:
                break
            data += more
    if len(data) > max_bytes:
        raise ValueError(f"{what}: {path} is more than the {max_bytes} bytes a file of this kind may be")
    return data


def read_text(path: str | Path, what: str, max_bytes: int) -> str:
    """``read_bytes`` decoded as UTF-8; text that is not names the file and the line."""
    data = read_bytes(path, what, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise ValueError(
            f"{what}: {path}: line {line} is not UTF-8 text (byte {data[err.start]:#04x}); save the file as UTF-8"
        ) from None


_SKIPPED = {
    "json": re.compile(r'"(?:[^"\\]|\\.)*"'),
    "toml": re.compile(r'"""[\s\S]*?"""|\'\'\'[\s\S]*?\'\'\'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'|#[^\n]*'),
}
"""Strings (and TOML's comments), removed before the quick scan."""
_LONG_NUMBER = re.compile(rf"[0-9_]{{{MAX_DIGITS + 1},}}")
_BRACKETS = bytes(range(256)).translate(None, b"[]{}")


def check_text(text: str, path: str | Path, what: str, syntax: str, max_depth: int = MAX_DEPTH) -> None:
    """Scan TOML or JSON (``syntax``) ``text`` before it is parsed: a ValueError naming ``path``,
    the line and its key where arrays and tables nest deeper than ``max_depth`` or a number has
    more than ``MAX_DIGITS`` digits. Strings and comments are skipped as the format defines them.
    A quick scan (regular expressions) clears most texts; one it does not clear is scanned
    character by character, which names the line or finds nothing wrong."""
    bare = _SKIPPED[syntax].sub('""', text)
    brackets = bare.encode("utf-8", "replace").translate(None, _BRACKETS)
    deepest = max(itertools.accumulate(1 if b in b"[{" else -1 for b in brackets), default=0)
    if deepest <= max_depth and not _LONG_NUMBER.search(bare):
        return
    _scan(text, path, what, syntax, max_depth)


def _scan(text: str, path: str | Path, what: str, syntax: str, max_depth: int) -> None:
    """``check_text``'s exact scan, character by character."""
    depth = 0
    digits = 0
    line = 1
    i = 0
    n = len(text)
    toml = syntax == "toml"
    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
        if c.isdigit() or (c == "_" and digits):
            digits += 1
            if digits > MAX_DIGITS:
                raise ValueError(
                    f"{what}: {path}: line {line}{_key_of(text, i)}: a number with more than {MAX_DIGITS} digits "
                    "(a double keeps 17)"
                )
            i += 1
            continue
        digits = 0
        if c in "[{":
            depth += 1
            if depth > max_depth:
                where = f"{what}: {path}: line {line}{_key_of(text, i)}"
                raise ValueError(f"{where}: arrays and tables nested more than {max_depth} deep")
        elif c in "]}":
            depth = max(depth - 1, 0)
        elif toml and c == "#":
            end = text.find("\n", i)
            i = n if end < 0 else end
            continue
        elif c == '"' or (toml and c == "'"):
            quote = text[i : i + 3] if toml and text[i : i + 3] in ('"""', "'''") else c
            end = _string_end(text, i + len(quote), quote, escapes=c == '"')
            line += text.count("\n", i, end)
            i = end
            continue
        i += 1


def _string_end(text: str, start: int, quote: str, escapes: bool) -> int:
    """Index just past the string that opened with ``quote`` before ``start`` (the end of the text
    for an unterminated one: the parser names that)."""
    i = start
    while True:
        end = text.find(quote, i)
        if end < 0:
            return len(text)
        if escapes:
            backslashes = 0
            while end - 1 - backslashes >= start and text[end - 1 - backslashes] == "\\":
                backslashes += 1
            if backslashes % 2:
                i = end + 1
                continue
        while text.startswith(quote[0], end + len(quote)) and len(quote) == 3:  # """a"""" ends at the last quotes
            end += 1
        return end + len(quote)


def _key_of(text: str, i: int) -> str:
    """`` (key name)`` of the line holding index ``i`` when it reads ``name = ...``, else ``""``."""
    start = text.rfind("\n", 0, i) + 1
    head = text[start:i]
    if "=" in head:
        key = head.split("=", 1)[0].strip().strip("\"'{, ")
        if key and len(key) <= 80:
            return f" ({key})"
    return ""


def nesting_depth(value: object, limit: int = MAX_DEPTH) -> int:
    """Depth of nested dicts and lists in a parsed value (0 for a scalar), counted without
    recursion and stopping past ``limit``."""
    deepest = 0
    stack = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children = list(item.values())
        elif isinstance(item, list):
            children = item
        else:
            continue
        depth += 1
        deepest = max(deepest, depth)
        if deepest > limit:
            return deepest
        stack.extend((child, depth) for child in children)
    return deepest
