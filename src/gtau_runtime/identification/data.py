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

Checks (each a one-line ``ValueError`` naming the argument, and the file for ``load_experiment``):
the arrays are real numbers (complex, object or string arrays are refused, never cut to their
real part), of matching (N, n) shapes, finite and at most ``MAX_MAGNITUDE`` (1e12, SI units) in
magnitude; the options are real numbers (numpy scalars too) or True/False. A ``cutoff`` whose
settling leaves nothing of the record is refused before the filter is computed: a bound of the
settling that costs nothing (``settling_bound``) first, so that a cutoff of 2e-4 Hz at 1 kHz
(an impulse response of 2e8 samples) is refused at once; ``settling_samples`` holds its impulse
response ``SETTLING_CHUNK`` samples at a time and computes at most ``MAX_SETTLING``.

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

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.signal

from gtau_runtime.identification._inputs import describe, flag, real_number, short, whole_number
from gtau_runtime.machine import _real_array
from gtau_runtime.tables import read_columns, vector_columns

CUTOFF_HZ = 20.0
"""Default low-pass cutoff for measured q and tau (Hz)."""
FILTER_ORDER = 4
SETTLING_TAIL = 1e-4
"""The filter has settled once its impulse response's remaining absolute weight is below this
share of its total (``settling_samples``)."""
SETTLING_CHUNK = 1 << 15
"""Samples of the impulse response ``settling_samples`` holds at a time (its memory, ~1 MB,
whatever the cutoff)."""
MAX_SETTLING = 10**7
"""Most settling samples ``settling_samples`` computes (a cutoff 2.6e6 times below the rate at
order 4; 2.8 hours at 1 kHz): its work grows with the settling time."""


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
    velocity_noise: np.ndarray | None = None
    """(n,) m/s: the standard deviation of the noise of ``qd``, where it is known (estimated from
    the recording by ``from_measurements``, see ``velocity_noise``); it sets the width of the
    Coulomb term's smooth sign (``regression.coulomb_width_of``)."""
    source: Measurements | None = field(default=None, repr=False, compare=False)
    """The measurements and options the rates were derived from (``from_measurements``): what
    the identification's stability check derives them again from with another cutoff."""

    def __post_init__(self) -> None:
        q = _samples("q", self.q)
        object.__setattr__(self, "q", q)
        for name in ("qd", "qdd", "tau"):
            object.__setattr__(self, name, _samples(name, getattr(self, name), q.shape))
        if self.t is not None:
            object.__setattr__(self, "t", _time(self.t, q.shape[0]))
        object.__setattr__(self, "disconnected", flag("disconnected", self.disconnected))
        if self.name is not None and not isinstance(self.name, str):
            raise ValueError(f"name: expected a string or None, got {describe(self.name)}")
        if self.velocity_noise is not None:
            noise = _real_array("velocity_noise", self.velocity_noise, f"({q.shape[1]},) m/s, one per actuator")
            noise = np.asarray(noise, dtype=np.float64)
            if noise.shape != (q.shape[1],) or not (np.isfinite(noise) & (noise >= 0) & (noise <= MAX_MAGNITUDE)).all():
                raise ValueError(
                    f"velocity_noise: expected {q.shape[1]} finite non-negative m/s (one per actuator), got "
                    f"{short(noise.tolist())}"
                )
            object.__setattr__(self, "velocity_noise", noise)
        if self.source is not None and not isinstance(self.source, Measurements):
            raise ValueError(
                f"source: expected None or the Measurements of from_measurements, got {describe(self.source)}"
            )

    @property
    def samples(self) -> int:
        """Number of samples N."""
        return self.q.shape[0]

    @property
    def kind(self) -> str:
        """``"connected"`` or ``"disconnected"``: runs of one kind share their friction coefficients."""
        return "disconnected" if self.disconnected else "connected"

    def _replace(self, **changes) -> Experiment:
        names = ("q", "qd", "qdd", "tau", "t", "disconnected", "name", "velocity_noise", "source")
        fields = {k: getattr(self, k) for k in names}
        return Experiment(**(fields | changes))

    def with_forces(self, tau: np.ndarray) -> Experiment:
        """The same motion with other forces (e.g. another noise realisation)."""
        return self._replace(tau=tau, source=None)

    def select(self, index) -> Experiment:
        """The samples ``index`` (a slice, mask or index array)."""
        t = None if self.t is None else self.t[index]
        return self._replace(
            q=self.q[index], qd=self.qd[index], qdd=self.qdd[index], tau=self.tau[index], t=t, source=None
        )

    def split(self, fraction: float) -> tuple[Experiment, Experiment]:
        """(first ``fraction`` of the samples, the rest): estimation and held-out validation."""
        fraction = real_number("fraction", fraction, "a number in (0, 1)", lambda v: 0.0 < v < 1.0)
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
        domain (harmonics up to ``cutoff``). ``filter_forces`` filters tau with q's filter. The
        result knows its rates' noise (``velocity_noise``) and the measurements (``source``)."""
        q = _samples("q", q)
        tau = _samples("tau", tau, q.shape)
        t = _time(t, q.shape[0])
        rate = _sample_rate(t)
        cutoff = real_number("cutoff", cutoff, "a positive number of Hz", lambda v: v > 0)
        if not cutoff < 0.5 * rate:
            step = 1.0 / rate
            hint = ""
            if step >= 0.5 and abs(step - round(step)) < 1e-9 * step:  # whole steps of t: milliseconds?
                hint = f"; are t's values in ms? They must be in s (in ms this is a sample rate of {1000 * rate:g} Hz)"
            raise ValueError(
                f"cutoff: {cutoff} Hz must lie below the Nyquist frequency {0.5 * rate:g} Hz of the recording "
                f"(t steps of {step:g} s: a sample rate of {rate:g} Hz{hint})"
            )
        filter_forces = flag("filter_forces", filter_forces)
        disconnected = flag("disconnected", disconnected)
        if period is not None:
            period = real_number("period", period, "a positive number of seconds", lambda v: v > 0)
        source = Measurements(t, q, tau, cutoff, filter_forces, period)
        if period is not None:
            return _periodic(t, q, tau, rate, cutoff, period, disconnected, name, source)
        settle = _check_settling(q.shape[0], rate, cutoff)
        sos = scipy.signal.butter(FILTER_ORDER, cutoff, fs=rate, output="sos")
        q_f = scipy.signal.sosfiltfilt(sos, q, axis=0)
        tau_f = scipy.signal.sosfiltfilt(sos, tau, axis=0) if filter_forces else tau
        qd = np.gradient(q_f, t, axis=0)
        qdd = np.gradient(qd, t, axis=0)
        kept = slice(settle, q.shape[0] - settle)
        noise = velocity_noise(q[kept] - q_f[kept], rate, cutoff)
        return cls(q_f[kept], qd[kept], qdd[kept], tau_f[kept], t[kept], disconnected, name, noise, source)


