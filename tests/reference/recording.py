"""Synthetic recordings of the Gantry-Tau, made by the independent reference mechanics.

Identification tests need measurements whose truth is known but which were *not* made by the
kernels under test. Here the actuator forces come from :func:`mechanics.inverse_dynamics` (own
Newton inverse kinematics, finite differences, Newton–Euler wrenches; nothing from ``codegen/``,
``generated/`` or ``gtau_runtime``), and the recording looks like a real machine's:

* sampled at a fixed ``rate`` (Hz) from t = 0 to t = ``duration`` (s) inclusive;
* encoder positions ``q`` quantized to ``quantum`` (m): ``np.round(q / quantum) * quantum``;
* measured forces ``tau`` (N) = rigid-body forces (frictionless reference, with the actuator
  masses ``ma_i``) + friction + white Gaussian noise of ``noise`` times each actuator's RMS of
  the noise-free force;
* friction per actuator i, coefficients named as the project's regression: ``Fv{i}`` viscous
  (N·s/m, Fv·q̇), ``Fc{i}`` Coulomb (N, Fc·sign(q̇) with the true, discontinuous sign
  ``np.sign``: zero only at exactly zero rate; no smoothing), ``Fo{i}`` constant offset (N);
* excitation trajectories that start and end at rest (:class:`RampedTrajectory`: a C∞ window
  fades the sines in and out, so ẋ = ẍ = 0, and every higher derivative, at both ends), or
  steady periodic ones of which :func:`cut` keeps a part that starts and ends in motion.

The exact motion (q, q̇, q̈) and the noise-free forces stay in the :class:`Recording` for
comparison. Units: SI throughout (m, rad, s, N, kg).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from . import mechanics as mech

FRICTION_PREFIXES = ("Fv", "Fc", "Fo")


# -- trajectories --------------------------------------------------------------------------------
def smooth_step(tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """C∞ step s(τ) from 0 (τ ≤ 0) to 1 (τ ≥ 1) and its first two derivatives ds/dτ, d²s/dτ².

    s = 1 / (1 + exp(u)), u = 1/τ - 1/(1 - τ), on 0 < τ < 1: every derivative vanishes at both
    ends (a quintic smoothstep is only C², which spoils high-order finite differences across
    its ends). Outside 1e-3 < τ < 1 - 1e-3 the value is 0 or 1 and the derivatives 0 to machine
    precision (exp(-998) underflows).
    """
    tau = np.asarray(tau, dtype=float)
    s = np.where(tau >= 0.5, 1.0, 0.0)
    ds = np.zeros_like(tau)
    dds = np.zeros_like(tau)
    inside = (tau > 1e-3) & (tau < 1.0 - 1e-3)
    x = tau[inside]
    u = 1.0 / x - 1.0 / (1.0 - x)
    du = -1.0 / x**2 - 1.0 / (1.0 - x) ** 2
    ddu = 2.0 / x**3 - 2.0 / (1.0 - x) ** 3
    p = np.exp(-np.abs(u))
    si = np.where(u > 0, p / (1.0 + p), 1.0 / (1.0 + p))
    s1 = p / (1.0 + p) ** 2  # s·(1 - s), without overflow
    s[inside] = si
    ds[inside] = -s1 * du
    dds[inside] = s1 * (1.0 - 2.0 * si) * du**2 - s1 * ddu
    return s, ds, dds


@dataclass(frozen=True)
class RampedTrajectory:
    """x(t) = x0 + w(t)·Σ_k a_k sin(2π f_k t + φ_k) per coordinate, with exact derivatives.

    x0 (n,) centre (m, rad); amplitude, frequency (Hz), phase (rad): (n, K). The window w rises
    from 0 at t = 0 to 1 at t = ``ramp`` and falls back to 0 between ``duration - ramp`` and
    ``duration`` (``smooth_step``), so the motion starts and ends at rest at x0 and stays there
    outside [0, duration]. ``ramp = 0``: no window (steady sines at all times).
    Callable like the reference's trajectories: t (any shape) -> (..., n).

    The window is C∞ but steep in its high derivatives: the reference's 8th-order differences
    (h = 2 ms) stay at ~1e-11 relative for ``ramp`` >= 1 s, ~1e-9 at 0.5 s, ~1e-6 at 0.2 s
    (the error grows about as ramp^-10).
    """

    x0: np.ndarray
    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray
    ramp: float
    duration: float

    def __post_init__(self) -> None:
        x0 = np.atleast_1d(np.asarray(self.x0, dtype=float))
        shape = (x0.shape[0], -1)
        for name in ("amplitude", "frequency", "phase"):
            value = np.asarray(getattr(self, name), dtype=float)
            object.__setattr__(self, name, value.reshape(shape) if value.ndim < 2 else value)
        object.__setattr__(self, "x0", x0)
        if not self.amplitude.shape == self.frequency.shape == self.phase.shape:
            raise ValueError("amplitude, frequency, phase: expected one shape (n, K)")
        if self.ramp < 0 or (self.ramp > 0 and self.duration < 2 * self.ramp):
            raise ValueError(f"ramp: expected 0 <= ramp <= duration / 2, got {self.ramp} for {self.duration} s")

    @property
    def dof(self) -> int:
        return self.x0.shape[0]

    def window(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(w, ẇ, ẅ) at times t."""
        t = np.asarray(t, dtype=float)
        if self.ramp == 0:
            return np.ones_like(t), np.zeros_like(t), np.zeros_like(t)
        r = self.ramp
        a, da, dda = smooth_step(t / r)
        b, db, ddb = smooth_step((self.duration - t) / r)
        return a * b, (da * b - a * db) / r, (dda * b - 2 * da * db + a * ddb) / r**2

    def _sines(self, t):
        t = np.asarray(t, dtype=float)
        omega = 2 * math.pi * self.frequency
        arg = omega * t[..., None, None] + self.phase  # (..., n, K)
        sin, cos = np.sin(arg), np.cos(arg)
        a = self.amplitude
        return np.sum(a * sin, -1), np.sum(a * omega * cos, -1), -np.sum(a * omega**2 * sin, -1)

    def __call__(self, t) -> np.ndarray:
        return self.position(t)

    def position(self, t) -> np.ndarray:
        w = self.window(t)[0][..., None]
        return self.x0 + w * self._sines(t)[0]

    def velocity(self, t) -> np.ndarray:
        w, dw, _ = (v[..., None] for v in self.window(t))
        s, ds, _ = self._sines(t)
        return dw * s + w * ds

    def acceleration(self, t) -> np.ndarray:
        w, dw, ddw = (v[..., None] for v in self.window(t))
        s, ds, dds = self._sines(t)
        return ddw * s + 2 * dw * ds + w * dds

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        box: list[tuple[float, float]],
        duration: float,
        ramp: float = 1.0,
        terms: int = 3,
        amplitude: tuple[float, float] = (0.01, 0.03),
        frequency: tuple[float, float] = (0.5, 3.0),
        margin: float = 0.02,
    ) -> RampedTrajectory:
        """Random sines (amplitudes in m or rad, frequencies in Hz) inside ``box`` (one (lo, hi)
        per coordinate) with ``margin`` to spare, faded in and out over ``ramp`` s."""
        n = len(box)
        amp = rng.uniform(*amplitude, size=(n, terms))
        freq = rng.uniform(*frequency, size=(n, terms))
        phase = rng.uniform(0, 2 * math.pi, size=(n, terms))
        reach = amp.sum(-1) + margin
        lo = np.array([b[0] for b in box]) + reach
        hi = np.array([b[1] for b in box]) - reach
        if np.any(lo > hi):
            raise ValueError("RampedTrajectory.random: amplitudes too large for the box")
        return cls(rng.uniform(lo, hi), amp, freq, phase, ramp, duration)


