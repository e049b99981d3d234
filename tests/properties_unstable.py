"""NOT COLLECTED (work in progress, issue 13): property-based tests of the machines' public API (issue 13, hardening).

For any input (any shape, dtype, memory layout, Python lists, ragged lists, None, scalars, NaN,
inf, huge, tiny and out-of-workspace values) every method of both machines either returns
finite values that are equal between the Numba and C backends (to ``RTOL`` per sample), or
raises a ``ValueError`` whose message starts with the name of one of the call's arguments
(``"x: ..."``, ``"xd, xdd: ..."``). No other exception, no warning, no NaN or inf in a result
(except where documented: masked rows, the condition number of an unreachable pose).

The strategies mostly draw valid motions in the workspace box (so the comparison between the
backends runs often) and mix in hostile values, layouts, dtypes and structures. Fixed seed
(``derandomize``), bounded examples: the file runs in well under two minutes.
"""

from __future__ import annotations

import functools
import re
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import gtau_runtime as gt

RTOL = 1e-12
"""Numba (FMA contraction allowed) against C (``-ffp-contract=off``): README, "Numba = C (1e-12)"."""
RESIDUAL = 1e-12
"""Forward kinematics verifies every pose to loop-closure residuals below this (m^2)."""

SETTINGS = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    print_blob=False,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)
DOFS = pytest.mark.parametrize("dof", [3, 5], ids=["gantry3", "gantry5"])


@functools.cache
def machines(dof: int) -> tuple[gt.GantryMachine, gt.GantryMachine]:
    """(Numba, C) machine of the default geometry."""
    cls = gt.Gantry3 if dof == 3 else gt.Gantry5
    return cls(backend="numba"), cls(backend="c")


# -- values --------------------------------------------------------------------------------------
EXTREMES = [
    float("nan"),
    float("inf"),
    -float("inf"),
    np.finfo(np.float64).max,
    -1e308,
    1e200,
    -1e154,
    1e154,
    1e100,
    1e-308,
    5e-324,
    -0.0,
    1e6,
    -1e3,
    10.0,
    3.0,
    -0.5,
]
HOSTILE_VALUE = st.one_of(st.sampled_from(EXTREMES), st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10))
AXES = ("x", "y", "z", "rx", "rz")


def chance(data, one_in: int, label: str) -> bool:
    """True about once in ``one_in`` draws (a middle value: Hypothesis favours the ends of a range)."""
    return data.draw(st.integers(1, one_in), label=label) == (one_in + 1) // 2


def row_strategy(machine: gt.GantryMachine, kind: str, margin: float = 0.0) -> st.SearchStrategy:
    """One sample: a pose in the workspace box, or rates, accelerations, forces of plausible size."""
    if kind in ("pose", "q"):
        bounds = [machine.workspace[axis] for axis in AXES[: machine.dof]]
        return st.tuples(*(st.floats(lo + margin, hi - margin) for lo, hi in bounds))
    size = {"rate": 3.0, "accel": 30.0, "force": 1000.0}[kind]
    return st.tuples(*(st.floats(-size, size) for _ in range(machine.dof)))


def actuator_positions(dof: int, poses: np.ndarray) -> np.ndarray:
    """q of poses (N, n) in the workspace (the Numba IK; the centre of the box where it fails)."""
    q, ok = machines(dof)[0].inverse_kinematics(poses, errors="mask")
    centre = [1.0, 0.3, 1.0, 0.0, 0.0][:dof]
    q[~ok] = machines(dof)[0].inverse_kinematics(np.array(centre))
    return q


# -- presentations of an array: layouts, dtypes, Python containers --------------------------------
def _strided(a: np.ndarray) -> np.ndarray:
    big = np.full(tuple(2 * s for s in a.shape), -7.0)
    big[tuple(slice(None, None, 2) for _ in a.shape)] = a
    return big[tuple(slice(None, None, 2) for _ in a.shape)]


def _cast(a: np.ndarray, dtype) -> np.ndarray:
    with np.errstate(all="ignore"):
        return a.astype(dtype)


def _integers(a: np.ndarray) -> np.ndarray:
    if np.isfinite(a).all() and np.abs(a).max() < 1e12:
        return np.rint(a).astype(np.int64)
    return a


