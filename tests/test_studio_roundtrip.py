"""flowgraph.studio.roundtrip: edits of a graph file's text change only what they edit."""
from __future__ import annotations

import difflib
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from flowgraph.spec import read_graph
from flowgraph.studio import roundtrip as rt
from flowgraph.yamlsource import parse_yaml

GRAPHS = sorted((Path(__file__).resolve().parent.parent / "graphs").glob("*.yaml"))
# live_track as the edits below expect it: its own ui: section (and the comment above it) left out, so
# that these diffs do not depend on how the example is laid out in the studio
LIVE_TRACK = next(p for p in GRAPHS if p.name == "live_track.yaml").read_text()
LIVE_TRACK = LIVE_TRACK[:LIVE_TRACK.index("\nrun: ")] + LIVE_TRACK[LIVE_TRACK.index("\nrun: "):].split("\n# flowgraph studio", 1)[0]
LIVE_TRACK = LIVE_TRACK if LIVE_TRACK.endswith("\n") else LIVE_TRACK + "\n"
HELLO = next(p for p in GRAPHS if p.name == "hello.yaml").read_text()


def diff(before: str, after: str) -> list[str]:
    """The changed lines, '-old' / '+new', in order."""
    return [line[0] + line[2:] for line in difflib.ndiff(before.splitlines(), after.splitlines()) if line[:1] in "+-"]


def comments(text: str) -> list[str]:
    return [line.split("#", 1)[1] for line in text.splitlines() if line.lstrip().startswith("#")]


def keys_in_order(text: str) -> list[str]:
    return list(rt.load(text)["nodes"])


# --------------------------------------------------------------------------- #
# Each edit touches only its lines
# --------------------------------------------------------------------------- #

def test_set_scalar_changes_one_token_on_one_line():
    after = rt.set_scalar(LIVE_TRACK, "pretension", "value", 0.02)
    assert diff(LIVE_TRACK, after) == ["-    params: {value: 0.01}", "+    params: {value: 0.02}"]
    after = rt.set_scalar(LIVE_TRACK, "bend", "gain", 0.75)      # in a block mapping
    assert diff(LIVE_TRACK, after) == ["-      gain: 0.5", "+      gain: 0.75"]
    after = rt.set_scalar(HELLO, "a", "value", 3)                 # an aligned flow entry keeps its spaces
    assert diff(HELLO, after) == ["-  a:     {type: core.value, params: {value: 2.0}}",
                                  "+  a:     {type: core.value, params: {value: 3.0}}"]


def test_set_scalar_keeps_the_quoting_of_the_string_it_replaces():
    after = rt.set_scalar(LIVE_TRACK, "latency_ms", "expr", "lat * 1e3")
    assert diff(LIVE_TRACK, after) == [
        '-  latency_ms: {type: core.expression, params: {expr: "lat * 1000"}, in: {lat: out.latency}}',
        '+  latency_ms: {type: core.expression, params: {expr: "lat * 1e3"}, in: {lat: out.latency}}']
    after = rt.set_scalar(LIVE_TRACK, "status", "label", "link status")
    assert diff(LIVE_TRACK, after) == ["-  status: {type: core.print, params: {label: link}, in: {value: status_every.result}}",
                                       "+  status: {type: core.print, params: {label: link status}, in: {value: status_every.result}}"]
    after = rt.set_scalar(LIVE_TRACK, "status", "label", "a, b: c")   # would not read back plain: quoted
    assert '{label: "a, b: c"}' in after


def test_a_new_param_joins_the_nodes_flow_mapping_or_gets_one():
    after = rt.set_param(LIVE_TRACK, "sense", "period_ms", 10)
    assert diff(LIVE_TRACK, after) == ["-    params: {device: mock, period_ms: 20, stale_after: 0.1}",
                                       "+    params: {device: mock, period_ms: 10, stale_after: 0.1}"]
    after = rt.set_param(LIVE_TRACK, "sense", "connect_timeout", 5.0)
    assert diff(LIVE_TRACK, after) == ["-    params: {device: mock, period_ms: 20, stale_after: 0.1}",
                                       "+    params: {device: mock, period_ms: 20, stale_after: 0.1, connect_timeout: 5.0}"]
    after = rt.set_param(LIVE_TRACK, "clock", "label", "t")
    assert diff(LIVE_TRACK, after) == ["-  clock: {type: core.timer}", "+  clock: {type: core.timer, params: {label: t}}"]
    after = rt.set_param(LIVE_TRACK, "bend", "limit", 2)           # a block mapping gets a line
    assert diff(LIVE_TRACK, after) == ["+      limit: 2"]
    assert after.splitlines().index("      limit: 2") == after.splitlines().index("      max_bend: 0.5") + 1
    after = rt.set_param(LIVE_TRACK, "robot", "travel", [-0.04, 0.04])
    assert diff(LIVE_TRACK, after) == ["-    params: {travel: [-0.05, 0.05]}", "+    params: {travel: [-0.04, 0.04]}"]


