"""YAML text to plain data, remembering where every value was written.

Design
------
A document takes one of two roads.

**The fast road** (PyYAML built with libyaml, and text without ``&`` and ``!``,
the same documents the slow road gives libyaml's composer): libyaml's C parser
hands over its *events* and this module builds the plain values straight from them
(:func:`_build_fast`), keeping no node tree and no marks at all.  It takes only
documents of plain data: no alias, no merge key, no duplicate or non-string key,
no number too long to read, nested less than ``_FAST_DEPTH`` deep, one document,
no syntax error.  Whatever else it meets, it drops what it built and the document
takes the slow road, which finds and words the problem; so the fast road never
decides an outcome or a message, it only skips work.  It reads a big generated
file nearly three times faster than the slow road, and without its node tree
(half a gigabyte at 100,000 graph nodes).

**The slow road** (everything else) runs in two stages:

1. **Composition** by PyYAML's safe machinery (:class:`yaml.SafeLoader`'s
   reader, scanner, parser and composer) into a tree of ``yaml.Node`` objects,
   each carrying its start mark.  Aliases become shared nodes, so composing an
   "alias bomb" is cheap.  Our loader subclass changes two things:

   * scalars are resolved with the **YAML 1.2 core schema** (JSON-like) rather
     than PyYAML's YAML 1.1 rules: only ``true``/``false`` are booleans (``on``,
     ``yes``, ``no`` ... stay strings, so they can be node ids or port names),
     ``1e3`` is a float, ``0o17``/``0x1F`` are integers, ``1_000`` and
     ``12:30`` are strings, and dates are **not** turned into ``datetime``
     objects (they stay strings);
   * the place where each alias (``*name``) is *used* is recorded, so the
     location of a value reached through an alias is the alias, not the anchor.

   Documents without ``&`` and ``!`` are composed by libyaml's C composer (same
   tree, four times faster); any problem it meets is composed again by the
   Python one, whose messages the errors carry.

2. **Construction** of plain values by this module (PyYAML's constructors are
   not used at all): ``dict`` (string keys only), ``list``, ``str``, ``int``,
   ``float``, ``bool`` and ``None``.  Construction collects *every* problem it
   finds, and raises them together as one :class:`GraphValidationError`:

   * any tag other than the standard ones for those types (``!!python/...``,
     ``!foo``, ``!!timestamp``, ``!!binary``, ``!!set`` ...) is refused;
   * duplicate mapping keys (PyYAML would silently keep the last one);
   * keys that are not strings (``1: x``, ``true: x``, ``[a]: x``);
   * a document expanding to more than ``max_nodes`` values (alias bombs), and
     values that contain themselves through an alias.

   Merge keys (``<<: *base`` or ``<<: [*a, *b]``) **are supported** with the
   usual YAML 1.1 semantics: keys written in the mapping itself win over merged
   ones, and earlier merged mappings win over later ones.  Overriding a merged
   key is not a duplicate; writing the same key twice in one mapping is.

Both roads resolve scalars by the same rules: :func:`_plain` applies the slow
road's resolver patterns in the resolver's order, and the same conversions.

Locations are kept out of the data: the caller gets the plain value and a
:class:`SourceMap` that answers "where is the value at path ``(nodes, b, in,
x)``?" and "where is the *key* of that value?" by walking the node tree.  After
the fast road the map holds only the text, and has libyaml compose the tree the
first time a location is asked for, that is when there is an error to place: a
file without errors never has one, and one with errors is placed by the same tree
as before.  After the slow road the map holds the tree the data was built from.
Syntax errors are necessarily reported one at a time (PyYAML stops at the
first).  All lines and columns are 1-based.
"""
from __future__ import annotations

import re
from typing import Any, NoReturn, Union

import yaml
from yaml.composer import ComposerError
from yaml.error import Mark, MarkedYAMLError
from yaml.events import (
    AliasEvent,
    DocumentEndEvent,
    MappingEndEvent,
    MappingStartEvent,
    ScalarEvent,
    SequenceEndEvent,
    SequenceStartEvent,
    StreamEndEvent,
)
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode
from yaml.reader import ReaderError

from .errors import GraphError, GraphValidationError, Location

__all__ = ["MAX_NODES", "SourceMap", "format_path", "parse_yaml"]

