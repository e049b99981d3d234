"""A kernel folder's C kernels as a library to link: ``gtau build-c --geometry FILE --out DIR``.

``build_c_package(folder, out)`` compiles each machine of a kernel folder (its ``manifest.json``
lists them under ``"machines"``; ``<machine>.c`` and ``<machine>.h`` beside it) and writes ``out``
laid out like an install prefix::

    include/<machine>.h
    include/gtau_solvers.h               the numerics <machine>.c includes (not needed to link)
    lib/lib<machine>.so.<version>        shared library, SONAME lib<machine>.so.<abi>
    lib/lib<machine>.so.<abi>            -> lib<machine>.so.<version>
    lib/lib<machine>.so                  -> lib<machine>.so.<abi>
    lib/lib<machine>.a                   static library (position-independent objects)
    lib/cmake/gantry_tau/gantry_tauConfig.cmake, gantry_tauConfigVersion.cmake
    lib/pkgconfig/<machine>.pc
    share/gantry_tau/manifest.json       the kernel folder's manifest (parameter and status tables)
    share/gantry_tau/build.json          what was built: version, geometry, compiler, flags, files
    README.txt

``<version>`` is ``gtau_runtime.__version__``; ``<abi>`` is its major number, or ``0.<minor>``
while the major number is 0 (a minor release may change the interface then). The CMake package
defines the imported targets ``gantry_tau::<machine>`` (shared) and
``gantry_tau::<machine>_static`` (static, with its ``m`` link dependency) for each machine, and
fails ``find_package(gantry_tau COMPONENTS <machine>)`` with a message naming what it provides
when a required machine is missing. Both the CMake and the pkg-config files find everything
relative to their own location, so the folder can be moved or copied anywhere. Both record the
geometry the kernels were generated from (``gantry_tau_GEOMETRY``, ``gantry_tau_GEOMETRY_SHA256``;
pkg-config variables ``geometry``, ``geometry_sha256``).

Compiled with ``_generated.compiler()`` and the flags of ``_generated.c_flags()`` (IEEE semantics
but for FMA contraction, with ``-mfma`` on an x86 CPU that has FMA: such a library needs a CPU
with FMA), so the library's results are the runtime's C backend's; ``$CFLAGS``/``$LDFLAGS`` are
deliberately not read. The static archive is made with ``$AR`` or
``ar``. Shared libraries are ELF (Linux and similar).

Everything is built in a temporary folder beside ``out`` and renamed into place: a failure (a
compile error names the source file and carries the compiler's message) leaves no ``out`` and no
temporary folder. An existing ``out`` is replaced only when it holds nothing but the files of an
earlier build (its ``share/gantry_tau/build.json`` lists them); anything else is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

from gtau_runtime import __version__, _generated

PACKAGE = "gantry_tau"
"""The CMake package name (``find_package(gantry_tau)``) and the folder under ``share/``."""
LINK_FLAGS = ("-shared", "-Wl,--no-undefined")
BUILD_RECORD = Path("share") / PACKAGE / "build.json"
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_HEX64 = re.compile(r"[0-9a-f]{64}\Z")
_DIAGNOSTIC = re.compile(r"\berror\b|undefined reference|cannot find")


def compile_flags(cc: str) -> tuple[str, ...]:
    """``_generated.c_flags(cc)`` without ``-shared``: the objects of both the shared and the
    static library."""
    return tuple(flag for flag in _generated.c_flags(cc) if flag != "-shared")


class CompileError(RuntimeError):
    """A tool (compiler, linker, archiver) failed on ``file``; ``diagnostics`` is its output."""

    def __init__(self, action: str, file: Path, command: Sequence[str], diagnostics: str) -> None:
        self.action, self.file, self.command, self.diagnostics = action, file, list(command), diagnostics.strip()
        super().__init__(f"{action} {file} failed ({Path(self.command[0]).name}):\n{self.diagnostics}")

    def brief(self, lines: int = 3) -> str:
        """One line: the file and the compiler's first error lines."""
        text = self.diagnostics.splitlines()
        errors = [line.strip() for line in text if _DIAGNOSTIC.search(line)] or [line.strip() for line in text]
        more = f" (+{len(errors) - lines} more)" if len(errors) > lines else ""
        shown = "; ".join(errors[:lines]) or "no message"
        return f"{self.action} {self.file} failed ({Path(self.command[0]).name}): {shown}{more}"


