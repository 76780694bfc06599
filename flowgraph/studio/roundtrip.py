"""Edits of a graph file's text that change only what they edit: pure functions, text in, text out.

Design
------
ruamel.yaml's round-trip parser (``YAML(typ="rt")``, quotes preserved) reads the text into a tree
that remembers where every key, value and collection starts (line, column).  An edit finds the
*span* of what it changes from those marks and splices new text there:

* a scalar: its token (a plain word up to ``,`` ``]`` ``}`` or a comment; a quoted string up to its
  closing quote; a ``|``/``>`` block scalar down to the next sibling);
* a flow collection (``{...}``, ``[...]``): its brackets, matched past quoted strings and comments;
* a block entry: its lines, from its key (or ``-``) down to the next sibling of it or of an
  ancestor, less the blank and comment lines before that sibling that are indented no deeper than
  the entry (those belong to what follows).

New entries go into a flow collection after its last item (``, key: value``) and into a block
collection as a new line under its last entry, at its indentation.  New values are written in flow
style (``{type: core.value, params: {value: 1.0}}``) except the ``ui`` section's own levels
(``ui:``, ``ui.nodes``, ``ui.sliders``, ``ui.panels``, ``ui.groups``) when they are created in a
block mapping, which get one line per entry.  Nothing outside the spans is re-emitted, so comments,
key order, flow or block style, quoting, alignment (``a:     {type: ...}``) and continued lines
stay byte for byte as written.

Why not ``load`` then ``dump`` the ruamel tree: its emitter is not byte-identical on this
repository's own files (it drops ``hello.yaml``'s aligned columns and joins the flow mappings that
``live_track.yaml``, ``live_strain.yaml`` and ``strain_sweep.yaml`` continue on a second line), so
every edit would also rewrite lines it did not touch.

Every primitive splice is checked: the new text is parsed again and its data compared with the old
data with that one change applied in Python.  A mismatch (a construct the span finder does not
know) raises :class:`RoundTripError`; a damaged file is never returned.

Node ids and ports are not checked against node types here (this module knows no registry): the
caller validates the result exactly like ``flowgraph validate`` does.
"""
from __future__ import annotations

import copy
import json
import math
import re
from typing import Any, Callable, Sequence

from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap, CommentedSeq
from ruamel.yaml.error import YAMLError

__all__ = ["RoundTripError", "set_scalar", "set_param", "add_node", "remove_node", "connect", "disconnect",
           "set_ui_pos", "set_preview", "pin", "unpin", "set_slider", "render", "load"]

Path = tuple  # of str keys and int indices, from the document's root

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_WIRE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)\.([A-Za-z_][A-Za-z0-9_]*)\Z")
_PLAIN = re.compile(r"[A-Za-z_][A-Za-z0-9_./\-]*\Z")
# words a YAML reader (1.1 or 1.2) may take for something other than a string
_RESERVED = {"true", "false", "null", "yes", "no", "on", "off", "y", "n", "nan", "inf", "infinity"}
#: levels of the ``ui`` section written one entry per line when created inside a block mapping
_BLOCK_SECTIONS = {("ui",), ("ui", "nodes"), ("ui", "sliders"), ("ui", "panels"), ("ui", "groups")}


class RoundTripError(ValueError):
    """An edit that cannot be made (no such node, a wired input, a bad target) or could not be made safely."""


# --------------------------------------------------------------------------- #
# Values to YAML text
# --------------------------------------------------------------------------- #

