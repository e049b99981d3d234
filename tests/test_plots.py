"""The report figures of ``gtau_runtime.plots``: what each draws (checked against values computed
here, independently of the module), the files ``save`` writes, and bad input."""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.collections import QuadMesh
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from scipy.spatial.transform import Rotation

import gtau_runtime as gt
from gtau_runtime import identification as gid
from gtau_runtime import plots

Z_90 = 1.6448536269514722
"""Two-sided 90 % normal quantile."""
RESOLUTION = 14


@pytest.fixture(scope="module")
def gantry3() -> gt.Gantry3:
    return gt.Gantry3()


@pytest.fixture(scope="module")
def gantry5() -> gt.Gantry5:
    return gt.Gantry5()


@pytest.fixture(scope="module")
def experiment(gantry3):
    """A short noisy multisine experiment of the 3-DOF machine (nominal parameters), its OLS
    identification and the model forces."""
    t = np.arange(0.0, 2.0, 5e-3)
    centre = [0.5 * sum(gantry3.workspace[a]) for a in "xyz"]
    path = gt.multisine(t, centre, (0.5, 0.2, 0.12))
    data = gid.simulate(gantry3, path.x, path.xd, path.xdd, noise=0.01, seed=1, t=t)
    result = gid.identify(gantry3, data)
    model = result.predict(gid.regression(gantry3, data))
    return SimpleNamespace(t=t, measured=data.tau, model=model, result=result)


def _centre(machine) -> np.ndarray:
    return np.array([0.5 * sum(machine.workspace[a]) for a in ("x", "y", "z", "rx", "rz")[: machine.dof]])


def _fit_percent(y: np.ndarray, y_hat: np.ndarray) -> np.ndarray:
    """Eq. 6.15, written out here."""
    out = []
    for k in range(y.shape[1]):
        out.append(
            100.0 * (1.0 - np.sqrt(np.sum((y[:, k] - y_hat[:, k]) ** 2) / np.sum((y[:, k] - y[:, k].mean()) ** 2)))
        )
    return np.array(out)


def _check_png(path: Path) -> None:
    data = path.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 1000


def _check_svg(path: Path) -> None:
    text = path.read_text()
    assert "<svg" in text and len(text) > 1000


# -- forces ---------------------------------------------------------------------------------------
def test_forces_lines_labels_and_fit_legend(experiment, tmp_path):
    figure = plots.forces(experiment.t, experiment.measured, experiment.model, title="validation")
    assert isinstance(figure, Figure)
    axes = figure.axes
    assert len(axes) == 3
    expected = _fit_percent(experiment.measured, experiment.model)
    assert expected.min() > 90.0  # a meaningful fit, not a degenerate one
    for i, ax in enumerate(axes):
        lines = ax.get_lines()
        assert len(lines) == 2
        np.testing.assert_array_equal(lines[0].get_xdata(), experiment.t)
        np.testing.assert_array_equal(lines[0].get_ydata(), experiment.measured[:, i])
        np.testing.assert_array_equal(lines[1].get_ydata(), experiment.model[:, i])
        legend = [text.get_text() for text in ax.get_legend().get_texts()]
        assert legend[0] == "measured"
        assert f"{expected[i]:.2f} %" in legend[1]
        assert ax.get_legend().get_title().get_text() == f"q{i + 1}"
        assert ax.get_ylabel() == f"Γ{i + 1} [N]"
        assert ax.get_shared_x_axes().joined(axes[0], ax)
    assert axes[-1].get_xlabel() == "t [s]"
    assert figure.get_suptitle() == "validation"
    _check_png(plots.save(figure, tmp_path / "forces.png"))
    _check_svg(plots.save(figure, tmp_path / "forces.svg"))


def test_forces_with_the_residual(experiment):
    """A validation recording: a third line per actuator, measured − model, its RMS in the legend."""
    figure = plots.forces(experiment.t, experiment.measured, experiment.model, residual=True)
    for i, ax in enumerate(figure.axes):
        lines = ax.get_lines()
        assert len(lines) == 3
        residual = experiment.measured[:, i] - experiment.model[:, i]
        np.testing.assert_allclose(lines[2].get_ydata(), residual)
        legend = [text.get_text() for text in ax.get_legend().get_texts()]
        assert legend[2] == f"residual, RMS {np.sqrt(np.mean(residual**2)):.3g} N"


