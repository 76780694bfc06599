"""Tests of flowgraph.yamlsource's fast road: libyaml's events to plain data, located lazily.

The fast road must never change a value, an outcome or a message: every test here compares it
with the slow road (composition and construction, the way every document was read before), which
``slow_road()`` forces.
"""
from __future__ import annotations

import contextlib
import math
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

import flowgraph
from flowgraph import yamlsource
from flowgraph.errors import GraphValidationError
from flowgraph.spec import read_graph, resolve
from flowgraph.yamlsource import SourceMap, parse_yaml

pytestmark = pytest.mark.skipif(yamlsource._CParser is None, reason="PyYAML without libyaml")

# read once, here: other tests write (and remove) files of their own in graphs/ while these run
GRAPHS = {p.name: p.read_text() for p in sorted((Path(__file__).resolve().parent.parent / "graphs").glob("*.yaml"))
          if not p.name.startswith("_")}


@contextlib.contextmanager
def slow_road() -> Iterator[None]:
    """Every document takes the slow road inside the block (no fixture: hypothesis tests use it)."""
    def refuse(text: str, max_nodes: int) -> object:
        raise yamlsource._SlowRoad
    with pytest.MonkeyPatch.context() as m:
        m.setattr(yamlsource, "_build_fast", refuse)
        yield


def outcome(text: str, **kwargs) -> tuple[str, object]:
    """("data", repr of the value) or ("errors", the error lines): NaN compares equal as text."""
    try:
        data, _ = parse_yaml(text, "g.yaml", **kwargs)
    except GraphValidationError as exc:
        return "errors", str(exc)
    return "data", repr(data)


def both_roads(text: str, **kwargs) -> tuple[tuple, tuple]:
    fast = outcome(text, **kwargs)
    with slow_road():
        slow = outcome(text, **kwargs)
    return fast, slow


def took_fast_road(text: str) -> bool:
    try:
        yamlsource._build_fast(text, yamlsource.MAX_NODES)
    except yamlsource._SlowRoad:
        return False
    return True


