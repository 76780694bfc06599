"""The Python API: load from anything, set/get/solve/run, outputs, reports."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import flowgraph
from flowgraph.graph import to_jsonable

HELLO = Path(__file__).resolve().parent.parent / "graphs" / "hello.yaml"
TEXT = """\
flowgraph: 1
nodes:
  a: {type: core.value, params: {value: 2.0}}
  b: {type: core.expression, params: {expr: "x * 3"}, in: {x: a.value}}
"""


@pytest.mark.parametrize("source", [str(HELLO), HELLO, HELLO.read_text(), flowgraph.read_graph(HELLO)],
                         ids=["str path", "Path", "yaml text", "spec"])
def test_load_from_path_text_or_spec(source):
    g = flowgraph.load(source)
    g.solve()
    assert g.outputs == {"result": 5.0, "total": 5.0}


def test_load_from_a_dict():
    g = flowgraph.load({"flowgraph": 1, "nodes": {"a": {"type": "core.value", "params": {"value": 4}}}})
    g.solve()
    assert g.get("a.value") == 4


def test_load_from_a_dict_validates_too():
    with pytest.raises(flowgraph.GraphValidationError, match="<dict>: missing required field 'type'"):
        flowgraph.load({"flowgraph": 1, "nodes": {"a": {"params": {}}}})


def test_load_missing_file():
    with pytest.raises(FileNotFoundError):
        flowgraph.load("no/such/file.yaml")


def test_load_refuses_other_objects():
    with pytest.raises(TypeError, match="cannot load a graph from int"):
        flowgraph.load(3)


def test_get_before_solving_explains():
    g = flowgraph.load(TEXT)
    with pytest.raises(flowgraph.NodeError, match=r"b.result: has no value \(pending: the graph has not been solved yet\)"):
        g.get("b.result")
    with pytest.raises(flowgraph.NodeError, match=r"b.nope: no output 'nope' \(has: result\)"):
        g.get("b.nope")


def test_default_outputs_are_the_outputs_of_nodes_nobody_reads():
    g = flowgraph.load(TEXT)
    g.solve()
    assert g.outputs == {"b.result": 6.0}


def test_outputs_are_none_for_failed_nodes_and_report_says_why():
    g = flowgraph.load(TEXT.replace("x * 3", "x / 0"))
    g.solve()
    assert g.outputs == {"b.result": None}
    rep = g.report()
    assert rep["nodes"]["b"]["state"] == "error"
    json.dumps(rep)


def test_run_returns_loop_stats():
    g = flowgraph.load(HELLO)
    stats = g.run(ticks=4, dt=0.1)
    assert stats.ticks == 4 and g.scheduler.ticks == 4
    assert g.get("acc.result") == 20.0


def test_to_jsonable():
    class WithJson:
        def to_json(self):
            return {"k": np.float64(1.5)}

    assert to_jsonable(np.arange(3.0)) == [0.0, 1.0, 2.0]
    assert to_jsonable(np.array([1, 2])) == [1, 2]
    assert to_jsonable(float("nan")) == "nan" and to_jsonable(float("inf")) == "inf"
    assert to_jsonable(np.int64(3)) == 3 and type(to_jsonable(np.int64(3))) is int
    assert to_jsonable({"a": (1, 2)}) == {"a": [1, 2]}
    assert to_jsonable(WithJson()) == {"k": 1.5}
    assert to_jsonable(object()).startswith("<object object")


def test_repr():
    assert repr(flowgraph.load(HELLO)) == "<Graph 'hello': 3 nodes>"


def test_a_node_feeding_back_into_itself_is_still_a_default_output():
    g = flowgraph.load("flowgraph: 1\nnodes:\n  acc: {type: core.expression, params: {expr: 's + 1'}, "
                       "in: {s: {from: acc.result, delay: 1, initial: 0}}}\n")
    g.run(ticks=3)
    assert g.outputs == {"acc.result": 3}
