"""Property-based tests of the machines' public API (issue 13, hardening).

For any input (any shape, dtype, memory layout, Python lists, ragged lists, None, scalars, NaN,
inf, huge, tiny and out-of-workspace values) every method of both machines either returns
finite values that are equal between the native (default) and C backends (``check``: to ``RTOL`` of the
size of the terms the kernel sums, through the conditioning of what it solves), or raises a
``ValueError`` whose message starts with the name of one of the call's arguments (``"x: ..."``,
``"xd, xdd: ..."``). No other exception, no warning, no NaN or inf in a result (except where
documented: masked rows, the condition number of an unreachable pose).

The strategies mostly draw valid motions in the workspace box (so the comparison between the
backends runs often) and mix in hostile values, layouts, dtypes and structures.

The same examples on every run (``SETTINGS``): ``derandomize`` (each test's seed is a hash of
its source), no example database, a bounded number of examples, and no constants collected
from the local modules loaded (``independent_of_local_constants``). The file runs in about 30 s
(the native modules and C libraries are compiled once per checkout, on first use).
"""

from __future__ import annotations

import functools
import inspect
import re
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.internal.conjecture import providers as hypothesis_providers

import gtau_runtime as gt

RTOL = 1e-12
"""Native against C (two builds of the generated C, each fusing multiply-adds where its compiler
and flags choose), relative to the size of the
terms summed: README, "Numba = C (1e-12)" (about 4500 eps; the differences measured in 100000
random examples stay below 30 eps of the sizes ``check`` compares to)."""
VELOCITY_TERMS = 10.0
"""1/m: the Christoffel symbols are below about 10·|M| per metre (link offsets of 0.1 m)."""
GRAVITY = 10.0
"""m/s^2: gravity terms are below about 10·|M|."""
OVERFLOW = 1e300
"""Terms or results beyond this are at the end of the float range: an intermediate that overflows
in one build may stay finite in the other's fused multiply-add (a rate of 1e154, squared), so one backend
raises "non-finite" where the other returns ~1e307. Either outcome is accepted there."""
RESIDUAL = 1e-12
"""Forward kinematics verifies every pose to loop-closure residuals below this (m^2)."""

SETTINGS = settings(
    max_examples=300,
    deadline=None,
    derandomize=True,
    database=None,
    print_blob=False,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)
DOFS = pytest.mark.parametrize("dof", [3, 5], ids=["gantry3", "gantry5"])


@pytest.fixture(scope="module", autouse=True)
def independent_of_local_constants():
    """Hypothesis draws now and then a literal constant of the local (not installed) modules
    loaded so far: of the generated kernels, of ``gtau_runtime``, of ``codegen`` (which other test
    files import), of pytest plugins. The examples would change with a regeneration, an edit of
    the runtime and with the other files of the session, and even within a session as modules
    are loaded. Hypothesis 6.173.2 (pinned in pyproject.toml) has no setting for this, so its
    collection is replaced, for this module's tests, by an empty set: the examples drawn depend
    only on this file, the model's workspace and parameters, and Hypothesis's own constants. The
    pools of constants Hypothesis caches are dropped on entry (they hold those collected so far)
    and on exit, so that other modules' tests keep their usual examples."""
    for name in ("_get_local_constants", "CONSTANTS_CACHE", "Constants"):
        assert hasattr(hypothesis_providers, name), f"hypothesis {name} gone: how are local constants disabled now?"
    empty = hypothesis_providers.Constants()
    with pytest.MonkeyPatch.context() as patch:
        hypothesis_providers.CONSTANTS_CACHE.cache.clear()
        patch.setattr(hypothesis_providers, "_get_local_constants", lambda: empty)
        yield
    hypothesis_providers.CONSTANTS_CACHE.cache.clear()


@functools.cache
def machines(dof: int) -> tuple[gt.GantryMachine, gt.GantryMachine]:
    """(native, C) machine of the default geometry: the runtime's default path (a CPython
    extension module) and the C library through ctypes, the same generated C behind two
    bindings and two compilers' flags (the kernels' agreement with Numba's is tests/test_native.py)."""
    cls = gt.Gantry3 if dof == 3 else gt.Gantry5
    return cls(), cls(backend="c")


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
    """q of poses (N, n) in the workspace (the default backend's IK; the centre of the box where it fails)."""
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
FLOAT = re.compile(r"-?(\d+\.\d*|\d+(?=e))(e[+-]?\d+)?|\binf\b|\bnan\b")
"""A float in a message (not a sample index): e.g. the condition number of a singular matrix is
rounding noise, and so a different one from each backend."""


