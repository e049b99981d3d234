"""Excitation design: periodic finite Fourier series trajectories (Swevers et al. 1997) that
minimise the condition number of the scaled base regressor.

Each task coordinate follows

    x_i(t) = c_i + k_i·Σ_l [a_il/(ω_f·l)·sin(ω_f·l·t) − b_il/(ω_f·l)·cos(ω_f·l·t)] (mean removed),

periodic in T = 2π/ω_f, so an experiment can repeat it and average. The factor k_i scales axis i
to the largest motion its limits allow — the workspace box (less ``margin``), ``velocity`` and
``acceleration`` — evaluated on a grid ten times finer than the optimiser's (less a guard of
(h·ω_max)²/2 for peaks between its samples), so every candidate is feasible by construction;
a candidate whose inverse kinematics fails anywhere on that fine grid is rejected. The
objective is ``cond(Y_b·D)`` over the optimiser's grid, with Y_b the base regressor and D the
column scaling to unit norm (the condition number of the equilibrated regressor: independent
of the parameters' units). scipy's L-BFGS-B minimises its logarithm from several random
starts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from gtau_runtime.identification.base import BaseParameters
from gtau_runtime.identification.estimate import structural_base
from gtau_runtime.identification.regression import friction_columns, friction_terms
from gtau_runtime.identification.synthetic import actuator_motion

AXES = ("x", "y", "z", "rx", "rz")
FINE = 10
"""The feasibility grid is this many times finer than the optimiser's."""


def scaled_condition(Y: np.ndarray) -> float:
    """Condition number of the regressor (rows x columns, or (N, n, P)) with unit-norm columns."""
    Y = np.asarray(Y).reshape(-1, np.shape(Y)[-1])
    norms = np.linalg.norm(Y, axis=0)
    if not (norms > 0).all():
        return float("inf")
    return float(np.linalg.cond(Y / norms))


@dataclass(frozen=True)
class FourierTrajectory:
    """A periodic task-space trajectory (see the module docstring); ``coefficients`` (n, 2, L)
    hold (a, b) per axis, already scaled; ``centre`` (n,) m, rad; ``period`` s."""

    model: object
    centre: np.ndarray
    coefficients: np.ndarray
    period: float
    condition: float = float("nan")
    """Scaled condition number of the base regressor on the optimiser's grid."""

    def task(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, ẋ, ẍ), each (N, n), at the times t (N,) in s."""
        x, xd, xdd = _series(self.coefficients, 2 * np.pi / self.period, np.asarray(t, dtype=float))
        return self.centre + x, xd, xdd

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q̇, q̈), each (N, n), at the times t (N,) in s: the actuator motion to command."""
        return actuator_motion(self.model, *self.task(t))


def _series(coefficients: np.ndarray, omega: float, t: np.ndarray):
    """Zero-mean Fourier series (value, rate, acceleration) of coefficients (n, 2, L)."""
    harmonics = np.arange(1, coefficients.shape[2] + 1)
    w = omega * harmonics
    arg = np.outer(t, w)
    s, c = np.sin(arg), np.cos(arg)
    a, b = coefficients[:, 0, :], coefficients[:, 1, :]
    x = s @ (a / w).T - c @ (b / w).T
    xd = c @ a.T + s @ b.T
    xdd = -(s @ (a * w).T) + c @ (b * w).T
    return x, xd, xdd


def optimize(
    model,
    period: float = 5.0,
    harmonics: int = 5,
    samples: int = 100,
    velocity: float | tuple[float, ...] = 1.0,
    acceleration: float | tuple[float, ...] = 10.0,
    margin: float = 0.03,
    friction: str | None = None,
    starts: int = 3,
    max_iterations: int = 200,
    seed: int = 0,
    base: BaseParameters | None = None,
) -> FourierTrajectory:
    """The Fourier-series trajectory of ``model`` with the smallest scaled condition number of
    its base regressor (with ``friction`` columns). Limits per task axis: ``velocity`` (m/s,
    rad/s) and ``acceleration`` (m/s^2, rad/s^2), a number for all axes or one per axis;
    ``margin`` (m, rad) inside the nominal workspace box. ``samples`` per period on the
    optimiser's grid; the best of ``starts`` random starts (``seed``)."""
    n = model.dof
    limits = {}
    for name, value in (("velocity", velocity), ("acceleration", acceleration)):
        array = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
        if not (np.isfinite(array).all() and (array > 0).all()):
            raise ValueError(f"{name}: expected positive limits, one or one per axis, got {value}")
        limits[name] = array
    if not (period > 0 and harmonics >= 1 and samples >= 2 * harmonics + 1 and starts >= 1):
        raise ValueError("period > 0, harmonics >= 1, samples >= 2·harmonics + 1 and starts >= 1 are needed")
    box = np.array([model.workspace[a] for a in AXES[:n]], dtype=float)
    lo, hi = box[:, 0] + margin, box[:, 1] - margin
    if not (lo < hi).all():
        raise ValueError(f"margin: {margin} leaves no room inside the workspace box")
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    base = base if base is not None else structural_base(model, friction)
    terms = friction_terms(friction)
    omega = 2 * np.pi / period
    coarse = np.linspace(0.0, period, samples, endpoint=False)
    fine = np.linspace(0.0, period, FINE * samples, endpoint=False)
    # a peak between fine samples exceeds the sampled maximum by at most (h·ω_max)^2/8 (relative)
    guard = 1.0 - (fine[1] * omega * harmonics) ** 2 / 2

    def scaled(p: np.ndarray) -> np.ndarray:
        coefficients = p.reshape(n, 2, harmonics)
        x, xd, xdd = _series(coefficients, omega, fine)
        with np.errstate(divide="ignore"):
            k = np.minimum.reduce(
                [
                    half / np.abs(x).max(axis=0),
                    limits["velocity"] / np.abs(xd).max(axis=0),
                    limits["acceleration"] / np.abs(xdd).max(axis=0),
                ]
            )
        return coefficients * (k * guard)[:, None, None]

    def objective(p: np.ndarray) -> float:
        coefficients = scaled(p)
        x, xd, xdd = _series(coefficients, omega, coarse)
        try:
            Y = model.regressor(centre + x, xd, xdd)
            if terms:
                qd = np.einsum("nij,nj->ni", model.jacobians(centre + x).inverse_robot, xd)
                Y = np.concatenate([Y, friction_columns(qd, terms)], axis=2)
        except ValueError:
            return 50.0  # a pose the machine cannot take
        return float(np.log(scaled_condition(base.reduce(Y))))

    rng = np.random.default_rng(seed)
    best = None
    for _ in range(starts):
        start = rng.standard_normal(n * 2 * harmonics)
        result = scipy.optimize.minimize(objective, start, method="L-BFGS-B", options={"maxiter": max_iterations})
        coefficients = scaled(result.x)
        if result.fun < 50.0 and _ik_feasible(model, centre, coefficients, omega, fine):
            if best is None or result.fun < best[0]:
                best = (result.fun, coefficients)
    if best is None:
        raise ValueError("excitation: no feasible trajectory found; lower the limits or enlarge the workspace")
    return FourierTrajectory(model, centre, best[1], period, float(np.exp(best[0])))


def _ik_feasible(model, centre, coefficients, omega, fine) -> bool:
    """The inverse kinematics holds on the fine grid (every pose reachable)."""
    x, _, _ = _series(coefficients, omega, fine)
    try:
        model.inverse_kinematics(centre + x)
    except ValueError:
        return False
    return True
