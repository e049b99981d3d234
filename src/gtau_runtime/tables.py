"""Data files: named columns with units, in CSV, Parquet or NPZ; written atomically.

A column header is its name, optionally followed by its unit in brackets: ``q1``, ``q1 [m]``,
``tau1 [N]``, ``qdd1 [m/s^2]``. Every quantity is in SI units (m, rad, s, N and their rates); a
header whose unit is not the one expected (``q1 [mm]``) is an error that names the column, never
a silent factor of 1000. Without a unit, SI is assumed.

* CSV: one header line, comma-separated numbers (read and written with pandas).
* Parquet: the same column names (pandas with pyarrow).
* NPZ: one array per column under its name without unit (SI), or a 2-D array ``q`` (N, n)
  standing for the columns ``q1`` .. ``qn`` (also ``qd``, ``qdd``, ``tau``), and ``x`` (N, 3) or
  (N, 5) for ``X, Y, Z`` (, ``rX, rZ``), ``xd`` and ``xdd`` for their rates (``Xd``, ..., ``rZdd``).

``write_table`` writes to a temporary file next to the target and renames it into place: a
failure leaves no half-written file, and the previous file (if any) untouched.

Every error about a file names it: a file that is not of its format (a truncated or foreign
NPZ, a binary file given as CSV), duplicate columns (``X,Y,Z,X``), an NPZ holding Python objects
(never unpickled) are ``ValueError``s ``"<path>: ..."``. ``check_output`` refuses, before any
work, an output path that cannot be written (no such directory, a directory, a name too long).
"""

from __future__ import annotations

import os
import re
import secrets
import zipfile
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import BinaryIO

import numpy as np

from gtau_runtime._extras import require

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
    try:
        if path.is_dir():
            raise ValueError(f"{path}: is a directory, not a data file")
        if path.exists() and not path.is_file():  # a FIFO would block the reader: never opened
            raise ValueError(f"{path}: is not a regular file (a FIFO, socket or device), not a data file")
        if not path.is_file():
            raise ValueError(f"{path}: no such file")
    except OSError as err:  # e.g. a name longer than the file system allows
        raise ValueError(f"{path}: cannot be read: {err.strerror or err}") from None
    if kind == ".npz":
        return _read_npz(path)
    require_io(kind)
    import pandas as pd

    try:
        if kind == ".csv":
            frame = pd.read_csv(path)
            # the header as written: pandas renames a repeated header (X, X.1) that must be refused
            first = pd.read_csv(path, header=None, nrows=1, dtype=str, keep_default_na=False)
            headers = [str(h) for h in first.iloc[0]] if first.shape[1] == frame.shape[1] else list(frame.columns)
        else:
            frame = pd.read_parquet(path)
            headers = list(frame.columns)
    except UnicodeDecodeError:
        raise ValueError(f"{path}: cannot be read as {kind[1:]}: not UTF-8 text (a binary file?)") from None
    except (ValueError, OSError, NotImplementedError, pd.errors.ParserError) as err:
        raise ValueError(f"{path}: cannot be read as {kind[1:]}: {err}") from None
    table: dict[str, tuple[np.ndarray, str | None]] = {}
    position: dict[str, int] = {}
    for index, header in enumerate(headers):
        name, unit = _split_header(header, path)
        if name in table:
            raise ValueError(
                f"{path}: column {name} appears more than once (columns {position[name] + 1} and {index + 1})"
            )
        try:
            values = frame.iloc[:, index].to_numpy(dtype=np.float64)
        except (ValueError, TypeError):
            raise ValueError(f"{path}: column {name} is not numeric") from None
        table[name], position[name] = (values, unit), index
    return table


def _read_npz(path: Path) -> dict[str, tuple[np.ndarray, str | None]]:
    try:
        with path.open("rb") as stream:
            magic = stream.read(4)
    except OSError as err:
        raise ValueError(f"{path}: cannot be read: {err.strerror or err}") from None
    if magic.startswith(b"\x93NUM"):
        raise ValueError(f"{path}: cannot be read as npz: it is a single .npy array, not an NPZ archive (np.savez)")
    if magic not in (b"PK\x03\x04", b"PK\x05\x06"):
        raise ValueError(f"{path}: cannot be read as npz: not an NPZ (zip) archive")
    arrays: dict[str, object] = {}
    pickled = None
    try:
        with np.load(path, allow_pickle=False) as data:
            for key in data.files:
                try:
                    arrays[key] = data[key]
                except ValueError as err:
                    if "allow_pickle" not in str(err):
                        raise
                    pickled = key
                    break
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as err:
        raise ValueError(f"{path}: cannot be read as npz (truncated or damaged?): {err}") from None
    if pickled is not None:
        raise ValueError(f"{path}: array {pickled} holds Python objects (pickled data, never loaded), not numbers")
    table: dict[str, tuple[np.ndarray, str | None]] = {}
    for key, value in arrays.items():
        if not isinstance(value, np.ndarray):
            raise ValueError(f"{path}: member {key} is not a NumPy array (.npy)")
        if value.dtype.kind not in "iuf":
            raise ValueError(f"{path}: array {key} is not numeric")
        if value.ndim == 1:
            columns = {key: value}
        elif value.ndim == 2 and key in TASK_ARRAYS:
            if value.shape[1] not in (3, len(TASK_COORDINATES)):
                expected = "3 or 5: X, Y, Z[, rX, rZ]"
                raise ValueError(f"{path}: array {key} has {value.shape[1]} columns (expected {expected})")
            columns = {f"{a}{TASK_ARRAYS[key]}": value[:, i] for i, a in enumerate(TASK_COORDINATES[: value.shape[1]])}
        elif value.ndim == 2:
            columns = {f"{key}{i + 1}": value[:, i] for i in range(value.shape[1])}
        else:
            raise ValueError(f"{path}: array {key} has {value.ndim} dimensions (expected 1 or 2)")
        for name, column in columns.items():
            if name in table:
                raise ValueError(f"{path}: column {name} appears more than once (array {key} repeats it)")
            table[name] = (column.astype(np.float64), None)
    return table


