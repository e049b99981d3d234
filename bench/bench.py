"""`make bench`: the speed figures of the 3-DOF kernels, against their targets.

Figures are medians over several runs on a shared, noisy machine; baselines run in the same
process and are quoted as ratios. Targets are checked here, never in the tests.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gtau_runtime as gt  # noqa: E402
from gtau_runtime import _generated  # noqa: E402

RESULTS: list[tuple[str, str, str]] = []


def report(name: str, value: str, verdict: str = "") -> None:
    RESULTS.append((name, value, verdict))
    print(f"  {name:<58s} {value:>22s}  {verdict}", flush=True)


def target(value: float, limit: float) -> str:
    return f"target <= {limit:g}: {'met' if value <= limit else f'MISSED by {value / limit - 1:.0%}'}"


def median_time(function, runs: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times


def goal(value: float, minimum: float) -> str:
    return f"goal >= {minimum:g}x: {'met' if value >= minimum else 'MISSED'}"


def workspace_motion(machine, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(*machine.workspace[a], n) for a in machine.axes])
    return x, 0.5 * rng.standard_normal(x.shape), 5.0 * rng.standard_normal(x.shape)


def bench_generate() -> None:
    print("make generate (both machines, default geometry, fresh interpreter, into a temporary folder):")
    with tempfile.TemporaryDirectory() as out:
        command = [sys.executable, "-m", "codegen", "generate", "--out", out]
        seconds, _ = median_time(lambda: subprocess.run(command, cwd=ROOT, check=True, capture_output=True), 3)
    report("generate gantry3 + gantry5: median of 3", f"{seconds:.1f} s", target(seconds, 60.0))


def bench_import() -> None:
    print("importing the runtime, warm Numba cache (fresh interpreter each run):")
    script = (
        "import numpy as np, gtau_runtime as gt; m = gt.Gantry3(); "
        "m.inverse_dynamics(np.array([1.0, 0.3, 1.0]), np.zeros(3), np.zeros(3))"
    )
    subprocess.run([sys.executable, "-c", script], check=True)  # warm the cache
    seconds, _ = median_time(
        lambda: subprocess.run([sys.executable, "-c", "import gtau_runtime as gt; gt.Gantry3()"], check=True), 5
    )
    report("import gtau_runtime + Gantry3(): median of 5", f"{seconds:.2f} s", target(seconds, 2.0))
    seconds, _ = median_time(lambda: subprocess.run([sys.executable, "-c", script], check=True), 5)
    report("... + first inverse_dynamics call (cache load): median of 5", f"{seconds:.2f} s", target(seconds, 2.0))


COMPILE_SCRIPT = """
import json, sys, time
import numpy as np
import gtau_runtime as gt
machine = getattr(gt, sys.argv[1])()
rng = np.random.default_rng(0)
x = np.column_stack([rng.uniform(*machine.workspace[a], 100) for a in machine.axes])
xd, xdd = 0.5 * rng.standard_normal(x.shape), 5.0 * rng.standard_normal(x.shape)
seconds = {}
for name, call in (
    ("inverse_dynamics", lambda: machine.inverse_dynamics(x, xd, xdd)),
    ("regressor", lambda: machine.regressor(x, xd, xdd)),
    ("mass_matrix", lambda: machine.mass_matrix(x)),
):
    start = time.perf_counter()
    call()
    seconds[name] = time.perf_counter() - start
print(json.dumps(seconds))
"""


def bench_compile(runs: int = 3) -> None:
    """The first batch call of the inverse dynamics, regressor and mass matrix on a cold Numba
    cache (a fresh interpreter and an empty ``NUMBA_CACHE_DIR`` each run): the compile a user
    waits for once per kernel, before the cache holds it. No target: a kept figure."""
    print(f"first batch call on a cold Numba cache (100 samples, fresh interpreter, median of {runs}):")
    for machine in ("Gantry3", "Gantry5"):
        results = []
        for _ in range(runs):
            with tempfile.TemporaryDirectory() as cache:
                done = subprocess.run(
                    [sys.executable, "-c", COMPILE_SCRIPT, machine],
                    env={**os.environ, "NUMBA_CACHE_DIR": cache},
                    check=True,
                    capture_output=True,
                    text=True,
                )
            results.append(json.loads(done.stdout))
        for name in results[0]:
            seconds = statistics.median(r[name] for r in results)
            report(f"{machine}().{name}: first call, compile included", f"{seconds:.1f} s")


STARTUP_CALLS = {
    "inverse_kinematics": "m.inverse_kinematics(x)",
    "forward_kinematics": "m.forward_kinematics(m.inverse_kinematics(x))",
    "inverse_dynamics": "m.inverse_dynamics(x, xd, xdd)",
    "forward_dynamics": "m.forward_dynamics(x, xd, xdd)",
    "mass_matrix": "m.mass_matrix(x)",
    "regressor": "m.regressor(x, xd, xdd)",
    "calibration residuals": (
        "from gtau_runtime import calibration as c; q = m.inverse_kinematics(x); "
        "c.constraints(m, q, np.zeros((len(x), 6)) + [1.0, 0.3, 1.0, 0.0, -0.5, 0.0], c.parameter_vector(m))"
    ),
}
"""The public methods whose first call ``bench_startup`` times, each on 100 workspace samples."""
STARTUP_SCRIPT = """
import json, sys, time
start = time.perf_counter()
import numpy as np
import gtau_runtime as gt
m = getattr(gt, sys.argv[1])()
rng = np.random.default_rng(0)
x = np.column_stack([rng.uniform(*m.workspace[a], 100) for a in m.axes])
xd, xdd = 0.1 * rng.standard_normal(x.shape), rng.standard_normal(x.shape)
if sys.argv[2] == "one sample":
    m.inverse_dynamics(x[0], xd[0], xdd[0])
else:
    exec(sys.argv[2])
seconds = time.perf_counter() - start
print(json.dumps({"seconds": seconds, "backend": m.backend_name, "numba": "numba" in sys.modules,
                  "module": getattr(getattr(m._backend, "module", None), "__file__", "")}))
