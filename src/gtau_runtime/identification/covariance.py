"""The covariance of a least-squares estimate when its residuals are correlated in time.

The classical covariance σ²·(AᵀA)⁻¹ assumes residuals independent from sample to sample. A
recording's are not: the rates come from a low-pass filter (their noise is correlated over the
filter's impulse response, ~25 ms at 20 Hz), parallel filtering and decimation correlate the
rows further, and what the model leaves out (friction it does not capture, flexibility) is
correlated over the motion itself. Then σ²·(AᵀA)⁻¹ is too small, and more so the longer the
correlation: at 1 kHz it was 2-10 times too small for the friction terms.

The heteroskedasticity- and autocorrelation-consistent estimate (Newey & West 1987) replaces
σ²·AᵀA by the long-run variance S of the scores g_t = Σ_i A_tiᵀ·e_ti (one per sample t, summed
over its actuators i):

    cov = (AᵀA)⁻¹ · S · (AᵀA)⁻¹,   S = Σ_|l|≤L (1 − |l|/(L+1)) Σ_t g_t·g_{t−l}ᵀ

(Bartlett weights, which keep S positive semidefinite), summed within each run (runs are
independent). The bandwidth L is Andrews' (1991) plug-in for the Bartlett kernel from an AR(1)
fit of each score component: L = 1.1447·(α·N)^(1/3), α = Σ 4ρ²σ⁴/((1−ρ)⁶(1+ρ)²) / Σ σ⁴/(1−ρ)⁴.
S is computed as Σ_t G_t·G_tᵀ/(L+1) with G_t the moving sums of L+1 scores, which is the
Bartlett sum exactly: one pass over the samples, whatever L.
"""

from __future__ import annotations

import numpy as np

MAX_CORRELATION = 0.999
"""The AR(1) coefficient of a score component is taken as at most this (a random walk has no
finite long-run variance; 0.999 at 1 kHz is a correlation time of one second)."""


def bandwidth(scores: np.ndarray) -> int:
    """Andrews' AR(1) plug-in bandwidth (samples) of the Bartlett kernel for ``scores`` (N, P),
    at most N − 1."""
    n = scores.shape[0]
    if n < 3:
        return 0
    previous, current = scores[:-1], scores[1:]
    energy = np.sum(previous**2, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(energy > 0, np.sum(previous * current, axis=0) / energy, 0.0)
    rho = np.clip(rho, -MAX_CORRELATION, MAX_CORRELATION)
    sigma2 = np.mean((current - rho * previous) ** 2, axis=0)
    numerator = np.sum(4.0 * rho**2 * sigma2**2 / ((1.0 - rho) ** 6 * (1.0 + rho) ** 2))
    denominator = np.sum(sigma2**2 / (1.0 - rho) ** 4)
    if not denominator > 0:
        return 0
    alpha = numerator / denominator
    return int(min(np.ceil(1.1447 * (alpha * n) ** (1.0 / 3.0)), n - 1))


def long_run_variance(scores: np.ndarray, lags: int) -> np.ndarray:
    """S = Σ_|l|≤lags (1 − |l|/(lags+1)) Σ_t g_t·g_{t−l}ᵀ of ``scores`` g (N, P), by moving sums."""
    if lags <= 0:
        return scores.T @ scores
    padded = np.concatenate([np.zeros((1, scores.shape[1])), np.cumsum(scores, axis=0)])
    n = scores.shape[0]
    ends = np.minimum(np.arange(n + lags), n - 1) + 1  # window t covers samples t − lags .. t
    starts = np.maximum(np.arange(n + lags) - lags, 0)
    sums = padded[ends] - padded[starts]
    return sums.T @ sums / (lags + 1)


def newey_west(
    blocks: list[np.ndarray], residuals: list[np.ndarray], weights: list[np.ndarray], scale: np.ndarray, inverse
) -> tuple[np.ndarray, list[int]]:
    """(covariance, bandwidth per run) of the weighted least-squares estimate θ over the runs'
    ``blocks`` (N_r, n, P) with ``residuals`` (N_r, n) and per-actuator ``weights`` (n,);
    ``scale`` (P,) the column scaling and ``inverse`` ((A/scale)ᵀ(A/scale))⁻¹ of the solve."""
    meat = np.zeros((len(scale), len(scale)))
    lags = []
    rows = 0
    for Y, residual, w in zip(blocks, residuals, weights):
        scores = np.einsum("tip,ti->tp", Y * w[None, :, None] / scale, residual * w[None, :])
        lag = bandwidth(scores)
        lags.append(lag)
        meat += long_run_variance(scores, lag)
        rows += Y.shape[0] * Y.shape[1]
    rank = len(scale)
    correction = rows / (rows - rank) if rows > rank else np.nan
    covariance = correction * (inverse @ meat @ inverse) / np.outer(scale, scale)
    return covariance, lags
