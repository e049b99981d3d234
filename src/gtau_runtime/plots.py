"""Matplotlib figures of the Gantry-Tau for reports (PNG and SVG).

    from gtau_runtime import plots
    figure = plots.forces(t, measured, model)        # measured vs model actuator forces (Fig. 6.2)
    figure = plots.workspace(m, plane="yz")          # condition number of dx/dq over a section
    figure = plots.estimates(result, truth)          # base-parameter estimates with intervals
    figure = plots.machine(m, x)                     # 3-D drawing of the machine at pose x (Fig. 3.1)
    figure = plots.calibration(result)               # TCP errors before/after a kinematic calibration
    plots.save(figure, "forces.png")                 # PNG or SVG by suffix, written atomically

Every figure is built with matplotlib's object-oriented API (``matplotlib.figure.Figure``, no
pyplot and no global state), so it renders headless and in threads. Matplotlib (and scipy) load
on first use: importing this module is cheap.

Frames and units: the world frame has X along the tracks; task coordinates x = (X, Y, Z) in m
(3-DOF) or (X, Y, Z, rX, rZ) in m and rad (5-DOF); the platform rotation is
``R = Rx(rX)·Rz(rZ)·Ry(rY)``; actuator positions in m, forces in N.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np

from gtau_runtime._extras import require
from gtau_runtime.tables import atomic_write

require("plot", "gtau_runtime.plots")

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D

    from gtau_runtime.calibration import CalibrationResult
    from gtau_runtime.identification import IdentificationResult
    from gtau_runtime.machine import GantryMachine

PLANES = ("yz", "xz", "xy")
"""Workspace sections: the horizontal and vertical axis of the plot, the third axis is fixed."""
AXES = ("x", "y", "z")
FORMATS = {".png": "png", ".svg": "svg"}
LABEL_LENGTH = 40
"""Longest y tick label of ``estimates`` (characters); longer expressions are cut with an ellipsis."""
MISSING_COLOUR = "lightgrey"
"""Colour of unreachable poses in ``workspace``."""


# -- forces ---------------------------------------------------------------------------------------
def _finite_array(name: str, value, ndim: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a finite float array with one of the dimensions ``ndim`` (any when None)."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name}: expected real numbers ({error})") from None
    if ndim is not None and array.ndim not in ndim:
        raise ValueError(f"{name}: expected {' or '.join(f'{d}-D' for d in ndim)} array, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name}: has non-finite entries")
    return array


def _force_arrays(t, measured, model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t (N,), measured and model (N, n) checked against each other; (N,) forces become (N, 1)."""
    t = _finite_array("t", t, (1,))
    measured = _finite_array("measured", measured, (1, 2))
    model = _finite_array("model", model, (1, 2))
    measured = measured[:, None] if measured.ndim == 1 else measured
    model = model[:, None] if model.ndim == 1 else model
    if t.size < 2:
        raise ValueError(f"t: expected at least 2 samples, got {t.size}")
    if measured.shape[0] != t.size or measured.shape[1] == 0:
        raise ValueError(f"measured: expected shape ({t.size}, n) to match t {t.shape}, got {measured.shape}")
    if model.shape != measured.shape:
        raise ValueError(f"model: expected the shape of measured {measured.shape}, got {model.shape}")
    return t, measured, model


def _names(name: str, value: Sequence[str] | None, n: int) -> list[str]:
    """``n`` labels: ``value`` checked for length, or q1..qn."""
    if value is None:
        return [f"q{i + 1}" for i in range(n)]
    if isinstance(value, str) or len(value) != n:
        raise ValueError(f"{name}: expected {n} names, got {value!r}")
    return [str(v) for v in value]


def _fits(fit, measured: np.ndarray, model: np.ndarray) -> np.ndarray:
    """Fit per actuator in %: ``fit`` checked for length, or eq. 6.15 computed."""
    n = measured.shape[1]
    if fit is None:
        from gtau_runtime.identification.estimate import fit as fit_percent

        with np.errstate(divide="ignore", invalid="ignore"):
            return fit_percent(measured, model)
    if isinstance(fit, Mapping):
        fit = list(fit.values())
    values = np.asarray(fit, dtype=float).reshape(-1)
    if values.size != n:
        raise ValueError(f"fit: expected {n} values (one per actuator, in %), got {values.size}")
    return values


