"""A picture of the machine exported to MuJoCo, rendered offscreen (headless, EGL):

    python examples/mujoco_picture.py -o build/machine.png [--machine gantry5] [--pose X Y Z [rX rZ]]

The same as ``gtau export picture``: the MJCF model of ``gtau_runtime.export`` at the pose
(default the workspace centre), from its camera ``overview``. MuJoCo needs an offscreen OpenGL
context: ``MUJOCO_GL=egl`` (the default set here) or ``osmesa``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is first imported

import numpy as np  # noqa: E402

import gtau_runtime as gt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "build" / "machine.png", help="PNG file")
    parser.add_argument("--machine", choices=("gantry3", "gantry5"), default="gantry5")
    parser.add_argument("--geometry", default=None, help="geometry file (default geometry/gantry_tau.toml)")
    parser.add_argument("--pose", type=float, nargs="+", default=None, help="X Y Z [rX rZ] in m, rad")
    parser.add_argument("--width", type=int, default=960)
    parser.add_argument("--height", type=int, default=720)
    args = parser.parse_args(argv)

    from gtau_runtime import export

    machine = (gt.Gantry3 if args.machine == "gantry3" else gt.Gantry5)(args.geometry)
    pose = None if args.pose is None else np.array(args.pose, dtype=float)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    path = export.picture(machine, args.output, pose, width=args.width, height=args.height)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
