"""The machines' Python API: batch (or single-sample) calls with checked inputs.

Model and data are separate: a machine object holds the constant model (its geometry's
generated kernels, nominal parameters); every call allocates its own outputs.
"""

from __future__ import annotations

import math
import numbers
import os
import reprlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Literal, NamedTuple, overload

import numpy as np

from gtau_runtime import _checks, _generated
from gtau_runtime._backends import BACKENDS
from gtau_runtime.friction import Friction


class InverseKinematics(NamedTuple):
    """Full inverse kinematics: actuator positions, platform rotation and passive angles.

    ``q`` (N, n) in m; ``rY`` (N,) in rad; ``phi`` and ``theta`` (N, 6) in rad, links A..F, the
    angles of ``R_k = Rx(theta)·Ry(phi)``. Unbatched (no leading N) for a single sample.
    """

    q: np.ndarray
    rY: np.ndarray | float
    phi: np.ndarray
    theta: np.ndarray

    @property
    def passive(self) -> np.ndarray:
        """(N, 6, 2): (phi, theta) of links A..F."""
        return np.stack([self.phi, self.theta], axis=-1)


class ForwardKinematics(NamedTuple):
    """Full forward kinematics of actuator positions q (N, n).

    ``x`` (N, n) task coordinates in m, rad; ``rY`` (N,) in rad; ``residual`` (N, 6) the
    loop-closure residuals |p_k - a_k|^2 - L_k^2 of links A..F in m^2; ``iterations`` (N,) the
    Newton iterations spent; ``ok`` (N,) True where the pose was found (elsewhere x and rY are
    NaN; only with ``errors="mask"``); ``ambiguous`` (N,) True where a cold start found a second
    pose within the search bounds that also reproduces q (the direct kinematics has several
    solutions there: x is the one on the workspace centre's side of the singularities, the sign of
    det(dr/dz)). Unbatched for a single sample.
    """

    x: np.ndarray
    rY: np.ndarray | float
    residual: np.ndarray
    iterations: np.ndarray | int
    ok: np.ndarray | bool
    ambiguous: np.ndarray | bool


class LinkGeometry(NamedTuple):
    """One link of the geometry file: ``track`` (1..3), ``carriage`` (Y, Z) of its carriage joint
    in m (its X is the carriage position), ``platform`` (x, y, z) of its platform joint in the
    TCP frame in m, ``length`` in m (nominal, for telescopic links), ``body`` type, and on an
    as-built geometry ``carriage_offset``, the X of the carriage joint ahead of the true carriage
    position in m (the true position is the encoder reading plus ``Machine.encoder_offsets``)."""

    track: int
    carriage: tuple[float, float]
    platform: tuple[float, float, float]
    length: float
    body: str
    carriage_offset: float = 0.0


@dataclass(frozen=True)
class Jacobians:
    """Jacobians at a pose (unbatched for a single sample).

    robot: dx/dq (N, n, n); inverse_robot: dq/dx; platform_point: dp_k/dx (N, 6, 3, n) of links
    A..F; leg: J'_k = dp_k/d(s, phi, theta) (N, 6, 3, 3); inverse_leg: J'_k^-1; ry_gradient:
    drY/dx (N, n).
    """

    robot: np.ndarray
    inverse_robot: np.ndarray
    platform_point: np.ndarray
    leg: np.ndarray
    inverse_leg: np.ndarray
    ry_gradient: np.ndarray


MASS_MATRIX_CONDITION_LIMIT = 1e12
"""Forward dynamics refuses a mass matrix less well conditioned than this: its solve would keep
fewer than about four significant digits (the backends' rounding, amplified, would decide them)."""


def _describe(value) -> str:
    """A short description of an argument for an error message."""
    return f"{type(value).__name__} {reprlib.repr(value)}"


def _real_array(name: str, value, expected: str) -> np.ndarray:
    """``value`` as a numpy array of real numbers (any shape), or a ValueError naming ``name``:
    ragged or unconvertible input, a non-real dtype, or masked entries."""
    try:
        array = np.asarray(value)
    except (ValueError, TypeError, OverflowError) as error:
        raise ValueError(
            f"{name}: expected {expected}, got a ragged or non-numeric {_describe(value)} ({error})"
        ) from None
    if array.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {array.dtype}")
    if isinstance(value, np.ma.MaskedArray) and np.ma.is_masked(value):
        index = np.unravel_index(int(np.argmax(np.ma.getmaskarray(value))), array.shape)
        raise ValueError(f"{name}: entry {tuple(int(i) for i in index)} is masked (missing)")
    return array


def _as_samples(name: str, value, n: int, check: bool = True) -> tuple[np.ndarray, bool]:
    """``value`` as a C-contiguous, writeable (N, n) float64 array; True when it was a single
    sample. (A read-only array, e.g. from ``np.load(..., mmap_mode="r")``, is copied: Numba would
    compile every kernel again for its read-only type.) Non-finite entries raise, unless
    ``check`` is False: then the caller passes ``name`` to ``_run``'s ``unchecked``."""
    if (  # already the kernels' kind (the common batch): taken as it is, without numpy's conversions
        type(value) is np.ndarray
        and value.ndim == 2
        and value.dtype == np.float64
        and value.shape[1] == n
        and value.shape[0] > 0
        and value.flags.c_contiguous
        and value.flags.writeable
    ):
        if check:
            _require_finite(name, value)
        return value, False
    array = _real_array(name, value, f"shape ({n},) or (N, {n}) with N >= 1")
    shape = array.shape
    single = array.ndim == 1
    if single:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != n or array.shape[0] == 0:
        raise ValueError(f"{name}: expected shape ({n},) or (N, {n}) with N >= 1, got {shape}")
    with np.errstate(over="ignore", invalid="ignore"):  # long double beyond float64: inf, refused below
        array = np.require(array, dtype=np.float64, requirements=["C", "W"])
    if check:
        _require_finite(name, array)
    return array, single


