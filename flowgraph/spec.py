"""Graph files as plain data, and their validation.

A graph is plain data (Dask's lesson): :class:`GraphSpec` holds node ids,
types, params and wires, and can be printed, compared and written as a literal
in a test.  The wires are held by the graph, not by node objects.

Loading a file runs three passes, each collecting *all* its errors:

1. YAML to plain data with a source map (:mod:`flowgraph.yamlsource`; safe
   loading only, duplicate keys refused);
2. the shipped JSON Schema (:mod:`flowgraph.schema`): shapes and field names;
3. semantic checks against the node registry (:func:`resolve`): node types,
   params and their types, ports, wire targets and type compatibility,
   required inputs, and cycles that do not pass through a delayed wire.

Every error is a :class:`GraphError` with file, line, column and field; they
are raised together as one :class:`GraphValidationError`.

The result of :func:`resolve` is a list of :class:`ResolvedNode`: the spec of
each node with its node type, its actual ports (which may depend on params,
as for ``core.expression``), coerced params and constants, in a deterministic
topological order.  The scheduler is built from that and nothing else.
"""
from __future__ import annotations

import copy
import difflib
import heapq
import functools
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from ._util import gc_paused
from .errors import ExpressionError, FlowgraphError, GraphError, GraphValidationError, Location, RegistryError
from .node import Input, NodeType, Output, Param
from .registry import Registry
from .schema import schema_errors
from .yamlsource import SourceMap, parse_yaml

__all__ = ["Wire", "NodeSpec", "RunSpec", "GraphSpec", "ResolvedNode", "parse_graph", "read_graph",
           "resolve", "parse_wire", "FORMAT_VERSION"]

FORMAT_VERSION = 1


@dataclass(frozen=True)
class Wire:
    """A connection from output ``node.port``; ``delay`` ticks old, ``initial`` before that."""

    node: str
    port: str
    delay: int = 0
    initial: Any = None

    def __str__(self) -> str:
        return f"{self.node}.{self.port}" + (f" (delay {self.delay})" if self.delay else "")


@dataclass
class NodeSpec:
    """One node of a graph file: its id, type, constant params and input wires."""

    id: str
    type: str
    params: dict[str, Any] = field(default_factory=dict)
    inputs: dict[str, Wire] = field(default_factory=dict)
    doc: str = ""


@dataclass
class RunSpec:
    """The file's defaults for ``flowgraph run``: tick count and rate (Hz)."""

    ticks: int | None = None
    rate: float | None = None


@dataclass
class GraphSpec:
    """A whole graph file as plain data."""

    nodes: dict[str, NodeSpec]
    outputs: dict[str, Wire] = field(default_factory=dict)
    name: str = ""
    description: str = ""
    run: RunSpec = field(default_factory=RunSpec)
    #: the file's ``ui:`` section (``flowgraph studio``'s layout: positions, sliders, panels, groups) as
    #: plain data; its shape is checked by the schema, and the engine otherwise ignores it
    ui: dict[str, Any] = field(default_factory=dict)
    #: the file's ``sweep:`` section (``flowgraph sweep``'s grid, executor and results folder) as plain
    #: data; its shape is checked by the schema, its meaning by :mod:`flowgraph.sweep`
    sweep: dict[str, Any] = field(default_factory=dict)
    path: str | None = None
    source: SourceMap | None = field(default=None, repr=False, compare=False)

    @property
    def filename(self) -> str:
        return self.path or "<graph>"

    @property
    def base_dir(self) -> str:
        """The graph file's folder (relative paths in params are relative to it); the working folder without a file."""
        return _folder_of(os.path.abspath(self.path)) if self.path else os.getcwd()

    def where(self, *path: Any, key: bool = False) -> Location:
        if self.source is None:
            return Location(self.filename, 0, 0)
        return self.source.key(tuple(path)) if key else self.source.value(tuple(path))

    def to_dict(self) -> dict[str, Any]:
        """The graph file's data (what ``read_graph`` would parse back)."""
        def wire(w: Wire) -> Any:
            if not w.delay:
                return f"{w.node}.{w.port}"
            return {"from": f"{w.node}.{w.port}", "delay": w.delay, "initial": w.initial}
        nodes = {}
        for n in self.nodes.values():
            entry: dict[str, Any] = {"type": n.type}
            if n.params:
                entry["params"] = dict(n.params)
            if n.inputs:
                entry["in"] = {k: wire(w) for k, w in n.inputs.items()}
            if n.doc:
                entry["doc"] = n.doc
            nodes[n.id] = entry
        data: dict[str, Any] = {"flowgraph": FORMAT_VERSION}
        if self.name:
            data["name"] = self.name
        if self.description:
            data["description"] = self.description
        data["nodes"] = nodes
        if self.outputs:
            data["outputs"] = {k: f"{w.node}.{w.port}" for k, w in self.outputs.items()}
        if self.run.ticks is not None or self.run.rate is not None:
            data["run"] = {"ticks": self.run.ticks, "rate": self.run.rate}
        if self.sweep:
            data["sweep"] = copy.deepcopy(self.sweep)
        if self.ui:
            data["ui"] = copy.deepcopy(self.ui)
        return data