def abi_version(version: str = __version__) -> str:
    """The SONAME's version: the major number, or ``0.<minor>`` before 1.0."""
    parts = version.split(".")
    return ".".join(parts[:2]) if parts[0] == "0" else parts[0]


def build_c_package(folder: Path, out: Path, machines: Sequence[str] | None = None) -> dict[str, Any]:
    """Compile the C kernels of ``folder`` (a kernel folder) into the library package ``out``
    (see the module's docstring for the layout) and return its build record: ``version``,
    ``geometry`` (``name``, ``file``, ``sha256``), ``machines`` (each with its files relative to
    ``out``), ``compiler``, ``flags``, ``files`` and ``prefix`` (``out``, absolute).

    ``machines`` defaults to every machine the manifest lists. Bad input (no manifest, an unknown
    machine, a missing source, an ``out`` that is not ours to replace or lies in the kernel folder
    or the installed package) is a ``ValueError``; no compiler, or a failed compile, link or
    archive, a ``RuntimeError`` (``CompileError``, naming the file, with the compiler's message)."""
    folder, out = Path(folder).resolve(), Path(out).absolute()
    manifest = _read_manifest(folder)
    names = _machines(manifest, machines, folder)
    geometry = _geometry(manifest, folder)
    _check_destination(out, folder)
    cc = _generated.compiler()
    ar = os.environ.get("AR") or shutil.which("ar")
    if not ar:
        raise RuntimeError("no archiver found (set $AR) to build the static libraries")
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(staging, 0o777 & ~umask)  # as mkdir would (mkdtemp's is private to the user)
        record = _build(folder, staging, out, manifest, names, geometry, cc, ar)
        _replace(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return {**record, "prefix": str(out)}


# -- input ------------------------------------------------------------------------------------
def _read_manifest(folder: Path) -> dict:
    path = folder / "manifest.json"
    if not path.is_file():
        raise ValueError(f"{folder} is not a kernel folder: no manifest.json")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not a JSON manifest ({err})") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("machines"), dict | list):
        raise ValueError(f'{path}: no "machines" in the manifest')
    return manifest


def _machines(manifest: dict, machines: Sequence[str] | None, folder: Path) -> list[str]:
    listed = list(manifest["machines"])
    borrowed = {name: entry["kernels_of"] for name, entry in manifest["machines"].items() if "kernels_of" in entry}
    if machines is None:
        names = [name for name in listed if name not in borrowed]
    elif isinstance(machines, str):
        raise ValueError(f"machines: expected a sequence of machine names, got the string {machines!r}")
    else:
        names = list(dict.fromkeys(machines))
    if not names:
        raise ValueError(f"{folder}: no machines to build")
    for name in names:
        if name not in listed:
            raise ValueError(f"{folder} has no machine {name!r} (its manifest lists {', '.join(map(str, listed))})")
        if name in borrowed:
            raise ValueError(
                f"{folder}: machine {name} has no C kernels of its own (as built, six pose coordinates): "
                f"build {borrowed[name]} and hold its telescopic lengths at the manifest's locked values"
            )
        if not isinstance(name, str) or not _NAME.match(name):
            raise ValueError(f"{folder}/manifest.json: machine name {name!r} is not a C identifier")
        for suffix in (".c", ".h"):
            if not (folder / f"{name}{suffix}").is_file():
                raise ValueError(f"{folder}: no {name}{suffix} for machine {name}")
    return names


def _geometry(manifest: dict, folder: Path) -> dict[str, str]:
    geometry = manifest.get("geometry")
    if not isinstance(geometry, dict) or not _HEX64.match(str(geometry.get("sha256", ""))):
        raise ValueError(f"{folder}/manifest.json: no geometry sha256")
    return {
        "name": str(geometry.get("name", folder.name)),
        "file": str(geometry.get("file", "")),
        "sha256": geometry["sha256"],
    }


def _check_destination(out: Path, folder: Path) -> None:
    """Refuse an ``out`` inside the kernel folder or the installed package, or one that holds
    anything an earlier build did not write."""
    real = out.resolve()
    package = Path(__file__).resolve().parent
    for protected, what in ((folder, "the kernel folder"), (package, "the installed gtau_runtime package")):
        if real == protected or protected in real.parents:
            raise ValueError(f"output folder {out}: inside {what} {protected}; choose another folder")
        if real in protected.parents:
            raise ValueError(f"output folder {out}: contains {what} {protected}; choose another folder")
    if not out.exists() and not out.is_symlink():
        return
    if out.is_symlink() or not out.is_dir():
        raise ValueError(f"output folder {out}: exists and is not a folder")
    if not any(out.iterdir()):
        return
    try:
        recorded = set(json.loads((out / BUILD_RECORD).read_text(encoding="utf-8"))["files"])
    except (OSError, ValueError, KeyError, TypeError):
        recorded = None
    if recorded is not None:
        present = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file() or p.is_symlink()}
    if recorded is None or not present <= recorded:
        raise ValueError(
            f"output folder {out}: exists and holds files that are not a gtau C library build; "
            "remove it or choose another folder"
        )