def _jsonish(value: Any) -> Any:
    """Plain data: tuples and numpy arrays to lists, numpy scalars to Python ones."""
    if hasattr(value, "tolist") and callable(value.tolist):      # numpy arrays and scalars
        return _jsonish(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_jsonish(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonish(v) for k, v in value.items()}
    return value


def _render_str(s: str) -> str:
    if _PLAIN.match(s) and s.lower() not in _RESERVED:
        return s
    return json.dumps(s, ensure_ascii=False)    # a JSON string is a YAML double-quoted scalar


_PLAIN_START = set("-?:,[]{}#&*!|>'\"%@` \t")


def _plain_ok(s: str, flow: bool) -> bool:
    """Whether ``s`` can be written as a plain scalar that reads back as this very string."""
    from flowgraph.yamlsource import _plain as resolve   # the engine's own scalar rules (YAML 1.2 core)

    if not s or s[0] in _PLAIN_START or s[-1] in " \t" or "\n" in s or ": " in s or " #" in s or s.endswith(":"):
        return False
    if flow and any(c in s for c in ",[]{}"):
        return False
    try:
        return resolve(s) == s and s.lower() not in _RESERVED
    except Exception:       # a number too long to read: quote it
        return False


def _render_like(token: str, s: str, flow: bool) -> str:
    """A new string written in the quoting style of the scalar it replaces."""
    if token.startswith("'") and "\n" not in s:
        return "'" + s.replace("'", "''") + "'"
    if token.startswith('"') or not _plain_ok(s, flow):
        return json.dumps(s, ensure_ascii=False)
    return s


def render(value: Any) -> str:
    """``value`` as flow-style YAML that any YAML 1.2 reader (flowgraph's, ruamel's) reads back equal.

    >>> render({"type": "core.value", "params": {"value": 0.01, "ok": True, "label": "a b", "xs": [1, None]}})
    '{type: core.value, params: {value: 0.01, ok: true, label: "a b", xs: [1, null]}}'
    >>> render(float("inf")), render(float("nan")), render(1e-5), render("true")
    ('.inf', '.nan', '1e-05', '"true"')
    """
    value = _jsonish(value)
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        return repr(value)
    if isinstance(value, str):
        return _render_str(value)
    if isinstance(value, list):
        return "[" + ", ".join(render(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_render_str(str(k))}: {render(v)}" for k, v in value.items()) + "}"
    raise RoundTripError(f"cannot write a {type(value).__name__} into a graph file: {value!r}")


# --------------------------------------------------------------------------- #
# Reading
# --------------------------------------------------------------------------- #

def _parse(text: str) -> Any:
    yaml = YAML(typ="rt")
    yaml.preserve_quotes = True
    yaml.width = 1 << 20
    try:
        return yaml.load(text)
    except YAMLError as exc:
        raise RoundTripError(f"the file is not YAML that can be edited: {exc}") from None


def _plain(value: Any) -> Any:
    """A ruamel value as plain Python data (dict, list, str, int, float, bool, None)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, bool):
        return bool(value)
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value)
    if isinstance(value, str):
        return str(value)
    return value


def load(text: str) -> Any:
    """The file's data as plain Python values, read by the same round-trip parser the edits use."""
    return _plain(_parse(text))


def _same(a: Any, b: Any) -> bool:
    """Equal plain data, with nan equal to nan and 1 == 1.0 but True != 1."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


_UNPARSED = object()


class _Doc:
    """One parse of the text: the tree, and where things are in the text."""

    def __init__(self, text: str):
        self.text = text
        self._root: Any = _UNPARSED
        self.lines = text.split("\n")
        self.starts = [0]
        for line in self.lines[:-1]:
            self.starts.append(self.starts[-1] + len(line) + 1)

    @property
    def root(self) -> Any:
        """The ruamel tree, parsed when first needed (a check of an edit's result does not need it)."""
        if self._root is _UNPARSED:
            self._root = _parse(self.text)
        return self._root

    # -- positions ------------------------------------------------------------------------------
    def off(self, line: int, col: int) -> int:
        return self.starts[line] + col

    def line_of(self, offset: int) -> int:
        lo, hi = 0, len(self.starts) - 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if self.starts[mid] <= offset:
                lo = mid
            else:
                hi = mid - 1
        return lo

    def line_end(self, line: int) -> int:
        """Offset of the end of ``line``'s text (before its newline)."""
        return self.starts[line] + len(self.lines[line])

    def get(self, path: Sequence[Any], default: Any = KeyError) -> Any:
        node = self.root
        for k in path:
            try:
                node = node[k]
            except (KeyError, IndexError, TypeError):
                if default is KeyError:
                    raise KeyError(path) from None
                return default
        return node

    def start(self, container: Any) -> int:
        return self.off(container.lc.line, container.lc.col)

    def is_flow(self, container: Any) -> bool:
        i = self.start(container)
        return i < len(self.text) and self.text[i] in "{["

    def key_start(self, path: Sequence[Any]) -> int:
        parent = self.get(path[:-1])
        if isinstance(parent, CommentedSeq):
            return self.dash(path)
        return self.off(*parent.lc.key(path[-1]))

    def dash(self, path: Sequence[Any]) -> int:
        """Offset of the ``-`` of a block sequence item (or of the item itself in a flow sequence)."""
        parent = self.get(path[:-1])
        pos = self.off(*parent.lc.item(path[-1]))
        if self.is_flow(parent):
            return pos
        j = pos - 1
        while j >= 0 and self.text[j] in " \t":
            j -= 1
        if j >= 0 and self.text[j] == "-":
            return j
        return pos

    def colon(self, path: Sequence[Any]) -> int:
        """Offset just past the ``:`` that ends the key of ``path``."""
        i = self.key_start(path)
        t = self.text
        if t[i] in "\"'":
            i = _quoted_end(t, i)
        while i < len(t):
            if t[i] == ":" and (i + 1 == len(t) or t[i + 1] in " \t\r\n,]}"):
                return i + 1
            i += 1
        raise RoundTripError(f"cannot find the ':' after key {path[-1]!r}")

    # -- spans ----------------------------------------------------------------------------------
    def value_span(self, path: Sequence[Any]) -> tuple[int, int]:
        """Where the value at ``path`` is written: [start, end); start == end for an empty value."""
        parent = self.get(path[:-1])
        k = path[-1]
        value = parent[k]
        flow_parent = self.is_flow(parent)
        t = self.text
        if isinstance(parent, CommentedMap):
            c = self.colon(path)
            j = c
            while j < len(t) and t[j] in " \t":
                j += 1
            if value is None and (j >= len(t) or t[j] in "\r\n#" or (flow_parent and t[j] in ",}")):
                return c, c
            start = self.off(*parent.lc.value(k))
        else:
            start = self.off(*parent.lc.item(k))
        if isinstance(value, (CommentedMap, CommentedSeq)):
            if self.is_flow(value):
                return self.start(value), _close(t, self.start(value))
            return start, self.block_end(path)
        if t[start] in "\"'":
            return start, _quoted_end(t, start)
        if t[start] in "|>" and not flow_parent:
            return start, self.block_end(path)
        return start, _plain_end(t, start, flow_parent)

    def replace_span(self, path: Sequence[Any]) -> tuple[int, int, str]:
        """(start, end, prefix): what a new flow value for ``path`` replaces, and what goes before it."""
        parent = self.get(path[:-1])
        value = parent[path[-1]]
        start, end = self.value_span(path)
        if isinstance(parent, CommentedMap) and (start == end or (
                isinstance(value, (CommentedMap, CommentedSeq)) and not self.is_flow(value))):
            return self.colon(path), end, " "       # `key:` then a block or nothing: the value follows on its line
        return start, end, ""

    def block_end(self, path: Sequence[Any]) -> int:
        """End (before the newline) of the last line of the block entry at ``path``."""
        key_line = self.line_of(self.key_start(path))
        key_col = self.key_start(path) - self.starts[key_line]
        line = self.next_sibling_line(path) - 1
        while line > key_line:
            stripped = self.lines[line].strip()
            indent = len(self.lines[line]) - len(self.lines[line].lstrip())
            if stripped and not (stripped.startswith("#") and indent <= key_col):
                break
            line -= 1
        return self.line_end(line)

    def next_sibling_line(self, path: Sequence[Any]) -> int:
        """The line of the entry after ``path`` (at its level or an ancestor's), or the line count."""
        p = tuple(path)
        while p:
            parent = self.get(p[:-1])
            if isinstance(parent, CommentedMap):
                keys = list(parent)
                i = keys.index(p[-1])
                if i + 1 < len(keys):
                    return parent.lc.key(keys[i + 1])[0]
            else:
                if p[-1] + 1 < len(parent):
                    return self.line_of(self.dash(p[:-1] + (p[-1] + 1,)))
            p = p[:-1]
        last = len(self.lines)
        return last if self.lines[-1] else last - 1   # a final newline makes an empty last "line"

    def entry_lines(self, path: Sequence[Any]) -> tuple[int, int]:
        """[start, end) offsets of the whole lines of a block entry, newline included."""
        first = self.line_of(self.key_start(path))
        end = max(self.block_end(path), self.value_span(path)[1])
        last = self.line_of(end)
        stop = self.starts[last + 1] if last + 1 < len(self.starts) else len(self.text)
        return self.starts[first], stop

    def indent_of(self, container: Any, path: Sequence[Any]) -> int:
        """The column of a block collection's keys (or dashes)."""
        if isinstance(container, CommentedMap):
            first = next(iter(container))
            return container.lc.key(first)[1]
        return self.dash(tuple(path) + (0,)) - self.starts[self.line_of(self.dash(tuple(path) + (0,)))]


def _quoted_end(t: str, i: int) -> int:
    q = t[i]
    j = i + 1
    while j < len(t):
        if q == '"' and t[j] == "\\":
            j += 2
            continue
        if t[j] == q:
            if q == "'" and j + 1 < len(t) and t[j + 1] == "'":
                j += 2
                continue
            return j + 1
        j += 1
    raise RoundTripError("unterminated quoted string")


def _close(t: str, i: int) -> int:
    """Offset just past the bracket that closes the flow collection opening at ``i``."""
    depth = 0
    j = i
    prev = ""
    while j < len(t):
        c = t[j]
        if c in "{[":
            depth += 1
        elif c in "}]":
            depth -= 1
            if depth == 0:
                return j + 1
        elif c in "\"'" and prev in "{[,:":
            j = _quoted_end(t, j)
            prev = c
            continue
        elif c == "#" and (j == 0 or t[j - 1] in " \t\n"):
            while j < len(t) and t[j] != "\n":
                j += 1
            continue
        if not c.isspace():
            prev = c
        j += 1
    raise RoundTripError("unclosed flow collection")


def _plain_end(t: str, i: int, flow: bool) -> int:
    j = i
    while j < len(t) and t[j] not in "\r\n":
        if flow and t[j] in ",]}":
            break
        if t[j] == "#" and t[j - 1] in " \t":
            break
        j += 1
    while j > i and t[j - 1] in " \t":
        j -= 1
    return j


# --------------------------------------------------------------------------- #
# Primitive edits: one splice each, checked against the same change on plain data
# --------------------------------------------------------------------------- #

def _splice(text: str, start: int, end: int, new: str) -> str:
    return text[:start] + new + text[end:]


def _checked(doc: _Doc, new_text: str, change: Callable[[Any], None], what: str) -> _Doc:
    """The new text as a document, after checking that flowgraph's own reader (libyaml, fast) finds
    the old data with exactly ``change`` applied."""
    from flowgraph.errors import GraphValidationError
    from flowgraph.yamlsource import parse_yaml

    expected = _plain(doc.root)
    change(expected)
    try:
        got, _ = parse_yaml(new_text, "<edit>")
    except GraphValidationError as exc:
        got = exc
    if not _same(got, expected):
        raise RoundTripError(f"{what}: the edit could not be made without disturbing the file "
                             f"(an unusual layout there); edit it by hand")
    return _Doc(new_text)


def _set_plain(data: Any, path: Sequence[Any], value: Any) -> None:
    node = data
    for k in path[:-1]:
        if isinstance(node, dict) and not isinstance(node.get(k), (dict, list)):
            node[k] = {}
        node = node[k]
    node[path[-1]] = copy.deepcopy(value)


def _del_plain(data: Any, path: Sequence[Any]) -> None:
    node = data
    for k in path[:-1]:
        node = node[k]
    del node[path[-1]]


def _block_text(value: Any, path: Path, indent: int) -> str:
    """A new value for ``path`` in a block mapping: `` flow`` or, for a ui level, its own lines."""
    if path in _BLOCK_SECTIONS and isinstance(value, dict) and value:
        pad = " " * (indent + 2)
        return "".join(f"\n{pad}{_render_str(str(k))}:{_block_text(v, path + (str(k),), indent + 2)}"
                       for k, v in value.items())
    if path in _BLOCK_SECTIONS and isinstance(value, list) and value:
        pad = " " * (indent + 2)
        return "".join(f"\n{pad}- {render(v)}" for v in value)
    return " " + render(value)


def _replace(doc: _Doc, path: Path, value: Any) -> _Doc:
    old = doc.get(path)
    if _same(_plain(old), value):
        return doc                      # nothing to change: the text stays as written
    start, end, prefix = doc.replace_span(path)
    new = render(value)
    if isinstance(value, str) and isinstance(old, str) and start < end:
        new = _render_like(doc.text[start:end], value, doc.is_flow(doc.get(path[:-1])))
    new_text = _splice(doc.text, start, end, prefix + new)
    return _checked(doc, new_text, lambda d: _set_plain(d, path, value), f"set {'.'.join(map(str, path))}")


def _insert(doc: _Doc, path: Path, key: str, value: Any) -> _Doc:
    """Add ``key: value`` to the mapping at ``path`` (it has no such key)."""
    m = doc.get(path)
    what = f"add {'.'.join(map(str, path + (key,)))}"
    if doc.is_flow(m):
        if len(m):
            _, end = doc.value_span(path + (list(m)[-1],))
            new_text = _splice(doc.text, end, end, f", {_render_str(key)}: {render(value)}")
        else:
            i = doc.start(m) + 1
            new_text = _splice(doc.text, i, i, f"{_render_str(key)}: {render(value)}")
    else:
        indent = doc.indent_of(m, path)
        last = path + (list(m)[-1],)
        end = max(doc.block_end(last), doc.value_span(last)[1])
        new_text = _splice(doc.text, end, end,
                           f"\n{' ' * indent}{_render_str(key)}:{_block_text(value, path + (key,), indent)}")
    return _checked(doc, new_text, lambda d: _set_plain(d, path + (key,), value), what)


def _append(doc: _Doc, path: Path, item: Any) -> _Doc:
    s = doc.get(path)
    what = f"append to {'.'.join(map(str, path))}"
    if doc.is_flow(s):
        if len(s):
            _, end = doc.value_span(path + (len(s) - 1,))
            new_text = _splice(doc.text, end, end, ", " + render(item))
        else:
            i = doc.start(s) + 1
            new_text = _splice(doc.text, i, i, render(item))
    else:
        indent = doc.indent_of(s, path)
        last = path + (len(s) - 1,)
        end = max(doc.block_end(last), doc.value_span(last)[1])
        new_text = _splice(doc.text, end, end, f"\n{' ' * indent}- {render(item)}")
    return _checked(doc, new_text, lambda d: _get_plain(d, path).append(copy.deepcopy(_jsonish(item))), what)


def _get_plain(data: Any, path: Sequence[Any]) -> Any:
    for k in path:
        data = data[k]
    return data


def _delete(doc: _Doc, path: Path) -> _Doc:
    """Remove the entry at ``path`` (a mapping key or a sequence index) with its text."""
    parent = doc.get(path[:-1])
    what = f"remove {'.'.join(map(str, path))}"
    if doc.is_flow(parent):
        keys = list(parent) if isinstance(parent, CommentedMap) else list(range(len(parent)))
        i = keys.index(path[-1])
        start = doc.key_start(path)
        if i + 1 < len(keys):
            new_text = _splice(doc.text, start, doc.key_start(path[:-1] + (keys[i + 1],)), "")
        elif i > 0:
            _, prev_end = doc.value_span(path[:-1] + (keys[i - 1],))
            new_text = _splice(doc.text, prev_end, doc.value_span(path)[1], "")
        else:
            new_text = _splice(doc.text, start, doc.value_span(path)[1], "")
    else:
        start, end = doc.entry_lines(path)
        new_text = _splice(doc.text, start, end, "")
    return _checked(doc, new_text, lambda d: _del_plain(d, path), what)


# --------------------------------------------------------------------------- #
# Paths: set (creating what is missing) and remove (pruning what empties)
# --------------------------------------------------------------------------- #

def _set(doc: _Doc, path: Path, value: Any) -> _Doc:
    value = _jsonish(value)
    node = doc.root
    i = 0
    while i < len(path):
        k = path[i]
        if isinstance(node, CommentedMap) and k in node:
            node = node[k]
        elif isinstance(node, CommentedSeq) and isinstance(k, int) and 0 <= k < len(node):
            node = node[k]
        else:
            break
        i += 1
    if i == len(path):
        return _replace(doc, path, value)
    nested: Any = value
    for k in reversed(path[i + 1:]):
        nested = {k: nested}
    if isinstance(node, CommentedMap):
        return _insert(doc, path[:i], path[i], nested)
    if i == 0:
        raise RoundTripError("the file is not a mapping")
    if isinstance(node, CommentedSeq):
        raise RoundTripError(f"{'.'.join(map(str, path[:i]))} is a list, not a mapping")
    return _replace(doc, path[:i], {path[i]: nested})   # a null or a scalar where a mapping goes


def _prunable(container: Path) -> bool:
    """Whether a mapping or list that an edit empties is removed with its key (else left as {} or [])."""
    if not container or container == ("nodes",):
        return False
    if container[0] == "nodes":
        return len(container) == 3 and container[2] in ("in", "params")
    if container[0] == "ui":
        return not (len(container) == 4 and container[1] == "groups" and container[3] == "nodes")
    return container == ("outputs",)


def _remove(doc: _Doc, path: Path) -> _Doc:
    """Remove the entry at ``path`` if it is there; a container it empties goes too, or stays as {} / []."""
    container = doc.get(path[:-1], None)
    if isinstance(container, CommentedMap):
        if path[-1] not in container:
            return doc
    elif isinstance(container, CommentedSeq):
        if not (isinstance(path[-1], int) and 0 <= path[-1] < len(container)):
            return doc
    else:
        return doc
    if len(container) == 1:
        if _prunable(path[:-1]):
            return _remove(doc, path[:-1])
        return _replace(doc, path[:-1], {} if isinstance(container, CommentedMap) else [])
    return _delete(doc, path)


# --------------------------------------------------------------------------- #
# The edits
# --------------------------------------------------------------------------- #

def _node(doc: _Doc, node_id: str) -> CommentedMap:
    nodes = doc.get(("nodes",), None)
    if not isinstance(nodes, CommentedMap) or node_id not in nodes:
        raise RoundTripError(f"no node {node_id!r} in the file")
    entry = nodes[node_id]
    if not isinstance(entry, CommentedMap):
        raise RoundTripError(f"node {node_id!r} is not a mapping")
    return entry


def _split(target: str, what: str) -> tuple[str, str]:
    m = _WIRE.match(target or "")
    if m is None:
        raise RoundTripError(f"bad {what} {target!r}: expected 'node.port'")
    return m.group(1), m.group(2)


def _keep_float(doc: _Doc, path: Path, value: Any) -> Any:
    """An integral number written over a float stays a float (``0.0``, not ``0``)."""
    old = doc.get(path, None)
    if isinstance(old, float) and isinstance(value, int) and not isinstance(value, bool) and float(value) == value:
        return float(value)
    return value


def set_param(text: str, node_id: str, name: str, value: Any) -> str:
    """Write ``value`` (any plain data) under ``nodes.<id>.params.<name>``: a param, or an unwired input's constant.

    Raises
    ------
    RoundTripError
        No such node, a bad name, or ``name`` is wired in the node's ``in`` (disconnect it first).
    """
    doc = _Doc(text)
    entry = _node(doc, node_id)
    if not _IDENT.match(str(name)):
        raise RoundTripError(f"bad param name {name!r}")
    wires = entry.get("in")
    if isinstance(wires, CommentedMap) and name in wires:
        raise RoundTripError(f"node {node_id!r}: input {name!r} is wired from {_plain(wires[name])!r}; "
                             f"disconnect it to give it a value")
    path = ("nodes", node_id, "params", name)
    return _set(doc, path, _keep_float(doc, path, _jsonish(value))).text


def set_scalar(text: str, node_id: str, port: str, value: Any) -> str:
    """Write a scalar (number, bool, text or null) as a param or unwired input constant of a node.

    >>> text = "flowgraph: 1\\nnodes:\\n  a:     {type: core.value, params: {value: 2.0}}  # two\\n"
    >>> print(set_scalar(text, "a", "value", 0.5), end="")
    flowgraph: 1
    nodes:
      a:     {type: core.value, params: {value: 0.5}}  # two
    """
    value = _jsonish(value)
    if isinstance(value, (list, dict)):
        raise RoundTripError(f"{node_id}.{port}: set_scalar takes a number, bool or text, not {type(value).__name__}")
    return set_param(text, node_id, port, value)


def add_node(text: str, node_id: str, type_name: str, params: dict[str, Any] | None = None,
             pos: Sequence[float] | None = None) -> str:
    """A new node ``id: {type: T, params: {...}}`` after the last one (and its canvas position)."""
    if not _IDENT.match(str(node_id)):
        raise RoundTripError(f"bad node id {node_id!r}: ids start with a letter or '_' and contain only "
                             f"letters, digits and '_'")
    doc = _Doc(text)
    nodes = doc.get(("nodes",), None)
    if isinstance(nodes, CommentedMap) and node_id in nodes:
        raise RoundTripError(f"there is a node {node_id!r} already")
    entry: dict[str, Any] = {"type": str(type_name)}
    if params:
        entry["params"] = _jsonish(dict(params))
    doc = _set(doc, ("nodes", node_id), entry)
    if pos is not None:
        doc = _set(doc, ("ui", "nodes", node_id, "pos"), _pos(pos))
    return doc.text


def remove_node(text: str, node_id: str) -> str:
    """Remove a node, the wires that read it, the outputs that name it, and its ``ui`` entries."""
    doc = _Doc(text)
    _node(doc, node_id)
    doc = _remove(doc, ("nodes", node_id))
    prefix = node_id + "."
    for other, entry in list(_plain(doc.get(("nodes",), {})).items()):
        for port, wire in list((entry.get("in") or {}).items() if isinstance(entry, dict) else ()):
            source = wire.get("from") if isinstance(wire, dict) else wire
            if isinstance(source, str) and source.startswith(prefix):
                doc = _remove(doc, ("nodes", other, "in", port))
    for name, source in list(_plain(doc.get(("outputs",), None) or {}).items()):
        if isinstance(source, str) and source.startswith(prefix):
            doc = _remove(doc, ("outputs", name))
    ui = _plain(doc.get(("ui",), None) or {})
    if not isinstance(ui, dict):
        return doc.text
    if isinstance(ui.get("nodes"), dict) and node_id in ui["nodes"]:
        doc = _remove(doc, ("ui", "nodes", node_id))
    for key in list(ui.get("sliders") or {}) if isinstance(ui.get("sliders"), dict) else ():
        if key.startswith(prefix):
            doc = _remove(doc, ("ui", "sliders", key))
    panels = ui.get("panels") if isinstance(ui.get("panels"), list) else []
    for i in reversed(range(len(panels))):
        if isinstance(panels[i], dict) and str(panels[i].get("port", "")).startswith(prefix):
            doc = _remove(doc, ("ui", "panels", i))
    groups = ui.get("groups") if isinstance(ui.get("groups"), list) else []
    for g in reversed(range(len(groups))):
        members = groups[g].get("nodes") if isinstance(groups[g], dict) else None
        for i in reversed(range(len(members or []))):
            if members[i] == node_id:
                doc = _remove(doc, ("ui", "groups", g, "nodes", i))
    return doc.text


def connect(text: str, source: str, target: str) -> str:
    """Wire output ``source`` ("a.out") into input ``target`` ("b.in"): ``in: {in: a.out}``.

    A constant the input had under ``params`` is removed (an input is wired or given, not both);
    a wire it had is replaced.
    """
    _split(source, "wire source")
    node_id, port = _split(target, "wire target")
    doc = _Doc(text)
    entry = _node(doc, node_id)
    if isinstance(entry.get("params"), CommentedMap) and port in entry["params"]:
        doc = _remove(doc, ("nodes", node_id, "params", port))
    return _set(doc, ("nodes", node_id, "in", port), source).text


def disconnect(text: str, target: str) -> str:
    """Remove the wire into input ``target`` ("b.in"); the input falls back to its default."""
    node_id, port = _split(target, "wire target")
    doc = _Doc(text)
    entry = _node(doc, node_id)
    if not isinstance(entry.get("in"), CommentedMap) or port not in entry["in"]:
        raise RoundTripError(f"node {node_id!r}: input {port!r} is not wired")
    return _remove(doc, ("nodes", node_id, "in", port)).text


def _pos(pos: Sequence[float]) -> list[float | int]:
    try:
        x, y = (float(v) for v in pos)
    except (TypeError, ValueError):
        raise RoundTripError(f"bad position {pos!r}: expected [x, y]") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise RoundTripError(f"bad position {pos!r}: expected finite numbers")
    return [int(round(v)) if abs(v - round(v)) < 0.05 else round(v, 1) for v in (x, y)]


def set_ui_pos(text: str, node_id: str, pos: Sequence[float]) -> str:
    """``ui.nodes.<id>.pos: [x, y]`` (whole pixels unless a tenth matters); creates the ``ui`` levels it needs."""
    doc = _Doc(text)
    _node(doc, node_id)
    return _set(doc, ("ui", "nodes", node_id, "pos"), _pos(pos)).text


def set_preview(text: str, node_id: str, on: bool) -> str:
    """``ui.nodes.<id>.preview: true``; off removes the key (and what it leaves empty)."""
    doc = _Doc(text)
    _node(doc, node_id)
    path = ("ui", "nodes", node_id, "preview")
    if on:
        return _set(doc, path, True).text
    return _remove(doc, path).text if doc.get(path, None) is not None else text


def _panel_indices(doc: _Doc, port: str) -> list[int]:
    panels = doc.get(("ui", "panels"), None)
    if not isinstance(panels, CommentedSeq):
        return []
    return [i for i, p in enumerate(panels) if isinstance(p, CommentedMap) and p.get("port") == port]


def pin(text: str, port: str, pos: Sequence[float]) -> str:
    """Pin the value of ``port`` on the canvas: ``ui.panels: [{port: a.out, pos: [x, y]}]`` (moved if pinned)."""
    _split(port, "panel port")
    doc = _Doc(text)
    found = _panel_indices(doc, port)
    if found:
        return _set(doc, ("ui", "panels", found[0], "pos"), _pos(pos)).text
    item = {"port": port, "pos": _pos(pos)}
    panels = doc.get(("ui", "panels"), None)
    if isinstance(panels, CommentedSeq):
        return _append(doc, ("ui", "panels"), item).text
    return _set(doc, ("ui", "panels"), [item]).text


def unpin(text: str, port: str) -> str:
    """Remove the panels of ``port`` (and what that leaves empty)."""
    doc = _Doc(text)
    found = _panel_indices(doc, port)
    if not found:
        raise RoundTripError(f"{port!r} is not pinned")
    for i in reversed(found):
        doc = _remove(doc, ("ui", "panels", i))
    return doc.text


def set_slider(text: str, target: str, low: float, high: float, step: float | None = None) -> str:
    """``ui.sliders.<node.port>: {min, max, step}``: the slider range of an input or param."""
    _split(target, "slider target")
    hint: dict[str, Any] = {"min": low, "max": high}
    if step is not None:
        hint["step"] = step
    return _set(_Doc(text), ("ui", "sliders", target), hint).text
