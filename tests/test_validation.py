"""Loading graph files: every semantic error, with its file, line, column and field."""
from __future__ import annotations

import textwrap

import pytest

import flowgraph
from flowgraph import GraphValidationError


def errors_of(text: str, filename: str = "g.yaml", tmp_path=None) -> list[str]:
    text = textwrap.dedent(text)
    with pytest.raises(GraphValidationError) as info:
        flowgraph.load(flowgraph.read_graph(filename, text))
    return [str(e) for e in info.value.errors]


HEAD = "flowgraph: 1\nnodes:\n"


def at(body: str, token: str, occurrence: int = 1) -> str:
    """'line:col' of the n-th occurrence of token in HEAD + body (1-based, as editors count)."""
    text = HEAD + body
    pos = -1
    for _ in range(occurrence):
        pos = text.index(token, pos + 1)
    line = text.count("\n", 0, pos) + 1
    col = pos - (text.rfind("\n", 0, pos) + 1) + 1
    return f"{line}:{col}"


CASES = [
    ("  a: {type: core.valu}\n", "core.valu",
     "unknown node type 'core.valu' (did you mean 'core.value'?) [nodes.a.type]"),
    ("  a: {type: core.expresion, params: {expr: x}}\n", "core.expresion",
     "unknown node type 'core.expresion' (did you mean 'core.expression'?) [nodes.a.type]"),
    ("  a: {type: nosuch.thing}\n", "nosuch.thing", "unknown node type 'nosuch.thing' [nodes.a.type]"),
    ("  a: {type: core.series, params: {cuont: 1}}\n", "cuont",
     "node 'a' (core.series) has no param or input 'cuont' (expected one of: count, start, step); "
     "did you mean 'count'? [nodes.a.params.cuont]"),
    ("  a: {type: core.value, params: {value: 1}}\n  b: {type: core.series, in: {coutn: a.value}}\n", "coutn",
     "node 'b' (core.series) has no input 'coutn' (expected one of: count, start, step); "
     "did you mean 'count'? [nodes.b.in.coutn]"),
    ("  a: {type: core.series, params: {count: 2.5}}\n", "2.5",
     "node 'a' (core.series): input 'count': expected int, got 2.5 (float) [nodes.a.params.count]"),
    ("  a: {type: core.series, params: {start: abc}}\n", "abc",
     "node 'a' (core.series): input 'start': expected float, got 'abc' (str) [nodes.a.params.start]"),
    ("  a: {type: core.series, params: {start: true}}\n", "true",
     "node 'a' (core.series): input 'start': expected float, got True (bool) [nodes.a.params.start]"),
    ("  a: {type: core.csv_write, params: {path: 3, values: [1]}}\n", "3",
     "node 'a' (core.csv_write): param 'path': expected str, got 3 (int) [nodes.a.params.path]"),
    ("  a: {type: core.expression}\n", "{type",
     "node 'a' (core.expression): missing required param 'expr' [nodes.a.params]"),
    ("  a: {type: core.expression, params: {expr: 'x + y', x: 1}}\n", "{type",
     "node 'a' (core.expression): missing required input 'y' (any); wire it in 'in' "
     "or give a value in 'params' [nodes.a.in.y]"),
    ("  a: {type: core.expression, params: {expr: 'x +* 2'}}\n", "* 2",   # inside the formula
     "node 'a' (core.expression): unexpected '*' (at column 4 of 'x +* 2') [nodes.a.params.expr]"),
    ("  a: {type: core.value, params: {value: 1}}\n  b: {type: core.series, params: {start: 1}, in: {start: a.value}}\n",
     "start",
     "node 'b': input 'start' is both given a value in params and wired in 'in' [nodes.b.params.start]"),
    ("  b: {type: core.series, in: {start: zz.value}}\n", "zz.value",
     "node 'b' input 'start': wire from unknown node 'zz' [nodes.b.in.start]"),
    ("  a: {type: core.value, params: {value: 1}}\n  b: {type: core.series, in: {start: a.valeu}}\n", "a.valeu",
     "node 'b' input 'start': node 'a' (core.value) has no output 'valeu' (it has: value); "
     "did you mean 'value'? [nodes.b.in.start]"),
    ("  a: {type: core.print, params: {value: 1}}\n  b: {type: core.series, in: {start: a.text}}\n", "a.text",
     "node 'b' input 'start' expects float, but a.text gives str [nodes.b.in.start]"),
    ("  a: {type: core.value, params: {value: 1}}\n"
     "  b: {type: core.series, in: {start: {from: a.value, delay: 1, initial: x}}}\n", "x}",
     "node 'b' input 'start': initial value: expected float, got 'x' (str) [nodes.b.in.start.initial]"),
]


