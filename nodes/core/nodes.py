"""Standard nodes: values, expressions, number lists, list access, time, printing, CSV logs.

``core.expression`` takes its input ports from its formula: ``expr: "x * y + 1"``
has inputs ``x`` and ``y`` and one output ``result``.  The formula language is
:mod:`flowgraph.expr` (safe: it never runs Python code).

Relative file paths (``core.csv_write``) are relative to the graph file's folder.
"""
from __future__ import annotations

import csv
import functools
import logging
import math
import os
from typing import Any, Mapping

from flowgraph.errors import ExpressionError
from flowgraph.expr import compile_expression as _compile

# Graphs repeat formulas (and ports() and setup() both need one): compile each text once.
compile_expression = functools.lru_cache(maxsize=4096)(_compile)
from flowgraph.node import Input, Node, Output, Param, node


@node("core.value", outputs={"value": Output(doc="the value, unchanged")})
def value(value: Any = Input(doc="any constant: number, bool, text, list")) -> Any:
    """A constant value, set in the file or with ``--set id.value=...``."""
    return value


class Expression(Node):
    """A math formula of its inputs; each free variable of ``expr`` is an input port.

    Numbers, arithmetic (``+ - * / // % **``, also ``^``), comparisons,
    ``and or not``, ``a if c else b``, math functions (``sin``, ``sqrt``,
    ``clip``, ...), constants (``pi``) and numpy arrays elementwise.  Never
    Python's ``eval``.
    """

    type_name = "core.expression"
    expr = Param(type=str, doc="the formula, e.g. 'x * y + 1'")
    result = Output(doc="the formula's value")

    @classmethod
    def ports(cls, params: Mapping[str, Any]) -> tuple[dict[str, Input], dict[str, Output]]:
        compiled = compile_expression(params["expr"])
        for name in compiled.variables:
            if name in cls.__dict__ or name == "expr":
                raise ExpressionError(f"variable name {name!r} is reserved", params["expr"], params["expr"].find(name))
        inputs = {v: Input(name=v, doc=f"variable {v} of the formula") for v in compiled.variables}
        return inputs, {"result": Output(name="result", doc="the formula's value")}

    def setup(self) -> None:
        # The compiled formula *is* compute: the scheduler calls it directly.
        self.formula = compile_expression(self.params["expr"])
        self.compute = self.formula.fn  # type: ignore[method-assign]


@node("core.series", outputs={"result": Output(type=list[float])})
def series(start: float = 0.0, step: float = 1.0, count: int = 10) -> list[float]:
    """``count`` numbers from ``start`` in steps of ``step``: start, start + step, ..."""
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    return [start + k * step for k in range(count)]


@node("core.range", outputs={"result": Output(type=list[float])})
def range_(start: float = 0.0, end: float = 1.0, steps: int = 10) -> list[float]:
    """The interval [start, end] divided into ``steps`` equal steps: steps + 1 numbers."""
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    return [start + (end - start) * k / steps for k in range(steps + 1)]


@node("core.list_item", outputs={"item": Output(doc="the item at index")})
def list_item(list: Any = Input(access="list", doc="a list (or array)"),
              index: int = Input(0, doc="position; negative counts from the end"),
              wrap: bool = Input(False, doc="wrap indices past the end around")) -> Any:
    """The item of a list at an index (with optional wrap-around)."""
    n = len(list)
    if n == 0:
        raise IndexError("the list is empty")
    if wrap:
        index %= n
    elif not -n <= index < n:
        raise IndexError(f"index {index} out of range for a list of {n}")
    return list[index]