def parse_wire(text: str) -> tuple[str, str]:
    """Split ``"node.port"``; raises ValueError on any other form."""
    node, sep, port = text.partition(".")
    if not sep or not node.isidentifier() or not port.isidentifier():
        raise ValueError(f"bad wire {text!r}: expected 'node.port'")
    return node, port


def _wire_from_data(value: Any) -> Wire:
    if isinstance(value, str):
        return Wire(*parse_wire(value))
    node, port = parse_wire(value["from"])
    return Wire(node, port, int(value.get("delay", 0) or 0), value.get("initial"))


def parse_graph(data: Any, source: SourceMap | None = None, path: str | None = None) -> GraphSpec:
    """Plain data (a parsed graph file) to a :class:`GraphSpec`, after the schema check.

    Raises
    ------
    GraphValidationError
        With every schema violation found.
    """
    filename = path or "<graph>"
    if source is None:
        source = SourceMap(filename)
    if data is None:
        raise GraphValidationError([GraphError("the graph file is empty", Location(filename, 1, 1))])
    errors = schema_errors(data, source)
    if errors:
        raise GraphValidationError(errors)
    # One Wire per distinct "node.port" text (Wires are frozen): a fan-out file names its source in
    # every node, and 100,000 equal Wires were 20 MB and a third of this loop's time.
    wires: dict[str, Wire] = {}

    def wire(value: Any) -> Wire:
        if isinstance(value, str):
            found = wires.get(value)
            if found is None:
                found = wires[value] = Wire(*parse_wire(value))
            return found
        return _wire_from_data(value)

    nodes = {}
    for node_id, entry in (data.get("nodes") or {}).items():
        nodes[node_id] = NodeSpec(
            id=node_id, type=entry["type"], params=dict(entry.get("params") or {}),
            inputs={port: wire(w) for port, w in (entry.get("in") or {}).items()},
            doc=entry.get("doc", "") or "")
    outputs = {name: Wire(*parse_wire(w)) for name, w in (data.get("outputs") or {}).items()}
    run = data.get("run") or {}
    return GraphSpec(nodes=nodes, outputs=outputs, name=data.get("name", "") or "",
                     description=data.get("description", "") or "",
                     run=RunSpec(None if run.get("ticks") is None else int(run["ticks"]),
                                 None if run.get("rate") is None else float(run["rate"])),
                     ui=data.get("ui") or {}, sweep=data.get("sweep") or {}, path=path, source=source)


def read_graph(source: str | os.PathLike[str], text: str | None = None) -> GraphSpec:
    """Read a graph file (or YAML text, with ``source`` as its display name).

    Raises
    ------
    GraphValidationError
        For YAML or schema problems; semantic checks happen in :func:`resolve`.
    FileNotFoundError
        If the file does not exist.
    """
    path = os.fspath(source)
    real_path: str | None = path
    if text is None:
        with open(path, "rb") as fh:
            text = decode_source(fh.read(), path)
    elif path.startswith("<"):
        real_path = None          # a display name such as "<text>", not a file
    with gc_paused():
        data, smap = parse_yaml(text, path)
        return parse_graph(data, smap, real_path)


