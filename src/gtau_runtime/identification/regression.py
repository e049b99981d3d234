"""The identification regression: inertial columns from the generated kernels, friction columns.

    Γ_i = Φ_i(q, q̇, q̈)·θ + Fv_i·q̇_i + Fc_i·sgn_w(q̇_i) + Fo_i

with the smooth sign ``sgn_w(v) = tanh(v / w_i)`` and the offset ``Fo_i`` a constant force
(gravity compensation springs, sensor bias). The machine's Coulomb force has the sign of the
*true* rate; the regression knows only the filtered rate, whose noise (σ_i, the experiment's
``velocity_noise``, estimated from the recording) makes that sign uncertain where the axis
moves slowly. The expected true sign given the filtered rate v is erf(v / (√2·σ_i)), which
``tanh(v / w_i)`` matches in slope at 0 with ``w_i = √(π/2)·σ_i`` (``COULOMB_NOISE_WIDTHS``
σ): that is the width. A width fixed beforehand does not hold: on the 5-DOF machine's slow
telescopic actuators (a few µm/s of noise, 5-10 % of samples below 2 mm/s), 1 mm/s put Fv4 and
Fv5 8-9 % low and Fc4, Fc5 2-3 % high, 8-17 σ off; the width from the noise (~5 µm/s) brings
them within 0.3 %. Rates given without their noise (an ``Experiment`` of exact or externally
derived rates) get ``COULOMB_VELOCITY``; ``coulomb_width`` sets the width explicitly. Friction is per
actuator and its columns come after the inertial ones, named ``Fv1``, ``Fc1``, ``Fo1``, ...
The inertial columns are the machine's named parameters (the 19 of ``[inertial]``, then the
actuator masses ``ma1`` .. ``ma_n``) or, with ``parameterization="barycentric"``, the ten
standard parameters of every rigid body and the actuator masses (``model.barycentric_params``).

A *disconnected* run (the Tau structure taken off) has only the actuator-mass columns
(``Γ_i = ma_i·q̈_i``) and friction of its own: an actuator's friction changes when the structure
loads it (thesis ch. 6), so those columns are named ``Fv1_disconnected``, ... and estimated
separately, while the inertial parameters are shared by every run.

Parallel filtering (Gautier 1997): with ``decimate=k`` the regressor columns and the forces are
filtered by one zero-phase low-pass filter (Butterworth, cutoff 0.8 × the decimated Nyquist
frequency), the filter's settling samples are dropped at both ends, and every k-th sample is
kept. The model is linear in θ, so filtering both sides alike keeps it exact while removing
what lies above the band of the motion (noise, the unmodelled flexibility) and shrinking the
regression k-fold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from gtau_runtime.friction import COULOMB_VELOCITY, smooth_sign
from gtau_runtime.identification._inputs import choice, describe, short, whole_number
from gtau_runtime.identification.data import FILTER_ORDER, Experiment, settling_bound, settling_samples
from gtau_runtime.machine import GantryMachine, _real_array

COULOMB_NOISE_WIDTHS = float(np.sqrt(np.pi / 2.0))
"""The smooth sign's width in standard deviations of the rates' noise (see the module docstring)."""
FRICTION_TERMS = {"viscous": "Fv", "coulomb": "Fc", "offset": "Fo"}
KINDS = ("connected", "disconnected")
"""Kinds of run: with the Tau structure, or the actuators alone."""
DECIMATION_CUTOFF = 0.8
"""Parallel filtering's cutoff as a fraction of the decimated Nyquist frequency."""


def friction_terms(friction: str | None) -> tuple[str, ...]:
    """``None`` or terms joined by ``+`` (e.g. ``"coulomb+viscous"``) -> term names, fixed order."""
    if friction is None or (isinstance(friction, str) and friction == ""):
        return ()
    if not isinstance(friction, str):
        raise ValueError(
            f"friction: expected None or terms joined by + ({', '.join(FRICTION_TERMS)}), got {describe(friction)}"
        )
    terms = [t.strip() for t in friction.split("+")]
    unknown = [t for t in terms if t not in FRICTION_TERMS]
    if unknown:
        raise ValueError(f"friction: unknown term(s) {', '.join(unknown)} (known: {', '.join(FRICTION_TERMS)})")
    return tuple(t for t in FRICTION_TERMS if t in terms)


