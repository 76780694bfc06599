"""Tests of the built-in node library (nodes/core.py), each through small graphs loaded from YAML."""
from __future__ import annotations

import csv
import logging
import math
import os
import textwrap

import numpy as np
import pytest

from flowgraph import GraphValidationError, NodeError


def solved(load, text):
    g = load(text)
    g.solve()
    return g


def raw(path) -> str:
    """The file's text with its line endings as written (csv writes \r\n)."""
    return path.read_bytes().decode("utf-8")


def rows_of(path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.reader(fh))


# --------------------------------------------------------------------------
# core.value
# --------------------------------------------------------------------------

@pytest.mark.parametrize("yaml_value, expected", [
    ("2.5", 2.5), ("3", 3), ("-1e3", -1000.0), ("true", True), ("hello", "hello"), ("'3'", "3"),
    ("[1, 2, 3]", [1, 2, 3]), ("[a, b]", ["a", "b"]), ("{x: 1}", {"x": 1}), ("null", None),
])
def test_value_passes_its_constant_through_unchanged(load, yaml_value, expected):
    g = solved(load, f"""
        nodes:
          v: {{type: core.value, params: {{value: {yaml_value}}}}}
        """)
    got = g.get("v.value")
    assert got == expected
    assert type(got) is type(expected)
    assert g.status("v").state == "ok"


def test_value_set_changes_downstream(load):
    g = solved(load, """
        nodes:
          v: {type: core.value, params: {value: 2}}
          d: {type: core.expression, params: {expr: "x * 10"}, in: {x: v.value}}
        """)
    assert g.get("d.result") == 20
    g.set("v.value", "abc")
    g.solve()
    assert g.get("v.value") == "abc"
    assert g.status("d").state == "error"
    g.set("v.value", 0.5)
    assert g.solve() == 2
    assert g.get("d.result") == 5.0


def test_value_without_value_is_a_load_error(load):
    with pytest.raises(GraphValidationError) as info:
        load("""
            nodes:
              v: {type: core.value}
            """)
    assert [str(e) for e in info.value.errors] == [
        "<text>:3:6: node 'v' (core.value): missing required input 'value' (any); "
        "wire it in 'in' or give a value in 'params' [nodes.v.in.value]"]


# --------------------------------------------------------------------------
# core.expression
# --------------------------------------------------------------------------

@pytest.mark.parametrize("expr, inputs, expected", [
    ("x * y + 1", {"x": 2.0, "y": 3.0}, 7.0),
    ("hypot(a, b)", {"a": 3.0, "b": 4.0}, 5.0),
    ("x ^ 2", {"x": 3}, 9),
    ("x if x > 0 else -x", {"x": -4.0}, 4.0),
    ("0 < x < 1", {"x": 0.5}, True),
    ("sqrt(x) + pi", {"x": 4.0}, 2.0 + math.pi),
    ("max(a, b) - min(a, b)", {"a": 2.0, "b": 7.0}, 5.0),
])
def test_expression_formulas(load, expr, inputs, expected):
    nodes = "\n".join(f"  {k}: {{type: core.value, params: {{value: {v!r}}}}}" for k, v in inputs.items())
    wires = ", ".join(f"{k}: {k}.value" for k in inputs)
    g = solved(load, f"nodes:\n{nodes}\n  e: {{type: core.expression, params: {{expr: {expr!r}}}, in: {{{wires}}}}}\n")
    assert g.get("e.result") == pytest.approx(expected)
    assert type(g.get("e.result")) is type(expected)


def test_expression_ports_come_from_the_formula(load):
    g = load("""
        nodes:
          e: {type: core.expression, params: {expr: "b * a + c", a: 1, b: 2, c: 3}}
        """)
    g.solve()
    assert g.get("e.result") == 5
    assert sorted(g.nodes[0].inputs) == ["a", "b", "c"]
    assert list(g.nodes[0].outputs) == ["result"]