def test_forces_given_fit_and_names(experiment):
    fit = [91.234, 92.5, 93.0]
    figure = plots.forces(experiment.t, experiment.measured, experiment.model, actuators=("X1", "X2", "X3"), fit=fit)
    first = figure.axes[0].get_legend()
    assert first.get_title().get_text() == "X1"
    assert "91.23 %" in first.get_texts()[1].get_text()
    from_result = plots.forces(experiment.t, experiment.measured, experiment.model, fit=experiment.result.fit)
    assert f"{experiment.result.fit['q3']:.2f} %" in from_result.axes[2].get_legend().get_texts()[1].get_text()


def test_forces_single_actuator_column(experiment):
    figure = plots.forces(experiment.t, experiment.measured[:, 0], experiment.model[:, 0])
    assert len(figure.axes) == 1 and len(figure.axes[0].get_lines()) == 2


@pytest.mark.parametrize(
    "change, message",
    [
        ({"t": np.zeros((400, 1))}, r"^t: expected 1-D"),
        ({"t": [0.0]}, r"^t: expected at least 2 samples"),
        ({"measured": np.zeros((399, 3))}, r"^measured: expected shape \(400, n\)"),
        ({"model": np.zeros((400, 2))}, r"^model: expected the shape of measured"),
        ({"model": np.full((400, 3), np.nan)}, r"^model: has non-finite"),
        ({"actuators": ["a", "b"]}, r"^actuators: expected 3 names"),
        ({"fit": [1.0, 2.0]}, r"^fit: expected 3 values"),
    ],
)
def test_forces_bad_input(experiment, change, message):
    arguments = {"t": experiment.t, "measured": experiment.measured, "model": experiment.model, **change}
    with pytest.raises(ValueError, match=message):
        plots.forces(**arguments)


# -- workspace ------------------------------------------------------------------------------------
def _grid(machine, plane, at, rotations=()):
    """The section's poses, built here: linspace over the search bounds of the plane's axes."""
    search = machine.model["forward_kinematics"]["search_bounds"]
    index = {"x": 0, "y": 1, "z": 2}
    h_axis, v_axis = plane
    h = np.linspace(*search[index[h_axis]], RESOLUTION)
    v = np.linspace(*search[index[v_axis]], RESOLUTION)
    poses = []
    for vj in v:
        for hi in h:
            pose = {h_axis: hi, v_axis: vj}
            pose.update({a: at for a in "xyz" if a not in plane})
            poses.append([pose["x"], pose["y"], pose["z"], *rotations])
    return h, v, np.array(poses)


def _mesh(figure) -> QuadMesh:
    meshes = [c for c in figure.axes[0].collections if isinstance(c, QuadMesh)]
    assert len(meshes) == 1
    return meshes[0]


@pytest.mark.parametrize("dof, plane, rotations", [(3, "yz", ()), (3, "xy", ()), (5, "yz", (0.1, -0.05))])
def test_workspace_masks_unreachable_poses(gantry3, gantry5, tmp_path, dof, plane, rotations):
    machine = gantry3 if dof == 3 else gantry5
    fixed = next(a for a in "xyz" if a not in plane)
    at = 0.5 * sum(machine.workspace[fixed])
    kwargs = dict(zip(("rx", "rz"), rotations))
    figure = plots.workspace(machine, plane=plane, resolution=RESOLUTION, **kwargs)
    assert len(figure.axes) == 2  # the section and its colourbar
    h, v, poses = _grid(machine, plane, at, rotations)
    condition = machine.condition_number(poses).reshape(RESOLUTION, RESOLUTION)
    unreachable = np.isnan(condition)
    assert unreachable.any() and not unreachable.all()  # the section shows the workspace's edge
    mesh = _mesh(figure)
    shown = mesh.get_array()
    mask = np.ma.getmaskarray(shown).reshape(RESOLUTION, RESOLUTION)
    np.testing.assert_array_equal(mask, unreachable)
    np.testing.assert_allclose(np.ma.filled(shown, np.nan).reshape(RESOLUTION, RESOLUTION)[~mask], condition[~mask])
    offsets = mesh.get_coordinates()  # cell corners; the centres are the grid points
    np.testing.assert_allclose(0.5 * (offsets[0, :-1, 0] + offsets[0, 1:, 0]), h)
    np.testing.assert_allclose(0.5 * (offsets[:-1, 0, 1] + offsets[1:, 0, 1]), v)
    assert isinstance(mesh.norm, LogNorm)
    assert mesh.colorbar is not None and "condition number" in mesh.colorbar.ax.get_ylabel()
    assert figure.axes[0].get_xlabel() == f"{plane[0].upper()} [m]"
    box = [p for p in figure.axes[0].patches if isinstance(p, Rectangle)]
    assert len(box) == 1 and not box[0].get_fill()
    (h0, h1), (v0, v1) = machine.workspace[plane[0]], machine.workspace[plane[1]]
    np.testing.assert_allclose([box[0].get_x(), box[0].get_y(), box[0].get_width(), box[0].get_height()],
                               [h0, v0, h1 - h0, v1 - v0])  # fmt: skip
    _check_png(plots.save(figure, tmp_path / "workspace.png"))


