"""A real install: the wheel in a fresh virtual environment, outside the checkout; the kernel
search order; the extras' errors; ``gtau generate --machine``.

The wheel test (marked ``slow``; CI runs it) builds the wheel from the checkout's files copied to
a temporary folder, installs it with ``[codegen]`` into a new virtual environment there and runs
a script from a folder outside the checkout: both machines against this process's results, the
extras that are not installed (their one-line errors), a modified geometry generated with the
installed ``gtau`` and loaded with ``kernels=``. The checkout must be left as it was.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import tomllib
import venv
from pathlib import Path

import pytest
from helpers import DEFAULT_GEOMETRY, ROOT, random_motion

import gtau_runtime as gt
from gtau_runtime import _generated
from gtau_runtime._extras import EXTRAS, MissingExtra, require

EDIT = ("length = 1.09", "length = 1.10")
"""The modified geometry: link A 1 cm longer (the default geometry's first ``length = 1.09``)."""
RUN_ARTEFACTS = re.compile(
    r"__pycache__|^!! (\.hypothesis|\.pytest_cache|build/numba-cache)/"
    r"|^!! build/c/[^/]+/(lib[a-z0-9_]+-[0-9a-f]{16}|tmp[^/]*)\.so$"
    r"|^!! build/native/[0-9a-f]{16}/(gtau_native_[a-z0-9_]+|tmp[^/]*)\.(cpython[^/]*\.)?(so|lock)$"
)
"""Ignored files the test session itself writes into the checkout while the wheel test runs, in
this process or in a parallel pytest worker (not compared): Numba's caches (next to the kernels,
or a worker's in build/numba-cache/), Hypothesis's and pytest's, and the C libraries the
checkout's runtime builds on first use (named by a hash, moved into place from a temporary
file: ``_generated.build_c_library``), and so its native modules (``_native``, with their lock
files). The wheel's runtime, run outside with an environment that
names no folder of the checkout (``_outside_env``), writes none of them."""


def _checkout_state() -> str:
    done = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=all", "--ignored"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        pytest.skip("the checkout is not a git repository")
    return "\n".join(line for line in done.stdout.splitlines() if not RUN_ARTEFACTS.search(line))


def _copy_sources(destination: Path) -> None:
    """The checkout's tracked and not-ignored files (what a clone or an sdist has)."""
    listed = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, capture_output=True, check=True
    ).stdout
    for name in filter(None, listed.decode().split("\0")):
        source = ROOT / name
        if source.is_file():
            target = destination / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)


def test_every_committed_kernel_folder_is_packaged():
    """pyproject.toml lists each geometry's kernel folder as package data (setuptools needs the
    list): a geometry added to geometry/ without it would be missing from the wheel."""
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    for geometry in sorted((ROOT / "geometry").glob("*.toml")):
        package = f"gtau_runtime.kernels.{geometry.stem}"
        assert package in setuptools["packages"], package
        assert setuptools["package-dir"][package] == f"generated/{geometry.stem}"
        assert (ROOT / "generated" / geometry.stem / "manifest.json").is_file()


def test_kernel_search_order(tmp_path):
    """``kernels=`` first, then the folder beside the geometry file, then the packaged kernels
    (of the same file only); the error names where it looked and the command to run."""
    mine = tmp_path / "gantry_tau.toml"
    shutil.copy(DEFAULT_GEOMETRY, mine)  # the packaged geometry's bytes under its name: packaged kernels
    assert gt.Gantry3(geometry=mine).folder == ROOT / "generated" / "gantry_tau"
    beside = tmp_path / "gantry_tau"
    shutil.copytree(ROOT / "generated" / "gantry_tau", beside, ignore=shutil.ignore_patterns("__pycache__"))
    assert gt.Gantry3(geometry=mine).folder == beside
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(beside, elsewhere)
    assert gt.Gantry3(geometry=mine, kernels=elsewhere).folder == elsewhere
    assert gt.Gantry3(geometry=mine, kernels=tmp_path).folder == beside  # a parent of <stem>/ also names it

    edited = tmp_path / "edited" / "gantry_tau.toml"
    edited.parent.mkdir()
    edited.write_text(DEFAULT_GEOMETRY.read_text().replace(*EDIT, 1))
    with pytest.raises(ValueError, match=r"has changed since the kernels in .*generated/gantry_tau were generated"):
        gt.Gantry3(geometry=edited)
    with pytest.raises(ValueError, match=r"kernels: .*elsewhere: generated from another version of the geometry"):
        gt.Gantry3(geometry=edited, kernels=elsewhere)
    other = tmp_path / "my_machine.toml"
    other.write_text(edited.read_text())
    with pytest.raises(ValueError) as error:
        gt.Gantry3(geometry=other)
    expected = _generated.generate_command(other, tmp_path / "my_machine")
    assert f"looked in {tmp_path / 'my_machine'}" in str(error.value) and f"run `{expected}`" in str(error.value)
    with pytest.raises(ValueError, match=r"kernels: expected a path to a kernel folder, got int 3"):
        gt.Gantry3(kernels=3)


