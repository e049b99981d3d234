"""Locate and load the kernels of a geometry: manifest, Numba module, C library.

A kernel folder holds what ``gtau generate`` writes for one geometry file: ``manifest.json``
(the geometry's name, file and sha256, each machine's kernels), ``<machine>_numba.py``,
``<machine>_numpy.py`` and ``<machine>.c`` / ``.h``. Kernels are loaded only with the geometry file they were generated
from (same sha256). Where they are looked for, in order (``find_kernels``):

1. ``kernels=`` when given: that folder (or ``<that folder>/<geometry stem>/``), nothing else;
2. the folder beside the geometry file named after it: ``my_machine.toml`` -> ``my_machine/``
   (where ``gtau generate --geometry my_machine.toml`` writes by default);
3. the packaged kernels, for a packaged geometry (``gantry_tau``, ``distinct_ce``): package data
   of an installed gtau (``gtau_runtime/kernels/``) or ``generated/`` of a gtau checkout.

Compiled C libraries and Numba's cache are never written into an installed package: C
libraries go to ``$GTAU_BUILD``, else ``build/`` of a checkout, else the user cache
(``$XDG_CACHE_HOME/gtau`` or ``~/.cache/gtau``), named by a hash of their sources (with
``support/gtau_solvers.h``, which every ``<machine>.c`` includes) and flags, so a stale library is
never loaded. Numba caches compiled kernels next to their module when that
folder is writable and in its user-wide cache (``~/.cache/numba``, or ``$NUMBA_CACHE_DIR``)
otherwise.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.machinery
import importlib.util
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import ModuleType

from gtau_runtime import _files, _seal

PACKAGE_DIR = Path(__file__).resolve().parent
_CHECKOUT = PACKAGE_DIR.parents[1]
SUPPORT_DIR = PACKAGE_DIR / "support"
"""The folder of ``gtau_solvers.h``, the numerics (polynomial roots, linear systems, the forward
kinematics) that every generated ``<machine>.c`` includes: on the include path of every C build."""
SOLVERS_HEADER = SUPPORT_DIR / "gtau_solvers.h"
C_FLAGS = ("-std=c99", "-O2", "-fno-math-errno", "-ffp-contract=fast", "-fPIC", "-shared")
"""Flags of the shared C library, before ``host_flags``: IEEE semantics but for contraction, a
multiply and an add may fuse into one FMA (one rounding instead of two), as in the Numba kernels
(``fastmath={"contract"}``); nothing else of fast-math, so a NaN still fails every domain check.
The two backends contract at different places, so they agree to rounding, not bit for bit.
Contraction is faster: with ``-mfma`` against ``-ffp-contract=off`` (gcc 12, x86-64; bench/c_bench.c
and batch calls, CPU time, medians of 15 interleaved runs) the 3-DOF inverse dynamics took 148
against 170 ns per call, its mass matrix 104 against 126 ns, the warm forward kinematics 352
against 387 ns; the 5-DOF inverse dynamics 498 against 571 ns, its mass matrix 511 against 661."""


@cache
def host_flags(cc: str) -> tuple[str, ...]:
    """``("-mfma",)`` when ``cc`` targets x86 without FMA by default (x86-64's baseline has none,
    so contraction emits nothing there) but this machine's CPU has it (``-march=native`` defines
    ``__FMA__``): the library is then built for CPUs with FMA, as Numba builds its kernels for the
    host CPU. Else ``()``: a target whose baseline has FMA (aarch64, ...) contracts with
    ``C_FLAGS`` alone, one without it does not contract."""

    def macros(*flags: str) -> set[str]:
        try:
            done = subprocess.run(
                [cc, *flags, "-dM", "-E", "-x", "c", os.devnull], capture_output=True, text=True, timeout=60
            )
        except (OSError, subprocess.SubprocessError):
            return set()
        lines = done.stdout.splitlines() if done.returncode == 0 else []
        return {line.split()[1] for line in lines if line.startswith("#define ") and len(line.split()) > 1}

    default = macros()
    if not {"__x86_64__", "__i386__"} & default or "__FMA__" in default:
        return ()
    return ("-mfma",) if "__FMA__" in macros("-march=native") else ()


@cache
def simd_flags(cc: str) -> tuple[str, ...]:
    """``("-fopenmp-simd", "-fno-trapping-math", "-DGTAU_OPENMP_SIMD")`` when ``cc`` takes them
    (GCC, Clang): the generated batch kernels' block loops (``GTAU_SIMD``) are then vectorized
    across samples, which ``-O2``'s cost model alone would not do for loops of this size. Only
    OpenMP's simd directive (no threads, no runtime library), and the promise that no floating-point
    operation traps, without which GCC keeps the selects of the masked checks as branches (no
    value changes: rounding, NaN and infinities are IEEE's; LLVM, so Numba, assumes it by
    default). Else ``()``: plain C99 loops."""
    flags = ("-fopenmp-simd", "-fno-trapping-math")
    try:
        done = subprocess.run(
            [cc, *flags, "-Werror", "-E", "-x", "c", os.devnull], capture_output=True, text=True, timeout=60
        )
    except (OSError, subprocess.SubprocessError):
        return ()
    return (*flags, "-DGTAU_OPENMP_SIMD") if done.returncode == 0 else ()


def c_flags(cc: str | None = None) -> tuple[str, ...]:
    """The flags of the runtime's C library built with ``cc`` (default ``compiler()``):
    ``C_FLAGS``, ``host_flags(cc)`` and ``simd_flags(cc)``."""
    cc = cc or compiler()
    return (*C_FLAGS, *host_flags(cc), *simd_flags(cc))


def checkout_root() -> Path | None:
    """The gtau source checkout this runtime runs from (an editable install), or None for an
    installed package."""
    if (PACKAGE_DIR / "kernels").is_dir():
        return None
    markers = ("pyproject.toml", "generated", "codegen", "geometry")
    return _CHECKOUT if all((_CHECKOUT / m).exists() for m in markers) else None


def packaged_kernels_root() -> Path:
    """Folder of the packaged kernels (one subfolder per packaged geometry)."""
    root = checkout_root()
    return root / "generated" if root is not None else PACKAGE_DIR / "kernels"


def packaged_geometry_dir() -> Path:
    """Folder of the packaged geometry files (``gantry_tau.toml``, ``distinct_ce.toml``)."""
    root = checkout_root()
    return root / "geometry" if root is not None else PACKAGE_DIR / "geometry"


def packaged_geometry(name: str = "gantry_tau") -> Path:
    """The packaged geometry file ``name`` (``"gantry_tau"``, the default machine, or
    ``"distinct_ce"``): a starting point for a geometry file of your own."""
    path = packaged_geometry_dir() / f"{name}.toml"
    if not isinstance(name, str) or not path.is_file():
        known = ", ".join(sorted(p.stem for p in packaged_geometry_dir().glob("*.toml")))
        raise ValueError(f"name: no packaged geometry {name!r} (packaged: {known})")
    return path


def default_geometry() -> Path:
    return packaged_geometry_dir() / "gantry_tau.toml"


def user_cache_dir() -> Path:
    """Where gtau writes what it builds at run time (C libraries) outside a checkout."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "gtau"