def friction_names(terms: tuple[str, ...], dof: int, kind: str = "connected") -> list[str]:
    """Friction columns: ``Fv1..Fvn``, ``Fc1..``, ``Fo1..`` for the ``terms``, in that order; a
    disconnected run's carry the suffix ``_disconnected``."""
    suffix = "" if kind == "connected" else f"_{kind}"
    return [f"{FRICTION_TERMS[t]}{i + 1}{suffix}" for t in terms for i in range(dof)]


PARAMETERIZATIONS = ("named", "barycentric")


def inertial_names(model, parameterization: str = "named") -> list[str]:
    """The machine's inertial parameters: named (``model.params``) or barycentric."""
    choice("parameterization", parameterization, PARAMETERIZATIONS)
    return list(model.params if parameterization == "named" else model.barycentric_params)


def actuator_mass_names(dof: int) -> list[str]:
    """``ma1`` .. ``ma{dof}``: the actuators' reflected masses (kg)."""
    return [f"ma{i + 1}" for i in range(dof)]


def regression_names(
    model, terms: tuple[str, ...], parameterization: str = "named", kinds: tuple[str, ...] = ("connected",)
) -> list[str]:
    """The regression's columns: the machine's inertial parameters, then the friction terms of
    each kind of run in ``kinds`` (connected first)."""
    names = inertial_names(model, parameterization)
    for kind in KINDS:
        if kind in kinds:
            names += friction_names(terms, model.dof, kind)
    return names


def coulomb_width_of(data: Experiment, width=None) -> np.ndarray:
    """(n,) m/s: the width of the Coulomb term's smooth sign for the experiment ``data``:
    ``width`` (one number or one per actuator) where given, else ``COULOMB_NOISE_WIDTHS`` times
    its rates' noise where it knows it, else ``COULOMB_VELOCITY``."""
    dof = data.q.shape[1]
    if width is None:
        if data.velocity_noise is not None:
            return COULOMB_NOISE_WIDTHS * data.velocity_noise
        return np.full(dof, COULOMB_VELOCITY)
    expected = f"a width in m/s, or {dof} (one per actuator)"
    try:
        values = _real_array("coulomb_width", width, expected)
    except ValueError:
        raise ValueError(f"coulomb_width: expected {expected}, got {describe(width)}") from None
    values = np.broadcast_to(np.asarray(values, dtype=np.float64), (dof,)) if values.ndim == 0 else values
    if values.shape != (dof,) or not (np.isfinite(values) & (values >= 0) & (values <= 1e3)).all():
        raise ValueError(
            f"coulomb_width: expected a width from 0 to 1000 m/s, or {dof} of them (one per actuator), got "
            f"{short(np.asarray(width).tolist())}"
        )
    return np.array(values, dtype=np.float64)


def friction_columns(qd: np.ndarray, terms: tuple[str, ...], width=COULOMB_VELOCITY) -> np.ndarray:
    """(N, n, len(terms)·n): friction regressor, block-diagonal per actuator; ``width`` (m/s, a
    number or one per actuator) of the Coulomb term's smooth sign."""
    n_samples, dof = qd.shape
    out = np.zeros((n_samples, dof, len(terms) * dof))
    for k, term in enumerate(terms):
        if term == "viscous":
            value = qd
        elif term == "coulomb":
            value = smooth_sign(qd, width)
        else:
            value = np.ones_like(qd)
        for i in range(dof):
            out[:, i, k * dof + i] = value[:, i]
    return out