@pytest.mark.parametrize("body, token, message", CASES)
def test_semantic_errors_name_file_line_column_and_field(body, token, message):
    assert errors_of(HEAD + body) == [f"g.yaml:{at(body, token)}: {message}"]


def test_a_misspelt_param_is_reported_with_the_missing_input_it_leaves():
    body = "  a: {type: core.value, params: {valeu: 1}}\n"
    assert errors_of(HEAD + body) == [
        f"g.yaml:{at(body, '{type')}: node 'a' (core.value): missing required input 'value' (any); "
        "wire it in 'in' or give a value in 'params' [nodes.a.in.value]",
        f"g.yaml:{at(body, 'valeu')}: node 'a' (core.value) has no param or input 'valeu' "
        "(expected one of: value); did you mean 'value'? [nodes.a.params.valeu]"]


@pytest.mark.parametrize("written, token", [
    ('"sin(x))"', "))"),                       # double-quoted
    ("sin(x))", "))"),                         # plain
    ("'sin(x))'", "))"),                       # single-quoted
])
def test_a_formula_error_points_into_the_formula(written, token):
    body = f"  a: {{type: core.expression, params: {{expr: {written}}}}}\n"
    (err,) = errors_of(HEAD + body)
    line, col = at(body, token).split(":")
    assert err.startswith(f"g.yaml:{line}:{int(col) + 1}: node 'a' (core.expression): unexpected ')'")


def test_a_formula_with_escapes_or_on_several_lines_points_at_its_start():
    body = '  a: {type: core.expression, params: {expr: "\\x41 +"}}\n'
    (err,) = errors_of(HEAD + body)
    quote = '"'
    assert err.startswith(f"g.yaml:{at(body, quote)}: ")
    body = "  a:\n    type: core.expression\n    params:\n      expr: >\n        x +\n"
    (err,) = errors_of(HEAD + body)
    assert err.startswith(f"g.yaml:{at(body, '>')}: ")


def test_a_cycle_without_delay_is_refused_and_named():
    errs = errors_of("""\
        flowgraph: 1
        nodes:
          a: {type: core.expression, params: {expr: "x + 1"}, in: {x: c.result}}
          b: {type: core.expression, params: {expr: "x + 1"}, in: {x: a.result}}
          c: {type: core.expression, params: {expr: "x + 1"}, in: {x: b.result}}
          ok: {type: core.value, params: {value: 1}}
    """)
    assert len(errs) == 1
    cycle = errs[0].split("cycle without a delay: ")[1].split(";")[0]
    first = cycle[0]
    assert errs[0].startswith(f"g.yaml:{ {'a': 3, 'b': 4, 'c': 5}[first]}:6: cycle without a delay: ")
    # every wire of the cycle, in data-flow order, starting anywhere
    assert cycle in ("a.result -> b.result -> c.result -> a", "b.result -> c.result -> a.result -> b",
                     "c.result -> a.result -> b.result -> c")
    assert "delay: 1" in errs[0]


def test_a_self_loop_is_a_cycle_but_a_delayed_one_is_legal():
    errs = errors_of(HEAD + "  a: {type: core.expression, params: {expr: 's + 1'}, in: {s: a.result}}\n")
    assert len(errs) == 1 and "cycle without a delay: a.result -> a" in errs[0]
    g = flowgraph.load(HEAD + "  a: {type: core.expression, params: {expr: 's + 1'}, "
                              "in: {s: {from: a.result, delay: 1, initial: 0}}}\n")
    g.run(ticks=3)
    assert g.get("a.result") == 3


def test_two_separate_cycles_are_both_reported():
    errs = errors_of(HEAD + """\
  a: {type: core.expression, params: {expr: "x"}, in: {x: b.result}}
  b: {type: core.expression, params: {expr: "x"}, in: {x: a.result}}
  c: {type: core.expression, params: {expr: "x"}, in: {x: d.result}}
  d: {type: core.expression, params: {expr: "x"}, in: {x: c.result}}
""")
    assert len(errs) == 2 and all("cycle without a delay" in e for e in errs)


