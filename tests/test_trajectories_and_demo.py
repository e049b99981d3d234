"""The multisine excitation has exact derivatives; the demo runs and writes its plot."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from helpers import ROOT

import gtau_runtime as gt


def test_multisine_rates_are_exact_derivatives():
    t = np.linspace(0.0, 3.0, 301)
    h = 1e-5
    traj = gt.multisine(t, (1.0, 0.3, 1.0), (0.2, 0.05, 0.05))
    ahead, behind = (
        gt.multisine(t + h, (1.0, 0.3, 1.0), (0.2, 0.05, 0.05)),
        gt.multisine(t - h, (1.0, 0.3, 1.0), (0.2, 0.05, 0.05)),
    )
    np.testing.assert_allclose(traj.xd, (ahead.x - behind.x) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(traj.xdd, (ahead.xd - behind.xd) / (2 * h), atol=1e-6)


def test_multisine_peak_is_the_amplitude():
    frequencies = gt.trajectories.THESIS_FREQUENCIES
    t = np.linspace(0.0, 4.0 / min(frequencies) * 4, 200_001)
    traj = gt.multisine(t, (0.0, 0.0, 0.0), (0.1, 0.2, 0.3))
    np.testing.assert_allclose(np.abs(traj.x).max(axis=0), [0.1, 0.2, 0.3], rtol=1e-4)
    with pytest.raises(ValueError, match="one entry per axis"):
        gt.multisine(t, (0.0, 0.0), (0.1, 0.2, 0.3))


def test_demo_runs_and_writes_a_plot(tmp_path):
    out = tmp_path / "forces.png"
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "demo.py"), "--duration", "2", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert "q1" in done.stdout and "plot:" in done.stdout
    assert out.stat().st_size > 10_000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sim_demo_tracks_better_with_the_feed_forward(tmp_path):
    """`make sim-demo`, shortened: the computed-torque controller (model off by ±10 %) tracks the
    multisine several times better than PD with gravity compensation, and the plot is written."""
    out = tmp_path / "tracking.png"
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "sim_demo.py"), "--duration", "1", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    rms = {}
    for line in done.stdout.splitlines():
        if "tracking error: rms" in line:
            name = line.split("tracking error")[0].strip()
            rms[name] = float(line.split("rms")[1].split("mm")[0])
    assert set(rms) == {"without feed-forward", "computed torque"}
    assert rms["computed torque"] < 0.3 * rms["without feed-forward"], rms
    assert out.stat().st_size > 10_000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
