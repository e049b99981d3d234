"""One sample from Python in microseconds: the checks of a single-sample call, compiled.

A call with one sample (``x`` of shape ``(n,)``) of the common kind (float64, C-contiguous,
writeable ndarrays; the nominal parameters) goes through ``SingleSample``: a compiled check
that every input is finite (it also refuses every other type, layout, dtype or a read-only
array: a ``TypeError`` of its fixed signature, never a new compilation), the generated
single-sample kernel, and a compiled check of its outputs. Anything else -- an input of
another kind, a nonzero status, a non-finite entry, a mass matrix near the conditioning limit
-- returns None, and the machine runs its general path, which gives the result or the error
message as for any batch. The fast path never decides an error, so its errors are the general
path's, word for word.

The kernels are the ones the batches run per sample, in the calling thread: Numba's thread
pool is never woken for one sample.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import types

from gtau_runtime._native import CONDITION_SHORTCUT

_VECTOR = types.Array(types.float64, 1, "C")
_MATRIX = types.Array(types.float64, 2, "C")


def _checker(*signature):
    """An njit function compiled (cached) for ``signature`` only: other argument types raise a
    ``TypeError`` instead of compiling again."""

    def decorate(function):
        dispatcher = numba.njit([types.boolean(*signature)], cache=True, nogil=True)(function)
        dispatcher.disable_compile()
        return dispatcher

    return decorate


@numba.njit(cache=True, nogil=True, inline="always")
def _finite(a) -> bool:  # pragma: no cover - compiled
    for value in a.flat:
        if not math.isfinite(value):
            return False
    return True


@_checker(_VECTOR)
def finite1(a):  # pragma: no cover - compiled
    """All entries of ``a`` finite."""
    return _finite(a)


@_checker(_VECTOR, _VECTOR, _VECTOR)
def finite3(a, b, c):  # pragma: no cover - compiled
    """All entries of ``a``, ``b`` and ``c`` finite."""
    return _finite(a) and _finite(b) and _finite(c)


@_checker(_VECTOR, _VECTOR, _VECTOR, _VECTOR)
def finite4(a, b, c, d):  # pragma: no cover - compiled
    """All entries of ``a``, ``b``, ``c`` and ``d`` finite."""
    return _finite(a) and _finite(b) and _finite(c) and _finite(d)


@_checker(_MATRIX)
def finite_matrix(a):  # pragma: no cover - compiled
    """All entries of the matrix ``a`` finite."""
    return _finite(a)


@numba.njit(cache=True, nogil=True)
def condition_bound(matrix):  # pragma: no cover - compiled
    """An upper bound of the 2-norm condition number of the symmetric ``matrix`` (its lower
    triangle, as ``eigvalsh`` reads it), at most n^1.5 times too large: ‖M‖_F·‖L⁻¹‖_F² with
    M = L·Lᵀ (‖M⁻¹‖₂ ≤ ‖L⁻¹‖_F²). Inf when M is not positive definite (Cholesky fails), NaN for
    non-finite entries."""
    n = matrix.shape[0]
    lower = np.zeros((n, n))
    norm2 = 0.0
    for i in range(n):
        for j in range(i + 1):
            value = matrix[i, j]
            norm2 += value * value if i == j else 2.0 * value * value
            for k in range(j):
                value -= lower[i, k] * lower[j, k]
            if i == j:
                if not value > 0.0:
                    return math.inf if math.isfinite(value) else math.nan
                lower[i, i] = math.sqrt(value)
            else:
                lower[i, j] = value / lower[j, j]
    inverse = np.zeros((n, n))
    total = 0.0
    for j in range(n):
        inverse[j, j] = 1.0 / lower[j, j]
        total += inverse[j, j] * inverse[j, j]
        for i in range(j + 1, n):
            value = 0.0
            for k in range(j, i):
                value -= lower[i, k] * inverse[k, j]
            inverse[i, j] = value / lower[i, i]
            total += inverse[i, j] * inverse[i, j]
    return math.sqrt(norm2) * total


@_checker(_MATRIX, _VECTOR)
def forward_dynamics_ok(mass, xdd):  # pragma: no cover - compiled
    """M finite and well conditioned (``CONDITION_SHORTCUT``), and ẍ finite."""
    return _finite(mass) and _finite(xdd) and condition_bound(mass) <= CONDITION_SHORTCUT


class SingleSample:
    """The fast single-sample calls of a machine on the Numba backend (see the module
    docstring): each returns the result, or None for the general path to take over.

    ``module`` is the generated Numba module, ``n`` the degrees of freedom, ``theta`` the
    nominal parameter vector (a private, writeable copy: never handed out).

    A batch (``x`` not 1-D) is refused in Python before any compiled call: the compiled checks
    would refuse it too, by their fixed signature, but Numba takes about 70 us to build that
    ``TypeError`` (its message lists the signatures), more than a whole batch of a few samples."""

    def __init__(self, module, n: int, theta: np.ndarray) -> None:
        self.n = n
        self.theta = np.array(theta, dtype=np.float64)  # writeable, C-contiguous: the kernels' type
        self._inverse_dynamics = module.inverse_dynamics
        self._ik = module.ik
        self._mass_matrix = module.mass_matrix
        self._forward_dynamics = module.forward_dynamics

    def inverse_dynamics(self, x, xd, xdd):
        if not (type(x) is np.ndarray and type(xd) is np.ndarray and type(xdd) is np.ndarray) or x.ndim != 1:
            return None  # a batch: see ``SingleSample``
        try:
            if not finite3(x, xd, xdd):
                return None
            tau = np.empty(self.n)
            if self._inverse_dynamics(x, xd, xdd, self.theta, tau):
                return None
        except (TypeError, ValueError):  # another type (no compiled signature) or shape
            return None
        return tau if finite1(tau) else None

    def inverse_kinematics(self, x):
        """(q, rY, phi, theta) or None."""
        if type(x) is not np.ndarray or x.ndim != 1:
            return None
        try:
            if not finite1(x):
                return None
            q, ry, phi, theta = np.empty(self.n), np.empty(1), np.empty(6), np.empty(6)
            if self._ik(x, q, ry, phi, theta):
                return None
        except (TypeError, ValueError):
            return None
        return (q, ry, phi, theta) if finite4(q, ry, phi, theta) else None

    def mass_matrix(self, x):
        if type(x) is not np.ndarray or x.ndim != 1:
            return None
        try:
            if not finite1(x):
                return None
            mass = np.empty((self.n, self.n))
            if self._mass_matrix(x, self.theta, mass):
                return None
        except (TypeError, ValueError):
            return None
        return mass if finite_matrix(mass) else None

    def forward_dynamics(self, x, xd, tau):
        if not (type(x) is np.ndarray and type(xd) is np.ndarray and type(tau) is np.ndarray) or x.ndim != 1:
            return None
        try:
            if not finite3(x, xd, tau):
                return None
            n = self.n
            mass, xdd = np.empty((n, n)), np.empty(n)
            if self._mass_matrix(x, self.theta, mass) or self._forward_dynamics(x, xd, tau, self.theta, xdd):
                return None
        except (TypeError, ValueError):
            return None
        return xdd if forward_dynamics_ok(mass, xdd) else None
