"""The independent as-built model (``tests/reference/as_built.py``) that makes the calibration
tests' laser-tracker measurements: at zero perturbation it is mechanics.py's machine, its
solutions close every loop, and its measurements and perturbations are what they claim."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import geometry_file

try:  # tests/ is on sys.path under pytest's default (prepend) import mode
    from reference import as_built as ab
    from reference import mechanics as mech
except ImportError:
    from tests.reference import as_built as ab
    from tests.reference import mechanics as mech

MACHINES = [(stem, dof) for stem in ("gantry_tau", "distinct_ce") for dof in (3, 5)]
IDS = [f"{stem}-{dof}dof" for stem, dof in MACHINES]
MATCH = 1e-12  # m, rad: agreement with mechanics.py at zero perturbation
ROUND_TRIP = 1e-10  # m, rad: forward(inverse(x)) against x


def _nominal(stem: str, dof: int) -> ab.AsBuiltMachine:
    return ab.AsBuiltMachine.nominal(geometry_file(stem), dof)


def _targets(machine: ab.AsBuiltMachine, n: int, seed: int, margin: float = 0.0) -> np.ndarray:
    return machine.random_targets(n, np.random.default_rng(seed), margin)


@pytest.mark.parametrize(("stem", "dof"), MACHINES, ids=IDS)
def test_nominal_machine_is_mechanics(stem, dof):
    """Zero perturbation: the readings of mechanics.py's inverse kinematics, its rY, and the
    platform not rotated about X or Z beyond the target's (rX = rZ = 0 on the 3-DOF machine),
    over the whole workspace box; the corners included."""
    machine = _nominal(stem, dof)
    x = _targets(machine, 40, seed=1)
    axes = ab.TASK_AXES[: 3 if dof == 3 else 5]
    corners = np.array(np.meshgrid(*[machine.workspace[a] for a in axes[:3]])).reshape(3, -1).T
    if dof == 5:
        corners = np.column_stack([corners, np.tile([machine.workspace["rx"][1], machine.workspace["rz"][0]], (8, 1))])
    x = np.concatenate([x, corners])
    readings, pose = machine.inverse_many(x)
    rX, rZ = (x[:, 3], x[:, 4]) if dof == 5 else (0.0, 0.0)
    # mechanics.py's default start rY0 = -0.7 fails at the corner y, z = max of gantry_tau.toml
    start = np.r_[np.full(40, -0.7), np.full(8, -0.3)]
    geom = mech.Geometry.load(geometry_file(stem))
    ref = mech.solve_pose(geom, *x[:, :3].T, rX, rZ, telescopic=dof == 5, rY0=start)
    assert readings.shape == (len(x), dof) and pose.shape == (len(x), 6)
    np.testing.assert_allclose(readings, ref.q, rtol=0, atol=MATCH)
    np.testing.assert_allclose(pose[:, 4], ref.rY, rtol=0, atol=MATCH)
    np.testing.assert_allclose(pose[:, :3], x[:, :3], rtol=0, atol=0)
    np.testing.assert_allclose(pose[:, [3, 5]], np.column_stack([rX, rZ]) * np.ones((len(x), 2)), rtol=0, atol=MATCH)
    # the single-sample form is the batch's
    q0, x0 = machine.inverse(x[0])
    np.testing.assert_allclose(q0, readings[0], rtol=0, atol=MATCH)
    np.testing.assert_allclose(x0, pose[0], rtol=0, atol=MATCH)


@pytest.mark.parametrize("dof", [3, 5])
def test_nominal_parameters_are_the_drawing(dof):
    """Names in the contract's order, values from the geometry file."""
    machine = _nominal("distinct_ce", dof)
    geom = mech.Geometry.load(geometry_file("distinct_ce"))
    names = machine.parameter_names()
    assert names[:7] == ("A.dx", "A.cy", "A.cz", "A.px", "A.py", "A.pz", "A.length")
    assert names[7:13] == ("B.dx", "B.cy", "B.cz", "B.px", "B.py", "B.pz")
    assert (names[13] == "B.length") == (dof == 3)
    assert ("D.length" in names) == (dof == 3)
    assert names[-6:] == ("track1.yaw", "track1.pitch", "track2.yaw", "track2.pitch", "track3.yaw", "track3.pitch")
    assert names[-6 - dof : -6] == tuple(f"q{i}.offset" for i in range(1, dof + 1))
    assert len(names) == len(set(names)) == 6 * 6 + (6 if dof == 3 else 4) + dof + 6
    assert set(machine.params) == set(names)
    for k in mech.LINKS:
        link = geom.links[k]
        assert machine.params[f"{k}.dx"] == 0.0
        assert (machine.params[f"{k}.cy"], machine.params[f"{k}.cz"]) == link.carriage
        assert tuple(machine.params[f"{k}.{f}"] for f in ("px", "py", "pz")) == link.platform
        if f"{k}.length" in names:
            assert machine.params[f"{k}.length"] == link.length
    assert machine.workspace == geom.workspace
    v = machine.vector()
    assert v.shape == (len(names),)
    assert np.all(v[[names.index(n) for n in names if n.endswith((".offset", ".yaw", ".pitch", ".dx"))]] == 0.0)
    picked = ("E.cy", "A.length", "C.px")
    np.testing.assert_array_equal(machine.vector(picked), [0.20, 1.25, 0.12])


