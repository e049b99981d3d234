"""issue 37: the identification, calibration, export and simulation entry points (items 10, 11,
12 and the MJCF read-back): one test per finding, each a one-line ``ValueError`` naming the
argument (or the file) where there was another exception, numpy's own message, a warning-only
acceptance, a non-finite result or gigabytes of memory.

The machines are the numpy backend's where the kernels do not matter (nothing to compile); the
simulation needs the Numba kernels."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is first imported (test_export_mujoco.py does so too)

import contextlib
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

import gtau_runtime as gt
from gtau_runtime import calibration, cli, tables
from gtau_runtime import identification as gid
from gtau_runtime.identification import data as gid_data

MEGABYTE = 1 << 20


@pytest.fixture(scope="module")
def m() -> gt.Gantry3:
    return gt.Gantry3(backend="numpy")


@pytest.fixture(scope="module")
def run(m):
    """A 2 s multisine of the 3-DOF machine at 100 Hz (200 samples), exact forces."""
    t = np.arange(0.0, 2.0, 1e-2)
    centre = [0.5 * sum(m.workspace[a]) for a in "xyz"]
    path = gt.multisine(t, centre, (0.5, 0.2, 0.12))
    return gid.simulate(m, path.x, path.xd, path.xdd, t=t)


@contextlib.contextmanager
def _strict():
    """Every warning an error (a complex input cut to its real part warns and goes on)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def _peak(call) -> tuple[int, BaseException | None]:
    """(peak bytes traced by tracemalloc, the exception raised or None) of ``call()``."""
    tracemalloc.start()
    error = None
    try:
        call()
    except Exception as err:  # noqa: BLE001 - returned for the test to check
        error = err
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return peak, error


# -- item 10: the filter's settling is checked before it is computed -------------------------------------
def test_a_low_cutoff_is_refused_before_the_impulse_response_is_built():
    """cutoff 2e-4 Hz at 1 kHz: ``settling_samples`` built a 2e8-sample impulse response (3.5 GB)
    before the record's length was checked. Now a bound that costs nothing refuses it first."""
    t = np.arange(1000) * 1e-3
    q, tau = np.ones((1000, 3)), np.ones((1000, 3))
    peak, error = _peak(lambda: gid.Experiment.from_measurements(t, q, tau, cutoff=2e-4))
    assert peak < 2 * MEGABYTE, f"{peak / MEGABYTE:.1f} MB"
    assert isinstance(error, ValueError)
    message = str(error)
    assert message.startswith("cutoff: a 0.0002 Hz cutoff at 1000 Hz drops at least ")
    assert "the record needs more than " in message and "it has 1000" in message and "\n" not in message
    needed = int(message.split("needs more than ")[1].split()[0])
    assert needed > 2 * 0.95 * 3.9 * 1000 / 2e-4  # settling ~3.9 rate/cutoff at each end


def test_a_low_cutoff_on_the_command_line(m, tmp_path, capsys, monkeypatch):
    """``gtau identify --cutoff 2e-4`` on a short recording peaked at 3.5 GB; one line now, naming
    the file. (The machine is made beforehand: loading its kernel module traces some 250 MB.)"""
    monkeypatch.setattr(cli, "_machine", lambda args: m)
    t = np.arange(1000) * 1e-3
    columns = {"t": t, **{f"q{i}": np.full(1000, 1.0) for i in (1, 2, 3)}, **{f"tau{i}": t * i for i in (1, 2, 3)}}
    units = {"t": "s", **{f"q{i}": "m" for i in (1, 2, 3)}, **{f"tau{i}": "N" for i in (1, 2, 3)}}
    path = tables.write_table(tmp_path / "short.csv", columns, units)
    argv = ["identify", str(path), "--cutoff", "2e-4", "--backend", "numpy"]
    peak, error = _peak(lambda: pytest.fail("exit 0") if cli.main(argv) == 0 else None)
    err = capsys.readouterr().err
    assert error is None and peak < 8 * MEGABYTE, f"{peak / MEGABYTE:.1f} MB"
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "short.csv: cutoff: a 0.0002 Hz cutoff at 1000 Hz drops at least" in err and "it has 1000" in err


