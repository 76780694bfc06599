"""Tests of the ``flowgraph`` command line (flowgraph.cli).

Most tests call ``main([...])`` in-process; a few run the installed console
script (or ``python -m flowgraph.cli``) in a subprocess, among them the
``--watch`` tests, which poll the process's output with a generous timeout and
never rely on fixed sleeps.
"""
from __future__ import annotations

import json
import logging
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from flowgraph.cli import main

ROOT = Path(__file__).resolve().parents[1]
HELLO = str(ROOT / "graphs" / "hello.yaml")
TIMEOUT = 20.0

STATS_KEYS = {"ticks", "elapsed_s", "achieved_rate_hz", "target_rate_hz", "worst_tick_ms", "p50_tick_ms",
              "p99_tick_ms", "slow_ticks", "interrupted"}

# A custom node whose close() leaves a trace on disk, to check that a stop closes every node.
MARKER_PLUGIN = """
import os
from flowgraph import Input, Node, Output, Param, node


class Marker(Node):
    '''Passes x on; appends "closed <id>" to a file when closed.'''
    type_name = "test.marker"
    path = Param(type=str, doc="file written by close()")
    x = Input(0.0, type=float)
    out = Output(float)

    def compute(self, x):
        return x

    def close(self):
        with open(os.path.join(self.base_dir, self.params["path"]), "a") as fh:
            fh.write(f"closed {self.id}\\n")


@node("my.scale")
def scale(x: float = 0.0, factor: float = 2.0) -> float:
    '''Multiply by a factor.'''
    return x * factor
"""


def cli(capsys, *args: str) -> tuple[int, str, str]:
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text).lstrip("\n"))
    return path


@pytest.fixture
def plugin(tmp_path) -> Path:
    return write(tmp_path / "plugins" / "marker_nodes.py", MARKER_PLUGIN)


@pytest.fixture(autouse=True)
def forget_user_modules():
    yield
    for name in list(sys.modules):
        if name.startswith("flowgraph_user_nodes."):
            del sys.modules[name]


ERR_GRAPH = """
flowgraph: 1
nodes:
  x: {type: core.value, params: {value: 0}}
  d: {type: core.expression, params: {expr: "1/x"}, in: {x: x.value}}
  e: {type: core.expression, params: {expr: "d + 1"}, in: {d: d.result}}
"""

BAD_GRAPH = """
flowgraph: 1
nodes:
  a: {type: core.valu, params: {value: 2.0}}
  b: {type: core.expression, params: {expr: "x + 1"}, in: {x: aa.value}}
  c: {type: core.expression, params: {expr: "x +"}, in: {x: b.result}}
  p: {type: core.expression, params: {expr: "q + 1"}, in: {q: q.result}}
  q: {type: core.expression, params: {expr: "p + 1"}, in: {p: p.result}}
  s: {type: core.series, params: {count: many}}
outputs: {x: b.reslt}
"""


def error_lines(err: str, path) -> list[str]:
    lines = err.splitlines()
    pattern = re.compile(re.escape(str(path)) + r":\d+:\d+: \S")
    bad = [line for line in lines if not pattern.match(line)]
    assert not bad, f"lines not in file:line:col: form: {bad}"
    return lines


# --------------------------------------------------------------------------
# run
# --------------------------------------------------------------------------

def test_run_hello(capsys):
    rc, out, err = cli(capsys, "run", HELLO)
    assert rc == 0
    assert out == "result = 5.0\ntotal = 5.0\n"
    assert err == ""                       # one tick, no rate: no summary


def test_run_set_ticks_json(capsys):
    rc, out, err = cli(capsys, "run", HELLO, "--set", "a.value=3", "--ticks", "10", "--json")
    assert rc == 0
    data = json.loads(out)
    assert data["graph"] == "hello"
    assert data["outputs"] == {"result": 10, "total": 100}
    assert data["ticks"] == 10
    assert data["nodes"] == {}
    assert set(data["stats"]) == STATS_KEYS
    assert data["stats"]["ticks"] == 10
    assert data["stats"]["target_rate_hz"] is None
    assert data["stats"]["interrupted"] is False
    assert data["stats"]["slow_ticks"] == 0
    assert re.fullmatch(r"10 ticks in \d+\.\d{3} s, \d+\.\d Hz, worst tick \d+\.\d\d ms, "
                        r"ticks p50 \d+\.\d\d / p99 \d+\.\d\d ms\n", err)


def test_run_several_sets(capsys, tmp_path):
    f = write(tmp_path / "two.yaml", """
        flowgraph: 1
        nodes:
          w: {type: core.value, params: {value: 3.0}}
          h: {type: core.value, params: {value: 4.0}}
          area: {type: core.expression, params: {expr: "w * h"}, in: {w: w.value, h: h.value}}
        """)
    rc, out, _ = cli(capsys, "run", f, "--set", "w.value=6", "--set", "h.value=0.5")
    assert (rc, out) == (0, "area.result = 3.0\n")


def test_run_set_a_param_and_an_input(capsys):
    # (the input set second: see test_run_set_only_a_param below)
    rc, out, _ = cli(capsys, "run", HELLO, "--set", "b.expr=x + y", "--set", "a.value=0.5", "--json")
    assert rc == 0
    assert json.loads(out)["outputs"] == {"result": 1.0, "total": 1.0}


def test_run_set_value_is_read_as_yaml(capsys):
    rc, out, _ = cli(capsys, "run", HELLO, "--set", "a.value=[1, 2]", "--json")
    assert rc == 0
    assert json.loads(out)["outputs"]["result"] == [2, 5]     # x * y + 1 for each item


def test_run_quiet_and_file_defaults(capsys, tmp_path):
    f = write(tmp_path / "three.yaml", """
        flowgraph: 1
        nodes:
          v: {type: core.value, params: {value: 2.0}}
          p: {type: core.print, in: {value: v.value}}
          acc: {type: core.expression, params: {expr: "s + 1"}, in: {s: {from: acc.result, delay: 1, initial: 0}}}
        outputs: {text: p.text, count: acc.result}
        run: {ticks: 3}
        """)
    rc, out, err = cli(capsys, "run", f)
    assert rc == 0
    assert out == "text = p: 2.0\ncount = 3\n"
    assert err.splitlines()[0] == "p: 2.0"                      # core.print logs once, to stderr
    assert err.splitlines()[1].startswith("3 ticks in ")
    rc, out, err = cli(capsys, "run", f, "-q", "--ticks", "5")
    assert (rc, out, err) == (0, "text = p: 2.0\ncount = 5\n", "")


def test_run_rate_reports_the_achieved_rate(capsys):
    rc, out, err = cli(capsys, "run", HELLO, "--ticks", "5", "--rate", "500", "--json")
    assert rc == 0
    stats = json.loads(out)["stats"]
    assert stats["ticks"] == 5
    assert stats["target_rate_hz"] == 500.0
    # paced ticks never start early: the achieved rate cannot exceed the target (it used to be
    # reported as 5/4 of it, the last tick being followed by no sleep)
    assert 0 < stats["achieved_rate_hz"] <= 500 * 1.01
    assert stats["elapsed_s"] >= 4 / 500
    summary = err.splitlines()[-1]
    m = re.fullmatch(r"5 ticks in \d+\.\d{3} s, (\d+\.\d) Hz \(target 500 Hz\), worst tick \d+\.\d\d ms"
                     r"(, \d+ slow)?", summary)
    assert m, summary
    assert float(m.group(1)) <= 505