def _require_finite(name: str, array: np.ndarray) -> None:
    """A ValueError naming the first sample of ``array`` (argument ``name``) with a non-finite entry."""
    i = _checks.first_nonfinite_row(array)
    if i >= 0:
        raise ValueError(f"{name}: sample {i} is not finite: {array[i].tolist()}")


def _given_shape(array: np.ndarray, single: bool) -> tuple[int, ...]:
    """The shape an argument had before ``_as_samples`` (a single sample has no leading N)."""
    return array.shape[1:] if single else array.shape


def _choice(name: str, value, options: Sequence[str]) -> str:
    """``value`` if it is one of the strings ``options``, else a ValueError naming ``name``."""
    if not isinstance(value, str) or value not in options:
        expected = " or ".join(repr(option) for option in options)
        raise ValueError(f"{name}: expected {expected}, got {reprlib.repr(value)}")
    return str(value)


def _flag(name: str, value) -> bool:
    """``value`` as a bool if it is True or False (also numpy's), else a ValueError naming ``name``.
    (An int would also make Numba compile the kernel anew for its type.)"""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected True or False, got {_describe(value)}")
    return bool(value)


def _real_number(name: str, value) -> float:
    """A finite real scalar (int, float, numpy real scalar or 0-d array, not bool) as a float."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {_describe(value)}")
    try:
        with np.errstate(over="ignore"):
            number = float(value)
    except OverflowError:  # an int or fraction beyond the float range
        number = math.inf
    if not math.isfinite(number):
        raise ValueError(f"{name} is not finite: {reprlib.repr(value)}")
    return number


class GantryMachine:
    """Common API of the generated machines; subclasses name the machine."""

    machine: str = ""

    def __init__(
        self, geometry: str | Path | None = None, backend: str = "native", kernels: str | Path | None = None
    ) -> None:
        """Load the kernels generated for ``geometry`` (a geometry file; default the packaged
        ``gantry_tau.toml``) and run them with ``backend``: ``"native"`` (the default: the C
        kernels compiled once per geometry into an extension module, ``gtau_runtime._native``;
        nothing compiles in the process), ``"numba"`` (the njit kernels, compiled on first use),
        ``"c"`` (the C library through ctypes) or ``"numpy"`` (array expressions, no compiler
        needed; its forward kinematics is plain Python, slow).
        ``kernels`` is the folder ``gtau generate --out`` wrote; without it the kernels are looked
        for beside the geometry file, then among the packaged ones (``gtau_runtime._generated``)."""
        folder, geometry_file = self._locate(geometry, backend, kernels)
        manifest = _generated.load_manifest(folder)
        self.folder = folder
        self.geometry_file = geometry_file.resolve() if geometry_file is not None else None
        self.manifest = manifest
        self.model = manifest["machines"][self.machine]
        self.geometry_name = manifest["geometry"]["name"]
        self.workspace = {k: tuple(v) for k, v in manifest["geometry"]["workspace"].items()}
        self.coordinates = tuple(self.model["coordinates"])
        self.actuators = tuple(self.model["actuators"])
        self.links = tuple(self.model["links"])
        self._status = {int(k): v for k, v in self.model["status"].items()}
        self._nominal = {p["name"]: p["nominal"] for p in self.model["parameters"]}
        self._barycentric = {p["name"]: p["nominal"] for p in self.model["barycentric"]["parameters"]}
        self._from_named = np.array(self.model["barycentric"]["from_named"], dtype=np.float64)
        for spec in self.model["kernels"].values():
            for arg in spec["inputs"]:
                if arg["name"] == "theta" and arg["entries"] != list(self._nominal):
                    raise ValueError(f"{folder}: manifest parameter order does not match the kernels' theta")
        self.backend_name = backend
        self._backend = BACKENDS[backend](folder, self.machine, self.model)

    @classmethod
    def _locate(cls, geometry: str | Path | None, backend: str, kernels: str | Path | None) -> tuple[Path, Path]:
        """(kernel folder, geometry file) of the constructor's arguments, checked by name."""
        if not isinstance(backend, str) or backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {reprlib.repr(backend)}")
        if geometry is not None and not isinstance(geometry, (str, os.PathLike)):
            raise ValueError(f"geometry: expected a path to a geometry file, got {_describe(geometry)}")
        if kernels is not None and not isinstance(kernels, (str, os.PathLike)):
            raise ValueError(f"kernels: expected a path to a kernel folder, got {_describe(kernels)}")
        return _generated.find_kernels(geometry, cls.machine, kernels)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(geometry={self.geometry_file.name!r}, backend={self.backend_name!r})"

    def __reduce__(self):
        """Pickled as (class, geometry, backend, kernels): a worker process loads the same kernels."""
        return (type(self), (str(self.geometry_file), self.backend_name, str(self.folder)))

    @property
    def link_geometry(self) -> dict[str, LinkGeometry]:
        """Links A..F of the geometry file (see ``LinkGeometry``)."""
        links = self.manifest["geometry"]["links"]
        return {
            name: LinkGeometry(
                int(v["track"]),
                tuple(v["carriage"]),
                tuple(v["platform"]),
                float(v["length"]),
                v["body"],
                float(v.get("carriage_offset", 0.0)),
            )
            for name, v in sorted(links.items())
        }

    @property
    def encoder_offsets(self) -> np.ndarray:
        """The encoder zeros of q1..qn (m; zero on a drawing): true carriage position (or
        telescopic length) = reading + offset. Every kernel takes and returns readings."""
        offsets = self.manifest["geometry"].get("encoder_offsets", [0.0] * 5)
        return np.array(offsets[: self.dof], dtype=float)

    def carriage_joints(self, q) -> dict[str, np.ndarray]:
        """World position (m) of each link's carriage joint for the actuator readings ``q`` (m):
        ``(q[track] + encoder offset + carriage_offset, Y, Z)``; on a drawing ``(q[track], Y, Z)``.
        One sample ``q`` (n,) gives a (3,) position per link, a batch (N, n) an (N, 3) array per
        link. Anything else (None, a scalar, another shape, an empty batch, non-real or
        non-finite entries) is a ValueError naming ``q`` (and the first bad sample)."""
        q, single = _as_samples("q", q, self.dof)
        true = q + self.encoder_offsets
        out = {}
        for name, link in self.link_geometry.items():
            joint = np.empty((q.shape[0], 3))
            joint[:, 0] = true[:, link.track - 1] + link.carriage_offset
            joint[:, 1:] = link.carriage
            out[name] = joint[0] if single else joint
        return out

    def _tilt(self, x: np.ndarray, xd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rX, rZ) (rad) of the platform at one state x (n,), xd (n,), and their rates (rad/s):
        task coordinates of the 5-DOF machine, zero on the 3-DOF one."""
        angles, rates = dict(zip(self.platform_angles, x[3:])), dict(zip(self.platform_angles, xd[3:]))
        return np.array([angles.get(a, 0.0) for a in ("rX", "rZ")]), np.array([rates.get(a, 0.0) for a in ("rX", "rZ")])

    # -- model ------------------------------------------------------------------------------
    @property
    def axes(self) -> tuple[str, ...]:
        """The task coordinates' names in lower case (``x, y, z[, rx, rz]``): the keys of
        ``workspace`` and of bounds and grids."""
        return tuple(c.lower() for c in self.coordinates)

    @property
    def platform_angles(self) -> tuple[str, ...]:
        """The platform angles among the task coordinates (``("rX", "rZ")`` on the 5-DOF
        machine, none on the 3-DOF one, where they are held at zero): the manifest's variant."""
        variant = self.model.get("variant")
        return tuple(variant["platform_angles"]) if variant else self.coordinates[3:]

    @property
    def telescopic_links(self) -> tuple[str, ...]:
        """Links whose lengths are actuated, in actuator order after q1..q3 (``("B", "D")`` on
        the 5-DOF machine: q4 = |B|, q5 = |D|); the others keep their geometry lengths."""
        variant = self.model.get("variant")
        return tuple(variant["telescopic"]) if variant else tuple("BD"[: self.dof - 3])

    @property
    def dof(self) -> int:
        """Degrees of freedom: 3 (X, Y, Z) or 5 (X, Y, Z, rX, rZ); also the number of actuators."""
        return len(self.coordinates)

    @property
    def params(self) -> dict[str, float]:
        """Inertial parameters, ordered as ``[inertial]`` and the regressor columns -> nominal value."""
        return dict(self._nominal)

    def _step_kernels(self):
        """(forward_dynamics, actuator_positions, rk4_step) that the simulator steps with: the
        native module's checked single-sample calls and its compiled RK4 step on the native
        backend; elsewhere the Numba module's single-sample kernels (its stepper compiled then)."""
        if self.backend_name == "native":
            backend = self._backend
            return backend.single("forward_dynamics"), backend.single("actuator_positions"), backend.module.rk4_step
        kernels = self.numba_kernels
        return kernels.forward_dynamics, kernels.actuator_positions, None

    @property
    def numba_kernels(self):
        """The generated Numba module: njit single-sample kernels to call from your own njit code."""
        return _generated.load_numba_module(self.folder, self.machine)

    @property
    def barycentric_params(self) -> dict[str, float]:
        """Barycentric parameters (ten per rigid body: ``{body}_m`` kg, ``{body}_mx, _my, _mz`` kg·m,
        ``{body}_Ixx, _Ixy, _Ixz, _Iyy, _Iyz, _Izz`` kg·m^2 about the body frame's origin, in the
        body frame; ``barycentric_bodies`` says where each frame is) -> the nominal value mapped
        from ``params`` (``barycentric_from_named``)."""
        return dict(self._barycentric)

    @property
    def barycentric_bodies(self) -> dict[str, str]:
        """Rigid body -> its frame (the platform's TCP frame, the links' carriage- or platform-joint frames)."""
        return {b["name"]: b["frame"] for b in self.model["barycentric"]["bodies"]}

    def barycentric_from_named(self, params: Mapping[str, float] | Sequence[float] | None = None) -> dict[str, float]:
        """The barycentric parameters of the named ones (nominal values overridden as in
        ``parameter_vector``). Exact for every rigid body; the named model's telescopic link of
        the 5-DOF machine (centre of mass at half its current length) is given to the tube, rigid
        at its geometry length."""
        values = self._from_named @ self.parameter_vector(params)
        return dict(zip(self._barycentric, values.tolist()))

    def parameter_vector(
        self,
        params: Mapping[str, float] | Sequence[float] | np.ndarray | None = None,
        parameterization: str = "named",
    ) -> np.ndarray:
        """θ in ``params`` (or ``barycentric_params``) order: nominal values overridden by a
        mapping, or a full vector."""
        nominal = self._parameter_set(parameterization)
        theta = np.array(list(nominal.values()), dtype=np.float64)
        if params is None:
            return theta
        if isinstance(params, (str, os.PathLike)):  # a parameter file (``result.write``)
            from gtau_runtime.parameters import read_params

            params = read_params(Path(params), "params")
        if isinstance(params, Mapping):
            index = {name: k for k, name in enumerate(nominal)}
            for key, value in params.items():
                if not isinstance(key, str) or key not in index:
                    known = ", ".join(list(nominal)[:12]) + (", ..." if len(nominal) > 12 else "")
                    kind = "barycentric parameter" if parameterization == "barycentric" else "parameter"
                    raise ValueError(f"params: unknown {kind} {reprlib.repr(key)} (known: {known})")
                theta[index[key]] = _real_number(f"params: {key}", value)
            return theta
        expected = f"a mapping or {theta.size} real numbers"
        try:
            vector = np.asarray(params)
        except (ValueError, TypeError, OverflowError) as error:
            raise ValueError(
                f"params: expected {expected}, got a ragged or non-numeric {_describe(params)} ({error})"
            ) from None
        if vector.dtype.kind not in "iuf" or vector.shape != theta.shape:
            raise ValueError(f"params: expected {expected}, got {vector.shape} {vector.dtype}")
        with np.errstate(over="ignore", invalid="ignore"):  # long double beyond float64: inf, refused below
            vector = vector.astype(np.float64)
        if not np.isfinite(vector).all():
            raise ValueError(f"params: entry {int(np.argmax(~np.isfinite(vector)))} is not finite")
        return vector

    def _parameterization(self, parameterization: str) -> str:
        return _choice("parameterization", parameterization, ("named", "barycentric"))

    def _parameter_set(self, parameterization: str) -> dict[str, float]:
        if _choice("parameterization", parameterization, ("named", "barycentric")) == "named":
            return self._nominal
        return self._barycentric

    # -- kernels ----------------------------------------------------------------------------
    @cached_property
    def _single(self):
        """The single-sample fast path of the native backend (``gtau_runtime._native.NativeSingle``,
        its checks in C) and of the Numba backend (``gtau_runtime._serial.SingleSample``, compiled),
        None on the others: for one sample of float64 C-contiguous writeable ndarrays
        with the nominal parameters, the inputs' finiteness, the generated single-sample kernel
        and its outputs' checks run compiled, in the calling thread; for anything else, or
        whatever it finds wrong, it returns None and the general path (a batch of one, on the
        serial loop, see ``_backends.PARALLEL_MIN_SAMPLES``) gives the result or the error."""
        if self.backend_name == "native":
            from gtau_runtime import _native

            return _native.NativeSingle(self._backend.module, self.dof, self.parameter_vector())
        if self.backend_name != "numba":
            return None
        from gtau_runtime import _serial

        return _serial.SingleSample(self._backend.module, self.dof, self.parameter_vector())

    def _execute(self, kernel: str, inputs: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Run a batch kernel: (outputs, status (N,))."""
        spec = self.model["kernels"][kernel]
        n = next(v.shape[0] for k, v in inputs.items() if k not in spec["batch_shared"])
        outputs = {o["name"]: np.empty((n, *o["shape"]), dtype=np.float64) for o in spec["outputs"]}
        status = np.zeros(n, dtype=np.int32)
        arrays = [inputs[a["name"]] for a in spec["inputs"]] + [outputs[o["name"]] for o in spec["outputs"]]
        self._backend.run(kernel, arrays, status)
        return outputs, status

    def _run(
        self, kernel: str, inputs: dict[str, np.ndarray], blame: str, unchecked: Sequence[str] = ()
    ) -> dict[str, np.ndarray]:
        """Run a batch kernel; raise for the first failed sample (blaming argument ``blame``) or
        non-finite result. ``unchecked`` names inputs whose finiteness ``_as_samples`` left to this
        call. Where the backend's kernel flags non-finite inputs and results in its statuses
        (``Backend.checks_finite``) and every status is 0, nothing is scanned; otherwise the
        scans run as before, in the same order, so the same sample and message are reported."""
        fused = kernel in self._backend.checks_finite
        if not fused:
            for name in unchecked:
                _require_finite(name, inputs[name])
        outputs, status = self._execute(kernel, inputs)
        if fused:
            if _checks.first_failure(status) < 0:
                return outputs
            for name in unchecked:
                _require_finite(name, inputs[name])
            status = np.where(status == self._backend.not_finite_result, 0, status)  # the scan below names it
        self._failure(blame, status)
        self._check_finite(blame, outputs)
        return outputs

    def _failure(self, blame: str, status: np.ndarray, values: np.ndarray | None = None) -> None:
        """Raise for the first sample with a nonzero status (its values quoted when given)."""
        i = _checks.first_failure(status)
        if i >= 0:
            failed = np.flatnonzero(status)
            code = int(status[i])
            reason = self._status.get(code, f"status {code}")
            if values is None:
                raise ValueError(f"{blame}: sample {i} cannot be handled: {reason}")
            more = f" ({failed.size} samples fail)" if failed.size > 1 else ""
            raise ValueError(f"{blame}: sample {i} = {values[i].tolist()} cannot be handled: {reason}{more}")

    @staticmethod
    def _check_finite(blame: str, outputs: dict[str, np.ndarray]) -> None:
        for name, value in outputs.items():
            i = _checks.first_nonfinite_row(value)
            if i >= 0:
                raise ValueError(f"{blame}: sample {i}: non-finite {name} (a numerically singular pose or overflow)")

    def _samples_of(
        self, names: tuple[str, str, str], values, check: bool = True
    ) -> tuple[dict[str, np.ndarray], bool]:
        """Three matching (N, n) arrays (a motion: x, xd, xdd or q, qd, qdd); ``check``: see ``_as_samples``."""
        arrays, singles = zip(*(_as_samples(name, value, self.dof, check) for name, value in zip(names, values)))
        if not (arrays[1].shape == arrays[0].shape == arrays[2].shape and len(set(singles)) == 1):
            raise ValueError(
                f"{names[1]}, {names[2]}: shapes {np.shape(values[1])} and {np.shape(values[2])} "
                f"must match {names[0]}'s {np.shape(values[0])}"
            )
        return dict(zip(names, arrays)), singles[0]

    def _motion(self, x, xd, xdd, check: bool = True) -> tuple[dict[str, np.ndarray], bool]:
        return self._samples_of(("x", "xd", "xdd"), (x, xd, xdd), check)

    def _joint_motion(self, q, qd, qdd) -> tuple[dict[str, np.ndarray], bool]:
        return self._samples_of(("q", "qd", "qdd"), (q, qd, qdd))

    def _solve(
        self,
        function: str,
        inputs: list[np.ndarray],
        outputs: dict[str, np.ndarray],
        warm_start: bool,
        guess: np.ndarray | None = None,
    ):
        """Run a forward-kinematics function, the first sample warm from ``guess`` (a pose) when
        given; returns (pose (N, m), status (N,))."""
        n = inputs[0].shape[0]
        pose = np.empty((n, len(self.model["forward_kinematics"]["pose"])), dtype=np.float64)
        if n:
            pose[0] = np.nan if guess is None else guess
        status = np.zeros(n, dtype=np.int32)
        self._backend.run_solver(function, [*inputs, pose, *outputs.values()], status, warm_start)
        return pose, status

    @overload
    def forward_kinematics(
        self, q, full: Literal[False] = False, errors: Literal["raise"] = "raise", warm_start: bool = True, guess=None
    ) -> np.ndarray: ...

    @overload
    def forward_kinematics(
        self, q, full: Literal[True], errors: str = "raise", warm_start: bool = True, guess=None
    ) -> ForwardKinematics: ...

    @overload
    def forward_kinematics(
        self, q, full: bool = False, errors: str = "raise", warm_start: bool = True, guess=None
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray | bool] | ForwardKinematics: ...

    def forward_kinematics(
        self, q, full: bool = False, errors: str = "raise", warm_start: bool = True, guess=None
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray | bool] | ForwardKinematics:
        """Task coordinates x (N, n) in m, rad of actuator positions q (N, n) in m.

        Damped Newton on the six loop-closure constraints (eq. 4.1) inside the kernel; every
        result is verified (all residuals < 1e-12 m^2, and the inverse kinematics of x gives
        back q: the machine's assembly mode).

        A cold start tries seeds over the search bounds until one converges, then looks for a
        second solution across the nearest singularity; where it finds one the sample is
        ``ambiguous`` (see ``ForwardKinematics``) and x is the pose on the workspace centre's
        side. With ``warm_start`` each sample starts from the previous one's pose (the first
        from ``guess`` when given, an (n,) pose) and stays on its side of the singularities, the
        branch a trajectory follows; a sample that cannot stays there starts cold.

        ``errors="raise"`` raises a ``ValueError`` naming the first sample without a pose;
        ``errors="mask"`` returns ``(x, ok)`` instead, x NaN where ``ok`` is False. ``full=True``
        returns a ``ForwardKinematics`` (rY, residuals, iterations, ``ok`` and ``ambiguous`` too).
        """
        if (
            guess is None
            and full is False
            and type(warm_start) is bool
            and type(errors) is str
            and errors == "raise"
            and self._single
        ):
            fast = getattr(self._single, "forward_kinematics", None)  # the native backend's: one compiled call
            x = fast(q) if fast is not None else None
            if x is not None:
                return x
        errors = _choice("errors", errors, ("raise", "mask"))
        full, warm_start = _flag("full", full), _flag("warm_start", warm_start)
        q, single = _as_samples("q", q, self.dof)
        n = q.shape[0]
        outputs = {
            o["name"]: np.empty((n, *o["shape"]), dtype=np.float64) for o in self.model["forward_kinematics"]["outputs"]
        }
        first = None if guess is None else self._guess(guess)
        pose, status = self._solve("forward_kinematics", [q], outputs, warm_start, first)
        if errors == "raise":
            self._failure("q", status, q)
        ok = status == 0
        x = np.ascontiguousarray(pose[:, : self.dof])
        ry = pose[:, -1].copy()
        iterations = outputs["iterations"][:, 0].astype(np.int64)
        ambiguous = outputs["ambiguous"][:, 0] != 0.0
        if single:
            result = ForwardKinematics(
                x[0], float(ry[0]), outputs["residual"][0], int(iterations[0]), bool(ok[0]), bool(ambiguous[0])
            )
        else:
            result = ForwardKinematics(x, ry, outputs["residual"], iterations, ok, ambiguous)
        if full:
            return result
        return (result.x, result.ok) if errors == "mask" else result.x

    def _guess(self, guess) -> np.ndarray:
        """The pose (n + 1,) a warm start begins from: the task coordinates ``guess`` (n,), with
        rY from their inverse kinematics."""
        guess, single = _as_samples("guess", guess, self.dof)
        if not single:
            raise ValueError(f"guess: expected one pose of shape ({self.dof},), got shape {guess.shape}")
        ik, ok = self.inverse_kinematics(guess, full=True, errors="mask")
        if not ok[0]:
            raise ValueError(f"guess: {guess[0].tolist()} is not a reachable pose")
        return np.append(guess[0], ik.rY[0])

    def task_motion(self, q, qd, qdd, warm_start: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, xd, xdd) of the actuator motion (q, qd, qdd), each (N, n) in SI units:
        forward kinematics, then ``xd = J·qd`` and ``xdd = J·qdd + Jd·qd``."""
        warm_start = _flag("warm_start", warm_start)
        inputs, single = self._joint_motion(q, qd, qdd)
        x = self.forward_kinematics(inputs["q"], warm_start=warm_start)
        out = self._run("joint_motion", {"x": x, "qd": inputs["qd"], "qdd": inputs["qdd"]}, "q")
        if single:
            return x[0], out["xd"][0], out["xdd"][0]
        return x, out["xd"], out["xdd"]

    def _joint_composite(self, composite: str, inputs: dict, extra: dict, warm_start: bool) -> np.ndarray:
        entry = self.model["forward_kinematics"]["composites"][composite]
        spec = self.model["kernels"][entry["kernel"]]
        n = inputs["q"].shape[0]
        outputs = {o["name"]: np.empty((n, *o["shape"]), dtype=np.float64) for o in spec["outputs"]}
        arrays = [inputs["q"], inputs["qd"], inputs["qdd"], *(extra[name] for name in entry["extra"])]
        _, status = self._solve(composite, arrays, outputs, _flag("warm_start", warm_start))
        self._failure("q", status, inputs["q"])
        self._check_finite("q", outputs)
        (value,) = outputs.values()
        return value

    def inverse_dynamics_joint(self, q, qd, qdd, params=None, warm_start: bool = True, friction=None) -> np.ndarray:
        """Actuator forces Γ (N, n) in N for the actuator motion (q, qd, qdd), each (N, n) in m,
        m/s, m/s^2 (as measured by the encoders): forward kinematics, ``joint_motion``, then the
        inverse dynamics, in one compiled call; plus ``friction`` (``gtau_runtime.friction``) at qd."""
        inputs, single = self._joint_motion(q, qd, qdd)
        tau = self._joint_composite(
            "inverse_dynamics_joint", inputs, {"theta": self.parameter_vector(params)}, warm_start
        )
        if friction is not None:
            tau = tau + Friction.of(friction, self.dof).force(inputs["qd"])
        return tau[0] if single else tau

    def _plus_friction(self, tau: np.ndarray, x, xd, friction) -> np.ndarray:
        """``tau`` (of the motion x, ẋ) plus the actuators' ``friction`` at q̇ = J⁻¹·ẋ."""
        model = Friction.of(friction, self.dof)
        states, rates, single = self._state(x, xd)
        qd = np.einsum("nij,nj->ni", self.jacobians(states).inverse_robot, rates)
        return tau + (model.force(qd)[0] if single else model.force(qd))

    def _against_friction(self, x, xd, tau, params, friction) -> np.ndarray:
        """``forward_dynamics`` under the forces ``tau`` less the actuators' ``friction``."""
        arrays, single = self._samples_of(("x", "xd", "tau"), (x, xd, tau))
        qd = np.einsum("nij,nj->ni", self.jacobians(arrays["x"]).inverse_robot, arrays["xd"])
        drag = Friction.of(friction, self.dof).force(qd)
        xdd = self.forward_dynamics(arrays["x"], arrays["xd"], arrays["tau"] - drag, params)
        return xdd[0] if single else xdd

    def regressor_joint(self, q, qd, qdd, warm_start: bool = True, parameterization: str = "named") -> np.ndarray:
        """Φ (N, n, P) with Γ = Φ @ θ for the actuator motion (q, qd, qdd); θ ordered as
        ``params`` or, with ``parameterization="barycentric"``, as ``barycentric_params``."""
        composite = (
            "regressor_joint" if self._parameterization(parameterization) == "named" else "regressor_barycentric_joint"
        )
        inputs, single = self._joint_motion(q, qd, qdd)
        phi = self._joint_composite(composite, inputs, {}, warm_start)
        return phi[0] if single else phi

    def inverse_kinematics(self, x, full: bool = False, errors: str = "raise"):
        """Actuator positions q (N, n) in m for task coordinates x (N, n); ``full=True`` also
        returns rY and the passive joint angles (``InverseKinematics``). Unreachable poses raise
        a ValueError naming the first one, or with ``errors="mask"`` give NaN rows and the
        result comes with ``ok`` (N,) bool: ``(q, ok)`` or ``(InverseKinematics, ok)``."""
        if type(errors) is str and errors == "raise" and type(full) is bool and self._single is not None:
            fast = self._single.inverse_kinematics(x)  # one float64 sample: the serial kernel, checks compiled
            if fast is not None:
                q, ry, phi, theta = fast
                return InverseKinematics(q, float(ry[0]), phi, theta) if full else q
        errors, full = _choice("errors", errors, ("raise", "mask")), _flag("full", full)
        x, single = _as_samples("x", x, self.dof)
        if errors == "raise":
            out = self._run("ik", {"x": x}, "x")
            ok = np.ones(x.shape[0], dtype=bool)
        else:
            out, ok = self._run_masked("ik", {"x": x})
        q, ry, phi, theta = out["q"], out["ry"][:, 0], out["phi"], out["theta"]
        found: np.ndarray | bool = ok
        if single:
            result = InverseKinematics(q[0], float(ry[0]), phi[0], theta[0])
            found = bool(ok[0])
        else:
            result = InverseKinematics(q, ry, phi, theta)
        value = result if full else result.q
        return (value, found) if errors == "mask" else value

    def _run_masked(self, kernel: str, inputs: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Run ``kernel``; failed or non-finite samples become NaN rows, ``ok`` marks the rest."""
        outputs, status = self._execute(kernel, inputs)
        ok = status == 0
        for value in outputs.values():
            ok &= np.isfinite(value.reshape(status.size, -1)).all(axis=1)
        for value in outputs.values():
            value[~ok] = np.nan
        return outputs, ok

    def jacobians(self, x) -> Jacobians:
        """Robot, platform-point and leg Jacobians at x (see ``Jacobians``)."""
        x, single = _as_samples("x", x, self.dof)
        out = self._run("jacobians", {"x": x}, "x")
        if single:
            out = {k: v[0] for k, v in out.items()}
        return Jacobians(**out)

    def condition_number(self, x) -> np.ndarray | float:
        """2-norm condition number of the robot Jacobian dx/dq (N,) at poses x (N, n); NaN where
        the pose is unreachable. (Mixed units on the 5-DOF machine: m and rad.)"""
        x, single = _as_samples("x", x, self.dof)
        out, ok = self._run_masked("jacobians", {"x": x})
        cond = np.full(x.shape[0], np.nan)
        if ok.any():
            with np.errstate(all="ignore"):
                cond[ok] = np.linalg.cond(out["robot"][ok])
            cond[~np.isfinite(cond)] = np.nan  # a numerically singular Jacobian: no pose to speak of
        return float(cond[0]) if single else cond

    def inverse_dynamics(self, x, xd, xdd, params=None, parameterization: str = "named", friction=None) -> np.ndarray:
        """Actuator forces Γ (N, n) in N for the motion (x, xd, xdd), each (N, n) in SI units;
        ``params`` overrides nominal inertial parameters by name (or gives all of them, or is a
        parameter file). With ``parameterization="barycentric"`` the parameters are
        ``barycentric_params`` and Γ is evaluated as Φ_b·θ_b by the barycentric regressor kernel.
        ``friction`` (``gtau_runtime.friction``: a mapping, a parameter file or a ``Friction``)
        adds the actuators' friction at q̇ = J⁻¹·ẋ: the feed-forward of an identified machine."""
        if friction is not None:
            return self._plus_friction(self.inverse_dynamics(x, xd, xdd, params, parameterization), x, xd, friction)
        if params is None and parameterization.__class__ is str and parameterization == "named" and self._single:
            tau = self._single.inverse_dynamics(x, xd, xdd)  # one float64 sample: see ``_single``
            if tau is not None:
                return tau
        if self._parameterization(parameterization) == "barycentric":
            theta = self.parameter_vector(params, parameterization)
            phi = self.regressor(x, xd, xdd, parameterization)
            with np.errstate(all="ignore"):  # overflow: refused below, as the named kernel's
                tau = phi @ theta
            self._check_finite("x", {"tau": tau.reshape(-1, self.dof)})
            return tau
        inputs, single = self._motion(x, xd, xdd, check=False)
        inputs["theta"] = self.parameter_vector(params)
        tau = self._run("inverse_dynamics", inputs, "x", unchecked=("x", "xd", "xdd"))["tau"]
        return tau[0] if single else tau

    def regressor(self, x, xd, xdd, parameterization: str = "named") -> np.ndarray:
        """Φ (N, n, P) with Γ = Φ @ θ, θ ordered as ``params`` or, with
        ``parameterization="barycentric"``, as ``barycentric_params`` (P = 10 per rigid body)."""
        kernel = "regressor" if self._parameterization(parameterization) == "named" else "regressor_barycentric"
        inputs, single = self._motion(x, xd, xdd, check=False)
        phi = self._run(kernel, inputs, "x", unchecked=("x", "xd", "xdd"))["phi"]
        return phi[0] if single else phi

    # -- standard form, forward dynamics ----------------------------------------------------
    def _state(self, x, xd, check: bool = True) -> tuple[np.ndarray, np.ndarray, bool]:
        """Poses x and rates xd (zero when None) as matching (N, n) arrays, and whether one
        sample; ``check``: see ``_as_samples``."""
        x, single = _as_samples("x", x, self.dof, check)
        if xd is None:
            return x, np.zeros_like(x), single
        xd, single_xd = _as_samples("xd", xd, self.dof, check)
        if xd.shape != x.shape or single_xd != single:
            given, expected = _given_shape(xd, single_xd), _given_shape(x, single)
            raise ValueError(f"xd: shape {given} must match x's {expected}")
        return x, xd, single

    def _dynamics(self, kernel: str, x, xd, params) -> dict[str, np.ndarray]:
        """Run a standard-form kernel at poses x and rates xd (zero when None: terms of x only)."""
        x, rates, single = self._state(x, xd, check=False)
        inputs = {"x": x, "xd": rates, "theta": self.parameter_vector(params)}
        used = {a["name"] for a in self.model["kernels"][kernel]["inputs"]}
        if xd is not None and "xd" not in used:  # rates given to a kernel of x alone: checked here
            _require_finite("xd", rates)
        unchecked = ("x", "xd") if "xd" in used else ("x",)
        out = self._run(kernel, {k: v for k, v in inputs.items() if k in used}, "x", unchecked)
        return {k: v[0] for k, v in out.items()} if single else out

    @staticmethod
    def _space(space: str) -> bool:
        return _choice("space", space, ("task", "actuator")) == "actuator"

    def mass_matrix(self, x, params=None, space: str = "task") -> np.ndarray:
        """Inertia matrix (N, n, n) at poses x (N, n): task space M(x) (kg, kg·m, kg·m^2), with
        J^T·Γ = M·ẍ + C·ẋ + g (J = dq/dx); ``space="actuator"``: M_q = J^-T·M·J^-1 (kg), with
        Γ = M_q·q̈ + C_q·q̇ + g_q. Symmetric positive definite."""
        if params is None and type(space) is str and space == "task" and self._single is not None:
            mass = self._single.mass_matrix(x)  # one float64 sample: see ``_single``
            if mass is not None:
                return mass
        if self._space(space):
            return self._dynamics("actuator_dynamics", x, None, params)["mass"]
        return self._dynamics("mass_matrix", x, None, params)["mass"]

    def coriolis_matrix(self, x, xd, params=None, space: str = "task") -> np.ndarray:
        """Coriolis matrix (N, n, n) from the Christoffel symbols of M at the motion (x, ẋ): C·ẋ
        in N, N·m and Ṁ − 2C skew-symmetric; ``space="actuator"``: C_q (C_q·q̇ in N, q̇ = J·ẋ)."""
        kernel = "actuator_coriolis_matrix" if self._space(space) else "coriolis_matrix"
        return self._dynamics(kernel, x, xd, params)["coriolis"]

    def gravity(self, x, params=None, space: str = "task") -> np.ndarray:
        """Gravity vector (N, n) at poses x: g(x) in N, N·m (task) or g_q in N (actuator), the
        forces that hold the machine at rest."""
        if self._space(space):
            return self._dynamics("actuator_dynamics", x, None, params)["gravity"]
        return self._dynamics("gravity", x, None, params)["g"]

    def dynamics_terms(self, x, xd, params=None, space: str = "task") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, c = C·ẋ, g) in one call: (N, n, n), (N, n), (N, n) (task, or actuator space)."""
        kernel = "actuator_dynamics" if self._space(space) else "dynamics_terms"
        out = self._dynamics(kernel, x, xd, params)
        return out["mass"], out["velocity_force"], out["gravity"]

    def forward_dynamics(self, x, xd, tau, params=None, friction=None) -> np.ndarray:
        """Task accelerations ẍ (N, n) in m/s^2, rad/s^2 of the state (x, ẋ) under actuator
        forces tau (N, n) in N: M·ẍ = J^T·(τ − F(q̇)) − C·ẋ − g, F the actuators' ``friction``
        (``gtau_runtime.friction``; none by default) at q̇ = J⁻¹·ẋ. A sample whose M is
        numerically singular (condition number above ``MASS_MATRIX_CONDITION_LIMIT``, e.g. of
        inconsistent ``params``) raises a ValueError: its ẍ would be rounding noise."""
        if friction is not None:
            return self._against_friction(x, xd, tau, params, friction)
        if params is None and self._single is not None:
            xdd = self._single.forward_dynamics(x, xd, tau)  # one float64 sample: see ``_single``
            if xdd is not None:
                return xdd
        arrays, single = self._samples_of(("x", "xd", "tau"), (x, xd, tau))
        inputs = {**arrays, "theta": self.parameter_vector(params)}
        mass = self._run("mass_matrix", {"x": inputs["x"], "theta": inputs["theta"]}, "x")["mass"]
        self._check_conditioning(mass)
        xdd = self._run("forward_dynamics", inputs, "x")["xdd"]
        return xdd[0] if single else xdd

    @staticmethod
    def _check_conditioning(mass: np.ndarray) -> None:
        """Raise for the first (symmetric) mass matrix whose condition number exceeds the limit."""

        def condition_of(matrices: np.ndarray) -> np.ndarray:
            eigenvalues = np.abs(np.linalg.eigvalsh(matrices))
            return eigenvalues.max(axis=-1) / eigenvalues.min(axis=-1)

        with np.errstate(all="ignore"):
            try:
                condition = condition_of(mass)
            except np.linalg.LinAlgError:  # no convergence: one by one, the failing ones refused
                condition = np.full(mass.shape[0], np.inf)
                for k, matrix in enumerate(mass):
                    try:
                        condition[k] = condition_of(matrix)
                    except np.linalg.LinAlgError:
                        pass
        bad = ~(condition <= MASS_MATRIX_CONDITION_LIMIT)  # NaN (inf / inf) too
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(
                f"x: sample {i} cannot be handled: mass matrix numerically singular (condition number "
                f"{condition[i]:.3g} above {MASS_MATRIX_CONDITION_LIMIT:.0e}; are params physically consistent?)"
            )

    def status_message(self, code: int) -> str:
        """What a kernel's nonzero status code means."""
        return self._status.get(int(code), f"status {code}")


class Gantry3(GantryMachine):
    """The 3-DOF Gantry-Tau: x = (X, Y, Z) in m, q = (q1, q2, q3) in m; telescopic links B and D
    locked at their lengths; rX = rZ = 0 and rY follows from the pose."""

    machine = "gantry3"

    def __new__(cls, geometry: str | Path | None = None, backend: str = "native", kernels: str | Path | None = None):
        """An as-built geometry whose pairs are not exact has no 3-DOF kernels of its own: its
        machine is a ``six_coordinate.SixCoordinateGantry3`` (the 5-DOF kernels, B and D locked)."""
        if cls is Gantry3:
            folder, _ = cls._locate(geometry, backend, kernels)
            if _generated.load_manifest(folder)["machines"][cls.machine].get("model") == "six_coordinate":
                from gtau_runtime.six_coordinate import SixCoordinateGantry3

                return super().__new__(SixCoordinateGantry3)
        return super().__new__(cls)


class Gantry5(GantryMachine):
    """The 5-DOF Gantry-Tau: x = (X, Y, Z, rX, rZ) in m and rad, q = (q1, q2, q3, q4 = |B|,
    q5 = |D|) in m; rY follows from the pose (a polynomial root); Γ4, Γ5 act along B and D."""

    machine = "gantry5"
