"""Parameter files: an identification's estimates, for every call and command that takes parameters.

``result.write("params.toml")`` (or ``.json``; ``gtau identify -o params.toml``) writes::

    [gtau]      format = "gtau parameters", version = 1, machine, method, parameterization,
                friction = "viscous+coulomb+offset", coulomb_width = [m/s per actuator]
    [params]    every inertial parameter (SI units; named, or barycentric), friction not included
    [friction]  Fv1 .. Fvn (N·s/m), Fc1 .. (N), Fo1 .. (N), and the disconnected run's where estimated
    [std]       σ of each parameter that has one (the base parameters identified alone)
    [status]    each parameter: "identified", "combination", "weak", "unstable", "at bound",
                "known" or "no effect"

For a least-squares estimate (``ols``, ``wls``) the values are a full parameter set that gives
the estimate's forces exactly: every parameter that regroups into a base parameter's
combination, or has no effect, at its nominal value, and each base parameter solved from its
estimated combination; ``status`` says which values the data determined. ``read_params(path)``
gives ``[params]`` back (or a plain table of name = value), ``read_friction(path)`` the
``[friction]`` table with the Coulomb width. The format follows the suffix: ``.toml`` or
``.json``; any other suffix is an error.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from gtau_runtime import _files, _toml
from gtau_runtime.tables import atomic_write

FORMAT = "gtau parameters"
VERSION = 1
SUFFIXES = (".toml", ".json")
MAX_BYTES = 1 << 20
"""Largest parameter file read (1 MiB)."""


def _suffix(path: str | Path, option: str) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f"{option}: {path}: unknown suffix {suffix or '(none)'!r}: a parameter file is .toml or .json")
    return suffix


def result_tables(result) -> dict:
    """The tables of a parameter file of ``result`` (an ``IdentificationResult``)."""
    values = result.named_values()
    status = result.status_of()
    friction_names = [n for n in result.names if n.startswith(("Fv", "Fc", "Fo"))]
    header = {
        "format": FORMAT,
        "version": VERSION,
        "machine": str(getattr(result.model, "machine", "")),
        "method": result.method,
        "parameterization": result.parameterization,
        "friction": "+".join(result.friction),
    }
    widths = [w for run, w in result.coulomb_widths.items()]
    if widths:
        header["coulomb_width"] = [float(v) for v in np.mean(np.array(widths), axis=0)]
    std = {}
    for name in result.names:
        if name in result.structure.identifiable_alone and name in result.structure.names:
            k = result.structure.names.index(name)
            if k in result.structure.base:
                sigma = float(result.base_std[result.structure.base.index(k)])
                if math.isfinite(sigma):
                    std[name] = sigma
    return {
        "gtau": header,
        "params": {n: float(values[n]) for n in result.names if n not in friction_names},
        "friction": {n: float(values[n]) for n in friction_names},
        "std": std,
        "status": {n: status[n] for n in result.names},
    }


def write_params(result, path: str | Path) -> Path:
    """Write the parameter file of ``result`` to ``path`` (``.toml`` or ``.json``, atomically)."""
    suffix = _suffix(path, "path")
    tables = result_tables(result)
    if suffix == ".toml":
        text = "# gtau identification result: parameters in SI units (see gtau_runtime.parameters)\n"
        text += _toml.toml_text(tables)
    else:
        text = json.dumps(tables, indent=2, allow_nan=False) + "\n"
    return atomic_write(path, lambda stream: stream.write(text.encode("utf-8")))


def read_tables(path: str | Path, option: str = "path", suffix_checked: bool = True) -> object:
    """The parsed content of a parameter file, or of a plain TOML/JSON table of name = value: TOML
    for ``.toml``, JSON for ``.json`` (with ``suffix_checked=False``, as the command line's
    ``--params`` and ``--known``: JSON for any other suffix too), read through gtau's bounded
    reader (``_files``: a regular file of at most ``MAX_BYTES``; UTF-8; nesting and number
    lengths bounded before parsing); every error a ValueError naming ``option`` and the file."""
    if suffix_checked:
        _suffix(path, option)
    file = Path(path)
    if not file.exists():
        raise ValueError(f"{option}: no such file {file}")
    syntax = "toml" if file.suffix == ".toml" else "json"
    text = _files.read_text(file, option, MAX_BYTES)
    _files.check_text(text, file, option, syntax)
    try:
        return tomllib.loads(text) if syntax == "toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{option}: {file} is not valid {syntax.upper()}: {err}") from None  # quotes no value
    except (RecursionError, ValueError) as err:  # what check_text should already have refused
        raise ValueError(f"{option}: {file} cannot be read ({type(err).__name__}: {err})") from None


def _ours(data: object) -> bool:
    """Whether parsed ``data`` is a gtau parameter file (its ``[gtau]`` names the format)."""
    header = data.get("gtau") if isinstance(data, dict) else None
    return isinstance(header, Mapping) and header.get("format") == FORMAT


def _numbers(data: object, option: str, file: str | Path) -> dict[str, float]:
    """``data`` as name -> finite number, or a ValueError naming ``option`` and the file."""
    numbers = isinstance(data, Mapping) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in data.values()
    )
    if not numbers:
        raise ValueError(f"{option}: {file} must map parameter names to numbers")
    assert isinstance(data, Mapping)
    for name, value in data.items():
        if not math.isfinite(float(value)):
            raise ValueError(f"{option}: {file}: {_files.short(str(name))} = {value!r} is not a finite number")
    return {str(k): float(v) for k, v in data.items()}


def read_params(path: str | Path, option: str = "params", suffix_checked: bool = True) -> dict[str, float]:
    """The inertial parameters of a parameter file (its ``[params]``), or of a plain table of
    name = value (a table of one table, such as ``[known]``, too): name -> value (SI)."""
    data = read_tables(path, option, suffix_checked)
    if _ours(data):
        assert isinstance(data, dict)
        data = data.get("params", {})
    elif isinstance(data, dict) and len(data) == 1 and isinstance(next(iter(data.values())), dict):
        data = next(iter(data.values()))
    return _numbers(data, option, path)


def read_friction(path: str | Path, option: str = "friction") -> dict[str, object]:
    """The friction of a parameter file: its ``[friction]`` coefficients (name -> value) and,
    where the file names it, ``coulomb_width`` (m/s per actuator) from its ``[gtau]`` table; a
    plain table of ``Fv1 = ..`` (or one ``[friction]`` table) works too."""
    data = read_tables(path, option)
    if _ours(data):
        assert isinstance(data, dict)
        header = data["gtau"]
        out: dict[str, object] = dict(_numbers(data.get("friction", {}), option, path))
        if "coulomb_width" in header:
            width = header["coulomb_width"]
            if not isinstance(width, list) or not all(isinstance(w, (int, float)) for w in width):
                raise ValueError(f"{option}: {path}: gtau.coulomb_width must be a list of numbers (m/s)")
            out["coulomb_width"] = [float(w) for w in width]
        return out
    if isinstance(data, dict) and len(data) == 1 and isinstance(data.get("friction"), dict):
        data = data["friction"]
    return dict(_numbers(data, option, path))