def build_root() -> Path:
    """``$GTAU_BUILD``, else ``build/`` of the checkout, else the user cache."""
    if os.environ.get("GTAU_BUILD"):
        return Path(os.environ["GTAU_BUILD"])
    root = checkout_root()
    return root / "build" if root is not None else user_cache_dir()


def geometry_path(geometry: str | Path | None) -> Path:
    """The one geometry file a ``geometry=`` argument names: a ``.toml`` path; a path without the
    suffix (``.../gantry_tau`` means ``.../gantry_tau.toml``, also where ``gantry_tau/`` is the
    kernel folder ``gtau generate`` wrote beside it); or a bare name of a packaged
    geometry (``"distinct_ce"``). Anything else is a ValueError naming what was looked for:
    kernels are never loaded without their geometry file's hash."""
    if geometry is None:
        return default_geometry()
    if not isinstance(geometry, (str, os.PathLike)) or not str(geometry):
        raise ValueError(f"geometry: expected a geometry file path, got {geometry!r}")
    path = Path(geometry)
    if path.suffix != ".toml" and path.is_dir() and path.with_name(path.name + ".toml").is_file():
        return path.with_name(path.name + ".toml")  # gtau generate's layout: my_machine/ beside my_machine.toml
    if path.is_dir():
        raise ValueError(f"geometry: {path} is a folder; give a geometry file (.toml)")
    if path.suffix == ".toml":
        if not path.is_file():
            raise ValueError(f"geometry: no such file {path}")
        return path
    candidates = [path.with_name(path.name + ".toml")]
    if path.parent == Path("."):
        candidates.append(packaged_geometry_dir() / f"{path.name}.toml")
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise ValueError(f"geometry: no geometry file {path} (looked for {', '.join(str(c) for c in candidates)})")


