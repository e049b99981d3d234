"""The native modules: a machine's C kernels compiled once per geometry into a CPython extension
module (``<machine>_native.c`` of its kernel folder, the glue ``support/gtau_python.h``), the
runtime's default backend.

Where a module comes from, in order (``load``):

1. **prebuilt**, in the kernel folder itself: ``gtau_native_<machine>_<manifest sha256[:16]>``
   with the interpreter's extension suffix, which a platform wheel carries for its packaged
   geometries (built when the wheel is built, for every x86-64 CPU: the kernels are compiled
   several times over, ``target_clones``, and the CPU picks one when the module loads);
2. **cached**: built on this machine for this CPU (``-march=native``) into
   ``build_root()/native/`` (``$GTAU_BUILD``, ``build/`` of a checkout, else the user cache),
   under a key of everything the build reads: the sources' sha256 (the folder's
   ``<machine>_native.c``, ``.c``, ``.h`` and the support headers), the compiler and its
   version, the flags, the CPU's features (the macros ``-march=native`` defines) and the
   interpreter's ABI. ``gtau generate`` builds it (``make generate``); otherwise the first use
   does, once: concurrent builds (pytest's workers, threads, processes) wait for one another on
   a lock file, and the module is written to a temporary file and renamed into place.

Every module's name holds its key, so a module rebuilt for a regenerated folder loads beside an
old one in the same process; and every module's ``identity()`` must name its folder's geometry
and manifest sha256 (``_generated.read_manifest``), or it is refused.
"""

from __future__ import annotations

import fcntl
import hashlib
import importlib.machinery
import importlib.util
import os
import subprocess
import sys
import sysconfig
import tempfile
import threading
import time
from collections.abc import Callable
from functools import cache
from pathlib import Path
from types import ModuleType

from gtau_runtime import _files, _generated

SOURCE_SUFFIX = "_native.c"
GLUE_HEADER = _generated.SUPPORT_DIR / "gtau_python.h"
NATIVE_FLAGS = ("-std=c99", "-O2", "-fno-math-errno", "-ffp-contract=fast", "-fPIC", "-shared")
"""The flags of a native module, before the CPU's (``cpu_flags``) and the block loops'
(``_generated.simd_flags``): the C library's (``_generated.C_FLAGS``)."""
WHEEL_CLONES = ("avx512f", "avx2", "default")
"""The instruction sets a wheel's prebuilt module holds the blocked kernels for (``target_clones``,
picked at load by the CPU); the rest of the module is built for x86-64's baseline with FMA off."""


def extension_suffix() -> str:
    """The interpreter's suffix of extension modules (``.cpython-311-x86_64-linux-gnu.so``)."""
    return str(sysconfig.get_config_var("EXT_SUFFIX") or ".so")


@cache
def cpu_flags(cc: str) -> tuple[str, ...]:
    """``("-march=native",)`` where ``cc`` takes it (GCC, Clang): the module is built for this
    CPU's instruction set, as Numba builds its kernels (AVX-512 where the CPU has it); else the
    C library's ``host_flags``."""
    try:
        done = subprocess.run(
            [cc, "-march=native", "-Werror", "-E", "-x", "c", os.devnull], capture_output=True, text=True, timeout=60
        )
    except (OSError, subprocess.SubprocessError):
        return _generated.host_flags(cc)
    return ("-march=native",) if done.returncode == 0 else _generated.host_flags(cc)


@cache
def _compiler_identity(cc: str, flags: tuple[str, ...]) -> str:
    """What a build's key takes of the compiler: its version and the macros it defines with
    ``flags`` (the CPU's features under ``-march=native``)."""
    parts = []
    for command in ([cc, "--version"], [cc, *flags, "-dM", "-E", "-x", "c", os.devnull]):
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=60)
            parts.append(done.stdout)
        except (OSError, subprocess.SubprocessError):
            parts.append("")
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()


def native_compiler() -> str:
    """The compiler of native modules: ``$CC``, else the C library's (``cc``: GCC on Linux), else
    Clang. GCC first, by measurement (``bench/bench.py startup`` and the figures in the README's
    "How it is built"; GCC 12 against Clang 14 at -O2 -march=native, AMD EPYC Zen 5, batch inverse
    dynamics of 2e5 samples): 34 against 45 ns per sample on the 3-DOF machine and 95-105 against
    125-136 ns on the 5-DOF one, at the price of the compile: 5.6 against 3.4 s and 28-31 against
    9-10 s. A module is compiled once per geometry; it runs in every control loop."""
    import shutil

    try:
        return _generated.compiler()
    except RuntimeError:
        clang = shutil.which("clang")
        if clang is None:
            raise
        return clang


def native_flags(cc: str) -> tuple[str, ...]:
    """The flags of a native module built here with ``cc``."""
    return (*NATIVE_FLAGS, *cpu_flags(cc), *_generated.simd_flags(cc))


def python_include() -> Path:
    """The folder of ``Python.h``."""
    return Path(sysconfig.get_paths()["include"])