def forces(
    t,
    measured,
    model,
    actuators: Sequence[str] | None = None,
    fit: Sequence[float] | Mapping[str, float] | None = None,
    title: str | None = None,
    residual: bool = False,
) -> Figure:
    """Measured against model actuator forces, one subplot per actuator (thesis Figure 6.2).

    ``t`` (N,) time in s; ``measured`` and ``model`` (N, n) actuator forces Γ in N (along the
    tracks for q1..q3, along the telescopic links for q4, q5 of the 5-DOF machine); ``actuators``
    n names for the legends (default q1..qn); ``fit`` n values in % (a sequence, or a mapping such
    as ``IdentificationResult.fit`` in actuator order), default eq. 6.15
    ``100·(1 − ‖y − ŷ‖/‖y − mean(y)‖)`` of ``measured`` and ``model``; ``title`` above the plots;
    ``residual``: also draw measured − model (for a validation recording: what the model misses).
    The subplots share the time axis; each has two lines, measured then model (and the residual
    third), and a legend stating the fit.
    """
    t, measured, model = _force_arrays(t, measured, model)
    n = measured.shape[1]
    names = _names("actuators", actuators, n)
    fits = _fits(fit, measured, model)
    from matplotlib.figure import Figure

    figure = Figure(figsize=(8.0, 1.2 + 2.0 * n), layout="constrained")
    axes = figure.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for i, ax in enumerate(axes):
        ax.plot(t, measured[:, i], color="tab:blue", linewidth=1.0, label="measured")
        ax.plot(t, model[:, i], color="tab:orange", linewidth=1.0, linestyle="--", label=f"model, fit {fits[i]:.2f} %")
        if residual:
            rms = float(np.sqrt(np.mean((measured[:, i] - model[:, i]) ** 2)))
            ax.plot(t, measured[:, i] - model[:, i], color="tab:red", linewidth=0.8, label=f"residual, RMS {rms:.3g} N")
        ax.set_ylabel(f"Γ{i + 1} [N]")
        ax.legend(title=names[i], loc="upper right", fontsize="small", title_fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[-1].set_xlim(t[0], t[-1])
    if title is not None:
        figure.suptitle(title)
    return figure


# -- workspace ------------------------------------------------------------------------------------
def _plane_axes(plane: str) -> tuple[str, str, str]:
    """(horizontal, vertical, fixed) axis names of ``plane``."""
    if plane not in PLANES:
        raise ValueError(f"plane: expected one of {', '.join(PLANES)}, got {plane!r}")
    fixed = next(a for a in AXES if a not in plane)
    return plane[0], plane[1], fixed


def _search_bounds(machine: GantryMachine) -> dict[str, tuple[float, float]]:
    """The forward-kinematics search bounds of X, Y, Z in m."""
    bounds = machine.model["forward_kinematics"]["search_bounds"]
    return {axis: (float(lo), float(hi)) for axis, (lo, hi) in zip(AXES, bounds[:3])}


def _section_bounds(
    machine: GantryMachine, bounds: Mapping[str, Sequence[float]] | None, axes: tuple[str, str]
) -> dict[str, tuple[float, float]]:
    """(lo, hi) in m of the section's two axes: ``bounds`` where given, else the search bounds."""
    out = {a: _search_bounds(machine)[a] for a in axes}
    for key, value in (bounds or {}).items():
        if key not in axes:
            raise ValueError(f"bounds: expected keys among {', '.join(axes)} (the plane's axes), got {key!r}")
        try:
            lo, hi = (float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"bounds: expected (lo, hi) in m for {key!r}, got {value!r}") from None
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f"bounds: expected finite lo < hi for {key!r}, got ({lo}, {hi})")
        out[key] = (lo, hi)
    return out


def _checked_scalar(name: str, value) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    if not np.isfinite(number):
        raise ValueError(f"{name}: expected a finite number, got {number}")
    return number