"""


def startup_environment(root: Path) -> tuple[str, dict]:
    """(python, environment) of a fresh install of the wheel built from this checkout, in
    ``root`` (a venv whose other packages are this checkout's .venv's, by a .pth line, so that
    nothing is downloaded), with empty caches: no Numba cache, no gtau build folder."""
    wheels = root / "wheel"
    environment = {**os.environ, "CC": os.environ.get("CC") or shutil.which("clang") or "cc"}
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(ROOT)],
        check=True,
        env=environment,
        capture_output=True,
    )
    report("build the wheel (its native modules compiled)", f"{time.perf_counter() - start:.0f} s")
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = str(venv / "bin" / "python")
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    ours = subprocess.run(
        [sys.executable, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    (Path(site) / "dependencies.pth").write_text(ours + "\n")  # numpy, numba, scipy; not the editable gtau
    (wheel,) = wheels.glob("gtau-*.whl")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "-q", str(wheel)],
        check=True,
        capture_output=True,
    )
    caches = {
        "NUMBA_CACHE_DIR": str(root / "numba-cache"),
        "XDG_CACHE_HOME": str(root / "cache"),
        "GTAU_BUILD": str(root / "gtau-build"),
    }
    return python, {key: value for key, value in os.environ.items() if key != "PYTHONPATH"} | caches


def bench_startup(runs: int = 3) -> None:
    """Issue 38's first calls: a wheel installed into a fresh venv, then a fresh process with
    empty caches per call (the first call of each public method, import included), and the warm
    import plus the first one-sample call; then the edit loop's generation times."""
    print(f"startup: a wheel installed, a fresh process each run, empty caches (median of {runs}):")
    with tempfile.TemporaryDirectory() as folder:
        python, environment = startup_environment(Path(folder))
        for machine in ("Gantry3", "Gantry5"):
            for name, call in STARTUP_CALLS.items():
                results = []
                for run in range(runs):
                    caches = {
                        key: f"{value}-{machine}-{name}-{run}"
                        for key, value in environment.items()
                        if key in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "GTAU_BUILD")
                    }
                    done = subprocess.run(
                        [python, "-c", STARTUP_SCRIPT, machine, call],
                        env=environment | caches,
                        check=True,
                        capture_output=True,
                        text=True,
                        cwd=folder,
                    )
                    results.append(json.loads(done.stdout))
                seconds = statistics.median(r["seconds"] for r in results)
                how = f"{results[0]['backend']}{', numba imported' if results[0]['numba'] else ''}"
                report(
                    f"{machine}().{name}: first call, empty caches ({how})", f"{seconds:.2f} s", target(seconds, 3.0)
                )
            results = [
                json.loads(
                    subprocess.run(
                        [python, "-c", STARTUP_SCRIPT, machine, "one sample"],
                        env=environment,
                        check=True,
                        capture_output=True,
                        text=True,
                        cwd=folder,
                    ).stdout
                )
                for _ in range(max(runs, 5))
            ]
            seconds = statistics.median(r["seconds"] for r in results)
            report(f"{machine}: import + first one-sample call, warm", f"{seconds:.3f} s", target(seconds, 0.3))
    bench_edit_loop()


def bench_edit_loop(runs: int = 3) -> None:
    """``gtau generate`` after an edit (a fresh folder, nothing reused but what the geometry's
    unchanged stages allow), the 3-DOF machine alone and both, native modules built; and
    ``make generate`` of an unchanged geometry (its folder up to date)."""
    gtau = str(Path(sys.executable).with_name("gtau"))
    print(f"the edit loop (median of {runs}; the native modules built, into an empty build folder each run):")
    for what, extra in (("gtau generate --machine gantry3", ["--machine", "gantry3"]), ("gtau generate, both", [])):
        times = []
        for _ in range(runs):
            with tempfile.TemporaryDirectory() as folder:
                geometry = Path(folder) / "mine.toml"
                geometry.write_text((ROOT / "geometry" / "gantry_tau.toml").read_text().replace("1.09", "1.10", 1))
                start = time.perf_counter()
                subprocess.run(
                    [gtau, "generate", "--geometry", str(geometry), *extra],
                    check=True,
                    capture_output=True,
                    env={**os.environ, "GTAU_BUILD": str(Path(folder) / "build")},
                )
                times.append(time.perf_counter() - start)
        seconds = statistics.median(times)
        report(f"{what} after an edit", f"{seconds:.1f} s", target(seconds, 10.0 if extra else 30.0))
    times = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            subprocess.run(
                ["make", "generate"],
                cwd=ROOT,
                check=True,
                capture_output=True,
                env={**os.environ, "GTAU_BUILD": str(Path(folder) / "build")},
            )
            times.append(time.perf_counter() - start)
    seconds = statistics.median(times)
    report(
        "make generate, an unchanged geometry (fresh clone: native built)", f"{seconds:.1f} s", target(seconds, 30.0)
    )


def bench_numba(machine, n: int, limit: float) -> float:
    print(f"{machine.machine}: Numba batch inverse dynamics, N = {n:.0e} samples in the nominal workspace:")
    x, xd, xdd = workspace_motion(machine, n)
    theta = machine.parameter_vector()
    tau = np.empty_like(x)
    status = np.zeros(n, dtype=np.int32)
    kernel = machine.numba_kernels.inverse_dynamics_batch
    kernel(x[:8], xd[:8], xdd[:8], theta, tau[:8], status[:8])
    per_sample = {}
    for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
        numba.set_num_threads(threads)
        seconds, times = median_time(lambda: kernel(x, xd, xdd, theta, tau, status), 7)
        per_sample[threads] = seconds / n * 1e9
        spread = f"[{min(times) / n * 1e9:.0f}..{max(times) / n * 1e9:.0f}]"
        verdict = target(per_sample[threads], limit) if threads == 1 else ""
        report(f"{threads} thread(s): ns per sample, median of 7 {spread}", f"{per_sample[threads]:.1f} ns", verdict)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    assert (status == 0).all()
    if len(per_sample) > 1:
        threads = max(per_sample)
        speedup = per_sample[1] / per_sample[threads]
        report(
            f"scaling 1 -> {threads} threads (ideal {threads}.0x)",
            f"{speedup:.2f}x",
            f"efficiency {speedup / threads:.0%}",
        )
    seconds, _ = median_time(lambda: machine.inverse_dynamics(x, xd, xdd), 5)
    report(f"{type(machine).__name__}().inverse_dynamics, same batch, all threads", f"{seconds / n * 1e9:.1f} ns", "")
    return per_sample[1]


def bench_lambdify(machine, numba_ns: float, n: int) -> None:
    print(f"{machine.machine}: baseline sympy.lambdify of the same staged expressions over numpy arrays (N = {n:.0e}):")
    from codegen.geometry import load_geometry
    from codegen.machines import MACHINES
    from codegen.reference import lambdify_kernel

    derived = MACHINES[machine.machine](load_geometry(ROOT / "geometry" / "gantry_tau.toml"))
    reference = lambdify_kernel(derived, "inverse_dynamics")
    x, xd, xdd = workspace_motion(machine, n, seed=1)
    theta = machine.parameter_vector()
    seconds, _ = median_time(lambda: reference(x=x, xd=xd, xdd=xdd, theta=theta), 5)
    lambdify_ns = seconds / n * 1e9
    note = " (its rY root: numpy.roots per sample)" if machine.machine == "gantry5" else ""
    report(f"lambdify (numpy){note}: ns per sample, median of 5", f"{lambdify_ns:.1f} ns", "")
    report("ratio lambdify / Numba (1 thread)", f"{lambdify_ns / numba_ns:.1f}x", "")


def bench_c(machine, limit: float) -> None:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    flags = [flag for flag in _generated.c_flags(cc) if flag not in ("-fPIC", "-shared")]  # the runtime's library
    print(f"{machine.machine}: C single-sample call (plain C program, flags {' '.join(flags[1:])}):")
    folder = machine.folder
    name = machine.machine
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "c_bench"
        flags += [f"-DGTAU_MACHINE={name}", f"-DGTAU_MACHINE_UPPER={name.upper()}", f"-DGTAU_DOF={machine.dof}"]
        flags += ["-include", f"{name}.h", "-I", str(folder), "-I", str(_generated.SUPPORT_DIR)]
        sources = [str(ROOT / "bench" / "c_bench.c"), str(folder / f"{name}.c")]
        subprocess.run([cc, *flags, *sources, "-o", str(exe), "-lm"], check=True)
        box = [str(v) for a in machine.axes for v in machine.workspace[a]]
        done = subprocess.run([str(exe), "4096", "1000000", "7", *box], check=True, capture_output=True, text=True)
    lines = [line.split() for line in done.stdout.splitlines()]
    figures = (
        ("ns_per_call", "ns per call", limit),
        ("fk_ns_per_call", "FK warm on the 1 kHz path: ns per call", None),
    )
    for key, name, key_limit in figures:
        values = [float(value) for first, value, *_ in lines if first == key]
        value = statistics.median(values)
        verdict = target(value, key_limit) if key_limit else ""
        report(f"{name}, median of 7 [{min(values):.0f}..{max(values):.0f}]", f"{value:.1f} ns", verdict)
    print(f"{machine.machine}: C batch kernels (blocked, GTAU_SIMD) over the per-sample loop, 4096 samples, 1 thread:")
    for kernel in ("inverse_dynamics", "regressor", "mass_matrix", "forward_dynamics"):
        rows = [(float(line[2]), float(line[3])) for line in lines if line[:2] == ["batch", kernel]]
        loop = statistics.median(r[0] for r in rows)
        batch = statistics.median(r[1] for r in rows)
        ratio = statistics.median(r[0] / r[1] for r in rows)
        report(f"  {kernel}: {batch:.1f} against {loop:.1f} ns per sample", f"{ratio:.2f}x", goal(ratio, 2.5))