@functools.lru_cache(maxsize=256)
def _folder_of(path: str) -> str:
    """The folder of an absolute path, symlinks resolved, once per file (Path.resolve() per node was
    0.3 s of a 10,000-node graph's 1 s build)."""
    return str(Path(path).resolve().parent)


def decode_source(data: bytes, path: str) -> str:
    """A graph file's bytes as text; not UTF-8 is a located error naming the first bad byte.

    >>> decode_source("# caf\u00e9".encode("latin-1"), "g.yaml")
    Traceback (most recent call last):
    ...
    flowgraph.errors.GraphValidationError: g.yaml:1:6: not UTF-8 text (byte 0xe9)
    """
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        before = data[:exc.start]
        line = before.count(b"\n") + 1
        col = len(before) - (before.rfind(b"\n") + 1) + 1
        raise GraphValidationError([GraphError(f"not UTF-8 text (byte 0x{data[exc.start]:02x})",
                                               Location(path, line, col))]) from None


# -- semantic checks ------------------------------------------------------------------------------
@dataclass
class ResolvedNode:
    """A node ready for the scheduler: its type, actual ports and checked values."""

    spec: NodeSpec
    type: NodeType
    inputs: dict[str, Input]
    outputs: dict[str, Output]
    params: dict[str, Any]        # the class node's Params, coerced, defaults filled
    constants: dict[str, Any]     # constant values of unwired inputs, coerced, defaults filled
    wires: dict[str, Wire]

    @property
    def id(self) -> str:
        return self.spec.id

    def identity(self) -> tuple:
        """What must match for ``--watch`` to keep this node's state: type and params."""
        return (self.spec.type, _freeze(self.params))


