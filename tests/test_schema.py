"""Tests of the graph file schema and of flowgraph.schema's checker.

``jsonschema`` is the ground truth for validity; the checker must agree with it
and, on top, give located, human messages.
"""
from __future__ import annotations

import copy
import json
import random
import textwrap
from importlib import resources
from typing import Any

import jsonschema
import pytest

from flowgraph.errors import GraphError, Location
from flowgraph.schema import GRAPH_SCHEMA, schema_errors
from flowgraph.yamlsource import SourceMap, parse_yaml

VALIDATOR = jsonschema.Draft202012Validator(GRAPH_SCHEMA)


def check(text: str) -> tuple[object, list[GraphError]]:
    data, source = parse_yaml(textwrap.dedent(text), "g.yaml")
    return data, schema_errors(data, source)


def only_error(text: str) -> GraphError:
    _, errors = check(text)
    assert len(errors) == 1, errors
    return errors[0]


# --------------------------------------------------------------------------- #
# The schema file itself
# --------------------------------------------------------------------------- #


def test_schema_is_valid_draft_2020_12():
    jsonschema.Draft202012Validator.check_schema(GRAPH_SCHEMA)
    assert GRAPH_SCHEMA["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert GRAPH_SCHEMA["$id"] == "https://flowgraph.dev/schema/graph-1.json"
    assert GRAPH_SCHEMA["title"]


def test_schema_is_the_shipped_file():
    text = resources.files("flowgraph").joinpath("graph.schema.json").read_text("utf-8")
    assert json.loads(text) == GRAPH_SCHEMA


def _property_schemas(schema: Any, where: str = "#"):
    if not isinstance(schema, dict):
        return
    for keyword in ("properties", "$defs"):
        for name, sub in schema.get(keyword, {}).items():
            yield f"{where}/{keyword}/{name}", sub
            yield from _property_schemas(sub, f"{where}/{keyword}/{name}")
    for keyword in ("additionalProperties", "propertyNames"):
        if isinstance(schema.get(keyword), dict):
            yield from _property_schemas(schema[keyword], f"{where}/{keyword}")


def test_every_property_has_a_description():
    missing = [where for where, sub in _property_schemas(GRAPH_SCHEMA)
               if not sub.get("description")]
    assert GRAPH_SCHEMA.get("description")
    assert missing == []


def test_unsupported_keywords_are_refused():
    with pytest.raises(ValueError, match="maxLength"):
        schema_errors("x", SourceMap(), schema={"type": "string", "maxLength": 3})
    with pytest.raises(ValueError, match="cannot resolve"):
        schema_errors("x", SourceMap(), schema={"$ref": "#/$defs/nope"})
    with pytest.raises(ValueError, match="unknown type"):
        schema_errors("x", SourceMap(), schema={"type": "text"})


# --------------------------------------------------------------------------- #
# Agreement with jsonschema
# --------------------------------------------------------------------------- #

HEAD = "flowgraph: 1\n"

CORPUS: dict[str, tuple[bool, str]] = {
    # name: (valid?, document)
    "minimal": (True, HEAD + "nodes: {}\n"),
    "full example": (True, """\
        flowgraph: 1
        name: hello
        description: text
        nodes:
          a:     {type: core.value, params: {value: 2.0}}
          b:     {type: core.expression, params: {expr: "x * y + 1"}, in: {x: a.value, y: a.value}}
          acc:   {type: core.expression, params: {expr: "s + v"},
                  in: {v: b.result, s: {from: acc.result, delay: 1, initial: 0}}}
        outputs: {result: b.result, total: acc.result}
        run: {ticks: 1, rate: null}
        """),
    "version as float 1.0 is an integer": (True, "flowgraph: 1.0\nnodes: {}\n"),
    "deep type name and doc": (True, HEAD + "nodes:\n  n: {type: a.b.c_d, doc: hi}\n"),
    "wire object with only from": (True, HEAD + "nodes:\n  n: {type: a.b, in: {x: {from: m.o}}}\n"),
    "initial may be anything": (True, HEAD + "nodes:\n  n: {type: a.b, in: {x: {from: m.o, "
                                "delay: 2.0, initial: [1, {a: b}]}}}\n"),
    "params of any value": (True, HEAD + "nodes:\n  n: {type: a.b, params: {_x: [1], y: null, "
                            "z: {deep: true}}}\n"),
    "run nulls": (True, HEAD + "nodes: {}\nrun: {ticks: null, rate: null}\n"),
    "run empty": (True, HEAD + "nodes: {}\nrun: {}\n"),
    "rate float": (True, HEAD + "nodes: {}\nrun: {ticks: 100, rate: 0.5}\n"),
    "outputs any names": (True, HEAD + "nodes: {}\noutputs: {'total force': a.b, x-y: c.d}\n"),
    "empty document": (False, ""),
    "top-level list": (False, "[1, 2]\n"),
    "missing version": (False, "nodes: {}\n"),
    "missing nodes": (False, HEAD),
    "version 2": (False, "flowgraph: 2\nnodes: {}\n"),
    "version string": (False, "flowgraph: '1'\nnodes: {}\n"),
    "version true": (False, "flowgraph: true\nnodes: {}\n"),
    "unknown top-level field": (False, HEAD + "nodes: {}\nnodez: {}\n"),
    "name not a string": (False, HEAD + "name: 12\nnodes: {}\n"),
    "nodes a list": (False, HEAD + "nodes: [a]\n"),
    "node id with dash": (False, HEAD + "nodes:\n  a-b: {type: a.b}\n"),
    "node id starting with digit": (False, HEAD + "nodes:\n  1a: {type: a.b}\n"),
    "node not a mapping": (False, HEAD + "nodes:\n  a: core.value\n"),
    "node without type": (False, HEAD + "nodes:\n  a: {params: {}}\n"),
    "node type without dot": (False, HEAD + "nodes:\n  a: {type: value}\n"),
    "node type trailing dot": (False, HEAD + "nodes:\n  a: {type: core.}\n"),
    "node unknown field": (False, HEAD + "nodes:\n  a: {type: a.b, parms: {}}\n"),
    "doc not a string": (False, HEAD + "nodes:\n  a: {type: a.b, doc: [x]}\n"),
    "params not a mapping": (False, HEAD + "nodes:\n  a: {type: a.b, params: [1]}\n"),
    "bad param name": (False, HEAD + "nodes:\n  a: {type: a.b, params: {'a b': 1}}\n"),
    "in not a mapping": (False, HEAD + "nodes:\n  a: {type: a.b, in: a.value}\n"),
    "bad port name": (False, HEAD + "nodes:\n  a: {type: a.b, in: {x.y: a.b}}\n"),
    "bad wire string": (False, HEAD + "nodes:\n  a: {type: a.b, in: {x: a-value}}\n"),
    "wire with three parts": (False, HEAD + "nodes:\n  a: {type: a.b, in: {x: a.b.c}}\n"),
    "wire a number": (False, HEAD + "nodes:\n  a: {type: a.b, in: {x: 5}}\n"),
    "wire a list": (False, HEAD + "nodes:\n  a: {type: a.b, in: {x: [a.b]}}\n"),
    "wire object without from": (False, HEAD + "nodes:\n  a: {type: a.b, in: {x: {delay: 1}}}\n"),
    "wire object bad from": (False, HEAD + "nodes:\n  a: {type: a.b, in: {x: {from: ab}}}\n"),
    "wire object unknown field": (False, HEAD + "nodes:\n  a: {type: a.b, in: {x: {from: a.b, "
                                  "dealy: 1}}}\n"),
    "negative delay": (False, HEAD + "nodes:\n  a: {type: a.b, in: {x: {from: a.b, delay: -1}}}\n"),
    "fractional delay": (False, HEAD + "nodes:\n  a: {type: a.b, in: {x: {from: a.b, "
                         "delay: 0.5}}}\n"),
    "boolean delay": (False, HEAD + "nodes:\n  a: {type: a.b, in: {x: {from: a.b, delay: true}}}\n"),
    "outputs a list": (False, HEAD + "nodes: {}\noutputs: [a.b]\n"),
    "output wire object": (False, HEAD + "nodes: {}\noutputs: {r: {from: a.b}}\n"),
    "output bad wire": (False, HEAD + "nodes: {}\noutputs: {r: nope}\n"),
    "run not a mapping": (False, HEAD + "nodes: {}\nrun: 10\n"),
    "run unknown field": (False, HEAD + "nodes: {}\nrun: {tick: 1}\n"),
    "ticks zero": (False, HEAD + "nodes: {}\nrun: {ticks: 0}\n"),
    "ticks string": (False, HEAD + "nodes: {}\nrun: {ticks: ten}\n"),
    "ticks true": (False, HEAD + "nodes: {}\nrun: {ticks: true}\n"),
    "ticks fractional": (False, HEAD + "nodes: {}\nrun: {ticks: 1.5}\n"),
    "rate zero": (False, HEAD + "nodes: {}\nrun: {rate: 0}\n"),
    "rate negative": (False, HEAD + "nodes: {}\nrun: {rate: -1.5}\n"),
    "rate string": (False, HEAD + "nodes: {}\nrun: {rate: fast}\n"),
    "ui full": (True, HEAD + "nodes: {}\n" + """\
ui:
  nodes:
    a: {pos: [120, 80.5]}
    b: {pos: [0, 0], preview: true}
    c: {}
  sliders:
    a.value: {min: 0.0, max: 0.03, step: 0.001}
    b.x: {}
  panels:
    - {port: ik.dL, pos: [600, 40]}
    - {port: a.value}
  groups:
    - {name: sensing, nodes: [a, b], color: "#335"}
    - {name: empty, nodes: []}
"""),
    "ui empty": (True, HEAD + "nodes: {}\nui: {}\n"),
    "ui not a mapping": (False, HEAD + "nodes: {}\nui: [1]\n"),
    "ui unknown section": (False, HEAD + "nodes: {}\nui: {node: {}}\n"),
    "ui pos of one number": (False, HEAD + "nodes: {}\nui: {nodes: {a: {pos: [1]}}}\n"),
    "ui pos of three numbers": (False, HEAD + "nodes: {}\nui: {nodes: {a: {pos: [1, 2, 3]}}}\n"),
    "ui pos with a string": (False, HEAD + "nodes: {}\nui: {nodes: {a: {pos: [1, x]}}}\n"),
    "ui pos a mapping": (False, HEAD + "nodes: {}\nui: {nodes: {a: {pos: {x: 1}}}}\n"),
    "ui preview not a boolean": (False, HEAD + "nodes: {}\nui: {nodes: {a: {preview: 1}}}\n"),
    "ui bad node id": (False, HEAD + "nodes: {}\nui: {nodes: {a-b: {}}}\n"),
    "ui slider bad target": (False, HEAD + "nodes: {}\nui: {sliders: {a: {min: 0}}}\n"),
    "ui slider zero step": (False, HEAD + "nodes: {}\nui: {sliders: {a.b: {step: 0}}}\n"),
    "ui slider unknown field": (False, HEAD + "nodes: {}\nui: {sliders: {a.b: {mni: 0}}}\n"),
    "ui panels a mapping": (False, HEAD + "nodes: {}\nui: {panels: {port: a.b}}\n"),
    "ui panel without port": (False, HEAD + "nodes: {}\nui: {panels: [{pos: [1, 2]}]}\n"),
    "ui group bad colour": (False, HEAD + "nodes: {}\nui: {groups: [{name: g, nodes: [a], color: red}]}\n"),
    "ui group bad member": (False, HEAD + "nodes: {}\nui: {groups: [{name: g, nodes: [a, 1]}]}\n"),
}


@pytest.mark.parametrize("name", list(CORPUS))
def test_checker_agrees_with_jsonschema(name):
    expected_valid, text = CORPUS[name]
    data, errors = check(text)
    assert VALIDATOR.is_valid(data) == expected_valid, "the corpus entry itself is wrong"
    assert (errors == []) == expected_valid, errors
    for error in errors:
        assert error.location.file == "g.yaml"
        assert error.message


_REPLACEMENTS: list[object] = [
    None, True, False, 0, 1, -1, 2, 0.5, 1.0, "", "x", "a.b", "a.b.c", "a-b", "core.value",
    [], ["a.b"], {}, {"from": "a.b"}, {"from": "a.b", "delay": 1}, {"from": "x"},
    {"type": "a.b"}, {"ticks": 1}, {"x": 1}, {"bad key": 1},
]


def _paths(value: object, path: tuple = ()):
    yield path
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, path + (key,))
    elif isinstance(value, list):
        for i, item in enumerate(value):
            yield from _paths(item, path + (i,))