def smooth_trajectory(machine, n: int, rate: float = 1000.0) -> np.ndarray:
    """A smooth periodic path x (n, dof) inside the nominal workspace box, sampled at ``rate`` Hz:
    per axis the box centre plus sines of 0.1, 0.2 and 0.3 Hz (weights 0.5, 0.3, 0.2, phases
    (j + 1)(k + 1)) scaled to 40% of the half-range (as bench/c_bench.c builds it)."""
    t = np.arange(n) / rate
    columns = []
    for k, axis in enumerate(machine.axes):
        lo, hi = machine.workspace[axis]
        wave = sum(
            w * np.sin(2 * np.pi * f * t + (j + 1) * (k + 1))
            for j, (w, f) in enumerate(((0.5, 0.1), (0.3, 0.2), (0.2, 0.3)))
        )
        columns.append(0.5 * (lo + hi) + 0.4 * 0.5 * (hi - lo) * wave)
    return np.column_stack(columns)


def fk_batch(machine, q: np.ndarray, warm: bool):
    """The raw Numba batch forward kinematics on q, outputs allocated once: (call, pose, iterations, status)."""
    n = q.shape[0]
    pose = np.empty((n, machine.dof + 1))
    residual = np.empty((n, 6))
    iterations = np.empty((n, 1))
    ambiguous = np.empty((n, 1))
    status = np.zeros(n, dtype=np.int32)
    kernel = machine.numba_kernels.forward_kinematics_batch

    def call() -> None:
        pose[0] = np.nan  # the first sample starts cold
        kernel(q, pose, residual, iterations, ambiguous, status, warm)

    return call, pose, iterations, status


def time_fk(name: str, call, n: int, limit: float | None, runs: int = 7) -> float:
    """Report the median ns per sample of ``call`` over ``runs`` runs of n samples."""
    seconds, times = median_time(call, runs)
    value = seconds / n * 1e9
    spread = f"[{min(times) / n * 1e9:.0f}..{max(times) / n * 1e9:.0f}]"
    report(f"{name}, median of {runs} {spread}", f"{value:.1f} ns", target(value, limit) if limit else "")
    return value


def bench_forward_kinematics(machine, warm_limit: float, cold_limit: float | None, goal_ratio: float | None) -> None:
    """Forward kinematics, one thread: warm-started along a smooth 1 kHz path (what a control loop
    does) and cold from the seeds on random poses; then the thesis's approach as the baseline."""
    n_path, n_random = 1_000_000, 100_000
    print(
        f"{machine.machine}: Numba batch forward kinematics, warm along a {n_path:.0e}-sample 1 kHz path,"
        f" cold on {n_random:.0e} random poses in the nominal workspace:"
    )
    x_path = smooth_trajectory(machine, n_path)
    q_path = machine.inverse_kinematics(x_path)
    x_random = workspace_motion(machine, n_random, seed=2)[0]
    q_random = machine.inverse_kinematics(x_random)
    warm, warm_pose, warm_iterations, warm_status = fk_batch(machine, q_path, True)
    cold, cold_pose, cold_iterations, cold_status = fk_batch(machine, q_random, False)
    fk_batch(machine, q_path[:8], True)[0]()  # compile, or load from the cache
    all_threads = numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(1)
    warm_ns = time_fk("warm, 1 thread: ns per sample", warm, n_path, warm_limit)
    cold_ns = time_fk("cold (seeds), 1 thread: ns per sample", cold, n_random, cold_limit)
    numba.set_num_threads(all_threads)
    if all_threads > 1:
        time_fk(f"warm, {all_threads} threads: ns per sample", warm, n_path, None)
    assert (warm_status == 0).all() and (cold_status == 0).all()
    raw = max(abs(warm_pose[:, : machine.dof] - x_path).max(), abs(cold_pose[:, : machine.dof] - x_random).max())
    assert raw < 1e-10, raw
    report(
        "mean Newton iterations per sample: warm, cold",
        f"{warm_iterations.mean():.2f}, {cold_iterations.mean():.2f}",
        "",
    )
    warm_error = abs(machine.forward_kinematics(q_path) - x_path).max()
    cold_error = abs(machine.forward_kinematics(q_random, warm_start=False) - x_random).max()
    report("forward_kinematics max |x_fk - x|: warm path, cold random", f"{warm_error:.1e}, {cold_error:.1e}", "")
    bench_fk_baseline(machine, q_random[:200], x_random[:200], warm_ns, cold_ns, goal_ratio)


def bench_fk_baseline(
    machine, q: np.ndarray, x: np.ndarray, warm_ns: float, cold_ns: float, goal_ratio: float | None
) -> None:
    """The thesis's approach (Matlab lsqnonlin from a good start): scipy least_squares per sample on
    the same residuals with their analytic Jacobian, from the workspace-centre seed."""
    from scipy.optimize import least_squares

    n = q.shape[0]
    print(
        f"{machine.machine}: baseline, the thesis's approach: scipy.optimize.least_squares (trf) per sample on the same"
        f" residuals, analytic Jacobian, from the workspace-centre seed, ftol = xtol = gtol = 1e-15 (N = {n}):"
    )
    kernels = machine.numba_kernels
    seed = kernels.FK_SEEDS[0]
    start = np.append(seed, machine.inverse_kinematics(seed, full=True).rY)
    residual, jacobian = np.empty(6), np.empty((6, machine.dof + 1))

    def fun(pose: np.ndarray, qi: np.ndarray) -> np.ndarray:
        kernels.constraint_residuals(qi, pose, residual, jacobian)
        return residual.copy()

    def jac(pose: np.ndarray, qi: np.ndarray) -> np.ndarray:
        kernels.constraint_residuals(qi, pose, residual, jacobian)
        return jacobian.copy()

    solutions = []

    def solve_all() -> None:
        solutions[:] = [least_squares(fun, start, jac=jac, args=(qi,), ftol=1e-15, xtol=1e-15, gtol=1e-15) for qi in q]

    solve_all()  # compile constraint_residuals
    seconds, times = median_time(solve_all, 5)
    value = seconds / n * 1e6
    spread = f"[{min(times) / n * 1e6:.0f}..{max(times) / n * 1e6:.0f}]"
    assert all(s.status > 0 for s in solutions)
    error = max(abs(s.x[: machine.dof] - xi).max() for s, xi in zip(solutions, x))
    evaluations = np.mean([s.nfev for s in solutions])
    report(f"least_squares: µs per sample, median of 5 {spread}", f"{value:.0f} µs", "")
    accuracy = f"accuracy <= 1e-10: {'met' if error <= 1e-10 else 'MISSED'}"
    report("... max |x - x_true|; mean residual evaluations", f"{error:.1e}; {evaluations:.1f}", accuracy)
    for name, ns in (("cold", cold_ns), ("warm", warm_ns)):
        ratio = value * 1e3 / ns
        report(
            f"ratio least_squares / gtau {name} (1 thread)",
            f"{ratio:.0f}x",
            goal(ratio, goal_ratio) if goal_ratio else "",
        )


