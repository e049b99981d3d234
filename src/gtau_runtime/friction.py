"""Actuator friction as the identification models it, for the forces a controller or a twin uses.

Per actuator i, at its rate q̇_i (m/s):

    F_i = Fv_i·q̇_i + Fc_i·tanh(q̇_i / w_i)  [+ Fo_i with ``offsets=True``]

the viscous (N·s/m) and Coulomb (N) coefficients and the smooth sign's width w_i (m/s) of the
identification (``identification.regression``: from the recording's rate noise; 1 mm/s where
not given). The offsets ``Fo_i`` are a bias of the force measurement (a sensor's zero, a
gravity-compensation spring's preload), not a force of the machine's motion: they stay out of
the physics unless asked for. The coefficients of a disconnected run (``Fv1_disconnected``..)
are the actuators' without the structure and are not used.

``friction=`` of ``inverse_dynamics``, ``inverse_dynamics_joint`` and ``forward_dynamics`` takes
a ``Friction``, a mapping ``{"Fv1": .., "Fc1": .., "coulomb_width": ..}`` or a parameter file
(``result.write``). The forces add to the rigid-body ones: Γ = Γ_rigid(q, q̇, q̈) + F(q̇).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

COULOMB_VELOCITY = 1e-3
"""m/s: the smooth sign's width where none is given (the identification's for rates without known noise)."""
PREFIXES = ("Fv", "Fc", "Fo")


def smooth_sign(qd: np.ndarray, width) -> np.ndarray:
    """tanh(q̇ / w) per actuator (w (n,) or a number, m/s); the plain sign where w is 0."""
    width = np.broadcast_to(np.asarray(width, dtype=np.float64), qd.shape[-1:])
    with np.errstate(divide="ignore", invalid="ignore"):
        smooth = np.tanh(qd / np.where(width > 0, width, 1.0))
    return np.where(width > 0, smooth, np.sign(qd))


@dataclass(frozen=True)
class Friction:
    """Friction coefficients of the n actuators (each (n,)): ``viscous`` N·s/m, ``coulomb`` N,
    ``offset`` N, ``width`` m/s (the smooth sign's); ``offsets``: add ``offset`` to the forces."""

    viscous: np.ndarray
    coulomb: np.ndarray
    offset: np.ndarray
    width: np.ndarray
    offsets: bool = False

    @property
    def dof(self) -> int:
        return self.viscous.shape[0]

    def force(self, qd: np.ndarray) -> np.ndarray:
        """Friction forces (..., n) in N at actuator rates ``qd`` (..., n) in m/s."""
        out = self.viscous * qd + self.coulomb * smooth_sign(qd, self.width)
        return out + self.offset if self.offsets else out

    @classmethod
    def of(cls, value, dof: int, offsets: bool = False) -> Friction:
        """A ``Friction`` of ``value``: a Friction, a mapping of coefficients (``Fv1`` .. ``Fo{dof}``,
        absent ones 0, and optionally ``coulomb_width``: m/s, one or one per actuator) or a
        parameter file's path (its ``[friction]``). Errors name ``friction``."""
        if isinstance(value, Friction):
            if value.dof != dof:
                raise ValueError(f"friction: {value.dof} actuators, the machine has {dof}")
            return value
        if isinstance(value, (str, PathLike)):
            from gtau_runtime.parameters import read_friction

            value = read_friction(Path(value), "friction")
        if not isinstance(value, Mapping):
            raise ValueError(
                f"friction: expected a mapping of Fv1.., Fc1.., Fo1.. (and coulomb_width), a parameter file or a "
                f"Friction, got {type(value).__name__}"
            )
        known = {f"{p}{i}" for p in PREFIXES for i in range(1, dof + 1)}
        coefficients = {}
        for name, item in value.items():
            if not isinstance(name, str):
                raise ValueError(f"friction: unknown coefficient {name!r}")
            if name.endswith("_disconnected"):
                continue  # the actuators alone, not the machine
            if name == "coulomb_width":
                continue
            if name not in known:
                raise ValueError(f"friction: unknown coefficient {name!r} (known: Fv1..Fv{dof}, Fc1.., Fo1..)")
            coefficients[name] = _finite(f"friction: {name}", item)

        def vector(prefix: str) -> np.ndarray:
            return np.array([coefficients.get(f"{prefix}{i}", 0.0) for i in range(1, dof + 1)])

        raw = value.get("coulomb_width", COULOMB_VELOCITY)
        items = list(raw) if isinstance(raw, (list, tuple, np.ndarray)) else [raw]
        widths = [_finite("friction: coulomb_width", w) for w in items]
        widths = widths * dof if len(widths) == 1 else widths
        if len(widths) != dof or min(widths) < 0:
            raise ValueError(f"friction: coulomb_width: expected one or {dof} widths >= 0 m/s, got {len(items)}")
        if (vector("Fv") < 0).any() or (vector("Fc") < 0).any():
            raise ValueError("friction: viscous and Coulomb coefficients must be >= 0")
        return cls(vector("Fv"), vector("Fc"), vector("Fo"), np.array(widths, dtype=np.float64), bool(offsets))


def _finite(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected a number, got {type(value).__name__}")
    value = float(value)
    if not np.isfinite(value):
        raise ValueError(f"{name}: {value} is not finite")
    return value
