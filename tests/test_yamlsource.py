"""Tests of flowgraph.yamlsource: YAML to plain data with source locations."""
from __future__ import annotations

import textwrap

import pytest

from flowgraph.errors import GraphError, GraphValidationError, Location
from flowgraph.yamlsource import MAX_NODES, SourceMap, format_path, parse_yaml


def parse(text: str, **kwargs):
    return parse_yaml(textwrap.dedent(text), "g.yaml", **kwargs)


def errors_of(text: str, **kwargs) -> list[GraphError]:
    with pytest.raises(GraphValidationError) as info:
        parse(text, **kwargs)
    return info.value.errors


def at(line: int, col: int) -> Location:
    return Location("g.yaml", line, col)


# --------------------------------------------------------------------------- #
# Values
# --------------------------------------------------------------------------- #


def test_plain_values():
    data, _ = parse("""\
        s: text
        q: '3'
        i: 42
        neg: -7
        f: 2.5
        e: 1e3
        b: true
        n: null
        tilde: ~
        empty:
        l: [1, two, 3.0]
        m: {a: 1}
        """)
    assert data == {"s": "text", "q": "3", "i": 42, "neg": -7, "f": 2.5, "e": 1000.0,
                    "b": True, "n": None, "tilde": None, "empty": None,
                    "l": [1, "two", 3.0], "m": {"a": 1}}
    assert type(data["i"]) is int and type(data["f"]) is float and type(data["b"]) is bool


def test_yaml_1_2_core_scalars():
    """YAML 1.1 oddities of PyYAML are not applied: yes/on/no stay strings, dates too."""
    data, _ = parse("""\
        words: [yes, no, on, off, y, n]
        date: 2024-01-01
        time: 12:30
        under: 1_000
        hex: 0x1F
        octal: 0o17
        leading_zero: 010
        inf: [.inf, -.inf]
        bools: [True, FALSE]
        """)
    assert data["words"] == ["yes", "no", "on", "off", "y", "n"]
    assert data["date"] == "2024-01-01"
    assert data["time"] == "12:30"
    assert data["under"] == "1_000"
    assert (data["hex"], data["octal"], data["leading_zero"]) == (31, 15, 10)
    assert data["inf"] == [float("inf"), float("-inf")]
    assert data["bools"] == [True, False]
    nan, _ = parse("x: .nan\n")
    assert nan["x"] != nan["x"]


def test_on_and_yes_are_ordinary_keys():
    data, _ = parse("on: 1\nyes: 2\nin: {x: a.value}\n")
    assert data == {"on": 1, "yes": 2, "in": {"x": "a.value"}}


def test_standard_explicit_tags_are_allowed():
    data, _ = parse("""\
        a: !!str 3
        b: !!int "12"
        c: !!float 1
        d: !!bool "true"
        e: !!null ""
        f: !!seq [1]
        g: !!map {k: v}
        h: ! 12
        """)
    assert data == {"a": "3", "b": 12, "c": 1.0, "d": True, "e": None,
                    "f": [1], "g": {"k": "v"}, "h": "12"}


def test_block_scalars_and_multiline():
    data, _ = parse("""\
        expr: |
          x * y
          + 1
        folded: >
          one
          two
        """)
    assert data == {"expr": "x * y\n+ 1\n", "folded": "one two\n"}


def test_values_are_fresh_objects_even_through_aliases():
    data, _ = parse("base: &b {x: [1]}\ncopy: *b\n")
    assert data["base"] == data["copy"]
    assert data["base"] is not data["copy"]
    assert data["base"]["x"] is not data["copy"]["x"]


def test_format_path():
    assert format_path(()) == ""
    assert format_path(("nodes", "b", "in", "x")) == "nodes.b.in.x"
    assert format_path(("a", 0, "b", 12)) == "a[0].b[12]"
    assert format_path((3,)) == "[3]"


# --------------------------------------------------------------------------- #
# Locations
# --------------------------------------------------------------------------- #

NESTED = """\
flowgraph: 1
nodes:
  a:
    type: core.value
    params:
      value: 2.0
      list:
        - first
        - {k: v}
  b: {type: core.expression, in: {x: a.value, y: a.value}}
outputs: [a.value, 'b.result']
"""


@pytest.fixture
def nested() -> tuple[object, SourceMap]:
    return parse_yaml(NESTED, "g.yaml")


