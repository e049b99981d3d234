"""The batch kernels over dask arrays, and sweeps on dask.distributed: data larger than one machine.

import dask.array as da
import gtau_runtime as gt
import gtau_runtime.dask as gd
m = gt.Gantry3()
x = da.from_zarr(...)                                  # (N, 3) task poses in m, chunked along N
tau = gd.inverse_dynamics(m, x, xd, xdd)               # lazy (N, 3) actuator forces in N
stats = gd.workspace_sweep(m, resolution=1000)         # 10^9 grid poses, only reductions come back
results = gd.sweep(function, cases, client)            # any picklable function over cases, in case order

Kernels. Each takes dask (or numpy) arrays (N, n), n = ``machine.dof``, and returns a lazy dask
array of float64 chunked along the sample axis only (the coordinate axis is one chunk; the motion
arrays are rechunked to the first one's sample chunks). numpy input is wrapped in blocks of
``DEFAULT_CHUNK`` samples. Shapes and dtypes are checked when the graph is built (``ValueError``
naming the argument); values are checked when a block runs: an unreachable, non-finite or
singular sample raises a ``ValueError`` at compute time naming its global sample index (the
in-memory message, its ``sample i`` shifted by the block's offset, and the block's range).
Results equal the in-memory calls (``machine.inverse_dynamics(x, ...)`` etc.) bit for bit: the
pointwise kernels for any chunking; the forward kinematics and the joint-space kernels warm-start
sample to sample, restarting cold every ``machine.model["forward_kinematics"]["chunk"]`` (1024)
samples and rejoining in the batch of either backend, so their blocks are cut at multiples of
that (block boundaries rounded to the nearest multiple).

numpy inputs are embedded in the task graph: fine for the threaded scheduler and moderate sizes;
on a cluster load large data with dask itself (``da.from_zarr``, ``da.from_delayed`` ...) or
``client.persist`` it once, else each compute ships it again (distributed warns of large graphs).

Sweeps. ``sweep`` maps a picklable function over cases with futures (results in case order,
errors naming the case); ``workspace_sweep`` makes each task generate its own slab of grid
poses and return only reductions (``WorkspaceStatistics``), equal to ``workspace_statistics``
of the whole grid in memory; ``peak_forces`` is a design sweep over inertial parameter sets.

Machines pickle as (class, geometry, backend): each worker process loads the same disk-cached
kernels. Each block runs the Numba kernel with its own ``prange`` threads (``NUMBA_NUM_THREADS``,
default all cores): on a cluster use one dask thread per worker, or set ``NUMBA_NUM_THREADS`` in
the workers' environment, to avoid oversubscribing the cores.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

from gtau_runtime._extras import require

require("dask", "gtau_runtime.dask")

import dask.array as da
import numpy as np

from gtau_runtime.machine import GantryMachine

DEFAULT_CHUNK = 65536
"""Samples per block when a numpy array is wrapped (a multiple of the forward kinematics' 1024)."""
SLAB = 2**20
"""Grid points per workspace-sweep task."""
BATCH = 2**14
"""Grid points per kernel call inside a task (the Jacobians take ~1.5-2 kB per pose)."""
LOG10_CONDITION_EDGES = np.linspace(0.0, 4.0, 401)
"""Default histogram bins of log10(condition number): 0.01 decades (2.3 %) from 1 to 10^4."""
AXES = ("x", "y", "z", "rx", "rz")

__all__ = [
    "BATCH",
    "DEFAULT_CHUNK",
    "LOG10_CONDITION_EDGES",
    "SLAB",
    "WorkspaceStatistics",
    "combine_statistics",
    "condition_number",
    "forward_kinematics",
    "grid_poses",
    "inverse_dynamics",
    "inverse_dynamics_joint",
    "inverse_kinematics",
    "peak_forces",
    "regressor",
    "regressor_joint",
    "sweep",
    "workspace_statistics",
    "workspace_sweep",
]


# -- the kernels over dask arrays -------------------------------------------------------------
def inverse_kinematics(machine: GantryMachine, x, errors: str = "raise") -> da.Array | tuple[da.Array, da.Array]:
    """Actuator positions q (N, n) in m of task poses x (N, n) (m, rad). With ``errors="mask"``:
    ``(q, ok)``, q NaN rows where unreachable and ``ok`` (N,) bool (compute both together, e.g.
    ``dask.compute(q, ok)``, to run the kernel once)."""
    _check_machine(machine)
    _check_errors(errors)
    if errors == "mask":
        return _masked(machine, "inverse_kinematics", {"x": x}, {"errors": "mask"}, warm_started=False)
    return _map_samples(machine, "inverse_kinematics", {"x": x}, (machine.dof,))


def forward_kinematics(
    machine: GantryMachine, q, errors: str = "raise", warm_start: bool = True
) -> da.Array | tuple[da.Array, da.Array]:
    """Task poses x (N, n) (m, rad) of actuator positions q (N, n) in m, warm-started sample to
    sample within each block (see the module docstring for the block alignment). With
    ``errors="mask"``: ``(x, ok)``, x NaN rows where no pose was found."""
    _check_machine(machine)
    _check_errors(errors)
    options = {"errors": errors, "warm_start": warm_start}
    if errors == "mask":
        return _masked(machine, "forward_kinematics", {"q": q}, options, warm_started=warm_start)
    return _map_samples(machine, "forward_kinematics", {"q": q}, (machine.dof,), options, warm_started=warm_start)


def inverse_dynamics(machine: GantryMachine, x, xd, xdd, params=None, parameterization: str = "named") -> da.Array:
    """Actuator forces Γ (N, n) in N of the motion (x, xd, xdd), each (N, n) in SI units;
    ``params`` as in ``machine.inverse_dynamics`` (checked here, before any compute)."""
    _check_machine(machine)
    theta = machine.parameter_vector(params, parameterization)
    options = {"params": theta, "parameterization": parameterization}
    return _map_samples(machine, "inverse_dynamics", {"x": x, "xd": xd, "xdd": xdd}, (machine.dof,), options)


def regressor(machine: GantryMachine, x, xd, xdd, parameterization: str = "named") -> da.Array:
    """Φ (N, n, P) with Γ = Φ @ θ, θ ordered as ``machine.params`` (or ``barycentric_params``)."""
    _check_machine(machine)
    columns = machine.parameter_vector(None, parameterization).size
    options = {"parameterization": parameterization}
    return _map_samples(machine, "regressor", {"x": x, "xd": xd, "xdd": xdd}, (machine.dof, columns), options)


def inverse_dynamics_joint(machine: GantryMachine, q, qd, qdd, params=None, warm_start: bool = True) -> da.Array:
    """Actuator forces Γ (N, n) in N of the actuator motion (q, qd, qdd), each (N, n) in m, m/s,
    m/s^2: forward kinematics (warm-started, aligned blocks), joint motion, inverse dynamics."""
    _check_machine(machine)
    options = {"params": machine.parameter_vector(params), "warm_start": warm_start}
    inputs = {"q": q, "qd": qd, "qdd": qdd}
    return _map_samples(machine, "inverse_dynamics_joint", inputs, (machine.dof,), options, warm_started=warm_start)


def regressor_joint(
    machine: GantryMachine, q, qd, qdd, parameterization: str = "named", warm_start: bool = True
) -> da.Array:
    """Φ (N, n, P) with Γ = Φ @ θ of the actuator motion (q, qd, qdd) (see ``regressor``)."""
    _check_machine(machine)
    columns = machine.parameter_vector(None, parameterization).size
    options = {"parameterization": parameterization, "warm_start": warm_start}
    inputs = {"q": q, "qd": qd, "qdd": qdd}
    shape = (machine.dof, columns)
    return _map_samples(machine, "regressor_joint", inputs, shape, options, warm_started=warm_start)


def condition_number(machine: GantryMachine, x) -> da.Array:
    """2-norm condition number (N,) of the robot Jacobian dx/dq at poses x (N, n); NaN where unreachable."""
    _check_machine(machine)
    return _map_samples(machine, "condition_number", {"x": x}, ())


def _check_machine(machine) -> None:
    if not isinstance(machine, GantryMachine):
        raise ValueError(f"machine: expected a gtau_runtime machine (e.g. Gantry3()), got {type(machine).__name__}")


def _check_errors(errors: str) -> None:
    if errors not in ("raise", "mask"):
        raise ValueError(f"errors: expected 'raise' or 'mask', got {errors!r}")


def _masked(
    machine: GantryMachine, method: str, inputs: dict, options: dict, warm_started: bool
) -> tuple[da.Array, da.Array]:
    """A masked kernel as (value (N, n), ok (N,) bool): one block function packs ok as a last column."""
    n = machine.dof
    packed = _map_samples(machine, method, inputs, (n + 1,), options, warm_started=warm_started, pack_ok=True)
    return packed[:, :n], packed[:, n] == 1.0


def _map_samples(
    machine: GantryMachine,
    method: str,
    inputs: Mapping[str, Any],
    trailing: tuple[int, ...],
    options: Mapping[str, Any] | None = None,
    warm_started: bool = False,
    pack_ok: bool = False,
) -> da.Array:
    """The generic map: ``machine.<method>(*blocks, **options)`` on aligned sample blocks of
    ``inputs`` (name -> (N, n) array), giving float64 (N, *trailing) with ``trailing`` of 0..2 axes."""
    step = machine.model["forward_kinematics"]["chunk"] if warm_started else None
    arrays = _aligned(inputs, machine.dof, step)
    layout = {0: {"drop_axis": 1}, 1: {}, 2: {"new_axis": 2}}[len(trailing)]
    return da.map_blocks(
        _run_block,
        *arrays,
        dtype=np.float64,
        chunks=(arrays[0].chunks[0], *((size,) for size in trailing)),
        meta=np.empty((0,) * (1 + len(trailing)), dtype=np.float64),
        token=f"gtau-{machine.machine}-{method}",
        machine=machine,
        method=method,
        options=dict(options or {}),
        trailing=trailing,
        pack_ok=pack_ok,
        **layout,
    )


def _run_block(
    *blocks: np.ndarray,
    machine: GantryMachine,
    method: str,
    options: dict,
    trailing: tuple[int, ...],
    pack_ok: bool,
    block_info: dict | None = None,
) -> np.ndarray:
    """One block: the in-memory call; its ValueError re-raised with the global sample index."""
    start, stop = block_info[0]["array-location"][0] if block_info else (0, blocks[0].shape[0])
    if blocks[0].shape[0] == 0:
        return np.empty((0, *trailing), dtype=np.float64)
    try:
        result = getattr(machine, method)(*blocks, **options)
    except ValueError as error:
        raise ValueError(_globalized(str(error), start, stop)) from error
    if pack_ok:
        value, ok = result
        return np.concatenate([value, ok[:, None].astype(np.float64)], axis=1)
    return result


_SAMPLE = re.compile(r"\bsample (\d+)")


def _globalized(message: str, start: int, stop: int) -> str:
    """The in-memory message of a block starting at global sample ``start``, its first ``sample i``
    shifted to the global index, and the block's sample range appended."""
    where = f"(in the block of samples {start}..{stop - 1})"
    local = _SAMPLE.search(message)
    if local is None:
        return f"{message} {where}"
    shifted = f"sample {start + int(local.group(1))}"
    return f"{message[: local.start()]}{shifted}{message[local.end() :]} {where}"


def _aligned(inputs: Mapping[str, Any], n: int, step: int | None) -> list[da.Array]:
    """The inputs as dask arrays with the first one's sample chunks (cut at multiples of ``step``
    when given) and one chunk along the coordinates."""
    (first_name, first), *rest = [(name, _as_dask(name, value, n)) for name, value in inputs.items()]
    for name, array in rest:
        if array.shape[0] != first.shape[0]:
            raise ValueError(
                f"{name}: {array.shape[0]} samples, but {first_name} has {first.shape[0]} (shapes must match)"
            )
    chunks = first.chunks[0] if step is None else _chunks_at_multiples(first.chunks[0], step)
    return [array.rechunk({0: chunks, 1: -1}) for array in (first, *(array for _, array in rest))]


def _as_dask(name: str, value, n: int) -> da.Array:
    """``value`` checked (``_checked``); numpy wrapped in ``DEFAULT_CHUNK`` blocks."""
    array = _checked(name, value, n)
    if isinstance(array, np.ndarray):
        return da.from_array(array, chunks=(DEFAULT_CHUNK, n))
    return array


def _checked(name: str, value, n: int) -> np.ndarray | da.Array:
    """``value`` (a dask array, else as a numpy array) checked as (N, n) real numbers, N >= 1 known."""
    array = value if isinstance(value, da.Array) else np.asarray(value)
    if array.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {array.dtype}")
    if array.ndim != 2 or array.shape[1] != n:
        raise ValueError(f"{name}: expected shape (N, {n}), got {array.shape}")
    if math.isnan(array.shape[0]):
        raise ValueError(f"{name}: unknown number of samples; call {name}.compute_chunk_sizes() first")
    if array.shape[0] == 0:
        raise ValueError(f"{name}: expected N >= 1 samples, got shape {array.shape}")
    return array


def _chunks_at_multiples(chunks: tuple[int, ...], step: int) -> tuple[int, ...]:
    """Sample chunks whose inner boundaries are multiples of ``step`` (each rounded to the nearest)."""
    total = sum(chunks)
    inner = np.cumsum(chunks)[:-1]
    bounds = sorted({int(max(1, round(b / step)) * step) for b in inner} - {0})
    bounds = [b for b in bounds if b < total] + [total]
    return tuple(np.diff([0, *bounds]).tolist())


# -- sweeps on dask.distributed ---------------------------------------------------------------
def sweep(function: Callable, cases: Iterable, client=None, shared: Mapping[str, Any] | None = None) -> list:
    """``[function(case, **shared) for case in cases]`` on a dask.distributed cluster: results in
    case order. ``function`` and the cases must pickle; ``shared`` values (e.g. a machine and a
    trajectory) are scattered once and passed to every call by keyword.

    ``client``: a ``distributed.Client``; ``None`` takes the current one (``distributed.get_client``,
    e.g. inside ``with Client(...)``) or, without one, runs the cases one by one in this process.
    An exception in a case is re-raised naming its index and case (the first failing case in case
    order; the others are cancelled): of the same type when it can be rebuilt from a message,
    else the original with a note.
    """
    cases = list(cases)
    shared = dict(shared or {})
    client = _current_client(client)
    if client is None:
        return [_call_case(function, index, case, shared) for index, case in enumerate(cases)]
    names = list(shared)
    scattered = dict(zip(names, client.scatter([shared[name] for name in names], hash=False))) if names else {}
    futures = client.map(function, cases, pure=False, **scattered)
    results = []
    for index, future in enumerate(futures):
        try:
            results.append(future.result())
        except Exception as error:
            client.cancel(futures)
            _raise_for_case(error, index, cases[index])
    return results


def _current_client(client):
    if client is not None:
        return client
    try:
        from distributed import get_client

        return get_client()
    except (ImportError, ValueError):
        return None


def _call_case(function: Callable, index: int, case, shared: dict):
    try:
        return function(case, **shared)
    except Exception as error:
        _raise_for_case(error, index, case)


def _raise_for_case(error: Exception, index: int, case) -> None:
    """Raise ``error`` again naming the case: rebuilt with the case in its message where its type
    allows (``ValueError``, ``RuntimeError`` ...), else the original with a note."""
    text = repr(case)
    label = f"case {index} ({text if len(text) <= 80 else text[:77] + '...'})"
    message = f"{label}: {error}"
    try:
        named = type(error)(message)
        rebuilt = str(named) == message
    except Exception:
        rebuilt = False
    if rebuilt:
        raise named from error
    error.add_note(f"in sweep {label}")
    raise error


@dataclass(frozen=True, eq=False)
class WorkspaceStatistics:
    """Reductions over a set of task poses (a workspace grid): what a 10^9-pose sweep returns.

    ``points`` poses, of which ``reachable`` have an inverse kinematics and ``conditioned`` also a
    finite condition number κ of the robot Jacobian dx/dq; ``condition_min``/``condition_max``
    (NaN if none) at ``best_index``/``worst_index`` (-1 if none; the first such pose in grid
    order, as ``np.nanargmin``), poses ``best_pose``/``worst_pose`` (n,) (NaN if none).
    ``log10_histogram`` (B,) int64 counts of log10 κ in the bins ``log10_edges`` (B + 1,)
    (``np.histogram``: the last bin includes its right edge); ``below``/``above`` count the
    conditioned poses outside the edges.
    """

    points: int
    reachable: int
    conditioned: int
    condition_min: float
    condition_max: float
    best_index: int
    best_pose: np.ndarray
    worst_index: int
    worst_pose: np.ndarray
    log10_edges: np.ndarray
    log10_histogram: np.ndarray
    below: int
    above: int

    def __repr__(self) -> str:
        return (
            f"WorkspaceStatistics(points={self.points}, reachable={self.reachable}, conditioned={self.conditioned}, "
            f"condition_min={self.condition_min:.6g} at {self.best_index}, "
            f"condition_max={self.condition_max:.6g} at {self.worst_index}, bins={self.log10_histogram.size})"
        )

    @property
    def reachable_fraction(self) -> float:
        """Reachable poses / all poses (the reachable share of the grid's box)."""
        return self.reachable / self.points if self.points else math.nan

    def quantile(self, q: float) -> float:
        """An upper bound of the q-quantile (0..1) of κ over the conditioned poses, from the
        histogram: the upper edge of the bin where the count reaches q (within one bin, 0.01
        decades by default), clipped to [condition_min, condition_max]. NaN if none."""
        if not 0.0 <= q <= 1.0:
            raise ValueError(f"q: expected a fraction in [0, 1], got {q}")
        if self.conditioned == 0:
            return math.nan
        counts = np.cumsum([self.below, *self.log10_histogram.tolist(), self.above])
        k = int(np.searchsorted(counts, q * self.conditioned))
        upper = [*self.log10_edges.tolist(), math.inf][k]
        return float(np.clip(10.0**upper, self.condition_min, self.condition_max))


def workspace_statistics(
    machine: GantryMachine, x, edges: np.ndarray = LOG10_CONDITION_EDGES, offset: int = 0
) -> WorkspaceStatistics:
    """The reductions of poses x (N, n) (m, rad) in memory, in one call of each kernel: reachability
    (``inverse_kinematics(errors="mask")``) and ``condition_number``; pose indices count from
    ``offset``. Exactly what ``workspace_sweep`` combines over its slabs."""
    _check_machine(machine)
    x = np.asarray(x, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.float64)
    _, ok = machine.inverse_kinematics(x, errors="mask")
    # an array for poses (N, n) (a float only for a single pose, which the checker cannot tell apart)
    kappa = cast(np.ndarray, machine.condition_number(x))
    finite = np.isfinite(kappa)
    log_kappa = np.log10(kappa[finite])
    nothing = np.full(machine.dof, np.nan)
    best = int(np.argmin(np.where(finite, kappa, np.inf))) if finite.any() else -1
    worst = int(np.argmax(np.where(finite, kappa, -np.inf))) if finite.any() else -1
    return WorkspaceStatistics(
        points=int(x.shape[0]),
        reachable=int(ok.sum()),
        conditioned=int(finite.sum()),
        condition_min=float(kappa[best]) if best >= 0 else math.nan,
        condition_max=float(kappa[worst]) if worst >= 0 else math.nan,
        best_index=offset + best if best >= 0 else -1,
        best_pose=x[best].copy() if best >= 0 else nothing,
        worst_index=offset + worst if worst >= 0 else -1,
        worst_pose=x[worst].copy() if worst >= 0 else nothing.copy(),
        log10_edges=edges,
        log10_histogram=np.histogram(log_kappa, bins=edges)[0].astype(np.int64),
        below=int((log_kappa < edges[0]).sum()),
        above=int((log_kappa > edges[-1]).sum()),
    )


def combine_statistics(parts: Sequence[WorkspaceStatistics]) -> WorkspaceStatistics:
    """The statistics of the union of disjoint pose sets (the same bins): counts add, extremes
    are the first of the smallest/largest κ by pose index. Exact: independent of order and split."""
    first = parts[0]
    found = [p for p in parts if p.conditioned > 0]
    best = min(found, key=lambda p: (p.condition_min, p.best_index), default=None)
    worst = min(found, key=lambda p: (-p.condition_max, p.worst_index), default=None)
    return WorkspaceStatistics(
        points=sum(p.points for p in parts),
        reachable=sum(p.reachable for p in parts),
        conditioned=sum(p.conditioned for p in parts),
        condition_min=best.condition_min if best else math.nan,
        condition_max=worst.condition_max if worst else math.nan,
        best_index=best.best_index if best else -1,
        best_pose=best.best_pose if best else first.best_pose,
        worst_index=worst.worst_index if worst else -1,
        worst_pose=worst.worst_pose if worst else first.worst_pose,
        log10_edges=first.log10_edges,
        log10_histogram=np.sum([p.log10_histogram for p in parts], axis=0),
        below=sum(p.below for p in parts),
        above=sum(p.above for p in parts),
    )


def workspace_sweep(
    machine: GantryMachine,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    resolution: int | Sequence[int] = 101,
    client=None,
    chunk: int = SLAB,
    edges: np.ndarray = LOG10_CONDITION_EDGES,
) -> WorkspaceStatistics:
    """Reachability and Jacobian conditioning over the grid of ``resolution`` points per axis (an
    int, or one per coordinate) spanning ``bounds`` (axis -> (lo, hi) in m, rad; default
    ``machine.workspace``), each axis ``np.linspace(lo, hi, r)``, poses in C order of the axes
    (``np.meshgrid(..., indexing="ij")``). The grid is never materialized on the client: each
    task makes its slab of ``chunk`` consecutive grid indices and returns its ``WorkspaceStatistics``
    (``BATCH`` poses per kernel call); ``sweep`` runs the tasks (on ``client``), and
    ``combine_statistics`` merges them. Equal to ``workspace_statistics`` of the whole grid in memory.
    """
    _check_machine(machine)
    box = _grid_bounds(machine, bounds)
    shape = _grid_shape(machine, resolution)
    if int(chunk) < 1:
        raise ValueError(f"chunk: expected a positive number of grid points per task, got {chunk}")
    total = math.prod(shape)
    slabs = [(start, min(start + int(chunk), total)) for start in range(0, total, int(chunk))]
    shared = {"machine": machine, "box": box, "shape": shape, "edges": _histogram_edges(edges)}
    return combine_statistics(sweep(_slab_statistics, slabs, client, shared))


def _histogram_edges(edges) -> np.ndarray:
    edges = np.asarray(edges, dtype=np.float64)
    if edges.ndim != 1 or edges.size < 2 or not (np.isfinite(edges).all() and (np.diff(edges) > 0).all()):
        raise ValueError(f"edges: expected at least 2 finite, increasing bin edges of log10 κ, got {edges}")
    return edges


def _grid_bounds(machine: GantryMachine, bounds) -> tuple[tuple[float, float], ...]:
    bounds = dict(machine.workspace if bounds is None else bounds)
    axes = machine.axes
    unknown = sorted(set(bounds) - set(AXES))
    if unknown or any(axis not in bounds for axis in axes):
        raise ValueError(f"bounds: expected (lo, hi) for each of {', '.join(axes)}, got {sorted(bounds)}")
    box = tuple((float(bounds[axis][0]), float(bounds[axis][1])) for axis in axes)
    for axis, (lo, hi) in zip(axes, box):
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"bounds: {axis} needs finite lo <= hi, got ({lo}, {hi})")
    return box