#: Default cap on the number of values a document may expand to.
MAX_NODES = 1_000_000

PathElement = Union[str, int]
Path = tuple[PathElement, ...]

_STD = "tag:yaml.org,2002:"
_STR, _INT, _FLOAT, _BOOL, _NULL = (_STD + t for t in ("str", "int", "float", "bool", "null"))
_SEQ, _MAP, _MERGE = _STD + "seq", _STD + "map", _STD + "merge"

# YAML 1.2 core schema (https://yaml.org/spec/1.2.2/#1032-tag-resolution).
_NULL_RE = re.compile(r"(?:~|null|Null|NULL)?\Z")
_BOOL_RE = re.compile(r"(?:true|True|TRUE|false|False|FALSE)\Z")
_INT_RE = re.compile(r"(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)\Z")
_FLOAT_RE = re.compile(
    r"(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))\Z"
)
_MERGE_RE = re.compile(r"<<\Z")
_KEY_KINDS = {_NULL: "null", _BOOL: "boolean", _INT: "integer", _FLOAT: "number"}


def format_path(path: Path) -> str:
    """Render a path as the dotted ``field`` of an error: ``nodes.b.in.x``, ``a.list[2].b``."""
    out = ""
    for element in path:
        if isinstance(element, int) and not isinstance(element, bool):
            out += f"[{element}]"
        else:
            out += f".{element}" if out else str(element)
    return out


def _location(filename: str, mark: Mark) -> Location:
    return Location(filename, mark.line + 1, mark.column + 1)


def _show_tag(tag: str) -> str:
    return "!!" + tag[len(_STD):] if tag.startswith(_STD) else tag


# --------------------------------------------------------------------------- #
# Stage 1: composition
# --------------------------------------------------------------------------- #


class _Loader(yaml.SafeLoader):
    """SafeLoader's reader/scanner/parser/composer with YAML 1.2 core resolution.

    Only :meth:`get_node` and friends are used; PyYAML's constructors never run.
    """

    # Replaces (does not extend) SafeLoader's YAML 1.1 implicit resolvers.
    yaml_implicit_resolvers: dict[Any, list[tuple[str, re.Pattern[str]]]] = {}

    def __init__(self, stream: str):
        super().__init__(stream)
        # (id(parent node), item index for sequences | id(key node) for mappings)
        # -> mark of the alias written there.
        self.alias_marks: dict[tuple[int, int], Mark] = {}

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        event = self.peek_event()
        if isinstance(event, AliasEvent):
            node = super().compose_node(parent, index)
            if parent is not None and index is not None:
                slot = index if isinstance(index, int) else id(index)
                self.alias_marks[(id(parent), slot)] = event.start_mark
            return node
        anchor = getattr(event, "anchor", None)
        if anchor is not None and anchor in self.anchors:
            first = self.anchors[anchor].start_mark
            raise ComposerError(
                None, None,
                f"anchor '&{anchor}' is already defined at line {first.line + 1}",
                event.start_mark,
            )
        if isinstance(event, ScalarEvent) and event.tag == "!":
            event.tag = _STR  # YAML spec: '!' makes a scalar a string (PyYAML resolves it)
        return super().compose_node(parent, index)


for _tag, _regexp in ((_NULL, _NULL_RE), (_BOOL, _BOOL_RE), (_INT, _INT_RE),
                      (_FLOAT, _FLOAT_RE), (_MERGE, _MERGE_RE)):
    _Loader.add_implicit_resolver(_tag, _regexp, None)


if getattr(yaml, "__with_libyaml__", False):
    from yaml.cyaml import CParser as _CParser

    class _FastLoader(_CParser, yaml.resolver.BaseResolver):
        """libyaml's scanner, parser and composer (C) with the same YAML 1.2 core resolution.

        Used for documents without anchors or tags (``&`` and ``!`` absent), where it composes the
        same node tree, marks included, four times faster than the pure-Python composer; the
        others take :class:`_Loader`, which records where aliases are used and refuses duplicate
        anchors with a better message.  It also composes, on demand, the tree of a
        :class:`SourceMap` whose data came by the fast road (:class:`_Locator`).
        """

        yaml_implicit_resolvers = _Loader.yaml_implicit_resolvers

        def __init__(self, stream: str):
            _CParser.__init__(self, stream)
            yaml.resolver.BaseResolver.__init__(self)
            self.alias_marks: dict[tuple[int, int], Mark] = {}

    class _Locator(_FastLoader):
        """:class:`_FastLoader` for a tree that only places values: no tag is resolved.

        Locating reads shapes, keys' text, marks and scalars' text and style, never tags, and
        PyYAML's resolver (Python, called for every node) is nearly half of the composing time.
        """

        def resolve(self, kind: Any, value: Any, implicit: Any) -> str:
            return ""
