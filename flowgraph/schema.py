"""The graph file format: its JSON Schema, and a checker with human messages.

Design
------
The format is defined once, in ``graph.schema.json`` (JSON Schema draft
2020-12, shipped as package data; editors use it for completion and help).
:func:`schema_errors` checks data against that very dict, so the schema and
the checker cannot drift apart.  It is a small hand-written validator for
exactly the subset of JSON Schema the file uses:

* assertions: ``type`` (a name or a list), ``const``, ``enum``, ``minimum``,
  ``exclusiveMinimum``, ``pattern``, ``minItems``, ``maxItems``, ``required``;
* applicators: ``properties``, ``additionalProperties`` (boolean or schema),
  ``propertyNames``, ``items`` (one schema for every item of a list), ``oneOf``,
  ``anyOf``, ``$ref`` to ``#/...`` pointers;
* annotations: ``$schema``, ``$id``, ``$defs``, ``$comment``, ``title``,
  ``description``, ``default``, ``examples``, plus two flowgraph hints:

  ``x-name``
      how to name the object the schema describes in messages, e.g.
      ``"node '{key}'"`` (``{key}`` = its key, ``{path}`` = its dotted path);
  ``x-error``
      the message when the value fails this schema's own checks (``type``,
      ``const``, ``enum``, ``minimum``, ``exclusiveMinimum``, ``pattern``,
      ``minItems``, ``maxItems``, or
      a ``oneOf``/``anyOf`` that no alternative satisfies); either one string
      or a dict keyword -> string.  ``{value}`` is replaced by the offending
      value, ``{key}`` and ``{path}`` as above.

  Hints are inherited through in-place applicators (``$ref``, the branches of
  ``oneOf``/``anyOf``), and the *outermost* one wins, so a ``$ref`` can carry a
  more specific message than its target; they are not inherited by the values
  of properties.

Any other keyword makes the import (or a call with a custom schema) fail,
so an edit of the schema that the checker does not understand is noticed at
once instead of being silently ignored.

Semantics follow JSON, as ``jsonschema`` does: ``true`` is neither an integer
nor a number, ``1.0`` *is* an integer, ``1 == 1.0`` but ``true != 1``.

Messages: the schema's own assertions failing on a value give one error for
that value -- the ``x-error`` text, or a description generated from the
schema, e.g. ``'ticks' must be an integer >= 1 or null, got 'ten'``.  An
unknown property is reported at its key, with the allowed names and a
"did you mean" hint; a missing required property at the mapping that lacks
it.  When no alternative of a ``oneOf``/``anyOf`` matches, the alternatives
whose ``type`` accepts the value are looked at: if there is exactly one, its
errors are reported (e.g. the unknown key in a ``{from: ...}`` wire),
otherwise one error with the ``x-error`` text (or a generated one).

Speed: compiled once, two paths
-------------------------------
Graph files can have many thousands of nodes, so the schema is not
interpreted value by value.  It is *compiled* once (:class:`_Compiled`,
cached by the identity of the schema dict together with its ``repr``, so
a schema edited in place is compiled -- and audited -- anew) into two
trees built from the schema dict, keyword by keyword:

1. **Validity predicates**, one closure per sub-schema (``value -> bool``),
   with every ``$ref`` resolved at compile time (a schema that is only a
   ``$ref`` plus annotations *is* its target's predicate), the checks of
   each keyword compiled (patterns compiled, ``type`` folded into the
   object/pattern checks), and no message, path or location in sight.  A
   ``oneOf``/``anyOf`` first selects its candidate branches by the Python
   type of the value (a table built from each branch's ``type``, following
   ``$ref``), so a wire string is only matched against the string branch.
   Predicates stop at the first failure.
2. **Error reporters** (:class:`_Node`), one per sub-schema *and* hints in
   force, with the ``x-error``/``x-name`` inheritance merged in at compile
   time and the children (``$ref`` target, properties, branches) linked
   directly.  A reporter first asks its predicate; only for a value that
   fails does it look at the value's parts and build messages, and each
   part again asks its own predicate first.  So a valid document costs one
   pass of the predicates, and an invalid one a pass plus the work along the
   paths to its errors.

The predicate of a schema accepts a value exactly when the reporter finds no
error in it, so the fast path never changes the outcome or the messages;
``tests/test_schema.py`` checks both against ``jsonschema``.  Recursive
schemas (through ``properties``, say) compile to recursive trees.
"""
from __future__ import annotations