# -- build ------------------------------------------------------------------------------------
def _build(folder, staging: Path, out: Path, manifest, names, geometry, cc: str, ar: str) -> dict[str, Any]:
    """Build into ``staging``; errors name the files as they will be in ``out``."""
    for sub in ("include", "lib/cmake/" + PACKAGE, "lib/pkgconfig", "share/" + PACKAGE, ".obj"):
        (staging / sub).mkdir(parents=True, exist_ok=True)
    objects = {name: staging / ".obj" / f"{name}.o" for name in names}
    flags = compile_flags(cc)
    include = ["-I", str(folder), "-I", str(_generated.SUPPORT_DIR)]
    _run_parallel(
        [
            (
                "compiling",
                folder / f"{name}.c",
                [cc, *flags, *include, "-c", str(folder / f"{name}.c"), "-o", str(objects[name])],
            )
            for name in names
        ]
    )
    abi = abi_version()
    machines: dict[str, dict[str, str]] = {}
    for name in names:
        real, soname = f"lib{name}.so.{__version__}", f"lib{name}.so.{abi}"
        lib = staging / "lib"
        _run(
            "linking",
            out / "lib" / real,
            [
                cc,
                *flags,
                *LINK_FLAGS,
                f"-Wl,-soname,{soname}",
                str(objects[name]),
                "-o",
                str(lib / real),
                "-lm",
            ],
        )
        os.symlink(real, lib / soname)
        os.symlink(soname, lib / f"lib{name}.so")
        _run("archiving", out / "lib" / f"lib{name}.a", [ar, "rcs", str(lib / f"lib{name}.a"), str(objects[name])])
        shutil.copyfile(folder / f"{name}.h", staging / "include" / f"{name}.h")
        title = _title(manifest, name)
        (lib / "pkgconfig" / f"{name}.pc").write_text(_pkg_config(name, title, geometry), encoding="utf-8")
        machines[name] = {
            "title": title,
            "header": f"include/{name}.h",
            "shared": f"lib/{real}",
            "soname": soname,
            "static": f"lib/lib{name}.a",
            "pkgconfig": f"lib/pkgconfig/{name}.pc",
            "cmake_target": f"{PACKAGE}::{name}",
            "cmake_static_target": f"{PACKAGE}::{name}_static",
        }
    shutil.copyfile(_generated.solvers_header(folder), staging / "include" / _generated.SOLVERS_HEADER.name)
    shutil.rmtree(staging / ".obj")
    cmake = staging / "lib" / "cmake" / PACKAGE
    (cmake / f"{PACKAGE}Config.cmake").write_text(_cmake_config(machines, geometry, abi), encoding="utf-8")
    (cmake / f"{PACKAGE}ConfigVersion.cmake").write_text(_cmake_version(), encoding="utf-8")
    shutil.copyfile(folder / "manifest.json", staging / "share" / PACKAGE / "manifest.json")
    (staging / "README.txt").write_text(_readme(machines, geometry), encoding="utf-8")
    files = sorted(p.relative_to(staging).as_posix() for p in staging.rglob("*") if p.is_file() or p.is_symlink())
    record = {
        "package": PACKAGE,
        "version": __version__,
        "geometry": geometry,
        "kernels": str(folder),
        "manifest_sha256": hashlib.sha256((folder / "manifest.json").read_bytes()).hexdigest(),
        "machines": machines,
        "compiler": cc,
        "flags": list(flags),
        "files": [*files, BUILD_RECORD.as_posix()],
    }
    (staging / BUILD_RECORD).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return record