def test_settling_samples_allocates_a_bounded_chunk():
    """The impulse response is computed a chunk at a time: the same settling as one long
    response (checked against a chunk of 7 samples), memory independent of the cutoff, and a
    settling beyond ``MAX_SETTLING`` refused before anything is computed."""
    peak, error = _peak(lambda: gid.settling_samples(1000.0, 0.01))  # a 4e6-sample response
    assert error is None and peak < 4 * MEGABYTE, f"{peak / MEGABYTE:.1f} MB"
    peak, error = _peak(lambda: gid.settling_samples(1000.0, 2e-4))
    assert peak < MEGABYTE and isinstance(error, ValueError), f"{peak / MEGABYTE:.1f} MB"
    assert str(error).startswith("cutoff: a 0.0002 Hz cutoff at 1000 Hz settles over more than ")
    settle = gid.settling_samples(1000.0, 20.0)
    assert settle == 199  # README: 199 at 1 kHz and 20 Hz
    whole = gid.settling_samples(1000.0, 3.0)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(gid_data, "SETTLING_CHUNK", 7)
        assert gid.settling_samples(1000.0, 20.0) == settle
        assert gid.settling_samples(1000.0, 3.0) == whole


def test_settling_bound_is_below_the_settling():
    for rate, cutoff in [(1000.0, 20.0), (500.0, 20.0), (1000.0, 300.0), (1000.0, 2.0), (2000.0, 0.5), (10.0, 4.9)]:
        assert 2 <= gid_data.settling_bound(rate, cutoff) <= gid.settling_samples(rate, cutoff)
    assert gid_data.settling_bound(1000.0, 2.0) > 0.9 * gid.settling_samples(1000.0, 2.0)


def test_a_huge_decimation_factor_is_refused_before_its_filter_is_built(m, run):
    """``decimate=10**9``: its filter's settling (2.5e9·3.9 samples) was built before the length check."""
    peak, error = _peak(lambda: gid.regression(m, run, decimate=10**9))
    assert peak < 4 * MEGABYTE and isinstance(error, ValueError)
    assert str(error).startswith("decimate: 200 samples are too few to decimate by 1000000000")


# -- item 11: carriage_joints --------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("q", "message"),
    [
        (None, r"^q: expected real numbers, got dtype object"),
        (1.0, r"^q: expected shape \(3,\) or \(N, 3\) with N >= 1, got \(\)"),
        ([1.0, np.nan, 1.0], r"^q: sample 0 is not finite: \[1.0, nan, 1.0\]"),
        ([[1.0, 2.0, 3.0], [1.0, 2.0]], r"^q: expected shape \(3,\) or \(N, 3\) with N >= 1, got a ragged"),
        (np.zeros((0, 3)), r"^q: expected shape \(3,\) or \(N, 3\) with N >= 1, got \(0, 3\)"),
        (np.ones(3) + 0j, r"^q: expected real numbers, got dtype complex128"),
        (np.ones(5), r"^q: expected shape \(3,\) or \(N, 3\) with N >= 1, got \(5,\)"),
    ],
    ids=["None", "scalar", "NaN", "ragged", "empty batch", "complex", "5 entries"],
)
def test_carriage_joints_checks_q(m, q, message):
    """None gave NaN, a scalar was broadcast, NaN passed, a batch gave "inhomogeneous shape",
    (0, 3) an IndexError, complex input a warning only."""
    with _strict(), pytest.raises(ValueError, match=message):
        m.carriage_joints(q)


def test_carriage_joints_of_a_batch(m):
    """One sample (n,) gives (3,) per link, a batch (N, n) gives (N, 3) per link, row by row."""
    q = np.array([[1.9, 1.8, 1.9], [2.0, 1.85, 1.7]])
    batch = m.carriage_joints(q)
    for k in range(2):
        single = m.carriage_joints(q[k])
        for name, link in m.link_geometry.items():
            assert single[name].shape == (3,) and batch[name].shape == (2, 3)
            np.testing.assert_array_equal(batch[name][k], single[name])
            assert single[name][0] == q[k, link.track - 1] + m.encoder_offsets[link.track - 1] + link.carriage_offset
            assert tuple(single[name][1:]) == link.carriage


# -- item 12: identification and calibration -------------------------------------------------------------
def test_everything_known_says_nothing_is_left(m, run):
    """``known`` = every parameter: "cannot reshape array of size 0"."""
    with pytest.raises(ValueError, match=r"^known: every parameter of the estimate \(22\) is known: nothing is left"):
        gt.identify(m, run, known=dict(m.params))


@pytest.mark.parametrize("option", ["regularization", "cutoff", "period"])
def test_numbers_as_strings_are_named(m, run, option):
    """A string gave numpy's TypeError ("ufunc 'isfinite' not supported")."""
    expected = {
        "regularization": r"^regularization: expected a non-negative number at most 1e\+12, got str 'abc'$",
        "cutoff": r"^cutoff: expected a positive number of Hz, got str 'abc'$",
        "period": r"^period: expected a positive number of seconds, got str 'abc'$",
    }[option]
    with pytest.raises(ValueError, match=expected):
        if option == "regularization":
            gt.identify(m, run, method="physical", regularization="abc")
        else:
            gid.Experiment.from_measurements(run.t, run.q, run.tau, **{option: "abc"})