def _rotations(machine: GantryMachine, rx, rz) -> list[float]:
    """The fixed (rX, rZ) in rad of the 5-DOF machine; nothing for the 3-DOF one (they must be 0)."""
    rx, rz = _checked_scalar("rx", rx), _checked_scalar("rz", rz)
    if machine.platform_angles:
        return [{"rX": rx, "rZ": rz}[angle] for angle in machine.platform_angles]
    for name, value in (("rx", rx), ("rz", rz)):
        if value != 0.0:
            raise ValueError(f"{name}: the {machine.dof}-DOF machine has no free rotation, expected 0, got {value}")
    return []


def _resolution(value) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 2:
        raise ValueError(f"resolution: expected an integer >= 2 (grid points per axis), got {value!r}")
    return int(value)


def _section_grid(
    machine: GantryMachine,
    plane: str = "yz",
    at: float | None = None,
    resolution: int = 100,
    bounds: Mapping[str, Sequence[float]] | None = None,
    rx: float = 0.0,
    rz: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The poses of a ``workspace`` section: (h (R,), v (R,), x (R, R, n)) with h, v the
    horizontal and vertical grid coordinates in m (``np.linspace`` over the bounds, R =
    ``resolution``) and ``x[j, i]`` the pose at (h[i], v[j]). Arguments as for ``workspace``."""
    horizontal, vertical, fixed = _plane_axes(plane)
    resolution = _resolution(resolution)
    limits = _section_bounds(machine, bounds, (horizontal, vertical))
    at = 0.5 * sum(machine.workspace[fixed]) if at is None else _checked_scalar("at", at)
    rotations = _rotations(machine, rx, rz)
    h = np.linspace(*limits[horizontal], resolution)
    v = np.linspace(*limits[vertical], resolution)
    hh, vv = np.meshgrid(h, v)
    coordinates = {horizontal: hh, vertical: vv, fixed: np.full_like(hh, at)}
    columns = [coordinates[a] for a in AXES] + [np.full_like(hh, r) for r in rotations]
    return h, v, np.stack(columns, axis=-1)


def _workspace_box(ax: Axes, machine: GantryMachine, horizontal: str, vertical: str, fixed: str, at: float) -> None:
    """The nominal workspace box's outline in the plane (dashed: the section misses the box)."""
    from matplotlib.patches import Rectangle

    (h0, h1), (v0, v1) = machine.workspace[horizontal], machine.workspace[vertical]
    lo, hi = machine.workspace[fixed]
    inside = lo <= at <= hi
    box = Rectangle(
        (h0, v0),
        h1 - h0,
        v1 - v0,
        fill=False,
        edgecolor="black",
        linewidth=1.5,
        linestyle="-" if inside else "--",
        label="nominal workspace" if inside else "nominal workspace (projection)",
    )
    ax.add_patch(box)


def workspace(
    machine: GantryMachine,
    plane: str = "yz",
    at: float | None = None,
    resolution: int = 100,
    bounds: Mapping[str, Sequence[float]] | None = None,
    rx: float = 0.0,
    rz: float = 0.0,
) -> Figure:
    """A section of the workspace coloured by the condition number of the robot Jacobian dx/dq.

    ``plane``: ``"yz"``, ``"xz"`` or ``"xy"``, the horizontal and vertical axis of the plot
    (world frame, m); ``at``: the third coordinate in m (default the middle of
    ``machine.workspace`` on that axis); ``resolution``: grid points per axis; ``bounds``: axis ->
    (lo, hi) in m for the plane's axes (default the forward-kinematics search bounds); ``rx``,
    ``rz``: the fixed platform rotations in rad of the 5-DOF machine (0 on the 3-DOF one). The
    colour (log scale) is ``machine.condition_number`` (2-norm, dimensionless; mixed m and rad
    on the 5-DOF machine); unreachable poses are masked (grey). The nominal workspace box is
    outlined (dashed when the section does not cut it).
    """
    horizontal, vertical, fixed = _plane_axes(plane)
    h, v, x = _section_grid(machine, plane, at, resolution, bounds, rx, rz)
    at = float(x[0, 0, AXES.index(fixed)])
    # poses (N, n) give an array (a float only for a single pose, which the checker cannot tell apart)
    kappa = cast(np.ndarray, machine.condition_number(x.reshape(-1, x.shape[-1])))
    condition = np.ma.masked_invalid(kappa.reshape(x.shape[:2]))
    if condition.count() == 0:
        raise ValueError(f"at: no reachable pose in the {plane} section at {fixed.upper()} = {at:g} m")
    from matplotlib import colormaps
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    figure = Figure(figsize=(7.0, 5.5), layout="constrained")
    ax = figure.add_subplot()
    colours = colormaps["viridis"].with_extremes(bad=MISSING_COLOUR)
    lo, hi = float(condition.min()), float(condition.max())
    norm = LogNorm(vmin=lo, vmax=hi if hi > lo else lo * 1.01)
    mesh = ax.pcolormesh(h, v, condition, shading="nearest", cmap=colours, norm=norm)
    figure.colorbar(mesh, ax=ax, label="condition number κ(dx/dq) [-] (log scale)")
    _workspace_box(ax, machine, horizontal, vertical, fixed, at)
    ax.set_xlabel(f"{horizontal.upper()} [m]")
    ax.set_ylabel(f"{vertical.upper()} [m]")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize="small")
    rotation = "".join(f", {angle} = {x[0, 0, 3 + i]:g} rad" for i, angle in enumerate(machine.platform_angles))
    ax.set_title(f"{type(machine).__name__}: {plane} section at {fixed.upper()} = {at:g} m{rotation}")
    return figure


