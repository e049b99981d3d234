"""The MuJoCo export (``gtau_runtime.export``, issue 17): the MJCF model loads for both machines
and both committed geometries, its loops close at ``mjcf_state``, its accelerations under gtau's
inverse-dynamics forces are the commanded ones, gravity compensation holds it, a computed-torque
simulation tracks like gtau's own simulator, and a picture renders headless.

Skipped as a whole when mujoco is not installed (``pip install 'gtau[mujoco]'``)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering: before mujoco is first imported

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="the MuJoCo export needs mujoco: pip install 'gtau[mujoco]'")

from helpers import CLASSES, ROOT, VARIANTS, geometry_file, random_motion  # noqa: E402

import gtau_runtime as gt  # noqa: E402
from gtau_runtime import export  # noqa: E402
from gtau_runtime.simulate import simulate  # noqa: E402

SAMPLES = 100
ACCELERATION_TOLERANCE = 0.02
"""Relative error of MuJoCo's task acceleration against the commanded one (issue 17)."""
GRAVITY_HOLD = 1e-3
"""m/s²: the TCP acceleration MuJoCo may show under gtau's gravity-compensation forces."""
LOOP_TOLERANCE = 1e-9
"""m: the loop-closure violation at ``mjcf_state``."""
TRACKING_RATIO = 0.2
"""The MuJoCo run's rms tracking error may differ from gtau's simulator's by this fraction."""


@pytest.fixture(scope="module", params=VARIANTS, ids=[f"{m}-{g}" for m, g in VARIANTS])
def exported(request):
    """(machine, compiled MuJoCo model) of every machine on every committed geometry."""
    name, geometry = request.param
    machine = CLASSES[name](geometry_file(geometry))
    return machine, export.load(machine)


def _at(machine, mj_model, x, xd, ctrl=None):
    data = mujoco.MjData(mj_model)
    data.qpos[:], data.qvel[:] = export.mjcf_state(machine, x, xd)
    if ctrl is not None:
        data.ctrl[:] = ctrl
    mujoco.mj_forward(mj_model, data)
    return data


def _anchor_distance(mj_model, data) -> float:
    """Largest distance (m) between the two sites of a connect constraint after mj_forward."""
    worst = 0.0
    for i in range(mj_model.neq):
        if mj_model.eq_type[i] == mujoco.mjtEq.mjEQ_CONNECT:
            a, b = mj_model.eq_obj1id[i], mj_model.eq_obj2id[i]
            worst = max(worst, float(np.linalg.norm(data.site_xpos[a] - data.site_xpos[b])))
    return worst


def test_model_structure(exported):
    machine, mj_model = exported
    names = [mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(mj_model.njnt)]
    assert tuple(names) == export.joint_names(machine)
    actuators = [mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(mj_model.nu)]
    assert actuators == [f"q{i}" for i in range(1, machine.dof + 1)]
    assert np.all(mj_model.actuator_gear[:, 0] == 1.0) and not mj_model.actuator_ctrllimited.any()
    assert mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, "tcp") >= 0
    assert not mj_model.geom_contype.any() and not mj_model.geom_conaffinity.any()
    # mobility: the free dofs minus the equality rows is the machine's dof (rows counted once)
    rows = 3 * 6 + len(machine.telescopic_links)
    assert mj_model.nv - rows == machine.dof
    # total mass: platform, links, actuator masses (the massless bodies' floor aside)
    p = machine.params
    links = {"long": "ml", "short": "ms", "telescopic": "mt"}
    expected = p["mp"] + sum(p[links[link.body]] for link in machine.link_geometry.values())
    assert abs(mj_model.body_mass.sum() - expected) < 1e-9
    # the keyframe "home" is assembled
    data = mujoco.MjData(mj_model)
    mujoco.mj_resetDataKeyframe(mj_model, data, mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_KEY, "home"))
    mujoco.mj_forward(mj_model, data)
    assert _anchor_distance(mj_model, data) <= LOOP_TOLERANCE
    # the telescopic slides' armature may be negative (module docstring): the inertia matrix stays
    # positive definite
    x, _, _ = random_motion(machine, 5, seed=4)
    for pose in x:
        data = _at(machine, mj_model, pose, np.zeros(machine.dof))
        inertia = np.zeros((mj_model.nv, mj_model.nv))
        mujoco.mj_fullM(mj_model, data, inertia)
        assert np.linalg.eigvalsh(inertia).min() > 1e-3