def ramped_trajectory(x0, amplitude, frequencies_hz, phases, ramp: float, duration: float) -> RampedTrajectory:
    """Sines about x0 (n,) (m, rad) with amplitudes, frequencies (Hz) and phases (rad) (n, K),
    faded in over the first and out over the last ``ramp`` s of ``duration`` s: at rest at both
    ends (see :class:`RampedTrajectory`)."""
    return RampedTrajectory(x0, amplitude, frequencies_hz, phases, ramp, duration)


def periodic_trajectory(x0, amplitude, harmonics, phases, base_hz: float) -> RampedTrajectory:
    """Steady sines (no window) at integer ``harmonics`` (n, K) of ``base_hz``: periodic with
    period 1 / base_hz s, in motion at all times (for :func:`cut`)."""
    harmonics = np.asarray(harmonics)
    if not np.array_equal(harmonics, np.round(harmonics)) or np.any(harmonics <= 0):
        raise ValueError("harmonics: expected positive integers")
    return RampedTrajectory(x0, amplitude, base_hz * harmonics.astype(float), phases, 0.0, math.inf)


# -- recordings --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Recording:
    """One recorded experiment, (N,) or (N, n) arrays in SI units.

    Measured: t (s), q (m; quantized encoder positions), tau (N). Exact, for comparison: q_exact,
    qd (m/s), qdd (m/s²), tau_clean (N; the noise-free measured force: rigid body + friction),
    tau_rigid (N; the frictionless rigid-body forces incl. ma_i·q̈_i), x (task pose, m and rad;
    None for a disconnected run). And how it was made: rate (Hz), quantum (m), noise (fraction
    of each actuator's RMS of tau_clean), seed, friction and inertial parameters.
    """

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    q_exact: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau_clean: np.ndarray
    tau_rigid: np.ndarray
    x: np.ndarray | None
    rate: float
    quantum: float
    noise: float
    seed: int
    friction: dict[str, float] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)

    @property
    def samples(self) -> int:
        return self.t.shape[0]

    @property
    def dof(self) -> int:
        return self.q.shape[1]