def test_run_rate_from_the_file(capsys, tmp_path):
    f = write(tmp_path / "paced.yaml", """
        flowgraph: 1
        nodes:
          t: {type: core.timer}
        run: {ticks: 3, rate: 1000}
        """)
    rc, out, err = cli(capsys, "run", f, "--json")
    data = json.loads(out)
    assert rc == 0
    assert data["stats"]["target_rate_hz"] == 1000.0
    assert data["outputs"] == {"t.elapsed": pytest.approx(0.003), "t.ticks": 3}   # dt = nominal period


@pytest.mark.parametrize("args, message", [
    (["--rate", "0"], "argument --rate: must be a finite number > 0 (Hz), got '0'"),
    (["--rate", "-5"], "argument --rate: must be a finite number > 0 (Hz), got '-5'"),
    (["--rate", "inf"], "argument --rate: must be a finite number > 0 (Hz), got 'inf'"),
    (["--rate", "fast"], "argument --rate: expected a number of ticks per second, got 'fast'"),
    (["--ticks", "-1"], "argument --ticks: must be >= 0 (0: until Ctrl-C), got '-1'"),
    (["--ticks", "2.5"], "argument --ticks: expected a whole number, got '2.5'"),
])
def test_run_bad_rate_or_ticks_is_a_usage_error(capsys, args, message):
    with pytest.raises(SystemExit) as info:
        main(["run", HELLO, *args])
    assert info.value.code == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.splitlines()[-1] == f"flowgraph run: error: {message}"


def test_run_node_error_exits_1_and_names_the_node(capsys, tmp_path):
    f = write(tmp_path / "err.yaml", ERR_GRAPH)
    rc, out, err = cli(capsys, "run", f, "--ticks", "3")
    assert rc == 1
    assert out == "e.result = None\n"
    lines = err.splitlines()
    assert lines[:2] == ["error: node 'd' (core.expression): ZeroDivisionError: division by zero",
                         "skipped: node 'e' (core.expression): upstream d.result has no value (failed or skipped)"]
    assert len(lines) == 3 and lines[2].startswith("3 ticks in ")   # each problem is logged once


def test_run_node_error_json(capsys, tmp_path):
    f = write(tmp_path / "err.yaml", ERR_GRAPH)
    rc, out, err = cli(capsys, "run", f, "--json")
    assert rc == 1
    data = json.loads(out)
    assert data["outputs"] == {"e.result": None}
    assert data["nodes"] == {
        "d": {"state": "error", "message": "ZeroDivisionError: division by zero"},
        "e": {"state": "skipped", "message": "upstream d.result has no value (failed or skipped)"}}
    assert "error: node 'd' (core.expression): ZeroDivisionError: division by zero" in err


def test_run_error_fixed_with_set_exits_0(capsys, tmp_path):
    f = write(tmp_path / "err.yaml", ERR_GRAPH)
    rc, out, err = cli(capsys, "run", f, "--set", "x.value=4")
    assert (rc, out, err) == (0, "e.result = 1.25\n", "")


def test_run_invalid_file_exits_2_with_file_line_col(capsys, tmp_path):
    f = write(tmp_path / "bad.yaml", BAD_GRAPH)
    rc, out, err = cli(capsys, "run", f)
    assert rc == 2
    assert out == ""
    lines = error_lines(err, f)
    assert len(lines) == 6
    assert lines[0].startswith(f"{f}:3:13: unknown node type 'core.valu' (did you mean 'core.value'")
    assert lines[0].endswith("[nodes.a.type]")
    assert f"{f}:4:63: node 'b' input 'x': wire from unknown node 'aa'; did you mean 'a'? [nodes.b.in.x]" in lines
    assert (f"{f}:8:42: node 's' (core.series): input 'count': expected int, got 'many' (str) "
            "[nodes.s.params.count]") in lines
    assert any(line.startswith(f"{f}:7:6: cycle without a delay: ") for line in lines)


def test_run_yaml_syntax_error(capsys, tmp_path):
    f = tmp_path / "broken.yaml"
    f.write_text("flowgraph: 1\nnodes: {a: [1\n")
    rc, out, err = cli(capsys, "run", f)
    assert rc == 2
    (line,) = error_lines(err, f)
    assert line.startswith(f"{f}:3:1: could not parse YAML: ")


def test_run_missing_file(capsys, tmp_path):
    rc, out, err = cli(capsys, "run", tmp_path / "nope.yaml")
    assert (rc, out, err) == (2, "", f"error: {tmp_path / 'nope.yaml'}: no such file\n")


def test_run_a_directory(capsys, tmp_path):
    rc, out, err = cli(capsys, "run", tmp_path)
    assert (rc, out, err) == (2, "", f"error: {tmp_path}: Is a directory\n")


@pytest.mark.parametrize("setting, message", [
    ("a=3", "--set 'a=3': expected id.port=value"),
    ("a.value", "--set 'a.value': expected id.port=value"),
    ("zz.value=3", "zz: no such node in the graph"),
    ("a.nope=3", "a.nope: no input or param 'nope' (has: value)"),
    ("b.x=3", "b.x: input is wired from a.value; it cannot be set"),
    ("b.expr=3", "b.expr: expected str, got 3 (int)"),
    ("b.expr=x +", "b.expr: node 'b' (core.expression): unexpected end of expression (at column 4 of 'x +')"),
])
def test_run_set_errors(capsys, setting, message):
    rc, out, err = cli(capsys, "run", HELLO, "--set", setting)
    assert (rc, out, err) == (2, "", f"error: {message}\n")


def test_run_set_wrong_type_of_typed_input(capsys, tmp_path):
    f = write(tmp_path / "s.yaml", """
        flowgraph: 1
        nodes:
          s: {type: core.series, params: {count: 3}}
        """)
    rc, out, err = cli(capsys, "run", f, "--set", "s.count=abc")
    assert (rc, out, err) == (2, "", "error: s.count: expected int, got 'abc' (str)\n")
    rc, out, err = cli(capsys, "run", f, "--set", "s.count=2")
    assert (rc, out) == (0, "s.result = [0.0, 1.0]\n")


def test_run_set_error_still_closes_the_nodes(capsys, tmp_path, plugin):
    f = write(tmp_path / "g.yaml", """
        flowgraph: 1
        nodes:
          m: {type: test.marker, params: {path: closed.txt}}
        """)
    rc, out, err = cli(capsys, "run", f, "--nodes", plugin, "--set", "m.nope=1")
    assert rc == 2
    assert err == "error: m.nope: no input or param 'nope' (has: path, x)\n"
    assert (tmp_path / "closed.txt").read_text() == "closed m\n"


def test_run_closes_every_node_once(capsys, tmp_path, plugin):
    f = write(tmp_path / "g.yaml", """
        flowgraph: 1
        nodes:
          m: {type: test.marker, params: {path: closed.txt, x: 1.5}}
          n: {type: test.marker, params: {path: closed.txt}, in: {x: m.out}}
        """)
    rc, out, err = cli(capsys, "run", f, "--nodes", plugin, "--ticks", "4", "-q")
    assert (rc, out, err) == (0, "n.out = 1.5\n", "")
    assert sorted((tmp_path / "closed.txt").read_text().splitlines()) == ["closed m", "closed n"]


def test_run_shows_numpy_floats_as_numbers(capsys, tmp_path):
    f = write(tmp_path / "np.yaml", """
        flowgraph: 1
        nodes:
          a: {type: core.expression, params: {expr: "[1.5, 2.5]"}}
          i: {type: core.list_item, params: {index: 1}, in: {list: a.result}}
          v: {type: core.expression, params: {expr: "a * 2"}, in: {a: a.result}}
        outputs: {item: i.item, array: v.result}
        """)
    rc, out, err = cli(capsys, "run", f)
    assert (rc, out) == (0, "item = 2.5\narray = [3.0, 5.0]\n")


