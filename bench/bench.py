"""`make bench`: the speed figures of the 3-DOF kernels, against their targets.

Figures are medians over several runs on a shared, noisy machine; baselines run in the same
process and are quoted as ratios. Targets are checked here, never in the tests.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import gtau_runtime as gt  # noqa: E402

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


def workspace_motion(machine, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(*machine.workspace[a], n) for a in ("x", "y", "z", "rx", "rz")[: machine.dof]])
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
    print(f"{machine.machine}: C single-sample call (plain C program, flags -O2 -fno-math-errno -ffp-contract=off):")
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    folder = machine.folder
    name = machine.machine
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "c_bench"
        flags = ["-std=c99", "-O2", "-fno-math-errno", "-ffp-contract=off", f"-DGTAU_MACHINE={name}"]
        flags += [f"-DGTAU_MACHINE_UPPER={name.upper()}", f"-DGTAU_DOF={machine.dof}", "-include", f"{name}.h"]
        sources = [str(ROOT / "bench" / "c_bench.c"), str(folder / f"{name}.c")]
        subprocess.run([cc, *flags, "-I", str(folder), *sources, "-o", str(exe), "-lm"], check=True)
        box = [str(v) for a in ("x", "y", "z", "rx", "rz")[: machine.dof] for v in machine.workspace[a]]
        done = subprocess.run([str(exe), "4096", "1000000", "7", *box], check=True, capture_output=True, text=True)
    values = [float(line.split()[1]) for line in done.stdout.splitlines() if line.startswith("ns_per_call")]
    value = statistics.median(values)
    report(f"ns per call, median of 7 [{min(values):.0f}..{max(values):.0f}]", f"{value:.1f} ns", target(value, limit))


def bench_operations(machine) -> None:
    print(f"{machine.machine}: operations per sample (manifest, after CSE):")
    manifest = json.loads((machine.folder / "manifest.json").read_text())
    for name, kernel in manifest["machines"][machine.machine]["kernels"].items():
        report(f"{machine.machine}.{name}", f"{kernel['operations']} ops", "")


THREE_DOF_ONLY = """
import sys
sys.path.insert(0, {root!r})
from pathlib import Path
from codegen.emit.backends import BACKENDS, render_backend
from codegen.emit.lower import lower
from codegen.generate import _header, _machine_context
from codegen.geometry import load_geometry
from codegen.machines import derive_gantry3
geometry = load_geometry(Path({root!r}) / "geometry" / "gantry_tau.toml")
machine = derive_gantry3(geometry)
lowered = [lower(machine.model.graph, spec) for spec in machine.kernels]
context = {{"header": _header(geometry), "geometry": {{"name": "", "file": "", "sha256": ""}}}}
context["machine"] = _machine_context(geometry, machine)
for backend in BACKENDS:
    render_backend(backend, context, lowered)
"""


def bench_generate_3dof() -> None:
    print("3-DOF kernels alone (derivation, CSE, emission; fresh interpreter each run):")
    command = [sys.executable, "-c", THREE_DOF_ONLY.format(root=str(ROOT))]
    seconds, _ = median_time(lambda: subprocess.run(command, check=True, capture_output=True), 3)
    report("derive + lower + render gantry3: median of 3", f"{seconds:.1f} s", target(seconds, 30.0))


def main() -> int:
    print(f"gtau bench on {os.cpu_count()} cores; Numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} threads")
    for machine, numba_limit, c_limit in ((gt.Gantry3(), 150.0, 300.0), (gt.Gantry5(), 400.0, 800.0)):
        bench_operations(machine)
        numba_ns = bench_numba(machine, 1_000_000, numba_limit)
        bench_lambdify(machine, numba_ns, 50_000)
        bench_c(machine, c_limit)
    bench_import()
    bench_generate_3dof()
    bench_generate()
    missed = [r for r in RESULTS if "MISSED" in r[2]]
    print(f"{len(missed)} target(s) missed" if missed else "all targets met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