@dataclass(frozen=True)
class Measurements:
    """What a recording measured, t (N,) s, q (N, n) m and tau (N, n) N, and the options its rates
    were derived with (``Experiment.from_measurements``)."""

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    cutoff: float
    filter_forces: bool
    period: float | None

    def experiment(self, cutoff: float, disconnected: bool = False, name: str | None = None) -> Experiment:
        """The experiment of these measurements with the rates derived at another ``cutoff`` (Hz)."""
        return Experiment.from_measurements(
            self.t, self.q, self.tau, cutoff, self.filter_forces, self.period, disconnected, name
        )


def velocity_noise(residual: np.ndarray, rate: float, cutoff: float) -> np.ndarray:
    """(n,) m/s: the standard deviation of the noise in the rates of a recording filtered at
    ``cutoff`` Hz (zero-phase Butterworth, then central differences), from ``residual`` = q
    minus filtered q (N, n) m. The noise of q is taken as white: the residual holds the part of
    it the filter removes, ‖δ − h‖² of its variance (h the zero-phase impulse response), and the
    rates the part ‖D·h‖² (D the central difference at ``rate``); so
    σ_q̇ = RMS(residual)·‖D·h‖/‖δ − h‖. Encoder quantization is such a noise where the axis moves
    through several quanta per sample; where it stands still it adds nothing, which makes this
    an upper estimate there."""
    removed, rates = _noise_gains(float(rate), float(cutoff))
    rms = np.sqrt(np.mean(residual**2, axis=0))
    return rms * rates / removed