def _readonly(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a.setflags(write=False)
    return a


PRESENTATIONS = {
    "array": lambda a: a,
    "fortran": np.asfortranarray,
    "strided": _strided,
    "negative strides": lambda a: np.flip(np.flip(a).copy()),
    "transposed view": lambda a: np.ascontiguousarray(a.T).T,
    "broadcast (zero strides)": lambda a: np.broadcast_to(a[:1], a.shape) if a.ndim == 2 else a,
    "readonly": _readonly,
    "list": lambda a: a.tolist(),
    "tuple": lambda a: tuple(map(tuple, a.tolist())) if a.ndim == 2 else tuple(a.tolist()),
    "list of arrays": lambda a: list(a),
    "float32": lambda a: _cast(a, np.float32),
    "float16": lambda a: _cast(a, np.float16),
    "longdouble": lambda a: a.astype(np.longdouble),
    "int64": _integers,
    "big-endian": lambda a: a.astype(">f8"),
    "memoryview": lambda a: memoryview(np.ascontiguousarray(a)),
}
WEIGHTED_PRESENTATIONS = ["array"] * (len(PRESENTATIONS) - 1) + sorted(PRESENTATIONS)


def present(data, a: np.ndarray):
    return PRESENTATIONS[data.draw(st.sampled_from(WEIGHTED_PRESENTATIONS), label="presentation")](a)


def _ragged(a: np.ndarray):
    value = a.tolist()
    if a.ndim == 2:
        value[-1] = value[-1][:-1] if len(value) > 1 else [value[-1], value[-1]]
    else:
        value[-1] = [value[-1]]
    return value


def _with(a: np.ndarray, entry):
    value = a.tolist()
    if a.ndim == 2:
        value[0][0] = entry
    else:
        value[0] = entry
    return value


STRUCTURES = {
    "None": lambda a, shape: None,
    "float scalar": lambda a, shape: 1.5,
    "int scalar": lambda a, shape: 3,
    "numpy scalar": lambda a, shape: np.float64(1.0),
    "string": lambda a, shape: "1.0, 0.3, 1.0",
    "bytes": lambda a, shape: b"\x00\x01",
    "dict": lambda a, shape: {"x": 1.0},
    "set": lambda a, shape: {1.0, 2.0},
    "empty list": lambda a, shape: [],
    "nested empty list": lambda a, shape: [[]],
    "generator": lambda a, shape: (v for v in a.tolist()),
    "other shape": lambda a, shape: np.ones(shape),
    "extra axis": lambda a, shape: a[..., None],
    "leading axis": lambda a, shape: a[None],
    "flattened": lambda a, shape: a.reshape(-1),
    "transposed": lambda a, shape: a.T,
    "a column short": lambda a, shape: a[..., :-1],
    "empty batch": lambda a, shape: a.reshape(-1, a.shape[-1])[:0],
    "complex": lambda a, shape: a + 0j,
    "complex, imaginary": lambda a, shape: a + 1j,
    "bool": lambda a, shape: a != 0,
    "object": lambda a, shape: a.astype(object),
    "str": lambda a, shape: a.astype(str),
    "bytes array": lambda a, shape: a.astype("S8"),
    "datetime": lambda a, shape: np.zeros(a.shape, "datetime64[s]"),
    "timedelta": lambda a, shape: np.zeros(a.shape, "timedelta64[s]"),
    "structured": lambda a, shape: np.zeros(a.shape, dtype=[("v", "f8")]),
    "huge ints": lambda a, shape: np.full(a.shape, 10**30, dtype=object).tolist(),
    "uint64 max": lambda a, shape: np.full(a.shape, np.iinfo(np.uint64).max, dtype=np.uint64),
    "ragged": lambda a, shape: _ragged(a),
    "None inside": lambda a, shape: _with(a, None),
    "string inside": lambda a, shape: _with(a, "abc"),
    "complex inside": lambda a, shape: _with(a, 1 + 2j),
    "list inside": lambda a, shape: _with(a, [1.0, 2.0]),
    "masked array": lambda a, shape: np.ma.masked_array(a, mask=np.ones(a.shape, bool)),
}
SHAPES = st.lists(st.integers(0, 6), max_size=4).map(tuple)


def structure(data, a: np.ndarray):
    kind = data.draw(st.sampled_from(sorted(STRUCTURES)), label="structure")
    return STRUCTURES[kind](a, data.draw(SHAPES, label="shape"))


def draw_samples(data, dof: int, kinds: dict[str, str]) -> dict:
    """Arguments ``kinds`` (name -> row kind) of one call: matching batches (or single samples)
    of valid values, then now and then hostile values, and each in some presentation; now and
    then one of them replaced by a hostile structure."""
    machine = machines(dof)[0]
    single = data.draw(st.booleans(), label="single")
    n = 1 if single else data.draw(st.integers(1, 5), label="N")
    arrays = {}
    for name, kind in kinds.items():
        rows = [data.draw(row_strategy(machine, kind), label=name) for _ in range(n)]
        arrays[name] = np.array(rows, dtype=np.float64).reshape(n, dof)
        if kind == "q":
            arrays[name] = actuator_positions(dof, arrays[name])
            if chance(data, 5, "perturb q"):
                arrays[name] += data.draw(st.floats(-0.01, 0.01), label="dq")
    if chance(data, 5, "hostile values"):
        for _ in range(data.draw(st.integers(1, 3))):
            name = data.draw(st.sampled_from(sorted(arrays)))
            i, j = data.draw(st.integers(0, n - 1)), data.draw(st.integers(0, dof - 1))
            arrays[name][i, j] = data.draw(HOSTILE_VALUE, label="value")
    values = {name: present(data, a[0] if single else a) for name, a in arrays.items()}
    if chance(data, 10, "hostile structure"):
        name = data.draw(st.sampled_from(sorted(values)))
        values[name] = structure(data, arrays[name][0] if single else arrays[name])
    return values


# -- options and parameters ----------------------------------------------------------------------
HOSTILE_OPTIONS = [None, 0, 1, 1.0, "", "RAISE", b"raise", "yes", [True], np.array([True, False]), {"a": 1}]


def draw_flag(data, name: str):
    if not chance(data, 20, f"hostile {name}"):
        return data.draw(st.sampled_from([True, False, np.bool_(True), np.bool_(False)]), label=name)
    return data.draw(st.sampled_from(HOSTILE_OPTIONS), label=name)


def draw_choice(data, name: str, options: tuple[str, ...]):
    if not chance(data, 20, f"hostile {name}"):
        return data.draw(st.sampled_from(options), label=name)
    odd = [np.array([options[0]]), [options[0]], options[0].upper(), f" {options[0]}", np.str_(options[-1])]
    return data.draw(st.sampled_from(HOSTILE_OPTIONS + odd), label=name)


HOSTILE_PARAMETER = [
    float("nan"),
    float("inf"),
    -float("inf"),
    1e308,
    -1e308,
    1e200,
    1e-300,
    -5.0,
    None,
    1 + 1j,
    np.complex128(2.0),
    "abc",
    "12.5",
    "",
    True,
    np.bool_(False),
    np.ones(2),
    np.ones((1, 1)),
    np.array([]),
    [1.0],
    np.array(2.5),
    np.float32(2.0),
    np.int64(3),
    10**400,
    np.datetime64(1, "s"),
    object(),
]


def draw_params(data, dof: int, parameterization: str = "named"):
    """None, a mapping of some names to values, or a full vector; now and then hostile."""
    machine = machines(dof)[0]
    nominal = machine.barycentric_params if parameterization == "barycentric" else machine.params
    names = list(nominal)
    kind = data.draw(st.sampled_from(["none"] * 3 + ["mapping"] * 3 + ["vector"] * 2), label="params")
    kind = "other" if chance(data, 20, "odd params") else kind
    if kind == "none":
        return None
    factor = st.floats(0.8, 1.2)
    if kind == "mapping":
        keys = data.draw(st.lists(st.sampled_from(names), min_size=1, max_size=3, unique=True), label="keys")
        params = {
            k: nominal[k] * data.draw(factor) + (data.draw(st.floats(0, 2)) if nominal[k] == 0 else 0) for k in keys
        }
        if chance(data, 5, "hostile entry"):
            params[data.draw(st.sampled_from(keys))] = data.draw(st.sampled_from(HOSTILE_PARAMETER), label="entry")
        if chance(data, 20, "unknown key"):
            params[data.draw(st.sampled_from(["mass", "ma9", "", "MP", 1, None, (1, 2)]))] = 1.0
        return params
    vector = np.array([v * data.draw(factor) for v in nominal.values()])
    if kind == "vector":
        if chance(data, 5, "hostile entry"):
            vector[data.draw(st.integers(0, len(names) - 1))] = data.draw(HOSTILE_VALUE, label="entry")
        return present(data, vector)
    return data.draw(
        st.sampled_from(
            [
                vector[:-1],
                np.r_[vector, 1.0],
                vector[None],
                vector + 0j,
                vector.astype(object),
                vector.astype(str),
                vector > 0,
                _ragged(vector),
                _with(vector, None),
                "mp",
                5.0,
                {1.0, 2.0},
                [],
                np.zeros((0,)),
                iter(vector.tolist()),
                [{"mp": 1.0}],
            ]
        ),
        label="odd params",
    )


# -- the property ----------------------------------------------------------------------------------
FLOAT = re.compile(r"-?(\d+\.\d*|\d+(?=e))(e[+-]?\d+)?")
"""A float in a message (not a sample index): e.g. the condition number of a singular matrix is
rounding noise, and so a different one from each backend."""


def same_failure(a: str, b: str, machine) -> bool:
    """Equal messages up to floats (see FLOAT) and, for a sample the kernels cannot handle, up to
    the reason: far outside the workspace the domain checks run on rounding noise, and which one
    fails first may depend on the backend's rounding (Numba fuses multiply-adds, C does not; e.g.
    the 5-DOF IK at Y = 1e100: Numba's polished root lands on rY = -pi/2 exactly, status 4, C's
    does not and fails at link F, status 12)."""
    a, b = FLOAT.sub("#", a), FLOAT.sub("#", b)
    if a == b:
        return True
    marker = " cannot be handled: "
    if marker not in a or marker not in b:
        return False
    (head_a, reason_a), (head_b, reason_b) = a.split(marker, 1), b.split(marker, 1)
    count = re.compile(r" \(\d+ samples fail\)$")
    if head_a != head_b or count.findall(reason_a) != count.findall(reason_b):
        return False
    event("the backends name different reasons")
    reasons = {FLOAT.sub("#", r) for r in machine.numba_kernels.STATUS.values()}
    return {count.sub("", reason_a), count.sub("", reason_b)} <= reasons


def outcome(machine, call):
    """(True, result) or (False, the ValueError's message); anything else (another exception type,
    a warning) fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            return True, call(machine)
        except ValueError as error:
            return False, str(error)


def leaves(result, prefix: str = "") -> list[tuple[str, np.ndarray]]:
    """The arrays of a result (named tuples and dataclasses by field name)."""
    if hasattr(result, "_fields"):
        return [leaf for f in result._fields for leaf in leaves(getattr(result, f), prefix + f)]
    if isinstance(result, gt.Jacobians):
        return [leaf for f, v in vars(result).items() for leaf in leaves(v, prefix + f)]
    if isinstance(result, tuple):  # (M, c, g), (x, xd, xdd), or (value, ok) of errors="mask"
        named = [
            ("ok" if isinstance(v, (bool, np.bool_, np.ndarray)) and np.asarray(v).dtype == bool else str(k), v)
            for k, v in enumerate(result)
        ]
        return [leaf for name, v in named for leaf in leaves(v, prefix + name)]
    return [(prefix, np.asarray(result))]


def _rows(a: np.ndarray, single: bool) -> np.ndarray:
    return a.reshape(1 if single else a.shape[0], -1)


def _largest(*arrays: np.ndarray) -> np.ndarray:
    return np.max([np.abs(a).max(axis=1, initial=0.0) for a in arrays], axis=0)


def assert_close(name: str, a: np.ndarray, b: np.ndarray, scale: np.ndarray, rtol) -> None:
    """Rows (samples) equal to ``rtol`` (per sample, or one for all) of ``scale`` (per sample)."""
    bad = np.abs(a - b).max(axis=1, initial=0.0) > rtol * scale
    if bad.any():
        i = int(np.argmax(bad))
        raise AssertionError(f"{name}: numba and c differ at sample {i}: {a[i].tolist()} vs {b[i].tolist()}")


def check(dof: int, call, names: tuple[str, ...], single_of, nan_allowed=False, scale_with=None, rtol=None) -> None:
    """The property: both backends fail alike with a ValueError naming an argument, or both give
    finite results equal to RTOL per sample (NaN only in rows masked as not ok, or where
    ``nan_allowed``). ``scale_with``: result -> the results whose size sets the scale of its
    rounding (default: itself); ``rtol()``: a tolerance per sample instead of RTOL."""
    numba_machine, c_machine = machines(dof)
    (ok_a, a), (ok_b, b) = outcome(numba_machine, call), outcome(c_machine, call)
    names_re = "|".join(re.escape(name) for name in names)
    event("result" if ok_a and ok_b else "ValueError" if not (ok_a or ok_b) else "one backend raised")
    if not ok_a or not ok_b:
        assert not ok_a and not ok_b, f"only one backend raised: numba {a!r}, c {b!r}"
        assert re.match(rf"^({names_re})(, ({names_re}))*: ", a), f"the error does not name an argument: {a!r}"
        assert same_failure(a, b, numba_machine), f"the backends' messages differ: numba {a!r}, c {b!r}"
        return
    single = single_of()
    la, lb = leaves(a), leaves(b)
    assert [(n, v.shape, v.dtype) for n, v in la] == [(n, v.shape, v.dtype) for n, v in lb]
    if not single:
        assert len({v.shape[:1] for _, v in la}) == 1 and la[0][1].ndim >= 1, "results of unequal batch sizes"
    ok = dict(la).get("ok")
    if ok is not None:
        assert ok.dtype == bool and np.array_equal(ok, dict(lb)["ok"]), "numba and c disagree on ok"
        ok = _rows(ok, single)[:, 0]
    tolerance = RTOL if rtol is None else rtol()
    rows_a = {name: _rows(v, single) for name, v in la}
    for (name, va), (_, vb) in zip(la, lb):
        if name == "ok":
            continue
        va, vb = _rows(va, single), _rows(vb, single)
        rows = np.ones(va.shape[0], bool) if ok is None else ok
        if name == "iterations":
            assert va.dtype.kind == "i"
            continue
        assert va.dtype == np.float64, f"{name}: dtype {va.dtype}"
        if name == "residual":
            assert (np.abs(va[rows]) < RESIDUAL).all() and (np.abs(vb[rows]) < RESIDUAL).all()
            continue
        assert np.isnan(va[~rows]).all() and np.isnan(vb[~rows]).all(), f"{name}: masked rows are not NaN"
        finite = rows & np.isfinite(va).all(axis=1)
        if nan_allowed:
            assert np.array_equal(np.isnan(va), np.isnan(vb)), f"{name}: NaN in one backend only"
            assert not np.isinf(va).any() and not np.isinf(vb).any(), f"{name}: inf"
        else:
            assert finite[rows].all() and np.isfinite(vb[rows]).all(), f"{name}: non-finite values returned"
        scale = _largest(va, vb, *(rows_a[other] for other in (scale_with or {}).get(name, ())))
        rows_tolerance = tolerance if np.ndim(tolerance) == 0 else tolerance[finite]
        assert_close(name, va[finite], vb[finite], scale[finite], rows_tolerance)


def _single(value, dof: int):
    """Whether a successfully handled argument was a single sample."""
    return lambda: np.asarray(value).ndim == 1


# -- the calls ---------------------------------------------------------------------------------
TASK = {"x": "pose"}
MOTION = {"x": "pose", "xd": "rate", "xdd": "accel"}
JOINT = {"q": "q", "qd": "rate", "qdd": "accel"}


@DOFS
@SETTINGS
@given(data=st.data())
def test_inverse_kinematics(dof, data):
    v = draw_samples(data, dof, TASK)
    full, errors = draw_flag(data, "full"), draw_choice(data, "errors", ("raise", "mask"))
    check(
        dof,
        lambda m: m.inverse_kinematics(v["x"], full=full, errors=errors),
        ("x", "full", "errors"),
        _single(v["x"], dof),
    )


@DOFS
@SETTINGS
@given(data=st.data())
def test_jacobians(dof, data):
    v = draw_samples(data, dof, TASK)
    check(dof, lambda m: m.jacobians(v["x"]), ("x",), _single(v["x"], dof))


@DOFS
@SETTINGS
@given(data=st.data())
def test_condition_number(dof, data):
    v = draw_samples(data, dof, TASK)
    check(dof, lambda m: m.condition_number(v["x"]), ("x",), _single(v["x"], dof), nan_allowed=True)


@DOFS
@SETTINGS
@given(data=st.data())
def test_inverse_dynamics(dof, data):
    v = draw_samples(data, dof, MOTION)
    parameterization = draw_choice(data, "parameterization", ("named", "barycentric"))
    known = isinstance(parameterization, str) and parameterization in ("named", "barycentric")
    params = draw_params(data, dof, parameterization if known else "named")
    check(
        dof,
        lambda m: m.inverse_dynamics(v["x"], v["xd"], v["xdd"], params=params, parameterization=parameterization),
        ("x", "xd", "xdd", "params", "parameterization"),
        _single(v["x"], dof),
    )


@DOFS
@SETTINGS
@given(data=st.data())
def test_regressor(dof, data):
    v = draw_samples(data, dof, MOTION)
    parameterization = draw_choice(data, "parameterization", ("named", "barycentric"))
    check(
        dof,
        lambda m: m.regressor(v["x"], v["xd"], v["xdd"], parameterization=parameterization),
        ("x", "xd", "xdd", "parameterization"),
        _single(v["x"], dof),
    )


@DOFS
@SETTINGS
@given(data=st.data(), method=st.sampled_from(["mass_matrix", "gravity"]))
def test_terms_of_the_pose(dof, data, method):
    v = draw_samples(data, dof, TASK)
    params, space = draw_params(data, dof), draw_choice(data, "space", ("task", "actuator"))
    check(
        dof,
        lambda m: getattr(m, method)(v["x"], params=params, space=space),
        ("x", "params", "space"),
        _single(v["x"], dof),
    )


@DOFS
@SETTINGS
@given(data=st.data(), method=st.sampled_from(["coriolis_matrix", "dynamics_terms"]))
def test_terms_of_the_state(dof, data, method):
    v = draw_samples(data, dof, {"x": "pose", "xd": "rate"})
    params, space = draw_params(data, dof), draw_choice(data, "space", ("task", "actuator"))
    check(
        dof,
        lambda m: getattr(m, method)(v["x"], v["xd"], params=params, space=space),
        ("x", "xd", "params", "space"),
        _single(v["x"], dof),
        scale_with={"1": ("2",)},  # dynamics_terms: c = F(x, xd, 0) - g rounds at the size of g
    )


@DOFS
@SETTINGS
@given(data=st.data())
def test_forward_dynamics(dof, data):
    v = draw_samples(data, dof, {"x": "pose", "xd": "rate", "tau": "force"})
    params = draw_params(data, dof)
    check(
        dof,
        lambda m: m.forward_dynamics(v["x"], v["xd"], v["tau"], params=params),
        ("x", "xd", "tau", "params"),
        _single(v["x"], dof),
        rtol=lambda: solve_tolerance(dof, v["x"], params),
    )


def solve_tolerance(dof: int, x, params) -> np.ndarray:
    """Per sample: the solve M·xdd = f amplifies the backends' last-bit differences (Numba may
    fuse multiply-adds, C does not) by up to the condition number of M (measured: below 30·κ·eps)."""
    mass = machines(dof)[0].mass_matrix(x, params=params).reshape(-1, dof, dof)
    eigenvalues = np.abs(np.linalg.eigvalsh(mass))
    return np.maximum(RTOL, 1e3 * np.finfo(np.float64).eps * eigenvalues.max(axis=1) / eigenvalues.min(axis=1))


@DOFS
@SETTINGS
@given(data=st.data())
def test_forward_kinematics(dof, data):
    v = draw_samples(data, dof, {"q": "q"})
    full, warm = draw_flag(data, "full"), draw_flag(data, "warm_start")
    errors = draw_choice(data, "errors", ("raise", "mask"))
    check(
        dof,
        lambda m: m.forward_kinematics(v["q"], full=full, errors=errors, warm_start=warm),
        ("q", "full", "errors", "warm_start"),
        _single(v["q"], dof),
    )


@DOFS
@SETTINGS
@given(data=st.data())
def test_task_motion(dof, data):
    v = draw_samples(data, dof, JOINT)
    warm = draw_flag(data, "warm_start")
    check(
        dof,
        lambda m: m.task_motion(v["q"], v["qd"], v["qdd"], warm_start=warm),
        ("q", "qd", "qdd", "warm_start"),
        _single(v["q"], dof),
    )


@DOFS
@SETTINGS
@given(data=st.data())
def test_inverse_dynamics_joint(dof, data):
    v = draw_samples(data, dof, JOINT)
    params, warm = draw_params(data, dof), draw_flag(data, "warm_start")
    check(
        dof,
        lambda m: m.inverse_dynamics_joint(v["q"], v["qd"], v["qdd"], params=params, warm_start=warm),
        ("q", "qd", "qdd", "params", "warm_start"),
        _single(v["q"], dof),
    )


@DOFS
@SETTINGS
@given(data=st.data())
def test_regressor_joint(dof, data):
    v = draw_samples(data, dof, JOINT)
    warm = draw_flag(data, "warm_start")
    parameterization = draw_choice(data, "parameterization", ("named", "barycentric"))
    check(
        dof,
        lambda m: m.regressor_joint(v["q"], v["qd"], v["qdd"], warm_start=warm, parameterization=parameterization),
        ("q", "qd", "qdd", "warm_start", "parameterization"),
        _single(v["q"], dof),
    )
