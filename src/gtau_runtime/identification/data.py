"""Experiments: actuator motion and forces, from arrays or files, filtered and differentiated.

An experiment holds, per sample, the actuator positions ``q`` (m), rates ``qd`` (m/s),
accelerations ``qdd`` (m/s^2) and forces ``tau`` (N), each (N, n), and optionally the time
``t`` (N,) in s.

From measurements (t, q, tau) the rates and accelerations are estimated: q is low-pass
filtered by a zero-phase Butterworth filter (order 4, run forwards and backwards: no phase lag,
so motion and forces stay aligned; default cutoff ``CUTOFF_HZ``), then differentiated twice by
second-order central differences. The forces are left as measured unless ``filter_forces``:
least squares averages their white noise anyway, and a filtered force no longer matches a
regressor computed from the filtered motion where the force changes fast (the sign of Coulomb
friction at a velocity reversal) — filtering them alone biases the estimate.

Files (``gtau_runtime.tables``: CSV, Parquet or NPZ; a header may carry its unit, ``q1 [m]``,
and a unit other than the SI one below is an error):

* columns ``t`` (s), ``q1`` .. ``qn`` (m), ``tau1`` .. ``taun`` (N), and optionally ``qd1`` ..
  ``qdn`` (m/s), ``qdd1`` .. ``qddn`` (m/s^2); without them, the rates come from filtering as
  above (and ``t`` is required).
* NPZ may also hold the stacked arrays ``t`` (N,), ``q`` (N, n), ``tau`` (N, n), ``qd``, ``qdd``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.signal

from gtau_runtime.tables import read_columns, vector_columns

CUTOFF_HZ = 20.0
"""Default low-pass cutoff for measured q and tau (Hz)."""
FILTER_ORDER = 4


@dataclass(frozen=True)
class Experiment:
    """Actuator motion and forces of one experiment (SI units, arrays (N, n); ``t`` (N,) or None)."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    t: np.ndarray | None = None

    def __post_init__(self) -> None:
        shape = np.shape(self.q)
        for name in ("q", "qd", "qdd", "tau"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.ndim != 2 or value.shape != shape or value.shape[0] == 0:
                raise ValueError(f"{name}: expected shape (N, n) like q's {shape}, got {np.shape(getattr(self, name))}")
            bad = ~np.isfinite(value).all(axis=1)
            if bad.any():
                raise ValueError(f"{name}: sample {int(np.argmax(bad))} is not finite")
            object.__setattr__(self, name, value)
        if self.t is not None:
            object.__setattr__(self, "t", _time(self.t, shape[0]))

    @property
    def samples(self) -> int:
        """Number of samples N."""
        return self.q.shape[0]

    def with_forces(self, tau: np.ndarray) -> Experiment:
        """The same motion with other forces (e.g. another noise realisation)."""
        return Experiment(self.q, self.qd, self.qdd, tau, self.t)

    def select(self, index) -> Experiment:
        """The samples ``index`` (a slice, mask or index array)."""
        t = None if self.t is None else self.t[index]
        return Experiment(self.q[index], self.qd[index], self.qdd[index], self.tau[index], t)

    def split(self, fraction: float) -> tuple[Experiment, Experiment]:
        """(first ``fraction`` of the samples, the rest): estimation and held-out validation."""
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"fraction: expected a number in (0, 1), got {fraction}")
        k = int(round(fraction * self.samples))
        if not 0 < k < self.samples:
            raise ValueError(f"fraction: {fraction} of {self.samples} samples leaves one part empty")
        return self.select(slice(0, k)), self.select(slice(k, None))

    @classmethod
    def from_measurements(cls, t, q, tau, cutoff: float = CUTOFF_HZ, filter_forces: bool = False) -> Experiment:
        """Filter measured q (zero-phase Butterworth, ``cutoff`` Hz; tau too with
        ``filter_forces``) and differentiate q."""
        q = np.asarray(q, dtype=np.float64)
        tau = np.asarray(tau, dtype=np.float64)
        if q.ndim != 2 or tau.shape != q.shape:
            raise ValueError(f"q, tau: expected two (N, n) arrays of one shape, got {q.shape} and {tau.shape}")
        t = _time(t, q.shape[0])
        steps = np.diff(t)
        rate = 1.0 / np.median(steps)
        if np.abs(steps * rate - 1.0).max() > 1e-3:
            raise ValueError("t: samples must be equally spaced (to 0.1 %) for the filter")
        if not 0.0 < cutoff < 0.5 * rate:
            raise ValueError(f"cutoff: {cutoff} Hz must lie below the Nyquist frequency {0.5 * rate:g} Hz")
        if q.shape[0] <= 3 * (FILTER_ORDER + 1) * 2:
            raise ValueError(f"q: {q.shape[0]} samples are too few to filter")
        sos = scipy.signal.butter(FILTER_ORDER, cutoff, fs=rate, output="sos")
        q_f = scipy.signal.sosfiltfilt(sos, q, axis=0)
        tau_f = scipy.signal.sosfiltfilt(sos, tau, axis=0) if filter_forces else tau
        qd = np.gradient(q_f, t, axis=0)
        qdd = np.gradient(qd, t, axis=0)
        return cls(q_f, qd, qdd, tau_f, t)


def _time(t, n: int) -> np.ndarray:
    t = np.asarray(t, dtype=np.float64)
    if t.shape != (n,):
        raise ValueError(f"t: expected shape ({n},), got {t.shape}")
    if not np.isfinite(t).all():
        raise ValueError(f"t: sample {int(np.argmax(~np.isfinite(t)))} is not finite")
    steps = np.diff(t)
    if (steps <= 0).any():
        raise ValueError(f"t: not increasing at sample {int(np.argmax(steps <= 0)) + 1}")
    return t


EXPERIMENT_UNITS = {"q": "m", "qd": "m/s", "qdd": "m/s^2", "tau": "N"}
"""Column group -> SI unit of an experiment file (``t`` in s)."""


def experiment_columns(dof: int) -> dict[str, str]:
    """Every column an experiment file may have -> its unit."""
    columns = {"t": "s"}
    for group, unit in EXPERIMENT_UNITS.items():
        columns.update(dict.fromkeys(vector_columns(group, dof), unit))
    return columns


def load_experiment(path: str | Path, dof: int, cutoff: float = CUTOFF_HZ, filter_forces: bool = False) -> Experiment:
    """Read an experiment from CSV, Parquet or NPZ (columns and units: see the module docstring)."""
    path = Path(path)
    units = experiment_columns(dof)
    required = {name: units[name] for group in ("q", "tau") for name in vector_columns(group, dof)}
    columns = read_columns(path, required, units)
    groups = {}
    for group in EXPERIMENT_UNITS:
        names = vector_columns(group, dof)
        present = [n for n in names if n in columns]
        if present and len(present) < dof:
            raise ValueError(f"{path}: missing column(s) {', '.join(n for n in names if n not in columns)}")
        if present:
            groups[group] = np.column_stack([columns[n] for n in names])
    if "qd" in groups and "qdd" in groups:
        return Experiment(groups["q"], groups["qd"], groups["qdd"], groups["tau"], columns.get("t"))
    if "t" not in columns:
        raise ValueError(f"{path}: without qd and qdd columns, a time column t (s) is needed to differentiate q")
    return Experiment.from_measurements(columns["t"], groups["q"], groups["tau"], cutoff, filter_forces)