def _grid_shape(machine: GantryMachine, resolution) -> tuple[int, ...]:
    shape = (resolution,) * machine.dof if np.ndim(resolution) == 0 else tuple(resolution)
    if len(shape) != machine.dof or not all(int(r) == r and r >= 1 for r in shape):
        raise ValueError(f"resolution: expected a positive int or {machine.dof} of them, got {resolution!r}")
    return tuple(int(r) for r in shape)


def grid_poses(box: Sequence[tuple[float, float]], shape: Sequence[int], start: int, stop: int) -> np.ndarray:
    """Poses (stop - start, n) of grid indices ``start``..``stop - 1`` (C order) of the grid
    ``np.linspace(lo, hi, r)`` per axis, ``box`` the (lo, hi) and ``shape`` the r of each axis."""
    index = np.unravel_index(np.arange(start, stop), tuple(shape))
    axes = [np.linspace(lo, hi, r) for (lo, hi), r in zip(box, shape)]
    return np.column_stack([axis[i] for axis, i in zip(axes, index)])


def _slab_statistics(slab: tuple[int, int], machine: GantryMachine, box, shape, edges) -> WorkspaceStatistics:
    """One task: the statistics of grid indices slab = (start, stop), ``BATCH`` poses at a time."""
    start, stop = slab
    parts = [
        workspace_statistics(machine, grid_poses(box, shape, lo, min(lo + BATCH, stop)), edges, offset=lo)
        for lo in range(start, stop, BATCH)
    ]
    return combine_statistics(parts)


