"""Simulate the machine under a controller: fixed-step RK4 or an adaptive integrator.

    from gtau_runtime.simulate import simulate
    run = simulate(m, controller, x0, xd0, duration=2.0, step=1e-3)             # RK4, control rate
    run = simulate(m, controller, x0, xd0, 2.0, method="adaptive", rtol=1e-12)   # scipy solve_ivp
    run.t, run.x, run.xd, run.q, run.qd, run.tau

The state is the task pose x and its rate xd; the dynamics are the generated forward dynamics
``xdd = M(x)^-1·(J^T·tau - C(x, xd)·xd - g(x))`` with the machine's parameters (``params``).
``controller(t, x, xd) -> tau`` returns the actuator forces (n,) in N for the time t (s) and the
state (n,) each.

* ``method="rk4"``: classical Runge–Kutta with the fixed ``step`` (s) and the controller's
  forces held over each step (a digital controller at the rate 1/step: zero-order hold). The
  four stages of a step run in one compiled call (the native module's ``rk4_step``; on the
  Numba backend an njit stepper, the same step).
* ``method="adaptive"``: a ``scipy.integrate`` solver (``integrator``: ``DOP853`` by default, or
  RK23, RK45, Radau, BDF, LSODA) with ``rtol``, ``atol``, stepped as ``solve_ivp`` does; the
  controller is evaluated at every stage (a continuous-time controller); the result is sampled
  every ``step`` from the dense output.

``friction`` (``gtau_runtime.friction``: a mapping, a parameter file or a ``Friction``) adds the
actuators' friction F(q̇), the identification's model, to the plant: the forces that move it
are the controller's minus F at q̇ = J⁻¹·ẋ. With ``rk4`` it is evaluated at the start of each
step and held with the controller's forces (the friction a digital drive sees at its rate;
bounded where the smooth Coulomb sign is steeper than the step resolves); with ``adaptive`` at
every stage. ``Simulation.tau`` stays the controller's forces.

The simulation stops with a ``ValueError`` naming the time and pose when the motion leaves the
reachable workspace: a pose whose inverse kinematics has no solution in the machine's assembly
mode, or outside the search bounds of the geometry (``m.model["forward_kinematics"]``), or a
non-finite state. The pose named is one the simulation accepted: the new pose of an RK4 step
when it lies within the search bounds but is not reachable; otherwise (a new state outside the
bounds or not finite, a failing RK4 stage, a trial state of the adaptive integrator, which may
lie far away) the last accepted state before it, the reason naming the offending value: always
a finite state the simulation reached (the start when the adaptive integrator's first trial
states fail, e.g. its initial step size is NaN for rates or forces beyond the float range). The
adaptive integrator's own failures (a step size below the spacing of the floats, Radau's LU of a
non-finite Jacobian) are a ``ValueError`` naming the integrator and that last state. The
start (x0, xd0) is checked up front: finite and real, reachable, inside the search bounds.
Forces from the controller must be real: complex ones are refused (``ValueError`` naming the
controller), never cut to their real part.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Controller = Callable[[float, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Simulation:
    """Time series of a simulation: ``t`` (N,) s; ``x``, ``xd`` (N, n) task pose (m, rad) and
    rate (m/s, rad/s); ``q``, ``qd`` (N, n) actuator positions (m) and rates (m/s); ``tau`` (N, n)
    the controller's forces (N) at each sample (RK4: held until the next sample)."""

    t: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray


class LeftWorkspace(ValueError):
    """The motion left the reachable workspace (``t`` in s, ``x`` the pose)."""

    def __init__(self, t: float, x: np.ndarray, reason: str) -> None:
        super().__init__(
            f"simulate: left the reachable workspace at t = {t:.6g} s, x = {np.round(x, 6).tolist()}: {reason}"
        )
        self.t = t
        self.x = x
        self.reason = reason


_STEPPERS: dict = {}
_FLOAT64 = np.dtype(np.float64)


OUTSIDE = 1 << 20
"""Status of an RK4 step whose new state is not finite, or outside the search bounds."""
BAD_FORCES = OUTSIDE + 1
"""Status of an RK4 step whose held forces are not finite."""


