"""The gtau command line: generation, the kernels on data files, identification, plots.

    gtau generate [--geometry FILE] [--out DIR]     derive and emit a kernel folder (--machine, --backend)
    gtau check [--geometry FILE ...] [--out DIR]    fail (exit 1) when generated/ is stale
    gtau build-c [--geometry FILE] [--out DIR]      compile the C kernels (--out: a library to link)
    gtau ik FILE -o OUT                             task poses -> actuator positions
    gtau fk FILE -o OUT                             actuator positions -> task poses
    gtau id FILE -o OUT                             motion -> actuator forces (inverse dynamics)
    gtau identify DATA... [--validate FILE] [--disconnected FILE] [--known FILE]   identification report
    gtau excite -o OUT                              an optimized excitation trajectory
    gtau workspace [-o OUT]                         reachability and conditioning over a grid
    gtau calibrate FILE -o AS_BUILT.toml            kinematic calibration from tracker measurements
    gtau plot forces|estimates|workspace|machine    figures (PNG or SVG)
    gtau export mjcf|picture -o OUT                 the machine as a MuJoCo model (MJCF), or its picture

Data files are CSV, Parquet or NPZ (``gtau_runtime.tables``): columns named as below, each
header optionally with its unit in brackets (``q1 [m]``); SI units only.

* task poses: ``X, Y, Z`` (m) and on the 5-DOF machine ``rX, rZ`` (rad); rates ``Xd, Yd, Zd,
  rXd, rZd`` (m/s, rad/s); accelerations ``Xdd, ..., rZdd`` (m/s^2, rad/s^2);
* actuators: ``q1..qn`` (m), ``qd1..qdn`` (m/s), ``qdd1..qddn`` (m/s^2), forces ``tau1..taun`` (N);
* calibration measurements: encoder readings ``q1..qn`` (m) and the measured TCP ``X, Y, Z`` (m);
* ``rY`` (rad) the platform rotation, ``ok`` (1 or 0) with ``--errors mask``, ``t`` (s) passed through.

Bad usage and bad input exit with status 2 and a one-line reason, checked before long work where
it can be: an output that cannot be written (no such directory, a directory, a name too long) is
refused before the computation; a failed write (full disk, file-size limit, no permission) is one
line naming the file and leaves no partial file. Limits on the size of the work (memory):

* ``gtau workspace``: at most ``WORKSPACE_MAX_POINTS`` (2 000 000) grid poses in memory
  (``--resolution`` 125); with ``--workers`` at most ``WORKSPACE_MAX_POINTS_CLUSTER`` (10^9,
  ``--resolution`` 1000); ``gtau plot workspace``: at most 2 000 000 poses (``--resolution`` 1414);
* ``gtau excite``: at most ``EXCITE_MAX_SAMPLES`` (2 000 000) output samples (``--rate`` × duration).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gtau_runtime import __version__, _generated, parameters
from gtau_runtime._extras import MissingExtra, require
from gtau_runtime.tables import FORMATS, atomic_write, check_output, read_columns, vector_columns, write_table

if TYPE_CHECKING:  # the identification extra is imported by the commands that use it
    from gtau_runtime.identification.excitation import ExcitationRun, FourierTrajectory

MACHINES = ("gantry3", "gantry5")
WORKSPACE_MAX_POINTS = 2_000_000
"""Grid poses of ``gtau workspace`` (in memory, ~1.7 kB each) and ``gtau plot workspace``."""
WORKSPACE_MAX_POINTS_CLUSTER = 10**9
"""Grid poses of ``gtau workspace --workers`` (swept in slabs; bounded by the time it takes)."""
EXCITE_MAX_SAMPLES = 2_000_000
"""Output samples of ``gtau excite`` (``--rate`` × the duration of the period or run)."""
PLOT_FORMATS = (".png", ".svg")
TASK_UNITS = {"X": "m", "Y": "m", "Z": "m", "rX": "rad", "rZ": "rad"}
RATE_UNITS = {"m": ("m/s", "m/s^2"), "rad": ("rad/s", "rad/s^2")}


class UsageError(Exception):
    """Bad usage: printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``gtau ik: error: ... (see gtau ik --help)``) and exit 2."""

    def error(self, message: str):
        """Raise the one-line ``UsageError`` instead of printing the usage and exiting."""
        raise UsageError(f"{self.prog}: error: {message} (see {self.prog} --help)")


# -- helpers --------------------------------------------------------------------------------
def _machine(args):
    import gtau_runtime as gt

    cls = gt.Gantry3 if args.machine == "gantry3" else gt.Gantry5
    return cls(geometry=args.geometry, backend=args.backend, kernels=args.kernels)


def task_units(dof: int) -> dict[str, str]:
    """Task coordinate columns of a machine -> unit."""
    return dict(list(TASK_UNITS.items())[:dof])


def task_rate_units(dof: int, order: int) -> dict[str, str]:
    """``Xd``.. (order 1) or ``Xdd``.. (order 2) -> unit."""
    suffix = "d" * order
    return {f"{name}{suffix}": RATE_UNITS[unit][order - 1] for name, unit in task_units(dof).items()}


def _stack(columns: dict[str, np.ndarray], names) -> np.ndarray:
    return np.column_stack([columns[n] for n in names])


def _with_time(columns: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    if "t" in columns:
        return {"t": columns["t"]}, {"t": "s"}
    return {}, {}


def _written(path, write):
    """``write()`` (which writes ``path``), an ``OSError`` of the file system (full disk, a file-size
    limit, no permission) as a ValueError naming the file (one line)."""
    try:
        return write()
    except OSError as err:
        raise ValueError(f"{path}: cannot be written: {err.strerror or err}") from None


def _output(args, out: dict[str, np.ndarray], units: dict[str, str]) -> int:
    path = _written(args.output, lambda: write_table(args.output, out, units))
    rows = len(next(iter(out.values())))
    print(f"wrote {path}: {rows} rows, columns {', '.join(out)}")
    return 0


def _read_parameters(path: str | None, option: str = "--params") -> dict[str, float] | None:
    """``--params FILE`` (or ``option``): a parameter file (``gtau identify -o params.toml``) or a
    TOML (``.toml``) or JSON table name -> value (SI units), in TOML perhaps in one table
    (``[known]``): ``parameters.read_params``, JSON for any suffix but ``.toml``."""
    if path is None:
        return None
    return parameters.read_params(path, option, suffix_checked=False)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) atomically (``tables.atomic_write``)."""
    return atomic_write(path, lambda stream: stream.write(text.encode("utf-8")))


