"""Validation benchmark: flowgraph's hand-written checks against the libraries that could replace them.

Run:  python bench/validation.py            (5 to 15 minutes; --quick: 10,000 nodes only, 3 repeats)

Issue 12 asks whether two hand-written parts of loading should give way to maintained libraries:

1. **Schema check.**  ``flowgraph.schema.schema_errors`` (a compiled checker for the subset of JSON
   Schema that ``graph.schema.json`` uses, with located messages) against a ``jsonschema``
   ``Draft202012Validator`` built once, outside the timed region, on the same schema dict.  The
   library is timed twice: ``list(iter_errors(data))`` alone (its raw speed), and followed by
   :func:`located_messages`, the best mapping of its errors to located messages built here
   (``error.absolute_path`` -> the SourceMap's file:line:col, hints and wording as flowgraph's).
   Files (generated here, as in ``bench/load.py``): a 10,000-node chain of ``core.expression``
   nodes (``x + 1``), a 10,000-node fan-out, and the chain with 1,000 bad fields of ten kinds
   spread over its nodes.  Both sides must find the same errors at the same places.

2. **Topological order and cycle search.**  ``spec._topological_order`` (Kahn's algorithm, ties
   broken by file order) and ``spec._cycles`` (one named cycle per knot of the nodes Kahn could
   not order) against ``graphlib.TopologicalSorter`` (``prepare()`` raising ``CycleError``; driven
   with a heap to give the same file-order tie-break, and as plain ``static_order()``) and against
   ``networkx`` (``lexicographical_topological_sort`` keyed by file position; on a cycle, one
   ``find_cycle`` per strongly connected component).  Structures of 10,000 and 100,000 nodes: a
   chain, a fan-out, a random DAG listed in random order (with some delayed feedback wires, which
   must be ignored), a ring (one cycle through every node) and a random DAG with 10 planted
   3-node cycles that feed the rest.  These functions only read each node's ``wires``, so the
   structures are plain ``{id: namespace(wires=...)}`` mappings rather than fully resolved nodes.
   Every contender must give the same order (``static_order``: a valid one) and report real
   cycles; the table counts reports, distinct cycles and knots (SCCs) covered.  A last column,
   "spec.py as found", runs ``_topological_order`` with a verbatim copy of ``_cycles`` as it was
   before issue 12 (quadratic, and naming a cycle again from every node downstream of it), on
   the cycle structures of 10,000 nodes, to show why it was changed.

How: every contender runs the same number of times (``--repeats``), in the same process, with the
garbage collector paused as ``read_graph`` and ``load`` pause it; the figure is the best run (the
least disturbed by other load).  jsonschema's "+messages" time is its best ``iter_errors`` run plus
the best run of the mapping over the errors it produced.
Ratios are library / hand-written (above 1: the library is slower).

Decision rule (from the issue): keep whichever is faster at 10,000 nodes with messages as good.
"As good": for the schema check, the same message at the same file:line:col (part 3 prints, side
by side, what flowgraph says, what jsonschema says, and what the mapping makes of it, and counts
agreement on the message table of ``tests/test_schema.py``); for the order, spec.py's order
(ties broken by file order, which ``resolve`` promises) and every knot of a cyclic graph named
exactly once.  The last section applies the rule to the numbers just measured.

Outcome when this was written (jsonschema 4.26, networkx 3.6, Python 3.11, a busy 2-core
machine): schema.py is 20 (1,000 errors) to 100 (valid files) times faster than jsonschema, whose
own messages match none of flowgraph's; only a mapping that re-does schema.py's work and borrows
its wording matches them all.  spec.py's Kahn is 1.5 to 6 times faster than graphlib and 2 to 9
times faster than networkx; its cycle search, once made linear and kept from naming a cycle twice,
is as fast as graphlib or faster (graphlib names one cycle only) and 4 to 12 times faster than
networkx.  So both hand-written parts stay.
"""
from __future__ import annotations

import argparse
import gc
import graphlib
import heapq
import importlib.util
import math
import random
import sys
import textwrap
import time
from collections.abc import Callable, Iterable, Mapping
from importlib import metadata
from pathlib import Path
from types import SimpleNamespace
from typing import Any
from unittest import mock

try:
    import jsonschema
except ImportError:  # pragma: no cover - depends on the environment
    sys.exit("bench/validation.py needs jsonschema (a test dependency): pip install -e '.[test]'")
try:
    import networkx as nx
