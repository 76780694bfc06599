"""Automatic canvas layout for nodes that have no ``ui.nodes.<id>.pos``.

Design: longest-path layering.  Each node's column is the length of the longest chain of
undelayed wires reaching it from a source (a node nothing feeds), found by Kahn's algorithm over
those wires, so every wire runs left to right; delayed wires (feedback) are ignored, so a cycle
through a delay does not matter.  Columns are :data:`COLUMN` px apart, rows :data:`ROW` px, nodes in
a column in file order.  Nodes with a position keep it, and an automatic node skips a cell a
positioned node already occupies.  Iterative, linear in nodes and wires (no recursion: a
100,000-node chain lays out).
"""
from __future__ import annotations

from collections import deque
from typing import Any, Mapping

__all__ = ["COLUMN", "ROW", "layout"]

#: pixels between columns and between rows
COLUMN = 260
ROW = 120


def layout(spec: Any, positions: Mapping[str, Any] | None = None) -> dict[str, list[float]]:
    """A position ``[x, y]`` for every node of ``spec`` (a :class:`~flowgraph.spec.GraphSpec`).

    ``positions`` are the known ones (by default the ``ui.nodes.*.pos`` of the spec); they are kept.

    >>> from flowgraph.spec import read_graph
    >>> spec = read_graph("<text>", text='''
    ... flowgraph: 1
    ... nodes:
    ...   a: {type: core.value}
    ...   b: {type: core.expression, params: {expr: "x + 1"}, in: {x: a.value}}
    ...   c: {type: core.expression, params: {expr: "x + y"}, in: {x: a.value, y: b.result}}
    ...   d: {type: core.value}
    ... ui: {nodes: {d: {pos: [900, 500]}}}
    ... ''')
    >>> layout(spec)
    {'a': [0, 0], 'b': [260, 0], 'c': [520, 0], 'd': [900, 500]}
    """
    if positions is None:
        ui_nodes = (spec.ui or {}).get("nodes") or {}
        positions = {nid: entry["pos"] for nid, entry in ui_nodes.items()
                     if isinstance(entry, Mapping) and entry.get("pos") is not None}
    ids = list(spec.nodes)
    index = {nid: i for i, nid in enumerate(ids)}
    consumers: list[list[int]] = [[] for _ in ids]
    indegree = [0] * len(ids)
    for nid, ns in spec.nodes.items():
        j = index[nid]
        for w in {w.node for w in ns.inputs.values() if not w.delay and w.node in index and w.node != nid}:
            consumers[index[w]].append(j)
            indegree[j] += 1
    layer = [0] * len(ids)
    ready = deque(i for i, d in enumerate(indegree) if d == 0)
    while ready:
        i = ready.popleft()
        for j in consumers[i]:
            layer[j] = max(layer[j], layer[i] + 1)
            indegree[j] -= 1
            if indegree[j] == 0:
                ready.append(j)
    taken = {(round(float(p[0]) / COLUMN), round(float(p[1]) / ROW)) for p in positions.values()}
    next_row: dict[int, int] = {}
    out: dict[str, list[float]] = {}
    for i, nid in enumerate(ids):
        if nid in positions:
            p = positions[nid]
            out[nid] = [p[0], p[1]]
            continue
        col = layer[i]
        row = next_row.get(col, 0)
        while (col, row) in taken:
            row += 1
        next_row[col] = row + 1
        out[nid] = [col * COLUMN, row * ROW]
    return out