def peak_forces(machine: GantryMachine, x, xd, xdd, parameter_sets: Sequence, client=None) -> np.ndarray:
    """A design sweep: the peak actuator forces max_t |Γ_i(t)| (K, n) in N along the motion
    (x, xd, xdd) (each (N, n), SI units) for K inertial parameter sets (each as ``params`` of
    ``machine.inverse_dynamics``: a mapping of overrides or a full vector). The motion is
    scattered to the workers once; one task per parameter set (see ``sweep``)."""
    _check_machine(machine)
    thetas = [machine.parameter_vector(params) for params in parameter_sets]
    motion = {
        name: np.asarray(_checked(name, value, machine.dof), dtype=np.float64)
        for name, value in (("x", x), ("xd", xd), ("xdd", xdd))
    }
    for name in ("xd", "xdd"):
        if motion[name].shape != motion["x"].shape:
            raise ValueError(f"{name}: shape {motion[name].shape} must match x's {motion['x'].shape}")
    rows = sweep(_peak_force, thetas, client, {"machine": machine, **motion})
    return np.array(rows, dtype=np.float64).reshape(len(thetas), machine.dof)


def _peak_force(theta: np.ndarray, machine: GantryMachine, x, xd, xdd) -> np.ndarray:
    return np.abs(machine.inverse_dynamics(x, xd, xdd, params=theta)).max(axis=0)
