"""`make sim-demo`: computed-torque control of the simulated 3-DOF Gantry-Tau tracking the
thesis's multisine (eq. 6.18), with a controller model whose parameters are off by ±10 %.

Two controllers, the same task-space gains (natural frequency ``--bandwidth`` Hz, critically
damped), both with the model's gravity compensation:

* without feed-forward: ``Γ = J^-T·M̂(x0)·(Kp·e + Kd·ė) + ĝ_q(x)`` (PD scaled by the model's
  inertia at the workspace centre);
* computed torque: ``Γ = ID_model(x, ẋ, ẍ_d + Kp·e + Kd·ė)``, the model's inverse dynamics
  with the reference acceleration fed forward.

The machine itself runs the true parameters (the nominal ones) in the simulator (RK4 at the
control rate, forces held over each step). Prints the tracking errors and writes a plot of
them (default build/sim/tracking_error.png).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import gtau_runtime as gt
from gtau_runtime.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def perturbed(machine, error: float, seed: int) -> np.ndarray:
    """The nominal parameters, each off by ±``error`` (random sign), and the platform's centre of
    mass moved by 1 cm: the controller's model."""
    rng = np.random.default_rng(seed)
    theta = machine.parameter_vector() * (1.0 + error * rng.choice([-1.0, 1.0], len(machine.params)))
    names = list(machine.params)
    theta[names.index("mpcx")] = 0.01 * theta[names.index("mp")]
    return theta


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="seconds (default 5)")
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate in Hz (default 1000)")
    parser.add_argument("--bandwidth", type=float, default=5.0, help="closed-loop natural frequency in Hz")
    parser.add_argument("--error", type=float, default=0.10, help="relative error of the model's parameters")
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "sim" / "tracking_error.png")
    args = parser.parse_args(argv)

    machine = gt.Gantry3()
    box = machine.workspace
    centre = np.array([0.5 * (box[a][0] + box[a][1]) for a in "xyz"])
    amplitude = (0.20, 0.08, 0.08)  # m
    step = 1.0 / args.rate
    t = np.arange(0.0, args.duration + step / 2, step)
    reference = gt.multisine(t, tuple(centre), amplitude)
    model = perturbed(machine, args.error, seed=1)
    omega = 2 * np.pi * args.bandwidth
    kp, kd = omega**2, 2 * omega
    inertia_centre = machine.mass_matrix(centre, params=model)

    def desired(time_s: float):
        k = min(int(round(time_s / step)), t.size - 1)
        return reference.x[k], reference.xd[k], reference.xdd[k]

    def without_feed_forward(time_s, x, xd):
        xr, xdr, _ = desired(time_s)
        force = inertia_centre @ (kp * (xr - x) + kd * (xdr - xd))
        robot = machine.jacobians(x).robot  # dx/dq: Γ = (dx/dq)^T·F
        return robot.T @ force + machine.gravity(x, params=model, space="actuator")

    def computed_torque(time_s, x, xd):
        xr, xdr, xddr = desired(time_s)
        return machine.inverse_dynamics(x, xd, xddr + kp * (xr - x) + kd * (xdr - xd), params=model)

    runs = {}
    for name, controller in (("without feed-forward", without_feed_forward), ("computed torque", computed_torque)):
        start = time.perf_counter()
        runs[name] = simulate(machine, controller, reference.x[0], reference.xd[0], args.duration, step)
        elapsed = time.perf_counter() - start
        error = np.linalg.norm(runs[name].x - reference.x[: runs[name].t.size], axis=1)
        print(
            f"{name:<22s} tracking error: rms {1e3 * np.sqrt(np.mean(error**2)):7.3f} mm, "
            f"max {1e3 * error.max():7.3f} mm   ({runs[name].t.size - 1} RK4 steps in {elapsed:.2f} s)"
        )
    print(
        f"model parameters off by ±{100 * args.error:.0f} %, gains: {args.bandwidth:g} Hz critically damped, "
        f"control at {args.rate:g} Hz, multisine (eq. 6.18) amplitudes {amplitude} m "
        f"around {centre.round(3).tolist()} m"
    )

    from matplotlib.figure import Figure

    figure = Figure(figsize=(8, 4.5), layout="constrained")
    ax = figure.add_subplot()
    for name, run in runs.items():
        error = np.linalg.norm(run.x - reference.x[: run.t.size], axis=1)
        ax.semilogy(run.t, 1e3 * np.maximum(error, 1e-9), label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|x - x_d| [mm]")
    ax.set_title(f"3-DOF Gantry-Tau, model off by ±{100 * args.error:.0f} %")
    ax.legend()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    from gtau_runtime import plots

    print(f"wrote {plots.save(figure, args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
