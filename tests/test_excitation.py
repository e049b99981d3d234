"""Excitation runs a real axis can command: from rest at the centre, a smooth ramp-in, whole
periods of the optimized Fourier series, a ramp-out to rest; the limits, the box and the
inverse kinematics over the whole run; the optimiser's progress; ``gtau excite --periods``.

One small design (2 s period, 2 harmonics, 2 starts) serves the whole file; the CLI is run
with the same settings, so its table is checked against the API's run of that design."""

from __future__ import annotations

import dataclasses

import numba
import numpy as np
import pytest

import gtau_runtime as gt
from gtau_runtime import cli, tables
from gtau_runtime import identification as gid
from gtau_runtime.identification import excitation as ex

SETTINGS = {"period": 2.0, "harmonics": 2, "starts": 2, "seed": 0}
CLI_SETTINGS = ["--period", "2", "--harmonics", "2", "--starts", "2", "--seed", "0"]
PERIODS = 3


@pytest.fixture(scope="module")
def design():
    """(machine, trajectory, progress calls, run of PERIODS periods with the automatic ramp)."""
    m = gt.Gantry3()
    calls = []
    threads = numba.get_num_threads()
    trajectory = gid.excitation.optimize(m, **SETTINGS, progress=lambda *args: calls.append(args))
    assert numba.get_num_threads() == threads  # the optimiser's one Numba thread is given back
    return m, trajectory, calls, trajectory.run(periods=PERIODS)


def test_the_run_starts_and_ends_at_rest_at_the_centre(design):
    m, trajectory, _, run = design
    assert run.periods == PERIODS and run.ramp > 0
    assert run.duration == pytest.approx(2 * run.ramp + PERIODS * trajectory.period, abs=1e-12)
    ends = np.array([0.0, run.duration, -1.0, run.duration + 1.0])  # and at rest before and after
    x, xd, xdd = run.task(ends)
    np.testing.assert_allclose(x, np.tile(trajectory.centre, (4, 1)), rtol=0, atol=1e-12)
    assert np.abs(xd).max() <= 1e-12 and np.abs(xdd).max() <= 1e-12
    q, qd, qdd = run.sample(ends)
    np.testing.assert_allclose(q, m.inverse_kinematics(np.tile(trajectory.centre, (4, 1))), atol=1e-12)
    assert np.abs(qd).max() <= 1e-12 and np.abs(qdd).max() <= 1e-12
    t = run.times(1000.0)
    assert t[0] == 0.0 and t[-1] == pytest.approx(run.duration, abs=1e-12) and (np.diff(t) > 0).all()


def test_the_steady_part_is_the_periodic_series_exactly(design):
    _, trajectory, _, run = design
    start, end = run.steady
    assert start == run.ramp and end == pytest.approx(run.ramp + PERIODS * trajectory.period, abs=1e-12)
    t = np.linspace(start, end, 4001)
    for got, expected in zip(run.task(t), trajectory.task(t - run.ramp)):
        np.testing.assert_array_equal(got, expected)
    # whole periods in phase: the steady part begins and ends where the series begins
    for got, expected in zip(run.task(np.array([start, end])), trajectory.task(np.zeros(2))):
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)


def test_the_ramps_join_smoothly(design):
    """x, ẋ, ẍ continuous where the ramps meet the steady part (the septic window's w' = w'' = 0)."""
    _, _, _, run = design
    w, w1, w2 = ex.smoothstep(np.array([0.0, 1.0]))
    np.testing.assert_array_equal(w, [0.0, 1.0])
    np.testing.assert_array_equal(np.abs(np.concatenate([w1, w2])), 0.0)
    for junction in run.steady:
        before, after = run.task(np.array([junction - 1e-7])), run.task(np.array([junction + 1e-7]))
        for b, a in zip(before, after):
            assert np.abs(a - b).max() < 1e-5