# -- estimates ------------------------------------------------------------------------------------
def _truncate(text: str, length: int = LABEL_LENGTH) -> str:
    return text if len(text) <= length else text[: length - 1] + "…"


def _true_base(result: IdentificationResult, truth: Mapping[str, float]) -> np.ndarray:
    """The true base-parameter values of named parameter values ``truth``."""
    names = result.structure.names
    missing = [n for n in names if n not in truth]
    if missing:
        raise ValueError(f"truth: missing parameter(s) {', '.join(missing)}")
    return np.asarray(result.structure.values([float(truth[n]) for n in names]), dtype=float)


def _confidence_z(confidence) -> float:
    """Two-sided normal quantile z of ``confidence`` in (0, 1)."""
    confidence = _checked_scalar("confidence", confidence)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: expected a level in (0, 1), got {confidence}")
    from scipy.stats import norm

    return float(norm.ppf(0.5 + 0.5 * confidence))


def _normalized_estimates(
    result: IdentificationResult, truth: Mapping[str, float] | None = None, confidence: float = 0.95
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """What ``estimates`` plots, per base parameter (P,): the estimate θ̂/|ref|, the interval's
    half-width z·σ/|ref| (z the two-sided normal quantile of ``confidence``), the truth θ/|ref|
    (None without ``truth``), and whether ref is a reference value (True) or, where that is 0,
    the estimate itself (False). ref is the true base value with ``truth``, else the nominal one
    (``result.nominal_base``). Dimensionless."""
    values = np.asarray(result.base_values, dtype=float)
    std = np.asarray(result.base_std, dtype=float)
    if values.shape != (len(result.base),) or std.shape != values.shape:
        raise ValueError(
            f"result: expected base_values and base_std of shape ({len(result.base)},), got {values.shape}, {std.shape}"
        )
    z = _confidence_z(confidence)
    true = _true_base(result, truth) if truth is not None else None
    if true is not None:
        chosen = true
    else:
        chosen = np.asarray(getattr(result, "nominal_base", np.zeros_like(values)), dtype=float)
    referenced = chosen != 0
    reference = np.where(referenced, np.abs(chosen), np.abs(values))
    with np.errstate(divide="ignore", invalid="ignore"):
        out_true = None if true is None else true / reference
        return values / reference, z * std / reference, out_true, referenced


def estimates(
    result: IdentificationResult, truth: Mapping[str, float] | None = None, confidence: float = 0.95
) -> Figure:
    """The base-parameter estimates of an identification with their ``confidence`` intervals,
    relative to the nominal values.

    The values span orders of magnitude (kg, kg·m, kg·m², N·s/m, ...), so each row shows the
    estimate divided by its reference, θ̂/|ref|, with the interval ±z·σ/|ref| (σ the estimate's
    standard deviation, z the two-sided normal quantile of ``confidence``). ref is the nominal
    base value (``result.nominal_base``: 1 means "as nominal", 1.1 "10 % above"), or with
    ``truth`` (named parameter values, ``result.structure.names``) the true one, whose values are
    then marked. A row whose reference is 0 (friction, a first moment nominally 0) is divided by
    its own estimate: it sits at ±1, drawn hollow, and its bar is its relative uncertainty.
    Parameters the data determine alone (``result.identifiable``) are blue, the rest grey. One row
    per base parameter, its expression (truncated) as the tick label, top to bottom in the order
    of ``result.base``.
    """
    value, half_width, true, referenced = _normalized_estimates(result, truth, confidence)
    labels = [_truncate(e) for e in result.base]
    rows = np.arange(len(labels))
    identified = set(getattr(result, "identifiable", ()))
    names = getattr(getattr(result, "structure", None), "names", None)
    base = getattr(getattr(result, "structure", None), "base", None)
    alone = np.array([names is not None and names[j] in identified for j in (base or [])] or [False] * len(labels))
    from matplotlib.figure import Figure

    figure = Figure(figsize=(8.0, 1.5 + 0.3 * len(labels)), layout="constrained")
    ax = figure.add_subplot()
    bars = ax.errorbar(
        value,
        rows,
        xerr=half_width,
        fmt="none",
        ecolor="tab:gray",
        capsize=3,
        label=f"estimate, {100 * float(confidence):g} % interval",
    )
    bars.lines[2][0].set_color(np.where(alone, "tab:blue", "tab:gray").tolist())
    for mask, filled, label in (
        (alone & referenced, True, "identified alone"),
        (~alone & referenced, True, "combination or weak"),
        (~referenced, False, "reference 0: relative to the estimate"),
    ):
        if mask.any():
            colour = "tab:blue" if label == "identified alone" else "tab:gray"
            ax.plot(
                value[mask],
                rows[mask],
                linestyle="none",
                marker="o",
                markersize=4,
                color=colour,
                markerfacecolor=colour if filled else "none",
                label=label,
            )
    if true is not None:
        ax.plot(true, rows, linestyle="none", marker="x", color="tab:red", label="true value")
    ax.axvline(0.0, color="black", linewidth=0.8)
    for side in (-1.0, 1.0):
        ax.axvline(side, color="grey", linewidth=0.8, linestyle=":")
    ax.set_yticks(rows, labels, fontsize="small")
    ax.set_ylim(len(labels) - 0.5, -0.5)
    reference = "true value" if truth is not None else "nominal value"
    ax.set_xlabel(f"estimate / |{reference}| [-]")
    ax.set_title(f"Base parameters ({result.method})")
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return figure


def calibration(result: CalibrationResult) -> Figure:
    """The TCP errors of a kinematic calibration (``calibration.calibrate``) over its measured poses:
    left, the 3-D error |measured - predicted| of each pose for the nominal and the calibrated
    machine (µm, log scale); right, the calibrated machine's error components X, Y, Z (µm)."""
    from matplotlib.figure import Figure

    before = np.linalg.norm(result.errors_before, axis=1) * 1e6
    after = np.linalg.norm(result.errors_after, axis=1) * 1e6
    poses = np.arange(1, before.size + 1)
    figure = Figure(figsize=(10.0, 4.0), layout="constrained")
    left, right = figure.subplots(1, 2)
    left.semilogy(
        poses, before, "o", markersize=3, color="tab:red", label=f"nominal: RMS {result.rms_before * 1e3:.3f} mm"
    )
    left.semilogy(
        poses, after, "o", markersize=3, color="tab:blue", label=f"calibrated: RMS {result.rms_after * 1e6:.1f} µm"
    )
    left.set_xlabel("measured pose")
    left.set_ylabel("TCP error |measured − predicted| [µm]")
    left.set_title("TCP error before and after calibration")
    left.grid(True, which="both", alpha=0.3)
    left.legend(loc="best", fontsize="small")
    for k, axis in enumerate("XYZ"):
        right.plot(poses, result.errors_after[:, k] * 1e6, ".-", linewidth=0.6, label=axis)
    right.axhline(0.0, color="black", linewidth=0.8)
    right.set_xlabel("measured pose")
    right.set_ylabel("calibrated error [µm]")
    right.set_title(f"Calibrated machine ({len(result.identifiable)} parameters estimated)")
    right.grid(True, alpha=0.3)
    right.legend(loc="best", fontsize="small")
    return figure


# -- machine --------------------------------------------------------------------------------------
def _rotation(rx: float, rz: float, ry: float) -> np.ndarray:
    """R = Rx(rX)·Rz(rZ)·Ry(rY), angles in rad."""
    cx, sx, cz, sz, cy, sy = np.cos(rx), np.sin(rx), np.cos(rz), np.sin(rz), np.cos(ry), np.sin(ry)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    rot_z = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    rot_y = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    return rot_x @ rot_z @ rot_y


def _pose(m: GantryMachine, x) -> np.ndarray:
    """One pose (n,) in m, rad, checked."""
    pose = _finite_array("x", x)
    if pose.shape != (m.dof,):
        raise ValueError(f"x: expected one pose of shape ({m.dof},), got {pose.shape}")
    return pose


def _joints(m: GantryMachine, x) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
    """Carriage joints a_k and platform joints p_k (each name -> (3,) in m, world frame) of links
    A..F at the single pose ``x`` (n,) (m, rad), and the actuator positions q (n,) in m:
    ``a_k = (q[track − 1], Y_k, Z_k)``, ``p_k = tcp + R·b_k``, ``R = Rx(rX)·Rz(rZ)·Ry(rY)``."""
    x = _pose(m, x)
    ik = m.inverse_kinematics(x, full=True)
    (rx, rz), _ = m._tilt(x, np.zeros_like(x))
    rotation = _rotation(rx, rz, ik.rY)
    carriage, platform = m.carriage_joints(ik.q), {}
    for name, link in m.link_geometry.items():
        platform[name] = x[:3] + rotation @ np.asarray(link.platform, dtype=float)
    return carriage, platform, np.asarray(ik.q)


def _draw_tracks(ax, m: GantryMachine, carriage: dict[str, np.ndarray], x_range: tuple[float, float]) -> None:
    """Each track: a line along X at the mean (Y, Z) of its carriage joints; each carriage: a
    line with square markers through its joints."""
    geometry = m.link_geometry
    for track in sorted({link.track for link in geometry.values()}):
        names = [n for n, link in geometry.items() if link.track == track]
        y, z = np.mean([geometry[n].carriage for n in names], axis=0)
        ax.plot(x_range, [y, y], [z, z], color="dimgrey", linewidth=3.0, gid=f"track {track}")
        points = np.array(sorted((carriage[n] for n in names), key=lambda p: (p[1], p[2])))
        ax.plot(*points.T, color="black", marker="s", markersize=5, linewidth=2.0, gid=f"carriage {track}")


def _draw_platform(ax, platform: dict[str, np.ndarray], tcp: np.ndarray) -> None:
    """The platform: a translucent convex hull of its joints (a closed line through them when
    they are coplanar), and the TCP."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    from scipy.spatial import ConvexHull, QhullError

    points = np.array(list(platform.values()))
    try:
        faces = points[ConvexHull(points).simplices]
        hull = Poly3DCollection(faces, facecolor="tab:orange", edgecolor="darkorange", alpha=0.35, linewidths=0.5)
        hull.set_gid("platform")
        ax.add_collection3d(hull)
    except QhullError:
        ring = np.vstack([points, points[:1]])
        ax.plot(*ring.T, color="darkorange", linewidth=1.5, gid="platform")
    ax.plot([tcp[0]], [tcp[1]], [tcp[2]], linestyle="none", marker="*", markersize=10, color="tab:red", gid="tcp")


def _set_box(ax, points: np.ndarray) -> None:
    """Axis limits around ``points`` (K, 3) with a margin, and equal scale on X, Y, Z."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = np.maximum(hi - lo, 1e-3)
    lo, hi = lo - 0.05 * span, hi + 0.05 * span
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))