def test_generate_refuses_to_replace_a_folder_that_holds_no_kernels(tmp_path, capsys):
    """``--out`` is replaced as a whole: a folder with other files in it is refused up front."""
    from gtau_runtime import cli

    (tmp_path / "notes.txt").write_text("mine")
    code = cli.main(["generate", "--out", str(tmp_path), "--machine", "gantry3"])
    assert code == 2 and "holds no gtau kernel folder's manifest.json" in capsys.readouterr().err
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_missing_extras_name_the_extra_to_install(monkeypatch, capsys):
    """Without an extra's packages its features raise ``MissingExtra`` (an ImportError) naming
    ``gtau[extra]``; the command line prints it on one line and exits 2."""
    from gtau_runtime import cli

    for extra, modules in EXTRAS.items():
        for module in modules:
            with monkeypatch.context() as hidden:
                hidden.setitem(sys.modules, module, None)  # find_spec: not installed
                expected = rf"needs {module}, which is not installed: pip install 'gtau\[{extra}\]'"
                with pytest.raises(MissingExtra, match=expected):
                    require(extra, "feature")
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.delitem(sys.modules, "gtau_runtime.plots", raising=False)  # imported again, as if first
    monkeypatch.delattr(gt, "plots", raising=False)
    code = cli.main(["plot", "machine", "--pose", "1", "0.3", "1", "-o", "figure.png"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "pip install 'gtau[plot]'" in err


def _outside_env() -> dict[str, str]:
    """This process's environment without what points an interpreter at the checkout: its
    import paths (PYTHONPATH, which a pytest worker extends with the checkout) and a Numba cache
    folder inside it (a pytest worker's)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP")}
    if Path(env.get("NUMBA_CACHE_DIR") or "/").resolve().is_relative_to(ROOT):
        del env["NUMBA_CACHE_DIR"]
    return env


@pytest.mark.slow
def test_the_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    """The acceptance test of a real install (see the module docstring). The independent steps
    run side by side (two cores): the wheel builds while the virtual environment is created, and
    in the installed environment ``gtau generate`` derives the modified geometry while the
    packaged kernels are compared with this process's results."""
    before = _checkout_state()
    sources, dist, env, work = (tmp_path / name for name in ("src", "dist", "env", "work"))
    _copy_sources(sources)
    outside = _outside_env()
    compiler = {"CC": os.environ.get("CC") or shutil.which("clang") or "cc"}  # Clang: native modules in 1/3 the time
    build = subprocess.Popen(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(dist), str(sources)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=outside | compiler,
    )
    venv.create(env, with_pip=True)
    _, stderr = build.communicate(timeout=900)
    assert build.returncode == 0, stderr[-3000:]
    (wheel,) = dist.glob("gtau-*.whl")
    python = env / "bin" / "python"
    install = subprocess.run(  # --no-compile: no bytecode for the dependencies (compiled when imported)
        [python, "-m", "pip", "install", "--quiet", "--no-compile", f"{wheel}[codegen]"],
        capture_output=True,
        text=True,
        env=outside,
    )
    assert install.returncode == 0, install.stderr[-3000:]

    m3, m5 = gt.Gantry3(backend="numba"), gt.Gantry5(backend="numba")  # the reference: Numba's kernels
    motion3, motion5 = random_motion(m3, 4, seed=5), random_motion(m5, 4, seed=6)
    q3 = m3.inverse_kinematics(motion3[0])
    expected = {
        "tau3": m3.inverse_dynamics(*motion3).tolist(),
        "q5": m5.inverse_kinematics(motion5[0]).tolist(),
        "q3_default": q3.tolist(),
        "x3": m3.forward_kinematics(q3).tolist(),
        "mass3": m3.mass_matrix(motion3[0][0]).tolist(),
    }
    work.mkdir()
    (work / "inputs.json").write_text(
        json.dumps({"motion3": [a.tolist() for a in motion3], "x5": motion5[0].tolist(), **expected})
    )
    (work / "my_machine.toml").write_text(DEFAULT_GEOMETRY.read_text().replace(*EDIT, 1))
    script = textwrap.dedent(
        """
        import json, subprocess, sys
        from pathlib import Path
        import numpy as np
        import gtau_runtime as gt

        assert "site-packages" in gt.__file__, gt.__file__
        bin = Path(sys.executable).parent
        command = [bin / "gtau", "generate", "--geometry", "my_machine.toml", "--out", "my_kernels",
                   "--machine", "gantry3"]
        generating = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

        given = json.loads(Path("inputs.json").read_text())
        m3, m5 = gt.Gantry3(), gt.Gantry5()
        assert "site-packages" in str(m3.folder), m3.folder
        motion3 = [np.array(a) for a in given["motion3"]]
        np.testing.assert_allclose(m3.inverse_dynamics(*motion3), given["tau3"], rtol=1e-12)
        np.testing.assert_allclose(m5.inverse_kinematics(np.array(given["x5"])), given["q5"], rtol=1e-12)
        np.testing.assert_allclose(m3.forward_kinematics(np.array(given["q3_default"])), given["x3"], rtol=1e-12)
        np.testing.assert_allclose(m3.mass_matrix(motion3[0][0]), given["mass3"], rtol=1e-12)  # one sample
        for m in (m3, m5):  # the wheel's prebuilt native modules, in the packaged kernel folder
            module = Path(m._backend.module.__file__)
            assert m._backend.name == "native" and module.parent == m.folder, module
            assert module.name.startswith(f"gtau_native_{m.machine}_"), module
        assert "numba" not in sys.modules, "the default path imported numba"

        for feature, extra in (("identify", "identify"), ("plots", "plot"), ("dask", "dask")):
            try:
                gt.identify if feature == "identify" else __import__(f"gtau_runtime.{feature}")
            except ImportError as error:
                assert f"pip install 'gtau[{extra}]'" in str(error), error
            else:
                raise AssertionError(f"{feature} imported without gtau[{extra}]")
        done = subprocess.run([bin / "gtau", "ik", "inputs.csv", "-o", "q.csv"], capture_output=True, text=True)
        assert done.returncode == 2 and "pip install 'gtau[io]'" in done.stderr, done.stderr

        stdout, stderr = generating.communicate()
        assert generating.returncode == 0, stderr[-3000:]
        assert "built 1 native module(s)" in stdout, stdout  # gtau generate builds the new geometry's
        manifest = json.loads(Path("my_kernels/manifest.json").read_text())
        assert list(manifest["machines"]) == ["gantry3"] and manifest["geometry"]["file"] == "my_machine.toml"
        mine = gt.Gantry3(geometry="my_machine.toml", kernels="my_kernels")
        assert mine._backend.name == "native" and "numba" not in sys.modules
        x = np.array(given["motion3"][0])
        q, q_default = mine.inverse_kinematics(x), np.array(given["q3_default"])
        assert np.abs(q - q_default).max() > 1e-3, "the modified geometry's kernels equal the default ones"
        assert np.abs(mine.inverse_dynamics(*map(np.array, given["motion3"])) - given["tau3"]).max() > 1e-6
        try:
            gt.Gantry5(geometry="my_machine.toml", kernels="my_kernels")
        except ValueError as error:
            assert "no kernels for gantry5" in str(error), error
        else:
            raise AssertionError("gantry5 loaded from a gantry3-only kernel folder")
        print("ok")
        """
    )
    done = subprocess.run([python, "-c", script], cwd=work, capture_output=True, text=True, timeout=900, env=outside)
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stdout[-2000:] + done.stderr[-4000:]
    assert _checkout_state() == before, "the checkout changed"


def test_generate_writes_beside_the_geometry_and_never_into_an_installed_package(tmp_path, monkeypatch):
    """Without ``--out``: beside a user's geometry file; a packaged geometry's kernels in a
    checkout's generated/; for an installed package's geometry, a usage error asking for --out."""
    from gtau_runtime import cli

    mine = tmp_path / "my_machine.toml"
    assert cli._default_kernel_folder(mine) == tmp_path / "my_machine"
    assert cli._default_kernel_folder(DEFAULT_GEOMETRY) == ROOT / "generated" / "gantry_tau"
    monkeypatch.setattr(_generated, "checkout_root", lambda: None)
    monkeypatch.setattr(_generated, "packaged_geometry_dir", lambda: DEFAULT_GEOMETRY.parent)
    with pytest.raises(cli.UsageError, match=r"gantry_tau.toml is a packaged geometry: give --out DIR"):
        cli._default_kernel_folder(DEFAULT_GEOMETRY)
