"""After generation: is the geometry's ``[workspace]`` box reachable by the generated IK?

A box partly or wholly out of reach, or links too short to reach anything, would otherwise
generate without a word and then refuse every pose. The check runs the generated inverse
kinematics (the numpy module's ``ik_batch``: array expressions, nothing compiled) at the box's
corners and on a grid, and reports the poses it refuses with the kernel's own status messages.
"""

from __future__ import annotations

import importlib.util
import itertools
import sys
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from codegen.geometry import WORKSPACE_AXES, Geometry

GRID_POINTS = {3: 5, 5: 3}
"""Grid points per task axis (3-DOF: 5³ = 125, 5-DOF: 3⁵ = 243), plus the box's corners."""


@dataclass
class WorkspaceCheck:
    """What the generated IK refuses of the box: poses checked, refused ones, their reasons."""

    machine: str
    checked: int
    refused: list[tuple[tuple[float, ...], str]] = field(default_factory=list)

    @property
    def reachable(self) -> int:
        return self.checked - len(self.refused)

    def summary(self) -> str:
        """One line: all reachable, or how many poses are refused, the first one and why."""
        if not self.refused:
            return f"{self.machine}: all {self.checked} corner and grid poses of [workspace] are reachable"
        reasons = Counter(reason for _, reason in self.refused).most_common(2)
        pose = ", ".join(f"{v:g}" for v in self.refused[0][0])
        why = "; ".join(f"{reason} ({count}x)" for reason, count in reasons)
        return (
            f"{self.machine}: {len(self.refused)} of {self.checked} corner and grid poses of [workspace] are "
            f"unreachable, e.g. ({pose}): {why}"
        )


def workspace_poses(geometry: Geometry, dof: int) -> np.ndarray:
    """The box's corners, then a grid of ``GRID_POINTS[dof]`` points per axis (m, rad)."""
    bounds = [geometry.workspace[axis] for axis in WORKSPACE_AXES[:dof]]
    corners = list(itertools.product(*bounds))
    grid = list(itertools.product(*(np.linspace(lo, hi, GRID_POINTS[dof]) for lo, hi in bounds)))
    return np.array(corners + grid, dtype=np.float64)


def check_workspace(machine: str, numpy_source: str, geometry: Geometry, dof: int) -> WorkspaceCheck:
    """Run the generated ``ik_batch`` of the numpy module ``numpy_source`` over ``workspace_poses``
    (array expressions: nothing to compile; its statuses are the Numba and C kernels')."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"{machine}_numpy.py"
        path.write_text(numpy_source, encoding="utf-8")
        name = f"gtau_workspace_check_{machine}"
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:  # only for a path that is not a Python source file
            raise ImportError(f"cannot import {path}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
            poses = workspace_poses(geometry, dof)
            n = len(poses)
            status = np.zeros(n, dtype=np.int32)
            module.ik_batch(poses, np.empty((n, dof)), np.empty((n, 1)), np.empty((n, 6)), np.empty((n, 6)), status)
            result = WorkspaceCheck(machine, n)
            for pose, code in zip(poses, status):
                if code != 0:
                    result.refused.append((tuple(float(v) for v in pose), module.STATUS.get(int(code), str(code))))
        finally:
            sys.modules.pop(name, None)
    return result