def _mutate(data: Any, rng: random.Random) -> Any:
    data = copy.deepcopy(data)
    for _ in range(rng.randint(1, 3)):
        path = rng.choice(list(_paths(data)))
        if not path:
            continue
        parent = data
        for element in path[:-1]:
            parent = parent[element]
        action = rng.random()
        if action < 0.15 and isinstance(parent, dict):
            del parent[path[-1]]
        elif action < 0.3 and isinstance(parent, dict):
            parent[rng.choice(["extra", "in", "from", "type", "ticks", "a-b", "1x"])] = \
                copy.deepcopy(rng.choice(_REPLACEMENTS))
        else:
            parent[path[-1]] = copy.deepcopy(rng.choice(_REPLACEMENTS))
    return data


def test_checker_agrees_with_jsonschema_on_random_mutations():
    base, _ = parse_yaml(textwrap.dedent(CORPUS["full example"][1]))
    rng = random.Random(20240601)
    seen = {True: 0, False: 0}
    for _ in range(1500):
        data = _mutate(base, rng)
        valid = VALIDATOR.is_valid(data)
        errors = schema_errors(data, SourceMap("m.yaml"))
        assert (errors == []) == valid, (data, errors)
        seen[valid] += 1
    assert min(seen.values()) > 50  # both outcomes were exercised


