"""One-pass checks of batch arrays, compiled when Numba is there (the batch API's input and output
checks cost a few ns per sample in numpy: temporaries of the whole batch; compiled, one pass that
LLVM vectorizes). Without Numba (the numpy backend alone) the same answers come from numpy."""

from __future__ import annotations

import sys

import numpy as np

CHUNK = 2048
"""Entries tested per vectorized pass before the exact one is looked for."""


def _first_nonfinite_flat(flat: np.ndarray) -> int:
    """Index of the first non-finite entry of a 1-D float64 array, -1 if all are finite."""
    n = flat.size
    for start in range(0, n, CHUNK):
        stop = min(n, start + CHUNK)
        bad = False
        for k in range(start, stop):  # an integer OR: vectorizes without reassociating floats
            bad |= not (flat[k] * 0.0 == 0.0)  # inf * 0 and NaN * 0 are NaN
        if bad:
            for k in range(start, stop):
                if not (flat[k] * 0.0 == 0.0):
                    return k
    return -1


def _first_nonzero_flat(status: np.ndarray) -> int:
    """Index of the first nonzero entry of a 1-D int32 array, -1 if all are zero."""
    n = status.size
    for start in range(0, n, CHUNK):
        stop = min(n, start + CHUNK)
        bad = False
        for k in range(start, stop):
            bad |= status[k] != 0
        if bad:
            for k in range(start, stop):
                if status[k] != 0:
                    return k
    return -1


_COMPILED: dict = {}


def _compiled() -> dict:
    """The two scans compiled by Numba once Numba is imported (by the Numba backend: the native
    backend never imports it, and its batches flag non-finite values themselves, so that these
    scans run only to name a failed sample), else empty: numpy's answers."""
    if "ready" not in _COMPILED:
        if "numba" not in sys.modules:
            return _COMPILED
        import numba

        _COMPILED["nonfinite"] = numba.njit(cache=True, nogil=True)(_first_nonfinite_flat)
        _COMPILED["nonzero"] = numba.njit(cache=True, nogil=True)(_first_nonzero_flat)
        _COMPILED["ready"] = True
    return _COMPILED


def first_nonfinite_row(array: np.ndarray) -> int:
    """The first sample (row of a float64 array with samples on the first axis, any trailing
    shape) holding a non-finite entry, -1 if none."""
    compiled = _compiled()
    if "nonfinite" not in compiled or not array.flags.c_contiguous or array.dtype != np.float64:
        bad = ~np.isfinite(array.reshape(array.shape[0], -1)).all(axis=1)
        return int(np.argmax(bad)) if bad.any() else -1
    k = int(compiled["nonfinite"](array.reshape(-1)))
    return -1 if k < 0 else k // max(1, array.size // max(1, array.shape[0]))


def first_failure(status: np.ndarray) -> int:
    """The first sample with a nonzero status, -1 if none."""
    compiled = _compiled()
    if "nonzero" not in compiled or not status.flags.c_contiguous or status.dtype != np.int32:
        failed = np.flatnonzero(status)
        return int(failed[0]) if failed.size else -1
    return int(compiled["nonzero"](status))
