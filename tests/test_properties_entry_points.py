"""issue 37: property-based tests of the identification, calibration and export entry points
(the house style of ``tests/test_properties.py``).

For arrays of any shape, dtype and value and odd scalar arguments, ``gid.Experiment`` (and
``Experiment.from_measurements``), ``gid.regression``, ``gt.identify``, ``gt.calibrate``,
``calibration.design_poses``, a calibration's ``predict`` and ``inverse_kinematics``, and
``export.mjcf_state``, ``task_state``, ``task_acceleration`` either return finite results (NaN
only where documented: the σ of a physically consistent estimate) or raise a ``ValueError``
whose message starts with the name of one of the call's arguments (``"cutoff: ..."``,
``"known.ma1: ..."``, ``"data: run 1: ..."``). No other exception, no warning (every warning is
an error inside the property: numpy's RuntimeWarnings, a complex value cut to its real part), no
NaN in a result, no hang.

The machines are the numpy backend's (nothing to compile: the kernels' agreement between
backends is ``tests/test_properties.py``'s concern). The data are small (tens to a few hundred
samples) and the expensive calls (an identification, a calibration: ~0.2 s and ~1.5 s) get few
examples, mostly hostile ones that are refused before the work. The same examples on every run:
``derandomize``, no example database, and no constants collected from the local modules (the
fixture of ``tests/test_properties.py``). The file runs in about 18 s on the shared 2-core
machine (measured warm; a first run also loads the numpy kernel modules, a few seconds).
"""

from __future__ import annotations

import functools
import re
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.internal.conjecture import providers as hypothesis_providers

import gtau_runtime as gt
from gtau_runtime import calibration
from gtau_runtime import identification as gid