else:  # pragma: no cover - PyYAML built without libyaml
    _CParser = None  # type: ignore[assignment,misc]
    _FastLoader = None  # type: ignore[assignment,misc]
    _Locator = None  # type: ignore[assignment,misc]


# --------------------------------------------------------------------------- #
# The fast road: libyaml's events to plain values
# --------------------------------------------------------------------------- #

#: Deeper documents take the slow road, whose recursive construction decides whether they are
#: too deep (it fails near 500 levels with Python's default recursion limit); graph files are
#: rarely ten deep.
_FAST_DEPTH = 100


class _SlowRoad(Exception):
    """Raised by :func:`_plain` and :func:`_build_fast`: the slow road must take this document."""


_NOTHING = object()     # no pending key; no document


def _int_value(text: str) -> int:
    if text.startswith(("0o", "0x")):
        return int(text[2:], 8 if text[1] == "o" else 16)
    return int(text)


def _float_value(text: str) -> float:
    if text.startswith(("0o", "0x")):
        return float(int(text[2:], 8 if text[1] == "o" else 16))
    return float(text.lower().replace(".inf", "inf").replace(".nan", "nan"))


def _plain(text: str) -> object:
    """The value of an untagged plain scalar: what the slow road's resolver and constructor give.

    The resolver tries its patterns in the order they are registered below (null, bool, int,
    float, merge); a merge key's ``<<`` is the string ``"<<"`` as a value.  Raises
    :class:`_SlowRoad` for a number Python refuses to read (the slow road words the error).
    """
    if _NULL_RE.match(text):
        return None
    if _BOOL_RE.match(text):
        return text.lower() == "true"
    try:
        if _INT_RE.match(text):
            return _int_value(text)
        if _FLOAT_RE.match(text):
            return _float_value(text)
    except ValueError:      # e.g. more digits than int() accepts
        raise _SlowRoad from None
    return text