def _run(action: str, file: Path, command: list[str]) -> None:
    try:
        done = subprocess.run(command, capture_output=True, text=True, errors="replace")
    except OSError as err:
        raise CompileError(action, file, command, f"cannot run {command[0]}: {err.strerror or err}") from None
    if done.returncode:
        raise CompileError(action, file, command, done.stderr or done.stdout)


def _run_parallel(jobs: list[tuple[str, Path, list[str]]]) -> None:
    """Run the compiles, as many at once as this process may use cores; on the first failure
    stop the others and raise its ``CompileError``."""
    try:
        workers = max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        workers = max(1, os.cpu_count() or 1)
    pending = list(jobs)
    running: list[tuple[subprocess.Popen[str], IO[str], str, Path, list[str]]] = []  # (process, log, job)
    try:
        while pending or running:
            while pending and len(running) < workers:
                action, file, command = pending.pop(0)
                log: IO[str] = tempfile.TemporaryFile(mode="w+", errors="replace")
                try:
                    process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, text=True)
                except OSError as err:
                    log.close()
                    raise CompileError(
                        action, file, command, f"cannot run {command[0]}: {err.strerror or err}"
                    ) from None
                running.append((process, log, action, file, command))
            time.sleep(0.02)
            for job in [job for job in running if job[0].poll() is not None]:
                running.remove(job)
                process, log, action, file, command = job
                log.seek(0)
                output = log.read()
                log.close()
                if process.returncode:
                    raise CompileError(action, file, command, output)
    finally:
        for process, log, *_ in running:
            process.kill()
            process.wait()
            log.close()


def _replace(staging: Path, out: Path) -> None:
    """Rename the finished build over ``out`` (an earlier build is moved aside, then removed)."""
    if not out.exists():
        os.rename(staging, out)
        return
    aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
    os.rmdir(aside)
    os.rename(out, aside)
    try:
        os.rename(staging, out)
    except BaseException:
        os.rename(aside, out)
        raise
    shutil.rmtree(aside, ignore_errors=True)


# -- the text files ---------------------------------------------------------------------------
def _title(manifest: dict, name: str) -> str:
    entry = manifest["machines"][name] if isinstance(manifest["machines"], dict) else {}
    return str(entry.get("title", name)) if isinstance(entry, dict) else name