@pytest.mark.parametrize("path, value_at, key_at", [
    (("flowgraph",), (1, 12), (1, 1)),
    (("nodes",), (3, 3), (2, 1)),                        # block mapping: its first key
    (("nodes", "a", "type"), (4, 11), (4, 5)),
    (("nodes", "a", "params", "value"), (6, 14), (6, 7)),
    (("nodes", "a", "params", "list"), (8, 9), (7, 7)),  # block sequence: its first '-'
    (("nodes", "a", "params", "list", 0), (8, 11), (8, 11)),  # no key: key() = value()
    (("nodes", "a", "params", "list", 1), (9, 11), (9, 11)),
    (("nodes", "a", "params", "list", 1, "k"), (9, 15), (9, 12)),
    (("nodes", "b"), (10, 6), (10, 3)),                  # flow mapping: its '{'
    (("nodes", "b", "type"), (10, 13), (10, 7)),
    (("nodes", "b", "in", "x"), (10, 38), (10, 35)),
    (("nodes", "b", "in", "y"), (10, 50), (10, 47)),
    (("outputs", 0), (11, 11), (11, 11)),
    (("outputs", 1), (11, 20), (11, 20)),                # a quoted scalar: its quote
])
def test_value_and_key_locations(nested, path, value_at, key_at):
    _, source = nested
    assert source.value(path) == at(*value_at)
    assert source.key(path) == at(*key_at)


def test_root_location(nested):
    _, source = nested
    assert source.value(()) == at(1, 1)
    assert source.key(()) == at(1, 1)


@pytest.mark.parametrize("path, nearest", [
    (("nodes", "zz"), ("nodes",)),
    (("nodes", "b", "in", "nope", "deeper"), ("nodes", "b", "in")),
    (("outputs", 5), ("outputs",)),
    (("outputs", "x"), ("outputs",)),          # a string into a list
    (("nodes", 0), ("nodes",)),                # an index into a mapping
    (("flowgraph", "x"), ("flowgraph",)),      # below a scalar
])
def test_missing_paths_fall_back_to_nearest_ancestor(nested, path, nearest):
    _, source = nested
    assert source.value(path) == source.value(nearest)
    assert source.key(path) == source.value(nearest)


def test_source_map_without_document():
    source = SourceMap("x.yaml")
    assert source.filename == "x.yaml"
    assert source.value(("a", "b")) == Location("x.yaml", 0, 0)
    assert source.key(("a",)) == Location("x.yaml", 0, 0)
    assert parse_yaml("", "x.yaml")[1].value(()) == Location("x.yaml", 0, 0)


def test_alias_location_is_where_the_alias_is_used():
    _, source = parse("""\
        wire: &w a.value
        in: {x: *w, y: a.value}
        list: [*w]
        """)
    assert source.value(("in", "x")) == at(2, 9)
    assert source.key(("in", "x")) == at(2, 6)
    assert source.value(("list", 0)) == at(3, 8)
    assert source.value(("wire",)) == at(1, 7)  # the anchor


def test_location_inside_an_aliased_mapping_is_in_the_anchor():
    _, source = parse("""\
        base: &b
          x: 1
        copy: *b
        """)
    assert source.value(("copy",)) == at(3, 7)
    assert source.value(("copy", "x")) == at(2, 6)


def test_columns_count_characters_not_bytes():
    _, source = parse("é: {ü: x}\n")
    assert source.value(("é", "ü")) == at(1, 8)


# --------------------------------------------------------------------------- #
# Duplicate and bad keys
# --------------------------------------------------------------------------- #


def test_duplicate_keys_are_all_reported():
    errors = errors_of("""\
        nodes:
          a: {type: core.value}
          b: {type: core.value}
          a: {type: core.value}
          c: {x: 1, y: 2, x: 3}
          b: {type: core.value}
        name: one
        name: two
        """)
    assert [(str(e.location), e.message, e.field) for e in errors] == [
        ("g.yaml:4:3", "duplicate key 'a' (first defined at line 2)", "nodes.a"),
        ("g.yaml:5:19", "duplicate key 'x' (first defined at line 5)", "nodes.c.x"),
        ("g.yaml:6:3", "duplicate key 'b' (first defined at line 3)", "nodes.b"),
        ("g.yaml:8:1", "duplicate key 'name' (first defined at line 7)", "name"),
    ]
    assert str(errors[0]) == "g.yaml:4:3: duplicate key 'a' (first defined at line 2) [nodes.a]"