except ImportError:  # pragma: no cover
    sys.exit("bench/validation.py needs networkx: pip install networkx")

from flowgraph import spec as spec_module
from flowgraph.errors import GraphError, Location
from flowgraph.schema import GRAPH_SCHEMA, _compile, _fill, _hint_message, _or, _show, _unknown, schema_errors
from flowgraph.spec import GraphSpec, Wire
from flowgraph.yamlsource import SourceMap, format_path, parse_yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from load import chain, fan_out  # the same generated files as the load benchmark

ROOT = Path(__file__).resolve().parent.parent


# --------------------------------------------------------------------------- #
# Timing
# --------------------------------------------------------------------------- #


def best_of(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """(best seconds, result) of ``repeats`` timed calls, the collector paused."""
    best, result = math.inf, None
    for _ in range(repeats):
        gc.collect()
        gc.disable()
        try:
            t0 = time.perf_counter()
            result = fn()
            best = min(best, time.perf_counter() - t0)
        finally:
            gc.enable()
    return best, result


# --------------------------------------------------------------------------- #
# jsonschema errors -> located messages (the best mapping we could build)
# --------------------------------------------------------------------------- #
#
# What jsonschema gives per error: ``validator`` (the keyword), ``validator_value``, ``instance``,
# ``schema`` (the sub-schema holding the keyword), ``absolute_path`` (where in the data) and
# ``absolute_schema_path`` (where in the schema, with ``$ref`` steps left out), ``context`` (the
# branch errors of a oneOf/anyOf), and an English ``message``.  To say what flowgraph says, the
# mapping must: walk the schema path again to find the ``x-error``/``x-name`` hints in force (the
# outermost wins through ``$ref`` and branches); move errors about a key (``propertyNames``,
# ``additionalProperties``) from the mapping to the key; split one additionalProperties error
# into one per unknown key with a "did you mean"; merge the type and const failures of one value
# into one message; pick, for a failed oneOf, the branch whose type admits the value; and word
# "expected" from the schema.  The wording itself is borrowed from flowgraph.schema (``_show``,
# ``_unknown``, ``_fill``, ``expected``): a switch would have to keep that half of the file.

_VALUE_KEYWORDS = ("type", "const", "enum", "minimum", "exclusiveMinimum", "pattern")


def _resolve(root: Mapping[str, Any], ref: str) -> Any:
    target: Any = root
    for part in ref[1:].split("/")[1:]:
        target = target[part.replace("~1", "/").replace("~0", "~")]
    return target


def _hints(root: Mapping[str, Any], schema_path: Iterable[Any]) -> tuple[list[Mapping[str, Any]], bool]:
    """The schemas applying in place at an error (outermost first), and whether it is about a key."""
    parts = list(schema_path)
    keyword = parts.pop() if parts else None
    node: Any = root
    chain: list[Mapping[str, Any]] = [root]
    at_key = False

    def follow(want: Any) -> None:  # jsonschema leaves ``$ref`` out of schema paths
        nonlocal node
        while isinstance(node, Mapping) and want not in node and "$ref" in node:
            node = _resolve(root, node["$ref"])
            chain.append(node)

    i = 0
    while i < len(parts):
        step = parts[i]
        follow(step)
        if step in ("properties", "$defs"):
            node, i = node[step][parts[i + 1]], i + 2
            chain, at_key = [node], False
        elif step in ("additionalProperties", "propertyNames", "items"):
            node, i = node[step], i + 1
            chain, at_key = [node], step == "propertyNames"
        elif step in ("oneOf", "anyOf", "allOf"):
            node, i = node[step][parts[i + 1]], i + 2
            chain.append(node)
        else:  # a keyword this mapping does not know: stop here
            break
    if keyword is not None:
        follow(keyword)
    return [s for s in chain if isinstance(s, Mapping)], at_key


def _label(name: str | None, value: object, path: tuple, at_key: bool) -> str:
    if at_key:
        return "the name"
    if name:
        return _fill(name, value, path)
    if not path:
        return "the document"
    last = path[-1]
    if isinstance(last, int):
        return f"item {last} of '{format_path(path[:-1])}'" if path[:-1] else f"item {last}"
    return f"'{last}'"


def located_messages(errors: Iterable[jsonschema.ValidationError], source: SourceMap,
                     root: Mapping[str, Any] = GRAPH_SCHEMA) -> list[GraphError]:
    """jsonschema's errors as flowgraph's located messages, sorted as ``schema_errors`` sorts."""
    words = _compile(root)       # only for its wording: words.expected(schema)
    out: list[tuple[str, Location, str]] = []
    failed: dict[tuple, list[Any]] = {}   # one message per value and schema: keywords failed

    def place(path: tuple, at_key: bool) -> Location:
        return source.key(path) if at_key else source.value(path)

    def visit(e: jsonschema.ValidationError) -> None:
        chain, at_key = _hints(root, e.absolute_schema_path)
        error = next((s["x-error"] for s in chain if "x-error" in s), None)
        name = next((s["x-name"] for s in chain if "x-name" in s), None)
        path = tuple(e.absolute_path)
        if at_key:               # jsonschema places propertyNames errors at the mapping
            path += (e.instance,)
        keyword = e.validator
        if keyword in _VALUE_KEYWORDS:
            slot = failed.setdefault((path, at_key, id(e.schema)), [e, error, name, []])
            slot[3].append(keyword)
        elif keyword == "required":
            where = _fill(name, e.instance, path) if name else (
                f"'{format_path(path)}'" if path else "the document")
            for field in e.validator_value:
                if field not in e.instance:
                    out.append((f"missing required field '{field}' in {where}", place(path, False),
                                format_path(path + (field,))))
        elif keyword == "additionalProperties" and e.validator_value is False:
            where = _fill(name, e.instance, path) if name else (
                f"'{format_path(path)}'" if path else "the document")
            allowed = list(e.schema.get("properties", {}))
            for key in e.instance:
                if key not in allowed:
                    out.append((_unknown(key, where, allowed), place(path + (key,), True),
                                format_path(path + (key,))))
        elif keyword in ("oneOf", "anyOf"):
            branches = e.validator_value
            by_branch: dict[int, list[jsonschema.ValidationError]] = {}
            for sub in e.context or ():
                by_branch.setdefault(sub.relative_schema_path[0], []).append(sub)
            label = _label(name, e.instance, path, at_key)
            if len(by_branch) < len(branches):    # some passed: a oneOf matching several
                message = (f"{label} matches more than one of the allowed forms "
                           f"({_or([words.expected(b) for b in branches])})")
                out.append((message, place(path, at_key), format_path(path)))
                return
            typed = [subs for subs in by_branch.values()
                     if not any(s.validator == "type" and not s.relative_path for s in subs)]
            if len(typed) == 1:                   # the one branch of the value's type: its errors
                for sub in typed[0]:
                    visit(sub)
                return
            message = _hint_message(error, [keyword])
            message = (_fill(message, e.instance, path) if message is not None else
                       f"{label} must be {_or([words.expected(b) for b in branches])}, got {_show(e.instance)}")
            out.append((message, place(path, at_key), format_path(path)))
        else:                    # a keyword outside the subset: jsonschema's own words
            out.append((e.message, place(path, at_key), format_path(path)))

    for e in errors:
        visit(e)
    for (path, at_key, _), (e, error, name, keywords) in failed.items():
        keywords.sort(key=_VALUE_KEYWORDS.index)
        message = _hint_message(error, keywords)
        message = (_fill(message, e.instance, path) if message is not None else
                   f"{_label(name, e.instance, path, at_key)} must be {words.expected(e.schema)}, "
                   f"got {_show(e.instance)}")
        out.append((message, place(path, at_key), format_path(path)))
    unique = list(dict.fromkeys(out))
    unique.sort(key=lambda m: (m[1].line, m[1].col))
    return [GraphError(message, location, field) for message, location, field in unique]


def raw_message(e: jsonschema.ValidationError, source: SourceMap) -> str:
    """jsonschema's own error, located by its absolute_path, as a user would see it unmapped."""
    path = tuple(e.absolute_path)
    return f"{source.value(path)}: {e.message} [{format_path(path)}]"


# --------------------------------------------------------------------------- #
# Part 1: schema check
# --------------------------------------------------------------------------- #

_BAD_KINDS = [  # (what, node text for node i wired from ``prev``)
    ("unknown field", lambda prev: f"type: core.expression, params: {{expr: 'x + 1'}}, in: {{x: {prev}}}, parms: {{}}"),
    ("bad wire", lambda prev: f"type: core.expression, params: {{expr: 'x + 1'}}, in: {{x: {prev}-bad}}"),
    ("bad type name", lambda prev: f"type: expression, params: {{expr: 'x + 1'}}, in: {{x: {prev}}}"),
    ("missing type", lambda prev: f"params: {{expr: 'x + 1'}}, in: {{x: {prev}}}"),
    ("wire key typo", lambda prev: f"type: core.expression, params: {{expr: 'x + 1'}}, in: {{x: {{from: {prev}, dealy: 1}}}}"),
    ("negative delay", lambda prev: f"type: core.expression, params: {{expr: 'x + 1'}}, in: {{x: {{from: {prev}, delay: -1}}}}"),
    ("bad param name", lambda prev: f"type: core.expression, params: {{expr: 'x + 1', 'a b': 1}}, in: {{x: {prev}}}"),
    ("doc not text", lambda prev: f"type: core.expression, params: {{expr: 'x + 1'}}, in: {{x: {prev}}}, doc: 3"),
    ("wire a number", lambda prev: "type: core.expression, params: {expr: 'x + 1'}, in: {x: 5}"),
    ("bad port name", lambda prev: f"type: core.expression, params: {{expr: 'x + 1'}}, in: {{x.y: {prev}}}"),
]


def bad_chain(n: int, bad: int) -> str:
    """The chain of ``n`` nodes with ``bad`` of them (evenly spread) carrying one bad field each."""
    step = n // bad
    lines = ["flowgraph: 1", "nodes:", "  n0: {type: core.value, params: {value: 1.0}}"]
    for i in range(1, n):
        prev = f"n{i - 1}.{'value' if i == 1 else 'result'}"
        if (i + 1) % step == 0:
            body = _BAD_KINDS[(i // step) % len(_BAD_KINDS)][1](prev)
        else:
            body = f"type: core.expression, params: {{expr: \"x + 1\"}}, in: {{x: {prev}}}"
        lines.append(f"  n{i}: {{{body}}}")
    return "\n".join(lines) + "\n"


def schema_part(n: int, repeats: int) -> list[tuple[str, float, float]]:
    validator = jsonschema.Draft202012Validator(GRAPH_SCHEMA)   # compiled once, outside timing
    files = [(f"chain, {n:,} nodes", chain(n), 0), (f"fan-out, {n:,} nodes", fan_out(n), 0),
             (f"chain, {n:,} nodes, {n // 10:,} errors", bad_chain(n, n // 10), n // 10)]
    rows = []
    print(f"{'file':34s} {'parse_yaml':>10s} {'schema.py':>10s} {'jsonschema raw':>16s} "
          f"{'jsonschema+messages':>21s}")
    for name, text, expected in files:
        data, source = parse_yaml(text, "g.yaml")
        t_parse, _ = best_of(lambda: parse_yaml(text, "g.yaml"), repeats)
        t_ours, ours = best_of(lambda: schema_errors(data, source), repeats)
        t_raw, raw = best_of(lambda: list(validator.iter_errors(data)), repeats)
        t_map, lib = best_of(lambda: located_messages(raw, source), repeats)
        t_lib = t_raw + t_map    # = located_messages(validator.iter_errors(data), source)
        # the same result: the same number of errors, at the same places, with the same words
        assert len(ours) == expected, (name, len(ours))
        assert bool(raw) == bool(expected)
        places = lambda errs: sorted((e.location.line, e.location.col, e.field) for e in errs)
        assert places(ours) == places(lib), name
        same_words = sum(a == b for a, b in zip(sorted(map(str, ours)), sorted(map(str, lib))))
        assert same_words == len(ours), f"{name}: {len(ours) - same_words} messages differ"
        print(f"{name:34s} {t_parse:8.3f} s {t_ours:8.3f} s {t_raw:8.3f} s {t_raw / t_ours:4.0f}x "
              f"{t_lib:9.3f} s {t_lib / t_ours:6.0f}x", flush=True)
        rows.append((name, t_ours, t_lib))
    print("(ratios: jsonschema / schema.py; every file gave the same errors, places and messages "
          "on both sides)")
    return rows


# --------------------------------------------------------------------------- #
# Part 2: topological order and cycle search
# --------------------------------------------------------------------------- #

Resolved = dict[str, SimpleNamespace]
STUB_SPEC = GraphSpec(nodes={})   # no source map: spec.where() gives Location('<graph>', 0, 0)


def _nodes(wires: list[dict[str, Wire]], order: list[int] | None = None) -> Resolved:
    order = list(range(len(wires))) if order is None else order
    return {f"n{i}": SimpleNamespace(wires=wires[i]) for i in order}


def s_chain(n: int, rng: random.Random) -> Resolved:
    return _nodes([{}] + [{"x": Wire(f"n{i - 1}", "result")} for i in range(1, n)])


def s_fan_out(n: int, rng: random.Random) -> Resolved:
    return _nodes([{}] + [{"x": Wire("n0", "value")} for _ in range(1, n)])


def s_random_dag(n: int, rng: random.Random, cycles: int = 0) -> Resolved:
    """Node i takes up to 3 wires from earlier nodes; 5% also a delayed wire from a later one;
    listed in a random order.  ``cycles`` 3-node undelayed cycles are planted (their nodes feed
    later ones, so many nodes are left over by Kahn, downstream of a cycle)."""
    wires: list[dict[str, Wire]] = []
    for i in range(n):
        w = {f"i{k}": Wire(f"n{rng.randrange(i)}", "result") for k in range(rng.randint(0, 3))} if i else {}
        if rng.random() < 0.05:
            w["fb"] = Wire(f"n{rng.randrange(i, n)}", "result", delay=1)
        wires.append(w)
    for c in range(cycles):
        a, b, d = rng.sample(range(n // 4, n // 2), 3)
        wires[a][f"c{c}"], wires[b][f"c{c}"], wires[d][f"c{c}"] = (
            Wire(f"n{d}", "result"), Wire(f"n{a}", "result"), Wire(f"n{b}", "result"))
    order = list(range(n))
    rng.shuffle(order)
    return _nodes(wires, order)


def s_ring(n: int, rng: random.Random) -> Resolved:
    return _nodes([{"x": Wire(f"n{(i - 1) % n}", "result")} for i in range(n)])


def s_planted_cycles(n: int, rng: random.Random) -> Resolved:
    return s_random_dag(n, rng, cycles=10)


def _message(cycle: list[tuple[str, str]]) -> GraphError:
    """spec.py's message for a cycle [(node, port of the wire it gives), ...] in data-flow order."""
    text = " -> ".join(f"{a}.{p}" for a, p in cycle) + f" -> {cycle[0][0]}"
    first = cycle[0][0]
    return GraphError(f"cycle without a delay: {text}; a cycle is only legal through a wire with delay >= 1, "
                      f"e.g. {{from: {cycle[-1][0]}.{cycle[-1][1]}, delay: 1, initial: 0}}",
                      STUB_SPEC.where("nodes", first), f"nodes.{first}")


def _port(resolved: Resolved, producer: str, consumer: str) -> str:
    """The port of the first undelayed wire from ``producer`` into ``consumer`` (as spec.py names it)."""
    return next(w.port for w in resolved[consumer].wires.values() if w.delay == 0 and w.node == producer)


def _undelayed(resolved: Resolved, nid: str) -> set[str]:
    return {w.node for w in resolved[nid].wires.values() if w.delay == 0 and w.node in resolved}


def c_spec(resolved: Resolved) -> tuple[list[str], list[GraphError]]:
    errors: list[GraphError] = []
    return spec_module._topological_order(STUB_SPEC, resolved, errors), errors


def _cycles_as_found(left: set[str], resolved: Mapping[str, Any]) -> list[list[tuple[str, str]]]:
    """spec._cycles as it was when issue 12 was measured (verbatim), for the "as found" column:
    ``sorted(left, key=list(resolved).index)`` is quadratic, and a walk from a node downstream of a
    cycle named that cycle again.  Kept here only to show why it was changed."""
    found: list[list[tuple[str, str]]] = []
    done: set[str] = set()
    for start in sorted(left, key=list(resolved).index):
        if start in done:
            continue
        path: list[str] = []
        via: dict[str, str] = {}
        index: dict[str, int] = {}
        cur = start
        while cur not in index:
            index[cur] = len(path)
            path.append(cur)
            nxt = None
            for w in resolved[cur].wires.values():
                if w.delay == 0 and w.node in left:
                    nxt, via[cur] = w.node, w.port
                    break
            if nxt is None:
                break
            cur = nxt
        else:
            loop = path[index[cur]:]
            done.update(loop)
            done.update(path)
            loop = list(reversed(loop))
            found.append([(n, via[loop[(i + 1) % len(loop)]]) for i, n in enumerate(loop)])
            continue
        done.update(path)
    return found


def c_spec_as_found(resolved: Resolved) -> tuple[list[str], list[GraphError]]:
    with mock.patch.object(spec_module, "_cycles", _cycles_as_found):
        return c_spec(resolved)


def c_graphlib(resolved: Resolved) -> tuple[list[str], list[GraphError]]:
    """TopologicalSorter driven with a heap of file positions: spec.py's order, from graphlib."""
    sorter: graphlib.TopologicalSorter[str] = graphlib.TopologicalSorter()
    for nid in resolved:
        sorter.add(nid, *_undelayed(resolved, nid))
    try:
        sorter.prepare()
    except graphlib.CycleError as exc:    # one cycle only
        nodes = exc.args[1][:-1]     # each node a producer of the next: data-flow order
        return [], [_message([(a, _port(resolved, a, nodes[(i + 1) % len(nodes)]))
                              for i, a in enumerate(nodes)])]
    position = {nid: i for i, nid in enumerate(resolved)}
    ids = list(resolved)
    ready = [position[n] for n in sorter.get_ready()]
    heapq.heapify(ready)
    order = []
    while ready:
        nid = ids[heapq.heappop(ready)]
        order.append(nid)
        sorter.done(nid)
        for m in sorter.get_ready():
            heapq.heappush(ready, position[m])
    return order, []


def c_graphlib_static(resolved: Resolved) -> tuple[list[str], list[GraphError]]:
    """graphlib's own static_order(): a valid order, not the file-order tie-break."""
    sorter: graphlib.TopologicalSorter[str] = graphlib.TopologicalSorter()
    for nid in resolved:
        sorter.add(nid, *_undelayed(resolved, nid))
    try:
        return list(sorter.static_order()), []
    except graphlib.CycleError as exc:
        nodes = exc.args[1][:-1]
        return [], [_message([(a, _port(resolved, a, nodes[(i + 1) % len(nodes)]))
                              for i, a in enumerate(nodes)])]


def c_networkx(resolved: Resolved) -> tuple[list[str], list[GraphError]]:
    graph = nx.DiGraph()
    graph.add_nodes_from(resolved)
    for nid in resolved:
        graph.add_edges_from((src, nid) for src in _undelayed(resolved, nid))
    position = {nid: i for i, nid in enumerate(resolved)}
    try:
        return list(nx.lexicographical_topological_sort(graph, key=position.__getitem__)), []
    except nx.NetworkXUnfeasible:
        errors = []
        knots = [k for k in nx.strongly_connected_components(graph)
                 if len(k) > 1 or graph.has_edge(next(iter(k)), next(iter(k)))]
        for knot in sorted(knots, key=lambda k: min(position[n] for n in k)):
            edges = nx.find_cycle(graph.subgraph(knot))    # [(producer, consumer), ...]
            errors.append(_message([(a, _port(resolved, a, b)) for a, b in edges]))
        return [], errors


CONTENDERS = [("spec.py", c_spec), ("graphlib+heap", c_graphlib), ("graphlib static", c_graphlib_static),
              ("networkx", c_networkx), ("spec.py as found", c_spec_as_found)]
AS_FOUND_UP_TO = 10_000   # quadratic on a cycle: about 3 minutes a run on the 100,000-node ring


def _cycle_of(error: GraphError) -> tuple[str, ...]:
    """The nodes of a reported cycle, rotated to start at the smallest id (to compare reports)."""
    text = error.message.split("cycle without a delay: ")[1].split(";")[0]
    nodes = [part.split(".")[0] for part in text.split(" -> ")[:-1]]
    k = nodes.index(min(nodes))
    return tuple(nodes[k:] + nodes[:k])


def _check(name: str, resolved: Resolved, order: list[str], errors: list[GraphError],
           reference: list[str], knots: list[set[str]]) -> tuple[str, bool]:
    """Assert a contender's result is right; return a note on its cycle reports, and whether its
    result is as good as promised: spec.py's order (file order breaks ties), or every knot of
    the graph named once."""
    if not knots:
        assert not errors, name
        if name == "graphlib static":
            seen: set[str] = set()
            for nid in order:
                assert _undelayed(resolved, nid) <= seen, (name, nid)
                seen.add(nid)
            assert len(order) == len(resolved)
            return "a valid order, not file-order ties", False
        assert order == reference, f"{name}: a different order"
        return "", True
    cycles = [_cycle_of(e) for e in errors]
    for cycle in cycles:   # every report is a real cycle of undelayed wires
        for i, nid in enumerate(cycle):
            assert cycle[i - 1] in _undelayed(resolved, nid), (name, cycle)
    covered = sum(any(set(c) <= k for c in cycles) for k in knots)
    good = covered == len(knots) and len(cycles) == len(set(cycles)) == len(knots)
    return f"{len(cycles)} report(s), {len(set(cycles))} distinct, {covered}/{len(knots)} knots", good


def order_part(sizes: tuple[int, ...], repeats: int) -> list[tuple[str, int, dict[str, float], dict[str, bool]]]:
    structures = [("chain", s_chain), ("fan-out", s_fan_out), ("random DAG", s_random_dag),
                  ("ring (one cycle)", s_ring), ("DAG + 10 cycles", s_planted_cycles)]
    print(f"{'structure':17s} {'nodes':>8s}  " + "  ".join(f"{c:>17s}" for c, _ in CONTENDERS))
    rows = []
    for n in sizes:
        for sname, make in structures:
            resolved = make(n, random.Random(12))
            graph = nx.DiGraph()
            graph.add_nodes_from(resolved)
            graph.add_edges_from((s, nid) for nid in resolved for s in _undelayed(resolved, nid))
            knots = [k for k in nx.strongly_connected_components(graph)
                     if len(k) > 1 or graph.has_edge(next(iter(k)), next(iter(k)))]
            times, notes, good, reference = {}, {}, {}, None
            for cname, fn in CONTENDERS:
                if cname == "spec.py as found" and (not knots or n > AS_FOUND_UP_TO):
                    continue      # without a cycle it is spec.py; on 100,000 it takes minutes
                t, (order, errors) = best_of(lambda: fn(resolved), repeats)
                if reference is None:
                    reference = order
                notes[cname], good[cname] = _check(cname, resolved, order, errors, reference, knots)
                times[cname] = t
            base = times["spec.py"]
            cells = [(f"{times[c]:7.3f} s" + ("" if c == "spec.py" else f" {times[c] / base:6.1f}x"))
                     if c in times else "-" for c, _ in CONTENDERS]
            print(f"{sname:17s} {n:>8,}  " + "  ".join(f"{c:>17s}" for c in cells), flush=True)
            if knots:
                for cname, _ in CONTENDERS:
                    if cname in notes:
                        print(f"{'':28s}{cname:>17s}: {notes[cname]}")
            rows.append((sname, n, times, good))
    print("(ratios: contender / spec.py; every order equals spec.py's except graphlib static's, checked valid)")
    return rows


# --------------------------------------------------------------------------- #
# Part 3: message quality
# --------------------------------------------------------------------------- #

HEAD = "flowgraph: 1\nnodes:\n  a: {type: core.value}\n"
ENUM_SCHEMA = {"type": "object", "properties": {"mode": {"enum": ["fast", "slow"]}}}
QUALITY_CASES = [
    ("wrong type", GRAPH_SCHEMA, HEAD + "run: {ticks: ten}\n"),
    ("wrong type, x-error", GRAPH_SCHEMA, "flowgraph: '1'\nnodes: {}\n"),
    ("unknown key", GRAPH_SCHEMA, HEAD + "  b: {type: core.expression, parms: {}}\n"),
    ("missing required key", GRAPH_SCHEMA, HEAD + "  b: {params: {}}\n"),
    ("const miss (version)", GRAPH_SCHEMA, "flowgraph: 2\nnodes: {}\n"),
    ("enum miss (own schema)", ENUM_SCHEMA, "mode: medium\n"),
    ("pattern miss (type)", GRAPH_SCHEMA, HEAD + "  b: {type: value}\n"),
    ("pattern miss (node id)", GRAPH_SCHEMA, HEAD + "  a-b: {type: core.value}\n"),
    ("bad wire (oneOf)", GRAPH_SCHEMA, HEAD + "  b: {type: x.y, in: {x: a-value}}\n"),
    ("deep: key in wire", GRAPH_SCHEMA, HEAD + "  b: {type: x.y, in: {s: {from: a.value, dealy: 1}}}\n"),
    ("deep: delay < 0", GRAPH_SCHEMA, HEAD + "  b: {type: x.y, in: {s: {from: a.value, delay: -1}}}\n"),
]


def _message_table() -> list[tuple[str, str, int, int]] | None:
    """The (text, message, line, col) table of tests/test_schema.py::test_messages, if present."""
    path = ROOT / "tests" / "test_schema.py"
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location("_bench_test_schema", path)
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    mark = next(m for m in module.test_messages.pytestmark if m.name == "parametrize")
    return [(textwrap.dedent(text), message, line, col) for text, message, _field, line, col in mark.args[1]]


def quality_part() -> tuple[int, int, int]:
    for what, schema, text in QUALITY_CASES:
        validator = jsonschema.Draft202012Validator(schema)
        data, source = parse_yaml(text, "g.yaml")
        ours = schema_errors(data, source, schema=schema if schema is not GRAPH_SCHEMA else None)
        raw = list(validator.iter_errors(data))
        mapped = located_messages(raw, source, schema)
        shown = text.removeprefix(HEAD)
        print(f"\n{what}:   {' / '.join(line.strip() for line in shown.splitlines())}")
        for e in ours:
            print(f"  schema.py   {e}")
        for e in raw:
            print(f"  jsonschema  {raw_message(e, source)}   (validator={e.validator}, "
                  f"value={_show(e.validator_value, 40)})")
            for sub in e.context or ():
                print(f"                context: {raw_message(sub, source)}")
        for e in mapped:
            print(f"  mapped      {e}" + ("   (= schema.py)" if e in ours else ""))
    table = _message_table()
    if table is None:
        print("\n(tests/test_schema.py not found: no agreement count)")
        return 0, 0, 0
    validator = jsonschema.Draft202012Validator(GRAPH_SCHEMA)
    mapped_same = raw_same = 0
    for text, message, line, col in table:
        data, source = parse_yaml(text, "g.yaml")
        raw = list(validator.iter_errors(data))
        mapped = located_messages(raw, source)
        mapped_same += [(e.message, e.location.line, e.location.col) for e in mapped] == [(message, line, col)]
        located = [(e.message, source.value(tuple(e.absolute_path))) for e in raw]
        raw_same += [(m, loc.line, loc.col) for m, loc in located] == [(message, line, col)]
    print(f"\ntests/test_schema.py's message table ({len(table)} bad inputs, each one expected message and place):")
    print(f"  jsonschema's own messages, located by absolute_path: {raw_same}/{len(table)} as schema.py")
    print(f"  mapped by located_messages():                       {mapped_same}/{len(table)} as schema.py")
    return len(table), raw_same, mapped_same


# --------------------------------------------------------------------------- #


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="10,000 nodes only, 3 repeats")
    ap.add_argument("--repeats", type=int, help="timed runs of every contender (default 5, --quick 3)")
    ap.add_argument("--only", choices=("schema", "order", "messages"), help="run one part only")
    args = ap.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 5)
    sizes = (10_000,) if args.quick else (10_000, 100_000)
    print(f"jsonschema {metadata.version('jsonschema')}, "
          f"networkx {nx.__version__}, Python {sys.version.split()[0]}; best of {repeats} runs for every "
          f"contender, garbage collector paused\n")
    if args.only in (None, "schema"):
        print("== 1. schema check (seconds; ratio jsonschema / schema.py) ==")
        schema_rows = schema_part(10_000, repeats)
    if args.only in (None, "order"):
        print("\n== 2. topological order + cycle search (seconds; ratio library / spec.py) ==")
        order_rows = order_part(sizes, repeats)
    if args.only in (None, "messages"):
        print("\n== 3. message quality ==")
        total, raw_same, mapped_same = quality_part()
    if args.only is not None:
        return 0

    print("\n== decision (faster at 10,000 nodes, messages as good) ==")
    slowest = min(t_lib / t_ours for _, t_ours, t_lib in schema_rows)
    print(f"schema check: jsonschema (+ mapping) is at least {slowest:.0f}x slower on every 10,000-node file; "
          f"its own messages match schema.py's in {raw_same}/{total} cases, {mapped_same}/{total} only after a "
          f"mapping that reuses schema.py's wording -> {'keep flowgraph/schema.py' if slowest > 1 else 'SWITCH'}")
    for sname, n, times, good in order_rows:
        if n != 10_000:
            continue
        fair = {c: t for c, t in times.items() if good[c]}
        winner = min(fair, key=fair.get)
        others = ", ".join(f"{c} {t:.3f} s{'' if good[c] else ' (result not as good)'}"
                           for c, t in times.items() if c != winner)
        print(f"order + cycles, {sname:17s}: {winner} {times[winner]:.3f} s; {others}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
