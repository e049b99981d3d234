"""The single-sample path and the serial/parallel switch (correctness only: speed is in
``make bench``): results those of the batches (bit for bit, or to 1e-14 where a vector loop
contracts differently), the same errors, no new Numba
compilations for unusual inputs, and Numba's thread pool never started for one sample."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from helpers import ROOT, random_motion, random_parameters, workspace_poses

import gtau_runtime as gt
from gtau_runtime import _serial
from gtau_runtime._backends import PARALLEL_MIN_SAMPLES
from gtau_runtime.machine import MASS_MATRIX_CONDITION_LIMIT

N_LARGE = 4 * PARALLEL_MIN_SAMPLES  # a batch on the thread pool


@pytest.fixture(scope="module")
def numba_gantry3() -> gt.Gantry3:
    """The Numba backend's single-sample path and loop switch (the default, native path's are in
    tests/test_native.py)."""
    return gt.Gantry3(backend="numba")


@pytest.fixture(scope="module", params=[gt.Gantry3, gt.Gantry5], ids=["gantry3", "gantry5"])
def numba_machine(request) -> gt.GantryMachine:
    """Each machine on the default geometry, Numba backend: its serial and parallel loops are the
    templates' (the same on every geometry; its kernels on every geometry are tests/test_native.py's)."""
    return request.param(backend="numba")


def _motion(machine, n, seed):
    x, xd, xdd = random_motion(machine, n, seed)
    tau = machine.inverse_dynamics(x, xd, xdd)
    return x, xd, xdd, tau


def _same(single: np.ndarray, batch: np.ndarray) -> bool:
    """A single-sample kernel's result against the batch's: bit for bit where LLVM kept the
    operation order, else to 1e-14 of the result's size (the batch kernels are vectorized, and a
    vector loop may contract a multiply and an add into an FMA where the scalar kernel does not:
    issue 18 allows exactly this)."""
    single, batch = np.asarray(single), np.asarray(batch)
    scale = max(float(np.abs(batch).max()), 1e-300)
    return single.shape == batch.shape and bool(np.all(np.abs(single - batch) <= 1e-14 * scale))


def test_single_samples_equal_the_batch(machine):
    x, xd, xdd, tau = _motion(machine, N_LARGE, seed=1)
    batch = {
        "id": machine.inverse_dynamics(x, xd, xdd),
        "ik": machine.inverse_kinematics(x, full=True),
        "mass": machine.mass_matrix(x),
        "fd": machine.forward_dynamics(x, xd, tau),
    }
    small = machine.inverse_dynamics(x[:3], xd[:3], xdd[:3])  # a serial batch
    assert np.array_equal(small, batch["id"][:3])
    for i in range(0, N_LARGE, 7):
        assert _same(machine.inverse_dynamics(x[i], xd[i], xdd[i]), batch["id"][i])
        ik = machine.inverse_kinematics(x[i], full=True)
        assert _same(ik.q, batch["ik"].q[i]) and _same(ik.rY, batch["ik"].rY[i])
        assert _same(ik.phi, batch["ik"].phi[i]) and _same(ik.theta, batch["ik"].theta[i])
        assert _same(machine.inverse_kinematics(x[i]), batch["ik"].q[i])
        assert _same(machine.mass_matrix(x[i]), batch["mass"][i])
        assert _same(machine.forward_dynamics(x[i], xd[i], tau[i]), batch["fd"][i])


@pytest.mark.parametrize(
    "kernel", ["inverse_dynamics", "ik", "jacobians", "mass_matrix", "forward_dynamics", "actuator_dynamics"]
)
def test_serial_and_parallel_loops_give_the_same_bits(numba_machine, kernel):
    machine = numba_machine
    x, xd, xdd, tau = _motion(machine, N_LARGE + 3, seed=2)
    given = {"x": x, "xd": xd, "xdd": xdd, "tau": tau, "theta": machine.parameter_vector()}
    spec = machine.model["kernels"][kernel]
    inputs = [given[a["name"]] for a in spec["inputs"]]
    results = []
    for variant in ("serial", "batch"):
        outputs = [np.full((x.shape[0], *o["shape"]), -1.0) for o in spec["outputs"]]
        status = np.full(x.shape[0], -1, dtype=np.int32)
        getattr(machine.numba_kernels, f"{kernel}_{variant}")(*inputs, *outputs, status)
        results.append((status, outputs))
    (status_s, out_s), (status_p, out_p) = results
    assert np.array_equal(status_s, status_p) and (status_s == 0).all()
    for a, b in zip(out_s, out_p):
        assert np.array_equal(a, b)


def test_the_threshold_picks_the_loop(numba_gantry3, monkeypatch):
    gantry3 = numba_gantry3
    backend = gantry3._backend
    module = backend.module
    assert backend.batch_function("inverse_dynamics", 1) is module.inverse_dynamics_serial
    assert backend.batch_function("inverse_dynamics", PARALLEL_MIN_SAMPLES - 1) is module.inverse_dynamics_serial
    assert backend.batch_function("inverse_dynamics", PARALLEL_MIN_SAMPLES) is module.inverse_dynamics_batch

    def refuse(*args):
        raise AssertionError("the thread pool's loop was called")

    x, xd, xdd = random_motion(gantry3, PARALLEL_MIN_SAMPLES, seed=3)
    expected = gantry3.inverse_dynamics(x, xd, xdd)
    monkeypatch.setattr(module, "inverse_dynamics_batch", refuse)
    small = gantry3.inverse_dynamics(x[:-1], xd[:-1], xdd[:-1])
    assert np.array_equal(small, expected[:-1])
    assert np.array_equal(gantry3.inverse_dynamics(list(x[0]), xd[0], xdd[0]), expected[0])  # general path, N = 1
    with pytest.raises(AssertionError, match="thread pool"):
        gantry3.inverse_dynamics(x, xd, xdd)


def test_single_sample_takes_the_compiled_path(machine, monkeypatch):
    """With the common input (float64 ndarrays) no batch runs at all."""
    x, xd, xdd, tau = _motion(machine, 1, seed=5)
    expected = (
        machine.inverse_dynamics(x, xd, xdd)[0],
        machine.inverse_kinematics(x)[0],
        machine.mass_matrix(x)[0],
        machine.forward_dynamics(x, xd, tau)[0],
    )

    def refuse(*args):
        raise AssertionError("the general path ran")

    monkeypatch.setattr(machine._backend, "run", refuse)
    got = (
        machine.inverse_dynamics(x[0], xd[0], xdd[0]),
        machine.inverse_kinematics(x[0]),
        machine.mass_matrix(x[0]),
        machine.forward_dynamics(x[0], xd[0], tau[0]),
    )
    for a, b in zip(got, expected):
        assert _same(a, b) and a.dtype == np.float64
    with pytest.raises(AssertionError, match="general path"):  # params given: the general path
        machine.inverse_dynamics(x[0], xd[0], xdd[0], params=machine.params)


def test_a_batch_never_reaches_the_compiled_single_sample_checks(numba_gantry3, monkeypatch):
    """A batch is refused by the Numba fast path before its compiled checks: their refusal (the
    ``TypeError`` of a fixed signature) takes Numba some 70 us to build, more than a small batch."""
    machine = numba_gantry3
    x, xd, xdd, tau = _motion(machine, 4, seed=5)
    expected = (
        machine.inverse_dynamics(x, xd, xdd),
        machine.inverse_kinematics(x),
        machine.mass_matrix(x),
        machine.forward_dynamics(x, xd, tau),
    )
    called = []
    for name in ("finite1", "finite3", "finite4", "finite_matrix"):
        monkeypatch.setattr(_serial, name, lambda *a, name=name: called.append(name) or False)
    got = (
        machine.inverse_dynamics(x, xd, xdd),
        machine.inverse_kinematics(x),
        machine.mass_matrix(x),
        machine.forward_dynamics(x, xd, tau),
    )
    assert called == []
    for a, b in zip(got, expected):
        assert np.array_equal(a, b)
    machine.inverse_dynamics(x[0], xd[0], xdd[0])  # one sample still takes them
    assert called == ["finite3"]


def test_other_inputs_give_the_same_results_without_new_compilations(numba_gantry3):
    gantry3 = numba_gantry3
    x, xd, xdd, tau = _motion(gantry3, 1, seed=6)
    x, xd, xdd, tau = x[0], xd[0], xdd[0], tau[0]
    # the common input first: what it compiles (in a process that has not called these kernels
    # yet) is the signature every other input must reuse
    expected = gantry3.inverse_dynamics(x, xd, xdd)
    mass, q, xdd_fd = gantry3.mass_matrix(x), gantry3.inverse_kinematics(x), gantry3.forward_dynamics(x, xd, tau)
    kernels = gantry3.numba_kernels
    before = {name: len(getattr(kernels, name).signatures) for name in ("inverse_dynamics", "ik", "mass_matrix")}
    assert all(before.values())
    read_only = x.copy()
    read_only.flags.writeable = False
    strided = np.repeat(x, 2)[::2]
    for value in (list(x), read_only, strided, x.astype(np.longdouble), np.ma.MaskedArray(x)):
        assert np.array_equal(gantry3.inverse_dynamics(value, xd, xdd), expected)
        assert np.array_equal(gantry3.mass_matrix(value), mass)
        assert np.array_equal(gantry3.inverse_kinematics(value), q)
        assert np.array_equal(gantry3.forward_dynamics(value, xd, tau), xdd_fd)
    assert np.array_equal(gantry3.inverse_kinematics(np.array([1, 0, 1])), gantry3.inverse_kinematics([1.0, 0.0, 1.0]))
    after = {name: len(getattr(kernels, name).signatures) for name in before}
    assert after == before


def _message(call) -> str:
    with pytest.raises(ValueError) as error:
        call()
    return str(error.value)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_bad_single_samples_give_the_batch_messages(machine, bad):
    x, xd, xdd, tau = (v[0] for v in _motion(machine, 1, seed=7))
    for name in ("x", "xd", "xdd"):
        motion = {"x": x.copy(), "xd": xd.copy(), "xdd": xdd.copy()}
        motion[name][1] = bad
        message = _message(lambda m=motion: machine.inverse_dynamics(m["x"], m["xd"], m["xdd"]))
        assert message.startswith(f"{name}: sample 0 is not finite: ")
        assert message == _message(lambda m=motion: machine.inverse_dynamics(*(list(m[k]) for k in m)))
    bad_x = x.copy()
    bad_x[0] = bad
    assert _message(lambda: machine.inverse_kinematics(bad_x)).startswith("x: sample 0 is not finite")
    assert _message(lambda: machine.mass_matrix(bad_x)).startswith("x: sample 0 is not finite")
    bad_tau = tau.copy()
    bad_tau[-1] = bad
    assert _message(lambda: machine.forward_dynamics(x, xd, bad_tau)).startswith("tau: sample 0 is not finite")


def test_bad_shapes_and_types_of_one_sample(gantry3):
    x = np.array([1.0, 0.3, 1.0])
    assert _message(lambda: gantry3.inverse_dynamics(np.ones(4), x, x)) == (
        "x: expected shape (3,) or (N, 3) with N >= 1, got (4,)"
    )
    assert _message(lambda: gantry3.forward_dynamics(x, x, np.ones(2))) == (
        "tau: expected shape (3,) or (N, 3) with N >= 1, got (2,)"
    )
    assert _message(lambda: gantry3.forward_dynamics(x, x, np.ones((1, 3)))).startswith("xd, tau: shapes")
    assert _message(lambda: gantry3.inverse_kinematics(x.astype(complex))) == (
        "x: expected real numbers, got dtype complex128"
    )
    masked = np.ma.MaskedArray(x, mask=[False, True, False])
    assert _message(lambda: gantry3.mass_matrix(masked)) == "x: entry (1,) is masked (missing)"
    assert _message(lambda: gantry3.inverse_kinematics(x, errors="maybe")).startswith("errors: expected")
    assert _message(lambda: gantry3.inverse_kinematics(x, full=1)).startswith("full: expected True or False")
    assert _message(lambda: gantry3.mass_matrix(x, space="joint")).startswith("space: expected")
    assert _message(lambda: gantry3.inverse_dynamics(x, x, x, parameterization="nope")).startswith(
        "parameterization: expected"
    )
    q, ok = gantry3.inverse_kinematics(x, errors="mask")
    assert ok and np.array_equal(q, gantry3.inverse_kinematics(x))


def test_unreachable_and_non_finite_outputs_of_one_sample(machine):
    pose = np.array([1.0, 3.0, 1.0] + [0.0] * (machine.dof - 3))  # far beside the tracks
    zero = np.zeros(machine.dof)
    for call in (
        lambda: machine.inverse_kinematics(pose),
        lambda: machine.inverse_dynamics(pose, zero, zero),
        lambda: machine.mass_matrix(pose),
        lambda: machine.forward_dynamics(pose, zero, zero),
    ):
        message = _message(call)
        assert message.startswith("x: sample 0 ") and "cannot be handled: " in message
    x, xd, xdd = (v[0] for v in random_motion(machine, 1, seed=8))
    xd = xd.copy()
    xd[:] = 1e200
    assert _message(lambda: machine.inverse_dynamics(x, xd, xdd)) == (
        "x: sample 0: non-finite tau (a numerically singular pose or overflow)"
    )


def test_the_conditioning_refusal_stays_the_general_paths(gantry3):
    """The compiled check only accepts clearly well-conditioned M; anything else goes to numpy."""
    x, xd, xdd, tau = (v[0] for v in _motion(gantry3, 1, seed=9))
    theta = gantry3.parameter_vector()
    theta[:] = 0.0  # no inertia at all: M = 0
    fast = _serial.SingleSample(gantry3.numba_kernels, gantry3.dof, theta)
    assert fast.forward_dynamics(x, xd, tau) is None
    message = _message(lambda: gantry3.forward_dynamics(x, xd, tau, params=theta))
    assert "cannot be handled" in message
    assert (
        _serial.SingleSample(gantry3.numba_kernels, 3, gantry3.parameter_vector()).forward_dynamics(x, xd, tau)
        is not None
    )


def test_condition_bound_against_numpy():
    rng = np.random.default_rng(10)
    for n in (3, 5):
        for _ in range(300):
            a = rng.standard_normal((n, n))
            matrix = np.ascontiguousarray(a @ a.T + 10 ** rng.uniform(-13, 1) * np.eye(n))
            eigenvalues = np.abs(np.linalg.eigvalsh(matrix))
            condition = eigenvalues.max() / eigenvalues.min()
            bound = _serial.condition_bound(matrix)
            assert condition * (1 - 1e-6) <= bound <= n**1.5 * condition * (1 + 1e-6)
    assert _serial.condition_bound(-np.eye(3)) == np.inf  # not positive definite: numpy decides
    assert np.isnan(_serial.condition_bound(np.full((3, 3), np.nan)))
    assert _serial.CONDITION_SHORTCUT * 5**1.5 < MASS_MATRIX_CONDITION_LIMIT * 1.2


def test_results_are_fresh_arrays(gantry3):
    x = np.array([1.0, 0.3, 1.0])
    first, second = gantry3.mass_matrix(x), gantry3.mass_matrix(x)
    assert not np.shares_memory(first, second)
    first[:] = 0.0
    assert np.array_equal(second, gantry3.mass_matrix(x))
    assert np.array_equal(gantry3.parameter_vector(), np.array(list(gantry3.params.values())))


def test_c_backend_single_sample(gantry3, gantry3_c):
    x, xd, xdd, tau = (v[0] for v in _motion(gantry3, 1, seed=11))
    assert gantry3_c._single is None
    np.testing.assert_allclose(gantry3_c.inverse_dynamics(x, xd, xdd), gantry3.inverse_dynamics(x, xd, xdd), rtol=1e-12)
    np.testing.assert_allclose(gantry3_c.forward_dynamics(x, xd, tau), gantry3.forward_dynamics(x, xd, tau), rtol=1e-9)


def test_params_on_the_general_path_still_apply(gantry3):
    x, xd, xdd = (v[0] for v in random_motion(gantry3, 1, seed=12))
    theta = random_parameters(gantry3, seed=12)
    expected = gantry3.inverse_dynamics(x[None], xd[None], xdd[None], params=theta)[0]
    assert np.array_equal(gantry3.inverse_dynamics(x, xd, xdd, params=theta), expected)
    assert not np.array_equal(gantry3.inverse_dynamics(x, xd, xdd), expected)


@pytest.mark.parametrize("warm", [True, False])
def test_forward_kinematics_serial_equals_the_batch_bit_for_bit(numba_machine, warm):
    """The serial solver loop runs the batch's chunks and rejoin pass in the calling thread: the
    same poses, residuals, iterations and flags, warm or cold, over more than one chunk."""
    machine = numba_machine
    module = machine.numba_kernels
    x = workspace_poses(machine, module.FK_CHUNK + 40, seed=21)
    q = machine.inverse_kinematics(x)
    results = []
    for loop in (module.forward_kinematics_serial, module.forward_kinematics_batch):
        n = q.shape[0]
        out = [np.full((n, machine.dof + 1), np.nan), np.empty((n, 6)), np.empty((n, 1)), np.empty((n, 1))]
        status = np.zeros(n, dtype=np.int32)
        loop(q, *out, status, warm)
        results.append([*out, status])
    for serial, batch in zip(*results):
        assert np.array_equal(serial, batch, equal_nan=True)


def test_one_sample_never_starts_the_thread_pool():
    """In a fresh interpreter: single samples (fast and general path) and small batches of every
    checked call leave Numba's threading layer unlaunched."""
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(ROOT / "src")!r})
        import numpy as np
        import numba.np.ufunc.parallel as parallel
        import gtau_runtime as gt
        from gtau_runtime.simulate import simulate
        for m in (gt.Gantry3(), gt.Gantry5()):
            x = np.array([1.0, 0.3, 1.0] + [0.05] * (m.dof - 3))
            z = np.zeros(m.dof)
            tau = m.inverse_dynamics(x, z, z)
            m.inverse_kinematics(x); m.mass_matrix(x); m.forward_dynamics(x, z, tau)
            m.inverse_dynamics(list(x), z, z); m.jacobians(x); m.gravity(np.tile(x, (5, 1)))
            m.inverse_kinematics(np.tile(x, (3, 1)), full=True)
            q = m.inverse_kinematics(x)
            m.forward_kinematics(q); m.forward_kinematics(np.tile(q, (3, 1)), warm_start=False)
            zz = np.zeros((2, m.dof))
            m.inverse_dynamics_joint(q, z, z); m.regressor_joint(np.tile(q, (2, 1)), zz, zz)
            simulate(m, lambda t, x, xd: tau, x, z, 0.005, 1e-3)
        assert not parallel._is_initialized, "the thread pool was started"
        print("ok")
        """
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().endswith("ok")


def test_simulate_with_any_controller_output_gives_the_same_run(gantry3):
    from gtau_runtime.simulate import simulate

    x0 = np.array([1.0, 0.3, 1.0])
    hold = gt.Gantry3().gravity(x0, space="actuator")
    runs = [
        simulate(gantry3, controller, x0, np.zeros(3), 0.02, 1e-3)
        for controller in (lambda t, x, xd: hold, lambda t, x, xd: list(hold), lambda t, x, xd: hold.astype(">f8"))
    ]
    for run in runs[1:]:
        assert np.array_equal(run.x, runs[0].x) and np.array_equal(run.tau, runs[0].tau)
    with pytest.raises(ValueError, match=r"^controller: at t = 0 s returned"):
        simulate(gantry3, lambda t, x, xd: hold[:2], x0, np.zeros(3), 0.02, 1e-3)
    with pytest.raises(ValueError, match=r"^controller: at t = 0 s returned complex forces"):
        simulate(gantry3, lambda t, x, xd: hold + 0j, x0, np.zeros(3), 0.02, 1e-3)
