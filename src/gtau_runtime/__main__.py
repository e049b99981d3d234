"""``python -m gtau_runtime build-c [--geometry FILE]``: compile a geometry's C library."""

import argparse
import sys

from gtau_runtime import _generated


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gtau_runtime")
    sub = parser.add_subparsers(dest="command", required=True)
    build = sub.add_parser("build-c", help="compile the generated C library of a geometry")
    build.add_argument("--geometry", default=None, help="geometry file (default geometry/gantry_tau.toml)")
    args = parser.parse_args(argv)
    try:
        folder, _ = _generated.kernel_folder(args.geometry)
        manifest = _generated.load_manifest(folder)
        for machine in manifest["machines"]:
            print(f"built {_generated.build_c_library(folder, machine)}")
    except (ValueError, RuntimeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