def same_failure(a: str, b: str, machine) -> bool:
    """Equal messages up to floats (see FLOAT) and, for a sample the kernels cannot handle, up to
    the reason: far outside the workspace the domain checks run on rounding noise, and which one
    fails first may depend on the backend's rounding (the two fuse multiply-adds at different
    places; e.g. the 5-DOF IK at Y = 1e100: Numba's polished root landed on rY = -pi/2 exactly,
    status 4, C's did not and failed at link F, status 12)."""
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


def assert_close(name: str, a: np.ndarray, b: np.ndarray, scale: np.ndarray, rtol: float) -> None:
    """Rows (samples) equal to ``rtol`` of ``scale`` (per sample)."""
    bad = np.abs(a - b).max(axis=1, initial=0.0) > rtol * scale
    if bad.any():
        i = int(np.argmax(bad))
        raise AssertionError(f"{name}: native and c differ at sample {i}: {a[i].tolist()} vs {b[i].tolist()}")


def check(dof: int, call, names: tuple[str, ...], single_of, nan_allowed=False, terms=None) -> None:
    """The property: both backends fail alike with a ValueError naming an argument, or both give
    finite results equal to RTOL per sample (NaN only in rows masked as not ok, or where
    ``nan_allowed``); bool results (but ``ok``) equal where ok; ``iterations`` not compared.

    Equal to RTOL of the larger of the result and ``terms()`` per sample (one size for all
    results, or result name -> size; None: for all): the size of the terms the kernel sums,
    which may cancel (a sum that is mathematically 0, e.g. velocity forces along X by
    translation invariance, is exactly 0 in C and the rounding of the fused multiply-adds in
    Numba), and where the kernel solves or inverts, that size through the conditioning of the
    solve (``solve_size``, ``_inverse_sizes``, ``condition_size``, ``actuator_sensitivity``).
    RTOL is the backends' agreement on what they compute directly; each size says how far that
    agreement carries. Sizes beyond the float range (inf) leave nothing to compare; NaN sizes
    (0·inf) are ignored."""
    native_machine, c_machine = machines(dof)
    (ok_a, a), (ok_b, b) = outcome(native_machine, call), outcome(c_machine, call)
    names_re = "|".join(re.escape(name) for name in names)
    event("result" if ok_a and ok_b else "ValueError" if not (ok_a or ok_b) else "one backend raised")
    if ok_a != ok_b and at_overflow(a if ok_b else b, b if ok_b else a, single_of, terms):
        assert re.match(rf"^({names_re}): ", a if ok_b else b), "the error does not name an argument"
        event("overflow boundary: one backend raised")
        return
    if not ok_a or not ok_b:
        assert not ok_a and not ok_b, f"only one backend raised: native {a!r}, c {b!r}"
        assert re.match(rf"^({names_re})(, ({names_re}))*: ", a), f"the error does not name an argument: {a!r}"
        assert same_failure(a, b, native_machine), f"the backends' messages differ: native {a!r}, c {b!r}"
        return
    single = single_of()
    la, lb = leaves(a), leaves(b)
    assert [(n, v.shape, v.dtype) for n, v in la] == [(n, v.shape, v.dtype) for n, v in lb]
    if not single:
        assert len({v.shape[:1] for _, v in la}) == 1 and la[0][1].ndim >= 1, "results of unequal batch sizes"
    ok = dict(la).get("ok")
    if ok is not None:
        assert ok.dtype == bool and np.array_equal(ok, dict(lb)["ok"]), "native and c disagree on ok"
        ok = _rows(ok, single)[:, 0]
    sizes = _sizes(terms)
    for (name, va), (_, vb) in zip(la, lb):
        if name == "ok":
            continue
        va, vb = _rows(va, single), _rows(vb, single)
        rows = np.ones(va.shape[0], bool) if ok is None else ok
        if name == "iterations":  # not compared: rounding may decide the last convergence test
            assert va.dtype.kind == "i"  # (one more Newton step in about 1 sample in 2500)
            continue
        if va.dtype == bool:  # e.g. ForwardKinematics.ambiguous: compared where both found the pose
            assert np.array_equal(va[rows], vb[rows]), f"{name}: native and c differ"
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
        scale = np.fmax(_largest(va, vb), np.fmax(sizes.get(name, 0.0), sizes.get(None, 0.0)))
        assert_close(name, va[finite], vb[finite], scale[finite], RTOL)


