"""The C library package (``gtau build-c --out DIR``): layout, the CMake package and the C++
example built against it (shared and static), pkg-config with the C example, relocation, and
failures that leave nothing behind."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from helpers import DEFAULT_GEOMETRY, ROOT, random_motion

import gtau_runtime
from gtau_runtime import _generated, _seal, cli
from gtau_runtime.c_package import CompileError, build_c_package

GENERATED = ROOT / "generated" / "gantry_tau"
EXAMPLE = ROOT / "examples" / "cpp"
DEFAULT_MOTION = ([1.0, 0.3, 1.0], [0.1, -0.2, 0.05], [0.5, 1.0, -0.3])  # inverse_dynamics.cpp's defaults
VERSION = gtau_runtime.__version__
ABI = ".".join(VERSION.split(".")[:2]) if VERSION.startswith("0.") else VERSION.split(".")[0]


def _cxx() -> str | None:
    candidates = [os.environ.get("CXX"), "c++", "g++", "clang++"]
    return next((found for c in candidates if c and (found := shutil.which(c))), None)


@pytest.fixture(scope="module")
def cmake() -> str:
    cmake = shutil.which("cmake")
    if cmake is None:
        pytest.skip("cmake is not installed: the CMake package cannot be checked")
    if _cxx() is None:
        pytest.skip("no C++ compiler (c++, g++, clang++ or $CXX): the C++ example cannot be built")
    return cmake


@pytest.fixture(scope="module")
def package(tmp_path_factory, cmake) -> Path:
    """The package of generated/gantry_tau's 3-DOF machine, built once by the command line (the
    5-DOF kernels' -O2 compile alone takes ~20 s; every machine of a kernel folder is built by
    default, as the two-machine folders of the tests below check)."""
    out = tmp_path_factory.mktemp("c-library") / "gantry_tau"
    assert cli.main(["build-c", "--geometry", str(DEFAULT_GEOMETRY), "--out", str(out), "--machine", "gantry3"]) == 0
    return out


def _cmake_build(cmake: str, source: Path, build: Path, prefix: Path) -> None:
    for command in (
        [cmake, "-S", str(source), "-B", str(build), f"-DCMAKE_PREFIX_PATH={prefix}", "-DCMAKE_CXX_FLAGS=-Werror"],
        [cmake, "--build", str(build), "-j", "2"],
    ):
        done = subprocess.run(command, capture_output=True, text=True, env={**os.environ, "CXX": _cxx()})
        assert done.returncode == 0, f"{' '.join(command)}:\n{done.stdout}\n{done.stderr}"


@pytest.fixture(scope="module")
def examples(package, cmake, tmp_path_factory) -> dict[str, Path]:
    """examples/cpp built against the package: the shared and the static executable."""
    build = tmp_path_factory.mktemp("cpp-build")
    _cmake_build(cmake, EXAMPLE, build, package)
    return {"shared": build / "inverse_dynamics", "static": build / "inverse_dynamics_static"}


def _run(exe: Path, *args, env=None) -> dict[str, list[str]]:
    done = subprocess.run([str(exe), *map(repr, map(float, args))], capture_output=True, text=True, env=env)
    if done.returncode:
        return {"status": done.returncode, "error": done.stderr.strip()}
    return {line.split()[0]: line.split()[1:] for line in done.stdout.splitlines()}


def _motions(machine) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    x, xd, xdd = random_motion(machine, 4, seed=14)
    return [tuple(map(np.array, DEFAULT_MOTION)), *zip(x, xd, xdd)]


def _check_tau(exe: Path, gantry3, motions, env=None) -> None:
    for x, xd, xdd in motions:
        out = _run(exe, *x, *xd, *xdd, env=env)
        assert "tau" in out, out
        tau = np.array(out["tau"], dtype=float)
        expected = gantry3.inverse_dynamics(x, xd, xdd)
        np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def _text_files(prefix: Path) -> list[Path]:
    return [p for p in prefix.rglob("*") if p.suffix in (".cmake", ".pc", ".txt", ".h", ".json") and p.is_file()]


# -- the package ----------------------------------------------------------------------------------
def test_layout_is_an_install_prefix(package):
    manifest = json.loads((GENERATED / "manifest.json").read_text(encoding="utf-8"))
    lib = package / "lib"
    assert not (package / "include" / "gantry5.h").exists() and not list(lib.glob("libgantry5*"))
    for m in ["gantry3"]:
        assert (package / "include" / f"{m}.h").read_bytes() == (GENERATED / f"{m}.h").read_bytes()
        assert (lib / f"lib{m}.so.{VERSION}").is_file() and not (lib / f"lib{m}.so.{VERSION}").is_symlink()
        assert os.readlink(lib / f"lib{m}.so.{ABI}") == f"lib{m}.so.{VERSION}"
        assert os.readlink(lib / f"lib{m}.so") == f"lib{m}.so.{ABI}"
        assert (lib / f"lib{m}.a").is_file()
        assert (lib / "pkgconfig" / f"{m}.pc").is_file()
        if shutil.which("readelf"):
            dynamic = subprocess.run(["readelf", "-d", str(lib / f"lib{m}.so")], capture_output=True, text=True).stdout
            assert f"Library soname: [lib{m}.so.{ABI}]" in dynamic
            assert "libm.so" in dynamic  # its own libm dependency: a consumer need not add -lm
        if shutil.which("nm"):  # every exported symbol is the machine's: both libraries link into one program
            for args in (["-D", str(lib / f"lib{m}.so")], [str(lib / f"lib{m}.a")]):
                symbols = subprocess.run(["nm", "-g", "--defined-only", *args], capture_output=True, text=True)
                names = [line.split()[-1] for line in symbols.stdout.splitlines() if len(line.split()) == 3]
                assert names and all(name.startswith(f"{m}_") for name in names), names
    cmake_dir = lib / "cmake" / "gantry_tau"
    config = (cmake_dir / "gantry_tauConfig.cmake").read_text(encoding="utf-8")
    assert f'set(gantry_tau_GEOMETRY_SHA256 "{manifest["geometry"]["sha256"]}")' in config
    assert f'set(gantry_tau_GEOMETRY "{manifest["geometry"]["name"]}")' in config
    assert f'set(PACKAGE_VERSION "{VERSION}")' in (cmake_dir / "gantry_tauConfigVersion.cmake").read_text()
    assert (package / "share" / "gantry_tau" / "manifest.json").read_bytes() == (
        GENERATED / "manifest.json"
    ).read_bytes()
    record = json.loads((package / "share" / "gantry_tau" / "build.json").read_text(encoding="utf-8"))
    present = sorted(p.relative_to(package).as_posix() for p in package.rglob("*") if p.is_file() or p.is_symlink())
    assert sorted(record["files"]) == present
    assert record["geometry"]["sha256"] == manifest["geometry"]["sha256"] and record["version"] == VERSION
    assert not [p.name for p in package.parent.iterdir() if p != package]  # no temporary folder left
    for path in _text_files(package):  # relocatable: no absolute path of the prefix
        assert str(package) not in path.read_text(encoding="utf-8"), path


def test_cpp_example_matches_the_runtime(examples, gantry3):
    """The C++ example, linked to the shared and to the static library, gives the runtime's
    inverse dynamics at poses in the workspace."""
    motions = _motions(gantry3)
    for kind, exe in examples.items():
        _check_tau(exe, gantry3, motions)
        defaults = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
        assert np.allclose(np.array(defaults[1:4], dtype=float), gantry3.inverse_dynamics(*motions[0]), rtol=1e-12)
        assert defaults[5] == json.loads((GENERATED / "manifest.json").read_text())["geometry"]["sha256"], kind
    if shutil.which("readelf"):
        needed = {kind: subprocess.run(["readelf", "-d", str(exe)], capture_output=True, text=True).stdout
                  for kind, exe in examples.items()}  # fmt: skip
        assert f"libgantry3.so.{ABI}" in needed["shared"]
        assert "libgantry3" not in needed["static"]


def test_cpp_example_reports_a_refused_pose(examples):
    for exe in examples.values():
        out = _run(exe, 1.0, 0.3, 3.0)
        assert out["status"] == 1
        assert out["error"].startswith("inverse dynamics failed (status 4): platform rotation out of range"), out


def test_the_include_folder_holds_what_the_sources_include(package, tmp_path):
    """include/ holds the solvers the kernel sources include (the runtime's gtau_solvers.h), so
    a machine's source compiles against it alone; the machine's own header does not need it."""
    include = package / "include"
    assert (include / "gtau_solvers.h").read_bytes() == _generated.SOLVERS_HEADER.read_bytes()
    assert '#include "gtau_solvers.h"' not in (include / "gantry3.h").read_text(encoding="utf-8")
    cc = _generated.compiler()
    command = [cc, "-std=c99", "-Wall", "-Werror", "-fsyntax-only", "-I", str(include), str(GENERATED / "gantry3.c")]
    done = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    record = json.loads((package / "share" / "gantry_tau" / "build.json").read_text(encoding="utf-8"))
    assert record["flags"] == [f for f in _generated.c_flags(cc) if f != "-shared"]
    assert "-ffp-contract=fast" in record["flags"]


def test_c_example_with_pkg_config(package, gantry3, tmp_path):
    """examples/c/example.c compiled with `pkg-config --cflags --libs gantry3` alone."""
    if shutil.which("pkg-config") is None:
        pytest.skip("pkg-config is not installed")
    env = {**os.environ, "PKG_CONFIG_PATH": str(package / "lib" / "pkgconfig")}

    def pkg_config(*args: str) -> str:
        return subprocess.run(["pkg-config", *args], capture_output=True, text=True, check=True, env=env).stdout

    assert pkg_config("--modversion", "gantry3").strip() == VERSION
    sha = json.loads((GENERATED / "manifest.json").read_text())["geometry"]["sha256"]
    assert pkg_config("--variable=geometry_sha256", "gantry3").strip() == sha
    assert "-lm" in pkg_config("--static", "--libs", "gantry3").split()
    cc = shutil.which("cc") or shutil.which("gcc")
    exe = tmp_path / "example"
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror"]
    command = [cc, *flags, str(ROOT / "examples" / "c" / "example.c"), "-o", str(exe)]
    subprocess.run([*command, *pkg_config("--cflags", "--libs", "gantry3").split()], check=True)
    libdir = pkg_config("--variable=libdir", "gantry3").strip()
    assert Path(libdir).resolve() == (package / "lib").resolve()
    done = subprocess.run(
        [str(exe), "1.0", "0.3", "1.0"],
        capture_output=True,
        text=True,
        check=True,
        env={**env, "LD_LIBRARY_PATH": libdir},
    )
    out = {line.split()[0]: np.array(line.split()[1:], dtype=float) for line in done.stdout.splitlines()}
    x = np.array([1.0, 0.3, 1.0])
    np.testing.assert_allclose(out["q"], gantry3.inverse_kinematics(x, full=True).q, rtol=1e-15)
    np.testing.assert_allclose(out["tau"], gantry3.inverse_dynamics(x, np.zeros(3), np.zeros(3)), rtol=1e-12)


PROBE = """cmake_minimum_required(VERSION 3.16)
project(probe LANGUAGES NONE)
find_package(gantry_tau ${WANT_VERSION} REQUIRED COMPONENTS ${WANT} OPTIONAL_COMPONENTS ${MAYBE} gantry_tau_none)
foreach(m ${gantry_tau_MACHINES})
  foreach(t ${m} ${m}_static)
    get_target_property(type gantry_tau::${t} TYPE)
    get_target_property(inc gantry_tau::${t} INTERFACE_INCLUDE_DIRECTORIES)
    get_target_property(libs gantry_tau::${t} INTERFACE_LINK_LIBRARIES)
    message(STATUS "target ${t} ${type} ${inc} ${libs} found ${gantry_tau_${m}_FOUND}")
  endforeach()
endforeach()
message(STATUS "version ${gantry_tau_VERSION} optional ${gantry_tau_${MAYBE}_FOUND}")
message(STATUS "geometry ${gantry_tau_GEOMETRY_FILE} ${gantry_tau_GEOMETRY_SHA256}")
"""


def _probe(cmake: str, prefix: Path, tmp_path: Path, want: str, maybe: str = "x", version: str = ""):
    """Configure a project that only calls find_package(gantry_tau ...) (no compiler)."""
    project = tmp_path / "probe"
    project.mkdir(parents=True, exist_ok=True)
    (project / "CMakeLists.txt").write_text(PROBE, encoding="utf-8")
    build = tmp_path / f"build-{want}-{maybe}-{version}".replace(";", "_")
    command = [cmake, "-S", str(project), "-B", str(build), f"-DCMAKE_PREFIX_PATH={prefix}"]
    command += [f"-DWANT={want}", f"-DMAYBE={maybe}", f"-DWANT_VERSION={version}"]
    done = subprocess.run(command, capture_output=True, text=True)
    return done.returncode, done.stdout, " ".join(done.stderr.split())


def test_cmake_components_and_version(package, cmake, tmp_path):
    """find_package with components and versions: the machine's targets; a missing required
    component fails naming what the package provides; an optional one does not; another major
    version is refused."""
    status, out, err = _probe(cmake, package, tmp_path, "gantry3", version=".".join(VERSION.split(".")[:2]))
    assert status == 0, err
    include = (package / "include").resolve()
    assert f"target gantry3 SHARED_LIBRARY {include} libs-NOTFOUND found TRUE" in out
    assert f"target gantry3_static STATIC_LIBRARY {include} m found TRUE" in out
    sha = json.loads((GENERATED / "manifest.json").read_text())["geometry"]["sha256"]
    assert f"geometry gantry_tau.toml {sha}" in out

    status, out, err = _probe(cmake, package, tmp_path, "gantry3", maybe="gantry5")
    assert status == 0, err
    assert f"version {VERSION} optional FALSE" in out

    status, out, err = _probe(cmake, package, tmp_path, "gantry5")
    assert status != 0
    assert 'has no component "gantry5" (it provides: gantry3; geometry gantry_tau.toml)' in err

    status, out, err = _probe(cmake, package, tmp_path, "gantry3", version="99.0")
    assert status != 0
    assert VERSION in err and "compatible with requested version" in err


def test_package_is_relocatable(package, cmake, gantry3, tmp_path):
    """Moved elsewhere, the package still configures, links and runs: CMake and pkg-config find
    everything relative to their files."""
    moved = tmp_path / "elsewhere" / "gt"
    moved.parent.mkdir()
    shutil.move(package, moved)
    try:
        build = tmp_path / "build"
        _cmake_build(cmake, EXAMPLE, build, moved)
        cache = (build / "CMakeCache.txt").read_text(encoding="utf-8")
        assert f"gantry_tau_DIR:PATH={moved.resolve()}/lib/cmake/gantry_tau" in cache
        motions = _motions(gantry3)[:2]
        _check_tau(build / "inverse_dynamics", gantry3, motions)
        _check_tau(build / "inverse_dynamics_static", gantry3, motions)
        if shutil.which("pkg-config"):
            env = {**os.environ, "PKG_CONFIG_PATH": str(moved / "lib" / "pkgconfig")}
            flags = subprocess.run(["pkg-config", "--cflags", "gantry3"], capture_output=True, text=True, env=env)
            assert Path(flags.stdout.split()[0][2:]).resolve() == (moved / "include").resolve()
    finally:
        shutil.move(moved, package)


# -- failures -------------------------------------------------------------------------------------
def test_a_broken_kernel_leaves_no_output(tmp_path, capsys):
    """A kernel that does not compile: one line naming the file and the compiler's error, exit
    status 2, no output folder and no temporary one (the other machine's compile is stopped)."""
    geometry = tmp_path / "gantry_tau.toml"
    shutil.copyfile(DEFAULT_GEOMETRY, geometry)
    kernels = tmp_path / "gantry_tau"  # beside the geometry file: where the runtime looks first
    shutil.copytree(GENERATED, kernels, ignore=shutil.ignore_patterns("__pycache__"))
    # a broken body under the real header, sealed: a file of the folder that does not compile
    header = "".join((GENERATED / "gantry5.c").read_text().splitlines(keepends=True)[:3]) + " */\n"
    broken = header + '#include "gantry5.h"\nint gantry5_broken(void) { return no_such_name; }\n'
    (kernels / "gantry5.c").write_text(_seal.seal(broken, "c"))
    destination = tmp_path / "out"
    destination.mkdir()
    out = destination / "gantry_tau"

    assert cli.main(["build-c", "--geometry", str(geometry), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"gtau build-c: error: compiling {kernels.resolve() / 'gantry5.c'} failed"), err
    assert "no_such_name" in err and "error" in err.split("failed", 1)[1]
    assert list(destination.iterdir()) == []

    with pytest.raises(CompileError) as raised:
        build_c_package(kernels, out)
    assert raised.value.file == kernels.resolve() / "gantry5.c"
    assert "no_such_name" in raised.value.diagnostics and "no_such_name" in str(raised.value)
    assert list(destination.iterdir()) == []


def _tiny_kernels(folder: Path) -> Path:
    """A kernel folder of two one-function machines (compiles in milliseconds)."""
    folder.mkdir()
    geometry = {"name": "tiny", "file": "tiny.toml", "sha256": "0" * 64}
    machines = {"tiny": {"title": "Tiny"}, "tiny2": {"title": "Tiny 2"}}
    (folder / "manifest.json").write_text(json.dumps({"geometry": geometry, "machines": machines}))
    for name in machines:
        (folder / f"{name}.h").write_text(f"double {name}_root(double x);\n")
        (folder / f"{name}.c").write_text(
            f'#include <math.h>\n#include "{name}.h"\ndouble {name}_root(double x) {{ return sqrt(x); }}\n'
        )
    return folder


def test_an_earlier_build_is_replaced_and_nothing_else(tmp_path, monkeypatch):
    kernels = _tiny_kernels(tmp_path / "tiny")
    out = tmp_path / "dest" / "pkg"  # parents are created
    record = build_c_package(kernels, out, machines=["tiny"])
    assert list(record["machines"]) == ["tiny"] and record["prefix"] == str(out.absolute())
    assert not (out / "include" / "tiny2.h").exists()
    record = build_c_package(kernels, out)  # an earlier build: replaced
    assert list(record["machines"]) == ["tiny", "tiny2"] and (out / "lib" / "libtiny2.a").is_file()
    assert sorted(p.name for p in out.parent.iterdir()) == ["pkg"]
    assert oct(out.stat().st_mode & 0o777) == oct(0o777 & ~_umask())
    if shutil.which("cmake"):  # each machine's targets and component
        status, stdout, err = _probe(shutil.which("cmake"), out, tmp_path / "probe-tiny", "tiny;tiny2")
        assert status == 0, err
        for target in ("tiny", "tiny2"):
            assert f"target {target} SHARED_LIBRARY {(out / 'include').resolve()}" in stdout
            assert f"target {target}_static STATIC_LIBRARY" in stdout
        shutil.rmtree(tmp_path / "probe-tiny")

    (out / "lib" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not a gtau C library build"):
        build_c_package(kernels, out)
    assert (out / "lib" / "notes.txt").read_text() == "mine" and (out / "lib" / "libtiny.a").is_file()

    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "data.csv").write_text("x\n")
    with pytest.raises(ValueError, match="not a gtau C library build"):
        build_c_package(kernels, foreign)
    with pytest.raises(ValueError, match="inside the kernel folder"):
        build_c_package(kernels, kernels / "lib")
    with pytest.raises(ValueError, match="inside the installed gtau_runtime package"):
        build_c_package(kernels, Path(gtau_runtime.__file__).parent / "c-library")
    with pytest.raises(ValueError, match="has no machine 'gantry3'"):
        build_c_package(kernels, tmp_path / "x", machines=["gantry3"])
    with pytest.raises(ValueError, match="sequence of machine names"):
        build_c_package(kernels, tmp_path / "x", machines="tiny")
    with pytest.raises(ValueError, match="not a kernel folder"):
        build_c_package(tmp_path / "dest", tmp_path / "x")

    monkeypatch.setenv("AR", "false")  # $AR is the archiver; its failure names the archive
    with pytest.raises(CompileError, match=r"archiving .*libtiny\.a failed"):
        build_c_package(kernels, tmp_path / "x")
    assert not (tmp_path / "x").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dest", "foreign", "tiny"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
