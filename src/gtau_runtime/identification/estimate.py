"""Estimation: least squares on the base parameters, and physically consistent estimates.

* ``ols``: θ_b = argmin ‖Y_b·θ_b − τ‖ over the stacked samples; covariance σ²·(Y_bᵀY_b)⁻¹ with
  σ² = ‖residual‖²/(rows − rank); σ and %σ = 100·σ/|θ| per base parameter.
* ``wls``: the same with each actuator's rows weighted by 1/σ_i, σ_i the standard deviation of
  that actuator's OLS residual (actuators differ in force scale and noise); covariance
  (Y_bᵀ·W·Y_b)⁻¹.
* ``physical``: all inertial parameters (not only the base ones) by convex optimisation (cvxpy,
  Clarabel): the WLS objective subject to every body's pseudo-inertia
  ``J = [[tr(I)/2·1 − I, h], [hᵀ, m]]`` positive semidefinite (Wensing, Kim & Slotine 2017),
  masses ≥ ``MIN_MASS``, viscous and Coulomb friction ≥ 0; optionally plus
  ``regularization·‖(θ − θ_nominal)/scale‖²`` over the inertial parameters (scale: each
  nominal magnitude, at least 1e-3 of the largest; friction is not regularized), which also
  fixes the parameters the data cannot see. The bodies of the named parameters: the platform
  (first moments and inertia about the TCP, platform frame) and the three link types (inertia
  about the centre of mass, link frame); of the barycentric ones: every rigid body, with its
  full inertia tensor about its frame's origin.

The base parameters come from the machine's structure, not from one experiment: a column-pivoted
QR of the regressor over random workspace motion (``structural_base``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gtau_runtime.identification.base import BaseParameters, base_parameters
from gtau_runtime.identification.data import Experiment
from gtau_runtime.identification.regression import (
    Regression,
    friction_columns,
    friction_terms,
    regression,
    regression_names,
)

METHODS = ("ols", "wls", "physical")
POOR_STD = 10.0
"""%σ from which the report calls a base parameter not identifiable from the data at hand."""
MIN_MASS = 1e-6
"""kg: the physically consistent estimate keeps every mass at least this."""
BODIES = {
    "platform": ("mp", ("mpcx", "mpcy", "mpcz"), ("Ipxx", "Ipyy", "Ipzz")),
    "short links": ("ms", None, ("Isxx", "Isyy", "Iszz")),
    "long links": ("ml", None, ("Ilxx", "Ilyy", "Ilzz")),
    "telescopic links": ("mt", None, ("Itxx", "Ityy", "Itzz")),
}
"""Bodies of the named parameters -> (mass, first moments or None (about the centre of mass),
diagonal inertia)."""
BARYCENTRIC_INERTIA = ("Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")


def bodies(names) -> dict[str, tuple[str, tuple[str, ...] | None, tuple[str, ...]]]:
    """The rigid bodies among parameter ``names``: ``BODIES`` for the named parameters; for the
    barycentric ones every ``{body}_m`` with its first moments and full inertia (``Ixx, Ixy, Ixz,
    Iyy, Iyz, Izz``, about the body frame's origin)."""
    names = set(names)
    if "mp" in names:
        return BODIES
    out = {}
    for name in sorted(n for n in names if n.endswith("_m")):
        body = name[: -len("_m")]
        out[body] = (
            name,
            tuple(f"{body}_{f}" for f in ("mx", "my", "mz")),
            tuple(f"{body}_{f}" for f in BARYCENTRIC_INERTIA),
        )
    return out


def _inertia_tensor(values: list) -> list[list]:
    """3 x 3 inertia from (Ixx, Iyy, Izz) or (Ixx, Ixy, Ixz, Iyy, Iyz, Izz)."""
    if len(values) == 3:
        return [[values[0], 0.0, 0.0], [0.0, values[1], 0.0], [0.0, 0.0, values[2]]]
    xx, xy, xz, yy, yz, zz = values
    return [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]


def fit(measured: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """Eq. 6.15 per actuator: ``100·(1 − ‖y − ŷ‖/‖y − mean(y)‖)`` in %."""
    spread = np.linalg.norm(measured - measured.mean(axis=0), axis=0)
    return 100.0 * (1.0 - np.linalg.norm(measured - predicted, axis=0) / spread)


def structural_base(
    model, friction: str | None = None, samples: int = 400, seed: int = 0, parameterization: str = "named"
) -> BaseParameters:
    """Base parameters of ``model`` with ``friction`` columns, from its regressor (named or
    barycentric) over random workspace poses with random rates (~0.5 m/s) and accelerations
    (~5 m/s^2)."""
    names = regression_names(model, friction_terms(friction), parameterization)
    rng = np.random.default_rng(seed)
    axes = ("x", "y", "z", "rx", "rz")[: model.dof]
    x = np.column_stack([rng.uniform(*model.workspace[a], samples) for a in axes])
    xd = 0.5 * rng.standard_normal(x.shape)
    xdd = 5.0 * rng.standard_normal(x.shape)
    qd = np.einsum("nij,nj->ni", model.jacobians(x).inverse_robot, xd)
    terms = friction_terms(friction)
    inertial = model.regressor(x, xd, xdd, parameterization=parameterization)
    Y = np.concatenate([inertial, friction_columns(qd, terms)], axis=2)
    return base_parameters(Y, names)


def pseudo_inertias(params: dict[str, float]) -> dict[str, np.ndarray]:
    """Body -> its 4 x 4 pseudo-inertia ``[[tr(I)/2·1 − I, h], [hᵀ, m]]`` from parameter values
    (named or barycentric, see ``bodies``)."""
    out = {}
    for body, (mass, moments, inertia) in bodies(params).items():
        i = np.array(_inertia_tensor([params[k] for k in inertia]))
        sigma = 0.5 * np.trace(i) * np.eye(3) - i
        h = np.zeros(3) if moments is None else np.array([params[k] for k in moments])
        out[body] = np.block([[sigma, h[:, None]], [h[None, :], np.array([[params[mass]]])]])
    return out


def physical_margin(params: dict[str, float]) -> dict[str, float]:
    """Body -> the smallest eigenvalue of its pseudo-inertia (≥ 0: physically consistent)."""
    return {body: float(np.linalg.eigvalsh(j).min()) for body, j in pseudo_inertias(params).items()}


@dataclass
class IdentificationResult:
    """An estimate and how far to trust it.

    ``params``: name -> estimate (for ``ols``/``wls`` the base parameters, keyed by their
    expressions; for ``physical`` every named parameter); ``std``: the same keys -> σ (NaN
    where no covariance applies); ``fit``: actuator -> eq. 6.15 fit in % on the estimation data;
    ``base``: the base parameters as expressions in the named ones; ``base_values``,
    ``base_std``: θ_b and its σ, in the order of ``base``.
    """

    method: str
    structure: BaseParameters
    """The base-parameter structure (indices, combinations, parameters without effect)."""
    friction: tuple[str, ...]
    params: dict[str, float]
    std: dict[str, float]
    fit: dict[str, float]
    base_values: np.ndarray
    base_std: np.ndarray
    covariance: np.ndarray
    actuators: tuple[str, ...]
    full: np.ndarray | None = None
    margins: dict[str, float] = field(default_factory=dict)

    @property
    def base(self) -> list[str]:
        """The base parameters as linear expressions in the named parameters."""
        return self.structure.expressions()

    @property
    def relative_std(self) -> np.ndarray:
        """%σ = 100·σ/|θ| of each base parameter."""
        return 100.0 * self.base_std / np.abs(self.base_values)

    def predict(self, data: Regression) -> np.ndarray:
        """Model forces (N, n) for a regression (``regression(model, experiment, friction)``)."""
        return self.structure.reduce(data.Y) @ self.base_values

    def validate(self, data: Regression) -> dict[str, float]:
        """Eq. 6.15 fit per actuator on other (held-out) data."""
        return dict(zip(self.actuators, fit(data.tau, self.predict(data)).tolist()))

    def report(self, truth: dict[str, float] | None = None) -> str:
        """A Markdown table of the base parameters: expression, estimate, σ, %σ (and the error
        against ``truth``, named parameter values, when given)."""
        lines = [f"# Identification ({self.method}{', friction ' + '+'.join(self.friction) if self.friction else ''})"]
        lines.append("")
        lines.append("| base parameter | estimate | σ | %σ |" + (" true | error % |" if truth else ""))
        lines.append("|---|---:|---:|---:|" + ("---:|---:|" if truth else ""))
        true_base = self.structure.values([truth[n] for n in self.structure.names]) if truth else None
        for k, expression in enumerate(self.structure.expressions()):
            row = f"| {expression} | {self.base_values[k]:.6g} | {self.base_std[k]:.3g} | {self.relative_std[k]:.3g} |"
            if truth:
                if true_base[k] != 0:
                    error = f"{100.0 * (self.base_values[k] - true_base[k]) / abs(true_base[k]):+.2f}"
                else:
                    error = "(true 0)"
                row += f" {true_base[k]:.6g} | {error} |"
            lines.append(row)
        lines.append("")
        lines.append("Fit (eq. 6.15): " + ", ".join(f"{a} {v:.2f} %" for a, v in self.fit.items()))
        weak = [k for k in range(self.structure.rank) if not self.relative_std[k] < POOR_STD]
        if weak:
            lines.append("")
            lines.append(f"Not identifiable (alone) from these data, %σ ≥ {POOR_STD:g}:")
            for k in weak:
                lines.append(f"- {_poor_reason(self, k)}")
        if self.structure.no_effect:
            lines.append("")
            lines.append(f"No effect on the forces (not identifiable at all): {', '.join(self.structure.no_effect)}.")
        if self.margins:
            lines.append("")
            lines.append(
                "Smallest pseudo-inertia eigenvalue per body: "
                + ", ".join(f"{b} {v:.3g}" for b, v in self.margins.items())
            )
        return "\n".join(lines) + "\n"


def _poor_reason(result: IdentificationResult, k: int) -> str:
    expressions = result.structure.expressions()
    std = result.base_std
    correlation = result.covariance / np.outer(std, std)
    np.fill_diagonal(correlation, 0.0)
    partner = int(np.argmax(np.abs(correlation[k])))
    rho = correlation[k, partner]
    name = expressions[k]
    if abs(rho) >= 0.9:
        return (
            f"{name} (%σ {result.relative_std[k]:.3g}): its effect is almost that of {expressions[partner]} "
            f"(correlation {rho:+.3f}): the data move them together"
        )
    return f"{name} (%σ {result.relative_std[k]:.3g}): too little excited, its forces are small next to the noise"


def _weights(residual: np.ndarray) -> np.ndarray:
    std = residual.std(axis=0)
    if not (std > 0).all():
        return np.ones(residual.shape[1])
    return 1.0 / std


def _least_squares(Yb: np.ndarray, tau: np.ndarray, weights: np.ndarray):
    """Weighted least squares over stacked samples: (θ_b, covariance, residual (N, n))."""
    A = (Yb * weights[None, :, None]).reshape(-1, Yb.shape[2])
    b = (tau * weights[None, :]).reshape(-1)
    theta, *_ = np.linalg.lstsq(A, b, rcond=None)
    residual = tau - Yb @ theta
    dof = A.shape[0] - A.shape[1]
    sigma2 = float(np.sum((residual * weights) ** 2) / dof) if dof > 0 else np.nan
    covariance = sigma2 * np.linalg.inv(A.T @ A)
    return theta, covariance, residual


def identify(
    model,
    data,
    method: str = "ols",
    friction: str | None = None,
    regularization: float = 0.0,
    nominal: dict[str, float] | None = None,
    base: BaseParameters | None = None,
    parameterization: str = "named",
) -> IdentificationResult:
    """Identify ``model``'s parameters from ``data``.

    ``data``: an ``Experiment``, a ``Regression`` (reused regressor), a tuple (q, qd, qdd, tau)
    or (t, q, tau) (filtered and differentiated, see ``Experiment.from_measurements``).
    ``method``: ``"ols"``, ``"wls"`` or ``"physical"``; ``friction``: None or terms joined by
    ``+`` from ``viscous``, ``coulomb``, ``offset``. ``regularization`` and ``nominal`` (default
    the machine's nominal parameters, friction 0) apply to ``physical``. ``parameterization``:
    the 19 ``"named"`` parameters of ``[inertial]`` or ``"barycentric"`` (ten per rigid body,
    no symmetry assumed; ``model.barycentric_params``).
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    if not (np.isfinite(regularization) and regularization >= 0):
        raise ValueError(f"regularization: expected a number >= 0, got {regularization}")
    reg = _as_regression(model, data, friction, parameterization)
    base = base if base is not None else structural_base(model, friction, parameterization=parameterization)
    if list(base.names) != list(reg.names):
        raise ValueError("base: computed for other parameters than this regression's")
    Yb = base.reduce(reg.Y)
    theta, covariance, residual = _least_squares(Yb, reg.tau, np.ones(reg.dof))
    if method != "ols":
        theta, covariance, residual = _least_squares(Yb, reg.tau, _weights(residual))
    std = np.sqrt(np.diag(covariance))
    full = None
    margins: dict[str, float] = {}
    expressions = base.expressions()
    params = dict(zip(expressions, theta.tolist()))
    stds = dict(zip(expressions, std.tolist()))
    if method == "physical":
        weights = _weights(residual)
        full = _physical(reg, weights, regularization, _nominal(model, reg, nominal))
        estimate = dict(zip(reg.names, full.tolist()))
        margins = physical_margin(estimate)
        params = estimate
        stds = {name: float("nan") for name in reg.names}
        theta = base.values(full)
        residual = reg.tau - Yb @ theta
    actuators = tuple(model.actuators)
    return IdentificationResult(
        method=method,
        structure=base,
        friction=reg.friction,
        params=params,
        std=stds,
        fit=dict(zip(actuators, fit(reg.tau, reg.tau - residual).tolist())),
        base_values=theta,
        base_std=std,
        covariance=covariance,
        actuators=actuators,
        full=full,
        margins=margins,
    )


def _as_regression(model, data, friction: str | None, parameterization: str) -> Regression:
    if isinstance(data, Regression):
        if data.friction != friction_terms(friction):
            raise ValueError(f"friction: the regression was built with {'+'.join(data.friction) or 'none'}")
        if data.parameterization != parameterization:
            raise ValueError(f"parameterization: the regression was built with {data.parameterization!r}")
        return data
    if isinstance(data, Experiment):
        return regression(model, data, friction, parameterization)
    if isinstance(data, (tuple, list)) and len(data) == 4:
        return regression(model, Experiment(*data), friction, parameterization)
    if isinstance(data, (tuple, list)) and len(data) == 3:
        return regression(model, Experiment.from_measurements(*data), friction, parameterization)
    raise ValueError("data: expected an Experiment, a Regression, (q, qd, qdd, tau) or (t, q, tau)")


def _nominal(model, reg: Regression, nominal: dict[str, float] | None) -> np.ndarray:
    values = dict.fromkeys(reg.names, 0.0)
    values.update(model.params if reg.parameterization == "named" else model.barycentric_params)
    if nominal:
        unknown = sorted(set(nominal) - set(values))
        if unknown:
            raise ValueError(f"nominal: unknown parameter(s) {', '.join(unknown)}")
        values.update(nominal)
    return np.array([values[n] for n in reg.names])


def _physical(reg: Regression, weights: np.ndarray, regularization: float, nominal: np.ndarray) -> np.ndarray:
    import cvxpy as cp

    A = (reg.Y * weights[None, :, None]).reshape(-1, reg.Y.shape[2])
    b = (reg.tau * weights[None, :]).reshape(-1)
    # ‖A·θ − b‖² = ‖R·θ − Qᵀb‖² + const: the QR keeps the problem small whatever N is
    column_scale = np.linalg.norm(A, axis=0)
    column_scale[column_scale == 0] = 1.0
    Q, R = np.linalg.qr(A / column_scale)
    theta = cp.Variable(len(reg.names))
    index = {name: k for k, name in enumerate(reg.names)}
    objective = cp.sum_squares(R @ cp.multiply(column_scale, theta) - Q.T @ b)
    if regularization > 0:  # inertial parameters only, each relative to its nominal size
        inertial = np.array([not n.startswith(("Fv", "Fc", "Fo")) for n in reg.names])
        scale = np.maximum(np.abs(nominal), 1e-3 * np.abs(nominal[inertial]).max())
        weight = np.where(inertial, 1.0 / scale, 0.0)
        objective = objective + regularization * cp.sum_squares(cp.multiply(weight, theta - nominal))
    constraints = []
    for mass, moments, inertia in bodies(reg.names).values():
        i = _inertia_tensor([theta[index[k]] for k in inertia])
        trace = 0.5 * (i[0][0] + i[1][1] + i[2][2])
        h = [theta[index[k]] for k in moments] if moments else [0.0, 0.0, 0.0]
        m = theta[index[mass]]
        sigma = [[(trace if r == c else 0.0) - i[r][c] for c in range(3)] for r in range(3)]
        J = cp.bmat([[*sigma[r], h[r]] for r in range(3)] + [[h[0], h[1], h[2], m]])
        constraints += [(J + J.T) / 2 >> 0, m >= MIN_MASS]
    for name in reg.names:
        if name.startswith(("Fv", "Fc")):
            constraints.append(theta[index[name]] >= 0)
    problem = cp.Problem(cp.Minimize(objective), constraints)
    problem.solve(solver=cp.CLARABEL)
    if problem.status not in ("optimal", "optimal_inaccurate") or theta.value is None:
        raise ValueError(f"physical: the convex problem ended {problem.status}")
    return np.asarray(theta.value, dtype=np.float64)