def _build_fast(text: str, max_nodes: int) -> object:
    """The document's plain value built from libyaml's events, ``_NOTHING`` for no document.

    Raises :class:`_SlowRoad` at anything but plain data (see the module's docstring).  One
    loop over the events with a stack of the open collections, not a recursion, and no marks:
    this is the load time of big generated files.  Scalars' values are looked up in a table of
    the text already seen, which reads each distinct scalar once and makes equal keys and values
    one object (a big file repeats ``type``, ``params``, ``in``, its node types ...).

    Only text without ``&`` and ``!`` comes here, the documents :func:`_compose` gives libyaml
    too: so the fast road accepts exactly what the slow one does (libyaml takes a tab or a
    ``?`` in a flow mapping that PyYAML's Python parser refuses), and no event has an anchor
    or a tag.
    """
    if _CParser is None or "&" in text or "!" in text:
        raise _SlowRoad
    try:
        parser = _CParser(text)
    except UnicodeError:            # text with lone surrogates
        raise _SlowRoad from None
    get = parser.get_event
    scalar, map_start, map_end = ScalarEvent, MappingStartEvent, MappingEndEvent
    seq_start, seq_end = SequenceStartEvent, SequenceEndEvent
    try:
        get()                                            # StreamStartEvent
        if type(get()) is StreamEndEvent:                # else DocumentStartEvent
            return _NOTHING
        top: list[object] = []   # holds the root; ``cur`` is the innermost open collection
        cur: Any = top
        in_map = False
        key: Any = _NOTHING      # in a mapping: its key waiting for a value, or _NOTHING
        stack: list[Any] = []
        push, pop = stack.append, stack.pop
        values: dict[str, object] = {}   # plain scalar's text -> value
        keys: dict[str, str] = {}        # plain key's text -> key (checked to be a string)
        count = 0
        while True:
            event = get()
            kind = type(event)
            if kind is scalar:
                value = event.value
                plain = event.implicit[0]        # else quoted, or a block scalar: a string
                if in_map and key is _NOTHING:
                    if plain:
                        found = keys.get(value)
                        if found is None:
                            # a merge key, or a key that is no string (1:, true:, null:)
                            if value == "<<" or type(_plain(value)) is not str:
                                raise _SlowRoad
                            found = keys[value] = value
                        value = found
                    if value in cur:                     # a duplicate key
                        raise _SlowRoad
                    key = value
                    continue
                if plain:
                    found = values.get(value, _NOTHING)
                    if found is _NOTHING:
                        found = values[value] = _plain(value)
                    value = found
                count += 1
                if in_map:
                    cur[key] = value
                    key = _NOTHING
                else:
                    cur.append(value)
            elif kind is map_start or kind is seq_start:
                if len(stack) >= _FAST_DEPTH:
                    raise _SlowRoad
                new: Any = {} if kind is map_start else []
                count += 1
                if in_map:
                    if key is _NOTHING:                  # a collection used as a key
                        raise _SlowRoad
                    cur[key] = new
                    key = _NOTHING
                else:
                    cur.append(new)
                push(cur)
                cur, in_map = new, kind is map_start
            elif kind is map_end or kind is seq_end:
                cur = pop()
                in_map = type(cur) is dict
            elif kind is DocumentEndEvent:
                break
            else:                                        # an alias
                raise _SlowRoad
        if type(get()) is not StreamEndEvent or count > max_nodes:   # a second document; too big
            raise _SlowRoad
        return top[0]
    except yaml.YAMLError:                               # a syntax error
        raise _SlowRoad from None
    finally:
        parser.dispose()


def _compose(text: str, filename: str, fast: bool) -> tuple[Node | None, dict[tuple[int, int], Mark]]:
    """The document's node tree and the marks of its aliases' uses; syntax errors raised located.

    libyaml composes documents without anchors or tags; any problem it meets is composed again
    by PyYAML's own composer, whose messages (and ours about anchors) the errors then carry.
    """
    use_c = fast and _FastLoader is not None and "&" not in text and "!" not in text
    try:
        loader = _FastLoader(text) if use_c else _Loader(text)
    except ReaderError as exc:
        _reader_error(filename, text, exc)
    try:
        try:
            root = loader.get_node() if loader.check_node() else None
            if loader.check_node():
                if use_c:
                    return _compose(text, filename, fast=False)
                mark = loader.peek_event().start_mark
                _raise(filename, "a graph file must hold a single YAML document, but a "
                       "second one starts here", mark.line + 1, mark.column + 1)
        except (ReaderError, MarkedYAMLError, RecursionError):
            if use_c:
                return _compose(text, filename, fast=False)
            raise
        return root, loader.alias_marks
    except ReaderError as exc:
        _reader_error(filename, text, exc)
    except MarkedYAMLError as exc:
        _syntax_error(filename, exc)
    except RecursionError:
        _raise(filename, "could not parse YAML: the document is nested too deeply")
    finally:
        loader.dispose()


# --------------------------------------------------------------------------- #
# Source map
# --------------------------------------------------------------------------- #

# A mapping's entries after merging: key -> (key node, value node, mapping node
# the entry is written in -- differs from the mapping itself for merged keys).
_Entries = dict[str, tuple[Node, Node, MappingNode]]


