"""Locate and load the committed kernels of a geometry: manifest, Numba module, C library.

Kernels live in ``generated/<geometry stem>/`` (``make generate GEOMETRY=path`` writes them).
The folder is found through ``$GTAU_GENERATED`` or, by default, next to this package in the
source tree. Compiled C libraries go to ``build/c/`` in the source tree (or ``$GTAU_BUILD``),
named by a hash of their source and flags, so a stale library is never loaded.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
from functools import cache
from pathlib import Path
from types import ModuleType

SOURCE_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_GEOMETRY = SOURCE_ROOT / "geometry" / "gantry_tau.toml"
C_FLAGS = ("-std=c99", "-O2", "-fno-math-errno", "-ffp-contract=off", "-fPIC", "-shared")
"""Flags of the shared C library: IEEE semantics kept (no fast-math, no FMA contraction), so
its results match the Numba kernels to rounding."""


def generated_root() -> Path:
    return Path(os.environ.get("GTAU_GENERATED", SOURCE_ROOT / "generated"))


def build_root() -> Path:
    return Path(os.environ.get("GTAU_BUILD", SOURCE_ROOT / "build"))


def geometry_path(geometry: str | Path | None) -> Path:
    """The one geometry file a ``geometry=`` argument names: a ``.toml`` path; a path without the
    suffix (``.../gantry_tau`` means ``.../gantry_tau.toml``); or a bare name of a committed
    geometry (``"distinct_ce"``: ``geometry/distinct_ce.toml``). Anything else is a ValueError
    naming what was looked for: kernels are never loaded without their geometry file's hash."""
    if geometry is None:
        return DEFAULT_GEOMETRY
    if not isinstance(geometry, (str, os.PathLike)) or not str(geometry):
        raise ValueError(f"geometry: expected a geometry file path, got {geometry!r}")
    path = Path(geometry)
    if path.is_dir():
        raise ValueError(f"geometry: {path} is a folder; give a geometry file (.toml)")
    if path.suffix == ".toml":
        if not path.is_file():
            raise ValueError(f"geometry: no such file {path}")
        return path
    candidates = [path.with_name(path.name + ".toml")]
    if path.parent == Path("."):
        candidates.append(SOURCE_ROOT / "geometry" / f"{path.name}.toml")
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise ValueError(f"geometry: no geometry file {path} (looked for {', '.join(str(c) for c in candidates)})")


def kernel_folder(geometry: str | Path | None) -> tuple[Path, Path]:
    """(folder of generated kernels, the geometry file) for a ``geometry=`` argument (see
    ``geometry_path``); the folder is ``generated/<file stem>``."""
    geometry_file = geometry_path(geometry)
    folder = generated_root() / geometry_file.stem
    if not (folder / "manifest.json").is_file():
        raise ValueError(
            f"geometry: no generated kernels for {geometry_file.name} in {folder}; "
            f"run `make generate GEOMETRY={geometry_file}`"
        )
    return folder, geometry_file


@cache
def load_manifest(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text(encoding="utf-8"))


def check_geometry_hash(manifest: dict, geometry_file: Path, folder: Path) -> None:
    """Refuse kernels generated from another version of the geometry file."""
    try:
        digest = hashlib.sha256(geometry_file.read_bytes()).hexdigest()
    except OSError as err:
        raise ValueError(f"geometry: cannot read {geometry_file}: {err.strerror}") from None
    if digest != manifest["geometry"]["sha256"]:
        raise ValueError(
            f"geometry: {geometry_file} has changed since the kernels in {folder} were generated; "
            f"run `make generate GEOMETRY={geometry_file}`"
        )


@cache
def load_numba_module(folder: Path, machine: str) -> ModuleType:
    """Import ``<folder>/<machine>_numba.py`` (its njit functions compile lazily, cached)."""
    path = folder / f"{machine}_numba.py"
    name = f"gtau_generated_{folder.name}_{machine}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise RuntimeError("no C compiler found (set $CC) to build the generated C library")
    return cc


def build_c_library(folder: Path, machine: str) -> Path:
    """Compile ``<folder>/<machine>.c`` into a shared library unless an identical build exists."""
    source = folder / f"{machine}.c"
    header = folder / f"{machine}.h"
    cc = compiler()
    digest = hashlib.sha256()
    for part in (source.read_bytes(), header.read_bytes(), " ".join((cc, *C_FLAGS)).encode()):
        digest.update(part)
    out_dir = build_root() / "c" / folder.name
    library = out_dir / f"lib{machine}-{digest.hexdigest()[:16]}.so"
    if library.exists():
        return library
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
    os.close(fd)
    try:
        subprocess.run(
            [cc, *C_FLAGS, "-I", str(folder), str(source), "-o", tmp, "-lm"], check=True, capture_output=True, text=True
        )
        os.replace(tmp, library)
    except subprocess.CalledProcessError as err:
        raise RuntimeError(f"compiling {source} failed:\n{err.stderr}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return library