def test_expression_without_inputs(load):
    g = solved(load, """
        nodes:
          e: {type: core.expression, params: {expr: "2 ** 10"}}
        """)
    assert g.get("e.result") == 1024


def test_expression_arrays_elementwise(load):
    g = solved(load, """
        nodes:
          a: {type: core.expression, params: {expr: "[1, 2, 3]"}}
          b: {type: core.expression, params: {expr: "a * 2 + 1"}, in: {a: a.result}}
          s: {type: core.expression, params: {expr: "sum(b)"}, in: {b: b.result}}
          c: {type: core.expression, params: {expr: "a * b"}, in: {a: a.result, b: b.result}}
        """)
    b = g.get("b.result")
    assert isinstance(b, np.ndarray)
    np.testing.assert_array_equal(b, [3.0, 5.0, 7.0])
    np.testing.assert_array_equal(g.get("c.result"), [3.0, 10.0, 21.0])
    assert g.get("s.result") == 15.0


def test_expression_list_inputs_use_longest_list_matching(load):
    g = solved(load, """
        nodes:
          s: {type: core.value, params: {value: [1, 2, 3]}}
          l: {type: core.value, params: {value: [10, 20]}}
          one: {type: core.expression, params: {expr: "a * 2"}, in: {a: s.value}}
          two: {type: core.expression, params: {expr: "a + b"}, in: {a: s.value, b: l.value}}
          mix: {type: core.expression, params: {expr: "a + b", b: 100}, in: {a: s.value}}
          empty: {type: core.expression, params: {expr: "a + 1", a: []}}
        """)
    assert g.get("one.result") == [2, 4, 6]
    # the shorter list repeats its last item
    assert g.get("two.result") == [11, 22, 23]
    assert g.get("mix.result") == [101, 102, 103]
    assert g.get("empty.result") == []


def test_expression_error_stays_on_the_node_and_downstream_is_skipped(load):
    g = solved(load, """
        nodes:
          x: {type: core.value, params: {value: 0}}
          d: {type: core.expression, params: {expr: "1/x"}, in: {x: x.value}}
          e: {type: core.expression, params: {expr: "d + 1"}, in: {d: d.result}}
          ok: {type: core.expression, params: {expr: "x + 1"}, in: {x: x.value}}
        """)
    assert g.status("d").state == "error"
    assert g.status("d").message == "ZeroDivisionError: division by zero"
    assert g.status("e").state == "skipped"
    assert g.status("e").message == "upstream d.result has no value (failed or skipped)"
    assert g.get("ok.result") == 1
    with pytest.raises(NodeError, match=r"^d\.result: has no value \(error: ZeroDivisionError"):
        g.get("d.result")
    g.set("x.value", 4)
    g.solve()
    assert g.get("e.result") == 1.25
    assert g.problems == {}


@pytest.mark.parametrize("expr, message, col", [
    # the column points into the formula: just past "x +", and at "result"
    ("x +", "node 'e' (core.expression): unexpected end of expression (at column 4 of 'x +')", 49),
    ("result + 1", "node 'e' (core.expression): variable name 'result' is reserved "
                   "(at column 1 of 'result + 1')", 46),
])
def test_expression_bad_formula_is_a_load_error(load, expr, message, col):
    with pytest.raises(GraphValidationError) as info:
        load(f"""
            nodes:
              e: {{type: core.expression, params: {{expr: {expr!r}}}}}
            """)
    (err,) = info.value.errors
    assert err.message == message
    assert err.field == "nodes.e.params.expr"
    assert (err.location.line, err.location.col) == (3, col)


def test_expression_missing_variable_is_a_load_error(load):
    with pytest.raises(GraphValidationError) as info:
        load("""
            nodes:
              e: {type: core.expression, params: {expr: "a + b", a: 1}}
            """)
    assert [e.message for e in info.value.errors] == [
        "node 'e' (core.expression): missing required input 'b' (any); "
        "wire it in 'in' or give a value in 'params'"]


# --------------------------------------------------------------------------
# core.series and core.range
# --------------------------------------------------------------------------

