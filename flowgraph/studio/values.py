"""What the page is shown of values: short summaries, slider ranges, and preview geometry.

Design: every function here is cheap and bounded whatever the value's size, because the session
calls :func:`summarize` on each output whose value object changed since the previous tick.  An
array is never converted as a whole: its shape and dtype are read, and at most
:data:`MAX_ITEMS` elements are taken from ``arr.flat``; a list or dict shows at most as many
entries; text is cut at :data:`MAX_TEXT` characters.  Numbers have :data:`DIGITS` significant
digits (``0.01``, ``0.001234``, ``1.235e+05``; an integral float keeps its ``.0``).  ``number`` is set for real finite scalars and
booleans, so the page can plot any scalar output over time.

:func:`preview_geometry` turns a value into the page's 3D geometry (metres): an object with a
``flowgraph_preview()`` method gives its own (a node library's ``Structure`` does), and an
``(N, 3)`` or ``(3,)`` array, or a list of ``[x, y, z]`` lists, is points.  Coordinates are metres; ``value_name`` and ``units`` name the segments' ``value``
(the viewport's legend: a strain has no units).  Missing keys get their empty defaults, and
non-finite numbers become None, so the result is always JSON.

Images: :func:`image_paths` says which image files a value names (a str path, or a list of str
paths such as the plot nodes' ``files``; no file is looked at), :func:`image_entries` stats them
(``{"index", "name", "mtime_ns"}``).  The session adds those entries to such a port's summary as
``images`` and re-stats them every tick, so a file rewritten in place (same value, new mtime)
reaches the page; the server's ``/image`` serves only the files :func:`image_paths` finds in an
output's current value.
"""
from __future__ import annotations

import math
import os
import stat
from typing import Any, Mapping

import numpy as np

__all__ = ["summarize", "preview_geometry", "slider_for", "jsonable", "MAX_ITEMS", "MAX_TEXT", "DIGITS",
           "MAX_POINTS", "NO_VALUE", "IMAGE_TYPES", "MAX_IMAGES", "image_paths", "image_entries"]

MAX_ITEMS = 8
MAX_TEXT = 80
DIGITS = 4
#: the most points a preview sends (a larger point cloud is thinned evenly)
MAX_POINTS = 20_000

#: the summary of an output that has no value (not computed yet, failed or skipped)
NO_VALUE: dict[str, Any] = {"text": "-", "number": None, "shape": None}


def _cut(text: str, limit: int = MAX_TEXT) -> str:
    text = text.replace("\n", " ")
    return text if len(text) <= limit else text[:limit - 1] + "\u2026"


def _num(v: Any) -> str:
    """One number with :data:`DIGITS` significant digits (ints as they are)."""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if v.is_integer() and abs(v) < 10 ** DIGITS:
        return f"{v:.1f}"                     # a float stays recognisable: 2.0, not 2
    return f"{v:.{DIGITS}g}"


def _short(v: Any) -> str:
    """An item inside a list or dict summary: numbers and short text as they are, else the type."""
    if isinstance(v, (bool, int, float, np.generic)) or v is None:
        return "null" if v is None else _num(v)
    if isinstance(v, str):
        return repr(v) if len(v) <= 20 else repr(v[:17] + "...")
    if isinstance(v, np.ndarray):
        return f"array{tuple(v.shape)}"
    return type(v).__name__