def bench_operations(machine) -> None:
    print(f"{machine.machine}: operations per sample (manifest, after CSE):")
    manifest = json.loads((machine.folder / "manifest.json").read_text())
    for name, kernel in manifest["machines"][machine.machine]["kernels"].items():
        report(f"{machine.machine}.{name}", f"{kernel['operations']} ops", "")


def bench_dask(n: int = 2**21, chunk: int = 2**17, runs: int = 5) -> None:
    """gtau_runtime.dask inverse dynamics on a LocalCluster of 2 worker processes (one dask thread and
    one Numba thread each) against the in-memory call in this process (all Numba threads)."""
    import logging
    import warnings

    import dask
    import dask.array as da
    import distributed

    import gtau_runtime.dask as gd

    machine = gt.Gantry3()
    print(
        f"{machine.machine}: dask inverse dynamics, N = {n:.1e} samples in blocks of {chunk}, on a LocalCluster of"
        " 2 worker processes (1 dask thread, NUMBA_NUM_THREADS=1 each), vs in memory in this process:"
    )
    x, xd, xdd = workspace_motion(machine, n, seed=4)
    expected = machine.inverse_dynamics(x, xd, xdd)
    seconds, _ = median_time(lambda: machine.inverse_dynamics(x, xd, xdd), runs)
    in_memory = n / seconds
    report(
        f"in memory, {numba.config.NUMBA_NUM_THREADS} Numba threads: median of {runs}",
        f"{in_memory / 1e6:.2f} M samples/s",
    )
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
        env={"NUMBA_NUM_THREADS": "1"},
    )
    with cluster, distributed.Client(cluster, set_as_default=False) as client, warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Sending large graph", UserWarning)  # numpy in the graph, as meant here
        motion = client.persist([da.from_array(v, chunks=(chunk, machine.dof)) for v in (x, xd, xdd)])
        with client.as_current():
            distributed.wait(distributed.futures_of(motion))
        peak = abs(gd.inverse_dynamics(machine, *motion)).max(axis=0)
        assert np.array_equal(dask.compute(peak, scheduler=client)[0], abs(expected).max(axis=0))  # warm the workers
        seconds, _ = median_time(lambda: dask.compute(peak, scheduler=client), runs)
        report(f"dask, inputs on the workers -> peak |tau|: median of {runs}", f"{n / seconds / 1e6:.2f} M samples/s")
        report("... ratio dask / in memory", f"{n / seconds / in_memory:.2f}x", "")

        def end_to_end():
            return dask.compute(gd.inverse_dynamics(machine, x, xd, xdd), scheduler=client)[0]

        assert np.array_equal(end_to_end(), expected)
        seconds, _ = median_time(end_to_end, runs)
        report(
            f"dask, numpy in -> numpy out (blocks {gd.DEFAULT_CHUNK}): median of {runs}",
            f"{n / seconds / 1e6:.2f} M samples/s",
        )
        report("... ratio dask / in memory", f"{n / seconds / in_memory:.2f}x", "")
        side = 128  # a workspace sweep of 128^3 = 2.1e6 grid poses: reachability and condition number
        swept = gd.workspace_sweep(machine, resolution=side, client=client, chunk=2**18)
        seconds, _ = median_time(lambda: gd.workspace_sweep(machine, resolution=side, client=client, chunk=2**18), 3)
        report(f"workspace_sweep {side}^3 poses in slabs of 2^18: median of 3", f"{swept.points / seconds:.3g} poses/s")
        report("... so 1e9 poses on these 2 workers", f"{1e9 / (swept.points / seconds) / 60:.0f} min", "")


THREE_DOF_ONLY = """
import sys
sys.path.insert(0, {root!r})
from pathlib import Path
from codegen.generate import Report, derive_machine, emit
from codegen.geometry import load_geometry
geometry = load_geometry(Path({root!r}) / "geometry" / "gantry_tau.toml")
emit(derive_machine(geometry, "gantry3", Report()), Report())
"""


def per_sample_baselines(module) -> dict:
    """Today's batch loop before issue 18, kept as the baseline: ``numba.prange`` over the
    single-sample kernel (early returns, one sample at a time in scalar registers)."""
    inverse, regressor, mass, forward = (
        module.inverse_dynamics,
        module.regressor,
        module.mass_matrix,
        module.forward_dynamics,
    )
    flags = {"parallel": True, "nogil": True, "error_model": "numpy", "fastmath": {"contract"}}

    @numba.njit(**flags)
    def inverse_loop(x, xd, xdd, theta, tau, status):
        for i in numba.prange(status.shape[0]):
            status[i] = inverse(x[i], xd[i], xdd[i], theta, tau[i])

    @numba.njit(**flags)
    def regressor_loop(x, xd, xdd, phi, status):
        for i in numba.prange(status.shape[0]):
            status[i] = regressor(x[i], xd[i], xdd[i], phi[i])

    @numba.njit(**flags)
    def mass_loop(x, theta, m, status):
        for i in numba.prange(status.shape[0]):
            status[i] = mass(x[i], theta, m[i])

    @numba.njit(**flags)
    def forward_loop(x, xd, tau, theta, xdd, status):
        for i in numba.prange(status.shape[0]):
            status[i] = forward(x[i], xd[i], tau[i], theta, xdd[i])

    return {
        "inverse_dynamics": inverse_loop,
        "regressor": regressor_loop,
        "mass_matrix": mass_loop,
        "forward_dynamics": forward_loop,
    }