def test_limits_box_and_inverse_kinematics_hold_over_the_whole_run(design):
    """On a 1 kHz grid over ramp-in, the periods and ramp-out (and on the 0.5 ms grid offset by
    a quarter step, between the check's own samples)."""
    m, trajectory, _, run = design
    box = np.array([m.workspace[a] for a in "xyz"]) + [[0.03, -0.03]]
    np.testing.assert_allclose(trajectory.box, box, atol=1e-15)
    for t in (run.times(1000.0), np.arange(1.25e-4, run.duration, ex.RAMP_STEP)):
        x, xd, xdd = run.task(t)
        assert np.abs(xd).max() <= 1.0 and np.abs(xdd).max() <= 10.0
        assert ((x >= box[:, 0]) & (x <= box[:, 1])).all()
    t = run.times(1000.0)
    x = run.task(t)[0]
    q, qd, qdd = run.sample(t)
    np.testing.assert_allclose(m.forward_kinematics(q), x, atol=1e-10)
    ramp = t < run.ramp  # the ramp moves: it is not standing still
    assert np.abs(qd[ramp]).max() > 0.1 * np.abs(qd).max()


def test_a_given_ramp_is_kept_or_named_too_short(design):
    _, trajectory, _, run = design
    longer = trajectory.run(periods=1, ramp=run.ramp + 0.5)
    assert longer.ramp == run.ramp + 0.5 and longer.duration == pytest.approx(2 * longer.ramp + trajectory.period)
    with pytest.raises(
        ValueError, match=r"^ramp: 0.05 s is too short: the (velocity|acceleration) limit of axis [xyz] "
    ):
        trajectory.run(periods=1, ramp=0.05)


@pytest.mark.parametrize("periods", [0, -1, 1.5, True])
def test_bad_periods_are_named(design, periods):
    with pytest.raises(ValueError, match=r"^periods: expected a whole number of periods >= 1"):
        design[1].run(periods=periods)


