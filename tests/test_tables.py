"""Data files (``gtau_runtime.tables``): columns with units in CSV, Parquet and NPZ, errors that
name the column, and writes that never leave a half-written file."""

from __future__ import annotations

import numpy as np
import pytest

from gtau_runtime import tables
from gtau_runtime.identification import Experiment, load_experiment, settling_samples

UNITS = {"t": "s", "q1": "m", "qdd1": "m/s^2", "tau1": "N"}


def _columns(n: int = 50) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "t": np.arange(n) * 1e-3,
        "q1": rng.uniform(0.1, 1.9, n),
        "qdd1": rng.standard_normal(n) * 1e-7,
        "tau1": rng.standard_normal(n) * 1e3,
    }


@pytest.mark.parametrize("suffix", (".csv", ".parquet", ".npz"))
def test_round_trip_is_exact(tmp_path, suffix):
    columns = _columns()
    path = tables.write_table(tmp_path / f"run{suffix}", columns, UNITS)
    back = tables.read_columns(path, UNITS)
    assert list(back) == list(UNITS)
    for name, values in columns.items():
        assert np.array_equal(back[name], values), name
    if suffix != ".npz":  # headers carry the units
        assert [unit for _, unit in tables.read_table(path).values()] == list(UNITS.values())


def test_units_are_checked_not_converted(tmp_path):
    path = tmp_path / "run.csv"
    path.write_text("t [s],q1 [mm],tau1\n0.0,1.0,2.0\n0.001,1.0,2.0\n")
    with pytest.raises(ValueError, match=r"column q1 is in \[mm\], expected \[m\] \(SI units\)"):
        tables.read_columns(path, {"t": "s", "q1": "m", "tau1": "N"})
    path.write_text("t [s],qdd1 [m/s²]\n0.0,1.0\n0.001,1.0\n")
    assert tables.read_columns(path, {"qdd1": "m/s^2"})["qdd1"].tolist() == [1.0, 1.0]


def test_missing_columns_and_bad_values_are_named(tmp_path):
    path = tmp_path / "run.csv"
    path.write_text("t,q1\n0.0,1.0\n0.001,1.0\n")
    with pytest.raises(ValueError, match=r"missing column\(s\) q2, tau1 \(has t, q1\)"):
        tables.read_columns(path, {"q1": "m", "q2": "m", "tau1": "N"})
    path.write_text("t,q1\n0.0,1.0\n0.002,1.0\n0.001,1.0\n")
    with pytest.raises(ValueError, match=r"column t is not increasing at row 3 \(t = 0.001\)"):
        tables.read_columns(path, {"t": "s"})
    path.write_text("t,q1\n0.0,1.0\n0.001,nan\n")
    with pytest.raises(ValueError, match=r"column q1, row 2: not a finite number"):
        tables.read_columns(path, {"q1": "m"})
    path.write_text("t,q1\n0.0,one\n")
    with pytest.raises(ValueError, match=r"column q1 is not numeric"):
        tables.read_columns(path, {"q1": "m"})
    with pytest.raises(ValueError, match=r"unknown file type '.txt'"):
        tables.read_columns(tmp_path / "run.txt", {"q1": "m"})
    with pytest.raises(ValueError, match=r"no such file"):
        tables.read_columns(tmp_path / "absent.parquet", {"q1": "m"})


def test_a_failed_write_leaves_nothing_behind(tmp_path, monkeypatch):
    path = tables.write_table(tmp_path / "run.parquet", _columns(), UNITS)
    before = path.read_bytes()

    def broken(stream, *args):
        stream.write(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(tables, "_write", broken)
    with pytest.raises(OSError, match="disk full"):
        tables.write_table(path, _columns(10), UNITS)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.parquet"]
    with pytest.raises(ValueError, match=r"units: no unit for column\(s\) q1"):
        tables.write_table(tmp_path / "other.csv", {"q1": np.zeros(3)}, {})
    with pytest.raises(ValueError, match=r"directory .* does not exist"):
        tables.write_table(tmp_path / "no" / "run.csv", _columns(), UNITS)


def test_experiment_from_parquet_with_units(tmp_path):
    n = 1000
    t = np.arange(n) * 1e-3
    q = np.column_stack([0.5 + 0.01 * np.sin(2 * np.pi * t * k) for k in (1, 2, 3)])
    columns = {"t": t, **{f"q{i + 1}": q[:, i] for i in range(3)}, **{f"tau{i + 1}": q[:, i] * 10 for i in range(3)}}
    units = {"t": "s", **dict.fromkeys([f"q{i}" for i in (1, 2, 3)], "m"), **{f"tau{i}": "N" for i in (1, 2, 3)}}
    path = tables.write_table(tmp_path / "run.parquet", columns, units)
    experiment = load_experiment(path, 3)
    settle = settling_samples(1000.0, 20.0)  # dropped at both ends
    kept = slice(settle, n - settle)
    assert experiment.samples == n - 2 * settle and np.array_equal(experiment.tau[:, 0], q[kept, 0] * 10)
    np.testing.assert_array_equal(experiment.t, t[kept])
    direct = Experiment.from_measurements(t, q, q * 10)
    assert np.array_equal(experiment.qd, direct.qd) and np.array_equal(experiment.qdd, direct.qdd)
