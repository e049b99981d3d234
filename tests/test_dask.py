"""gtau_runtime.dask: the dask-array kernels equal the in-memory calls bit for bit (on a two-process
LocalCluster and on the threaded scheduler), errors name global sample indices, bad shapes are
refused while the graph is built, and the sweeps equal their in-memory computation."""

from __future__ import annotations

import logging
import math
import subprocess
import sys

import numpy as np
import pytest

import gtau_runtime as gt

dask = pytest.importorskip("dask")
da = pytest.importorskip("dask.array")
distributed = pytest.importorskip("distributed")
gd = pytest.importorskip("gtau_runtime.dask")

from helpers import random_motion, workspace_poses  # noqa: E402

N = 12_000
WIDE_BOX = {"x": (-0.5, 2.5), "y": (-0.5, 1.0), "z": (0.3, 1.8)}
"""A box around the nominal workspace: about a quarter of its grid is reachable."""


@pytest.fixture(scope="module")
def client():
    """Two worker processes, one dask thread each (not the default client: each test says where it computes)."""
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=logging.ERROR
        ) as cluster,
        distributed.Client(cluster, set_as_default=False) as client,
    ):
        yield client


@pytest.fixture(scope="module")
def motion(gantry3):
    return random_motion(gantry3, N, seed=11)


def smooth_path(machine: gt.GantryMachine, n: int, rate: float = 1000.0) -> np.ndarray:
    """A smooth 1 kHz path x (n, dof) inside the nominal workspace (what the warm start follows)."""
    t = np.arange(n) / rate
    columns = []
    for k, axis in enumerate(["x", "y", "z", "rx", "rz"][: machine.dof]):
        lo, hi = machine.workspace[axis]
        columns.append(0.5 * (lo + hi) + 0.35 * (hi - lo) * np.sin(2 * np.pi * 0.2 * t + k))
    return np.column_stack(columns)


@pytest.fixture(scope="module")
def joint_motion(gantry3):
    """(q, qd, qdd) (N, 3) of a smooth path: the forward kinematics' warm start matters."""
    q = gantry3.inverse_kinematics(smooth_path(gantry3, N))
    qd = np.gradient(q, 1e-3, axis=0)
    return q, qd, np.gradient(qd, 1e-3, axis=0)


def on_cluster(client, *arrays):
    return dask.compute(*arrays, scheduler=client)


def chunked(array: np.ndarray, rows: int):
    return da.from_array(array, chunks=(rows, array.shape[1]))


def refuse_compute(*args, **kwargs):
    raise AssertionError("computed although the input should have been refused first")


# -- kernels ------------------------------------------------------------------------------
POINTWISE = {
    "inverse_kinematics": lambda m, x, xd, xdd: (gd.inverse_kinematics(m, x), m.inverse_kinematics(x)),
    "condition_number": lambda m, x, xd, xdd: (gd.condition_number(m, x), m.condition_number(x)),
    "inverse_dynamics": lambda m, x, xd, xdd: (
        gd.inverse_dynamics(m, x, xd, xdd, params={"mp": 4.5}),
        m.inverse_dynamics(x, xd, xdd, params={"mp": 4.5}),
    ),
    "regressor": lambda m, x, xd, xdd: (gd.regressor(m, x, xd, xdd), m.regressor(x, xd, xdd)),
    "regressor_barycentric": lambda m, x, xd, xdd: (
        gd.regressor(m, x, xd, xdd, parameterization="barycentric"),
        m.regressor(x, xd, xdd, parameterization="barycentric"),
    ),
}


@pytest.mark.parametrize("rows", [1777, 4096])
@pytest.mark.parametrize("kernel", list(POINTWISE))
def test_pointwise_kernel_equals_in_memory(client, gantry3, motion, kernel, rows):
    x, xd, xdd = motion
    # x's chunks rule; xd and xdd come in other chunkings (and as numpy) and are aligned to them
    lazy, expected = POINTWISE[kernel](gantry3, chunked(x, rows), chunked(xd, 1000), xdd)
    (result,) = on_cluster(client, lazy)
    assert lazy.dtype == result.dtype == np.float64
    assert lazy.shape == expected.shape and lazy.chunks[0] == chunked(x, rows).chunks[0]
    assert all(len(c) == 1 for c in lazy.chunks[1:])
    assert np.array_equal(result, expected)


JOINT = {
    "forward_kinematics": lambda m, q, qd, qdd: (gd.forward_kinematics(m, q), m.forward_kinematics(q)),
    "inverse_dynamics_joint": lambda m, q, qd, qdd: (
        gd.inverse_dynamics_joint(m, q, qd, qdd, params={"mp": 4.5}),
        m.inverse_dynamics_joint(q, qd, qdd, params={"mp": 4.5}),
    ),
    "regressor_joint": lambda m, q, qd, qdd: (gd.regressor_joint(m, q, qd, qdd), m.regressor_joint(q, qd, qdd)),
}