def sample_times(duration: float, rate: float) -> np.ndarray:
    """t_k = k / rate, k = 0 .. round(duration·rate): from 0 to ``duration`` s inclusive."""
    if not (rate > 0 and duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration, rate: expected positive finite numbers, got {duration}, {rate}")
    return np.arange(int(round(duration * rate)) + 1) / rate


def friction_force(friction: Mapping[str, float] | None, qd: np.ndarray) -> np.ndarray:
    """(N, n) friction forces (N) at actuator rates qd (N, n) m/s:
    Fv_i·q̇_i + Fc_i·sign(q̇_i) + Fo_i, with the true sign (np.sign); absent coefficients 0."""
    qd = np.asarray(qd, dtype=float)
    n = qd.shape[-1]
    friction = dict(friction or {})
    known = {f"{p}{i}" for p in FRICTION_PREFIXES for i in range(1, n + 1)}
    unknown = sorted(set(friction) - known)
    if unknown:
        raise ValueError(f"friction: unknown coefficient(s) {', '.join(unknown)} for {n} actuators")

    def coefficients(prefix):
        return np.array([float(friction.get(f"{prefix}{i}", 0.0)) for i in range(1, n + 1)])

    return coefficients("Fv") * qd + coefficients("Fc") * np.sign(qd) + coefficients("Fo")


def _measure(q_exact, tau_clean, quantum: float, noise: float, seed: int):
    """Quantized q and noisy tau (see the module docstring)."""
    q = np.round(q_exact / quantum) * quantum if quantum else q_exact.copy()
    tau = tau_clean.copy()
    if noise:
        rms = np.sqrt(np.mean(tau_clean**2, axis=0))
        tau = tau + noise * rms * np.random.default_rng(seed).standard_normal(tau.shape)
    return q, tau


def record(
    geom: mech.Geometry,
    params: Mapping[str, float],
    trajectory,
    duration: float,
    rate: float = 1000.0,
    friction: Mapping[str, float] | None = None,
    quantum: float = 1e-6,
    noise: float = 0.02,
    seed: int = 0,
    telescopic: bool = False,
    **kwargs,
) -> Recording:
    """Record the machine ``geom`` with inertial ``params`` (the 19 named, optionally ``ma1 ..``)
    moving along ``trajectory`` (t -> (..., 3) or, with ``telescopic``, (..., 5)) for
    ``duration`` s at ``rate`` Hz; friction, quantization and noise as in the module docstring.
    ``kwargs`` go to ``mechanics.inverse_dynamics`` (h, delta, lengths, chunk)."""
    t = sample_times(duration, rate)
    motion = mech.inverse_dynamics(geom, dict(params), trajectory, t, telescopic=telescopic, **kwargs)
    exact = (motion.q, motion.qd, motion.qdd, motion.tau, motion.x)
    return _recorded(t, *exact, params, friction, rate, quantum, noise, seed)


def periodic_record(
    geom: mech.Geometry,
    params: Mapping[str, float],
    trajectory,
    period: float,
    periods: int,
    rate: float = 1000.0,
    friction: Mapping[str, float] | None = None,
    quantum: float = 1e-6,
    noise: float = 0.02,
    seed: int = 0,
    telescopic: bool = False,
    **kwargs,
) -> Recording:
    """``periods`` periods of a steady periodic run along ``trajectory`` (periodic in ``period``
    s, a whole number of samples at ``rate``): the reference's motion and forces of one period,
    repeated (they are periodic), then quantized and with fresh noise on every sample, as
    ``record`` does. In motion at both ends; times from 0."""
    per_period = int(round(period * rate))
    if abs(per_period - period * rate) > 1e-9 * per_period or periods < 1:
        raise ValueError(f"period: {period} s must be a whole number of samples at {rate} Hz; periods >= 1")
    t = np.arange(per_period) / rate
    motion = mech.inverse_dynamics(geom, dict(params), trajectory, t, telescopic=telescopic, **kwargs)
    q, qd, qdd, tau, x = (np.tile(getattr(motion, name), (periods, 1)) for name in ("q", "qd", "qdd", "tau", "x"))
    t = np.arange(per_period * periods) / rate
    return _recorded(t, q, qd, qdd, tau, x, params, friction, rate, quantum, noise, seed)


def _recorded(t, q_exact, qd, qdd, tau_rigid, x, params, friction, rate, quantum, noise, seed) -> Recording:
    """The recording of an exact motion and its rigid-body forces: friction added, q quantized,
    noise on the forces (see the module docstring)."""
    tau_clean = tau_rigid + friction_force(friction, qd)
    q, tau = _measure(q_exact, tau_clean, quantum, noise, seed)
    return Recording(
        t=t,
        q=q,
        tau=tau,
        q_exact=q_exact,
        qd=qd,
        qdd=qdd,
        tau_clean=tau_clean,
        tau_rigid=tau_rigid,
        x=x,
        rate=float(rate),
        quantum=float(quantum),
        noise=float(noise),
        seed=int(seed),
        friction=dict(friction or {}),
        params=dict(params),
    )


def disconnected_record(
    ma,
    q_trajectory,
    duration: float,
    rate: float = 1000.0,
    friction: Mapping[str, float] | None = None,
    quantum: float = 1e-6,
    noise: float = 0.02,
    seed: int = 0,
    h: float = 2e-3,
) -> Recording:
    """The run with the Tau structure disconnected: only the actuators move, along
    ``q_trajectory`` (t -> (..., n) in m; e.g. a :class:`RampedTrajectory`, at rest at both ends),
    and Γ_i = ma_i·q̈_i + friction_i(q̇_i) + noise. ``ma``: the reflected masses (kg), a mapping
    ``{"ma1": ..}`` (absent: 0) or a sequence of n. ``friction``: the disconnected actuators' own
    coefficients. q̇, q̈ exact from the trajectory's ``velocity`` / ``acceleration`` methods when
    it has them, else by 8th-order central differences with step h (s)."""
    t = sample_times(duration, rate)
    q_exact = np.asarray(q_trajectory(t), dtype=float)
    if q_exact.ndim != 2:
        raise ValueError(f"q_trajectory: expected (N, n) positions, got shape {q_exact.shape}")
    n = q_exact.shape[1]
    if isinstance(ma, Mapping):
        masses = mech.actuator_masses(ma, n)
        params = dict(ma)
    else:
        masses = np.asarray(ma, dtype=float)
        if masses.shape != (n,):
            raise ValueError(f"ma: expected {n} masses, got shape {masses.shape}")
        params = dict(zip(mech.actuator_parameters(n), masses.tolist()))
    if hasattr(q_trajectory, "velocity") and hasattr(q_trajectory, "acceleration"):
        qd = np.asarray(q_trajectory.velocity(t), dtype=float)
        qdd = np.asarray(q_trajectory.acceleration(t), dtype=float)
    else:
        stencil = np.asarray(q_trajectory(t[None, :] + h * mech.STENCIL_OFFSETS[:, None]), dtype=float)
        qd = mech.time_derivative(stencil, h)
        qdd = mech.second_time_derivative(stencil, h)
    return _recorded(t, q_exact, qd, qdd, masses * qdd, None, params, friction, rate, quantum, noise, seed)


def redraw(recording: Recording, seed: int) -> Recording:
    """Another recording of the same motion, as a second run of the machine gives it: fresh
    force noise (``recording.noise`` of each actuator's RMS, seeded by ``seed``), and the
    encoders' zero shifted by a random fraction of a quantum (another quantization pattern)."""
    rng = np.random.default_rng(seed)
    shift = rng.uniform(0.0, recording.quantum, recording.dof)
    q, tau = _measure(recording.q_exact + shift, recording.tau_clean, recording.quantum, recording.noise, seed + 1)
    return replace(recording, q=q - shift, tau=tau, seed=int(seed))


def realistic_parameters(nominal: Mapping[str, float], actuators: Mapping[str, float], seed: int = 12) -> dict:
    """Physically consistent parameters 5–20 % off ``nominal`` (the 19 named): each mass, each
    link type's inertia across its axis (Ixx = Iyy, a slender link), each axial inertia; a
    platform whose tool puts its centre of mass at (0.02, 0, -0.08) m from the TCP, inertia about
    the TCP by the parallel-axis theorem; and the ``actuators``' masses (``ma1`` .., kg)."""
    rng = np.random.default_rng(seed)

    def factor() -> float:
        return 1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.05, 0.20)

    truth = dict(nominal)
    for name in ("mp", "ms", "ml", "mt"):
        truth[name] = nominal[name] * factor()
    for across in (("Isxx", "Isyy"), ("Ilxx", "Ilyy"), ("Itxx", "Ityy")):
        f = factor()
        truth.update({name: nominal[name] * f for name in across})
    for axial in ("Iszz", "Ilzz", "Itzz"):
        truth[axial] = nominal[axial] * factor()
    c, mp = np.array([0.02, 0.0, -0.08]), truth["mp"]
    about_com = np.diag([nominal["Ipxx"], nominal["Ipyy"], nominal["Ipzz"]]) * factor()
    about_tcp = about_com + mp * (c @ c * np.eye(3) - np.outer(c, c))
    truth.update(mpcx=mp * c[0], mpcy=mp * c[1], mpcz=mp * c[2])
    truth.update(Ipxx=about_tcp[0, 0], Ipyy=about_tcp[1, 1], Ipzz=about_tcp[2, 2], **actuators)
    return truth


