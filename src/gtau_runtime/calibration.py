"""Kinematic calibration: from laser-tracker measurements of the TCP to the as-built geometry.

The model is the generated kernel ``calibration_residuals`` (``codegen/calibration.py``): the six
loop-closure constraints of the as-built machine, its geometry a runtime vector of *calibration
parameters* (joint positions, link lengths, encoder offsets, track directions; names and
nominal values in the manifest), the platform pose all six coordinates ``(X, Y, Z, rX, rY,
rZ)`` (m, rad; R = Rx(rX)·Rz(rZ)·Ry(rY)), with exact Jacobians in the pose and the parameters.

``calibrate`` fits the parameters to measured TCP positions by Levenberg–Marquardt, the per-pose
orientations eliminated as nuisance unknowns: each pose is solved from its encoder readings
(Newton on the six constraints), and the TCP's sensitivity to the parameters follows from the
implicit function theorem, ``d pose/d theta = -(dr/d pose)^-1 · dr/d theta``. Only the base
parameters are estimated (``identification.base``: pivoted QR of the column-scaled sensitivity
at the solution); the others are combinations of them, or have no effect, and keep their values.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from gtau_runtime.identification._inputs import describe, flag, positive_number, real_number, short, whole_number
from gtau_runtime.identification.base import BaseParameters, base_parameters
from gtau_runtime.identification.regression import check_model
from gtau_runtime.machine import _as_samples

if TYPE_CHECKING:
    from gtau_runtime.machine import GantryMachine

KERNEL = "calibration_residuals"
POSE = ("X", "Y", "Z", "rX", "rY", "rZ")
RESIDUAL_TOLERANCE = 1e-13
"""A pose (or a command) is solved when every constraint residual is below this (m^2)."""
NEWTON_ITERATIONS = 30
MAX_STEP = 0.5
"""A Newton step longer than this (m, rad) in any unknown abandons the sample (no solution near)."""


def parameter_names(model: GantryMachine) -> tuple[str, ...]:
    """The calibration parameters of ``model``'s machine, in the kernel's order."""
    return tuple(p["name"] for p in model.model["calibration"]["parameters"])


def nominal_parameters(model: GantryMachine) -> dict[str, float]:
    """The calibration parameters of the geometry the kernels were generated from (m, rad)."""
    return {p["name"]: float(p["nominal"]) for p in model.model["calibration"]["parameters"]}


def parameter_vector(model: GantryMachine, params: Mapping[str, float] | None = None) -> np.ndarray:
    """The parameter vector (P,): the nominal values, overridden by name from ``params``."""
    check_model(model)
    values = nominal_parameters(model)
    if params is not None and not isinstance(params, Mapping):
        raise ValueError(f"params: expected a mapping of calibration parameter names to values, got {describe(params)}")
    for name, value in (params or {}).items():
        if not isinstance(name, str) or name not in values:
            raise ValueError(f"params: unknown calibration parameter {short(name)} (see calibration.parameter_names)")
        values[name] = real_number(f"params: {name}", value, "a finite number (m, rad)")
    return np.array(list(values.values()))


def constraints(
    model: GantryMachine, q: np.ndarray, pose: np.ndarray, geometry: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The six residuals (N, 6) in m^2 of readings q (N, n) at poses (N, 6) on the machine
    ``geometry`` (P,), with their Jacobians in the pose (N, 6, 6) and in the parameters (N, 6, P)."""
    inputs = {
        "q": np.ascontiguousarray(q, dtype=np.float64),
        "pose": np.ascontiguousarray(pose, dtype=np.float64),
        "geometry": np.ascontiguousarray(geometry, dtype=np.float64),
    }
    out, _ = model._execute(KERNEL, inputs)
    return out["residual"], out["pose_jacobian"], out["geometry_jacobian"]


def offset_columns(model: GantryMachine) -> list[int]:
    """Indices of the encoder offsets q1.offset .. qn.offset in the parameter vector: the residuals'
    derivatives in them are those in the readings (reading and offset enter as their sum)."""
    names = parameter_names(model)
    return [names.index(f"q{i + 1}.offset") for i in range(model.dof)]


