"""Property tests: what comes from users and wires never crashes the engine.

Driven by hypothesis (profiles in conftest.py: a small default for every run; a deep run with
``--hypothesis-profile=long``):

* arbitrary bytes, and mutated example graphs, through reading and validation: only
  :class:`GraphValidationError` / :class:`FlowgraphError` come out, each problem with a file and,
  where the text has one, a line;
* random well-typed graphs of core nodes through ``solve``: no exception escapes the scheduler,
  a failing node keeps its error, the rest still runs;
* random expressions through the expression compiler and evaluator: a compile error is an
  ExpressionError, an evaluation error an ordinary exception on the node, never a hang;
* arbitrary lines through the wire protocol's parser: only ProtocolError.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

import flowgraph
from flowgraph.errors import FlowgraphError, GraphValidationError
from flowgraph.expr import compile_expression
from flowgraph.spec import read_graph, resolve
from flowgraph_nodes.live import protocol

GRAPHS = sorted((Path(__file__).resolve().parent.parent / "graphs").glob("*.yaml"))
EXAMPLES = [p.read_text() for p in GRAPHS]
REGISTRY = flowgraph.Registry.default()


def check_file(tmp_path: Path, data: bytes) -> None:
    """Read and validate a file's bytes: fine, or our errors, each located."""
    path = tmp_path / "fuzz.yaml"
    path.write_bytes(data)
    try:
        spec = read_graph(path)
        resolve(spec, REGISTRY)
    except GraphValidationError as exc:
        assert exc.errors
        for e in exc.errors:
            assert e.location.file == str(path) and e.message
    except FlowgraphError:
        pass


@given(st.binary(max_size=400))
def test_arbitrary_bytes_are_valid_or_located_errors(tmp_path_factory, data):
    check_file(tmp_path_factory.mktemp("bytes"), data)


def mutate(text: str, draw) -> str:
    """One of: delete a span, insert random text, duplicate or swap lines, replace a character."""
    kind = draw(st.sampled_from(["delete", "insert", "duplicate", "swap", "replace"]))
    n = len(text)
    i = draw(st.integers(0, max(n - 1, 0)))
    if kind == "delete":
        j = draw(st.integers(i, min(n, i + 40)))
        return text[:i] + text[j:]
    if kind == "insert":
        junk = draw(st.text(alphabet=st.sampled_from(list(":{}[],-#&*!|>'\"\\ \n\tabcxyz0123.") + ["é", "\x00"]),
                            max_size=12))
        return text[:i] + junk + text[i:]
    lines = text.splitlines(keepends=True)
    k = draw(st.integers(0, max(len(lines) - 1, 0)))
    if kind == "duplicate" and lines:
        return "".join(lines[:k + 1] + lines[k:])
    if kind == "swap" and len(lines) > 1:
        m = draw(st.integers(0, len(lines) - 1))
        lines[k], lines[m] = lines[m], lines[k]
        return "".join(lines)
    c = draw(st.characters(blacklist_categories=("Cs",)))
    return text[:i] + c + text[i + 1:]


@given(st.sampled_from(EXAMPLES), st.data())
def test_mutated_example_graphs_are_valid_or_located_errors(tmp_path_factory, text, data):
    for _ in range(data.draw(st.integers(1, 3))):
        text = mutate(text, data.draw)
    check_file(tmp_path_factory.mktemp("mutated"), text.encode("utf-8", "surrogatepass"))


# -- random graphs of core nodes -------------------------------------------------------------------
VALUES = st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
                   st.booleans(), st.text(max_size=5),
                   st.lists(st.floats(-1e3, 1e3), max_size=4))
EXPRESSIONS = st.sampled_from(["x + y", "x * y - 1", "x / y", "x ** y", "sqrt(x)", "log(x)", "x // y", "x % y",
                               "max(x, y)", "x if x > y else y", "[x, y]", "sum(x)", "x[0]", "len(x)", "x and y",
                               "abs(x) + sin(y)", "x ** 2 ** y", "floor(x)", "norm(x)", "x == y"])


@st.composite
def core_graphs(draw):
    """A DAG of core.value and core.expression nodes (two inputs each, wired to earlier nodes)."""
    count = draw(st.integers(1, 12))
    nodes: dict[str, dict] = {}
    for k in range(count):
        if k < 2 or draw(st.booleans()):
            nodes[f"n{k}"] = {"type": "core.value", "params": {"value": draw(VALUES)}}
        else:
            a, b = draw(st.integers(0, k - 1)), draw(st.integers(0, k - 1))
            port = lambda j: f"n{j}.value" if nodes[f"n{j}"]["type"] == "core.value" else f"n{j}.result"  # noqa: E731
            nodes[f"n{k}"] = {"type": "core.expression", "params": {"expr": draw(EXPRESSIONS)},
                              "in": {"x": port(a), "y": port(b)}}
    return {"flowgraph": 1, "nodes": nodes}


@pytest.mark.filterwarnings("ignore::RuntimeWarning")     # numpy's nan/inf warnings on arrays, as documented
@given(core_graphs())
def test_random_core_graphs_never_raise_out_of_solve(data):
    try:
        g = flowgraph.load(data, registry=REGISTRY)
    except GraphValidationError:
        return                                   # e.g. an expression that does not use both inputs
    try:
        g.solve()
        g.run(ticks=2)
        for nid, stt in g.problems.items():
            assert stt.state in ("error", "skipped", "warning") and (stt.message or stt.warnings), nid
    finally:
        g.close()


# -- expressions -----------------------------------------------------------------------------------
TOKENS = ["x", "y", "1", "2", "0", "-1", "2.5", "1e308", "pi", "nan", "inf", "+", "-", "*", "/", "//", "%", "**",
          "^", "(", ")", "[", "]", ",", "<", "==", "and", "or", "not", "if", "else", "sin", "sqrt", "max", "sum",
          "round", "4096", "64"]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@given(st.lists(st.sampled_from(TOKENS), max_size=25),
       st.one_of(st.integers(-10**30, 10**30), st.floats(), st.lists(st.floats(), max_size=3)),
       st.one_of(st.integers(-100, 100), st.floats()))
def test_random_expressions_compile_or_fail_cleanly(tokens, x, y):
    source = " ".join(tokens)
    try:
        e = compile_expression(source)
    except flowgraph.ExpressionError:
        return
    values = {name: (x if name == "x" else y) for name in e.variables}
    try:
        e.evaluate(**values)
    except (ArithmeticError, ValueError, TypeError, IndexError):
        pass                                     # an ordinary error: it stays on the node


# -- the wire protocol -----------------------------------------------------------------------------
@given(st.binary(max_size=120))
def test_protocol_parser_takes_any_line(line):
    try:
        protocol.parse_line(line)
    except protocol.ProtocolError:
        pass


@given(st.text(alphabet=st.sampled_from(list("okerv0123456789 *ABCDEF-\t") + ["\x00", "é"]), max_size=40))
def test_protocol_parser_takes_near_miss_lines(text):
    try:
        protocol.parse_line(text.encode("utf-8"))
    except protocol.ProtocolError:
        pass