def _rk4_stepper(kernel, reachable):
    """An njit RK4 step ``advance(x, xd, tau, k, theta, h, lower, upper)`` from sample k to k + 1
    of the (N, n) state arrays, around the generated single-sample ``forward_dynamics`` kernel;
    the new pose is checked by ``reachable`` (the ``actuator_positions`` kernel: IK, the legs' conditioning, its
    guards) and against the bounds. Returns 0, a stage's status, ``-status`` when only the new
    pose fails, ``OUTSIDE`` or ``BAD_FORCES``."""
    if kernel in _STEPPERS:
        return _STEPPERS[kernel]
    import numba

    weights = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0
    ahead = np.array([0.5, 0.5, 1.0])  # where the next stage evaluates, in steps
    outside, bad_forces = OUTSIDE, BAD_FORCES

    @numba.njit(nogil=True)
    def advance(x, xd, tau, k, theta, h, lower, upper):  # pragma: no cover - compiled
        n = x.shape[1]
        force = tau[k]
        for i in range(n):
            if not np.isfinite(force[i]):
                return bad_forces
        xs, vs = x[k].copy(), xd[k].copy()  # the stage's state; its rates k_x = vs, k_v = the acceleration
        acceleration = np.empty(n)
        x_new, xd_new = x[k + 1], xd[k + 1]
        x_new[:] = x[k]
        xd_new[:] = xd[k]
        for stage in range(4):
            status = kernel(xs, vs, force, theta, acceleration)
            if status != 0:
                return status
            for i in range(n):
                x_new[i] += h * weights[stage] * vs[i]
                xd_new[i] += h * weights[stage] * acceleration[i]
                if stage < 3:
                    xs[i] = x[k, i] + h * ahead[stage] * vs[i]
                    vs[i] = xd[k, i] + h * ahead[stage] * acceleration[i]
        for i in range(n):
            if not (np.isfinite(x_new[i]) and np.isfinite(xd_new[i]) and lower[i] <= x_new[i] <= upper[i]):
                return outside
        return -reachable(x_new, np.empty(n), np.empty(1), np.empty(6))

    _STEPPERS[kernel] = advance
    return advance


def _bounds(machine) -> tuple[np.ndarray, np.ndarray]:
    bounds = np.array(machine.model["forward_kinematics"]["search_bounds"][: machine.dof], dtype=float)
    return np.ascontiguousarray(bounds[:, 0]), np.ascontiguousarray(bounds[:, 1])


def _state_problem(machine, x: np.ndarray, xd: np.ndarray, lower, upper) -> str | None:
    """Why the state (x, xd) is not one to continue from (not finite, outside the search bounds), or None."""
    if not (np.isfinite(x).all() and np.isfinite(xd).all()):
        return "the state is not finite"
    outside = (x < lower) | (x > upper)
    if outside.any():
        i = int(np.argmax(outside))
        return f"{machine.coordinates[i]} = {x[i]:.6g} is outside the search bounds [{lower[i]}, {upper[i]}]"
    return None


def _check_state(machine, t: float, x: np.ndarray, xd: np.ndarray, lower, upper) -> None:
    problem = _state_problem(machine, x, xd, lower, upper)
    if problem is not None:
        raise LeftWorkspace(t, x, problem)


def _checked_forces(value, t: float, n: int) -> np.ndarray:
    """The controller's return value as n finite real forces (N), or a ValueError naming it."""
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):  # e.g. ragged
        array = None
    if array is not None and np.iscomplexobj(array):
        raise ValueError(
            f"controller: at t = {t:.6g} s returned complex forces {value!r}, expected {n} finite real forces (N)"
        )
    try:
        tau = array.astype(np.float64) if array is not None else None
    except (TypeError, ValueError):  # not numbers
        tau = None
    if tau is None or tau.shape != (n,) or not np.isfinite(tau).all():
        raise ValueError(f"controller: at t = {t:.6g} s returned {value!r}, expected {n} finite real forces (N)")
    return tau


def _state_vector(name: str, value, n: int) -> np.ndarray:
    """x0 or xd0 as n finite real numbers, or a ValueError naming it."""
    try:
        array = np.asarray(value)
        vector = None if np.iscomplexobj(array) else array.astype(np.float64)
    except (TypeError, ValueError):
        vector = None
    if vector is None or vector.shape != (n,) or not np.isfinite(vector).all():
        shown = vector.tolist() if vector is not None else value
        raise ValueError(f"{name}: expected {n} finite numbers, got {shown!r}")
    return vector


def _forces(controller: Controller, t: float, x: np.ndarray, xd: np.ndarray, n: int) -> np.ndarray:
    return _checked_forces(controller(t, x.copy(), xd.copy()), t, n)