class SourceMap:
    """Where each value (and each mapping key) of a parsed document stands.

    Paths are tuples of mapping keys and sequence indices from the root, e.g.
    ``("nodes", "b", "in", "x")``.  A ``SourceMap("f.yaml")`` without a node
    tree is valid too: every location is then ``Location("f.yaml", 0, 0)``.

    With ``compose=True`` (what :func:`parse_yaml` gives after the fast road), the
    map holds only ``text`` and composes its tree when a location is first asked
    for: a document of plain data, whose mappings' entries are their keys as
    written (no merge, no duplicate), indexed on the way down.
    """

    def __init__(
        self,
        filename: str = "<graph>",
        root: Node | None = None,
        *,
        entries: dict[int, _Entries] | None = None,
        alias_marks: dict[tuple[int, int], Mark] | None = None,
        text: str | None = None,
        compose: bool = False,
    ):
        self.filename = filename
        self._text = text             # for marks without a buffer (libyaml's), and to compose
        self._root = root
        self._entries: dict[int, _Entries] = entries if entries is not None else {}
        self._alias_marks = alias_marks if alias_marks is not None else {}
        self._compose = compose and root is None and text is not None and _Locator is not None

    def _tree(self) -> Node | None:
        """The root of the node tree; composed now if the map was made with ``compose=True``."""
        if self._compose:
            loader = _Locator(self._text)
            try:
                root = loader.get_single_node()
            except (yaml.YAMLError, RecursionError):  # pragma: no cover - the fast road read it
                root = None
            finally:
                loader.dispose()
            # set before the flag drops: another thread asking meanwhile composes too, never
            # finds no tree
            self._root, self._compose = root, False
        return self._root

    def value(self, path: Path) -> Location:
        """Location of the value at ``path``.

        Falls back to the nearest ancestor that exists, then to
        ``Location(filename, 0, 0)``.
        """
        root = self._tree()
        if root is None:
            return Location(self.filename, 0, 0)
        node, mark = root, root.start_mark
        for element in path:
            step = self._child(node, element)
            if step is None:
                break
            _key, node, mark = step
        return _location(self.filename, mark)

    def key(self, path: Path) -> Location:
        """Location of the mapping *key* whose value is at ``path``.

        Use it for errors about the key itself ("unknown field", "duplicate
        key").  Falls back to :meth:`value` when there is no such key (the root,
        a sequence item, or a path that does not exist).
        """
        root = self._tree()
        if root is None or not path:
            return self.value(path)
        node: Node = root
        for element in path[:-1]:
            step = self._child(node, element)
            if step is None:
                return self.value(path)
            node = step[1]
        step = self._child(node, path[-1])
        if step is None or step[0] is None:
            return self.value(path)
        return _location(self.filename, step[0].start_mark)

    def inside(self, path: Path, offset: int) -> Location:
        """Location of character ``offset`` of the string written at ``path``.

        Exact for a one-line plain or quoted scalar that is written as it reads
        (no escapes); otherwise the location of the value itself.  Used to point
        at the place of an error inside a formula.
        """
        where = self.value(path)
        node = self._tree()
        for element in path:
            step = self._child(node, element) if node is not None else None
            if step is None:
                return where
            node = step[1]
        if not isinstance(node, ScalarNode) or node.start_mark.line != node.end_mark.line:
            return where
        buffer = getattr(node.start_mark, "buffer", None)
        if buffer:
            raw = buffer[node.start_mark.pointer:node.end_mark.pointer]
        elif self._text is not None:
            raw = self._text[node.start_mark.index:node.end_mark.index]
        else:
            return where
        quoted = node.style in ("'", '"')
        text = raw[1:-1] if quoted else raw
        if text != node.value or where.line != node.start_mark.line + 1 or not 0 <= offset <= len(text):
            return where          # escapes, or reached through an alias: no exact mapping
        return Location(self.filename, where.line, where.col + offset + (1 if quoted else 0))

    def _child(self, node: Node, element: PathElement) -> tuple[Node | None, Node, Mark] | None:
        """One step down: (key node or None, child node, mark of the child)."""
        if isinstance(node, MappingNode):
            if not isinstance(element, str):
                return None
            entries = self._entries.get(id(node))
            if entries is None:  # a composed tree: plain data, entries as written; once a mapping
                entries = self._entries[id(node)] = {k.value: (k, v, node) for k, v in node.value
                                                     if isinstance(k, ScalarNode)}
            found = entries.get(element)
            if found is None:
                return None
            key, value, owner = found
            mark = self._alias_marks.get((id(owner), id(key)), value.start_mark)
            return key, value, mark
        if isinstance(node, SequenceNode):
            if not isinstance(element, int) or isinstance(element, bool):
                return None
            if not 0 <= element < len(node.value):
                return None
            item = node.value[element]
            return None, item, self._alias_marks.get((id(node), element), item.start_mark)
        return None


# --------------------------------------------------------------------------- #
# Stage 2: construction
# --------------------------------------------------------------------------- #


