"""Whole-machine dynamics in standard form (stage ``standard_form``).

The task coordinates x are generalized coordinates of the whole machine (every body's pose
follows from them), so with ``J = dq/dx`` the Lagrange equations read

    J^T·Gamma = F(x, xd, xdd) = M(x)·xdd + C(x, xd)·xd + g(x)

where ``F`` is the generalized force the inverse dynamics assembles (eq. 6.1, before the
actuator solve). Each term is taken from ``F`` on the graph, exactly:

* ``M = dF/dxdd`` (``F`` is affine in the accelerations), symmetric positive definite;
* ``g = F(x, 0, 0)``, the generalized force at rest (``Graph.specialize``);
* the velocity force ``c = F(x, xd, 0) - g = sum_ij c_ijk·xd_i·xd_j``, quadratic in xd with
  the Christoffel symbols ``c_ijk = ½(dM_kj/dx_i + dM_ki/dx_j - dM_ij/dx_k)`` of M;
* ``C`` from those symbols, ``C_kj = sum_i c_ijk·xd_i``: as ``c_ijk`` is symmetric in (i, j),
  ``dc_k/dxd_j = 2·C_kj``, so ``C = ½·dc/dxd`` (first derivatives of the velocity terms only:
  no second derivatives of the kinematics). ``Mdot - 2C`` is then skew-symmetric, which the
  tests check against a finite-difference ``Mdot``.

The actuator space (``R = dx/dq``, ``xd = R·qd``): ``M_q = R^T·M·R``, ``C_q = R^T·(M·Rdot + C·R)``,
``g_q = R^T·g``, so that ``Gamma = M_q·qdd + C_q·qd + g_q`` and ``Mdot_q - 2C_q`` is skew.
Forward dynamics solves ``M·xdd = J^T·Gamma - c - g`` by an unrolled LU factorization of M.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen.graph import Tangent
from codegen.linear_solve import lu_factor, lu_solve
from codegen.model import MachineModel


@dataclass
class StandardForm:
    """``M`` (n x n), ``C`` (n x n), ``c = C·xd`` and ``g`` (n) as graph expressions (SI units:
    kg, kg·m, kg·m^2 entries; N and N·m forces)."""

    mass: sp.Matrix
    coriolis: sp.Matrix
    velocity_force: sp.Matrix
    gravity: sp.Matrix


def _symmetric(g, name: str, entries) -> sp.Matrix:
    """An n x n symmetric matrix of nodes from its upper triangle ``entries[i][j]`` (j >= i)."""
    n = len(entries)
    matrix = sp.zeros(n, n)
    for i in range(n):
        for j in range(i, n):
            matrix[i, j] = matrix[j, i] = g.define(f"{name}_{i}_{j}", entries[i][j])
    return matrix


def standard_form(model: MachineModel, force: sp.Matrix) -> StandardForm:
    """M, C, C·xd and g of the generalized force ``force`` (``F_x`` of the assembly)."""
    g = model.graph
    n = model.dof
    xd = list(model.xd)
    with g.stage("standard_form"):
        accelerations = [
            Tangent(f"ddot{name}", {a: sp.S.One}, f"_ddd{name}") for name, a in zip(model.coordinate_names, model.xdd)
        ]
        columns = [g.derivative_matrix(force, tangent) for tangent in accelerations]
        # M_ij = dF_i/dxdd_j; symmetric in exact arithmetic: take the upper triangle (dF_i/dxdd_j, j >= i)
        mass = _symmetric(g, "M", [[columns[j][i] for j in range(n)] for i in range(n)])
        gravity = sp.Matrix(g.specialize(list(force), [*model.xd, *model.xdd], "_rest"))
        gravity = sp.Matrix([g.define(f"gravity_{name}", gravity[i]) for i, name in enumerate(model.coordinate_names)])
        moving = sp.Matrix(g.specialize(list(force), list(model.xdd), "_coast"))
        velocity_force = sp.Matrix(
            [
                g.define(f"velocity_force_{name}", moving[i] - gravity[i])
                for i, name in enumerate(model.coordinate_names)
            ]
        )
        rates = [Tangent(f"dv{name}", {v: sp.S.One}, f"_dv{name}") for name, v in zip(model.coordinate_names, xd)]
        columns = [g.derivative_matrix(velocity_force, tangent) for tangent in rates]
        coriolis = sp.Matrix(n, n, lambda k, j: g.define(f"C_{k}_{j}", columns[j][k] / 2))
    return StandardForm(mass, coriolis, velocity_force, gravity)


def actuator_form(model: MachineModel, form: StandardForm, robot: sp.Matrix, inverse_robot: sp.Matrix) -> StandardForm:
    """``M_q``, ``C_q``, ``C_q·qd`` and ``g_q`` in the actuator coordinates (``robot = dx/dq``,
    ``inverse_robot = dq/dx``, ``qd = inverse_robot·xd``)."""
    g = model.graph
    n = model.dof
    with g.stage("actuator_form"):
        robot_rate = g.derivative_matrix(robot, model.time)
        mass = robot.T * form.mass * robot
        mass = _symmetric(g, "Mq", [[mass[i, j] for j in range(n)] for i in range(n)])
        coriolis = g.define_matrix("Cq", robot.T * (form.mass * robot_rate + form.coriolis * robot))
        gravity = g.define_matrix("gq", robot.T * form.gravity)
        qd = g.define_matrix("qd_of_xd", inverse_robot * sp.Matrix(model.xd))
        velocity_force = g.define_matrix("cq", robot.T * (form.velocity_force + form.mass * robot_rate * qd))
    return StandardForm(mass, coriolis, velocity_force, gravity)


def forward_dynamics(model: MachineModel, form: StandardForm, inverse_robot: sp.Matrix, tau: sp.Matrix) -> sp.Matrix:
    """``xdd`` with ``M·xdd = J^T·tau - c - g`` (``J = dq/dx``; stage ``forward_dynamics``)."""
    g = model.graph
    with g.stage("forward_dynamics"):
        rhs = inverse_robot.T * tau - form.velocity_force - form.gravity
        rhs = sp.Matrix([g.define(f"fd_rhs_{i}", rhs[i]) for i in range(model.dof)])
        factors = lu_factor(g, "M", form.mass, "mass matrix singular (a numerically degenerate pose)")
        return lu_solve(g, factors, rhs, "xdd")