def test_workspace_bounds_and_at(gantry3):
    figure = plots.workspace(gantry3, plane="yz", at=0.7, resolution=5, bounds={"y": (0.1, 0.5), "z": [0.9, 1.1]})
    corners = _mesh(figure).get_coordinates()
    centres_y = 0.5 * (corners[0, :-1, 0] + corners[0, 1:, 0])
    np.testing.assert_allclose(centres_y, np.linspace(0.1, 0.5, 5))
    assert "X = 0.7 m" in figure.axes[0].get_title()
    assert not np.ma.getmaskarray(_mesh(figure).get_array()).any()  # inside the nominal box: all reachable


@pytest.mark.parametrize(
    "machine_name, kwargs, message",
    [
        ("gantry3", {"plane": "zy"}, r"^plane: expected one of yz, xz, xy"),
        ("gantry3", {"resolution": 1}, r"^resolution: expected an integer >= 2"),
        ("gantry3", {"resolution": 4.0}, r"^resolution:"),
        ("gantry3", {"bounds": {"x": (0.0, 1.0)}}, r"^bounds: expected keys among y, z"),
        ("gantry3", {"bounds": {"y": (1.0, 0.0)}}, r"^bounds: expected finite lo < hi"),
        ("gantry3", {"bounds": {"y": 1.0}}, r"^bounds: expected \(lo, hi\)"),
        ("gantry3", {"at": float("nan")}, r"^at: expected a finite number"),
        ("gantry3", {"rx": 0.1}, r"^rx: the 3-DOF machine has no free rotation"),
        ("gantry3", {"plane": "xy", "at": 10.0}, r"^at: no reachable pose"),
        ("gantry5", {"rz": "a"}, r"^rz: expected a number"),
    ],
)
def test_workspace_bad_input(gantry3, gantry5, machine_name, kwargs, message):
    machine = gantry3 if machine_name == "gantry3" else gantry5
    kwargs = {"resolution": 4, **kwargs}
    with pytest.raises(ValueError, match=message):
        plots.workspace(machine, **kwargs)


# -- estimates ------------------------------------------------------------------------------------
def _errorbar_segments(figure) -> np.ndarray:
    """(P, 2, 2) segments of the one error-bar container of the figure."""
    ax = figure.axes[0]
    assert len(ax.containers) == 1
    _, _, bars = ax.containers[0].lines
    return np.array(bars[0].get_segments())


def test_estimates_one_error_bar_per_base_parameter(experiment, tmp_path):
    result = experiment.result
    figure = plots.estimates(result, confidence=0.9)
    assert len(figure.axes) == 1
    segments = _errorbar_segments(figure)
    p = len(result.base)
    assert segments.shape == (p, 2, 2)
    nominal = result.nominal_base  # relative to the nominal values; rows with nominal 0 to their estimate
    assert (nominal != 0).sum() >= 10
    scale = np.where(nominal != 0, np.abs(nominal), np.abs(result.base_values))
    np.testing.assert_allclose(segments[:, 0, 0], result.base_values / scale - Z_90 * result.base_std / scale)
    np.testing.assert_allclose(segments[:, 1, 0], result.base_values / scale + Z_90 * result.base_std / scale)
    np.testing.assert_allclose(segments[:, 0, 1], np.arange(p))
    labels = [label.get_text() for label in figure.axes[0].get_yticklabels()]
    assert labels == result.base
    _check_svg(plots.save(figure, tmp_path / "estimates.svg"))


def test_estimates_relative_to_truth(gantry3, experiment):
    result = experiment.result
    truth = dict(gantry3.params)  # the experiment's forces come from the nominal parameters
    true_base = result.structure.values([truth[n] for n in result.structure.names])
    figure = plots.estimates(result, truth=truth)
    segments = _errorbar_segments(figure)
    z = 1.959963984540054
    scale = np.where(true_base != 0, np.abs(true_base), np.abs(result.base_values))
    np.testing.assert_allclose(segments.mean(axis=1)[:, 0], result.base_values / scale)
    np.testing.assert_allclose(np.diff(segments[:, :, 0], axis=1)[:, 0], 2 * z * result.base_std / scale)
    markers = [line for line in figure.axes[0].get_lines() if line.get_label() == "true value"]
    assert len(markers) == 1
    np.testing.assert_allclose(markers[0].get_xdata(), true_base / scale)
    assert "true value" in figure.axes[0].get_xlabel()


