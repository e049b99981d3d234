"""One machine's share of ``codegen.generate.render``, in its own interpreter:
``python -m codegen.generate_worker GEOMETRY MACHINE`` prints, as one JSON object, the machine's
manifest entry, its files (``emit``: not sealed yet) and its timings, or ``{"error": ...}`` (a
GeometryError and friends) with exit status 2; its steps, as they start and end, go to standard
error as JSON lines (``{STEP_KEY: [machine, step, seconds or null]}``) for the parent's display."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from codegen.generate import STEP_KEY, Report, derive_and_emit


def _step(machine: str, step: str, seconds: float | None) -> None:
    sys.stderr.write(json.dumps({STEP_KEY: [machine, step, seconds]}) + "\n")
    sys.stderr.flush()


def main(argv: list[str]) -> int:
    geometry_path, name = argv
    try:
        emitted = derive_and_emit(Path(geometry_path), name, Report(progress=_step))
    except ValueError as err:
        sys.stdout.write(json.dumps({"error": str(err)}))
        return 2
    result = {
        "entry": emitted.entry,
        "files": emitted.files,
        "rows": emitted.report.rows,
        "stages": emitted.report.stages,
    }
    sys.stdout.write(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