# -- generate, check ------------------------------------------------------------------------
def _codegen():
    """The build-time pipeline (``codegen``, installed with ``gtau[codegen]``)."""
    require("codegen", "gtau generate")
    import codegen.generate as generate

    return generate


class StageDisplay:
    """Live progress of a generation: the running step on one rewritten line (on a terminal),
    and a line per finished step with its time."""

    def __init__(self, stream=None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.live = self.stream.isatty()

    def __call__(self, machine: str, step: str, seconds: float | None) -> None:
        clear = "\r\x1b[K" if self.live else ""
        if seconds is None:
            if self.live:
                self.stream.write(f"{clear}  {machine:<8s} {step} ...")
        else:
            self.stream.write(f"{clear}  {machine:<8s} {step:<40s} {seconds:8.2f} s\n")
        self.stream.flush()


def _default_kernel_folder(geometry: Path) -> Path:
    """Where ``gtau generate`` writes without ``--out``: beside the geometry file; for a packaged
    geometry its folder of packaged kernels in a checkout (``generated/<stem>``), and nothing
    inside an installed package (a UsageError asking for ``--out``)."""
    packaged = _generated.packaged_geometry_dir().resolve()
    if geometry.resolve().parent == packaged:
        if _generated.checkout_root() is not None:
            return _generated.packaged_kernels_root() / geometry.stem
        raise UsageError(
            f"gtau generate: error: {geometry.name} is a packaged geometry: give --out DIR "
            "(nothing is written into the installed package), or copy the file and generate beside the copy"
        )
    return _generated.beside(geometry)


def run_generate(args) -> int:
    """``gtau generate``: derive and emit, with the live stage display and the kernel table."""
    generate = _codegen()
    geometry = _generated.geometry_path(args.geometry)
    out = Path(args.out) if args.out else _default_kernel_folder(geometry)
    machines = None if args.machine == "all" else [args.machine]
    report = generate.Report(progress=StageDisplay())
    start = time.perf_counter()
    fresh = args.force or not generate.up_to_date(geometry, out, machines)
    folder = generate.generate(
        geometry, out.parent, verbose=False, report=report, machines=machines, folder=out, force=fresh
    )
    total = time.perf_counter() - start
    if fresh:
        print(f"{'machine':<10s} {'kernel':<30s} {'operations':>10s} {'seconds':>8s}")
        for machine, kernel, operations, seconds in report.rows:
            print(f"{machine:<10s} {kernel:<30s} {operations:>10d} {seconds:>8.2f}")
        kernels, operations = len(report.rows), sum(r[2] for r in report.rows)
        print(f"{'total':<10s} {f'{kernels} kernels':<30s} {operations:>10d} {total:>8.2f}")
    else:
        print(f"{folder} is up to date with {geometry} and the generator: not derived again (--force does)")
    if args.backend in ("native", "all"):
        from gtau_runtime import _native

        start = time.perf_counter()
        built = _native.build_all(folder, progress=_progress)
        names = ", ".join(p.name for p in built)
        print(f"built {len(built)} native module(s) in {time.perf_counter() - start:.1f} s: {names}")
    if args.backend in ("c", "all"):
        for machine in _generated.load_manifest(folder)["machines"]:
            print(f"built {_generated.build_c_library(folder, machine)}")
    print(f"{'generated' if fresh else 'ready'}: {folder} from {geometry}")
    return 0


def _progress(message: str) -> None:
    """A step of a long build on standard error, when it is a terminal."""
    if sys.stderr.isatty():
        print(f"  {message}", file=sys.stderr, flush=True)


def run_check(args) -> int:
    """``gtau check``: 0 when generated/ matches the generator, 1 (with a diff) when stale."""
    generate = _codegen()
    if not generate.CHECKOUT and not (args.out and args.geometry):
        raise UsageError("gtau check: error: outside a gtau checkout give --geometry FILE and --out DIR")
    out = Path(args.out) if args.out else generate.DEFAULT_OUT
    paths = [Path(p) for p in args.geometry] if args.geometry else None
    paths = paths or generate.committed_geometries(out, generate.ROOT / "geometry")
    return generate.check(paths, out)


def run_build_c(args) -> int:
    """``gtau build-c``: without ``--out`` the cached shared libraries the runtime's C backend
    loads; with ``--out DIR`` a C library package (``c_package.build_c_package``) in DIR."""
    folder, _ = _generated.kernel_folder(args.geometry, args.kernels)
    machines = None if args.machine == "all" else [args.machine]
    try:
        if args.out is None:
            for machine in machines or _generated.load_manifest(folder)["machines"]:
                print(f"built {_generated.build_c_library(folder, machine)}")
            return 0
        from gtau_runtime.c_package import CompileError, build_c_package

        built = build_c_package(folder, Path(args.out), machines)
    except CompileError as err:
        raise ValueError(err.brief()) from None
    except RuntimeError as err:  # no compiler, or the cached build's compile failed
        raise ValueError(str(err)) from None
    geometry = built["geometry"]
    print(f"built {built['prefix']}: {', '.join(built['machines'])} (geometry {geometry['name']}, {geometry['file']})")
    for machine, files in built["machines"].items():
        print(f"  {machine}: {files['header']}, {files['shared']}, {files['static']}, {files['pkgconfig']}")
    print(f"  CMake: find_package(gantry_tau) with CMAKE_PREFIX_PATH={built['prefix']}")
    return 0


# -- kernels on files -------------------------------------------------------------------------
def run_ik(args) -> int:
    """``gtau ik``: X, Y, Z[, rX, rZ] (m, rad) -> q1..qn (m), rY (rad)[, phi_*, theta_* (rad)][, ok]."""
    m = _machine(args)
    units = task_units(m.dof)
    columns = read_columns(args.file, units, {"t": "s"})
    x = _stack(columns, units)
    if args.errors == "mask":
        ik, ok = m.inverse_kinematics(x, full=True, errors="mask")
    else:
        ik, ok = m.inverse_kinematics(x, full=True), None
    out, out_units = _with_time(columns)
    for i, name in enumerate(vector_columns("q", m.dof)):
        out[name], out_units[name] = ik.q[:, i], "m"
    out["rY"], out_units["rY"] = ik.rY, "rad"
    if args.full:
        for angle, values in (("phi", ik.phi), ("theta", ik.theta)):
            for k, link in enumerate(m.links):
                out[f"{angle}_{link}"], out_units[f"{angle}_{link}"] = values[:, k], "rad"
    if ok is not None:
        out["ok"], out_units["ok"] = ok.astype(np.float64), "1"
    return _output(args, out, out_units)


def run_fk(args) -> int:
    """``gtau fk``: q1..qn (m) -> X, Y, Z[, rX, rZ] (m, rad), rY (rad)[, ok]."""
    m = _machine(args)
    names = vector_columns("q", m.dof)
    columns = read_columns(args.file, dict.fromkeys(names, "m"), {"t": "s"})
    q = _stack(columns, names)
    fk = m.forward_kinematics(q, full=True, errors=args.errors, warm_start=not args.cold)
    out, out_units = _with_time(columns)
    for i, (name, unit) in enumerate(task_units(m.dof).items()):
        out[name], out_units[name] = fk.x[:, i], unit
    out["rY"], out_units["rY"] = fk.rY, "rad"
    if args.errors == "mask":
        out["ok"], out_units["ok"] = fk.ok.astype(np.float64), "1"
    return _output(args, out, out_units)


def run_id(args) -> int:
    """``gtau id``: task motion (X.., Xd.., Xdd..) or actuator motion (q, qd, qdd) -> tau1..taun (N)."""
    m = _machine(args)
    params = _read_parameters(args.params)
    table_units = {
        **task_units(m.dof),
        **task_rate_units(m.dof, 1),
        **task_rate_units(m.dof, 2),
        **{n: "m" for n in vector_columns("q", m.dof)},
        **{n: "m/s" for n in vector_columns("qd", m.dof)},
        **{n: "m/s^2" for n in vector_columns("qdd", m.dof)},
    }
    columns = read_columns(args.file, {}, {"t": "s", **table_units})
    joint = [vector_columns(g, m.dof) for g in ("q", "qd", "qdd")]
    task = [list(task_units(m.dof)), list(task_rate_units(m.dof, 1)), list(task_rate_units(m.dof, 2))]
    if all(n in columns for group in task for n in group):
        x, xd, xdd = (_stack(columns, group) for group in task)
        tau = m.inverse_dynamics(
            x, xd, xdd, params=params, parameterization=args.parameterization, friction=args.friction
        )
    elif all(n in columns for group in joint for n in group):
        if args.parameterization != "named":
            raise ValueError("--parameterization barycentric needs the task motion columns (X.., Xd.., Xdd..)")
        tau = m.inverse_dynamics_joint(
            *(_stack(columns, group) for group in joint), params=params, friction=args.friction
        )
    else:
        wanted = ", ".join(task[0] + task[1] + task[2])
        raise ValueError(
            f"{args.file}: needs the task motion ({wanted}) or the actuator motion (q, qd, qdd 1..{m.dof})"
        )
    out, out_units = _with_time(columns)
    for i, name in enumerate(vector_columns("tau", m.dof)):
        out[name], out_units[name] = tau[:, i], "N"
    return _output(args, out, out_units)


# -- identification -----------------------------------------------------------------------------
def _identification(args):
    """(machine, estimation runs, validation experiment or None, result)."""
    from gtau_runtime import identification as gid

    m = _machine(args)
    if not 0.0 <= args.holdout < 1.0:
        raise UsageError(f"gtau {args.command}: error: --holdout must lie in [0, 1), got {args.holdout}")
    if args.holdout and args.validate:
        raise UsageError(f"gtau {args.command}: error: --holdout and --validate exclude each other")
    options = {"cutoff": args.cutoff, "period": args.period}
    runs = [gid.load_experiment(path, m.dof, **options) for path in args.data]
    runs += [gid.load_experiment(path, m.dof, disconnected=True, **options) for path in args.disconnected or ()]
    validation = gid.load_experiment(args.validate, m.dof, **options) if args.validate else None
    if args.holdout:
        runs[0], validation = runs[0].split(1.0 - args.holdout)
    result = gid.identify(
        m,
        runs,
        method=args.method,
        friction=args.friction,
        parameterization=args.parameterization,
        regularization=args.regularization,
        known=_read_parameters(args.known, "--known"),
        decimate=args.decimate,
    )
    return m, runs, validation, result


REPORT_SUFFIXES = (".md", ".txt")
"""``gtau identify -o``: the suffixes of a report (a parameter file's: ``parameters.SUFFIXES``)."""


def run_identify(args) -> int:
    """``gtau identify``: the Markdown identification report (and the fit on validation data)."""
    m, runs, validation, result = _identification(args)
    text = result.report()
    if validation is not None:
        try:  # e.g. validation forces without spread: no fit to compute, refused by name
            fitted = result.validate(validation)
        except ValueError as err:
            option = f"--holdout {args.holdout:g}" if args.holdout else f"--validate {args.validate}"
            raise ValueError(f"{option}: {err}") from None
        fits = ", ".join(f"{a} {v:.2f} %" for a, v in fitted.items())
        where = f"last {args.holdout:.0%} of the samples" if args.holdout else f"{args.validate}"
        text += f"\nValidation fit ({where}): {fits}\n"
    if args.output and Path(args.output).suffix.lower() in parameters.SUFFIXES:
        sys.stdout.write(text)
        print(f"wrote {_written(args.output, lambda: result.write(args.output))}")
    elif args.output:
        if Path(args.output).suffix.lower() not in REPORT_SUFFIXES:
            raise ValueError(
                f"-o: {args.output}: unknown suffix {Path(args.output).suffix or '(none)'!r}: a report is "
                f"{', '.join(REPORT_SUFFIXES)}, a parameter file {', '.join(parameters.SUFFIXES)}"
            )
        print(f"wrote {_written(args.output, lambda: write_text(args.output, text))}")
    else:
        sys.stdout.write(text)
    return 0


def run_calibrate(args) -> int:
    """``gtau calibrate``: the as-built geometry file (and a Markdown report) from a file of
    encoder readings q1..qn and measured TCP positions X, Y, Z."""
    from gtau_runtime import calibration

    for path in (args.output, args.report):
        if path is not None:
            check_output(path, None)
    m = _machine(args)
    readings = vector_columns("q", m.dof)
    columns = read_columns(args.data, {**dict.fromkeys(readings, "m"), "X": "m", "Y": "m", "Z": "m"})
    q = np.column_stack([columns[c] for c in readings])
    x = np.column_stack([columns[c] for c in ("X", "Y", "Z")])
    known = _read_parameters(args.known, "--known")
    result = calibration.calibrate(
        m, q, x, known=known, track_directions=args.track_directions, sigma=args.sigma, max_std=args.max_std
    )
    print(f"wrote {_written(args.output, lambda: result.write_geometry(args.output))}")
    text = result.report()
    if args.report:
        print(f"wrote {_written(args.report, lambda: write_text(args.report, text))}")
    else:
        sys.stdout.write(text)
    return 0


def run_excite(args) -> int:
    """``gtau excite``: an optimized Fourier excitation, task and actuator motion: one period of
    the periodic series (default), or with ``--periods N`` the run to command, from rest at the
    centre: a ramp-in (``--ramp`` s, default automatic), N whole periods, a ramp-out to rest.
    Progress of the optimization on standard error."""
    from gtau_runtime import identification as gid

    if args.periods is not None and args.periods < 1:
        raise UsageError(f"gtau excite: error: --periods must be at least 1, got {args.periods}")
    if args.ramp is not None and not (np.isfinite(args.ramp) and args.ramp > 0):
        raise UsageError(f"gtau excite: error: --ramp must be a positive number of seconds, got {args.ramp}")
    if not (np.isfinite(args.rate) and args.rate > 0):
        raise UsageError(f"gtau excite: error: --rate must be a positive number of Hz, got {args.rate}")
    if np.isfinite(args.period) and args.period > 0:  # else refused by the optimizer, before it starts
        shortest = args.period * (args.periods or 1) + 2 * (args.ramp or 0.0)
        _check_samples(shortest, args.rate)

    def progress(start: int, iteration: int, condition: float) -> None:
        if iteration == 1 or iteration % 25 == 0:
            print(
                f"gtau excite: start {start + 1}/{args.starts}, iteration {iteration}: "
                f"best scaled condition number {condition:.4g}",
                file=sys.stderr,
                flush=True,
            )

    m = _machine(args)
    trajectory = gid.excitation.optimize(
        m,
        period=args.period,
        harmonics=args.harmonics,
        velocity=args.velocity,
        acceleration=args.acceleration,
        margin=args.margin,
        friction=args.friction,
        starts=args.starts,
        seed=args.seed,
        progress=progress,
    )
    print(f"scaled condition number of the base regressor: {trajectory.condition:.1f}")
    motion: FourierTrajectory | ExcitationRun
    if args.periods is None and args.ramp is None:
        motion = trajectory
        t = np.arange(0.0, trajectory.period, 1.0 / args.rate)
    else:
        motion = trajectory.run(periods=args.periods or 1, ramp=args.ramp)
        _check_samples(motion.duration, args.rate)  # the automatic ramp is known now
        t = motion.times(args.rate)
        start, end = motion.steady
        print(
            f"run from rest: ramp-in {motion.ramp:g} s, {motion.periods} period(s) over [{start:g}, {end:g}] s, "
            f"ramp-out {motion.ramp:g} s; {motion.duration:g} s in all"
        )
    x, xd, xdd = motion.task(t)
    q, qd, qdd = motion.sample(t)
    out, units = {"t": t}, {"t": "s"}
    for group, values, unit in (("q", q, "m"), ("qd", qd, "m/s"), ("qdd", qdd, "m/s^2")):
        for i, name in enumerate(vector_columns(group, m.dof)):
            out[name], units[name] = values[:, i], unit
    for names, values in ((task_units(m.dof), x), (task_rate_units(m.dof, 1), xd), (task_rate_units(m.dof, 2), xdd)):
        for i, (name, unit) in enumerate(names.items()):
            out[name], units[name] = values[:, i], unit
    return _output(args, out, units)


def _check_samples(duration: float, rate: float) -> None:
    """Refuse an output of more than ``EXCITE_MAX_SAMPLES`` samples (``duration`` s at ``rate`` Hz)."""
    samples = duration * rate
    if samples > EXCITE_MAX_SAMPLES:
        raise UsageError(
            f"gtau excite: error: --rate {rate:g} Hz over {duration:g} s makes {samples:.4g} samples; "
            f"at most {EXCITE_MAX_SAMPLES} (lower --rate or --periods)"
        )


# -- workspace ------------------------------------------------------------------------------------
def workspace_grid(m, resolution: int, bounds: dict | None = None, rx: float = 0.0, rz: float = 0.0) -> np.ndarray:
    """Task poses (resolution³, n) on a grid over the X, Y, Z search bounds (or ``bounds``)."""
    search = m.model["forward_kinematics"]["search_bounds"]
    box = {axis: tuple(search[i]) for i, axis in enumerate("xyz")}
    box.update(bounds or {})
    axes = [np.linspace(low, high, resolution) for low, high in (box[a] for a in "xyz")]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if m.platform_angles:
        fixed = {"rX": rx, "rZ": rz}
        grid = np.column_stack([grid, *(np.full(len(grid), fixed[a]) for a in m.platform_angles)])
    return grid


def run_workspace(args) -> int:
    """``gtau workspace``: reachable share and cond(dx/dq) over an X, Y, Z grid; the grid table."""
    if args.resolution < 2:
        raise UsageError(f"gtau workspace: error: --resolution must be at least 2, got {args.resolution}")
    if args.workers < 0:
        raise UsageError(
            f"gtau workspace: error: --workers must be 0 (in memory) or a number of workers, got {args.workers}"
        )
    for option, value in (("--rx", args.rx), ("--rz", args.rz)):
        if not np.isfinite(float(value)):
            raise UsageError(f"gtau workspace: error: {option} must be a finite angle in rad, got {value}")
    limit = WORKSPACE_MAX_POINTS_CLUSTER if args.workers else WORKSPACE_MAX_POINTS
    if args.resolution**3 > limit:
        largest = int(round(limit ** (1 / 3)))
        largest -= largest**3 > limit
        where = f"with {args.workers} workers" if args.workers else "in memory (--workers N for more)"
        raise UsageError(
            f"gtau workspace: error: --resolution {args.resolution} makes {args.resolution**3} grid poses; "
            f"at most {limit} {where}: --resolution {largest}"
        )
    m = _machine(args)
    if args.workers:
        return _workspace_on_cluster(m, args)
    x = workspace_grid(m, args.resolution, rx=args.rx, rz=args.rz)
    condition = m.condition_number(x)
    reachable = np.isfinite(condition)
    c = condition[reachable]
    best = x[reachable][int(np.argmin(c))] if c.size else None
    summary = (c.min(), f"{np.median(c):.3g}", c.max(), best) if c.size else None
    _print_workspace(
        f"{len(x)} poses ({args.resolution} per axis over the search bounds)",
        int(reachable.sum()),
        len(x),
        summary,
        m,
    )
    inside = reachable & _in_workspace_box(m, x)
    if summary is not None and inside.any():
        pose = x[inside][int(np.argmin(condition[inside]))]
        print(
            f"best conditioned pose in the workspace box: {', '.join(f'{v:.3f}' for v in pose)} "
            f"(condition {condition[inside].min():.3g})"
        )
    if args.output:
        out, units = {}, {}
        for i, (name, unit) in enumerate(task_units(m.dof).items()):
            out[name], units[name] = x[:, i], unit
        out["reachable"], units["reachable"] = reachable.astype(np.float64), "1"
        out["condition"], units["condition"] = condition, "1"
        return _output(args, out, units)
    return 0


def _workspace_on_cluster(m, args) -> int:
    """``gtau workspace --workers N``: the same grid swept on a local dask.distributed cluster;
    only reductions come back (no table), the median from the log10 histogram (0.01 decades)."""
    if args.output:
        raise UsageError("gtau workspace: error: --workers returns statistics only; leave out -o")
    import logging

    require("dask", "gtau workspace --workers")
    from distributed import Client, LocalCluster

    import gtau_runtime.dask as gd

    search = m.model["forward_kinematics"]["search_bounds"]
    bounds = {axis: tuple(search[i]) for i, axis in enumerate("xyz")}
    resolution = [args.resolution] * 3
    fixed = {"rX": args.rx, "rZ": args.rz}
    for angle in m.platform_angles:
        bounds[angle.lower()] = (fixed[angle], fixed[angle])
        resolution.append(1)
    cluster = LocalCluster(
        n_workers=args.workers, threads_per_worker=1, dashboard_address=None, silence_logs=logging.ERROR
    )
    with cluster, Client(cluster) as client:
        stats = gd.workspace_sweep(m, bounds=bounds, resolution=resolution, client=client)
    summary = None
    if stats.conditioned:
        median = f"{stats.quantile(0.5):.3g} (histogram)"
        summary = (stats.condition_min, median, stats.condition_max, stats.best_pose)
    grid = f"{stats.points} poses ({args.resolution} per axis over the search bounds), {args.workers} workers"
    _print_workspace(grid, stats.reachable, stats.points, summary, m)
    return 0


def _in_workspace_box(m, x: np.ndarray) -> np.ndarray:
    """(N,) whether each grid pose x (N, n) lies in the machine's ``[workspace]`` box."""
    box = np.array([m.workspace[a] for a in m.axes])
    return np.asarray(((x >= box[:, 0]) & (x <= box[:, 1])).all(axis=1))


def _print_workspace(grid: str, reachable: int, points: int, summary, m) -> None:
    """The workspace summary; ``summary`` = (min, median text, max, best pose) of cond(dx/dq) or
    None. A best pose outside the ``[workspace]`` box (the grid spans the search bounds) says so."""
    print(f"grid: {grid}")
    print(f"reachable: {reachable} ({100.0 * reachable / points:.1f} %)")
    if summary is not None:
        low, median, high, best = summary
        print(f"condition number of dx/dq: min {low:.3g}, median {median}, max {high:.3g}")
        outside = "" if _in_workspace_box(m, np.asarray(best)[None, :])[0] else " (outside the workspace box)"
        print(f"best conditioned pose: {', '.join(f'{v:.3f}' for v in best)}{outside}")


# -- plots ------------------------------------------------------------------------------------------
def run_plot(args) -> int:
    """``gtau plot forces|estimates|workspace|machine``: a PNG or SVG figure."""
    from gtau_runtime import plots

    if args.figure == "forces":
        with np.errstate(divide="ignore", invalid="ignore"):  # a fit of forces without spread: -inf or nan %
            m, runs, validation, result = _identification(args)
        data = validation if validation is not None else runs[0]
        model = result.predict(data)
        t = data.t if data.t is not None else np.arange(data.samples, dtype=float)
        title = f"{m!r}: {args.method}" + (", validation run" if validation is not None else "")
        figure = plots.forces(t, data.tau, model, actuators=m.actuators, title=title, residual=validation is not None)
    elif args.figure == "estimates":
        with np.errstate(divide="ignore", invalid="ignore"):
            _, _, _, result = _identification(args)
        figure = plots.estimates(result)
    elif args.figure == "workspace":
        if args.resolution**2 > WORKSPACE_MAX_POINTS:
            raise UsageError(
                f"gtau plot workspace: error: --resolution {args.resolution} makes {args.resolution**2} poses; "
                f"at most {WORKSPACE_MAX_POINTS}: --resolution {int(WORKSPACE_MAX_POINTS**0.5)}"
            )
        figure = plots.workspace(_machine(args), plane=args.plane, at=args.at, resolution=args.resolution)
    else:
        m = _machine(args)
        if len(args.pose) != m.dof:
            raise UsageError(f"gtau plot machine: error: --pose needs {m.dof} numbers ({', '.join(task_units(m.dof))})")
        figure = plots.machine(m, np.array(args.pose, dtype=float))
    print(f"wrote {_written(args.output, lambda: plots.save(figure, args.output))}")
    return 0


# -- export -----------------------------------------------------------------------------------------
def run_export(args) -> int:
    """``gtau export mjcf|picture``: the MuJoCo model of the machine (MJCF) or a rendered PNG."""
    if args.target == "picture":
        import os

        os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering: before mujoco is imported
    from gtau_runtime import export

    m = _machine(args)
    params = _read_parameters(args.params)
    if args.target == "mjcf":
        path = _written(args.output, lambda: export.mjcf(m, args.output, params=params, friction=args.friction))
        print(f"wrote {path}: {m.machine} on {m.geometry_name}, actuators {', '.join(m.actuators)}")
        return 0
    pose = None
    if args.pose is not None:
        if len(args.pose) != m.dof:
            raise UsageError(
                f"gtau export picture: error: --pose needs {m.dof} numbers ({', '.join(task_units(m.dof))})"
            )
        pose = np.array(args.pose, dtype=float)
    try:
        path = _written(
            args.output, lambda: export.picture(m, args.output, pose, params, width=args.width, height=args.height)
        )
    except RuntimeError as err:  # no offscreen OpenGL: MuJoCo's reason
        raise ValueError(str(err)) from None
    print(f"wrote {path}")
    return 0


# -- parser -------------------------------------------------------------------------------------------
def _machine_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--machine", choices=MACHINES, default="gantry3", help="3-DOF or 5-DOF (default gantry3)")
    parser.add_argument("--geometry", default=None, help="geometry file (default: the packaged gantry_tau geometry)")
    parser.add_argument(
        "--backend",
        choices=("native", "numba", "c", "numpy"),
        default="native",
        help="kernel backend (default native: the C kernels compiled once per geometry)",
    )
    parser.add_argument("--kernels", default=None, help="kernel folder (default: searched, see gtau generate)")


def _identification_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "data",
        nargs="+",
        help="experiment file(s): t, q1..qn, tau1..taun (CSV, Parquet, NPZ); several: one estimate",
    )
    parser.add_argument(
        "--disconnected",
        action="append",
        metavar="FILE",
        help="a run with the Tau structure disconnected (only the actuators move); repeatable",
    )
    parser.add_argument("--known", default=None, metavar="FILE", help="TOML/JSON name = value of parameters fixed")
    parser.add_argument("--validate", default=None, metavar="FILE", help="another recording: its fit is reported")
    parser.add_argument("--period", type=float, default=None, help="s: average whole periods of a periodic run")
    parser.add_argument("--decimate", type=int, default=None, help="parallel filtering and decimation by this factor")
    parser.add_argument(
        "--method",
        choices=("ols", "wls", "physical"),
        default="wls",
        help="least squares (ols), weighted per actuator (wls), or physically consistent (physical)",
    )
    parser.add_argument("--friction", default=None, help="e.g. coulomb+viscous (terms: viscous, coulomb, offset)")
    parser.add_argument(
        "--parameterization",
        choices=("named", "barycentric"),
        default="named",
        help="the parameters: the 19 of [inertial] and ma1.. (named), or ten per rigid body (barycentric)",
    )
    parser.add_argument("--regularization", type=float, default=0.0, help="toward nominal (physical only)")
    parser.add_argument("--cutoff", type=float, default=20.0, help="low-pass cutoff for q in Hz (default 20)")
    parser.add_argument("--holdout", type=float, default=0.0, help="fraction of the samples held out (0..1)")


