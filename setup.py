"""The wheel's prebuilt native modules (everything else is in pyproject.toml).

A platform wheel carries, for each packaged geometry (``generated/<geometry>/``) and each of its
machines, the native module ``gtau_native_<machine>_<manifest sha256[:16]>`` compiled from the
folder's ``<machine>_native.c``, so that ``pip install`` of the wheel compiles nothing
(``gtau_runtime._native``: a prebuilt module in the kernel folder comes first). The kernels are
compiled for several instruction sets at once (``-DGTAU_TARGET_CLONES``: GCC's ``target_clones``
of x86-64-v4, v3 and the baseline), and the CPU picks one when the module loads. An editable
install (``pip install -e``, ``make``) builds none: a checkout's modules are built for its own
CPU into ``build/native/`` by ``make generate`` or on first use.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
WHEEL_FLAGS = [
    "-std=c99",
    "-O2",
    "-fno-math-errno",
    "-ffp-contract=fast",
    "-fopenmp-simd",
    "-fno-trapping-math",
    "-DGTAU_OPENMP_SIMD",
    "-DGTAU_TARGET_CLONES",
]
"""``gtau_runtime._native.NATIVE_FLAGS`` and the block loops' flags, with the clones in place of
``-march=native`` (a wheel runs on CPUs other than the one that built it)."""


def native_extensions() -> list[Extension]:
    """One extension per machine of every packaged geometry's kernel folder."""
    extensions = []
    for folder in sorted(p for p in (ROOT / "generated").iterdir() if (p / "manifest.json").is_file()):
        raw = (folder / "manifest.json").read_bytes()
        key = hashlib.sha256(raw).hexdigest()
        for machine in sorted(json.loads(raw)["machines"]):
            source = folder / f"{machine}_native.c"
            if not source.is_file():  # a machine made of another's kernels (six coordinates)
                continue
            name = f"gtau_native_{machine}_{key[:16]}"
            extensions.append(
                Extension(
                    f"gtau_runtime.kernels.{folder.name}.{name}",
                    sources=[str(source.relative_to(ROOT))],
                    include_dirs=[str(folder.relative_to(ROOT)), "src/gtau_runtime/support"],
                    define_macros=[("GTAU_MODULE", name)],
                    extra_compile_args=WHEEL_FLAGS,
                    libraries=["m"],
                )
            )
    return extensions


class BuildNative(build_ext):
    """``build_ext`` for the wheel only: an editable install builds nothing (see the module docstring)."""

    def finalize_options(self) -> None:
        super().finalize_options()
        if self.parallel is None:  # the modules side by side, one per core
            self.parallel = os.cpu_count() or 1

    def run(self) -> None:
        if getattr(self, "editable_mode", False) or self.inplace:
            return
        super().run()


setup(ext_modules=native_extensions(), cmdclass={"build_ext": BuildNative})
