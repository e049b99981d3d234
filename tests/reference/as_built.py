"""Independent model of an *as-built* Gantry-Tau, for kinematic-calibration tests.

Calibration identifies the as-built geometry from laser-tracker measurements of the TCP. Its
acceptance tests need measurements made by a model that is *not* the one under test: this one is
plain numpy (own residuals, own analytic Jacobian, own Newton solver); nothing from ``codegen/``,
``generated/`` or ``gtau_runtime``. It reads the geometry file through
``tests/reference/mechanics.py`` (itself independent) and uses that module's nominal inverse
kinematics as its seed and its rotation matrices.

Conventions (SI units: m, rad; m² for residuals):

* World frame: X along the tracks, Z up. Six links A..F, each on a track t = 1..3 (``track`` in
  the geometry file). The 3-DOF machine (``dof = 3``) has the actuators q1..q3, the carriage
  positions of tracks 1..3; the 5-DOF machine (``dof = 5``) also q4 = length of link B and
  q5 = length of link D (telescopic legs).
* Parameters (:meth:`AsBuiltMachine.parameter_names`, a dict name -> float):

  - per link L: ``L.dx`` (carriage joint's offset along X from the carriage position, nominal
    0), ``L.cy``, ``L.cz`` (carriage joint Y, Z; nominal ``carriage``), ``L.px``, ``L.py``,
    ``L.pz`` (platform joint in the TCP frame; nominal ``platform``), ``L.length`` (nominal
    ``length``); on the 5-DOF machine links B and D have no ``L.length`` (an actuator);
  - per actuator i: ``q{i}.offset`` (encoder zero, nominal 0): the true carriage position (leg
    length for q4, q5 of the 5-DOF machine) is ``reading_i + q{i}.offset``;
  - per track t: ``track{t}.yaw``, ``track{t}.pitch`` (nominal 0), the track direction
    ``d_t = (cos(pitch)·cos(yaw), cos(pitch)·sin(yaw), -sin(pitch))``.

* Carriage joint of link L on track t: ``a_L = (L.dx, L.cy, L.cz) + (reading_t + q{t}.offset)·d_t``.
* Pose (6 coordinates, this order): ``(X, Y, Z, rX, rY, rZ)``, the TCP position and the angles of
  the platform rotation ``R = Rx(rX)·Rz(rZ)·Ry(rY)`` (as mechanics.py). Platform joint of L:
  ``p_L = (X, Y, Z) + R·(L.px, L.py, L.pz)``.
* Constraint of link L: ``r_L = |p_L - a_L|² - ℓ_L²`` with ``ℓ_L = L.length``, or on the 5-DOF
  machine ``ℓ_B = reading_4 + q4.offset``, ``ℓ_D = reading_5 + q5.offset``.
* Assembly mode: every carriage joint ahead of its platform joint in +X (``a_L·x > p_L·x``) and
  rY in [-pi/2, 0] (the root mechanics.py takes). At zero perturbation the solutions coincide
  with mechanics.py's poses (rX = rZ = 0 on the 3-DOF machine).
* Inverse kinematics: 3-DOF target (X, Y, Z) -> readings q1..q3 and (rX, rY, rZ); 5-DOF target
  (X, Y, Z, rX, rZ) -> readings q1..q5 and rY. Forward kinematics: readings -> the six pose
  coordinates. Both solve the six constraints r_L = 0 (six unknowns) by Newton's method with
  the analytic Jacobian, vectorized over samples, until the step stops shrinking; accepted
  when every |r_L| <= ``RESIDUAL`` (1e-13 m²) and in the assembly mode, else ValueError.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import mechanics as mech

LINKS = mech.LINKS
TELESCOPIC_LINKS = mech.TELESCOPIC_LINKS
JOINT_FIELDS = ("dx", "cy", "cz", "px", "py", "pz")
TASK_AXES = ("x", "y", "z", "rx", "rz")
RESIDUAL = 1e-13
"""m²: the largest |r_L| of an accepted solution."""
CONTINUATION_STEP = 0.05
"""m: the largest change of a reading per step of the forward solve's continuation (no guess)."""
_MAX_ITERATIONS = 60
NOMINAL_STARTS = (-0.7, -0.4, -0.15, -1.0, -1.3)
"""rad: the rY starts of mechanics.py's Newton solve tried for the nominal seed, in turn."""