def sha256_of(geometry_file: Path) -> str:
    """The sha256 of a geometry file (a regular file of at most ``_files.MAX_GEOMETRY_BYTES``)."""
    return hashlib.sha256(_files.read_bytes(geometry_file, "geometry", _files.MAX_GEOMETRY_BYTES)).hexdigest()


def beside(geometry_file: Path) -> Path:
    """The kernel folder beside a geometry file, named after it (``gtau generate``'s default)."""
    return geometry_file.parent / geometry_file.stem


def generate_command(geometry_file: Path, out: Path) -> str:
    """The ``gtau generate`` command that writes the kernels of ``geometry_file`` into ``out``."""
    return shlex.join(["gtau", "generate", "--geometry", str(geometry_file), "--out", str(out)])


MAX_MANIFEST_BYTES = 64 * 2**20
"""Largest ``manifest.json`` read (a committed one is about 0.2 MB)."""
MAX_MODULE_BYTES = 256 * 2**20
"""Largest generated module or C file read (the largest committed one is about 1.8 MB)."""
SAFE_FILE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")
"""What a file listed in a manifest may be called: a name in its folder, nothing outside it."""


REGENERATE = "regenerate the folder with gtau generate"


@dataclass(frozen=True)
class Manifest:
    """A kernel folder's ``manifest.json``, checked: ``data`` the parsed manifest, ``sha256`` its
    bytes' (every generated file of the folder names it)."""

    folder: Path
    data: dict
    sha256: str


def read_manifest(folder: Path) -> Manifest:
    """The manifest of kernel folder ``folder``, checked before anything is taken from it: a
    regular file of bounded size and nesting, of our schema and version, its geometry's sha256,
    its machines and their files well formed, and every file it lists present, sealed and naming
    this manifest's sha256 in its header (``_seal``: a damaged manifest or file, or files of
    another generation, are refused; about 20 ms for a folder of both machines, once per
    manifest: a checked one is kept by its sha256). A ValueError saying what is wrong, naming
    the file."""
    path = folder / "manifest.json"
    raw = _files.read_bytes(path, "kernels", MAX_MANIFEST_BYTES)
    digest = hashlib.sha256(raw).hexdigest()
    key = (str(path.resolve()), digest)
    cached = _MANIFESTS.get(key)
    if cached is not None and cached[1] == _stamps(folder, cached[0].data):
        return cached[0]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"kernels: {path} is damaged: not UTF-8 text") from None
    _files.check_text(text, path, "kernels", "json")
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as err:
        raise ValueError(f"kernels: {path} is damaged: not valid JSON ({_files.short(str(err))})") from None
    _check_manifest_shape(data, path)
    manifest = Manifest(folder, data, digest)
    for machine, entry in data["machines"].items():
        for name in entry["files"]:
            file = folder / name
            try:
                whole = _files.read_bytes(file, "kernels", MAX_MODULE_BYTES)
            except ValueError as err:
                raise ValueError(f"kernels: {folder}: {machine}'s file {name} cannot be read ({err})") from None
            problem = _seal.check(whole, data["geometry"]["sha256"], digest)
            if problem is not None:
                raise ValueError(f"kernels: {file} does not belong to its kernel folder: {problem}; {REGENERATE}")
    _MANIFESTS[key] = (manifest, _stamps(folder, data))
    return manifest


_MANIFESTS: dict[tuple[str, str], tuple[Manifest, tuple]] = {}
"""Checked manifests by (path, sha256 of their bytes), with the stamps of the files they list when
they were checked: a regenerated folder, or any file of it changed since, is checked again."""


