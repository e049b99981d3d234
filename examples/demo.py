"""`make demo`: inverse kinematics and inverse dynamics of the 3-DOF Gantry-Tau along the
thesis's multisine trajectory (eq. 6.18) around the workspace centre.

Prints a summary and writes a PNG plot of the actuator forces (default
build/demo/actuator_forces.png).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import gtau_runtime as gt

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="seconds of trajectory (default 10)")
    parser.add_argument("--rate", type=float, default=1000.0, help="samples per second (default 1000)")
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "demo" / "actuator_forces.png")
    args = parser.parse_args(argv)

    machine = gt.Gantry3()
    box = machine.workspace
    centre = tuple(0.5 * (box[a][0] + box[a][1]) for a in "xyz")
    amplitude = (0.20, 0.08, 0.08)  # m; the thesis's 10 mm excite the dynamics too little
    t = np.arange(0.0, args.duration, 1.0 / args.rate)
    trajectory = gt.multisine(t, centre, amplitude)

    machine.inverse_dynamics(trajectory.x[:1], trajectory.xd[:1], trajectory.xdd[:1])  # load the kernels
    machine.inverse_kinematics(trajectory.x[:1])
    start = time.perf_counter()
    ik = machine.inverse_kinematics(trajectory.x, full=True)
    tau = machine.inverse_dynamics(trajectory.x, trajectory.xd, trajectory.xdd)
    elapsed = time.perf_counter() - start

    print(f"gtau demo: {machine!r}, geometry {machine.geometry_name!r}")
    print(f"multisine (eq. 6.18) around TCP {centre} m, amplitudes {amplitude} m, {t.size} samples at {args.rate:g} Hz")
    print(f"inverse kinematics + inverse dynamics: {elapsed * 1e3:.1f} ms ({elapsed / t.size * 1e9:.0f} ns per sample)")
    speed = np.linalg.norm(trajectory.xd, axis=1).max()
    accel = np.linalg.norm(trajectory.xdd, axis=1).max()
    print(f"peak TCP speed {speed:.2f} m/s, peak TCP acceleration {accel:.2f} m/s^2")
    print(f"platform rotation rY in [{np.degrees(ik.rY.min()):.1f}, {np.degrees(ik.rY.max()):.1f}] deg")
    print(
        f"{'actuator':<10s}{'q min (m)':>11s}{'q max (m)':>11s}{'F min (N)':>11s}{'F max (N)':>11s}{'F rms (N)':>11s}"
    )
    for i, name in enumerate(machine.actuators):
        q, f = ik.q[:, i], tau[:, i]
        rms = np.sqrt(np.mean(f**2))
        print(f"{name:<10s}{q.min():>11.3f}{q.max():>11.3f}{f.min():>11.1f}{f.max():>11.1f}{rms:>11.1f}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 7), constrained_layout=True)
    for i, ax in enumerate(axes):
        ax.plot(t, tau[:, i], lw=1.0, label=f"Γ{i + 1}")
        ax.set_ylabel(f"actuator {i + 1} (N)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"3-DOF Gantry-Tau actuator forces along the multisine (6.18), {machine.geometry_name}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"plot: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