def simulate(
    machine,
    controller: Controller,
    x0,
    xd0,
    duration: float,
    step: float = 1e-3,
    method: str = "rk4",
    params=None,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    integrator: str = "DOP853",
    friction=None,
) -> Simulation:
    """Integrate ``machine`` (``Gantry3``/``Gantry5``) from (x0, xd0) for ``duration`` s under
    ``controller`` (see the module docstring), with the actuators' ``friction`` if given;
    samples every ``step`` s."""
    n = machine.dof
    if friction is not None:
        from gtau_runtime.friction import Friction

        drag = Friction.of(friction, n)

        def actuator_rates(x: np.ndarray, xd: np.ndarray) -> np.ndarray:
            return machine.jacobians(x).inverse_robot @ xd

        def plant_forces(t: float, x: np.ndarray, xd: np.ndarray) -> np.ndarray:
            forces = _forces(controller, t, x, xd, n)
            return forces - drag.force(actuator_rates(x, xd))

        run = simulate(machine, plant_forces, x0, xd0, duration, step, method, params, rtol, atol, integrator)
        qd = np.einsum("nij,nj->ni", machine.jacobians(run.x).inverse_robot, run.xd)
        return Simulation(run.t, run.x, run.xd, run.q, run.qd, run.tau + drag.force(qd))
    x0 = _state_vector("x0", x0, n)
    xd0 = _state_vector("xd0", xd0, n)
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration: expected a positive number of seconds, got {duration}")
    if not (np.isfinite(step) and 0 < step <= duration):
        raise ValueError(f"step: expected 0 < step <= duration, got {step}")
    if method not in ("rk4", "adaptive"):
        raise ValueError(f"method: expected 'rk4' or 'adaptive', got {method!r}")
    solver = _solver(integrator) if method == "adaptive" else None
    theta = machine.parameter_vector(params)
    lower, upper = _bounds(machine)
    machine.inverse_kinematics(x0, errors="raise")  # the start must be reachable
    outside = (x0 < lower) | (x0 > upper)
    if outside.any():
        i = int(np.argmax(outside))
        raise ValueError(
            f"x0: {machine.coordinates[i]} = {x0[i]:.6g} is outside the search bounds [{lower[i]}, {upper[i]}] "
            f"of the geometry (reachable, but the simulation could not continue from it)"
        )
    steps = int(round(duration / step))
    t = np.arange(steps + 1) * step
    if method == "rk4":
        x, xd, tau = _run_rk4(machine, controller, x0, xd0, t, step, theta, lower, upper)
    else:
        x, xd, tau = _run_adaptive(machine, controller, x0, xd0, t, theta, lower, upper, rtol, atol, solver)
    q = machine.inverse_kinematics(x)
    qd = np.einsum("nij,nj->ni", machine.jacobians(x).inverse_robot, xd)
    return Simulation(t, x, xd, q, qd, tau)


def _run_rk4(machine, controller, x0, xd0, t, h, theta, lower, upper):
    n = machine.dof
    forward_dynamics, actuator_positions, native_step = machine._step_kernels()
    advance = native_step or _rk4_stepper(forward_dynamics, actuator_positions)
    x = np.empty((t.size, n))
    xd = np.empty_like(x)
    tau = np.empty_like(x)
    x[0], xd[0] = x0, xd0
    # the loop's Python overhead is most of a step's time: times and row views made once, and a
    # float64 vector of forces (the common case) taken without further checks (the stepper
    # refuses non-finite ones)
    times, x_rows, xd_rows, shape = list(t), list(x), list(xd), (n,)
    for k in range(t.size - 1):
        forces = controller(times[k], x_rows[k].copy(), xd_rows[k].copy())
        if type(forces) is np.ndarray and forces.dtype is _FLOAT64 and forces.shape == shape:
            tau[k] = forces
        else:
            if np.shape(forces) != shape or np.iscomplexobj(forces):
                _checked_forces(forces, t[k], n)  # raises, naming the controller
            try:
                tau[k] = forces
            except (TypeError, ValueError):
                _checked_forces(forces, t[k], n)  # not numbers: raises, naming the controller
                raise
        status = advance(x, xd, tau, k, theta, h, lower, upper)
        if status == 0:
            continue
        if status == BAD_FORCES:
            _checked_forces(tau[k], t[k], n)
        if status == OUTSIDE:  # named at the last accepted state: the new one may lie far away
            problem = _state_problem(machine, x[k + 1], xd[k + 1], lower, upper) or "outside the search bounds"
            raise LeftWorkspace(t[k], x[k], f"the step to t = {t[k + 1]:.6g} s leaves it: {problem}")
        if status > 0:
            raise LeftWorkspace(
                t[k], x[k], f"during the step to t = {t[k + 1]:.6g} s: {machine.status_message(status)}"
            )
        raise LeftWorkspace(t[k + 1], x[k + 1], machine.status_message(-status))
    tau[-1] = _forces(controller, t[-1], x[-1], xd[-1], n)
    return x, xd, tau