def newton(system: Callable, unknowns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Newton on six equations per sample from ``unknowns`` (N, 6); ``system(index, u)`` returns
    the residuals (k, 6) and their Jacobian (k, 6, 6) of the samples ``index`` at ``u`` (k, 6).
    Returns (u, solved (N,)); u is NaN where unsolved (a singular Jacobian, a step longer than
    ``MAX_STEP``, or no convergence in ``NEWTON_ITERATIONS``)."""
    u = np.array(unknowns, dtype=np.float64)
    solved = np.zeros(u.shape[0], bool)
    active = np.asarray(np.isfinite(u).all(axis=1))
    for _ in range(NEWTON_ITERATIONS + 1):
        index = np.flatnonzero(active)
        if not index.size:
            break
        r, jacobian = system(index, u[index])
        done = np.abs(r).max(axis=1) <= RESIDUAL_TOLERANCE
        solved[index[done]] = True
        active[index[done]] = False
        moving = index[~done]
        if not moving.size:
            break
        step = np.full((moving.size, 6), np.nan)
        regular = np.abs(np.linalg.det(jacobian[~done])) > 0
        with np.errstate(all="ignore"):
            if regular.any():
                step[regular] = np.linalg.solve(jacobian[~done][regular], -r[~done][regular][..., None])[..., 0]
        u[moving] += step
        active[moving] = np.isfinite(step).all(axis=1) & (np.abs(step).max(axis=1) <= MAX_STEP)
    u[~solved] = np.nan
    return u, solved


def seed_poses(model: GantryMachine, q: np.ndarray, geometry: np.ndarray) -> np.ndarray:
    """Six-coordinate poses (N, 6) of the model's machine at the true positions q + offsets
    (its forward kinematics, which reads them with its own encoder offsets; NaN where it finds none)."""
    readings = q + geometry[offset_columns(model)] - model.encoder_offsets
    with np.errstate(all="ignore"):  # the numpy backend's FK warns far outside the workspace: masked (NaN) rows
        result = model.forward_kinematics(readings, full=True, errors="mask")
    x = np.atleast_2d(result.x)
    pose = np.zeros((x.shape[0], 6))
    pose[:, :3] = x[:, :3]
    pose[:, 4] = result.rY
    if model.dof == 5:
        pose[:, 3], pose[:, 5] = x[:, 3], x[:, 4]
    return pose


def solve_poses(
    model: GantryMachine, q: np.ndarray, geometry: np.ndarray, guess: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Poses (N, 6) of readings q (N, n) on the machine ``geometry``: Newton on the six
    constraints from ``guess`` (default ``seed_poses``). Returns (pose, solved (N,))."""

    def system(index, pose):
        r, pose_jacobian, _ = constraints(model, q[index], pose, geometry)
        return r, pose_jacobian

    return newton(system, seed_poses(model, q, geometry) if guess is None else guess)


def free_angles(model: GantryMachine) -> list[int]:
    """The pose angles (indices into ``POSE``) that are no task coordinates of ``model``: the
    unknowns, with the readings, of the inverse kinematics."""
    return [k for k, name in enumerate(POSE) if k >= 3 and name not in model.coordinates]


def solve_commands(model: GantryMachine, x: np.ndarray, geometry: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Encoder readings (N, n) that put the machine ``geometry`` at task coordinates x (N, n):
    Newton on the six constraints in the readings and the free angles, from the nominal model's
    closed form. Returns (readings, solved (N,)); NaN rows where unsolved."""
    n = model.dof
    angles = free_angles(model)
    task = [POSE.index(a) for a in model.coordinates]
    offsets = offset_columns(model)
    with np.errstate(all="ignore"):  # (as in seed_poses) unreached samples are masked
        nominal, reached = model.inverse_kinematics(x, full=True, errors="mask")
    start = np.full((x.shape[0], 6), np.nan)
    start[:, :n] = np.atleast_2d(nominal.q) + model.encoder_offsets - geometry[offsets]
    start[:, n:] = 0.0
    start[:, n + angles.index(POSE.index("rY"))] = nominal.rY
    start[~np.atleast_1d(reached)] = np.nan

    def system(index, u):
        pose = np.zeros((index.size, 6))
        pose[:, task] = x[index]
        pose[:, angles] = u[:, n:]
        r, pose_jacobian, geometry_jacobian = constraints(model, u[:, :n], pose, geometry)
        return r, np.concatenate([geometry_jacobian[:, :, offsets], pose_jacobian[:, :, angles]], axis=2)

    u, solved = newton(system, start)
    return u[:, :n], solved


# -- the fit --------------------------------------------------------------------------------
REACH = 0.05
"""A measurement farther than this from the nominal model's TCP at its readings is refused (m):
a wrong row, unit or frame, not a calibration error."""
STRUCTURE_POSES = 150
"""Random workspace poses on which the identifiable set the machine allows is found."""
LM_ITERATIONS = 200
STEP_IN_STD = 1e-4
"""The fit has converged when no parameter moves by more than this share of its standard deviation."""
ROUNDS = 3
"""The base set is found again at each solution; the fit runs again while it changes."""
MAX_STD = 1e-3
"""A base parameter whose standard deviation (at the given measurement noise) would exceed this (m,
rad) is held, not estimated: the measurements resolve it worse than the parts' tolerances do."""


@dataclass(frozen=True)
class Measurements:
    """What ``calibrate`` fits: readings q (N, n), measured TCP positions (N, 3) in m, optional
    measured orientations (N, 3) (rX, rY, rZ in rad), and the weights (1/sigma) of each."""

    q: np.ndarray
    tcp: np.ndarray
    orientation: np.ndarray | None
    sigma: float
    orientation_sigma: float

    def rows(self, pose: np.ndarray) -> np.ndarray:
        """The weighted measurement errors (measured - predicted) / sigma at ``pose`` (N, 6), stacked."""
        parts = [((self.tcp - pose[:, :3]) / self.sigma).reshape(-1)]
        if self.orientation is not None:
            difference = np.angle(np.exp(1j * (self.orientation - pose[:, 3:])))  # wrapped to (-pi, pi]
            parts.append((difference / self.orientation_sigma).reshape(-1))
        return np.concatenate(parts)

    def sensitivity_rows(self, sensitivity: np.ndarray) -> np.ndarray:
        """d(predicted)/d theta, weighted and stacked like ``rows``, from d pose/d theta (N, 6, P)."""
        parts = [(sensitivity[:, :3] / self.sigma).reshape(-1, sensitivity.shape[2])]
        if self.orientation is not None:
            parts.append((sensitivity[:, 3:] / self.orientation_sigma).reshape(-1, sensitivity.shape[2]))
        return np.concatenate(parts)


def pose_sensitivity(model: GantryMachine, q: np.ndarray, pose: np.ndarray, geometry: np.ndarray) -> np.ndarray:
    """d pose / d theta (N, 6, P) at solved poses: -(dr/d pose)^-1 · dr/d theta (implicit function
    theorem on the six constraints)."""
    _, pose_jacobian, geometry_jacobian = constraints(model, q, pose, geometry)
    return -np.linalg.solve(pose_jacobian, geometry_jacobian)


def _evaluate(model, data: Measurements, theta: np.ndarray, guess: np.ndarray):
    """(weighted errors, weighted sensitivity (rows, P), poses) at ``theta``, or None when some
    pose cannot be solved there."""
    pose, solved = solve_poses(model, data.q, theta, guess)
    if not solved.all():
        return None
    return data.rows(pose), data.sensitivity_rows(pose_sensitivity(model, data.q, pose, theta)), pose


def _levenberg_marquardt(model, data: Measurements, theta, pose, base: list[int]):
    """Levenberg–Marquardt on the parameters ``base`` (indices), the others held, in columns
    scaled to unit norm; the damping follows the gain ratio (Nielsen's rule). Returns (theta,
    pose, errors, sensitivity, iterations)."""
    errors, sensitivity, pose = _evaluate(model, data, theta, pose)
    cost = float(errors @ errors)
    damping, growth = 1e-6, 2.0
    iterations = 0
    while iterations < LM_ITERATIONS:
        iterations += 1
        a = sensitivity[:, base]
        scale = np.linalg.norm(a, axis=0)
        scale[scale == 0] = 1.0
        u, singular, vt = np.linalg.svd(a / scale, full_matrices=False)  # not the normal equations:
        projected = u.T @ errors  # their condition number is squared
        step = vt.T @ (singular / (singular**2 + damping) * projected) / scale
        std = np.sqrt(np.sum((vt.T / singular) ** 2, axis=1)) / scale  # a priori, of each parameter
        predicted = float(np.sum((1.0 - (damping / (singular**2 + damping)) ** 2) * projected**2))
        trial = theta.copy()
        trial[base] += step
        evaluated = _evaluate(model, data, trial, pose)
        trial_cost = float(evaluated[0] @ evaluated[0]) if evaluated is not None else np.inf
        if trial_cost < cost:
            gain = (cost - trial_cost) / predicted if predicted > 0 else 1.0
            theta, (errors, sensitivity, pose) = trial, evaluated
            decrease, cost = cost - trial_cost, trial_cost
            damping *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
            growth = 2.0
            if decrease <= 1e-10 * trial_cost or np.abs(step / std).max() <= STEP_IN_STD:
                break  # converged: the cost no longer changes, or no parameter by a share of its sigma
        else:
            damping *= growth
            growth *= 2.0
            if damping > 1e12:
                break
    return theta, pose, errors, sensitivity, iterations


def _design(model: GantryMachine, n: int, rng: np.random.Generator, margin: float = 0.05) -> np.ndarray:
    """n uniform random task poses (n, dof) in the workspace box shrunk by ``margin`` of each range."""
    columns = []
    for axis in model.axes:
        lo, hi = model.workspace[axis]
        columns.append(rng.uniform(lo + margin * (hi - lo), hi - margin * (hi - lo), n))
    return np.column_stack(columns)


def _allowed_rank(model: GantryMachine, data: Measurements, theta: np.ndarray, free: list[int]) -> int:
    """Rank of the free parameters' sensitivity over ``STRUCTURE_POSES`` random poses: how many
    combinations this machine's structure lets TCP measurements (of ``data``'s kind) identify."""
    targets = _design(model, STRUCTURE_POSES, np.random.default_rng(0))
    readings, solved = solve_commands(model, targets, theta)
    readings = readings[solved]
    pose, ok = solve_poses(model, readings, theta)
    probe = Measurements(
        readings[ok],
        pose[ok, :3],
        None if data.orientation is None else pose[ok, 3:],
        data.sigma,
        data.orientation_sigma,
    )
    sensitivity = probe.sensitivity_rows(pose_sensitivity(model, readings[ok], pose[ok], theta))
    return base_parameters(sensitivity[:, free], [str(k) for k in free]).rank


def _known_values(model: GantryMachine, known, track_directions: bool) -> dict[str, float]:
    """The held parameters with their values: ``known`` (a mapping name -> value, or names held
    at their nominal values), and the track angles unless ``track_directions``."""
    nominal = nominal_parameters(model)
    if known is None:
        known = {}
    if isinstance(known, str) or not isinstance(known, (Mapping, list, tuple, set, frozenset)):
        raise ValueError(
            f"known: expected a mapping of parameter names to values, or a list of names, got {describe(known)}"
        )
    names = list(known)
    for name in names:
        if not isinstance(name, str) or name not in nominal:
            raise ValueError(f"known: unknown calibration parameter {short(name)} (see calibration.parameter_names)")
    held = dict(known) if isinstance(known, Mapping) else {name: nominal[name] for name in names}
    for name, value in held.items():
        held[name] = real_number(f"known: {name}", value, "a finite number (m, rad)")
    if not track_directions:
        for name in nominal:
            if name.startswith("track"):
                held.setdefault(name, nominal[name])
    return {name: float(value) for name, value in held.items()}


def _measurements(model, q, x, orientation, sigma, orientation_sigma) -> Measurements:
    q, _ = _as_samples("q", q, model.dof)
    tcp, _ = _as_samples("x", x, 3)
    if tcp.shape[0] != q.shape[0]:
        raise ValueError(f"x: {tcp.shape[0]} measured positions for {q.shape[0]} readings q: one per pose")
    if orientation is not None:
        orientation, _ = _as_samples("orientation", orientation, 3)
        if orientation.shape[0] != q.shape[0]:
            raise ValueError(f"orientation: {orientation.shape[0]} orientations for {q.shape[0]} readings q")
    sigma = positive_number("sigma", sigma, "m, rad")
    orientation_sigma = positive_number("orientation_sigma", orientation_sigma, "m, rad")
    return Measurements(q, tcp, orientation, sigma, orientation_sigma)


def calibrate(
    model: GantryMachine,
    q: npt.ArrayLike,
    x: npt.ArrayLike,
    orientation: npt.ArrayLike | None = None,
    known: Mapping[str, float] | Sequence[str] | None = None,
    *,
    track_directions: bool = False,
    sigma: float = 10e-6,
    orientation_sigma: float = 50e-6,
    reach: float = REACH,
    max_std: float = MAX_STD,
) -> CalibrationResult:
    """Identify the as-built geometry of ``model``'s machine from encoder readings ``q`` (N, n)
    and measured TCP positions ``x`` (N, 3) in m (optionally measured orientations (N, 3): rX,
    rY, rZ in rad, the pose's angles).

    Weighted least squares (rows weighted by 1/``sigma``, 1/``orientation_sigma``) by
    Levenberg–Marquardt from the nominal geometry, the per-pose orientations nuisance unknowns
    (see the module docstring). ``known`` holds parameters: a mapping name -> value, or names
    held at their nominal values; the track directions are held unless ``track_directions``.
    The base parameters are found at the solution, the fit run again while they change; a base
    parameter whose standard deviation at this ``sigma`` would exceed ``max_std`` is held and
    reported in ``result.unresolved`` (the measurements resolve it worse than the drawing does).
    Raises ValueError for a pose the nominal machine does not reach, a measurement farther than
    ``reach`` (m) from its nominal TCP, or poses too few or too alike to identify every
    combination the machine allows (see ``design_poses``)."""
    check_model(model)
    data = _measurements(model, q, x, orientation, sigma, orientation_sigma)
    names = parameter_names(model)
    reach = positive_number("reach", reach, "m")
    max_std = positive_number("max_std", max_std, "m, rad")
    held = _known_values(model, known, flag("track_directions", track_directions))
    theta0 = parameter_vector(model, held)
    free = [k for k, name in enumerate(names) if name not in held]
    pose, solved = solve_poses(model, data.q, theta0)
    if not solved.all():
        i = int(np.argmin(solved))
        raise ValueError(f"q: sample {i} = {data.q[i].tolist()}: the nominal machine reaches no pose at these readings")
    distance = np.linalg.norm(data.tcp - pose[:, :3], axis=1)
    if (distance > reach).any():
        i = int(np.argmax(distance > reach))
        raise ValueError(
            f"x: sample {i} = {data.tcp[i].tolist()} is {distance[i] * 1e3:.1f} mm from the nominal machine's TCP "
            f"at its readings (reach = {reach * 1e3:g} mm): a wrong row, unit or frame?"
        )
    errors_before = data.tcp - pose[:, :3]
    sensitivity = data.sensitivity_rows(pose_sensitivity(model, data.q, pose, theta0))
    structure = base_parameters(sensitivity[:, free], [names[k] for k in free])
    allowed = _allowed_rank(model, data, theta0, free)
    if structure.rank < allowed:
        raise ValueError(
            f"q: the {data.q.shape[0]} poses identify {structure.rank} of the {allowed} parameter combinations "
            "this machine's geometry allows: too few poses, or too alike (calibration.design_poses chooses a set)"
        )
    theta, total = theta0, 0
    for attempt in range(ROUNDS):
        estimated = _resolved(sensitivity, [free[k] for k in structure.base], max_std)
        theta, pose, _, sensitivity, iterations = _levenberg_marquardt(model, data, theta, pose, estimated)
        total += iterations
        again = base_parameters(sensitivity[:, free], [names[k] for k in free])
        unchanged = again.base == structure.base
        if attempt == ROUNDS - 1 or (
            unchanged and _resolved(sensitivity, [free[k] for k in again.base], max_std) == estimated
        ):
            break  # the last round's structure is the one its estimates belong to
        structure = again
    return CalibrationResult._of(
        model, data, theta0, theta, pose, errors_before, sensitivity, structure, free, estimated, max_std, total
    )


def _covariance(sensitivity: np.ndarray, columns: list[int]) -> np.ndarray:
    """(AᵀA)⁻¹ of the weighted sensitivity's ``columns`` (the a priori covariance of their estimates)."""
    a = sensitivity[:, columns]
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0] = 1.0
    return np.linalg.pinv((a / scale).T @ (a / scale)) / np.outer(scale, scale)


def _resolved(sensitivity: np.ndarray, base: list[int], max_std: float) -> list[int]:
    """The base parameters the measurements resolve: the one with the largest a priori standard
    deviation is held while it exceeds ``max_std`` (a combination the measurements hardly see:
    the drawing knows it better)."""
    kept = list(base)
    while kept:
        std = np.sqrt(np.maximum(np.diag(_covariance(sensitivity, kept)), 0.0))
        worst = int(np.argmax(std))
        if std[worst] <= max_std:
            break
        del kept[worst]
    return kept


def _rms(errors: np.ndarray) -> float:
    """RMS of the 3-D distances of (N, 3) position errors (m)."""
    return float(np.sqrt(np.mean(np.sum(errors**2, axis=1))))


@dataclass(frozen=True)
class CalibrationResult:
    """The as-built geometry identified by ``calibrate``.

    ``params`` every calibration parameter (m, rad) by name: the estimated base parameters, the
    others held (``known``, the track directions, and those that are combinations of base
    parameters: they keep their values and the base parameters absorb them, see ``base``).
    ``std`` the standard deviation of each estimated parameter (a posteriori: the residuals'
    variance factor times (AᵀA)⁻¹), NaN for the held ones. ``identifiable`` the estimated
    parameters' names; ``base`` the structure (``BaseParameters``: combinations, no effect).
    ``rms_before``, ``rms_after`` the RMS 3-D TCP error over the measured poses (m) of the nominal
    and of the calibrated machine; ``errors_before``, ``errors_after`` (N, 3) measured - predicted.
    """

    model: GantryMachine = field(repr=False)
    params: dict[str, float]
    nominal: dict[str, float] = field(repr=False)
    std: dict[str, float] = field(repr=False)
    identifiable: tuple[str, ...]
    unresolved: tuple[str, ...]
    """Base parameters held because the measurements resolve them worse than ``max_std``."""
    base: BaseParameters = field(repr=False)
    held: tuple[str, ...] = field(repr=False)
    rms_before: float
    rms_after: float
    errors_before: np.ndarray = field(repr=False)
    errors_after: np.ndarray = field(repr=False)
    poses: np.ndarray = field(repr=False)
    """(N, 6) the calibrated machine's poses at the measured readings."""
    max_std: float
    variance_factor: float
    """Weighted residual sum of squares over the redundancy: ~1 when sigma is the noise."""
    iterations: int

    @classmethod
    def _of(
        cls,
        model,
        data,
        theta0,
        theta,
        pose,
        errors_before,
        sensitivity,
        structure,
        free,
        estimated,
        max_std,
        iterations,
    ):
        names = parameter_names(model)
        errors = data.rows(pose)
        redundancy = errors.size - len(estimated)
        variance = float(errors @ errors) / redundancy if redundancy > 0 else float("nan")
        std = dict.fromkeys(names, float("nan"))
        for k, v in zip(estimated, np.diag(_covariance(sensitivity, estimated))):
            std[names[k]] = float(np.sqrt(max(v * variance, 0.0)))
        return cls(
            model=model,
            params=dict(zip(names, map(float, theta))),
            nominal=dict(zip(names, map(float, theta0))),
            std=std,
            identifiable=tuple(names[k] for k in estimated),
            unresolved=tuple(names[free[k]] for k in structure.base if free[k] not in estimated),
            base=structure,
            held=tuple(n for k, n in enumerate(names) if k not in free),
            rms_before=_rms(errors_before),
            rms_after=_rms(data.tcp - pose[:, :3]),
            errors_before=errors_before,
            errors_after=data.tcp - pose[:, :3],
            poses=pose,
            max_std=max_std,
            variance_factor=variance,
            iterations=iterations,
        )

    def parameter_vector(self) -> np.ndarray:
        """The calibrated parameters (P,) in the kernel's order."""
        return np.array([self.params[n] for n in parameter_names(self.model)])

    def predict(self, q: npt.ArrayLike) -> np.ndarray:
        """TCP positions (N, 3) in m of the calibrated machine at encoder readings q (N, n) (or (3,)
        of one (n,)); a ValueError names a sample without a pose."""
        q, single = _as_samples("q", q, self.model.dof)
        pose, solved = solve_poses(self.model, q, self.parameter_vector())
        if not solved.all():
            i = int(np.argmin(solved))
            raise ValueError(f"q: sample {i} = {q[i].tolist()}: the calibrated machine reaches no pose there")
        return pose[0, :3] if single else pose[:, :3]

    def inverse_kinematics(self, x: npt.ArrayLike) -> np.ndarray:
        """Encoder commands (N, n) that put the calibrated machine's TCP at task coordinates x (N, n)
        (the 5-DOF machine's rX, rZ included): Newton on the six constraints in the readings and
        the free angles, from the nominal closed form. A ValueError names an unreachable sample."""
        x, single = _as_samples("x", x, self.model.dof)
        readings, solved = solve_commands(self.model, x, self.parameter_vector())
        if not solved.all():
            i = int(np.argmin(solved))
            raise ValueError(f"x: sample {i} = {x[i].tolist()}: the calibrated machine cannot reach it")
        return readings[0] if single else readings

    def changes(self) -> dict[str, float]:
        """Calibrated minus nominal value of each estimated parameter (m, rad)."""
        return {n: self.params[n] - self.nominal[n] for n in self.identifiable}

    def report(self) -> str:
        """A Markdown report: the TCP errors before and after, each estimated parameter with its
        change and standard deviation, the combinations and the held parameters."""
        unit = {True: ("µrad", 1e6), False: ("µm", 1e6)}
        lines = [
            f"# Kinematic calibration: {self.model.machine} ({self.model.geometry_name})",
            "",
            f"- poses: {self.poses.shape[0]}; estimated parameters: {len(self.identifiable)} of {len(self.params)}",
            f"- TCP error (RMS, 3-D): nominal {self.rms_before * 1e3:.3f} mm, calibrated "
            f"{self.rms_after * 1e6:.1f} µm (largest {np.linalg.norm(self.errors_after, axis=1).max() * 1e6:.1f} µm)",
            f"- variance factor: {self.variance_factor:.3g} (about 1 when sigma is the measurement noise)",
            "",
            "| parameter | nominal | calibrated | change | σ |",
            "|---|---:|---:|---:|---:|",
        ]
        for name in self.identifiable:
            angle = name.startswith("track")
            symbol, factor = unit[angle]
            change = (self.params[name] - self.nominal[name]) * factor
            value = (lambda v: f"{v:.6f} rad") if angle else (lambda v: f"{v * 1e3:.4f} mm")
            lines.append(
                f"| {name} | {value(self.nominal[name])} | {value(self.params[name])} | "
                f"{change:+.1f} {symbol} | {self.std[name] * factor:.1f} {symbol} |"
            )
        combined = [e for e in self.base.expressions() if "·" in e]
        if combined:
            lines += ["", "Estimated as combinations (each base parameter absorbs the others named):", ""]
            lines += [f"- {e}" for e in combined]
        if self.unresolved:
            lines += [
                "",
                "Identifiable in principle but not resolved by these measurements (σ would exceed "
                f"{self.max_std * 1e3:g} mm), held: {', '.join(self.unresolved)}. Measured orientations or "
                "better spread poses (calibration.design_poses) resolve more.",
            ]
        if self.held:
            lines += ["", f"Held at their given or nominal values: {', '.join(self.held)}."]
        if self.base.no_effect:
            lines += ["", f"No effect on the measurements: {', '.join(self.base.no_effect)}."]
        return "\n".join(lines) + "\n"

    def write_geometry(self, path: str | Path) -> Path:
        """Write a geometry file of the as-built machine: the geometry file the model was generated
        from, its links' joints and lengths replaced by the calibrated ones, with the as-built
        fields ``links.<L>.carriage_offset`` (m), ``[encoders] offset`` (m, q1..qn) and ``[tracks]
        yaw``, ``pitch`` (rad, tracks 1..3), and its name followed by ``-as-built`` (once: a name
        that has it already keeps it; the name cut short first where the whole would pass the 80
        characters a geometry's name may have).
        Every other field (``[metadata]`` and its quoted keys included) is kept as it was.

        The text is read back before anything is written: parsed again, it must equal the data it
        was written from, and, where ``codegen`` is installed (``gtau[codegen]``), it must load as
        a geometry (``codegen.geometry.parse_geometry``). A ValueError naming the file and the
        field otherwise, and no file is written. Written whole or not at all
        (``tables.atomic_write``). Returns the path."""
        import tomllib

        from gtau_runtime import _files, _toml
        from gtau_runtime.tables import atomic_write, check_output

        path = check_output(path, None)
        source = self.model.geometry_file
        if source is None:
            raise ValueError("write_geometry: the model was loaded without a geometry file to start from")
        what = "write_geometry"
        text = _files.read_text(source, what, _files.MAX_GEOMETRY_BYTES)
        _files.check_text(text, source, what, "toml")
        try:
            data = tomllib.loads(text)
        except (tomllib.TOMLDecodeError, RecursionError, ValueError) as err:
            raise ValueError(f"{what}: {source}: not valid TOML: {err}") from None
        if _files.nesting_depth(data) > _files.MAX_DEPTH:
            raise ValueError(f"{what}: {source}: tables nested more than {_files.MAX_DEPTH} deep")
        suffix, longest = "-as-built", 80  # the longest name a geometry may have (codegen.geometry.SAFE_NAME)
        name = data.get("name", "gantry-tau")
        if isinstance(name, str):  # an as-built file calibrated again keeps one suffix
            name = name.removesuffix(suffix)[: longest - len(suffix)]
        data["name"] = f"{name}{suffix}"
        p = self.params
        for link, table in data["links"].items():
            table["carriage"] = [p[f"{link}.cy"], p[f"{link}.cz"]]
            table["platform"] = [p[f"{link}.px"], p[f"{link}.py"], p[f"{link}.pz"]]
            if f"{link}.length" in p:
                table["length"] = p[f"{link}.length"]
            table["carriage_offset"] = p[f"{link}.dx"]
        data["encoders"] = {"offset": [p[f"{a}.offset"] for a in self.model.actuators]}
        data["tracks"] = {
            "yaw": [p[f"track{t}.yaw"] for t in (1, 2, 3)],
            "pitch": [p[f"track{t}.pitch"] for t in (1, 2, 3)],
        }
        machine = _toml.string(str(self.model.machine))[1:-1]  # a comment line holds no control character
        header = (
            f"# As-built geometry of the {machine} machine (gtau calibrate, {self.poses.shape[0]} poses):\n"
            f"# TCP error {self.rms_before * 1e3:.3f} mm -> {self.rms_after * 1e6:.1f} µm RMS; started from "
            f"{_toml.string(source.name)}.\n"
        )
        try:
            text = header + _toml.toml_text(data)
        except ValueError as err:
            raise ValueError(f"{what}: {path}: {err}") from None
        _toml.read_back(text, data, path, what)
        try:
            from codegen.geometry import parse_geometry
        except ImportError:  # codegen is gtau[codegen]: without it the text is checked as TOML only
            pass
        else:
            try:
                parse_geometry(text, path)
            except ValueError as err:
                raise ValueError(f"{what}: {path}: the geometry loader would refuse the file: {err}") from None
        return atomic_write(path, lambda stream: stream.write(text.encode("utf-8")))


# -- measurement design ---------------------------------------------------------------------
MAX_CANDIDATES = 100_000
"""Most candidate poses ``design_poses`` draws (each costs a Newton solve and a sensitivity)."""
MAX_EXCHANGES = 1_000_000
"""Most random exchanges ``design_poses`` tries (each costs one condition number)."""


@dataclass(frozen=True)
class PoseDesign:
    """Poses chosen by ``design_poses``: task coordinates ``x`` (n, dof), the nominal machine's
    actuator positions ``q`` there, the scaled condition number of the identification, and the
    expected standard deviation of each identifiable parameter for the given tracker noise."""

    x: np.ndarray
    q: np.ndarray
    condition: float
    expected_std: dict[str, float]
    noise: float


def design_poses(
    model: GantryMachine,
    n: int,
    noise: float = 10e-6,
    *,
    candidates: int = 1000,
    exchanges: int = 3000,
    seed: int = 0,
    known: Mapping[str, float] | Sequence[str] | None = None,
    track_directions: bool = False,
) -> PoseDesign:
    """``n`` poses in the workspace that make the calibration well conditioned: the smallest scaled
    condition number (unit-norm columns, as the excitation design's criterion) of the TCP
    sensitivity to the identifiable parameters, by random exchange from the best of a few random
    subsets of ``candidates`` random poses. ``expected_std``: each identifiable parameter's σ for
    a tracker noise of ``noise`` (m per axis)."""
    from gtau_runtime.identification.excitation import scaled_condition

    check_model(model)
    names = parameter_names(model)
    held = _known_values(model, known, flag("track_directions", track_directions))
    theta = parameter_vector(model, held)
    free = [k for k, name in enumerate(names) if name not in held]
    n = whole_number("n", n, "a positive number of poses", 1)
    noise = positive_number("noise", noise, "m, the tracker noise per axis")
    candidates = whole_number("candidates", candidates, f"a number of candidate poses from 1 to {MAX_CANDIDATES}", 1)
    if candidates > MAX_CANDIDATES:
        raise ValueError(
            f"candidates: expected a number of candidate poses from 1 to {MAX_CANDIDATES}, got {candidates}"
        )
    exchanges = whole_number(
        "exchanges", exchanges, f"a number of exchanges from 0 to {MAX_EXCHANGES}", 0, MAX_EXCHANGES
    )
    seed = whole_number("seed", seed, "a whole number >= 0", 0)
    if n > candidates:
        raise ValueError(
            f"n: {n} poses cannot be chosen from {candidates} candidate poses: ask for at most {candidates}, or "
            "more candidates="
        )
    rng = np.random.default_rng(seed)
    pool = _design(model, candidates, rng)
    readings, solved = solve_commands(model, pool, theta)
    pool, readings = pool[solved], readings[solved]
    pose, ok = solve_poses(model, readings, theta)
    pool, readings, pose = pool[ok], readings[ok], pose[ok]
    rows = pose_sensitivity(model, readings, pose, theta)[:, :3][..., free]  # (C, 3, free)
    structure = base_parameters(rows.reshape(-1, len(free)), [names[k] for k in free])
    rows = rows[..., list(structure.base)]
    if n > len(pool):
        raise ValueError(
            f"n: {n} poses cannot be chosen from the {len(pool)} of the {candidates} candidate poses the machine "
            f"reaches: ask for at most {len(pool)}, or more candidates="
        )
    if 3 * n < structure.rank:
        raise ValueError(
            f"n: {n} poses give {3 * n} measurements for {structure.rank} identifiable parameters; "
            f"at least {-(-structure.rank // 3)} poses are needed, a few times that for a good design"
        )

    def condition(chosen):
        return scaled_condition(rows[chosen].reshape(-1, structure.rank))

    chosen = min((rng.choice(len(pool), n, replace=False) for _ in range(20)), key=condition)
    best = condition(chosen)
    for _ in range(exchanges if n < len(pool) else 0):  # every candidate chosen: nothing to exchange
        trial = chosen.copy()
        outside = np.setdiff1d(np.arange(len(pool)), trial)
        trial[rng.integers(n)] = rng.choice(outside)
        value = condition(trial)
        if value < best:
            chosen, best = trial, value
    covariance = _covariance(rows[chosen].reshape(-1, structure.rank), list(range(structure.rank))) * noise**2
    expected = {names[free[k]]: float(s) for k, s in zip(structure.base, np.sqrt(np.diag(covariance)))}
    q_nominal = readings[chosen] + theta[offset_columns(model)]
    return PoseDesign(pool[chosen], q_nominal, float(best), expected, float(noise))