def at_overflow(message: str, result, single_of, terms) -> bool:
    """Whether the sample one backend found non-finite is at the end of the float range (OVERFLOW)
    in the other backend's result or in the size of its terms."""
    match = re.match(r"^\w+: sample (\d+): non-finite ", message)
    if match is None:
        return False
    i, single = int(match.group(1)), single_of()
    largest = max(np.abs(_rows(v, single)[i]).max(initial=0.0) for _, v in leaves(result) if v.dtype.kind == "f")
    try:
        sizes = _sizes(terms)
    except ValueError:  # the sizes are computed with the native backend, which may be the one that raised
        sizes = {}
    return largest >= OVERFLOW or any(np.asarray(size)[i] >= OVERFLOW for size in sizes.values() if np.ndim(size))


def _sizes(terms) -> dict:
    """``terms()`` as a dict: result name -> size per sample; None: the size for every result."""
    if terms is None:
        return {}
    sizes = terms()
    return sizes if isinstance(sizes, dict) else {None: sizes}


def combine(*sizes) -> dict:
    """The larger of sizes (each per sample, or result name -> per sample) per result."""
    combined: dict = {}
    for size in sizes:
        for name, value in (size if isinstance(size, dict) else {None: size}).items():
            combined[name] = value if name not in combined else np.fmax(combined[name], value)
    return combined


def _single(value):
    """Whether a successfully handled argument was a single sample."""
    return lambda: np.asarray(value).ndim == 1


# -- the size of the terms a kernel sums (for arguments the call accepted) --------------------------
def _per_sample(value, n: int) -> np.ndarray:
    """The largest |entry| of each of the n samples of ``value``."""
    with np.errstate(all="ignore"):
        return np.abs(np.asarray(value, dtype=np.float64).reshape(n, -1)).max(axis=1)


def _poses(dof: int, x) -> np.ndarray:
    with np.errstate(all="ignore"):
        return np.asarray(x, dtype=np.float64).reshape(-1, dof)


def kinematic_size(rate: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
    """m/s^2: |xdd| + 10/m·|xd|^2 + 10 m/s^2, the accelerations in the regressor's columns."""
    with np.errstate(all="ignore"):
        return acceleration + VELOCITY_TERMS * rate**2 + GRAVITY


def force_size(dof: int, x, rate, acceleration, params, space="task") -> np.ndarray:
    """Per sample (N, N·m): |M|·kinematic_size, a bound on M·xdd, the velocity forces and gravity."""
    x = _poses(dof, x)
    mass = _per_sample(machines(dof)[0].mass_matrix(x, params=params, space=space), len(x))
    with np.errstate(all="ignore"):
        return mass * kinematic_size(rate, acceleration)


def motion_sizes(dof: int, x, xd=None, xdd=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x (N, n), |xd| (N,), |xdd| (N,)); zero rates where not given."""
    x = _poses(dof, x)
    zero = np.zeros(len(x))
    rate = zero if xd is None else _per_sample(xd, len(x))
    return x, rate, zero if xdd is None else _per_sample(xdd, len(x))


def joint_sizes(dof: int, q, qd, qdd, warm: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The task motion (x, |xd|, |xdd|) of an actuator motion (the native backend's)."""
    x, xd, xdd = machines(dof)[0].task_motion(q, qd, qdd, warm_start=warm)
    return motion_sizes(dof, x, xd, xdd)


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
        _single(v["x"]),
    )


@DOFS
@SETTINGS
@given(data=st.data())
def test_jacobians(dof, data):
    v = draw_samples(data, dof, TASK)
    check(dof, lambda m: m.jacobians(v["x"]), ("x",), _single(v["x"]), terms=lambda: jacobian_sizes(dof, v["x"]))