def machine(m: GantryMachine, x, ax: Axes | None = None) -> Figure:
    """A 3-D drawing of machine ``m`` at the single pose ``x`` (thesis Figure 3.1), world frame, m.

    ``x``: (X, Y, Z) in m (3-DOF) or (X, Y, Z, rX, rZ) in m and rad (5-DOF); ``ax``: a 3-D axes
    (``projection="3d"``) to draw into, default a new figure. Drawn: the three tracks along X
    (over the search-bounds X range, at the mean (Y, Z) of each track's carriage joints), the
    carriages through their joints ``a_k = (q[track − 1], Y_k, Z_k)``, the six links A..F as
    lines a_k → p_k, the platform through its joints ``p_k = tcp + R·b_k`` (b_k in the TCP frame,
    ``R = Rx(rX)·Rz(rZ)·Ry(rY)``, q and rY from the inverse kinematics) and the TCP. Unreachable
    poses raise the inverse kinematics' ValueError (naming x).
    """
    if ax is not None and getattr(ax, "name", None) != "3d":
        raise ValueError(f"ax: expected a 3-D axes (projection='3d'), got {type(ax).__name__}")
    x = _pose(m, x)
    carriage, platform, _ = _joints(m, x)
    if ax is None:
        from matplotlib.figure import Figure

        ax = Figure(figsize=(8.0, 6.0), layout="constrained").add_subplot(projection="3d")
    x_range = _search_bounds(m)["x"]
    _draw_tracks(ax, m, carriage, x_range)
    for name in m.link_geometry:
        ax.plot(*np.array([carriage[name], platform[name]]).T, color="tab:blue", linewidth=1.5, gid=f"link {name}")
    _draw_platform(ax, platform, x[:3])
    track_ends = [[xr, *geometry.carriage] for geometry in m.link_geometry.values() for xr in x_range]
    _set_box(ax, np.array([*carriage.values(), *platform.values(), *track_ends]))
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    # ``ax`` is a 3-D axes (checked by its name above, or made so): the checker knows it as ``Axes``
    cast("Axes3D", ax).set_zlabel("Z [m]")
    pose = ", ".join(f"{c} = {v:.3g}" for c, v in zip(m.coordinates, x))
    ax.set_title(f"{type(m).__name__} at {pose}")
    return ax.figure.figure