@functools.lru_cache(maxsize=16)
def _noise_gains(rate: float, cutoff: float) -> tuple[float, float]:
    """(‖δ − h‖, ‖D·h‖) of the zero-phase filter at ``cutoff`` Hz and ``rate`` Hz (see ``velocity_noise``)."""
    half = max(2 * settling_samples(rate, cutoff), 50)  # beyond sosfiltfilt's padding at any cutoff
    pulse = np.zeros(2 * half + 1)
    pulse[half] = 1.0
    sos = scipy.signal.butter(FILTER_ORDER, cutoff, fs=rate, output="sos")
    response = scipy.signal.sosfiltfilt(sos, pulse)
    removed = float(np.linalg.norm(pulse - response))
    rates = float(np.linalg.norm(np.gradient(response) * rate))
    return removed, rates


def settling_samples(rate: float, cutoff: float, order: int = FILTER_ORDER, tail: float = SETTLING_TAIL) -> int:
    """Samples dropped at each end of a filtered recording: the Butterworth filter's settling time
    at ``rate`` Hz and ``cutoff`` Hz (the first sample after which its impulse response's
    remaining absolute weight is below ``tail`` of the total), plus 2 for the central differences.

    The impulse response is computed over ``40·rate/cutoff + 16`` samples (ten times its settling
    at order 4), ``SETTLING_CHUNK`` at a time: the memory stays ~1 MB at any cutoff. A cutoff
    whose settling would exceed ``MAX_SETTLING`` samples is refused (a ValueError naming
    ``cutoff``) before anything is computed (``settling_bound``)."""
    rate, cutoff, order, tail = _filter_arguments(rate, cutoff, order, tail)
    lower = settling_bound(rate, cutoff, order, tail)
    if lower > MAX_SETTLING:
        raise ValueError(
            f"cutoff: a {cutoff:g} Hz cutoff at {rate:g} Hz settles over more than {lower} samples "
            f"({lower / rate:.3g} s), more than the {MAX_SETTLING} gtau computes: raise the cutoff"
        )
    return _settling(rate, cutoff, order, tail)


def settling_bound(rate: float, cutoff: float, order: int = FILTER_ORDER, tail: float = SETTLING_TAIL) -> int:
    """A lower bound of ``settling_samples(rate, cutoff, order, tail)`` that costs next to
    nothing. The settling grows as 2 + K·rate/cutoff samples, K (3.913 at order 4 and a tail of
    1e-4) the continuous-time filter's settling in units of 1/cutoff; from rate/cutoff = 50 on it
    stays above 0.9974 times its value at rate/cutoff = 1000 (measured for orders 1 to 20, tails
    0.1 to 1e-10, up to rate/cutoff = 3000, where it has converged), and the bound takes 0.95 of
    that value (computed once per order and tail, 40 000 samples). Below rate/cutoff = 50 the
    response is at most 2016 samples long: the bound is the settling itself."""
    rate, cutoff, order, tail = _filter_arguments(rate, cutoff, order, tail)
    ratio = rate / cutoff
    if ratio < 50.0:
        return _settling(rate, cutoff, order, tail)
    return math.floor(min(_settling_per_ratio(order, tail) * ratio, 2.0**62)) + 2


@functools.lru_cache(maxsize=16)
def _settling_per_ratio(order: int, tail: float) -> float:
    """0.95·(settling − 2)/(rate/cutoff) at rate/cutoff = 1000 (see ``settling_bound``)."""
    return 0.95 * (_settling(1000.0, 1.0, order, tail) - 2) / 1000.0


def _filter_arguments(rate, cutoff, order, tail) -> tuple[float, float, int, float]:
    rate = real_number("rate", rate, "a positive sample rate in Hz", lambda v: v > 0)
    cutoff = real_number("cutoff", cutoff, "a positive number of Hz", lambda v: v > 0)
    if not cutoff < 0.5 * rate:
        raise ValueError(f"cutoff: {cutoff} Hz must lie below the Nyquist frequency {0.5 * rate:g} Hz")
    order = whole_number("order", order, "a filter order from 1 to 20", 1, 20)
    tail = real_number("tail", tail, "a share in (0, 1)", lambda v: 0.0 < v < 1.0)
    return rate, cutoff, order, tail