def test_loops_close_at_mjcf_state(exported):
    machine, mj_model = exported
    x, xd, _ = random_motion(machine, 20, seed=3)
    for k in range(len(x)):
        data = _at(machine, mj_model, x[k], xd[k])
        assert np.abs(data.efc_pos[: data.ne]).max() <= LOOP_TOLERANCE
        assert _anchor_distance(mj_model, data) <= LOOP_TOLERANCE
        assert np.abs(data.efc_vel[: data.ne]).max() <= 1e-9  # the velocities are consistent too
        back_x, back_xd = export.task_state(machine, data.qpos, data.qvel)
        np.testing.assert_allclose(back_x, x[k], atol=1e-12)
        np.testing.assert_allclose(back_xd, xd[k], atol=1e-10)


def test_acceleration_matches_inverse_dynamics(exported):
    """mj_forward under gtau's inverse-dynamics forces gives the commanded ẍ within 2 %: the
    TCP's (relative to |ẍ_lin|) and, on the 5-DOF machine, the angles' (relative to |(r̈X, r̈Z)|)."""
    machine, mj_model = exported
    x, xd, xdd = random_motion(machine, SAMPLES, seed=0)
    tau = machine.inverse_dynamics(x, xd, xdd)
    site = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    worst_linear = worst_angular = 0.0
    for k in range(SAMPLES):
        data = _at(machine, mj_model, x[k], xd[k], tau[k])
        got = export.task_acceleration(machine, data.qpos, data.qvel, data.qacc)
        # the same TCP acceleration from mj_objectAcceleration ([rot; lin] at the site, world
        # frame): its linear part already has the ω × v term (the classical acceleration) and,
        # like an accelerometer, the offset -gravity
        mujoco.mj_rnePostConstraint(mj_model, data)
        spatial = np.empty(6)
        mujoco.mj_objectAcceleration(mj_model, data, mujoco.mjtObj.mjOBJ_SITE, site, spatial, 0)
        classical = spatial[3:] + mj_model.opt.gravity
        np.testing.assert_allclose(classical, got[:3], atol=1e-6 * (1 + np.abs(got[:3]).max()))
        worst_linear = max(worst_linear, np.linalg.norm(got[:3] - xdd[k, :3]) / np.linalg.norm(xdd[k, :3]))
        if machine.dof == 5:
            worst_angular = max(worst_angular, np.linalg.norm(got[3:] - xdd[k, 3:]) / np.linalg.norm(xdd[k, 3:]))
    print(f"worst relative acceleration error: TCP {worst_linear:.2e}, angles {worst_angular:.2e}")
    assert worst_linear <= ACCELERATION_TOLERANCE
    assert worst_angular <= ACCELERATION_TOLERANCE


@pytest.mark.parametrize("name", ["gantry3", "gantry5"])
def test_parameters_carry_over(name):
    """Actuator masses (carriages; the telescopic slides' armature), a platform centre of mass off
    the TCP and other masses: MuJoCo still accelerates as gtau's inverse dynamics commands."""
    machine = CLASSES[name]()
    params = {f"ma{i}": 1.0 + i for i in range(1, machine.dof + 1)}
    params.update({"mp": 9.0, "mpcx": 0.05, "mpcy": -0.03, "mpcz": 0.02, "ml": 5.0, "mt": 8.0, "Ipzz": 0.07})
    mj_model = export.load(machine, params)
    x, xd, xdd = random_motion(machine, 30, seed=5)
    tau = machine.inverse_dynamics(x, xd, xdd, params=params)
    hold = machine.gravity(x, params=params, space="actuator")
    for k in range(len(x)):
        data = _at(machine, mj_model, x[k], xd[k], tau[k])
        got = export.task_acceleration(machine, data.qpos, data.qvel, data.qacc)
        assert np.linalg.norm(got[:3] - xdd[k, :3]) <= ACCELERATION_TOLERANCE * np.linalg.norm(xdd[k, :3])
        if machine.dof == 5:
            assert np.linalg.norm(got[3:] - xdd[k, 3:]) <= ACCELERATION_TOLERANCE * np.linalg.norm(xdd[k, 3:])
        data = _at(machine, mj_model, x[k], np.zeros(machine.dof), hold[k])
        assert np.linalg.norm(data.qacc[-6:-3]) <= GRAVITY_HOLD
    p = {**machine.params, **params}
    links = {"long": "ml", "short": "ms", "telescopic": "mt"}
    carried = p["mp"] + sum(p[links[link.body]] for link in machine.link_geometry.values())
    assert mj_model.body_mass.sum() == pytest.approx(carried + params["ma1"] + params["ma2"] + params["ma3"])


