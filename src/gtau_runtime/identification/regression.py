"""The identification regression: inertial columns from the generated kernels, friction columns.

    Γ_i = Φ_i(q, q̇, q̈)·θ + Fv_i·q̇_i + Fc_i·sgn_s(q̇_i) + Fo_i

with the smooth sign ``sgn_s(v) = tanh(v / COULOMB_VELOCITY)`` near zero velocity (a Coulomb
force that changes direction over ±``COULOMB_VELOCITY``, not in one sample), and the offset
``Fo_i`` a constant force (gravity compensation springs, sensor bias). Friction is per
actuator and its columns come after the inertial ones, named ``Fv1``, ``Fc1``, ``Fo1``, ...
The inertial columns are the 19 named parameters of ``[inertial]`` or, with
``parameterization="barycentric"``, the ten standard parameters of every rigid body
(``model.barycentric_params``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtau_runtime.identification.data import Experiment

COULOMB_VELOCITY = 1e-3
"""m/s: the width of the smooth sign of the Coulomb friction."""
FRICTION_TERMS = {"viscous": "Fv", "coulomb": "Fc", "offset": "Fo"}


def friction_terms(friction: str | None) -> tuple[str, ...]:
    """``None`` or terms joined by ``+`` (e.g. ``"coulomb+viscous"``) -> term names, fixed order."""
    if friction is None or friction == "":
        return ()
    terms = [t.strip() for t in str(friction).split("+")]
    unknown = [t for t in terms if t not in FRICTION_TERMS]
    if unknown:
        raise ValueError(f"friction: unknown term(s) {', '.join(unknown)} (known: {', '.join(FRICTION_TERMS)})")
    return tuple(t for t in FRICTION_TERMS if t in terms)


def friction_names(terms: tuple[str, ...], dof: int) -> list[str]:
    """Friction columns: ``Fv1..Fvn``, ``Fc1..``, ``Fo1..`` for the ``terms``, in that order."""
    return [f"{FRICTION_TERMS[t]}{i + 1}" for t in terms for i in range(dof)]


PARAMETERIZATIONS = ("named", "barycentric")


def inertial_names(model, parameterization: str = "named") -> list[str]:
    """The machine's inertial parameters: named (``model.params``) or barycentric."""
    if parameterization not in PARAMETERIZATIONS:
        raise ValueError(f"parameterization: expected one of {', '.join(PARAMETERIZATIONS)}, got {parameterization!r}")
    return list(model.params if parameterization == "named" else model.barycentric_params)


def regression_names(model, terms: tuple[str, ...], parameterization: str = "named") -> list[str]:
    """The regression's columns: the machine's inertial parameters, then the friction terms."""
    return [*inertial_names(model, parameterization), *friction_names(terms, model.dof)]


def friction_columns(qd: np.ndarray, terms: tuple[str, ...]) -> np.ndarray:
    """(N, n, len(terms)·n): friction regressor, block-diagonal per actuator."""
    n_samples, dof = qd.shape
    out = np.zeros((n_samples, dof, len(terms) * dof))
    for k, term in enumerate(terms):
        if term == "viscous":
            value = qd
        elif term == "coulomb":
            value = np.tanh(qd / COULOMB_VELOCITY)
        else:
            value = np.ones_like(qd)
        for i in range(dof):
            out[:, i, k * dof + i] = value[:, i]
    return out


@dataclass(frozen=True)
class Regression:
    """Stacked regression ``tau = Y·θ`` of one experiment: Y (N, n, P), tau (N, n), names (P)."""

    Y: np.ndarray
    tau: np.ndarray
    names: tuple[str, ...]
    friction: tuple[str, ...]
    parameterization: str = "named"

    @property
    def dof(self) -> int:
        """Number of actuators n."""
        return self.tau.shape[1]

    def with_forces(self, tau: np.ndarray) -> Regression:
        """The same regressor with other measured forces."""
        tau = np.asarray(tau, dtype=np.float64)
        if tau.shape != self.tau.shape:
            raise ValueError(f"tau: expected shape {self.tau.shape}, got {tau.shape}")
        return Regression(self.Y, tau, self.names, self.friction, self.parameterization)


def regression(model, data: Experiment, friction: str | None = None, parameterization: str = "named") -> Regression:
    """The regression of ``data`` for machine ``model`` (``Gantry3`` or ``Gantry5``): inertial
    columns by the joint-space regressor kernel (forward kinematics inside), then friction."""
    terms = friction_terms(friction)
    names = regression_names(model, terms, parameterization)
    if data.q.shape[1] != model.dof:
        raise ValueError(f"data: {data.q.shape[1]} actuators, the machine has {model.dof}")
    inertial = model.regressor_joint(data.q, data.qd, data.qdd, parameterization=parameterization)
    Y = np.concatenate([inertial, friction_columns(data.qd, terms)], axis=2)
    return Regression(Y, data.tau, tuple(names), terms, parameterization)