def test_estimates_truncates_long_expressions():
    long = "mt + 0.123456·Itxx - 0.654321·Ityy + 0.5·Itzz + 0.25·ml"
    fake = SimpleNamespace(
        base=["mp", long], base_values=np.array([2.0, -3.0]), base_std=np.array([0.1, 0.3]), method="ols"
    )
    labels = [label.get_text() for label in plots.estimates(fake).axes[0].get_yticklabels()]
    assert labels[0] == "mp"
    assert len(labels[1]) == plots.LABEL_LENGTH and labels[1].endswith("…") and long.startswith(labels[1][:-1])


def test_estimates_bad_input(experiment):
    with pytest.raises(ValueError, match=r"^confidence: expected a level in \(0, 1\)"):
        plots.estimates(experiment.result, confidence=1.5)
    with pytest.raises(ValueError, match=r"^truth: missing parameter\(s\) mp"):
        plots.estimates(experiment.result, truth={"ms": 1.0})
    fake = SimpleNamespace(base=["a", "b"], base_values=np.ones(3), base_std=np.ones(3), method="ols")
    with pytest.raises(ValueError, match=r"^result: expected base_values and base_std of shape \(2,\)"):
        plots.estimates(fake)


# -- machine --------------------------------------------------------------------------------------
def _joints_here(machine, x):
    """Carriage and platform joints computed here from the IK outputs and the link geometry."""
    ik = machine.inverse_kinematics(x, full=True)
    rx, rz = (x[3], x[4]) if machine.dof == 5 else (0.0, 0.0)
    rotation = Rotation.from_euler("XZY", [rx, rz, ik.rY]).as_matrix()  # intrinsic: Rx·Rz·Ry
    carriage, platform = {}, {}
    for name, link in machine.link_geometry.items():
        carriage[name] = np.array([ik.q[link.track - 1], *link.carriage])
        platform[name] = np.asarray(x[:3]) + rotation @ np.array(link.platform)
    return ik, carriage, platform


def _lines_by_gid(ax) -> dict[str, object]:
    return {line.get_gid(): line for line in ax.get_lines() if line.get_gid()}


@pytest.mark.parametrize("dof", [3, 5])
def test_machine_links_tracks_and_platform(gantry3, gantry5, tmp_path, dof):
    machine = gantry3 if dof == 3 else gantry5
    x = _centre(machine) + (np.array([0.1, -0.05, 0.03, 0.08, -0.06])[:dof])
    figure = plots.machine(machine, x)
    assert len(figure.axes) == 1 and figure.axes[0].name == "3d"
    ax = figure.axes[0]
    lines = _lines_by_gid(ax)
    ik, carriage, platform = _joints_here(machine, x)
    lengths = {name: link.length for name, link in machine.link_geometry.items()}
    if dof == 5:
        lengths.update(B=ik.q[3], D=ik.q[4])
    links = sorted(k for k in lines if k.startswith("link "))
    assert links == [f"link {n}" for n in "ABCDEF"]
    for name in "ABCDEF":
        ends = np.array(lines[f"link {name}"].get_data_3d()).T
        np.testing.assert_allclose(ends[0], carriage[name], atol=1e-12)
        np.testing.assert_allclose(ends[1], platform[name], atol=1e-12)
        assert np.linalg.norm(ends[1] - ends[0]) == pytest.approx(lengths[name], abs=1e-9)  # loop closes
    x_range = machine.model["forward_kinematics"]["search_bounds"][0]
    tracks = sorted(k for k in lines if k.startswith("track "))
    assert tracks == ["track 1", "track 2", "track 3"]
    for k, name in enumerate(tracks, start=1):
        xs, ys, zs = lines[name].get_data_3d()
        np.testing.assert_allclose(xs, x_range)
        joints = [machine.link_geometry[n].carriage for n in "ABCDEF" if machine.link_geometry[n].track == k]
        np.testing.assert_allclose([ys[0], zs[0]], np.mean(joints, axis=0))
        assert ys[0] == ys[1] and zs[0] == zs[1]
    for k in (1, 2, 3):  # every carriage sits on its track at q_k
        np.testing.assert_allclose(lines[f"carriage {k}"].get_data_3d()[0], ik.q[k - 1])
    np.testing.assert_allclose(np.array(lines["tcp"].get_data_3d())[:, 0], x[:3])
    assert [ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()] == ["X [m]", "Y [m]", "Z [m]"]
    _check_png(plots.save(figure, tmp_path / "machine.png"))