def test_set_scalar_refuses_a_wired_input_and_an_unknown_node():
    with pytest.raises(rt.RoundTripError, match="input 'd' is wired from 'sense.distance'"):
        rt.set_scalar(LIVE_TRACK, "bend", "d", 0.3)
    with pytest.raises(rt.RoundTripError, match="no node 'nope'"):
        rt.set_scalar(LIVE_TRACK, "nope", "value", 1)
    with pytest.raises(rt.RoundTripError, match="set_scalar takes"):
        rt.set_scalar(LIVE_TRACK, "pretension", "value", [1, 2])


def test_add_node_appends_one_line_after_the_last_node():
    after = rt.add_node(LIVE_TRACK, "gain2", "core.value", {"value": 1.5})
    assert diff(LIVE_TRACK, after) == ["+  gain2: {type: core.value, params: {value: 1.5}}"]
    lines = after.splitlines()
    assert lines.index("  gain2: {type: core.value, params: {value: 1.5}}") == lines.index("    in: {values: out.event_row}") + 1
    with pytest.raises(rt.RoundTripError, match="there is a node 'sense' already"):
        rt.add_node(LIVE_TRACK, "sense", "core.value")
    with pytest.raises(rt.RoundTripError, match="bad node id"):
        rt.add_node(LIVE_TRACK, "a-b", "core.value")


def test_add_node_with_a_position_creates_the_ui_section_at_the_end():
    after = rt.add_node(HELLO, "c", "core.value", {"value": 1}, pos=[100.0, 50.0])
    assert diff(HELLO, after) == ["+  c: {type: core.value, params: {value: 1}}", "+ui:", "+  nodes:", "+    c: {pos: [100, 50]}"]
    assert read_graph("<text>", text=after).ui == {"nodes": {"c": {"pos": [100, 50]}}}


def test_remove_node_takes_its_wires_outputs_and_ui_entries():
    text = rt.set_ui_pos(LIVE_TRACK, "out", [1, 2])
    text = rt.pin(text, "out.state", [3, 4])
    text = rt.set_slider(text, "out.watchdog_ms", 0, 2000, 10)
    after = rt.remove_node(text, "out")
    assert sorted(diff(text, after)) == sorted([
        "-  out:", "-    type: serial.out", "-    params: {device: mock, watchdog_ms: 1000}", "-    in: {steps: winder.steps}",
        '-  latency_ms: {type: core.expression, params: {expr: "lat * 1000"}, in: {lat: out.latency}}',
        '+  latency_ms: {type: core.expression, params: {expr: "lat * 1000"}}',
        "-    in: {rate: out.rate, latency: latency_ms.result, errors: out.errors, distance: sense.distance}",
        "+    in: {latency: latency_ms.result, distance: sense.distance}",
        "-    in: {t: clock.elapsed, p: sense.positions, b: bend.result, pre: pretension.value, d: sense.distance,",
        "-         lat: out.latency}",
        "+    in: {t: clock.elapsed, p: sense.positions, b: bend.result, pre: pretension.value, d: sense.distance}",
        "-    in: {values: out.event_row}",
        "-outputs: {distance: sense.distance, bend: bend.result, steps: winder.steps, dL: ik.dL, reachable: ik.reachable, "
        "state: out.state, errors: out.errors, rows: log.rows}",
        "+outputs: {distance: sense.distance, bend: bend.result, steps: winder.steps, dL: ik.dL, reachable: ik.reachable, "
        "rows: log.rows}",
        "-ui:", "-  nodes:", "-    out: {pos: [1, 2]}", "-  panels:", "-    - {port: out.state, pos: [3, 4]}",
        "-  sliders:", "-    out.watchdog_ms: {min: 0, max: 2000, step: 10}"])
    assert comments(after) == comments(LIVE_TRACK)


def test_remove_node_takes_it_out_of_groups():
    text = HELLO + "ui:\n  groups:\n    - {name: g, nodes: [a, b], color: '#335'}\n    - {name: h, nodes: [b]}\n"
    after = rt.remove_node(text, "b")
    assert rt.load(after)["ui"]["groups"] == [{"name": "g", "nodes": ["a"], "color": "#335"}, {"name": "h", "nodes": []}]
    assert "color: '#335'" in after


