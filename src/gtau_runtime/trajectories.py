"""Test trajectories in task space, with exact rates and accelerations.

``multisine`` is the thesis's excitation (eq. 6.18) applied around a centre pose. As printed,
each of its sums has two identical ``sin`` terms (an extraction error, see
``shared/reference/NOTES.md``); we read it as a sum of sines and cosines of the same
harmonics:

    s_i(t) = sum_{k=1..4} [sin(2 pi k w_i (t + phi_i) / 4) + cos(2 pi k w_i (t + phi_i) / 4)]

normalized to a peak of 1 over one period and scaled by the axis's amplitude, with the
thesis's w = (1.7, 2.3, 2.5) and phi = (0.2, 0.15, -0.20) for the axes X, Y, Z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

THESIS_FREQUENCIES = (1.7, 2.3, 2.5)
THESIS_PHASES = (0.2, 0.15, -0.20)


@dataclass(frozen=True)
class Trajectory:
    """Samples of a task-space trajectory: time t (N,) in s; x, xd, xdd (N, n) in SI units."""

    t: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray


def multisine(
    t: np.ndarray,
    centre: tuple[float, ...],
    amplitude: tuple[float, ...],
    frequencies: tuple[float, ...] = THESIS_FREQUENCIES,
    phases: tuple[float, ...] = THESIS_PHASES,
    harmonics: int = 4,
) -> Trajectory:
    """The multisine of eq. 6.18 on each axis: ``x_i(t) = centre_i + amplitude_i·s_i(t)``."""
    t = np.asarray(t, dtype=np.float64)
    n = len(centre)
    if not (len(amplitude) == len(frequencies) == len(phases) == n):
        raise ValueError("multisine: centre, amplitude, frequencies and phases need one entry per axis")
    x = np.empty((t.size, n))
    xd = np.empty_like(x)
    xdd = np.empty_like(x)
    for i in range(n):
        omega = 2 * np.pi * np.arange(1, harmonics + 1) * frequencies[i] / 4  # rad/s
        period = 4.0 / frequencies[i]
        grid = np.linspace(0.0, period, 4096, endpoint=False)
        peak = np.abs(_sum(grid + phases[i], omega, 0)).max()
        scale = amplitude[i] / peak
        arg = t + phases[i]
        x[:, i] = centre[i] + scale * _sum(arg, omega, 0)
        xd[:, i] = scale * _sum(arg, omega, 1)
        xdd[:, i] = scale * _sum(arg, omega, 2)
    return Trajectory(t, x, xd, xdd)


def _sum(t: np.ndarray, omega: np.ndarray, order: int) -> np.ndarray:
    """order-th time derivative of sum_k [sin(omega_k t) + cos(omega_k t)]."""
    phase = np.outer(t, omega) + order * np.pi / 2
    return ((np.sin(phase) + np.cos(phase)) * omega**order).sum(axis=1)
