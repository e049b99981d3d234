"""The numpy backend (``<machine>_numpy.py``): the kernels as numpy array expressions, the forward
kinematics as plain Python; equal to the default (native) path's kernels to rounding (which equal
Numba's: tests/test_native.py), and usable without Numba installed."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import sympy as sp
from helpers import CLASSES, geometry_file, random_motion, random_parameters, workspace_poses

from codegen.emit.backends.numpy import NumPyPrinter
from codegen.graph import Graph
from gtau_runtime import _generated, calibration

TOLERANCE = 1e-12
SENTINEL = 12345.0
"""What the outputs hold before a call: a failed sample's outputs must still hold it after."""
DEFAULT = [("gantry3", "gantry_tau"), ("gantry5", "gantry_tau")]


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)) if a.size else 0.0


@pytest.fixture(scope="module", params=DEFAULT, ids=[f"{m}-{g}" for m, g in DEFAULT])
def pair(request):
    """(machine on the default, native backend, its numpy module) of each machine, default geometry."""
    name, stem = request.param
    machine = CLASSES[name](geometry=geometry_file(stem))
    return machine, _generated.load_numpy_module(machine.folder, machine.machine)


def _inputs(machine, n: int, seed: int) -> dict[str, np.ndarray]:
    """Realistic inputs of every kernel argument name, a few samples unreachable or NaN."""
    rng = np.random.default_rng(seed)
    x, xd, xdd = random_motion(machine, n, seed)
    x[3] = [1.0, 0.3, 3.0, 0.0, 0.0][: machine.dof]  # far above the workspace
    x[7, 2] = -3.0  # far below
    x[11, 0] = math.nan
    xd[17, 1] = math.nan  # passes every check: NOT_FINITE_INPUT where xd is an input
    xdd[19] = 1.5e308  # overflows the dynamics: NOT_FINITE_RESULT
    q, ry, link_x = np.empty_like(x), np.empty((n, 1)), np.empty((n, 6))
    status = np.zeros(n, dtype=np.int32)
    machine._backend.run("actuator_positions", [x, q, ry, link_x], status)
    q[status != 0] = q[0]
    pose = np.column_stack([x, ry]) + 1e-3 * rng.standard_normal((n, machine.dof + 1))
    pose[status != 0] = pose[0]
    pose[13, 1] = 5.0  # far off
    return {
        "x": x,
        "xd": xd,
        "xdd": xdd,
        "qd": xd[::-1].copy(),
        "qdd": xdd[::-1].copy(),
        "tau": 50.0 * rng.standard_normal(x.shape),
        "theta": random_parameters(machine, seed),
        "q": q,
        "pose": pose,
        # the calibration kernel: the six-coordinate pose (X, Y, Z, rX, rY, rZ) and a geometry vector
        "calibration_residuals.pose": np.column_stack([pose[:, :3], 0.01 * rng.standard_normal((n, 3))]),
        "geometry": calibration.parameter_vector(machine)
        + 1e-3 * rng.standard_normal(len(calibration.parameter_names(machine))),
    }


def _call(module, kernel: str, spec: dict, inputs: dict, n: int, serial: bool = False):
    """``kernel``'s batch loop (``_serial`` or ``_batch``) of a generated module over ``inputs``."""
    outputs = [np.full((n, *o["shape"]), SENTINEL) for o in spec["outputs"]]
    status = np.full(n, -7, dtype=np.int32)
    function = getattr(module, f"{kernel}_serial" if serial else f"{kernel}_batch")
    function(*(inputs.get(f"{kernel}.{a['name']}", inputs.get(a["name"])) for a in spec["inputs"]), *outputs, status)
    return outputs, status