def test_a_cycle_is_named_once_however_many_nodes_read_from_it():
    """Nodes downstream of a cycle are not cycles of their own (the search once named it from each)."""
    errs = errors_of(HEAD + """\
  d1: {type: core.expression, params: {expr: "x"}, in: {x: c.result}}
  d2: {type: core.expression, params: {expr: "x"}, in: {x: d1.result}}
  a: {type: core.expression, params: {expr: "x"}, in: {x: c.result}}
  b: {type: core.expression, params: {expr: "x"}, in: {x: a.result}}
  c: {type: core.expression, params: {expr: "x"}, in: {x: b.result}}
  d3: {type: core.expression, params: {expr: "x"}, in: {x: b.result}}
""")
    assert len(errs) == 1 and "cycle without a delay" in errs[0]
    assert "d1" not in errs[0].split(";")[0] and "d3" not in errs[0].split(";")[0]


def test_duplicate_node_ids_are_errors():
    errs = errors_of(HEAD + "  a: {type: core.value, params: {value: 1}}\n  a: {type: core.value, params: {value: 2}}\n")
    assert errs == ["g.yaml:4:3: duplicate key 'a' (first defined at line 3) [nodes.a]"]


def test_bad_wire_syntax_and_unknown_version_come_from_the_schema():
    errs = errors_of("flowgraph: 2\nnodes:\n  a: {type: core.value}\n  b: {type: core.series, in: {start: a-value}}\n")
    assert "g.yaml:1:12: unsupported format version 2 (this flowgraph reads version 1) [flowgraph]" in errs
    assert any(e.startswith("g.yaml:4:38: bad wire 'a-value': expected 'node.port'") for e in errs)


def test_many_errors_are_reported_at_once_in_file_order():
    errs = errors_of(HEAD + """\
  a: {type: core.valu}
  b: {type: core.series, params: {count: x}}
  c: {type: core.expression, params: {expr: "q +"}}
  d: {type: core.series, in: {start: nowhere.out}}
""")
    assert len(errs) == 4
    lines = [int(e.split(":")[1]) for e in errs]
    assert lines == [3, 4, 5, 6]


def test_errors_in_a_real_file_name_that_file(tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text(HEAD + "  a: {type: core.valu}\n")
    with pytest.raises(GraphValidationError) as info:
        flowgraph.load(str(p))
    assert str(info.value) == f"{p}:3:13: unknown node type 'core.valu' (did you mean 'core.value'?) [nodes.a.type]"


def test_yaml_syntax_error_has_a_location():
    errs = errors_of("flowgraph: 1\nnodes:\n  a: {type: core.value\n  b: 2\n")
    assert len(errs) == 1 and errs[0].startswith("g.yaml:4:") and "could not parse YAML" in errs[0]


def test_empty_file_is_an_error():
    assert errors_of("") == ["g.yaml:1:1: the graph file is empty"]


def test_the_loader_never_executes_code():
    # Python tags are refused by the safe loader; expressions cannot reach Python.
    errs = errors_of(HEAD + "  a: {type: core.value, params: {value: !!python/object/apply:os.system [echo hi]}}\n")
    assert len(errs) == 1 and "is not allowed" in errs[0]
    errs = errors_of(HEAD + "  a: {type: core.expression, params: {expr: \"__import__('os')\"}}\n")
    assert len(errs) == 1 and "core.expression" in errs[0]
    errs = errors_of(HEAD + "  a: {type: core.expression, params: {expr: \"x.__class__\"}}\n")
    assert len(errs) == 1 and "attribute access is not supported" in errs[0]


def test_a_valid_file_gives_its_nodes_in_topological_order():
    spec = flowgraph.read_graph("g.yaml", HEAD + """\
  c: {type: core.expression, params: {expr: "x"}, in: {x: b.result}}
  b: {type: core.expression, params: {expr: "x"}, in: {x: a.value}}
  a: {type: core.value, params: {value: 1}}
  z: {type: core.value, params: {value: 1}}
""")
    from flowgraph.registry import Registry
    from flowgraph.spec import resolve
    order = [rn.id for rn in resolve(spec, Registry.default())]
    assert order == ["a", "b", "c", "z"] or order == ["a", "z", "b", "c"]
    # deterministic: ties broken by the order in the file
    assert order == [rn.id for rn in resolve(spec, Registry.default())]


def test_spec_round_trips_through_plain_data():
    text = HEAD + """\
  a: {type: core.value, params: {value: 2.0}}
  acc: {type: core.expression, params: {expr: "s + v"}, in: {v: a.value, s: {from: acc.result, delay: 1, initial: 0}}}
outputs: {total: acc.result}
run: {ticks: 3, rate: null}
"""
    spec = flowgraph.read_graph("g.yaml", text)
    data = spec.to_dict()
    again = flowgraph.load(data)
    again.run(ticks=3)
    assert again.outputs == {"total": 6.0}
    assert data["nodes"]["acc"]["in"]["s"] == {"from": "acc.result", "delay": 1, "initial": 0}
