"""Port types: what a port declares it carries, and which wires are legal.

A :class:`PortType` is built from an ordinary Python annotation (``float``,
``list[float]``, ``numpy.ndarray``, any class) or from its name (``"float"``,
``"list[float]"``, ``"array"``, ``"any"``).  Types serve three purposes:

* static wire checks at load time (:meth:`PortType.accepts`), so a graph that
  wires a ``str`` output into a ``float`` input is refused before it runs;
* checking and coercing constants written in a graph file (:meth:`PortType.coerce`),
  e.g. ``2`` for a ``float`` port becomes ``2.0`` and ``[1, 2]`` for an ``array``
  port becomes a numpy array;
* documentation (``flowgraph describe``).

Values are not type-checked on every evaluation: that would cost more than most
nodes' work.  Wires from ``any`` outputs are trusted, as in Grasshopper.
"""
from __future__ import annotations

import math

import types as _pytypes
import typing
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["PortType", "ANY", "FLOAT", "INT", "BOOL", "STR", "ARRAY", "as_type", "list_of"]


class _Coercion(Exception):
    """A constant does not fit a type; the message says what was expected."""


@dataclass(frozen=True)
class PortType:
    """The declared type of a port.

    ``kind`` is one of ``any``, ``float``, ``int``, ``bool``, ``str``, ``array``,
    ``list`` (with ``item`` the element type), ``dict`` or ``class`` (with
    ``cls`` the Python class).
    """

    kind: str
    item: "PortType | None" = None
    cls: type | None = None

    @property
    def name(self) -> str:
        if self.kind == "list":
            return f"list[{self.item.name}]" if self.item and self.item.kind != "any" else "list"
        if self.kind == "class":
            return self.cls.__name__ if self.cls else "object"
        return self.kind

    def __str__(self) -> str:
        return self.name

    @property
    def is_list(self) -> bool:
        return self.kind == "list"

    def accepts(self, source: "PortType") -> bool:
        """Whether an output of type ``source`` may be wired into a port of this type.

        A list output may feed an item port of its element type: the node then
        runs once per element (longest-list matching).  A single item may feed a
        list port: it arrives as a one-element list.
        """
        if self.kind == "any" or source.kind == "any":
            return True
        if self.kind == "list":
            inner = self.item or ANY
            if source.kind == "list":
                return inner.accepts(source.item or ANY)
            return inner.accepts(source)
        if source.kind == "list":
            return self.accepts(source.item or ANY)
        if self.kind == source.kind:
            if self.kind == "class":
                return bool(self.cls and source.cls and issubclass(source.cls, self.cls))
            return True
        if self.kind == "float" and source.kind in ("int", "bool"):
            return True
        if self.kind == "int" and source.kind == "bool":
            return True
        if self.kind == "array" and source.kind in ("float", "int"):
            return True
        return False

    def coerce(self, value: Any) -> Any:
        """Check a constant from a graph file (or ``Graph.set``) and convert it.

        Raises
        ------
        ValueError
            With a message naming the expected type, e.g. ``expected float, got 'abc'``.
        """
        try:
            return self._coerce(value)
        except _Coercion as exc:
            raise ValueError(f"expected {self.name}, got {_show(value)}{exc.args[0]}") from None

    def _coerce(self, value: Any) -> Any:
        k = self.kind
        if k == "any":
            return value
        if k == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise _Coercion("")
            try:
                return float(value)
            except OverflowError:
                raise _Coercion(" (too large for a float: at most about 1.8e308)") from None
        if k == "int":
            if isinstance(value, bool):
                raise _Coercion("")
            if isinstance(value, (int, np.integer)):
                return int(value)
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise _Coercion("")
        if k == "bool":
            if isinstance(value, (bool, np.bool_)):
                return bool(value)
            raise _Coercion("")
        if k == "str":
            if isinstance(value, str):
                return value
            raise _Coercion("")
        if k == "array":
            if isinstance(value, np.ndarray):
                return value
            if isinstance(value, bool):
                raise _Coercion("")
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise _Coercion(" (an array needs numbers)") from None
            except OverflowError:
                raise _Coercion(" (a number too large for a float: at most about 1.8e308)") from None
            return arr
        if k == "list":
            inner = self.item or ANY
            if isinstance(value, (list, tuple)):
                out = []
                for i, v in enumerate(value):
                    try:
                        out.append(inner._coerce(v))
                    except _Coercion:
                        raise _Coercion(f" (item {i}: expected {inner.name}, got {_show(v)})") from None
                return out
            return [inner._coerce(value)]
        if k == "dict":
            if isinstance(value, dict):
                return value
            raise _Coercion("")
        if k == "class":
            if self.cls is not None and isinstance(value, self.cls):
                return value
            raise _Coercion(f" (a {self.name} cannot be written as a constant; wire it from a node)")
        raise _Coercion("")  # pragma: no cover - kinds are closed


def _show(value: Any) -> str:
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        # repr is refused beyond 4300 digits (Python's limit): count them, or estimate beyond that
        digits = len(str(abs(value))) if value.bit_length() < 14_000 else math.floor(math.log10(abs(value))) + 1
        return f"an integer of {digits} digits (int)"
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{text} ({type(value).__name__})"


ANY = PortType("any")
FLOAT = PortType("float")
INT = PortType("int")
BOOL = PortType("bool")
STR = PortType("str")
ARRAY = PortType("array")
DICT = PortType("dict")

_BY_NAME = {"any": ANY, "float": FLOAT, "int": INT, "bool": BOOL, "str": STR,
            "array": ARRAY, "dict": DICT, "list": PortType("list", ANY),
            "number": FLOAT, "object": ANY}
_BY_CLASS: dict[Any, PortType] = {float: FLOAT, int: INT, bool: BOOL, str: STR, dict: DICT,
                                  np.ndarray: ARRAY, list: PortType("list", ANY), object: ANY,
                                  Any: ANY, None: ANY}


def list_of(item: Any) -> PortType:
    """The type ``list[item]``."""
    return PortType("list", as_type(item))


def as_type(spec: Any) -> PortType:
    """Turn an annotation, a type name or a :class:`PortType` into a :class:`PortType`.

    >>> as_type(float).name, as_type("list[int]").name, as_type(list[float]).name
    ('float', 'list[int]', 'list[float]')
    """
    if isinstance(spec, PortType):
        return spec
    if isinstance(spec, str):
        text = spec.strip()
        if text in _BY_NAME:
            return _BY_NAME[text]
        if text.startswith("list[") and text.endswith("]"):
            return list_of(text[5:-1])
        raise ValueError(f"unknown type name {spec!r} (known: {', '.join(sorted(_BY_NAME))}, list[...])")
    if spec in _BY_CLASS:
        return _BY_CLASS[spec]
    origin = typing.get_origin(spec)
    if origin is typing.Annotated:
        return as_type(typing.get_args(spec)[0])
    if origin in (list, typing.List):  # noqa: UP006 - both spellings reach us
        args = typing.get_args(spec)
        return list_of(args[0] if args else Any)
    if origin is typing.Union or origin is _pytypes.UnionType:
        args = [a for a in typing.get_args(spec) if a is not type(None)]
        if len(args) == 1:
            return as_type(args[0])
        if set(args) <= {int, float}:
            return FLOAT
        return ANY
    if origin is not None:
        return as_type(origin)
    if isinstance(spec, type):
        return PortType("class", cls=spec)
    raise ValueError(f"cannot use {spec!r} as a port type")