def test_series(load):
    g = solved(load, """
        nodes:
          s: {type: core.series, params: {start: 1, step: 0.5, count: 4}}
          d: {type: core.series}
          z: {type: core.series, params: {count: 0}}
        """)
    assert g.get("s.result") == [1.0, 1.5, 2.0, 2.5]
    assert g.get("d.result") == [float(k) for k in range(10)]
    assert g.get("z.result") == []


def test_series_negative_count_is_a_node_error(load):
    g = solved(load, """
        nodes:
          s: {type: core.series, params: {count: -2}}
          r: {type: core.range, params: {steps: 2}}
        """)
    st = g.status("s")
    assert (st.state, st.message) == ("error", "ValueError: count must be >= 0, got -2")
    assert g.get("r.result") == [0.0, 0.5, 1.0]


def test_range_count_and_endpoints(load):
    g = solved(load, """
        nodes:
          r: {type: core.range, params: {start: -1, end: 1, steps: 4}}
          d: {type: core.range}
          one: {type: core.range, params: {start: 2, end: 3, steps: 1}}
          down: {type: core.range, params: {start: 1, end: 0, steps: 2}}
        """)
    assert g.get("r.result") == [-1.0, -0.5, 0.0, 0.5, 1.0]
    d = g.get("d.result")
    assert len(d) == 11
    assert d[0] == 0.0 and d[-1] == 1.0        # the end point is exact, not 0.9999...
    assert d == pytest.approx([k / 10 for k in range(11)])
    assert g.get("one.result") == [2.0, 3.0]
    assert g.get("down.result") == [1.0, 0.5, 0.0]


@pytest.mark.parametrize("steps", [0, -3])
def test_range_bad_steps_is_a_node_error_and_the_graph_still_runs(load, steps):
    g = load(f"""
        nodes:
          r: {{type: core.range, params: {{steps: {steps}}}}}
          n: {{type: core.list_item, params: {{index: -1}}, in: {{list: r.result}}}}
          other: {{type: core.range, params: {{steps: 2}}}}
        """)
    g.solve()
    st = g.status("r")
    assert st.state == "error"
    assert st.message == f"ValueError: steps must be >= 1, got {steps}"
    assert g.status("n").state == "skipped"
    assert g.get("other.result") == [0.0, 0.5, 1.0]
    g.set("r.steps", 2)
    g.solve()
    assert g.get("n.item") == 1.0
    assert g.problems == {}


def test_range_fractional_steps_is_a_load_error(load):
    with pytest.raises(GraphValidationError) as info:
        load("""
            nodes:
              r: {type: core.range, params: {steps: 2.5}}
            """)
    assert [e.message for e in info.value.errors] == [
        "node 'r' (core.range): input 'steps': expected int, got 2.5 (float)"]


# --------------------------------------------------------------------------
# core.list_item
# --------------------------------------------------------------------------

LIST = """
nodes:
  l: {type: core.value, params: {value: [10, 20, 30]}}
  i: {type: core.list_item, params: {index: INDEX, wrap: WRAP}, in: {list: l.value}}
"""


@pytest.mark.parametrize("index, wrap, expected", [
    (0, "false", 10), (2, "false", 30), (-1, "false", 30), (-3, "false", 10),
    (3, "true", 10), (7, "true", 20), (-4, "true", 30), (-1, "true", 30),
])
def test_list_item(load, index, wrap, expected):
    g = solved(load, LIST.replace("INDEX", str(index)).replace("WRAP", wrap))
    assert g.get("i.item") == expected


@pytest.mark.parametrize("index", [3, -4, 100])
def test_list_item_out_of_range(load, index):
    g = solved(load, LIST.replace("INDEX", str(index)).replace("WRAP", "false"))
    st = g.status("i")
    assert st.state == "error"
    assert st.message == f"IndexError: index {index} out of range for a list of 3"


