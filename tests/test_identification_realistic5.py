"""Identification of the 5-DOF machine on recordings as it makes them (issue 39's acceptance),
and a Monte Carlo check of its reported σ (the 3-DOF one is in ``test_identification_realistic.py``).

The data come from the independent reference mechanics (``tests/reference``; never the kernels
under test): the 5-DOF machine at parameters 5–20 % off nominal with a tool on the platform,
carriages of 5.4–6.8 kg and telescopic actuators of 1.6 and 2.5 kg, Coulomb friction with its
true sign, viscous friction and force offsets; 1 kHz, encoders quantized to 1 µm, 2 % force
noise. The training run is a smooth multisine in X, Y, Z, rX, rZ (40 s, from rest to rest)
during which the telescopic actuators move slowly, as they do on the machine (±3 cm, under
0.1 m/s, 5–10 % of the samples below 2 mm/s); 15 s of other sines validate, and a 10 s run
with the Tau structure disconnected separates the actuator masses. Only ``t, q, tau`` reach
the toolkit.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import noise_ceiling, noise_draws

import gtau_runtime as gt
from gtau_runtime import identification as gid

try:  # tests/ is on sys.path under pytest's default (prepend) import mode
    from reference import mechanics as mech
    from reference import recording as rec
except ImportError:  # run from the repository root, or tests/ is a package
    from tests.reference import mechanics as mech
    from tests.reference import recording as rec

FRICTION = "coulomb+viscous+offset"
MASSES = ("mp", "ms", "ml", "mt")
ACTUATORS = {"ma1": 5.4, "ma2": 6.1, "ma3": 6.8, "ma4": 1.6, "ma5": 2.5}  # kg, reflected
CONNECTED_FRICTION = {"Fv1": 22.0, "Fv2": 28.0, "Fv3": 33.0, "Fv4": 45.0, "Fv5": 38.0}  # N·s/m
CONNECTED_FRICTION |= {"Fc1": 7.0, "Fc2": 8.5, "Fc3": 6.2, "Fc4": 5.0, "Fc5": 4.2}  # N
CONNECTED_FRICTION |= {"Fo1": 12.0, "Fo2": -15.0, "Fo3": 18.0, "Fo4": 3.0, "Fo5": -2.5}  # N
BARE_FRICTION = {"Fv1": 15.0, "Fv2": 18.0, "Fv3": 21.0, "Fv4": 30.0, "Fv5": 26.0}
BARE_FRICTION |= {"Fc1": 4.5, "Fc2": 5.5, "Fc3": 4.0, "Fc4": 3.2, "Fc5": 2.8}
BARE_FRICTION |= {"Fo1": 3.0, "Fo2": -4.0, "Fo3": 2.5, "Fo4": 1.0, "Fo5": -1.5}  # the actuators alone rub less
SLIDING = [f"{p}{i}" for p in ("Fv", "Fc") for i in range(1, 6)]
"""The friction coefficients the acceptance names: viscous and Coulomb of every actuator."""


def _multisine(machine: gt.Gantry5, seed: int, duration: float) -> rec.RampedTrajectory:
    """Three sines per task coordinate (0.1–0.9 Hz) about the workspace's centre, faded in from
    rest and out to rest over 1 s: X ±0.53 m, Y ±0.21 m, Z ±0.13 m, rX and rZ ±0.14 rad."""
    rng = np.random.default_rng(seed)
    box = np.array([machine.workspace[a] for a in ("x", "y", "z", "rx", "rz")])
    amplitude = np.array([[0.3, 0.15, 0.08], [0.12, 0.06, 0.03], [0.07, 0.04, 0.02], [0.07, 0.04, 0.03]])
    amplitude = np.vstack([amplitude, amplitude[-1]])
    frequency = np.sort(rng.uniform(0.1, 0.9, (5, 3)), axis=1)
    phase = rng.uniform(0.0, 2 * np.pi, (5, 3))
    return rec.ramped_trajectory(box.mean(axis=1), amplitude, frequency, phase, 1.0, duration)


@pytest.fixture(scope="module")
def gantry5() -> gt.Gantry5:
    return gt.Gantry5()


@pytest.fixture(scope="module")
def recordings5(gantry5):
    """(truth, recordings): ``train`` (40 s multisine), ``validation`` (15 s of others) and
    ``bare`` (10 s, the Tau structure disconnected, every actuator moving alone)."""
    geom = mech.Geometry.load()
    truth = rec.realistic_parameters(gantry5.params, ACTUATORS)
    made = {
        name: rec.record(
            geom,
            truth,
            _multisine(gantry5, seed, duration),
            duration,
            friction=CONNECTED_FRICTION,
            seed=seed,
            telescopic=True,
        )
        for name, seed, duration in (("train", 1, 40.0), ("validation", 2, 15.0))
    }
    rng = np.random.default_rng(4)
    amplitude = np.vstack([rng.uniform(0.1, 0.25, (3, 3)), rng.uniform(0.005, 0.012, (2, 3))])
    actuators = rec.ramped_trajectory(
        [1.0, 1.0, 1.0, 0.9, 0.9], amplitude, rng.uniform(0.3, 1.5, (5, 3)), rng.uniform(0, 6.3, (5, 3)), 1.0, 10.0
    )
    made["bare"] = rec.disconnected_record(ACTUATORS, actuators, 10.0, friction=BARE_FRICTION, seed=5)
    return truth, made


def _measured(recording: rec.Recording, disconnected: bool = False) -> gid.Experiment:
    """What the toolkit gets: t, quantized q and noisy tau."""
    return gid.Experiment.from_measurements(recording.t, recording.q, recording.tau, disconnected=disconnected)


def _errors(result, truth: dict[str, float], names) -> dict[str, float]:
    return {n: round(result.params[n] / truth[n] - 1.0, 5) for n in names}


def test_the_recording_is_realistic(recordings5):
    """The telescopic actuators move slowly (±3 cm, peak under 0.1 m/s, 5–10 % of the samples
    below 2 mm/s), the carriages fast; the rates' noise the toolkit estimates from q is the
    noise its filtered rates have (within 20 %)."""
    truth, made = recordings5
    train = made["train"]
    slow = np.mean(np.abs(train.qd) < 2e-3, axis=0)
    assert (np.ptp(train.q[:, 3:], axis=0) < 0.07).all() and (np.abs(train.qd[:, 3:]).max(axis=0) < 0.1).all()
    assert ((slow[3:] > 0.05) & (slow[3:] < 0.1)).all(), slow
    assert (np.abs(train.qd[:, :3]).max(axis=0) > 1.0).all()
    data = _measured(train)
    kept = np.searchsorted(train.t, data.t)
    actual = np.sqrt(np.mean((data.qd - train.qd[kept]) ** 2, axis=0))
    np.testing.assert_allclose(data.velocity_noise, actual, rtol=0.2)


def test_known_actuator_masses(gantry5, recordings5):
    """Actuator masses known: the masses within 3 % and every viscous and Coulomb coefficient
    within 5 % (physical estimate); on the validation run a fit within 1 point of the noise
    ceiling on every actuator."""
    truth, made = recordings5
    train, validation = _measured(made["train"]), _measured(made["validation"])
    result = gid.identify(gantry5, train, method="physical", friction=FRICTION, known=ACTUATORS)
    masses = _errors(result, truth, MASSES)
    assert max(map(abs, masses.values())) < 0.03, masses
    friction = _errors(result, CONNECTED_FRICTION, SLIDING)
    assert max(map(abs, friction.values())) < 0.05, friction
    fits = np.array(list(result.validate(validation).values()))
    ceiling = noise_ceiling(made["validation"], validation)
    assert (fits > ceiling - 1.0).all(), (fits, ceiling)
    assert (fits < ceiling + 0.5).all()  # no fit of the noise itself


def test_a_disconnected_run_separates_the_actuator_masses(gantry5, recordings5):
    """A connected and a disconnected run, nothing known: the five actuator masses within 3 %,
    the other masses within 4 %."""
    truth, made = recordings5
    runs = [_measured(made["train"]), _measured(made["bare"], disconnected=True)]
    result = gid.identify(gantry5, runs, method="physical", friction=FRICTION)
    actuators = _errors(result, truth, ACTUATORS)
    assert max(map(abs, actuators.values())) < 0.03, actuators
    masses = _errors(result, truth, MASSES)
    assert max(map(abs, masses.values())) < 0.04, masses


def _claims(result, truth: dict[str, float]) -> dict[str, tuple[float, float]]:
    """Each parameter ``result`` calls identifiable -> (relative error, z-score by its σ)."""
    out = {}
    for name in result.identifiable:
        k = result.base.index(name)
        error = result.base_values[k] - truth[name]
        out[name] = (error / truth[name], error / result.base_std[k])
    return out


def test_nothing_known_claims_only_what_holds(gantry5, recordings5):
    """No disconnected run, nothing known: every parameter called identifiable is within 3σ (σ
    as reported) and within 5 % of the truth — the telescopic actuators' friction among them.
    With the Coulomb width fixed at 1 mm/s instead of the one from the rates' noise, Fv4 and Fv5
    come out 8–9 % low: the stability check finds them moved by the width and claims neither."""
    truth, made = recordings5
    everything = truth | CONNECTED_FRICTION
    train = _measured(made["train"])
    result = gid.identify(gantry5, train, method="wls", friction=FRICTION)
    claims = _claims(result, everything)
    assert {"Fv4", "Fv5", "Fc4", "Fc5"} <= set(claims), sorted(claims)
    assert all(abs(error) < 0.05 and abs(z) < 3.0 for error, z in claims.values()), claims
    assert result.covariance_kind == "newey-west" and len(result.alternatives) == 4
    fixed = gid.identify(gantry5, train, method="wls", friction=FRICTION, coulomb_width=gid.COULOMB_VELOCITY)
    for name in ("Fv4", "Fv5"):
        k = fixed.base.index(name)
        assert fixed.base_values[k] < 0.95 * CONNECTED_FRICTION[name]  # the bias the width causes
        assert name in fixed.unstable and name not in fixed.identifiable
    report = result.report()
    assert "σ: Newey–West (used)" in report and "Coulomb smooth-sign width" in report


def test_the_reported_sigma_holds_over_noise_draws(gantry5, recordings5):
    """20 noise draws of the realistic training recording (``helpers.noise_draws``): the
    z-scores of the claimed parameters spread by 0.8–1.25 and exceed 3 in at most 1 % of the
    cases (the 3-DOF machine's: ``test_identification_realistic.py``)."""
    truth, made = recordings5
    z = noise_draws(gantry5, made["train"], truth | CONNECTED_FRICTION, FRICTION, _measured)
    assert z.shape[1] >= 15  # friction and offsets of every actuator at least
    spread = np.sqrt(np.mean(z**2))  # about the truth: a bias counts as spread
    assert 0.8 < spread < 1.25, (spread, np.sqrt(np.mean(z**2, axis=0)).round(2))
    assert np.mean(np.abs(z) > 3.0) <= 0.01, np.abs(z).max(axis=0)