def _settling(rate: float, cutoff: float, order: int, tail: float) -> int:
    """``settling_samples`` of checked arguments: the impulse response in chunks of
    ``SETTLING_CHUNK`` samples, the filter's state carried from one to the next (so each sample
    is what one ``sosfilt`` call over the whole response gives). Its remaining weight from each
    sample on is summed from the end, as ``np.cumsum`` of the reversed response would: the
    chunks from the last to the first, each computed again from its stored start state."""
    sos = scipy.signal.butter(order, cutoff, fs=rate, output="sos")
    length = int(np.ceil(40.0 * rate / cutoff)) + 16
    starts = list(range(0, length, SETTLING_CHUNK))
    states = []
    state = np.zeros((sos.shape[0], 2))
    for start in starts:  # forwards: the filter's state at each chunk's start
        states.append(state)
        _, state = _impulse_chunk(sos, start, min(SETTLING_CHUNK, length - start), state)

    def remaining_of(k: int, carry: float) -> np.ndarray:
        """The remaining weight from each sample of chunk k on, ``carry`` that after the chunk."""
        weight, _ = _impulse_chunk(sos, starts[k], min(SETTLING_CHUNK, length - starts[k]), states[k])
        return np.cumsum(np.concatenate(([carry], weight[::-1])))[1:][::-1]

    carries = [0.0] * len(starts)  # the remaining weight after each chunk
    firsts = [0.0] * len(starts)  # ... and from its first sample on
    carry = 0.0
    for k in reversed(range(len(starts))):
        carries[k] = carry
        carry = firsts[k] = float(remaining_of(k, carry)[0])
    threshold = tail * firsts[0]
    for k in range(len(starts)):  # the first chunk whose last sample has settled holds the first settled sample
        last = k + 1 == len(starts)
        if last or firsts[k + 1] < threshold:
            settled = remaining_of(k, carries[k]) < threshold
            if settled.any():
                return starts[k] + int(np.argmax(settled)) + 2
            if last:
                return 2  # never settled within the response computed (as np.argmax of no True)
            return starts[k + 1] + 2
    raise AssertionError("unreachable")  # pragma: no cover