@pytest.mark.parametrize("wrap", ["false", "true"])
def test_list_item_empty_list(load, wrap):
    g = solved(load, f"""
        nodes:
          i: {{type: core.list_item, params: {{list: [], wrap: {wrap}}}}}
        """)
    st = g.status("i")
    assert (st.state, st.message) == ("error", "IndexError: the list is empty")


def test_list_item_list_of_indices_gives_a_list_of_items(load):
    g = solved(load, """
        nodes:
          l: {type: core.value, params: {value: [10, 20, 30]}}
          ix: {type: core.value, params: {value: [0, -1, 4]}}
          i: {type: core.list_item, params: {wrap: true}, in: {list: l.value, index: ix.value}}
        """)
    assert g.get("i.item") == [10, 30, 20]


def test_list_item_of_an_array_and_of_a_range(load):
    g = solved(load, """
        nodes:
          a: {type: core.expression, params: {expr: "[1.5, 2.5, 3.5]"}}
          i: {type: core.list_item, params: {index: 1}, in: {list: a.result}}
          r: {type: core.range, params: {steps: 4}}
          j: {type: core.list_item, params: {index: -2}, in: {list: r.result}}
        """)
    assert g.get("i.item") == 2.5
    assert g.get("j.item") == 0.75


# --------------------------------------------------------------------------
# core.timer
# --------------------------------------------------------------------------

TIMER = """
nodes:
  t: {type: core.timer}
"""


def test_timer_before_any_tick(load):
    g = solved(load, TIMER)
    assert (g.get("t.elapsed"), g.get("t.ticks")) == (0.0, 0)


def test_timer_elapsed_is_the_sum_of_dt(load):
    g = load(TIMER)
    dts = [0.1, 0.25, 0.05, 1.0]
    for k, dt in enumerate(dts, 1):
        g.tick(dt)
        assert g.get("t.ticks") == k
        assert g.get("t.elapsed") == pytest.approx(sum(dts[:k]))
    assert type(g.get("t.elapsed")) is float
    assert type(g.get("t.ticks")) is int


def test_timer_run_with_dt(load):
    g = load(TIMER)
    stats = g.run(ticks=5, dt=0.2)
    assert stats.ticks == 5
    assert g.get("t.ticks") == 5
    assert g.get("t.elapsed") == pytest.approx(1.0)


def test_timer_solve_without_tick_adds_no_time(load):
    g = load(TIMER)
    g.tick(0.5)
    g.solve()
    g.solve()
    assert (g.get("t.elapsed"), g.get("t.ticks")) == (0.5, 1)


def test_timer_reset(load):
    g = load(TIMER)
    g.tick(0.5)
    g.tick(0.5)
    assert g.get("t.ticks") == 2
    g.set("t.reset", True)
    g.tick(0.5)
    assert (g.get("t.elapsed"), g.get("t.ticks")) == (0.0, 0)
    g.tick(0.5)                                   # held at zero while reset is true
    assert (g.get("t.elapsed"), g.get("t.ticks")) == (0.0, 0)
    g.set("t.reset", False)
    g.tick(0.25)
    assert (g.get("t.elapsed"), g.get("t.ticks")) == (0.25, 1)


def test_timer_reset_wired(load):
    g = load("""
        nodes:
          t: {type: core.timer, in: {reset: r.result}}
          r: {type: core.expression, params: {expr: "n >= 3"}, in: {n: {from: t.ticks, delay: 1, initial: 0}}}
        """)
    seen = []
    for _ in range(6):
        g.tick(1.0)
        seen.append(g.get("t.ticks"))
    # reset is seen one tick late (delayed wire): 1, 2, 3, then reset, then counting again
    assert seen == [1, 2, 3, 0, 1, 2]


def test_timer_keeps_counting_time_while_its_input_has_no_value(load):
    # reset comes from a node that fails for a while: the timer is skipped in those ticks, but
    # the time that passed must not be lost when it runs again.
    g = load("""
        nodes:
          x: {type: core.value, params: {value: 0}}
          r: {type: core.expression, params: {expr: "1 / x > 100"}, in: {x: x.value}}
          t: {type: core.timer, in: {reset: r.result}}
        """)
    for _ in range(3):
        g.tick(0.1)
    assert g.status("t").state == "skipped"
    g.set("x.value", 1)
    g.tick(0.1)
    assert g.status("t").state == "ok"
    assert g.get("t.ticks") == 4
    assert g.get("t.elapsed") == pytest.approx(0.4)


