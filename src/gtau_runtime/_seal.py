"""What makes a kernel folder one unit: every generated file names the geometry and the manifest
it was generated with, and ends with a seal, the sha256 of everything above it.

``gtau generate`` renders ``manifest.json`` first, then every module and C file with a header
naming the geometry file's sha256 and the manifest's, and seals each (``seal``). The loader
(``gtau_runtime._generated``) accepts a file only when its seal holds (nothing truncated or
edited) and its header names the geometry and the manifest beside it (nothing from another
geometry or another generation): ``check``.
"""

from __future__ import annotations

import hashlib
import re

SCHEMA = "gtau kernel folder"
"""``manifest.json``'s ``schema.name``: a folder whose manifest says so (and whose files are
exactly those it lists) is one ``gtau generate`` wrote."""
SCHEMA_VERSION = 2
"""``schema.version``: 2 since the files carry the manifest's sha256 and a seal (issue 37)."""

_SEAL = {
    "py": ("# gtau seal: sha256 ", ""),
    "c": ("/* gtau seal: sha256 ", " */"),
}
_SEAL_LINE = re.compile(rb"(?:# |/\* )gtau seal: sha256 ([0-9a-f]{64})(?: \*/)?\n\Z")
_GEOMETRY = re.compile(rb"Geometry \S+, sha256 ([0-9a-f]{64})\.")
_MANIFEST = re.compile(rb"manifest\.json sha256 ([0-9a-f]{64})")
HEADER_BYTES = 2048
"""The header (the first lines, which name the geometry's and the manifest's sha256) lies within
this many bytes of a file's start."""


def style(name: str) -> str:
    """The comment style of a generated file by its name: ``"py"`` or ``"c"``."""
    return "py" if name.endswith(".py") else "c"


def header_line(manifest_sha256: str) -> str:
    """The header line that names the manifest a file was generated with."""
    return (
        f"Kernel folder manifest.json sha256 {manifest_sha256}; the last line seals this file "
        "(the sha256 of the text above it)."
    )


def seal(text: str, comment: str) -> str:
    """``text`` (ending in a newline) with its seal appended: a last comment line (``comment``:
    ``"py"`` or ``"c"``) holding the sha256 of the UTF-8 text above it."""
    if not text.endswith("\n"):
        text += "\n"
    opening, closing = _SEAL[comment]
    return f"{text}{opening}{hashlib.sha256(text.encode('utf-8')).hexdigest()}{closing}\n"


def identity(head: bytes) -> tuple[str | None, str | None]:
    """(geometry sha256, manifest sha256) named by a file's header (its first ``HEADER_BYTES``);
    None for what it does not name."""
    geometry, manifest = _GEOMETRY.search(head), _MANIFEST.search(head)
    return (
        geometry.group(1).decode() if geometry else None,
        manifest.group(1).decode() if manifest else None,
    )


def check(data: bytes, geometry_sha256: str, manifest_sha256: str) -> str | None:
    """Why a generated file's ``data`` does not belong to the kernel folder of a geometry and
    manifest of these sha256 (None when it does): no seal or a broken one (truncated, edited),
    or a header naming another geometry or manifest."""
    if not data:
        return "it is empty"
    end = data.rfind(b"\n", 0, len(data) - 1) + 1
    found = _SEAL_LINE.match(data, end)
    if found is None:
        return "it has no seal (truncated, or not written by gtau generate)"
    if hashlib.sha256(data[:end]).hexdigest() != found.group(1).decode():
        return "its seal does not match its text (edited or damaged)"
    return check_header(data[:HEADER_BYTES], geometry_sha256, manifest_sha256)


def check_header(head: bytes, geometry_sha256: str, manifest_sha256: str) -> str | None:
    """Why a generated file whose header is ``head`` does not belong to the kernel folder of a
    geometry and manifest of these sha256 (None when it does); its seal unchecked."""
    geometry, manifest = identity(head)
    if geometry != geometry_sha256:
        return "it was generated from another geometry (its header names another sha256)"
    if manifest != manifest_sha256:
        return (
            "it was generated with another manifest.json (the manifest is damaged, or the files come "
            "from another generation)"
        )
    return None