def test_quoted_and_plain_keys_are_the_same_key():
    errors = errors_of("a: 1\n'a': 2\n")
    assert [e.message for e in errors] == ["duplicate key 'a' (first defined at line 1)"]


def test_the_error_message_lists_all_problems():
    with pytest.raises(GraphValidationError) as info:
        parse("a: 1\na: 2\nb: !foo x\n")
    assert str(info.value).splitlines() == [
        "g.yaml:2:1: duplicate key 'a' (first defined at line 1) [a]",
        "g.yaml:3:4: tag '!foo' is not allowed (graph files hold plain data: mappings, "
        "lists, strings, numbers, true/false, null) [b]",
    ]


@pytest.mark.parametrize("text, message, line, col", [
    ("1: x\n", "keys must be strings, got integer 1 (quote it if you mean the text: '1')", 1, 1),
    ("a: {2.5: x}\n", "keys must be strings, got number 2.5 (quote it if you mean the text: "
     "'2.5')", 1, 5),
    ("true: x\n", "keys must be strings, got boolean true (quote it if you mean the text: "
     "'true')", 1, 1),
    ("null: x\n", "keys must be strings, got null (quote it if you mean the text: 'null')", 1, 1),
    ("? [a, b]\n: x\n", "keys must be strings, found a list used as a key", 1, 3),
    ("? {a: b}\n: x\n", "keys must be strings, found a mapping used as a key", 1, 3),
])
def test_non_string_keys(text, message, line, col):
    errors = errors_of(text)
    assert [(e.message, e.location) for e in errors] == [(message, at(line, col))]


def test_quoted_number_keys_are_strings():
    data, _ = parse("'1': x\n\"true\": y\n")
    assert data == {"1": "x", "true": "y"}


# --------------------------------------------------------------------------- #
# Tags
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("text, tag", [
    ("a: !!python/object/apply:os.system ['echo hi']\n", "!!python/object/apply:os.system"),
    ("a: !!python/object:collections.OrderedDict {}\n", "!!python/object:collections.OrderedDict"),
    ("a: !!python/name:os.system\n", "!!python/name:os.system"),
    ("a: !foo bar\n", "!foo"),
    ("a: !foo {x: 1}\n", "!foo"),
    ("a: !<tag:example.com,2000:x> [1]\n", "tag:example.com,2000:x"),
    ("a: !!binary aGVsbG8=\n", "!!binary"),
    ("a: !!timestamp 2024-01-01\n", "!!timestamp"),
    ("a: !!set {x, y}\n", "!!set"),
    ("a: !!omap [x: 1]\n", "!!omap"),
    ("a: !!str [1]\n", "!!str"),  # a standard tag on the wrong kind of node
])
def test_forbidden_tags(text, tag):
    errors = errors_of(text)
    assert len(errors) == 1
    assert errors[0].message.startswith(f"tag '{tag}' is not allowed")
    assert errors[0].location == at(1, 4)
    assert errors[0].field == "a"


def test_several_forbidden_tags_at_once():
    errors = errors_of("a: !x 1\nb:\n  - !y 2\n  - !!python/tuple [1]\n")
    assert [(e.location, e.field) for e in errors] == [
        (at(1, 4), "a"), (at(3, 5), "b[0]"), (at(4, 5), "b[1]")]


def test_forbidden_tag_through_alias_reported_once():
    errors = errors_of("a: &x !foo 1\nb: *x\nc: [*x, *x]\n")
    assert len(errors) == 1 and errors[0].location == at(1, 4)


@pytest.mark.parametrize("text, message", [
    ("a: !!int x\n", "'x' is not a valid !!int value"),
    ("a: !!float abc\n", "'abc' is not a valid !!float value"),
    ("a: !!bool yes\n", "'yes' is not a valid !!bool value"),
    ("a: !!null nothing\n", "'nothing' is not a valid !!null value"),
])
def test_invalid_values_for_standard_tags(text, message):
    assert [e.message for e in errors_of(text)] == [message]


# --------------------------------------------------------------------------- #
# Syntax errors, empty and multiple documents
# --------------------------------------------------------------------------- #


def test_syntax_error_location_and_message():
    text = "flowgraph: 1\nnodes:\n  a:\n    type: x: y\n"
    errors = errors_of(text)
    assert len(errors) == 1
    assert str(errors[0]) == "g.yaml:4:12: could not parse YAML: mapping values are not allowed here"


