"""Bad input gets a ValueError naming the argument (and the first bad sample), never a NaN."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
from helpers import DEFAULT_GEOMETRY, random_motion

import gtau_runtime as gt

GOOD = np.array([1.0, 0.3, 1.0])


@pytest.mark.parametrize(
    "value, message",
    [
        (np.zeros(4), r"x: expected shape \(3,\) or \(N, 3\)"),
        (np.zeros((2, 2)), r"x: expected shape"),
        (np.zeros((0, 3)), r"x: expected shape"),
        (np.zeros((2, 3, 1)), r"x: expected shape"),
        (np.array(["a", "b", "c"]), r"x: expected real numbers, got dtype <U1"),
        (np.array([1 + 1j, 0, 1]), r"x: expected real numbers, got dtype complex"),
        (np.array([True, False, True]), r"x: expected real numbers, got dtype bool"),
    ],
)
def test_shape_and_dtype(gantry3, value, message):
    with pytest.raises(ValueError, match=message):
        gantry3.inverse_kinematics(value)


def test_shape_names_the_machine_dimension():
    with pytest.raises(ValueError, match=r"x: expected shape \(5,\) or \(N, 5\)"):
        gt.Gantry5().inverse_kinematics(np.zeros(3))


def test_integer_input_is_accepted(gantry3):
    np.testing.assert_allclose(
        gantry3.inverse_kinematics(np.array([1, 0, 1])), gantry3.inverse_kinematics(np.array([1.0, 0.0, 1.0]))
    )


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_names_argument_and_sample(machine, bad):
    x, xd, xdd = random_motion(machine, 10, seed=41)
    x[7, 1] = bad
    with pytest.raises(ValueError, match=r"^x: sample 7 is not finite"):
        machine.inverse_kinematics(x)
    x[7, 1] = 0.3
    xdd[3, 2] = bad
    with pytest.raises(ValueError, match=r"^xdd: sample 3 is not finite"):
        machine.inverse_dynamics(x, xd, xdd)


def test_mismatched_motion_shapes(machine):
    x, xd, xdd = random_motion(machine, 10, seed=42)
    with pytest.raises(ValueError, match=r"xd, xdd: shapes"):
        machine.inverse_dynamics(x, xd[:5], xdd)
    with pytest.raises(ValueError, match=r"xd, xdd: shapes"):
        machine.regressor(x[0], xd, xdd)


UNREACHABLE = {
    "far above the platform range": [1.0, 0.3, 3.0],
    "far beside the tracks": [1.0, 3.0, 1.0],
    "below track 3": [1.0, 0.3, -0.5],
}


@pytest.mark.parametrize("case", sorted(UNREACHABLE))
@pytest.mark.parametrize("backend", ["native", "c"])
def test_unreachable_pose_names_sample_and_reason(machine, machine_c, backend, case):
    m = machine if backend == "native" else machine_c
    pose = UNREACHABLE[case] + [0.0] * (m.dof - 3)
    good = [1.0, 0.3, 1.0] + [0.05] * (m.dof - 3)
    x = np.tile(good, (6, 1))
    x[4] = pose
    reasons = "|".join(re.escape(m.status_message(code)) for code in m._status if code)
    with pytest.raises(ValueError, match=rf"^x: sample 4 cannot be handled: ({reasons})$"):
        m.inverse_kinematics(x)
    with pytest.raises(ValueError, match=r"^x: sample 4 cannot be handled"):
        m.inverse_dynamics(x, np.zeros_like(x), np.zeros_like(x))
    with pytest.raises(ValueError, match=r"^x: sample 0 cannot be handled"):
        m.jacobians(np.array(pose))


def test_unreachable_reasons_of_the_3dof_closed_form(gantry3):
    for pose, reason in (
        (UNREACHABLE["far above the platform range"], r"\|cos rY\| >= 1"),
        (UNREACHABLE["far beside the tracks"], "cannot reach"),
    ):
        with pytest.raises(ValueError, match=reason):
            gantry3.inverse_kinematics(np.array(pose))


def test_a_platform_turned_too_far_is_unreachable():
    machine = gt.Gantry5()
    with pytest.raises(ValueError, match=r"^x: sample 0 cannot be handled: "):
        machine.inverse_kinematics(np.array([1.0, 0.3, 1.0, 2.0, 0.0]))


def test_bad_params(machine):
    x, xd, xdd = random_motion(machine, 3, seed=43)
    with pytest.raises(ValueError, match=r"params: unknown parameter 'mass'"):
        machine.inverse_dynamics(x, xd, xdd, params={"mass": 1.0})
    with pytest.raises(ValueError, match=r"params: mp is not finite"):
        machine.inverse_dynamics(x, xd, xdd, params={"mp": np.nan})
    count = 19 + machine.dof  # the 19 of [inertial], then ma1..ma_n
    with pytest.raises(ValueError, match=rf"params: expected a mapping or {count} real numbers"):
        machine.inverse_dynamics(x, xd, xdd, params=np.ones(5))
    with pytest.raises(ValueError, match=r"params: entry 2 is not finite"):
        machine.inverse_dynamics(x, xd, xdd, params=np.r_[1.0, 1.0, np.inf, np.ones(count - 3)])
    with pytest.raises(ValueError, match=r"params: unknown parameter 'ma6'"):
        machine.inverse_dynamics(x, xd, xdd, params={"ma6": 1.0})


def test_overflowing_rates_are_not_returned_as_nan(machine):
    x, xd, xdd = random_motion(machine, 3, seed=44)
    xd[1] = 1e200
    with pytest.raises(ValueError, match=r"sample 1: non-finite tau"):
        machine.inverse_dynamics(x, xd, xdd)


def test_bad_backend_and_geometry(tmp_path):
    with pytest.raises(ValueError, match=r"backend: expected one of numba, c"):
        gt.Gantry3(backend="fortran")
    with pytest.raises(ValueError, match=r"geometry: no such file"):
        gt.Gantry3(geometry=tmp_path / "missing.toml")
    other = tmp_path / "never_generated.toml"
    shutil.copy(DEFAULT_GEOMETRY, other)
    with pytest.raises(ValueError, match=r"geometry: no generated kernels for never_generated.toml"):
        gt.Gantry3(geometry=other)


def test_changed_geometry_file_is_refused(tmp_path):
    """Kernels generated from another version of a geometry file are not loaded silently."""
    kernels = tmp_path / "gantry_tau"
    shutil.copytree(DEFAULT_GEOMETRY.parents[1] / "generated" / "gantry_tau", kernels)
    edited = tmp_path / "gantry_tau.toml"
    edited.write_text(DEFAULT_GEOMETRY.read_text().replace("length = 1.09", "length = 1.10"))
    with pytest.raises(ValueError, match=r"has changed since the kernels .* were generated"):
        gt.Gantry3(geometry=edited)
    with pytest.raises(ValueError, match=r"kernels: .* generated from another version of the geometry file"):
        gt.Gantry3(geometry=edited, kernels=kernels)
    assert gt.Gantry3(geometry=DEFAULT_GEOMETRY, kernels=kernels).folder == kernels
