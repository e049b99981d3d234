"""Identification on recordings as a real machine makes them (issue 12's acceptance).

The data come from the independent reference mechanics (``tests/reference``: its own inverse
kinematics, Kane's equations by finite differences; never the kernels under test), recorded as a
Gantry-Tau records: the 3-DOF machine at parameters 5–20 % off nominal with a tool on the
platform (centre of mass off the TCP), carriages (+ drives) of 5–7 kg, Coulomb friction with its
true sign, viscous friction and force offsets, 1 kHz, encoders quantized to 1 µm, 2 % force
noise, trajectories that start and end at rest; a second trajectory for validation, a run with
the Tau structure disconnected, and a cut of a steady periodic run that starts and ends in
motion. Only ``t, q, tau`` reach the toolkit (the rates are its own).
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import noise_ceiling, noise_draws

import gtau_runtime as gt
from gtau_runtime import cli
from gtau_runtime import identification as gid

try:  # tests/ is on sys.path under pytest's default (prepend) import mode
    from reference import mechanics as mech
    from reference import recording as rec
except ImportError:  # run from the repository root, or tests/ is a package
    from tests.reference import mechanics as mech
    from tests.reference import recording as rec

FRICTION = "coulomb+viscous+offset"
MASSES = ("mp", "ms", "ml", "mt")
CARRIAGES = {"ma1": 5.4, "ma2": 6.1, "ma3": 6.8}  # kg, carriage + drive, reflected
CONNECTED_FRICTION = {"Fv1": 22.0, "Fv2": 28.0, "Fv3": 33.0, "Fc1": 7.0, "Fc2": 8.5, "Fc3": 6.2}
CONNECTED_FRICTION |= {"Fo1": 12.0, "Fo2": -15.0, "Fo3": 18.0}  # N·s/m, N, N
BARE_FRICTION = {"Fv1": 15.0, "Fv2": 18.0, "Fv3": 21.0, "Fc1": 4.5, "Fc2": 5.5, "Fc3": 4.0}
BARE_FRICTION |= {"Fo1": 3.0, "Fo2": -4.0, "Fo3": 2.5}  # the actuators alone rub less (thesis ch. 6)


def _truth(nominal: dict[str, float], seed: int = 12) -> dict[str, float]:
    """The machine's true parameters: 5–20 % off nominal, a tool, the carriages
    (``recording.realistic_parameters``)."""
    return rec.realistic_parameters(nominal, CARRIAGES, seed)


class TaskPath:
    """A runtime trajectory (``.task(t)``: the optimized excitation, or its run from rest) as the
    reference wants it: t (any shape) -> (..., 3) task positions."""

    def __init__(self, motion) -> None:
        self.motion = motion

    def __call__(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return self.motion.task(t.ravel())[0].reshape(t.shape + (3,))


def _sines(machine, seed: int, duration: float):
    """Three sines per task axis (0.15–1.3 Hz) filling the workspace box less 3 cm, faded in from
    rest and out to rest over 1 s: another trajectory than the excitation, for validation."""
    rng = np.random.default_rng(seed)
    box = np.array([machine.workspace[a] for a in "xyz"])
    centre, half = box.mean(axis=1), 0.5 * (box[:, 1] - box[:, 0]) - 0.03
    amplitude = 0.95 * half[:, None] * np.array([0.55, 0.3, 0.15])[None, :]
    frequency = np.sort(rng.uniform(0.15, 1.3, (3, 3)), axis=1)
    phase = rng.uniform(0.0, 2 * np.pi, (3, 3))
    return rec.ramped_trajectory(centre, amplitude, frequency, phase, 1.0, duration)


@pytest.fixture(scope="module")
def gantry3() -> gt.Gantry3:
    return gt.Gantry3()


@pytest.fixture(scope="module")
def recordings(gantry3):
    """(truth, the recordings, the excitation's period), all of the machine the truth describes:

    * ``train``: the toolkit's optimized excitation (5 s period) commanded as a real axis runs
      it, from rest through 12 periods back to rest (about 61 s);
    * ``validation``: 12 s of other sines, from rest to rest;
    * ``steady``: 13 periods of the excitation in steady state (cuts of it start in motion);
    * ``bare``: 10 s with the Tau structure disconnected, the carriages alone moving."""
    geom = mech.Geometry.load()
    truth = _truth(gantry3.params)
    assert min(gid.physical_margin({k: v for k, v in truth.items() if not k.startswith("ma")}).values()) > 0
    excitation = gid.excitation.optimize(gantry3, seed=0)
    run = excitation.run(periods=12)
    made = {
        "train": rec.record(geom, truth, TaskPath(run), run.duration, friction=CONNECTED_FRICTION, seed=1),
        "validation": rec.record(geom, truth, _sines(gantry3, 2, 12.0), 12.0, friction=CONNECTED_FRICTION, seed=2),
        "steady": rec.periodic_record(
            geom, truth, TaskPath(excitation), excitation.period, 13, friction=CONNECTED_FRICTION, seed=3
        ),
    }
    rng = np.random.default_rng(4)
    actuators = rec.ramped_trajectory(
        [1.0, 1.0, 1.0],
        rng.uniform(0.1, 0.25, (3, 3)),
        rng.uniform(0.3, 1.5, (3, 3)),
        rng.uniform(0, 6.3, (3, 3)),
        1.0,
        10.0,
    )
    made["bare"] = rec.disconnected_record(CARRIAGES, actuators, 10.0, friction=BARE_FRICTION, seed=5)
    return truth, made, excitation.period


def _measured(recording: rec.Recording, **options) -> gid.Experiment:
    """What the toolkit gets: t, quantized q and noisy tau."""
    return gid.Experiment.from_measurements(recording.t, recording.q, recording.tau, **options)


def _errors(result, truth: dict[str, float], names) -> dict[str, float]:
    return {n: result.params[n] / truth[n] - 1.0 for n in names}


# -- acceptance 1 ---------------------------------------------------------------------------------
def test_known_carriage_masses(gantry3, recordings):
    """Carriage masses known (weighed): the four masses within 3 % (physical estimate), friction
    within 5 %, and on the validation recording a fit within 2 points of the noise ceiling."""
    truth, made, period = recordings
    train, validation = _measured(made["train"]), _measured(made["validation"])
    result = gid.identify(gantry3, train, method="physical", friction=FRICTION, known=CARRIAGES)
    masses = _errors(result, truth, MASSES)
    assert max(map(abs, masses.values())) < 0.03, masses
    friction = _errors(result, CONNECTED_FRICTION, CONNECTED_FRICTION)
    assert max(map(abs, friction.values())) < 0.05, friction
    fits = np.array(list(result.validate(validation).values()))
    ceiling = noise_ceiling(made["validation"], validation)
    assert (fits > ceiling - 2.0).all(), (fits, ceiling)
    assert (fits < ceiling + 0.5).all()  # no fit of the noise itself
    assert set(MASSES) <= set(result.identifiable) and not set(CARRIAGES) & set(result.identifiable)
    report = result.report()
    assert "Known (fixed, not estimated): ma1 = 5.4 kg, ma2 = 6.1 kg, ma3 = 6.8 kg." in report
    assert "| mp | kg | 11.79 |" in report and "| identified |" in report


# -- acceptance 2 ---------------------------------------------------------------------------------
@pytest.mark.parametrize("how", ["trimmed", "periodic"])
def test_a_cut_that_starts_and_ends_in_motion(gantry3, recordings, how):
    """A cut out of a steady periodic run (twelve whole periods, starting at 3.37 s, in motion
    at both ends): rates within 1 % RMS of the exact ones on every sample kept, and the masses
    within 3 %. ``trimmed``: filtered, the settling samples dropped; ``periodic``: the periods
    averaged and differentiated in the frequency domain."""
    truth, made, period = recordings
    piece = rec.cut(made["steady"], 3.37, 3.37 + 12 * period)
    assert np.abs(piece.qd[0]).max() > 0.1 and np.abs(piece.qd[-1]).max() > 0.1  # in motion at both ends
    options = {"period": period} if how == "periodic" else {}
    data = _measured(piece, **options)
    kept = np.searchsorted(piece.t, data.t)
    np.testing.assert_allclose(piece.t[kept], data.t, rtol=0, atol=1e-12)
    for name in ("qd", "qdd"):
        exact = getattr(piece, name)[kept]
        rms = np.sqrt(np.mean((getattr(data, name) - exact) ** 2, axis=0) / np.mean(exact**2, axis=0))
        assert (rms < 0.01).all(), (name, rms)
    if how == "trimmed":
        settle = gid.settling_samples(1000.0, gid.CUTOFF_HZ)
        assert data.samples == piece.samples - 2 * settle
    else:
        assert data.samples == int(period * 1000)
    result = gid.identify(gantry3, data, method="physical", friction=FRICTION, known=CARRIAGES)
    masses = _errors(result, truth, MASSES)
    assert max(map(abs, masses.values())) < 0.03, masses


def test_without_trimming_the_ends_the_rates_are_wrong(recordings):
    """What the trimming removes: the filter's and the differences' end effects (m/s², where the
    kept samples are right to 1e-4)."""
    piece = rec.cut(recordings[1]["steady"], 3.37, 3.37 + 2 * recordings[2])
    import scipy.signal

    sos = scipy.signal.butter(4, gid.CUTOFF_HZ, fs=1000.0, output="sos")
    qdd = np.gradient(np.gradient(scipy.signal.sosfiltfilt(sos, piece.q, axis=0), piece.t, axis=0), piece.t, axis=0)
    scale = np.sqrt(np.mean(piece.qdd**2))
    assert np.abs(qdd - piece.qdd)[:20].max() > 0.5 * scale  # the first samples' q̈ is off by half its RMS


# -- acceptance 3 ---------------------------------------------------------------------------------
def test_a_disconnected_run_separates_the_carriage_masses(gantry3, recordings):
    """A connected and a disconnected run, nothing known: carriage masses within 3 %, the other
    masses within 4 %; friction per kind of run, σ and fit per run."""
    truth, made, period = recordings
    bare = _measured(made["bare"])
    bare = gid.Experiment(bare.q, bare.qd, bare.qdd, bare.tau, bare.t, disconnected=True, name="bare")
    runs = [_measured(made["train"]), bare]
    result = gid.identify(gantry3, runs, method="physical", friction=FRICTION)
    carriages = _errors(result, truth, CARRIAGES)
    assert max(map(abs, carriages.values())) < 0.03, carriages
    masses = _errors(result, truth, MASSES)
    assert max(map(abs, masses.values())) < 0.04, masses
    bare_friction = {f"{k}_disconnected": v for k, v in BARE_FRICTION.items() if not k.startswith("Fo")}
    errors = _errors(result, bare_friction, bare_friction)
    assert max(map(abs, errors.values())) < 0.05, errors
    assert [(r.name, r.kind) for r in result.runs] == [("run 1", "connected"), ("bare", "disconnected")]
    assert all(min(r.fit.values()) > 90.0 and max(r.sigma.values()) > 0 for r in result.runs)
    assert {"ma1", "ma2", "ma3", "mp"} <= set(result.identifiable)  # the disconnected run separates them


# -- acceptance 4 ---------------------------------------------------------------------------------
def test_unknown_carriage_masses_are_told_honestly(gantry3, recordings):
    """Carriage masses unknown, no disconnected run: every parameter reported identifiable is
    within 5 % of the truth, and the platform mass (which regroups with them) is not among them."""
    truth, made, period = recordings
    result = gid.identify(gantry3, _measured(made["train"]), method="wls", friction=FRICTION)
    assert "mp" not in result.identifiable and not set(CARRIAGES) & set(result.identifiable)
    assert result.identifiable  # friction is still identified
    everything = truth | CONNECTED_FRICTION
    errors = _errors(result, everything, result.identifiable)
    assert max(map(abs, errors.values())) < 0.05, errors
    assert {"ma1", "ma2", "ma3"} <= set(result.structure.in_combinations)
    report = result.report()
    assert "The actuator masses ma1, ma2, ma3 regroup with the masses" in report
    assert "disconnected=True" in report


def test_the_reported_sigma_holds_over_noise_draws(gantry3, recordings):
    """Issue 39: 20 noise draws of the training recording (``helpers.noise_draws``), carriage
    masses unknown: the z-scores of the claimed parameters spread by 0.8–1.25 and exceed 3 in at
    most 1 % of the cases (the spread: the RMS of every z-score about the truth, 20 draws being
    too few for one parameter's)."""
    truth, made, period = recordings
    z = noise_draws(gantry3, made["train"], truth | CONNECTED_FRICTION, FRICTION, _measured)
    assert z.shape[1] >= 9  # friction and offsets of every actuator at least
    spread = np.sqrt(np.mean(z**2))  # about the truth: a bias counts as spread
    assert 0.8 < spread < 1.25, (spread, np.sqrt(np.mean(z**2, axis=0)).round(2))
    assert np.mean(np.abs(z) > 3.0) <= 0.01, np.abs(z).max(axis=0)


# -- acceptance 5 ---------------------------------------------------------------------------------
def test_static_data_are_refused(gantry3):
    """The machine holding still (one recording at one pose, or three recordings at three poses):
    no inertial parameter can be identified; the toolkit says so (a ValueError naming what is
    missing) instead of a confident number."""
    poses = np.array([[0.6, 0.2, 0.95], [1.2, 0.4, 1.1], [1.5, 0.3, 1.0]])
    runs = []
    for k, pose in enumerate(poses):
        x = np.repeat(pose[None, :], 1500, axis=0)
        q = np.round(gantry3.inverse_kinematics(x) / 1e-6) * 1e-6
        tau = gantry3.inverse_dynamics(x, np.zeros_like(x), np.zeros_like(x))  # gravity only
        tau = tau * (1.0 + 0.02 * np.random.default_rng(k).standard_normal(tau.shape))
        runs.append(gid.Experiment.from_measurements(np.arange(len(x)) * 1e-3, q, tau))
    for data in (runs[0], runs):
        for friction in (None, FRICTION):
            with pytest.raises(ValueError, match=r"^data: .*(no effect on the recorded forces|does not excite)"):
                gid.identify(gantry3, data, friction=friction)


def test_barely_moving_data_identify_nothing_inertial(gantry3, recordings):
    """A 1 mm wiggle: the estimate is returned, but nothing inertial is called identifiable."""
    geom = mech.Geometry.load()
    truth = recordings[0]
    wiggle = rec.ramped_trajectory(
        [1.0, 0.3, 1.0], np.full((3, 1), 1e-3), [[0.7], [0.9], [1.1]], np.zeros((3, 1)), 1.0, 6.0
    )
    run = rec.record(geom, truth, wiggle, 6.0, friction=CONNECTED_FRICTION, seed=7)
    result = gid.identify(gantry3, _measured(run), friction=FRICTION)
    inertial = set(gantry3.params)
    assert not inertial & set(result.identifiable), result.identifiable
    assert "Not identifiable (alone) from these data" in result.report()


# -- acceptance 6 ---------------------------------------------------------------------------------
def test_the_5dof_machine_with_actuator_masses_noise_free():
    """Noise-free reference data of the 5-DOF machine with all five actuator masses (on this
    machine the platform's rotations separate them from the link masses: each is a base
    parameter of its own): ma1..ma5 each to 1e-8 of its value, and every base parameter to 1e-8
    of the forces by its effect (its error times its column's RMS over the RMS force) — the
    reference's own finite differences are good to ~1e-10, which a parameter as faint as the
    short link's axial inertia (1e-4 of the forces) cannot beat relative to its own size."""
    m = gt.Gantry5()
    geom = mech.Geometry.load()
    rng = np.random.default_rng(21)
    truth = {k: v * rng.uniform(0.9, 1.1) for k, v in m.params.items()}
    truth.update(mpcx=0.04, mpcy=0.03, mpcz=-0.1, ma1=5.4, ma2=6.1, ma3=6.8, ma4=2.2, ma5=2.6)
    box = [m.workspace[a] for a in ("x", "y", "z", "rx", "rz")]
    path = rec.RampedTrajectory.random(rng, box, 20.0, ramp=1.0, terms=2, amplitude=(0.03, 0.06), frequency=(0.3, 1.5))
    run = rec.record(geom, truth, path, 20.0, rate=200.0, quantum=0.0, noise=0.0, telescopic=True, h=4e-3)
    exact = gid.Experiment(run.q_exact, run.qd, run.qdd, run.tau_rigid, run.t)
    base = gid.structural_base(m)
    masses = [f"ma{i}" for i in range(1, 6)]
    assert set(masses) <= set(base.identifiable_alone)
    result = gid.identify(m, exact, base=base)
    true_base = base.values([truth[n] for n in base.names])
    error = np.abs(result.base_values - true_base)
    for name in masses:
        k = result.base.index(name)
        assert error[k] < 1e-8 * true_base[k], name
    columns = base.reduce(gid.regression(m, exact).Y).reshape(-1, base.rank)
    effect = error * np.sqrt(np.mean(columns**2, axis=0)) / np.sqrt(np.mean(exact.tau**2))
    assert effect.max() < 1e-8, dict(zip(result.base, effect))
    assert (error / np.abs(true_base)).max() < 1e-6


# -- the command line -------------------------------------------------------------------------------
def test_identify_command_with_validation_disconnected_and_known(gantry3, recordings, tmp_path, capsys):
    """``gtau identify train.csv --validate other.csv --disconnected bare.csv --known known.toml``
    gives the report of the same estimate through the API."""
    truth, made, period = recordings
    files = {name: rec.write_csv(made[name], tmp_path / f"{name}.csv") for name in ("train", "validation", "bare")}
    known = tmp_path / "known.toml"
    known.write_text("[known]\nma1 = 5.4\n")
    argv = ["identify", str(files["train"]), "--validate", str(files["validation"])]
    argv += ["--disconnected", str(files["bare"]), "--known", str(known), "--friction", FRICTION, "--method", "wls"]
    assert cli.main([*argv, "-o", str(tmp_path / "report.md")]) == 0
    text = (tmp_path / "report.md").read_text()
    runs = [
        gid.load_experiment(files["train"], 3),
        gid.load_experiment(files["bare"], 3, disconnected=True),
    ]
    expected = gid.identify(gantry3, runs, method="wls", friction=FRICTION, known={"ma1": 5.4})
    assert text.startswith(expected.report())
    validation = expected.validate(gid.load_experiment(files["validation"], 3))
    assert (
        f"Validation fit ({files['validation']}): " + ", ".join(f"{a} {v:.2f} %" for a, v in validation.items()) in text
    )
    assert (
        "| validation.csv |" not in text
        and "| train.csv | connected |" in text
        and "| bare.csv | disconnected |" in text
    )
    known.write_text("[known]\nmass = 5.4\n")
    assert cli.main(argv) == 2
    assert "known: unknown parameter(s) mass" in capsys.readouterr().err