def bench_simd(machine, api_limit: float, issue_baseline: float, n: int = 1_000_000, runs: int = 7) -> None:
    """Issue 18: the branch-free blocked batch kernels against the per-sample baseline (same
    process, one thread, medians of interleaved runs), the public API (against ``api_limit`` ns,
    and as a speed-up against the ratio of that limit to the issue's ``issue_baseline`` ns of the
    per-sample kernel), the API over the raw kernel, and two threads over one."""
    print(f"{machine.machine}: branch-free blocked batch kernels vs the per-sample loop (N = {n:.0e}):")
    x, xd, xdd = workspace_motion(machine, n, seed=4)
    theta = machine.parameter_vector()
    k, d = machine.numba_kernels, machine.dof
    status = np.zeros(n, dtype=np.int32)
    tau, phi = np.empty_like(x), np.empty((n, d, len(theta)))
    mass, accel = np.empty((n, d, d)), np.empty_like(x)
    arguments = {
        "inverse_dynamics": (x, xd, xdd, theta, tau, status),
        "regressor": (x, xd, xdd, phi, status),
        "mass_matrix": (x, theta, mass, status),
        "forward_dynamics": (x, xd, 100.0 * xdd, theta, accel, status),
    }
    baselines = per_sample_baselines(k)
    numba.set_num_threads(1)
    for name, args in arguments.items():
        blocked, baseline = getattr(k, f"{name}_batch"), baselines[name]
        small = [a[:64] if a.ndim and a.shape[0] == n else a for a in args]
        blocked(*small)
        baseline(*small)
        times = {"blocked": [], "baseline": []}
        for _ in range(runs):  # interleaved: both see the same load
            for label, function in (("baseline", baseline), ("blocked", blocked)):
                start = time.perf_counter()
                function(*args)
                times[label].append(time.perf_counter() - start)
        new, old = (statistics.median(times[label]) / n * 1e9 for label in ("blocked", "baseline"))
        verdict = goal(old / new, 2.5) if name != "inverse_dynamics" else ""
        report(f"{name}: blocked / per-sample ns, 1 thread, median of {runs}", f"{new:.1f} / {old:.1f} ns", "")
        report(f"{name}: speed-up over the per-sample loop", f"{old / new:.2f}x", verdict)
        output = args[len(machine.model["kernels"][name]["inputs"])]
        fill, _ = median_time(partial(output.fill, 0.0), runs)  # the memory floor: the output written alone
        report(
            f"{name}: writing its output alone ({output[0].nbytes} B per sample)",
            f"{fill / n * 1e9:.1f} ns",
            f"{fill / n * 1e9 / new:.0%} of the blocked kernel's time",
        )
        assert (status == 0).all()
        if name == "inverse_dynamics":
            per_sample = old
    calls = {
        "api": lambda: machine.inverse_dynamics(x, xd, xdd),
        "raw": lambda: k.inverse_dynamics_batch(*arguments["inverse_dynamics"]),
        "fresh": lambda: k.inverse_dynamics_batch(x, xd, xdd, theta, np.empty_like(x), np.empty(n, dtype=np.int32)),
    }
    times: dict[str, list[float]] = {label: [] for label in calls}
    for _ in range(runs):  # interleaved, as above: the ratio of two medians under the same load
        for label, function in calls.items():
            start = time.perf_counter()
            function()
            times[label].append(time.perf_counter() - start)
    api, raw, fresh = (statistics.median(times[label]) / n * 1e9 for label in ("api", "raw", "fresh"))
    report(
        f"{type(machine).__name__}().inverse_dynamics, 1 thread, median of {runs}",
        f"{api:.1f} ns",
        target(api, api_limit),
    )
    report(  # the machine is shared: the same target as a ratio to the baseline timed in this run
        f"... its speed-up over the per-sample loop ({per_sample:.1f} ns; the issue's: {issue_baseline:g} ns)",
        f"{per_sample / api:.2f}x",
        goal(per_sample / api, issue_baseline / api_limit),
    )
    report(
        f"API path over the raw blocked kernel ({raw:.1f} ns, its outputs allocated once)",
        f"{api / raw:.2f}x",
        target(api / raw, 1.10),
    )
    report(  # the API allocates its outputs: their new pages are zeroed as the kernel first writes them
        "... the raw kernel on new outputs (np.empty each call, as the API's)",
        f"{fresh:.1f} ns",
        f"the API over it: {api / fresh:.2f}x",
    )
    threads = numba.config.NUMBA_NUM_THREADS
    if threads > 1:
        report_thread_scaling(k.inverse_dynamics_batch, arguments["inverse_dynamics"], threads)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


COMPUTE_LANES = 32
"""Entries ``_compute_only`` updates side by side: 8 AVX2 (4 AVX-512) vectors, enough independent
multiply-adds to keep the FMA units busy, as the blocked kernels do (one dependent chain per
entry would leave them idle most of the time, and scale on a core shared with a neighbour)."""


