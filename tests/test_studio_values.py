"""flowgraph studio's pure parts: the ``ui:`` section of graph files, the layout, value summaries,
slider ranges and preview geometry (with the Structure's own ``flowgraph_preview()``)."""
from __future__ import annotations

import time

import numpy as np
import pytest

import flowgraph
from flowgraph.cli import main
from flowgraph.spec import read_graph
from flowgraph.studio.layout import COLUMN, ROW, layout
from flowgraph.studio.values import MAX_ITEMS, MAX_TEXT, preview_geometry, slider_for, summarize

UI_GRAPH = """\
flowgraph: 1
nodes:
  a: {type: core.value, params: {value: 2.0}}
  b: {type: core.expression, params: {expr: "x + 1"}, in: {x: a.value}}
ui:
  nodes:
    a: {pos: [120, 80]}
    b: {pos: [0, 0], preview: true}
  sliders:
    a.value: {min: 0.0, max: 0.03, step: 0.001}
  panels:
    - {port: b.result, pos: [600, 40]}
  groups:
    - {name: sensing, nodes: [a, b], color: "#335"}
"""


# --------------------------------------------------------------------------- #
# The ui: section
# --------------------------------------------------------------------------- #

def test_the_ui_section_is_kept_as_plain_data_and_otherwise_ignored():
    spec = read_graph("<text>", text=UI_GRAPH)
    assert spec.ui["nodes"]["b"] == {"pos": [0, 0], "preview": True}
    assert spec.ui["groups"] == [{"name": "sensing", "nodes": ["a", "b"], "color": "#335"}]
    assert spec.to_dict()["ui"] == spec.ui
    g = flowgraph.load(UI_GRAPH)
    g.solve()
    assert g.get("b.result") == 3.0
    g.close()
    assert read_graph("<text>", text=UI_GRAPH.split("ui:")[0]).ui == {}


@pytest.mark.parametrize("ui, message", [
    ("ui:\n  nodes:\n    a: {pos: [1]}\n", "g.yaml:7:14: bad position [1]: expected [x, y], two numbers [ui.nodes.a.pos]"),
    ("ui:\n  nodes:\n    a: {pos: [1, 2], previw: true}\n",
     "g.yaml:7:22: unknown field 'previw' in the ui entry of node 'a' (expected one of: pos, preview); "
     "did you mean 'preview'? [ui.nodes.a.previw]"),
    ("ui:\n  sliders:\n    a.value: {min: 0, step: -1}\n",
     "g.yaml:7:29: 'step' must be a number > 0, got -1 [ui.sliders.a.value.step]"),
    ("ui:\n  panels: [{pos: [1, 2]}]\n", "g.yaml:6:12: missing required field 'port' in a panel [ui.panels[0].port]"),
    ("ui:\n  groups:\n    - {name: g, nodes: [a], color: blue}\n",
     "g.yaml:7:36: bad colour 'blue': expected '#rgb' or '#rrggbb' [ui.groups[0].color]"),
    ("ui: [a]\n", "g.yaml:5:5: the 'ui' section must be a mapping, got [a] [ui]"),
])
def test_bad_ui_shapes_are_located_errors_of_validate(tmp_path, capsys, ui, message):
    path = tmp_path / "g.yaml"
    path.write_text("flowgraph: 1\nnodes:\n  a: {type: core.value}\n  b: {type: core.value}\n" + ui)
    assert main(["validate", str(path)]) == 1
    assert capsys.readouterr().err == f"{tmp_path}/{message}\n"


def test_the_schema_documents_the_ui_section(capsys):
    assert main(["schema"]) == 0
    out = capsys.readouterr().out
    assert '"ui"' in out and '"position"' in out


# --------------------------------------------------------------------------- #
# Layout
# --------------------------------------------------------------------------- #

def _spec(text: str):
    return read_graph("<text>", text="flowgraph: 1\n" + text)


def test_layout_layers_by_longest_path_and_keeps_given_positions():
    spec = _spec("""\
nodes:
  a: {type: core.value}
  b: {type: core.expression, params: {expr: "x"}, in: {x: a.value}}
  c: {type: core.expression, params: {expr: "x + y"}, in: {x: a.value, y: b.result}}
  d: {type: core.value}
  e: {type: core.expression, params: {expr: "s + x"}, in: {x: c.result, s: {from: e.result, delay: 1}}}
ui: {nodes: {d: {pos: [5, 7]}}}
""")
    pos = layout(spec)
    assert pos["b"] == [COLUMN, 0] and pos["c"] == [2 * COLUMN, 0] and pos["e"] == [3 * COLUMN, 0]
    assert pos["d"] == [5, 7]
    assert pos["a"] == [0, ROW]            # (0, 0) is taken by d


def test_layout_of_a_long_chain_is_fast_and_without_recursion():
    n = 5_000
    spec = _spec("nodes:\n  n0: {type: core.value}\n" + "".join(
        f"  n{i}: {{type: core.expression, params: {{expr: \"x\"}}, in: {{x: n{i - 1}.result}}}}\n"
        for i in range(1, n)))
    t = time.perf_counter()
    pos = layout(spec)
    assert time.perf_counter() - t < 1.0
    assert pos[f"n{n - 1}"] == [(n - 1) * COLUMN, 0]


