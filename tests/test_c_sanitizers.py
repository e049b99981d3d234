"""The generated C libraries under AddressSanitizer and UndefinedBehaviorSanitizer (issue 13).

A C driver, written here from the manifest, calls every kernel of a machine (single-sample and
batch, the forward kinematics and its composites too) on workspace poses and on hostile
values (NaN, ±inf, 1e308, subnormals, -0), and every batch on a few samples with a warm and a
cold start. Compiled with ``-fsanitize=address,undefined -fno-sanitize-recover=all``, the run
must exit 0 with nothing on stderr: no out-of-bounds access, no leak, no undefined behaviour
(a NaN turned into an integer, a shift, a signed overflow).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from math import prod

import pytest
from helpers import ROOT

from gtau_runtime._generated import SUPPORT_DIR

SAMPLES = 7
VALUES = "0.5, 1.0, 0.3, 1.0, 0.05, -0.05, NAN, INFINITY, -INFINITY, 1e308, -1e308, 4.9e-324, -0.0, 0.0, 1e-300, 2.0"


def _size(shape) -> int:
    return max(1, prod(shape))


def driver(machine: str, manifest: dict) -> str:
    """C source calling every kernel of ``machine`` (manifest names, shapes and order)."""
    model = manifest["machines"][machine]
    kernels = model["kernels"]
    fk = model["forward_kinematics"]
    pose_size = len(fk["pose"])
    lines = [
        "#include <math.h>",
        "#include <stdio.h>",
        "#include <stdlib.h>",
        f'#include "{machine}.h"',
        f"static const double VALUES[] = {{{VALUES}}};",
        "static unsigned long state = 12345;",
        "static double draw(int hostile) {",
        "    state = state * 6364136223846793005UL + 1442695040888963407UL;",
        "    unsigned long k = (state >> 33) % (sizeof VALUES / sizeof VALUES[0]);",
        "    double u = (double)((state >> 11) & 0xfffff) / 1048576.0;",
        "    return hostile ? VALUES[k] : 0.1 + 0.9 * u;",
        "}",
        "static void fill(double *a, size_t n, int hostile) { for (size_t i = 0; i < n; ++i) a[i] = draw(hostile); }",
        "static double *alloc(size_t n) { double *a = malloc(n * sizeof *a); if (!a) exit(3); return a; }",
        "int main(void) {",
        "    long checksum = 0;",
        f"    int *status = malloc({SAMPLES} * sizeof *status);",
        "    for (int round = 0; round < 40; ++round) {",
        "        int hostile = round % 2;",
    ]
    for name, spec in kernels.items():
        args = [(a["name"], _size(a["shape"]), "in") for a in spec["inputs"]]
        args += [(a["name"], _size(a["shape"]), "out") for a in spec["outputs"]]
        shared = set(spec["batch_shared"])
        lines.append("        {")
        for arg, size, _ in args:
            total = size if arg in shared else size * SAMPLES
            lines.append(f"            double *{arg} = alloc({total}); fill({arg}, {total}, hostile);")
        single = ", ".join(arg for arg, _, _ in args)
        lines.append(f"            checksum += {machine}_{name}({single});")
        batch = ", ".join(arg for arg, _, _ in args)
        lines.append(f"            checksum += (long){machine}_{name}_batch({SAMPLES}, {batch}, status);")
        lines.append("            " + " ".join(f"free({arg});" for arg, _, _ in args))
        lines.append("        }")
    n = len(model["actuators"])
    lines.append("        {")
    solver_outputs = [(o["name"], _size(o["shape"])) for o in fk["outputs"]]
    for arg, size in (("q", n), ("qd", n), ("qdd", n), ("pose", pose_size), *solver_outputs):
        lines.append(f"            double *{arg} = alloc({size * SAMPLES}); fill({arg}, {size * SAMPLES}, hostile);")
    lines.append(f"            for (int i = 0; i < {pose_size * SAMPLES}; ++i) if (round % 4 < 2) pose[i] = NAN;")
    outputs = ", ".join(name for name, _ in solver_outputs)
    lines.append(f"            checksum += {machine}_forward_kinematics(q, pose, {outputs});")
    lines.append(
        f"            checksum += (long){machine}_forward_kinematics_batch({SAMPLES}, q, pose, {outputs}, "
        "round % 3 == 0, status);"
    )
    for composite, entry in fk["composites"].items():
        outputs = kernels[entry["kernel"]]["outputs"]
        extras = entry["extra"]
        for extra in extras:
            size = _size(next(a["shape"] for a in kernels[entry["kernel"]]["inputs"] if a["name"] == extra))
            lines.append(f"            double *{extra} = alloc({size}); fill({extra}, {size}, hostile);")
        for out in outputs:
            size = _size(out["shape"]) * SAMPLES
            lines.append(f"            double *{composite}_{out['name']} = alloc({size});")
        call = ", ".join(["q", "qd", "qdd", *extras, "pose", *(f"{composite}_{o['name']}" for o in outputs)])
        lines.append(f"            checksum += {machine}_{composite}({call});")
        lines.append(
            f"            checksum += (long){machine}_{composite}_batch({SAMPLES}, {call}, round % 2, status);"
        )
        lines.append(
            "            " + " ".join(f"free({x});" for x in [*extras, *(f"{composite}_{o['name']}" for o in outputs)])
        )
    buffers = ("q", "qd", "qdd", "pose", *(name for name, _ in solver_outputs))
    lines.append("            " + " ".join(f"free({arg});" for arg in buffers))
    lines.append("        }")
    lines += [
        "    }",
        f"    for (int code = -1; code < 200; ++code) checksum += (long)(*{machine}_status_message(code) != 0);",
        "    free(status);",
        '    printf("%ld\\n", checksum);',
        "    return 0;",
        "}",
    ]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("machine", ["gantry3", "gantry5"])
def test_every_kernel_is_clean_under_the_sanitizers(tmp_path, machine, stem="gantry_tau"):
    """The default geometry: its 3-DOF library has the closed-form rY, its 5-DOF one the
    polynomial root solver, so both code paths of the templates run (the other geometry's
    libraries differ only in constants and are compiled warning-free in test_c_example)."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler on this machine: the C library cannot be checked")
    folder = ROOT / "generated" / stem
    manifest = json.loads((folder / "manifest.json").read_text())
    source = tmp_path / "driver.c"
    source.write_text(driver(machine, manifest))
    exe = tmp_path / "driver"
    # -O0: the sanitizers check every access as written (nothing optimized away), and the 5-DOF
    # library compiles in 4 s instead of 40 s at -O1
    flags = ["-std=c99", "-O0", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined"]
    flags += ["-fno-sanitize-recover=all", "-Wall", "-Werror"]
    built = subprocess.run(
        [cc, *flags, "-I", str(folder), "-I", str(SUPPORT_DIR), str(source), str(folder / f"{machine}.c")]
        + ["-o", str(exe), "-lm"],
        capture_output=True,
        text=True,
    )
    assert built.returncode == 0, built.stderr
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0", UBSAN_OPTIONS="print_stacktrace=1")
    done = subprocess.run([str(exe)], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0 and done.stderr == "", done.stderr[-3000:]
    assert int(done.stdout) != 0  # the kernels ran (statuses and counts summed)
