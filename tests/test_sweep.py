"""flowgraph sweep: grids, tables, per-point files, failures, dead workers, resume after a kill."""
from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from flowgraph.cli import main
from flowgraph.errors import GraphValidationError
from flowgraph.sweep import grid_from_data, load_grid, lhs_unit, run_sweep

PLUGIN = '''
import os, time
from flowgraph import Input, Node, Output, Param


class Write(Node):
    """Writes its value to `path` (relative to the graph file); outputs the value."""
    type_name = "test.write"
    path = Param(type=str)
    x = Input(0.0, type=float)
    out = Output(float)

    def compute(self, x):
        full = os.path.join(self.base_dir, self.params["path"])
        os.makedirs(os.path.dirname(full), exist_ok=True)
        with open(full, "w") as fh:
            fh.write(repr(x))
        return x


class Slow(Node):
    """Sleeps `delay` s, appends its value to the file `log` (absolute), outputs it; os._exit for `die`."""
    type_name = "test.slow"
    log = Param("", type=str)
    delay = Param(0.0, type=float)
    die = Param(-1.0, type=float)
    x = Input(0.0, type=float)
    out = Output(float)

    def compute(self, x):
        if x == self.params["die"]:
            os._exit(9)
        time.sleep(self.params["delay"])
        if self.params["log"]:
            with open(self.params["log"], "a") as fh:
                fh.write(f"{x!r}\\n")
        return x
'''

GRAPH = """\
flowgraph: 1
nodes:
  a: {type: core.value, params: {value: 1.0}}
  b: {type: core.expression, params: {expr: "x * k / (k - 3)", k: 1}, in: {x: a.value}}
  w: {type: test.write, params: {path: out/value.txt}, in: {x: b.result}}
outputs: {r: b.result, written: w.out}
"""

GRID = """\
grid: product
params:
  a.value: [1, 2]
  b.k: [1, 2, 4]
"""


