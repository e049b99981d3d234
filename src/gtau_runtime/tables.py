"""Data files: named columns with units, in CSV, Parquet or NPZ; written atomically.

A column header is its name, optionally followed by its unit in brackets: ``q1``, ``q1 [m]``,
``tau1 [N]``, ``qdd1 [m/s^2]``. Every quantity is in SI units (m, rad, s, N and their rates); a
header whose unit is not the one expected (``q1 [mm]``) is an error that names the column, never
a silent factor of 1000. Without a unit, SI is assumed.

* CSV: one header line, comma-separated numbers (read and written with pandas).
* Parquet: the same column names (pandas with pyarrow).
* NPZ: one array per column under its name without unit (SI), or a 2-D array ``q`` (N, n)
  standing for the columns ``q1`` .. ``qn`` (also ``qd``, ``qdd``, ``tau``, ``x``).

``write_table`` writes to a temporary file next to the target and renames it into place: a
failure leaves no half-written file, and the previous file (if any) untouched.
"""

from __future__ import annotations

import os
import re
import secrets
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import BinaryIO

import numpy as np

FORMATS = (".csv", ".parquet", ".npz")
_HEADER = re.compile(r"^\s*([^\[\]]+?)\s*(?:\[\s*([^\]]*?)\s*\])?\s*$")


def vector_columns(prefix: str, n: int) -> list[str]:
    """``prefix1`` .. ``prefixn``."""
    return [f"{prefix}{i + 1}" for i in range(n)]


def _format(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{path}: unknown file type {path.suffix or '(none)'!r} (expected {', '.join(FORMATS)})")
    return suffix


def _normalized_unit(unit: str) -> str:
    return unit.replace(" ", "").replace("²", "^2").replace("·", "*")


def _split_header(header: str, path: Path) -> tuple[str, str | None]:
    match = _HEADER.match(str(header))
    if not match:
        raise ValueError(f"{path}: column header {header!r} is not 'name' or 'name [unit]'")
    name, unit = match.group(1), match.group(2)
    return name, (unit if unit else None)


def read_table(path: str | Path) -> dict[str, tuple[np.ndarray, str | None]]:
    """All columns of a data file: name -> (values (N,) float64, unit or None), in file order."""
    path = Path(path)
    kind = _format(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    if kind == ".npz":
        return _read_npz(path)
    import pandas as pd

    try:
        frame = pd.read_csv(path) if kind == ".csv" else pd.read_parquet(path)
    except (ValueError, OSError, pd.errors.ParserError) as err:
        raise ValueError(f"{path}: cannot be read as {kind[1:]}: {err}") from None
    table: dict[str, tuple[np.ndarray, str | None]] = {}
    for header in frame.columns:
        name, unit = _split_header(header, path)
        if name in table:
            raise ValueError(f"{path}: column {name} appears twice")
        try:
            values = frame[header].to_numpy(dtype=np.float64)
        except (ValueError, TypeError):
            raise ValueError(f"{path}: column {name} is not numeric") from None
        table[name] = (values, unit)
    return table


def _read_npz(path: Path) -> dict[str, tuple[np.ndarray, str | None]]:
    table: dict[str, tuple[np.ndarray, str | None]] = {}
    with np.load(path, allow_pickle=False) as data:
        for key in data.files:
            value = data[key]
            if value.dtype.kind not in "iuf":
                raise ValueError(f"{path}: array {key} is not numeric")
            if value.ndim == 1:
                table[key] = (value.astype(np.float64), None)
            elif value.ndim == 2:
                for i in range(value.shape[1]):
                    table[f"{key}{i + 1}"] = (value[:, i].astype(np.float64), None)
            else:
                raise ValueError(f"{path}: array {key} has {value.ndim} dimensions (expected 1 or 2)")
    return table


def read_columns(
    path: str | Path,
    required: Mapping[str, str],
    optional: Mapping[str, str] | None = None,
) -> dict[str, np.ndarray]:
    """The ``required`` columns (name -> SI unit) and those of ``optional`` that are present, as
    float64 arrays; missing columns, a unit other than the expected one, non-finite values and a
    time column ``t`` that does not increase are errors naming the column (and row)."""
    path = Path(path)
    table = read_table(path)
    missing = [name for name in required if name not in table]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)} (has {', '.join(table) or 'none'})")
    expected = {**dict(optional or {}), **dict(required)}
    out = {}
    for name, unit in expected.items():
        if name not in table:
            continue
        values, given = table[name]
        if given is not None and _normalized_unit(given) != _normalized_unit(unit):
            raise ValueError(f"{path}: column {name} is in [{given}], expected [{unit}] (SI units)")
        bad = ~np.isfinite(values)
        if bad.any():
            raise ValueError(f"{path}: column {name}, row {int(np.argmax(bad)) + 1}: not a finite number")
        out[name] = values
    if "t" in out:
        steps = np.diff(out["t"])
        if (steps <= 0).any():
            row = int(np.argmax(steps <= 0)) + 2
            raise ValueError(f"{path}: column t is not increasing at row {row} (t = {float(out['t'][row - 1])!r})")
    lengths = {len(v) for v in out.values()}
    if len(lengths) > 1:
        raise ValueError(f"{path}: the columns have different lengths {sorted(lengths)}")
    if 0 in lengths:
        raise ValueError(f"{path}: no data rows")
    return out


def write_table(path: str | Path, columns: Mapping[str, np.ndarray], units: Mapping[str, str]) -> Path:
    """Write ``columns`` (name -> (N,) values) with their ``units`` to ``path`` (CSV, Parquet or
    NPZ by suffix), atomically. Returns the path."""
    path = Path(path)
    kind = _format(path)
    if not path.parent.is_dir():
        raise ValueError(f"{path}: directory {path.parent} does not exist")
    names = list(columns)
    missing = [n for n in names if n not in units]
    if missing:
        raise ValueError(f"units: no unit for column(s) {', '.join(missing)}")
    arrays = [np.asarray(columns[n], dtype=np.float64) for n in names]
    if any(a.ndim != 1 or a.shape != arrays[0].shape for a in arrays):
        raise ValueError(f"columns: expected 1-D arrays of one length, got {[a.shape for a in arrays]}")
    atomic_write(path, lambda stream: _write(stream, kind, names, arrays, units))
    return path


def atomic_write(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Call ``write(stream)`` on a new temporary file next to ``path`` (binary; permissions by the
    umask), then rename it over ``path``. On any failure the temporary file is removed and an
    existing ``path`` stays as it was. The directory must exist."""
    path = Path(path)
    if not path.parent.is_dir():
        raise ValueError(f"{path}: directory {path.parent} does not exist")
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(descriptor, "wb") as stream:
            write(stream)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path


def _write(stream: BinaryIO, kind: str, names, arrays, units: Mapping[str, str]) -> None:
    if kind == ".npz":
        np.savez(stream, **dict(zip(names, arrays)))
        return
    import pandas as pd

    frame = pd.DataFrame({f"{n} [{units[n]}]": a for n, a in zip(names, arrays)})
    if kind == ".csv":
        frame.to_csv(stream, index=False, encoding="utf-8")
    else:
        frame.to_parquet(stream, index=False)