def test_gravity_compensation_holds(exported):
    machine, mj_model = exported
    x, _, _ = random_motion(machine, SAMPLES, seed=1)
    hold = machine.gravity(x, space="actuator")
    rest = np.zeros(machine.dof)
    np.testing.assert_allclose(hold, machine.inverse_dynamics(x, 0 * x, 0 * x), rtol=1e-10, atol=1e-9)
    worst = 0.0
    for k in range(SAMPLES):
        data = _at(machine, mj_model, x[k], rest, hold[k])
        worst = max(
            worst, float(np.linalg.norm(export.task_acceleration(machine, data.qpos, data.qvel, data.qacc)[:3]))
        )
    print(f"gravity hold: worst TCP acceleration {worst:.2e} m/s^2")
    assert worst <= GRAVITY_HOLD
    data = _at(machine, mj_model, x[0], rest)  # without the forces it falls
    assert np.linalg.norm(data.qacc[-6:-3]) > 1.0


def _perturbed(machine, error: float, seed: int) -> np.ndarray:
    """The controller's model of ``make sim-demo`` (examples/sim_demo.py): every parameter off by
    ±error, the platform's centre of mass moved by 1 cm."""
    rng = np.random.default_rng(seed)
    theta = machine.parameter_vector() * (1.0 + error * rng.choice([-1.0, 1.0], len(machine.params)))
    names = list(machine.params)
    theta[names.index("mpcx")] = 0.01 * theta[names.index("mp")]
    return theta


@pytest.mark.parametrize("name", ["gantry3", "gantry5"])
def test_computed_torque_tracking_matches_gtau_simulator(name):
    """2 s of the sim-demo's computed-torque controller (±10 % model, 5 Hz critically damped,
    1 kHz zero-order hold) on the multisine: MuJoCo's rms tracking error within 20 % of gtau's."""
    machine = CLASSES[name]()
    mj_model = export.load(machine)
    duration, step = 2.0, 1e-3
    box = machine.workspace
    centre = tuple(0.5 * (box[a][0] + box[a][1]) for a in machine.axes)
    amplitude = (0.20, 0.08, 0.08, 0.05, 0.05)[: machine.dof]
    frequencies = (1.7, 2.3, 2.5, 1.9, 2.1)[: machine.dof]
    phases = (0.2, 0.15, -0.2, 0.1, -0.1)[: machine.dof]
    t = np.arange(0.0, duration + step / 2, step)
    reference = gt.multisine(t, centre, amplitude, frequencies, phases)
    model = _perturbed(machine, 0.10, seed=1)
    omega = 2 * np.pi * 5.0
    kp, kd = omega**2, 2 * omega

    def controller(time_s, x, xd):
        k = min(int(round(time_s / step)), t.size - 1)
        command = reference.xdd[k] + kp * (reference.x[k] - x) + kd * (reference.xd[k] - xd)
        return machine.inverse_dynamics(x, xd, command, params=model)

    run = simulate(machine, controller, reference.x[0], reference.xd[0], duration, step)
    gtau_error = np.linalg.norm(run.x - reference.x, axis=1)

    data = mujoco.MjData(mj_model)
    data.qpos[:], data.qvel[:] = export.mjcf_state(machine, reference.x[0], reference.xd[0])
    substeps = int(round(step / mj_model.opt.timestep))
    xs = np.empty_like(reference.x)
    loop = 0.0
    for k in range(t.size):
        x, xd = export.task_state(machine, data.qpos, data.qvel)
        xs[k] = x
        if k == t.size - 1:
            break
        data.ctrl[:] = controller(t[k], x, xd)
        for _ in range(substeps):
            mujoco.mj_step(mj_model, data)
        loop = max(loop, _anchor_distance(mj_model, data))
    mujoco_error = np.linalg.norm(xs - reference.x, axis=1)
    rms_gtau, rms_mujoco = np.sqrt(np.mean(gtau_error**2)), np.sqrt(np.mean(mujoco_error**2))
    ratio = rms_mujoco / rms_gtau
    print(
        f"{name}: rms tracking error gtau {rms_gtau:.3e} m, MuJoCo {rms_mujoco:.3e} m, ratio {ratio:.3f}; "
        f"loops closed to {loop:.1e} m"
    )
    assert abs(ratio - 1.0) <= TRACKING_RATIO
    assert loop <= 1e-5  # the loops stay closed in simulation (Baumgarte stabilization)