def test_checker_agrees_with_jsonschema_on_random_mutations_of_the_ui_section():
    base, _ = parse_yaml(textwrap.dedent(CORPUS["ui full"][1]))
    rng = random.Random(20250101)
    seen = {True: 0, False: 0}
    for _ in range(500):
        data = _mutate(base, rng)
        valid = VALIDATOR.is_valid(data)
        errors = schema_errors(data, SourceMap("m.yaml"))
        assert (errors == []) == valid, (data, errors)
        seen[valid] += 1
    assert min(seen.values()) > 20


def test_array_keywords_of_the_checker():
    schema = {"type": "array", "minItems": 1, "maxItems": 3, "items": {"type": "integer"}}
    assert schema_errors([1, 2], SourceMap(), schema=schema) == []
    (e,) = schema_errors([], SourceMap(), schema=schema)
    assert e.message == "the document must be a list of 1 to 3 items, got []"
    (e,) = schema_errors([1, "x"], SourceMap(), schema=schema)
    assert (e.message, e.field) == ("item 1 must be an integer, got 'x'", "[1]")
    assert schema_errors({"a": 1}, SourceMap(), schema={"items": {"type": "string"}}) == []
    with pytest.raises(ValueError, match="minItems"):
        schema_errors([], SourceMap(), schema={"type": "array", "minItems": -1})