# unit-axis generators: d/da Rx(a) = K_X·Rx(a), likewise for Y, Z
_K_X = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_K_Y = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
_K_Z = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


@dataclass
class Measurements:
    """Laser-tracker measurements of n poses: ``readings (n, dof)`` encoder readings (quantized),
    ``pose (n, 6)`` the true (X, Y, Z, rX, rY, rZ) at those readings, ``tcp (n, 3)`` the true TCP,
    ``measured (n, 3)`` the TCP as measured (true + noise)."""

    readings: np.ndarray
    pose: np.ndarray
    tcp: np.ndarray
    measured: np.ndarray


@dataclass
class _Arrays:
    """The parameters as arrays: base (6, 3) carriage-joint offsets (dx, cy, cz); b (6, 3)
    platform joints; length2 (6,) squared lengths (nan for actuated legs); track (6,) track
    index 0..2; offset (n,); direction (3, 3) track directions (row t)."""

    base: np.ndarray
    b: np.ndarray
    length2: np.ndarray
    track: np.ndarray
    offset: np.ndarray
    direction: np.ndarray


@dataclass
class AsBuiltMachine:
    """An as-built machine: ``dof`` (3 or 5), its ``params`` (names and meaning: module
    docstring), the geometry file's ``workspace`` box (axis -> (lo, hi), m, rad) and its nominal
    ``geometry`` (mechanics.py's, for the tracks and the nominal seeds)."""

    dof: int
    params: dict[str, float]
    workspace: dict[str, tuple[float, float]]
    geometry: mech.Geometry = field(repr=False)

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def nominal(cls, geometry_path: str | Path | None = None, dof: int = 3) -> AsBuiltMachine:
        """The drawing values of the geometry file (mechanics.py's default if None)."""
        if dof not in (3, 5):
            raise ValueError(f"dof: 3 or 5, got {dof}")
        geom = mech.Geometry.load(geometry_path)
        params: dict[str, float] = {}
        for name in LINKS:
            link = geom.links[name]
            params[f"{name}.dx"] = 0.0
            params[f"{name}.cy"], params[f"{name}.cz"] = link.carriage
            params[f"{name}.px"], params[f"{name}.py"], params[f"{name}.pz"] = link.platform
            if not _actuated(name, dof):
                params[f"{name}.length"] = link.length
        for i in range(1, dof + 1):
            params[f"q{i}.offset"] = 0.0
        for t in (1, 2, 3):
            params[f"track{t}.yaw"] = 0.0
            params[f"track{t}.pitch"] = 0.0
        machine = cls(dof=dof, params=params, workspace=dict(geom.workspace), geometry=geom)
        assert set(params) == set(machine.parameter_names())
        return machine

    def perturbed(
        self,
        rng: np.random.Generator,
        joint: float = 1e-3,
        length: float = 0.5e-3,
        offset: float = 2e-3,
        track: float = 0.0,
    ) -> AsBuiltMachine:
        """A copy with every joint coordinate (dx, cy, cz, px, py, pz) + N(0, joint²) (m), every
        ``L.length`` + N(0, length²) (m), every encoder offset + N(0, offset²) (m) and every
        track angle + N(0, track²) (rad); drawn in ``parameter_names`` order."""
        sigma = {"length": length, "offset": offset, "yaw": track, "pitch": track}
        sigma.update(dict.fromkeys(JOINT_FIELDS, joint))
        params = dict(self.params)
        for name in self.parameter_names():
            params[name] += float(rng.normal(0.0, sigma[name.split(".")[1]]))
        return AsBuiltMachine(dof=self.dof, params=params, workspace=dict(self.workspace), geometry=self.geometry)

    # -- parameters -----------------------------------------------------------------------------
    def parameter_names(self) -> tuple[str, ...]:
        """Links A..F each (dx, cy, cz, px, py, pz[, length]), then q1..qn offsets, then
        track1.yaw, track1.pitch, track2.yaw, track2.pitch, track3.yaw, track3.pitch."""
        names = []
        for name in LINKS:
            names += [f"{name}.{f}" for f in JOINT_FIELDS]
            if not _actuated(name, self.dof):
                names.append(f"{name}.length")
        names += [f"q{i}.offset" for i in range(1, self.dof + 1)]
        names += [f"track{t}.{a}" for t in (1, 2, 3) for a in ("yaw", "pitch")]
        return tuple(names)

    def vector(self, names: Sequence[str] | None = None) -> np.ndarray:
        """The parameter values in the order of ``names`` (default: ``parameter_names()``)."""
        names = self.parameter_names() if names is None else names
        return np.array([self.params[name] for name in names], dtype=float)

    def _arrays(self) -> _Arrays:
        expected = set(self.parameter_names())
        if set(self.params) != expected:
            extra, missing = sorted(set(self.params) - expected), sorted(expected - set(self.params))
            raise ValueError(f"params: unknown {extra}, missing {missing} (dof = {self.dof})")
        p = self.params
        base = np.array([[p[f"{k}.dx"], p[f"{k}.cy"], p[f"{k}.cz"]] for k in LINKS])
        b = np.array([[p[f"{k}.px"], p[f"{k}.py"], p[f"{k}.pz"]] for k in LINKS])
        length2 = np.array([math.nan if _actuated(k, self.dof) else p[f"{k}.length"] ** 2 for k in LINKS])
        track = np.array([self.geometry.links[k].track - 1 for k in LINKS])
        offset = np.array([p[f"q{i}.offset"] for i in range(1, self.dof + 1)])
        direction = np.array([_direction(p[f"track{t}.yaw"], p[f"track{t}.pitch"]) for t in (1, 2, 3)])
        return _Arrays(base, b, length2, track, offset, direction)

    # -- constraints ----------------------------------------------------------------------------
    def _evaluate(self, arr: _Arrays, readings: np.ndarray, pose: np.ndarray, jacobian: bool = False):
        """Residuals (N, 6), and with ``jacobian`` also dr/dreadings (N, 6, n) and dr/dpose
        (N, 6, 6), of readings (N, n) and poses (N, 6); plus the joints a, p (N, 6, 3)."""
        s = readings[:, arr.track] + arr.offset[arr.track]  # (N, 6) true carriage positions
        a = arr.base + s[..., None] * arr.direction[arr.track]
        Rx, Rz, Ry = mech.rot_x(pose[:, 3]), mech.rot_z(pose[:, 5]), mech.rot_y(pose[:, 4])
        R = Rx @ Rz @ Ry
        p = pose[:, None, :3] + np.einsum("nij,lj->nli", R, arr.b)
        d = p - a
        length2 = np.broadcast_to(arr.length2, s.shape).copy()
        if self.dof == 5:
            for column, k in ((3, "B"), (4, "D")):
                length2[:, LINKS.index(k)] = (readings[:, column] + arr.offset[column]) ** 2
        r = np.sum(d * d, -1) - length2
        if not jacobian:
            return r, a, p
        n = readings.shape[0]
        dq = np.zeros((n, 6, self.dof))
        rows = np.arange(6)
        dq[:, rows, arr.track] = -2 * np.einsum("nlk,lk->nl", d, arr.direction[arr.track])
        if self.dof == 5:
            for column, k in ((3, "B"), (4, "D")):
                dq[:, LINKS.index(k), column] = -2 * (readings[:, column] + arr.offset[column])
        dx = np.empty((n, 6, 6))
        dx[:, :, :3] = 2 * d
        dR = {
            3: _K_X @ R,  # d/drX
            4: R @ _K_Y,  # d/drY
            5: Rx @ _K_Z @ Rz @ Ry,  # d/drZ
        }
        for column, derivative in dR.items():
            dx[:, :, column] = 2 * np.sum(d * np.einsum("nij,lj->nli", derivative, arr.b), -1)
        return r, a, p, dq, dx

    def residuals(self, readings: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """The six r_L = |p_L - a_L|² - ℓ_L² (m², links A..F) of readings (n,) and pose (6,);
        batches (N, n), (N, 6) give (N, 6)."""
        readings, pose = np.asarray(readings, dtype=float), np.asarray(pose, dtype=float)
        if readings.shape[-1:] != (self.dof,) or pose.shape[-1:] != (6,) or readings.shape[:-1] != pose.shape[:-1]:
            raise ValueError(
                f"readings (..., {self.dof}) and pose (..., 6) expected, got {readings.shape}, {pose.shape}"
            )
        r = self._evaluate(self._arrays(), readings.reshape(-1, self.dof), pose.reshape(-1, 6))[0]
        return r.reshape(readings.shape[:-1] + (6,))

    # -- the solver -----------------------------------------------------------------------------
    def _newton(self, arr: _Arrays, z: np.ndarray, unknown: np.ndarray, what: str) -> np.ndarray:
        """Newton's method on the six constraints for the columns ``unknown`` (6 of the n + 6) of
        z = (readings, pose) (N, n + 6), the rest fixed; iterated until the step stops shrinking.
        Raises ValueError unless every |r| <= RESIDUAL and the assembly mode holds."""
        z = z.copy()
        n = self.dof
        last = math.inf
        for _ in range(_MAX_ITERATIONS):
            r, _, _, dq, dx = self._evaluate(arr, z[:, :n], z[:, n:], jacobian=True)
            J = np.concatenate([dq, dx], -1)[:, :, unknown]
            if not np.all(np.isfinite(J)) or not np.all(np.isfinite(r)):
                raise ValueError(f"{what}: not finite (no solution near the seed)")
            try:
                step = np.linalg.solve(J, -r[..., None])[..., 0]
            except np.linalg.LinAlgError as e:
                raise ValueError(f"{what}: singular Jacobian") from e
            z[:, unknown] += step
            size = float(np.max(np.abs(step)))
            if size == 0.0 or (size < 1e-11 and size >= last):
                break
            last = size
        r, a, p = self._evaluate(arr, z[:, :n], z[:, n:])
        worst = float(np.max(np.abs(r)))
        if not worst <= RESIDUAL:
            raise ValueError(f"{what}: did not converge (max |r| = {worst:.3e} m^2)")
        if not np.all(a[..., 0] > p[..., 0]):
            raise ValueError(f"{what}: left the assembly mode (a carriage joint behind its platform joint)")
        rY = z[:, n + 4]
        if not (np.all(rY >= -np.pi / 2) and np.all(rY <= 0)):
            raise ValueError(f"{what}: left the assembly mode (rY outside [-pi/2, 0])")
        return z

    def _inverse_unknowns(self) -> np.ndarray:
        """Columns of z = (readings, pose) that the inverse solves: all but those of the target."""
        n = self.dof
        fixed = [n, n + 1, n + 2] + ([n + 3, n + 5] if n == 5 else [])
        return np.array([i for i in range(n + 6) if i not in fixed])

    def inverse_many(self, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorized :meth:`inverse`: targets (N, 3) or (N, 5) -> readings (N, n), poses (N, 6)."""
        targets = np.atleast_2d(np.asarray(targets, dtype=float))
        k = 3 if self.dof == 3 else 5
        if targets.ndim != 2 or targets.shape[1] != k:
            raise ValueError(f"targets: expected (N, {k}) (X, Y, Z{', rX, rZ' if k == 5 else ''}), got {targets.shape}")
        arr = self._arrays()
        X, Y, Z = targets[:, 0], targets[:, 1], targets[:, 2]
        rX, rZ = (targets[:, 3], targets[:, 4]) if k == 5 else (np.zeros_like(X), np.zeros_like(X))
        rY = self._nominal_rY(X, Y, Z, rX, rZ)
        pose = np.stack([X, Y, Z, rX, rY, rZ], -1)
        z = np.concatenate([self._seed_readings(arr, pose), pose], -1)
        z = self._newton(arr, z, self._inverse_unknowns(), "inverse")
        return z[:, : self.dof], z[:, self.dof :]

    def _nominal_rY(self, X, Y, Z, rX, rZ) -> np.ndarray:
        """mechanics.py's rY (its root in [-pi/2, 0]) of the nominal machine. Its Newton start
        rY0 = -0.7 fails near the box's corner y, z = max of the default geometry (link C cannot
        reach its track at the start): then sample by sample from other starts."""
        telescopic = self.dof == 5
        try:
            return mech.solve_pose(self.geometry, X, Y, Z, rX, rZ, telescopic=telescopic).rY
        except (AssertionError, RuntimeError, ValueError):
            pass
        rY = np.empty_like(X)
        for i in range(len(X)):
            for start in NOMINAL_STARTS:
                try:
                    pose = mech.solve_pose(
                        self.geometry, X[i], Y[i], Z[i], rX[i], rZ[i], telescopic=telescopic, rY0=start
                    )
                except (AssertionError, RuntimeError, ValueError):
                    continue
                rY[i] = pose.rY[0]
                break
            else:
                raise ValueError(f"inverse: target {i} out of reach of the nominal machine (no seed)")
        return rY

    def _seed_readings(self, arr: _Arrays, pose: np.ndarray) -> np.ndarray:
        """Per track the closed form of its first link (F, A, C as mechanics.py), carriage ahead:
        q = p_x + sqrt(ℓ² - (p_y - cy)² - (p_z - cz)²) - dx - offset; legs: |p - a| - offset."""
        R = mech.platform_rotation(pose[:, 3], pose[:, 4], pose[:, 5])
        p = pose[:, None, :3] + np.einsum("nij,lj->nli", R, arr.b)
        readings = np.empty((pose.shape[0], self.dof))
        for t, k in enumerate(("F", "A", "C")):
            i = LINKS.index(k)
            arg = arr.length2[i] - (p[:, i, 1] - arr.base[i, 1]) ** 2 - (p[:, i, 2] - arr.base[i, 2]) ** 2
            if np.any(arg < 0):
                raise ValueError(f"inverse: link {k} cannot reach its track")
            readings[:, t] = p[:, i, 0] + np.sqrt(arg) - arr.base[i, 0] - arr.offset[t]
        if self.dof == 5:
            for column, k in ((3, "B"), (4, "D")):
                i = LINKS.index(k)
                t = arr.track[i]
                a = arr.base[i] + (readings[:, t] + arr.offset[t])[:, None] * arr.direction[t]
                readings[:, column] = np.linalg.norm(p[:, i] - a, axis=-1) - arr.offset[column]
        return readings

    def inverse(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inverse kinematics: 3-DOF target (X, Y, Z) -> readings (3,) and pose (6,) (rX, rY, rZ
        solved); 5-DOF target (X, Y, Z, rX, rZ) -> readings (5,) and pose (6,) (rY solved).
        ValueError if it does not converge or leaves the assembly mode."""
        readings, pose = self.inverse_many(np.asarray(target, dtype=float)[None, :])
        return readings[0], pose[0]

    def commands(self, targets: np.ndarray) -> np.ndarray:
        """Readings (N, n) of the targets (N, 3) or (N, 5) (vectorized :meth:`inverse`)."""
        return self.inverse_many(targets)[0]

    def forward_many(self, readings: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
        """Vectorized :meth:`forward`: readings (N, n) -> poses (N, 6); guess None or (N, 6)."""
        readings = np.atleast_2d(np.asarray(readings, dtype=float))
        if readings.ndim != 2 or readings.shape[1] != self.dof:
            raise ValueError(f"readings: expected (N, {self.dof}), got {readings.shape}")
        arr = self._arrays()
        unknown = np.arange(self.dof, self.dof + 6)
        if guess is not None:
            guess = np.broadcast_to(np.asarray(guess, dtype=float), (readings.shape[0], 6))
            try:
                z = self._newton(arr, np.concatenate([readings, guess], -1), unknown, "forward")
                return z[:, self.dof :]
            except ValueError:
                pass  # a poor guess: continuation from the workspace centre instead
        # continuation: from the solved centre of the workspace along straight lines in readings
        start_q, start_x = self.inverse(self._centre())
        steps = max(1, math.ceil(float(np.max(np.abs(readings - start_q))) / CONTINUATION_STEP))
        z = np.concatenate([np.tile(start_q, (readings.shape[0], 1)), np.tile(start_x, (readings.shape[0], 1))], -1)
        for j in range(1, steps + 1):
            z[:, : self.dof] = start_q + (j / steps) * (readings - start_q)
            z = self._newton(arr, z, unknown, "forward")
        return z[:, self.dof :]

    def forward(self, readings: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
        """Forward kinematics: the pose (6,) (X, Y, Z, rX, rY, rZ) of encoder readings (n,),
        Newton's method from ``guess`` (6,) if given (and converging in the assembly mode), else
        by continuation from the solved centre of the workspace. ValueError if it fails."""
        readings = np.asarray(readings, dtype=float)
        g = None if guess is None else np.asarray(guess, dtype=float)[None, :]
        return self.forward_many(readings[None, :], g)[0]

    def tcp(self, readings: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
        """TCP positions (N, 3) of readings (N, n) (vectorized :meth:`forward`)."""
        return self.forward_many(readings, guess)[:, :3]

    def _centre(self) -> np.ndarray:
        axes = TASK_AXES[: 3 if self.dof == 3 else 5]
        return np.array([0.5 * sum(self.workspace[a]) for a in axes])

    def random_targets(self, n: int, rng: np.random.Generator, margin: float = 0.05) -> np.ndarray:
        """n uniform targets (n, 3) or (n, 5) in the workspace box shrunk by ``margin`` of each
        axis's range on both sides."""
        axes = TASK_AXES[: 3 if self.dof == 3 else 5]
        columns = []
        for a in axes:
            lo, hi = self.workspace[a]
            inset = margin * (hi - lo)
            columns.append(rng.uniform(lo + inset, hi - inset, n))
        return np.column_stack(columns)


def measure(
    machine: AsBuiltMachine,
    n: int,
    rng: np.random.Generator,
    noise: float = 10e-6,
    quantum: float = 1e-6,
    margin: float = 0.05,
) -> Measurements:
    """n laser-tracker measurements: random targets in the workspace box shrunk by ``margin`` of
    each side's range (5-DOF: rX, rZ too), their true readings quantized to ``quantum`` (m), the
    true poses re-solved from the quantized readings (so truth and readings agree exactly), and
    the measured TCP = true TCP + N(0, noise²) per axis (m)."""
    targets = machine.random_targets(n, rng, margin)
    readings, pose = machine.inverse_many(targets)
    readings = np.round(readings / quantum) * quantum
    pose = machine.forward_many(readings, guess=pose)
    tcp = pose[:, :3].copy()
    measured = tcp + rng.normal(0.0, noise, tcp.shape)
    return Measurements(readings=readings, pose=pose, tcp=tcp, measured=measured)


def _actuated(link: str, dof: int) -> bool:
    """Whether the link's length is an actuator (links B, D of the 5-DOF machine)."""
    return dof == 5 and link in TELESCOPIC_LINKS


def _direction(yaw: float, pitch: float) -> np.ndarray:
    """Track direction (cos(pitch)·cos(yaw), cos(pitch)·sin(yaw), -sin(pitch))."""
    return np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch)])
