"""Experiments: actuator motion and forces, from arrays or files, filtered and differentiated.

An experiment holds, per sample, the actuator positions ``q`` (m), rates ``qd`` (m/s),
accelerations ``qdd`` (m/s^2) and forces ``tau`` (N), each (N, n), optionally the time ``t`` (N,)
in s, and whether the Tau structure was connected. A *disconnected* run (thesis ch. 6, Fig. 6.2)
moves the actuators with the links and platform taken off: its forces are only the actuators'
own, ``Γ_i = ma_i·q̈_i + friction``, which is what separates the actuator masses from the rest.

Rates from measurements (t, q, tau), the way the field does it:

* **Any recording** (``period=None``): q is low-pass filtered by a zero-phase Butterworth filter
  (order 4, forwards and backwards: no phase lag, so motion and forces stay aligned; default
  cutoff ``CUTOFF_HZ``) and differentiated twice by central differences. A zero-phase filter
  cannot know the signal beyond the record's ends: wherever the recording starts or ends in
  motion, its first and last samples carry large q̈ errors (tens of m/s² from the padding and
  the end differences). Those samples are **dropped**: ``settling_samples(rate, cutoff)`` at
  each end, the filter's settling time (its impulse response's tail below 1e-4 of its total
  weight) plus the two samples the differences need (199 samples at 1 kHz and 20 Hz). Every
  kept sample then has the rates of the interior, whether the record starts at rest or in
  motion; ``t`` names the samples kept.
* **Periodic excitation with a known period** (``period=T``, Swevers et al. 1997): the record
  holds whole periods of a steady periodic motion (a cut anywhere in it). The whole periods are
  averaged (noise falls by √periods, nothing is lost at the ends), q is differentiated in the
  frequency domain — each harmonic k times (iω_k), harmonics above ``cutoff`` dropped — and the
  result is one period of samples, exact for the band-limited motion. The forces are averaged,
  not truncated: a Coulomb force's sign changes are broadband, and cutting them from τ but not
  from the regressor would bias the estimate.

The forces are left as measured unless ``filter_forces``: least squares averages white noise
anyway, and a force filtered alone no longer matches a regressor computed from the filtered
motion where the force changes fast. To filter them consistently, filter the regressor columns
and τ with one filter and decimate (``regression(..., decimate=k)``, parallel filtering).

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
    """Actuator motion and forces of one experiment (SI units, arrays (N, n); ``t`` (N,) or None).

    ``disconnected``: the Tau structure was taken off (only the actuators moved); ``name`` labels
    the run in reports (default: its position in the list given to ``identify``)."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    t: np.ndarray | None = None
    disconnected: bool = False
    name: str | None = None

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
        if not isinstance(self.disconnected, (bool, np.bool_)):
            raise ValueError(f"disconnected: expected True or False, got {self.disconnected!r}")
        object.__setattr__(self, "disconnected", bool(self.disconnected))

    @property
    def samples(self) -> int:
        """Number of samples N."""
        return self.q.shape[0]

    @property
    def kind(self) -> str:
        """``"connected"`` or ``"disconnected"``: runs of one kind share their friction coefficients."""
        return "disconnected" if self.disconnected else "connected"

    def _replace(self, **changes) -> Experiment:
        fields = {k: getattr(self, k) for k in ("q", "qd", "qdd", "tau", "t", "disconnected", "name")}
        return Experiment(**(fields | changes))

    def with_forces(self, tau: np.ndarray) -> Experiment:
        """The same motion with other forces (e.g. another noise realisation)."""
        return self._replace(tau=tau)

    def select(self, index) -> Experiment:
        """The samples ``index`` (a slice, mask or index array)."""
        t = None if self.t is None else self.t[index]
        return self._replace(q=self.q[index], qd=self.qd[index], qdd=self.qdd[index], tau=self.tau[index], t=t)

    def split(self, fraction: float) -> tuple[Experiment, Experiment]:
        """(first ``fraction`` of the samples, the rest): estimation and held-out validation."""
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"fraction: expected a number in (0, 1), got {fraction}")
        k = int(round(fraction * self.samples))
        if not 0 < k < self.samples:
            raise ValueError(f"fraction: {fraction} of {self.samples} samples leaves one part empty")
        return self.select(slice(0, k)), self.select(slice(k, None))

    @classmethod
    def from_measurements(
        cls,
        t,
        q,
        tau,
        cutoff: float = CUTOFF_HZ,
        filter_forces: bool = False,
        period: float | None = None,
        disconnected: bool = False,
        name: str | None = None,
    ) -> Experiment:
        """Rates of measured q (see the module docstring): zero-phase Butterworth at ``cutoff`` Hz
        and central differences, the filter's settling samples dropped at both ends; or, with
        ``period`` (s), the average of the record's whole periods differentiated in the frequency
        domain (harmonics up to ``cutoff``). ``filter_forces`` filters tau with q's filter."""
        q = np.asarray(q, dtype=np.float64)
        tau = np.asarray(tau, dtype=np.float64)
        if q.ndim != 2 or tau.shape != q.shape:
            raise ValueError(f"q, tau: expected two (N, n) arrays of one shape, got {q.shape} and {tau.shape}")
        for label, value in (("q", q), ("tau", tau)):
            bad = ~np.isfinite(value).all(axis=1)
            if bad.any():
                raise ValueError(f"{label}: sample {int(np.argmax(bad))} is not finite")
        t = _time(t, q.shape[0])
        rate = _sample_rate(t)
        if not (np.isfinite(cutoff) and 0.0 < cutoff < 0.5 * rate):
            raise ValueError(f"cutoff: {cutoff} Hz must lie below the Nyquist frequency {0.5 * rate:g} Hz")
        if period is not None:
            return _periodic(t, q, tau, rate, cutoff, period, disconnected, name)
        settle = settling_samples(rate, cutoff)
        if q.shape[0] <= 2 * settle + 3 * (FILTER_ORDER + 1) * 2:
            raise ValueError(
                f"q: {q.shape[0]} samples are too few: the filter's settling drops {settle} at each end "
                f"({settle / rate:.3g} s at {rate:g} Hz and a {cutoff:g} Hz cutoff)"
            )
        sos = scipy.signal.butter(FILTER_ORDER, cutoff, fs=rate, output="sos")
        q_f = scipy.signal.sosfiltfilt(sos, q, axis=0)
        tau_f = scipy.signal.sosfiltfilt(sos, tau, axis=0) if filter_forces else tau
        qd = np.gradient(q_f, t, axis=0)
        qdd = np.gradient(qd, t, axis=0)
        kept = slice(settle, q.shape[0] - settle)
        return cls(q_f[kept], qd[kept], qdd[kept], tau_f[kept], t[kept], disconnected, name)