def summarize(value: Any) -> dict[str, Any]:
    """``{"text", "number", "shape"}`` of a value for the page (bounded work; see the module docstring).

    >>> summarize(0.01)
    {'text': '0.01', 'number': 0.01, 'shape': None}
    >>> summarize(np.array([0.0012, -0.0006, -0.0006]))["text"]
    'array (3,) float64 [0.0012, -0.0006, -0.0006]'
    >>> summarize(np.zeros((1000, 1000)))["text"]
    'array (1000, 1000) float64 [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, ...]'
    >>> summarize(True)
    {'text': 'true', 'number': 1.0, 'shape': None}
    """
    if value is None:
        return {"text": "null", "number": None, "shape": None}
    if isinstance(value, (bool, np.bool_)):
        return {"text": _num(value), "number": 1.0 if value else 0.0, "shape": None}
    if isinstance(value, (int, float, np.integer, np.floating)):
        f = float(value)
        return {"text": _cut(_num(value)), "number": f if math.isfinite(f) else None, "shape": None}
    if isinstance(value, str):
        return {"text": _cut(value), "number": None, "shape": None}
    if isinstance(value, np.ndarray):
        shape = [int(n) for n in value.shape]
        if value.ndim == 0:
            inner = summarize(value.item())
            return {**inner, "shape": shape}
        head = value.flat[:MAX_ITEMS] if value.size else []
        items = ", ".join(_num(v) if value.dtype.kind in "biuf" else _short(v) for v in head)
        more = ", ..." if value.size > MAX_ITEMS else ""
        text = f"array {tuple(shape)} {value.dtype} [{items}{more}]"
        return {"text": _cut(text), "number": None, "shape": shape}
    if isinstance(value, (list, tuple)):
        items = ", ".join(_short(v) for v in value[:MAX_ITEMS])
        more = ", ..." if len(value) > MAX_ITEMS else ""
        kind = "list" if isinstance(value, list) else "tuple"
        return {"text": _cut(f"{kind} ({len(value)}) [{items}{more}]"), "number": None, "shape": [len(value)]}
    if isinstance(value, Mapping):
        keys = list(value.keys())[:MAX_ITEMS] if len(value) <= 1000 else [k for _, k in zip(range(MAX_ITEMS), value)]
        items = ", ".join(f"{k}: {_short(value[k])}" for k in keys)
        more = ", ..." if len(value) > MAX_ITEMS else ""
        return {"text": _cut(f"{{{items}{more}}}"), "number": None, "shape": None}
    return {"text": _cut(_object_text(value)), "number": None, "shape": None}


def _object_text(value: Any) -> str:
    """A short text for any other object: its repr when that is short and cheap, else its type."""
    cls = type(value)
    if cls.__repr__ is object.__repr__:
        return f"<{cls.__name__}>"
    try:
        text = repr(value)
    except Exception:       # a value's own repr failing must not break the page
        return f"<{cls.__name__}>"
    return text


def jsonable(value: Any, depth: int = 0) -> Any:
    """A value as JSON data for the page (numbers, text, lists, dicts; non-finite floats as None)."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if depth > 20:
        return None
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist(), depth + 1)
    if isinstance(value, (list, tuple)):
        return [jsonable(v, depth + 1) for v in value]
    if isinstance(value, Mapping):
        return {str(k): jsonable(v, depth + 1) for k, v in value.items()}
    return _cut(_object_text(value))


def slider_for(value: Any, hint: Mapping[str, Any] | None = None, port: Any = None) -> dict[str, float] | None:
    """The slider of a numeric input or param: the file's ``ui.sliders`` hint, the port's ``min``/``max``
    if it declares them, else 0..2|value| (0..1 for 0), step = range / 100.  None for non-numbers.

    >>> slider_for(0.01)
    {'min': 0.0, 'max': 0.02, 'step': 0.0002}
    >>> slider_for(-3, {"min": -5})
    {'min': -5.0, 'max': 0.0, 'step': 0.05}
    >>> slider_for(True) is None, slider_for("x") is None
    (True, True)
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    v = float(value)
    if not math.isfinite(v):
        return None
    hint = dict(hint or {})
    low = getattr(port, "min", None)
    high = getattr(port, "max", None)
    if low is None or high is None:
        span = 2 * abs(v) or 1.0
        low = min(0.0, v, -span if v < 0 else 0.0) if low is None else low
        high = (max(0.0, span if v > 0 else 0.0) if v != 0 else 1.0) if high is None else high
    low = float(hint.get("min", low))
    high = float(hint.get("max", high))
    if high <= low:
        high = low + 1.0
    step = float(hint.get("step", (high - low) / 100))
    return {"min": low, "max": high, "step": float(f"{step:.6g}")}


def _point_list(value: Any) -> bool:
    """A list of [x, y, z] numbers (what a ``core.value`` of points holds), checked item by item."""
    if not isinstance(value, (list, tuple)) or not 0 < len(value) <= MAX_POINTS:
        return False
    return all(isinstance(p, (list, tuple)) and len(p) == 3 and all(
        isinstance(c, (int, float)) and not isinstance(c, bool) for c in p) for p in value)