def test_connect_writes_the_wire_and_drops_the_constant_and_disconnect_removes_it():
    after = rt.connect(LIVE_TRACK, "zero.value", "row.sp")
    assert diff(LIVE_TRACK, after) == [
        '-    params: {expr: "[t, p[0], p[1], p[2], b, pre, sp, d, lat]", sp: 0.32}',
        '+    params: {expr: "[t, p[0], p[1], p[2], b, pre, sp, d, lat]"}',
        "-         lat: out.latency}", "+         lat: out.latency, sp: zero.value}"]
    back = rt.disconnect(after, "row.sp")
    assert diff(after, back) == ["-         lat: out.latency, sp: zero.value}", "+         lat: out.latency}"]
    after = rt.connect(LIVE_TRACK, "zero.value", "clock.x")         # a node without `in`
    assert diff(LIVE_TRACK, after) == ["-  clock: {type: core.timer}", "+  clock: {type: core.timer, in: {x: zero.value}}"]
    after = rt.disconnect(LIVE_TRACK, "winder.dL")                  # the only wire: `in` goes
    assert diff(LIVE_TRACK, after) == ["-    in: {dL: ik.dL}"]
    with pytest.raises(rt.RoundTripError, match="not wired"):
        rt.disconnect(LIVE_TRACK, "winder.x")
    with pytest.raises(rt.RoundTripError, match="bad wire target"):
        rt.connect(LIVE_TRACK, "zero.value", "winder")


def test_ui_edits_touch_only_the_ui_section():
    text = rt.set_ui_pos(LIVE_TRACK, "sense", [12.0, 34.56])
    assert diff(LIVE_TRACK, text) == ["+ui:", "+  nodes:", "+    sense: {pos: [12, 34.6]}"]
    moved = rt.set_ui_pos(text, "sense", [40, 50])
    assert diff(text, moved) == ["-    sense: {pos: [12, 34.6]}", "+    sense: {pos: [40, 50]}"]
    on = rt.set_preview(moved, "sense", True)
    assert diff(moved, on) == ["-    sense: {pos: [40, 50]}", "+    sense: {pos: [40, 50], preview: true}"]
    assert rt.set_preview(on, "sense", False) == moved
    pinned = rt.pin(on, "ik.dL", [600, 40])
    assert diff(on, pinned) == ["+  panels:", "+    - {port: ik.dL, pos: [600, 40]}"]
    two = rt.pin(pinned, "bend.result", [600, 140])
    assert diff(pinned, two) == ["+    - {port: bend.result, pos: [600, 140]}"]
    again = rt.pin(two, "ik.dL", [10, 10])                          # pinned already: moved
    assert diff(two, again) == ["-    - {port: ik.dL, pos: [600, 40]}", "+    - {port: ik.dL, pos: [10, 10]}"]
    assert rt.unpin(rt.unpin(two, "ik.dL"), "bend.result") == on
    with pytest.raises(rt.RoundTripError, match="not pinned"):
        rt.unpin(on, "ik.dL")


def test_edits_keep_comments_key_order_and_flow_style_of_live_track():
    text = LIVE_TRACK
    text = rt.set_scalar(text, "pretension", "value", 0.02)
    text = rt.add_node(text, "extra", "core.value", {"value": 1.0}, pos=[0, 0])
    text = rt.connect(text, "extra.value", "row.sp")
    text = rt.set_preview(text, "spine", True)
    text = rt.pin(text, "ik.dL", [1, 2])
    text = rt.remove_node(text, "extra")
    assert comments(text) == comments(LIVE_TRACK)
    assert keys_in_order(text) == keys_in_order(LIVE_TRACK)
    old, new = LIVE_TRACK.splitlines(), text.splitlines()
    changed = [line for line in diff(LIVE_TRACK, text) if not line.startswith("+") or not line[1:].startswith(("ui:", "  ", "    "))]
    assert "-    params: {value: 0.01}" in changed
    flow = [line for line in old if "{" in line]
    assert sum(line in new for line in flow) >= len(flow) - 3     # pretension, row (params and in) only
    spec = read_graph("<text>", text=text)
    assert spec.nodes["pretension"].params["value"] == 0.02 and "sp" not in spec.nodes["row"].inputs
    assert spec.ui == {"nodes": {"spine": {"preview": True}}, "panels": [{"port": "ik.dL", "pos": [1, 2]}]}


# --------------------------------------------------------------------------- #
# Unedited text round-trips byte for byte; every file can be edited
# --------------------------------------------------------------------------- #

@pytest.mark.parametrize("path", GRAPHS, ids=lambda p: p.name)
def test_every_example_round_trips_byte_for_byte(path):
    text = path.read_text()
    data, _ = parse_yaml(text, str(path))
    assert rt.load(text) == data                                    # ruamel reads what flowgraph reads
    nid, entry = next((n, e) for n, e in data["nodes"].items() if e.get("params"))
    key, value = next(iter(entry["params"].items()))
    assert rt.set_param(text, nid, key, value) == text              # writing the same value changes nothing
    assert rt.set_preview(text, nid, False) == text