def test_machine_into_given_axes(gantry3):
    figure = Figure()
    ax = figure.add_subplot(1, 2, 2, projection="3d")
    assert plots.machine(gantry3, _centre(gantry3), ax=ax) is figure
    assert len(_lines_by_gid(ax)) == 6 + 3 + 3 + 1  # links, tracks, carriages, TCP
    with pytest.raises(ValueError, match=r"^ax: expected a 3-D axes"):
        plots.machine(gantry3, _centre(gantry3), ax=figure.add_subplot(1, 2, 1))


def test_machine_bad_pose(gantry3, gantry5):
    with pytest.raises(ValueError, match=r"^x: expected one pose of shape \(3,\)"):
        plots.machine(gantry3, np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"^x: expected one pose of shape \(5,\)"):
        plots.machine(gantry5, _centre(gantry3))
    with pytest.raises(ValueError, match=r"^x:"):
        plots.machine(gantry3, [1.0, 0.3, 10.0])  # unreachable


# -- save -----------------------------------------------------------------------------------------
def _small_figure() -> Figure:
    figure = Figure(figsize=(2, 2))
    figure.add_subplot().plot([0, 1], [0, 1])
    return figure


def test_save_formats_and_overwrite(tmp_path):
    target = tmp_path / "plot.PNG"
    assert plots.save(_small_figure(), target) == target
    _check_png(target)
    target.write_bytes(b"old")
    plots.save(_small_figure(), str(target))
    _check_png(target)
    _check_svg(plots.save(_small_figure(), tmp_path / "plot.svg"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plot.PNG", "plot.svg"]


@pytest.mark.parametrize("name, message", [("plot.pdf", r"^path: expected a \.png or \.svg"), ("plot", r"^path:")])
def test_save_unknown_suffix(tmp_path, name, message):
    with pytest.raises(ValueError, match=message):
        plots.save(_small_figure(), tmp_path / name)
    assert list(tmp_path.iterdir()) == []


def test_save_missing_directory_and_not_a_figure(tmp_path):
    with pytest.raises(ValueError, match=r"^path: directory .*missing.* does not exist"):
        plots.save(_small_figure(), tmp_path / "missing" / "plot.png")
    assert not (tmp_path / "missing").exists()
    (tmp_path / "folder.png").mkdir()
    with pytest.raises(ValueError, match=r"^path: .* is a directory"):
        plots.save(_small_figure(), tmp_path / "folder.png")
    with pytest.raises(ValueError, match=r"^figure: expected a matplotlib Figure"):
        plots.save("not a figure", tmp_path / "plot.png")


def test_save_failure_leaves_nothing_behind(tmp_path, monkeypatch):
    target = tmp_path / "plot.png"
    target.write_bytes(b"previous")
    figure = _small_figure()

    def broken_savefig(stream, **kwargs):
        stream.write(b"\x89PNG half")
        raise RuntimeError("disk full")

    monkeypatch.setattr(figure, "savefig", broken_savefig)
    with pytest.raises(RuntimeError, match="disk full"):
        plots.save(figure, target)
    assert [p.name for p in tmp_path.iterdir()] == ["plot.png"]
    assert target.read_bytes() == b"previous"


def test_save_file_mode_follows_umask(tmp_path):
    target = plots.save(_small_figure(), tmp_path / "plot.png")
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


# -- no global state ------------------------------------------------------------------------------
def test_figures_render_in_threads(experiment, tmp_path):
    def render(k: int) -> Path:
        figure = plots.forces(experiment.t, experiment.measured, experiment.model + k, title=f"thread {k}")
        return plots.save(figure, tmp_path / f"forces{k}.png")

    with ThreadPoolExecutor(4) as pool:
        paths = list(pool.map(render, range(4)))
    for path in paths:
        _check_png(path)


def test_import_is_lazy_and_pyplot_free(tmp_path):
    """Importing the module loads neither matplotlib nor scipy; rendering never loads pyplot."""
    code = f"""
import sys
import numpy as np
import gtau_runtime
from gtau_runtime import plots
assert "matplotlib" not in sys.modules and "scipy" not in sys.modules
t = np.linspace(0.0, 1.0, 50)
y = np.column_stack([np.sin(t), np.cos(t)])
plots.save(plots.forces(t, y, y + 0.01), {str(tmp_path / "f.png")!r})
assert "matplotlib.pyplot" not in sys.modules
"""
    subprocess.run([sys.executable, "-c", code], check=True)
    _check_png(tmp_path / "f.png")