@pytest.mark.parametrize("ramp", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_ramps_are_named(design, ramp):
    with pytest.raises(ValueError, match=r"^ramp: expected a positive duration in s"):
        design[1].run(periods=1, ramp=ramp)


def test_limits_the_series_itself_breaks_are_named(design):
    """A design whose steady part breaks the limits asked for: no ramp can help."""
    _, trajectory, _, _ = design
    peaks = np.abs(trajectory.task(np.arange(0.0, trajectory.period, 1e-3))[2]).max(axis=0)
    strict = dataclasses.replace(trajectory, acceleration=0.5 * peaks)
    with pytest.raises(ValueError, match=r"^limits: the periodic series itself breaks them, no ramp can help: the "):
        strict.run(periods=1)


def test_ramps_that_cannot_keep_the_limits_are_named(design, monkeypatch):
    monkeypatch.setattr(ex, "MAX_RAMP_PERIODS", 0.05)  # ramps of at most 0.1 s
    with pytest.raises(ValueError, match=r"^ramp: no ramp up to 0.1 s \(0.05 periods\) keeps the limits: the "):
        design[1].run(periods=1)


def test_a_trajectory_built_by_hand_ramps_within_its_own_peaks(design):
    """No limits given: the ramps stay within 1 % above the steady part's peaks."""
    m, trajectory, _, _ = design
    bare = ex.FourierTrajectory(m, trajectory.centre, trajectory.coefficients, trajectory.period)
    run = bare.run(periods=2)
    steady = trajectory.task(np.arange(0.0, trajectory.period, 1e-3))
    x, xd, xdd = run.task(run.times(1000.0))
    assert (np.abs(xd).max(axis=0) <= np.abs(steady[1]).max(axis=0) * 1.0101).all()
    assert (np.abs(xdd).max(axis=0) <= np.abs(steady[2]).max(axis=0) * 1.0101).all()
    np.testing.assert_array_equal(bare.run(periods=2, ramp=run.ramp).task(run.steady)[0], run.task(run.steady)[0])


def test_progress_is_reported_per_iteration_with_the_best_so_far(design):
    _, trajectory, calls, _ = design
    assert {c[0] for c in calls} == {0, 1}
    for start in (0, 1):
        iterations = [c[1] for c in calls if c[0] == start]
        assert iterations == list(range(1, len(iterations) + 1))
    conditions = np.array([c[2] for c in calls])
    assert (conditions >= 1).all() and np.isfinite(conditions).all()
    first_best = [c[2] for c in calls if c[0] == 0][-1]
    assert all(c[2] <= first_best for c in calls if c[0] == 1)  # the best so far never rises
    assert calls[-1][2] == pytest.approx(trajectory.condition, rel=1e-12)


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_periods_writes_the_run_from_rest_to_rest(tmp_path, capsys, design):
    m, trajectory, _, _ = design
    path = tmp_path / "run.npz"
    code, out, err = run_cli(capsys, "excite", "-o", str(path), *CLI_SETTINGS, "--periods", "2", "--rate", "200")
    assert code == 0 and "scaled condition number" in out and "run from rest: ramp-in" in out
    assert "gtau excite: start 1/2, iteration 1: best scaled condition number" in err
    assert "gtau excite: start 2/2, iteration 1:" in err
    run = trajectory.run(periods=2)
    assert f"2 period(s) over [{run.steady[0]:g}, {run.steady[1]:g}] s" in out
    units = {
        "t": "s",
        **{a: "m" for a in "XYZ"},
        **{f"{a}d": "m/s" for a in "XYZ"},
        **{f"q{i}": "m" for i in (1, 2, 3)},
    }
    columns = tables.read_columns(path, units)
    t = columns["t"]
    np.testing.assert_allclose(t, run.times(200.0), rtol=0, atol=1e-12)
    assert t[-1] == pytest.approx(run.duration) and len(t) == round(run.duration * 200) + 1
    x = np.column_stack([columns[a] for a in "XYZ"])
    xd = np.column_stack([columns[f"{a}d"] for a in "XYZ"])
    np.testing.assert_allclose(x, run.task(t)[0], rtol=0, atol=1e-12)
    for row in (0, -1):
        np.testing.assert_allclose(x[row], trajectory.centre, rtol=0, atol=1e-12)
        assert np.abs(xd[row]).max() <= 1e-12
    q = np.column_stack([columns[f"q{i}"] for i in (1, 2, 3)])
    np.testing.assert_allclose(q, m.inverse_kinematics(x), atol=1e-12)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--periods", "0"], "gtau excite: error: --periods must be at least 1, got 0"),
        (["--periods", "-2"], "gtau excite: error: --periods must be at least 1, got -2"),
        (["--ramp", "-1"], "gtau excite: error: --ramp must be a positive number of seconds, got -1.0"),
        (["--periods", "2", "--ramp", "0"], "gtau excite: error: --ramp must be a positive number of seconds, got 0.0"),
        (["--periods", "two"], "gtau excite: error: argument --periods: invalid int value: 'two'"),
        (["--rate", "0"], "gtau excite: error: --rate must be a positive number of Hz, got 0.0"),
    ],
)
def test_cli_bad_run_options_exit_2_with_one_line(tmp_path, capsys, argv, message):
    code, out, err = run_cli(capsys, "excite", "-o", str(tmp_path / "run.csv"), *argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "run.csv").exists()


def test_cli_too_short_a_ramp_is_named(tmp_path, capsys):
    argv = ["excite", "-o", str(tmp_path / "run.csv"), *CLI_SETTINGS, "--periods", "1", "--ramp", "0.05"]
    code, _, err = run_cli(capsys, *argv)
    assert code == 2 and err.splitlines()[-1].startswith("gtau excite: error: ramp: 0.05 s is too short: the ")
    assert not (tmp_path / "run.csv").exists()