# --------------------------------------------------------------------------- #
# Messages, fields and locations
# --------------------------------------------------------------------------- #

NODE = HEAD + "nodes:\n  a: {type: core.value}\n"


@pytest.mark.parametrize("text, message, field, line, col", [
    ("""\
     flowgraph: 1
     nodes:
       b: {type: core.expression, parms: {}}
     """,
     "unknown field 'parms' in node 'b' (expected one of: type, params, in, doc); "
     "did you mean 'params'?", "nodes.b.parms", 3, 30),
    (NODE + "run: {ticks: ten}\n",
     "'ticks' must be an integer >= 1 or null, got 'ten'", "run.ticks", 4, 14),
    (NODE + "run: {ticks: 0}\n",
     "'ticks' must be an integer >= 1 or null, got 0", "run.ticks", 4, 14),
    (NODE + "run: {ticks: true}\n",
     "'ticks' must be an integer >= 1 or null, got true", "run.ticks", 4, 14),
    (NODE + "run: {rate: -2.5}\n",
     "'rate' must be a number > 0 or null, got -2.5", "run.rate", 4, 13),
    (NODE + "run:\n  ticks: 1\n  tick: 2\n",
     "unknown field 'tick' in the 'run' section (expected one of: ticks, rate); "
     "did you mean 'ticks'?", "run.tick", 6, 3),
    ("""\
     flowgraph: 1
     nodes:
       a: {type: core.value}
       b:
         type: core.expression
         in: {x: a-value}
     """,
     "bad wire 'a-value': expected 'node.port' or {from: node.port, delay: N, initial: value}",
     "nodes.b.in.x", 6, 13),
    (NODE + "  b: {type: x.y, in: {x: 5}}\n",
     "bad wire 5: expected 'node.port' or {from: node.port, delay: N, initial: value}",
     "nodes.b.in.x", 4, 26),
    (NODE + "  b: {type: x.y, in: {x: [a.value]}}\n",
     "bad wire [a.value]: expected 'node.port' or {from: node.port, delay: N, initial: value}",
     "nodes.b.in.x", 4, 26),
    (NODE + "  b: {type: x.y, in: {s: {from: a.value, dealy: 1}}}\n",
     "unknown field 'dealy' in the wire of input 's' (expected one of: from, delay, initial); "
     "did you mean 'delay'?", "nodes.b.in.s.dealy", 4, 42),
    (NODE + "  b: {type: x.y, in: {s: {from: a-value}}}\n",
     "bad wire source 'a-value': 'from' must be 'node.port'", "nodes.b.in.s.from", 4, 33),
    (NODE + "  b: {type: x.y, in: {s: {delay: 1}}}\n",
     "missing required field 'from' in the wire of input 's'", "nodes.b.in.s.from", 4, 26),
    (NODE + "  b: {type: x.y, in: {s: {from: a.value, delay: -1}}}\n",
     "'delay' must be an integer >= 0, got -1", "nodes.b.in.s.delay", 4, 49),
    (HEAD + "nodes:\n  b: {params: {}}\n",
     "missing required field 'type' in node 'b'", "nodes.b.type", 3, 6),
    (HEAD + "nodes:\n  b:\n    params: {}\n",
     "missing required field 'type' in node 'b'", "nodes.b.type", 4, 5),
    ("nodes: {}\n",
     "missing required field 'flowgraph' in the graph file", "flowgraph", 1, 1),
    ("flowgraph: 2\nnodes: {}\n",
     "unsupported format version 2 (this flowgraph reads version 1)", "flowgraph", 1, 12),
    ("flowgraph: '1'\nnodes: {}\n",
     "'flowgraph' must be the format version number 1, got '1'", "flowgraph", 1, 12),
    (HEAD + "nodes:\n  a-b: {type: core.value}\n",
     "invalid node id 'a-b': ids start with a letter or '_' and contain only letters, digits "
     "and '_'", "nodes.a-b", 3, 3),
    (HEAD + "nodes:\n  a: {type: value}\n",
     "invalid node type 'value': expected a dotted type name such as 'core.value'",
     "nodes.a.type", 3, 13),
    (HEAD + "nodes:\n  a: 5\n", "node 'a' must be a mapping, got 5", "nodes.a", 3, 6),
    (HEAD + "nodes: []\n", "the 'nodes' section must be a mapping, got []", "nodes", 2, 8),
    (NODE + "outputs: {r: a.value.x}\n",
     "bad output 'a.value.x': expected 'node.port'", "outputs.r", 4, 14),
    (NODE + "nodez: {}\n",
     "unknown field 'nodez' in the graph file (expected one of: flowgraph, name, description, "
     "nodes, outputs, run, sweep, ui); did you mean 'nodes'?", "nodez", 4, 1),
    (NODE + "  b: {type: x.y, Type: x.y}\n",
     "unknown field 'Type' in node 'b' (expected one of: type, params, in, doc); "
     "did you mean 'type'?", "nodes.b.Type", 4, 18),
    (NODE + "  b: {type: x.y, zzz: 1}\n",
     "unknown field 'zzz' in node 'b' (expected one of: type, params, in, doc)",
     "nodes.b.zzz", 4, 18),
    (NODE + "  b: {type: x.y, doc: 3}\n", "'doc' must be a string, got 3", "nodes.b.doc", 4, 23),
    ("[1]\n", "the graph file must be a mapping, got [1]", "", 1, 1),
    (NODE + "ui:\n  nodes:\n    a: {pos: [1]}\n",
     "bad position [1]: expected [x, y], two numbers", "ui.nodes.a.pos", 6, 14),
    (NODE + "ui:\n  nodes:\n    a: {pos: [1, 2, 3]}\n",
     "bad position [1, 2, 3]: expected [x, y], two numbers", "ui.nodes.a.pos", 6, 14),
    (NODE + "ui:\n  nodes:\n    a: {pos: [1, x]}\n",
     "item 1 of 'ui.nodes.a.pos' must be a number, got 'x'", "ui.nodes.a.pos[1]", 6, 18),
    (NODE + "ui:\n  nodes:\n    a: {pos: [1, 2], preview: yes}\n",
     "'preview' must be true or false, got 'yes'", "ui.nodes.a.preview", 6, 31),
    (NODE + "ui:\n  nodes:\n    a: {pos: [1, 2], previw: true}\n",
     "unknown field 'previw' in the ui entry of node 'a' (expected one of: pos, preview); "
     "did you mean 'preview'?", "ui.nodes.a.previw", 6, 22),
    (NODE + "ui:\n  sliders:\n    a: {min: 0}\n",
     "bad slider target 'a': expected 'node.port'", "ui.sliders.a", 6, 5),
    (NODE + "ui:\n  sliders:\n    a.value: {min: 0, step: 0}\n",
     "'step' must be a number > 0, got 0", "ui.sliders.a.value.step", 6, 29),
    (NODE + "ui:\n  panels:\n    - {pos: [1, 2]}\n",
     "missing required field 'port' in a panel", "ui.panels[0].port", 6, 7),
    (NODE + "ui:\n  panels:\n    - {port: a-value}\n",
     "bad panel port 'a-value': expected 'node.port'", "ui.panels[0].port", 6, 14),
    (NODE + "ui:\n  groups:\n    - {name: g, nodes: [a], color: red}\n",
     "bad colour 'red': expected '#rgb' or '#rrggbb'", "ui.groups[0].color", 6, 36),
    (NODE + "ui: {nodes: [a]}\n",
     "the 'ui.nodes' section must be a mapping, got [a]", "ui.nodes", 4, 13),
    (NODE + "ui: {views: {}}\n",
     "unknown field 'views' in the 'ui' section (expected one of: nodes, sliders, panels, groups)",
     "ui.views", 4, 6),
])
def test_messages(text, message, field, line, col):
    error = only_error(text)
    assert (error.message, error.field) == (message, field)
    assert error.location == Location("g.yaml", line, col)