_GEOMETRY_KEYS = {"points": list, "segments": list, "fixed": list, "plates": list, "rays": list,
                  "loads": list, "meshes": list, "value_name": lambda: None, "units": lambda: ""}


def preview_geometry(value: Any) -> dict[str, Any] | None:
    """The page's 3D geometry of a value (see the module docstring), or None when it has none.

    >>> preview_geometry(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))["points"]
    [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    >>> preview_geometry(3.0) is None
    True
    """
    method = getattr(value, "flowgraph_preview", None)
    if callable(method) and not isinstance(value, type):
        geometry = method()
        if not isinstance(geometry, Mapping):
            return None
        out = jsonable(geometry)
    elif isinstance(value, np.ndarray) and value.dtype.kind in "iuf" and (
            value.shape == (3,) or (value.ndim == 2 and value.shape[1] == 3)):
        pts = value.reshape(-1, 3)
        if len(pts) > MAX_POINTS:
            pts = pts[:: -(-len(pts) // MAX_POINTS)]
        out = {"points": jsonable(pts)}
    elif _point_list(value):
        out = {"points": jsonable(value)}
    else:
        return None
    for key, default in _GEOMETRY_KEYS.items():
        if key not in out:
            out[key] = default()
    return out


# --------------------------------------------------------------------------- #
# Image-valued outputs (the plot nodes' ``files``): the page's live image panels
# --------------------------------------------------------------------------- #

#: the image files the studio shows and serves, by suffix (lower case) -> content type
IMAGE_TYPES: dict[str, str] = {".png": "image/png", ".svg": "image/svg+xml", ".jpg": "image/jpeg",
                               ".jpeg": "image/jpeg", ".gif": "image/gif", ".webp": "image/webp"}
#: the most entries of a list looked at for image paths (each is one ``os.stat`` per tick)
MAX_IMAGES = 8


def image_paths(value: Any, base_dir: str | None = None) -> dict[int, str] | None:
    """The image paths a value names, by index: a str path (index 0) or a list/tuple of str paths.

    Pure and bounded (no file is looked at): entries whose suffix is one of :data:`IMAGE_TYPES`,
    among the first :data:`MAX_IMAGES`; a relative path is taken relative to ``base_dir`` (the
    graph file's folder, as the plot nodes resolve their ``path``).  None when there is none, or
    when the value is anything else (a list with a non-str item is not a list of paths).

    >>> image_paths(["/o/s.png", "/o/s.svg", "/o/s.csv"])
    {0: '/o/s.png', 1: '/o/s.svg'}
    >>> image_paths("/o/s.png"), image_paths("s.txt"), image_paths(3.0), image_paths(["a.png", 1])
    ({0: '/o/s.png'}, None, None, None)
    """
    if isinstance(value, str):
        items: Any = (value,)
    elif isinstance(value, (list, tuple)) and 0 < len(value) <= 1000:
        items = value[:MAX_IMAGES]
        if not all(isinstance(v, str) for v in items):
            return None
    else:
        return None
    out: dict[int, str] = {}
    for i, p in enumerate(items):
        if 0 < len(p) <= 4096 and "\0" not in p and os.path.splitext(p)[1].lower() in IMAGE_TYPES:
            p = os.path.expanduser(p)
            if not os.path.isabs(p) and base_dir is not None:
                p = os.path.join(base_dir, p)
            out[i] = os.path.normpath(p)
    return out or None


def image_entries(paths: Mapping[int, str]) -> list[dict[str, Any]]:
    """``[{"index", "name", "mtime_ns"}]`` of :func:`image_paths`' result (one ``os.stat`` each;
    ``mtime_ns`` is None while a file is missing or not a regular file)."""
    out = []
    for i, p in paths.items():
        try:
            st = os.stat(p)
            mtime = st.st_mtime_ns if stat.S_ISREG(st.st_mode) else None
        except (OSError, ValueError):
            mtime = None
        out.append({"index": i, "name": os.path.basename(p), "mtime_ns": mtime})
    return out
