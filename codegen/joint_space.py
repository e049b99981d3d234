"""Joint space: task rates and accelerations from actuator rates (stages ``joint_rates``,
``joint_accelerations``).

With J = dx/dq (the robot Jacobian) and J^-1 = dq/dx:

    xd = J·qd,        xdd = J·(qdd - (d/dt J^-1)·xd),

the second from differentiating ``qd = J^-1·xd``. ``d/dt J^-1`` is taken on the graph along the
tangent that moves x at the rate ``xd`` (itself a function of x and qd), so the kernel reads
(x, qd, qdd) only.
"""

from __future__ import annotations

import sympy as sp

from codegen.graph import Tangent
from codegen.model import MachineModel


def joint_motion(model: MachineModel, robot: sp.Matrix, inverse_robot: sp.Matrix):
    """(qd, qdd leaves, xd, xdd): the task motion for actuator rates qd (m/s) and accelerations
    qdd (m/s^2) at the pose x."""
    g = model.graph
    n = model.dof
    qd = g.leaf_vector([f"qd{i + 1}" for i in range(n)])
    qdd = g.leaf_vector([f"qdd{i + 1}" for i in range(n)])
    with g.stage("joint_rates"):
        xd = sp.Matrix(
            [g.define(f"{name}_rate", (robot[i, :] * qd)[0]) for i, name in enumerate(model.coordinate_names)]
        )
    along = Tangent("joint", dict(zip(model.x, xd)), "_jdot")
    with g.stage("joint_accelerations"):
        bias = g.derivative_matrix(inverse_robot, along) * xd
        bias = sp.Matrix([g.define(f"qdd_bias{i + 1}", b) for i, b in enumerate(bias)])
        xdd = sp.Matrix(
            [
                g.define(f"{name}_accel", (robot[i, :] * (qdd - bias))[0])
                for i, name in enumerate(model.coordinate_names)
            ]
        )
    return qd, qdd, xd, xdd