def test_str_of_an_error():
    error = only_error(NODE + "run: {ticks: ten}\n")
    assert str(error) == "g.yaml:4:14: 'ticks' must be an integer >= 1 or null, got 'ten' [run.ticks]"


def test_many_errors_at_once_in_document_order():
    _, errors = check("""\
        flowgraph: 2
        nodes:
          a: {type: core.value, parms: {value: 1}}
          b: {type: core.expression, in: {x: a-value, y: {from: a.value, delay: -1}}}
          c-d: {type: nope}
          e: {}
        outputs: {r: e}
        run: {ticks: ten, rate: 0, speed: 3}
        """)
    assert [(e.location.line, e.location.col, e.field) for e in errors] == [
        (1, 12, "flowgraph"),
        (3, 25, "nodes.a.parms"),
        (4, 38, "nodes.b.in.x"),
        (4, 73, "nodes.b.in.y.delay"),
        (5, 3, "nodes.c-d"),
        (5, 15, "nodes.c-d.type"),
        (6, 6, "nodes.e.type"),
        (7, 14, "outputs.r"),
        (8, 14, "run.ticks"),
        (8, 25, "run.rate"),
        (8, 28, "run.speed"),
    ]


def test_alias_errors_are_located_at_the_alias():
    _, errors = check("""\
        flowgraph: 1
        nodes:
          a: &bad {type: core.value, in: {x: 5}}
          b: *bad
        """)
    assert [(e.field, e.location.line, e.location.col) for e in errors] == [
        ("nodes.a.in.x", 3, 38), ("nodes.b.in.x", 3, 38)]