_SOLVERS = ("RK23", "RK45", "DOP853", "Radau", "BDF", "LSODA")


def _solver(integrator):
    """The ``scipy.integrate`` OdeSolver class of ``integrator`` (a name or the class itself)."""
    import scipy.integrate

    if isinstance(integrator, str) and integrator in _SOLVERS:
        return getattr(scipy.integrate, integrator)
    if isinstance(integrator, type) and issubclass(integrator, scipy.integrate.OdeSolver):
        return integrator
    raise ValueError(f"integrator: expected one of {', '.join(_SOLVERS)} (scipy.integrate), got {integrator!r}")


def _trial(err: LeftWorkspace) -> str:
    """Where the integrator's trial state that failed lay in time, for a message."""
    return f"a trial state at t = {err.t:.6g} s" if np.isfinite(err.t) else "a trial state at a non-finite time"


def _integrator_failure(err: Exception, name: str, where: str, t: float, x: np.ndarray) -> Exception:
    """The error to raise for ``err`` from inside the integrator: ours (``simulate: ...``, the
    controller's) as they are; scipy's own (e.g. Radau's LU of a non-finite Jacobian, when the
    rates or forces overflow) as a ValueError naming the integrator and the last state it reached."""
    if isinstance(err, ValueError) and str(err).startswith(("simulate: ", "controller: ")):
        return err
    reason = " ".join(str(err).split()) or type(err).__name__
    return ValueError(f"simulate: the {name} integrator {where} t = {t:.6g} s, x = {np.round(x, 6).tolist()}: {reason}")


def _run_adaptive(machine, controller, x0, xd0, t, theta, lower, upper, rtol, atol, solver_class):
    n = machine.dof
    kernel, reachable, _ = machine._step_kernels()

    def rhs(time, state):
        x, xd = state[:n], state[n:]
        _check_state(machine, time, x, xd, lower, upper)
        status = reachable(x.copy(), np.empty(n), np.empty(1), np.empty(6))
        xdd = np.empty(n)
        if status != 0:
            raise LeftWorkspace(time, x, machine.status_message(status))
        status = kernel(x.copy(), xd.copy(), _forces(controller, time, x, xd, n), theta, xdd)
        if status != 0:
            raise LeftWorkspace(time, x, machine.status_message(status))
        return np.concatenate([xd, xdd])

    # solve_ivp's loop (samples from each step's dense output), stepped here so that a failure
    # inside a step is reported at the last accepted state, not at a trial stage; the solver's
    # construction evaluates trial states too (its initial step size: NaN for huge rates or
    # forces), so a failure there is reported at the start
    y = np.empty((t.size, 2 * n))
    t_accepted, x_accepted = float(t[0]), x0.copy()
    name = getattr(solver_class, "__name__", "the")
    try:
        solver = solver_class(rhs, float(t[0]), np.concatenate([x0, xd0]), float(t[-1]), rtol=rtol, atol=atol)
    except LeftWorkspace as err:
        raise LeftWorkspace(t_accepted, x_accepted, f"during the first step ({_trial(err)}): {err.reason}") from None
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as err:
        raise _integrator_failure(err, name, "failed to start at", t_accepted, x_accepted) from None
    sampled = 0
    while solver.status == "running":
        try:
            message = solver.step()
            if solver.status == "failed":
                raise ValueError(
                    f"simulate: the integrator stopped after t = {t_accepted:.6g} s, x = "
                    f"{np.round(x_accepted, 6).tolist()}: {message}"
                )
            if not (np.isfinite(solver.t) and np.isfinite(solver.y).all()):  # not a state to accept
                raise LeftWorkspace(solver.t, solver.y[:n], "the state is not finite")
            t_accepted, x_accepted = float(solver.t), solver.y[:n].copy()
            end = int(np.searchsorted(t, solver.t, side="right"))
            if end > sampled:  # the interpolant's extra stages (DOP853) may fail too
                y[sampled:end] = solver.dense_output()(t[sampled:end]).T
                sampled = end
        except LeftWorkspace as err:
            raise LeftWorkspace(t_accepted, x_accepted, f"during the next step ({_trial(err)}): {err.reason}") from None
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as err:
            raise _integrator_failure(err, name, "failed after", t_accepted, x_accepted) from None
    x, xd = y[:, :n].copy(), y[:, n:].copy()
    tau = np.array([_forces(controller, ti, xi, vi, n) for ti, xi, vi in zip(t, x, xd)])
    return x, xd, tau