def _settings(examples: int) -> settings:
    return settings(
        max_examples=examples,
        deadline=None,
        derandomize=True,
        database=None,
        print_blob=False,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


@pytest.fixture(scope="module", autouse=True)
def independent_of_local_constants():
    """Hypothesis's constants of the local modules loaded, replaced by none (see the fixture of
    the same name in ``tests/test_properties.py``): the examples depend on this file alone."""
    for name in ("_get_local_constants", "CONSTANTS_CACHE", "Constants"):
        assert hasattr(hypothesis_providers, name), f"hypothesis {name} gone: how are local constants disabled now?"
    empty = hypothesis_providers.Constants()
    with pytest.MonkeyPatch.context() as patch:
        hypothesis_providers.CONSTANTS_CACHE.cache.clear()
        patch.setattr(hypothesis_providers, "_get_local_constants", lambda: empty)
        yield
    hypothesis_providers.CONSTANTS_CACHE.cache.clear()


@functools.cache
def machine(dof: int) -> gt.GantryMachine:
    return gt.Gantry3(backend="numpy") if dof == 3 else gt.Gantry5(backend="numpy")


@functools.cache
def recording(samples: int = 60, rate: float = 50.0) -> gid.Experiment:
    """A multisine of the 3-DOF machine with exact forces and a little friction (``samples`` at ``rate`` Hz)."""
    m = machine(3)
    t = np.arange(samples) / rate
    centre = [0.5 * sum(m.workspace[a]) for a in "xyz"]
    path = gt.multisine(t, centre, (0.5, 0.2, 0.12))
    friction = {"Fv1": 20.0, "Fv2": 25.0, "Fv3": 30.0}
    return gid.simulate(m, path.x, path.xd, path.xdd, friction=friction, t=t)


@functools.cache
def regression_of_recording(friction: str | None) -> gid.Regression:
    return gid.regression(machine(3), recording(), friction)


@functools.cache
def calibration_data() -> tuple[np.ndarray, np.ndarray]:
    """Readings q (18, 3) at well spread poses and their TCP positions with 10 µm of noise."""
    m = machine(3)
    design = calibration.design_poses(m, 18, candidates=80, exchanges=40)
    x = m.forward_kinematics(design.q)
    return design.q, x + 1e-5 * np.random.default_rng(1).standard_normal(x.shape)


@functools.cache
def calibrated() -> calibration.CalibrationResult:
    q, x = calibration_data()
    return gt.calibrate(machine(3), q, x)


# -- hostile values and structures ----------------------------------------------------------------------------
EXTREMES = [
    float("nan"),
    float("inf"),
    -float("inf"),
    np.finfo(np.float64).max,
    -1e308,
    1e200,
    1e100,
    1e13,
    -1e12,
    1e-308,
    5e-324,
    -0.0,
    0.0,
    1e6,
]
HOSTILE_VALUE = st.one_of(st.sampled_from(EXTREMES), st.floats(allow_nan=True, allow_infinity=True))


def chance(data, one_in: int, label: str) -> bool:
    """True about once in ``one_in`` draws (a middle value: Hypothesis favours the ends of a range)."""
    return data.draw(st.integers(1, one_in), label=label) == (one_in + 1) // 2


def _ragged(a: np.ndarray):
    value = a.tolist()
    if a.ndim >= 2 and len(value) > 1:
        value[-1] = value[-1][:-1]
    else:
        value = [value, [1.0]]
    return value


def _with(a: np.ndarray, entry):
    value = a.tolist()
    target = value
    while isinstance(target[0], list) and isinstance(target[0][0], list):
        target = target[0]
    if isinstance(target[0], list):
        target[0][0] = entry
    else:
        target[0] = entry
    return value


def _readonly(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a.setflags(write=False)
    return a


PRESENTATIONS = {
    "array": lambda a: a,
    "list": lambda a: a.tolist(),
    "fortran": np.asfortranarray,
    "float32": lambda a: a.astype(np.float32) if np.abs(a).max(initial=0.0) < 1e30 else a,
    "longdouble": lambda a: a.astype(np.longdouble),
    "int64": lambda a: np.rint(a).astype(np.int64) if np.abs(a).max(initial=0.0) < 1e12 else a,
    "readonly": lambda a: _readonly(a),
    "big-endian": lambda a: a.astype(">f8"),
}
WEIGHTED_PRESENTATIONS = ["array"] * 6 + sorted(PRESENTATIONS)

STRUCTURES = {
    "None": lambda a: None,
    "float scalar": lambda a: 1.5,
    "numpy scalar": lambda a: np.float64(1.0),
    "string": lambda a: "1.0, 0.3, 1.0",
    "dict": lambda a: {"q": 1.0},
    "empty list": lambda a: [],
    "other shape": lambda a: np.ones((2, 7)),
    "extra axis": lambda a: a[..., None],
    "leading axis": lambda a: a[None],
    "flattened": lambda a: a.reshape(-1),
    "transposed": lambda a: a.T,
    "a column short": lambda a: a[..., :-1],
    "empty": lambda a: a[:0],
    "complex": lambda a: a + 0j,
    "complex, imaginary": lambda a: a + 1j,
    "bool": lambda a: a != 0,
    "object": lambda a: a.astype(object),
    "str": lambda a: a.astype(str),
    "datetime": lambda a: np.zeros(a.shape, "datetime64[s]"),
    "structured": lambda a: np.zeros(a.shape, dtype=[("v", "f8")]),
    "huge ints": lambda a: np.full(a.shape, 10**30, dtype=object).tolist(),
    "ragged": _ragged,
    "None inside": lambda a: _with(a, None),
    "string inside": lambda a: _with(a, "abc"),
    "complex inside": lambda a: _with(a, 1 + 2j),
    "masked array": lambda a: np.ma.masked_array(a, mask=np.ones(a.shape, bool)),
}


def hostile_array(data, valid: np.ndarray, label: str, one_in: int = 6):
    """``valid`` (now and then with hostile entries), in some presentation; now and then replaced
    by a hostile structure."""
    a = np.array(valid, dtype=np.float64, copy=True)
    if a.size and chance(data, one_in, f"hostile values of {label}"):
        for _ in range(data.draw(st.integers(1, 3), label=f"how many in {label}")):
            index = tuple(data.draw(st.integers(0, s - 1)) for s in a.shape)
            a[index] = data.draw(HOSTILE_VALUE, label=f"value in {label}")
    if chance(data, one_in, f"hostile structure of {label}"):
        kind = data.draw(st.sampled_from(sorted(STRUCTURES)), label=f"structure of {label}")
        event(f"structure: {kind}")
        return STRUCTURES[kind](a)
    return PRESENTATIONS[data.draw(st.sampled_from(WEIGHTED_PRESENTATIONS), label=f"presentation of {label}")](a)


HOSTILE_SCALARS = [
    None,
    float("nan"),
    float("inf"),
    -float("inf"),
    -1.0,
    0.0,
    -0.0,
    1e-300,
    1e300,
    10**400,
    "abc",
    "1.0",
    "",
    b"1",
    True,
    np.bool_(False),
    1 + 1j,
    np.complex128(2.0),
    np.float32(0.5),
    np.int64(3),
    np.array(2.5),
    np.array([2.5]),
    np.ones(2),
    [1.0],
    {},
    object(),
    np.datetime64(1, "s"),
]


def scalar(data, label: str, valid, one_in: int = 5):
    """A valid value from ``valid`` (a strategy), now and then a hostile one."""
    if chance(data, one_in, f"hostile {label}"):
        return data.draw(st.sampled_from(HOSTILE_SCALARS), label=label)
    return data.draw(valid, label=label)


HOSTILE_OPTIONS = [None, 0, 1, "", "RAISE", b"ols", [True], np.array(["ols"]), {"a": 1}, np.str_("wls")]


def option(data, label: str, options: list, one_in: int = 8):
    if chance(data, one_in, f"hostile {label}"):
        return data.draw(st.sampled_from(HOSTILE_OPTIONS), label=label)
    return data.draw(st.sampled_from(options), label=label)


# -- the property -----------------------------------------------------------------------------------------------
def outcome(call, names: tuple[str, ...]):
    """``(True, result)``, or ``(False, message)`` of a ValueError that starts with one of the
    argument ``names`` (a dotted member, ``known.ma1``, counts as its argument); any other
    exception and any warning fail the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            result = call()
        except ValueError as error:
            message = str(error)
            pattern = "|".join(re.escape(n) for n in names)
            assert re.match(rf"^({pattern})(\.\w+)?(, ({pattern}))*: ", message), f"names no argument: {message!r}"
            assert "\n" not in message, f"more than one line: {message!r}"
            event("ValueError")
            return False, message
    event("result")
    return True, result


def finite_leaves(value, path: str = "result", nan_allowed: tuple[str, ...] = ()) -> None:
    """Every float of ``value`` (arrays, numbers, dicts, tuples, lists, dataclasses) is finite,
    except under the paths in ``nan_allowed``."""
    if any(path.startswith(p) for p in nan_allowed):
        return
    if isinstance(value, dict):
        for k, v in value.items():
            finite_leaves(v, f"{path}.{k}", nan_allowed)
    elif isinstance(value, (list, tuple)):
        for k, v in enumerate(value):
            finite_leaves(v, f"{path}[{k}]", nan_allowed)
    elif hasattr(value, "__dataclass_fields__"):
        for k in value.__dataclass_fields__:
            if k != "model":
                finite_leaves(getattr(value, k), f"{path}.{k}", nan_allowed)
    elif isinstance(value, (float, np.floating, np.ndarray)):
        array = np.asarray(value)
        if array.dtype.kind in "fc":
            assert np.isfinite(array).all(), f"{path}: not finite: {array}"


# -- identification ---------------------------------------------------------------------------------------------
EXPERIMENT = ("q", "qd", "qdd", "tau", "t", "disconnected", "name")


@_settings(200)
@given(data=st.data())
def test_experiment(data):
    base = recording()
    n = data.draw(st.integers(1, 12), label="N")
    values = {name: hostile_array(data, getattr(base, name)[:n], name) for name in ("q", "qd", "qdd", "tau")}
    t = hostile_array(data, base.t[:n], "t") if data.draw(st.booleans(), label="with t") else None
    disconnected = scalar(data, "disconnected", st.sampled_from([False, True, np.bool_(True)]), 10)
    name = scalar(data, "name", st.sampled_from([None, "run"]), 10)
    ok, result = outcome(lambda: gid.Experiment(*values.values(), t, disconnected, name), EXPERIMENT)
    if ok:
        for field in ("q", "qd", "qdd", "tau"):
            array = getattr(result, field)
            assert array.dtype == np.float64 and array.ndim == 2 and array.shape == result.q.shape
        finite_leaves(result)


@_settings(150)
@given(data=st.data())
def test_experiment_from_measurements(data):
    valid = data.draw(st.booleans(), label="a valid call")  # else something hostile (or too short) now and then
    rate = data.draw(st.sampled_from([50.0, 200.0, 1000.0]), label="rate")
    n = data.draw(st.sampled_from([250, 600] if valid else [3, 60, 250, 600]), label="N")
    t = np.arange(n) / rate
    ratio = data.draw(st.sampled_from([4.0, 10.0, 20.0] if valid else [2.01, 4.0, 20.0, 1e6]), label="rate / cutoff")
    phase = np.linspace(0.0, 2.0, 3)
    q = 1.0 + 0.1 * np.sin(2 * np.pi * 0.5 * t[:, None] + phase)
    tau = 50.0 * np.cos(2 * np.pi * 0.5 * t[:, None] + phase)
    args = {"t": t, "q": q, "tau": tau, "cutoff": rate / ratio, "filter_forces": data.draw(st.booleans())}
    args["period"] = data.draw(st.sampled_from([None, 2.0] if n / rate >= 2.0 else [None]), label="period")
    if not valid:
        args |= {
            "t": hostile_array(data, t, "t", 4),
            "q": hostile_array(data, q, "q", 4),
            "tau": hostile_array(data, tau, "tau", 4),
            "cutoff": scalar(data, "cutoff", st.sampled_from([rate / ratio, 0.5 * rate, 2.0]), 3),
            "filter_forces": scalar(data, "filter_forces", st.booleans(), 6),
            "period": scalar(data, "period", st.sampled_from([None, 1.0, 2.0, 1.0 / rate, 1e-9, 1e9]), 4),
        }
    ok, result = outcome(lambda: gid.Experiment.from_measurements(**args), ("t", "q", "tau", *args))
    if ok:
        finite_leaves(result)
        assert result.samples >= 1 and result.q.shape[1] == 3


@_settings(50)
@given(data=st.data())
def test_regression(data):
    base = recording(30)
    experiment = base
    if chance(data, 3, "other motion"):
        scale = data.draw(st.sampled_from([1e-300, 1e-6, 1e3, 1e6, 1e8]), label="scale")
        field = data.draw(st.sampled_from(["qd", "qdd", "tau"]), label="scaled field")
        experiment = base._replace(**{field: getattr(base, field) * scale})
    if chance(data, 6, "bare run"):
        experiment = experiment._replace(disconnected=True)
    data_arg = (
        experiment
        if not chance(data, 8, "hostile data")
        else data.draw(
            st.sampled_from([None, (base.q, base.qd), regression_of_recording(None), base.q, "run.csv"]), label="data"
        )
    )
    friction = option(data, "friction", [None, "viscous", "coulomb+viscous", "offset+coulomb", "stiction"])
    parameterization = option(data, "parameterization", ["named", "named", "barycentric"])
    decimate = scalar(data, "decimate", st.sampled_from([None, None, None, 1, 2, 10**9]), 8)
    model = machine(3) if not chance(data, 15, "no machine") else data.draw(st.sampled_from([None, "gantry3", 3]))
    ok, result = outcome(
        lambda: gid.regression(model, data_arg, friction, parameterization, decimate),
        ("model", "data", "friction", "parameterization", "decimate", "q", "qd", "qdd"),
    )
    if ok:
        finite_leaves(result)
        assert result.Y.shape[:2] == result.tau.shape and len(result.names) == result.Y.shape[2]


KNOWN = st.dictionaries(
    st.sampled_from(["ma1", "ma2", "ma3", "mp", "mpcx", "Fv1", "Isxx"]),
    st.sampled_from([0.0, 2.5, 5.0, -0.1, 1e7]),
    max_size=3,
)


@_settings(100)
@given(data=st.data())
def test_identify(data):
    m = machine(3)
    friction = data.draw(st.sampled_from([None, "viscous"]), label="friction")
    kind = data.draw(st.sampled_from(["regression"] * 3 + ["experiment", "tuple", "list", "hostile"]), label="data")
    base = recording()
    forces = None  # other forces, given to the run's with_forces inside the property
    if kind == "regression":
        run = regression_of_recording(friction)
        if chance(data, 4, "other forces"):
            forces = hostile_array(data, run.tau, "tau", 2)
    elif kind == "experiment":
        run = base
        forces = hostile_array(data, base.tau, "tau", 3)
    elif kind == "tuple":
        run = tuple(hostile_array(data, getattr(base, f), f, 6) for f in ("q", "qd", "qdd", "tau"))
    elif kind == "list":
        run = [regression_of_recording(friction), base]
    else:
        run = data.draw(st.sampled_from([None, [], [None], (1, 2), {"q": base.q}, base.q, "run.csv"]), label="run")
    method = option(data, "method", ["ols", "wls", "ols", "physical"])
    known = data.draw(st.one_of(st.none(), KNOWN), label="known")
    if known is not None and chance(data, 6, "hostile known"):
        known = data.draw(
            st.sampled_from(
                [
                    {"ma1": "5"},
                    {"ma1": None},
                    {"ma1": float("nan")},
                    {"nope": 1.0},
                    {1: 2.0},
                    ["ma1"],
                    "ma1",
                    dict(m.params),
                ]
            ),
            label="hostile known",
        )
    regularization = scalar(data, "regularization", st.sampled_from([0.0, 0.0, 1e-3, 1.0]), 6)
    nominal = None
    if chance(data, 6, "nominal"):
        nominal = data.draw(
            st.sampled_from([{"mp": 10.0}, {"mp": float("nan")}, {"mp": "x"}, {"zz": 1.0}, [1.0], {"ms": 1e300}]),
            label="nominal",
        )
    decimate = scalar(data, "decimate", st.sampled_from([None, None, None, 2]), 10)
    parameterization = option(data, "parameterization", ["named"], 15)
    model = m if not chance(data, 15, "no machine") else data.draw(st.sampled_from([None, "gantry3"]), label="model")
    names = ("model", "data", "method", "friction", "regularization", "nominal", "base", "parameterization", "known")
    names += ("decimate", "q", "qd", "qdd", "tau", "t", "Y")
    ok, result = outcome(
        lambda: gt.identify(
            model,
            run if forces is None else run.with_forces(forces),
            method=method,
            friction=friction,
            regularization=regularization,
            nominal=nominal,
            parameterization=parameterization,
            known=known,
            decimate=decimate,
        ),
        names,
    )
    if ok:
        finite_leaves(result, nan_allowed=("result.std", "result.covariance") if method == "physical" else ())
        assert set(result.fit) == set(m.actuators)
        ok, report = outcome(result.report, ())
        assert ok and report.startswith("# Identification")


# -- calibration -------------------------------------------------------------------------------------------------
CALIBRATE = ("model", "q", "x", "orientation", "known", "track_directions", "sigma", "orientation_sigma", "reach")
CALIBRATE += ("max_std",)


@_settings(40)
@given(data=st.data())
def test_calibrate(data):
    q, x = calibration_data()
    arguments = {
        "q": q,
        "x": x,
        "orientation": None,
        "known": None,
        "track_directions": False,
        "sigma": data.draw(st.sampled_from([1e-5, np.float32(1e-5), 2e-5]), label="sigma"),
        "orientation_sigma": 5e-5,
        "reach": 0.05,
        "max_std": np.float64(1e-3),
    }
    if not chance(data, 5, "a valid call"):  # most examples: something hostile, refused before the work
        arguments |= {
            "q": hostile_array(data, q, "q", 3),
            "x": hostile_array(data, x, "x", 3),
            "known": data.draw(st.sampled_from([None, ["A.dx"], {"q1.offset": 1e-3}, {"A.dx": True}, {"G": 1.0}])),
            "track_directions": scalar(data, "track_directions", st.just(False), 8),
            "sigma": scalar(data, "sigma", st.just(arguments["sigma"]), 4),
            "orientation_sigma": scalar(data, "orientation_sigma", st.just(5e-5), 8),
            "reach": scalar(data, "reach", st.sampled_from([0.05, 0.1]), 6),
            "max_std": scalar(data, "max_std", st.just(1e-3), 6),
        }
        if chance(data, 4, "orientation"):
            arguments["orientation"] = hostile_array(data, np.zeros_like(x), "orientation", 2)
    ok, result = outcome(lambda: gt.calibrate(machine(3), **arguments), CALIBRATE)
    if ok:
        event("calibrated")
        finite_leaves(result, nan_allowed=("result.std",))  # the held parameters' σ is NaN (documented)
        assert all(np.isfinite(result.std[n]) for n in result.identifiable)
        assert result.rms_after < 1e-4


@_settings(40)
@given(data=st.data())
def test_design_poses(data):
    m = machine(3)
    n = data.draw(st.sampled_from([14, 20, 40]), label="n")
    args = {
        "noise": data.draw(st.sampled_from([1e-5, np.float32(1e-5)]), label="noise"),
        "candidates": data.draw(st.sampled_from([40, 60]), label="candidates"),
        "exchanges": data.draw(st.sampled_from([0, 10, 30]), label="exchanges"),
        "seed": data.draw(st.sampled_from([0, 1]), label="seed"),
        "known": data.draw(st.sampled_from([None, ["A.dx"]]), label="known"),
        "track_directions": False,
    }
    if not data.draw(st.booleans(), label="a valid call"):
        n = scalar(data, "n", st.sampled_from([41, 60, 10**6, 0, 2, 14]), 4)
        args |= {
            "noise": scalar(data, "noise", st.just(1e-5), 4),
            "candidates": scalar(data, "candidates", st.sampled_from([40, 60]), 4),
            "exchanges": scalar(data, "exchanges", st.sampled_from([0, 10]), 4),
            "seed": scalar(data, "seed", st.just(0), 6),
            "known": data.draw(st.sampled_from([None, ["A.dx"], {"nope": 1.0}, "A.dx", {"A.dx": "1"}]), label="known"),
            "track_directions": scalar(data, "track_directions", st.just(False), 6),
        }
    ok, result = outcome(lambda: calibration.design_poses(m, n, **args), ("n", *args))
    if ok:
        finite_leaves(result)
        assert result.x.shape == (n, 3) and result.q.shape == (n, 3) and result.condition >= 1.0


@_settings(60)
@given(data=st.data())
def test_calibrated_predict_and_inverse_kinematics(data):
    result = calibrated()
    q, x = calibration_data()
    n = data.draw(st.integers(1, 4), label="N")
    single = data.draw(st.booleans(), label="single")
    which = data.draw(st.sampled_from(["predict", "inverse_kinematics"]), label="method")
    rows = q[:n] if which == "predict" else x[:n]
    if chance(data, 4, "far away"):
        rows = rows + data.draw(st.sampled_from([0.01, -0.3, 1.0, 1e3, 1e150]), label="offset")
    value = hostile_array(data, rows[0] if single else rows, "q" if which == "predict" else "x", 5)
    ok, out = outcome(lambda: getattr(result, which)(value), ("q", "x"))
    if ok:
        finite_leaves(out)
        assert out.shape == ((3,) if single else (n, 3))


# -- export -------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def export():
    pytest.importorskip("mujoco", reason="the MuJoCo export needs mujoco: pip install 'gtau[mujoco]'")
    from gtau_runtime import export

    return export


@functools.cache
def reference_state(dof: int):
    """(x, xd, qpos, qvel) at a state in the workspace (the export's own)."""
    from gtau_runtime import export

    x = np.array([1.0, 0.3, 1.0, 0.05, -0.03][:dof])
    xd = np.array([0.1, -0.2, 0.05, 0.2, -0.1][:dof])
    qpos, qvel = export.mjcf_state(machine(dof), x, xd)
    return x, xd, qpos, qvel


@pytest.mark.parametrize("dof", [3, 5], ids=["gantry3", "gantry5"])
@_settings(60)
@given(data=st.data())
def test_mjcf_state(export, dof, data):
    x, xd, _, _ = reference_state(dof)
    if chance(data, 3, "other pose"):
        x = x + np.array(data.draw(st.tuples(*[st.floats(-0.5, 0.5)] * dof), label="dx"))
    xd = xd * data.draw(st.sampled_from([1.0, 0.0, 10.0, 1e6, 1e150, 1e300]), label="rate scale")
    x_arg, xd_arg = hostile_array(data, x, "x"), hostile_array(data, xd, "xd")
    ok, result = outcome(lambda: export.mjcf_state(machine(dof), x_arg, xd_arg), ("x", "xd"))
    if ok:
        finite_leaves(result)
        nq, nv = export.state_sizes(machine(dof))
        assert result[0].shape == (nq,) and result[1].shape == (nv,)


@pytest.mark.parametrize("dof", [3, 5], ids=["gantry3", "gantry5"])
@_settings(80)
@given(data=st.data())
def test_task_state_and_acceleration(export, dof, data):
    _, _, qpos, qvel = reference_state(dof)
    qpos, qvel = qpos.copy(), qvel.copy()
    i = len(qpos) - 7
    if chance(data, 4, "other rotation"):
        qpos[i + 3 : i + 7] = data.draw(
            st.sampled_from(
                [[0, 0, 0, 0], [1e-300, 0, 0, 0], [1e300, 1e300, 0, 0], [0.5**0.5, 0, 0, 0.5**0.5], [0, 0, 1, 0]]
            ),
            label="quaternion",
        )
    with np.errstate(over="ignore"):  # inf entries: hostile values too
        qvel = qvel * data.draw(st.sampled_from([1.0, 0.0, 1e6, 1e150, 1e300]), label="rate scale")
        qacc = qvel * data.draw(st.sampled_from([1.0, -3.0, 1e200]), label="acceleration scale")
    args = {"qpos": hostile_array(data, qpos, "qpos"), "qvel": hostile_array(data, qvel, "qvel")}
    if data.draw(st.booleans(), label="acceleration"):
        args["qacc"] = hostile_array(data, qacc, "qacc")
        ok, result = outcome(lambda: export.task_acceleration(machine(dof), **args), tuple(args))
        shapes = [(dof,)]
    else:
        ok, result = outcome(lambda: export.task_state(machine(dof), **args), tuple(args))
        shapes = [(dof,), (dof,)]
    if ok:
        finite_leaves(result)
        results = [result] if "qacc" in args else list(result)
        assert [r.shape for r in results] == shapes