def test_errors_without_yaml_source():
    errors = schema_errors({"flowgraph": 1, "nodes": {"a": {}}}, SourceMap("api"))
    assert [str(e) for e in errors] == ["api: missing required field 'type' in node 'a' "
                                        "[nodes.a.type]"]


def test_empty_document():
    data, source = parse_yaml("", "g.yaml")
    (error,) = schema_errors(data, source)
    assert error.message == "the graph file must be a mapping, got null"


# --------------------------------------------------------------------------- #
# The generic engine, on schemas other than the shipped one
# --------------------------------------------------------------------------- #


def test_generic_messages():
    schema = {
        "type": "object",
        "properties": {
            "mode": {"enum": ["fast", "slow"]},
            "size": {"anyOf": [{"type": "integer", "minimum": 0}, {"type": "string"}]},
            "flag": {"type": "boolean"},
            "items": {"type": "array"},
            "code": {"type": "string", "pattern": "^[A-Z]+$"},
            "empty": {"type": "object", "additionalProperties": False},
        },
    }
    data, source = parse_yaml("mode: medium\nsize: [1]\nflag: 1\nitems: {}\ncode: abc\n"
                              "empty: {x: 1}\n", "s.yaml")
    assert not jsonschema.Draft202012Validator(schema).is_valid(data)
    errors = schema_errors(data, source, schema=schema)
    assert [e.message for e in errors] == [
        "'mode' must be one of 'fast', 'slow', got 'medium'",
        "'size' must be an integer >= 0 or a string, got [1]",
        "'flag' must be true or false, got 1",
        "'items' must be a list, got {}",
        "'code' must be a string matching ^[A-Z]+$, got 'abc'",
        "unknown field 'x' in 'empty' (no fields are allowed here)",
    ]
    data, source = parse_yaml("size: -1\n", "s.yaml")
    # Only one alternative accepts an integer: its own message is given.
    assert [e.message for e in schema_errors(data, source, schema=schema)] == [
        "'size' must be an integer >= 0, got -1"]


