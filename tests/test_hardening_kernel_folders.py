"""Hardening of kernel folders (issue 37): a folder is replaced only when it is provably one
``gtau generate`` wrote; a kernel folder is one unit (every file names the geometry and the
manifest it was generated with, and is sealed), so that a regenerated folder is loaded again in
the same process and a mixed or damaged one is refused by name; no file we read can block;
batch statuses mean the same in every backend; threads under every threading layer."""

from __future__ import annotations

import functools
import itertools
import json
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from helpers import DEFAULT_GEOMETRY, ROOT, geometry_file
from hypothesis import given, settings
from hypothesis import strategies as st

import gtau_runtime as gt
from codegen import generate
from gtau_runtime import _generated, _seal, cli, tables

GENERATED = ROOT / "generated"
POSE = np.array([1.0, 0.3, 1.0])


def _copy(source, target):
    shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__"))
    return target


@pytest.fixture
def kernels(tmp_path):
    """(geometry file, kernel folder beside it): private copies of the default geometry's."""
    geometry = tmp_path / "g.toml"
    shutil.copy(DEFAULT_GEOMETRY, geometry)
    return geometry, _copy(GENERATED / "gantry_tau", tmp_path / "g")


def run(capsys, *argv) -> tuple[int, str]:
    code = cli.main([str(a) for a in argv])
    return code, capsys.readouterr().err


