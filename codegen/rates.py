"""Rates and accelerations of the legs' joint variables from the task-space motion.

Stages ``rates`` and ``accelerations``. A platform joint moves rigidly with the platform:
``pd = v + w × r`` and ``pdd = a + alpha × r + w × (w × r)`` (``r = R·b``; ``w`` and ``alpha``
from the platform rotation, with the exact rates of rY). The leg's joint variables follow
from the exact inverse leg Jacobian: ``Qd = J'^-1·pd`` and, from ``pdd = J'·Qdd + dJ'/dt·Qd``,
``Qdd = J'^-1·(pdd - dJ'/dt·Qd)``. A telescopic leg has four variables for a 3-D point, but its
carriage moves with the stiff leg on the same carriage: its other three follow exactly from
``pd - s_dot·e_x`` (no pseudo-inverse).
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
    """Joint variables' rates and accelerations of one leg, ``(s, phi, theta[, ell])`` order."""

    rates: sp.Matrix
    accelerations: sp.Matrix


def leg_rates(
    model: MachineModel,
    leg: LegState,
    inverse_leg_jacobian: sp.Matrix,
    omega: sp.Matrix,
    carriage: sp.Matrix | None = None,
) -> tuple[sp.Matrix, sp.Matrix]:
    """(``Qd``, ``w × r``) of a leg whose platform joint moves rigidly with the platform
    (angular velocity ``omega``, world frame); a telescopic leg takes its carriage rate from
    ``carriage``, the rates of the stiff leg positioning the same carriage."""
    g = model.graph
    name = leg.link.name
    kin = leg_model.leg_kinematics(leg.telescopic)
    names = [v.name for v in kin.coordinates.q]
    with g.stage("rates"):
        turning = g.define_xyz(f"w_x_r_{name}", omega.cross(leg.offset))
        pd = g.define_xyz(f"p_{name}", sp.Matrix(model.xd[:3]) + turning, suffix="_dot")
        if leg.telescopic:
            if carriage is None:
                raise ValueError(f"telescopic leg {name} needs the rates of its carriage")
            relative = inverse_leg_jacobian * (pd - sp.Matrix([carriage[0], 0, 0]))
            solved = [g.define(f"{v}_dot_{name}", relative[i]) for i, v in enumerate(names[1:])]
            return sp.Matrix([carriage[0], *solved]), turning
        qd = inverse_leg_jacobian * pd
        return sp.Matrix([g.define(f"{v}_dot_{name}", qd[i]) for i, v in enumerate(names)]), turning


def leg_accelerations(
    model: MachineModel,
    leg: LegState,
    inverse_leg_jacobian: sp.Matrix,
    rates: sp.Matrix,
    turning: sp.Matrix,
    omega: sp.Matrix,
    alpha: sp.Matrix,
    carriage: LegMotion | None = None,
) -> LegMotion:
    """``Qdd`` of a leg (``pdd = a + alpha × r + w × (w × r)``), with its rates: the leg's motion."""
    g = model.graph
    name = leg.link.name
    kin = leg_model.leg_kinematics(leg.telescopic)
    names = [v.name for v in kin.coordinates.q]
    with g.stage("accelerations"):
        pdd = sp.Matrix(model.xdd[:3]) + alpha.cross(leg.offset) + omega.cross(turning)
        subs = leg_substitution(leg) | dict(zip(kin.coordinates.qd, rates))
        product = g.define_xyz(f"velocity_product_{name}", kin.velocity_product.xreplace(subs))
        if leg.telescopic:
            if carriage is None:
                raise ValueError(f"telescopic leg {name} needs the motion of its carriage")
            relative = inverse_leg_jacobian * (pdd - product - sp.Matrix([carriage.accelerations[0], 0, 0]))
            solved = [g.define(f"{v}_ddot_{name}", relative[i]) for i, v in enumerate(names[1:])]
            accelerations = sp.Matrix([carriage.accelerations[0], *solved])
        else:
            qdd = inverse_leg_jacobian * (pdd - product)
            accelerations = sp.Matrix([g.define(f"{v}_ddot_{name}", qdd[i]) for i, v in enumerate(names)])
    return LegMotion(rates=rates, accelerations=accelerations)