def test_one_of_matching_several_alternatives():
    schema = {"oneOf": [{"type": "number"}, {"type": "integer"}]}
    (error,) = schema_errors(3, SourceMap(), schema=schema)
    assert "matches more than one of the allowed forms" in error.message
    assert schema_errors(2.5, SourceMap(), schema=schema) == []


def test_const_and_json_equality():
    schema = {"properties": {"v": {"const": 1}, "l": {"const": [1, {"a": True}]}}}
    ok = {"v": 1.0, "l": [1.0, {"a": True}]}
    bad = {"v": True, "l": [1, {"a": 1}]}
    assert schema_errors(ok, SourceMap(), schema=schema) == []
    assert [e.field for e in schema_errors(bad, SourceMap(), schema=schema)] == ["v", "l"]
    validator = jsonschema.Draft202012Validator(schema)
    assert validator.is_valid(ok) and not validator.is_valid(bad)


# --------------------------------------------------------------------------- #
# The compiled checker: large documents, recursion, caching, dispatch
# --------------------------------------------------------------------------- #


def _big_graph(n: int, broken: frozenset[int] = frozenset()) -> str:
    """A chain of ``n`` expression nodes, with a delayed feedback wire on every 7th;
    the nodes in ``broken`` get a bad wire, a bad type or an unknown field in turn."""
    lines = ["flowgraph: 1", "name: big", "nodes:",
             "  head: {type: core.value, params: {value: 0.0}}"]
    prev = "head.value"
    for i in range(n):
        wires = f"x: {prev}"
        if i % 7 == 0:
            wires += f", s: {{from: n{i}.result, delay: 1, initial: 0}}"
        node = f"type: core.expression, params: {{expr: 'x + 1'}}, in: {{{wires}}}"
        if i in broken:
            node = [f"type: core.expression, in: {{x: {prev}-bad}}", "type: expression",
                    f"type: core.expression, in: {{x: {{from: {prev}, dealy: 1}}}}",
                    node + ", parms: {}"][i % 4]
        lines.append(f"  n{i}: {{{node}}}")
        prev = f"n{i}.result"
    lines += ["outputs: {last: " + prev + "}", "run: {ticks: 10, rate: null}"]
    return "\n".join(lines) + "\n"