def _inverse_sizes(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per matrix A (..., k, k): (k·κ·||A||_2, κ). Of a matrix and its inverse the kernel computes
    one from the other (which one is its choice): if A = B^-1, δA = -A·δB·A, and the backends' B
    agreeing to RTOL of its entries (||δB||_2 <= k·RTOL·||B||_2) gives |δA| <= RTOL·k·κ·||A||_2,
    κ = ||A||_2·||B||_2, the condition number of both."""
    with np.errstate(all="ignore"):
        singular = np.linalg.svd(matrices, compute_uv=False)
        condition = singular[..., 0] / singular[..., -1]
        return matrices.shape[-1] * condition * singular[..., 0], condition


def jacobian_sizes(dof: int, x) -> dict[str, np.ndarray]:
    """The robot Jacobian and its inverse, and the leg Jacobians and theirs: the size of an
    inverse (``_inverse_sizes``; the kernels refuse poses beyond their [limits] on κ). The other
    results (platform-point Jacobians, drY/dx) are compared to RTOL of their own size."""
    poses = _poses(dof, x)
    jacobians = machines(dof)[0].jacobians(poses)
    sizes = {}
    for name, inverse in (("robot", "inverse_robot"), ("leg", "inverse_leg")):
        for of in (name, inverse):
            size = _inverse_sizes(getattr(jacobians, of))[0]
            sizes[of] = size.reshape(len(poses), -1).max(axis=1)
    return sizes


@DOFS
@SETTINGS
@given(data=st.data())
def test_condition_number(dof, data):
    v = draw_samples(data, dof, TASK)
    check(
        dof,
        lambda m: m.condition_number(v["x"]),
        ("x",),
        _single(v["x"]),
        nan_allowed=True,
        terms=lambda: condition_size(dof, v["x"]),
    )


def condition_size(dof: int, x) -> np.ndarray:
    """n·κ^2 (κ of dx/dq): the singular values move by at most ||δJ||_2 <= n·RTOL·σ_max, so
    δκ/κ <= ||δJ||_2·(1/σ_min + 1/σ_max) ≈ n·RTOL·κ. κ: the native backend's result (NaN where
    the pose is unreachable: not compared)."""
    condition = np.atleast_1d(machines(dof)[0].condition_number(_poses(dof, x)))
    return dof * condition**2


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
        _single(v["x"]),
        terms=lambda: torque_size(dof, v["x"], v["xd"], v["xdd"], params, parameterization),
    )


def torque_size(dof: int, x, xd, xdd, params, parameterization: str) -> np.ndarray:
    """The forces summed: force_size, or for Φ_b·θ_b the sum of |Φ_b|·|θ_b| with the regressor's
    entries bounded by kinematic_size (Φ_b's own entries may be the rounding of cancelled terms)."""
    poses, rate, acceleration = motion_sizes(dof, x, xd, xdd)
    if parameterization == "named":
        return force_size(dof, poses, rate, acceleration, params)
    machine = machines(dof)[0]
    phi = machine.regressor(x, xd, xdd, parameterization="barycentric")
    phi = phi.reshape(len(poses), dof, len(machine.barycentric_params))
    theta = np.abs(machine.parameter_vector(params, "barycentric"))
    with np.errstate(all="ignore"):
        return np.maximum((np.abs(phi) @ theta).max(axis=1), kinematic_size(rate, acceleration) * theta.sum())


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
        _single(v["x"]),
        terms=lambda: kinematic_size(*motion_sizes(dof, v["x"], v["xd"], v["xdd"])[1:]),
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
        _single(v["x"]),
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
        _single(v["x"]),
        terms=lambda: state_sizes(dof, method, v["x"], v["xd"], params, space),
    )


def state_sizes(dof: int, method: str, x, xd, params, space: str) -> dict[str, np.ndarray]:
    """C: |M|·10/m·|xd| per sample; c = F(x, xd, 0) - g of dynamics_terms: the velocity forces and
    gravity (force_size)."""
    x, rate, _ = motion_sizes(dof, x, xd)
    if method == "dynamics_terms":
        return {"1": force_size(dof, x, rate, 0.0, params, space)}
    mass = _per_sample(machines(dof)[0].mass_matrix(x, params=params, space=space), len(x))
    with np.errstate(all="ignore"):
        return {"": mass * VELOCITY_TERMS * rate}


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
        _single(v["x"]),
        terms=lambda: solve_size(dof, v["x"], v["xd"], v["tau"], params),
    )