class _TooLarge(Exception):
    def __init__(self, node: Node):
        self.node = node


class _Constructor:
    """Builds plain values from a node tree, collecting every problem."""

    def __init__(self, filename: str, max_nodes: int):
        self.filename = filename
        self.max_nodes = max_nodes
        self.errors: list[GraphError] = []
        self.entries: dict[int, _Entries] = {}
        self._count = 0
        self._active: set[int] = set()      # collections being constructed (cycles)
        self._indexing: set[int] = set()    # mappings being indexed (merge cycles)
        self._reported: set[int] = set()    # scalar nodes whose tag error is out

    def error(self, message: str, mark: Mark, path: Path) -> None:
        self.errors.append(GraphError(message, _location(self.filename, mark), format_path(path)))

    # -- values -------------------------------------------------------------

    def construct(self, node: Node, path: Path) -> object:
        self._count += 1
        if self._count > self.max_nodes:
            raise _TooLarge(node)
        if isinstance(node, ScalarNode):
            return self.scalar(node, path)
        if id(node) in self._active:
            self.error("an alias refers to a value that contains it (recursive data "
                       "is not allowed)", node.start_mark, path)
            return None
        self._active.add(id(node))
        try:
            if isinstance(node, SequenceNode):
                if node.tag != _SEQ:
                    self._bad_tag(node, path)
                return [self.construct(item, path + (i,)) for i, item in enumerate(node.value)]
            assert isinstance(node, MappingNode)
            return {key: self.construct(value, path + (key,))
                    for key, (_k, value, _owner) in self.index(node, path).items()}
        finally:
            self._active.discard(id(node))

    def scalar(self, node: ScalarNode, path: Path) -> object:
        text, tag = node.value, node.tag
        if tag == _STR:
            return text
        try:
            if tag == _NULL and _NULL_RE.match(text):
                return None
            if tag == _BOOL and _BOOL_RE.match(text):
                return text.lower() == "true"
            if tag == _INT and _INT_RE.match(text):
                return _int_value(text)
            if tag == _FLOAT and (_FLOAT_RE.match(text) or _INT_RE.match(text)):
                return _float_value(text)
        except ValueError as exc:  # e.g. integers longer than Python accepts
            shown = repr(text) if len(text) <= 40 else f"{text[:20]!r}... ({len(text)} characters)"
            why = "more digits than an integer may have here (4300)" if "digits" in str(exc) else str(exc)
            self._once(node, f"could not read number {shown}: {why}", path)
            return None
        if tag in (_NULL, _BOOL, _INT, _FLOAT):
            self._once(node, f"{text!r} is not a valid {_show_tag(tag)} value", path)
            return None
        if tag == _MERGE:  # '<<' somewhere else than as a mapping key
            return text
        self._bad_tag(node, path)
        return None

    def _bad_tag(self, node: Node, path: Path) -> None:
        self._once(node, f"tag '{_show_tag(node.tag)}' is not allowed (graph files hold "
                         "plain data: mappings, lists, strings, numbers, true/false, null)",
                   path)

    def _once(self, node: Node, message: str, path: Path) -> None:
        if id(node) not in self._reported:  # aliased nodes are reported once
            self._reported.add(id(node))
            self.error(message, node.start_mark, path)

    # -- mappings -----------------------------------------------------------

    def index(self, node: MappingNode, path: Path) -> _Entries:
        """The entries of a mapping after merges, checking its keys (once per node)."""
        known = self.entries.get(id(node))
        if known is not None:
            return known
        if id(node) in self._indexing:
            self.error("a merge key ('<<') merges a mapping into itself",
                       node.start_mark, path)
            return {}
        self._indexing.add(id(node))
        try:
            entries = self._build_index(node, path)
        finally:
            self._indexing.discard(id(node))
        self.entries[id(node)] = entries
        return entries

    def _build_index(self, node: MappingNode, path: Path) -> _Entries:
        if node.tag != _MAP:
            self._bad_tag(node, path)
        own: _Entries = {}
        merged: _Entries = {}
        for key_node, value_node in node.value:
            if isinstance(key_node, ScalarNode) and key_node.tag == _MERGE:
                for source in self._merge_sources(key_node, value_node, path):
                    for key, entry in self.index(source, path).items():
                        merged.setdefault(key, entry)
                continue
            key = self._key(key_node, path)
            if key is None:
                continue
            if key in own:
                first = own[key][0].start_mark
                self.error(f"duplicate key {key!r} (first defined at line {first.line + 1})",
                           key_node.start_mark, path + (key,))
                continue
            own[key] = (key_node, value_node, node)
        merged.update(own)
        return merged

    def _merge_sources(self, key_node: Node, value: Node, path: Path) -> list[MappingNode]:
        if isinstance(value, MappingNode):
            return [value]
        if isinstance(value, SequenceNode) and all(isinstance(v, MappingNode) for v in value.value):
            return list(value.value)  # type: ignore[arg-type]
        self.error("a merge key ('<<') needs a mapping or a list of mappings, "
                   "e.g. '<<: *defaults'", value.start_mark, path)
        return []

    def _key(self, node: Node, path: Path) -> str | None:
        if not isinstance(node, ScalarNode):
            kind = "a mapping" if isinstance(node, MappingNode) else "a list"
            self.error(f"keys must be strings, found {kind} used as a key",
                       node.start_mark, path)
            return None
        key = self.scalar(node, path)
        if isinstance(key, str):
            return key
        if id(node) in self._reported or node.tag not in _KEY_KINDS:
            return None  # a bad tag or an invalid tagged value, already reported
        kind = _KEY_KINDS[node.tag]
        shown = "" if node.tag == _NULL else f" {node.value}"
        self.error(f"keys must be strings, got {kind}{shown} (quote it if you mean "
                   f"the text: '{node.value}')", node.start_mark, path)
        return None