@dataclass(frozen=True)
class Regression:
    """Stacked regression ``tau = Y·θ`` of one experiment: Y (N, n, P), tau (N, n), names (P).

    ``kind``: ``"connected"`` or ``"disconnected"``; ``name``: the run's label; ``t``: the times of
    the rows (s) where known; ``coulomb_width``: the width (m/s, per actuator) of the Coulomb
    columns' smooth sign, where known; ``decimate``: the parallel filtering's factor (1: none)."""

    Y: np.ndarray
    tau: np.ndarray
    names: tuple[str, ...]
    friction: tuple[str, ...]
    parameterization: str = "named"
    kind: str = "connected"
    name: str | None = None
    t: np.ndarray | None = None
    coulomb_width: np.ndarray | None = None
    decimate: int = 1

    def __post_init__(self) -> None:
        Y = _finite_array("Y", self.Y, 3)
        tau = _finite_array("tau", self.tau, 2)
        if tau.shape != Y.shape[:2]:
            raise ValueError(f"Y, tau: expected shapes (N, n, P) and (N, n), got {Y.shape} and {tau.shape}")
        if not isinstance(self.names, tuple) or len(self.names) != Y.shape[2]:
            raise ValueError(
                f"names: expected a tuple of {Y.shape[2]} column names (one per column of Y), got "
                f"{describe(self.names)}"
            )
        if self.kind not in KINDS:
            raise ValueError(f"kind: expected one of {', '.join(KINDS)}, got {describe(self.kind)}")
        if self.t is not None:
            t = _finite_array("t", self.t, 1)
            if t.shape != (Y.shape[0],):
                raise ValueError(f"t: expected shape ({Y.shape[0]},), one time per row, got {t.shape}")
            object.__setattr__(self, "t", t)
        object.__setattr__(self, "Y", Y)
        object.__setattr__(self, "tau", tau)
        if self.coulomb_width is not None:
            width = np.asarray(self.coulomb_width, dtype=np.float64)
            if width.shape != (tau.shape[1],) or not (np.isfinite(width) & (width >= 0)).all():
                raise ValueError(f"coulomb_width: expected {tau.shape[1]} widths >= 0 m/s, got {short(width.tolist())}")
            object.__setattr__(self, "coulomb_width", width)
        object.__setattr__(self, "decimate", whole_number("decimate", self.decimate, "a whole number >= 1", 1))

    @property
    def dof(self) -> int:
        """Number of actuators n."""
        return self.tau.shape[1]

    @property
    def samples(self) -> int:
        return self.tau.shape[0]

    def with_forces(self, tau: np.ndarray) -> Regression:
        """The same regressor with other measured forces (N, n)."""
        tau = _finite_array("tau", tau, 2)
        if tau.shape != self.tau.shape:
            raise ValueError(f"tau: expected shape {self.tau.shape}, got {tau.shape}")
        return self._with(tau=tau)

    def _with(self, **changes) -> Regression:
        names = ("Y", "tau", "names", "friction", "parameterization", "kind", "name", "t", "coulomb_width", "decimate")
        return Regression(**({k: getattr(self, k) for k in names} | changes))

    def select(self, index) -> Regression:
        """The rows ``index`` (a slice, mask or index array)."""
        t = None if self.t is None else self.t[index]
        return self._with(Y=self.Y[index], tau=self.tau[index], t=t)

    def columns(self, names) -> np.ndarray:
        """Y with its columns arranged as ``names`` (N, n, len(names)); a column this run does not
        have (another kind's friction) is zero."""
        index = {name: k for k, name in enumerate(self.names)}
        out = np.zeros(self.Y.shape[:2] + (len(names),))
        for k, name in enumerate(names):
            if name in index:
                out[:, :, k] = self.Y[:, :, index[name]]
        return out


