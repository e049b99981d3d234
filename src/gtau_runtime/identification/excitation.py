"""Excitation design: periodic finite Fourier series trajectories (Swevers et al. 1997) that
minimise the condition number of the scaled base regressor, and runs of them a real axis can
command (from rest, whole periods, back to rest).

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
starts. Its gradient is the forward difference scipy would take itself (the same steps), but
the 1 + 2·n·L candidates are evaluated together: one regressor batch (on one Numba thread, see
``THREADS``), one stacked CholeskyQR2 and the SVDs of the small triangular factors.

A run (``FourierTrajectory.run(periods, ramp)``) multiplies the periodic deviation from the
centre by a window W(t): the septic smoothstep w(s) = 35s⁴ − 84s⁵ + 70s⁶ − 20s⁷ (w' = w'' = w'''
= 0 at both ends) over ``ramp`` seconds, 1 over ``periods`` whole periods, and w back to 0::

    x(t) = c + W(t)·d(t − ramp),   d the deviation of the periodic series from c,

so the motion starts and ends at rest at the centre (x = c, ẋ = ẍ = 0) with x, ẋ, ẍ (and the
jerk) continuous, and between the ramps it is exactly the periodic series started at phase 0.
The box holds on the ramps by construction (c + W·d lies between c and a pose of the series);
the velocity and acceleration limits and the inverse kinematics are checked on a fine grid
there, the automatic ramp lengthened until they hold.
"""

from __future__ import annotations

import contextlib
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.optimize

from gtau_runtime.identification.base import BaseParameters
from gtau_runtime.identification.estimate import structural_base
from gtau_runtime.identification.regression import friction_columns, friction_terms
from gtau_runtime.identification.synthetic import actuator_motion

if TYPE_CHECKING:
    from gtau_runtime.machine import GantryMachine

AXES = ("x", "y", "z", "rx", "rz")
FINE = 10
"""The feasibility grid is this many times finer than the optimiser's."""
INFEASIBLE = 50.0
"""The objective (log of the condition number) of a candidate the machine cannot follow."""
RAMP_STEP = 5e-4
"""s: the grid on which a run's ramps are checked against the limits."""
RAMP_QUANTUM = 0.1
"""s: an automatic ramp is a multiple of this."""
RAMP_GROWTH = 1.25
"""An automatic ramp that breaks a limit is lengthened by this factor (then rounded up)."""
MAX_RAMP_PERIODS = 20
"""The longest automatic ramp, in periods."""
PEAK_HEADROOM = 0.01
"""A trajectory without limits (built by hand) ramps within its steady peaks plus this share."""
THREADS = 1
"""Numba and BLAS threads of the optimiser's regressor batches and products (a few thousand samples, about a millisecond
on one thread: too little work to share out; on a loaded 2-core machine the parallel launch
waits for the busy core, several milliseconds per call). None: Numba's configured number."""


def scaled_condition(Y: np.ndarray) -> float:
    """Condition number of the regressor (rows x columns, or (N, n, P)) with unit-norm columns."""
    Y = np.asarray(Y).reshape(-1, np.shape(Y)[-1])
    norms = np.linalg.norm(Y, axis=0)
    if not (norms > 0).all():
        return float("inf")
    return float(np.linalg.cond(Y / norms))


def _scaled_conditions(Y: np.ndarray) -> np.ndarray:
    """``scaled_condition`` of each regressor Y[k] (rows x columns) of a stack (B, rows, columns),
    from a triangular factor R of its column-scaled form Y·D = Q·R (Q orthonormal), so that the
    SVD is of the small R. R by CholeskyQR2 (Fukaya et al. 2014: the Cholesky factor of the Gram
    matrix, then once more of Q's; matrix products only, 3-5 times faster here than Householder
    QR and as accurate while cond(Y·D) < 1e8); Householder for the candidates beyond
    ``CHOLESKY_QR_LIMIT`` or whose Gram matrix is not positive definite in floating point."""
    norms = np.sqrt(np.einsum("bij,bij->bj", Y, Y))
    ok = (norms > 0).all(axis=1)
    out = np.full(Y.shape[0], np.inf)
    if ok.any():
        out[ok] = _conditions(Y[ok] / norms[ok][:, None, :])
    return np.where(np.isnan(out), np.inf, out)


