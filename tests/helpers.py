"""Shared test helpers: the checkout's paths, the machines on every committed geometry, and
random workspace samples (fixtures live in ``conftest.py``).

Imported as ``from helpers import ...`` (pytest puts ``tests/`` on ``sys.path``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.polynomial import polynomial as P

import gtau_runtime as gt

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_GEOMETRY = ROOT / "geometry" / "gantry_tau.toml"
CLASSES = {"gantry3": gt.Gantry3, "gantry5": gt.Gantry5}
VARIANTS = [
    ("gantry3", "gantry_tau"),
    ("gantry5", "gantry_tau"),
    ("gantry3", "distinct_ce"),
    ("gantry5", "distinct_ce"),
]
"""Every machine on every committed geometry: the checks that hold for all of them run on each."""


def workspace_poses(machine: gt.GantryMachine, n: int, seed: int, margin: float = 0.0) -> np.ndarray:
    """``n`` uniform random task poses in the nominal workspace box (m, rad)."""
    rng = np.random.default_rng(seed)
    axes = ["x", "y", "z", "rx", "rz"][: machine.dof]
    columns = []
    for axis in axes:
        lo, hi = machine.workspace[axis]
        columns.append(rng.uniform(lo + margin, hi - margin, n))
    return np.column_stack(columns)


def random_motion(machine: gt.GantryMachine, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses in the workspace with random rates (~0.5 m/s) and accelerations (~5 m/s^2)."""
    rng = np.random.default_rng(seed + 1000)
    x = workspace_poses(machine, n, seed)
    return x, 0.5 * rng.standard_normal(x.shape), 5.0 * rng.standard_normal(x.shape)


def random_parameters(machine: gt.GantryMachine, seed: int) -> np.ndarray:
    """A random parameter vector: positive masses and inertias, first moments of either sign,
    actuator masses of 2-8 kg."""
    rng = np.random.default_rng(seed)
    theta = machine.parameter_vector() * rng.uniform(0.5, 1.5, len(machine.params))
    names = list(machine.params)
    for name in ("mpcx", "mpcy", "mpcz"):
        theta[names.index(name)] = rng.uniform(-0.5, 0.5)
    for name in names:
        if name.startswith("ma"):  # actuator masses (nominal 0): 2-8 kg
            theta[names.index(name)] = rng.uniform(2.0, 8.0)
    return theta


def geometry_file(stem: str) -> Path:
    return ROOT / "geometry" / f"{stem}.toml"


def descartes_coefficients(c: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Coefficients (ascending, in t) of (1 + t)^n·P((lo + hi·t)/(1 + t)) = sum_k c_k (lo + hi·t)^k
    (1 + t)^(n - k), by numpy's polynomial arithmetic: what the root isolation is given with the
    polynomial's coefficients c (ascending), computed independently of the kernels."""
    n = len(c) - 1
    total = np.zeros(n + 1)
    for k, ck in enumerate(c):
        term = ck * P.polymul(P.polypow([lo, hi], k), P.polypow([1.0, 1.0], n - k))
        total[: len(term)] += term
    return total


def noise_draws(machine: gt.GantryMachine, recording, truth: dict, friction: str, measured, draws: int = 20):
    """z-scores (draws, claims) of the parameters the first draw claims identifiable, over
    ``draws`` redrawn recordings of the reference's ``recording`` (``recording.redraw``: fresh
    force noise, shifted quantization), each identified by WLS with ``friction`` from what
    ``measured(recording)`` makes of it; ``truth`` holds every parameter's true value. The
    stability check runs on the first draw only (it decides the claims)."""
    try:
        from reference import recording as rec
    except ImportError:  # tests/ is a package
        from tests.reference import recording as rec
    from gtau_runtime import identification as gid

    base = gid.structural_base(machine, friction)
    claimed: tuple[str, ...] = ()
    scores = []
    for k in range(draws):
        data = measured(rec.redraw(recording, 100 + k))
        result = gid.identify(machine, data, method="wls", friction=friction, base=base, stability=k == 0)
        claimed = claimed or result.identifiable
        index = [result.base.index(n) for n in claimed]
        scores.append((result.base_values[index] - np.array([truth[n] for n in claimed])) / result.base_std[index])
    return np.array(scores)


def noise_ceiling(recording, experiment) -> np.ndarray:
    """The fit (eq. 6.15) of a reference ``recording``'s true, noise-free forces on the samples
    the ``experiment`` made of it kept: the best fit a model can reach on its noisy forces."""
    from gtau_runtime import identification as gid

    kept = np.searchsorted(recording.t, experiment.t)
    return gid.fit(experiment.tau, recording.tau_clean[kept])