@pytest.mark.parametrize(
    "options, message",
    [
        ({"covariance": "hac"}, r"^covariance: expected one of newey-west, classical, got str 'hac'"),
        ({"stability": "yes"}, r"^stability: expected True or False, got str 'yes'"),
        ({"coulomb_width": -1e-3}, r"^coulomb_width: expected a width from 0 to 1000 m/s, or 3 of them"),
        ({"coulomb_width": [1e-3, 1e-3]}, r"^coulomb_width: expected a width from 0 to 1000 m/s, or 3 of them"),
        ({"coulomb_width": float("nan")}, r"^coulomb_width: expected a width from 0 to 1000 m/s"),
        ({"coulomb_width": "wide"}, r"^coulomb_width: expected a width in m/s, or 3 \(one per actuator\), got str"),
    ],
)
def test_the_friction_model_and_sigma_options_are_checked(m, run, options, message):
    """issue 39's options of ``identify``: a clear error naming the option."""
    with pytest.raises(ValueError, match=message):
        gt.identify(m, run, friction="coulomb+viscous", **options)


def test_a_coulomb_width_for_a_built_regression_is_refused(m, run):
    """A Regression has its friction columns already: another width cannot apply to it."""
    built = gid.regression(m, run, "coulomb")
    with pytest.raises(ValueError, match=r"^coulomb_width: run 1 is a Regression, built with its own width"):
        gt.identify(m, built, friction="coulomb", coulomb_width=1e-4)


def test_a_bad_velocity_noise_is_named(run):
    with pytest.raises(ValueError, match=r"^velocity_noise: expected 3 finite non-negative m/s"):
        gid.Experiment(run.q, run.qd, run.qdd, run.tau, velocity_noise=[1e-6, -1.0, 1e-6])


def test_identify_without_a_machine(run):
    """``identify(None, ...)``: AttributeError."""
    with pytest.raises(
        ValueError, match=r"^model: expected a gtau machine \(gt.Gantry3, gt.Gantry5\), got NoneType None"
    ):
        gt.identify(None, run)


def test_complex_motion_is_refused_not_cut(m, run, tmp_path):
    """Complex q was cut to its real part with a warning (Experiment, from_measurements, a tuple to identify)."""
    complex_q = run.q + 1e-3j
    message = r"^q: expected real numbers, got dtype complex128"
    with _strict():
        with pytest.raises(ValueError, match=message):
            gid.Experiment(complex_q, run.qd, run.qdd, run.tau)
        with pytest.raises(ValueError, match=message):
            gid.Experiment.from_measurements(np.arange(1000) * 1e-3, np.ones((1000, 3)) + 1j, np.ones((1000, 3)))
        with pytest.raises(ValueError, match=message):
            gt.identify(m, (complex_q, run.qd, run.qdd, run.tau))
        with pytest.raises(ValueError, match=r"^qd: expected real numbers, got dtype complex128"):
            gid.Experiment(run.q, run.qd + 0j, run.qdd, run.tau)
        np.savez(tmp_path / "complex.npz", t=run.t, q=complex_q, tau=run.tau)  # refused by the reader
        with pytest.raises(ValueError, match=r"complex.npz: array q is not numeric"):
            gid.load_experiment(tmp_path / "complex.npz", 3)
        with pytest.raises(ValueError, match=message):
            gt.calibrate(m, complex_q[:30], np.ones((30, 3)))


def test_a_known_value_beyond_any_machine(m, run):
    """``known ma1 = 1e300``: a fit of -inf % with overflow warnings."""
    with _strict():
        with pytest.raises(ValueError, match=r"^known.ma1: expected a number from 0 to 1e\+06 kg, got float 1e\+300"):
            gt.identify(m, run, known={"ma1": 1e300})
        with pytest.raises(ValueError, match=r"^known.mp: expected a number from 0 to 1e\+06 kg, got float -1.0"):
            gt.identify(m, run, known={"mp": -1.0})
        result = gt.identify(m, run, known={"mpcx": -0.5, "ma1": 0.0})  # first moments take either sign
    assert all(np.isfinite(v) for v in result.fit.values())


