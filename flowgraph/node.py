"""The node API: how a node type is declared.

There is one description of a node type, :class:`NodeType`, and two ways to
write one:

* a **pure node** from a typed function with the :func:`node` decorator.  Every
  argument is an input port (type from the annotation, default from the default
  value, or an :class:`Input` as the default for unit, doc and access); the
  return value is the output ``result`` unless ``outputs=`` names several::

      @node("demo.scale")
      def scale(x: float = Input(0.0, unit="m"), factor: float = 2.0) -> float:
          '''Multiply a length by a factor.'''
          return x * factor

* a **stateful node** as a subclass of :class:`Node` with ports as class
  attributes, ``setup()`` (after construction, ``self.params`` is set),
  ``compute(...)`` (receives the inputs as positional arguments, in port order
  and named like the ports), optional ``tick(dt)`` (time-driven nodes: called
  at the start of every tick, the node is expired unless it returns ``False``)
  and ``close()`` (release ports and files).  :class:`Param` declares a
  configuration value that is set in the graph file and cannot be wired;
  changing one rebuilds the node.  A class may compute its ports from its
  params by overriding :meth:`Node.ports` (``core.expression`` does).

A module is a plugin: the registry collects every :class:`NodeType` it
defines at module level (a decorated function *is* a NodeType, and a Node
subclass with a ``type_name`` is wrapped in one).  Nothing is registered as a
side effect of importing.

``access`` on an input is ``"item"`` (the default: when a list arrives the
node runs once per element, Grasshopper's longest-list matching) or ``"list"``
(the node gets the whole list).  A port typed ``list[...]`` has list access.
"""
from __future__ import annotations

import inspect
import re
import typing
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping

from .context import warn
from .types import ANY, PortType, as_type