def regression(
    model,
    data: Experiment,
    friction: str | None = None,
    parameterization: str = "named",
    decimate: int | None = None,
    coulomb_width=None,
) -> Regression:
    """The regression of ``data`` for machine ``model`` (``Gantry3`` or ``Gantry5``): for a
    connected run the inertial columns by the joint-space regressor kernel (forward kinematics
    inside), for a disconnected one the actuator masses' columns ``q̈_i`` alone; then friction
    (the run's kind's). ``decimate``: parallel filtering and decimation by that factor (see the
    module docstring; needs ``data.t``). ``coulomb_width`` (m/s): the Coulomb term's smooth-sign
    width, by default from the rates' noise (``coulomb_width``, the module docstring)."""
    check_model(model)
    if not isinstance(data, Experiment):
        raise ValueError(f"data: expected an Experiment (identification.Experiment), got {describe(data)}")
    terms = friction_terms(friction)
    kind = data.kind
    names = inertial_names(model, parameterization) + friction_names(terms, model.dof, kind)
    if data.q.shape[1] != model.dof:
        raise ValueError(f"data: {data.q.shape[1]} actuators, the machine has {model.dof}")
    if data.disconnected:
        inertial = np.zeros((data.samples, model.dof, len(names) - len(terms) * model.dof))
        for i, name in enumerate(actuator_mass_names(model.dof)):
            inertial[:, i, names.index(name)] = data.qdd[:, i]
    else:
        inertial = model.regressor_joint(data.q, data.qd, data.qdd, parameterization=parameterization)
    width = coulomb_width_of(data, coulomb_width)
    Y = np.concatenate([inertial, friction_columns(data.qd, terms, width)], axis=2)
    out = Regression(Y, data.tau, tuple(names), terms, parameterization, kind, data.name, data.t, width)
    return out if decimate is None else parallel_filter(out, decimate)


def parallel_filter(data: Regression, decimate: int) -> Regression:
    """Filter Y and tau with one zero-phase Butterworth filter, drop its settling samples at both
    ends and keep every ``decimate``-th row (see the module docstring)."""
    decimate = whole_number("decimate", decimate, "a whole number >= 1", 1)
    if decimate == 1:
        return data
    if data.t is None:
        raise ValueError("decimate: the run has no time stamps t (needed for the filter)")
    steps = np.diff(data.t)
    rate = 1.0 / float(np.median(steps))
    if np.abs(steps * rate - 1.0).max() > 1e-3:
        raise ValueError("decimate: the run's samples are not equally spaced")
    cutoff = DECIMATION_CUTOFF * 0.5 * rate / decimate
    for exact in (False, True):  # the bound first: a huge factor is refused before its filter is computed
        settle = settling_samples(rate, cutoff) if exact else settling_bound(rate, cutoff)
        if data.samples <= 2 * settle + decimate:
            at_least = "" if exact else "at least "
            raise ValueError(
                f"decimate: {data.samples} samples are too few to decimate by {decimate} (the filter settles over "
                f"{at_least}{settle} samples per end)"
            )
    sos = scipy.signal.butter(FILTER_ORDER, cutoff, fs=rate, output="sos")
    Y = scipy.signal.sosfiltfilt(sos, data.Y, axis=0)
    tau = scipy.signal.sosfiltfilt(sos, data.tau, axis=0)
    keep = slice(settle, data.samples - settle, decimate)
    return data._with(
        Y=np.ascontiguousarray(Y[keep]), tau=np.ascontiguousarray(tau[keep]), t=data.t[keep], decimate=decimate
    )


def check_model(model) -> None:
    """A ValueError naming ``model`` unless it is a gtau machine (``gt.Gantry3``, ``gt.Gantry5``)."""
    if not isinstance(model, GantryMachine):
        raise ValueError(f"model: expected a gtau machine (gt.Gantry3, gt.Gantry5), got {describe(model)}")


MAX_REGRESSION = 1e100
"""Largest |entry| of a regression's Y and tau: their sums of squares over any number of rows stay finite."""


def _finite_array(name: str, value, ndim: int) -> np.ndarray:
    """``value`` as a float64 array of ``ndim`` dimensions, finite and within ``MAX_REGRESSION``."""
    expected = f"a {ndim}-dimensional array, every dimension >= 1"
    array = _real_array(name, value, expected)
    if array.ndim != ndim or 0 in array.shape:
        raise ValueError(f"{name}: expected {expected}, got shape {array.shape}")
    with np.errstate(over="ignore", invalid="ignore"):  # a long double beyond float64: inf, refused below
        array = np.asarray(array, dtype=np.float64)
    rows = array.reshape(array.shape[0], -1)
    bad = ~(np.isfinite(rows) & (np.abs(rows) <= MAX_REGRESSION)).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{name}: row {i} is not finite or beyond {MAX_REGRESSION:g}: {short(rows[i].tolist())}")
    return array