# --------------------------------------------------------------------------- #
# Summaries and sliders
# --------------------------------------------------------------------------- #

def test_summaries_of_numbers_text_and_containers():
    assert summarize(0.012345678) == {"text": "0.01235", "number": 0.012345678, "shape": None}
    assert summarize(2.0)["text"] == "2.0" and summarize(7)["text"] == "7"
    assert summarize(float("nan")) == {"text": "nan", "number": None, "shape": None}
    assert summarize(np.float32(1.5))["number"] == 1.5
    assert summarize(False) == {"text": "false", "number": 0.0, "shape": None}
    long = summarize("x" * 500)["text"]
    assert len(long) == MAX_TEXT and long.endswith("\u2026")
    lst = summarize(list(range(100)))
    assert lst["text"] == "list (100) [0, 1, 2, 3, 4, 5, 6, 7, ...]" and lst["shape"] == [100]
    assert summarize({"a": 1, "b": [1]})["text"] == "{a: 1, b: list}"
    assert summarize(None)["text"] == "null"


def test_huge_arrays_are_summarised_without_being_converted():
    class Huge(np.ndarray):
        def tolist(self):                      # converting the whole array is not allowed
            raise AssertionError("tolist called")
    arr = np.arange(10_000_000, dtype=float).view(Huge)
    t = time.perf_counter()
    s = summarize(arr)
    assert time.perf_counter() - t < 0.01
    assert s["shape"] == [10_000_000] and s["number"] is None
    assert s["text"] == "array (10000000,) float64 [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, ...]"
    assert s["text"].count(",") == MAX_ITEMS + 1
    assert summarize(np.array(3.5))["number"] == 3.5
    assert summarize(np.array([True, False]))["text"] == "array (2,) bool [true, false]"


def test_slider_ranges():
    assert slider_for(0.01) == {"min": 0.0, "max": 0.02, "step": 0.0002}
    assert slider_for(0) == {"min": 0.0, "max": 1.0, "step": 0.01}
    assert slider_for(-2.0) == {"min": -4.0, "max": 0.0, "step": 0.04}
    assert slider_for(5, {"min": 0, "max": 10, "step": 1}) == {"min": 0.0, "max": 10.0, "step": 1.0}
    assert slider_for(True) is None and slider_for("a") is None and slider_for(float("inf")) is None


# --------------------------------------------------------------------------- #
# Preview geometry
# --------------------------------------------------------------------------- #

def test_point_arrays_and_objects_with_their_own_preview():
    g = preview_geometry(np.array([[0.0, 0.0, 0.0], [1.0, np.nan, 0.0]]))
    assert g["points"] == [[0.0, 0.0, 0.0], [1.0, None, 0.0]]
    assert set(g) == {"points", "segments", "fixed", "plates", "rays", "loads", "meshes", "value_name", "units"}
    assert preview_geometry(np.zeros(3))["points"] == [[0.0, 0.0, 0.0]]
    assert preview_geometry(np.zeros((4, 2))) is None and preview_geometry("x") is None

    class Thing:
        def flowgraph_preview(self):
            return {"points": [[0, 0, 0]], "rays": [{"from": [0, 0, 0], "to": [0, 0, 1]}]}
    g = preview_geometry(Thing())
    assert g["rays"] == [{"from": [0, 0, 0], "to": [0, 0, 1]}] and g["segments"] == [] and g["units"] == ""


def test_structure_preview_has_kinds_fixed_nodes_plates_and_strains():
    from flowgraph_nodes.structure.model import Structure

    s = Structure(positions=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
                  members=[[0, 1], [1, 2], [2, 0], [0, 3]], kinds=["cable", "cable", "cable", "strut"],
                  rest_lengths=[0.5, np.sqrt(2), 1.0, 1.0], fixed=[True, True, False, False],
                  plates=[("base", (0, 1, 2))])
    g = preview_geometry(s)
    assert g["points"] == s.positions.tolist()
    assert [(seg["a"], seg["b"], seg["kind"]) for seg in g["segments"]] == [
        (0, 1, "cable"), (1, 2, "cable"), (2, 0, "cable"), (0, 3, "strut")]
    assert [seg["value"] for seg in g["segments"]] == pytest.approx([1.0, 0.0, 0.0, 0.0])
    assert g["fixed"] == [0, 1] and g["plates"] == [[0, 1, 2]] and g["value_name"] == "strain"
    unknown = Structure(positions=[[0, 0, 0], [1, 0, 0]], members=[[0, 1]])
    assert unknown.flowgraph_preview()["segments"] == [{"a": 0, "b": 1, "kind": "cable", "value": None}]


def test_structure_preview_of_the_paper_spine_is_small_and_fast():
    g = flowgraph.load("flowgraph: 1\nnodes:\n  spine: {type: tensegrity.spine, params: {n: 3, m: 12}}\n")
    g.solve()
    s = g.get("spine.structure")
    g.close()
    t = time.perf_counter()
    geometry = s.flowgraph_preview()
    assert time.perf_counter() - t < 0.01
    assert len(geometry["points"]) == s.node_count and len(geometry["segments"]) == s.member_count
    assert {seg["kind"] for seg in geometry["segments"]} == {"cable", "strut"}