@pytest.mark.parametrize("value", [0.0, 3.5], ids=["all zero", "constant"])
def test_forces_without_information(m, run, value):
    """All-zero forces: a fit of NaN %; constant forces: -inf %; warnings only."""
    still = run.with_forces(np.full_like(run.tau, value))
    with _strict():
        with pytest.raises(
            ValueError, match=r"^data: run 1: the measured forces of q1 are constant .*carry no information"
        ):
            gt.identify(m, still)
        result = gt.identify(m, run)
        with pytest.raises(ValueError, match=r"^data: the measured forces of q1 are constant .*carry no information"):
            result.validate(still)


def test_a_nan_nominal_value(m, run):
    """A NaN physical ``nominal``: cvxpy's "Problem data contains NaN"."""
    with pytest.raises(ValueError, match=r"^nominal.mp: expected a finite number .*got float nan"):
        gt.identify(m, run, method="physical", regularization=1.0, nominal={"mp": float("nan")})


def test_numpy_scalars_are_numbers(m, run):
    """``sigma = np.float32(1e-5)`` was "not a positive number"; every number taken is a real
    scalar of Python or numpy (bool is not)."""
    design = calibration.design_poses(m, 12, noise=np.float32(1e-5), candidates=np.int64(60), exchanges=np.int32(20))
    x = m.forward_kinematics(design.q)
    result = gt.calibrate(
        m, design.q, x, sigma=np.float32(1e-5), reach=np.float64(0.05), max_std=np.float32(1e-3), orientation_sigma=1e-4
    )
    assert result.rms_after < 1e-9
    assert gt.identify(m, run, method="physical", regularization=np.float32(0.5)).method == "physical"
    with pytest.raises(ValueError, match=r"^sigma: expected a positive number \(m, rad\), got bool True"):
        gt.calibrate(m, design.q, x, sigma=True)


def test_more_poses_than_candidates(m):
    """``design_poses(m, 10**6)``: numpy's "Cannot take a larger sample than population"."""
    with pytest.raises(ValueError, match=r"^n: 1000000 poses cannot be chosen from 1000 candidate poses"):
        calibration.design_poses(m, 10**6)
    design = calibration.design_poses(m, 30, candidates=30)  # every candidate chosen: nothing to exchange
    assert design.x.shape == (30, 3)  # (numpy's "a cannot be empty unless no samples are taken")


# -- item 12: export and simulation ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def export():
    pytest.importorskip("mujoco", reason="the MuJoCo export needs mujoco: pip install 'gtau[mujoco]'")
    from gtau_runtime import export

    return export


def test_task_state_checks_its_arguments(m, export):
    """A wrong-length qpos gave "not enough values to unpack", NaN in gave NaN out."""
    x, xd = np.array([1.0, 0.3, 1.0]), np.array([0.1, -0.2, 0.05])
    qpos, qvel = export.mjcf_state(m, x, xd)
    nq, nv = qpos.size, qvel.size  # export.state_sizes(m)
    with _strict():
        with pytest.raises(ValueError, match=rf"^qpos: expected one state of {nq} entries .*got shape \(3,\)"):
            export.task_state(m, x, xd)
        bad = qpos.copy()
        bad[3] = np.nan
        with pytest.raises(ValueError, match=r"^qpos: entry 3 is not finite"):
            export.task_state(m, bad, qvel)
        with pytest.raises(ValueError, match=r"^qvel: entry 0 is not finite"):
            export.task_acceleration(m, qpos, np.r_[np.inf, qvel[1:]], np.zeros(nv))
        with pytest.raises(ValueError, match=rf"^qacc: expected one state of {nv} entries"):
            export.task_acceleration(m, qpos, qvel, np.zeros(3))
        with pytest.raises(ValueError, match=r"^xd: sample 0 is not finite"):
            export.mjcf_state(m, x, [np.nan, 0.0, 0.0])
        with pytest.raises(ValueError, match=r"^xd: \[1.7e\+308, 1.7e\+308, 1.7e\+308\] gives joint rates beyond the"):
            export.mjcf_state(m, x, [1.7e308] * 3)
    assert export.state_sizes(m) == (nq, nv)
    back_x, back_xd = export.task_state(m, qpos, qvel)
    np.testing.assert_allclose(back_x, x, atol=1e-15)
    np.testing.assert_allclose(back_xd, xd, atol=1e-15)


def test_task_state_of_the_5dof_machine_checks_the_rotation(export):
    m5 = gt.Gantry5(backend="numpy")
    x, xd = np.array([1.0, 0.3, 1.0, 0.05, -0.03]), np.array([0.1, 0.0, 0.0, 0.2, -0.1])
    qpos, qvel = export.mjcf_state(m5, x, xd)
    np.testing.assert_allclose(export.task_state(m5, qpos, qvel)[1], xd, atol=1e-12)
    i = len(qpos) - 7
    zero = qpos.copy()
    zero[i + 3 : i + 7] = 0.0
    with _strict():
        with pytest.raises(ValueError, match=r"^qpos: the platform's quaternion .* is zero"):
            export.task_state(m5, zero, qvel)
        fast = qvel.copy()
        fast[-3:] = 1.7e308
        with pytest.raises(ValueError, match=r"^qvel: the platform's angular velocity .* overflows"):
            export.task_state(m5, qpos, fast)


