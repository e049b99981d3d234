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


def read_tables(path: str | Path, option: str = "path") -> dict:
    """The tables of a parameter file (or of a plain TOML/JSON table of name = value), read
    through gtau's bounded reader; every error a ValueError naming ``option`` and the file."""
    suffix = _suffix(path, option)
    file = Path(path)
    if not file.exists():
        raise ValueError(f"{option}: no such file {file}")
    syntax = suffix[1:]
    text = _files.read_text(file, option, MAX_BYTES)
    _files.check_text(text, file, option, syntax)
    try:
        data = tomllib.loads(text) if syntax == "toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{option}: {file} is not valid {syntax.upper()}: {err}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{option}: {file} must hold a table of parameter names and numbers")
    return data


def _numbers(table: object, option: str, file: str | Path, what: str) -> dict[str, float]:
    if not isinstance(table, Mapping):
        raise ValueError(f"{option}: {file}: [{what}] must be a table of parameter names and numbers")
    out = {}
    for name, value in table.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
            raise ValueError(f"{option}: {file}: {what}.{_files.short(str(name))} = {value!r} is not a finite number")
        out[str(name)] = float(value)
    return out


def read_params(path: str | Path, option: str = "params") -> dict[str, float]:
    """The inertial parameters of a parameter file (its ``[params]``), or of a plain table of
    name = value (a table of one table, such as ``[known]``, too): name -> value (SI)."""
    data = read_tables(path, option)
    header = data.get("gtau")
    if isinstance(header, Mapping) and header.get("format") == FORMAT:
        return _numbers(data.get("params", {}), option, path, "params")
    if len(data) == 1 and isinstance(next(iter(data.values())), Mapping):
        name, table = next(iter(data.items()))
        return _numbers(table, option, path, name)
    return _numbers(data, option, path, "params")


def read_friction(path: str | Path, option: str = "friction") -> dict[str, object]:
    """The friction of a parameter file: its ``[friction]`` coefficients (name -> value) and,
    where the file names it, ``coulomb_width`` (m/s per actuator) from its ``[gtau]`` table; a
    plain table of ``Fv1 = ..`` works too."""
    data = read_tables(path, option)
    header = data.get("gtau")
    if isinstance(header, Mapping) and header.get("format") == FORMAT:
        out: dict[str, object] = dict(_numbers(data.get("friction", {}), option, path, "friction"))
        if "coulomb_width" in header:
            width = header["coulomb_width"]
            if not isinstance(width, list) or not all(isinstance(w, (int, float)) for w in width):
                raise ValueError(f"{option}: {path}: gtau.coulomb_width must be a list of numbers (m/s)")
            out["coulomb_width"] = [float(w) for w in width]
        return out
    table = data["friction"] if len(data) == 1 and isinstance(data.get("friction"), Mapping) else data
    return dict(_numbers(table, option, path, "friction"))
