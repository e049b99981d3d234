"""Rates and accelerations of the legs' joint variables from the task-space motion.

Stages ``rates`` and ``accelerations``. A platform joint moves with ``pd = dp/dt`` and
``pdd`` (taken on the graph, so the rate of rY is exact). The leg's joint variables follow
from the exact inverse leg Jacobian: ``Qd = J'^-1·pd`` and, from ``pdd = J'·Qdd + dJ'/dt·Qd``,
``Qdd = J'^-1·(pdd - dJ'/dt·Qd)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen import leg as leg_model
from codegen.jacobians import leg_substitution
from codegen.kinematics import LegState
from codegen.model import MachineModel


@dataclass
class LegMotion:
    """Joint variables' rates and accelerations of one leg, ``(s, phi, theta)`` order."""

    rates: sp.Matrix
    accelerations: sp.Matrix


def leg_motion(model: MachineModel, leg: LegState, inverse_leg_jacobian: sp.Matrix) -> LegMotion:
    """``Qd`` and ``Qdd`` of a fixed-length leg."""
    g = model.graph
    name = leg.link.name
    kin = leg_model.leg_kinematics(False)
    with g.stage("rates"):
        pd = g.define_xyz(f"p_{name}", g.derivative_matrix(leg.platform_joint, model.time), suffix="_dot")
        qd = inverse_leg_jacobian * pd
        rates = sp.Matrix([g.define(f"{v.name}_dot_{name}", qd[i]) for i, v in enumerate(kin.coordinates.q)])
    with g.stage("accelerations"):
        pdd = g.derivative_matrix(pd, model.time)
        subs = leg_substitution(leg) | dict(zip(kin.coordinates.qd, rates))
        product = g.define_xyz(f"velocity_product_{name}", kin.velocity_product.xreplace(subs))
        qdd = inverse_leg_jacobian * (pdd - product)
        accelerations = sp.Matrix([g.define(f"{v.name}_ddot_{name}", qdd[i]) for i, v in enumerate(kin.coordinates.q)])
    return LegMotion(rates=rates, accelerations=accelerations)