def solve_size(dof: int, x, xd, tau, params) -> np.ndarray:
    """Per sample, m/s^2 and rad/s^2: ẍ solves M·ẍ = f, f = J^T·τ - C·ẋ - g (J = dq/dx). The
    backends' M and f agree to RTOL of their terms (|M| and F = |J|·|τ| + force_size), so
    Δẍ = M^-1·(Δf - ΔM·ẍ) (first order; each solve's own rounding, about n·eps·κ·|ẍ|, is
    smaller): with ||A||_∞ <= √n·||A||_2 and |M_ij| <= λ_max,

        |Δẍ|_∞ <= RTOL·√n·(F/λ_min + n·κ·|ẍ|_∞),  κ = λ_max/λ_min,

    |ẍ| the native backend's result. (κ: about 2 on the 3-DOF machine and up to about 250 on
    the 5-DOF one (kg and kg·m^2) in the workspace with nominal parameters; up to the runtime's
    MASS_MATRIX_CONDITION_LIMIT with odd ones, where ẍ keeps few digits and so does the test.)"""
    poses, rate, _ = motion_sizes(dof, x, xd)
    machine = machines(dof)[0]
    eigenvalues = np.abs(np.linalg.eigvalsh(machine.mass_matrix(poses, params=params).reshape(-1, dof, dof)))
    smallest, condition = eigenvalues.min(axis=1), eigenvalues.max(axis=1) / eigenvalues.min(axis=1)
    jacobian = _per_sample(machine.jacobians(poses).inverse_robot, len(poses))
    acceleration = _per_sample(machine.forward_dynamics(x, xd, tau, params=params), len(poses))
    with np.errstate(all="ignore"):
        forces = force_size(dof, poses, rate, 0.0, params) + jacobian * _per_sample(tau, len(poses))
        return np.sqrt(dof) * (forces / smallest + dof * condition * acceleration)


FK_GUESS = "guess" in inspect.signature(gt.GantryMachine.forward_kinematics).parameters
"""Whether forward_kinematics takes a ``guess`` (the first sample's warm start): drawn where it does."""


def draw_guess(data, dof: int) -> dict:
    """No guess (mostly), a pose in the workspace box, or now and then a hostile one."""
    if not FK_GUESS or data.draw(st.integers(0, 2), label="guess") != 1:
        return {}
    pose = np.array(data.draw(row_strategy(machines(dof)[0], "pose"), label="guess pose"))
    if chance(data, 5, "hostile guess"):
        if data.draw(st.booleans(), label="guess structure"):
            return {"guess": structure(data, pose)}
        pose[data.draw(st.integers(0, dof - 1))] = data.draw(HOSTILE_VALUE, label="guess value")
    return {"guess": present(data, pose)}


@DOFS
@SETTINGS
@given(data=st.data())
def test_forward_kinematics(dof, data):
    v = draw_samples(data, dof, {"q": "q"})
    full, warm = draw_flag(data, "full"), draw_flag(data, "warm_start")
    errors = draw_choice(data, "errors", ("raise", "mask"))
    guess = draw_guess(data, dof)

    def call(m, q):
        return m.forward_kinematics(q, full=full, errors=errors, warm_start=warm, **guess)

    check(
        dof,
        lambda m: call(m, v["q"]),
        ("q", "full", "errors", "warm_start", *guess),
        _single(v["q"]),
        terms=lambda: actuator_sensitivity(dof, call, v["q"]),
    )


STEP = 1e-6
"""m: the central-difference step of ``actuator_sensitivity``: far above the rounding of q (about
1e-16 m), far below the distance over which the kinematics curve (0.1 m)."""


@functools.cache
def actuator_reach(dof: int) -> float:
    """m: the longest link (the 5-DOF machine's telescopic ones at their geometry length)."""
    return max(link.length for link in machines(dof)[0].link_geometry.values())


def actuator_sensitivity(dof: int, call, q) -> dict[str, np.ndarray]:
    """Per result and sample: |∂y/∂q|·Q, Q = max(|q|, actuator_reach) in m.

    The forward kinematics solves the loop closures |p_k - a_k(q)|^2 = L_k^2 by Newton to their
    rounding. That rounds at eps of the coordinates subtracted (carriage positions q, platform
    joints, link lengths): each backend's pose is the exact one of actuator positions off by
    about eps·Q (its backward error), so the backends' poses, and the results computed from them
    (task motion, joint-space dynamics), differ by about |∂y/∂q|·eps·Q. (Measured at 4000
    workspace samples: below 10·eps of this size, where up to 500·eps of |y| for the 5-DOF
    joint-space results.) ∂y/∂q: central differences (STEP) of the native backend's
    ``call(machine, q)``; inf for a sample without a result at q ± STEP (at the edge of the
    forward kinematics' domain, where the pose depends on q without bound)."""
    machine, poses = machines(dof)[0], _poses(dof, q)
    reach = np.maximum(_per_sample(poses, len(poses)), actuator_reach(dof))
    sizes = {}
    for j in range(dof):
        step = np.zeros(dof)
        step[j] = STEP
        for name, difference in _central_differences(machine, call, poses, step).items():
            slope = difference / (2 * STEP) * reach
            sizes[name] = slope if name not in sizes else np.maximum(sizes[name], slope)
    return sizes