def _pkg_config(name: str, title: str, geometry: dict[str, str]) -> str:
    return f"""\
# pkg-config file of {name}: generated by gtau build-c (gtau_runtime {__version__}). Relocatable:
# every path is relative to this file's folder (${{pcfiledir}}).
prefix=${{pcfiledir}}/../..
exec_prefix=${{prefix}}
libdir=${{exec_prefix}}/lib
includedir=${{prefix}}/include
geometry={geometry["name"]}
geometry_file={geometry["file"]}
geometry_sha256={geometry["sha256"]}

Name: {name}
Description: {title} kinematics and dynamics kernels (gtau), geometry {geometry["name"]}
Version: {__version__}
Cflags: -I${{includedir}}
Libs: -L${{libdir}} -l{name}
Libs.private: -lm
"""


def _cmake_config(machines: dict[str, dict[str, str]], geometry: dict[str, str], abi: str) -> str:
    names, source = " ".join(machines), geometry["file"] or geometry["name"]
    return f"""\
# CMake package gantry_tau: generated by gtau build-c (gtau_runtime {__version__}). Do not edit.
#
#   find_package(gantry_tau REQUIRED [COMPONENTS {names}])
#   target_link_libraries(app PRIVATE gantry_tau::{next(iter(machines))})          # shared library
#   target_link_libraries(app PRIVATE gantry_tau::{next(iter(machines))}_static)   # static library (links libm)
#
# Imported targets gantry_tau::<machine> and gantry_tau::<machine>_static for each machine of
# gantry_tau_MACHINES; every path is relative to this file, so the package can be moved.
# Kernels of geometry "{geometry["name"]}" ({geometry["file"]}), sha256 {geometry["sha256"]}.

if(CMAKE_VERSION VERSION_LESS 3.5)
  message(FATAL_ERROR "gantry_tau needs CMake 3.5 or newer")
endif()
cmake_policy(PUSH)
cmake_policy(VERSION 3.5)

get_filename_component(_gantry_tau_prefix "${{CMAKE_CURRENT_LIST_DIR}}/../../.." ABSOLUTE)

set(gantry_tau_MACHINES {names})
set(gantry_tau_INCLUDE_DIRS "${{_gantry_tau_prefix}}/include")
set(gantry_tau_GEOMETRY "{geometry["name"]}")
set(gantry_tau_GEOMETRY_FILE "{geometry["file"]}")
set(gantry_tau_GEOMETRY_SHA256 "{geometry["sha256"]}")

foreach(_gantry_tau_machine ${{gantry_tau_MACHINES}})
  set(_gantry_tau_lib "${{_gantry_tau_prefix}}/lib/lib${{_gantry_tau_machine}}")
  if(NOT TARGET gantry_tau::${{_gantry_tau_machine}})
    add_library(gantry_tau::${{_gantry_tau_machine}} SHARED IMPORTED)
    set_target_properties(gantry_tau::${{_gantry_tau_machine}} PROPERTIES
      IMPORTED_LOCATION "${{_gantry_tau_lib}}.so.{__version__}"
      IMPORTED_SONAME "lib${{_gantry_tau_machine}}.so.{abi}"
      INTERFACE_INCLUDE_DIRECTORIES "${{_gantry_tau_prefix}}/include")
  endif()
  if(NOT TARGET gantry_tau::${{_gantry_tau_machine}}_static)
    add_library(gantry_tau::${{_gantry_tau_machine}}_static STATIC IMPORTED)
    set_target_properties(gantry_tau::${{_gantry_tau_machine}}_static PROPERTIES
      IMPORTED_LOCATION "${{_gantry_tau_lib}}.a"
      IMPORTED_LINK_INTERFACE_LANGUAGES "C"
      INTERFACE_INCLUDE_DIRECTORIES "${{_gantry_tau_prefix}}/include"
      INTERFACE_LINK_LIBRARIES "m")
  endif()
  set(gantry_tau_${{_gantry_tau_machine}}_FOUND TRUE)
endforeach()

foreach(_gantry_tau_component ${{gantry_tau_FIND_COMPONENTS}})
  list(FIND gantry_tau_MACHINES "${{_gantry_tau_component}}" _gantry_tau_index)
  if(_gantry_tau_index EQUAL -1)
    set(gantry_tau_${{_gantry_tau_component}}_FOUND FALSE)
    if(gantry_tau_FIND_REQUIRED_${{_gantry_tau_component}})
      set(gantry_tau_FOUND FALSE)
      set(gantry_tau_NOT_FOUND_MESSAGE
        "gantry_tau at ${{_gantry_tau_prefix}} has no component \\"${{_gantry_tau_component}}\\"")
      string(APPEND gantry_tau_NOT_FOUND_MESSAGE " (it provides: {names}; geometry {source})")
    endif()
  endif()
endforeach()

unset(_gantry_tau_component)
unset(_gantry_tau_index)
unset(_gantry_tau_lib)
unset(_gantry_tau_machine)
unset(_gantry_tau_prefix)
cmake_policy(POP)
"""