@numba.njit(parallel=True, fastmath={"contract"})
def _compute_only(seeds, out, iterations):
    """``iterations`` multiply-adds per entry, vectorized across ``COMPUTE_LANES`` entries, with
    nothing to load or store between them: scales with threads as far as the host gives them
    time (a control for ``report_thread_scaling``). ``seeds``' length: a multiple of the lanes."""
    for b in numba.prange(seeds.shape[0] // COMPUTE_LANES):
        lanes = seeds[b * COMPUTE_LANES : (b + 1) * COMPUTE_LANES].copy()
        for _ in range(iterations):
            for j in range(COMPUTE_LANES):
                lanes[j] = lanes[j] * 0.999 + 0.5
        out[b * COMPUTE_LANES : (b + 1) * COMPUTE_LANES] = lanes


@numba.njit(parallel=True)
def _traffic_only(x, xd, xdd, tau):
    """The inverse dynamics' memory traffic with no work: x, xd, xdd read, tau written (a control
    for ``report_thread_scaling``: the bandwidth the host gives it)."""
    for i in numba.prange(x.shape[0]):
        for c in range(x.shape[1]):
            tau[i, c] = x[i, c] + xd[i, c] + xdd[i, c]


def report_thread_scaling(kernel, args: tuple, threads: int, rounds: int = 3, runs: int = 7) -> None:
    """The batch ``kernel``'s time on one thread over its time on ``threads`` (the target: the
    issue's >= 1.7x), one-thread and many-thread runs interleaved (each pair under the same load
    of the shared host), the median of ``rounds`` medians of ``runs``. With, timed in the same
    runs, the controls that tell where a shortfall comes from: the same kernel on a cache-resident
    block of the batch (called over and over for the same work), a vector multiply-add loop of the
    same duration, and the kernel's memory traffic alone (its bandwidth). ``args``: an inverse
    dynamics batch's (x, xd, xdd, theta, tau, status)."""
    n = args[0].shape[0]
    small = 16384  # 0.4-1.6 MB of inputs and outputs: within the L2 and L3
    resident = [a[:small] if a.ndim and a.shape[0] == n else a for a in args]
    seeds = np.linspace(0.0, 1.0, 200_000)
    out = np.empty_like(seeds)
    x, xd, xdd, _, tau, status = args
    _compute_only(seeds, out, 1)
    _traffic_only(x, xd, xdd, tau)
    kernel(*args)
    numba.set_num_threads(1)
    one, _ = median_time(lambda: kernel(*args), 3)
    unit, _ = median_time(lambda: _compute_only(seeds, out, 100), 3)
    iterations = max(1, round(100 * one / unit))  # the control takes as long as the kernel
    calls = {
        "batch": lambda: kernel(*args),
        "resident": lambda: [kernel(*resident) for _ in range(n // small)],
        "compute": lambda: _compute_only(seeds, out, iterations),
        "traffic": lambda: _traffic_only(x, xd, xdd, tau),
    }
    ratios: dict[str, list[float]] = {label: [] for label in calls}
    seconds: dict[tuple[str, int], list[float]] = {(label, t): [] for label in calls for t in (1, threads)}
    for _ in range(rounds):
        times: dict[tuple[str, int], list[float]] = {(label, t): [] for label in calls for t in (1, threads)}
        for _ in range(runs):
            for count in (1, threads):
                numba.set_num_threads(count)
                for label, function in calls.items():
                    start = time.perf_counter()
                    function()
                    times[label, count].append(time.perf_counter() - start)
        for label in calls:
            ratios[label].append(statistics.median(times[label, 1]) / statistics.median(times[label, threads]))
        for key, values in times.items():
            seconds[key].extend(values)
    numba.set_num_threads(threads)
    ratio = {label: statistics.median(values) for label, values in ratios.items()}
    per_round = ", ".join(f"{r:.2f}" for r in ratios["batch"])
    report(
        f"{kernel.__name__}: {threads} threads over 1 at N = {n:.0e}, median of {rounds} x {runs} interleaved",
        f"{ratio['batch']:.2f}x",
        f"{goal(ratio['batch'], 1.7)} (rounds: {per_round})",
    )
    report(f"... the same kernel on {small} cache-resident samples", f"{ratio['resident']:.2f}x", f"ideal {threads}.0x")
    control = "... a vector multiply-add loop of the same duration (the host's share of its threads)"
    report(control, f"{ratio['compute']:.2f}x", "")
    traffic_bytes = x.nbytes + xd.nbytes + xdd.nbytes + tau.nbytes
    bandwidth = {t: traffic_bytes / statistics.median(seconds["traffic", t]) / 1e9 for t in (1, threads)}
    needed = (traffic_bytes + status.nbytes) / statistics.median(seconds["batch", threads]) / 1e9
    report(
        f"... its memory traffic alone ({traffic_bytes / n:.0f} B per sample), 1 / {threads} threads",
        f"{bandwidth[1]:.1f} / {bandwidth[threads]:.1f} GB/s",
        f"the kernel on {threads} threads moves {needed:.1f} GB/s",
    )


def bench_standard_form(machine, n: int = 200_000, runs: int = 7) -> None:
    """M, C·ẋ and g together (the ``dynamics_terms`` kernel) against one inverse dynamics, both
    Numba batches on one thread in this process; the ratio of the medians (target <= 2)."""
    print(
        f"{machine.machine}: M(x), C(x, xd)·xd and g(x) in one kernel vs the inverse dynamics (1 thread, N = {n:.0e}):"
    )
    x, xd, xdd = workspace_motion(machine, n, seed=3)
    theta = machine.parameter_vector()
    k = machine.numba_kernels
    tau, status = np.empty_like(x), np.zeros(n, dtype=np.int32)
    mass, force, gravity = np.empty((n, machine.dof, machine.dof)), np.empty_like(x), np.empty_like(x)
    inverse = lambda: k.inverse_dynamics_batch(x, xd, xdd, theta, tau, status)  # noqa: E731
    terms = lambda: k.dynamics_terms_batch(x, xd, theta, mass, force, gravity, status)  # noqa: E731
    coriolis_out = np.empty((n, machine.dof, machine.dof))
    coriolis = lambda: k.coriolis_matrix_batch(x, xd, theta, coriolis_out, status)  # noqa: E731
    fd_out = np.empty_like(x)
    forward = lambda: k.forward_dynamics_batch(x, xd, tau, theta, fd_out, status)  # noqa: E731
    numba.set_num_threads(1)
    for call in (inverse, terms, coriolis, forward):
        call()
    id_s, _ = median_time(inverse, runs)
    terms_s, _ = median_time(terms, runs)
    coriolis_s, _ = median_time(coriolis, runs)
    forward_s, _ = median_time(forward, runs)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    report(f"inverse dynamics: ns per sample, median of {runs}", f"{id_s / n * 1e9:.1f} ns", "")
    report(f"M, C·xd, g (dynamics_terms): ns per sample, median of {runs}", f"{terms_s / n * 1e9:.1f} ns", "")
    report("ratio (M, C·xd, g) / inverse dynamics", f"{terms_s / id_s:.2f}x", target(terms_s / id_s, 2.0))
    report(f"Coriolis matrix C(x, xd): ns per sample, median of {runs}", f"{coriolis_s / n * 1e9:.1f} ns", "")
    report(f"forward dynamics: ns per sample, median of {runs}", f"{forward_s / n * 1e9:.1f} ns", "")


def bench_rk4(machine, steps: int = 2_000, runs: int = 7) -> None:
    """One RK4 step of the simulator (four forward dynamics in one compiled call, the new pose
    checked), with the Python loop around it and a controller that returns held forces."""
    from gtau_runtime.simulate import simulate

    print(f"{machine.machine}: simulator, RK4 at 1 kHz with a constant-force controller ({steps} steps):")
    centre = np.array([0.5 * sum(machine.workspace[a]) for a in machine.axes])
    hold = machine.gravity(centre, space="actuator")
    controller = lambda t, x, xd: hold  # noqa: E731
    simulate(machine, controller, centre, np.zeros(machine.dof), 0.01, 1e-3)  # compile
    seconds, times = median_time(
        lambda: simulate(machine, controller, centre, np.zeros(machine.dof), steps * 1e-3, 1e-3), runs
    )
    value = seconds / steps * 1e6
    spread = f"[{min(times) / steps * 1e6:.2f}..{max(times) / steps * 1e6:.2f}]"
    limit = 5.0
    report(
        f"µs per RK4 step (whole simulate call), median of {runs} {spread}",
        f"{value:.2f} µs",
        target(value, limit) if limit else "",
    )


def bench_pinocchio(runs: int = 20_000) -> float | None:
    """Pinocchio's ``rnea`` of one sample on its 6-joint sample manipulator, this process (a
    baseline for the single-sample calls; not a dependency: ``pip install pin`` to measure)."""
    try:
        import pinocchio
    except ImportError:
        report("Pinocchio rnea, one sample (6-joint sample manipulator)", "not installed", "")
        return None
    model = pinocchio.buildSampleModelManipulator()
    data = model.createData()
    rng = np.random.default_rng(0)
    q = pinocchio.randomConfiguration(model)
    v, a = rng.standard_normal(model.nv), rng.standard_normal(model.nv)
    seconds = single_call_median(lambda: pinocchio.rnea(model, data, q, v, a), runs)
    report(
        f"Pinocchio {pinocchio.__version__} rnea, one sample ({model.nq} joints): median", f"{seconds * 1e6:.2f} µs", ""
    )
    return seconds


def single_call_median(function, runs: int) -> float:
    """Median of ``runs`` timed calls (after a warm-up of a tenth as many)."""
    for _ in range(runs // 10):
        function()
    times = []
    clock = time.perf_counter
    for _ in range(runs):
        start = clock()
        function()
        times.append(clock() - start)
    return statistics.median(times)


def bench_bindings(runs: int = 20_000) -> None:
    """Issue 38's candidates for calling the C kernels from Python, one sample of inverse
    dynamics each, with nothing around the call (arrays made once): the native module's FASTCALL
    entry point (its buffers checked, 301/302 checked), the C library through ctypes (argument
    types declared once, pointers made once: the thinnest ctypes binding) and the Numba
    dispatcher's call of the njit kernel (the earlier default's)."""
    print(f"bindings: one-sample inverse dynamics, the raw call (median of {runs}):")
    for cls in (gt.Gantry3, gt.Gantry5):
        for name, call in binding_candidates(cls).items():
            call()
            value = single_call_median(call, runs) * 1e6
            report(f"{cls.__name__}: {name}", f"{value:.2f} µs", "")


def binding_candidates(cls) -> dict:
    """``bench_bindings``'s calls of one machine: name -> a call of one sample's inverse dynamics."""
    native, c = cls(), cls(backend="c")
    x, xd, xdd = (v[0].copy() for v in workspace_motion(native, 1, seed=6))
    theta, tau = native.parameter_vector(), np.empty(native.dof)
    module, index = native._backend.module, native._backend.module.kernels().index("inverse_dynamics")
    function = getattr(c._backend.library, f"{native.machine}_inverse_dynamics")
    function.argtypes = [ctypes.c_void_p] * 5
    function.restype = ctypes.c_int
    pointers = [a.ctypes.data for a in (x, xd, xdd, theta, tau)]
    kernel = native.numba_kernels.inverse_dynamics
    return {
        "native module (FASTCALL, buffers checked)": lambda: module.call(index, x, xd, xdd, theta, tau),
        "C library through ctypes (pointers made once)": lambda: function(*pointers),
        "Numba dispatcher (njit kernel from Python)": lambda: kernel(x, xd, xdd, theta, tau),
    }


def bench_single_sample(machines=None, runs: int = 20_000, limit: float = 2.5) -> None:
    """One sample (x of shape (n,), float64 ndarrays, nominal parameters) through the Python
    API with its checks, the default (native) backend: median of ``runs`` calls each, next to
    Pinocchio's ``rnea`` timed in this process (issue 38's targets: <= 2.5 µs, forward
    kinematics from a cold start <= 3 µs)."""
    machines = machines or (gt.Gantry3(), gt.Gantry5())
    print(f"one-sample calls from Python ({numba.config.NUMBA_NUM_THREADS} threads, median of {runs}):")
    bench_pinocchio(runs)
    for machine in machines:
        bench_single_sample_calls(machine, runs, limit)


def bench_single_sample_calls(machine, runs: int, limit: float) -> None:
    centre = np.array([0.5 * sum(machine.workspace[a]) for a in machine.axes])
    x, xd, xdd = (v[0] for v in workspace_motion(machine, 1, seed=6))
    x = 0.5 * (x + centre)
    tau = machine.inverse_dynamics(x, xd, xdd)
    calls = {
        "inverse_dynamics(x, xd, xdd)": lambda: machine.inverse_dynamics(x, xd, xdd),
        "inverse_kinematics(x)": lambda: machine.inverse_kinematics(x),
        "forward_dynamics(x, xd, tau)": lambda: machine.forward_dynamics(x, xd, tau),
        "mass_matrix(x)": lambda: machine.mass_matrix(x),
    }
    q = machine.inverse_kinematics(x)
    calls["forward_kinematics(q) (cold start)"] = lambda: machine.forward_kinematics(q)
    for name, call in calls.items():
        call()
        value = single_call_median(call, runs) * 1e6
        goal = 3.0 if name.startswith("forward_kinematics") else limit
        report(f"{type(machine).__name__}().{name}: median", f"{value:.2f} µs", target(value, goal))
    listed = list(x)
    value = single_call_median(lambda: machine.inverse_dynamics(listed, xd, xdd), runs // 10) * 1e6
    report(f"{type(machine).__name__}().inverse_dynamics(list, ...) (general path)", f"{value:.1f} µs", "")


THRESHOLD_KERNELS = ("inverse_dynamics", "ik", "jacobians", "mass_matrix", "forward_dynamics")


def kernel_arrays(machine, kernel: str, n: int) -> list[np.ndarray]:
    """The arguments of ``kernel``'s batch loops for n workspace samples (outputs empty, status last)."""
    spec = machine.model["kernels"][kernel]
    x, xd, xdd = workspace_motion(machine, n, seed=5)
    given = {
        "x": x,
        "xd": xd,
        "xdd": xdd,
        "tau": machine.inverse_dynamics(x, xd, xdd),
        "theta": machine.parameter_vector(),
    }
    arrays = [given[a["name"]] for a in spec["inputs"]]
    arrays += [np.empty((n, *o["shape"])) for o in spec["outputs"]]
    return [*arrays, np.zeros(n, dtype=np.int32)]


def bench_threshold(machines=None, sizes=tuple(4**k for k in range(9)), runs: int = 21) -> None:
    """Serial loop (``<kernel>_serial``) against the thread pool (``<kernel>_batch``) by batch
    size, default threads: the measurement behind ``_backends.PARALLEL_MIN_SAMPLES``. Per kernel
    the times of both at N samples (``runs`` calls each, interleaved) and the smallest N from
    which the pool is faster at every larger N measured: by the fastest call of each (the pool's
    good case: its workers find a free core) and by the medians (on a loaded machine a woken
    worker may wait milliseconds for a core)."""
    from gtau_runtime._backends import PARALLEL_MIN_SAMPLES

    machines = machines or (gt.Gantry3(), gt.Gantry5())
    print(
        f"serial loop vs thread pool ({numba.config.NUMBA_NUM_THREADS} threads) by batch size N"
        f" (µs, fastest and median of {runs}); PARALLEL_MIN_SAMPLES = {PARALLEL_MIN_SAMPLES}:"
    )

    def crossover(ratios: dict[int, float]) -> str:
        faster = [n for n in sizes if all(ratios[m] > 1.0 for m in sizes if m >= n)]
        return f"N >= {faster[0]}" if faster else f"none up to {sizes[-1]}"

    for machine in machines:
        module = machine.numba_kernels
        for kernel in THRESHOLD_KERNELS:
            serial, parallel = getattr(module, f"{kernel}_serial"), getattr(module, f"{kernel}_batch")
            best, typical, cells = {}, {}, []
            for n in sizes:
                arrays = kernel_arrays(machine, kernel, n)
                serial(*arrays)
                parallel(*arrays)
                times = {serial: [], parallel: []}
                for _ in range(runs):
                    for function in (serial, parallel):
                        start = time.perf_counter()
                        function(*arrays)
                        times[function].append(time.perf_counter() - start)
                best[n] = min(times[serial]) / min(times[parallel])
                typical[n] = statistics.median(times[serial]) / statistics.median(times[parallel])
                cells.append(
                    f"{n}: {min(times[serial]) * 1e6:.1f}/{min(times[parallel]) * 1e6:.1f}"
                    f" ({statistics.median(times[serial]) * 1e6:.0f}/{statistics.median(times[parallel]) * 1e6:.0f})"
                )
            print(f"    {machine.machine}.{kernel} serial/pool: " + ", ".join(cells))
            report(
                f"{machine.machine}.{kernel}: pool faster from (fastest; medians)",
                f"{crossover(best)}; {crossover(typical)}",
                "",
            )


def bench_excitation(runs: int = 2) -> None:
    """The excitation design with its defaults (5 s period, 5 harmonics, 3 starts), whole calls
    (base parameters included), on both machines; only two runs, each takes seconds (target
    <= 30 s each; issue 39: the 5-DOF one took 105 s)."""
    from gtau_runtime.identification import excitation

    for machine in (gt.Gantry3(), gt.Gantry5()):
        print(f"{machine.machine}: excitation.optimize with its defaults (5 s period, 5 harmonics, 3 starts):")
        centre = np.array([[0.5 * sum(machine.workspace[a]) for a in machine.axes]])
        machine.regressor(centre, 0 * centre, 0 * centre)  # load the kernels
        results = []
        seconds, times = median_time(
            lambda machine=machine, results=results: results.append(excitation.optimize(machine)), runs
        )
        spread = f"[{min(times):.1f}..{max(times):.1f}]"
        name = type(machine).__name__
        label = f"optimize({name}()): median of {runs} {spread}, cond {results[-1].condition:.1f}"
        report(label, f"{seconds:.1f} s", target(seconds, 30.0))


def bench_generate_3dof() -> None:
    print("3-DOF kernels alone (derivation, CSE, emission; fresh interpreter each run):")
    command = [sys.executable, "-c", THREE_DOF_ONLY.format(root=str(ROOT))]
    seconds, _ = median_time(lambda: subprocess.run(command, check=True, capture_output=True), 3)
    report("derive + lower + render gantry3: median of 3", f"{seconds:.1f} s", target(seconds, 30.0))


def bench_identification(runs: int = 3) -> None:
    """Identification from a recording (t, quantized q, noisy tau) at 1 kHz: rates by filtering,
    the joint-space regressor (forward kinematics inside), friction, the estimate with its
    Newey–West σ and the stability check (four more estimates); median of ``runs``, for 25 000
    samples of the 3-DOF machine and 40 000 of the 5-DOF one (issue 39). Target: a user waits
    seconds, not minutes."""
    from gtau_runtime import identification as gid

    for m, samples in ((gt.Gantry3(), 25_000), (gt.Gantry5(), 40_000)):
        print(f"identification of a {samples}-sample recording (1 kHz, 1 µm encoders, 2 % noise), {m.machine}:")
        t = np.arange(samples) * 1e-3
        excitation = gid.excitation.optimize(m, seed=0)
        x, xd, xdd = excitation.task(t)
        truth = {**m.params} | {f"ma{i}": 5.0 + 0.3 * i for i in range(1, m.dof + 1)}
        friction = {f"Fv{i}": 25.0 for i in range(1, m.dof + 1)} | {f"Fc{i}": 7.0 for i in range(1, m.dof + 1)}
        clean = gid.simulate(m, x, xd, xdd, truth, friction, noise=0.02, seed=1, t=t)
        q = np.round(clean.q / 1e-6) * 1e-6
        for method, limit in (("ols", 10.0), ("wls", 10.0), ("physical", 20.0)):

            def run(method=method, m=m, t=t, q=q, tau=clean.tau):
                data = gid.Experiment.from_measurements(t, q, tau)
                return gid.identify(m, data, method=method, friction="coulomb+viscous+offset")

            seconds, times = median_time(run, runs)
            spread = f"[{min(times):.2f}..{max(times):.2f}]"
            report(f"{method}: median of {runs} {spread}", f"{seconds:.2f} s", target(seconds, limit))


def bench_calibration(runs: int = 5, poses: int = 60) -> None:
    """``calibrate`` on ``poses`` tracker measurements of an as-built machine (joints N(0, 1 mm),
    lengths N(0, 0.5 mm), encoder zeros N(0, 2 mm); 10 µm tracker noise), both machines; median
    of ``runs`` after a first call (target <= 2 s). The measurements come from the calibration
    model itself: this times the fit; its accuracy is tested against an independent model."""
    from gtau_runtime import calibration

    print(f"kinematic calibration from {poses} tracker measurements:")
    for machine in (gt.Gantry3(), gt.Gantry5()):
        rng = np.random.default_rng(1)
        names = calibration.parameter_names(machine)
        sigma = np.array([0.0 if n.startswith("track") else 2e-3 if n.endswith("offset") else 1e-3 for n in names])
        sigma[[k for k, n in enumerate(names) if n.endswith("length")]] = 0.5e-3
        truth = calibration.parameter_vector(machine) + rng.normal(0.0, sigma)
        targets = np.column_stack([rng.uniform(*machine.workspace[a], poses) for a in machine.axes])
        q, _ = calibration.solve_commands(machine, targets, truth)
        tcp = calibration.solve_poses(machine, q, truth)[0][:, :3] + rng.normal(0.0, 10e-6, (poses, 3))
        calibration.calibrate(machine, q, tcp)
        seconds, times = median_time(lambda machine=machine, q=q, tcp=tcp: calibration.calibrate(machine, q, tcp), runs)
        spread = f"[{min(times):.2f}..{max(times):.2f}]"
        report(f"{type(machine).__name__}: median of {runs} {spread}", f"{seconds:.2f} s", target(seconds, 2.0))


def main() -> int:
    print(f"gtau bench on {os.cpu_count()} cores; Numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} threads")
    machines = (
        (gt.Gantry3(), (30.0, 105.0), 150.0, 300.0, (1000.0, 5000.0, 100.0)),
        (gt.Gantry5(), (100.0, 336.0), 400.0, 800.0, (3000.0, None, None)),
    )  # simd: the API target (issue 38: 30 and 100 ns) and issue 18's per-sample kernel, ns
    for machine, simd_limit, numba_limit, c_limit, fk_limits in machines:
        bench_operations(machine)
        bench_simd(machine, *simd_limit)
        numba_ns = bench_numba(machine, 1_000_000, numba_limit)
        bench_lambdify(machine, numba_ns, 50_000)
        bench_c(machine, c_limit)
        bench_forward_kinematics(machine, *fk_limits)
        bench_standard_form(machine)
        bench_rk4(machine)
    bench_single_sample()
    bench_threshold()
    bench_identification()
    bench_calibration()
    bench_dask()
    bench_excitation()
    bench_import()
    bench_compile()
    bench_generate_3dof()
    bench_generate()
    bench_bindings()
    bench_startup()
    missed = [r for r in RESULTS if "MISSED" in r[2]]
    print(f"{len(missed)} target(s) missed" if missed else "all targets met")
    return 0


def simd() -> int:
    """``python bench/bench.py simd``: the issue-18 figures alone."""
    print(
        f"gtau simd bench on {os.cpu_count()} cores; Numba {numba.__version__},"
        f" {numba.config.NUMBA_NUM_THREADS} threads"
    )
    for machine, api_limit, issue_baseline, c_limit in (
        (gt.Gantry3(), 35.0, 105.0, 300.0),
        (gt.Gantry5(), 100.0, 336.0, 800.0),
    ):
        bench_simd(machine, api_limit, issue_baseline)
        bench_c(machine, c_limit)
    missed = [r for r in RESULTS if "MISSED" in r[2]]
    print(f"{len(missed)} target(s) missed" if missed else "all targets met")
    return 0


def compile_time() -> int:
    """``python bench/bench.py compile``: the cold-cache compile figures alone."""
    bench_compile()
    return 0


def latency() -> int:
    """``python bench/bench.py latency``: the control-loop figures alone (one-sample calls with
    Pinocchio's rnea, the RK4 step, the serial/parallel threshold)."""
    print(
        f"gtau latency bench on {os.cpu_count()} cores; Numba {numba.__version__},"
        f" {numba.config.NUMBA_NUM_THREADS} threads"
    )
    bench_single_sample()
    for machine in (gt.Gantry3(), gt.Gantry5()):
        bench_rk4(machine)
    bench_threshold()
    missed = [r for r in RESULTS if "MISSED" in r[2]]
    print(f"{len(missed)} target(s) missed" if missed else "all targets met")
    return 0


def identification() -> int:
    """``python bench/bench.py identification``: issue 39's figures alone (the excitation
    design and the identification of both machines)."""
    print(f"gtau identification bench on {os.cpu_count()} cores, {_cpu_name()}")
    bench_excitation()
    bench_identification()
    missed = [r for r in RESULTS if "MISSED" in r[2]]
    print(f"{len(missed)} target(s) missed" if missed else "all targets met")
    return 0


def calibration() -> int:
    """``python bench/bench.py calibration``: the calibration figure alone."""
    bench_calibration()
    missed = [r for r in RESULTS if "MISSED" in r[2]]
    print(f"{len(missed)} target(s) missed" if missed else "all targets met")
    return 0


def startup() -> int:
    """``python bench/bench.py startup``: issue 38's first-call and edit-loop figures alone."""
    print(f"gtau startup bench on {os.cpu_count()} cores, {_cpu_name()}")
    if "--first-calls" not in sys.argv:
        bench_bindings()
        bench_single_sample(runs=5_000)
        for machine in (gt.Gantry3(), gt.Gantry5()):
            bench_rk4(machine)
    bench_startup()
    missed = [r for r in RESULTS if "MISSED" in r[2]]
    print(f"{len(missed)} target(s) missed" if missed else "all targets met")
    return 0


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "an unknown CPU"


if __name__ == "__main__":
    commands = {
        "latency": latency,
        "calibration": calibration,
        "identification": identification,
        "simd": simd,
        "compile": compile_time,
        "startup": startup,
    }
    sys.exit(commands[sys.argv[1]]() if sys.argv[1:2] and sys.argv[1] in commands else main())