__all__ = ["REQUIRED", "Input", "Output", "Param", "NodeType", "Node", "node", "warn"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"

    def __reduce__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
"""Default of a port or param that must be given."""


class _Typed:
    """What ports and params share: a declared type and, for inputs and params, a default."""

    type: Any
    default: Any

    def __post_init__(self) -> None:
        # parsed once (and a bad annotation fails at declaration): set() asks on every call
        object.__setattr__(self, "_port_type", as_type(self.type) if self.type is not None else ANY)

    @property
    def port_type(self) -> PortType:
        return self._port_type  # type: ignore[attr-defined]

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


@dataclass(frozen=True)
class Input(_Typed):
    """An input port: ``Input(default, type=..., unit=..., doc=..., access=...)``."""

    default: Any = REQUIRED
    type: Any = None
    unit: str | None = None
    doc: str = ""
    access: str = "item"
    name: str = ""

    @property
    def takes_list(self) -> bool:
        return self.access == "list" or self.port_type.is_list


@dataclass(frozen=True)
class Output(_Typed):
    """An output port: ``Output(type, unit=..., doc=...)``."""

    type: Any = None
    unit: str | None = None
    doc: str = ""
    name: str = ""
    default: Any = field(default=REQUIRED, repr=False, compare=False)  # outputs have none


@dataclass(frozen=True)
class Param(_Typed):
    """A configuration value of a class node, set in the graph file, never wired."""

    default: Any = REQUIRED
    type: Any = None
    unit: str | None = None
    doc: str = ""
    choices: tuple | None = None
    name: str = ""


def _first_line(doc: str | None) -> str:
    doc = inspect.cleandoc(doc or "")
    # reST literals (``x``) read better plain in one-line listings
    return doc.split("\n\n")[0].replace("\n", " ").replace("``", "").strip()


@dataclass
class NodeType:
    """Everything the engine knows about one node type.

    ``make(node_id, params)`` creates the object whose ``compute`` the
    scheduler calls.  ``ports(params)`` gives the input and output ports for a
    given set of params (most types ignore the params).
    """

    name: str
    doc: str
    inputs: dict[str, Input]
    outputs: dict[str, Output]
    params: dict[str, Param] = field(default_factory=dict)
    factory: Callable[..., Any] | None = None
    function: Callable[..., Any] | None = None
    stateful: bool = False
    time_driven: bool = False
    dynamic_ports: Callable[[Mapping[str, Any]], tuple[dict[str, Input], dict[str, Output]]] | None = None
    module: str = ""

    @property
    def summary(self) -> str:
        return _first_line(self.doc)

    def ports(self, params: Mapping[str, Any]) -> tuple[dict[str, Input], dict[str, Output]]:
        if self.dynamic_ports is None:
            return self.inputs, self.outputs
        return self.dynamic_ports(params)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        # A decorated function stays callable as a plain function (handy in tests).
        if self.function is None:
            raise TypeError(f"node type {self.name!r} is a class node; it is not callable")
        return self.function(*args, **kwargs)


class _FunctionInstance:
    """What the scheduler holds for a pure node: just the function."""

    __slots__ = ("compute", "id", "params")

    def __init__(self, fn: Callable[..., Any], node_id: str, params: Mapping[str, Any]):
        self.compute = fn
        self.id = node_id
        self.params = dict(params)


def node(name: str, *, outputs: Mapping[str, Any] | typing.Sequence[str] | None = None,
         doc: str | None = None) -> Callable[[Callable[..., Any]], NodeType]:
    """Declare a pure node type from a typed function.

    Parameters
    ----------
    name
        The dotted type name used in graph files, e.g. ``"demo.scale"``.
    outputs
        Output ports.  By default one port ``result`` typed by the return
        annotation.  A sequence of names, or a mapping of names to types or
        :class:`Output`; the function then returns a tuple in that order or a dict.
    doc
        Documentation; by default the function's docstring.

    Examples
    --------
    >>> @node("demo.add")
    ... def add(x: float = 0.0, y: float = 0.0) -> float:
    ...     '''Sum of two numbers.'''
    ...     return x + y
    >>> add.name, list(add.inputs), list(add.outputs), add(2, 3)
    ('demo.add', ['x', 'y'], ['result'], 5)
    """

    def wrap(fn: Callable[..., Any]) -> NodeType:
        hints = _annotations(name, fn)
        return NodeType(name=name, doc=inspect.cleandoc(doc or fn.__doc__ or ""),
                        inputs=_function_inputs(name, fn, hints),
                        outputs=_function_outputs(outputs, hints.get("return")), function=fn, module=fn.__module__,
                        factory=lambda node_id, params, base_dir=".": _FunctionInstance(fn, node_id, params))

    return wrap


_PORT_TYPE_TEXT = re.compile(r"^\s*(any|float|int|bool|str|array|dict|number|object|list(\[.*\])?)\s*$")


def _annotations(name: str, fn: Callable[..., Any]) -> dict[str, Any]:
    """The function's annotations, resolved: port type names as the README lists them (``"array"``,
    ``"list[float]"``, also under ``from __future__ import annotations``) and Python types.

    An annotation that names nothing is a TypeError naming the file, line, node and argument.
    """
    out: dict[str, Any] = {}
    for key, ann in dict(getattr(fn, "__annotations__", {})).items():
        if not isinstance(ann, str):
            out[key] = ann
            continue
        if _PORT_TYPE_TEXT.match(ann):
            try:
                out[key] = as_type(ann)
                continue
            except ValueError:
                pass                  # e.g. list[MyClass]: a Python annotation after all
        try:
            out[key] = eval(ann, getattr(fn, "__globals__", {}), {})   # as typing.get_type_hints does
        except Exception as exc:
            code = getattr(fn, "__code__", None)
            where = f"{code.co_filename}:{code.co_firstlineno}: " if code else ""
            what = "its return" if key == "return" else f"argument {key!r}"
            raise TypeError(f"{where}node {name!r}: {what} has the annotation {ann!r}, which is neither a "
                            f"port type (float, int, bool, str, array, list[...], dict, any) nor a name "
                            f"defined there ({type(exc).__name__}: {exc})") from None
    return out


def _function_inputs(name: str, fn: Callable[..., Any], hints: Mapping[str, Any]) -> dict[str, Input]:
    """One input port per argument: type from the annotation, default from the default or an Input."""
    inputs: dict[str, Input] = {}
    for pname, p in inspect.signature(fn).parameters.items():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD, p.KEYWORD_ONLY):
            raise TypeError(f"node {name!r}: argument {pname!r} must be positional-or-keyword")
        ann = hints.get(pname)
        meta = None
        if typing.get_origin(ann) is typing.Annotated:
            meta = next((a for a in typing.get_args(ann)[1:] if isinstance(a, Input)), None)
        if isinstance(p.default, Input):
            meta = p.default
        default = p.default if p.default is not p.empty and not isinstance(p.default, Input) else REQUIRED
        port = meta or Input()
        if port.default is REQUIRED and default is not REQUIRED:
            port = replace(port, default=default)
        if port.type is None and ann is not None:
            port = replace(port, type=ann)
        inputs[pname] = replace(port, name=pname)
    return inputs