def build_parser() -> Parser:
    """The argument parser of every command."""
    parser = Parser(prog="gtau", description=__doc__.splitlines()[0], formatter_class=argparse.RawTextHelpFormatter)
    parser.epilog = "\n".join(__doc__.splitlines()[2:14])
    parser.add_argument("--version", action="version", version=f"gtau {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    p = sub.add_parser("generate", help="derive and emit the kernels of a geometry into a kernel folder")
    p.add_argument("--geometry", default=None, help="geometry file (default: the packaged gantry_tau geometry)")
    p.add_argument(
        "--out", default=None, help="kernel folder, replaced as a whole (default: beside the geometry file, its name)"
    )
    p.add_argument("--machine", choices=(*MACHINES, "all"), default="all", help="the machines to generate")
    p.add_argument(
        "--backend",
        choices=("native", "numba", "c", "all"),
        default="native",
        help="what to build after generating: native (default) the runtime's native modules, numba nothing "
        "(its kernels compile on first use), c the C library, all both (each cached)",
    )
    p.add_argument(
        "--force", action="store_true", help="derive and emit even when the kernel folder is up to date (skipped)"
    )
    p.set_defaults(run=run_generate)

    p = sub.add_parser("check", help="exit 1 with a diff when the committed kernels are stale")
    p.add_argument("--geometry", action="append", help="geometry file(s) (default: every geometry/*.toml)")
    p.add_argument("--out", default=None, help="folder of the committed kernels (default generated/)")
    p.set_defaults(run=run_check)

    p = sub.add_parser("build-c", help="compile the C kernels: the runtime's cache, or with --out a library to link")
    p.add_argument("--geometry", default=None, help="geometry file (default: the packaged gantry_tau geometry)")
    p.add_argument(
        "--out", default=None, metavar="DIR", help="write a library package (lib/, include/, CMake, pkg-config) to DIR"
    )
    p.add_argument("--machine", choices=(*MACHINES, "all"), default="all", help="the machines to build")
    p.add_argument("--kernels", default=None, help="kernel folder (default: searched, see gtau generate)")
    p.set_defaults(run=run_build_c)

    for name, help_text, run in (
        ("ik", "inverse kinematics: X, Y, Z[, rX, rZ] -> q1..qn, rY", run_ik),
        ("fk", "forward kinematics: q1..qn -> X, Y, Z[, rX, rZ], rY", run_fk),
        ("id", "inverse dynamics: task (X.., Xd.., Xdd..) or actuator (q, qd, qdd) motion -> tau1..taun", run_id),
    ):
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("file", help="input table (CSV, Parquet or NPZ)")
        p.add_argument("-o", "--output", required=True, help="output table (.csv, .parquet or .npz)")
        _machine_options(p)
        if name in ("ik", "fk"):
            p.add_argument("--errors", choices=("raise", "mask"), default="raise", help="mask: NaN rows and ok = 0")
        if name == "ik":
            p.add_argument("--full", action="store_true", help="also the passive angles phi_A.., theta_A..")
        if name == "fk":
            p.add_argument("--cold", action="store_true", help="no warm start (unordered poses)")
        if name == "id":
            p.add_argument("--params", default=None, help="TOML or JSON: parameter name -> value (overrides)")
            p.add_argument(
                "--parameterization",
                choices=("named", "barycentric"),
                default="named",
                help="how --params names the parameters: named ([inertial], ma1..) or barycentric",
            )
            p.add_argument(
                "--friction",
                default=None,
                metavar="FILE",
                help="add the actuators' friction: a parameter file (gtau identify -o params.toml) or Fv1.., Fc1..",
            )
        p.set_defaults(run=run, formats=FORMATS)

    p = sub.add_parser(
        "identify", help="identify the parameters from an experiment: a Markdown report or a parameter file"
    )
    _identification_options(p)
    p.add_argument(
        "-o",
        "--output",
        default=None,
        help="report (.md, .txt) or parameter file (.toml, .json: estimates, σ, status, friction); "
        "default: the report on standard output",
    )
    _machine_options(p)
    p.set_defaults(run=run_identify)

    p = sub.add_parser("calibrate", help="kinematic calibration: the as-built geometry from TCP measurements")
    p.add_argument("data", help="measurements: q1..qn (encoder readings), X, Y, Z (measured TCP); CSV, Parquet, NPZ")
    p.add_argument("-o", "--output", required=True, help="the as-built geometry file to write (TOML)")
    p.add_argument("--report", default=None, help="Markdown report file (default: standard output)")
    p.add_argument("--known", default=None, metavar="FILE", help="TOML/JSON name = value of parameters held")
    p.add_argument("--track-directions", action="store_true", help="also estimate the tracks' directions")
    p.add_argument("--sigma", type=float, default=10e-6, help="m: the tracker's noise per axis (default 10e-6)")
    p.add_argument(
        "--max-std", type=float, default=1e-3, help="m, rad: hold parameters resolved worse than this (default 1e-3)"
    )
    _machine_options(p)
    p.set_defaults(run=run_calibrate)

    p = sub.add_parser("excite", help="optimize a periodic excitation trajectory (Fourier series)")
    p.add_argument("-o", "--output", required=True, help="trajectory table: t, q, qd, qdd, X.., Xd.., Xdd..")
    p.add_argument("--period", type=float, default=5.0, help="s (default 5)")
    p.add_argument("--harmonics", type=int, default=5, help="harmonics of the Fourier series per axis")
    p.add_argument("--velocity", type=float, default=1.0, help="limit per task axis, m/s (default 1)")
    p.add_argument("--acceleration", type=float, default=10.0, help="limit per task axis, m/s^2 (default 10)")
    p.add_argument("--margin", type=float, default=0.03, help="inside the workspace box, m (default 0.03)")
    p.add_argument("--friction", default=None, help="friction columns in the regressor, e.g. coulomb+viscous")
    p.add_argument("--starts", type=int, default=3, help="random starts of the optimizer")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    p.add_argument("--rate", type=float, default=1000.0, help="output sample rate, Hz (default 1000)")
    p.add_argument(
        "--periods",
        type=int,
        default=None,
        help="a run from rest: ramp-in, N whole periods, ramp-out to rest (default: one period, no ramps)",
    )
    p.add_argument(
        "--ramp", type=float, default=None, help="ramp-in and ramp-out of a run, s (default automatic; alone: 1 period)"
    )
    _machine_options(p)
    p.set_defaults(run=run_excite, formats=FORMATS)

    p = sub.add_parser("workspace", help="reachability and Jacobian conditioning over an X, Y, Z grid")
    p.add_argument("-o", "--output", default=None, help="table of the grid: X, Y, Z, reachable, condition")
    p.add_argument("--resolution", type=int, default=21, help="grid points per axis (default 21)")
    p.add_argument("--rx", type=float, default=0.0, help="rX of the 5-DOF machine, rad")
    p.add_argument("--rz", type=float, default=0.0, help="rZ of the 5-DOF machine, rad")
    p.add_argument("--workers", type=int, default=0, help="sweep on a local dask cluster of N workers (large grids)")
    _machine_options(p)
    p.set_defaults(run=run_workspace, formats=FORMATS)

    p = sub.add_parser("plot", help="figures: forces, estimates, workspace, machine")
    plot = p.add_subparsers(dest="figure", required=True, parser_class=Parser)
    for figure, help_text in (
        ("forces", "measured vs model actuator forces (thesis Fig. 6.2), the fit in the legend"),
        ("estimates", "identified base parameters with 95 %% confidence intervals"),
    ):
        q = plot.add_parser(figure, help=help_text, description=help_text.replace("%%", "%"))
        _identification_options(q)
        q.add_argument("-o", "--output", required=True, help="figure file (.png or .svg)")
        _machine_options(q)
        q.set_defaults(run=run_plot, formats=PLOT_FORMATS)
    q = plot.add_parser("workspace", help="workspace cross-section coloured by the Jacobian's condition number")
    q.add_argument("-o", "--output", required=True, help="figure file (.png or .svg)")
    q.add_argument("--plane", choices=("yz", "xz", "xy"), default="yz", help="the cross-section's plane")
    q.add_argument("--at", type=float, default=None, help="the third coordinate (default: workspace middle)")
    q.add_argument("--resolution", type=int, default=100, help="grid points per axis")
    _machine_options(q)
    q.set_defaults(run=run_plot, formats=PLOT_FORMATS)
    q = plot.add_parser("machine", help="3-D drawing of the machine at a pose (thesis Fig. 3.1)")
    q.add_argument("--pose", type=float, nargs="+", required=True, help="X Y Z [rX rZ] in m, rad")
    q.add_argument("-o", "--output", required=True, help="figure file (.png or .svg)")
    _machine_options(q)
    q.set_defaults(run=run_plot, formats=PLOT_FORMATS)

    p = sub.add_parser("export", help="the machine for MuJoCo: an MJCF model, or a rendered picture of it")
    targets = p.add_subparsers(dest="target", required=True, parser_class=Parser)
    q = targets.add_parser("mjcf", help="MJCF model (gtau_runtime.export): bodies, loop constraints, motors q1..qn")
    q.add_argument("-o", "--output", required=True, help="MJCF file (.xml)")
    q.add_argument("--params", default=None, help="TOML or JSON: parameter name -> value (overrides, ma1.. too)")
    q.add_argument(
        "--friction",
        default=None,
        metavar="FILE",
        help="the actuated joints' damping (Fv) and frictionloss (Fc): a parameter file (gtau identify -o)",
    )
    _machine_options(q)
    q.set_defaults(run=run_export, formats=(".xml",))
    q = targets.add_parser("picture", help="the exported machine rendered offscreen by MuJoCo (MUJOCO_GL=egl)")
    q.add_argument("-o", "--output", required=True, help="picture file (.png)")
    q.add_argument("--pose", type=float, nargs="+", default=None, help="X Y Z [rX rZ] in m, rad (default: centre)")
    q.add_argument("--params", default=None, help="TOML or JSON: parameter name -> value (overrides)")
    q.add_argument("--width", type=int, default=960, help="pixels (default 960)")
    q.add_argument("--height", type=int, default=720, help="pixels (default 720)")
    _machine_options(q)
    q.set_defaults(run=run_export, formats=(".png",))
    _complete_help(parser)
    return parser


def _complete_help(parser: argparse.ArgumentParser) -> None:
    """Every command's description (its one-line help where it has none) and every option's
    default in its help text (where the text does not say it already), through the subcommands."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help for choice in action._choices_actions}
            for name, child in action.choices.items():
                if child.description is None and helps.get(name):
                    child.description = str(helps[name]).replace("%%", "%")
                _complete_help(child)
        elif action.option_strings and action.help not in (None, argparse.SUPPRESS):
            default = action.default
            shown = default not in (None, False, argparse.SUPPRESS) and not isinstance(default, bool)
            if shown and "default" not in action.help:
                action.help = f"{action.help} (default {default})"


def main(argv: list[str] | None = None) -> int:
    """Run ``gtau``; returns the exit status (0 ok, 1 stale kernels, 2 bad usage or input)."""
    parser = build_parser()
    args = None
    try:
        args = parser.parse_args(argv)
        if getattr(args, "output", None) is not None:  # before the work: a path that cannot be written
            check_output(args.output, getattr(args, "formats", None))
        return args.run(args)
    except UsageError as err:
        print(err, file=sys.stderr)
        return 2
    except MissingExtra as err:  # an optional part not installed: the extra to install
        print(_one_line(args, err), file=sys.stderr)
        return 2
    except ValueError as err:
        print(_one_line(args, err), file=sys.stderr)
        return 2
    except OSError as err:  # the safety net: a file or the system refused
        where = f"{err.filename}: " if err.filename else ""
        print(_one_line(args, f"{where}{err.strerror or err}"), file=sys.stderr)
        return 2
    except MemoryError:
        print(_one_line(args, "out of memory (a smaller problem: fewer samples, a coarser grid)"), file=sys.stderr)
        return 2


def _one_line(args, message) -> str:
    """``gtau <command>: error: <message>`` on one line."""
    text = " ".join(line.strip() for line in str(message).splitlines() if line.strip())
    return f"gtau {getattr(args, 'command', '')}: error: {text}".replace("gtau : ", "gtau: ")


if __name__ == "__main__":
    sys.exit(main())