def assert_one_line(code: int, err: str, *fragments: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


@pytest.fixture
def no_generation(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("the derivation started before the refusal")

    monkeypatch.setattr(generate, "render", forbidden)


# -- 1. no user file destroyed -----------------------------------------------------------------------
def test_generate_refuses_a_folder_that_only_holds_a_file_named_manifest_json(tmp_path, capsys, no_generation):
    """A web app's folder (its own manifest.json) was emptied by ``gtau generate --out``."""
    webapp = tmp_path / "webapp"
    (webapp / "src").mkdir(parents=True)
    (webapp / "manifest.json").write_text(json.dumps({"name": "my app", "start_url": "/"}))
    (webapp / "precious.txt").write_text("mine")
    (webapp / "src" / "app.js").write_text("app()")
    code, err = run(capsys, "generate", "--geometry", DEFAULT_GEOMETRY, "--out", webapp)
    assert_one_line(code, err, str(webapp), "holds no gtau kernel folder's manifest.json")
    assert (webapp / "precious.txt").read_text() == "mine" and (webapp / "src" / "app.js").read_text() == "app()"


def test_a_kernel_folder_with_anything_else_in_it_is_refused(kernels, capsys, no_generation):
    geometry, folder = kernels
    (folder / "notes.txt").write_text("mine")
    code, err = run(capsys, "generate", "--geometry", geometry, "--out", folder)
    assert_one_line(code, err, str(folder), "holds notes.txt, which its manifest does not list")
    (folder / "notes.txt").unlink()
    (folder / "gantry5.c").unlink()
    code, err = run(capsys, "generate", "--geometry", geometry, "--out", folder)
    assert_one_line(code, err, str(folder), "lacks files its manifest lists: gantry5.c")
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        _generated.listed_files(_manifest(folder)) - {"gantry5.c"}
    )


def _manifest(folder):
    return json.loads((folder / "manifest.json").read_text())


def test_a_kernel_folder_of_ours_is_replaced_with_its_caches(kernels):
    """Exactly the listed files (and Python's and Numba's caches of its modules): ours, replaced
    whole. A folder of an earlier version (manifest without a schema) is ours too."""
    geometry, folder = kernels
    (folder / "__pycache__").mkdir()
    (folder / "__pycache__" / "gantry3_numba.inverse_dynamics-1.py311.nbi").write_bytes(b"x")
    generate.refuse_foreign_folder(folder)
    old = _manifest(folder)
    del old["schema"]
    (folder / "manifest.json").write_text(json.dumps(old))
    generate.refuse_foreign_folder(folder)
    (folder / "__pycache__" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match=r"holds __pycache__/notes.txt, which its manifest does not list"):
        generate.refuse_foreign_folder(folder)
    fresh = folder.parent / "fresh"
    generate.write_folder({"manifest.json": "{}"}, fresh)
    assert [p.name for p in fresh.iterdir()] == ["manifest.json"]


def test_a_crashed_writers_staging_folders_are_removed_and_nothing_else(tmp_path):
    """Hidden ``.<name>-XXXX`` folders a crash left were never cleaned up."""
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = int(gone.stdout)
    folder = tmp_path / "k"
    abandoned = tmp_path / ".k-abc123"
    abandoned.mkdir()
    (abandoned / generate.STAGING_MARK).write_text(str(dead))
    (abandoned / "gantry3_numba.py").write_text("half")
    backup = tmp_path / f".k-old-{dead}-abc"
    backup.mkdir()
    (backup / generate.STAGING_MARK).write_text(str(dead))
    running = tmp_path / ".k-def456"
    running.mkdir()
    (running / generate.STAGING_MARK).write_text(str(os.getpid()))
    unmarked = tmp_path / ".k-user"
    unmarked.mkdir()
    (unmarked / "precious.txt").write_text("mine")
    generate.write_folder({"manifest.json": "{}"}, folder)
    assert not abandoned.exists() and not backup.exists()
    assert running.exists() and (unmarked / "precious.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".k-def456", ".k-user", "k"]


# -- 2. stale kernels in a running process -----------------------------------------------------------
def test_a_regenerated_folder_is_loaded_again_in_the_same_process(kernels):
    """Regenerating a folder from an edited geometry and loading it again gave the old kernels:
    the loaders were cached by the folder's path."""
    geometry, folder = kernels
    before = gt.Gantry3(geometry=geometry, backend="numpy")
    module = _generated.load_numba_module(folder, "gantry3")  # imported, nothing compiled
    q_before = before.inverse_kinematics(POSE)
    other = geometry_file("distinct_ce")
    geometry.write_bytes(other.read_bytes())  # the edit, and its regeneration
    shutil.rmtree(folder)
    _copy(GENERATED / "distinct_ce", folder)
    after = gt.Gantry3(geometry=geometry, backend="numpy")
    expected = gt.Gantry3(geometry=other, backend="numpy").inverse_kinematics(POSE)
    np.testing.assert_array_equal(after.inverse_kinematics(POSE), expected)
    assert np.abs(expected - q_before).max() > 1e-3
    assert after.link_geometry["C"].carriage != before.link_geometry["C"].carriage
    again = _generated.load_numba_module(folder, "gantry3")
    assert again is not module and again.GEOMETRY_SHA256 == _generated.sha256_of(other) != module.GEOMETRY_SHA256


# -- 3. mixed kernel folders -------------------------------------------------------------------------
def _load(folder, name):
    """Load kernel file ``name`` of ``folder`` the way its backend does (nothing compiled)."""
    if name.endswith("_numpy.py"):
        return _generated.load_numpy_module(folder, name.split("_")[0])
    if name.endswith("_numba.py"):
        return _generated.load_numba_module(folder, name.split("_")[0])
    return _generated.kernel_file(folder, name)


@pytest.mark.parametrize("name", ["gantry3_numpy.py", "gantry3_numba.py", "gantry3.c", "gantry5.h"])
def test_a_file_from_another_geometry_is_refused(kernels, name):
    """A folder whose manifest matches the geometry but one file of which comes from another
    geometry loaded silently and gave wrong q."""
    geometry, folder = kernels
    shutil.copy(GENERATED / "distinct_ce" / name, folder / name)
    with pytest.raises(
        ValueError, match=rf"{name} does not belong to its kernel folder: it was generated from another"
    ):
        _load(folder, name)
    if name == "gantry3_numpy.py":
        with pytest.raises(ValueError, match=r"does not belong to its kernel folder"):
            gt.Gantry3(geometry=geometry, backend="numpy")


def test_an_edited_or_truncated_file_is_refused(kernels):
    geometry, folder = kernels
    module = folder / "gantry3_numpy.py"
    text = module.read_text()
    module.write_text(text.replace("STATUS = {", "STATUS = {\n    -1: 'edited',", 1))
    with pytest.raises(ValueError, match=r"gantry3_numpy.py does not belong to its kernel folder: its seal does not"):
        _load(folder, module.name)
    module.write_text(text[: len(text) // 2])  # a SyntaxError once imported
    with pytest.raises(ValueError, match=r"gantry3_numpy.py does not belong to its kernel folder: it has no seal"):
        gt.Gantry3(geometry=geometry, backend="numpy")
    module.write_text("")
    with pytest.raises(ValueError, match=r"gantry3_numpy.py does not belong to its kernel folder: it is empty"):
        gt.Gantry3(geometry=geometry, backend="numpy")


def test_a_file_of_another_generation_is_refused(kernels):
    """The same geometry, another manifest (another generator version, say): every file names
    its manifest's sha256, so neither side is taken for the other."""
    geometry, folder = kernels
    manifest = _manifest(folder)
    manifest["generator"]["gtau_codegen"] = "0.0.9"
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"generated with another manifest.json \(the manifest is damaged"):
        gt.Gantry3(geometry=geometry, backend="numpy")


def test_a_c_library_of_other_kernels_is_refused(kernels, tmp_path):
    """The library carries its folder's identity (``<machine>_kernel_identity``)."""
    geometry, folder = kernels
    source = tmp_path / "other.c"
    identity = f"{'0' * 64} {'1' * 64}"
    source.write_text(f'const char *gantry3_kernel_identity(void) {{ return "{identity}"; }}\n')
    library = tmp_path / "libother.so"
    subprocess.run([_generated.compiler(), "-shared", "-fPIC", str(source), "-o", str(library)], check=True)
    with pytest.raises(ValueError, match=r"libother.so was not compiled from .* \(its identity names other kernels\)"):
        _generated.load_c_library(folder, "gantry3", library)
    with pytest.raises(ValueError, match=r"cannot be loaded as gantry5's C library"):
        _generated.load_c_library(folder, "gantry5", library)


# -- 7, 8. damaged kernel folders: one line, never a traceback or a hang ------------------------------
def _nested(depth: int) -> str:
    return "[" * depth + "]" * depth


DAMAGE = {
    "a list": lambda m: "[]",
    "geometry a string": lambda m: json.dumps({**m, "geometry": "x"}),
    "no machines": lambda m: json.dumps({**m, "machines": None}),
    "an empty machine": lambda m: json.dumps({**m, "machines": {**m["machines"], "gantry3": {}}}),
    "nested 100000 deep": lambda m: _nested(100_000),
    "not json": lambda m: "{",
    "latin-1": lambda m: json.dumps(m)[:-1] + ', "x": "\xe9"}',
}


@pytest.mark.parametrize("damage", list(DAMAGE), ids=list(DAMAGE))
def test_a_damaged_manifest_is_one_line_through_the_api_and_the_cli(kernels, capsys, tmp_path, damage):
    geometry, folder = kernels
    text = DAMAGE[damage](_manifest(folder))
    (folder / "manifest.json").write_bytes(text.encode("latin-1" if damage == "latin-1" else "utf-8"))
    with pytest.raises(ValueError, match=r"^kernels: .*manifest.json") as error:
        gt.Gantry3(geometry=geometry, kernels=folder, backend="numpy")
    assert "\n" not in str(error.value) and len(str(error.value).replace(str(tmp_path), "")) < 400
    poses = tables.write_table(tmp_path / "x.csv", {"X": [1.0], "Y": [0.3], "Z": [1.0]}, cli.TASK_UNITS)
    code, err = run(capsys, "ik", poses, "-o", tmp_path / "q.csv", "--geometry", geometry, "--kernels", folder)
    assert_one_line(code, err, "manifest.json")


def test_a_missing_module_is_one_line(kernels, capsys, tmp_path):
    """A missing module file raised FileNotFoundError through the API."""
    geometry, folder = kernels
    (folder / "gantry3_numpy.py").unlink()
    with pytest.raises(ValueError, match=r"gantry3's file gantry3_numpy.py cannot be read .*No such file"):
        gt.Gantry3(geometry=geometry, backend="numpy")


def test_a_fifo_as_the_manifest_is_refused_not_waited_on(kernels, tmp_path):
    """A FIFO as ``manifest.json`` blocked ``gtau ik`` until it was killed."""
    geometry, folder = kernels
    (folder / "manifest.json").unlink()
    os.mkfifo(folder / "manifest.json")
    poses = tables.write_table(tmp_path / "x.csv", {"X": [1.0], "Y": [0.3], "Z": [1.0]}, cli.TASK_UNITS)
    command = [sys.executable, "-m", "gtau_runtime", "ik", str(poses), "-o", str(tmp_path / "q.csv")]
    done = subprocess.run(
        [*command, "--geometry", str(geometry), "--backend", "numpy"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2 and "manifest.json is not a regular file" in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


# -- 4, 12. statuses mean the same in every backend; raw kernels refuse other dtypes ------------------
def test_the_backends_give_the_same_reason_at_the_5dof_search_box_corners():
    """The numpy backend named another failed check than Numba and C where the rY root lay
    exactly on the interval's end (rY = -pi/2), which only some roundings reach."""
    machines = {backend: gt.Gantry5(backend=backend) for backend in ("numpy", "c")}
    bounds = machines["c"].model["forward_kinematics"]["search_bounds"][:5]
    grid = np.array(list(itertools.product(*[(lo, 0.5 * (lo + hi), hi) for lo, hi in bounds])))
    spec = machines["c"].model["kernels"]["ik"]
    statuses = {}
    for backend, machine in machines.items():
        outputs = [np.empty((len(grid), *o["shape"])) for o in spec["outputs"]]
        statuses[backend] = np.zeros(len(grid), dtype=np.int32)
        machine._backend.run("ik", [grid, *outputs], statuses[backend])
    np.testing.assert_array_equal(statuses["numpy"], statuses["c"])
    assert (statuses["c"] != 0).sum() > len(grid) // 2  # most of the box's corners are unreachable


def test_raw_kernels_refuse_an_output_of_another_dtype(gantry3):
    """An int64 output array was written truncated, with status 0."""
    import numba

    kernels = gantry3.numba_kernels
    theta = gantry3.parameter_vector()
    tau = np.zeros(3, dtype=np.int64)
    with pytest.raises(numba.core.errors.TypingError, match=r"inverse_dynamics: tau: expected a float64 array"):
        kernels.inverse_dynamics(POSE, np.zeros(3), np.zeros(3), theta, tau)
    numpy_kernels = _generated.load_numpy_module(gantry3.folder, "gantry3")
    with pytest.raises(TypeError, match=r"inverse_dynamics_batch: tau: expected a float64 array, got int64"):
        numpy_kernels.inverse_dynamics(POSE, np.zeros(3), np.zeros(3), theta, tau)
    assert (tau == 0).all()


# -- 9. threads under every threading layer ----------------------------------------------------------
THREADS = textwrap.dedent(
    """
    import sys, threading
    import numba, numpy as np
    import gtau_runtime as gt
    from helpers import random_motion

    m = gt.Gantry3(backend="numba")  # its thread pool (the default, native batches run in the caller's thread)
    x, xd, xdd = random_motion(m, 256, seed=9)
    expected = m.inverse_dynamics(x[:63], xd[:63], xdd[:63])  # the serial loop, no thread pool
    expected = np.vstack([expected] + [m.inverse_dynamics(x[i:i + 63], xd[i:i + 63], xdd[i:i + 63])
                                       for i in range(63, 256, 63)])
    results, errors = {}, []

    def work(k):
        try:
            for _ in range(30):
                results[k] = m.inverse_dynamics(x, xd, xdd)  # 256 samples: the thread pool
        except Exception as error:
            errors.append(error)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert all(np.array_equal(r, expected) for r in results.values()) and len(results) == 4
    print(numba.threading_layer())
    """
)


@pytest.mark.parametrize("layer", ["workqueue", "omp", "tbb"])
def test_concurrent_batches_under_each_threading_layer(layer):
    """Batch calls of 64 or more samples from several threads aborted the process (SIGABRT)
    under Numba's ``workqueue`` layer, its fallback where no OpenMP or TBB runtime loads."""
    if layer == "tbb":
        pytest.importorskip("tbb", reason="TBB is not installed (Numba's tbb layer needs it)")
    environment = {**os.environ, "NUMBA_THREADING_LAYER": layer, "PYTHONPATH": str(ROOT / "tests")}
    done = subprocess.run(
        [sys.executable, "-c", THREADS], capture_output=True, text=True, timeout=600, env=environment, cwd=ROOT
    )
    if layer == "omp" and "No threading layer could be loaded" in done.stderr:
        pytest.skip("no OpenMP runtime on this machine")
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split()[-1] == layer


# -- 13. documentation that agrees with the code -------------------------------------------------------
def test_the_geometry_path_without_suffix_names_the_file_beside_its_kernel_folder(kernels):
    """``geometry=`` may be the path without ``.toml``; in the layout ``gtau generate`` creates
    (``g.toml`` and ``g/``) that path named the kernel folder and was refused."""
    geometry, folder = kernels
    machine = gt.Gantry3(geometry=geometry.with_suffix(""), backend="numpy")
    assert machine.geometry_file == geometry.resolve() and machine.folder == folder


def test_a_2d_task_array_in_an_npz_reads_as_its_columns(tmp_path):
    """The ``tables`` docstring listed a 2-D ``x`` array that the loader refused."""
    x = np.array([[1.0, 0.3, 1.0], [1.1, 0.2, 0.9]])
    path = tmp_path / "x.npz"
    np.savez(path, x=x, xd=0 * x)
    columns = tables.read_columns(path, {"X": "m", "Y": "m", "Z": "m", "Xd": "m/s"})
    np.testing.assert_array_equal(np.column_stack([columns[c] for c in "XYZ"]), x)
    np.savez(path, x=x[:, :2])
    with pytest.raises(ValueError, match=r"array x has 2 columns \(expected 3 or 5"):
        tables.read_columns(path, {"X": "m"})


def test_every_committed_file_is_sealed_and_names_its_manifest():
    for folder in sorted(p for p in GENERATED.iterdir() if p.is_dir()):
        manifest = _generated.read_manifest(folder)
        for name in sorted(_generated.listed_files(manifest.data) - {"manifest.json"}):
            data = (folder / name).read_bytes()
            assert _seal.check(data, manifest.data["geometry"]["sha256"], manifest.sha256) is None, name


# -- the loader fed damaged folders (property-based) ---------------------------------------------------
LOADER_SETTINGS = settings(max_examples=80, deadline=None, derandomize=True, database=None, print_blob=False)
FILES = sorted(p.name for p in (GENERATED / "gantry_tau").iterdir() if p.is_file())
DAMAGES = ("truncate", "flip bytes", "append", "delete", "replace with JSON", "add a file")


@st.composite
def damages(draw):
    """One damage to one file of a kernel folder: (file, kind, position in [0, 1), bytes)."""
    return (
        draw(st.sampled_from(FILES)),
        draw(st.sampled_from(DAMAGES)),
        draw(st.floats(0.0, 1.0, exclude_max=True)),
        draw(st.binary(min_size=1, max_size=64)),
        draw(
            st.recursive(
                st.none() | st.integers() | st.text(max_size=8),
                lambda c: st.lists(c) | st.dictionaries(st.text(max_size=8), c),
                max_leaves=8,
            )
        ),
    )


@pytest.fixture(scope="module")
def damageable(tmp_path_factory):
    """A kernel folder and its geometry, restored before each example."""
    root = tmp_path_factory.mktemp("damaged")
    geometry = root / "g.toml"
    shutil.copy(DEFAULT_GEOMETRY, geometry)
    return geometry, _copy(GENERATED / "gantry_tau", root / "g")


@LOADER_SETTINGS
@given(damage=damages())
def test_a_damaged_folder_loads_right_or_is_refused_by_name(damageable, damage):
    """Any damage to one file: the loader raises a one-line ValueError naming the kernel folder
    (every listed file is checked, used or not); a file added beside them changes nothing (the
    machine loads and gives the intact folder's results). Never another exception."""
    geometry, folder = damageable
    name, kind, where, data, value = damage
    path = folder / name
    original = (GENERATED / "gantry_tau" / name).read_bytes()
    extra = folder / "extra.txt"
    try:
        if kind == "truncate":
            path.write_bytes(original[: int(where * len(original))])
        elif kind == "flip bytes":
            at = int(where * len(original))
            path.write_bytes(
                original[:at] + bytes(b ^ 0x5A for b in original[at : at + len(data)]) + original[at + len(data) :]
            )
        elif kind == "append":
            path.write_bytes(original + data)
        elif kind == "delete":
            path.unlink()
        elif kind == "replace with JSON":
            path.write_text(json.dumps(value))
        else:
            extra.write_bytes(data)
        try:
            machine = gt.Gantry3(geometry=geometry, kernels=folder, backend="numpy")
            q = machine.inverse_kinematics(POSE)
        except ValueError as error:
            message = str(error)
            assert message.startswith("kernels: ") and str(folder) in message and "\n" not in message, message
        else:
            np.testing.assert_array_equal(q, _intact_q())
            assert kind == "add a file", (name, kind)  # every listed file is checked, used or not
    finally:
        path.write_bytes(original)
        extra.unlink(missing_ok=True)


@functools.cache
def _intact_q() -> np.ndarray:
    return gt.Gantry3(backend="numpy").inverse_kinematics(POSE)
