"""Identifiability: the base parameters of a regressor (issue 5, part 2).

The regressor Φ (N·n × P, stacked over samples) is reduced by a column-pivoted QR of its
column-normalised form, Φ·D⁻¹·Π = Q·R (D the column norms, Π the pivoting):

* columns with norm ≤ ``zero_tolerance``·max norm have no effect at all;
* the rank r is the number of pivots with |R_ii| > tol, ``tol = max(rows, P)·eps·|R_00|``
  (numpy's ``matrix_rank`` rule on the pivoted diagonal);
* the first r pivoted columns are the base columns; every other column is a combination of
  them, ``Φ_dep = Φ_base·K`` with ``K = D_b·R11⁻¹·R12·D_d⁻¹``, so
  ``Φ·θ = Φ_base·(θ_base + K·θ_dep)``: each base parameter is its named parameter plus the
  dependent ones it absorbs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg

ZERO_TOLERANCE = 1e-12
"""A column whose norm is below this times the largest column norm has no effect."""


COMBINATION_TOLERANCE = 1e-10
"""A coefficient of a base parameter's combination at most this in magnitude is the QR's
round-off (1e-16 .. 1e-15 here), not a regrouping: it is 0, so that the values, the columns and
the expressions of the base parameters agree (a friction term's nominal value is 0, not 3e-15)."""


@dataclass(frozen=True)
class BaseParameters:
    """The base parameters of a regressor with named columns.

    ``base`` are the indices of the base columns (the pivots), ``dependent`` the other
    effective columns, ``zero`` the columns with no effect; ``combination`` (len(base) ×
    len(dependent)) gives ``θ_b = θ[base] + combination·θ[dependent]``.
    """

    names: tuple[str, ...]
    rank: int
    base: tuple[int, ...]
    dependent: tuple[int, ...]
    zero: tuple[int, ...]
    combination: np.ndarray
    tolerance: float
    singular_values: np.ndarray
    column_rms: np.ndarray | None = None
    """RMS per row of each base column over the motion the structure was found on (``structural_base``:
    random motion at ~0.5 m/s and ~5 m/s²), the scale against which a recording's excitation is judged."""

    @property
    def identifiable_alone(self) -> tuple[str, ...]:
        """Named parameters that are base parameters on their own (absorb nothing)."""
        alone = (
            np.all(np.abs(self.combination) <= COMBINATION_TOLERANCE, axis=1)
            if self.dependent
            else np.ones(self.rank, bool)
        )
        return tuple(self.names[j] for j, a in zip(self.base, alone) if a)

    @property
    def in_combinations(self) -> tuple[str, ...]:
        """Named parameters identifiable only within a combination."""
        involved = {self.names[j] for j in self.dependent}
        for row, j in enumerate(self.base):
            if self.dependent and np.any(np.abs(self.combination[row]) > COMBINATION_TOLERANCE):
                involved.add(self.names[j])
        return tuple(n for n in self.names if n in involved)

    @property
    def no_effect(self) -> tuple[str, ...]:
        """Parameters whose regressor column is zero: no effect on the forces at all."""
        return tuple(self.names[j] for j in self.zero)

    def expressions(self, digits: int = 6) -> list[str]:
        """Each base parameter as a linear expression in the named parameters."""
        out = []
        for row, j in enumerate(self.base):
            terms = [self.names[j]]
            for col, k in enumerate(self.dependent):
                c = float(self.combination[row, col])
                if abs(c) > COMBINATION_TOLERANCE:
                    terms.append(f"{'-' if c < 0 else '+'} {abs(c):.{digits}g}·{self.names[k]}")
            out.append(" ".join(terms))
        return out

    def values(self, theta: npt.ArrayLike) -> np.ndarray:
        """Base parameter values θ_b of a full parameter vector θ (P,)."""
        theta = np.asarray(theta, dtype=float)
        return theta[list(self.base)] + self.combination @ theta[list(self.dependent)]

    def reduce(self, phi: np.ndarray) -> np.ndarray:
        """The base regressor: the base columns of Φ (..., P) -> (..., rank)."""
        return np.asarray(phi)[..., list(self.base)]


def base_parameters(phi: np.ndarray, names: tuple[str, ...] | list[str]) -> BaseParameters:
    """Base parameters of the regressor ``phi`` (rows × P, or (N, n, P) stacked) with column
    ``names``. Rank rule and reduction: see the module docstring."""
    phi = np.asarray(phi, dtype=float)
    phi = phi.reshape(-1, phi.shape[-1])
    rows, p = phi.shape
    if len(names) != p:
        raise ValueError(f"names: {len(names)} names for {p} regressor columns")
    if not np.isfinite(phi).all():
        raise ValueError("phi: the regressor has non-finite entries")
    norms = np.linalg.norm(phi, axis=0)
    if not norms.max() > 0:
        raise ValueError("phi: every regressor column is zero")
    zero = np.flatnonzero(norms <= ZERO_TOLERANCE * norms.max())
    effective = np.flatnonzero(norms > ZERO_TOLERANCE * norms.max())
    scaled = phi[:, effective] / norms[effective]
    _, r, pivots = scipy.linalg.qr(scaled, mode="economic", pivoting=True)
    diagonal = np.abs(np.diag(r))
    tolerance = max(rows, p) * np.finfo(float).eps * diagonal[0]
    rank = int(np.sum(diagonal > tolerance))
    base_local, dep_local = pivots[:rank], pivots[rank:]
    relation = scipy.linalg.solve_triangular(r[:rank, :rank], r[:rank, rank:])  # scaled
    combination = relation * norms[effective][dep_local][None, :] / norms[effective][base_local][:, None]
    order = np.argsort(effective[base_local])  # base parameters in the named order
    base = effective[base_local][order]
    combination = combination[order]
    dep_order = np.argsort(effective[dep_local])
    dependent = effective[dep_local][dep_order]
    combination = combination[:, dep_order]
    combination[np.abs(combination) <= COMBINATION_TOLERANCE] = 0.0  # round-off, not a regrouping
    return BaseParameters(
        names=tuple(names),
        rank=rank,
        base=tuple(int(i) for i in base),
        dependent=tuple(int(i) for i in dependent),
        zero=tuple(int(i) for i in zero),
        combination=combination,
        tolerance=float(tolerance),
        singular_values=np.linalg.svd(scaled, compute_uv=False),
    )