def _call_backend(machine, kernel: str, spec: dict, inputs: dict, n: int):
    """``_call`` through a machine's backend (the native module's batch, the C library's)."""
    outputs = [np.full((n, *o["shape"]), SENTINEL) for o in spec["outputs"]]
    status = np.full(n, -7, dtype=np.int32)
    arrays = [np.ascontiguousarray(inputs.get(f"{kernel}.{a['name']}", inputs.get(a["name"]))) for a in spec["inputs"]]
    machine._backend.run(kernel, arrays + outputs, status)
    return outputs, status


def test_every_kernel_equals_native(pair):
    """Every kernel of the manifest over 64 samples, some failing a domain check, one with a
    non-finite input that passes them (xd), one whose results overflow (xdd): the same statuses in
    numpy, Numba and C (the first failed check per sample, else NOT_FINITE_INPUT, else
    NOT_FINITE_RESULT), the outputs of failed samples untouched, the others equal to the native
    module's to 1e-12 of their scale (whose statuses and results are Numba's: tests/test_native.py)."""
    machine, numpy_module = pair
    machine_c = CLASSES[machine.machine](geometry=machine.geometry_file, backend="c")
    n = 64
    inputs = _inputs(machine, n, seed=41)
    flagged = {code: 0 for code in machine.model["not_finite"].values()}
    for kernel, spec in machine.model["kernels"].items():
        expected, expected_status = _call_backend(machine, kernel, spec, inputs, n)
        outputs, status = _call(numpy_module, kernel, spec, inputs, n)
        np.testing.assert_array_equal(status, expected_status, err_msg=f"{kernel}: numpy vs native")
        c_status = _call_backend(machine_c, kernel, spec, inputs, n)[1]
        np.testing.assert_array_equal(c_status, status, err_msg=f"{kernel}: c")
        for code in flagged:
            flagged[code] += int((status == code).sum())
        names = {a["name"] for a in spec["inputs"]}
        if "xd" in names:
            assert status[17] == machine.model["not_finite"]["input"], kernel
        ok = status == 0
        assert ok.sum() >= n - 5, kernel
        if "x" in names:  # the unreachable and NaN poses fail
            assert (~ok).sum() >= 3, kernel
        for o, a, b in zip(spec["outputs"], outputs, expected):
            passed = status == 0
            failed = ~passed & ~np.isin(status, list(flagged))  # a flagged sample keeps its results
            assert (a[failed] == SENTINEL).all(), f"{kernel}.{o['name']}: a failed sample's output was written"
            assert _relative(a[passed], b[passed]) < TOLERANCE, f"{kernel}.{o['name']}: numpy vs native"
    assert all(flagged.values()), flagged  # both statuses occurred


def test_single_sample_kernels(pair):
    machine, numpy_module = pair
    native = machine._backend.module
    index = native.kernels().index("inverse_dynamics")
    n = machine.dof
    x, xd, xdd = (a[0] for a in random_motion(machine, 1, seed=42))
    theta = machine.parameter_vector()
    tau, expected = np.full(n, SENTINEL), np.empty(n)
    assert numpy_module.inverse_dynamics(x, xd, xdd, theta, tau) == 0
    assert native.call(index, x, xd, xdd, theta, expected) == 0
    assert _relative(tau, expected) < TOLERANCE
    far = np.array([1.0, 0.3, 3.0, 0.0, 0.0][:n])
    tau[:] = SENTINEL
    code = numpy_module.inverse_dynamics(far, xd, xdd, theta, tau)
    assert code == native.call(index, far, xd, xdd, theta, expected) != 0
    assert code in numpy_module.STATUS and (tau == SENTINEL).all()
    with pytest.raises(ValueError, match=rf"inverse_dynamics: x must have shape \({n},\)"):
        numpy_module.inverse_dynamics(np.zeros(n + 1), xd, xdd, theta, tau)
    with pytest.raises(ValueError, match=rf"inverse_dynamics_batch: tau must have shape \(N, {n}\)"):
        numpy_module.inverse_dynamics_batch(
            *(np.zeros((4, n)),) * 3, theta, np.zeros((4, n + 1)), np.zeros(4, np.int32)
        )