def _impulse_chunk(sos: np.ndarray, start: int, size: int, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|impulse response| of samples start .. start + size − 1 from the filter's ``state``, and its state after."""
    pulse = np.zeros(size)
    if start == 0:
        pulse[0] = 1.0
    response, state = scipy.signal.sosfilt(sos, pulse, zi=state)
    return np.abs(response), state


def _check_settling(samples: int, rate: float, cutoff: float) -> int:
    """The settling samples of a recording of ``samples`` at ``rate`` Hz filtered at ``cutoff``
    Hz, or a ValueError naming ``cutoff`` when the record is too short for them: first by
    ``settling_bound`` (nothing computed: a cutoff of 2e-4 Hz at 1 kHz is refused at once), then
    by ``settling_samples`` (whose work is then bounded by the record's length)."""
    interior = 3 * (FILTER_ORDER + 1) * 2  # sosfiltfilt's padding needs more than this
    for exact in (False, True):
        settle = settling_samples(rate, cutoff) if exact else settling_bound(rate, cutoff)
        if samples <= 2 * settle + interior:
            drops = f"{settle} samples ({settle / rate:.3g} s)" if exact else f"at least {settle} samples"
            raise ValueError(
                f"cutoff: a {cutoff:g} Hz cutoff at {rate:g} Hz drops {drops} at each end while the filter "
                f"settles: the record needs more than {2 * settle + interior} samples, it has {samples} "
                "(raise the cutoff, or record longer)"
            )
    return settle


def _sample_rate(t: np.ndarray) -> float:
    if t.shape[0] < 2:
        raise ValueError("t: at least two samples are needed")
    steps = np.diff(t)
    step = float(np.median(steps))
    rate = 1.0 / step if step > 0 else math.inf
    if not math.isfinite(rate):
        raise ValueError(f"t: steps of {step!r} s give no finite sample rate")
    if np.abs(steps * rate - 1.0).max() > 1e-3:
        raise ValueError("t: samples must be equally spaced (to 0.1 %) for the filter")
    return rate


def _periodic(t, q, tau, rate, cutoff, period, disconnected, name, source: Measurements) -> Experiment:
    """One averaged period, rates from the harmonics up to ``cutoff`` (see the module docstring)."""
    per_period = period * rate
    if not per_period <= q.shape[0]:  # also inf
        raise ValueError(
            f"period: the record ({q.shape[0]} samples) is shorter than one period ({per_period:.6g} samples)"
        )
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
    # the noise of the averaged period: σ_q²/periods per sample, white; the harmonics kept carry
    # 2/samples of it each, times ω² in the rates
    residual = (q[:used].reshape(periods, samples, -1) - q_band[None]).reshape(used, -1)
    sigma_q = np.sqrt(np.mean(residual**2, axis=0) / max(1.0 - keep.sum() * 2.0 / used, 0.5))
    gain = np.sqrt(2.0 / samples * np.sum((2 * np.pi * frequency[keep]) ** 2))
    noise = sigma_q / np.sqrt(periods) * gain
    return Experiment(q_band, qd, qdd, tau_mean, t[:samples], disconnected, name, noise, source)


MAX_MAGNITUDE = 1e12
"""Largest |value| of a recording (SI units: m, m/s, m/s², N, s): far beyond any machine (a unit or
scaling error), and small enough that the regression's products and sums of squares stay finite."""


def _samples(name: str, value, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a finite float64 (N, n) array (N, n >= 1; of ``shape`` when given), or a
    ValueError naming ``name``: not real numbers, ragged, another shape, a sample not finite or
    beyond ``MAX_MAGNITUDE``."""
    expected = "an (N, n) array with N, n >= 1" if shape is None else f"shape {shape} like q's"
    array = _real_array(name, value, expected)
    if array.ndim != 2 or 0 in array.shape or (shape is not None and array.shape != shape):
        raise ValueError(f"{name}: expected {expected}, got shape {array.shape}")
    with np.errstate(over="ignore", invalid="ignore"):  # a long double beyond float64: inf, refused below
        array = np.array(array, dtype=np.float64)
    _check_values(name, array)
    return array


def _check_values(name: str, array: np.ndarray) -> None:
    """A ValueError naming the first sample (row) of ``array`` not finite or beyond ``MAX_MAGNITUDE``."""
    rows = array.reshape(array.shape[0], -1)
    bad = ~np.isfinite(rows).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{name}: sample {i} is not finite: {short(rows[i].tolist())}")
    large = (np.abs(rows) > MAX_MAGNITUDE).any(axis=1)
    if large.any():
        i = int(np.argmax(large))
        raise ValueError(
            f"{name}: sample {i} = {short(rows[i].tolist())} exceeds {MAX_MAGNITUDE:g} "
            "(SI units) in magnitude: beyond any machine (a unit or scaling error?)"
        )


def _time(t, n: int) -> np.ndarray:
    t = _real_array("t", t, f"shape ({n},)")
    if t.shape != (n,):
        raise ValueError(f"t: expected shape ({n},), got {t.shape}")
    with np.errstate(over="ignore", invalid="ignore"):
        t = np.array(t, dtype=np.float64)
    _check_values("t", t[:, None])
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
    if not isinstance(path, (str, Path)) and not hasattr(path, "__fspath__"):
        raise ValueError(f"path: expected a file name, got {describe(path)}")
    path = Path(path)
    dof = whole_number("dof", dof, "the machine's number of actuators (3 or 5)", 1, 5)
    disconnected = flag("disconnected", disconnected)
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
    rates = "qd" in groups and "qdd" in groups
    if not rates and "t" not in columns:
        raise ValueError(f"{path}: without qd and qdd columns, a time column t (s) is needed to differentiate q")
    try:  # the checks of the arrays and options, naming the file
        if rates:
            return Experiment(
                groups["q"], groups["qd"], groups["qdd"], groups["tau"], columns.get("t"), disconnected, path.name
            )
        return Experiment.from_measurements(
            columns["t"], groups["q"], groups["tau"], cutoff, filter_forces, period, disconnected, path.name
        )
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