# --------------------------------------------------------------------------- #
# Entry point
# --------------------------------------------------------------------------- #


def _raise(filename: str, message: str, line: int = 0, col: int = 0) -> NoReturn:
    raise GraphValidationError([GraphError(message, Location(filename, line, col))])


def _syntax_error(filename: str, exc: MarkedYAMLError) -> NoReturn:
    mark = exc.problem_mark or exc.context_mark
    problem = exc.problem or exc.context or "invalid YAML"
    if exc.context and exc.problem and exc.context_mark is not None:
        cm = exc.context_mark
        problem += f" ({exc.context} at line {cm.line + 1}, column {cm.column + 1})"
    line, col = (mark.line + 1, mark.column + 1) if mark is not None else (0, 0)
    _raise(filename, f"could not parse YAML: {problem}", line, col)


def _reader_error(filename: str, text: str, exc: ReaderError) -> NoReturn:
    before = text[: exc.position]
    line = before.count("\n") + 1
    col = exc.position - (before.rfind("\n") + 1) + 1
    char = exc.character if isinstance(exc.character, int) else ord(exc.character)
    _raise(filename, f"could not parse YAML: unacceptable character #x{char:04x}: {exc.reason}",
           line, col)


def parse_yaml(
    text: str, filename: str = "<graph>", *, max_nodes: int = MAX_NODES
) -> tuple[object, SourceMap]:
    """Parse one YAML document into plain data and a :class:`SourceMap`.

    Returns ``(None, source_map)`` for an empty document (no content, or only
    comments); reporting that is the caller's business.  Raises
    :class:`GraphValidationError` holding every problem found (a syntax error is
    always reported alone).
    """
    try:
        data = _build_fast(text, max_nodes)
    except _SlowRoad:
        pass
    else:
        if data is _NOTHING:
            return None, SourceMap(filename)
        return data, SourceMap(filename, text=text, compose=True)
    root, alias_marks = _compose(text, filename, fast=True)
    if root is None:
        return None, SourceMap(filename)
    builder = _Constructor(filename, max_nodes)
    try:
        data = builder.construct(root, ())
    except _TooLarge as exc:
        builder.error(f"the document expands to more than {max_nodes:,} values (through "
                      "aliases?); refusing to build it", exc.node.start_mark, ())
    except RecursionError:
        builder.error("the document is nested too deeply", root.start_mark, ())
    if builder.errors:
        raise GraphValidationError(
            sorted(builder.errors, key=lambda e: (e.location.line, e.location.col)))
    return data, SourceMap(filename, root, entries=builder.entries, alias_marks=alias_marks, text=text)
