"""The as-built 3-DOF machine whose pairs are not exact: six pose coordinates, no kernels of its own.

The 3-DOF kernels hold the platform at rX = rZ = 0, which only exact translated pairs A/B and C/D
allow (``geometry.pair_violations``). Once the pairs are as built, the six distance constraints
leave the platform its three translations, with rX, rY and rZ following from them. That machine
is the 5-DOF machine of the same geometry with its telescopic links B and D locked at their
lengths: q4 = |B|, q5 = |D| held constant (and q̇4 = q̇5 = q̈4 = q̈5 = 0), so the 3-DOF actuator
forces are the 5-DOF machine's first three and the locked links carry Γ4, Γ5 as constraint forces.

Generation therefore takes the 5-DOF kernels for it and writes a manifest entry that says so
(``"model": "six_coordinate"``); the runtime (``gtau_runtime.six_coordinate``) solves rX, rZ
from the locked lengths and maps every call onto those kernels. This is the fallback issue 16
allows: the fast path that cannot be taken is the closed-form pure-rY platform of the 3-DOF
derivation.
"""

from __future__ import annotations

from codegen import calibration
from codegen.geometry import Geometry, GeometryError, pair_violations, track_direction_violations
from codegen.variants import GANTRY3

KERNELS_OF = "gantry5"
"""The machine whose kernels the six-coordinate 3-DOF machine runs."""
LOCKED_LINKS = ("B", "D")
"""The 5-DOF machine's telescopic links, held at their geometry lengths (actuators q4, q5)."""
ACTUATOR_ONLY_PARAMETERS = ("ma4", "ma5")
"""Named parameters of the 5-DOF machine without effect on a locked machine (the moving masses of
actuators 4 and 5, whose accelerations are zero)."""


def needed(geometry: Geometry) -> bool:
    """True when the 3-DOF machine of ``geometry`` has six pose coordinates: its pairs are not
    exact translated copies (tilted tracks are refused for every machine, by the derivation)."""
    return bool(pair_violations(geometry)) and not track_direction_violations(geometry)


def check(geometry: Geometry) -> None:
    """A GeometryError unless the 5-DOF kernels can stand for the locked machine: B and D must be
    telescopic bodies (tube and rod at a fixed length are the 3-DOF machine's rigid link)."""
    wrong = [link for link in LOCKED_LINKS if geometry.links[link].body != "telescopic"]
    if wrong:
        raise GeometryError(
            f'{geometry.path.name}: {reason(geometry)}, which needs links B and D of body "telescopic" '
            f"(links.{wrong[0]}.body is {geometry.links[wrong[0]].body!r})"
        )


def reason(geometry: Geometry) -> str:
    """What the 3-DOF derivation cannot take, for the report and the manifest."""
    return (
        "the 3-DOF closed-form platform (rX = rZ = 0) needs exact translated pairs: "
        + "; ".join(pair_violations(geometry))
        + f"; the 3-DOF machine runs the {KERNELS_OF} kernels with links {' and '.join(LOCKED_LINKS)} locked"
        " at their lengths, rX and rZ solved from them"
    )


def manifest_entry(geometry: Geometry, five: dict) -> dict:
    """The 3-DOF machine's manifest entry, from the 5-DOF machine's (``five``) of the same geometry."""
    return {
        "title": "3-DOF Gantry-Tau, as built: six pose coordinates (the 5-DOF kernels, B and D locked)",
        "model": "six_coordinate",
        "kernels_of": KERNELS_OF,
        "reason": reason(geometry),
        "locked": {link: float(geometry.links[link].length) for link in LOCKED_LINKS},
        "coordinates": five["coordinates"][:3],
        "actuators": five["actuators"][:3],
        "links": five["links"],
        "parameters": [p for p in five["parameters"] if p["name"] not in ACTUATOR_ONLY_PARAMETERS],
        "calibration": calibration.manifest_entry(geometry, GANTRY3),
        "files": [],
    }