def _stamps(folder: Path, data: dict) -> tuple:
    """(name, mtime in ns, size, inode) of every file a manifest lists (None for a missing one)."""
    stamps: list[tuple] = []
    for name in sorted(listed_files(data) - {"manifest.json"}):
        try:
            info = os.stat(folder / name)
            stamps.append((name, info.st_mtime_ns, info.st_size, info.st_ino))
        except OSError:
            stamps.append((name, None))
    return tuple(stamps)


def _check_manifest_shape(data: object, path: Path) -> None:
    """A ValueError naming ``path`` and the field unless ``data`` has the shape of a manifest
    of this version: what the loader takes from it before its files confirm it."""

    def damaged(what: str) -> ValueError:
        return ValueError(f"kernels: {path} is damaged or not a gtau kernel manifest: {what}")

    if not isinstance(data, dict):
        raise damaged(f"expected a JSON object, got {type(data).__name__}")
    schema = data.get("schema")
    if schema != {"name": _seal.SCHEMA, "version": _seal.SCHEMA_VERSION}:
        if isinstance(data.get("generator"), dict) and "gtau_codegen" in data["generator"]:
            raise ValueError(
                f"kernels: {path} was written by an older gtau (kernel folder version "
                f"{schema.get('version') if isinstance(schema, dict) else 1}, this one reads "
                f"{_seal.SCHEMA_VERSION}); regenerate it with gtau generate"
            )
        raise damaged(f"schema is {_files.short(schema)}, expected {_seal.SCHEMA!r} version {_seal.SCHEMA_VERSION}")
    geometry = data.get("geometry")
    if not isinstance(geometry, dict) or not re.fullmatch(r"[0-9a-f]{64}", str(geometry.get("sha256"))):
        raise damaged("geometry.sha256 is missing or not a sha256")
    machines = data.get("machines")
    if not isinstance(machines, dict) or not machines:
        raise damaged("machines is missing, empty or not an object")
    for machine, entry in machines.items():
        if not isinstance(entry, dict):
            raise damaged(f"machines.{_files.short(machine)} is not an object")
        files = entry.get("files")
        if not isinstance(files, list) or not all(isinstance(f, str) and SAFE_FILE.fullmatch(f) for f in files):
            raise damaged(f"machines.{machine}.files is missing or not a list of file names")
        if not files and entry.get("kernels_of") not in machines:
            raise damaged(f"machines.{machine} has no files and names no machine whose kernels it uses")


def listed_files(manifest: dict) -> set[str]:
    """Every file a (checked) manifest lists, ``manifest.json`` included."""
    return {"manifest.json", *(name for entry in manifest["machines"].values() for name in entry["files"])}


def _why_not(folder: Path, machine: str | None, digest: str) -> str | None:
    """Why ``folder`` does not hold ``machine``'s kernels (any machine's when None) for a
    geometry file of sha256 ``digest``, or None when it does."""
    if not (folder / "manifest.json").exists():
        return f"{folder}: no kernels (no manifest.json)"
    try:
        manifest = read_manifest(folder).data
    except ValueError as err:
        return str(err).removeprefix("kernels: ")
    if manifest["geometry"]["sha256"] != digest:
        return f"{folder}: generated from another version of the geometry file (sha256 differs)"
    if machine is not None and machine not in manifest["machines"]:
        return f"{folder}: no kernels for {machine} (generated with --machine)"
    return None