def _sources(folder: Path, machine: str) -> list[bytes]:
    """The bytes a native module of ``machine`` in ``folder`` is built from, checked to belong
    to the folder (``_generated.kernel_file``)."""
    return [
        _generated.kernel_file(folder, f"{machine}{SOURCE_SUFFIX}"),
        _generated.kernel_file(folder, f"{machine}.c"),
        _generated.kernel_file(folder, f"{machine}.h"),
        _generated.solvers_header(folder).read_bytes(),
        GLUE_HEADER.read_bytes(),
    ]


def build_key(folder: Path, machine: str, cc: str, flags: tuple[str, ...]) -> str:
    """The sha256 that names a native module built here (see the module docstring)."""
    digest = hashlib.sha256()
    for part in _sources(folder, machine):
        digest.update(hashlib.sha256(part).digest())
    digest.update(_compiler_identity(cc, flags).encode())
    digest.update("\0".join((cc, *flags, extension_suffix(), sys.version.split()[0])).encode())
    return digest.hexdigest()


def module_name(machine: str, key: str) -> str:
    return f"gtau_native_{machine}_{key[:16]}"


def prebuilt_path(folder: Path, machine: str) -> Path:
    """Where a wheel's prebuilt module of ``machine`` lies in its kernel folder."""
    manifest = _generated.read_manifest(folder)
    return folder / f"{module_name(machine, manifest.sha256)}{extension_suffix()}"


def cached_path(folder: Path, machine: str) -> tuple[Path, str, str, tuple[str, ...]]:
    """(path, key, compiler, flags) of the module of ``machine`` built here."""
    cc = native_compiler()
    flags = native_flags(cc)
    key = build_key(folder, machine, cc, flags)
    return (
        _generated.build_root() / "native" / key[:16] / f"{module_name(machine, key)}{extension_suffix()}",
        key,
        cc,
        flags,
    )