def _trajectory(machine, n: int, seed: int) -> np.ndarray:
    """A smooth path through random workspace poses (warm starts follow it)."""
    knots = workspace_poses(machine, 6, seed, margin=0.02)
    t = np.linspace(0.0, len(knots) - 1.0, n)
    return np.column_stack([np.interp(t, np.arange(len(knots)), knots[:, j]) for j in range(machine.dof)])


FK_SAMPLES = 1100
"""More than FK_CHUNK (1024): the second chunk and the rejoin pass run (~15 ms a sample, pure
Python)."""


def test_forward_kinematics_and_a_composite_equal_native(pair):
    """Warm-started over more than one chunk: forward kinematics on gantry3, the joint-space
    inverse dynamics on gantry5 (one of them each: pure Python takes ~15 ms a sample), against
    the native module's (the same chunks: ``gtau_fk_batch``)."""
    machine, numpy_module = pair
    n = FK_SAMPLES
    assert n > machine.model["forward_kinematics"]["chunk"] == numpy_module.FK_CHUNK
    x = _trajectory(machine, n, seed=43)
    q = machine.inverse_kinematics(x)
    q[600] += 5.0  # unreachable: fails, the next sample starts cold
    results = []
    rng = np.random.default_rng(44)
    qd, qdd = 0.3 * rng.standard_normal(q.shape), 3.0 * rng.standard_normal(q.shape)
    for module in ("native", numpy_module):
        pose = np.full((n, machine.dof + 1), math.nan)
        status = np.full(n, -7, dtype=np.int32)
        if machine.machine == "gantry3":
            function, inputs = "forward_kinematics", [q]
            outputs = [np.full((n, 6), SENTINEL), np.full((n, 1), SENTINEL), np.full((n, 1), SENTINEL)]
        else:
            function, inputs = "inverse_dynamics_joint", [q, qd, qdd, machine.parameter_vector()]
            outputs = [np.full((n, machine.dof), SENTINEL)]
        if module == "native":
            machine._backend.run_solver(function, [*inputs, pose, *outputs], status, True)
        else:
            getattr(module, f"{function}_batch")(*inputs, pose, *outputs, status, True)
        results.append((pose, status, outputs))
    (pose, status, outputs), (pose_np, status_np, outputs_np) = results
    np.testing.assert_array_equal(status_np, status)
    assert status[600] != 0 and (status == 0).sum() == n - 1
    ok = status == 0
    assert np.isnan(pose_np[~ok]).all()
    assert np.abs(pose_np[ok] - pose[ok]).max() < TOLERANCE  # m, rad
    if machine.machine == "gantry3":  # residuals of ~1e-16 m^2 (rounding: absolute), iterations, ambiguous
        assert np.abs(outputs_np[0][ok] - outputs[0][ok]).max() < TOLERANCE
        np.testing.assert_array_equal(outputs_np[1][ok], outputs[1][ok])
        np.testing.assert_array_equal(outputs_np[2][ok], outputs[2][ok])
    else:
        assert _relative(outputs_np[0][ok], outputs[0][ok]) < TOLERANCE


def test_machine_api_with_the_numpy_backend():
    """The public API on ``backend="numpy"`` (the default geometry, 3-DOF)."""
    import gtau_runtime as gt

    machine, reference = gt.Gantry3(backend="numpy"), gt.Gantry3()
    assert machine.backend_name == "numpy" and "numpy" in repr(machine)
    x, xd, xdd = random_motion(machine, 20, seed=45)
    q = machine.inverse_kinematics(x)
    assert _relative(q, reference.inverse_kinematics(x)) < TOLERANCE
    assert _relative(machine.inverse_dynamics(x, xd, xdd), reference.inverse_dynamics(x, xd, xdd)) < TOLERANCE
    assert _relative(machine.mass_matrix(x[0]), reference.mass_matrix(x[0])) < TOLERANCE
    assert np.abs(machine.forward_kinematics(q[:3]) - x[:3]).max() < 1e-9
    with pytest.raises(ValueError, match="cannot be handled"):
        machine.inverse_kinematics([1.0, 0.3, 3.0])


