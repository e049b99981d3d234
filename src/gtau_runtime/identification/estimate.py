"""Estimation: least squares on the base parameters, and physically consistent estimates.

* ``ols``: θ_b = argmin ‖Y_b·θ_b − τ‖ over the stacked samples of every run (by the SVD of the
  column-scaled Y_b, never an inverse of a singular matrix); σ and %σ = 100·σ/|θ| per base
  parameter from the Newey–West covariance (``covariance.py``: residuals correlated in time, as
  a filtered recording's are), or with ``covariance="classical"`` from σ²·(Y_bᵀY_b)⁻¹,
  σ² = ‖residual‖²/(rows − rank). Both are reported; ``result.covariance_kind`` says which one
  ``std``, ``base_std`` and ``identifiable`` use.
* ``wls``: the same with the rows of each run and actuator weighted by 1/σ_ri, σ_ri the standard
  deviation of that run's and actuator's OLS residual (actuators differ in force scale and noise,
  runs in conditions); covariance (Y_bᵀ·W·Y_b)⁻¹.
* ``physical``: all inertial parameters (not only the base ones) by convex optimisation (cvxpy,
  Clarabel): the WLS objective subject to every body's pseudo-inertia
  ``J = [[tr(I)/2·1 − I, h], [hᵀ, m]]`` positive semidefinite (Wensing, Kim & Slotine 2017),
  masses ≥ ``MIN_MASS``, actuator masses, viscous and Coulomb friction ≥ 0; optionally plus
  ``regularization·‖(θ − θ_nominal)/scale‖²`` over the inertial parameters (scale: each
  nominal magnitude, at least 1e-3 of the largest; friction is not regularized), which also
  fixes the parameters the data cannot see. The bodies of the named parameters: the platform
  (first moments and inertia about the TCP, platform frame) and the three link types (inertia
  about the centre of mass, link frame); of the barycentric ones: every rigid body, with its
  full inertia tensor about its frame's origin.

Several runs make one estimate: the inertial parameters are shared, the friction of each kind of
run (connected, disconnected) is its own. ``known`` parameters (weighed, from a datasheet) are
not estimated: their columns times their values are subtracted from the forces.

What the data determine. The base parameters come from the machine's structure, not from one
experiment: a column-pivoted QR of the regressor over random motion of every kind of run in the
data (``structural_base``). A parameter is *identifiable* when it is a base parameter by itself
(no other parameter regroups with it) and its %σ is below ``POOR_STD``; everything else is a
combination, or too weakly excited, and is reported as such. And it must be *stable*: the
friction model has free choices — the width of the Coulomb term's smooth sign, the cutoff of
the rates' filter — and a parameter whose estimate moves by more than ``STABILITY_LIMIT`` σ
when they change within their range (``WIDTH_FACTORS``, ``CUTOFF_FACTORS``) is determined by
those choices, not by the data (``result.shifts``). Data that do not excite the base
parameters at all (a static, too short or degenerate recording) raise a ``ValueError`` naming
the least excited combination, instead of returning confident nonsense.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gtau_runtime.identification._inputs import choice, describe, flag, real_number, short, whole_number
from gtau_runtime.identification.base import COMBINATION_TOLERANCE, BaseParameters, base_parameters
from gtau_runtime.identification.covariance import newey_west
from gtau_runtime.identification.data import Experiment
from gtau_runtime.identification.regression import (
    KINDS,
    PARAMETERIZATIONS,
    Regression,
    actuator_mass_names,
    check_model,
    friction_columns,
    friction_names,
    friction_terms,
    inertial_names,
    parallel_filter,
    regression,
    regression_names,
)

METHODS = ("ols", "wls", "physical")
POOR_STD = 10.0
"""%σ from which the report calls a base parameter not identifiable from the data at hand."""
MIN_MASS = 1e-6
"""kg: the physically consistent estimate keeps every mass at least this."""
Body = tuple[str, tuple[str, ...] | None, tuple[str, ...]]
"""(mass, first moments or None, inertia) parameter names of one rigid body."""
BODIES: dict[str, Body] = {
    "platform": ("mp", ("mpcx", "mpcy", "mpcz"), ("Ipxx", "Ipyy", "Ipzz")),
    "short links": ("ms", None, ("Isxx", "Isyy", "Iszz")),
    "long links": ("ml", None, ("Ilxx", "Ilyy", "Ilzz")),
    "telescopic links": ("mt", None, ("Itxx", "Ityy", "Itzz")),
}
"""Bodies of the named parameters -> (mass, first moments or None (about the centre of mass),
diagonal inertia)."""
BARYCENTRIC_INERTIA = ("Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")


def bodies(names) -> dict[str, Body]:
    """The rigid bodies among parameter ``names``: ``BODIES`` for the named parameters; for the
    barycentric ones every ``{body}_m`` with its first moments and full inertia (``Ixx, Ixy, Ixz,
    Iyy, Iyz, Izz``, about the body frame's origin)."""
    names = set(names)
    if "mp" in names:
        return BODIES
    out: dict[str, Body] = {}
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
    """Eq. 6.15 per actuator: ``100·(1 − ‖y − ŷ‖/‖y − mean(y)‖)`` in %. Measured forces (N, n)
    that are constant for an actuator carry no information to fit: a ValueError naming ``measured``."""
    _informative("measured", measured)
    spread = np.linalg.norm(measured - measured.mean(axis=0), axis=0)
    return 100.0 * (1.0 - np.linalg.norm(measured - predicted, axis=0) / spread)


def _informative(label: str, tau: np.ndarray, actuators: tuple[str, ...] | None = None) -> None:
    """A ValueError starting with ``label`` when an actuator's forces (a column of ``tau``) are
    constant: all zero, or one value throughout (no spread to identify or fit anything from)."""
    constant = np.ptp(tau, axis=0) == 0
    if constant.any():
        i = int(np.argmax(constant))
        name = actuators[i] if actuators else f"actuator {i + 1}"
        raise ValueError(
            f"{label}: the measured forces of {name} are constant ({float(tau[0, i]):.6g} N in all {tau.shape[0]} "
            "samples): they carry no information to identify from (a recording without forces, or the wrong column?)"
        )


EXCITATION_LIMIT = 1e10
"""Scaled condition number of the data's base regressor above which the data do not determine
the base parameters (a static, too short or degenerate recording): a ``ValueError``."""
WEIGHT_FLOOR = 1e-6
"""WLS: a run's residual σ is taken as at least this fraction of its RMS force."""
UNEXCITED = 1e-6
"""A base column whose RMS over a recording is below this fraction of its RMS over random
motion is not excited by the recording (a machine at rest: only round-off in its rates)."""
AT_BOUND = 1e-7
"""Relative distance of a physically consistent estimate to its bound that counts as "at bound"."""
COVARIANCES = ("newey-west", "classical")
WIDTH_FACTORS = (0.5, 2.0)
"""The stability check's Coulomb widths, relative to each run's (the rates' noise is estimated
to tens of %; a factor of 2 either way covers it with room)."""
CUTOFF_FACTORS = (0.75, 1.5)
"""The stability check's cutoffs of the rates' filter, relative to each run's (15 and 30 Hz for
the default 20 Hz), for runs whose measurements are known (``Experiment.source``)."""
STABILITY_LIMIT = 2.0
"""σ (the covariance used) by which a parameter's estimate may move over the stability check's
alternatives and still count as determined by the data."""


def parameter_unit(name: str) -> str:
    """SI unit of a parameter (named, barycentric or friction) by its name."""
    base = name.split("_disconnected")[0]
    if base.startswith("Fv"):
        return "N·s/m"
    if base.startswith(("Fc", "Fo")):
        return "N"
    field = base.rsplit("_", 1)[-1] if "_" in base else base
    if field in ("m", "mp", "ms", "ml", "mt") or field.startswith("ma"):
        return "kg"
    if field.startswith("mpc") or field in ("mx", "my", "mz"):
        return "kg·m"
    if field.startswith("I"):
        return "kg·m²"
    return ""


def _structural_rows(model, kind: str, rng: np.random.Generator, samples: int, names, terms, parameterization):
    """Random motion of one kind of run, its regressor arranged as ``names``."""
    if kind == "connected":
        bounds = [model.workspace[a] for a in model.axes]
        x = np.column_stack([rng.uniform(low, high, samples) for low, high in bounds])
        xd = 0.5 * rng.standard_normal(x.shape)
        xdd = 5.0 * rng.standard_normal(x.shape)
        qd = np.einsum("nij,nj->ni", model.jacobians(x).inverse_robot, xd)
        inertial = model.regressor(x, xd, xdd, parameterization=parameterization)
    else:
        qd = 0.5 * rng.standard_normal((samples, model.dof))
        inertial = np.zeros((samples, model.dof, len(inertial_names(model, parameterization))))
        masses = actuator_mass_names(model.dof)
        columns = inertial_names(model, parameterization)
        qdd = 5.0 * rng.standard_normal(qd.shape)
        for i, name in enumerate(masses):
            inertial[:, i, columns.index(name)] = qdd[:, i]
    Y = np.concatenate([inertial, friction_columns(qd, terms)], axis=2)
    own = inertial_names(model, parameterization) + friction_names(terms, model.dof, kind)
    return Regression(Y, np.zeros(Y.shape[:2]), tuple(own), terms, parameterization, kind).columns(names)


def structural_base(
    model,
    friction: str | None = None,
    samples: int = 400,
    seed: int = 0,
    parameterization: str = "named",
    kinds: tuple[str, ...] = ("connected",),
    known: tuple[str, ...] = (),
) -> BaseParameters:
    """Base parameters of ``model`` with ``friction`` columns, from its regressor (named or
    barycentric) over random motion of each kind of run in ``kinds``: connected, random
    workspace poses with random rates (~0.5 m/s) and accelerations (~5 m/s^2); disconnected,
    random actuator rates and accelerations. Parameters in ``known`` are left out (fixed)."""
    check_model(model)
    if not isinstance(kinds, tuple) or not kinds or any(not isinstance(k, str) or k not in KINDS for k in kinds):
        raise ValueError(f"kinds: expected a tuple of some of {', '.join(KINDS)}, got {describe(kinds)}")
    samples = whole_number("samples", samples, "a whole number of samples >= 1", 1, 10**6)
    seed = whole_number("seed", seed, "a whole number >= 0", 0)
    terms = friction_terms(friction)
    names = regression_names(model, terms, parameterization, tuple(kinds))
    rng = np.random.default_rng(seed)
    Y = np.concatenate(
        [_structural_rows(model, k, rng, samples, names, terms, parameterization) for k in KINDS if k in kinds]
    )
    free = [k for k, name in enumerate(names) if name not in known]
    base = base_parameters(Y[..., free], [names[k] for k in free])
    rms = np.sqrt(np.mean(base.reduce(Y[..., free]).reshape(-1, base.rank) ** 2, axis=0))
    return dataclasses.replace(base, column_rms=rms)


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


@dataclass(frozen=True)
class RunFit:
    """How the estimate fits one run: ``fit`` actuator -> eq. 6.15 fit (%), ``sigma`` actuator ->
    the residual's standard deviation (N)."""

    name: str
    kind: str
    samples: int
    fit: dict[str, float]
    sigma: dict[str, float]


@dataclass
class IdentificationResult:
    """An estimate and how far to trust it.

    ``params``: name -> estimate (for ``ols``/``wls`` the base parameters, keyed by their
    expressions — a parameter identified alone is keyed by its own name; for ``physical`` every
    parameter); ``std``: the same keys -> σ (NaN where no covariance applies); ``fit``: actuator
    -> eq. 6.15 fit in % over all estimation samples; ``runs``: the fit and residual σ of each
    run; ``known``: the parameters fixed by the caller; ``identifiable``: the parameters the data
    determine alone; ``base``: the base parameters as expressions in the named ones;
    ``base_values``, ``base_std``: θ_b and its σ (always of the least-squares estimate), in the
    order of ``base``.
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
    known: dict[str, float] = field(default_factory=dict)
    runs: list[RunFit] = field(default_factory=list)
    names: tuple[str, ...] = ()
    """Every column of the estimate (known ones included), in regression order."""
    nominal: dict[str, float] = field(default_factory=dict)
    """Nominal values of ``names`` (friction 0): what the report measures deviations from."""
    at_bound: tuple[str, ...] = ()
    """Parameters the physically consistent estimate holds at a bound (a mass at its minimum,
    friction at 0, a body's pseudo-inertia singular)."""
    model: object = None
    parameterization: str = "named"
    covariance_kind: str = "newey-west"
    """Which covariance ``std``, ``base_std`` and ``identifiable`` use: ``"newey-west"`` or ``"classical"``."""
    classical_std: np.ndarray | None = None
    """σ of each base parameter by the classical covariance σ²·(Y_bᵀWY_b)⁻¹ (independent residuals)."""
    newey_west_std: np.ndarray | None = None
    """σ of each base parameter by the Newey–West covariance."""
    bandwidths: tuple[int, ...] = ()
    """The Newey–West bandwidth (samples) of each run."""
    shifts: np.ndarray | None = None
    """Per base parameter: the largest move of its least-squares estimate over the stability
    check's alternatives, in σ; None where not checked."""
    alternatives: tuple[str, ...] = ()
    """The stability check's alternatives (e.g. ``"Coulomb width x0.5"``)."""
    coulomb_widths: dict[str, tuple[float, ...]] = field(default_factory=dict)
    """Run -> the Coulomb term's smooth-sign width (m/s) per actuator, where known."""

    @property
    def base(self) -> list[str]:
        """The base parameters as linear expressions in the named parameters."""
        return self.structure.expressions()

    @property
    def relative_std(self) -> np.ndarray:
        """%σ = 100·σ/|θ| of each base parameter."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return 100.0 * self.base_std / np.abs(self.base_values)

    @property
    def unstable(self) -> tuple[str, ...]:
        """Base parameters (expressions) whose estimate moved by more than ``STABILITY_LIMIT`` σ
        over the stability check's alternatives."""
        if self.shifts is None:
            return ()
        expressions = self.structure.expressions()
        return tuple(expressions[k] for k in np.flatnonzero(~(self.shifts <= STABILITY_LIMIT)))

    @property
    def identifiable(self) -> tuple[str, ...]:
        """The parameters the data determine alone: base parameters by themselves (nothing
        regroups with them) whose %σ is below ``POOR_STD`` and whose estimate is stable over the
        friction model's free choices (known parameters are not identified)."""
        alone = set(self.structure.identifiable_alone)
        relative = self.relative_std
        stable = np.ones(len(relative), bool) if self.shifts is None else self.shifts <= STABILITY_LIMIT
        return tuple(
            self.structure.names[j]
            for k, j in enumerate(self.structure.base)
            if self.structure.names[j] in alone and relative[k] < POOR_STD and stable[k]
        )

    def named_values(self) -> dict[str, float]:
        """Every parameter of the estimate (``names``, known ones included) -> a value (SI), a
        full set that gives the estimate's forces: the physical estimate's own values; for a
        least-squares one, each parameter that regroups into a combination (or has no effect)
        at its nominal value and each base parameter solved from its combination's estimate."""
        if self.full is not None:
            return dict(zip(self.names, self.full.tolist()))
        values = dict(self.nominal) | dict(self.known)
        structure = self.structure
        theta = np.array([values.get(n, 0.0) for n in structure.names])
        dependent = theta[list(structure.dependent)]
        for k, j in enumerate(structure.base):
            share = structure.combination[k] @ dependent if structure.dependent else 0.0
            theta[j] = self.base_values[k] - share
        values.update(zip(structure.names, theta.tolist()))
        return {n: float(values[n]) for n in self.names}

    def status_of(self) -> dict[str, str]:
        """Every parameter -> what the data say of it: ``identified``, ``combination``, ``weak``,
        ``unstable``, ``at bound``, ``known`` or ``no effect``."""
        identified, unstable = set(self.identifiable), set(self.unstable)
        out = {}
        for name in self.names:
            if name in self.known:
                out[name] = "known"
            elif name in self.at_bound:
                out[name] = "at bound"
            elif name in identified:
                out[name] = "identified"
            elif name in self.structure.no_effect:
                out[name] = "no effect"
            elif name in self.structure.in_combinations:
                out[name] = "combination"
            else:
                out[name] = "unstable" if name in unstable else "weak"
        return out

    def write(self, path) -> Path:
        """Write the estimate as a parameter file (``.toml`` or ``.json``: ``gtau_runtime.parameters``)."""
        from gtau_runtime.parameters import write_params

        return write_params(self, path)

    @property
    def nominal_base(self) -> np.ndarray:
        """The base parameters' values at the nominal parameters (friction 0)."""
        return self.structure.values([self.nominal.get(n, 0.0) for n in self.structure.names])

    def _aligned(self, data) -> Regression:
        if isinstance(data, Experiment):
            if self.model is None:
                raise ValueError("data: this result has no machine to build an experiment's regression")
            data = regression(self.model, data, "+".join(self.friction) or None, self.parameterization)
        if not isinstance(data, Regression):
            raise ValueError(f"data: expected an Experiment or a Regression, got {describe(data)}")
        if data.dof != len(self.actuators):
            raise ValueError(f"data: {data.dof} actuators, the estimate has {len(self.actuators)}")
        missing = [n for n in data.names if n not in self.names]
        if missing:
            raise ValueError(
                f"data: the estimate has no {', '.join(missing)} (a {data.kind} run's friction was not estimated)"
            )
        return data

    def predict(self, data) -> np.ndarray:
        """Model forces (N, n) for an ``Experiment`` (its regression is built here, its kind's
        friction used) or a ``Regression``."""
        data = self._aligned(data)
        Y = data.columns(self.names)
        free = [k for k, n in enumerate(self.names) if n not in self.known]
        fixed = [k for k, n in enumerate(self.names) if n in self.known]
        tau = self.structure.reduce(Y[..., free]) @ self.base_values
        if fixed:
            tau = tau + Y[..., fixed] @ np.array([self.known[self.names[k]] for k in fixed])
        return tau

    def validate(self, data) -> dict[str, float]:
        """Eq. 6.15 fit per actuator on other (held-out) data: an ``Experiment`` or a ``Regression``."""
        data = self._aligned(data)
        _informative("data", data.tau, self.actuators)
        return dict(zip(self.actuators, fit(data.tau, self.predict(data)).tolist()))

    def report(self, truth: dict[str, float] | None = None) -> str:
        """Markdown: the runs and their fits, then one row per base parameter — its expression,
        unit, nominal value, estimate, deviation from nominal, σ, %σ and what the data say of it
        (identified alone, a combination, weak, at bound); with ``truth`` (named parameter
        values) also the true value and the error. Then the weak ones and why, the parameters
        without effect and the known ones."""
        title = self.method + (", friction " + "+".join(self.friction) if self.friction else "")
        lines = [f"# Identification ({title})", ""]
        if self.runs:
            lines.append("| run | kind | samples | fit per actuator (eq. 6.15) | residual σ per actuator |")
            lines.append("|---|---|---:|---|---|")
            for run in self.runs:
                fits = ", ".join(f"{a} {v:.2f} %" for a, v in run.fit.items())
                sigmas = ", ".join(f"{a} {v:.3g} N" for a, v in run.sigma.items())
                lines.append(f"| {run.name} | {run.kind} | {run.samples} | {fits} | {sigmas} |")
            lines.append("")
        header = "| base parameter | unit | nominal | estimate | vs nominal | σ | %σ | σ classical | status |"
        rule = "|---|---|---:|---:|---:|---:|---:|---:|---|"
        if truth:
            header += " true | error % |"
            rule += "---:|---:|"
        lines += [header, rule]
        true_base = self.structure.values([truth[n] for n in self.structure.names]) if truth else None
        nominal = self.nominal_base
        alone = set(self.structure.identifiable_alone)
        identified = set(self.identifiable)
        unstable = set(self.unstable)
        relative = self.relative_std
        classical = self.base_std if self.classical_std is None else self.classical_std
        for k, expression in enumerate(self.structure.expressions()):
            name = self.structure.names[self.structure.base[k]]
            involved = set(_involved(self.structure, k))
            bound = bool(involved & set(self.at_bound))
            if name in identified:
                status = "identified"
            elif name in alone and expression in unstable and relative[k] < POOR_STD and self.shifts is not None:
                status = f"unstable (moves {self.shifts[k]:.3g} σ)"
            elif name in alone:
                status = f"weak (%σ ≥ {POOR_STD:g})"
            else:
                status = "combination" + ("" if relative[k] < POOR_STD else ", weak")
            if bound:
                status = "at bound"
            deviation = f"{100.0 * (self.base_values[k] - nominal[k]) / abs(nominal[k]):+.1f} %" if nominal[k] else "—"
            percent = "—" if bound else _percent(relative[k])
            row = (
                f"| {expression} | {parameter_unit(name)} | {nominal[k]:.6g} | {self.base_values[k]:.6g} | {deviation} "
                f"| {self.base_std[k]:.3g} | {percent} | {classical[k]:.3g} | {status} |"
            )
            if true_base is not None:  # (there are true values)
                error = (
                    f"{100.0 * (self.base_values[k] - true_base[k]) / abs(true_base[k]):+.2f}"
                    if true_base[k] != 0
                    else "(true 0)"
                )
                row += f" {true_base[k]:.6g} | {error} |"
            lines.append(row)
        lines.append("")
        lines.append("Fit (eq. 6.15): " + ", ".join(f"{a} {v:.2f} %" for a, v in self.fit.items()))
        lines.append("")
        lines.append(
            "Identified alone (a base parameter by itself, %σ < {:g}, stable): {}.".format(
                POOR_STD, ", ".join(self.identifiable) or "none"
            )
        )
        lines.append("")
        lines.append(self._sigma_note())
        if self.coulomb_widths:
            widths = "; ".join(
                f"{run}: " + ", ".join(f"{1e6 * w:.3g}" for w in values) for run, values in self.coulomb_widths.items()
            )
            lines.append("")
            lines.append(f"Coulomb smooth-sign width per actuator (µm/s): {widths}.")
        lines.append("")
        if self.shifts is None:
            lines.append("Stability not checked (the runs were given as regressions, or stability=False).")
        else:
            moved = ", ".join(f"{e} ({self.shifts[self.base.index(e)]:.3g} σ)" for e in self.unstable)
            lines.append(
                f"Stability over {', '.join(self.alternatives)}: "
                + (
                    f"moved by more than {STABILITY_LIMIT:g} σ: {moved}."
                    if moved
                    else f"every estimate within {STABILITY_LIMIT:g} σ."
                )
            )
        weak = [k for k in range(self.structure.rank) if not relative[k] < POOR_STD]
        if weak:
            lines.append("")
            lines.append(f"Not identifiable (alone) from these data, %σ ≥ {POOR_STD:g}:")
            for k in weak:
                lines.append(f"- {_poor_reason(self, k)}")
        regrouped = [n for n in actuator_mass_names(len(self.actuators)) if n in self.structure.in_combinations]
        if regrouped:
            lines.append("")
            lines.append(
                f"The actuator masses {', '.join(regrouped)} regroup with the masses of the links and the platform "
                "(a carriage's mass moves exactly as part of the links on it do), so these data determine only the "
                "combinations above, not the masses themselves. Record a run with the Tau structure disconnected "
                "(`load_experiment(..., disconnected=True)`, thesis ch. 6) or give the actuator masses with `known=`."
            )
        if self.structure.no_effect:
            lines.append("")
            lines.append(f"No effect on the forces (not identifiable at all): {', '.join(self.structure.no_effect)}.")
        if self.known:
            lines.append("")
            lines.append(
                "Known (fixed, not estimated): "
                + ", ".join(f"{n} = {v:.6g} {parameter_unit(n)}".rstrip() for n, v in self.known.items())
                + "."
            )
        if self.at_bound:
            lines.append("")
            lines.append(f"At a bound of the physically consistent estimate: {', '.join(self.at_bound)}.")
        if self.margins:
            lines.append("")
            lines.append(
                "Smallest pseudo-inertia eigenvalue per body: "
                + ", ".join(f"{b} {v:.3g}" for b, v in self.margins.items())
            )
        return "\n".join(lines) + "\n"

    def _sigma_note(self) -> str:
        """Which σ the report and ``identifiable`` use, and what the other one is."""
        if self.covariance_kind == "classical":
            return "σ: classical (used), σ²·(YᵀWY)⁻¹ for independent residuals; Newey–West not used."
        lags = ", ".join(str(b) for b in self.bandwidths)
        return (
            f"σ: Newey–West (used), for residuals correlated in time (bandwidth {lags} samples per run); "
            "σ classical: σ²·(YᵀWY)⁻¹, for independent residuals."
        )


def _percent(value: float) -> str:
    if not np.isfinite(value):
        return "∞"
    return "> 1000" if value > 1000 else f"{value:.3g}"


def _involved(structure: BaseParameters, k: int) -> list[str]:
    """The named parameters in base parameter ``k``'s expression."""
    names = [structure.names[structure.base[k]]]
    for col, j in enumerate(structure.dependent):
        if abs(structure.combination[k, col]) > COMBINATION_TOLERANCE:
            names.append(structure.names[j])
    return names


def _poor_reason(result: IdentificationResult, k: int) -> str:
    expressions = result.structure.expressions()
    std = result.base_std
    with np.errstate(divide="ignore", invalid="ignore"):
        correlation = result.covariance / np.outer(std, std)
    np.fill_diagonal(correlation, 0.0)
    correlation = np.nan_to_num(correlation)
    partner = int(np.argmax(np.abs(correlation[k])))
    rho = correlation[k, partner]
    name = expressions[k]
    if abs(rho) >= 0.9:
        return (
            f"{name} (%σ {_percent(result.relative_std[k])}): its effect is almost that of {expressions[partner]} "
            f"(correlation {rho:+.3f}): the data move them together"
        )
    return f"{name} (%σ {_percent(result.relative_std[k])}): too little excited, its forces are small next to the noise"


def _weights(residual: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """1/σ per actuator of one run's OLS residual; σ at least ``WEIGHT_FLOOR`` of the actuator's
    RMS force, so that a run fitted to rounding error does not outweigh the others by 1e12."""
    floor = WEIGHT_FLOOR * np.sqrt(np.mean(tau**2, axis=0))
    std = np.maximum(residual.std(axis=0), floor)
    if not (std > 0).all():
        return np.ones(residual.shape[1])
    return 1.0 / std


def _stacked(blocks: list[np.ndarray], taus: list[np.ndarray], weights: list[np.ndarray]):
    A = np.concatenate([(Y * w[None, :, None]).reshape(-1, Y.shape[2]) for Y, w in zip(blocks, weights)])
    b = np.concatenate([(tau * w[None, :]).reshape(-1) for tau, w in zip(taus, weights)])
    return A, b


def _tall_svd(A: np.ndarray, b: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(singular values s, Vᵀ, Uᵀ·b or None) of a tall A = U·diag(s)·Vᵀ, by the SVD of the R of
    a QR of [A | b] (Householder, as stable as the SVD of A, and ~10 times faster for the
    rows of a recording: the small R is all the SVD sees; the column of R beside A's is Qᵀb)."""
    rows, columns = A.shape
    if rows <= columns + 1:
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        return s, Vt, None if b is None else U.T @ b
    R = np.asarray(np.linalg.qr(A if b is None else np.column_stack([A, b]), mode="r"))
    U, s, Vt = np.linalg.svd(R[:columns, :columns])
    return s, Vt, None if b is None else U.T @ R[:columns, columns]


@dataclass(frozen=True)
class _Solve:
    """A least-squares estimate: θ_b, the residual (N_r, n) of each run, its classical and
    Newey–West covariances and the latter's bandwidth per run."""

    theta: np.ndarray
    residuals: list[np.ndarray]
    classical: np.ndarray
    newey_west: np.ndarray
    bandwidths: tuple[int, ...]


def _solution(blocks: list[np.ndarray], taus: list[np.ndarray], weights: list[np.ndarray]):
    """(θ_b, column scale, singular values, Vᵀ) of the weighted least squares over the stacked
    samples of every run, by the SVD of the column-scaled system."""
    A, b = _stacked(blocks, taus, weights)
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    s, Vt, projected = _tall_svd(A / scale, b)
    assert projected is not None
    return (Vt.T @ (projected / s)) / scale, scale, s, Vt


def _least_squares(blocks: list[np.ndarray], taus: list[np.ndarray], weights: list[np.ndarray]) -> _Solve:
    """Weighted least squares with its covariances (see ``_Solve``)."""
    theta, scale, s, Vt = _solution(blocks, taus, weights)
    residuals = [tau - Y @ theta for Y, tau in zip(blocks, taus)]
    rows = sum(Y.shape[0] * Y.shape[1] for Y in blocks)
    dof = rows - len(theta)
    weighted = sum(float(np.sum((r * w) ** 2)) for r, w in zip(residuals, weights))
    sigma2 = weighted / dof if dof > 0 else np.nan
    inverse = (Vt.T / s**2) @ Vt
    classical = sigma2 * inverse / np.outer(scale, scale)
    hac, lags = newey_west(blocks, residuals, weights, scale, inverse)
    return _Solve(theta, residuals, classical, hac, tuple(lags))


def _check_excitation(blocks: list[np.ndarray], base: BaseParameters) -> None:
    """Refuse data that cannot determine the base parameters: a base column the recording does
    not excite (its RMS below ``UNEXCITED`` of its RMS over the structure's random motion, or
    zero), or a scaled condition number above ``EXCITATION_LIMIT`` (columns scaled by that same
    structural RMS, so round-off in the rates of a machine at rest does not count as motion)."""
    rows = sum(Y.shape[0] * Y.shape[1] for Y in blocks)
    if rows <= base.rank:
        raise ValueError(
            f"data: {rows} equations (samples × actuators) for {base.rank} base parameters: the recording is too short"
        )
    A, _ = _stacked(blocks, [np.zeros(Y.shape[:2]) for Y in blocks], [np.ones(Y.shape[1]) for Y in blocks])
    norms = np.linalg.norm(A, axis=0)
    if base.column_rms is not None and base.column_rms.shape == norms.shape:
        reference = base.column_rms * np.sqrt(A.shape[0])
        norms = np.where(norms < UNEXCITED * reference, 0.0, reference)
    expressions = base.expressions()
    unseen = [expressions[k] for k in np.flatnonzero(norms == 0)]
    if unseen:
        raise ValueError(
            f"data: these base parameters have no effect on the recorded forces: {', '.join(unseen)} — a static or "
            "unexcited recording (move every actuator, e.g. along gt.excitation.optimize), or fix them with known="
        )
    s, Vt, _ = _tall_svd(A / norms)
    condition = s[0] / s[-1] if s[-1] > 0 else np.inf
    if not condition < EXCITATION_LIMIT:
        weakest = np.argsort(-np.abs(Vt[-1]))[:3]
        raise ValueError(
            f"data: the recording does not excite every base parameter (scaled condition number {condition:.3g}); "
            f"the least excited combination involves {', '.join(expressions[k] for k in weakest)} — a static, too "
            "short or too simple motion: record a richer excitation (gt.excitation.optimize), add runs, or fix "
            "parameters with known="
        )


def identify(
    model,
    data,
    method: str = "ols",
    friction: str | None = None,
    regularization: float = 0.0,
    nominal: dict[str, float] | None = None,
    base: BaseParameters | None = None,
    parameterization: str = "named",
    known: dict[str, float] | None = None,
    decimate: int | None = None,
    covariance: str = "newey-west",
    coulomb_width=None,
    stability: bool = True,
) -> IdentificationResult:
    """Identify ``model``'s parameters from ``data``.

    ``data``: one run or a list of runs, each an ``Experiment``, a ``Regression`` (reused
    regressor), a tuple (q, qd, qdd, tau) or (t, q, tau) (filtered and differentiated, see
    ``Experiment.from_measurements``). Runs may differ in trajectory and kind (a disconnected run:
    ``Experiment(..., disconnected=True)``); the inertial parameters are shared, each kind's
    friction is its own. ``method``: ``"ols"``, ``"wls"`` or ``"physical"``; ``friction``: None or
    terms joined by ``+`` from ``viscous``, ``coulomb``, ``offset``. ``known``: parameter name ->
    value fixed (not estimated). ``decimate``: parallel filtering and decimation of each run
    (``regression``). ``regularization`` and ``nominal`` (default the machine's nominal
    parameters, friction 0) apply to ``physical``. ``parameterization``: the ``"named"``
    parameters (19 of ``[inertial]`` and the actuator masses) or ``"barycentric"`` (ten per rigid
    body, no symmetry assumed, and the actuator masses; ``model.barycentric_params``).
    ``covariance``: ``"newey-west"`` (residuals correlated in time) or ``"classical"``, the one
    σ and ``identifiable`` use (both are reported). ``coulomb_width`` (m/s, one or one per
    actuator): the Coulomb term's smooth-sign width for every experiment, by default from each
    one's rates' noise (``regression``). ``stability``: check that each parameter's estimate
    holds when the friction model's free choices change (see the module docstring).
    """
    check_model(model)
    method = choice("method", method, METHODS)
    regularization = real_number(
        "regularization",
        regularization,
        f"a non-negative number at most {MAX_REGULARIZATION:g}",
        lambda v: 0.0 <= v <= MAX_REGULARIZATION,
    )
    choice("parameterization", parameterization, PARAMETERIZATIONS)
    terms = friction_terms(friction)
    if base is not None and not isinstance(base, BaseParameters):
        raise ValueError(f"base: expected None or the BaseParameters of structural_base, got {describe(base)}")
    covariance_kind = choice("covariance", covariance, COVARIANCES)
    stability = flag("stability", stability)
    runs, sources = _as_regressions(model, data, friction, parameterization, decimate, coulomb_width)
    for i, run in enumerate(runs):
        if run.dof != model.dof:
            raise ValueError(f"data: run {i + 1} has {run.dof} actuators, the machine has {model.dof}")
        _informative(f"data: {run.name or f'run {i + 1}'}", run.tau, tuple(model.actuators))
    kinds = tuple(k for k in KINDS if any(r.kind == k for r in runs))
    names = regression_names(model, terms, parameterization, kinds)
    fixed = _known(known, names)
    free = [k for k, n in enumerate(names) if n not in fixed]
    if not free:
        raise ValueError(
            f"known: every parameter of the estimate ({len(names)}) is known: nothing is left to identify "
            "(leave some out of known=, or compare the model with the data by IdentificationResult.validate)"
        )
    fixed_index = [k for k, n in enumerate(names) if n in fixed]
    fixed_values = np.array([fixed[names[k]] for k in fixed_index])
    nominal_values = _nominal(model, names, parameterization, nominal)
    if base is None:
        base = structural_base(model, friction, parameterization=parameterization, kinds=kinds, known=tuple(fixed))
    if list(base.names) != [names[k] for k in free]:
        raise ValueError("base: computed for other parameters than this regression's")
    layout = _Layout(names, free, fixed_index, fixed_values, base)
    full_blocks, blocks, taus = layout.system(runs)
    _check_excitation(blocks, base)
    ones = [np.ones(r.dof) for r in runs]
    solve = _least_squares(blocks, taus, ones)
    weights = ones
    if method != "ols":
        weights = [_weights(res, tau) for res, tau in zip(solve.residuals, taus)]
        solve = _least_squares(blocks, taus, weights)
    theta, residuals = solve.theta, solve.residuals
    cov = solve.newey_west if covariance_kind == "newey-west" else solve.classical
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    shifts, alternatives = None, ()
    if stability:
        options = (friction, parameterization, decimate, coulomb_width)
        shifts, alternatives = _stability(model, runs, sources, options, layout, weights, theta, std)
    full = None
    margins: dict[str, float] = {}
    at_bound: tuple[str, ...] = ()
    expressions = base.expressions()
    params = dict(zip(expressions, theta.tolist()))
    stds = dict(zip(expressions, std.tolist()))
    if method == "physical":
        full = _physical(full_blocks, [r.tau for r in runs], weights, names, fixed, regularization, nominal_values)
        estimate = dict(zip(names, full.tolist()))
        margins = physical_margin(estimate)
        at_bound = _at_bound(estimate, margins, fixed)
        params = estimate
        stds = {name: float("nan") for name in names}
        theta = base.values(full[free])
        residuals = [tau - Yb @ theta for Yb, tau in zip(blocks, taus)]
    actuators = tuple(model.actuators)
    measured = np.concatenate([r.tau for r in runs])
    residual = np.concatenate(residuals)
    run_fits = [
        RunFit(
            name=r.name or f"run {i + 1}",
            kind=r.kind,
            samples=r.samples,
            fit=dict(zip(actuators, fit(r.tau, r.tau - res).tolist())),
            sigma=dict(zip(actuators, res.std(axis=0).tolist())),
        )
        for i, (r, res) in enumerate(zip(runs, residuals))
    ]
    total_fit = fit(measured, measured - residual)
    for label, values in [("all runs", total_fit)] + [(r.name, np.array(list(r.fit.values()))) for r in run_fits]:
        if not np.isfinite(values).all() or not np.isfinite(theta).all():
            raise ValueError(
                f"data: the estimate does not fit {label} to a finite number ({short(values.tolist())} %): the known "
                "values or the recording are out of any machine's range"
            )
    return IdentificationResult(
        method=method,
        structure=base,
        friction=runs[0].friction,
        params=params,
        std=stds,
        fit=dict(zip(actuators, total_fit.tolist())),
        base_values=theta,
        base_std=std,
        covariance=cov,
        actuators=actuators,
        full=full,
        margins=margins,
        known=fixed,
        runs=run_fits,
        names=tuple(names),
        nominal=dict(zip(names, nominal_values.tolist())),
        at_bound=at_bound,
        model=model,
        parameterization=parameterization,
        covariance_kind=covariance_kind,
        classical_std=np.sqrt(np.maximum(np.diag(solve.classical), 0.0)),
        newey_west_std=np.sqrt(np.maximum(np.diag(solve.newey_west), 0.0)),
        bandwidths=tuple(solve.bandwidths),
        shifts=shifts,
        alternatives=alternatives,
        coulomb_widths={
            r.name or f"run {i + 1}": tuple(r.coulomb_width.tolist())
            for i, r in enumerate(runs)
            if r.coulomb_width is not None and "coulomb" in r.friction
        },
    )


@dataclass(frozen=True)
class _Layout:
    """How the runs' regressions make the estimate's system: every column ``names``, the
    ``free`` ones (indices) reduced to the ``base`` parameters, the known ones (``fixed_index``,
    ``fixed_values``) moved to the forces."""

    names: list[str]
    free: list[int]
    fixed_index: list[int]
    fixed_values: np.ndarray
    base: BaseParameters

    def system(self, runs: list[Regression]) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        """(every column, the base columns, the forces less the known parameters' share) per run."""
        full = [r.columns(self.names) for r in runs]
        known = self.fixed_index
        taus = [r.tau - (Y[..., known] @ self.fixed_values if known else 0.0) for r, Y in zip(runs, full)]
        return full, [self.base.reduce(Y[..., self.free]) for Y in full], taus


def _stability(model, runs, sources, options, layout: _Layout, weights, theta, std):
    """(the largest move of each base parameter's estimate in σ, the alternatives) over the
    friction model's free choices: each run's Coulomb width times ``WIDTH_FACTORS`` and, for runs
    from measurements, the rates' cutoff times ``CUTOFF_FACTORS``; (None, ()) when no run can be
    rebuilt (runs given as regressions)."""
    friction, parameterization, decimate, width = options
    coulomb = "coulomb" in friction_terms(friction)
    shifts = np.zeros(len(theta))
    alternatives = []
    variants = [(f"Coulomb width x{f:g}", "width", f) for f in (WIDTH_FACTORS if coulomb else ())]
    variants += [(f"rate filter cutoff x{f:g}", "cutoff", f) for f in CUTOFF_FACTORS]
    for label, what, factor in variants:
        rebuilt = [_rebuilt(model, run, source, what, factor, options) for run, source in zip(runs, sources)]
        if all(new is run for new, run in zip(rebuilt, runs)):
            continue
        _, blocks, taus = layout.system(rebuilt)
        moved = _solution(blocks, taus, weights)[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            shifts = np.fmax(shifts, np.abs(moved - theta) / std)
        alternatives.append(label)
    if not alternatives:
        return None, ()
    return shifts, tuple(alternatives)


def _rebuilt(model, run: Regression, source: Experiment | None, what: str, factor: float, options) -> Regression:
    """``run`` again with its Coulomb width or its rates' cutoff times ``factor``; ``run`` itself
    where it has no experiment to rebuild from (or the cutoff leaves the filter's range)."""
    friction, parameterization, decimate, width = options
    if source is None:
        return run
    if what == "width":
        if run.coulomb_width is None:
            return run
        return regression(model, source, friction, parameterization, decimate, coulomb_width=run.coulomb_width * factor)
    measurements = source.source
    if measurements is None:
        return run
    try:
        again = measurements.experiment(measurements.cutoff * factor, source.disconnected, source.name)
    except ValueError:  # beyond Nyquist, or the record too short for the filter
        return run
    return regression(model, again, friction, parameterization, decimate, coulomb_width=width)


MAX_REGULARIZATION = 1e12
"""Largest ``regularization``: beyond it the estimate is the nominal values (and the convex
problem's data would span more than the solver resolves)."""
MAX_KNOWN = 1e6
"""Largest |value| of a known parameter in SI units (kg, kg·m, kg·m², N·s/m, N): no machine's part."""


def physical_range(name: str) -> tuple[float, float]:
    """The values a known parameter may take (SI units): masses, the principal (diagonal)
    inertias and the viscous and Coulomb friction are non-negative; every |value| is at most
    ``MAX_KNOWN``."""
    base = name.split("_disconnected")[0]
    field = base.rsplit("_", 1)[-1] if "_" in base else base
    non_negative = (
        parameter_unit(name) == "kg"
        or field in ("Ixx", "Iyy", "Izz")
        or (field.startswith("I") and len(field) == 4 and field[2] == field[3])
        or base.startswith(("Fv", "Fc"))
    )
    return (0.0 if non_negative else -MAX_KNOWN), MAX_KNOWN


def _known(known: dict[str, float] | None, names: list[str]) -> dict[str, float]:
    if known is None:
        return {}
    if not isinstance(known, Mapping):
        raise ValueError(f"known: expected a mapping of parameter name -> value, got {describe(known)}")
    unknown = sorted({_key(k) for k in known if not isinstance(k, str) or k not in names})
    if unknown:
        raise ValueError(f"known: unknown parameter(s) {', '.join(unknown)} (known are: {', '.join(names)})")
    out = {}
    for name in names:  # regression order
        if name in known:
            low, high = physical_range(name)
            unit = parameter_unit(name)
            out[name] = real_number(
                f"known.{name}",
                known[name],
                f"a number from {low:g} to {high:g} {unit}".rstrip(),
                _between(low, high),
            )
    return out


def _key(name: object) -> str:
    """A parameter name as given, for a message (shortened; a key that is no string by its repr)."""
    return short(name)[1:-1] if isinstance(name, str) and short(name)[0] in "'\"" else short(name)


def _between(low: float, high: float) -> Callable[[float], bool]:
    return lambda value: low <= value <= high


def _as_regressions(
    model, data, friction: str | None, parameterization: str, decimate, width
) -> tuple[list[Regression], list[Experiment | None]]:
    """``data`` as a list of runs (see ``identify``), and the experiment each was built from
    (None for a run given as a regression)."""
    if isinstance(data, (Experiment, Regression)):
        runs = [data]
    elif isinstance(data, (tuple, list)) and data and all(isinstance(d, (Experiment, Regression)) for d in data):
        runs = list(data)
    elif isinstance(data, (tuple, list)) and len(data) == 4:
        runs = [Experiment(*data)]
    elif isinstance(data, (tuple, list)) and len(data) == 3:
        runs = [Experiment.from_measurements(*data)]
    else:
        raise ValueError("data: expected an Experiment, a Regression, (q, qd, qdd, tau), (t, q, tau) or a list of runs")
    out = []
    for i, run in enumerate(runs):
        if isinstance(run, Regression):
            if run.friction != friction_terms(friction):
                raise ValueError(f"friction: the regression was built with {'+'.join(run.friction) or 'none'}")
            if run.parameterization != parameterization:
                raise ValueError(f"parameterization: the regression was built with {run.parameterization!r}")
            if width is not None:
                raise ValueError(
                    f"coulomb_width: run {i + 1} is a Regression, built with its own width"
                    " (give the Experiment instead)"
                )
            out.append(run if decimate is None else parallel_filter(run, decimate))
        else:
            out.append(regression(model, run, friction, parameterization, decimate, width))
    return out, [run if isinstance(run, Experiment) else None for run in runs]


def _nominal(model, names: list[str], parameterization: str, nominal: dict[str, float] | None) -> np.ndarray:
    values = dict.fromkeys(names, 0.0)
    values.update(model.params if parameterization == "named" else model.barycentric_params)
    if nominal is not None:
        if not isinstance(nominal, Mapping):
            raise ValueError(f"nominal: expected a mapping of parameter name -> value, got {describe(nominal)}")
        unknown = sorted({_key(k) for k in nominal if not isinstance(k, str) or k not in values})
        if unknown:
            raise ValueError(f"nominal: unknown parameter(s) {', '.join(unknown)}")
        for name, value in nominal.items():
            values[name] = real_number(
                f"nominal.{name}",
                value,
                f"a finite number of at most {MAX_KNOWN:g} in magnitude",
                lambda v: abs(v) <= MAX_KNOWN,
            )
    return np.array([values[n] for n in names])


def _lower_bounded(name: str) -> bool:
    return name.startswith(("Fv", "Fc", "ma"))


def _at_bound(estimate: dict[str, float], margins: dict[str, float], known: dict[str, float]) -> tuple[str, ...]:
    """Parameters a physically consistent estimate holds at a bound (see ``AT_BOUND``)."""
    scale = max((abs(v) for n, v in estimate.items() if parameter_unit(n) == "kg"), default=1.0)
    out = []
    for body, (mass, moments, inertia) in bodies(estimate).items():
        members = [mass, *(moments or ()), *inertia]
        if estimate[mass] <= MIN_MASS * (1 + 1e-3) or margins.get(body, 1.0) <= AT_BOUND * scale:
            out += [n for n in members if n not in known]
    out += [n for n, v in estimate.items() if _lower_bounded(n) and n not in known and v <= AT_BOUND * scale]
    return tuple(n for n in estimate if n in set(out))


def _physical(
    blocks: list[np.ndarray],
    taus: list[np.ndarray],
    weights: list[np.ndarray],
    names: list[str],
    known: dict[str, float],
    regularization: float,
    nominal: np.ndarray,
) -> np.ndarray:
    import cvxpy as cp

    A, b = _stacked(blocks, taus, weights)
    # ‖A·θ − b‖² = ‖R·θ − Qᵀb‖² + const: the QR keeps the problem small whatever N is
    column_scale = np.linalg.norm(A, axis=0)
    column_scale[column_scale == 0] = 1.0
    Q, R = np.linalg.qr(A / column_scale)
    theta = cp.Variable(len(names))
    index = {name: k for k, name in enumerate(names)}
    objective = cp.sum_squares(R @ cp.multiply(column_scale, theta) - Q.T @ b)
    if regularization > 0:  # inertial parameters only, each relative to its nominal size
        inertial = np.array([not n.startswith(("Fv", "Fc", "Fo")) for n in names])
        scale = np.maximum(np.abs(nominal), 1e-3 * np.abs(nominal[inertial]).max(initial=0.0))
        scale[scale == 0] = 1.0  # every nominal value 0: each relative to 1 in its unit
        weight = np.where(inertial, 1.0 / scale, 0.0)
        objective = objective + regularization * cp.sum_squares(cp.multiply(weight, theta - nominal))
    constraints = []
    for mass, moments, inertia in bodies(names).values():
        i = _inertia_tensor([theta[index[k]] for k in inertia])
        trace = 0.5 * (i[0][0] + i[1][1] + i[2][2])
        h = [theta[index[k]] for k in moments] if moments else [0.0, 0.0, 0.0]
        m = theta[index[mass]]
        sigma = [[(trace if r == c else 0.0) - i[r][c] for c in range(3)] for r in range(3)]
        J = cp.bmat([[*sigma[r], h[r]] for r in range(3)] + [[h[0], h[1], h[2], m]])
        constraints += [(J + J.T) / 2 >> 0]
        if mass not in known:
            constraints.append(m >= MIN_MASS)
    for name in names:
        if _lower_bounded(name) and name not in known:
            constraints.append(theta[index[name]] >= 0)
    for name, value in known.items():
        constraints.append(theta[index[name]] == value)
    problem = cp.Problem(cp.Minimize(objective), constraints)
    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as err:
        raise ValueError(f"physical: the convex solver failed ({err})") from None
    if problem.status not in ("optimal", "optimal_inaccurate") or theta.value is None:
        hint = " (are the known values physically consistent?)" if known else ""
        raise ValueError(f"physical: the convex problem ended {problem.status}{hint}")
    return np.asarray(theta.value, dtype=np.float64)
