"""The model a derivation fills in: kernel inputs, tangents, and the results of each stage.

The inputs are the task coordinates ``x`` (m, and rad for rotations) with their rates ``xd``
and accelerations ``xdd``, the named parameters ``theta`` (the 19 of ``[inertial]``, then the
actuator masses ma1..ma_n) and the barycentric parameters (``codegen.barycentric``).
Geometry enters as exact numbers, never as inputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from codegen import barycentric
from codegen.geometry import Geometry, actuator_parameters, machine_parameters
from codegen.graph import Graph, Tangent


@dataclass
class MachineModel:
    """Graph, inputs and tangents of one machine on one geometry; stages add their results."""

    geometry: Geometry
    coordinate_names: tuple[str, ...]
    telescopic: tuple[str, ...] = ()
    """Links whose lengths are actuated (``MachineVariant.telescopic``)."""
    graph: Graph = field(default_factory=Graph)
    results: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        g = self.graph
        names = self.coordinate_names
        self.x = g.leaf_vector(names)
        self.xd = g.leaf_vector([f"{n}_dot" for n in names])
        self.xdd = g.leaf_vector([f"{n}_ddot" for n in names])
        self.theta = {name: g.leaf(name) for name in machine_parameters(self.dof)}
        """The named parameters' leaves: the 19 of ``[inertial]``, then the actuator masses."""
        seeds = {**dict(zip(self.x, self.xd)), **dict(zip(self.xd, self.xdd))}
        self.time = Tangent("time", seeds, "_dot", undefined=frozenset(self.xdd))
        """d/dt along the motion: x -> xd -> xdd."""
        self.partials = [Tangent(f"d{n}", {xi: sp.S.One}, f"_d{n}") for n, xi in zip(names, self.x)]
        """d/dx_i for each task coordinate, the other coordinates held."""
        self.parameter_tangents = {
            name: Tangent(f"d{name}", {symbol: sp.S.One}, f"_d{name}") for name, symbol in self.theta.items()
        }
        """d/dtheta_p for each inertial parameter (regressor columns)."""
        self.barycentric = {name: g.leaf(name) for name in barycentric.parameter_names(self.telescopic)}
        self.barycentric_tangents = {
            name: Tangent(f"d{name}", {symbol: sp.S.One}, f"_d{name}") for name, symbol in self.barycentric.items()
        } | {name: self.parameter_tangents[name] for name in actuator_parameters(self.dof)}
        """d/dtheta_p for each barycentric parameter (barycentric regressor columns): the bodies'
        ten each, then the actuator masses (the same leaves as the named ones)."""

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The named parameters in kernel order (``theta``)."""
        return tuple(self.theta)

    @property
    def actuator_masses(self) -> list[sp.Symbol]:
        """Leaves of ma1..ma_n (kg), one per actuator."""
        return [self.theta[name] for name in actuator_parameters(self.dof)]

    @property
    def dof(self) -> int:
        return len(self.coordinate_names)

    @property
    def tcp(self) -> sp.Matrix:
        """TCP position (X, Y, Z) in m, world frame."""
        return sp.Matrix(self.x[:3])