def cut(recording: Recording, start_s: float, stop_s: float) -> Recording:
    """The samples with start_s <= t < stop_s (s; to a millionth of a sample period), every
    per-sample array sliced alike; times are kept (not shifted to 0)."""
    t = recording.t
    slack = 1e-6 / recording.rate
    i0, i1 = np.searchsorted(t, [start_s - slack, stop_s - slack])
    if i1 <= i0:
        raise ValueError(f"cut: no samples in [{start_s}, {stop_s}) s")
    sliced = {}
    for f in fields(recording):
        value = getattr(recording, f.name)
        if isinstance(value, np.ndarray) and value.shape[:1] == t.shape:
            sliced[f.name] = value[i0:i1].copy()
    return replace(recording, **sliced)


def write_csv(recording: Recording, path: str | Path) -> Path:
    """CSV of the measurement as a machine writes it: header ``t,q1..qn,tau1..taun`` (s, m, N),
    values ``%.10g``."""
    path = Path(path)
    n = recording.dof
    header = ",".join(["t", *(f"q{i}" for i in range(1, n + 1)), *(f"tau{i}" for i in range(1, n + 1))])
    data = np.column_stack([recording.t, recording.q, recording.tau])
    np.savetxt(path, data, fmt="%.10g", delimiter=",", header=header, comments="")
    return path


def write_npz(recording: Recording, path: str | Path, exact: bool = False) -> Path:
    """NPZ with the stacked arrays ``t`` (N,), ``q``, ``tau`` (N, n); with ``exact`` also the
    exact ``qd``, ``qdd`` (a reader then uses them instead of differentiating q)."""
    path = Path(path)
    arrays = {"t": recording.t, "q": recording.q, "tau": recording.tau}
    if exact:
        arrays.update(qd=recording.qd, qdd=recording.qdd)
    np.savez(path, **arrays)
    return path