@pytest.mark.parametrize("rows", [2048, 3072])
@pytest.mark.parametrize("kernel", list(JOINT))
def test_warm_started_kernel_equals_in_memory(client, gantry3, joint_motion, kernel, rows):
    q, qd, qdd = joint_motion
    lazy, expected = JOINT[kernel](gantry3, chunked(q, rows), qd, chunked(qdd, 5000))
    (result,) = on_cluster(client, lazy)
    assert lazy.chunks[0] == chunked(q, rows).chunks[0]
    assert result.dtype == np.float64 and np.array_equal(result, expected)


def test_forward_kinematics_blocks_are_cut_at_the_warm_start_chunk(client, gantry3, joint_motion):
    """Input blocks of 1500 samples: the block boundaries move to multiples of 1024, so the
    warm start restarts where the in-memory batch restarts."""
    q = joint_motion[0]
    lazy = gd.forward_kinematics(gantry3, chunked(q, 1500))
    step = gantry3.model["forward_kinematics"]["chunk"]
    assert all(b % step == 0 for b in np.cumsum(lazy.chunks[0])[:-1])
    assert sum(lazy.chunks[0]) == N
    assert np.array_equal(on_cluster(client, lazy)[0], gantry3.forward_kinematics(q))
    cold = gd.forward_kinematics(gantry3, chunked(q, 1500), warm_start=False)
    assert cold.chunks[0] == chunked(q, 1500).chunks[0]  # pointwise: no realignment
    assert np.array_equal(on_cluster(client, cold)[0], gantry3.forward_kinematics(q, warm_start=False))


def test_masked_kinematics(client, gantry3):
    x = workspace_poses(gantry3, 6000, seed=3)
    x[[10, 4500]] = [1.0, 0.3, 10.0]  # unreachable
    q_lazy, ok_lazy = gd.inverse_kinematics(gantry3, chunked(x, 2500), errors="mask")
    q, ok = on_cluster(client, q_lazy, ok_lazy)
    q_expected, ok_expected = gantry3.inverse_kinematics(x, errors="mask")
    assert ok.dtype == bool and ok_lazy.chunks == ((2500, 2500, 1000),)
    assert np.array_equal(ok, ok_expected) and np.array_equal(q, q_expected, equal_nan=True)
    assert np.flatnonzero(~ok).tolist() == [10, 4500]
    q_reachable = q_expected[ok_expected]
    x_lazy, x_ok_lazy = gd.forward_kinematics(gantry3, chunked(q_reachable, 2048), errors="mask")
    x_fk, x_ok = on_cluster(client, x_lazy, x_ok_lazy)
    expected, expected_ok = gantry3.forward_kinematics(q_reachable, errors="mask")
    assert np.array_equal(x_fk, expected, equal_nan=True) and np.array_equal(x_ok, expected_ok)


def test_gantry5_on_the_cluster(client):
    m = gt.Gantry5()
    x, xd, xdd = random_motion(m, 5000, seed=5)
    q = m.inverse_kinematics(smooth_path(m, 5000))
    tau, x_fk = on_cluster(
        client, gd.inverse_dynamics(m, chunked(x, 1234), xd, xdd), gd.forward_kinematics(m, chunked(q, 2048))
    )
    assert tau.shape == (5000, 5) and np.array_equal(tau, m.inverse_dynamics(x, xd, xdd))
    assert np.array_equal(x_fk, m.forward_kinematics(q))


def test_threaded_scheduler_without_a_cluster(gantry3, motion, joint_motion):
    x, xd, xdd = motion
    q, qd, qdd = joint_motion
    with dask.config.set(scheduler="threads"):
        tau = gd.inverse_dynamics(gantry3, chunked(x, 3000), xd, xdd).compute()
        x_fk = gd.forward_kinematics(gantry3, chunked(q, 4096)).compute()
        kappa = gd.condition_number(gantry3, x).compute()  # numpy input: blocks of DEFAULT_CHUNK
    assert np.array_equal(tau, gantry3.inverse_dynamics(x, xd, xdd))
    assert np.array_equal(x_fk, gantry3.forward_kinematics(q))
    assert np.array_equal(kappa, gantry3.condition_number(x))
    assert gd.condition_number(gantry3, x).chunks == ((N,),) and gd.DEFAULT_CHUNK % 1024 == 0