def settling_samples(rate: float, cutoff: float, order: int = FILTER_ORDER, tail: float = 1e-4) -> int:
    """Samples dropped at each end of a filtered recording: the Butterworth filter's settling time
    at ``rate`` Hz and ``cutoff`` Hz (the first sample after which its impulse response's
    remaining absolute weight is below ``tail`` of the total), plus 2 for the central differences."""
    sos = scipy.signal.butter(order, cutoff, fs=rate, output="sos")
    length = int(np.ceil(40.0 * rate / cutoff)) + 16
    impulse = np.zeros(length)
    impulse[0] = 1.0
    weight = np.abs(scipy.signal.sosfilt(sos, impulse))
    remaining = np.cumsum(weight[::-1])[::-1]
    return int(np.argmax(remaining < tail * remaining[0])) + 2


def _sample_rate(t: np.ndarray) -> float:
    if t.shape[0] < 2:
        raise ValueError("t: at least two samples are needed")
    steps = np.diff(t)
    rate = 1.0 / float(np.median(steps))
    if np.abs(steps * rate - 1.0).max() > 1e-3:
        raise ValueError("t: samples must be equally spaced (to 0.1 %) for the filter")
    return rate


def _periodic(t, q, tau, rate, cutoff, period, disconnected, name) -> Experiment:
    """One averaged period, rates from the harmonics up to ``cutoff`` (see the module docstring)."""
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"period: expected a positive number of seconds, got {period}")
    per_period = period * rate
    samples = int(round(per_period))
    if samples < 4 or abs(per_period - samples) > 1e-6 * max(per_period, 1.0):
        raise ValueError(f"period: {period} s is not a whole number of samples at {rate:g} Hz ({per_period:.6g})")
    periods = q.shape[0] // samples
    if periods < 1:
        raise ValueError(f"period: the record ({q.shape[0]} samples) is shorter than one period ({samples} samples)")
    used = periods * samples
    q_mean = q[:used].reshape(periods, samples, -1).mean(axis=0)
    tau_mean = tau[:used].reshape(periods, samples, -1).mean(axis=0)
    spectrum = np.fft.rfft(q_mean, axis=0)
    frequency = np.fft.rfftfreq(samples, d=1.0 / rate)
    keep = frequency <= cutoff
    if samples % 2 == 0:
        keep[-1] = False  # the Nyquist bin has no phase: no derivative
    spectrum[~keep] = 0.0
    iw = (2j * np.pi * frequency)[:, None]
    q_band = np.fft.irfft(spectrum, n=samples, axis=0)
    qd = np.fft.irfft(iw * spectrum, n=samples, axis=0)
    qdd = np.fft.irfft(iw * iw * spectrum, n=samples, axis=0)
    return Experiment(q_band, qd, qdd, tau_mean, t[:samples], disconnected, name)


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


def load_experiment(
    path: str | Path,
    dof: int,
    cutoff: float = CUTOFF_HZ,
    filter_forces: bool = False,
    disconnected: bool = False,
    period: float | None = None,
) -> Experiment:
    """Read an experiment from CSV, Parquet or NPZ (columns and units: see the module docstring);
    ``disconnected``: recorded with the Tau structure taken off; ``period``: average whole periods
    (``Experiment.from_measurements``). The run is named after the file."""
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
        return Experiment(
            groups["q"], groups["qd"], groups["qdd"], groups["tau"], columns.get("t"), disconnected, path.name
        )
    if "t" not in columns:
        raise ValueError(f"{path}: without qd and qdd columns, a time column t (s) is needed to differentiate q")
    try:
        return Experiment.from_measurements(
            columns["t"], groups["q"], groups["tau"], cutoff, filter_forces, period, disconnected, path.name
        )
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