# -- save -----------------------------------------------------------------------------------------
def _target(path: str | os.PathLike) -> tuple[Path, str]:
    """``path`` as a Path and its format, checked: known suffix, existing directory."""
    target = Path(path)
    fmt = FORMATS.get(target.suffix.lower())
    if fmt is None:
        raise ValueError(f"path: expected a .png or .svg file name, got {str(path)!r}")
    if not target.parent.is_dir():
        raise ValueError(f"path: directory {str(target.parent)!r} does not exist")
    if target.is_dir():
        raise ValueError(f"path: {str(path)!r} is a directory")
    return target, fmt


def save(figure: Figure, path: str | os.PathLike) -> Path:
    """Write ``figure`` to ``path`` as PNG or SVG (by the suffix, ``.png`` or ``.svg``) and return
    the path. Atomic: the image goes to a temporary file in the same directory, which then
    replaces ``path`` (``os.replace``); on failure the temporary file is removed and an existing
    ``path`` is untouched. The directory must exist (ValueError otherwise)."""
    from matplotlib.figure import Figure

    if not isinstance(figure, Figure):
        raise ValueError(f"figure: expected a matplotlib Figure, got {type(figure).__name__}")
    target, fmt = _target(path)
    return atomic_write(target, lambda stream: figure.savefig(stream, format=fmt))