def _cmake_version() -> str:
    """Compatible: the same ABI version (the major number; major.minor before 1.0) and not older
    than asked (with a range ``find_package(gantry_tau 0.1...0.3)``, not above its end either)."""
    return f"""\
# Version of the CMake package gantry_tau: generated by gtau build-c. Do not edit.
set(PACKAGE_VERSION "{__version__}")

if(NOT PACKAGE_FIND_VERSION)
  set(PACKAGE_VERSION_COMPATIBLE TRUE)
  return()
endif()
# PACKAGE_FIND_VERSION* are the lower end of a version range.
if(PACKAGE_FIND_VERSION_MAJOR STREQUAL "0")
  set(_gantry_tau_want "0.${{PACKAGE_FIND_VERSION_MINOR}}")
else()
  set(_gantry_tau_want "${{PACKAGE_FIND_VERSION_MAJOR}}")
endif()
set(PACKAGE_VERSION_COMPATIBLE TRUE)
if(PACKAGE_VERSION VERSION_LESS PACKAGE_FIND_VERSION OR NOT _gantry_tau_want STREQUAL "{abi_version()}")
  set(PACKAGE_VERSION_COMPATIBLE FALSE)
elseif(PACKAGE_FIND_VERSION_RANGE_MAX STREQUAL "INCLUDE" AND PACKAGE_VERSION VERSION_GREATER PACKAGE_FIND_VERSION_MAX)
  set(PACKAGE_VERSION_COMPATIBLE FALSE)
elseif(PACKAGE_FIND_VERSION_RANGE_MAX STREQUAL "EXCLUDE" AND NOT PACKAGE_VERSION VERSION_LESS PACKAGE_FIND_VERSION_MAX)
  set(PACKAGE_VERSION_COMPATIBLE FALSE)
elseif(PACKAGE_FIND_VERSION STREQUAL PACKAGE_VERSION)
  set(PACKAGE_VERSION_EXACT TRUE)
endif()
unset(_gantry_tau_want)
"""


def _readme(machines: dict[str, dict[str, str]], geometry: dict[str, str]) -> str:
    first = next(iter(machines))
    lines = [
        f"gantry_tau {__version__}: the generated Gantry-Tau kernels as C libraries (gtau build-c).",
        f'Geometry "{geometry["name"]}" ({geometry["file"]}), sha256 {geometry["sha256"]}.',
        "",
        *(f"  {name}: {m['title']}; {m['header']}, {m['shared']}, {m['static']}" for name, m in machines.items()),
        "",
        "CMake (this folder on CMAKE_PREFIX_PATH):",
        f"  find_package(gantry_tau REQUIRED COMPONENTS {first})",
        f"  target_link_libraries(app PRIVATE gantry_tau::{first})   # or gantry_tau::{first}_static",
        "pkg-config (PKG_CONFIG_PATH=<this folder>/lib/pkgconfig):",
        f"  cc app.c $(pkg-config --cflags --libs {first})",
        "",
        "share/gantry_tau/manifest.json lists each machine's parameters (the order of theta),",
        "status codes and barycentric parameters; build.json what was built and how.",
        "",
    ]
    return "\n".join(lines)