def test_run_trace_text(capsys):
    rc, out, err = cli(capsys, "run", HELLO, "--ticks", "3", "--trace")
    assert rc == 0
    assert out == ("[tick 0] result = 5.0, total = 5.0\n"
                   "[tick 1] result = 5.0, total = 10.0\n"
                   "[tick 2] result = 5.0, total = 15.0\n")


def test_run_trace_text_prints_only_changes(capsys, tmp_path):
    f = write(tmp_path / "const.yaml", """
        flowgraph: 1
        nodes:
          v: {type: core.value, params: {value: 1}}
        """)
    rc, out, err = cli(capsys, "run", f, "--ticks", "4", "--trace")
    assert (rc, out) == (0, "[tick 0] v.value = 1\n")


def test_run_trace_json_lines(capsys):
    rc, out, err = cli(capsys, "run", HELLO, "--ticks", "3", "--trace", "--json")
    assert rc == 0
    lines = [json.loads(line) for line in out.splitlines()]
    assert len(lines) == 4
    assert lines[:3] == [
        {"tick": k, "graph": "hello", "ticks": k + 1, "outputs": {"result": 5.0, "total": 5.0 * (k + 1)},
         "nodes": {}} for k in range(3)]
    assert lines[3]["outputs"] == {"result": 5.0, "total": 15.0}
    assert set(lines[3]["stats"]) == STATS_KEYS


def test_main_leaves_the_flowgraph_logger_as_it_found_it(capsys):
    logger = logging.getLogger("flowgraph")
    before = (list(logger.handlers), logger.level, logger.propagate)
    cli(capsys, "run", HELLO)
    assert (list(logger.handlers), logger.level, logger.propagate) == before


