"""flowgraph: a reactive dataflow engine for graph files of typed nodes.

>>> import flowgraph
>>> g = flowgraph.load('''
... flowgraph: 1
... nodes:
...   a: {type: core.value, params: {value: 2.0}}
...   b: {type: core.expression, params: {expr: "x * 3"}, in: {x: a.value}}
... ''')
>>> g.solve()
2
>>> g.get("b.result")
6.0
"""
from __future__ import annotations

__version__ = "0.1.0"

from .context import capture_warnings
from .errors import (ExpressionError, FlowgraphError, GraphError, GraphValidationError, Location,
                     NodeError, RegistryError)
from .graph import Graph, load
from .loop import LoopStats, run_loop
from .node import REQUIRED, Input, Node, NodeType, Output, Param, node, warn
from .registry import Registry
from .scheduler import MISSING
from .spec import GraphSpec, NodeSpec, Wire, read_graph

__all__ = [
    "__version__", "load", "Graph", "Registry", "GraphSpec", "NodeSpec", "Wire", "read_graph",
    "node", "Node", "NodeType", "Input", "Output", "Param", "REQUIRED", "warn", "capture_warnings", "MISSING",
    "run_loop", "LoopStats",
    "FlowgraphError", "GraphError", "GraphValidationError", "ExpressionError", "NodeError",
    "RegistryError", "Location",
]