def _central_differences(machine, call, q: np.ndarray, step: np.ndarray) -> dict[str, np.ndarray]:
    """Result name -> per sample the largest |call(q + step) - call(q - step)| (float results);
    sample by sample where the batch raises; inf for a sample without a result (or NaN)."""

    def difference(rows: np.ndarray) -> dict[str, np.ndarray]:
        plus, minus = leaves(call(machine, rows + step)), leaves(call(machine, rows - step))
        sizes = {}
        for (name, a), (_, b) in zip(plus, minus):
            if a.dtype.kind == "f":
                with np.errstate(all="ignore"):
                    d = np.abs(a - b).reshape(len(rows), -1).max(axis=1, initial=0.0)
                sizes[name] = np.where(np.isnan(d), np.inf, d)
        return sizes

    try:
        return difference(q)
    except ValueError:
        pass
    samples = []
    for i in range(len(q)):
        try:
            samples.append(difference(q[i : i + 1]))
        except ValueError:
            samples.append(None)
    names = next((list(sample) for sample in samples if sample is not None), [None])
    return {name: np.array([np.inf if d is None else d[name][0] for d in samples]) for name in names}


@DOFS
@SETTINGS
@given(data=st.data())
def test_task_motion(dof, data):
    v = draw_samples(data, dof, JOINT)
    warm = draw_flag(data, "warm_start")

    def call(m, q):
        return m.task_motion(q, v["qd"], v["qdd"], warm_start=warm)

    check(
        dof,
        lambda m: call(m, v["q"]),
        ("q", "qd", "qdd", "warm_start"),
        _single(v["q"]),
        terms=lambda: combine(
            task_motion_sizes(dof, v["q"], v["qd"], v["qdd"], warm), actuator_sensitivity(dof, call, v["q"])
        ),
    )


def task_motion_sizes(dof: int, q, qd, qdd, warm: bool) -> dict[str, np.ndarray]:
    """xd = J·qd, xdd = J·qdd + Jd·qd (J = dx/dq): |J|·|qd| and |J|·(|qdd| + 10/m·(|J|·|qd|)^2)."""
    machine = machines(dof)[0]
    x = _poses(dof, machine.forward_kinematics(q, warm_start=warm))
    jacobian = _per_sample(machine.jacobians(x).robot, len(x))
    rate, acceleration = _per_sample(qd, len(x)), _per_sample(qdd, len(x))
    with np.errstate(all="ignore"):
        return {"1": jacobian * rate, "2": jacobian * (acceleration + VELOCITY_TERMS * (jacobian * rate) ** 2)}


@DOFS
@SETTINGS
@given(data=st.data())
def test_inverse_dynamics_joint(dof, data):
    v = draw_samples(data, dof, JOINT)
    params, warm = draw_params(data, dof), draw_flag(data, "warm_start")

    def call(m, q):
        return m.inverse_dynamics_joint(q, v["qd"], v["qdd"], params=params, warm_start=warm)

    check(
        dof,
        lambda m: call(m, v["q"]),
        ("q", "qd", "qdd", "params", "warm_start"),
        _single(v["q"]),
        terms=lambda: combine(
            force_size(dof, *joint_sizes(dof, v["q"], v["qd"], v["qdd"], warm), params),
            actuator_sensitivity(dof, call, v["q"]),
        ),
    )


@DOFS
@SETTINGS
@given(data=st.data())
def test_regressor_joint(dof, data):
    v = draw_samples(data, dof, JOINT)
    warm = draw_flag(data, "warm_start")
    parameterization = draw_choice(data, "parameterization", ("named", "barycentric"))

    def call(m, q):
        return m.regressor_joint(q, v["qd"], v["qdd"], warm_start=warm, parameterization=parameterization)

    check(
        dof,
        lambda m: call(m, v["q"]),
        ("q", "qd", "qdd", "warm_start", "parameterization"),
        _single(v["q"]),
        terms=lambda: combine(
            kinematic_size(*joint_sizes(dof, v["q"], v["qd"], v["qdd"], warm)[1:]),
            actuator_sensitivity(dof, call, v["q"]),
        ),
    )
