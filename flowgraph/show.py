"""Values as a person reads them on a terminal (``flowgraph run``'s outputs and trace lines).

Numbers get 6 significant digits in positional notation where that reads better (58758, not
5.8758e+04; 0.0500 rather than 0.04999999999999999); a list or 1-D array of numbers becomes
aligned columns wrapped at ``width``; a 2-D numeric array of a few columns becomes a table, one
row a line; anything else is its JSON text, cut at ``limit`` characters.  ``--json`` keeps full
precision: this is only for reading.

>>> show(0.04999999999999999), show(58758.25), show(2.0), show([1.5, -0.25, 1e-3])
('0.05', '58758.2', '2.0', '[1.5, -0.25, 0.001]')
>>> print(show([[0.05, 5.6e-18, 0.0], [-0.025, 0.0433, 3.7e-17]]))
[[  0.05    0.0    0.0]
 [-0.025 0.0433    0.0]]

In an array, values below 1e-12 of its largest are round-off and show as 0.0.
"""
from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["show", "number"]


def number(v: Any) -> str:
    """One number: ints as they are, floats to 6 significant digits (integral floats keep their '.0')."""
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v) or (v.is_integer() and abs(v) < 1e15):
        return repr(v)
    if 1e-4 <= abs(v) < 1e6:
        return f"{v:.6g}" if "e" not in f"{v:.6g}" else f"{v:.6f}".rstrip("0")
    return f"{v:.6g}"


def _numeric(value: Any) -> np.ndarray | None:
    if isinstance(value, np.ndarray):
        arr = value
    elif isinstance(value, (list, tuple)) and value:
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError):
            return None
    else:
        return None
    return arr if arr.dtype.kind in "biuf" and arr.ndim in (1, 2) and arr.size else None


def show(value: Any, width: int = 100, limit: int = 2000) -> str:
    """``value`` as text for a terminal (see the module docstring)."""
    if isinstance(value, (float, np.floating, int, np.integer)) and not isinstance(value, bool):
        return number(value)
    arr = _numeric(value)
    if arr is not None:
        if arr.dtype.kind == "f":
            scale = float(np.nanmax(np.abs(arr))) if np.isfinite(arr).any() else 0.0
            arr = np.where(np.abs(arr) < 1e-12 * scale, 0.0, arr)
        cells = [[number(v) for v in row] for row in (arr if arr.ndim == 2 else arr[None, :])]
        if arr.ndim == 2 and arr.shape[1] <= 12 and arr.shape[0] <= 1000:
            w = max(len(c) for row in cells for c in row)
            rows = ["[" + " ".join(c.rjust(w) for c in row) + "]" for row in cells]
            return "[" + "\n ".join(rows) + "]"
        if arr.ndim == 1 and arr.size <= 10_000:
            return _wrapped(cells[0], width)
    if isinstance(value, str):
        return value
    from .graph import to_jsonable

    data = to_jsonable(value)
    text = json.dumps(data) if isinstance(data, (dict, list)) else str(data)
    return text if len(text) < limit else text[:limit - 3] + "..."


def _wrapped(cells: list[str], width: int) -> str:
    one = "[" + ", ".join(cells) + "]"
    if len(one) <= width:
        return one
    w = max(len(c) for c in cells)
    per = max(1, (width - 2) // (w + 2))
    lines = [", ".join(c.rjust(w) for c in cells[i:i + per]) for i in range(0, len(cells), per)]
    return "[" + ",\n ".join(lines) + "]"
