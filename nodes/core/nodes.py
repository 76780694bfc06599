"""Standard nodes: values, expressions, number lists, list access, time, printing.

``core.expression`` takes its input ports from its formula: ``expr: "x * y + 1"``
has inputs ``x`` and ``y`` and one output ``result``.  The formula language is
:mod:`flowgraph.expr` (safe: no text of a formula is ever run as Python).

The CSV log, ``core.csv_write``, is a module of its own (:mod:`.csvlog`).
"""
from __future__ import annotations

import functools
import logging
import math
import re
import string
from typing import Any, Mapping

import numpy as np

from flowgraph.errors import ExpressionError
from flowgraph.expr import compile_expression as _compile

# ports() and setup() both compile a node's formula; generated graphs have a distinct one per node
# (a sweep unrolled), so the cache is sized for big files: a compiled formula is a few closures.
compile_expression = functools.lru_cache(maxsize=262_144)(_compile)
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
        return {v: _variable_input(v) for v in compiled.variables}, {"result": _RESULT}

    def setup(self) -> None:
        # The compiled formula *is* compute: the scheduler calls it directly.
        self.formula = compile_expression(self.params["expr"])
        self.compute = self.formula.fn  # type: ignore[method-assign]


# Ports are immutable: generated graphs have thousands of formulas over the same few names, so
# they share them (a port object and its doc text a node add up at 100,000 nodes).
_RESULT = Output(name="result", doc="the formula's value")


@functools.lru_cache(maxsize=4096)
def _variable_input(name: str) -> Input:
    return Input(name=name, doc=f"variable {name} of the formula")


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
    """A value as a person reads it: floats short (2.5, 0.000123), arrays and lists of numbers
    without numpy's scientific notation, multi-line text as it is."""
    if isinstance(value, (float, np.floating)):
        return _number(float(value))
    if isinstance(value, np.ndarray) and value.dtype.kind in "biuf" and value.ndim <= 2 and value.size <= 1000:
        return _show(value.tolist())
    if isinstance(value, (list, tuple)) and all(isinstance(v, (int, float, np.number, list, tuple)) and
                                                not isinstance(v, bool) for v in value):
        return "[" + ", ".join(_show(v) if isinstance(v, (list, tuple)) else _number(v) for v in value) + "]"
    return str(value)


def _number(v: Any) -> str:
    """Up to 6 significant digits, positional notation from 1e-4 to 1e9 (so 58758, not 5.8758e+04)."""
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v) or v == 0.0 or (v.is_integer() and abs(v) < 1e9):
        return repr(v)                   # 0.0, 5.0, nan: still visibly a float
    if 1e-4 <= abs(v) < 1e9:
        text = f"{v:.6f}".rstrip("0").rstrip(".") if abs(v) < 1e3 else f"{v:.{max(0, 6 - len(str(int(abs(v)))))}f}"
        return text.rstrip("0").rstrip(".") if "." in text else text
    return f"{v:.6g}"


_FIELD_SPEC = re.compile(r"^[<>=^]?[+\- ]?#?0?\d*[,_]?(\.\d+)?[bcdeEfFgGnosxX%]?$")


class Format(Node):
    """A line of text from a template: each ``{name}`` or ``{name:spec}`` is an input (Python's format specs).

    ``template: "{rate:.0f} commands/s, latency {latency:.2f} ms, {errors} errors"`` has the inputs
    ``rate``, ``latency`` and ``errors``.  A field is a name, with an optional spec such as
    ``.3f``, ``>8.1f`` or ``,d``; attribute or item access (``{a.b}``, ``{a[0]}``) and conversions
    are refused, since a template comes from a file.  A list or array is shown as ``[a, b, ...]``
    with the spec applied to each element; a value without a spec as ``core.print`` shows it.
    """

    type_name = "core.format"
    template = Param(type=str, doc="text with {name} or {name:spec} fields, each an input")

    @classmethod
    def ports(cls, params: Mapping[str, Any]) -> tuple[dict[str, Input], dict[str, Output]]:
        names: list[str] = []
        for _, field, spec, conversion in _parse_template(str(params.get("template", ""))):
            if field is not None and field not in names:
                names.append(field)
        inputs = {n: Input(None, name=n, access="list", doc=f"the value of {{{n}}}") for n in names}
        return inputs, {"text": Output(type=str, name="text", doc="the formatted line")}

    def setup(self) -> None:
        self.parts = _parse_template(self.params["template"])
        self.names = tuple(self.ports(self.params)[0])    # once: compute runs every tick

    def compute(self, *values: Any) -> str:
        named = dict(zip(self.names, values))
        out = []
        for literal, field, spec, _ in self.parts:
            out.append(literal)
            if field is not None:
                out.append(_formatted(named[field], spec))
        return "".join(out)


def _parse_template(template: str) -> list[tuple[str, str | None, str, None]]:
    """The template's (literal, field, spec) parts; fields are names and specs are plain format specs."""
    try:
        parts = list(string.Formatter().parse(template))
    except ValueError as exc:
        raise ValueError(f"param 'template': {exc}") from None
    out = []
    for literal, field, spec, conversion in parts:
        if field is not None:
            if not field.isidentifier():
                raise ValueError(f"param 'template': field {{{field}}} must be a name (no attribute or item access)")
            if conversion:
                raise ValueError(f"param 'template': field {{{field}!{conversion}}}: conversions are not supported")
            if spec and not _FIELD_SPEC.match(spec):
                raise ValueError(f"param 'template': field {{{field}:{spec}}}: not a format spec")
        out.append((literal, field, spec or "", None))
    return out


def _formatted(value: Any, spec: str) -> str:
    if not spec:
        return _show(value)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_formatted(v, spec) for v in value) + "]"
    try:
        return format(value, spec)
    except (TypeError, ValueError):
        return _show(value)


class Throttle(Node):
    """Pass a value on at most every ``interval`` seconds of ticks; in between, hold the last one passed.

    For a status line every half second in a 50 Hz loop.  The first value passes at once.
    """

    type_name = "core.throttle"
    interval = Param(1.0, type=float, unit="s", doc="least time between two values passed on")
    value = Input(None, access="list", doc="the value to pass on")
    result = Output(doc="the last value passed on")

    def setup(self) -> None:
        if not self.params["interval"] >= 0:
            raise ValueError(f"param 'interval': must be >= 0, got {self.params['interval']}")
        self.since = math.inf
        self.held: Any = None

    def tick(self, dt: float) -> bool:
        self.since += dt
        return self.since >= self.params["interval"]

    def compute(self, value: Any) -> Any:
        if self.since >= self.params["interval"]:
            self.held = value
            self.since = 0.0
        return self.held
