"""Text that reaches generated source: quoted by the target language's rules, never raw.

Strings from a geometry file (its name, its file name) and from the derivation (status
messages) end up in comments, docstrings and string literals of the generated Python and C.
The loader already restricts what a geometry may name itself (``codegen.geometry``); these
filters make each place safe on its own, whatever the text: a comment cannot be closed, a
docstring cannot be ended, a string literal holds exactly the text.
"""

from __future__ import annotations

_C_ESCAPES = {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\r": "\\r", "\t": "\\t", "?": "\\?"}


def _one_line(text: str) -> str:
    """Line breaks and other control characters as spaces: a comment stays one line."""
    return "".join(" " if ord(c) < 32 or ord(c) == 127 else c for c in str(text))


def c_string(text: str) -> str:
    """A C string literal holding ``text`` (ASCII escapes; other characters as octal bytes of UTF-8;
    ``?`` escaped against trigraphs)."""
    out = []
    for byte in str(text).encode("utf-8"):
        c = chr(byte)
        if c in _C_ESCAPES:
            out.append(_C_ESCAPES[c])
        elif 32 <= byte < 127:
            out.append(c)
        else:
            out.append(f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def c_comment(text: str) -> str:
    """``text`` safe inside a ``/* ... */`` comment: one line, no comment close or open."""
    return _one_line(text).replace("*/", "* /").replace("/*", "/ *")


def py_comment(text: str) -> str:
    """``text`` safe after ``#``: one line."""
    return _one_line(text)


def py_docstring(text: str) -> str:
    """``text`` safe inside a triple-double-quoted docstring: backslashes and quotes escaped, one line."""
    return _one_line(text).replace("\\", "\\\\").replace('"', '\\"')