def find_kernels(
    geometry: str | Path | None, machine: str | None = None, kernels: str | Path | None = None
) -> tuple[Path, Path]:
    """(kernel folder, geometry file) for ``machine``'s kernels (any machine's when None) of a
    ``geometry=`` argument (see ``geometry_path``), in the search order of this module's
    docstring; a ValueError naming where it looked and the ``gtau generate`` command to run when
    no folder fits."""
    geometry_file = geometry_path(geometry)
    digest = sha256_of(geometry_file)
    if kernels is not None:
        if not isinstance(kernels, (str, os.PathLike)) or not str(kernels):
            raise ValueError(f"kernels: expected a kernel folder (a path), got {kernels!r}")
        given = Path(kernels)
        nested = given / geometry_file.stem
        folder = nested if not (given / "manifest.json").exists() and (nested / "manifest.json").exists() else given
        problem = _why_not(folder, machine, digest)
        if problem is not None:
            foreign = given.is_dir() and any(given.iterdir()) and not (given / "manifest.json").exists()
            command = generate_command(geometry_file, nested if foreign else given)
            raise ValueError(f"kernels: {problem}, for {geometry_file}; run `{command}`")
        return folder, geometry_file
    candidates = list(dict.fromkeys([beside(geometry_file), packaged_kernels_root() / geometry_file.stem]))
    problems = []
    for folder in candidates:
        if folder.is_dir():
            problem = _why_not(folder, machine, digest)
            if problem is None:
                return folder, geometry_file
            problems.append((folder, problem))
    root = checkout_root()
    if root is not None and geometry_file.resolve().parent == (root / "geometry").resolve():
        command = f"make generate GEOMETRY={geometry_file}"  # a committed geometry, in its checkout
    else:
        command = generate_command(geometry_file, beside(geometry_file))
    changed = [folder for folder, problem in problems if "another version" in problem]
    if changed:
        raise ValueError(
            f"geometry: {geometry_file} has changed since the kernels in {changed[0]} were generated; run `{command}`"
        )
    looked = "; ".join(problem for _, problem in problems) or f"looked in {', '.join(map(str, candidates))}"
    what = f" ({machine})" if machine else ""
    raise ValueError(
        f"geometry: no generated kernels for {geometry_file.name}{what}: {looked}; "
        f"run `{command}` (or pass kernels=DIR)"
    )


def kernel_folder(geometry: str | Path | None, kernels: str | Path | None = None) -> tuple[Path, Path]:
    """(kernel folder, geometry file) of a geometry's kernels, for any of its machines."""
    return find_kernels(geometry, None, kernels)


def load_manifest(folder: Path) -> dict:
    """The checked manifest of kernel folder ``folder`` (``read_manifest``), as parsed."""
    return read_manifest(folder).data


def kernel_file(folder: Path, name: str) -> bytes:
    """The bytes of generated file ``name`` of kernel folder ``folder``, checked to belong to it:
    sealed (not truncated or edited), and naming the folder's geometry and manifest
    (``_seal.check``); a ValueError naming the file otherwise."""
    manifest = read_manifest(folder)
    data = _files.read_bytes(folder / name, "kernels", MAX_MODULE_BYTES)
    problem = _seal.check(data, manifest.data["geometry"]["sha256"], manifest.sha256)
    if problem is not None:
        raise ValueError(f"kernels: {folder / name} does not belong to its kernel folder: {problem}; {REGENERATE}")
    return data


def load_numba_module(folder: Path, machine: str) -> ModuleType:
    """Import ``<folder>/<machine>_numba.py`` (its njit functions compile lazily, cached); an
    ImportError naming numba where it cannot be imported."""
    try:
        import numba  # noqa: F401
    except ImportError as err:
        raise ImportError(
            f"the Numba kernels need numba, which cannot be imported ({_files.short(str(err))}): pip install numba"
        ) from None
    return _load_module(folder, machine, "numba")


def load_numpy_module(folder: Path, machine: str) -> ModuleType:
    """Import ``<folder>/<machine>_numpy.py`` (plain numpy: nothing to compile, no Numba)."""
    return _load_module(folder, machine, "numpy")


_MODULES: dict[tuple[str, str], ModuleType] = {}
"""Imported kernel modules by (path, sha256 of their text): a regenerated file is imported again."""


class _VerifiedSource(importlib.machinery.SourceFileLoader):
    """Imports a module file from the bytes that were checked (``kernel_file``), not from what
    the file may hold by the time the import reads it; its bytecode cache is used as usual."""

    def __init__(self, fullname: str, path: str, source: bytes) -> None:
        super().__init__(fullname, path)
        self._source = source

    def get_data(self, path: str) -> bytes:
        if path == self.path:
            return self._source
        return super().get_data(path)

    def path_stats(self, path: str) -> dict:
        stats = super().path_stats(path)
        return {"mtime": stats["mtime"], "size": len(self._source)}