@pytest.mark.filterwarnings("ignore:overflow encountered in divide:RuntimeWarning")  # scipy's first step size
def test_adaptive_simulation_reports_the_last_finite_state():
    """Rates beyond the float range: ``t = nan s, x = [nan, nan, nan]`` (the solver's initial
    step size was NaN, its trial state reported)."""
    from gtau_runtime.simulate import LeftWorkspace, simulate

    machine = gt.Gantry3()
    x0 = np.array([1.0, 0.3, 1.0])
    hold = lambda t, x, xd: machine.gravity(x, space="actuator")  # noqa: E731
    with pytest.raises(LeftWorkspace) as info:
        simulate(machine, hold, x0, np.array([0.0, 0.0, 1e300]), 0.1, 1e-3, method="adaptive")
    assert info.value.t == 0.0 and np.array_equal(info.value.x, x0)
    assert "nan" not in str(info.value).split(":")[1], str(info.value)
    with pytest.raises(LeftWorkspace) as info:  # an ordinary exit is still reported where it happened
        simulate(machine, hold, x0, np.array([0.0, 3.0, 0.0]), 1.0, 1e-3, method="adaptive")
    assert 0.05 < info.value.t < 1.0 and np.isfinite(info.value.x).all()


# -- every file we write is read back: the MJCF export ---------------------------------------------------------
def test_mjcf_is_read_back_from_its_temporary_file(m, export, tmp_path, monkeypatch):
    """MuJoCo compiled the text before the file was written, not the file: now the temporary
    file is read back and compiled before it is renamed into place."""
    import mujoco

    target = tmp_path / "machine.xml"
    seen = []
    original = mujoco.MjModel.from_xml_string

    def spy(text, *args, **kwargs):
        temporary = [p for p in tmp_path.iterdir() if p != target]
        seen.append((text, target.exists(), [p.read_text(encoding="utf-8") for p in temporary]))
        return original(text, *args, **kwargs)

    monkeypatch.setattr(mujoco.MjModel, "from_xml_string", spy)
    export.mjcf(m, target)
    assert len(seen) == 1
    text, existed, temporary = seen[0]
    assert not existed and temporary == [text]  # compiled while only the temporary file held it
    assert target.read_text(encoding="utf-8") == text and list(tmp_path.iterdir()) == [target]


def test_a_model_mujoco_refuses_names_the_file_and_leaves_none(m, export, tmp_path):
    """Link inertias violating the triangle inequality: MuJoCo refuses the model. The error named
    ``params``, never the file; now it names the file, and no file (nor a temporary one) is left."""
    target = tmp_path / "machine.xml"
    with pytest.raises(ValueError) as info:
        export.mjcf(m, target, params={"Isxx": 1.0, "Isyy": 0.01, "Iszz": 0.01})
    message = str(info.value)
    assert message.startswith(f"{target}: not written: MuJoCo refuses the exported model (")
    assert "A + B >= C" in message and "\n" not in message
    assert not list(tmp_path.iterdir())
    target.write_text("kept")  # an existing file stays as it was
    with pytest.raises(ValueError, match="not written"):
        export.mjcf(m, target, params={"Isxx": 1.0, "Isyy": 0.01, "Iszz": 0.01})
    assert target.read_text() == "kept" and list(tmp_path.iterdir()) == [target]
    assert Path(export.mjcf(m, target)).read_text().startswith("<mujoco")


def test_a_time_column_in_milliseconds_is_named_with_its_sample_rate(run):
    """Issue 40: "cutoff: 20.0 Hz must lie below the Nyquist frequency 0.5 Hz" for t in ms; the
    message says what the sample rate was and suggests the unit."""
    t_ms = np.arange(run.q.shape[0]) * 1.0  # a 1 kHz recording's t written in ms
    with pytest.raises(
        ValueError,
        match=r"^cutoff: 20.0 Hz must lie below the Nyquist frequency 0.5 Hz of the "
        r"recording \(t steps of 1 s: a sample rate of 1 Hz; are t's values in ms\? They must be in s "
        r"\(in ms this is a sample rate of 1000 Hz\)\)$",
    ):
        gid.Experiment.from_measurements(t_ms, run.q, run.tau)