@pytest.mark.slow
@pytest.mark.parametrize("path", GRAPHS, ids=lambda p: p.name)
def test_every_param_of_every_example_round_trips_byte_for_byte(path):
    text = path.read_text()
    data, _ = parse_yaml(text, str(path))
    for nid, entry in data["nodes"].items():
        for key, value in (entry.get("params") or {}).items():
            assert rt.set_param(text, nid, key, value) == text


@pytest.mark.slow
@pytest.mark.parametrize("path", GRAPHS, ids=lambda p: p.name)
def test_every_scalar_of_every_example_edits_on_one_line_and_back(path):
    text = path.read_text()
    data, _ = parse_yaml(text, str(path))
    for nid, entry in data["nodes"].items():
        for key, value in (entry.get("params") or {}).items():
            if isinstance(value, bool):
                new = not value
            elif isinstance(value, (int, float)):
                new = value + 1
            elif isinstance(value, str):
                new = value + " x"
            else:
                continue
            after = rt.set_scalar(text, nid, key, new)
            lines = diff(text, after)
            assert len(lines) == 2 and lines[0][0] == "-" and lines[1][0] == "+", (nid, key, lines)
            assert read_graph(str(path), text=after).nodes[nid].params[key] == new
            back = rt.set_scalar(after, nid, key, value)
            assert rt.load(back) == rt.load(text)
            assert len(diff(text, back)) in (0, 2)                  # 1e-5 may come back as 1e-05


@pytest.mark.slow
@pytest.mark.parametrize("path", GRAPHS, ids=lambda p: p.name)
def test_every_node_of_every_example_can_be_removed_moved_and_previewed(path):
    text = path.read_text()
    for nid in rt.load(text)["nodes"]:
        after = rt.remove_node(text, nid)
        assert nid not in rt.load(after)["nodes"]
        assert comments(after) == comments(text) or nid in " ".join(comments(text))
        moved = rt.set_preview(rt.set_ui_pos(text, nid, [1, 2]), nid, True)
        ui = read_graph(str(path), text=text).ui          # the example's own ui: section, if any
        expected = {**ui, "nodes": {**ui.get("nodes", {}), nid: {**ui.get("nodes", {}).get(nid, {}),
                                                                  "pos": [1, 2], "preview": True}}}
        assert read_graph(str(path), text=moved).ui == expected


# --------------------------------------------------------------------------- #
# Properties
# --------------------------------------------------------------------------- #

scalars = st.one_of(
    st.floats(allow_nan=False, allow_infinity=True, width=64),
    st.integers(min_value=-(10 ** 30), max_value=10 ** 30),
    st.booleans())


#: a flow mapping (aligned), a block mapping, a node without params, comments around
SAMPLE = """\
# a sample for the property tests
flowgraph: 1
nodes:
  a:     {type: core.value, params: {value: 2.0}}   # aligned
  b:
    type: core.expression
    params:
      expr: "x + k"   # k is a constant
      k: 1
    in: {x: a.value}
  t: {type: core.timer}
"""


@given(value=scalars, which=st.sampled_from([("a", "value"), ("b", "k"), ("b", "fresh"), ("t", "fresh")]))
def test_set_scalar_changes_exactly_one_line_and_reads_back(value, which):
    nid, port = which
    after = rt.set_scalar(SAMPLE, nid, port, value)
    old, new = SAMPLE.splitlines(), after.splitlines()
    if nid == "b" and port == "fresh":             # a new key of a block mapping: one new line
        assert diff(SAMPLE, after) == [f"+      fresh: {rt.render(value)}"]
        old, new = old, [line for line in new if "fresh" not in line]
    assert len(old) == len(new)
    changed = [i for i, (a, b) in enumerate(zip(old, new)) if a != b]
    assert len(changed) <= 1
    assert [line for line in new if "#" in line] == [line for line in old if "#" in line] or changed == [3]
    got = read_graph("<text>", text=after).nodes[nid].params[port]
    assert got == value and type(got) is type(value) or (
        isinstance(value, int) and not isinstance(value, bool) and isinstance(got, float) and got == value)
    if isinstance(value, float) and math.isinf(value):
        assert got == value
    assert rt.load(after)["nodes"][nid]["params"][port] == got


@given(text=st.text(alphabet=st.characters(blacklist_categories=("Cs", "Cc")), max_size=30))
def test_any_text_value_reads_back(text):
    after = rt.set_scalar(SAMPLE, "b", "expr", text)
    assert read_graph("<text>", text=after).nodes["b"].params["expr"] == text
    assert len(diff(SAMPLE, after)) in (0, 2)