def cli(capsys, *args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture
def project(tmp_path):
    (tmp_path / "plugin.py").write_text(PLUGIN)
    (tmp_path / "g.yaml").write_text(GRAPH)
    (tmp_path / "grid.yaml").write_text(GRID)
    return tmp_path


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def strip_timing(rows):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


# --- grids --------------------------------------------------------------------------------------

def test_product_grid_order_last_varies_fastest():
    g = grid_from_data({"grid": "product", "params": {"a.x": [1, 2], "b.y": ["p", "q", "r"]}})
    assert g.targets == ["a.x", "b.y"]
    assert g.points[:4] == [{"a.x": 1, "b.y": "p"}, {"a.x": 1, "b.y": "q"}, {"a.x": 1, "b.y": "r"},
                            {"a.x": 2, "b.y": "p"}]
    assert len(g.points) == 6


def test_list_grid_and_its_targets():
    g = grid_from_data({"grid": "list", "points": [{"a.x": 1}, {"a.x": 2, "b.y": 3}]})
    assert g.targets == ["a.x", "b.y"] and g.points == [{"a.x": 1}, {"a.x": 2, "b.y": 3}]


def test_lhs_stratifies_every_dimension_and_is_reproducible():
    data = {"grid": "lhs", "samples": 20, "seed": 7,
            "params": {"a.x": {"min": 0, "max": 1}, "b.y": {"min": -2.0, "max": 6.0}}}
    g = grid_from_data(data)
    assert len(g.points) == 20
    for t, (lo, hi) in (("a.x", (0, 1)), ("b.y", (-2.0, 6.0))):
        strata = sorted(int((p[t] - lo) / (hi - lo) * 20) for p in g.points)
        assert strata == list(range(20))          # one point in each stratum
    assert grid_from_data(data).points == g.points
    assert grid_from_data({**data, "seed": 8}).points != g.points
    unit = lhs_unit(5, 3, seed=1)
    assert all(sorted(int(row[d] * 5) for row in unit) == list(range(5)) for d in range(3))


@pytest.mark.parametrize("text, line, field, words", [
    ("grid: cube\nparams: {a.x: [1]}\n", 1, "grid", "unknown grid kind"),
    ("grid: product\nparams:\n  a.x: [1, 2]\n  b.y: []\n", 4, "params.b.y", "non-empty list"),
    ("grid: product\nparams:\n  a.x: 3\n", 3, "params.a.x", "non-empty list"),
    ("grid: lhs\nsamples: 4\nparams:\n  a.x: {min: 1, max: 0}\n", 4, "params.a.x.max", "empty"),
    ("grid: lhs\nsamples: 4\nparams:\n  a.x: {min: 0, mx: 1}\n", 4, "params.a.x.mx", "unknown field"),
    ("grid: lhs\nparams:\n  a.x: {min: 0, max: 1}\n", 1, "", "samples"),
    ("grid: product\nparams:\n  ax: [1]\n", 3, "params.ax", "node.port"),
    ("grid: product\nparams: {a.x: [1]}\nsamples: 3\n", 3, "samples", "lhs"),
    ("grid: product\nparams: {a.x: [1]}\nexecuter: serial\n", 3, "executer", ""),
])
def test_grid_file_errors_name_file_line_field(tmp_path, text, line, field, words):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(GraphValidationError) as info:
        load_grid(str(path))
    errors = info.value.errors
    err = next((e for e in errors if e.field == field), errors[0])    # every problem is reported; find this one
    assert err.location.file == str(path) and err.location.line == line, str(info.value)
    assert err.field == field, str(info.value)
    assert words in err.message
    assert str(err).startswith(f"{path}:{line}:")


def test_unknown_target_is_located_in_the_grid_file(project, capsys):
    (project / "grid.yaml").write_text("grid: product\nparams:\n  a.value: [1]\n  c.k: [1, 2]\n")
    rc, _, err = cli(capsys, "sweep", project / "g.yaml", "--grid", project / "grid.yaml", "--nodes",
                     project / "plugin.py", "--out", project / "res", "--executor", "serial")
    assert rc == 2
    assert f"{project / 'grid.yaml'}:4:3: no node 'c'" in err and "[params.c.k]" in err


def test_sweep_section_is_in_the_schema_with_located_errors(project, capsys):
    (project / "s.yaml").write_text(GRAPH + "sweep:\n  grid: product\n  params: {a.value: [1]}\n  exector: serial\n")
    rc, _, err = cli(capsys, "validate", project / "s.yaml", "--nodes", project / "plugin.py")
    assert rc == 1 and ":10:3:" in err and "exector" in err and "sweep.exector" in err


def test_a_value_of_the_wrong_type_is_located_before_any_point_runs(project, capsys):
    """Checked against the param's type before the sweep starts: nothing is computed, nothing written."""
    (project / "grid.yaml").write_text("grid: product\nparams:\n  a.value: [1, 2]\n  w.path: [out/a.txt, 3]\n")
    rc, _, err = cli(capsys, "sweep", project / "g.yaml", "--grid", project / "grid.yaml", "--nodes",
                     project / "plugin.py", "--out", project / "res", "--executor", "serial")
    assert rc == 2, err
    assert f"{project / 'grid.yaml'}:4:" in err and "w.path: expected str, got 3" in err, err
    assert ":4:23:" in err and "[params.w.path[1]]" in err
    (project / "grid.yaml").write_text("grid: product\nparams:\n  w.path: [out/a.txt, out/a.txt, 3, out/b.txt]\n")
    rc, _, err = cli(capsys, "sweep", project / "g.yaml", "--grid", project / "grid.yaml", "--nodes",
                     project / "plugin.py", "--out", project / "res", "--executor", "serial")
    assert rc == 2 and "[params.w.path[2]]" in err, err       # its place in the list, repeated values counted
    assert not (project / "res" / "table.csv").exists()
    (project / "list.yaml").write_text("grid: list\npoints:\n  - {a.value: 1}\n  - {w.path: [3]}\n")
    rc, _, err = cli(capsys, "sweep", project / "g.yaml", "--grid", project / "list.yaml", "--nodes",
                     project / "plugin.py", "--out", project / "res2", "--executor", "serial")
    assert rc == 2 and f"{project / 'list.yaml'}:4:" in err and "[points[1].w.path]" in err, err


def test_validate_checks_a_sweep_sections_targets_and_values(project, capsys):
    (project / "s.yaml").write_text(GRAPH + "sweep:\n  grid: product\n  params:\n    a.value: [1, 2]\n"
                                            "    c.k: [1]\n    b.x: [2]\n")
    rc, _, err = cli(capsys, "validate", project / "s.yaml", "--nodes", project / "plugin.py")
    assert rc == 1
    assert ":11:5: no node 'c'" in err, err
    assert ":12:5:" in err and "b.x is wired from a.value" in err, err
    (project / "t.yaml").write_text(GRAPH + "sweep:\n  grid: lhs\n  samples: 3\n  params:\n"
                                            "    w.path: {min: 0, max: 1}\n")
    rc, _, err = cli(capsys, "validate", project / "t.yaml", "--nodes", project / "plugin.py")
    assert rc == 1 and ":11:" in err and "w.path: expected str" in err, err
    (project / "u.yaml").write_text(GRAPH + "sweep:\n  grid: product\n  params: {a.value: [1, 2.5]}\n")
    assert cli(capsys, "validate", project / "u.yaml", "--nodes", project / "plugin.py")[0] == 0


def test_validate_checks_a_grid_file_against_the_graph(project, capsys):
    """`flowgraph validate g.yaml --grid grid.yaml`: the grid's own errors, and its targets and values against the
    graph, each located in the grid file; a missing grid file is named."""
    args = ["validate", project / "g.yaml", "--nodes", project / "plugin.py"]
    assert cli(capsys, *args, "--grid", project / "grid.yaml")[0] == 0
    (project / "bad.yaml").write_text("grid: product\nparams:\n  a.value: [1]\n  w.path: [3]\n  c.k: [1]\n")
    rc, _, err = cli(capsys, *args, "--grid", project / "bad.yaml")
    assert rc == 1 and f"{project / 'bad.yaml'}:4:" in err and "w.path: expected str" in err, err
    assert f"{project / 'bad.yaml'}:5:3: no node 'c'" in err, err
    (project / "shape.yaml").write_text("grid: cube\n")
    rc, _, err = cli(capsys, *args, "--grid", project / "shape.yaml")
    assert rc == 1 and f"{project / 'shape.yaml'}:1:" in err, err
    rc, _, err = cli(capsys, *args, "--grid", project / "none.yaml")
    assert rc == 1 and f"{project / 'none.yaml'}:" in err and "No such file" in err, err


# --- running --------------------------------------------------------------------------------------

def test_serial_sweep_table_errors_and_files(project, capsys):
    res = project / "res"
    rc, _, err = cli(capsys, "sweep", project / "g.yaml", "--grid", project / "grid.yaml", "--nodes",
                     project / "plugin.py", "--out", res, "--executor", "serial")
    rows = read_rows(res / "table.csv")
    assert [r["point"] for r in rows] == [str(i) for i in range(6)]
    assert list(rows[0]) == ["point", "a.value", "b.k", "r", "written", "error", "seconds", "folder"]
    # k = 4: x * 4 / 1; k = 2: -2x; k = 1: -x/2
    assert [r["r"] for r in rows] == ["-0.5", "-2.0", "4.0", "-1.0", "-4.0", "8.0"]
    assert all(r["error"] == "" for r in rows)
    assert rc == 0
    for r in rows:      # each point wrote its own file, in its own folder
        assert r["folder"] == os.path.join("points", f"{int(r['point']):04d}")
        assert (res / r["folder"] / "value.txt").read_text() == r["r"]
    assert not (project / "out").exists()


def test_parquet_table_is_the_csv_typed(project, capsys):
    """table.parquet: the same rows and columns as table.csv, numbers as numbers, a failed point's outputs null,
    a column of mixed types as text."""
    pq = pytest.importorskip("pyarrow.parquet")
    (project / "grid.yaml").write_text("grid: list\npoints:\n  - {a.value: 1, b.k: 1}\n  - {a.value: 2.5, b.k: 3}\n"
                                       "  - {a.value: 2, b.k: 4}\n  - {a.value: 2, b.k: zero}\n")
    res = project / "res"
    rc, _, err = cli(capsys, "sweep", project / "g.yaml", "--grid", project / "grid.yaml", "--nodes",
                     project / "plugin.py", "--out", res, "--executor", "serial")
    assert rc == 1 and "and table.parquet" in err, err
    rows = read_rows(res / "table.csv")
    table = pq.read_table(res / "table.parquet")
    assert table.column_names == list(rows[0]) and table.num_rows == len(rows) == 4
    cols = table.to_pydict()
    assert cols["point"] == [0, 1, 2, 3] and str(table.schema.field("point").type) == "int64"
    assert cols["a.value"] == [1.0, 2.5, 2.0, 2.0] and str(table.schema.field("a.value").type) == "double"
    assert cols["b.k"] == ["1", "3", "4", "zero"]                      # numbers and text: kept as text
    assert cols["r"][0] == -0.5 and cols["r"][2] == 8.0 and cols["r"][1] is None and cols["r"][3] is None
    assert [bool(e) for e in cols["error"]] == [False, True, False, True]
    assert cols["error"] == [r["error"] for r in rows] and cols["folder"] == [r["folder"] for r in rows]
    assert [float(r["seconds"]) for r in rows] == pytest.approx(cols["seconds"])
    assert not any(p.name.endswith(".tmp") for p in res.iterdir())


def test_a_failing_point_is_recorded_and_the_rest_finish(project, capsys):
    (project / "grid.yaml").write_text("grid: product\nparams:\n  b.k: [1, 3, 4]\n")
    rc, _, err = cli(capsys, "sweep", project / "g.yaml", "--grid", project / "grid.yaml", "--nodes",
                     project / "plugin.py", "--out", project / "res", "--executor", "serial")
    rows = read_rows(project / "res" / "table.csv")
    assert rc == 1 and "1 of 3 points failed" in err
    assert "ZeroDivisionError" in rows[1]["error"] and rows[1]["r"] == ""
    assert rows[0]["r"] == "-0.5" and rows[2]["r"] == "4.0" and not rows[2]["error"]


def test_existing_table_needs_resume_or_overwrite(project, capsys):
    args = ["sweep", project / "g.yaml", "--grid", project / "grid.yaml", "--nodes", project / "plugin.py",
            "--out", project / "res", "--executor", "serial", "-q"]
    assert cli(capsys, *args)[0] == 0
    rc, _, err = cli(capsys, *args)
    assert rc == 2 and "--resume" in err
    assert cli(capsys, *args, "--overwrite")[0] == 0
    assert cli(capsys, *args, "--resume")[0] == 0


def test_sweep_section_needs_no_other_argument(project, capsys):
    (project / "s.yaml").write_text(GRAPH + "sweep:\n  grid: list\n  points: [{a.value: 2}, {b.k: 4}]\n"
                                            "  executor: serial\n  out: results\n")
    rc, _, err = cli(capsys, "sweep", project / "s.yaml", "--nodes", project / "plugin.py")
    assert rc == 0, err
    rows = read_rows(project / "results" / "table.csv")
    # a point that leaves a target out keeps the file's value (not the previous point's)
    assert [(r["a.value"], r["b.k"], r["r"]) for r in rows] == [("2", "", "-1.0"), ("", "4", "4.0")]


@pytest.mark.slow
def test_serial_processes_and_dask_give_identical_tables(project):
    pytest.importorskip("dask.distributed")
    tables = {}
    for ex in ("serial", "processes:2", "dask:2"):
        res = run_sweep(str(project / "g.yaml"), str(project / "grid.yaml"), executor=ex,
                        out=str(project / ex.replace(":", "_")), nodes=[str(project / "plugin.py")], progress=False)
        assert res.failed == 0 and res.computed == 6
        rows = strip_timing(read_rows(res.table))
        files = sorted((r["folder"], (project / ex.replace(":", "_") / r["folder"] / "value.txt").read_text())
                       for r in rows)
        tables[ex] = (rows, files)
    assert tables["serial"] == tables["processes:2"] == tables["dask:2"]


def _free_port() -> int:
    import socket
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.slow
def test_a_running_dask_scheduler_by_address(project, capsys):
    """`--executor tcp://HOST:PORT`: a scheduler and two workers started apart (the `dask` command, as on a
    cluster) run the sweep; the table is the serial one.  A dead address and a scheduler with no workers
    are errors that say so, not a hang."""
    pytest.importorskip("dask.distributed")
    from flowgraph import executors

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask_cli = [sys.executable, "-m", "dask"]
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen([*dask_cli, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                  "--no-dashboard"], **quiet)
    workers = None
    try:
        old = executors.WORKERS_TIMEOUT
        executors.WORKERS_TIMEOUT = 1.0
        try:
            deadline = time.monotonic() + 60
            while True:     # the scheduler up, but no worker yet: refused with the command to start one
                rc, _, err = cli(capsys, "sweep", project / "g.yaml", "--grid", project / "grid.yaml", "--nodes",
                                 project / "plugin.py", "--out", project / "none", "--executor", address)
                if "has no workers" in err or time.monotonic() > deadline:
                    break
                time.sleep(0.5)
            assert rc == 2 and "has no workers" in err and f"dask worker {address}" in err, err
        finally:
            executors.WORKERS_TIMEOUT = old
        workers = subprocess.Popen([*dask_cli, "worker", address, "--nworkers", "2", "--nthreads", "1",
                                    "--no-dashboard"], **quiet)
        rc, _, err = cli(capsys, "sweep", project / "g.yaml", "--grid", project / "grid.yaml", "--nodes",
                         project / "plugin.py", "--out", project / "remote", "--executor", address)
        assert rc == 0, err
        rc, _, err = cli(capsys, "sweep", project / "g.yaml", "--grid", project / "grid.yaml", "--nodes",
                         project / "plugin.py", "--out", project / "here", "--executor", "serial")
        assert rc == 0, err
        assert strip_timing(read_rows(project / "remote" / "table.csv")) == \
            strip_timing(read_rows(project / "here" / "table.csv"))
    finally:
        for proc in (workers, scheduler):
            if proc is not None:
                proc.terminate()
        for proc in (workers, scheduler):
            if proc is not None:
                try:
                    proc.wait(20)
                except subprocess.TimeoutExpired:
                    proc.kill()
    old = executors.CONNECT_TIMEOUT
    executors.CONNECT_TIMEOUT = 2.0
    try:
        t0 = time.monotonic()
        rc, _, err = cli(capsys, "sweep", project / "g.yaml", "--grid", project / "grid.yaml", "--nodes",
                         project / "plugin.py", "--out", project / "dead", "--executor", address)
        assert rc == 2 and "no dask scheduler answered" in err and address in err, err
        assert time.monotonic() - t0 < 30
    finally:
        executors.CONNECT_TIMEOUT = old


@pytest.mark.slow
def test_a_worker_that_dies_is_retried_once_then_recorded(project, capsys):
    (project / "d.yaml").write_text(textwrap.dedent("""\
        flowgraph: 1
        nodes:
          a: {type: core.value, params: {value: 0.0}}
          s: {type: test.slow, params: {die: 3.0}, in: {x: a.value}}
        outputs: {v: s.out}
        """))
    (project / "grid.yaml").write_text("grid: product\nparams:\n  a.value: [1.0, 2.0, 3.0, 4.0, 5.0]\n")
    rc, _, err = cli(capsys, "sweep", project / "d.yaml", "--grid", project / "grid.yaml", "--nodes",
                     project / "plugin.py", "--out", project / "res", "--executor", "processes:2")
    rows = read_rows(project / "res" / "table.csv")
    assert rc == 1 and "1 of 5 points failed" in err
    assert rows[2]["error"].startswith("WorkerDied")
    assert [r["v"] for r in rows if not r["error"]] == ["1.0", "2.0", "4.0", "5.0"]


@pytest.mark.slow
@pytest.mark.parametrize("executor", ["serial", "processes:2"])
def test_resume_after_a_kill_recomputes_nothing_finished(project, executor):
    log = project / "computes.log"
    (project / "k.yaml").write_text(textwrap.dedent(f"""\
        flowgraph: 1
        nodes:
          a: {{type: core.value, params: {{value: 0.0}}}}
          s: {{type: test.slow, params: {{delay: 0.2, log: "{log}"}}, in: {{x: a.value}}}}
        outputs: {{v: s.out}}
        sweep:
          grid: product
          params: {{a.value: [{", ".join(str(float(i)) for i in range(16))}]}}
          executor: "{executor}"
          out: res
        """))
    cmd = [sys.executable, "-m", "flowgraph.cli", "sweep", str(project / "k.yaml"), "--nodes",
           str(project / "plugin.py"), "-q"]
    table = project / "res" / "table.csv"
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if table.exists() and len(table.read_text().splitlines()) >= 5:     # header + 4 rows
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    time.sleep(0.5)     # orphaned workers (if any) finish the item they hold
    done = {r["v"] for r in read_rows(table)}
    assert 4 <= len(done) < 16
    before = len(log.read_text().splitlines())
    subprocess.run(cmd + ["--resume"], check=True, timeout=120)
    rows = read_rows(table)
    assert [r["point"] for r in rows] == [str(i) for i in range(16)]
    assert [float(r["v"]) for r in rows] == [float(i) for i in range(16)]
    again = log.read_text().splitlines()[before:]
    assert again and not (set(again) & done)      # no finished point computed again
    assert len(again) == 16 - len(done)


def test_stiffness_study_is_a_valid_sweep(capsys):
    here = os.path.join(os.path.dirname(__file__), "..", "graphs", "stiffness_study.yaml")
    assert cli(capsys, "validate", here)[0] == 0
    from flowgraph.spec import read_graph
    spec = read_graph(here)
    g = grid_from_data(spec.sweep, spec.source, prefix=("sweep",))
    assert g.kind == "product" and len(g.points) == 9
