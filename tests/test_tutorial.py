"""Issue 40's tutorial, from recording to controller, run end to end in a temporary folder
(from the checkout; the wheel's own test is ``test_packaging.py``): a recording made by the
independent reference mechanics with friction → ``gtau identify -o params.toml`` → ``gtau id
--params params.toml --friction params.toml`` → a computed-torque controller with the
identified model and friction, simulated on the true machine with its true friction."""

from __future__ import annotations

import numpy as np

import gtau_runtime as gt
from gtau_runtime import cli
from gtau_runtime import identification as gid
from gtau_runtime.simulate import simulate

try:  # tests/ is on sys.path under pytest's default (prepend) import mode
    from reference import mechanics as mech
    from reference import recording as rec
except ImportError:  # tests/ is a package
    from tests.reference import mechanics as mech
    from tests.reference import recording as rec

CARRIAGES = {"ma1": 5.4, "ma2": 6.1, "ma3": 6.8}
FRICTION = {"Fv1": 22.0, "Fv2": 28.0, "Fv3": 33.0, "Fc1": 7.0, "Fc2": 8.5, "Fc3": 6.2, "Fo1": 3.0, "Fo2": -2.0}


def test_from_recording_to_controller(tmp_path, capsys):
    m = gt.Gantry3()
    truth = rec.realistic_parameters(m.params, CARRIAGES)
    box = np.array([m.workspace[a] for a in "xyz"])
    rng = np.random.default_rng(40)
    amplitude = np.array([[0.35, 0.15, 0.08], [0.12, 0.06, 0.03], [0.07, 0.04, 0.02]])
    frequency = np.sort(rng.uniform(0.1, 0.9, (3, 3)), axis=1)
    path = rec.ramped_trajectory(box.mean(axis=1), amplitude, frequency, rng.uniform(0, 6.3, (3, 3)), 1.0, 25.0)
    recording = rec.record(mech.Geometry.load(), truth, path, 25.0, friction=FRICTION, seed=40)
    run = rec.write_csv(recording, tmp_path / "run.csv")
    known = tmp_path / "known.toml"
    known.write_text("".join(f"{k} = {v}\n" for k, v in CARRIAGES.items()))

    # 1. identify: a parameter file
    params = tmp_path / "params.toml"
    argv = ["identify", str(run), "--friction", "coulomb+viscous+offset", "--method", "physical"]
    assert cli.main([*argv, "--known", str(known), "-o", str(params)]) == 0
    assert f"wrote {params}" in capsys.readouterr().out

    # 2. the feed-forward from the file: the estimate's own prediction (offsets aside) to 1e-10
    data = gid.load_experiment(run, 3)
    result = gid.identify(m, data, method="physical", friction="coulomb+viscous+offset", known=CARRIAGES)
    motion = tmp_path / "motion.csv"
    header = "t,q1,q2,q3,qd1,qd2,qd3,qdd1,qdd2,qdd3"
    np.savetxt(
        motion,
        np.column_stack([data.t, data.q, data.qd, data.qdd]),
        delimiter=",",
        header=header,
        comments="",
        fmt="%.17g",
    )
    forces = tmp_path / "forces.csv"
    assert cli.main(["id", str(motion), "-o", str(forces), "--params", str(params), "--friction", str(params)]) == 0
    feed_forward = np.loadtxt(forces, delimiter=",", skiprows=1)[:, -3:]
    offsets = np.array([result.params[f"Fo{i}"] for i in (1, 2, 3)])
    predicted = result.predict(data) - offsets
    assert np.abs(feed_forward - predicted).max() < 1e-10 * np.sqrt(np.mean(predicted**2))

    # 3. the controller on the true machine with its true friction (Coulomb as a steep smooth
    # sign, 0.1 mm/s, that the 0.5 ms RK4 resolves): tracking with the identified friction
    t = np.arange(0.0, 2.0 + 1e-9, 5e-4)
    target = gt.multisine(t, box.mean(axis=1), (0.1, 0.05, 0.03))
    plant = {k: v for k, v in FRICTION.items() if not k.startswith("Fo")} | {"coulomb_width": 1e-4}
    errors = {}
    for label, friction in (("identified friction", params), ("no friction", None)):

        def controller(time, x, xd, friction=friction):
            k = min(int(round(time / 5e-4)), len(t) - 1)
            command = target.xdd[k] + 400.0 * (target.x[k] - x) + 40.0 * (target.xd[k] - xd)
            return m.inverse_dynamics(x, xd, command, params=params, friction=friction)

        motion_run = simulate(m, controller, target.x[0], target.xd[0], 2.0, 5e-4, params=truth, friction=plant)
        errors[label] = float(np.sqrt(np.mean((motion_run.x - target.x) ** 2)))
    assert errors["identified friction"] < errors["no friction"] / 3, errors