import difflib
import json
import re
from importlib import resources
from typing import Any, Callable, Mapping

from .errors import GraphError
from .yamlsource import Path, SourceMap, format_path

__all__ = ["GRAPH_SCHEMA", "schema_errors"]

Schema = Mapping[str, Any]
Test = Callable[[object], bool]

_ANNOTATIONS = frozenset({"$schema", "$id", "$defs", "$comment", "title", "description",
                          "default", "examples", "x-name", "x-error"})
# Checked together; a failure of any of them gives one error for the value.
_VALUE_KEYWORDS = ("type", "const", "enum", "minimum", "exclusiveMinimum", "pattern", "minItems", "maxItems")
_OBJECT_KEYWORDS = ("required", "properties", "additionalProperties", "propertyNames")
_ARRAY_KEYWORDS = ("items",)
_ALTERNATIVES = ("oneOf", "anyOf")
_SUPPORTED = (_ANNOTATIONS | {"$ref"} | set(_VALUE_KEYWORDS) | set(_OBJECT_KEYWORDS)
              | set(_ARRAY_KEYWORDS) | set(_ALTERNATIVES))
_TYPES = frozenset({"null", "boolean", "integer", "number", "string", "object", "array"})
_TEMPLATE_FIELD = re.compile(r"\{(value|key|path)\}")


# --------------------------------------------------------------------------- #
# JSON semantics
# --------------------------------------------------------------------------- #


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_integer(value: object) -> bool:
    return isinstance(value, float) and value.is_integer() or (
        isinstance(value, int) and not isinstance(value, bool))


#: JSON type name -> the test of a value, and the exact Python types it may accept.
_TYPE_TESTS: dict[str, Test] = {
    "null": lambda value: value is None,
    "boolean": lambda value: isinstance(value, bool),
    "integer": _is_integer,
    "number": _is_number,
    "string": lambda value: isinstance(value, str),
    "object": lambda value: isinstance(value, dict),
    "array": lambda value: isinstance(value, list),
}
_TYPE_CLASSES: dict[str, tuple[type, ...]] = {
    "null": (type(None),), "boolean": (bool,), "integer": (int, float),
    "number": (int, float), "string": (str,), "object": (dict,), "array": (list,),
}
_CLASSES = tuple({cls for classes in _TYPE_CLASSES.values() for cls in classes})


