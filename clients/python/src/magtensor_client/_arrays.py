"""Arrays in and out of the service's JSON: numbers (null as NaN) and shapes checked by name."""

from __future__ import annotations

from typing import Any, Iterable, Sequence

import numpy as np


def _float(values: Iterable[Any]) -> np.ndarray:
    """JSON numbers (null → NaN) as float64."""
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _array(name: str, value: Any, shapes: Sequence[tuple[int, ...]]) -> np.ndarray:
    """`value` as a float64 array of one of `shapes` (-1: any length, the same for every
    argument of a call is checked by the caller); a ValueError names the argument otherwise."""
    a = np.asarray(value, dtype=float)
    for shape in shapes:
        if a.ndim == len(shape) and all(want in (-1, got) for want, got in zip(shape, a.shape)):
            return np.ascontiguousarray(a)
    want = " or ".join("(" + ", ".join("n" if d == -1 else str(d) for d in s) + ("," if len(s) == 1 else "") + ")" for s in shapes)
    raise ValueError(f"{name}: shape {a.shape}, expected {want}")