def paths(value: object, path: tuple = ()) -> list[tuple]:
    """Every path into a value, the root included."""
    found = [path]
    if isinstance(value, dict):
        for k, v in value.items():
            found += paths(v, path + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            found += paths(v, path + (i,))
    return found


def locations(source: SourceMap, data: object) -> list[tuple]:
    extra = [("nope",), ("nodes", "nope", "deeper"), ("nodes", 0)]
    return [(p, source.value(p), source.key(p), source.inside(p, 1)) for p in paths(data) + extra]


SCALARS = ["~", "null", "Null", "NULL", "nul", "", "true", "True", "TRUE", "tRUE", "false", "yes", "no", "on",
           "0", "-0", "+1", "010", "0o17", "0o8", "0x1F", "0xg", "1_000", "1e3", "1E-3", "+.5e-3", "1.", ".5",
           "-.inf", ".Inf", ".NaN", ".nan", "nan", "inf", "12:30", "2024-01-01", "<<", "a.value", "x * 3",
           "'1'", '"true"', "'<<'", "'x' ", '"a\\tb"', "9" * 50]


@pytest.mark.parametrize("scalar", SCALARS)
def test_a_scalar_reads_the_same_on_both_roads(scalar):
    for text in (f"v: {scalar}\n", f"v: [{scalar}]\n", f"{scalar}\n", f"{scalar}: x\n"):
        fast, slow = both_roads(text)
        assert fast == slow, text


@pytest.mark.parametrize("text", [
    "a: 1\na: 2\n",                              # a duplicate key
    "1: x\n", "true: x\n", "null: x\n", ": x\n",  # keys that are no strings
    "? [a]\n: x\n", "? {a: b}\n: x\n",           # collections as keys
    "a: {<<: {b: 1}, c: 2}\n",                   # a merge key without an anchor
    "a: &x 1\nb: *x\n", "a: &x 1\n", "a: *x\n",  # anchors and aliases
    "a: !!str 1\n", "a: ! 1\n", "a: !foo x\n", "a: !!map {b: 1}\n",
    "a: 1\n---\nb: 2\n", "---\na: 1\n...\n",     # documents
    "a: [1, 2\n", "a: 1\n b: 2\n", "a: b\x01\n",  # syntax
    "n: " + "9" * 5000 + "\n",                   # a number too long to read
    "a: " + "[" * 150 + "]" * 150 + "\n",        # deeper than the fast road goes, not too deep
])
def test_documents_off_the_fast_road_come_out_as_before(text):
    fast, slow = both_roads(text)
    assert fast == slow


@pytest.mark.parametrize("text, fast", [
    ("a: {b: [1, 'x', {c: null}]}\n", True),
    ("e: 'x != 1'\n", False),                # the slow road's Python parser reads text with '!' or '&'
    ("a: &x 1\n", False),
    ("a: !!str 1\n", False),
    ("a: 1\na: 2\n", False),
    ("a: " + "[" * 150 + "]" * 150 + "\n", False),
])
def test_which_documents_take_the_fast_road(text, fast):
    assert took_fast_road(text) is fast


def test_the_value_cap_holds_without_aliases_too():
    text = "l: [" + ", ".join(["1"] * 150) + "]\n"
    fast, slow = both_roads(text, max_nodes=100)
    assert fast == slow and "more than 100 values" in str(fast[1])
    assert both_roads(text, max_nodes=152)[0][0] == "data"   # the root, the list, 150 items


@pytest.mark.parametrize("name", GRAPHS)
def test_example_graphs_read_and_locate_the_same_on_both_roads(name):
    text = GRAPHS[name]
    fast_data, fast_map = parse_yaml(text, "g.yaml")
    with slow_road():
        slow_data, slow_map = parse_yaml(text, "g.yaml")
    assert repr(fast_data) == repr(slow_data)
    assert locations(fast_map, fast_data) == locations(slow_map, slow_data)


NESTED = """\
flowgraph: 1
nodes:
  a:
    type: core.value
    params:
      value: 2.0
      list:
        - first
        - {k: "v w", 'q': 'it''s'}
  b: {type: core.expression, params: {expr: "x * 3 + y"}, in: {x: a.value, y: a.value}}
  é: {type: core.value, params: {value: ü}}
outputs: [a.value, 'b.result']
"""


def test_the_source_map_composes_only_when_a_location_is_asked_for():
    data, source = parse_yaml(NESTED, "g.yaml")
    assert source._root is None                       # nothing but the text so far
    got = locations(source, data)
    assert source._root is not None
    with slow_road():
        slow_data, slow_map = parse_yaml(NESTED, "g.yaml")
    assert slow_map._root is not None and got == locations(slow_map, slow_data)


def test_a_graph_without_errors_never_composes_its_tree():
    g = flowgraph.load(textwrap.dedent("""\
        flowgraph: 1
        nodes:
          a: {type: core.value, params: {value: 2.0}}
          b: {type: core.expression, params: {expr: "x * 3 + y"}, in: {x: a.value, y: a.value}}
        outputs: {r: b.result}
        """))
    try:
        assert g.solve() == 2 and g.get("b.result") == 8.0
        assert g.spec.source is not None and g.spec.source._root is None
    finally:
        g.close()


BAD = """\
flowgraph: 1
nodes:
  a: {type: core.value, params: {value: 2.0}}
  b: {type: core.expression, params: {expr: "x * * 3"}, in: {x: a.value}}
  c: {type: core.nope}
  d: {type: core.expression, params: {expr: "x + 1"}, in: {x: a.nope}, tpye: 1}
"""


@pytest.mark.parametrize("text", [BAD, BAD.replace("tpye: 1", "doc: x")], ids=["schema", "resolve"])
def test_located_messages_are_the_same_on_both_roads(text):
    def messages() -> str:
        with pytest.raises(GraphValidationError) as info:
            resolve(read_graph("g.yaml", text=text), flowgraph.Registry.default())
        return str(info.value)
    fast = messages()
    with slow_road():
        assert messages() == fast
    assert "g.yaml:" in fast


def test_a_file_with_anchors_and_merges_still_works():
    text = textwrap.dedent("""\
        flowgraph: 1
        nodes:
          a: &a {type: core.value, params: {value: 2.0}}
          b: *a
          c: {<<: *a, doc: "a copy != the original"}
        """)
    assert not took_fast_road(text)
    g = flowgraph.load(text)
    try:
        assert g.solve() == 3 and g.get("b.value") == g.get("c.value") == 2.0
    finally:
        g.close()
    with pytest.raises(GraphValidationError) as info:
        flowgraph.load(text.replace("doc:", "dco:"))
    assert str(info.value).startswith("<text>:5:15: "), str(info.value)


@pytest.mark.parametrize("n", [10_000, pytest.param(100_000, marks=pytest.mark.slow)])
def test_an_error_in_a_big_file_is_located(tmp_path, n):
    lines = ["flowgraph: 1", "nodes:", "  src: {type: core.value, params: {value: 2.0}}"]
    lines += [f"  n{i}: {{type: core.expression, params: {{expr: \"x * {i}\"}}, in: {{x: src.value}}}}"
              for i in range(1, n)]
    lines[-1] = lines[-1].replace("in:", "inn:")
    path = tmp_path / "big.yaml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(GraphValidationError) as info:
        read_graph(path)
    (error,) = info.value.errors
    assert (error.location.line, error.field) == (n + 2, f"nodes.n{n - 1}.inn")
    assert error.location.col == lines[-1].index("inn:") + 1


# -- any text: both roads agree ---------------------------------------------------------------------
EXAMPLES = list(GRAPHS.values())
PIECES = list(":{}[],-#&*!|>'\"\\ \n\tabcxyz0123.<~") + ["é", "\x00", "---\n", "<<: ", "? ", "true", "null"]
JUNK = st.lists(st.sampled_from(PIECES), max_size=6).map("".join)


@given(st.sampled_from(EXAMPLES), st.lists(st.tuples(st.integers(0, 10_000), JUNK), min_size=1, max_size=3))
def test_mutated_graphs_give_the_same_data_or_errors_on_both_roads(text, edits):
    for at, junk in edits:
        i = at % (len(text) + 1)
        text = text[:i] + junk + text[i:]
    fast = outcome(text)
    with slow_road():
        slow = outcome(text)
    assert fast == slow


def test_nan_and_numbers_are_equal_values_on_both_roads():
    text = "a: [.nan, 1e3, 0x1F, -0, 1.5]\n"
    fast, _ = parse_yaml(text)
    with slow_road():
        slow, _ = parse_yaml(text)
    assert math.isnan(fast["a"][0]) and fast["a"][1:] == slow["a"][1:]
    assert [type(v) for v in fast["a"]] == [type(v) for v in slow["a"]]
