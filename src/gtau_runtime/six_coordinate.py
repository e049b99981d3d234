"""The as-built 3-DOF machine with inexact pairs: the 5-DOF kernels with links B and D locked.

When the pairs A/B and C/D of a geometry are not exact translated copies, the platform of the
3-DOF machine is not held to a pure rY rotation: its pose has six coordinates (X, Y, Z, rX, rY,
rZ), rX and rZ following from the translations as rY does. ``gtau generate`` then writes no 3-DOF
kernels of its own (``codegen/six_coordinate.py``); the 3-DOF machine is the 5-DOF machine of the
same geometry with its telescopic links locked at their lengths, q4 = |B|, q5 = |D| (readings
``locked_readings``), and ``gt.Gantry3`` of such a geometry is a ``SixCoordinateGantry3``:

- the platform angles p_r = (rX, rZ) of task coordinates x = (X, Y, Z) solve q4(x, p_r) = |B|,
  q5(x, p_r) = |D| (Newton on the 5-DOF inverse kinematics, from p_r = 0);
- along the motion, the 5-DOF pose p = (x, p_r) moves with ṗ = T·ẋ, T = dp/dx = [I; -A^-1·B]
  (A, B the rows q4, q5 of dq/dp in p_r and x), and p̈ follows from q̈4 = q̈5 = 0 (the 5-DOF
  ``joint_motion`` kernel, linear in q̈);
- the actuator forces are the 5-DOF machine's first three, Γ4 and Γ5 being the locked links'
  constraint forces; in task space M = Tᵀ·M5·T, C = Tᵀ·(M5·Ṫ + C5·T), g = Tᵀ·g5 (the induced
  metric and its Christoffel symbols); in actuator space q1..q3 are a coordinate slice of q1..q5,
  so M_q, C_q, g_q are the 5-DOF ones' leading 3×3 (3) blocks.

The named parameters are the 3-DOF machine's (the 5-DOF ``ma4``, ``ma5`` have no effect with the
actuators at rest); the barycentric ones are the 5-DOF machine's without those two (B and D keep
their tube and rod bodies). The calibration kernels take the geometry as an input and are the
packaged 3-DOF machine's. There are no single-sample kernels (``numba_kernels``, the C package):
call the 5-DOF kernels (``five``) with q4, q5 = ``locked_readings`` from compiled code.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gtau_runtime.friction import Friction
from gtau_runtime.machine import (
    ForwardKinematics,
    Gantry3,
    Gantry5,
    InverseKinematics,
    Jacobians,
    _as_samples,
    _choice,
    _flag,
)

ANGLE_TOLERANCE = 1e-13
"""rX, rZ are solved when |q4 - |B|| and |q5 - |D|| are below this (m)."""
NEWTON_ITERATIONS = 12
NOT_LOCKED = 201
"""Status of a pose whose rX, rZ Newton does not converge (no orientation holds B and D at their lengths)."""


class SixCoordinateGantry3(Gantry3):
    """``gt.Gantry3`` of an as-built geometry with inexact pairs (see the module docstring):
    x = (X, Y, Z) in m, q = (q1, q2, q3) in m; ``five`` is the 5-DOF machine whose kernels run."""

    _single = None  # no single-sample fast path: every call maps onto the 5-DOF batch kernels

    def __init__(self, geometry: str | Path | None = None, backend: str = "native", kernels: str | Path | None = None):
        folder, _ = self._locate(geometry, backend, kernels)
        five = Gantry5(geometry, backend, kernels=folder)
        self.five = five
        self.folder, self.geometry_file, self.manifest = five.folder, five.geometry_file, five.manifest
        # the search bounds and chunk of its forward kinematics are the 5-DOF machine's (X, Y, Z first)
        self.model = {**self.manifest["machines"][self.machine], "forward_kinematics": five.model["forward_kinematics"]}
        self.geometry_name, self.workspace = five.geometry_name, five.workspace
        self.coordinates = tuple(self.model["coordinates"])
        self.actuators = tuple(self.model["actuators"])
        self.links = tuple(self.model["links"])
        self._status = {
            **five._status,
            NOT_LOCKED: "no platform orientation (rX, rZ) holds links B and D at their lengths",
        }
        self._nominal = {p["name"]: p["nominal"] for p in self.model["parameters"]}
        self._named = [list(five._nominal).index(name) for name in self._nominal]
        self._bary = [k for k, name in enumerate(five._barycentric) if name not in ("ma4", "ma5")]
        self._barycentric = {name: five._barycentric[name] for name in np.array(list(five._barycentric))[self._bary]}
        self._from_named = five._from_named[np.ix_(self._bary, self._named)]
        self.backend_name = backend
        self._backend = five._backend
        lengths = np.array([self.model["locked"][link] for link in five.telescopic_links])
        self.locked_readings = lengths - five.encoder_offsets[3:]
        """The readings q4, q5 of the 5-DOF kernels at which links B and D are locked (m)."""

    @property
    def numba_kernels(self):
        raise ValueError(
            f"{self.geometry_file.name}: the as-built 3-DOF machine has no single-sample kernels of its own "
            "(its pairs are not exact); call m.five.numba_kernels with q4, q5 = m.locked_readings"
        )

    def _step_kernels(self):
        return self.numba_kernels  # raises: no single-sample kernels of its own

    def _execute(self, kernel: str, inputs: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        if kernel != "calibration_residuals":
            raise ValueError(f"{kernel}: the as-built 3-DOF machine runs the 5-DOF kernels (m.five)")
        return self._calibration_kernels._execute(kernel, inputs)

    @property
    def _calibration_kernels(self) -> Gantry3:
        """The packaged 3-DOF machine: its calibration kernel takes the geometry as an input."""
        if "_calibration_machine" not in self.__dict__:
            self.__dict__["_calibration_machine"] = Gantry3(backend=self.backend_name)
        return self.__dict__["_calibration_machine"]

    def _theta5(self, params) -> np.ndarray:
        theta = self.five.parameter_vector()
        theta[self._named] = self.parameter_vector(params)
        return theta

    # -- kinematics ---------------------------------------------------------------------------
    def _orientation(self, x: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
        """5-DOF poses (N, 5) of task coordinates x (N, 3), the 5-DOF inverse kinematics there
        and the status (N,): rX, rZ by Newton on the locked lengths, from zero."""
        n = x.shape[0]
        pose = np.hstack([x, np.zeros((n, 2))])
        status = np.zeros(n, dtype=np.int32)
        active = np.ones(n, dtype=bool)
        ik: dict[str, np.ndarray] = {}
        for _ in range(NEWTON_ITERATIONS):
            index = np.flatnonzero(active)
            out, failed = self.five._execute("ik", {"x": pose[index]})
            for name, value in out.items():
                ik.setdefault(name, np.full((n, *value.shape[1:]), np.nan))[index] = value
            status[index[failed != 0]] = failed[failed != 0]
            miss = out["q"][:, 3:] - self.locked_readings
            done = (failed == 0) & (np.abs(miss).max(axis=1) <= ANGLE_TOLERANCE)
            moving = (failed == 0) & ~done
            active[index[~moving]] = False
            if not moving.any():
                break
            jac, bad = self.five._execute("jacobians", {"x": pose[index[moving]]})
            block = jac["inverse_robot"][:, 3:, 3:]  # d(q4, q5)/d(rX, rZ)
            step = np.full((block.shape[0], 2), np.nan)
            with np.errstate(all="ignore"):
                regular = np.isfinite(block).all(axis=(1, 2)) & (np.abs(np.linalg.det(block)) > 0)
                step[regular] = -np.linalg.solve(block[regular], miss[moving][regular][..., None])[..., 0]
            pose[index[moving], 3:] += step
            stuck = (bad != 0) | ~np.isfinite(step).all(axis=1) | (np.abs(step).max(axis=1) > 0.5)
            status[index[moving][stuck]] = np.where(bad[stuck] != 0, bad[stuck], NOT_LOCKED)
            active[index[moving][stuck]] = False
        status[active] = NOT_LOCKED
        pose[status != 0] = np.nan
        return pose, ik, status

    def _poses(self, x: np.ndarray, blame: str = "x") -> tuple[np.ndarray, dict[str, np.ndarray]]:
        pose, ik, status = self._orientation(x)
        self._failure(blame, status, x)
        return pose, ik

    def _tilt(self, x, xd) -> tuple[np.ndarray, np.ndarray]:
        pose = self._poses(x[None])[0]
        tangent, _ = self._tangent(pose)
        return pose[0, 3:], tangent[0, 3:] @ xd

    def six_coordinate_pose(self, x) -> np.ndarray:
        """The platform pose (N, 6) (X, Y, Z, rX, rY, rZ) in m, rad at task coordinates x (N, 3),
        in the calibration's convention R = Rx(rX)·Rz(rZ)·Ry(rY)."""
        x, single = _as_samples("x", x, self.dof)
        pose, ik = self._poses(x)
        full = np.column_stack([pose[:, :3], pose[:, 3], ik["ry"][:, 0], pose[:, 4]])
        return full[0] if single else full

    def inverse_kinematics(self, x, full: bool = False, errors: str = "raise"):
        errors, full = _choice("errors", errors, ("raise", "mask")), _flag("full", full)
        x, single = _as_samples("x", x, self.dof)
        _, ik, status = self._orientation(x)
        if errors == "raise":
            self._failure("x", status, x)
        ok = status == 0
        q, ry, phi, theta = ik["q"][:, :3], ik["ry"][:, 0], ik["phi"], ik["theta"]
        for column in (q, ry, phi, theta):
            column[~ok] = np.nan
        if single:
            result = InverseKinematics(q[0], float(ry[0]), phi[0], theta[0])
        else:
            result = InverseKinematics(q, ry, phi, theta)
        answer = result if full else result.q
        return (answer, bool(ok[0]) if single else ok) if errors == "mask" else answer

    def _readings5(self, q: np.ndarray) -> np.ndarray:
        return np.hstack([q, np.broadcast_to(self.locked_readings, (q.shape[0], 2))])

    def forward_kinematics(self, q, full: bool = False, errors: str = "raise", warm_start: bool = True, guess=None):
        errors, full = _choice("errors", errors, ("raise", "mask")), _flag("full", full)
        q, single = _as_samples("q", q, self.dof)
        if guess is not None:
            guess, one = _as_samples("guess", guess, self.dof)
            if not one:
                raise ValueError(f"guess: expected one pose of shape ({self.dof},), got shape {guess.shape}")
            pose, _, status = self._orientation(guess)
            if status[0]:
                raise ValueError(f"guess: {guess[0].tolist()} is not a reachable pose")
            guess = pose[0]
        five: ForwardKinematics = self.five.forward_kinematics(self._readings5(q), True, errors, warm_start, guess)
        x = np.ascontiguousarray(np.asarray(five.x)[:, :3])
        ry, iterations, ok, ambiguous = (np.asarray(v) for v in (five.rY, five.iterations, five.ok, five.ambiguous))
        if single:
            result = ForwardKinematics(
                x[0], float(ry[0]), five.residual[0], int(iterations[0]), bool(ok[0]), bool(ambiguous[0])
            )
        else:
            result = ForwardKinematics(x, ry, five.residual, iterations, ok, ambiguous)
        if full:
            return result
        return (result.x, result.ok) if errors == "mask" else result.x

    def _tangent(self, pose: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """T = dp/dx (N, 5, 3) on the locked machine at 5-DOF poses (N, 5), with the 5-DOF Jacobians."""
        jac = self.five._run("jacobians", {"x": pose}, "x")
        inverse = jac["inverse_robot"]
        tangent = np.concatenate(
            [
                np.broadcast_to(np.eye(3), (pose.shape[0], 3, 3)),
                -np.linalg.solve(inverse[:, 3:, 3:], inverse[:, 3:, :3]),
            ],
            axis=1,
        )
        return tangent, jac

    def _acceleration(self, pose, jac, pose_rate, xdd) -> np.ndarray:
        """p̈ (N, 5) of the locked machine at the 5-DOF pose and rate with task accelerations xdd (N, 3):
        the 5-DOF ``joint_motion`` at q̈ = (a, 0, 0) with a chosen so that p̈[:3] = xdd."""
        qd = np.einsum("nij,nj->ni", jac["inverse_robot"], pose_rate)
        qd[:, 3:] = 0.0
        bias = self.five._run("joint_motion", {"x": pose, "qd": qd, "qdd": np.zeros_like(qd)}, "x")["xdd"]
        a = np.linalg.solve(jac["robot"][:, :3, :3], (xdd - bias[:, :3])[..., None])[..., 0]
        return np.einsum("nij,nj->ni", jac["robot"][:, :, :3], a) + bias

    def _complete(self, x, xd, xdd):
        """The 5-DOF motion (p, ṗ, p̈) of the task motion (N, 3) each, with T and the Jacobians."""
        pose, _ = self._poses(x)
        tangent, jac = self._tangent(pose)
        rate = np.einsum("nij,nj->ni", tangent, xd)
        return pose, rate, self._acceleration(pose, jac, rate, xdd), tangent, jac

    def _task_jacobian(self, tangent, jac) -> np.ndarray:
        """dq/dx (N, 3, 3) of the locked machine."""
        return jac["inverse_robot"][:, :3, :] @ tangent

    def jacobians(self, x) -> Jacobians:
        x, single = _as_samples("x", x, self.dof)
        pose, _ = self._poses(x)
        tangent, jac = self._tangent(pose)
        inverse = self._task_jacobian(tangent, jac)
        out = {
            "robot": np.linalg.inv(inverse),
            "inverse_robot": inverse,
            "platform_point": jac["platform_point"] @ tangent[:, None],
            "leg": jac["leg"],
            "inverse_leg": jac["inverse_leg"],
            "ry_gradient": np.einsum("nj,nji->ni", jac["ry_gradient"], tangent),
        }
        return Jacobians(**({k: v[0] for k, v in out.items()} if single else out))

    def condition_number(self, x) -> np.ndarray | float:
        x, single = _as_samples("x", x, self.dof)
        pose, _, status = self._orientation(x)
        cond = np.full(x.shape[0], np.nan)
        ok = np.flatnonzero(status == 0)
        if ok.size:
            tangent, jac = self._tangent(pose[ok])
            with np.errstate(all="ignore"):
                cond[ok] = np.linalg.cond(np.linalg.inv(self._task_jacobian(tangent, jac)))
        cond[~np.isfinite(cond)] = np.nan
        return float(cond[0]) if single else cond

    def task_motion(self, q, qd, qdd, warm_start: bool = True):
        q5, qd5, qdd5, single = self._locked_motion(q, qd, qdd)
        x = self.forward_kinematics(q5[:, :3], warm_start=_flag("warm_start", warm_start))
        pose, _ = self._poses(x, "q")
        out = self.five._run("joint_motion", {"x": pose, "qd": qd5, "qdd": qdd5}, "q")
        xd, xdd = out["xd"][:, :3], out["xdd"][:, :3]
        return (x[0], xd[0], xdd[0]) if single else (x, xd, xdd)

    # -- dynamics -----------------------------------------------------------------------------
    def inverse_dynamics(self, x, xd, xdd, params=None, parameterization: str = "named", friction=None) -> np.ndarray:
        if friction is not None:
            return self._plus_friction(self.inverse_dynamics(x, xd, xdd, params, parameterization), x, xd, friction)
        inputs, single = self._motion(x, xd, xdd)
        pose, rate, acceleration, _, _ = self._complete(inputs["x"], inputs["xd"], inputs["xdd"])
        if self._parameterization(parameterization) == "barycentric":
            theta = self.five.parameter_vector(None, "barycentric")
            theta[self._bary] = self.parameter_vector(params, "barycentric")
            tau = self.five.inverse_dynamics(pose, rate, acceleration, theta, "barycentric")[:, :3]
        else:
            tau = self.five.inverse_dynamics(pose, rate, acceleration, self._theta5(params))[:, :3]
        return tau[0] if single else tau

    def regressor(self, x, xd, xdd, parameterization: str = "named") -> np.ndarray:
        columns = self._named if self._parameterization(parameterization) == "named" else self._bary
        inputs, single = self._motion(x, xd, xdd)
        pose, rate, acceleration, _, _ = self._complete(inputs["x"], inputs["xd"], inputs["xdd"])
        phi = self.five.regressor(pose, rate, acceleration, parameterization)[:, :3, columns]
        return phi[0] if single else phi

    def _locked_motion(self, q, qd, qdd) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """The 5-DOF actuator motion (q, q̇, q̈) of the locked machine's (N, 3) each: q4, q5 at
        ``locked_readings``, at rest; and whether one sample."""
        inputs, single = self._joint_motion(q, qd, qdd)
        at_rest = np.array([1.0, 1.0, 1.0, 0.0, 0.0])
        rate, acceleration = (self._readings5(inputs[name]) * at_rest for name in ("qd", "qdd"))
        return self._readings5(inputs["q"]), rate, acceleration, single

    def inverse_dynamics_joint(self, q, qd, qdd, params=None, warm_start: bool = True, friction=None) -> np.ndarray:
        q5, qd5, qdd5, single = self._locked_motion(q, qd, qdd)
        tau = self.five.inverse_dynamics_joint(q5, qd5, qdd5, self._theta5(params), warm_start)[:, :3]
        if friction is not None:
            tau = tau + Friction.of(friction, self.dof).force(qd5[:, :3])
        return tau[0] if single else tau

    def regressor_joint(self, q, qd, qdd, warm_start: bool = True, parameterization: str = "named") -> np.ndarray:
        columns = self._named if self._parameterization(parameterization) == "named" else self._bary
        q5, qd5, qdd5, single = self._locked_motion(q, qd, qdd)
        phi = self.five.regressor_joint(q5, qd5, qdd5, warm_start, parameterization)[:, :3, columns]
        return phi[0] if single else phi

    def _terms(
        self, x, xd, params, space: str, with_coriolis: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, bool]:
        """(M, c = C·ẋ, g, C or None) of the locked machine at poses x, rates xd (zero when None)."""
        actuator = self._space(space)
        x, xd, single = self._state(x, xd)
        pose = self._poses(x)[0]
        tangent, jac = self._tangent(pose)
        rate = np.einsum("nij,nj->ni", tangent, xd)
        theta = self._theta5(params)
        kernel = "actuator_dynamics" if actuator else "dynamics_terms"
        coriolis_kernel = "actuator_coriolis_matrix" if actuator else "coriolis_matrix"
        terms = self.five._run(kernel, {"x": pose, "xd": rate, "theta": theta}, "x")
        coriolis = None
        if with_coriolis:
            coriolis = self.five._run(coriolis_kernel, {"x": pose, "xd": rate, "theta": theta}, "x")["coriolis"]
        if actuator:
            block = None if coriolis is None else coriolis[:, :3, :3]
            return terms["mass"][:, :3, :3], terms["velocity_force"][:, :3], terms["gravity"][:, :3], block, single
        mass5 = terms["mass"]
        transposed = np.swapaxes(tangent, 1, 2)
        zero = np.zeros_like(x)

        def curvature(v):  # p̈ at ẋ = v, ẍ = 0: the second derivative of p(x) along v
            return self._acceleration(pose, jac, np.einsum("nij,nj->ni", tangent, v), zero)

        mass = transposed @ mass5 @ tangent
        velocity_force = np.einsum(
            "nij,nj->ni", transposed, terms["velocity_force"] + np.einsum("nij,nj->ni", mass5, curvature(xd))
        )
        gravity = np.einsum("nij,nj->ni", transposed, terms["gravity"])
        if coriolis is None:
            return mass, velocity_force, gravity, None, single
        speed = np.linalg.norm(xd, axis=1)
        direction = xd / np.where(speed > 0, speed, 1.0)[:, None]
        # Ṫ e_j = |ẋ|·H(e_j, ẋ/|ẋ|), H the symmetric bilinear form of ``curvature``, by polarization
        along = curvature(direction)
        rate_of_tangent = (
            np.stack(
                [
                    0.5
                    * (curvature(np.eye(3)[j] + direction) - curvature(np.broadcast_to(np.eye(3)[j], x.shape)) - along)
                    for j in range(3)
                ],
                axis=2,
            )
            * speed[:, None, None]
        )
        coriolis3 = transposed @ (mass5 @ rate_of_tangent + coriolis @ tangent)
        return mass, velocity_force, gravity, coriolis3, single

    def _pick(self, values: np.ndarray, single: bool) -> np.ndarray:
        return values[0] if single else values

    def mass_matrix(self, x, params=None, space: str = "task") -> np.ndarray:
        mass, _, _, _, single = self._terms(x, None, params, space)
        return self._pick(mass, single)

    def coriolis_matrix(self, x, xd, params=None, space: str = "task") -> np.ndarray:
        *_, coriolis, single = self._terms(x, xd, params, space, with_coriolis=True)
        assert coriolis is not None
        return self._pick(coriolis, single)

    def gravity(self, x, params=None, space: str = "task") -> np.ndarray:
        _, _, gravity, _, single = self._terms(x, None, params, space)
        return self._pick(gravity, single)

    def dynamics_terms(self, x, xd, params=None, space: str = "task"):
        mass, velocity_force, gravity, _, single = self._terms(x, xd, params, space)
        return self._pick(mass, single), self._pick(velocity_force, single), self._pick(gravity, single)

    def forward_dynamics(self, x, xd, tau, params=None, friction=None) -> np.ndarray:
        if friction is not None:
            return self._against_friction(x, xd, tau, params, friction)
        arrays, single = self._samples_of(("x", "xd", "tau"), (x, xd, tau))
        mass, velocity_force, gravity, _, _ = self._terms(arrays["x"], arrays["xd"], params, "task")
        self._check_conditioning(mass)
        jacobian = self._task_jacobian(*self._tangent(self._poses(arrays["x"])[0]))
        force = np.einsum("nji,nj->ni", jacobian, arrays["tau"]) - velocity_force - gravity
        xdd = np.linalg.solve(mass, force[..., None])[..., 0]
        self._check_finite("x", {"xdd": xdd})
        return xdd[0] if single else xdd