def test_version_and_usage(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out == "flowgraph 0.1.0\n"
    with pytest.raises(SystemExit) as info:
        main([])
    assert info.value.code == 2
    assert "the following arguments are required: COMMAND" in capsys.readouterr().err


# --------------------------------------------------------------------------
# validate
# --------------------------------------------------------------------------

def test_validate_ok(capsys, tmp_path):
    other = write(tmp_path / "err.yaml", ERR_GRAPH)        # fails at run time, valid as a file
    rc, out, err = cli(capsys, "validate", HELLO, other)
    assert (rc, out, err) == (0, f"{HELLO}: ok\n{other}: ok\n", "")


def test_validate_quiet(capsys):
    assert cli(capsys, "validate", "-q", HELLO) == (0, "", "")


def test_validate_invalid_reports_every_error(capsys, tmp_path):
    f = write(tmp_path / "bad.yaml", BAD_GRAPH)
    rc, out, err = cli(capsys, "validate", f)
    assert rc == 1
    assert out == ""
    lines = error_lines(err, f)
    # every problem of the file, in file order
    assert [line[len(str(f)):].split(":")[1:3] for line in lines] == [
        ["3", "13"], ["4", "63"], ["5", "49"], ["7", "6"], ["8", "42"], ["9", "14"]]
    assert (f"{f}:9:14: output 'x': node 'b' (core.expression) has no output 'reslt' (it has: result); "
            "did you mean 'result'? [outputs.x]") in lines
    assert (f"{f}:5:49: node 'c' (core.expression): unexpected end of expression (at column 4 of 'x +') "
            "[nodes.c.params.expr]") in lines


def test_validate_several_files(capsys, tmp_path):
    bad = write(tmp_path / "bad.yaml", BAD_GRAPH)
    broken = tmp_path / "broken.yaml"
    broken.write_text("flowgraph: 1\nnodes: {a: [1\n")
    missing = tmp_path / "missing.yaml"
    rc, out, err = cli(capsys, "validate", bad, HELLO, broken, missing)
    assert rc == 1
    assert out == f"{HELLO}: ok\n"
    lines = err.splitlines()
    assert lines[-1] == f"{missing}: No such file or directory"
    assert sum(line.startswith(f"{bad}:") for line in lines) == 6
    assert sum(line.startswith(f"{broken}:3:1: could not parse YAML") for line in lines) == 1
    assert len(lines) == 8


def test_validate_with_custom_nodes(capsys, tmp_path, plugin):
    f = write(tmp_path / "g.yaml", """
        flowgraph: 1
        nodes:
          s: {type: my.scale, params: {x: 2}}
        """)
    rc, out, err = cli(capsys, "validate", f)
    assert rc == 1
    assert err.startswith(f"{f}:3:13: unknown node type 'my.scale'")
    assert cli(capsys, "validate", f, "--nodes", plugin) == (0, f"{f}: ok\n", "")


# --------------------------------------------------------------------------
# nodes, describe
# --------------------------------------------------------------------------

def test_nodes_lists_every_core_type_with_ports_and_doc(capsys):
    rc, out, err = cli(capsys, "nodes")
    assert rc == 0 and err == ""
    lines = out.splitlines()
    names = [line.split()[0] for line in lines]
    assert names == sorted(names)
    for name in ["core.value", "core.expression", "core.series", "core.range", "core.list_item",
                 "core.timer", "core.print", "core.csv_write"]:
        assert name in names
    by_name = {line.split()[0]: re.sub(r"^\S+\s+", "", line) for line in lines}
    assert by_name["core.value"] == "(value) -> value  A constant value, set in the file or with --set id.value=...."
    assert by_name["core.expression"].startswith("(dynamic) [expr] -> result  A math formula of its inputs")
    assert by_name["core.csv_write"].startswith("(values) [path, header, overwrite, queue] -> rows, file, dropped  "
                                                "Append one CSV row")
    assert by_name["core.timer"] == ("(reset) -> elapsed, ticks  Elapsed time (seconds, the sum of tick dt) "
                                     "and tick count; expires itself every tick.")
    # the doc column is one line
    assert all("\n" not in line for line in lines)


def test_nodes_prefix_filter(capsys):
    rc, out, _ = cli(capsys, "nodes", "core.ti")
    assert rc == 0
    assert out.splitlines() == ["core.timer  (reset) -> elapsed, ticks  Elapsed time (seconds, the sum of tick dt) "
                                "and tick count; expires itself every tick."]
    assert cli(capsys, "nodes", "nothing.") == (0, "", "")


def test_nodes_json(capsys):
    rc, out, _ = cli(capsys, "nodes", "core.", "--json")
    data = json.loads(out)
    assert rc == 0
    assert list(data) == sorted(data)
    assert data["core.expression"]["dynamic_ports"] is True
    assert data["core.expression"]["params"] == {
        "expr": {"type": "str", "required": True, "doc": "the formula, e.g. 'x * y + 1'"}}
    assert data["core.value"]["inputs"]["value"] == {
        "type": "any", "required": True, "access": "item", "doc": "any constant: number, bool, text, list"}


def test_nodes_with_a_plugin_folder(capsys, tmp_path, plugin):
    rc, out, _ = cli(capsys, "nodes", "my.", "--nodes", plugin.parent)
    assert rc == 0
    assert out == "my.scale  (x, factor) -> result  Multiply by a factor.\n"
    rc, out, _ = cli(capsys, "nodes", "test.", "--nodes", plugin)
    assert out == 'test.marker  (x) [path] -> out  Passes x on; appends "closed <id>" to a file when closed.\n'


def test_describe_expression(capsys):
    rc, out, err = cli(capsys, "describe", "core.expression")
    assert rc == 0 and err == ""
    lines = out.splitlines()
    assert lines[:3] == ["core.expression", "===============",
                         "A math formula of its inputs; each free variable of expr is an input port."]
    assert "class node (setup, compute, close); defined in flowgraph_nodes.core.nodes" in lines
    i = lines.index("params:")
    assert lines[i + 1] == "  expr           str, required  the formula, e.g. 'x * y + 1'"
    i = lines.index("inputs:")
    assert lines[i + 1] == "  (depend on the params; see the doc above)"
    i = lines.index("outputs:")
    assert lines[i + 1] == "  result         any  the formula's value"


def test_describe_csv_write(capsys):
    rc, out, err = cli(capsys, "describe", "core.csv_write")
    assert rc == 0
    lines = out.splitlines()
    assert lines[0] == "core.csv_write"
    assert "The header is header if given, else the mapping's keys; it is written" in lines
    for expected in [
        "  path           str, required  file to append to (relative to the graph file)",
        "  header         list[str], default []  column names (default: keys of a mapping input)",
        "  overwrite      bool, default false  start a new file instead of appending (once per run, at the first row)",
        "  queue          int, default 1000  rows that may wait for the writer thread; more are dropped (and counted)",
        "  values         any, required, list access  the row: list of values, or {column: value}",
        "  rows           int  rows accepted for the file by this node since it was built",
        "  file           str  absolute path of the file written",
        "  dropped        int  rows that did not reach the file: queue full, or a failed write",
    ]:
        assert expected in lines
    assert lines.index("params:") < lines.index("inputs:") < lines.index("outputs:")


def test_describe_timer_shows_units_and_time_driven(capsys):
    rc, out, _ = cli(capsys, "describe", "core.timer")
    lines = out.splitlines()
    assert "class node (setup, compute, close), time-driven (tick); defined in flowgraph_nodes.core.nodes" in lines
    assert "  elapsed        float, unit s  time since start or reset" in lines
    assert "  reset          bool, default false  restart from zero while true" in lines
    assert "params:" not in lines


def test_describe_json(capsys):
    rc, out, _ = cli(capsys, "describe", "core.csv_write", "--json")
    assert rc == 0
    d = json.loads(out)
    assert d["type"] == "core.csv_write"
    assert d["module"] == "flowgraph_nodes.core.csvlog"
    assert (d["stateful"], d["time_driven"], d["dynamic_ports"]) == (True, False, False)
    assert d["doc"].startswith("Append one CSV row per evaluation")
    assert d["params"] == {
        "path": {"type": "str", "required": True, "doc": "file to append to (relative to the graph file)"},
        "header": {"type": "list[str]", "required": False, "default": [],
                   "doc": "column names (default: keys of a mapping input)"},
        "overwrite": {"type": "bool", "required": False, "default": False,
                      "doc": "start a new file instead of appending (once per run, at the first row)"},
        "queue": {"type": "int", "required": False, "default": 1000,
                  "doc": "rows that may wait for the writer thread; more are dropped (and counted)"}}
    assert d["inputs"] == {"values": {"type": "any", "required": True, "access": "list",
                                      "doc": "the row: list of values, or {column: value}"}}
    assert d["outputs"] == {"rows": {"type": "int", "doc": "rows accepted for the file by this node since it was built"},
                            "file": {"type": "str", "doc": "absolute path of the file written"},
                            "dropped": {"type": "int", "doc": "rows that did not reach the file: queue full, or a failed write"}}


def test_describe_custom_node(capsys, plugin):
    rc, out, _ = cli(capsys, "describe", "my.scale", "--nodes", plugin)
    assert rc == 0
    assert "  x              float, default 0.0" in out.splitlines()
    assert "  factor         float, default 2.0" in out.splitlines()
    assert out.splitlines()[:3] == ["my.scale", "========", "Multiply by a factor."]


def test_describe_unknown_type_suggests(capsys):
    rc, out, err = cli(capsys, "describe", "core.expresion")
    assert rc == 2 and out == ""
    assert err.startswith("error: unknown node type 'core.expresion' (did you mean 'core.expression'")
    assert err.endswith("?)\n")


def test_bad_nodes_path(capsys, tmp_path):
    rc, out, err = cli(capsys, "nodes", "--nodes", tmp_path / "nope.py")
    assert (rc, out, err) == (2, "", f"error: --nodes {tmp_path / 'nope.py'}: not a .py file or a folder\n")


def test_broken_plugin(capsys, tmp_path):
    f = write(tmp_path / "boom.py", "raise RuntimeError('no robot attached')\n")
    rc, out, err = cli(capsys, "run", HELLO, "--nodes", f)
    assert (rc, out, err) == (2, "", f"error: could not load node plugin {f}:1: RuntimeError: no robot attached\n")


def test_run_with_custom_nodes_file_and_folder(capsys, tmp_path, plugin):
    f = write(tmp_path / "g.yaml", """
        flowgraph: 1
        nodes:
          a: {type: core.value, params: {value: 1.5}}
          s: {type: my.scale, params: {factor: 4}, in: {x: a.value}}
        outputs: {scaled: s.result}
        """)
    assert cli(capsys, "run", f, "--nodes", plugin) == (0, "scaled = 6.0\n", "")
    assert cli(capsys, "run", f, "--nodes", plugin.parent, "--set", "a.value=2") == (0, "scaled = 8.0\n", "")


# --------------------------------------------------------------------------
# dot, schema
# --------------------------------------------------------------------------

def test_dot(capsys):
    rc, out, err = cli(capsys, "dot", HELLO)
    assert rc == 0 and err == ""
    lines = out.splitlines()
    assert lines[0] == 'digraph "hello" {'
    assert lines[-1] == "}"
    assert out.count("{") == out.count("}")
    assert '  "a" [label="a\\ncore.value"];' in lines
    assert '  "a" -> "b" [label="value → x"];' in lines
    assert '  "a" -> "b" [label="value → y"];' in lines
    assert '  "b" -> "acc" [label="result → v"];' in lines
    assert '  "acc" -> "acc" [label="result → s (delay 1)", style=dashed];' in lines
    assert '  "b" -> "output:result" [label="result"];' in lines
    assert sum(" -> " in line for line in lines) == 6


def test_mermaid(capsys):
    rc, out, err = cli(capsys, "dot", HELLO, "--mermaid")
    assert rc == 0
    lines = out.splitlines()
    assert lines[0] == "flowchart LR"
    assert '  n_a["a<br/><small>core.value</small>"]' in lines
    assert '  n_a -->|"value → x"| n_b' in lines
    assert '  n_b -->|"result → v"| n_acc' in lines
    assert '  n_acc -.->|"result → s (delay 1)"| n_acc' in lines
    assert sum("-.->" in line for line in lines) == 1
    assert '  n_acc -->|"result"| n_out_total' in lines


def test_dot_of_a_broken_file(capsys, tmp_path):
    f = tmp_path / "broken.yaml"
    f.write_text("flowgraph: 1\nnodes: {a: [1\n")
    rc, out, err = cli(capsys, "dot", f)
    assert rc == 2 and out == ""
    assert err.startswith(f"{f}:3:1: could not parse YAML")


def test_schema_is_json_schema_and_accepts_the_example(capsys):
    import jsonschema
    import yaml
    rc, out, err = cli(capsys, "schema")
    assert rc == 0
    schema = json.loads(out)
    assert schema["$schema"].startswith("https://json-schema.org/")
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    with open(HELLO) as fh:
        assert list(validator.iter_errors(yaml.safe_load(fh))) == []
    assert list(validator.iter_errors({"flowgraph": 1})) != []


# --------------------------------------------------------------------------
# Real processes
# --------------------------------------------------------------------------

def flowgraph_command() -> list[str]:
    script = Path(sys.executable).parent / "flowgraph"
    if script.exists():
        return [str(script)]
    found = shutil.which("flowgraph")
    return [found] if found else [sys.executable, "-m", "flowgraph.cli"]


def test_console_script_runs_hello(tmp_path):
    p = subprocess.run(flowgraph_command() + ["run", HELLO], capture_output=True, text=True,
                       timeout=60, cwd=tmp_path)
    assert (p.returncode, p.stdout, p.stderr) == (0, "result = 5.0\ntotal = 5.0\n", "")


@pytest.mark.slow
def test_module_cli_json_and_exit_codes(tmp_path):
    cmd = [sys.executable, "-m", "flowgraph.cli"]
    p = subprocess.run(cmd + ["run", HELLO, "--set", "a.value=3", "--ticks", "10", "--json"],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    assert (data["outputs"], data["ticks"], data["stats"]["ticks"]) == ({"result": 10, "total": 100}, 10, 10)
    bad = write(tmp_path / "bad.yaml", BAD_GRAPH)
    p = subprocess.run(cmd + ["validate", str(bad)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 1 and p.stdout == ""
    assert len(error_lines(p.stderr, bad)) == 6
    err = write(tmp_path / "err.yaml", ERR_GRAPH)
    p = subprocess.run(cmd + ["run", str(err)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 1
    assert "error: node 'd' (core.expression): ZeroDivisionError: division by zero" in p.stderr


class Running:
    """A flowgraph process whose stdout and stderr lines are collected by threads."""

    def __init__(self, args: list[str], cwd: Path):
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(flowgraph_command() + args, cwd=cwd, env=env, text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=1)
        self.out: list[str] = []
        self.err: list[str] = []
        self.threads = [threading.Thread(target=self._pump, args=(s, l), daemon=True)
                        for s, l in ((self.proc.stdout, self.out), (self.proc.stderr, self.err))]
        for t in self.threads:
            t.start()

    @staticmethod
    def _pump(stream, lines: list[str]) -> None:
        for line in stream:
            lines.append(line.rstrip("\n"))

    def wait_for(self, lines: list[str], pred, start: int = 0, what: str = "") -> int:
        """Index of the first line at or after ``start`` that satisfies ``pred``."""
        deadline = time.monotonic() + TIMEOUT
        i = start
        while time.monotonic() < deadline:
            while i < len(lines):
                if pred(lines[i]):
                    return i
                i += 1
            if self.proc.poll() is not None and i >= len(lines):
                time.sleep(0.05)      # let the pump threads drain what is left
                if i >= len(lines):
                    break
            time.sleep(0.01)
        raise AssertionError(f"timed out waiting for {what or pred}; rc={self.proc.poll()}\n"
                             f"stdout: {self.out[-10:]}\nstderr: {self.err[-20:]}")

    def stop(self, sig) -> int:
        self.proc.send_signal(sig)
        rc = self.proc.wait(timeout=TIMEOUT)
        for t in self.threads:
            t.join(timeout=TIMEOUT)
        return rc

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=TIMEOUT)


@pytest.fixture
def running():
    started: list[Running] = []

    def start(args, cwd):
        r = Running([str(a) for a in args], cwd)
        started.append(r)
        return r

    yield start
    for r in started:
        r.kill()


WATCHED = """
flowgraph: 1
name: watched
nodes:
  a: {type: core.value, params: {value: 2.0}}
  t: {type: core.timer}
  acc: {type: core.expression, params: {expr: "s + v"}, in: {v: a.value, s: {from: acc.result, delay: 1, initial: 0}}}
  row: {type: core.expression, params: {expr: "[n, s]"}, in: {n: t.ticks, s: acc.result}}
  log: {type: core.csv_write, params: {path: log.csv, header: [ticks, total]}, in: {values: row.result}}
  m: {type: test.marker, params: {path: closed.txt}}
outputs: {a: a.value, ticks: t.ticks, total: acc.result}
"""


class Watched:
    """The graph file being watched; every rewrite is atomic and gets a new mtime."""

    def __init__(self, path: Path):
        self.path = path
        self.version = 0
        self.write(WATCHED)

    def write(self, text: str) -> None:
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(textwrap.dedent(text).lstrip("\n"))
        os.replace(tmp, self.path)
        # mtimes can be coarse: make each version's mtime distinct, whatever the clock says
        self.version += 1
        stamp = 1_700_000_000_000_000_000 + self.version * 10**9
        os.utime(self.path, ns=(stamp, stamp))


def csv_rows(path: Path) -> list[list[str]]:
    text = path.read_bytes().decode()
    assert text.endswith("\r\n"), "the last row is incomplete"
    return [line.split(",") for line in text.split("\r\n")[:-1]]


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
@pytest.mark.slow
def test_watch_json_reload_invalid_file_and_sigint(tmp_path, plugin, running):
    f = Watched(tmp_path / "watched.yaml")
    fname = str(f.path)
    # --watch prints every tick (as with --trace), here as JSON lines
    r = running(["run", fname, "--watch", "--rate", "50", "--json", "--nodes", plugin], tmp_path)

    def ticks(line):
        return line.startswith('{"tick"')

    first = r.wait_for(r.out, ticks, what="the first tick")
    assert json.loads(r.out[first]) == {"tick": 0, "graph": "watched", "ticks": 1,
                                        "outputs": {"a": 2.0, "ticks": 1, "total": 2.0}, "nodes": {}}
    r.wait_for(r.out, lambda line: ticks(line) and json.loads(line)["tick"] >= 3, what="tick 3")

    # a valid change: swapped in, the state of every node kept
    f.write(WATCHED.replace("value: 2.0", "value: 7.0"))
    r.wait_for(r.err, lambda line: line == f"reloaded {fname}: kept 6, rebuilt 0, removed 0 nodes",
               what="the reload message")
    i = r.wait_for(r.out, lambda line: ticks(line) and json.loads(line)["outputs"]["a"] == 7.0,
                   what="the new value")
    before, after = json.loads(r.out[i - 1]), json.loads(r.out[i])
    assert before["outputs"]["a"] == 2.0
    assert after["tick"] == before["tick"] + 1
    assert after["outputs"]["total"] == before["outputs"]["total"] + 7.0     # the accumulator went on
    assert after["outputs"]["ticks"] == before["outputs"]["ticks"] + 1       # the timer did not restart
    assert before["outputs"]["total"] == 2.0 * before["ticks"]

    # an invalid change: the errors are reported, the old graph keeps running
    invalid = (WATCHED.replace("value: 2.0", "value: 9.0").replace("type: core.value", "type: core.valu")
               .replace("n: t.ticks", "n: tt.ticks"))
    f.write(invalid)
    lines = textwrap.dedent(invalid).lstrip("\n").splitlines()
    where_a = next(f"{k}:{line.index('core.valu') + 1}" for k, line in enumerate(lines, 1) if "core.valu" in line)
    where_n = next(f"{k}:{line.index('tt.ticks') + 1}" for k, line in enumerate(lines, 1) if "tt.ticks" in line)
    h = r.wait_for(r.err, lambda line: line == f"{fname} changed but is invalid; still running the previous graph:",
                   what="the invalid-file message")
    e1 = r.wait_for(r.err, lambda line: line.startswith(f"{fname}:{where_a}: unknown node type 'core.valu'"), h,
                    what="the unknown type error")
    e2 = r.wait_for(r.err, lambda line: line.startswith(f"{fname}:{where_n}: node 'row' input 'n': wire from unknown node 'tt'"),
                    h, what="the unknown wire error")
    assert sorted([e1, e2]) == [h + 1, h + 2]
    seen = len(r.out)
    last = r.wait_for(r.out, ticks, seen + 3, what="ticks after the invalid change")
    later = json.loads(r.out[last])
    assert later["outputs"]["a"] == 7.0
    assert later["outputs"]["ticks"] == later["ticks"] == later["tick"] + 1

    rc = r.stop(signal.SIGINT)
    assert rc == 0, r.err
    text = "\n".join(r.out)
    final = json.loads(text[text.rindex('{"graph"'):])          # the summary is one JSON line too
    assert final["stats"]["interrupted"] is True
    assert set(final["stats"]) == STATS_KEYS
    n = final["stats"]["ticks"]
    assert final["outputs"]["ticks"] == n
    assert any(line.startswith(f"stopped: {n} ticks in ") for line in r.err)
    assert "Traceback" not in "\n".join(r.err)

    # every tick printed, consecutively; the timer counted every one of them
    per_tick = [json.loads(line) for line in r.out if ticks(line)]
    assert [d["tick"] for d in per_tick] == list(range(len(per_tick)))
    assert all(d["outputs"]["ticks"] == d["tick"] + 1 for d in per_tick)

    # close() ran once, at the stop; the CSV log is complete and was never restarted
    assert (tmp_path / "closed.txt").read_text() == "closed m\n"
    rows = csv_rows(tmp_path / "log.csv")
    assert rows[0] == ["ticks", "total"]
    counts = [float(row[0]) for row in rows[1:]]
    assert counts == [float(k) for k in range(1, len(counts) + 1)]
    assert len(counts) in (n, n + 1)        # the interrupted tick may have logged its row
    totals = [float(row[1]) for row in rows[1:]]
    steps = {b - a for a, b in zip(totals, totals[1:])}
    assert steps == {2.0, 7.0}


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_watch_text_mode_and_sigterm(tmp_path, plugin, running):
    f = Watched(tmp_path / "watched.yaml")
    fname = str(f.path)
    r = running(["run", fname, "--watch", "--rate", "50", "--nodes", plugin], tmp_path)
    first = r.wait_for(r.out, lambda line: line.startswith("[tick "), what="the first tick")
    assert r.out[first] == "[tick 0] a = 2.0, ticks = 1, total = 2.0"
    f.write(WATCHED.replace("value: 2.0", "value: 7.0").replace("header: [ticks, total]", "header: [n, s]"))
    # the csv node's params changed: it alone is rebuilt (closing and reopening its file)
    r.wait_for(r.err, lambda line: line == f"reloaded {fname}: kept 5, rebuilt 1, removed 0 nodes",
               what="the reload message")
    i = r.wait_for(r.out, lambda line: "] a = 7.0," in line, what="the new value")
    m = re.fullmatch(r"\[tick (\d+)\] a = 7\.0, ticks = (\d+), total = (\d+\.\d+)", r.out[i])
    assert m, r.out[i]
    prev = re.fullmatch(r"\[tick (\d+)\] a = 2\.0, ticks = (\d+), total = (\d+\.\d+)", r.out[i - 1])
    assert prev, r.out[i - 1]
    assert int(m.group(2)) == int(prev.group(2)) + 1 == int(m.group(1)) + 1
    assert float(m.group(3)) == float(prev.group(3)) + 7.0
    r.wait_for(r.out, lambda line: line.startswith("[tick "), i + 2, what="more ticks")

    rc = r.stop(signal.SIGTERM)
    assert rc == 0, r.err
    assert any(line.startswith("stopped: ") for line in r.err)
    assert "Traceback" not in "\n".join(r.err)
    assert all(line.startswith("[tick ") for line in r.out)      # --watch prints no final summary
    assert (tmp_path / "closed.txt").read_text() == "closed m\n"
    rows = csv_rows(tmp_path / "log.csv")
    assert rows[0] == ["ticks", "total"]                           # appended: no second header
    counts = [float(row[0]) for row in rows[1:]]
    assert counts == [float(k) for k in range(1, len(counts) + 1)]


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_run_until_sigterm_without_watch(tmp_path, plugin, running):
    f = write(tmp_path / "forever.yaml", WATCHED)
    r = running(["run", f, "--ticks", "0", "--rate", "100", "--nodes", plugin], tmp_path)
    log = tmp_path / "log.csv"

    def logged_rows() -> int:
        return log.read_bytes().count(b"\n") - 1 if log.exists() else 0

    deadline = time.monotonic() + TIMEOUT
    while logged_rows() < 3:                     # flushed row by row while running
        assert time.monotonic() < deadline and r.proc.poll() is None, r.err
        time.sleep(0.01)
    rc = r.stop(signal.SIGTERM)
    assert rc == 0, r.err
    outputs = dict(line.split(" = ") for line in r.out)
    assert outputs["a"] == "2.0"
    m = re.match(r"stopped: (\d+) ticks in ", r.err[-1])
    assert m, r.err
    n = int(m.group(1))
    # SIGTERM may land inside a tick, after the timer and before the accumulator ran
    assert int(outputs["ticks"]) in (n, n + 1)
    assert float(outputs["total"]) in (2.0 * n, 2.0 * (n + 1))
    assert (tmp_path / "closed.txt").read_text() == "closed m\n"
    assert len(csv_rows(log)) - 1 in (n, n + 1)


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX pipes")
def test_closed_stdout_pipe_stops_quietly_and_closes_nodes(tmp_path, plugin):
    import select
    f = write(tmp_path / "forever.yaml", WATCHED)
    args = ["run", str(f), "--ticks", "0", "--rate", "100", "--json", "--trace", "--nodes", str(plugin)]
    with open(tmp_path / "stderr.txt", "w") as err:
        p = subprocess.Popen(flowgraph_command() + args, cwd=tmp_path, stdout=subprocess.PIPE, stderr=err)
        try:
            ready, _, _ = select.select([p.stdout], [], [], TIMEOUT)
            assert ready, "no output"
            assert p.stdout.readline().startswith(b'{"tick"')
            p.stdout.close()                  # like `flowgraph run ... | head -1`
            rc = p.wait(timeout=TIMEOUT)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
    stderr = (tmp_path / "stderr.txt").read_text()
    assert rc == 1
    assert "Traceback" not in stderr
    assert "Exception ignored" not in stderr
    assert (tmp_path / "closed.txt").read_text() == "closed m\n"


# --------------------------------------------------------------------------
# Graph.update (--watch reloads, and --set of a param) keeps what was due to run
# --------------------------------------------------------------------------

def test_run_set_only_a_param(capsys):
    # a kept node that had not run yet must still run after the param's rebuild
    rc, out, err = cli(capsys, "run", HELLO, "--set", "b.expr=x - y")
    assert (rc, out, err) == (0, "result = 0.0\ntotal = 0.0\n", "")


def test_graph_set_param_before_the_first_solve():
    import flowgraph
    g = flowgraph.load(HELLO)
    g.set("b.expr", "x - y")
    g.solve()
    assert g.status("a").state == "ok"
    assert g.get("b.result") == 0.0
    g.close()


FLAKY = """
from flowgraph import Node, Output

class Flaky(Node):
    type_name = "test.flaky"
    out = Output(float)

    def setup(self):
        self.calls = 0

    def compute(self):
        self.calls += 1
        if self.calls == 1:
            raise RuntimeError("first call fails")
        return float(self.calls)
"""


def test_failed_node_is_retried_at_the_next_tick(tmp_path):
    import flowgraph
    f = write(tmp_path / "flaky.py", FLAKY)
    g = flowgraph.load("flowgraph: 1\nnodes:\n  f: {type: test.flaky}\n", nodes=[f])
    g.tick(0.1)
    assert g.status("f").message == "RuntimeError: first call fails"
    g.tick(0.1)
    assert (g.status("f").state, g.get("f.out")) == ("ok", 2.0)
    g.close()


def test_failed_node_is_retried_after_a_reload(tmp_path):
    import flowgraph
    f = write(tmp_path / "flaky.py", FLAKY)
    text = "flowgraph: 1\nnodes:\n  f: {type: test.flaky}\n"
    g = flowgraph.load(text, nodes=[f])
    g.tick(0.1)
    assert g.status("f").state == "error"
    changes = g.update(flowgraph.read_graph("<text>", text=text + "  v: {type: core.value, params: {value: 1}}\n"))
    assert changes["kept"] == ["f"]
    g.tick(0.1)
    g.tick(0.1)
    assert g.status("f").state == "ok"
    g.close()


def test_a_reload_applies_the_set_values_again(tmp_path, capsys):
    # --set overrides the file; a reload must not silently drop it
    import flowgraph
    from flowgraph.cli import _maybe_reload
    f = write(tmp_path / "g.yaml", "flowgraph: 1\nnodes:\n  a: {type: core.value, params: {value: 1.0}}\n"
                                   "  b: {type: core.expression, params: {expr: 'x + 1'}, in: {x: a.value}}\n")
    g = flowgraph.load(f)
    g.set("a.value", 10.0)
    g.solve()
    state = {"mtime": 0, "checked": -1e9}
    f.write_text(f.read_text().replace("x + 1", "x + 2"))
    _maybe_reload(str(f), g, state, [("a.value", 10.0), ("gone.value", 1)])
    g.solve()
    assert g.get("b.result") == 12.0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == f"reloaded {f}: kept 1, rebuilt 1, removed 0 nodes"
    assert err[1] == "--set gone.value: no longer applies after the reload (gone: no such node in the graph)"
    g.close()


def test_run_profile_prints_the_slowest_nodes(capsys):
    rc, out, err = cli(capsys, "run", HELLO, "--ticks", "3", "--profile", "-q")
    assert rc == 0 and out == "result = 5.0\ntotal = 15.0\n"
    lines = err.splitlines()
    assert lines[0].startswith("profile: ") and lines[0].endswith("(3 nodes ran; slowest first)")
    assert lines[1].split() == ["node", "type", "runs", "total", "ms", "mean", "us", "share"]
    runs = {line.split()[0]: int(line.split()[2]) for line in lines[2:]}
    assert runs == {"a": 1, "b": 1, "acc": 3}


def test_run_profile_in_json(capsys):
    rc, out, err = cli(capsys, "run", HELLO, "--ticks", "2", "--profile", "--json")
    data = json.loads(out)
    assert {r["node"]: r["runs"] for r in data["profile"]} == {"a": 1, "b": 1, "acc": 2}
    assert set(data["profile"][0]) == {"node", "type", "runs", "total_s", "mean_us"}


# ------------------------------------------------------------------ --device and plugin commands
DEVICE_NODES = '''
from flowgraph.node import Node, Output, Param


class Port(Node):
    """A node with a device param."""
    type_name = "dev.port"
    device = Param("none", type=str)
    name = Output(type=str)

    def compute(self):
        return self.params["device"]
'''


def test_run_device_sets_every_device_param(capsys, tmp_path):
    (tmp_path / "dev_nodes.py").write_text(DEVICE_NODES)
    (tmp_path / "g.yaml").write_text(textwrap.dedent("""
        flowgraph: 1
        nodes:
          a: {type: dev.port}
          b: {type: dev.port, params: {device: other}}
          c: {type: core.value, params: {value: 1}}
        outputs: {a: a.name, b: b.name}
    """))
    assert main(["run", str(tmp_path / "g.yaml"), "--nodes", str(tmp_path / "dev_nodes.py"),
                 "--device", "/dev/ttyACM0"]) == 0
    out = capsys.readouterr().out
    assert "a = /dev/ttyACM0" in out and "b = /dev/ttyACM0" in out


def test_run_device_without_any_device_node_is_an_error(capsys):
    assert main(["run", HELLO, "--device", "mock"]) == 2
    assert "no node in" in capsys.readouterr().err


def test_plugin_commands_dispatch(monkeypatch, capsys):
    import flowgraph.cli as cli

    calls = []

    class EntryPoint:
        name = "hello-plugin"

        def load(self):
            return lambda argv: calls.append(argv) or 3

    monkeypatch.setattr(cli, "plugin_commands", lambda: {"hello-plugin": EntryPoint()})
    assert main(["hello-plugin", "--x", "1"]) == 3
    assert calls == [["--x", "1"]]
    # a built-in command is never shadowed, and unknown names still fail like argparse does
    assert main(["schema"]) == 0
    with pytest.raises(SystemExit):
        main(["no-such-command"])


# ------------------------------------------------------------------ --param-all NAME=VALUE
KNOB_NODES = '''
from flowgraph.node import Node, Output, Param


class Knob(Node):
    """A node with an untyped param 'gain' (any YAML value)."""
    type_name = "knob.any"
    gain = Param(None)
    out = Output()

    def compute(self):
        return self.params["gain"]


class FloatKnob(Node):
    """A node with a float param 'gain'."""
    type_name = "knob.float"
    gain = Param(1.0, type=float)
    out = Output(float)

    def compute(self):
        return self.params["gain"]
'''


@pytest.fixture
def knobs(tmp_path) -> tuple[str, str]:
    """(graph file, --nodes file): a node with an untyped 'gain' param and a node without one."""
    nodes = write(tmp_path / "knob_nodes.py", KNOB_NODES)
    graph = write(tmp_path / "knobs.yaml", """
        flowgraph: 1
        nodes:
          k: {type: knob.any, params: {gain: 0}}
          c: {type: core.value, params: {value: 1}}
        outputs: {any: k.out, other: c.value}
    """)
    return str(graph), str(nodes)


@pytest.fixture
def typed_knobs(knobs, tmp_path) -> tuple[str, str]:
    """Like ``knobs``, with a float-typed 'gain' node too (output ``typed``)."""
    graph = write(tmp_path / "typed_knobs.yaml", """
        flowgraph: 1
        nodes:
          k: {type: knob.any, params: {gain: 0}}
          f: {type: knob.float}
          c: {type: core.value, params: {value: 1}}
        outputs: {any: k.out, typed: f.out, other: c.value}
    """)
    return str(graph), knobs[1]


def run_knobs(capsys, knobs, *flags: str) -> tuple[int, dict, str]:
    graph, nodes = knobs
    rc, out, err = cli(capsys, "run", graph, "--nodes", nodes, "--json", *flags)
    return rc, (json.loads(out)["outputs"] if rc == 0 else {}), err


@pytest.mark.parametrize("text, value", [
    ("3", 3), ("0.5", 0.5), ("-1.5e-3", -0.0015), ("true", True), ("null", None), ("[1, 2]", [1, 2]), ("{a: 1}", {"a": 1}),
    ("text", "text"), ("'3'", "3"), ("/dev/ttyACM0", "/dev/ttyACM0"), ("", ""), ("[1,", "[1,"),
])
def test_param_all_values_are_read_as_yaml(capsys, knobs, text, value):
    rc, outputs, err = run_knobs(capsys, knobs, "--param-all", f"gain={text}")
    assert rc == 0, err
    assert outputs["any"] == value and type(outputs["any"]) is type(value)
    assert outputs["other"] == 1                                    # a node without the param is untouched


def test_param_all_sets_every_node_that_has_the_param_coerced_to_its_type(capsys, typed_knobs):
    rc, outputs, err = run_knobs(capsys, typed_knobs, "--param-all", "gain=2")
    assert rc == 0, err
    assert outputs == {"any": 2, "typed": 2.0, "other": 1}
    assert type(outputs["typed"]) is float


def test_param_all_of_the_wrong_type_is_a_load_error_naming_the_node_and_param(capsys, typed_knobs):
    rc, _, err = run_knobs(capsys, typed_knobs, "--param-all", "gain=loud")
    assert rc == 2
    assert "node 'f' (knob.float): param 'gain'" in err and "node 'k'" not in err


def test_param_all_no_node_has_the_param_is_an_error_naming_the_flag(capsys, knobs):
    graph, _ = knobs
    rc, _, err = run_knobs(capsys, knobs, "--param-all", "volume=11")
    assert rc == 2
    assert err == f"error: --param-all volume=11: no node in {graph} has a 'volume' param\n"


@pytest.mark.parametrize("item", ["x", "=3", "1x=3", "a.b=3", "two words=1", ""])
def test_param_all_bad_syntax_is_a_usage_error(capsys, knobs, item):
    rc, _, err = run_knobs(capsys, knobs, "--param-all", item)
    assert rc == 2
    assert err == f"error: --param-all {item!r}: expected NAME=VALUE\n"


def test_param_all_without_a_value_is_argparses_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", HELLO, "--param-all"])
    assert exc.value.code == 2
    assert "--param-all: expected one argument" in capsys.readouterr().err


def test_param_all_repeated_applies_in_order(capsys, typed_knobs):
    rc, outputs, err = run_knobs(capsys, typed_knobs, "--param-all", "gain=1", "--param-all", "gain=2.5",
                                 "--param-all", "gain=3")
    assert rc == 0, err
    assert outputs["any"] == 3 and outputs["typed"] == 3.0
    rc, outputs, err = run_knobs(capsys, typed_knobs, "--param-all", "gain=3", "--param-all", "gain=2.5")
    assert rc == 0, err
    assert outputs["any"] == 2.5 and outputs["typed"] == 2.5
    # a bad item is reported even when a good one follows: nothing runs
    rc, _, err = run_knobs(capsys, typed_knobs, "--param-all", "gain", "--param-all", "gain=3")
    assert rc == 2 and "expected NAME=VALUE" in err


def test_set_applies_after_param_all(capsys, typed_knobs):
    # --param-all edits the file's params before the graph is built; --set then changes one node
    rc, outputs, err = run_knobs(capsys, typed_knobs, "--set", "k.gain=5", "--param-all", "gain=1")
    assert rc == 0, err
    assert outputs["any"] == 5 and outputs["typed"] == 1.0


def test_plugin_flags_are_param_all_shorthands_applied_in_command_line_order(capsys, knobs, monkeypatch):
    import flowgraph.cli as cli_module

    monkeypatch.setattr(cli_module, "plugin_options",
                        lambda: [cli_module.ParamOption("--gain", "gain", "G", "set every gain")])
    rc, outputs, err = run_knobs(capsys, knobs, "--gain", "7", "--param-all", "gain=1")
    assert rc == 0, err
    assert outputs["any"] == 1                                       # the later flag wins
    rc, outputs, err = run_knobs(capsys, knobs, "--param-all", "gain=1", "--gain", "7")
    assert rc == 0, err
    assert outputs["any"] == "7"                                     # a plugin flag's value is passed as written
    rc, _, err = cli(capsys, "run", HELLO, "--gain", "7")
    assert rc == 2 and err == f"error: --gain 7: no node in {HELLO} has a 'gain' param\n"
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert "--gain G" in capsys.readouterr().out


def test_param_all_reaches_the_installed_run_options():
    # the node library's live plugin contributes --device through the entry point group
    from flowgraph.cli import OPTION_GROUP, ParamOption, plugin_options

    assert OPTION_GROUP == "flowgraph.run_options"
    options = {opt.flag: opt for opt in plugin_options()}
    assert isinstance(options.get("--device"), ParamOption) and options["--device"].param == "device"


# ------------------------------------------------------------------ bad input keeps a watched run alive
@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_watch_survives_a_file_saved_as_latin1_and_runs_past_the_files_ticks(tmp_path, plugin, running):
    """Saving a non-UTF-8 file is a located error and the old graph keeps running; the file's
    run.ticks does not end a watched run (only Ctrl-C does)."""
    f = Watched(tmp_path / "watched.yaml")
    f.write(WATCHED + "run: {ticks: 2}\n")
    fname = str(f.path)
    r = running(["run", fname, "--watch", "--rate", "50", "--json", "--nodes", plugin], tmp_path)

    def ticks(line):
        return line.startswith('{"tick"')

    r.wait_for(r.out, lambda line: ticks(line) and json.loads(line)["tick"] >= 5, what="tick 5 (past run.ticks)")
    tmp = f.path.with_suffix(".tmp")
    tmp.write_bytes((textwrap.dedent(WATCHED).lstrip("\n") + "# caf\xe9\n").encode("latin-1"))
    os.replace(tmp, f.path)
    stamp = 1_800_000_000_000_000_000
    os.utime(f.path, ns=(stamp, stamp))
    lines = textwrap.dedent(WATCHED).lstrip("\n").splitlines()
    r.wait_for(r.err, lambda line: line == f"{fname}:{len(lines) + 1}:6: not UTF-8 text (byte 0xe9)",
               what="the located UTF-8 error")
    seen = len(r.out)
    r.wait_for(r.out, ticks, seen + 3, what="ticks after the bad save")
    assert r.proc.poll() is None
    assert r.stop(signal.SIGINT) == 0
    assert "Traceback" not in "\n".join(r.err)


NODE_EXITS = '''
import sys
from flowgraph import node

@node("bad.exit")
def exit_now(x: float = 1.0) -> float:
    sys.exit(3)

@node("bad.interrupt")
def interrupt(x: float = 1.0) -> float:
    raise KeyboardInterrupt("from the node's own code")
'''


@pytest.mark.parametrize("kind, message", [("bad.exit", "SystemExit: 3"),
                                           ("bad.interrupt", "KeyboardInterrupt: from the node's own code")])
def test_a_node_raising_systemexit_or_keyboardinterrupt_fails_on_the_node(tmp_path, kind, message):
    """Not the end of the run with exit code 3 and no message: an error on the node, the rest still runs."""
    nodes = write(tmp_path / "exits.py", NODE_EXITS)
    g = write(tmp_path / "g.yaml", f"""
        flowgraph: 1
        nodes:
          bad: {{type: {kind}}}
          good: {{type: core.value, params: {{value: 4}}}}
        outputs: {{good: good.value}}
        run: {{ticks: 3}}
    """)
    p = subprocess.run(flowgraph_command() + ["run", str(g), "--nodes", str(nodes)], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 1, p.stderr
    assert f"error: node 'bad' ({kind}): {message}" in p.stderr
    assert "good = 4" in p.stdout
    assert "Traceback" not in p.stderr


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_ctrl_c_still_stops_a_run(tmp_path, running):
    g = write(tmp_path / "g.yaml", """
        flowgraph: 1
        nodes:
          t: {type: core.timer}
        outputs: {ticks: t.ticks}
    """)
    r = running(["run", str(g), "--ticks", "0", "--rate", "50", "--trace"], tmp_path)
    r.wait_for(r.out, lambda line: "ticks = 3" in line, what="three ticks")
    assert r.stop(signal.SIGINT) == 0
    assert any(line.startswith("stopped: ") for line in r.err)


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_watch_never_prints_none_for_a_rebuilt_node(tmp_path, plugin, running):
    """A reload that rebuilds a node (its params changed) computes it before the tick's outputs print."""
    f = Watched(tmp_path / "watched.yaml")
    fname = str(f.path)
    r = running(["run", fname, "--watch", "--rate", "50", "--json", "--nodes", plugin], tmp_path)

    def ticks(line):
        return line.startswith('{"tick"')

    r.wait_for(r.out, lambda line: ticks(line) and json.loads(line)["tick"] >= 3, what="tick 3")
    f.write(WATCHED.replace('expr: "s + v"', 'expr: "s + 2 * v"'))
    r.wait_for(r.err, lambda line: line.startswith(f"reloaded {fname}: kept 5, rebuilt 1"), what="the reload")
    seen = len(r.out)
    r.wait_for(r.out, ticks, seen + 3, what="ticks after the reload")
    assert r.stop(signal.SIGINT) == 0
    totals = [json.loads(line)["outputs"]["total"] for line in r.out if ticks(line)]
    assert None not in totals, totals