def _json_equal(a: object, b: object) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    if _is_number(a) and _is_number(b):
        return a == b
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_json_equal(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_json_equal(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def _types(schema: Schema) -> list[str]:
    t = schema.get("type", [])
    return [t] if isinstance(t, str) else list(t)


def _always(value: object) -> bool:
    return True


def _never(value: object) -> bool:
    return False


def _all(tests: list[Test]) -> Test:
    """The conjunction of ``tests``, stopping at the first that fails."""
    if not tests:
        return _always
    if len(tests) == 1:
        return tests[0]
    if len(tests) == 2:
        first, second = tests
        return lambda value: first(value) and second(value)
    chain = tuple(tests)

    def every(value: object) -> bool:
        for test in chain:
            if not test(value):
                return False
        return True
    return every


def _type_test(names: list[str]) -> Test:
    """The ``type`` keyword: whether a value is of one of the JSON types ``names``."""
    if len(names) == 1:
        return _TYPE_TESTS[names[0]]
    tests = tuple(_TYPE_TESTS[name] for name in names)
    return lambda value: any(test(value) for test in tests)


def _keyword_test(keyword: str, arg: Any) -> Test:
    """The test of one of the :data:`_VALUE_KEYWORDS` with argument ``arg``."""
    if keyword == "type":
        return _type_test([arg] if isinstance(arg, str) else list(arg))
    if keyword == "const":
        return lambda value: _json_equal(value, arg)
    if keyword == "enum":
        options = tuple(arg)
        return lambda value: any(_json_equal(value, option) for option in options)
    if keyword == "minimum":
        return lambda value: not _is_number(value) or not value < arg  # type: ignore[operator]
    if keyword == "exclusiveMinimum":
        return lambda value: not _is_number(value) or not value <= arg  # type: ignore[operator]
    if keyword == "pattern":
        search = re.compile(arg).search
        return lambda value: not isinstance(value, str) or search(value) is not None
    if keyword == "minItems":
        return lambda value: not isinstance(value, list) or len(value) >= arg
    if keyword == "maxItems":
        return lambda value: not isinstance(value, list) or len(value) <= arg
    raise AssertionError(keyword)


# --------------------------------------------------------------------------- #
# Wording
# --------------------------------------------------------------------------- #


_PLAIN = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*")


def _show(value: object, limit: int = 60) -> str:
    """A value as it would be written in (flow-style) YAML, shortened to about ``limit``."""
    text = _flow(value, nested=False)
    if len(text) <= limit:
        return text
    if isinstance(value, str):
        return repr(value[: limit - 5] + "...")
    return text[: limit - 3] + "..."


def _flow(value: object, nested: bool) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        plain = nested and _PLAIN.fullmatch(value) and value not in ("null", "true", "false")
        return value if plain else repr(value)
    if isinstance(value, dict):
        items = (f"{_flow(k, True)}: {_flow(v, True)}" for k, v in value.items())
        return "{" + ", ".join(items) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_flow(v, True) for v in value) + "]"
    return repr(value)


def _or(parts: list[str]) -> str:
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " or " + parts[-1]


def _type_phrase(name: str, schema: Schema) -> str:
    noun = {"null": "null", "boolean": "true or false", "integer": "an integer",
            "number": "a number", "string": "a string", "object": "a mapping",
            "array": "a list"}[name]
    if name in ("integer", "number"):
        if "minimum" in schema:
            noun += f" >= {_show(schema['minimum'])}"
        if "exclusiveMinimum" in schema:
            noun += f" > {_show(schema['exclusiveMinimum'])}"
    if name == "string" and "pattern" in schema:
        noun += f" matching {schema['pattern']}"
    if name == "array":
        low, high = schema.get("minItems"), schema.get("maxItems")
        if low is not None and low == high:
            noun += f" of {low} items"
        elif low is not None and high is not None:
            noun += f" of {low} to {high} items"
        elif low is not None:
            noun += f" of at least {low} items"
        elif high is not None:
            noun += f" of at most {high} items"
    return noun


def _hint_message(error: str | Mapping[str, str] | None, keywords: list[str]) -> str | None:
    """The ``x-error`` text in force for a failure of ``keywords``, if any."""
    if isinstance(error, str):
        return error
    if error is not None:
        return next((error[k] for k in keywords if k in error), None)
    return None


def _fill(template: str, value: object, path: Path) -> str:
    fields = {"value": _show(value), "key": str(path[-1]) if path else "",
              "path": format_path(path)}
    return _TEMPLATE_FIELD.sub(lambda m: fields[m.group(1)], template)


def _error(source: SourceMap, message: str, path: Path, *, at_key: bool = False,
           field: Path | None = None) -> GraphError:
    location = source.key(path) if at_key else source.value(path)
    return GraphError(message, location, format_path(path if field is None else field))


# --------------------------------------------------------------------------- #
# Compilation
# --------------------------------------------------------------------------- #


def _resolve(root: Schema, ref: str) -> Schema | bool:
    if not ref.startswith("#"):
        raise ValueError(f"only local '$ref's ('#/...') are supported, not {ref!r}")
    target: Any = root
    for part in ref[1:].split("/")[1:]:
        target = target[part.replace("~1", "/").replace("~0", "~")]
    return target


class _Compiled:
    """One (audited) schema dict, compiled into predicates and error reporters."""

    def __init__(self, root: Schema):
        self.root = root
        self._tests: dict[int, Test] = {}
        self._compiling: set[int] = set()
        self._nodes: dict[tuple[int, int, int], _Node] = {}
        self._expected: dict[int, str] = {}
        self.top = self.node(root, None, None)

    def resolve(self, ref: str) -> Schema | bool:
        return _resolve(self.root, ref)

    # -- validity predicates ------------------------------------------------

    def test(self, schema: Schema | bool) -> Test:
        """The predicate "``value`` is valid against ``schema``"."""
        if schema is True:
            return _always
        if schema is False:
            return _never
        key = id(schema)
        test = self._tests.get(key)
        if test is not None:
            return test
        if key in self._compiling:  # a recursive schema: bind late
            tests = self._tests
            return lambda value: tests[key](value)
        self._compiling.add(key)
        try:
            test = self._compile_test(schema)
        finally:
            self._compiling.discard(key)
        self._tests[key] = test
        return test

    def _compile_test(self, schema: Schema) -> Test:
        types = _types(schema) if "type" in schema else None
        only = types[0] if types is not None and len(types) == 1 else None
        tests: list[Test] = []
        has_object = any(k in schema for k in _OBJECT_KEYWORDS)
        if only == "string" and "pattern" in schema:  # type and pattern in one
            search = re.compile(schema["pattern"]).search
            tests.append(lambda value: isinstance(value, str) and search(value) is not None)
            folded = {"type", "pattern"}
        elif only == "object" and has_object:  # the object test checks the type
            folded = {"type"}
        else:
            folded = set()
        tests += [_keyword_test(k, schema[k]) for k in _VALUE_KEYWORDS
                  if k in schema and k not in folded]
        if "$ref" in schema:
            tests.append(self.test(self.resolve(schema["$ref"])))
        if has_object:
            tests.append(self._object_test(schema, need_dict=only == "object"))
        if "items" in schema:
            item = self.test(schema["items"])
            if item is not _always:
                tests.append(lambda value: not isinstance(value, list) or all(item(v) for v in value))
        for keyword in _ALTERNATIVES:
            if keyword in schema:
                tests.append(self._alternatives_test(keyword, schema[keyword]))
        return _all(tests)

    def _object_test(self, schema: Schema, need_dict: bool) -> Test:
        def sub(sub_schema: Schema | bool) -> Test | None:
            test = self.test(sub_schema)
            return None if test is _always else test
        required = tuple(schema.get("required", ()))
        properties = {name: sub(s) for name, s in schema.get("properties", {}).items()}
        extra = sub(schema.get("additionalProperties", True))
        names = sub(schema["propertyNames"]) if "propertyNames" in schema else None

        def object_test(value: object) -> bool:
            if not isinstance(value, dict):
                return not need_dict
            for name in required:
                if name not in value:
                    return False
            if names is not None:
                for key in value:
                    if not names(key):
                        return False
            if properties:
                for key, item in value.items():
                    test = properties.get(key, extra)
                    if test is not None and not test(item):
                        return False
            elif extra is not None:
                for item in value.values():
                    if not extra(item):
                        return False
            return True
        return object_test

    def _alternatives_test(self, keyword: str, branches: list[Schema | bool]) -> Test:
        tests = [self.test(branch) for branch in branches]
        accepts = [self.type_names(branch) for branch in branches]
        # Exact Python type of the value -> the branches whose ``type`` may accept it.
        table = {cls: tuple(test for test, names in zip(tests, accepts)
                            if names is None or any(cls in _TYPE_CLASSES[n] for n in names))
                 for cls in _CLASSES}
        every = tuple(tests)
        if keyword == "anyOf":
            def any_of(value: object) -> bool:
                for test in table.get(type(value), every):
                    if test(value):
                        return True
                return False
            return any_of

        def one_of(value: object) -> bool:
            candidates = table.get(type(value), every)
            if len(candidates) == 1:
                return candidates[0](value)
            passed = False
            for test in candidates:
                if test(value):
                    if passed:
                        return False
                    passed = True
            return passed
        return one_of

    def type_names(self, schema: Schema | bool) -> list[str] | None:
        """The ``type`` of ``schema``, following ``$ref``; None if it has none."""
        seen: set[int] = set()
        while isinstance(schema, Mapping):
            if "type" in schema:
                return _types(schema)
            if "$ref" not in schema or id(schema) in seen:
                break
            seen.add(id(schema))
            schema = self.resolve(schema["$ref"])
        return [] if schema is False else None

    # -- error reporters ----------------------------------------------------

    def node(self, schema: Schema | bool, error: Any, name: str | None) -> _Node:
        """The reporter of ``schema`` applied under the outer hints ``error`` and ``name``."""
        if isinstance(schema, Mapping):  # the outer hints win
            error = error if error is not None else schema.get("x-error")
            name = name if name is not None else schema.get("x-name")
        key = (id(schema), id(error), id(name))
        node = self._nodes.get(key)
        if node is None:
            node = self._nodes[key] = _Node(self, schema, error, name)
            node.link()  # after registering it: schemas can be recursive
        return node

    def expected(self, schema: Schema | bool) -> str:
        """What ``schema`` accepts, in words: 'an integer >= 1 or null'."""
        if isinstance(schema, bool):
            return "anything" if schema else "nothing"
        text = self._expected.get(id(schema))
        if text is None:
            text = self._expected[id(schema)] = self._describe(schema)
        return text

    def _describe(self, schema: Schema) -> str:
        if "const" in schema:
            return f"exactly {_show(schema['const'])}"
        if "enum" in schema:
            return "one of " + ", ".join(_show(v) for v in schema["enum"])
        types = _types(schema)
        if not types and "pattern" in schema:
            types = ["string"]
        if not types and ("minimum" in schema or "exclusiveMinimum" in schema):
            types = ["number"]
        if types:
            return _or([_type_phrase(t, schema) for t in types])
        if "$ref" in schema:
            return self.expected(self.resolve(schema["$ref"]))
        for keyword in _ALTERNATIVES:
            if keyword in schema:
                return _or([self.expected(branch) for branch in schema[keyword]])
        return schema.get("description", "valid")


class _Alternatives:
    """A ``oneOf``/``anyOf`` as seen by a reporter."""

    __slots__ = ("keyword", "branches", "nodes", "gates")

    def __init__(self, compiled: _Compiled, keyword: str, branches: list[Schema | bool],
                 error: Any, name: str | None):
        self.keyword = keyword
        self.branches = branches
        self.nodes = [compiled.node(branch, error, name) for branch in branches]
        self.gates = []  # whether the ``type`` of each branch admits a value
        for branch in branches:
            names = compiled.type_names(branch)
            self.gates.append(_always if names is None else _type_test(names))


class _Node:
    """The error reporter of one schema under the ``x-error``/``x-name`` in force."""

    __slots__ = ("compiled", "schema", "valid", "error", "name", "ref", "checks", "required",
                 "properties", "allowed", "extra", "names", "items", "alternatives")

    def __init__(self, compiled: _Compiled, schema: Schema | bool, error: Any,
                 name: str | None):
        self.compiled = compiled
        self.schema = schema
        self.valid = compiled.test(schema)
        self.error = error
        self.name = name

    def link(self) -> None:
        c, schema = self.compiled, self.schema
        self.ref: _Node | None = None
        self.checks: list[tuple[str, Test]] = []
        self.required: list[str] = []
        self.properties: dict[str, _Node] = {}
        self.allowed: list[str] = []
        self.extra: _Node | None = None  # None: additional properties are not allowed
        self.names: _Node | None = None
        self.items: _Node | None = None
        self.alternatives: list[_Alternatives] = []
        if isinstance(schema, bool):
            return
        if "$ref" in schema:
            self.ref = c.node(c.resolve(schema["$ref"]), self.error, self.name)
        self.checks = [(k, _keyword_test(k, schema[k])) for k in _VALUE_KEYWORDS if k in schema]
        self.required = list(schema.get("required", []))
        properties = schema.get("properties", {})
        self.properties = {key: c.node(sub, None, None) for key, sub in properties.items()}
        self.allowed = list(properties)
        extra = schema.get("additionalProperties", True)
        self.extra = None if extra is False else c.node(extra, None, None)
        if "propertyNames" in schema:
            self.names = c.node(schema["propertyNames"], None, None)
        if "items" in schema:
            self.items = c.node(schema["items"], None, None)
        self.alternatives = [_Alternatives(c, k, schema[k], self.error, self.name)
                             for k in _ALTERNATIVES if k in schema]

    def _label(self, value: object, path: Path, at_key: bool) -> str:
        """How to name a value as the subject of a sentence."""
        if at_key:
            return "the name"
        if self.name:
            return _fill(self.name, value, path)
        if not path:
            return "the document"
        last = path[-1]
        if isinstance(last, int):
            return f"item {last} of '{format_path(path[:-1])}'" if path[:-1] else f"item {last}"
        return f"'{last}'"

    def errors(self, value: object, path: Path, at_key: bool,
               source: SourceMap) -> list[GraphError]:
        """Every way ``value`` (at ``path``) violates the schema; [] if it is valid."""
        if self.valid(value):
            return []
        if self.schema is False:
            return [_error(source, f"{self._label(value, path, at_key)} is not allowed here",
                           path, at_key=at_key)]
        errors: list[GraphError] = []
        if self.ref is not None:
            errors += self.ref.errors(value, path, at_key, source)
        failed = [keyword for keyword, check in self.checks if not check(value)]
        if failed:
            message = _hint_message(self.error, failed)
            if message is None:
                message = (f"{self._label(value, path, at_key)} must be "
                           f"{self.compiled.expected(self.schema)}, got {_show(value)}")
            else:
                message = _fill(message, value, path)
            errors.append(_error(source, message, path, at_key=at_key))
        if isinstance(value, dict):
            errors += self._object_errors(value, path, source)
        if isinstance(value, list) and self.items is not None:
            for i, item in enumerate(value):
                errors += self.items.errors(item, path + (i,), False, source)
        for alternatives in self.alternatives:
            errors += self._alternatives_errors(alternatives, value, path, at_key, source)
        return errors

    def _object_errors(self, value: dict[Any, Any], path: Path,
                       source: SourceMap) -> list[GraphError]:
        errors: list[GraphError] = []

        def where() -> str:  # built only when there is an error: formatting a value is costly
            return _fill(self.name, value, path) if self.name else (
                f"'{format_path(path)}'" if path else "the document")
        for name in self.required:
            if name not in value:
                errors.append(_error(source, f"missing required field '{name}' in {where()}",
                                     path, field=path + (name,)))
        for key, item in value.items():
            child = path + (key,)
            if self.names is not None:
                errors += self.names.errors(key, child, True, source)
            node = self.properties.get(key)
            if node is not None:
                errors += node.errors(item, child, False, source)
            elif self.extra is None:
                errors.append(_error(source, _unknown(key, where(), self.allowed), child,
                                     at_key=True))
            else:
                errors += self.extra.errors(item, child, False, source)
        return errors

    def _alternatives_errors(self, alternatives: _Alternatives, value: object, path: Path,
                             at_key: bool, source: SourceMap) -> list[GraphError]:
        keyword, nodes = alternatives.keyword, alternatives.nodes
        passed = sum(1 for node in nodes if node.valid(value))
        if passed == 1 or (passed > 1 and keyword == "anyOf"):
            return []
        label = self._label(value, path, at_key)
        expected = self.compiled.expected
        if passed > 1:
            return [_error(source, f"{label} matches more than one of the allowed forms "
                                   f"({_or([expected(b) for b in alternatives.branches])})",
                           path, at_key=at_key)]
        typed = [node for node, gate in zip(nodes, alternatives.gates) if gate(value)]
        if len(typed) == 1:
            return typed[0].errors(value, path, at_key, source)
        message = _hint_message(self.error, [keyword])
        if message is None:
            message = (f"{label} must be {_or([expected(b) for b in alternatives.branches])}, "
                       f"got {_show(value)}")
        else:
            message = _fill(message, value, path)
        return [_error(source, message, path, at_key=at_key)]


def _unknown(key: object, where: str, allowed: list[str]) -> str:
    message = f"unknown field {_show(key)} in {where}"
    if not allowed:
        return message + " (no fields are allowed here)"
    message += f" (expected one of: {', '.join(allowed)})"
    close = difflib.get_close_matches(str(key), allowed, n=1)
    if not close:
        close = [name for name in allowed if name.lower() == str(key).lower()][:1]
    return message + (f"; did you mean '{close[0]}'?" if close else "")


# --------------------------------------------------------------------------- #
# Schema audit and public API
# --------------------------------------------------------------------------- #


def _audit(root: Schema) -> None:
    """Refuse schemas using keywords the checker does not implement."""

    def visit(schema: Any, where: str) -> None:
        if isinstance(schema, bool):
            return
        if not isinstance(schema, Mapping):
            raise ValueError(f"{where}: a schema must be an object or a boolean")
        unknown = sorted(set(schema) - _SUPPORTED)
        if unknown:
            raise ValueError(f"{where}: keyword(s) {', '.join(unknown)} not supported by "
                             "flowgraph.schema; implement them there first")
        for name in _types(schema):
            if name not in _TYPES:
                raise ValueError(f"{where}: unknown type {name!r}")
        if "$ref" in schema:
            try:
                target = _resolve(root, schema["$ref"])
            except (KeyError, TypeError, IndexError) as exc:
                raise ValueError(f"{where}: cannot resolve $ref {schema['$ref']!r}") from exc
            if not isinstance(target, (bool, Mapping)):
                raise ValueError(f"{where}: $ref {schema['$ref']!r} is not a schema")
        error = schema.get("x-error")
        if isinstance(error, Mapping):
            bad = sorted(set(error) - set(_VALUE_KEYWORDS) - set(_ALTERNATIVES))
            if bad:
                raise ValueError(f"{where}: x-error keys {', '.join(bad)} are not keywords")
        elif error is not None and not isinstance(error, str):
            raise ValueError(f"{where}: x-error must be a string or an object")
        if "pattern" in schema:
            re.compile(schema["pattern"])
        for keyword in ("properties", "$defs"):
            for name, sub in schema.get(keyword, {}).items():
                visit(sub, f"{where}/{keyword}/{name}")
        for keyword in ("additionalProperties", "propertyNames", "items"):
            if keyword in schema:
                visit(schema[keyword], f"{where}/{keyword}")
        for keyword in ("minItems", "maxItems"):
            if keyword in schema and not (isinstance(schema[keyword], int) and schema[keyword] >= 0):
                raise ValueError(f"{where}: {keyword} must be an integer >= 0")
        for keyword in _ALTERNATIVES:
            for i, sub in enumerate(schema.get(keyword, [])):
                visit(sub, f"{where}/{keyword}/{i}")

    visit(root, "#")


# id(schema) -> (schema, its repr when compiled, compiled form).  Holding the
# schema keeps its id from being reused; the repr notices edits in place.
_COMPILED: dict[int, tuple[Schema, str, _Compiled]] = {}
_COMPILED_MAX = 32


def _compile(schema: Schema) -> _Compiled:
    """``schema`` audited and compiled, from the cache when it is unchanged."""
    fingerprint = repr(schema)
    cached = _COMPILED.get(id(schema))
    if cached is not None and cached[0] is schema and cached[1] == fingerprint:
        return cached[2]
    _audit(schema)
    compiled = _Compiled(schema)
    while len(_COMPILED) >= _COMPILED_MAX:
        del _COMPILED[next(iter(_COMPILED))]
    _COMPILED[id(schema)] = (schema, fingerprint, compiled)
    return compiled


def _load_schema() -> dict[str, Any]:
    text = resources.files(__package__).joinpath("graph.schema.json").read_text(encoding="utf-8")
    schema: dict[str, Any] = json.loads(text)
    _compile(schema)  # audits it too
    return schema


#: The graph file format, as shipped in ``flowgraph/graph.schema.json``.
GRAPH_SCHEMA: dict[str, Any] = _load_schema()


def schema_errors(data: object, source: SourceMap, *,
                  schema: Schema | None = None) -> list[GraphError]:
    """Every way ``data`` violates the graph file format, in document order.

    ``source`` (from :func:`flowgraph.yamlsource.parse_yaml`) places each error;
    pass ``SourceMap(filename)`` for data that did not come from YAML.  An empty
    list means the data is valid.  ``schema`` replaces :data:`GRAPH_SCHEMA`
    (for tests and tools); it must use the same keyword subset.
    """
    errors = _compile(GRAPH_SCHEMA if schema is None else schema).top.errors(
        data, (), False, source)
    if not errors:
        return []
    unique = list(dict.fromkeys((e.message, e.location, e.field) for e in errors))
    unique.sort(key=lambda e: (e[1].line, e[1].col))
    return [GraphError(message, location, field) for message, location, field in unique]