def test_picture(tmp_path):
    machine = gt.Gantry5()
    try:
        path = export.picture(machine, tmp_path / "machine.png", width=320, height=240)
    except RuntimeError as err:  # no offscreen OpenGL here: the reason
        pytest.skip(str(err))
    data = path.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n")
    image = export.render(machine, width=160, height=120)
    assert image.shape == (120, 160, 3) and image.std() > 5  # not a blank frame


def test_mjcf_file_and_params(tmp_path):
    machine = gt.Gantry3()
    path = export.mjcf(machine, tmp_path / "machine.xml", params={"ma1": 3.0, "mpcx": 0.1, "mp": 12.0})
    mj_model = mujoco.MjModel.from_xml_path(str(path))
    body = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, "carriage1")
    assert mj_model.body_mass[body] == 3.0
    platform = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, "platform")
    np.testing.assert_allclose(mj_model.body_ipos[platform], [0.1 / 12.0, 0.0, 0.0], atol=1e-15)
    # the centre-of-mass inertia (principal, MuJoCo) back about the TCP: diag(Ipxx, Ipyy, Ipzz)
    c = mj_model.body_ipos[platform]
    rotation = np.empty(9)
    mujoco.mju_quat2Mat(rotation, mj_model.body_iquat[platform])
    rotation = rotation.reshape(3, 3)
    inertia = rotation @ np.diag(mj_model.body_inertia[platform]) @ rotation.T
    about_tcp = inertia + 12.0 * (c @ c * np.eye(3) - np.outer(c, c))
    p = machine.params
    np.testing.assert_allclose(about_tcp, np.diag([p["Ipxx"], p["Ipyy"], p["Ipzz"]]), atol=1e-12)


def test_bad_input(tmp_path):
    machine = gt.Gantry3()
    with pytest.raises(ValueError, match="unknown parameter 'nope'"):
        export.mjcf(machine, tmp_path / "m.xml", params={"nope": 1.0})
    with pytest.raises(ValueError, match="ma4"):
        export.mjcf(machine, tmp_path / "m.xml", params={"ma4": 1.0})  # the 3-DOF machine has no q4
    with pytest.raises(ValueError, match="not positive definite"):
        export.mjcf(machine, tmp_path / "m.xml", params={"mpcx": 2.0})
    with pytest.raises(ValueError, match="not finite"):
        export.mjcf_state(machine, [1.0, np.nan, 1.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="not finite"):
        export.mjcf(machine, tmp_path / "m.xml", params={"mp": float("inf")})
    with pytest.raises(ValueError, match="does not exist"):
        export.mjcf(machine, tmp_path / "missing" / "m.xml")
    assert not list(tmp_path.iterdir())  # nothing written


def _gtau(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "gtau_runtime", *args], capture_output=True, text=True, env=env)