def _load_module(folder: Path, machine: str, backend: str) -> ModuleType:
    """Import the generated ``<folder>/<machine>_<backend>.py``, checked (``kernel_file``), under a
    name unique to its folder and its text."""
    path = folder / f"{machine}_{backend}.py"
    source = kernel_file(folder, path.name)
    digest = hashlib.sha256(source).hexdigest()
    key = (str(path.resolve()), digest)
    if key in _MODULES:
        return _MODULES[key]
    suffix = "" if backend == "numba" else f"_{backend}"
    tag = hashlib.sha256(key[0].encode()).hexdigest()[:8]
    name = f"gtau_generated_{folder.name}_{tag}_{digest[:12]}_{machine}{suffix}".replace("-", "_").replace(".", "_")
    loader = _VerifiedSource(name, str(path), source)
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    if spec is None:  # only for a path that is not a Python source file
        raise ValueError(f"kernels: cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        loader.exec_module(module)
    except ImportError as err:  # its support module is another version (solvers.SOURCE_SHA256)
        sys.modules.pop(name, None)
        raise ValueError(f"kernels: {path} cannot be imported: {_files.short(str(err))}") from None
    except Exception as err:  # a sealed file that fails: never a traceback through the API
        sys.modules.pop(name, None)
        why = f"{type(err).__name__}: {_files.short(str(err))}"
        raise ValueError(f"kernels: {path} cannot be imported: {why}") from None
    _MODULES[key] = module
    return module


def compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise RuntimeError("no C compiler found (set $CC) to build the generated C library")
    return cc


def solvers_header(folder: Path) -> Path:
    """The ``gtau_solvers.h`` a kernel folder's sources compile with: the folder's own if it
    holds one (the compiler looks there first), else ``SOLVERS_HEADER``."""
    own = folder / SOLVERS_HEADER.name
    return own if own.is_file() else SOLVERS_HEADER


def build_c_library(folder: Path, machine: str) -> Path:
    """Compile ``<folder>/<machine>.c`` (with ``SUPPORT_DIR`` on the include path) into a shared
    library unless an identical build exists: the same source, headers, compiler and flags."""
    source = folder / f"{machine}.c"
    cc = compiler()
    flags = c_flags(cc)
    digest = hashlib.sha256()
    sources = (
        kernel_file(folder, source.name),
        kernel_file(folder, f"{machine}.h"),
        solvers_header(folder).read_bytes(),
    )
    for part in sources:
        digest.update(hashlib.sha256(part).digest())
    digest.update(" ".join((cc, *flags)).encode())
    out_dir = build_root() / "c" / folder.name
    library = out_dir / f"lib{machine}-{digest.hexdigest()[:16]}.so"
    if library.exists():
        return library
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
    os.close(fd)
    try:
        subprocess.run(
            [cc, *flags, "-I", str(folder), "-I", str(SUPPORT_DIR), str(source), "-o", tmp, "-lm"],
            check=True,
            capture_output=True,
            text=True,
        )
        os.replace(tmp, library)
    except subprocess.CalledProcessError as err:
        raise RuntimeError(f"compiling {source} failed:\n{err.stderr}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return library


def load_c_library(folder: Path, machine: str, library: Path) -> ctypes.CDLL:
    """Load a compiled C library of ``machine``'s kernels in ``folder``, checked to be compiled
    from that folder's sources: its ``<machine>_kernel_identity()`` must name the folder's geometry
    and manifest sha256 (a ValueError naming the library otherwise)."""
    try:
        handle = ctypes.CDLL(str(library))
        identity = getattr(handle, f"{machine}_kernel_identity")
    except (OSError, AttributeError) as err:
        why = _files.short(str(err))
        raise ValueError(f"kernels: {library} cannot be loaded as {machine}'s C library: {why}") from None
    identity.restype = ctypes.c_char_p
    identity.argtypes = []
    manifest = read_manifest(folder)
    expected = f"{manifest.data['geometry']['sha256']} {manifest.sha256}"
    if identity().decode("ascii", "replace") != expected:
        raise ValueError(f"kernels: {library} was not compiled from {folder} (its identity names other kernels)")
    return handle