# -- errors -------------------------------------------------------------------------------
def test_bad_sample_in_a_block_names_its_global_index(client, gantry3, motion):
    x, xd, xdd = (v.copy() for v in motion)
    x[5123] = [1.0, 0.3, 10.0]
    lazy = gd.inverse_dynamics(gantry3, chunked(x, 2000), xd, xdd)
    with pytest.raises(ValueError, match=r"^x: sample 5123 .* \(in the block of samples 4000\.\.5999\)$"):
        on_cluster(client, lazy)
    xd[7001, 1] = np.nan
    with dask.config.set(scheduler="threads"):
        with pytest.raises(ValueError, match=r"^xd: sample 7001 is not finite"):
            gd.inverse_dynamics(gantry3, chunked(motion[0], 2000), xd, xdd).compute()
    q = gantry3.inverse_kinematics(smooth_path(gantry3, 5000))
    q[3333] = [50.0, 50.0, 50.0]
    with pytest.raises(ValueError, match=r"^q: sample 3333 = .* \(in the block of samples 3072\.\.4095\)$"):
        on_cluster(client, gd.forward_kinematics(gantry3, chunked(q, 1024)))


BAD_INPUTS = [
    ("x", lambda m, x, v: gd.inverse_dynamics(m, x[:, :2], v, v), r"^x: expected shape \(N, 3\), got \(\d+, 2\)"),
    ("xd", lambda m, x, v: gd.inverse_dynamics(m, x, v[:-1], v), r"^xd: 11999 samples, but x has 12000"),
    ("xdd", lambda m, x, v: gd.inverse_dynamics(m, x, v, v[None]), r"^xdd: expected shape \(N, 3\)"),
    ("dtype", lambda m, x, v: gd.regressor(m, x, v.astype(complex), v), r"^xd: expected real numbers"),
    ("empty", lambda m, x, v: gd.inverse_kinematics(m, x[:0]), r"^x: expected N >= 1"),
    ("unknown N", lambda m, x, v: gd.condition_number(m, x[x[:, 0] > 1.0]), r"^x: unknown number of samples"),
    ("single", lambda m, x, v: gd.inverse_kinematics(m, np.array([1.0, 0.3, 1.0])), r"^x: expected shape \(N, 3\)"),
    ("q", lambda m, x, v: gd.forward_kinematics(m, x[:, :1]), r"^q: expected shape"),
    ("qdd", lambda m, x, v: gd.regressor_joint(m, x, v, v[:, :2]), r"^qdd: expected shape"),
    ("params", lambda m, x, v: gd.inverse_dynamics(m, x, v, v, params={"nope": 1.0}), r"^params: unknown parameter"),
    ("errors", lambda m, x, v: gd.forward_kinematics(m, x, errors="ignore"), r"^errors: expected"),
    ("parameterization", lambda m, x, v: gd.regressor(m, x, v, v, "other"), r"^parameterization: expected"),
    ("machine", lambda m, x, v: gd.condition_number("gantry3", x), r"^machine: expected"),
]


@pytest.mark.parametrize("case", BAD_INPUTS, ids=[c[0] for c in BAD_INPUTS])
def test_bad_inputs_are_refused_before_any_compute(gantry3, motion, case):
    _, build, message = case
    x = chunked(motion[0], 5000)
    with dask.config.set(scheduler=refuse_compute), pytest.raises(ValueError, match=message):
        build(gantry3, x, motion[1])


# -- sweeps -------------------------------------------------------------------------------
def test_sweep_in_case_order_with_shared_values(client):
    assert gd.sweep(math.sqrt, [16.0, 1.0, 9.0], client) == [4.0, 1.0, 3.0]
    for _ in range(3):  # the same shared values again at once: scattered under fresh keys, never lost
        assert gd.sweep(round, [1.234, 5.678], client, shared={"ndigits": 1}) == [1.2, 5.7]
    assert gd.sweep(round, [1.234, 5.678], shared={"ndigits": 1}) == [1.2, 5.7]  # no client: in this process
    assert gd.sweep(math.sqrt, [], client) == []


@pytest.mark.parametrize("where", ["cluster", "local"])
def test_sweep_errors_name_the_case(client, where):
    chosen = client if where == "cluster" else None
    with pytest.raises(ValueError, match=r"^case 1 \(-1\.0\): math domain error"):
        gd.sweep(math.sqrt, [4.0, -1.0, 9.0, -2.0], chosen)
    with pytest.raises(UnicodeDecodeError) as raised:  # not rebuildable from a message: a note instead
        gd.sweep(bytes.decode, [b"ok", b"\xff"], chosen)
    assert raised.value.__notes__ == ["in sweep case 1 (b'\\xff')"]


