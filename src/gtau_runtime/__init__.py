"""gtau_runtime: fast inverse kinematics and dynamics of the Gantry-Tau from generated kernels.

import gtau_runtime as gt
m = gt.Gantry3()                        # kernels of geometry/gantry_tau.toml
q = m.inverse_kinematics(x)             # x (N, 3) TCP position in m -> q (N, 3) in m
tau = m.inverse_dynamics(x, xd, xdd)    # -> actuator forces (N, 3) in N
x = m.forward_kinematics(q)             # encoder readings q (N, 3) -> x (N, 3)
tau = m.inverse_dynamics_joint(q, qd, qdd)   # from actuator data directly
result = gt.calibrate(m, q, x_tracker)  # kinematic calibration: the as-built geometry
"""

from gtau_runtime._generated import packaged_geometry
from gtau_runtime.friction import Friction
from gtau_runtime.machine import (
    ForwardKinematics,
    Gantry3,
    Gantry5,
    GantryMachine,
    InverseKinematics,
    Jacobians,
    LinkGeometry,
)
from gtau_runtime.parameters import read_friction, read_params
from gtau_runtime.trajectories import Trajectory, multisine

__all__ = [
    "ForwardKinematics",
    "Friction",
    "Gantry3",
    "Gantry5",
    "GantryMachine",
    "InverseKinematics",
    "Jacobians",
    "LinkGeometry",
    "Trajectory",
    "calibrate",
    "calibration",
    "excitation",
    "identification",
    "identify",
    "multisine",
    "packaged_geometry",
    "read_friction",
    "read_params",
]
__version__ = "0.1.0"


def __getattr__(name: str):
    """``identification``, ``identify``, ``excitation``, ``calibration`` and ``calibrate`` load on first
    use (scipy, cvxpy: not needed for control)."""
    if name in ("calibration", "calibrate"):
        import importlib

        module = importlib.import_module("gtau_runtime.calibration")
        return module if name == "calibration" else module.calibrate
    if name in ("identification", "identify", "excitation"):
        import importlib

        module = importlib.import_module("gtau_runtime.identification")
        return module if name == "identification" else getattr(module, name)
    raise AttributeError(f"module 'gtau_runtime' has no attribute {name!r}")
