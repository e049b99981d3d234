"""Checks of the identification's and calibration's scalar and array arguments: each a one-line
``ValueError`` that starts with the argument's name (``"cutoff: expected a positive number of Hz,
got str 'abc'"``), never numpy's or Python's own exception.

Numbers are Python or numpy real scalars (``np.float32(1e-5)``, ``np.int64(3)``) or 0-d real
arrays; ``bool`` is not a number here, nor is a complex number, a string or an array."""

from __future__ import annotations

import math
import numbers
import reprlib
from collections.abc import Callable

import numpy as np

_short = reprlib.Repr()
_short.maxstring = 40
_short.maxother = 40
_short.maxlist = 6


def short(value: object) -> str:
    """``repr(value)`` shortened (``reprlib``) and on one line, for a message."""
    return " ".join(_short.repr(value).split())


def describe(value: object) -> str:
    """``"<type> <short repr>"`` of an argument, for a message (one line)."""
    return f"{type(value).__name__} {short(value)}"


def real_number(name: str, value: object, expected: str, accept: Callable[[float], bool] = lambda v: True) -> float:
    """``value`` as a finite float when it is a real number that ``accept`` takes, else a
    ValueError ``"{name}: expected {expected}, got <type> <value>"``."""
    number = _as_float(value)
    if number is None or not math.isfinite(number) or not accept(number):
        raise ValueError(f"{name}: expected {expected}, got {describe(value)}")
    return number


def positive_number(name: str, value: object, unit: str) -> float:
    """A finite real number > 0 (``unit`` names what it measures, e.g. ``"m"``)."""
    return real_number(name, value, f"a positive number ({unit})", lambda v: v > 0)


def whole_number(name: str, value: object, expected: str, minimum: int = 0, maximum: int | None = None) -> int:
    """``value`` as an int when it is a Python or numpy integer (not bool) in [minimum, maximum]."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iu":
        value = value[()]
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, np.integer))
        or value < minimum
        or (maximum is not None and value > maximum)
    ):
        raise ValueError(f"{name}: expected {expected}, got {describe(value)}")
    return int(value)


def flag(name: str, value: object) -> bool:
    """``value`` as a bool when it is True or False (also numpy's), else a ValueError naming ``name``."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected True or False, got {describe(value)}")
    return bool(value)


def choice(name: str, value: object, options: tuple[str, ...]) -> str:
    """``value`` when it is one of the strings ``options``, else a ValueError naming ``name``."""
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"{name}: expected one of {', '.join(options)}, got {describe(value)}")
    return str(value)


def _as_float(value: object) -> float | None:
    """A real scalar as a float (inf beyond the float range), None for anything else."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return None
    try:
        with np.errstate(over="ignore"):  # a long double beyond float64: inf, refused as not finite
            return float(value)
    except (OverflowError, ValueError, TypeError):  # an int or fraction beyond the float range
        return math.inf