def compile_module(
    source: Path,
    include: list[Path],
    target: Path,
    name: str,
    cc: str,
    flags: tuple[str, ...],
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Compile native module ``name`` from ``source`` into ``target`` (a temporary file renamed
    into place: a failure leaves nothing), waiting for another process building the same target
    (a lock file beside it). A compile error is a RuntimeError naming the source."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with open(target.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # another worker building this module: wait for it
        if target.exists():
            return target
        if progress is not None:
            progress(f"compiling {source.name} ({name})")
        fd, temporary = tempfile.mkstemp(suffix=extension_suffix(), dir=target.parent)
        os.close(fd)
        command = [cc, *flags, f"-DGTAU_MODULE={name}", *(f"-I{path}" for path in include)]
        command += [str(source), "-o", temporary, "-lm"]
        start = time.perf_counter()
        try:
            subprocess.run(command, check=True, capture_output=True, text=True)
            os.replace(temporary, target)
        except subprocess.CalledProcessError as err:
            lines = [line for line in err.stderr.splitlines() if "error" in line] or err.stderr.splitlines()[-1:]
            raise RuntimeError(f"compiling {source} failed: {_files.short(' '.join(lines[:3]))}") from None
        finally:
            if os.path.exists(temporary):
                os.unlink(temporary)
        if progress is not None:
            progress(f"compiled {source.name} in {time.perf_counter() - start:.1f} s")
    return target


def build(folder: Path, machine: str, progress: Callable[[str], None] | None = None) -> Path:
    """The native module of ``machine`` in ``folder``, built here unless built already."""
    path, key, cc, flags = cached_path(folder, machine)
    if path.exists():
        return path
    include = [folder, _generated.SUPPORT_DIR, python_include()]
    return compile_module(
        folder / f"{machine}{SOURCE_SUFFIX}", include, path, module_name(machine, key), cc, flags, progress
    )


def native_machines(folder: Path) -> list[str]:
    """The machines of a kernel folder that have a native module of their own (a six-coordinate
    3-DOF machine runs on its 5-DOF kernels)."""
    machines = _generated.read_manifest(folder).data["machines"]
    return [m for m, entry in machines.items() if f"{m}{SOURCE_SUFFIX}" in entry["files"]]


def build_all(folder: Path, progress: Callable[[str], None] | None = None) -> list[Path]:
    """The native modules of every machine of ``folder``, built side by side (one compiler
    process per core) where not built already."""
    from concurrent.futures import ThreadPoolExecutor

    machines = native_machines(folder)
    with ThreadPoolExecutor(max_workers=max(1, min(len(machines), os.cpu_count() or 1))) as pool:
        return list(pool.map(lambda machine: build(folder, machine, progress), machines))


_MODULES: dict[str, ModuleType] = {}
_LOCK = threading.Lock()


def _import(path: Path) -> ModuleType:
    """Import the extension module at ``path`` (its name is its file name's first part)."""
    name = path.name.split(".")[0]
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    if spec is None:
        raise ValueError(f"kernels: cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def load(folder: Path, machine: str, progress: Callable[[str], None] | None = None) -> ModuleType:
    """The native module of ``machine``'s kernels in ``folder``: prebuilt, cached or built now
    (see the module docstring), checked to be compiled from that folder (its ``identity()``)."""
    manifest = _generated.read_manifest(folder)
    prebuilt = prebuilt_path(folder, machine)
    with _LOCK:
        path = prebuilt if prebuilt.is_file() else build(folder, machine, progress)
        module = _MODULES.get(str(path))
        if module is None:
            try:
                module = _import(path)
            except ImportError as err:
                raise ValueError(f"kernels: {path} cannot be imported: {_files.short(str(err))}") from None
            _MODULES[str(path)] = module
    expected = f"{manifest.data['geometry']['sha256']} {manifest.sha256}"
    if module.identity() != expected:
        raise ValueError(f"kernels: {path} was not compiled from {folder} (its identity names other kernels)")
    return module


class NativeSingle:
    """The fast single-sample calls of a machine on the native backend, as ``_serial.SingleSample``
    on Numba's: one sample of float64 C-contiguous ndarrays with the nominal parameters runs the
    native module's ``call`` (its inputs' finiteness, the kernel, its outputs' finiteness, in C);
    each method returns the result, or None for the general path to take over (another kind of
    input, a failed check, a non-finite value, a mass matrix near the conditioning limit), so
    that its errors are the general path's, word for word."""

    def __init__(self, module: ModuleType, n: int, theta) -> None:
        import numpy as np

        self.n = n
        self.theta = np.array(theta, dtype=np.float64)
        self.call = module.call
        kernels = module.kernels()
        self._ik = kernels.index("ik")
        self._inverse_dynamics = kernels.index("inverse_dynamics")
        self._mass_matrix = kernels.index("mass_matrix")
        self._forward_dynamics = kernels.index("forward_dynamics")
        self._condition_bound = module.condition_bound
        self._solve_one = module.solve_one
        self._fk = module.solvers().index("forward_kinematics")
        self._empty = np.empty
        self._cold = np.full(n + 1, np.nan)  # a pose to start from: NaN, a cold start

    @staticmethod
    def _vectors(*arrays) -> bool:
        """Whether every array is a 1-D ndarray (the buffer checks in C do the rest)."""
        for a in arrays:
            if type(a).__name__ != "ndarray" or a.ndim != 1:
                return False
        return True

    def inverse_dynamics(self, x, xd, xdd):
        if not self._vectors(x, xd, xdd):
            return None
        tau = self._empty(self.n)
        try:
            status = self.call(self._inverse_dynamics, x, xd, xdd, self.theta, tau)
        except (TypeError, ValueError):  # another dtype, layout or length
            return None
        return tau if status == 0 else None

    def inverse_kinematics(self, x):
        """(q, rY, phi, theta) or None."""
        if not self._vectors(x):
            return None
        empty = self._empty
        q, ry, phi, theta = empty(self.n), empty(1), empty(6), empty(6)
        try:
            status = self.call(self._ik, x, q, ry, phi, theta)
        except (TypeError, ValueError):
            return None
        return (q, ry, phi, theta) if status == 0 else None

    def forward_kinematics(self, q):
        """The pose's task coordinates (n,), from a cold start as a batch of one, or None."""
        if not self._vectors(q):
            return None
        pose, residual, iterations, ambiguous = self._cold.copy(), self._empty(6), self._empty(1), self._empty(1)
        try:
            status = self._solve_one(self._fk, q, pose, residual, iterations, ambiguous)
        except (TypeError, ValueError):
            return None
        return pose[: self.n] if status == 0 else None

    def mass_matrix(self, x):
        if not self._vectors(x):
            return None
        mass = self._empty((self.n, self.n))
        try:
            status = self.call(self._mass_matrix, x, self.theta, mass)
        except (TypeError, ValueError):
            return None
        return mass if status == 0 else None

    def forward_dynamics(self, x, xd, tau):
        if not self._vectors(x, xd, tau):
            return None
        n = self.n
        mass, xdd = self._empty((n, n)), self._empty(n)
        try:
            if self.call(self._mass_matrix, x, self.theta, mass) or self.call(
                self._forward_dynamics, x, xd, tau, self.theta, xdd
            ):
                return None
        except (TypeError, ValueError):
            return None
        return xdd if self._condition_bound(mass) <= CONDITION_SHORTCUT else None


CONDITION_SHORTCUT = 1e11
"""The single-sample forward dynamics (native here, Numba's in ``_serial``) accepts a mass
matrix at once when an upper bound of its condition number (``condition_bound``: Cholesky, at
most n^1.5 times the true value) is at most this, a tenth of ``MASS_MATRIX_CONDITION_LIMIT``;
otherwise (the bound larger, NaN, M not positive definite) the general path's
``numpy.linalg.eigvalsh`` decides, so the limit applies exactly as for a batch. (At a condition
number of 1e11 the bound's rounding is about 1e-5 relative, far from the factor of ten.)"""