def _freeze(value: Any) -> Any:
    if isinstance(value, dict):
        return tuple(sorted((k, _freeze(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    if hasattr(value, "tobytes"):
        return (type(value).__name__, getattr(value, "shape", None), value.tobytes())
    try:
        hash(value)
    except TypeError:
        return repr(value)
    return value


def _hint(name: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(options), n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


def _choices(options: Iterable[str]) -> str:
    opts = sorted(options)
    return ", ".join(opts) if opts else "none"


def resolve(spec: GraphSpec, registry: Registry) -> list[ResolvedNode]:
    """Check a spec against the registry; return its nodes in topological order.

    The order is deterministic: Kahn's algorithm over the non-delayed wires,
    ties broken by the order of the nodes in the file.  The checks run in
    named steps (:class:`_Resolver`): each node's type, params, ports,
    constants and inputs; then the wires between nodes; then the graph's
    outputs; then the order, which names any cycle without a delay.

    Raises
    ------
    GraphValidationError
        With every problem found (unknown types, ports and params, wrong
        types, missing inputs, dangling wires, cycles without a delay).
    """
    checks = _Resolver(spec, registry)
    for nid, ns in spec.nodes.items():
        rn = checks.resolve_node(nid, ns)
        if rn is not None:
            checks.resolved[nid] = rn
    checks.check_wires()
    checks.check_outputs()
    order = _topological_order(spec, checks.resolved, checks.errors)
    if checks.errors:
        raise GraphValidationError(sorted(checks.errors, key=lambda e: (e.location.line, e.location.col)))
    return [checks.resolved[n] for n in order]


class _Resolver:
    """The semantic checks of one spec, one method per step; every error found goes to ``errors``.

    The steps append errors in the file's order (node by node, then wires, then outputs), and
    :func:`resolve` sorts them stably by place, so the messages come out as they always have.
    """

    def __init__(self, spec: GraphSpec, registry: Registry):
        self.spec = spec
        self.registry = registry
        self.errors: list[GraphError] = []
        self.resolved: dict[str, ResolvedNode] = {}

    def err(self, message: str, *path: Any, key: bool = False, fld: str | None = None) -> None:
        self.errors.append(GraphError(message, self.spec.where(*path, key=key),
                                      fld if fld is not None else ".".join(str(p) for p in path)))

    # -- one node ---------------------------------------------------------------------------------
    def resolve_node(self, nid: str, ns: NodeSpec) -> ResolvedNode | None:
        """Node ``nid`` with its type, ports and checked values, or None when a step failed for it."""
        nt = self.node_type(nid, ns)
        if nt is None:
            return None
        params = self.node_params(nid, ns, nt)
        if params is None:
            if nt.dynamic_ports is None:     # the ports do not depend on the params: check the rest too
                self.node_constants(nid, ns, nt, nt.inputs)
                self.check_wired_ports(nid, ns, nt.inputs)
            return None
        ports = self.node_ports(nid, ns, nt, params)
        if ports is None:
            return None
        inputs, outputs = ports
        constants = self.node_constants(nid, ns, nt, inputs)
        self.check_wired_ports(nid, ns, inputs)
        self.fill_unset_inputs(nid, ns, inputs, constants)
        return ResolvedNode(ns, nt, inputs, outputs, params, constants,
                            {k: w for k, w in ns.inputs.items() if k in inputs})

    def node_type(self, nid: str, ns: NodeSpec) -> NodeType | None:
        try:
            return self.registry.get(ns.type)
        except RegistryError as exc:
            self.err(str(exc) + _plugin_hint(ns.type, self.spec.base_dir), "nodes", nid, "type")
            return None

    def node_params(self, nid: str, ns: NodeSpec, nt: NodeType) -> dict[str, Any] | None:
        """The type's params, coerced and checked, defaults filled; None if any is bad or missing."""
        params: dict[str, Any] = {}
        bad_params = False
        for pname, p in nt.params.items():
            if pname in ns.params:
                try:
                    params[pname] = check_param(p, ns.params[pname])
                except ValueError as exc:
                    self.err(f"node {nid!r} ({ns.type}): param {pname!r}: {exc}", "nodes", nid, "params", pname)
                    bad_params = True
            elif p.required:
                self.err(f"node {nid!r} ({ns.type}): missing required param {pname!r}", "nodes", nid,
                         fld=f"nodes.{nid}.params")
                bad_params = True
            else:
                params[pname] = p.default
        return None if bad_params else params

    def node_ports(self, nid: str, ns: NodeSpec, nt: NodeType, params: dict[str, Any]
                   ) -> tuple[dict[str, Input], dict[str, Output]] | None:
        """The node's actual ports for its params; None (and an error at the param at fault) if they fail."""
        try:
            return nt.ports(params)
        except (FlowgraphError, ValueError, TypeError) as exc:   # a plugin's ports() refusing its params
            # point at the param whose text is at fault (and into it, for a formula)
            bad = next((k for k in nt.params if k in ns.params and isinstance(ns.params[k], str)
                        and getattr(exc, "source", None) == ns.params[k]), None)
            bad = bad or next((k for k in nt.params if k in ns.params), None)
            path = ("nodes", nid, "params", bad) if bad else ("nodes", nid)
            where = self.spec.where(*path)
            if bad and isinstance(exc, ExpressionError) and self.spec.source is not None:
                where = self.spec.source.inside(path, exc.offset)
            self.errors.append(GraphError(f"node {nid!r} ({ns.type}): {exc}", where, ".".join(path)))
            return None

    def node_constants(self, nid: str, ns: NodeSpec, nt: NodeType, inputs: dict[str, Input]) -> dict[str, Any]:
        """Values given in ``params`` for unwired inputs, coerced; unknown or doubly given keys are errors."""
        constants: dict[str, Any] = {}
        for key, value in ns.params.items():
            if key in nt.params:
                continue
            if key not in inputs:
                known = list(nt.params) + list(inputs)
                self.err(f"node {nid!r} ({ns.type}) has no param or input {key!r} "
                         f"(expected one of: {_choices(known)}){_hint(key, known)}",
                         "nodes", nid, "params", key, key=True)
                continue
            if key in ns.inputs:
                self.err(f"node {nid!r}: input {key!r} is both given a value in params and wired in 'in'",
                         "nodes", nid, "params", key, key=True)
                continue
            try:
                constants[key] = inputs[key].port_type.coerce(value)
            except ValueError as exc:
                self.err(f"node {nid!r} ({ns.type}): input {key!r}: {exc}", "nodes", nid, "params", key)
        return constants

    def check_wired_ports(self, nid: str, ns: NodeSpec, inputs: dict[str, Input]) -> None:
        """Every port wired in ``in`` is an input of the node."""
        for port in ns.inputs:
            if port not in inputs:
                self.err(f"node {nid!r} ({ns.type}) has no input {port!r} (expected one of: "
                         f"{_choices(inputs)}){_hint(port, inputs)}", "nodes", nid, "in", port, key=True)

    def fill_unset_inputs(self, nid: str, ns: NodeSpec, inputs: dict[str, Input], constants: dict[str, Any]) -> None:
        """Inputs neither wired nor given: their default into ``constants``, or an error if required."""
        for port, inp in inputs.items():
            if port in ns.inputs or port in constants or port in ns.params:
                continue
            if inp.required:
                self.err(f"node {nid!r} ({ns.type}): missing required input {port!r} ({inp.port_type}); "
                         f"wire it in 'in' or give a value in 'params'", "nodes", nid, fld=f"nodes.{nid}.in.{port}")
            else:
                # a fresh copy of a mutable default, so that nodes never share one list
                default = inp.default
                constants[port] = copy.copy(default) if isinstance(default, (list, dict)) else default

    # -- between nodes ----------------------------------------------------------------------------
    def check_wires(self) -> None:
        """Wires: their source node and output exist, types fit, delayed initial values fit.

        A wire that cannot be followed is dropped from its node (after its error, if it has one
        of its own), so the order is computed over the wires that exist.
        """
        spec, resolved = self.spec, self.resolved
        for nid, rn in resolved.items():
            for port, w in list(rn.wires.items()):
                path = ("nodes", nid, "in", port)
                src = resolved.get(w.node)
                if src is None:
                    if w.node in spec.nodes:
                        del rn.wires[port]   # that node has its own error already
                        continue
                    self.err(f"node {nid!r} input {port!r}: wire from unknown node {w.node!r}"
                             f"{_hint(w.node, spec.nodes)}", *path)
                    del rn.wires[port]
                    continue
                if w.port not in src.outputs:
                    self.err(f"node {nid!r} input {port!r}: node {w.node!r} ({src.spec.type}) has no output "
                             f"{w.port!r} (it has: {_choices(src.outputs)}){_hint(w.port, src.outputs)}", *path)
                    del rn.wires[port]
                    continue
                want, got = rn.inputs[port].port_type, src.outputs[w.port].port_type
                if not want.accepts(got):
                    self.err(f"node {nid!r} input {port!r} expects {want}, but {w.node}.{w.port} gives {got}",
                             *path)
                if w.delay and w.initial is not None:
                    try:
                        rn.wires[port] = Wire(w.node, w.port, w.delay, want.coerce(w.initial))
                    except ValueError as exc:
                        self.err(f"node {nid!r} input {port!r}: initial value: {exc}", *path, "initial")

    def check_outputs(self) -> None:
        """The graph's named outputs point at outputs that exist."""
        for name, w in self.spec.outputs.items():
            src = self.resolved.get(w.node)
            if src is None:
                if w.node not in self.spec.nodes:
                    self.err(f"output {name!r}: unknown node {w.node!r}{_hint(w.node, self.spec.nodes)}",
                             "outputs", name)
            elif w.port not in src.outputs:
                self.err(f"output {name!r}: node {w.node!r} ({src.spec.type}) has no output {w.port!r} "
                         f"(it has: {_choices(src.outputs)}){_hint(w.port, src.outputs)}", "outputs", name)


def _plugin_hint(type_name: str, folder: str | None, limit: int = 200) -> str:
    """"; it is defined in F.py next to the graph: pass --nodes F.py" when a .py file beside the graph
    file names the type (read as text, never imported; the first ``limit`` files of under 1 MB)."""
    if not folder or not os.path.isdir(folder):
        return ""
    quoted = (f'"{type_name}"', f"'{type_name}'")
    try:
        names = sorted(f for f in os.listdir(folder) if f.endswith(".py"))[:limit]
    except OSError:
        return ""
    for name in names:
        path = os.path.join(folder, name)
        try:
            if os.path.getsize(path) > 1 << 20:
                continue
            with open(path, encoding="utf-8", errors="replace") as fh:
                text = fh.read()
        except OSError:
            continue
        if any(q in text for q in quoted):
            return f"; {name} next to the graph defines it: pass --nodes {name}"
    return ""


def check_param(p: Param, value: Any) -> Any:
    """A param's value checked against its type and choices, and converted (ValueError naming the expectation)."""
    value = p.port_type.coerce(value)
    if p.choices is not None and value not in p.choices:
        raise ValueError(f"expected one of {', '.join(repr(c) for c in p.choices)}, got {value!r}")
    return value


def _topological_order(spec: GraphSpec, resolved: Mapping[str, ResolvedNode],
                       errors: list[GraphError]) -> list[str]:
    """Kahn's algorithm over undelayed wires (iterative: no recursion on long chains)."""
    position = {nid: i for i, nid in enumerate(resolved)}
    ids = list(resolved)
    indegree = [0] * len(ids)
    consumers: list[list[int]] = [[] for _ in ids]
    for nid, rn in resolved.items():
        seen = set()
        for w in rn.wires.values():
            if w.delay == 0 and w.node in position and w.node not in seen:
                seen.add(w.node)
                consumers[position[w.node]].append(position[nid])
                indegree[position[nid]] += 1
    ready = [i for i, d in enumerate(indegree) if d == 0]
    heapq.heapify(ready)
    order: list[int] = []
    while ready:
        i = heapq.heappop(ready)
        order.append(i)
        for j in consumers[i]:
            indegree[j] -= 1
            if indegree[j] == 0:
                heapq.heappush(ready, j)
    if len(order) < len(ids):
        left = {ids[i] for i, d in enumerate(indegree) if d > 0}
        for cycle in _cycles(left, resolved):
            text = " -> ".join(f"{a}.{p}" for a, p in cycle) + f" -> {cycle[0][0]}"
            first = cycle[0][0]
            errors.append(GraphError(
                f"cycle without a delay: {text}; a cycle is only legal through a wire with delay >= 1, "
                f"e.g. {{from: {cycle[-1][0]}.{cycle[-1][1]}, delay: 1, initial: 0}}",
                spec.where("nodes", first), f"nodes.{first}"))
    return [ids[i] for i in order]


def _cycles(left: set[str], resolved: Mapping[str, ResolvedNode]) -> list[list[tuple[str, str]]]:
    """One named cycle per strongly knotted group of the nodes Kahn could not order.

    Each node walks back along its first undelayed wire inside ``left``; every such walk ends in a
    cycle, so a walk that reaches a node seen by an earlier walk stops there (that cycle is already
    named: downstream nodes of a cycle do not name it again).  Linear in the nodes left.
    """
    found: list[list[tuple[str, str]]] = []
    done: set[str] = set()
    for start in [nid for nid in resolved if nid in left]:   # file order
        if start in done:
            continue
        # Walk backwards along undelayed wires inside `left` until a node repeats.
        path: list[str] = []
        via: dict[str, str] = {}
        index: dict[str, int] = {}
        cur = start
        while cur not in index:
            if cur in done:  # an earlier walk's ground: its cycle is named already
                break
            index[cur] = len(path)
            path.append(cur)
            nxt = None
            for w in resolved[cur].wires.values():
                if w.delay == 0 and w.node in left:
                    nxt, via[cur] = w.node, w.port
                    break
            if nxt is None:  # pragma: no cover - every node left by Kahn has a predecessor there
                break
            cur = nxt
        else:
            loop = path[index[cur]:]
            done.update(loop)
            done.update(path)
            # path follows consumers -> producers; print producers first
            loop = list(reversed(loop))
            found.append([(n, via[loop[(i + 1) % len(loop)]]) for i, n in enumerate(loop)])
            continue
        done.update(path)
    return found
