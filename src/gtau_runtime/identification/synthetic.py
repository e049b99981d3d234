"""Synthetic experiments: forces simulated from a task-space trajectory and a "true" parameter
set, for testing identification where the truth is known.

The actuator motion is exact: q from the inverse kinematics, q̇ = (dq/dx)·ẋ, and
q̈ = (dq/dx)·(ẍ − ẍ₀) with ẍ₀ the task acceleration of the motion (q, q̇, q̈ = 0) (from
``xdd = J·(qdd − (d/dt J⁻¹)·xd)``). Forces: the task-space inverse dynamics plus friction
(``Regression``'s model), plus white noise of ``noise`` times each actuator's RMS force.
"""

from __future__ import annotations

import numpy as np

from gtau_runtime.identification.data import Experiment
from gtau_runtime.identification.regression import FRICTION_TERMS, friction_columns, friction_names


def actuator_motion(model, x, xd, xdd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, q̇, q̈), each (N, n) in m, m/s, m/s^2, of the task motion (x, ẋ, ẍ)."""
    q = model.inverse_kinematics(x)
    inverse_robot = model.jacobians(x).inverse_robot
    qd = np.einsum("nij,nj->ni", inverse_robot, xd)
    _, _, xdd_rest = model.task_motion(q, qd, np.zeros_like(qd))
    qdd = np.einsum("nij,nj->ni", inverse_robot, np.asarray(xdd) - xdd_rest)
    return q, qd, qdd


def simulate(
    model,
    x,
    xd,
    xdd,
    params: dict[str, float] | None = None,
    friction: dict[str, float] | None = None,
    noise: float = 0.0,
    seed: int = 0,
    t=None,
    parameterization: str = "named",
) -> Experiment:
    """An experiment along (x, ẋ, ẍ) with inertial ``params`` (names of ``model.params``, or of
    ``model.barycentric_params`` with ``parameterization="barycentric"``) and friction
    coefficients named as the regression's (``Fv1``, ``Fc2``, ``Fo3``, ...)."""
    q, qd, qdd = actuator_motion(model, x, xd, xdd)
    tau = model.inverse_dynamics(x, xd, xdd, params=params, parameterization=parameterization)
    if friction:
        terms = tuple(t for t, prefix in FRICTION_TERMS.items() if any(k.startswith(prefix) for k in friction))
        names = friction_names(terms, model.dof)
        unknown = sorted(set(friction) - set(names))
        if unknown:
            raise ValueError(f"friction: unknown coefficient(s) {', '.join(unknown)}")
        tau = tau + friction_columns(qd, terms) @ np.array([friction.get(n, 0.0) for n in names])
    if noise:
        rng = np.random.default_rng(seed)
        rms = np.sqrt(np.mean(tau**2, axis=0))
        tau = tau + noise * rms * rng.standard_normal(tau.shape)
    return Experiment(q, qd, qdd, tau, t)