def test_timer_state_is_per_instance(load):
    g1, g2 = load(TIMER), load(TIMER)
    g1.tick(1.0)
    g1.tick(1.0)
    g2.tick(3.0)
    assert g1.get("t.elapsed") == 2.0 and g2.get("t.elapsed") == 3.0


# --------------------------------------------------------------------------
# core.print
# --------------------------------------------------------------------------

def test_print_logs_to_flowgraph_print_and_outputs_the_text(load, caplog):
    caplog.set_level(logging.INFO, logger="flowgraph.print")
    g = solved(load, """
        nodes:
          v: {type: core.value, params: {value: 2.5}}
          p: {type: core.print, in: {value: v.value}}
          q: {type: core.print, params: {label: "speed", format: ".3f"}, in: {value: v.value}}
        """)
    assert g.get("p.text") == "p: 2.5"
    assert g.get("q.text") == "speed: 2.500"
    records = [(r.name, r.levelno, r.getMessage()) for r in caplog.records]
    assert records == [("flowgraph.print", logging.INFO, "p: 2.5"),
                       ("flowgraph.print", logging.INFO, "speed: 2.500")]


def test_print_logs_again_only_when_the_value_changes(load, caplog):
    caplog.set_level(logging.INFO, logger="flowgraph.print")
    g = load("""
        nodes:
          v: {type: core.value, params: {value: 1}}
          p: {type: core.print, in: {value: v.value}}
        """)
    g.run(ticks=3)
    g.set("v.value", 2)
    g.run(ticks=2)
    assert [r.getMessage() for r in caplog.records] == ["p: 1", "p: 2"]


def test_print_shows_lists_text_and_numpy_values(load, caplog):
    caplog.set_level(logging.INFO, logger="flowgraph.print")
    g = solved(load, """
        nodes:
          l: {type: core.value, params: {value: [1, 2]}}
          s: {type: core.value, params: {value: hello}}
          a: {type: core.expression, params: {expr: "[1.5, 2.5]"}}
          i: {type: core.list_item, params: {index: 1}, in: {list: a.result}}
          pl: {type: core.print, in: {value: l.value}}
          ps: {type: core.print, in: {value: s.value}}
          pi: {type: core.print, in: {value: i.item}}
          pf: {type: core.print, params: {format: ".2f"}, in: {value: l.value}}
        """)
    assert g.get("pl.text") == "pl: [1, 2]"          # list access: the whole list, once
    assert g.get("ps.text") == "ps: hello"
    assert g.get("pi.text") == "pi: 2.5"             # a numpy float64, shown as a number
    assert g.get("pf.text") == "pf: [1, 2]"          # a format that does not apply is ignored
    assert len(caplog.records) == 4


def test_print_with_quiet_logger_still_outputs(load, caplog):
    caplog.set_level(logging.WARNING, logger="flowgraph.print")
    g = solved(load, """
        nodes:
          p: {type: core.print, params: {value: 3}}
        """)
    assert g.get("p.text") == "p: 3"
    assert caplog.records == []


# --------------------------------------------------------------------------
# core.csv_write
# --------------------------------------------------------------------------

def csv_graph(path, *, extra: str = "", values: str = "v.value", value: str = "{t: 1, x: 2.5}") -> str:
    return f"""
        nodes:
          v: {{type: core.value, params: {{value: {value}}}}}
          w: {{type: core.csv_write, params: {{path: {str(path)!r}{extra}}}, in: {{values: {values}}}}}
        """