def in_memory_workspace(machine: gt.GantryMachine, bounds, resolution, edges):
    """The reductions computed directly on the materialized grid (numpy, one call per kernel)."""
    axes = [np.linspace(*bounds[a], r) for a, r in zip(["x", "y", "z", "rx", "rz"], resolution)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, machine.dof)
    _, ok = machine.inverse_kinematics(grid, errors="mask")
    kappa = machine.condition_number(grid)
    finite = np.isfinite(kappa)
    best, worst = int(np.nanargmin(kappa)), int(np.nanargmax(kappa))
    log_kappa = np.log10(kappa[finite])
    return grid, {
        "points": grid.shape[0],
        "reachable": int(ok.sum()),
        "conditioned": int(finite.sum()),
        "condition_min": np.nanmin(kappa),
        "condition_max": np.nanmax(kappa),
        "best_index": best,
        "best_pose": grid[best],
        "worst_index": worst,
        "worst_pose": grid[worst],
        "log10_edges": edges,
        "log10_histogram": np.histogram(log_kappa, bins=edges)[0],
        "below": int((log_kappa < edges[0]).sum()),
        "above": int((log_kappa > edges[-1]).sum()),
    }


def assert_statistics(statistics, expected: dict) -> None:
    for name, value in expected.items():
        got = getattr(statistics, name)
        assert np.array_equal(got, value), (name, got, value)


def test_workspace_sweep_equals_the_in_memory_grid(client, gantry3, monkeypatch):
    resolution = (23, 17, 13)
    edges = np.linspace(0.2, 1.0, 41)  # some of the poses fall above the last edge
    grid, expected = in_memory_workspace(gantry3, WIDE_BOX, resolution, edges)
    assert 0 < expected["reachable"] < expected["points"] and expected["above"] > 0
    swept = gd.workspace_sweep(gantry3, WIDE_BOX, resolution, client, chunk=1000, edges=edges)
    assert_statistics(swept, expected)
    assert_statistics(gd.workspace_statistics(gantry3, grid, edges), expected)
    monkeypatch.setattr(gd, "BATCH", 700)  # in this process: slabs of several kernel calls
    assert_statistics(gd.workspace_sweep(gantry3, WIDE_BOX, resolution, chunk=2222, edges=edges), expected)
    assert swept.reachable_fraction == expected["reachable"] / grid.shape[0]
    assert swept.condition_min <= swept.quantile(0.5) <= swept.condition_max
    assert swept.quantile(1.0) == swept.condition_max and swept.quantile(0.0) == swept.condition_min


def test_workspace_sweep_default_box_and_bad_arguments(client, gantry3):
    swept = gd.workspace_sweep(gantry3, resolution=9, client=client, chunk=200)
    _, expected = in_memory_workspace(gantry3, gantry3.workspace, (9, 9, 9), gd.LOG10_CONDITION_EDGES)
    assert_statistics(swept, expected)
    assert np.array_equal(gd.grid_poses(((0.0, 1.0), (2.0, 3.0)), (2, 3), 2, 5), [[0, 3], [1, 2], [1, 2.5]])
    with pytest.raises(ValueError, match="^bounds: expected"):
        gd.workspace_sweep(gantry3, {"x": (0, 1)}, client=client)
    with pytest.raises(ValueError, match="^bounds: z needs finite lo <= hi"):
        gd.workspace_sweep(gantry3, {**WIDE_BOX, "z": (2.0, 1.0)}, client=client)
    with pytest.raises(ValueError, match="^resolution: expected"):
        gd.workspace_sweep(gantry3, resolution=(3, 3), client=client)
    with pytest.raises(ValueError, match="^chunk: expected"):
        gd.workspace_sweep(gantry3, chunk=0, client=client)
    with pytest.raises(ValueError, match="^edges: expected"):
        gd.workspace_sweep(gantry3, edges=[1.0, 0.5], client=client)


def test_peak_forces_over_parameter_sets(client, gantry3, motion):
    x, xd, xdd = (v[:3000] for v in motion)
    sets = [None, {"mp": 6.0}, 1.2 * gantry3.parameter_vector()]
    peaks = gd.peak_forces(gantry3, x, xd, xdd, sets, client)
    expected = [np.abs(gantry3.inverse_dynamics(x, xd, xdd, params=p)).max(axis=0) for p in sets]
    assert peaks.shape == (3, 3) and np.array_equal(peaks, expected)
    with pytest.raises(ValueError, match=r"^xdd: shape \(2999, 3\) must match"):
        gd.peak_forces(gantry3, x, xd, xdd[1:], sets, client)


def test_importing_the_runtime_does_not_import_dask():
    script = "import sys, gtau_runtime as gt; gt.Gantry3(); assert 'dask' not in sys.modules, 'dask imported'"
    subprocess.run([sys.executable, "-c", script], check=True)
