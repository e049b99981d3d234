"""Optional parts of gtau and the extra that installs each: a clear error when one is missing.

The core install (``pip install gtau``) runs the kernels: numpy, numba, scipy. The rest is
imported on first use, and a missing package is one line naming the extra to install::

    gtau[codegen]   sympy, jinja2      gtau generate, gtau check
    gtau[identify]  cvxpy              identification, excitation design
    gtau[io]        pandas, pyarrow    CSV and Parquet tables (NPZ needs nothing more)
    gtau[plot]      matplotlib         gtau_runtime.plots, gtau plot
    gtau[dask]      dask, distributed  gtau_runtime.dask, --workers
    gtau[mujoco]    mujoco             gtau_runtime.export, gtau export
    gtau[all]       all of the above
"""

from __future__ import annotations

import importlib.util

EXTRAS: dict[str, tuple[str, ...]] = {
    "codegen": ("sympy", "jinja2"),
    "identify": ("cvxpy",),
    "io": ("pandas", "pyarrow"),
    "plot": ("matplotlib",),
    "dask": ("dask", "distributed"),
    "mujoco": ("mujoco",),
}
"""Extra -> the modules it installs (what ``require`` looks for)."""


class MissingExtra(ImportError):
    """A feature needs an optional extra that is not installed; the message names the command."""

    def __init__(self, extra: str, feature: str, module: str) -> None:
        super().__init__(f"{feature} needs {module}, which is not installed: pip install 'gtau[{extra}]'", name=module)
        self.extra = extra
        self.feature = feature


def missing(extra: str, modules: tuple[str, ...] | None = None) -> str | None:
    """The first module of ``extra`` (or of ``modules``) that cannot be imported, or None."""
    for module in modules if modules is not None else EXTRAS[extra]:
        try:
            if importlib.util.find_spec(module) is None:
                return module
        except (ImportError, ValueError):  # a parent package absent, or a module without a spec
            return module
    return None


def require(extra: str, feature: str, modules: tuple[str, ...] | None = None) -> None:
    """Raise ``MissingExtra`` (an ImportError) naming ``gtau[extra]`` when ``feature`` cannot
    run: one of the extra's modules (or just ``modules``) is not installed."""
    module = missing(extra, modules)
    if module is not None:
        raise MissingExtra(extra, feature, module)