class Timer(Node):
    """Elapsed time (seconds, the sum of tick dt) and tick count; expires itself every tick."""

    type_name = "core.timer"
    reset = Input(False, type=bool, doc="restart from zero while true")
    elapsed = Output(type=float, unit="s", doc="time since start or reset")
    ticks = Output(type=int, doc="ticks since start or reset")

    def setup(self) -> None:
        self.time = 0.0
        self.count = 0
        self._pending_dt = 0.0
        self._pending_ticks = 0

    def tick(self, dt: float) -> bool:
        # accumulated, not overwritten: ticks in which compute did not run (its input
        # had no value) still count once it runs again
        self._pending_dt += dt
        self._pending_ticks += 1
        return True

    def compute(self, reset: bool) -> dict[str, Any]:
        if self._pending_ticks:
            self.time += self._pending_dt
            self.count += self._pending_ticks
            self._pending_dt, self._pending_ticks = 0.0, 0
        if reset:
            self.time, self.count = 0.0, 0
        return {"elapsed": self.time, "ticks": self.count}


log = logging.getLogger("flowgraph.print")


class Print(Node):
    """Write a value to the log (stderr from the CLI) whenever it changes; passes it on."""

    type_name = "core.print"
    label = Param("", type=str, doc="text before the value; default: the node id")
    format = Param("", type=str, doc="format spec for numbers, e.g. '.3f'")
    value = Input(access="list", doc="what to print")
    text = Output(type=str, doc="the printed line")

    def compute(self, value: Any) -> str:
        spec = self.params["format"]
        try:
            shown = format(value, spec) if spec else _show(value)
        except (TypeError, ValueError):
            shown = _show(value)
        line = f"{self.params['label'] or self.id}: {shown}"
        log.info(line)
        return line


def _show(value: Any) -> str:
    if isinstance(value, float):
        return repr(float(value))   # numpy float64 too: 2.5, not np.float64(2.5)
    return str(value)


class CsvWrite(Node):
    """Append one CSV row per evaluation, flushed at once; never truncates unless ``overwrite``.

    ``values`` is a list (one column each) or a mapping of column name to value.
    The header is ``header`` if given, else the mapping's keys; it is written
    only when the file is new or empty.  Arrays in a row are flattened.
    """

    type_name = "core.csv_write"
    path = Param(type=str, doc="file to append to (relative to the graph file)")
    header = Param([], type=list[str], doc="column names (default: keys of a mapping input)")
    overwrite = Param(False, type=bool, doc="start a new file instead of appending")
    values = Input(access="list", doc="the row: list of values, or {column: value}")
    rows = Output(type=int, doc="rows written since the graph started")
    file = Output(type=str, doc="absolute path of the file")

    def setup(self) -> None:
        path = os.path.join(self.base_dir, os.path.expanduser(self.params["path"]))
        self.filename = os.path.abspath(path)
        folder = os.path.dirname(self.filename)
        if folder:
            os.makedirs(folder, exist_ok=True)
        mode = "w" if self.params["overwrite"] else "a"
        self._fh = open(self.filename, mode, newline="", encoding="utf-8")
        self._writer = csv.writer(self._fh)
        self._has_header = self._fh.tell() > 0
        self.count = 0

    def compute(self, values: Any) -> dict[str, Any]:
        if isinstance(values, Mapping):
            header = list(self.params["header"]) or [str(k) for k in values]
            row = [values.get(k) for k in header] if self.params["header"] else list(values.values())
        else:
            header = list(self.params["header"])
            row = list(values) if isinstance(values, (list, tuple)) else _flatten([values])
        if not self._has_header and header:
            self._writer.writerow(header)
        self._has_header = True
        self._writer.writerow([_cell(v) for v in _flatten(row)])
        self._fh.flush()
        self.count += 1
        return {"rows": self.count, "file": self.filename}

    def close(self) -> None:
        fh = getattr(self, "_fh", None)
        if fh is not None and not fh.closed:
            fh.close()


def _flatten(row: list[Any]) -> list[Any]:
    out: list[Any] = []
    for v in row:
        if hasattr(v, "tolist") and not isinstance(v, (int, float)):
            v = v.tolist()
        if isinstance(v, (list, tuple)):
            out.extend(_flatten(list(v)))
        else:
            out.append(v)
    return out


def _cell(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return "" if v is None else v
