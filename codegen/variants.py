"""The Gantry-Tau variants as data: what tells the 3-DOF machine from the 5-DOF one.

Every stage reads a ``MachineVariant`` instead of branching on a flag or on the number of
degrees of freedom: the task coordinates (the platform angles among them are inputs), the
links whose lengths are actuated (telescopic legs, after the three carriages) and the links
whose loop-closure constraints the forward kinematics' Newton step solves.
"""

from __future__ import annotations

from dataclasses import dataclass

POSITION = ("X", "Y", "Z")
"""The TCP position, the first three task coordinates of every variant (m)."""


@dataclass(frozen=True)
class MachineVariant:
    """One machine of the family (see ``GANTRY3``, ``GANTRY5``)."""

    name: str
    """Names the generated files and the runtime class: ``gantry3`` -> ``Gantry3``."""
    title: str
    coordinates: tuple[str, ...]
    """Task coordinates in order: X, Y, Z (m), then the platform angles that are inputs (rad)."""
    telescopic: tuple[str, ...]
    """Links whose lengths are actuated, in actuator order after the carriages q1..q3 (q4 is
    the first's length); every other link keeps its geometry length."""
    newton_links: tuple[str, ...]
    """Links whose loop-closure constraints the forward kinematics' Newton step solves (the
    others are then satisfied by construction)."""

    def __post_init__(self) -> None:
        if self.coordinates[:3] != POSITION:
            raise ValueError(f"{self.name}: the task coordinates must begin with X, Y, Z")
        if len(self.coordinates) != 3 + len(self.telescopic):
            raise ValueError(f"{self.name}: one actuator per task coordinate (3 carriages + telescopic links)")

    @property
    def dof(self) -> int:
        """Degrees of freedom: task coordinates, and actuators (one each)."""
        return len(self.coordinates)

    @property
    def platform_angles(self) -> tuple[str, ...]:
        """The platform angles among the inputs (rX, rZ); empty where they are held at zero."""
        return self.coordinates[3:]

    @property
    def actuators(self) -> tuple[str, ...]:
        return tuple(f"q{i + 1}" for i in range(self.dof))

    def length_actuator(self, link: str) -> int | None:
        """Index of the actuator that sets ``link``'s length, or None for a link of fixed length."""
        return 3 + self.telescopic.index(link) if link in self.telescopic else None


GANTRY3 = MachineVariant(
    name="gantry3",
    title="3-DOF Gantry-Tau",
    coordinates=POSITION,
    telescopic=(),
    newton_links=("A", "C", "E", "F"),
)
"""x = (X, Y, Z), q = (q1, q2, q3); B and D locked at their lengths, rX = rZ = 0."""
GANTRY5 = MachineVariant(
    name="gantry5",
    title="5-DOF Gantry-Tau",
    coordinates=(*POSITION, "rX", "rZ"),
    telescopic=("B", "D"),
    newton_links=("A", "B", "C", "D", "E", "F"),
)
"""x = (X, Y, Z, rX, rZ), q = (q1, q2, q3, q4 = |B|, q5 = |D|)."""
VARIANTS = {variant.name: variant for variant in (GANTRY3, GANTRY5)}