def test_cli(tmp_path: Path):
    out = tmp_path / "machine.xml"
    result = _gtau(
        "export", "mjcf", "--machine", "gantry5", "--geometry", str(geometry_file("distinct_ce")), "-o", str(out)
    )
    assert result.returncode == 0, result.stderr
    mj_model = mujoco.MjModel.from_xml_path(str(out))
    assert mj_model.nu == 5
    result = _gtau("export", "mjcf", "-o", str(tmp_path / "missing" / "m.xml"))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert "does not exist" in result.stderr
    picture = tmp_path / "machine.png"
    result = _gtau(
        "export", "picture", "--pose", "1.0", "0.3", "1.0", "--width", "64", "--height", "48", "-o", str(picture)
    )
    assert result.returncode == 0 or "no offscreen OpenGL" in result.stderr, result.stderr
    result = _gtau("export", "picture", "--pose", "1.0", "0.3", "-o", str(picture))
    assert result.returncode == 2 and "--pose needs 3 numbers" in result.stderr
    result = _gtau("export", "mjcf", "--pose", "1.0", "-o", str(out))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1


def test_missing_mujoco_names_the_extra(monkeypatch, capsys, tmp_path):
    """Without mujoco the module and the command name ``gtau[mujoco]`` (one line, exit 2)."""
    from gtau_runtime import cli
    from gtau_runtime._extras import MissingExtra

    monkeypatch.setitem(sys.modules, "mujoco", None)  # find_spec: not installed
    monkeypatch.delitem(sys.modules, "gtau_runtime.export")  # imported again, as if first
    monkeypatch.delattr(gt, "export", raising=False)
    with pytest.raises(MissingExtra, match=r"needs mujoco, which is not installed: pip install 'gtau\[mujoco\]'"):
        import gtau_runtime.export  # noqa: F401
    code = cli.main(["export", "mjcf", "-o", str(tmp_path / "machine.xml")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "pip install 'gtau[mujoco]'" in err
    assert not list(tmp_path.iterdir())


FRICTION = {"Fv1": 30.0, "Fv2": 20.0, "Fv3": 25.0, "Fc1": 6.0, "Fc2": 9.0, "Fc3": 5.0}


def test_exported_dry_friction_holds_below_the_coulomb_level():
    """Issue 40: the exported friction (``frictionloss`` = Fc): under gravity compensation plus a
    constant force on carriage 1 below its Coulomb level (0.5 and 0.9 Fc1) the carriages stay at
    rest (< 1 µm in 0.25 s of MuJoCo); at 3 Fc1 it slides (> 1 mm)."""
    machine = gt.Gantry3()
    mj_model = export.load(machine, friction=FRICTION)
    home = np.array([0.5 * sum(machine.workspace[a]) for a in machine.axes])
    joints = [mj_model.joint(f"q{i}").qposadr[0] for i in (1, 2, 3)]
    moved = {}
    for share in (0.5, 0.9, 3.0):
        data = mujoco.MjData(mj_model)
        data.qpos[:], data.qvel[:] = export.mjcf_state(machine, home, np.zeros(3))
        start = data.qpos[joints].copy()
        data.ctrl[:] = machine.gravity(home, space="actuator") + np.array([share * FRICTION["Fc1"], 0.0, 0.0])
        for _ in range(500):
            mujoco.mj_step(mj_model, data)
        moved[share] = float(np.abs(data.qpos[joints] - start).max())
    assert moved[0.5] < 1e-6 and moved[0.9] < 1e-6 and moved[3.0] > 1e-3, moved


def test_exported_damping_is_the_viscous_friction():
    """Issue 40: with the exported damping (Fv), mj_forward under gtau's inverse dynamics plus
    its viscous friction (``inverse_dynamics(..., friction=)``) gives the commanded ẍ within 2 %;
    leaving the friction out of the forces misses by more (the test can tell)."""
    machine = gt.Gantry3()
    viscous = {k: v for k, v in FRICTION.items() if k.startswith("Fv")}
    mj_model = export.load(machine, friction=viscous)
    x, xd, xdd = random_motion(machine, 40, seed=3)
    worst = {}
    for label, friction in (("with", viscous), ("without", None)):
        tau = machine.inverse_dynamics(x, xd, xdd, friction=friction)
        errors = []
        for k in range(len(x)):
            data = _at(machine, mj_model, x[k], xd[k], tau[k])
            got = export.task_acceleration(machine, data.qpos, data.qvel, data.qacc)
            errors.append(np.linalg.norm(got[:3] - xdd[k, :3]) / np.linalg.norm(xdd[k, :3]))
        worst[label] = max(errors)
    assert worst["with"] <= ACCELERATION_TOLERANCE < worst["without"], worst