def test_csv_header_from_mapping_keys(load, tmp_path):
    out = tmp_path / "log.csv"
    g = solved(load, csv_graph(out))
    assert g.get("w.rows") == 1
    assert g.get("w.file") == str(out)
    g.set("v.value", {"t": 2, "x": 3.5})
    g.solve()
    assert g.get("w.rows") == 2
    g.close()                                     # a writer thread writes the rows: all of them by close
    assert raw(out) == "t,x\r\n1,2.5\r\n2,3.5\r\n"


def test_csv_header_param_selects_and_orders_mapping_columns(load, tmp_path):
    out = tmp_path / "log.csv"
    g = solved(load, csv_graph(out, extra=", header: [x, missing, t]", value="{t: 1, x: 2, y: 3}"))
    g.close()
    assert rows_of(out) == [["x", "missing", "t"], ["2", "", "1"]]
    assert g.get("w.rows") == 1


def test_csv_list_rows_without_header(load, tmp_path):
    out = tmp_path / "log.csv"
    g = solved(load, csv_graph(out, value="[1, 2.5, hello, true]"))
    g.set("v.value", [3, None, "a,b"])
    g.solve()
    g.close()
    assert rows_of(out) == [["1", "2.5", "hello", "True"], ["3", "", "a,b"]]
    assert g.get("w.rows") == 2


def test_csv_list_rows_with_header_and_arrays_flattened(load, tmp_path):
    out = tmp_path / "log.csv"
    g = load(f"""
        nodes:
          t: {{type: core.timer}}
          a: {{type: core.expression, params: {{expr: "[n, n * 2, inf if n > 2 else n]"}}, in: {{n: t.ticks}}}}
          w: {{type: core.csv_write, params: {{path: {str(out)!r}, header: [n, twice, third]}}, in: {{values: a.result}}}}
        """)
    g.run(ticks=3, dt=0.1)
    assert g.get("w.rows") == 3
    g.close()
    assert rows_of(out) == [["n", "twice", "third"], ["1.0", "2.0", "1.0"], ["2.0", "4.0", "2.0"],
                            ["3.0", "6.0", "inf"]]


def test_csv_appends_to_an_existing_file_without_rewriting_the_header(load, tmp_path):
    out = tmp_path / "log.csv"
    out.write_text("t,x\r\n0,0.5\r\n")
    g = solved(load, csv_graph(out))
    g.close()
    assert raw(out) == "t,x\r\n0,0.5\r\n1,2.5\r\n"
    g2 = solved(load, csv_graph(out, value="{t: 5, x: 6}"))
    assert g2.get("w.rows") == 1                  # rows written by this graph
    g2.close()
    assert rows_of(out) == [["t", "x"], ["0", "0.5"], ["1", "2.5"], ["5", "6"]]


def test_csv_never_truncates_even_if_nothing_is_written(load, tmp_path):
    out = tmp_path / "log.csv"
    out.write_text("keep me\n")
    g = load(csv_graph(out))                        # loaded, never solved
    g.close()
    assert raw(out) == "keep me\n"


def test_csv_overwrite_true_starts_a_new_file(load, tmp_path):
    out = tmp_path / "log.csv"
    out.write_text("old,stuff\n1,2\n")
    g = solved(load, csv_graph(out, extra=", overwrite: true"))
    g.close()
    assert raw(out) == "t,x\r\n1,2.5\r\n"