def test_large_valid_document_agrees_with_jsonschema():
    data, source = parse_yaml(_big_graph(1000), "big.yaml")
    assert VALIDATOR.is_valid(data)
    assert schema_errors(data, source) == []


def test_large_invalid_document_reports_each_error():
    broken = frozenset(range(5, 1000, 83))
    data, source = parse_yaml(_big_graph(1000, broken), "big.yaml")
    assert not VALIDATOR.is_valid(data)
    errors = schema_errors(data, source)
    fields = [f"nodes.n{i}." + ["in.x", "type", "in.x.dealy", "parms"][i % 4]
              for i in sorted(broken)]
    assert [e.field for e in errors] == fields
    for error in errors:
        node = int(error.field.split(".")[1][1:])
        assert error.location.line == 5 + node  # on the node's own line


def test_recursive_schema():
    schema = {
        "$defs": {"tree": {"type": "object", "x-name": "tree '{path}'",
                           "additionalProperties": False,
                           "properties": {"value": {"type": "integer"},
                                          "children": {"type": "array",
                                                       "description": "subtrees"},
                                          "left": {"$ref": "#/$defs/tree"},
                                          "right": {"$ref": "#/$defs/tree"}}}},
        "$ref": "#/$defs/tree",
    }
    ok = {"value": 1, "left": {"value": 2, "right": {"value": 3}}}
    bad = {"value": 1, "left": {"value": 2, "right": {"value": "3", "up": {}}}}
    assert schema_errors(ok, SourceMap(), schema=schema) == []
    assert [(e.field, e.message) for e in schema_errors(bad, SourceMap(), schema=schema)] == [
        ("left.right.value", "'value' must be an integer, got '3'"),
        ("left.right.up", "unknown field 'up' in tree 'left.right' "
                          "(expected one of: value, children, left, right)"),
    ]
    validator = jsonschema.Draft202012Validator(schema)
    assert validator.is_valid(ok) and not validator.is_valid(bad)


def test_a_schema_edited_in_place_is_compiled_and_audited_again():
    schema: dict[str, Any] = {"type": "object", "properties": {"n": {"type": "integer"}}}
    assert schema_errors({"n": 1}, SourceMap(), schema=schema) == []
    schema["properties"]["n"]["type"] = "string"
    assert [e.message for e in schema_errors({"n": 1}, SourceMap(), schema=schema)] == [
        "'n' must be a string, got 1"]
    schema["properties"]["n"]["maxLength"] = 3
    with pytest.raises(ValueError, match="maxLength"):
        schema_errors({"n": "x"}, SourceMap(), schema=schema)


def test_alternatives_with_subclasses_and_integral_floats():
    class Text(str):
        pass

    class Mapping(dict):
        pass

    data = {"flowgraph": 1, "nodes": Mapping(
        a={"type": "core.value"},
        b=Mapping(type=Text("x.y"), **{"in": Mapping(x=Text("a.value"),
                                                     y=Mapping({"from": Text("a.value")}),
                                                     z=Text("a-value"))}))}
    assert not VALIDATOR.is_valid(data)
    assert [e.field for e in schema_errors(data, SourceMap())] == ["nodes.b.in.z"]
    schema = {"oneOf": [{"type": "number"}, {"type": "integer"}]}
    (error,) = schema_errors(3.0, SourceMap(), schema=schema)
    assert "matches more than one of the allowed forms" in error.message
    assert schema_errors(True, SourceMap(), schema=schema)[0].message == (
        "the document must be a number or an integer, got true")
    schema = {"anyOf": [{"type": "integer", "minimum": 5}, {"type": "string"}, False]}
    assert schema_errors(7.0, SourceMap(), schema=schema) == []
    assert [e.message for e in schema_errors(4.0, SourceMap(), schema=schema)] == [
        "the document must be an integer >= 5, got 4.0"]