def _function_outputs(outputs: Mapping[str, Any] | typing.Sequence[str] | None, ret: Any) -> dict[str, Output]:
    """``result`` typed by the return annotation, or the ports ``outputs=`` names (types or Outputs)."""
    outs: dict[str, Output] = {}
    if outputs is None:
        outs["result"] = Output(type=ret, name="result")
    elif isinstance(outputs, Mapping):
        for oname, o in outputs.items():
            o = o if isinstance(o, Output) else Output(type=o)
            outs[oname] = replace(o, name=oname)
    else:
        for oname in outputs:
            outs[oname] = Output(name=oname)
    return outs


class Node:
    """Base class of stateful nodes; see the module docstring.

    Attributes available in ``setup``, ``compute``, ``tick`` and ``close``:
    ``self.id`` (the node id in the graph), ``self.params`` (validated params,
    defaults filled in) and ``self.base_dir`` (the graph file's folder, for
    relative paths).
    """

    type_name: typing.ClassVar[str] = ""
    id: str
    params: dict[str, Any]
    base_dir: str

    def __init__(self, node_id: str = "", params: Mapping[str, Any] | None = None, base_dir: str = "."):
        self.id = node_id
        self.params = dict(params or {})
        self.base_dir = base_dir

    def setup(self) -> None:
        """Called once after construction, before the first compute."""

    def compute(self, *inputs: Any) -> Any:  # pragma: no cover - overridden
        raise NotImplementedError

    def close(self) -> None:
        """Release resources (ports, files).  Called once when the graph stops."""

    def warn(self, message: str) -> None:
        """Attach a warning to this node while it runs (:func:`flowgraph.warn`; outside a run: logged)."""
        warn(message, node=self.id)

    @classmethod
    def ports(cls, params: Mapping[str, Any]) -> tuple[dict[str, Input], dict[str, Output]]:
        """Input and output ports for these params; by default the declared ones."""
        return _declared(cls, Input), _declared(cls, Output)


def _declared(cls: type, kind: type) -> dict[str, Any]:
    found: dict[str, Any] = {}
    for klass in reversed(cls.__mro__):
        for attr, value in vars(klass).items():
            if isinstance(value, kind):
                found[attr] = replace(value, name=attr)
    return found


def node_type_from_class(cls: type[Node]) -> NodeType:
    """Wrap a :class:`Node` subclass in its :class:`NodeType` (done by the registry)."""
    if not cls.type_name:
        raise TypeError(f"{cls.__qualname__} needs a type_name such as 'mylib.thing'")
    inputs, outputs = _declared(cls, Input), _declared(cls, Output)
    params = _declared(cls, Param)
    dynamic = None
    if cls.ports.__func__ is not Node.ports.__func__:  # type: ignore[attr-defined]
        dynamic = cls.ports
    else:
        _check_compute_signature(cls, list(inputs))
    has_tick = callable(getattr(cls, "tick", None))

    def factory(node_id: str, values: Mapping[str, Any], base_dir: str = ".") -> Node:
        return cls(node_id, values, base_dir)

    return NodeType(name=cls.type_name, doc=inspect.cleandoc(cls.__doc__ or ""), inputs=inputs,
                    outputs=outputs, params=params, factory=factory, stateful=True,
                    time_driven=has_tick, dynamic_ports=dynamic, module=cls.__module__)


def _check_compute_signature(cls: type, names: list[str]) -> None:
    sig = inspect.signature(cls.compute)
    params = list(sig.parameters.values())[1:]
    if any(p.kind is p.VAR_POSITIONAL for p in params):
        return
    got = [p.name for p in params]
    if got != names:
        raise TypeError(f"{cls.__qualname__}.compute must take the inputs in port order: "
                        f"compute(self{''.join(', ' + n for n in names)}), not compute(self{''.join(', ' + n for n in got)})")