def test_csv_relative_path_is_resolved_against_the_graph_file_folder(load, tmp_path, monkeypatch):
    folder = tmp_path / "project"
    folder.mkdir()
    graph_file = folder / "g.yaml"
    graph_file.write_text("flowgraph: 1\n" + textwrap.dedent(csv_graph("logs/out.csv")).strip() + "\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    g = load(str(graph_file))
    g.solve()
    target = folder / "logs" / "out.csv"          # the logs folder is created
    assert g.get("w.file") == str(target)
    g.close()
    assert rows_of(target) == [["t", "x"], ["1", "2.5"]]
    assert list(elsewhere.iterdir()) == []


def test_csv_graph_from_text_resolves_against_the_working_directory(load, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    g = solved(load, csv_graph("rel.csv"))
    assert g.get("w.file") == str(tmp_path / "rel.csv")
    assert (tmp_path / "rel.csv").exists()


def _fds_open_on(path) -> list[str]:
    fd_dir = "/proc/self/fd"
    if not os.path.isdir(fd_dir):
        pytest.skip("needs /proc/self/fd")
    found = []
    for fd in os.listdir(fd_dir):
        try:
            if os.readlink(os.path.join(fd_dir, fd)) == str(path):
                found.append(fd)
        except OSError:
            pass
    return found


def test_csv_close_closes_the_file(load, tmp_path):
    out = tmp_path / "log.csv"
    g = solved(load, csv_graph(out))
    assert len(_fds_open_on(out)) == 1
    g.close()
    assert _fds_open_on(out) == []
    g.close()                                     # a second close is harmless
    assert raw(out) == "t,x\r\n1,2.5\r\n"


def test_csv_unwritable_path_is_a_node_error(load, tmp_path):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    g = solved(load, csv_graph(folder))
    st = g.status("w")
    assert st.state == "error"
    assert st.message.startswith("IsADirectoryError: ")
    assert str(folder) in st.message
    assert g.status("v").state == "ok"


def test_csv_missing_path_param_is_a_load_error(load):
    with pytest.raises(GraphValidationError) as info:
        load("""
            nodes:
              w: {type: core.csv_write, params: {values: [1]}}
            """)
    assert [e.message for e in info.value.errors] == ["node 'w' (core.csv_write): missing required param 'path'"]


def test_csv_written_once_per_evaluation_not_per_tick(load, tmp_path):
    out = tmp_path / "log.csv"
    g = load(csv_graph(out, value="[1, 2]"))
    g.run(ticks=5)                                # the value never changes: one row
    g.close()
    assert rows_of(out) == [["1", "2"]]
    assert g.get("w.rows") == 1


# ------------------------------------------------------------------ format, throttle, printing
def test_format_makes_a_line_from_a_template(load):
    g = load("""
        nodes:
          r: {type: core.value, params: {value: 402.37}}
          lat: {type: core.value, params: {value: 0.00196}}
          p: {type: core.value, params: {value: [12.1, 58758.0, 3.0]}}
          f:
            type: core.format
            params: {template: "{rate:.0f} commands/s, latency {lat:.2e} s, positions {p:.1f}, raw {p}"}
            in: {rate: r.value, lat: lat.value, p: p.value}
    """)
    g.solve()
    assert g.get("f.text") == ("402 commands/s, latency 1.96e-03 s, positions [12.1, 58758.0, 3.0], "
                               "raw [12.1, 58758.0, 3.0]")


@pytest.mark.parametrize("template, message", [
    ("{x.__class__}", "must be a name"), ("{x[0]}", "must be a name"), ("{x!r}", "conversions"),
    ("{x:{y}}", "not a format spec"), ("{", "param 'template'")])
def test_format_refuses_attribute_access_and_nested_fields(load, template, message):
    from flowgraph.errors import GraphValidationError

    with pytest.raises(GraphValidationError, match=message):
        load(f"nodes:\n  f: {{type: core.format, params: {{template: {template!r}}}}}\n")


def test_throttle_passes_a_value_at_most_every_interval(load):
    g = load("""
        nodes:
          t: {type: core.timer}
          th: {type: core.throttle, params: {interval: 0.5}, in: {value: t.ticks}}
    """)
    seen = []
    for _ in range(12):
        g.run(ticks=1, dt=0.1)
        seen.append(g.get("th.result"))
    assert seen == [1, 1, 1, 1, 1, 6, 6, 6, 6, 6, 11, 11]


def test_print_shows_numbers_as_people_read_them():
    import numpy as np

    from flowgraph_nodes.core.nodes import _show

    assert _show(np.array([1.21e1, 5.8758e4, 3.0])) == "[12.1, 58758.0, 3.0]"
    assert _show(0.04999999999999999) == "0.05"
    assert _show([0.1, 2, 1e-7]) == "[0.1, 2, 1e-07]"