@pytest.mark.parametrize("text, line, col, start", [
    ("a: [1, 2\n", 2, 1, "could not parse YAML: expected ',' or ']'"),
    ("a: 1\n b: 2\n", 2, 3, "could not parse YAML: mapping values are not allowed here"),
    ("a: 'open\n", 2, 1, "could not parse YAML: found unexpected end of stream"),
    ("a:\n\t- b\n", 2, 1, "could not parse YAML: found character '\\t' that cannot start any token"),
    ("a: *nope\n", 1, 4, "could not parse YAML: found undefined alias 'nope'"),
    ("a: &x 1\nb: &x 2\n", 2, 4, "could not parse YAML: anchor '&x' is already defined at line 1"),
    ("a: b\x01\n", 1, 5, "could not parse YAML: unacceptable character #x0001"),
])
def test_syntax_errors(text, line, col, start):
    errors = errors_of(text)
    assert len(errors) == 1
    assert errors[0].location == at(line, col)
    assert errors[0].message.startswith(start), errors[0].message


def test_syntax_error_mentions_context():
    (error,) = errors_of("a: [1, 2\n")
    assert "(while parsing a flow sequence at line 1, column 4)" in error.message


@pytest.mark.parametrize("text", ["", "\n\n", "# just a comment\n", "---\n", "--- \n...\n", "~\n"])
def test_empty_document_gives_none(text):
    data, source = parse_yaml(text, "g.yaml")
    assert data is None
    assert source.filename == "g.yaml"


def test_multiple_documents_are_refused():
    (error,) = errors_of("a: 1\n---\nb: 2\n---\nc: 3\n")
    assert error.location == at(2, 1)
    assert "single YAML document" in error.message


def test_explicit_single_document_is_fine():
    data, source = parse("---\na: 1\n...\n")
    assert data == {"a": 1}
    assert source.value(("a",)) == at(2, 4)


def test_nesting_too_deep():
    (error,) = errors_of("a: " + "[" * 5000 + "]" * 5000 + "\n")
    assert "nested too deeply" in error.message


# --------------------------------------------------------------------------- #
# Aliases, bombs and merges
# --------------------------------------------------------------------------- #


def billion_laughs(levels: int = 9) -> str:
    lines = ["l0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


def test_alias_bomb_is_capped():
    (error,) = errors_of(billion_laughs())
    assert error.message.startswith(f"the document expands to more than {MAX_NODES:,} values")


def test_alias_bomb_cap_is_configurable():
    text = billion_laughs(3)  # 3 + 9 + 81 + 9 + 81 + 729 values, roughly
    data, _ = parse(text)
    assert len(data["l2"]) == 9
    (error,) = errors_of(text, max_nodes=100)
    assert "more than 100 values" in error.message


def test_recursive_alias_is_refused():
    (error,) = errors_of("a: &a [1, *a]\n")
    assert "contains it" in error.message
    assert error.field == "a[1]"


def test_merge_keys():
    data, source = parse("""\
        defaults: &d {type: core.value, params: {value: 1}}
        more: &m {doc: from more, type: ignored}
        a: {<<: *d, params: {value: 2}}
        b:
          <<: [*d, *m]
          extra: 3
        """)
    assert data["a"] == {"type": "core.value", "params": {"value": 2}}
    assert data["b"] == {"type": "core.value", "params": {"value": 1},
                         "doc": "from more", "extra": 3}
    assert source.value(("a", "params", "value")) == at(3, 29)
    assert source.value(("a", "type")) == at(1, 21)  # merged: where it is written
    assert source.key(("b", "doc")) == at(2, 11)


def test_quoted_merge_key_is_an_ordinary_key():
    data, _ = parse("'<<': x\n")
    assert data == {"<<": "x"}


def test_overriding_a_merged_key_is_not_a_duplicate_but_repeating_one_is():
    errors = errors_of("d: &d {x: 1}\na: {<<: *d, x: 2, x: 3}\n")
    assert [e.message for e in errors] == ["duplicate key 'x' (first defined at line 2)"]


@pytest.mark.parametrize("text", ["a: {<<: 1}\n", "a: {<<: [1, 2]}\n", "l: &l [1]\na: {<<: *l}\n"])
def test_bad_merge_values(text):
    (error,) = errors_of(text)
    assert "merge key ('<<') needs a mapping or a list of mappings" in error.message


def test_self_merge_is_refused():
    (error,) = errors_of("a: &a {x: 1, <<: *a}\n")
    assert "merges a mapping into itself" in error.message