def _residuals_written_out(machine: ab.AsBuiltMachine, readings: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """The contract's constraints, one link at a time with scalar trigonometry."""
    p = machine.params
    X, Y, Z, rX, rY, rZ = pose
    cx, sx, cy, sy, cz, sz = math.cos(rX), math.sin(rX), math.cos(rY), math.sin(rY), math.cos(rZ), math.sin(rZ)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    R = Rx @ Rz @ Ry
    out = []
    for k in mech.LINKS:
        t = machine.geometry.links[k].track
        yaw, pitch = p[f"track{t}.yaw"], p[f"track{t}.pitch"]
        d = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch)])
        a = np.array([p[f"{k}.dx"], p[f"{k}.cy"], p[f"{k}.cz"]]) + (readings[t - 1] + p[f"q{t}.offset"]) * d
        b = np.array([p[f"{k}.px"], p[f"{k}.py"], p[f"{k}.pz"]])
        if f"{k}.length" in p:
            length = p[f"{k}.length"]
        else:
            i = 4 if k == "B" else 5
            length = readings[i - 1] + p[f"q{i}.offset"]
        out.append(np.sum((np.array([X, Y, Z]) + R @ b - a) ** 2) - length**2)
    return np.array(out)


@pytest.mark.parametrize("dof", [3, 5])
def test_residuals_are_the_contract(dof):
    """residuals() against the formulas written out, on a machine with every parameter
    perturbed (track angles too), at arbitrary (not closing) readings and poses."""
    machine = _nominal("gantry_tau", dof).perturbed(np.random.default_rng(5), joint=0.01, track=0.01)
    rng = np.random.default_rng(6)
    readings = rng.uniform(0.5, 1.5, (4, dof))
    pose = np.column_stack([rng.uniform(0.2, 1.0, (4, 3)), rng.uniform(-0.3, 0.3, (4, 3))])
    got = machine.residuals(readings, pose)
    assert got.shape == (4, 6)
    want = np.array([_residuals_written_out(machine, q, x) for q, x in zip(readings, pose)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    np.testing.assert_allclose(machine.residuals(readings[1], pose[1]), want[1], rtol=0, atol=1e-14)


@pytest.mark.parametrize(("stem", "dof"), MACHINES, ids=IDS)
def test_perturbed_round_trip(stem, dof):
    """A perturbed machine (track angles too): inverse and forward close every loop to 1e-13 m²,
    and forward(inverse(x)) is the inverse's pose, from no guess (continuation) and from a
    guess 1 mm / 1 mrad off."""
    machine = _nominal(stem, dof).perturbed(np.random.default_rng(11), track=1e-3)
    x = _targets(machine, 24, seed=12, margin=0.02)
    readings, pose = machine.inverse_many(x)
    assert np.max(np.abs(machine.residuals(readings, pose))) <= ab.RESIDUAL
    np.testing.assert_array_equal(pose[:, :3], x[:, :3])
    if dof == 5:
        np.testing.assert_array_equal(pose[:, [3, 5]], x[:, 3:])
    back = machine.forward_many(readings)
    assert np.max(np.abs(machine.residuals(readings, back))) <= ab.RESIDUAL
    np.testing.assert_allclose(back, pose, rtol=0, atol=ROUND_TRIP)
    one = machine.forward(readings[3], guess=pose[3] + 1e-3)
    np.testing.assert_allclose(one, pose[3], rtol=0, atol=ROUND_TRIP)
    np.testing.assert_allclose(machine.tcp(readings), x[:, :3], rtol=0, atol=ROUND_TRIP)
    np.testing.assert_allclose(machine.commands(x), readings, rtol=0, atol=0)
    # the nominal machine's readings do not close the perturbed machine's loops
    nominal_readings = _nominal(stem, dof).commands(x)
    assert np.max(np.abs(nominal_readings - readings)) > 1e-4


@pytest.mark.parametrize("stem", ["gantry_tau", "distinct_ce"])
def test_perturbed_3dof_platform_rotates(stem):
    """The nominal 3-DOF platform only translates (and turns about Y); an as-built one also
    turns about X and Z, so the calibration's pose has six coordinates that matter."""
    machine = _nominal(stem, 3).perturbed(np.random.default_rng(21))
    _, pose = machine.inverse_many(_targets(machine, 20, seed=22))
    assert np.max(np.abs(pose[:, [3, 5]])) > 1e-5


@pytest.mark.parametrize("dof", [3, 5])
def test_encoder_offsets_shift_the_readings(dof):
    """True position = reading + offset: adding δ to q{i}.offset lowers reading i by δ and
    changes nothing else (on a perturbed machine, track angles too)."""
    machine = _nominal("gantry_tau", dof).perturbed(np.random.default_rng(31), track=1e-3)
    x = _targets(machine, 6, seed=32)
    readings, pose = machine.inverse_many(x)
    for i in range(dof):
        shifted = ab.AsBuiltMachine(machine.dof, dict(machine.params), machine.workspace, machine.geometry)
        shifted.params[f"q{i + 1}.offset"] += 3e-3
        q2, x2 = shifted.inverse_many(x)
        expected = readings.copy()
        expected[:, i] -= 3e-3
        np.testing.assert_allclose(q2, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(x2, pose, rtol=0, atol=1e-12)


@pytest.mark.parametrize("dof", [3, 5])
def test_measure(dof):
    """Shapes; readings on the quantum grid; the true poses close every loop at the quantized
    readings and lie in the shrunk box; measured - true is the noise; reproducible from the seed."""
    machine = _nominal("distinct_ce", dof).perturbed(np.random.default_rng(41), track=1e-3)
    n, noise, quantum, margin = 200, 10e-6, 1e-6, 0.05
    m = ab.measure(machine, n, np.random.default_rng(42), noise=noise, quantum=quantum, margin=margin)
    assert m.readings.shape == (n, dof) and m.pose.shape == (n, 6)
    assert m.tcp.shape == (n, 3) and m.measured.shape == (n, 3)
    steps = m.readings / quantum
    assert np.max(np.abs(steps - np.round(steps))) < 1e-6
    assert np.max(np.abs(machine.residuals(m.readings, m.pose))) <= ab.RESIDUAL
    np.testing.assert_array_equal(m.tcp, m.pose[:, :3])
    for j, axis in enumerate(ab.TASK_AXES[:3]):
        lo, hi = machine.workspace[axis]
        inset = margin * (hi - lo) - 1e-4  # quantization moves the TCP by ~1e-6
        assert np.all(m.tcp[:, j] >= lo + inset) and np.all(m.tcp[:, j] <= hi - inset)
    error = m.measured - m.tcp
    rms = float(np.sqrt(np.mean(error**2)))
    assert abs(rms - noise) < 0.3 * noise
    assert np.all(np.abs(error.mean(0)) < 4 * noise / math.sqrt(n))
    # the truth is the quantized readings' pose, not the target's (which it misses by ~quantum)
    targets = machine.random_targets(n, np.random.default_rng(42), margin)
    miss = np.max(np.abs(m.tcp - targets[:, :3]))
    assert 1e-9 < miss < 1e-4
    again = ab.measure(machine, n, np.random.default_rng(42), noise=noise, quantum=quantum, margin=margin)
    np.testing.assert_array_equal(again.measured, m.measured)


def test_perturbed_statistics():
    """Every perturbed parameter moved by its own sigma (pooled over 30 machines): sample std
    within 40 % of the sigma, mean near 0; the nominal machine itself unchanged."""
    for dof in (3, 5):
        nominal = _nominal("gantry_tau", dof)
        before = nominal.vector()
        names = nominal.parameter_names()
        sigma = {"joint": 1.3e-3, "length": 0.7e-3, "offset": 2.5e-3, "track": 0.4e-3}
        rng = np.random.default_rng(51 + dof)
        deltas = np.array([nominal.perturbed(rng, **sigma).vector() - before for _ in range(30)])
        np.testing.assert_array_equal(nominal.vector(), before)
        groups = {
            "joint": [i for i, n in enumerate(names) if n.split(".")[1] in ab.JOINT_FIELDS],
            "length": [i for i, n in enumerate(names) if n.endswith(".length")],
            "offset": [i for i, n in enumerate(names) if n.endswith(".offset")],
            "track": [i for i, n in enumerate(names) if n.startswith("track")],
        }
        assert sum(len(g) for g in groups.values()) == len(names)
        for group, columns in groups.items():
            d = deltas[:, columns]
            assert abs(np.std(d) - sigma[group]) < 0.4 * sigma[group], (dof, group)
            assert abs(np.mean(d)) < 4 * sigma[group] / math.sqrt(d.size), (dof, group)
            assert np.all(np.std(d, axis=0) > 0), (dof, group)  # every parameter drawn
    zero = _nominal("gantry_tau", 3).perturbed(np.random.default_rng(0), joint=0.0, length=0.0, offset=0.0)
    np.testing.assert_array_equal(zero.vector(), _nominal("gantry_tau", 3).vector())


def test_failures_are_value_errors():
    """No solution, the wrong shapes or the wrong parameter names: ValueError, not a wrong answer."""
    machine = _nominal("gantry_tau", 3)
    with pytest.raises(ValueError):
        machine.inverse(np.array([1.0, 0.3, 3.0]))  # out of reach
    readings, pose = machine.inverse(np.array([1.0, 0.3, 1.0]))
    with pytest.raises(ValueError):
        machine.forward(readings + np.array([1.5, -1.5, 0.0]))  # the links cannot close
    with pytest.raises(ValueError):
        machine.inverse(np.array([1.0, 0.3, 1.0, 0.0, 0.0]))  # a 5-DOF target
    with pytest.raises(ValueError):
        machine.residuals(readings[:2], pose)
    wrong = ab.AsBuiltMachine(3, {**machine.params, "B.lenght": 1.25}, machine.workspace, machine.geometry)
    with pytest.raises(ValueError, match="unknown"):
        wrong.inverse(np.array([1.0, 0.3, 1.0]))
    with pytest.raises(ValueError):
        ab.AsBuiltMachine.nominal(geometry_file("gantry_tau"), 4)