TASK_COORDINATES = ("X", "Y", "Z", "rX", "rZ")
TASK_ARRAYS = {"x": "", "xd": "d", "xdd": "dd"}
"""2-D NPZ arrays of task coordinates, and the suffix of their columns' names."""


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
    path = check_output(path)
    kind = _format(path)
    names = list(columns)
    missing = [n for n in names if n not in units]
    if missing:
        raise ValueError(f"units: no unit for column(s) {', '.join(missing)}")
    arrays = [np.asarray(columns[n], dtype=np.float64) for n in names]
    if any(a.ndim != 1 or a.shape != arrays[0].shape for a in arrays):
        raise ValueError(f"columns: expected 1-D arrays of one length, got {[a.shape for a in arrays]}")
    atomic_write(path, lambda stream: _write(stream, kind, names, arrays, units))
    return path


def _name_max(directory: Path) -> int:
    """The longest file name (bytes) the file system of ``directory`` takes (255 when unknown)."""
    try:
        return int(os.pathconf(directory, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        return 255


def check_output(path: str | Path, formats: tuple[str, ...] | None = FORMATS) -> Path:
    """``path`` as a Path when a file can be written there, else a ``ValueError`` naming it: a
    suffix not in ``formats`` (None: any), a directory that does not exist or is a file, a
    directory at ``path`` itself, a file name longer than the file system allows. Cheap: for
    checking an output before the work that produces it."""
    path = Path(path)
    parent = path.parent
    length, limit = len(os.fsencode(path.name)), _name_max(parent)
    if length > limit:
        raise ValueError(f"{path}: file name too long ({length} bytes, at most {limit})")
    try:
        if path.is_dir():
            raise ValueError(f"{path}: is a directory (expected a file name)")
        if formats is not None and path.suffix.lower() not in formats:
            raise ValueError(f"{path}: unknown file type {path.suffix or '(none)'!r} (expected {', '.join(formats)})")
        if not parent.exists():
            raise ValueError(f"{path}: directory {parent} does not exist")
        if not parent.is_dir():
            raise ValueError(f"{path}: {parent} is not a directory")
        if not os.access(parent, os.W_OK | os.X_OK):  # also a read-only file system
            raise ValueError(f"{path}: directory {parent} is not writable")
    except OSError as err:  # e.g. a path longer than the system allows
        raise ValueError(f"{path}: cannot be written: {err.strerror or err}") from None
    if formats is FORMATS:
        require_io(path.suffix.lower())
    return path


def require_io(kind: str) -> None:
    """``MissingExtra`` naming ``gtau[io]`` when a CSV (pandas) or Parquet (pandas, pyarrow)
    file cannot be read or written here; NPZ needs only numpy."""
    if kind in (".csv", ".parquet"):
        require("io", f"{kind[1:].upper()} files", ("pandas",) if kind == ".csv" else ("pandas", "pyarrow"))


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Call ``write(stream)`` on a new temporary file next to ``path`` (binary; permissions by the
    umask), then rename it over ``path``. On any failure the temporary file is removed and an
    existing ``path`` stays as it was. The directory must exist (``check_output``, any suffix);
    errors of the file system (full disk, a file-size limit, no permission) are ``OSError``s."""
    path = check_output(path, formats=None)
    token = secrets.token_hex(6)
    temporary = path.with_name(f".{path.name}.{token}.tmp")
    if len(os.fsencode(temporary.name)) > _name_max(path.parent):  # a long name: a short temporary one
        temporary = path.with_name(f".gtau-{token}.tmp")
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
    require_io(kind)
    import pandas as pd

    frame = pd.DataFrame({f"{n} [{units[n]}]": a for n, a in zip(names, arrays)})
    if kind == ".csv":
        frame.to_csv(stream, index=False, encoding="utf-8")
    else:
        frame.to_parquet(stream, index=False)