CHOLESKY_QR_LIMIT = 1e7
"""Scaled condition number above which ``_scaled_conditions`` recomputes by Householder QR."""


def _conditions(Y: np.ndarray) -> np.ndarray:
    """Condition numbers of a stack of matrices (B, rows, columns) with nonzero columns."""
    try:
        r = _cholesky_qr2(Y)
    except np.linalg.LinAlgError:  # some Gram matrix numerically singular: one at a time
        return np.concatenate([_conditions(Y[k : k + 1]) for k in range(len(Y))]) if len(Y) > 1 else _householder(Y)
    s = np.linalg.svd(r, compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = s[:, 0] / s[:, -1]
    beyond = ~(out <= CHOLESKY_QR_LIMIT)
    if beyond.any():
        out[beyond] = _householder(Y[beyond])
    return out


def _cholesky_qr2(Y: np.ndarray) -> np.ndarray:
    """R (B, columns, columns) of Y = Q·R by CholeskyQR2 (a LinAlgError where it breaks down)."""
    lower = np.linalg.cholesky(np.matmul(np.swapaxes(Y, 1, 2), Y))
    q = np.matmul(Y, np.swapaxes(np.linalg.inv(lower), 1, 2))
    again = np.linalg.cholesky(np.matmul(np.swapaxes(q, 1, 2), q))
    return np.matmul(np.swapaxes(again, 1, 2), np.swapaxes(lower, 1, 2))


def _householder(Y: np.ndarray) -> np.ndarray:
    """Condition numbers by Householder QR and the SVD of R (any conditioning)."""
    s = np.linalg.svd(np.linalg.qr(Y, mode="r"), compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        return s[:, 0] / s[:, -1]


def smoothstep(s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The septic smoothstep w(s) = 35s⁴ − 84s⁵ + 70s⁶ − 20s⁷ and its first two derivatives in s,
    s clipped to [0, 1]: 0 → 1 with w' = w'' = w''' = 0 at both ends."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    u = 1.0 - s
    w = s**4 * (35.0 + s * (-84.0 + s * (70.0 - 20.0 * s)))
    return w, 140.0 * (s * u) ** 3, 420.0 * (s * u) ** 2 * (u - s)


@dataclass(frozen=True)
class FourierTrajectory:
    """A periodic task-space trajectory (see the module docstring); ``coefficients`` (n, 2, L)
    hold (a, b) per axis, already scaled; ``centre`` (n,) m, rad; ``period`` s. ``velocity``,
    ``acceleration`` (n,) and ``box`` (n, 2) are the limits it was designed for (``optimize``
    fills them in; ``run`` keeps its ramps within them)."""

    model: GantryMachine
    centre: np.ndarray
    coefficients: np.ndarray
    period: float
    condition: float = float("nan")
    """Scaled condition number of the base regressor on the optimiser's grid."""
    velocity: np.ndarray | None = None
    acceleration: np.ndarray | None = None
    box: np.ndarray | None = None

    def task(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, ẋ, ẍ), each (N, n), at the times t (N,) in s."""
        x, xd, xdd = _series(self.coefficients, 2 * np.pi / self.period, np.asarray(t, dtype=float))
        return self.centre + x, xd, xdd

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q̇, q̈), each (N, n), at the times t (N,) in s: the actuator motion to command."""
        return actuator_motion(self.model, *self.task(t))

    def run(self, periods: int = 1, ramp: float | None = None) -> ExcitationRun:
        """The motion to command: from rest at the centre, a ramp-in of ``ramp`` s, ``periods``
        whole periods of this series (in phase: the steady part is exactly ``task(t − ramp)``),
        a ramp-out of ``ramp`` s to rest at the centre (see the module docstring).

        ``ramp=None`` (automatic) takes the shortest multiple of 0.1 s found whose ramps keep the
        velocity and acceleration limits on a 0.5 ms grid (``_automatic_run``), up to 20
        periods; a given ``ramp`` that breaks them raises a ValueError naming the limit, the
        axis and the time. A ramp through a pose the inverse kinematics cannot take, and a
        series that itself breaks the limits, raise too. The limits are the design's
        (``velocity``, ``acceleration``, ``box``); a trajectory built without them keeps the
        ramps within 1 % above the steady part's own peaks. The steady part runs at the limits
        and a ramp joins it smoothly only within the design's guard for peaks between samples:
        an axis at its acceleration limit needs the longer ramps (several periods)."""
        if isinstance(periods, bool) or not isinstance(periods, (int, np.integer)) or periods < 1:
            raise ValueError(f"periods: expected a whole number of periods >= 1, got {periods!r}")
        if ramp is not None and not (np.isfinite(ramp) and ramp > 0):
            raise ValueError(f"ramp: expected a positive duration in s (or None: automatic), got {ramp!r}")
        velocity, acceleration, box = self._limits()
        t = np.arange(0.0, self.period, RAMP_STEP)
        breach = _breach(t, self.task(t), velocity, acceleration, box, 1.0)
        if breach:
            raise ValueError(f"limits: the periodic series itself breaks them, no ramp can help: {breach}")
        if ramp is not None:
            candidate = ExcitationRun(self, int(periods), float(ramp))
            problem = candidate._ramp_violation(velocity, acceleration, box)
            if problem:
                raise ValueError(f"ramp: {ramp:g} s is too short: {problem}; lengthen it or leave it automatic")
        else:
            candidate = self._automatic_run(int(periods), velocity, acceleration, box)
        try:
            self.model.inverse_kinematics(candidate.task(candidate._ramp_times())[0])
        except ValueError as err:
            raise ValueError(f"ramp: the ramps pass a pose the machine cannot take: {err}") from None
        return candidate

    def _automatic_run(self, periods: int, velocity, acceleration, box) -> ExcitationRun:
        """The run with the shortest automatic ramp (a multiple of RAMP_QUANTUM) found: from the
        length the ramp's own terms need (|w'·d| <= velocity, |w''·d| <= acceleration, with
        w' <= 2.19 and |w''| <= 7.52 per ramp and ramp^2) growing by RAMP_GROWTH until the ramps
        keep the limits, then bisected back toward the last length that did not."""
        t = np.linspace(0.0, self.period, 64 * self.coefficients.shape[2], endpoint=False)
        deviation = np.abs(self.task(t)[0] - self.centre).max(axis=0)
        shortest = max((2.19 * deviation / velocity).max(), np.sqrt(7.52 * deviation / acceleration).max())
        longest = int(np.ceil(MAX_RAMP_PERIODS * self.period / RAMP_QUANTUM - 1e-9))
        runs = {}

        def problem(k: int) -> str:
            runs[k] = ExcitationRun(self, periods, round(k * RAMP_QUANTUM, 9))
            return runs[k]._ramp_violation(velocity, acceleration, box)

        k = min(longest, max(1, int(np.ceil(shortest / RAMP_QUANTUM - 1e-9))))
        failed = k - 1
        while reason := problem(k):
            if k >= longest:
                raise ValueError(
                    f"ramp: no ramp up to {runs[k].ramp:g} s ({MAX_RAMP_PERIODS} periods) keeps the limits: {reason}"
                )
            failed, k = k, min(longest, max(k + 1, int(np.ceil(k * RAMP_GROWTH))))
        while k - failed > 1:
            middle = (k + failed) // 2
            if problem(middle):
                failed = middle
            else:
                k = middle
        return runs[k]

    def _limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(velocity, acceleration (n,), box (n, 2)): the design's; missing ones (a trajectory
        built by hand) are the steady part's own peaks plus PEAK_HEADROOM, and the nominal box."""
        t = np.arange(0.0, self.period, RAMP_STEP)
        _, xd, xdd = self.task(t)
        velocity = self.velocity if self.velocity is not None else (1 + PEAK_HEADROOM) * np.abs(xd).max(axis=0)
        acceleration = self.acceleration
        if acceleration is None:
            acceleration = (1 + PEAK_HEADROOM) * np.abs(xdd).max(axis=0)
        box = self.box
        if box is None:
            box = np.array([self.model.workspace[a] for a in self.model.axes], dtype=float)
        return velocity, acceleration, box


@dataclass(frozen=True)
class ExcitationRun:
    """A run of a ``FourierTrajectory`` from rest to rest: ramp-in over [0, ramp], ``periods``
    whole periods over ``steady``, ramp-out over [duration − ramp, duration] (see the module
    docstring). Before 0 and after ``duration`` the machine rests at the centre."""

    trajectory: FourierTrajectory
    periods: int
    ramp: float
    """s, each of the ramp-in and the ramp-out."""

    @property
    def duration(self) -> float:
        """s, from rest to rest."""
        return 2 * self.ramp + self.periods * self.trajectory.period

    @property
    def steady(self) -> tuple[float, float]:
        """(start, end) in s of the ``periods`` whole periods (average over these)."""
        return self.ramp, self.ramp + self.periods * self.trajectory.period

    def window(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """W(t) and its first two time derivatives, each (N,), at the times t (N,) in s."""
        t = np.asarray(t, dtype=float)
        w, w1, w2 = np.ones_like(t), np.zeros_like(t), np.zeros_like(t)
        end = self.steady[1]
        rising, falling = t < self.ramp, t > end
        a, a1, a2 = smoothstep(t[rising] / self.ramp)
        w[rising], w1[rising], w2[rising] = a, a1 / self.ramp, a2 / self.ramp**2
        b, b1, b2 = smoothstep((self.duration - t[falling]) / self.ramp)
        w[falling], w1[falling], w2[falling] = b, -b1 / self.ramp, b2 / self.ramp**2
        return w, w1, w2

    def task(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, ẋ, ẍ), each (N, n), at the times t (N,) in s."""
        t = np.asarray(t, dtype=float)
        trajectory = self.trajectory
        d, dd, ddd = _series(trajectory.coefficients, 2 * np.pi / trajectory.period, t - self.ramp)
        w, w1, w2 = (v[:, None] for v in self.window(t))
        rest = 0.0  # adding it turns the -0.0 of the products at rest into 0.0
        return trajectory.centre + w * d, w1 * d + w * dd + rest, w2 * d + 2 * w1 * dd + w * ddd + rest

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q̇, q̈), each (N, n), at the times t (N,) in s: the actuator motion to command."""
        return actuator_motion(self.trajectory.model, *self.task(t))

    def times(self, rate: float = 1000.0) -> np.ndarray:
        """Sample times 0, 1/rate, ... in s over the run; the last is ``duration`` (at rest)."""
        if not (np.isfinite(rate) and rate > 0):
            raise ValueError(f"rate: expected a positive sample rate in Hz, got {rate!r}")
        count = int(np.floor(self.duration * rate + 1e-9))
        t = np.arange(count + 1) / rate
        return t if self.duration - t[-1] <= 1e-9 / rate else np.append(t, self.duration)

    def _ramp_times(self) -> np.ndarray:
        ramp = np.append(np.arange(0.0, self.ramp, RAMP_STEP), self.ramp)
        return np.concatenate([ramp, self.steady[1] + ramp])

    def _ramp_violation(self, velocity: np.ndarray, acceleration: np.ndarray, box: np.ndarray) -> str:
        """'' when the ramps keep the limits on the ramp grid, else the worst breach, described."""
        t = self._ramp_times()
        trajectory = self.trajectory
        bandwidth = 2 * np.pi / trajectory.period * trajectory.coefficients.shape[2] + 20.0 / self.ramp
        guard = 1.0 - (RAMP_STEP * bandwidth) ** 2 / 2  # peaks between the grid's samples
        return _breach(t, self.task(t), velocity, acceleration, box, guard)


def _breach(t, motion, velocity: np.ndarray, acceleration: np.ndarray, box: np.ndarray, guard: float) -> str:
    """'' when the motion (x, ẋ, ẍ) at the times t keeps the limits (times ``guard``) and the box,
    else its worst breach of a rate limit (or its first exit from the box), described."""
    x, xd, xdd = motion
    units = ["m" if a in "xyz" else "rad" for a in AXES[: x.shape[1]]]
    worst = (1.0, "")
    for name, values, limit, suffix in (
        ("velocity", np.abs(xd), velocity, "/s"),
        ("acceleration", np.abs(xdd), acceleration, "/s^2"),
    ):
        ratio = values / (limit * guard)
        k, i = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        if ratio[k, i] > worst[0]:
            unit = units[i] + suffix
            worst = (
                ratio[k, i],
                f"the {name} limit of axis {AXES[i]} ({limit[i]:g} {unit}) is exceeded at t = {t[k]:.3f} s "
                f"({values[k, i]:.4g} {unit})",
            )
    outside = (x < box[:, 0]) | (x > box[:, 1])
    if outside.any() and not worst[1]:
        k, i = np.argwhere(outside)[0]
        worst = (np.inf, f"axis {AXES[i]} leaves the box [{box[i, 0]:g}, {box[i, 1]:g}] at t = {t[k]:.3f} s")
    return worst[1]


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


class _Grid:
    """The sine and cosine of every harmonic on a time grid, for stacks of coefficients."""

    def __init__(self, t: np.ndarray, omega: float, harmonics: int) -> None:
        self.w = omega * np.arange(1, harmonics + 1)
        arg = np.outer(self.w, t)
        self.s, self.c = np.sin(arg), np.cos(arg)  # (L, N)

    def series(self, coefficients: np.ndarray):
        """``_series`` of a stack of coefficients (B, n, 2, L): value, rate and acceleration, each
        (B, n, N) (axis-major: one matrix product each over all candidates and axes)."""
        shape = coefficients.shape[:2] + (self.s.shape[1],)
        a = coefficients[:, :, 0, :].reshape(-1, len(self.w))
        b = coefficients[:, :, 1, :].reshape(-1, len(self.w))
        x = (a / self.w) @ self.s - (b / self.w) @ self.c
        xd = a @ self.c + b @ self.s
        xdd = (b * self.w) @ self.c - (a * self.w) @ self.s
        return x.reshape(shape), xd.reshape(shape), xdd.reshape(shape)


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
    progress=None,
) -> FourierTrajectory:
    """The Fourier-series trajectory of ``model`` with the smallest scaled condition number of
    its base regressor (with ``friction`` columns). Limits per task axis: ``velocity`` (m/s,
    rad/s) and ``acceleration`` (m/s^2, rad/s^2), a number for all axes or one per axis;
    ``margin`` (m, rad) inside the nominal workspace box. ``samples`` per period on the
    optimiser's grid; the best of ``starts`` random starts (``seed``), each at most
    ``max_iterations`` L-BFGS-B iterations. ``progress(start, iteration, condition)``, when
    given, is called after every iteration: the start (0 .. starts − 1), the iterations done in
    it, and the best scaled condition number so far (this start's current one or an earlier
    start's result). The trajectory is periodic; ``.run(periods, ramp)`` makes it a motion from
    rest to rest."""
    n = model.dof
    limits = {}
    for name, value in (("velocity", velocity), ("acceleration", acceleration)):
        array = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
        if not (np.isfinite(array).all() and (array > 0).all()):
            raise ValueError(f"{name}: expected positive limits, one or one per axis, got {value}")
        limits[name] = array
    if not (period > 0 and harmonics >= 1 and samples >= 2 * harmonics + 1 and starts >= 1):
        raise ValueError("period > 0, harmonics >= 1, samples >= 2·harmonics + 1 and starts >= 1 are needed")
    box = np.array([model.workspace[a] for a in model.axes], dtype=float)
    lo, hi = box[:, 0] + margin, box[:, 1] - margin
    if not (lo < hi).all():
        raise ValueError(f"margin: {margin} leaves no room inside the workspace box")
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    base = base if base is not None else structural_base(model, friction)
    terms = friction_terms(friction)
    omega = 2 * np.pi / period
    coarse_t = np.linspace(0.0, period, samples, endpoint=False)
    fine_t = np.linspace(0.0, period, FINE * samples, endpoint=False)
    coarse, fine = _Grid(coarse_t, omega, harmonics), _Grid(fine_t, omega, harmonics)
    # a peak between fine samples exceeds the sampled maximum by at most (h·ω_max)^2/8 (relative)
    guard = 1.0 - (fine_t[1] * omega * harmonics) ** 2 / 2
    size = n * 2 * harmonics

    def scaled(p: np.ndarray) -> np.ndarray:
        """Candidates p (B, size) -> coefficients (B, n, 2, L) scaled to the limits."""
        coefficients = p.reshape(-1, n, 2, harmonics)
        x, xd, xdd = fine.series(coefficients)
        with np.errstate(divide="ignore"):
            k = np.minimum.reduce(
                [
                    half / np.abs(x).max(axis=2),
                    limits["velocity"] / np.abs(xd).max(axis=2),
                    limits["acceleration"] / np.abs(xdd).max(axis=2),
                ]
            )
        return coefficients * (k * guard)[:, :, None, None]

    def values(p: np.ndarray) -> np.ndarray:
        """log of the scaled condition number of each candidate p (B, size), INFEASIBLE where a
        pose cannot be taken: one regressor batch for all of them."""
        x, xd, xdd = (np.swapaxes(v, 1, 2).reshape(-1, n) for v in coarse.series(scaled(p)))
        try:
            Y = model.regressor(centre + x, xd, xdd)
            if terms:
                qd = np.einsum("nij,nj->ni", model.jacobians(centre + x).inverse_robot, xd)
                Y = np.concatenate([Y, friction_columns(qd, terms)], axis=2)
        except ValueError:
            if len(p) == 1:
                return np.array([INFEASIBLE])  # a pose the machine cannot take
            return np.concatenate([values(p[k : k + 1]) for k in range(len(p))])
        with np.errstate(divide="ignore"):
            return np.log(_scaled_conditions(base.reduce(Y).reshape(len(p), samples * n, -1)))

    def objective(p: np.ndarray) -> tuple[float, np.ndarray]:
        """Value and forward-difference gradient, the steps scipy's own '2-point' scheme takes."""
        step = np.sqrt(np.finfo(float).eps) * np.where(p >= 0, 1.0, -1.0) * np.maximum(1.0, np.abs(p))
        stacked = np.tile(p, (size + 1, 1))
        stacked[1 + np.arange(size), np.arange(size)] = p + step
        f = values(stacked)
        with np.errstate(invalid="ignore"):
            return float(f[0]), (f[1:] - f[0]) / ((p + step) - p)

    rng = np.random.default_rng(seed)
    best = None
    with _numba_threads(THREADS), _blas_threads(THREADS):
        for index in range(starts):
            start = rng.standard_normal(size)
            callback = None if progress is None else _reporter(progress, index, best[0] if best else np.inf)
            options = {"maxiter": max_iterations}
            result = scipy.optimize.minimize(
                objective, start, jac=True, method="L-BFGS-B", options=options, callback=callback
            )
            coefficients = scaled(result.x[None])[0]
            if result.fun < INFEASIBLE and _ik_feasible(model, centre, coefficients, omega, fine_t):
                if best is None or result.fun < best[0]:
                    best = (result.fun, coefficients)
    if best is None:
        raise ValueError("excitation: no feasible trajectory found; lower the limits or enlarge the workspace")
    return FourierTrajectory(
        model,
        centre,
        best[1],
        period,
        float(np.exp(best[0])),
        velocity=limits["velocity"],
        acceleration=limits["acceleration"],
        box=np.column_stack([lo, hi]),
    )


@contextlib.contextmanager
def _numba_threads(count: int | None):
    """Run the Numba kernels of this thread on ``count`` threads (None: as configured). Where
    numba is not imported (the default, native kernels run in the calling thread) nothing to set,
    and numba is not imported for it."""
    if count is None or "numba" not in sys.modules:
        yield
        return
    import numba

    previous = numba.get_num_threads()
    # NUMBA_NUM_THREADS is set from the environment when numba.config loads: not in its types
    numba.set_num_threads(min(count, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    try:
        yield
    finally:
        numba.set_num_threads(previous)


@contextlib.contextmanager
def _blas_threads(count: int | None):
    """Run the BLAS and LAPACK calls (the stacked products of the candidates, a few MB each) on
    ``count`` threads: on a loaded 2-core host a second BLAS thread waits for the busy core, and
    the 5-DOF design took three times as long (threadpoolctl, of the ``identify`` extra; nothing
    set without it or for None)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - installed with the identify extra
        threadpool_limits = None
    if count is None or threadpool_limits is None:
        yield
        return
    with threadpool_limits(limits=count, user_api="blas"):
        yield


def _reporter(progress, index: int, earlier: float):
    """An L-BFGS-B callback (scipy's ``intermediate_result`` form) that reports to ``progress``."""
    done = 0

    def callback(intermediate_result):
        nonlocal done
        done += 1
        progress(index, done, float(np.exp(min(earlier, intermediate_result.fun))))

    return callback


def _ik_feasible(model, centre, coefficients, omega, fine) -> bool:
    """The inverse kinematics holds on the fine grid (every pose reachable)."""
    x, _, _ = _series(coefficients, omega, fine)
    try:
        model.inverse_kinematics(centre + x)
    except ValueError:
        return False
    return True