def test_the_numpy_backend_runs_without_numba():
    """In a process where ``import numba`` fails: the runtime, the numpy kernels of both machines
    (inverse kinematics, dynamics, forward kinematics) and the default native path run; only
    ``backend="numba"`` is an ImportError naming numba."""
    code = textwrap.dedent(
        """
        import sys
        import time

        class NoNumba:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("numba", "llvmlite"):
                    raise ImportError(f"{name} is blocked")
                return None

        sys.meta_path.insert(0, NoNumba())
        import numpy as np
        import gtau_runtime as gt

        for cls in (gt.Gantry3, gt.Gantry5):
            start = time.perf_counter()
            m = cls(backend="numpy")
            loaded = time.perf_counter() - start
            axes = ["x", "y", "z", "rx", "rz"][: m.dof]
            x = np.array([0.5 * (m.workspace[a][0] + m.workspace[a][1]) for a in axes])
            q = m.inverse_kinematics(x)
            m.inverse_dynamics(x, 0 * x, 0 * x)
            assert np.abs(m.forward_kinematics(q) - x).max() < 1e-9
            print(cls.__name__, f"{loaded:.3f}")
        native, plain = gt.Gantry3(), gt.Gantry3(backend="numpy")  # the default, native path needs no numba
        assert np.abs(native.inverse_kinematics(x[:3]) - plain.inverse_kinematics(x[:3])).max() < 1e-12
        try:
            gt.Gantry3(backend="numba")
        except ImportError as err:
            assert "numba" in str(err)
        else:
            raise AssertionError("the Numba backend loaded without numba")
        assert not any(name.split(".")[0] in ("numba", "llvmlite") for name in sys.modules)
        print("ok")
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "ok"


@pytest.mark.parametrize(
    ("expr", "expected"),
    [
        ("x**2 + y/3", "(x*x) + 0.3333333333333333*y"),
        ("sqrt(x)*y**(-2)", "np.sqrt(x)/(y*y)"),
        ("1/sqrt(x + 1)", "(1.0/np.sqrt(x + 1.0))"),
        ("sin(x) - cos(y)/2", "np.sin(x) - 0.5*np.cos(y)"),
        ("atan2(x, y) + atan(y)", "np.arctan(y) + np.arctan2(x, y)"),
    ],
)
def test_numpy_printer_golden(expr, expected):
    """The numpy printer: the Numba printer's math with numpy ufuncs, so it vectorizes."""
    x, y = sp.symbols("x y", real=True)
    printed = NumPyPrinter().doprint(sp.sympify(expr, locals={"x": x, "y": y}))
    assert printed == expected
    values = {"x": np.array([0.3, 0.7]), "y": np.array([1.1, 2.0])}
    result = eval(printed, {"np": np, **values})
    reference = sp.lambdify((x, y), sp.sympify(expr, locals={"x": x, "y": y}), "numpy")(values["x"], values["y"])
    np.testing.assert_allclose(result, reference, rtol=1e-15)


def test_numpy_printer_guards_are_elementwise():
    """Guard tests as boolean arrays (``|``, not ``or``), false for NaN."""
    graph = Graph()
    z = graph.leaf("z")
    node = graph.define("g_nonzero", sp.sin(z) + 1, guard=("nonzero", "nonzero"))
    test = NumPyPrinter().guard_test(graph.nodes[node].guard)
    assert test == "(g_nonzero > 0.0) | (g_nonzero < 0.0)"
    values = np.array([1.0, 0.0, -2.0, math.nan])
    np.testing.assert_array_equal(eval(test, {"g_nonzero": values}), [True, False, True, False])
